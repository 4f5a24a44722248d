//! `shoal run --live`: Foxglove's WebSocket server for a running swarm, seen by independent
//! clients.
//!
//! - Foxglove's own protocol implementation (`@foxglove/ws-protocol` under Node,
//!   `tests/live-client/`) connects, sees the advertised channels, subscribes to a vehicle's pose
//!   and decodes it with the advertised protobuf schema: every pose it received equals that
//!   vehicle's row of `trajectory.csv` (recorded with `record_every = 1`) at the same tick. The
//!   layout in `docs/foxglove/` names only topics the server advertised and the recording holds.
//! - A client that subscribes to everything and then stops reading (`stalled_client.py`, a 4 KiB
//!   receive window) leaves the trace digest and `trajectory.csv` exactly as a run without a
//!   viewer, and the run finishes.
//!
//! Both runs use `--wait-viewer`, so the client is there from tick 0 whatever the machine's
//! speed; every wait has a generous deadline and every process started here is stopped.

use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use sha2::{Digest, Sha256};
use shoal_tests::{
    Background, describe, metrics, repo_path, run_children, shm_entries, shoal, wait_or_kill,
};

/// The live runs load both CPUs: one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

/// A helper process that is killed if the test stops before it ended.
struct Helper {
    child: Child,
    what: &'static str,
}

impl Helper {
    fn spawn(cmd: &mut Command, what: &'static str) -> Self {
        let child = cmd
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {what}: {e}"));
        Self { child, what }
    }

    /// Its stdout, line by line, on a channel.
    fn lines(&mut self) -> mpsc::Receiver<String> {
        let out = self.child.stdout.take().expect("piped stdout");
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        rx
    }

    /// Wait for it to end (killing it past `deadline`); its exit code and stderr.
    fn wait(&mut self, deadline: Duration) -> (Option<i32>, String) {
        let status = wait_or_kill(&mut self.child, deadline, self.what);
        let mut err = String::new();
        if let Some(mut e) = self.child.stderr.take() {
            let _ = e.read_to_string(&mut err);
        }
        (status.code(), err)
    }
}

impl Drop for Helper {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The paper scenario with a trajectory row every tick.
fn every_tick_scenario(dir: &Path) -> PathBuf {
    let paper = std::fs::read_to_string(repo_path("orchestrator/scenarios/paper.toml"))
        .expect("paper.toml");
    assert!(paper.contains("record_every = 10 "), "paper.toml changed");
    let path = dir.join("paper-every-tick.toml");
    std::fs::write(
        &path,
        paper.replacen("record_every = 10 ", "record_every = 1 ", 1),
    )
    .expect("scenario");
    path
}

/// The client's run: 2001 ticks.
const DURATION_S: &str = "20";
/// The stalled client's run: 6001 ticks, 10 s of wall time at 6× real time.
const STALLED_DURATION_S: &str = "60";

/// `shoal run SCENARIO --engine ENGINE --pace PACE --live=127.0.0.1:0 --wait-viewer`: the run
/// and the URL it serves.
fn start_live(
    scenario: &Path,
    engine: &str,
    pace: &str,
    duration_s: &str,
    out: &Path,
) -> (Background, String) {
    let run = Background::start(&[
        "run",
        scenario.to_str().expect("path"),
        "--engine",
        engine,
        "--pace",
        pace,
        "--quiet",
        "--no-report",
        "--duration",
        duration_s,
        "--live=127.0.0.1:0",
        "--wait-viewer",
        "--out",
        out.to_str().expect("path"),
    ]);
    // The live line comes after the run's notes (e.g. on the metrics window of a short run).
    let deadline = Instant::now() + Duration::from_secs(30);
    let line = loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match run.next_line(left) {
            Some(l) if l.starts_with("live: ws://") => break l,
            Some(_) => continue,
            None => panic!("shoal printed no live line within 30 s"),
        }
    };
    let url = line
        .strip_prefix("live: ")
        .and_then(|l| l.split_whitespace().next())
        .unwrap_or_else(|| panic!("not the live line: {line}"))
        .to_string();
    assert!(url.starts_with("ws://127.0.0.1:"), "{line}");
    (run, url)
}

/// The rows of vehicle `id` in trajectory.csv: log time (ns) → the row's cells.
fn trajectory_rows(dir: &Path, id: u32) -> BTreeMap<u64, Vec<f64>> {
    let text = std::fs::read_to_string(dir.join("trajectory.csv")).expect("trajectory.csv");
    let mut rows = BTreeMap::new();
    for line in text.lines().skip(1) {
        let cells: Vec<&str> = line.split(',').collect();
        if cells.get(1) != Some(&id.to_string().as_str()) {
            continue;
        }
        let t: f64 = cells[0].parse().expect("t");
        let values: Vec<f64> = cells[2..8]
            .iter()
            .map(|c| c.parse().expect("x..psi"))
            .collect();
        rows.insert((t * 1e9).round() as u64, values);
    }
    rows
}

