//! Same scenario and seed, same trace; another seed, another trace (docs/design.md §3).

use std::path::Path;
use std::time::Duration;

use shoal_tests::{describe, metrics, shoal};

fn run(dir: &Path, name: &str, extra: &[&str]) -> serde_json::Value {
    let out_dir = dir.join(name);
    let out_s = out_dir.to_str().expect("utf-8 path");
    let mut args = vec![
        "run",
        "--engine",
        "inline",
        "--quiet",
        "--duration",
        "120",
        "--out",
        out_s,
    ];
    args.extend_from_slice(extra);
    let out = shoal(&args, Duration::from_secs(60));
    assert!(out.status.success(), "{}", describe(&out));
    metrics(&out_dir)
}

#[test]
fn same_seed_same_digest_other_seed_other_digest() {
    let dir = tempfile::tempdir().expect("temp dir");
    let a = run(dir.path(), "a", &[]);
    let b = run(dir.path(), "b", &[]);
    let c = run(dir.path(), "c", &["--seed", "2"]);
    assert_eq!(a["trace_digest"], b["trace_digest"]);
    assert_ne!(a["trace_digest"], c["trace_digest"]);
    assert_eq!(a["channel_digest"], b["channel_digest"]);
    assert_ne!(a["channel_digest"], c["channel_digest"]);
    assert_eq!(a["channel_digest"].as_str().map(str::len), Some(64));
    assert_eq!(c["seed"], 2);
    // The recordings themselves are byte-identical too.
    for file in ["trajectory.csv", "events.csv", "scenario.resolved.toml"] {
        let fa = std::fs::read(dir.path().join("a").join(file)).expect("a");
        let fb = std::fs::read(dir.path().join("b").join(file)).expect("b");
        assert!(fa == fb, "{file} differs between two runs of the same seed");
    }
}

#[test]
fn replaying_the_resolved_scenario_reproduces_the_run() {
    let dir = tempfile::tempdir().expect("temp dir");
    let a = run(dir.path(), "a", &["--seed", "7"]);
    let resolved = dir.path().join("a").join("scenario.resolved.toml");
    let replay_dir = dir.path().join("replay");
    let out = shoal(
        &[
            "run",
            resolved.to_str().expect("path"),
            "--engine",
            "inline",
            "--quiet",
            "--out",
            replay_dir.to_str().expect("path"),
        ],
        Duration::from_secs(60),
    );
    assert!(out.status.success(), "{}", describe(&out));
    let replay = metrics(&replay_dir);
    assert_eq!(replay["trace_digest"], a["trace_digest"]);
    assert_eq!(replay["channel_digest"], a["channel_digest"]);
}
