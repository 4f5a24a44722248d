//! The process engine end to end: one process per role, supervision of dead children and
//! signals, clean-up, concurrent runs, scripted agent crashes. Bit-identical traces against the
//! inline engine on every scenario are `golden.rs`.

use std::path::Path;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use shoal_tests::{
    Background, describe, eventually, metrics, run_children, send_signal, shm_entries, shoal,
};

/// These tests start a dozen processes each; on two cores they take turns.
static HEAVY: Mutex<()> = Mutex::new(());

fn lock() -> std::sync::MutexGuard<'static, ()> {
    HEAVY.lock().unwrap_or_else(|p| p.into_inner())
}

/// The run's (trace_digest, channel_digest).
fn digest(dir: &Path, scenario: Option<&str>, engine: &str, extra: &[&str]) -> (String, String) {
    let mut args = vec!["run"];
    if let Some(s) = scenario {
        args.push(s);
    }
    let out_s = dir.to_str().expect("path");
    args.extend_from_slice(&["--engine", engine, "--quiet", "--out", out_s]);
    args.extend_from_slice(extra);
    let out = shoal(&args, Duration::from_secs(180));
    assert!(out.status.success(), "{}", describe(&out));
    digests(dir)
}

fn digests(dir: &Path) -> (String, String) {
    let m = metrics(dir);
    let of = |k: &str| {
        m[k].as_str()
            .unwrap_or_else(|| panic!("{k} in {m}"))
            .to_string()
    };
    (of("trace_digest"), of("channel_digest"))
}

#[test]
fn one_process_per_role_and_sigint_cleans_up() {
    let _g = lock();
    let tmp = tempfile::tempdir().expect("temp dir");
    let out = tmp.path().join("run");
    let run = Background::start(&[
        "run",
        "--pace",
        "5x",
        "--quiet",
        "--out",
        out.to_str().expect("path"),
    ]);
    let id = run.run_id.clone();
    // plant + channel + the leader's and five followers' agents.
    assert!(
        eventually(Duration::from_secs(10), || run_children(&id).len() == 8),
        "expected 8 children, saw {:?}",
        run_children(&id)
    );
    let roles: Vec<String> = run_children(&id)
        .iter()
        .map(|(_, argv)| argv.get(1).cloned().unwrap_or_default())
        .collect();
    assert_eq!(
        roles.iter().filter(|r| *r == "agent").count(),
        6,
        "{roles:?}"
    );
    assert!(
        roles.contains(&"plant".into()) && roles.contains(&"channel".into()),
        "{roles:?}"
    );
    std::thread::sleep(Duration::from_millis(500));
    run.signal(2);
    let t0 = Instant::now();
    let (code, stderr, _) = run.wait(Duration::from_secs(5));
    assert_eq!(code, Some(130), "SIGINT exits 130: {stderr}");
    assert!(
        t0.elapsed() < Duration::from_secs(2),
        "took {:?}",
        t0.elapsed()
    );
    assert!(
        run_children(&id).is_empty(),
        "children left: {:?}",
        run_children(&id)
    );
    assert!(
        shm_entries(&id).is_empty(),
        "left in /dev/shm: {:?}",
        shm_entries(&id)
    );
    let traj = std::fs::read_to_string(out.join("trajectory.csv")).expect("partial recording");
    assert!(
        traj.lines().count() > 6,
        "the recording up to the interrupt is there"
    );
}

#[test]
fn sigterm_exits_143_and_cleans_up() {
    let _g = lock();
    let tmp = tempfile::tempdir().expect("temp dir");
    let run = Background::start(&[
        "run",
        "--pace",
        "5x",
        "--quiet",
        "--out",
        tmp.path().join("r").to_str().expect("path"),
    ]);
    let id = run.run_id.clone();
    assert!(eventually(Duration::from_secs(10), || run_children(&id)
        .len()
        == 8));
    run.signal(15);
    let (code, stderr, _) = run.wait(Duration::from_secs(5));
    assert_eq!(code, Some(143), "{stderr}");
    assert!(run_children(&id).is_empty() && shm_entries(&id).is_empty());
}

/// The pid of run `id`'s child of `role` (and agent id, for an agent).
fn child_pid(id: &str, role: &str, agent_id: Option<&str>) -> u32 {
    run_children(id)
        .into_iter()
        .find(|(_, argv)| {
            argv.get(1).map(String::as_str) == Some(role)
                && agent_id.is_none_or(|a| argv.windows(2).any(|w| w[0] == "--id" && w[1] == a))
        })
        .unwrap_or_else(|| panic!("no {role} process"))
        .0
}