/// A number the client sent as a decimal string, parsed exactly (Rust's parser rounds
/// correctly; the CSV's numbers are Rust's shortest round-trip form, so equal bits compare equal).
fn exact_number(v: &serde_json::Value) -> f64 {
    v.as_str()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("not a number string: {v}"))
}

/// The zyx quaternion [x, y, z, w] of (φ, θ, ψ), as Foxglove's convention wants it.
fn quaternion_zyx(phi: f64, theta: f64, psi: f64) -> [f64; 4] {
    let (sr, cr) = (phi / 2.0).sin_cos();
    let (sp, cp) = (theta / 2.0).sin_cos();
    let (sy, cy) = (psi / 2.0).sin_cos();
    [
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ]
}

/// The topics a layout references: the leading `/…` of every string that names a topic or a
/// message path into one (`/vehicle/1/state.err_m`).
fn layout_topics(layout: &serde_json::Value, out: &mut BTreeSet<String>) {
    match layout {
        serde_json::Value::String(s) if s.starts_with('/') && s.len() > 1 => {
            let end = s.find(['.', '{', '[']).unwrap_or(s.len());
            out.insert(s[..end].to_string());
        }
        serde_json::Value::Array(a) => a.iter().for_each(|v| layout_topics(v, out)),
        serde_json::Value::Object(o) => {
            for (k, v) in o {
                if k.starts_with('/') {
                    out.insert(k.clone());
                }
                layout_topics(v, out);
            }
        }
        _ => {}
    }
}

/// The topics of a recording, by the Python `mcap` reader.
fn recording_topics(path: &Path) -> BTreeSet<String> {
    let out = Command::new("python3")
        .args([
            "-c",
            "import json, sys\nfrom mcap.reader import make_reader\n\
             s = make_reader(open(sys.argv[1], 'rb')).get_summary()\n\
             print(json.dumps(sorted({c.topic for c in s.channels.values()})))",
        ])
        .arg(path)
        .output()
        .expect("python3");
    assert!(out.status.success(), "{}", describe(&out));
    serde_json::from_slice::<Vec<String>>(&out.stdout)
        .expect("topics")
        .into_iter()
        .collect()
}

fn node_client() -> PathBuf {
    let dir = repo_path("tests/live-client");
    assert!(
        dir.join("node_modules/@foxglove/ws-protocol").is_dir(),
        "the Foxglove client is not installed: run `npm ci --prefix tests/live-client` (the \
         README's test command does)"
    );
    dir.join("client.mjs")
}

