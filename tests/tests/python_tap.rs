//! The Python tap (`python3 -m shoal.tap` of the client package in `python/`, over iceoryx2's
//! Python bindings) on a running swarm: it finds the run (through `shoal ps --json`, or the run
//! registry), reads `states` with its `ctypes` mirrors of docs/protocol.md's layouts and prints
//! what the plant published (checked against the run's own `trajectory.csv`, so a wrong offset
//! fails); and a tap that attaches and never reads leaves the run's trace exactly as without it.
//! The package runs from the checkout (`PYTHONPATH=python`); `.ci/run` installs the bindings
//! (`iceoryx2==0.10.0`).

use std::path::Path;
use std::time::Duration;

use shoal_tests::{
    Background, eventually, every_tick_scenario, metrics, python, send_signal, shoal, shoal_bin,
    tap_lines_match_trajectory, trajectory_xy, wait_or_kill,
};

/// The run's entry in `shoal ps --json`, once its recorder has passed tick 0 (its services exist).
fn wait_until_running(run_id: &str) {
    let running = || {
        let ps = shoal(&["ps", "--json"], Duration::from_secs(10));
        let doc: serde_json::Value = serde_json::from_slice(&ps.stdout).unwrap_or_default();
        doc["runs"].as_array().is_some_and(|runs| {
            runs.iter()
                .any(|r| r["run_id"] == run_id && r["tick"].as_u64().is_some_and(|t| t > 0))
        })
    };
    assert!(
        eventually(Duration::from_secs(60), running),
        "{run_id} never showed progress in shoal ps --json"
    );
}

/// A Python tap on `service` of run `run_id` that attaches, prints `attached` and never reads.
fn held_tap(run_id: &str, service: &str) -> std::process::Child {
    let script = "import sys, time\nfrom shoal import Tap, attach\n\
                  held = Tap(attach(sys.argv[1]), sys.argv[2])\n\
                  print('attached', flush=True)\ntime.sleep(600)\n";
    python(&["-c", script, run_id, service])
        .spawn()
        .expect("python3")
}

#[test]
fn the_python_tap_prints_the_states_the_plant_published() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = tmp.path().join("run");
    let run = Background::start(&[
        "run",
        // 5 ms per tick: the tap reads every one, whatever the machine's speed.
        "--pace",
        "2x",
        "--duration",
        "10",
        "--quiet",
        "--no-report",
        "--out",
        dir.to_str().expect("utf-8"),
    ]);
    wait_until_running(&run.run_id);
    // This one finds the run with `shoal ps --json`, the others through the registry.
    let bin = shoal_bin();
    let bin = bin.to_str().expect("utf-8");
    let mut child = python(&[
        "-m",
        "shoal.tap",
        &run.run_id,
        "--ticks",
        "100",
        "--shoal",
        bin,
    ])
    .spawn()
    .expect("python3");
    wait_or_kill(&mut child, Duration::from_secs(60), "the tap");
    let out = child.wait_with_output().expect("tap output");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (code, stderr, _) = run.wait(Duration::from_secs(120));
    assert_eq!(code, Some(0), "{stderr}");

    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 100, "{stdout}");
    let recorded = trajectory_xy(&dir);
    let mut last_tick = None;
    let mut compared = 0;
    for line in lines {
        // tick 1200 t 12.00 s | 1 USV x 11.93 y -0.04 z 0.00 psi 0.021 | 2 USV ...
        let mut parts = line.split(" | ");
        let head: Vec<&str> = parts.next().expect("head").split_whitespace().collect();
        let tick: u64 = head[1].parse().expect("tick");
        assert!(
            last_tick.is_none_or(|t| tick > t),
            "ticks go forward: {line}"
        );
        last_tick = Some(tick);
        let vehicles: Vec<Vec<&str>> = parts.map(|p| p.split_whitespace().collect()).collect();
        let ids: Vec<&str> = vehicles.iter().map(|v| v[0]).collect();
        assert_eq!(ids, ["1", "2", "3", "4", "5"], "{line}");
        let kinds: Vec<&str> = vehicles.iter().map(|v| v[1]).collect();
        assert_eq!(kinds, ["USV", "USV", "AUV", "AUV", "AUV"], "{line}");
        for v in &vehicles {
            let id: u32 = v[0].parse().expect("id");
            // trajectory.csv keeps every 10th tick.
            let Some(&(x, y)) = recorded.get(&(tick, id)) else {
                continue;
            };
            compared += 1;
            let tap: (f64, f64) = (v[3].parse().expect("x"), v[5].parse().expect("y"));
            // The tap prints two decimals.
            assert!(
                (tap.0 - x).abs() <= 0.0051 && (tap.1 - y).abs() <= 0.0051,
                "tick {tick} vehicle {id}: the tap read {tap:?}, trajectory.csv has ({x}, {y})"
            );
        }
    }
    // 100 ticks hold 10 recorded ones; a tap on a busy machine may miss some, but not all.
    assert!(
        compared >= 5,
        "only {compared} states compared with trajectory.csv"
    );
}

