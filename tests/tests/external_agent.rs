//! External agents (docs/protocol.md §6): a vehicle the run does not start an agent for, driven
//! by whoever joins for it. The built-in agent joined by hand (`shoal agent --join`) gives the
//! all-internal run's trace, channel digest and events byte for byte: the join reply carries
//! everything an agent is built from. And the ways it can go wrong each end in one clear line:
//! nobody joins, the agent dies, it stops answering, it speaks another protocol version, it asks
//! for a vehicle that is not external.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use shoal_tests::{eventually, external_run, metrics, send_signal, shoal, shoal_bin, wait_or_kill};

fn digests(dir: &Path) -> (String, String) {
    let m = metrics(dir);
    (
        m["trace_digest"].as_str().unwrap_or_default().to_string(),
        m["channel_digest"].as_str().unwrap_or_default().to_string(),
    )
}

/// `shoal agent --join RUN --vehicle NAME [extra]`, its output piped.
fn join(run_id: &str, vehicle: &str, extra: &[&str]) -> Child {
    Command::new(shoal_bin())
        .args(["agent", "--join", run_id, "--vehicle", vehicle])
        .args(extra)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("shoal agent --join")
}

fn stderr_of(child: Child) -> (Option<i32>, String) {
    let out = child.wait_with_output().expect("agent output");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Until the run's recorder has passed `tick` (`shoal ps --json`).
fn wait_for_tick(run_id: &str, tick: u64) {
    let past = || {
        let ps = shoal(&["ps", "--json"], Duration::from_secs(10));
        let doc: serde_json::Value = serde_json::from_slice(&ps.stdout).unwrap_or_default();
        doc["runs"].as_array().is_some_and(|runs| {
            runs.iter()
                .any(|r| r["run_id"] == run_id && r["tick"].as_u64().is_some_and(|t| t > tick))
        })
    };
    assert!(
        eventually(Duration::from_secs(60), past),
        "{run_id} never passed tick {tick}"
    );
}

#[test]
fn usv_2_driven_by_shoal_agent_join_gives_the_internal_runs_digests_and_events() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (inside, outside) = (tmp.path().join("inside"), tmp.path().join("outside"));
    let common = ["run", "--duration", "20", "--no-report", "--quiet", "--out"];
    let out = shoal(
        &[&common[..], &[inside.to_str().expect("utf-8")]].concat(),
        Duration::from_secs(120),
    );
    assert!(out.status.success(), "{}", shoal_tests::describe(&out));

    let run = external_run(&outside, "USV 2", &["--duration", "20"]);
    let attach = run.next_line(Duration::from_secs(10)).unwrap_or_default();
    let expected = format!("shoal agent --join {} --vehicle \"USV 2\"", run.run_id);
    assert!(attach.contains(&expected), "attach line: {attach}");
    // `shoal ps --json` marks it external. The attach line comes before the run registers (a
    // joiner waits for that, roles::join_main): on a busy machine ps may not list it yet.
    let mut entry = None;
    let listed = eventually(Duration::from_secs(10), || {
        let ps = shoal(&["ps", "--json"], Duration::from_secs(10));
        let doc: serde_json::Value = serde_json::from_slice(&ps.stdout).unwrap_or_default();
        entry = doc["runs"]
            .as_array()
            .and_then(|runs| runs.iter().find(|r| r["run_id"] == run.run_id.as_str()))
            .cloned();
        entry.is_some()
    });
    assert!(listed, "the run {} in ps --json", run.run_id);
    let entry = entry.expect("listed");
    let externals: Vec<&str> = entry["vehicles"]
        .as_array()
        .map(|v| {
            v.iter()
                .filter(|x| x["external"] == true)
                .filter_map(|x| x["name"].as_str())
                .collect()
        })
        .unwrap_or_default();
    assert_eq!(externals, ["USV 2"]);

    let mut agent = join(&run.run_id, "USV 2", &[]);
    let agent_status = wait_or_kill(&mut agent, Duration::from_secs(120), "shoal agent --join");
    let (code, err, _) = run.wait(Duration::from_secs(120));
    assert_eq!(code, Some(0), "{err}");
    assert!(
        agent_status.success(),
        "the joined agent exited {agent_status}"
    );
    assert!(err.contains("USV 2: an agent joined (pid"), "{err}");

    assert_eq!(digests(&outside), digests(&inside));
    let events = |d: &Path| std::fs::read(d.join("events.csv")).expect("events.csv");
    assert!(
        events(&outside) == events(&inside),
        "events.csv differs between the external and the internal run"
    );
}

