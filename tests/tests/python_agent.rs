//! The Python client package (`python/shoal`) driving a vehicle: `examples/python/pd_follower.py`
//! joins a paper run started with `--external "USV 2"`, keeps USV 2 in formation with its own
//! PD law and static trigger, and two such runs are bit-for-bit the same run. A join the run
//! refuses is one `error:` line and exit 2. And the package's `ctypes` mirrors keep the layouts
//! docs/protocol.md §4 pins (`python3 -m unittest discover python/tests`).
//!
//! The package is used from the checkout (`PYTHONPATH=python`), not from an installed copy;
//! only the iceoryx2 bindings (`pip install iceoryx2==0.10.0`, which `.ci/run` installs) must be
//! there.

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use shoal_tests::{Background, metrics, repo_path, shm_entries, wait_or_kill};

/// `python3 ARGS` in the repository root, with the checkout's package first on the path.
fn python(args: &[&str]) -> Command {
    let mut c = Command::new("python3");
    c.args(args)
        .current_dir(repo_path("."))
        .env("PYTHONPATH", repo_path("python"))
        // No __pycache__ folders in the checkout.
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    c
}

/// Run `pd_follower.py RUN_ID [extra]` to its end (at most `deadline`).
fn pd_follower(run_id: &str, extra: &[&str], deadline: Duration) -> Output {
    let script = repo_path("examples/python/pd_follower.py");
    let script = script.to_str().expect("utf-8");
    let mut child = python(&[&[script, run_id][..], extra].concat())
        .spawn()
        .expect("python3");
    wait_or_kill(&mut child, deadline, "pd_follower.py");
    child.wait_with_output().expect("pd_follower output")
}

/// The paper scenario with its metrics window moved to [50, 100] s, so that metrics.json
/// reports USV 2's error over the part of a 100 s run after the start-up transient.
fn paper_over_50_to_100_s(dir: &Path) -> std::path::PathBuf {
    let paper = std::fs::read_to_string(repo_path("orchestrator/scenarios/paper.toml"))
        .expect("the paper scenario");
    let window = "window_s = [100.0, 800.0]";
    assert!(
        paper.contains(window),
        "paper.toml no longer has `{window}`"
    );
    let path = dir.join("paper-50-100.toml");
    std::fs::write(&path, paper.replace(window, "window_s = [50.0, 100.0]")).expect("scenario");
    path
}

/// One 100 s paper run with USV 2 driven by pd_follower.py; returns its run folder's metrics.
/// With `refused_first`, a join for a vehicle the run drives itself comes first.
fn run_with_the_python_follower(
    scenario: &Path,
    dir: &Path,
    refused_first: bool,
) -> serde_json::Value {
    let run = Background::start(&[
        "run",
        scenario.to_str().expect("utf-8"),
        "--external",
        "USV 2",
        "--duration",
        "100",
        "--quiet",
        "--no-report",
        "--out",
        dir.to_str().expect("utf-8"),
    ]);
    if refused_first {
        let out = pd_follower(
            &run.run_id,
            &["--vehicle", "USV 1"],
            Duration::from_secs(60),
        );
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        let lines: Vec<&str> = err.lines().collect();
        assert!(
            lines.len() == 1 && lines[0].starts_with("error: ") && lines[0].contains("USV 1"),
            "one error line naming the vehicle: {err}"
        );
    }
    let out = pd_follower(&run.run_id, &[], Duration::from_secs(300));
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    let run_id = run.run_id.clone();
    let (code, stderr, _) = run.wait(Duration::from_secs(300));
    assert_eq!(out.status.code(), Some(0), "pd_follower.py: {err}");
    assert_eq!(code, Some(0), "shoal run: {stderr}");
    assert!(
        shm_entries(&run_id).is_empty(),
        "run {run_id} left shared memory behind"
    );
    metrics(dir)
}

#[test]
fn a_python_pd_follower_keeps_usv_2_in_formation_and_the_run_is_reproducible() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let scenario = paper_over_50_to_100_s(tmp.path());
    let (first, second) = (tmp.path().join("first"), tmp.path().join("second"));
    let a = run_with_the_python_follower(&scenario, &first, true);
    let b = run_with_the_python_follower(&scenario, &second, false);

    assert_eq!(a["complete"], true, "{a}");
    assert_eq!(a["window_s"], serde_json::json!([50.0, 100.0]));
    let usv2 = a["followers"]
        .as_array()
        .and_then(|f| f.iter().find(|v| v["name"] == "USV 2"))
        .expect("USV 2 in metrics.json")
        .clone();
    let rmse = usv2["rmse_m"].as_f64().expect("rmse_m");
    eprintln!(
        "USV 2 driven from Python: RMSE {rmse:.4} m over [50, 100] s, max {} m; trace_digest {}",
        usv2["max_error_m"], a["trace_digest"]
    );
    // Measured 0.0792 m RMSE and 0.0898 m at most (the run is deterministic); the goal is
    // 0.5 m. The bounds leave half again for changes of the model or the channel that are not
    // the PD law's doing, and still catch a law that lost its feed-forward or its gains.
    assert!(
        rmse <= 0.12,
        "USV 2's RMSE over [50, 100] s is {rmse} m (measured 0.079 m; the goal is ≤ 0.5 m)"
    );
    assert!(
        usv2["max_error_m"].as_f64().is_some_and(|m| m < 0.15),
        "{usv2}"
    );
    // Its own trigger's samples are the run's trigger events for USV 2.
    assert!(
        usv2["triggers"].as_u64().is_some_and(|n| n > 0),
        "no trigger counted for USV 2: {usv2}"
    );
    // The external agent changes nothing about determinism: same inputs, same trace.
    assert_eq!(a["trace_digest"], b["trace_digest"]);
    assert_eq!(a["channel_digest"], b["channel_digest"]);
    assert_eq!(a["wakeups"]["rescued"], 0, "{}", a["wakeups"]);
}

#[test]
fn the_python_mirrors_keep_the_protocol_layouts() {
    let out = python(&["-m", "unittest", "discover", "python/tests"])
        .output()
        .expect("python3");
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}