/// What a test does to one child of a running simulation.
#[derive(Clone, Copy)]
enum Harm {
    /// `kill -9`: the supervisor reaps it.
    Kill,
    /// `kill -STOP`: alive but frozen; the supervisor's stall judgement must name it.
    Stop,
    /// The agent's mute test hook: it keeps running but publishes nothing from tick 1500 on.
    Mute,
}

/// Harm one child of a running simulation (`role`, and the agent id for an agent) and check the
/// orchestrator's reaction: exit 3, one error line naming that process and how, every child
/// reaped, nothing left in /dev/shm, the recording complete up to the last tick.
fn harm_child(role: &str, agent_id: Option<&str>, harm: Harm, expect_in_error: &str) {
    let tmp = tempfile::tempdir().expect("temp dir");
    let out = tmp.path().join("run");
    let args = [
        "run",
        "--pace",
        "5x",
        "--quiet",
        "--out",
        out.to_str().expect("path"),
    ];
    let mute = format!("{}:1500", agent_id.unwrap_or("0"));
    let run = match harm {
        Harm::Mute => Background::start_with_env(&args, &[("SHOAL_TEST_MUTE_AGENT", &mute)]),
        _ => Background::start(&args),
    };
    let id = run.run_id.clone();
    assert!(
        eventually(Duration::from_secs(10), || run_children(&id).len() == 8),
        "{:?}",
        run_children(&id)
    );
    std::thread::sleep(Duration::from_millis(700));
    let victim = child_pid(&id, role, agent_id);
    match harm {
        Harm::Kill => send_signal(victim, "9"),
        Harm::Stop => send_signal(victim, "STOP"),
        Harm::Mute => {}
    }
    let t0 = Instant::now();
    let (code, stderr, _) = run.wait(Duration::from_secs(30));
    let took = t0.elapsed();
    assert_eq!(
        code,
        Some(3),
        "a dead or hung child is a runtime failure: {stderr}"
    );
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 1, "one line: {stderr}");
    assert!(
        lines[0].starts_with("error: ")
            && lines[0].contains(expect_in_error)
            && lines[0].contains(&format!("(pid {victim})")),
        "{stderr}"
    );
    match harm {
        Harm::Kill => {
            assert!(lines[0].contains("SIGKILL"), "{stderr}");
            // Reaping every 2 ms, 300 ms of shut-down grace: 2 s is the promise, with room.
            assert!(took < Duration::from_secs(2), "exit took {took:?}");
        }
        Harm::Stop | Harm::Mute => {
            let how = match harm {
                Harm::Stop => "is stopped",
                _ => "publishes nothing",
            };
            assert!(lines[0].contains(how), "{stderr}");
            // 1.5 s without a tick, two looks 0.3 s apart, 0.3 s of shut-down grace that a
            // stopped child ignores: 2.1 s, and 3 s of slack for a loaded machine. (The mute
            // hook starts its silence at tick 1500, 3 s into the run, so it is timed from there.)
            let bound = match harm {
                Harm::Mute => Duration::from_secs(9),
                _ => Duration::from_secs(5),
            };
            assert!(took < bound, "exit took {took:?}");
        }
    }
    assert!(
        run_children(&id).is_empty(),
        "children left: {:?}",
        run_children(&id)
    );
    assert!(
        shm_entries(&id).is_empty(),
        "left in /dev/shm: {:?}",
        shm_entries(&id)
    );
    let traj = std::fs::read_to_string(out.join("trajectory.csv")).expect("partial trajectory.csv");
    let rows = traj.lines().count();
    assert!(
        rows > 6 && rows % 6 == 1,
        "complete ticks only: {rows} lines"
    );
}

#[test]
fn sigkill_of_the_plant_ends_the_run_cleanly() {
    let _g = lock();
    harm_child("plant", None, Harm::Kill, "plant");
}

#[test]
fn sigkill_of_the_channel_ends_the_run_cleanly() {
    let _g = lock();
    harm_child("channel", None, Harm::Kill, "channel");
}

#[test]
fn sigkill_of_an_agent_ends_the_run_cleanly() {
    let _g = lock();
    harm_child("agent", Some("3"), Harm::Kill, "agent 3 (AUV 3)");
}

// A stopped process is named, not the first of its peers to give up waiting for it.
#[test]
fn sigstop_of_the_plant_names_the_plant() {
    let _g = lock();
    harm_child("plant", None, Harm::Stop, "the plant process");
}

