//! Every fault kind of docs/faults.md, seen in the recording of a run (inline engine for speed),
//! and all of them in one script run by both engines, which must agree on both digests and on
//! every byte of the recording.

use std::path::{Path, PathBuf};
use std::time::Duration;

use shoal_tests::{Background, describe, eventually, metrics, run_children, shm_entries, shoal};

struct Run {
    dir: PathBuf,
    _tmp: tempfile::TempDir,
}

/// The paper scenario for `duration` s with `faults` merged (and `scenario_extra` TOML patched in
/// front of it, e.g. a topology override).
fn run_with(faults: &str, duration: &str, extra: &[&str]) -> Run {
    let tmp = tempfile::tempdir().expect("temp dir");
    let f = tmp.path().join("faults.toml");
    std::fs::write(&f, faults).expect("write faults");
    let dir = tmp.path().join("run");
    let mut args = vec![
        "run",
        "--engine",
        "inline",
        "--quiet",
        "--duration",
        duration,
        "--faults",
        f.to_str().expect("path"),
        "--out",
        dir.to_str().expect("path"),
    ];
    args.extend_from_slice(extra);
    let out = shoal(&args, Duration::from_secs(120));
    assert!(out.status.success(), "{}", describe(&out));
    Run { dir, _tmp: tmp }
}

/// (t, cells) of one node's trajectory rows.
fn rows(dir: &Path, id: u32) -> Vec<(f64, Vec<String>)> {
    let text = std::fs::read_to_string(dir.join("trajectory.csv")).expect("trajectory");
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect::<Vec<_>>())
        .filter(|c| c[1] == id.to_string())
        .map(|c| (c[0].parse().expect("t"), c))
        .collect()
}

fn num(c: &[String], i: usize) -> f64 {
    c[i].parse()
        .unwrap_or_else(|_| panic!("column {i}: {:?}", c[i]))
}