#[test]
fn a_foxglove_client_sees_the_channels_and_the_poses_of_trajectory_csv() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let client = node_client();
    let tmp = tempfile::tempdir().expect("temp dir");
    let scenario = every_tick_scenario(tmp.path());
    let dir = tmp.path().join("run");
    // The inline engine at full speed: the live view must work at `--pace max` too (decimated to
    // 30 frames/s of wall time).
    let (run, url) = start_live(&scenario, "inline", "max", DURATION_S, &dir);
    let topic = "/vehicle/1/pose";
    let mut node = Helper::spawn(
        Command::new("node").arg(&client).args([&url, topic, "120"]),
        "the Node client",
    );
    let lines = node.lines();
    let (code, stderr, stdout) = run.wait(Duration::from_secs(180));
    assert_eq!(code, Some(0), "{stderr}\n{stdout}");
    let (code, node_err) = node.wait(Duration::from_secs(60));
    let doc = lines
        .recv_timeout(Duration::from_secs(10))
        .unwrap_or_else(|_| panic!("the client printed nothing: {node_err}"));
    assert_eq!(
        code,
        Some(0),
        "the client closed with the server: {node_err}"
    );
    let doc: serde_json::Value = serde_json::from_str(&doc).expect("client JSON");

    // The advertised channels: every vehicle's pose and state, /tf and /scene, all protobuf.
    let ids: BTreeSet<u32> = std::fs::read_to_string(dir.join("trajectory.csv"))
        .expect("trajectory.csv")
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .nth(1)
                .and_then(|c| c.parse().ok())
                .expect("id")
        })
        .collect();
    assert!(ids.len() > 2 && ids.contains(&0), "{ids:?}");
    let channels = doc["channels"].as_array().expect("channels");
    let advertised: BTreeSet<String> = channels
        .iter()
        .map(|c| c["topic"].as_str().expect("topic").to_string())
        .collect();
    let mut want: BTreeSet<String> = ["/tf", "/scene"].map(String::from).into();
    for id in &ids {
        want.insert(format!("/vehicle/{id}/pose"));
        if *id != 0 {
            want.insert(format!("/vehicle/{id}/state"));
        }
    }
    assert_eq!(advertised, want, "the advertised topics");
    for c in channels {
        assert_eq!(c["encoding"], "protobuf", "{c}");
        assert_eq!(c["schemaEncoding"], "protobuf", "{c}");
    }
    let pose = channels
        .iter()
        .find(|c| c["topic"] == topic)
        .expect("pose channel");
    assert_eq!(pose["schemaName"], "foxglove.PoseInFrame");

    // Every decoded pose is vehicle 1's trajectory row at its tick.
    let rows = trajectory_rows(&dir, 1);
    assert_eq!(rows.len(), 2001, "a row every tick over 20 s");
    let messages = doc["messages"].as_array().expect("messages");
    assert!(!messages.is_empty(), "the client received no pose");
    let mut ticks = BTreeSet::new();
    for m in messages {
        let ns: u64 = m["log_time_ns"].as_str().expect("ns").parse().expect("ns");
        assert_eq!(m["stamp_ns"], m["log_time_ns"], "timestamp = log time: {m}");
        assert_eq!(m["frame_id"], "ned");
        let row = rows
            .get(&ns)
            .unwrap_or_else(|| panic!("no trajectory row at {ns} ns"));
        let p: Vec<f64> = m["position"]
            .as_array()
            .expect("position")
            .iter()
            .map(exact_number)
            .collect();
        assert_eq!(p, row[..3], "position at {ns} ns");
        let q: Vec<f64> = m["orientation"]
            .as_array()
            .expect("orientation")
            .iter()
            .map(exact_number)
            .collect();
        let want_q = quaternion_zyx(row[3], row[4], row[5]);
        for (a, b) in q.iter().zip(want_q) {
            assert!(
                (a - b).abs() < 1e-12,
                "orientation at {ns} ns: {q:?} vs {want_q:?}"
            );
        }
        assert!(ticks.insert(ns), "tick {ns} received twice");
    }
    eprintln!(
        "live client: {} poses of vehicle 1 received of {} ticks, each equal to its trajectory.csv row",
        messages.len(),
        rows.len()
    );

    // The layout names only what the live server advertises and the recording holds.
    let layout: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(repo_path("docs/foxglove/shoal.layout.json")).expect("layout"),
    )
    .expect("layout JSON");
    let mut referenced = BTreeSet::new();
    layout_topics(&layout, &mut referenced);
    assert!(
        referenced.contains("/scene") && referenced.contains("/vehicle/1/state"),
        "{referenced:?}"
    );
    let missing: Vec<_> = referenced.difference(&advertised).collect();
    assert!(
        missing.is_empty(),
        "layout topics not advertised live: {missing:?}"
    );
    let recorded = recording_topics(&dir.join("trajectory.mcap"));
    let missing: Vec<_> = referenced.difference(&recorded).collect();
    assert!(
        missing.is_empty(),
        "layout topics not in the recording: {missing:?}"
    );
}