#[test]
fn a_tap_that_never_reads_leaves_the_trace_as_it_was() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let (tapped, alone) = (tmp.path().join("tapped"), tmp.path().join("alone"));
    let run_args = |dir: &Path| {
        vec![
            "run".to_string(),
            "--duration".into(),
            "20".into(),
            "--quiet".into(),
            "--no-report".into(),
            "--out".into(),
            dir.to_str().expect("utf-8").into(),
        ]
    };
    // Paced so that the tap attaches with most of the run still ahead: 2 000 state messages
    // published to a reader that never reads one.
    let mut args = run_args(&tapped);
    args.extend(["--pace".into(), "2x".into()]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let run = Background::start(&args);
    wait_until_running(&run.run_id);
    let mut tap = held_tap(&run.run_id, "states");
    let (code, stderr, _) = run.wait(Duration::from_secs(120));
    let _ = tap.kill();
    let tap_out = tap.wait_with_output().expect("tap");
    assert_eq!(
        String::from_utf8_lossy(&tap_out.stdout).trim(),
        "attached",
        "the tap must have been attached: {}",
        String::from_utf8_lossy(&tap_out.stderr)
    );
    assert_eq!(code, Some(0), "{stderr}");

    let args = run_args(&alone);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = shoal(&args, Duration::from_secs(120));
    assert_eq!(out.status.code(), Some(0), "{out:?}");
    let (a, b) = (metrics(&tapped), metrics(&alone));
    assert_eq!(a["trace_digest"], b["trace_digest"]);
    assert_eq!(a["channel_digest"], b["channel_digest"]);
}

#[test]
fn a_records_tap_misses_no_tick_and_reads_exactly_what_was_recorded_beside_a_stopped_one() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let scenario = every_tick_scenario(tmp.path());
    let dir = tmp.path().join("run");
    let run = Background::start(&[
        "run",
        scenario.to_str().expect("utf-8"),
        "--pace",
        "5x",
        "--quiet",
        "--no-report",
        "--out",
        dir.to_str().expect("utf-8"),
    ]);
    wait_until_running(&run.run_id);
    // The stopped tap: attached, then SIGSTOPped until the run is over.
    let mut stopped = held_tap(&run.run_id, "records");
    let mut first_line = String::new();
    std::io::BufRead::read_line(
        &mut std::io::BufReader::new(stopped.stdout.as_mut().expect("stdout")),
        &mut first_line,
    )
    .expect("the stopped tap's first line");
    assert_eq!(first_line.trim(), "attached");
    send_signal(stopped.id(), "STOP");
    let reader = python(&["-m", "shoal.tap", &run.run_id, "--records", "--precise"])
        .spawn()
        .expect("python3");
    let (code, stderr, _) = run.wait(Duration::from_secs(120));
    assert_eq!(code, Some(0), "{stderr}");
    let out = reader.wait_with_output().expect("reader");
    // SIGCONT then SIGKILL, so that nothing is left.
    send_signal(stopped.id(), "CONT");
    let _ = stopped.kill();
    let _ = stopped.wait();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(0), "{err}");

    // It attached after tick 0 and read every tick from there to the last (2000: t = 20 s).
    assert!(err.contains(" 0 missed"), "{err}");
    assert!(err.contains("..2000, "), "{err}");
    let ticks = tap_lines_match_trajectory(&stdout, &dir, 3);
    assert!(ticks >= 100, "{ticks} ticks read");

    // The stopped tap changed nothing: the same run without any tap has the same digests.
    let alone = tmp.path().join("alone");
    let out = shoal(
        &[
            "run",
            scenario.to_str().expect("utf-8"),
            "--quiet",
            "--no-report",
            "--out",
            alone.to_str().expect("utf-8"),
        ],
        Duration::from_secs(120),
    );
    assert_eq!(out.status.code(), Some(0), "{out:?}");
    let (a, b) = (metrics(&dir), metrics(&alone));
    assert_eq!(a["trace_digest"], b["trace_digest"]);
    assert_eq!(a["channel_digest"], b["channel_digest"]);
}