/// events.csv rows as maps of the named columns.
fn events(dir: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(dir.join("events.csv")).expect("events");
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

const TAU_X: usize = 14;
const TAU_N: usize = 19;
const ACT_X: usize = 20;
const ACT_N: usize = 25;

#[test]
fn stuck_channel_outputs_its_value() {
    let r = run_with(
        "[[fault]]\nat_s = 20.0\nuntil_s = 40.0\ntarget = \"USV 1\"\nkind = \"stuck\"\nchannel = \"yaw\"\nvalue = 12.5\n",
        "60",
        &[],
    );
    let rows = rows(&r.dir, 1);
    let inside: Vec<_> = rows
        .iter()
        .filter(|(t, _)| (20.0..40.0).contains(t))
        .collect();
    assert!(inside.len() > 100);
    for (t, c) in &inside {
        assert_eq!(num(c, ACT_N), 12.5, "t = {t}");
    }
    // Outside the window the yaw thruster follows its command again.
    assert!(
        rows.iter()
            .filter(|(t, _)| *t > 40.0)
            .all(|(_, c)| num(c, ACT_N) == num(c, TAU_N))
    );
}

#[test]
fn effectiveness_bias_ramp_and_intermittent_follow_their_schedules() {
    let faults = "\
[[fault]]\nat_s = 10.0\nuntil_s = 30.0\ntarget = \"USV 1\"\nkind = \"effectiveness\"\nchannel = \"surge\"\nvalue = 0.6\n\n\
[[fault]]\nat_s = 10.0\nuntil_s = 30.0\ntarget = \"USV 2\"\nkind = \"bias\"\nchannel = \"yaw\"\nvalue = 7.0\n\n\
[[fault]]\nat_s = 10.0\nuntil_s = 30.0\ntarget = \"AUV 3\"\nkind = \"ramp\"\nof = \"effectiveness\"\nchannel = \"surge\"\nvalue = 0.5\n\n\
[[fault]]\nat_s = 10.0\nuntil_s = 30.0\ntarget = \"AUV 5\"\nkind = \"intermittent\"\nof = \"effectiveness\"\nchannel = \"surge\"\nvalue = 0.3\nduty = 0.5\nperiod_s = 2.0\n";
    let r = run_with(faults, "45", &[]);
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * (1.0 + b.abs());
    for (t, c) in rows(&r.dir, 1) {
        let expect = if (10.0..30.0).contains(&t) {
            0.6 * num(&c, TAU_X)
        } else {
            num(&c, TAU_X)
        };
        assert!(close(num(&c, ACT_X), expect), "effectiveness at t = {t}");
    }
    for (t, c) in rows(&r.dir, 2) {
        let expect = num(&c, TAU_N) + if (10.0..30.0).contains(&t) { 7.0 } else { 0.0 };
        assert!(close(num(&c, ACT_N), expect), "bias at t = {t}");
    }
    for (t, c) in rows(&r.dir, 3) {
        // From 1 at 10 s linearly to 0.5 at 30 s, then held.
        let lambda = if t < 10.0 {
            1.0
        } else if t < 30.0 {
            1.0 - 0.5 * (t - 10.0) / 20.0
        } else {
            0.5
        };
        let got = num(&c, ACT_X);
        let want = lambda * num(&c, TAU_X);
        assert!(
            (got - want).abs() <= 1e-6 * (1.0 + want.abs()),
            "ramp at t = {t}: {got} vs {want}"
        );
    }
    let mut on = 0;
    let mut off = 0;
    for (t, c) in rows(&r.dir, 5) {
        let tau = num(&c, TAU_X);
        let in_window = (10.0..30.0).contains(&t);
        let phase_on = in_window && ((t - 10.0) % 2.0) < 1.0 - 1e-9;
        let expect = if phase_on { 0.3 * tau } else { tau };
        if in_window {
            if phase_on { on += 1 } else { off += 1 }
        }
        assert!(close(num(&c, ACT_X), expect), "intermittent at t = {t}");
    }
    assert!(on > 50 && off > 50, "both phases seen ({on}/{off})");
    // Every fault starts and ends in events.csv and is reported in metrics.json.
    let ev = events(&r.dir);
    for kind in [
        "effectiveness surge",
        "bias yaw",
        "ramp surge",
        "intermittent surge",
    ] {
        assert!(
            ev.iter().any(|e| e[1] == "fault_start" && e[9] == kind),
            "{kind} start"
        );
        assert!(
            ev.iter().any(|e| e[1] == "fault_end" && e[9] == kind),
            "{kind} end"
        );
    }
    let m = metrics(&r.dir);
    assert_eq!(m["faults"].as_array().map(Vec::len), Some(4));
    for f in m["faults"].as_array().expect("faults") {
        assert!(f["peak_error_m"].as_f64().is_some(), "{f}");
    }
}

#[test]
fn link_down_blocks_the_link_and_link_up_forces_it() {
    let r = run_with(
        "[[fault]]\nat_s = 10.0\nuntil_s = 20.0\nkind = \"link_down\"\nfrom = 0\nto = 1\n",
        "30",
        &[],
    );
    let ev = events(&r.dir);
    let on_link = |e: &Vec<String>| e[3] == "0" && e[4] == "1";
    let sent = |e: &Vec<String>| e[6].parse::<f64>().unwrap_or(-1.0);
    assert!(
        !ev.iter()
            .any(|e| e[1] == "delivery" && on_link(e) && (10.0..20.0).contains(&sent(e))),
        "nothing sent while the link is down arrives"
    );
    let lost = ev
        .iter()
        .filter(|e| {
            e[1] == "loss" && on_link(e) && e[9] == "link_down" && (10.0..20.0).contains(&sent(e))
        })
        .count();
    assert_eq!(
        lost, 100,
        "every leader broadcast of the window (10 Hz × 10 s) is lost on 0->1"
    );
    assert!(
        ev.iter()
            .any(|e| e[1] == "delivery" && on_link(e) && sent(e) >= 20.0),
        "the link comes back"
    );

    // link_up: with every link down (p_link = 0, no spanning tree enforcement), only the forced
    // link carries anything.
    let tmp = tempfile::tempdir().expect("temp dir");
    let scenario = tmp.path().join("down.toml");
    let paper =
        std::fs::read_to_string(shoal_tests::repo_path("orchestrator/scenarios/paper.toml"))
            .expect("paper");
    let patched = paper.replace("p_link = 0.8", "p_link = 0.0").replace(
        "enforce_spanning_tree = true",
        "enforce_spanning_tree = false",
    );
    assert_ne!(
        patched, paper,
        "the paper scenario has p_link = 0.8 and enforce_spanning_tree = true"
    );
    std::fs::write(&scenario, patched).expect("write");
    let f = tmp.path().join("up.toml");
    std::fs::write(
        &f,
        "[[fault]]\nat_s = 5.0\nuntil_s = 15.0\nkind = \"link_up\"\nfrom = 0\nto = 2\n",
    )
    .expect("write");
    let dir = tmp.path().join("run");
    let out = shoal(
        &[
            "run",
            scenario.to_str().expect("p"),
            "--engine",
            "inline",
            "--quiet",
            "--duration",
            "20",
            "--faults",
            f.to_str().expect("p"),
            "--out",
            dir.to_str().expect("p"),
        ],
        Duration::from_secs(60),
    );
    assert!(out.status.success(), "{}", describe(&out));
    let ev = events(&dir);
    let deliveries: Vec<_> = ev.iter().filter(|e| e[1] == "delivery").collect();
    assert!(!deliveries.is_empty(), "the forced link delivers");
    assert!(
        deliveries
            .iter()
            .all(|e| e[3] == "0" && e[4] == "2" && (5.0..15.0).contains(&sent(e))),
        "only 0->2, only while forced"
    );
}

#[test]
fn delay_spike_grows_delays_and_loss_drops_its_share() {
    let r = run_with(
        "[[fault]]\nat_s = 10.0\nuntil_s = 20.0\nkind = \"delay_spike\"\nlink_class = \"radio\"\nextra_s = 0.7\n\n\
         [[fault]]\nat_s = 30.0\nuntil_s = 60.0\nkind = \"loss\"\nprobability = 0.3\n",
        "70",
        &[],
    );
    let ev = events(&r.dir);
    let sent = |e: &Vec<String>| e[6].parse::<f64>().unwrap_or(-1.0);
    let radio = |e: &Vec<String>| {
        matches!(
            (e[3].as_str(), e[4].as_str()),
            ("0", "1") | ("0", "2") | ("1", "2") | ("2", "1")
        )
    };
    let spiked: Vec<f64> = ev
        .iter()
        .filter(|e| e[1] == "delivery" && radio(e) && (10.0..20.0).contains(&sent(e)))
        .map(|e| e[7].parse::<f64>().expect("arrival") - sent(e))
        .collect();
    assert!(spiked.len() > 50);
    assert!(
        spiked
            .iter()
            .all(|d| *d >= 0.1 + 0.7 - 1e-9 && *d <= 0.3 + 0.7 + 1e-9),
        "radio delays in [0.8, 1.0] s during the spike"
    );
    let normal = ev
        .iter()
        .filter(|e| e[1] == "delivery" && radio(e) && (22.0..29.0).contains(&sent(e)));
    assert!(
        normal.clone().count() > 20
            && normal
                .clone()
                .all(|e| e[7].parse::<f64>().expect("a") - sent(e) <= 0.3 + 1e-9)
    );

    // Loss: the share of copies lost at random in the window is near the probability (3 σ).
    let copies = |e: &Vec<String>| {
        (e[1] == "delivery" || (e[1] == "loss" && e[9] != "link_down"))
            && (30.0..60.0).contains(&sent(e))
    };
    let total = ev.iter().filter(|e| copies(e)).count() as f64;
    let random = ev
        .iter()
        .filter(|e| e[1] == "loss" && e[9] == "random" && (30.0..60.0).contains(&sent(e)))
        .count() as f64;
    let p = random / total;
    let sigma = (0.3 * 0.7 / total).sqrt();
    assert!(
        total > 1000.0 && (p - 0.3).abs() < 3.0 * sigma,
        "lost {random} of {total}: {p}"
    );
}

#[test]
fn agent_crash_holds_zero_thrust_and_the_others_keep_formation() {
    let r = run_with(
        "[[fault]]\nat_s = 20.0\ntarget = \"AUV 4\"\nkind = \"agent_crash\"\n",
        "120",
        &[],
    );
    let after: Vec<_> = rows(&r.dir, 4)
        .into_iter()
        .filter(|(t, _)| *t >= 20.0)
        .collect();
    assert!(
        after
            .iter()
            .all(|(_, c)| (TAU_X..=TAU_N).all(|i| num(c, i) == 0.0)),
        "τ = 0 after the crash"
    );
    let drift = after.last().map(|(_, c)| num(c, 26)).expect("rows");
    assert!(
        drift > 5.0,
        "the crashed AUV drifts away from its slot ({drift} m)"
    );
    let m = metrics(&r.dir);
    for f in m["followers"].as_array().expect("followers") {
        if f["id"] != 4 {
            assert!(f["rmse_m"].as_f64().expect("rmse") < 0.5, "{f}");
        }
    }
    let auv4 = m["followers"]
        .as_array()
        .and_then(|v| v.iter().find(|f| f["id"] == 4))
        .expect("AUV 4");
    assert_eq!(auv4["crashed_at_s"], 20.0);
}

/// Every fault kind of docs/faults.md in one script, none overlapping in a refused way.
const MIXED: &str = "\
[[fault]]\nat_s = 20.0\ntarget = \"USV 2\"\nkind = \"effectiveness\"\nchannel = \"surge\"\nvalue = 0.8\n\n\
[[fault]]\nat_s = 25.0\ntarget = \"AUV 3\"\nkind = \"bias\"\nchannel = \"yaw\"\nvalue = 2.0\n\n\
[[fault]]\nat_s = 30.0\nuntil_s = 40.0\ntarget = \"USV 1\"\nkind = \"stuck\"\nchannel = \"yaw\"\nvalue = 12.5\n\n\
[[fault]]\nat_s = 50.0\nuntil_s = 90.0\ntarget = \"USV 1\"\nkind = \"ramp\"\nof = \"effectiveness\"\nchannel = \"surge\"\nvalue = 0.6\n\n\
[[fault]]\nat_s = 60.0\nuntil_s = 120.0\ntarget = \"AUV 5\"\nkind = \"intermittent\"\nof = \"bias\"\nchannel = \"yaw\"\nvalue = 3.0\nduty = 0.4\nperiod_s = 5.0\n\n\
[[fault]]\nat_s = 5.0\nuntil_s = 15.0\nkind = \"link_up\"\nfrom = 0\nto = 2\n\n\
[[fault]]\nat_s = 70.0\nuntil_s = 100.0\nkind = \"link_down\"\nfrom = 0\nto = 3\n\n\
[[fault]]\nat_s = 80.0\nuntil_s = 110.0\nkind = \"delay_spike\"\nlink_class = \"acoustic\"\nextra_s = 0.5\n\n\
[[fault]]\nat_s = 30.0\nuntil_s = 60.0\nkind = \"loss\"\nprobability = 0.3\n\n\
[[fault]]\nat_s = 130.0\ntarget = \"AUV 4\"\nkind = \"agent_crash\"\n\n\
[[fault]]\nat_s = 140.0\ntarget = \"USV 1\"\nkind = \"agent_crash\"\n\n\
[[fault]]\nat_s = 150.0\ntarget = \"USV 1\"\nkind = \"agent_restart\"\n";

const KINDS: [&str; 12] = [
    "effectiveness",
    "bias",
    "stuck",
    "ramp",
    "intermittent",
    "link_up",
    "link_down",
    "delay_spike",
    "loss",
    "agent_crash",
    "agent_restart",
    "agent_crash",
];

/// The paper scenario for `duration` s with `faults`, in the inline and then the process engine
/// (each within `timeout`), into folders under `tmp`; both must give the same trace and channel
/// digests. Returns the two run folders.
fn in_both_engines(
    tmp: &Path,
    faults: &str,
    duration: &str,
    timeout: Duration,
) -> (PathBuf, PathBuf) {
    let f = tmp.join("faults.toml");
    std::fs::write(&f, faults).expect("write faults");
    let run = |engine: &str| {
        let dir = tmp.join(engine);
        let out = shoal(
            &[
                "run",
                "--engine",
                engine,
                "--quiet",
                "--no-report",
                "--duration",
                duration,
                "--faults",
                f.to_str().expect("p"),
                "--out",
                dir.to_str().expect("p"),
            ],
            timeout,
        );
        assert!(out.status.success(), "{engine}: {}", describe(&out));
        dir
    };
    let (inline, procs) = (run("inline"), run("processes"));
    let (a, b) = (metrics(&inline), metrics(&procs));
    assert_eq!(b["engine"], "processes");
    for digest in ["trace_digest", "channel_digest"] {
        assert!(a[digest].is_string(), "{digest} in {a}");
        assert_eq!(a[digest], b[digest], "{digest}: inline against processes");
    }
    (inline, procs)
}

#[test]
fn mixed_fault_script_gives_the_same_run_in_both_engines() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let (inline, procs) = in_both_engines(tmp.path(), MIXED, "200", Duration::from_secs(180));
    let b = metrics(&procs);
    for file in ["events.csv", "trajectory.csv"] {
        let fa = std::fs::read(inline.join(file)).expect("inline file");
        let fb = std::fs::read(procs.join(file)).expect("process file");
        assert!(fa == fb, "{file} differs between the engines");
    }
    let kinds: Vec<&str> = b["faults"]
        .as_array()
        .expect("faults")
        .iter()
        .filter_map(|f| f["kind"].as_str())
        .collect();
    let ev = events(&procs);
    for k in KINDS {
        assert!(kinds.contains(&k), "{k} in metrics.json: {kinds:?}");
        assert!(
            ev.iter()
                .any(|e| e[1] == "fault_start" && e[9].starts_with(k)),
            "{k} starts in events.csv"
        );
    }
    // Every copy the faults drop shows up as a loss with its reason.
    for why in ["link_down", "random", "receiver_down"] {
        assert!(
            ev.iter().any(|e| e[1] == "loss" && e[9] == why),
            "a {why} loss in events.csv"
        );
    }
    // The survivors (USV 2, AUV 3, AUV 5) keep their slots: measured 0.0004, 0.0110 and
    // 0.0102 m; the bound is 4.5× the largest, which a gain or formation-error bug (errors 10×
    // worse) exceeds.
    for f in b["followers"].as_array().expect("followers") {
        if f["id"] != 4 && f["id"] != 1 {
            let rmse = f["rmse_m"].as_f64().expect("rmse");
            assert!(rmse <= SURVIVOR_RMSE_M, "survivor {f}");
        }
    }
}

