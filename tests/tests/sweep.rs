//! `shoal sweep` through the real binary: the grid × seeds it runs, what the CSV and the markdown
//! hold, a bad `--set` refused before anything runs, and Ctrl-C keeping the finished runs; a sweep
//! split with `--shard K/N` and put back together by `shoal sweep-merge`, byte for byte, and what
//! the merge refuses.

use std::time::Duration;

use shoal_tests::{Background, describe, eventually, shoal};

fn csv_rows(path: &std::path::Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .map(|l| {
            l.split(',')
                .map(|c| c.trim_matches('"').to_string())
                .collect()
        })
        .collect()
}

#[test]
fn a_grid_runs_every_setting_for_every_seed() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = tmp.path().join("sweep");
    let out = shoal(
        &[
            "sweep",
            "paper",
            "--seeds",
            "1..2",
            "--set",
            "trigger.hold=zoh,formation",
            "--duration",
            "30",
            "--out",
            dir.to_str().expect("path"),
        ],
        Duration::from_secs(120),
    );
    assert_eq!(out.status.code(), Some(0), "{}", describe(&out));
    let rows = csv_rows(&dir.join("sweep.csv"));
    let header = &rows[0];
    let col = |name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
    };
    let (seed, status, hold, triggers) = (
        col("seed"),
        col("status"),
        col("trigger.hold"),
        col("triggers_per_follower"),
    );
    assert_eq!(rows.len(), 1 + 4, "2 settings × 2 seeds: {rows:?}");
    let mut seen: Vec<(String, String)> = rows[1..]
        .iter()
        .map(|r| (r[hold].clone(), r[seed].clone()))
        .collect();
    seen.sort();
    assert_eq!(
        seen,
        [
            ("formation", "1"),
            ("formation", "2"),
            ("zoh", "1"),
            ("zoh", "2")
        ]
        .map(|(h, s)| (h.to_string(), s.to_string()))
    );
    assert!(rows[1..].iter().all(|r| r[status] == "ok"), "{rows:?}");
    // The zero-order hold re-triggers about once a second at 3 m/s; the formation hold does not.
    let mean = |h: &str| {
        let v: Vec<f64> = rows[1..]
            .iter()
            .filter(|r| r[hold] == h)
            .map(|r| r[triggers].parse::<f64>().expect("triggers"))
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    assert!(
        mean("zoh") > mean("formation"),
        "zoh {} vs formation {}",
        mean("zoh"),
        mean("formation")
    );
    let md = std::fs::read_to_string(dir.join("sweep.md")).expect("sweep.md");
    // The document says how to make it again, the shortened duration included.
    assert!(
        md.contains(
            "`shoal sweep paper --seeds 1..2 --set 'trigger.hold=zoh,formation' --duration 30`"
        ) && md.contains("Every run: 30 s at dt = 0.01 s"),
        "{md}"
    );
    for setting in ["trigger.hold=zoh", "trigger.hold=formation"] {
        let line = md
            .lines()
            .find(|l| l.starts_with(&format!("| {setting} ")))
            .unwrap_or_else(|| panic!("no row for {setting} in\n{md}"));
        assert!(line.contains("| 2/2 |") && line.contains(" ± "), "{line}");
    }
}

#[test]
fn a_bad_set_is_refused_before_anything_runs() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = tmp.path().join("sweep");
    let out = shoal(
        &[
            "sweep",
            "paper",
            "--set",
            "trigger.alpha=0.5,-1",
            "--out",
            dir.to_str().expect("path"),
        ],
        Duration::from_secs(30),
    );
    assert_eq!(out.status.code(), Some(2), "{}", describe(&out));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(stderr.lines().count(), 1, "one line: {stderr}");
    assert!(
        stderr.starts_with("error: ") && stderr.contains("alpha"),
        "{stderr}"
    );
    assert!(!dir.join("sweep.csv").exists());
}

/// `--set`s valid only together (a heartbeat above the default neighbour timeout, with a longer
/// timeout) are checked as one grid point, so their order does not matter; an invalid combination
/// is still refused before anything runs, on one line that names the key.
#[test]
fn settings_valid_only_together_are_accepted_in_either_order() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let sweep = |name: &str, sets: [&str; 2]| {
        let dir = tmp.path().join(name);
        let mut args = vec!["sweep", "paper", "--seeds", "1", "--duration", "5"];
        for set in ["control.reference=consensus", sets[0], sets[1]] {
            args.extend(["--set", set]);
        }
        let out = shoal(
            &[args, vec!["--out", dir.to_str().expect("path")]].concat(),
            Duration::from_secs(120),
        );
        (out, dir)
    };
    let (heartbeat, timeout) = ("control.heartbeat_s=30", "control.neighbor_timeout_s=500");
    for (name, sets) in [("ht", [heartbeat, timeout]), ("th", [timeout, heartbeat])] {
        let (out, dir) = sweep(name, sets);
        assert_eq!(out.status.code(), Some(0), "{sets:?}: {}", describe(&out));
        let rows = csv_rows(&dir.join("sweep.csv"));
        assert_eq!(rows.len(), 2, "one run: {rows:?}");
    }
    let (out, dir) = sweep("bad", [heartbeat, "control.neighbor_timeout_s=20"]);
    let stderr = refused(&out);
    assert!(stderr.contains("control.heartbeat_s"), "{stderr}");
    assert!(!dir.join("sweep.csv").exists());
}