fn sha256_of(path: &Path) -> String {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

#[test]
fn a_stalled_viewer_leaves_the_trace_unchanged_and_the_run_finishes() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().expect("temp dir");
    let scenario = every_tick_scenario(tmp.path());

    // The same run without a viewer.
    let plain = tmp.path().join("plain");
    let out = shoal(
        &[
            "run",
            scenario.to_str().expect("path"),
            "--engine",
            "inline",
            "--quiet",
            "--no-report",
            "--duration",
            STALLED_DURATION_S,
            "--out",
            plain.to_str().expect("path"),
        ],
        Duration::from_secs(180),
    );
    assert!(out.status.success(), "{}", describe(&out));

    let live = tmp.path().join("live");
    // The process engine (the default one) at 6× real time: 10 s of wall time, ~300 frames of 13
    // messages, well past what the client's queue (1024 messages) and the sockets hold, so the
    // server must drop. Its trace is the inline engine's (tests/tests/golden.rs).
    let (run, url) = start_live(&scenario, "processes", "6x", STALLED_DURATION_S, &live);
    let addr = url.trim_start_matches("ws://");
    let (host, port) = addr.rsplit_once(':').expect("host:port");
    let mut client = Helper::spawn(
        Command::new("python3")
            .arg(repo_path("tests/tests/stalled_client.py"))
            .args([host, port]),
        "the stalled client",
    );
    let lines = client.lines();
    let subscribed = lines
        .recv_timeout(Duration::from_secs(60))
        .unwrap_or_else(|_| panic!("the stalled client did not subscribe"));
    assert!(subscribed.starts_with("subscribed "), "{subscribed}");
    let run_id = run.run_id.clone();
    let (code, stderr, stdout) = run.wait(Duration::from_secs(180));
    assert_eq!(
        code,
        Some(0),
        "the run finishes with a stalled viewer: {stderr}\n{stdout}"
    );
    assert!(
        run_children(&run_id).is_empty(),
        "children of {run_id} left"
    );
    assert!(
        shm_entries(&run_id).is_empty(),
        "/dev/shm entries of {run_id} left"
    );
    // Only now does the client read again.
    drop(client.child.stdin.take().map(|mut s| s.flush()));
    let received = lines
        .recv_timeout(Duration::from_secs(60))
        .unwrap_or_default();
    let (code, err) = client.wait(Duration::from_secs(60));
    assert_eq!(code, Some(0), "stalled client: {err}");

    let (a, b) = (metrics(&plain), metrics(&live));
    assert_eq!(a["trace_digest"], b["trace_digest"], "trace_digest");
    assert_eq!(a["channel_digest"], b["channel_digest"], "channel_digest");
    assert_eq!(b["complete"], true);
    assert_eq!(
        sha256_of(&plain.join("trajectory.csv")),
        sha256_of(&live.join("trajectory.csv")),
        "trajectory.csv"
    );
    // What reached the client, beside what was shown to it (a frame is a message on each of the
    // channels it subscribed to). Reported, not asserted: in 10 s a stalled loopback client's
    // kernel buffers (up to `tcp_wmem`'s 4 MiB on the server's side) and its queue of 1024
    // messages can hold every frame; past them the SDK's bounded queue drops the oldest.
    let count = |line: &str, prefix: &str| -> u64 {
        line.strip_prefix(prefix)
            .and_then(|n| n.trim().parse().ok())
            .unwrap_or_else(|| panic!("not `{prefix}N`: {line}"))
    };
    let channels = count(&subscribed, "subscribed ");
    let received = count(&received, "received ");
    let shown: u64 = stdout
        .lines()
        .find_map(|l| l.strip_prefix("live: ")?.strip_suffix(" frames shown"))
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no `live: N frames shown` line: {stdout}"));
    assert!(shown > 0, "the live view showed no frame");
    eprintln!(
        "stalled client ({channels} channels): the run showed {shown} frames ({} messages); \
         {received} reached the client after the run",
        shown * channels
    );
}

/// `shoal bench live --quick --json`: one document with the run without a viewer and the run
/// with a stalled one, the same trace in both, the ratio of their speeds reported (printed here,
/// never asserted: the machine is shared).
#[test]
fn the_live_bench_reports_the_speed_with_a_stalled_viewer() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let out = shoal(
        &["bench", "live", "--quick", "--json"],
        Duration::from_secs(300),
    );
    assert!(out.status.success(), "{}", describe(&out));
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("stdout is not ONE JSON document: {e}\n{}", describe(&out)));
    assert_eq!(doc["bench"], "live");
    let rows = doc["results"].as_array().expect("results");
    let row = |viewer: &str| {
        rows.iter()
            .find(|r| r["engine"] == "inline" && r["viewer"] == viewer)
            .unwrap_or_else(|| panic!("no inline {viewer} row: {doc}"))
    };
    let (none, stalled) = (row("none"), row("stalled"));
    for r in [none, stalled] {
        assert_eq!(r["same_trace"], true, "{r}");
        assert!(r["ticks_per_s"].as_f64().is_some_and(|v| v > 0.0), "{r}");
    }
    assert_eq!(none["trace_digest"], stalled["trace_digest"]);
    assert_eq!(none["frames_shown"], 0, "{none}");
    assert!(
        stalled["frames_shown"].as_u64().is_some_and(|n| n > 0),
        "{stalled}"
    );
    assert!(
        stalled["viewer_channels"].as_u64().is_some_and(|n| n > 2),
        "the viewer subscribed to the channels: {stalled}"
    );
    let ratio = stalled["ratio_to_none"].as_f64().expect("ratio");
    assert!(ratio.is_finite() && ratio > 0.0, "{stalled}");
    let check = doc["checks"]
        .as_array()
        .expect("checks")
        .iter()
        .find(|c| {
            c["name"]
                .as_str()
                .is_some_and(|n| n.contains("stalled viewer / without"))
        })
        .unwrap_or_else(|| panic!("no speed check: {doc}"));
    assert_eq!(check["limit"], 0.9);
    eprintln!(
        "bench live --quick: {:.0} ticks/s with a stalled viewer, {:.0} without: {ratio:.3} (goal ≥ 0.9)",
        stalled["ticks_per_s"], none["ticks_per_s"]
    );
}