#[test]
fn sigstop_of_the_channel_names_the_channel() {
    let _g = lock();
    harm_child("channel", None, Harm::Stop, "the channel process");
}

#[test]
fn sigstop_of_an_agent_names_that_agent() {
    let _g = lock();
    harm_child(
        "agent",
        Some("2"),
        Harm::Stop,
        "the agent 2 (USV 2) process",
    );
}

#[test]
fn an_agent_that_runs_but_publishes_nothing_is_named() {
    let _g = lock();
    harm_child(
        "agent",
        Some("4"),
        Harm::Mute,
        "the agent 4 (AUV 4) process",
    );
}

/// A line formation of `n` followers behind the leader, 10 abreast, USVs and AUVs alternating
/// (the layout `shoal bench lockstep` generates), `duration_s` long.
fn line_swarm(n: usize, duration_s: f64) -> String {
    let mut s = format!(
        "name = \"line-{n}\"\nseed = 1\ndt_s = 0.01\nduration_s = {duration_s:?}\n\n\
         [metrics]\nwindow_s = [0.0, {duration_s:?}]\n\n\
         [trigger]\nkind = \"dynamic\"\nhold = \"formation\"\n\n\
         [control]\nreference = \"leader\"\n\n"
    );
    for id in 1..=n {
        let (row, col) = ((id - 1) / 10, (id - 1) % 10);
        let (kind, model, z) = if id % 2 == 0 {
            ("auv", "remus100", 15.0)
        } else {
            ("usv", "otter", 0.0)
        };
        let (x, y) = (-40.0 * (row as f64 + 1.0), 25.0 * (col as f64 - 4.5));
        s.push_str(&format!(
            "[[vehicle]]\nid = {id}\nname = \"{} {id}\"\nkind = \"{kind}\"\nmodel = \"{model}\"\n\
             offset_ned_m = [{x:?}, {y:?}, {z:?}]\nspread_m = 5.0\n\n",
            kind.to_uppercase()
        ));
    }
    s
}

// 150 followers are 154 processes: before every child stayed until the orchestrator released
// it, the agents that exited first took their last samples with them and the run failed at
// its last tick.
#[test]
fn a_150_follower_swarm_runs_to_its_end_equal_to_the_inline_engine() {
    let _g = lock();
    let tmp = tempfile::tempdir().expect("temp dir");
    let scenario = tmp.path().join("line-150.toml");
    std::fs::write(&scenario, line_swarm(150, 3.0)).expect("write the scenario");
    let file = scenario.to_str().expect("path");
    let inline = digest(&tmp.path().join("inline"), Some(file), "inline", &[]);
    let processes = digest(&tmp.path().join("processes"), Some(file), "processes", &[]);
    assert_eq!(processes, inline, "trace and channel digests");
    let m = metrics(&tmp.path().join("processes"));
    assert_eq!(m["complete"], true, "{m}");
    assert_eq!(m["ticks"], 300, "{m}");
}

// In an open-loop run nobody waits for the channel's deliveries, so only the grant window holds
// the agents back: a channel paused for 0.5 s at 50× (2 500 ticks) falls a whole window (1 000
// ticks) behind. With a sample buffer shorter than the window the leader's samples were
// dropped and the run deadlocked; now the channel catches up and the trace is the inline one.
#[test]
fn a_channel_that_falls_a_window_behind_loses_no_sample() {
    let _g = lock();
    let tmp = tempfile::tempdir().expect("temp dir");
    let scenario = shoal_tests::repo_path("scenarios/open-loop-manoeuvre.toml");
    let file = scenario.to_str().expect("path");
    let inline = digest(&tmp.path().join("inline"), Some(file), "inline", &[]);
    let out = tmp.path().join("processes");
    let run = Background::start(&[
        "run",
        file,
        "--pace",
        "50x",
        "--quiet",
        "--no-report",
        "--out",
        out.to_str().expect("path"),
    ]);
    let id = run.run_id.clone();
    assert!(
        eventually(Duration::from_secs(10), || run_children(&id).len() == 6),
        "{:?}",
        run_children(&id)
    );
    let channel = child_pid(&id, "channel", None);
    let signal = |sig: &str| send_signal(channel, sig);
    std::thread::sleep(Duration::from_millis(300));
    signal("STOP");
    // Shorter than the 1.5 s after which a stopped process is judged hung.
    std::thread::sleep(Duration::from_millis(500));
    signal("CONT");
    let (code, stderr, _) = run.wait(Duration::from_secs(120));
    assert_eq!(code, Some(0), "{stderr}");
    assert_eq!(digests(&out), inline, "trace and channel digests");
}

