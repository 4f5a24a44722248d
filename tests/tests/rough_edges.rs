//! What a new user trips over, end to end through the real binary: a run stopped by Ctrl-C or by
//! a full disk leaves a folder every tool accepts, the README's inject example works as written,
//! and the command-line faces of the scenario layer (negative durations, misspelt keys, lost
//! quotes, whole scenarios as fault files, implausible values, float noise) say what is wrong.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use shoal_tests::{
    Background, describe, eventually, metrics, repo_path, run_children, shm_entries, shoal,
    workspace_root,
};

/// `python3 -c SCRIPT ARGS…`; panics with its output if it fails.
fn python(script: &str, args: &[&str]) -> String {
    let out = Command::new("python3")
        .arg("-c")
        .arg(script)
        .args(args)
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "python3 failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}

/// The number of messages in a recording's summary, read by the independent `mcap` reader:
/// it fails unless the file has its summary and footer.
fn mcap_summary_messages(path: &Path) -> u64 {
    let n = python(
        "import sys\nfrom mcap.reader import make_reader\n\
         s = make_reader(open(sys.argv[1], 'rb')).get_summary()\n\
         print(s.statistics.message_count)",
        &[path.to_str().expect("utf-8")],
    );
    n.parse().unwrap_or_else(|_| panic!("not a count: {n}"))
}

/// The one `error:` line of a command's stderr.
fn error_line(stderr: &str) -> String {
    let lines: Vec<&str> = stderr.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(lines.len(), 1, "exactly one error line: {stderr}");
    lines[0].to_string()
}

/// The simulated time `shoal ps` shows for a run, once it lists it.
fn simulated_time(run_id: &str) -> Option<f64> {
    let ps = shoal(&["ps"], Duration::from_secs(10));
    let text = String::from_utf8_lossy(&ps.stdout).into_owned();
    let line = text.lines().find(|l| l.starts_with(run_id))?;
    // "... 12.3 / 800.0 s  folder"
    let before_slash = line.split(" / ").next()?;
    before_slash.split_whitespace().last()?.parse().ok()
}

/// `shoal ps --json` tells an outside program where the run's iceoryx2 files are and what it
/// runs (docs/protocol.md): the prefix its files really carry, a root that exists, the protocol
/// version and the paper scenario's five vehicles.
fn assert_ps_json_describes_the_paper_run(run_id: &str) {
    let ps = shoal(&["ps", "--json"], Duration::from_secs(10));
    assert_eq!(ps.status.code(), Some(0), "{}", describe(&ps));
    let doc: serde_json::Value =
        serde_json::from_slice(&ps.stdout).unwrap_or_else(|e| panic!("not JSON ({e}): {ps:?}"));
    assert_eq!(doc["protocol_version"], 1, "{doc}");
    let runs = doc["runs"].as_array().expect("runs");
    let run = runs
        .iter()
        .find(|r| r["run_id"] == run_id)
        .unwrap_or_else(|| panic!("{run_id} not listed: {doc}"));
    assert_eq!(run["protocol_version"], 1, "{run}");
    let prefix = run["iceoryx2"]["prefix"].as_str().expect("prefix");
    assert_eq!(prefix, format!("shoal_{run_id}_"));
    let in_shm = std::fs::read_dir("/dev/shm")
        .expect("/dev/shm")
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .count();
    assert!(in_shm > 0, "no /dev/shm file starts with {prefix}");
    let root = run["iceoryx2"]["root"].as_str().expect("root");
    assert!(root.ends_with('/') && Path::new(root).is_dir(), "{root}");
    assert_eq!(run["dt_s"], 0.01, "{run}");
    assert_eq!(run["ticks"], 80_000, "{run}");
    let vehicles: Vec<(u64, &str, &str, bool)> = run["vehicles"]
        .as_array()
        .expect("vehicles")
        .iter()
        .map(|v| {
            (
                v["id"].as_u64().expect("id"),
                v["name"].as_str().expect("name"),
                v["kind"].as_str().expect("kind"),
                v["external"].as_bool().expect("external"),
            )
        })
        .collect();
    assert_eq!(
        vehicles,
        [
            (1, "USV 1", "usv", false),
            (2, "USV 2", "usv", false),
            (3, "AUV 3", "auv", false),
            (4, "AUV 4", "auv", false),
            (5, "AUV 5", "auv", false),
        ]
    );
}

#[test]
fn ctrl_c_mid_run_leaves_a_folder_every_reader_accepts() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = tmp.path().join("run");
    let run = Background::start(&[
        "run",
        "--pace",
        "20x",
        "--quiet",
        "--no-report",
        "--out",
        dir.to_str().expect("p"),
    ]);
    let id = run.run_id.clone();
    // Interrupt once the swarm has run a few seconds of simulated time, whatever the speed.
    assert!(
        eventually(Duration::from_secs(60), || simulated_time(&id)
            .is_some_and(|t| t >= 3.0)),
        "the run never reached t = 3 s"
    );
    assert_ps_json_describes_the_paper_run(&id);
    run.signal(2);
    // Shut-down is bounded by the supervision deadlines (children stopped within 2 s) plus
    // closing the files.
    let (code, stderr, _) = run.wait(Duration::from_secs(30));
    assert_eq!(code, Some(130), "{stderr}");
    let line = error_line(&stderr);
    assert!(line.contains("interrupted by SIGINT"), "{line}");
    assert!(line.contains("stopped at t = "), "{line}");
    assert!(run_children(&id).is_empty() && shm_entries(&id).is_empty());

    let m = metrics(&dir);
    assert_eq!(m["complete"], false, "{m}");
    let t = m["t_reached_s"].as_f64().expect("t_reached_s");
    // The time the line names is the time the folder holds, and it is past the interrupt.
    let said: f64 = line
        .split("stopped at t = ")
        .nth(1)
        .and_then(|rest| rest.split(' ').next())
        .and_then(|v| v.parse().ok())
        .expect("a time in the stop line");
    assert!((said - t).abs() < 0.006, "line says {said}, metrics {t}");
    assert!((3.0..800.0).contains(&t), "t_reached_s = {t}");
    assert!(m["stopped"].as_str().is_some_and(|s| s.contains("SIGINT")));
    assert!(mcap_summary_messages(&dir.join("trajectory.mcap")) > 0);

    let report = shoal(
        &["report", dir.to_str().expect("p")],
        Duration::from_secs(120),
    );
    assert!(report.status.success(), "{}", describe(&report));
    let page = std::fs::read_to_string(dir.join("report.html")).expect("report.html");
    assert!(
        page.contains("Partial run."),
        "the page says the run is partial"
    );
}