/// See the survivors' check above.
const SURVIVOR_RMSE_M: f64 = 0.05;

/// Agents restarted a tick or a few ticks after their crash: the restarted process starts (and
/// subscribes) long after the plant could have reached its join tick, which deadlocked the
/// process engine at that tick before the grant waited for it.
const QUICK_RESTARTS: &str = "\
[[fault]]\nat_s = 14.0\ntarget = \"USV 1\"\nkind = \"agent_crash\"\n\n\
[[fault]]\nat_s = 14.01\ntarget = \"USV 1\"\nkind = \"agent_restart\"\n\n\
[[fault]]\nat_s = 20.0\nuntil_s = 20.05\ntarget = \"AUV 4\"\nkind = \"agent_crash\"\n\n\
[[fault]]\nat_s = 21.0\nuntil_s = 21.01\ntarget = \"USV 1\"\nkind = \"agent_crash\"\n";

#[test]
fn an_agent_restarted_right_after_its_crash_rejoins_in_the_process_engine() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let (_, procs) = in_both_engines(tmp.path(), QUICK_RESTARTS, "30", Duration::from_secs(120));
    let procs = metrics(&procs);
    // The plant, the channel, six agents and the three restarted ones each said they were done.
    assert_eq!(
        procs["wakeups"]["processes_reporting"], 11,
        "every process of the run, restarted ones included, reported: {procs}"
    );
}