/// Start `shoal ARGS`, a sweep of `runs` runs, and send it SIGINT once two have finished, whatever
/// the machine's speed (the sweep prints a line per finished run when stderr is not a terminal);
/// it must exit 130. Its stderr.
fn ctrl_c_after_two_runs(args: &[&str], runs: usize) -> String {
    let sweep = Background::start(args);
    let two_done = format!(": 2 of {runs} runs done");
    assert!(
        eventually(Duration::from_secs(300), || sweep
            .stderr_so_far()
            .contains(&two_done)),
        "no two runs finished: {}",
        sweep.stderr_so_far()
    );
    sweep.signal(2);
    let (code, stderr, _) = sweep.wait(Duration::from_secs(20));
    assert_eq!(code, Some(130), "{stderr}");
    stderr
}

#[test]
fn ctrl_c_keeps_the_runs_that_finished() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = tmp.path().join("sweep");
    // 60 full 800 s runs, interrupted once two have finished.
    let stderr = ctrl_c_after_two_runs(
        &[
            "sweep",
            "paper",
            "--seeds",
            "1..60",
            "--out",
            dir.to_str().expect("path"),
        ],
        60,
    );
    assert!(stderr.contains("interrupted after"), "{stderr}");
    let rows = csv_rows(&dir.join("sweep.csv"));
    assert!(
        (3..61).contains(&rows.len()),
        "a few runs finished, not all: {} rows",
        rows.len()
    );
    let status = rows[0].iter().position(|h| h == "status").expect("status");
    assert!(
        rows[1..].iter().all(|r| r[status] == "ok"),
        "runs cut short are left out, not failed: {rows:?}"
    );
    let md = std::fs::read_to_string(dir.join("sweep.md")).expect("sweep.md");
    assert!(md.contains("interrupted after"), "{md}");
}

/// `shoal sweep paper` over `seeds` with two holds and 5 s runs into `dir`, with `extra` options.
fn small_sweep(seeds: &str, dir: &std::path::Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "sweep",
        "paper",
        "--seeds",
        seeds,
        "--set",
        "trigger.hold=zoh,formation",
        "--duration",
        "5",
        "--out",
        dir.to_str().expect("path"),
    ];
    args.extend_from_slice(extra);
    shoal(&args, Duration::from_secs(120))
}

fn merge(dirs: &[&std::path::Path], out: &std::path::Path) -> std::process::Output {
    let mut args = vec!["sweep-merge"];
    args.extend(dirs.iter().map(|d| d.to_str().expect("path")));
    args.extend(["--out", out.to_str().expect("path")]);
    shoal(&args, Duration::from_secs(30))
}

/// One line on stderr, `error: …`, exit 2.
fn refused(out: &std::process::Output) -> String {
    assert_eq!(out.status.code(), Some(2), "{}", describe(out));
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(stderr.lines().count(), 1, "one line: {stderr}");
    assert!(stderr.starts_with("error: "), "{stderr}");
    stderr
}

fn read(path: &std::path::Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn three_shards_merge_into_the_unsharded_sweep_byte_for_byte() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let whole = tmp.path().join("whole");
    let out = small_sweep("1..3", &whole, &[]);
    assert_eq!(out.status.code(), Some(0), "{}", describe(&out));
    let shards: Vec<std::path::PathBuf> = (1..=3)
        .map(|k| tmp.path().join(format!("shard-{k}")))
        .collect();
    for (k, dir) in (1..=3).zip(&shards) {
        let out = small_sweep("1..3", dir, &["--shard", &format!("{k}/3")]);
        assert_eq!(out.status.code(), Some(0), "{}", describe(&out));
        // Useful alone: its own two runs (round robin over the 6), and a header that says so.
        assert_eq!(csv_rows(&dir.join("sweep.csv")).len(), 1 + 2);
        let md = std::fs::read_to_string(dir.join("sweep.md")).expect("sweep.md");
        assert!(
            md.contains(&format!("; shard {k}/3 of a 6-run sweep.")),
            "{md}"
        );
        let file: serde_json::Value =
            serde_json::from_slice(&read(&dir.join("shard.json"))).expect("shard.json");
        assert_eq!(file["shard"], serde_json::json!({"k": k, "n": 3}));
        assert_eq!(file["interrupted"], false);
        let indices: Vec<u64> = file["runs"]
            .as_array()
            .expect("runs")
            .iter()
            .filter_map(|r| r["index"].as_u64())
            .collect();
        assert_eq!(indices, [k - 1, k + 2]);
    }
    let merged = tmp.path().join("merged");
    // The folders in any order.
    let out = merge(&[&shards[2], &shards[0], &shards[1]], &merged);
    assert_eq!(out.status.code(), Some(0), "{}", describe(&out));
    for f in ["sweep.csv", "sweep.md"] {
        let (a, b) = (read(&whole.join(f)), read(&merged.join(f)));
        assert!(
            a == b,
            "{f} differs:\n--- unsharded\n{}\n--- merged\n{}",
            String::from_utf8_lossy(&a),
            String::from_utf8_lossy(&b)
        );
    }
    assert_eq!(csv_rows(&merged.join("sweep.csv")).len(), 1 + 6);
    let md = std::fs::read_to_string(merged.join("sweep.md")).expect("sweep.md");
    assert!(
        !md.contains("shard") && md.contains("; 6 runs, inline engine)"),
        "{md}"
    );
}

