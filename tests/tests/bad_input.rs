//! Bad input through the real binary: `shoal check FILE` and `shoal run FILE` exit 2 with one
//! `error:` line naming the file, line and key, before anything starts (the README).

use std::path::Path;
use std::time::Duration;

use shoal_tests::{describe, repo_path, shoal};

/// (file, expected line, expected key) from each file's `# expect: LINE KEY` header.
fn bad_files() -> Vec<(std::path::PathBuf, String, String)> {
    let dir = repo_path("tests/bad_scenarios");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|p| {
            let text =
                std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            let header = text.lines().next().unwrap_or("");
            let rest = header
                .strip_prefix("# expect: ")
                .unwrap_or_else(|| panic!("{}: no expect header", p.display()));
            let (line, key) = rest
                .split_once(' ')
                .unwrap_or_else(|| panic!("{}: bad expect header", p.display()));
            (p, line.to_string(), key.trim().to_string())
        })
        .collect()
}

fn assert_one_line_error(out: &std::process::Output, file: &Path, line: &str, key: &str) {
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}: {}",
        file.display(),
        describe(out)
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(
        lines.len(),
        1,
        "{}: one line expected: {stderr}",
        file.display()
    );
    let name = file.file_name().and_then(|n| n.to_str()).unwrap_or("");
    let l = lines[0];
    assert!(l.starts_with("error: "), "{l}");
    assert!(l.contains(name), "{l} does not name the file {name}");
    assert!(
        l.contains(&format!(":{line}: ")),
        "{l} does not name line {line}"
    );
    assert!(l.contains(key), "{l} does not name the key {key}");
    assert!(
        !stderr.contains("panicked") && !stderr.contains("RUST_BACKTRACE"),
        "{stderr}"
    );
}

#[test]
fn at_least_twenty_distinct_mistakes_are_caught_by_check_and_run() {
    let files = bad_files();
    assert!(files.len() >= 20, "only {} bad scenarios", files.len());
    let tmp = tempfile::tempdir().expect("temp dir");
    let mut messages = std::collections::BTreeSet::new();
    for (i, (file, line, key)) in files.iter().enumerate() {
        let f = file.to_str().expect("path");
        let check = shoal(&["check", f], Duration::from_secs(10));
        assert_one_line_error(&check, file, line, key);
        messages.insert(String::from_utf8_lossy(&check.stderr).to_string());

        let out_dir = tmp.path().join(format!("run{i}"));
        let run = shoal(
            &[
                "run",
                f,
                "--engine",
                "inline",
                "--out",
                out_dir.to_str().expect("path"),
            ],
            Duration::from_secs(10),
        );
        assert_one_line_error(&run, file, line, key);
        assert!(
            !out_dir.exists(),
            "{}: a run folder was created for an invalid scenario",
            file.display()
        );
        assert!(
            run.stdout.is_empty(),
            "{}: nothing may start: {}",
            file.display(),
            describe(&run)
        );
    }
    assert_eq!(
        messages.len(),
        files.len(),
        "every mistake has its own message"
    );
}

#[test]
fn bad_command_line_and_folders_exit_2() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let missing = tmp.path().join("nope.toml");
    let out = shoal(
        &["check", missing.to_str().expect("path")],
        Duration::from_secs(10),
    );
    assert_eq!(out.status.code(), Some(2), "{}", describe(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("nope.toml"));

    let out = shoal(&["run", "--engine", "warp"], Duration::from_secs(10));
    assert_eq!(out.status.code(), Some(2), "{}", describe(&out));

    let out = shoal(&["run", "--taps", "65"], Duration::from_secs(10));
    assert_eq!(out.status.code(), Some(2), "{}", describe(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--taps 65: at most 64"));

    let out = shoal(&["run", "--duration", "-5"], Duration::from_secs(10));
    assert_eq!(out.status.code(), Some(2), "{}", describe(&out));
    assert!(String::from_utf8_lossy(&out.stderr).starts_with("error: "));

    // A non-empty --out folder is refused without --force.
    let full = tmp.path().join("full");
    std::fs::create_dir_all(&full).expect("mkdir");
    std::fs::write(full.join("keep.txt"), "x").expect("write");
    let out = shoal(
        &[
            "run",
            "--engine",
            "inline",
            "--duration",
            "1",
            "--out",
            full.to_str().expect("path"),
        ],
        Duration::from_secs(10),
    );
    assert_eq!(out.status.code(), Some(2), "{}", describe(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not empty"));
    let out = shoal(
        &[
            "run",
            "--engine",
            "inline",
            "--quiet",
            "--duration",
            "1",
            "--force",
            "--out",
            full.to_str().expect("path"),
        ],
        Duration::from_secs(30),
    );
    assert!(out.status.success(), "{}", describe(&out));
    assert!(full.join("keep.txt").exists() && full.join("metrics.json").exists());

    // A faults file with a mistake names that file.
    let faults = tmp.path().join("faults.toml");
    std::fs::write(
        &faults,
        "[[fault]]\nat_s = 10.0\ntarget = 9\nkind = \"bias\"\nchannel = \"yaw\"\nvalue = 1.0\n",
    )
    .expect("write");
    let out = shoal(
        &[
            "run",
            "--faults",
            faults.to_str().expect("path"),
            "--out",
            tmp.path().join("x").to_str().expect("p"),
        ],
        Duration::from_secs(10),
    );
    assert_eq!(out.status.code(), Some(2), "{}", describe(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("faults.toml:3:") && err.contains("fault[0].target"),
        "{err}"
    );
}

/// `shoal run` with the hard limit on open files set to `files` first (sh's `ulimit -n` sets
/// the soft and the hard limit).
fn shoal_with_file_limit(files: u32, args: &[&str]) -> std::process::Output {
    let mut child = std::process::Command::new("sh")
        .arg("-c")
        .arg(format!("ulimit -n {files} && exec \"$0\" \"$@\""))
        .arg(shoal_tests::shoal_bin())
        .args(args)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("sh");
    shoal_tests::wait_or_kill(&mut child, Duration::from_secs(120), "shoal under ulimit");
    child.wait_with_output().expect("output")
}

#[test]
fn a_swarm_too_large_for_the_open_file_limit_is_refused_before_it_starts() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = tmp.path().join("run");
    let dir_s = dir.to_str().expect("path");
    // The paper scenario's 6 agents need 80 + 22 · 6 = 212 descriptors in the channel process.
    let out = shoal_with_file_limit(150, &["run", "--duration", "1", "--out", dir_s]);
    assert_eq!(out.status.code(), Some(2), "{}", describe(&out));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(stderr.lines().count(), 1, "one line: {stderr}");
    assert!(
        stderr.starts_with("error: a process-engine run of 6 agents needs about 212 open files")
            && stderr.contains("allows 150 per process (`ulimit -Hn`); at most 3 agents fit"),
        "{stderr}"
    );
    assert!(!dir.exists(), "nothing is created for a refused run");
    // The inline engine has no such limit: the same run goes ahead.
    let out = shoal_with_file_limit(
        150,
        &[
            "run",
            "--engine",
            "inline",
            "--duration",
            "1",
            "--quiet",
            "--no-report",
            "--out",
            dir_s,
        ],
    );
    assert_eq!(out.status.code(), Some(0), "{}", describe(&out));
}