#[test]
fn live_injection_into_a_paced_run_is_recorded_and_replays() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = tmp.path().join("live");
    let run = Background::start(&[
        "run",
        "--pace",
        "4x",
        "--duration",
        "24",
        "--quiet",
        "--out",
        dir.to_str().expect("p"),
    ]);
    let id = run.run_id.clone();
    assert!(eventually(Duration::from_secs(10), || run_children(&id)
        .len()
        == 8));
    let ps = shoal(&["ps"], Duration::from_secs(10));
    assert!(
        String::from_utf8_lossy(&ps.stdout).contains(&id),
        "shoal ps lists the run: {}",
        describe(&ps)
    );
    std::thread::sleep(Duration::from_millis(1000));
    let inj = shoal(
        &[
            "inject",
            &id,
            "kind=bias target=\"USV 1\" channel=yaw value=4 until_s=20",
        ],
        Duration::from_secs(10),
    );
    assert!(inj.status.success(), "{}", describe(&inj));
    assert!(
        String::from_utf8_lossy(&inj.stdout).starts_with("accepted"),
        "{}",
        describe(&inj)
    );
    let bad = shoal(
        &[
            "inject",
            &id,
            "kind=bias target=\"USV 1\" channel=heave value=4",
        ],
        Duration::from_secs(10),
    );
    assert_eq!(
        bad.status.code(),
        Some(2),
        "an invalid live fault is refused: {}",
        describe(&bad)
    );
    let (code, stderr, _) = run.wait(Duration::from_secs(60));
    assert_eq!(code, Some(0), "{stderr}");
    assert!(shm_entries(&id).is_empty());

    let m = metrics(&dir);
    let live = m["faults"]
        .as_array()
        .and_then(|f| f.iter().find(|x| x["kind"] == "bias" && x["target"] == 1))
        .expect("the live fault is in metrics.json");
    let at = live["at_s"].as_f64().expect("at_s");
    assert!(at > 0.0 && at < 20.0, "{live}");
    let resolved = dir.join("scenario.resolved.toml");
    assert!(
        std::fs::read_to_string(&resolved)
            .expect("resolved")
            .contains("until_s = 20.0")
    );
    let replay = tmp.path().join("replay");
    let out = shoal(
        &[
            "run",
            resolved.to_str().expect("p"),
            "--engine",
            "inline",
            "--quiet",
            "--out",
            replay.to_str().expect("p"),
        ],
        Duration::from_secs(60),
    );
    assert!(out.status.success(), "{}", describe(&out));
    let again = metrics(&replay);
    for digest in ["trace_digest", "channel_digest"] {
        assert_eq!(
            again[digest], m[digest],
            "re-running the recorded scenario reproduces the run ({digest})"
        );
    }
}