#[test]
fn nobody_joining_ends_the_start_up_with_exit_3_after_the_join_timeout() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let run = external_run(
        &tmp.path().join("r"),
        "AUV 4",
        &["--duration", "5", "--join-timeout", "2"],
    );
    let started = std::time::Instant::now();
    let (code, err, _) = run.wait(Duration::from_secs(60));
    assert_eq!(code, Some(3), "{err}");
    assert!(
        started.elapsed() >= Duration::from_secs(2),
        "ended before its timeout"
    );
    assert!(
        err.contains("no agent joined for AUV 4 within 2 s (start one with: shoal agent --join"),
        "{err}"
    );
}

#[test]
fn an_external_agent_killed_mid_run_ends_the_run_with_exit_3_naming_it() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let run = external_run(
        &tmp.path().join("r"),
        "USV 2",
        &["--duration", "60", "--pace", "5x"],
    );
    let agent = join(&run.run_id, "USV 2", &[]);
    wait_for_tick(&run.run_id, 200);
    send_signal(agent.id(), "KILL");
    let (code, err, _) = run.wait(Duration::from_secs(60));
    let _ = stderr_of(agent);
    assert_eq!(code, Some(3), "{err}");
    assert!(
        err.contains("the external agent of USV 2 (pid") && err.contains("its process ended"),
        "{err}"
    );
    let m = metrics(&tmp.path().join("r"));
    assert_eq!(m["complete"], false);
}

#[test]
fn an_external_agent_that_stops_answering_is_declared_gone_after_its_tick_timeout() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let run = external_run(
        &tmp.path().join("r"),
        "AUV 3",
        &[
            "--duration",
            "60",
            "--pace",
            "5x",
            "--external-timeout",
            "2",
        ],
    );
    let agent = join(&run.run_id, "AUV 3", &[]);
    wait_for_tick(&run.run_id, 200);
    send_signal(agent.id(), "STOP");
    let (code, err, _) = run.wait(Duration::from_secs(60));
    send_signal(agent.id(), "CONT");
    let (agent_code, _) = stderr_of(agent);
    assert_eq!(code, Some(3), "{err}");
    assert!(
        err.contains("the external agent of AUV 3 (pid")
            && err.contains("has not answered for")
            && err.contains("its tick timeout is 2.0 s"),
        "{err}"
    );
    // Continued after the run ended, the agent finds its join gone and leaves.
    assert!(agent_code.is_some(), "the agent did not exit");
}

#[test]
fn a_join_in_another_protocol_version_or_for_a_vehicle_not_external_is_refused_on_both_sides() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path().join("r");
    let run = external_run(&dir, "USV 2", &["--duration", "5"]);
    let (code, err) = stderr_of(join(&run.run_id, "USV 2", &["--protocol-version", "2"]));
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("protocol version 2 is not this run's: it speaks version 1"),
        "{err}"
    );
    let (code, err) = stderr_of(join(&run.run_id, "USV 1", &[]));
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("USV 1 is not driven from outside"), "{err}");
    let (code, err) = stderr_of(join(&run.run_id, "USV 9", &[]));
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("no vehicle \"USV 9\" in this run"), "{err}");
    // The run still takes the right agent, and finishes.
    let mut agent = join(&run.run_id, "USV 2", &[]);
    let (code, err, _) = run.wait(Duration::from_secs(120));
    let _ = wait_or_kill(&mut agent, Duration::from_secs(30), "shoal agent --join");
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.contains("refused a join from pid")
            && err.contains("protocol version 2 is not this run's"),
        "the run does not say it refused: {err}"
    );
}

#[test]
fn external_agents_are_refused_where_they_cannot_work() {
    let out = shoal(
        &["run", "--engine", "inline", "--external", "USV 2"],
        Duration::from_secs(30),
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("external vehicles need the process engine"),
        "{}",
        shoal_tests::describe(&out)
    );
    let out = shoal(&["run", "--external", "USV 7"], Duration::from_secs(30));
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("--external \"USV 7\": no such vehicle"),
        "{}",
        shoal_tests::describe(&out)
    );
    let swarm8 = shoal_tests::repo_path("scenarios/swarm8-consensus-circle.toml");
    let out = shoal(
        &[
            "run",
            swarm8.to_str().expect("utf-8"),
            "--external",
            "AUV 7",
        ],
        Duration::from_secs(30),
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains(
            "AUV 7 is driven from outside, but fault #2 (agent_crash) crashes or restarts its agent"
        ),
        "{}",
        shoal_tests::describe(&out)
    );
    let out = shoal(
        &["agent", "--join", "00000000", "--vehicle", "USV 2"],
        Duration::from_secs(30),
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("no running simulation has the id"),
        "{}",
        shoal_tests::describe(&out)
    );
}