#[test]
fn a_full_disk_stops_the_run_with_one_clear_line_and_a_usable_folder() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = tmp.path().join("run");
    std::fs::create_dir(&dir).expect("mkdir");
    // Every write to events.csv fails with ENOSPC; the file fills its 1 MiB buffer within the
    // first 200 simulated seconds of the paper scenario.
    std::os::unix::fs::symlink("/dev/full", dir.join("events.csv")).expect("symlink");
    let out = shoal(
        &[
            "run",
            "--engine",
            "inline",
            "--duration",
            "300",
            "--quiet",
            "--no-report",
            "--force",
            "--out",
            dir.to_str().expect("p"),
        ],
        Duration::from_secs(120),
    );
    assert_eq!(out.status.code(), Some(3), "{}", describe(&out));
    let line = error_line(&String::from_utf8_lossy(&out.stderr));
    assert_eq!(
        line.matches("No space left on device").count(),
        1,
        "said once: {line}"
    );
    assert!(line.contains("events.csv"), "names the file: {line}");

    let m = metrics(&dir);
    assert_eq!(m["complete"], false, "{m}");
    assert!(
        m["stopped"]
            .as_str()
            .is_some_and(|s| s.contains("No space left on device")),
        "{m}"
    );
    let t = m["t_reached_s"].as_f64().expect("t_reached_s");
    assert!(t > 0.0 && t < 300.0, "t_reached_s = {t}");
    // The other files are whole: the MCAP has its summary, the report draws from them.
    assert!(mcap_summary_messages(&dir.join("trajectory.mcap")) > 0);
    let report = shoal(
        &["report", dir.to_str().expect("p")],
        Duration::from_secs(120),
    );
    assert!(report.status.success(), "{}", describe(&report));
    let page = std::fs::read_to_string(dir.join("report.html")).expect("report.html");
    assert!(page.contains("Partial run."));
    assert!(page.contains("events.csv: not a regular file"));
}