#[test]
fn three_runs_at_once_each_equal_their_inline_run() {
    let _g = lock();
    let tmp = tempfile::tempdir().expect("temp dir");
    let seeds = ["11", "12", "13"];
    let runs: Vec<Background> = seeds
        .iter()
        .map(|s| {
            let dir = tmp.path().join(format!("p{s}"));
            Background::start(&[
                "run",
                "--quiet",
                "--duration",
                "300",
                "--seed",
                s,
                "--out",
                dir.to_str().expect("path"),
            ])
        })
        .collect();
    for r in runs {
        let id = r.run_id.clone();
        let (code, stderr, _) = r.wait(Duration::from_secs(120));
        assert_eq!(code, Some(0), "{stderr}");
        assert!(shm_entries(&id).is_empty());
    }
    for s in seeds {
        let inline = digest(
            &tmp.path().join(format!("i{s}")),
            None,
            "inline",
            &["--duration", "300", "--seed", s],
        );
        let procs = digests(&tmp.path().join(format!("p{s}")));
        assert_eq!(inline, procs, "seed {s}: (trace_digest, channel_digest)");
    }
}

#[test]
fn scripted_agent_crash_and_restart_rejoin_the_formation() {
    let _g = lock();
    let tmp = tempfile::tempdir().expect("temp dir");
    let faults = tmp.path().join("crash.toml");
    std::fs::write(
        &faults,
        "[[fault]]\nat_s = 100.0\ntarget = \"USV 1\"\nkind = \"agent_crash\"\n\n\
         [[fault]]\nat_s = 110.0\ntarget = \"USV 1\"\nkind = \"agent_restart\"\n",
    )
    .expect("write faults");
    let f = faults.to_str().expect("path");
    let procs = digest(
        &tmp.path().join("p"),
        None,
        "processes",
        &["--duration", "250", "--faults", f],
    );
    let inline = digest(
        &tmp.path().join("i"),
        None,
        "inline",
        &["--duration", "250", "--faults", f],
    );
    assert_eq!(
        procs, inline,
        "the crash and restart happen at the same ticks in both engines"
    );
    let m = metrics(&tmp.path().join("p"));
    let crash = m["faults"]
        .as_array()
        .and_then(|f| f.iter().find(|x| x["kind"] == "agent_crash"))
        .expect("crash fault");
    assert_eq!(crash["target"], 1);
    // Drifting on τ = 0 for 10 s, then back in its slot.
    assert!(
        crash["peak_error_m"].as_f64().expect("peak") > 1.0,
        "{crash}"
    );
    let usv1 = m["followers"]
        .as_array()
        .and_then(|f| f.iter().find(|x| x["id"] == 1))
        .expect("USV 1");
    assert_eq!(usv1["crashed_at_s"], 100.0);
    let traj =
        std::fs::read_to_string(tmp.path().join("p").join("trajectory.csv")).expect("trajectory");
    let last_err: f64 = traj
        .lines()
        .filter(|l| l.split(',').nth(1) == Some("1"))
        .filter_map(|l| l.split(',').nth(26).and_then(|c| c.parse().ok()))
        .next_back()
        .expect("USV 1 rows");
    assert!(
        last_err < 0.05,
        "USV 1 is back in its slot at the end: error {last_err} m"
    );
    let events = std::fs::read_to_string(tmp.path().join("p").join("events.csv")).expect("events");
    assert!(
        events
            .lines()
            .any(|l| l.contains("fault_start") && l.contains("agent_crash"))
    );
    assert!(
        events
            .lines()
            .any(|l| l.contains("fault_start") && l.contains("agent_restart"))
    );
}

#[test]
fn a_role_started_by_hand_exits_2_within_a_second() {
    let t0 = Instant::now();
    let out = shoal(&["plant", "--run", "deadbeef"], Duration::from_secs(5));
    assert_eq!(out.status.code(), Some(2), "{}", describe(&out));
    // Its start-up wait has a 1 s deadline; the bound adds 3 s of slack for a loaded machine
    // (this test runs beside the heavy ones) and still tells "a second" from "forever".
    assert!(
        t0.elapsed() < Duration::from_secs(4),
        "took {:?}",
        t0.elapsed()
    );
    assert!(String::from_utf8_lossy(&out.stderr).starts_with("error: "));
}