#[test]
fn a_bad_shard_is_refused_before_anything_runs() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = tmp.path().join("sweep");
    for (shard, says) in [
        ("4/3", "--shard 4/3: K must be between 1 and N = 3"),
        ("0/3", "--shard 0/3: K must be between 1 and N = 3"),
        ("1/0", "--shard 1/0: N must be at least 1"),
        ("x", "--shard x: expected K/N"),
        ("2/x", "--shard 2/x: N \"x\" is not a whole number"),
    ] {
        let stderr = refused(&small_sweep("1..3", &dir, &["--shard", shard]));
        assert!(stderr.contains(says), "--shard {shard}: {stderr}");
        assert!(!dir.exists(), "--shard {shard} created {}", dir.display());
    }
}

#[test]
fn merging_refuses_other_grids_overlaps_and_missing_shards() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let a1 = tmp.path().join("a1");
    let a2 = tmp.path().join("a2");
    let b2 = tmp.path().join("b2");
    let whole = tmp.path().join("whole");
    for (seeds, dir, shard) in [
        ("1..2", &a1, Some("1/2")),
        ("1..2", &a2, Some("2/2")),
        ("1..3", &b2, Some("2/2")),
        ("1..2", &whole, None),
    ] {
        let extra: Vec<&str> = shard.map_or_else(Vec::new, |s| vec!["--shard", s]);
        let out = small_sweep(seeds, dir, &extra);
        assert_eq!(out.status.code(), Some(0), "{}", describe(&out));
    }
    let merged = tmp.path().join("merged");
    let (a1s, b2s) = (a1.display().to_string(), b2.display().to_string());
    let e = refused(&merge(&[&a1, &b2], &merged));
    assert!(
        e.contains(&format!(
            "{b2s}: not the same sweep as {a1s}: seeds 1..3, not 1..2"
        )),
        "{e}"
    );
    let e = refused(&merge(&[&a1], &merged));
    assert!(e.contains("missing shard 2/2, with 2 of the 4 runs"), "{e}");
    let e = refused(&merge(&[&a1, &a1, &a2], &merged));
    assert!(e.contains(&format!("{a1s}: shard 1/2 again")), "{e}");
    let e = refused(&merge(&[&a1, &whole], &merged));
    assert!(
        e.contains(&format!("{}: no shard.json", whole.display())),
        "{e}"
    );
    assert!(!merged.exists(), "a refused merge writes nothing");
    // The good pair merges; a second merge into the same folder needs --force.
    let out = merge(&[&a1, &a2], &merged);
    assert_eq!(out.status.code(), Some(0), "{}", describe(&out));
    assert_eq!(
        read(&merged.join("sweep.csv")),
        read(&whole.join("sweep.csv"))
    );
    let e = refused(&merge(&[&a1, &a2], &merged));
    assert!(e.contains("folder is not empty"), "{e}");
}

#[test]
fn an_interrupted_shard_is_not_merged() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = tmp.path().join("shard");
    // 50 runs of 200 s in this shard, interrupted once two have finished.
    let stderr = ctrl_c_after_two_runs(
        &[
            "sweep",
            "paper",
            "--seeds",
            "1..100",
            "--duration",
            "200",
            "--shard",
            "1/2",
            "--out",
            dir.to_str().expect("path"),
        ],
        50,
    );
    assert!(stderr.contains("sweep-merge refuses it"), "{stderr}");
    let file: serde_json::Value =
        serde_json::from_slice(&read(&dir.join("shard.json"))).expect("shard.json");
    assert_eq!(file["interrupted"], true);
    let done = file["runs"].as_array().map_or(0, Vec::len);
    assert!((2..50).contains(&done), "{done} runs recorded");
    let merged = tmp.path().join("merged");
    let e = refused(&merge(&[&dir], &merged));
    assert!(
        e.contains(&format!(
            "{}: shard 1/2 was interrupted after {done} of its 50 runs",
            dir.display()
        )),
        "{e}"
    );
    assert!(!merged.exists());
}
