//! The MCAP recording of a real run, complete and interrupted by SIGINT, read by the reference
//! Python reader with its protobuf decoder (`tests/tests/mcap_reader.py`, `pip install mcap
//! mcap-protobuf-support`): every message of every channel decodes, one pose channel per
//! vehicle, leader included, and message counts that match the run's CSV files row for row.
//! (The MCAP writer's own round trip, through the `mcap` crate and this reader, is the unit tests
//! of `orchestrator/src/record/mcap.rs`.)

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use shoal_tests::{Background, describe, eventually, metrics, repo_path, shoal};

fn python_has_mcap() -> bool {
    Command::new("python3")
        .args(["-c", "import mcap, mcap_protobuf"])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// The reader is part of the test command (README, `.ci/run`): without it these tests fail
/// rather than pass unread.
fn require_reader() {
    assert!(
        python_has_mcap(),
        "`python3 -c \"import mcap, mcap_protobuf\"` fails: install the independent reader with \
         `python3 -m pip install mcap mcap-protobuf-support` (the README's test command does)"
    );
}

fn find_mcap(dir: &Path) -> Option<PathBuf> {
    std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.extension().is_some_and(|x| x == "mcap"))
}

/// What the recording must hold, from the run's CSVs: a pose per trajectory row of every node
/// (and a state message per vehicle row, one `/tf` and one `/scene` per recorded instant), an
/// event message per events.csv row on its kind's topic.
fn expected_counts(dir: &Path) -> serde_json::Value {
    let traj = std::fs::read_to_string(dir.join("trajectory.csv")).expect("trajectory.csv");
    let mut messages: BTreeMap<String, u64> = BTreeMap::new();
    let mut ids: Vec<u64> = Vec::new();
    let mut instants = std::collections::BTreeSet::new();
    for line in traj.lines().skip(1) {
        let mut cells = line.split(',');
        let t = cells.next().expect("t").to_string();
        let id: u64 = cells.next().expect("id").parse().expect("id");
        instants.insert(t);
        if !ids.contains(&id) {
            ids.push(id);
        }
        *messages.entry(format!("/vehicle/{id}/pose")).or_default() += 1;
        if id != 0 {
            *messages.entry(format!("/vehicle/{id}/state")).or_default() += 1;
        }
    }
    messages.insert("/tf".into(), instants.len() as u64);
    messages.insert("/scene".into(), instants.len() as u64);
    for topic in [
        "/events/trigger",
        "/events/delivery",
        "/events/loss",
        "/events/fault",
        "/events/topology",
    ] {
        messages.insert(topic.into(), 0);
    }
    let events = std::fs::read_to_string(dir.join("events.csv")).expect("events.csv");
    for line in events.lines().skip(1) {
        let kind = line.split(',').nth(1).expect("kind");
        let topic = match kind {
            "trigger" => "/events/trigger",
            "delivery" => "/events/delivery",
            "loss" => "/events/loss",
            "fault_start" | "fault_end" => "/events/fault",
            // The per-tick topology switch stays in events.csv; only redraws and violations go
            // to Foxglove.
            "topology" => continue,
            "redraw" | "violation" => "/events/topology",
            other => panic!("events.csv has an unknown kind {other:?}"),
        };
        *messages.entry(topic.into()).or_default() += 1;
    }
    ids.sort_unstable();
    serde_json::json!({ "vehicles": ids, "messages": messages, "exact_topics": true })
}

/// Check the recording in `dir` against its CSVs with the Python reader.
fn read_back(dir: &Path, tmp: &Path) {
    let recording = find_mcap(dir).unwrap_or_else(|| panic!("{} holds no .mcap", dir.display()));
    let expected = tmp.join("expected.json");
    std::fs::write(&expected, expected_counts(dir).to_string()).expect("expected.json");
    let script = repo_path("tests/tests/mcap_reader.py");
    let out = Command::new("python3")
        .arg(&script)
        .arg(&recording)
        .arg(&expected)
        .output()
        .unwrap_or_else(|e| panic!("{}: {e}", script.display()));
    assert!(out.status.success(), "{}", describe(&out));
}

#[test]
fn a_run_recording_reads_back_with_the_python_mcap_reader() {
    require_reader();
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = tmp.path().join("run");
    let out = shoal(
        &[
            "run",
            "--engine",
            "inline",
            "--quiet",
            "--duration",
            "20",
            "--out",
            dir.to_str().expect("path"),
        ],
        Duration::from_secs(60),
    );
    assert!(out.status.success(), "{}", describe(&out));
    read_back(&dir, tmp.path());
}

/// A run stopped by SIGINT or SIGTERM half-way leaves a closed recording (summary and footer)
/// that holds exactly what its CSVs hold.
#[test]
fn an_interrupted_recording_reads_back_with_the_python_mcap_reader() {
    require_reader();
    for (signal, code) in [(2, 130), (15, 143)] {
        let tmp = tempfile::tempdir().expect("temp dir");
        let dir = tmp.path().join("run");
        let run = Background::start(&[
            "run",
            "--engine",
            "inline",
            "--quiet",
            "--no-report",
            "--out",
            dir.to_str().expect("path"),
        ]);
        // Well under way: the trajectory's first megabyte is on disk (of ~17 for the 800 s run).
        let csv = dir.join("trajectory.csv");
        assert!(
            eventually(Duration::from_secs(120), || {
                std::fs::metadata(&csv).is_ok_and(|m| m.len() >= 1 << 20)
            }),
            "the run wrote no trajectory"
        );
        run.signal(signal);
        let (got, stderr, _) = run.wait(Duration::from_secs(60));
        assert_eq!(got, Some(code), "signal {signal} exits {code}: {stderr}");
        assert_eq!(metrics(&dir)["complete"], false);
        read_back(&dir, tmp.path());
    }
}
