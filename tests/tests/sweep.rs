//! `shoal sweep` through the real binary: the grid × seeds it runs, what the CSV and the markdown
//! hold, a bad `--set` refused before anything runs, and Ctrl-C keeping the finished runs.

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

#[test]
fn ctrl_c_keeps_the_runs_that_finished() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = tmp.path().join("sweep");
    // 60 full 800 s runs; the signal comes once two have finished, whatever the machine's speed
    // (the sweep prints a line per finished run when stderr is not a terminal).
    let sweep = Background::start(&[
        "sweep",
        "paper",
        "--seeds",
        "1..60",
        "--out",
        dir.to_str().expect("path"),
    ]);
    assert!(
        eventually(Duration::from_secs(300), || sweep
            .stderr_so_far()
            .contains(": 2 of 60 runs done")),
        "no two runs finished: {}",
        sweep.stderr_so_far()
    );
    sweep.signal(2);
    let (code, stderr, _) = sweep.wait(Duration::from_secs(20));
    assert_eq!(code, Some(130), "{stderr}");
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