/// Split a command line the way a POSIX shell does for the README's lines: words, with
/// single-quoted parts kept whole.
fn words(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut quoted = false;
    for c in line.chars() {
        match c {
            '\'' => quoted = !quoted,
            c if c.is_whitespace() && !quoted => {
                if !cur.is_empty() {
                    out.push(std::mem::take(&mut cur));
                }
            }
            c => cur.push(c),
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

#[test]
fn the_readme_inject_example_works_as_written() {
    let readme = std::fs::read_to_string(workspace_root().join("README.md")).expect("README");
    let run_line = readme
        .lines()
        .find(|l| l.trim() == "shoal run --pace realtime")
        .expect("the README's run line");
    let inject_line = readme
        .lines()
        .find(|l| l.starts_with("shoal inject <run id> "))
        .expect("the README's inject line");
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = tmp.path().join("run");
    let mut args: Vec<String> = words(run_line)[1..].to_vec();
    // Where the run goes and no report at the end are the test's, not the example's.
    args.extend([
        "--out".into(),
        dir.display().to_string(),
        "--no-report".into(),
    ]);
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let run = Background::start(&argv);
    let id = run.run_id.clone();
    assert!(eventually(Duration::from_secs(30), || run_children(&id)
        .len()
        == 8));
    let inject: Vec<String> = words(inject_line)[1..]
        .iter()
        .map(|w| if w == "<run" { id.clone() } else { w.clone() })
        .filter(|w| w != "id>")
        .collect();
    let argv: Vec<&str> = inject.iter().map(String::as_str).collect();
    let out = shoal(&argv, Duration::from_secs(20));
    run.signal(2);
    let (code, stderr, _) = run.wait(Duration::from_secs(30));
    assert!(out.status.success(), "{}", describe(&out));
    let said = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(said.starts_with("accepted: takes effect at t = "), "{said}");
    // The time as a person writes it: the start of its tick, no float noise.
    let t = said
        .trim_start_matches("accepted: takes effect at t = ")
        .split(' ')
        .next()
        .expect("a time");
    let decimals = t.split('.').nth(1).map_or(0, str::len);
    assert!(decimals <= 2, "{said}");
    assert_eq!(code, Some(130), "{stderr}");
    let resolved = std::fs::read_to_string(dir.join("scenario.resolved.toml")).expect("resolved");
    assert!(
        resolved.contains(&format!("at_s = {t}")),
        "the resolved scenario records the start as printed: {resolved}"
    );
}

#[test]
fn command_line_mistakes_get_one_line_that_says_what_to_do() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let out_dir = tmp.path().join("x");
    let out_s = out_dir.to_str().expect("p");

    let neg = shoal(
        &["run", "--duration", "-5", "--out", out_s],
        Duration::from_secs(10),
    );
    assert_eq!(neg.status.code(), Some(2), "{}", describe(&neg));
    let zero = shoal(
        &["run", "--duration", "0", "--out", out_s],
        Duration::from_secs(10),
    );
    assert_eq!(
        error_line(&String::from_utf8_lossy(&neg.stderr)).replace("-5", "0"),
        error_line(&String::from_utf8_lossy(&zero.stderr)),
        "-5 reaches the same validation as 0"
    );

    let typo = tmp.path().join("typo.toml");
    std::fs::write(
        &typo,
        "[[vehicle]]\nid = 1\nname = \"USV 1\"\nkind = \"usv\"\nmodel = \"otter\"\n\
         offset_ned_m = [-50.0, 50.0, 0.0]\nspred_m = 10.0\n",
    )
    .expect("write");
    let check = shoal(
        &["check", typo.to_str().expect("p")],
        Duration::from_secs(10),
    );
    assert_eq!(check.status.code(), Some(2));
    let line = error_line(&String::from_utf8_lossy(&check.stderr));
    assert!(line.contains("typo.toml:7:"), "{line}");
    assert!(line.contains("did you mean `spread_m`?"), "{line}");

    let quotes = shoal(
        &[
            "inject",
            "0badc0de",
            "kind=bias target=AUV 4 channel=yaw value=5",
        ],
        Duration::from_secs(10),
    );
    assert_eq!(quotes.status.code(), Some(2));
    let line = error_line(&String::from_utf8_lossy(&quotes.stderr));
    assert!(line.contains("target=\"AUV 4\""), "{line}");

    let whole = repo_path("scenarios/waypoints-leader.toml");
    let faults = shoal(
        &[
            "run",
            "--faults",
            whole.to_str().expect("p"),
            "--out",
            out_s,
        ],
        Duration::from_secs(10),
    );
    assert_eq!(faults.status.code(), Some(2));
    let line = error_line(&String::from_utf8_lossy(&faults.stderr));
    assert!(line.contains("this is a whole scenario"), "{line}");
    assert!(!out_dir.exists(), "nothing started");
}

#[test]
fn implausible_values_are_noted_before_the_run_and_in_metrics() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let paper = std::fs::read_to_string(repo_path("orchestrator/scenarios/paper.toml"))
        .expect("paper.toml");
    // AUV 3's slot 20 m above the surface instead of 20 m deep.
    let above = paper.replacen("[-100.0, 75.0, 20.0]", "[-100.0, 75.0, -20.0]", 1);
    assert_ne!(above, paper, "the paper scenario has AUV 3's slot");
    let file = tmp.path().join("above.toml");
    std::fs::write(&file, above).expect("write");
    let dir = tmp.path().join("run");
    let out = shoal(
        &[
            "run",
            file.to_str().expect("p"),
            "--engine",
            "inline",
            "--duration",
            "2",
            "--quiet",
            "--no-report",
            "--out",
            dir.to_str().expect("p"),
        ],
        Duration::from_secs(60),
    );
    assert!(out.status.success(), "{}", describe(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let note = "vehicle[2] (\"AUV 3\").offset_ned_m: the slot is 20 m above the surface";
    assert!(stdout.contains(&format!("note: {note}")), "{stdout}");
    // The run's commanded forces go far beyond the real actuators (no tau_max).
    assert!(stdout.contains("note: commanded forces beyond"), "{stdout}");
    let metrics = metrics(&dir);
    let notes: Vec<&str> = metrics["notes"]
        .as_array()
        .expect("notes is a list")
        .iter()
        .filter_map(serde_json::Value::as_str)
        .collect();
    assert!(notes.iter().any(|n| n.contains(note)), "{notes:?}");
    assert!(
        notes.iter().any(|n| n.starts_with("commanded forces")),
        "{notes:?}"
    );

    let check = shoal(
        &[
            "check",
            repo_path("scenarios/line-periodic-baseline.toml")
                .to_str()
                .expect("p"),
        ],
        Duration::from_secs(10),
    );
    assert!(check.status.success(), "{}", describe(&check));
    assert!(
        String::from_utf8_lossy(&check.stdout).contains("heading 0.7854 rad (45°)"),
        "angles in degrees too: {}",
        describe(&check)
    );
}

/// `--listen` and `--live` take an optional value, so with a space clap hands the value to the
/// scenario argument: the run says how to write it instead of failing to read a file.
#[test]
fn listen_and_live_with_a_space_say_the_value_needs_the_equals_sign() {
    for (args, line) in [
        (
            ["run", "--listen", "tcp/127.0.0.1:7447"],
            "error: --listen takes its value with '=': did you mean --listen=tcp/127.0.0.1:7447?",
        ),
        (
            ["run", "--live", "127.0.0.1:8765"],
            "error: --live takes its value with '=': did you mean --live=127.0.0.1:8765?",
        ),
    ] {
        let out = shoal(&args, Duration::from_secs(10));
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", describe(&out));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(error_line(&stderr), line, "{args:?}");
        assert!(!stderr.contains("cannot read"), "{stderr}");
    }
    // A missing scenario that looks like no address is still a file that cannot be read.
    let out = shoal(
        &["run", "--live", "no-such-scenario.toml"],
        Duration::from_secs(10),
    );
    assert_eq!(out.status.code(), Some(2), "{}", describe(&out));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        error_line(&stderr).starts_with("error: no-such-scenario.toml: cannot read: "),
        "{stderr}"
    );
}

/// `paper` names the embedded scenario for `shoal check` as for `shoal run`; a file of that
/// name in the current folder wins.
#[test]
fn check_paper_is_the_embedded_scenario_unless_a_file_is_called_so() {
    let out = shoal(&["check", "paper"], Duration::from_secs(10));
    assert_eq!(out.status.code(), Some(0), "{}", describe(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("scenario \"paper\""), "{stdout}");
    assert!(stdout.contains("ok: paper is valid"), "{stdout}");

    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::write(
        dir.path().join("paper"),
        "name = \"mine\"\n\n[[vehicle]]\nid = 1\nname = \"A\"\nkind = \"usv\"\nmodel = \"otter\"\n\
         offset_ned_m = [-20.0, 0.0, 0.0]\nspread_m = 5.0\n",
    )
    .expect("write");
    let out = Command::new(shoal_tests::shoal_bin())
        .args(["check", "paper"])
        .current_dir(dir.path())
        .output()
        .expect("shoal runs");
    assert_eq!(out.status.code(), Some(0), "{}", describe(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("scenario \"mine\""), "{stdout}");
    assert!(stdout.contains("ok: paper is valid"), "{stdout}");
}
