//! `shoal bench lockstep --quick --json` and `shoal bench channel --quick --json` through the real
//! binary: one JSON document each, of the agreed shape, every case present, sane numbers, both
//! engines tracing the same run, and nothing of their runs left in /dev/shm. `--load 1` adds a
//! loaded figure and its ratio to every row and leaves no busy loop behind. No timing is
//! asserted (the machines are shared and noisy); the deadline only catches hangs.

use std::collections::BTreeSet;
use std::sync::Mutex;
use std::time::Duration;

use serde_json::Value;
use shoal_tests::{describe, shoal};

/// The two benches load both CPUs: run them one after the other.
static SERIAL: Mutex<()> = Mutex::new(());

fn num(row: &Value, key: &str) -> f64 {
    row[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} is not a number in {row}"))
}

fn text<'a>(row: &'a Value, key: &str) -> &'a str {
    row[key]
        .as_str()
        .unwrap_or_else(|| panic!("{key} is not a string in {row}"))
}

fn assert_ordered(row: &Value) {
    let p: Vec<f64> = ["p50_us", "p90_us", "p99_us", "p999_us", "max_us"]
        .iter()
        .map(|k| num(row, k))
        .collect();
    assert!(p[0] > 0.0, "p50 must be positive: {row}");
    assert!(
        p.windows(2).all(|w| w[0] <= w[1]),
        "p50 <= p90 <= p99 <= p999 <= max violated: {p:?} in {row}"
    );
    assert!(num(row, "samples") >= 1.0, "{row}");
}

fn run_json(args: &[&str]) -> Value {
    let out = shoal(args, Duration::from_secs(300));
    assert_eq!(out.status.code(), Some(0), "{}", describe(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(&stdout)
        .unwrap_or_else(|e| panic!("stdout is not ONE JSON document: {e}\n{}", describe(&out)))
}

fn assert_hardware(doc: &Value) {
    let hw = &doc["hardware"];
    assert!(!text(hw, "cpu").is_empty(), "{hw}");
    assert!(num(hw, "cores") >= 1.0, "{hw}");
    assert!(hw["virtualized"].is_boolean(), "{hw}");
    let load = &doc["settings"]["load"];
    for k in ["machine_busy_cpus", "bench_busy_cpus", "others_busy_cpus"] {
        assert!(num(load, k) >= 0.0, "{load}");
    }
}

/// /dev/shm entries of the runs a document names (prefix `shoal_<run id>_`).
fn leftovers(doc: &Value) -> Vec<String> {
    let ids: Vec<String> = doc["results"]
        .as_array()
        .into_iter()
        .flatten()
        .flat_map(|r| r["run_ids"].as_array().cloned().unwrap_or_default())
        .filter_map(|v| v.as_str().map(str::to_string))
        .collect();
    assert!(!ids.is_empty(), "no process-engine run ids in the document");
    std::fs::read_dir("/dev/shm")
        .expect("/dev/shm")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| ids.iter().any(|id| n.starts_with(&format!("shoal_{id}_"))))
        .collect()
}

#[test]
fn lockstep_quick_json_has_every_size_and_both_engines() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let doc = run_json(&["bench", "lockstep", "--quick", "--json"]);
    assert_eq!(text(&doc, "bench"), "lockstep");
    assert_hardware(&doc);
    let sizes: Vec<u64> = doc["settings"]["sizes"]
        .as_array()
        .expect("settings.sizes")
        .iter()
        .map(|v| v.as_u64().expect("size"))
        .collect();
    assert_eq!(sizes, [1, 5, 20], "the quick sizes");

    let results = doc["results"].as_array().expect("results is an array");
    let mut seen = BTreeSet::new();
    for r in results {
        let engine = text(r, "engine");
        assert!(["inline", "processes"].contains(&engine), "{r}");
        let scenario = text(r, "scenario").to_string();
        let followers = num(r, "followers");
        assert!(followers >= 1.0, "{r}");
        assert_eq!(num(r, "agents"), followers + 1.0, "leader + followers: {r}");
        let processes = num(r, "processes");
        if engine == "processes" {
            assert_eq!(
                processes,
                followers + 4.0,
                "agents + plant + channel + orchestrator: {r}"
            );
            assert!(!r["run_ids"].as_array().expect("run_ids").is_empty(), "{r}");
            assert_eq!(r["rescued_wakeups"], 0, "no lost wake-up: {r}");
        } else {
            assert_eq!(processes, 1.0, "{r}");
        }
        assert!(num(r, "ticks") >= 100.0, "{r}");
        assert!(num(r, "ticks_per_s") > 0.0, "{r}");
        assert!(num(r, "ratio_to_inline") > 0.0, "{r}");
        assert!(num(r, "startup_s") >= 0.0, "{r}");
        assert!(num(r, "compute_us_per_tick") > 0.0, "{r}");
        assert!(num(r, "critical_path_us_per_tick") > 0.0, "{r}");
        assert!(num(r, "overhead_us_per_tick").is_finite(), "{r}");
        assert_ordered(r);
        assert_eq!(
            r["same_trace"].as_bool(),
            Some(true),
            "both engines (and the instrumented loop) must trace the same run: {r}"
        );
        assert_eq!(text(r, "trace_digest").len(), 64, "{r}");
        assert!(
            r.get("loaded").is_none(),
            "no loaded figures without --load: {r}"
        );
        seen.insert((scenario, engine.to_string()));
    }
    for n in sizes {
        for engine in ["inline", "processes"] {
            assert!(
                seen.contains(&(format!("swarm-{n}"), engine.to_string())),
                "no {engine} row for {n} followers: {seen:?}"
            );
        }
    }
    for engine in ["inline", "processes"] {
        assert!(
            seen.contains(&("paper".to_string(), engine.to_string())),
            "no {engine} row for the paper scenario"
        );
    }
    // A process row's ratio is its speed over the inline row's of the same scenario (the
    // JSON's own figures, so a mix-up of rows or a ratio of the wrong pair fails here).
    for r in results.iter().filter(|r| text(r, "engine") == "processes") {
        let inline = results
            .iter()
            .find(|i| text(i, "engine") == "inline" && i["scenario"] == r["scenario"])
            .unwrap_or_else(|| panic!("no inline row beside {r}"));
        let want = num(r, "ticks_per_s") / num(inline, "ticks_per_s");
        let got = num(r, "ratio_to_inline");
        assert!(
            (got - want).abs() <= 1e-6 * want.abs().max(1.0),
            "ratio_to_inline {got}, speeds give {want}: {r}"
        );
    }
    assert!(doc["checks"].as_array().is_some_and(|c| !c.is_empty()));
    assert!(
        doc["settings"].get("loaded").is_none(),
        "no loaded phase without --load"
    );
    let left = leftovers(&doc);
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
}

/// Live processes running `shoal busy-loop` (any bench's), as (pid, argv).
fn busy_loops() -> Vec<(u32, Vec<String>)> {
    shoal_tests::processes_where(|argv| argv.get(1).is_some_and(|a| a == "busy-loop"))
}

#[test]
fn lockstep_quick_load_reports_loaded_and_quiet_speeds_and_leaves_no_busy_loop() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // The quickest subset: one swarm size (the paper scenario always runs), one busy loop.
    let doc = run_json(&[
        "bench", "lockstep", "--quick", "--sizes", "1", "--load", "1", "--json",
    ]);
    assert_eq!(text(&doc, "bench"), "lockstep");
    let loaded = &doc["settings"]["loaded"];
    assert_eq!(num(loaded, "busy_loops"), 1.0, "{loaded}");
    let pids: Vec<u64> = loaded["pids"]
        .as_array()
        .expect("settings.loaded.pids")
        .iter()
        .map(|p| p.as_u64().expect("pid"))
        .collect();
    assert_eq!(pids.len(), 1, "{loaded}");
    assert!(text(loaded, "command").contains("busy-loop"), "{loaded}");
    assert!(num(loaded, "busy_loop_cpus") >= 0.0, "{loaded}");

    let results = doc["results"].as_array().expect("results is an array");
    let mut seen = BTreeSet::new();
    for r in results {
        let l = &r["loaded"];
        assert!(l.is_object(), "every row has its loaded figures: {r}");
        assert_eq!(num(l, "busy_loops"), 1.0, "{r}");
        let quiet = num(l, "quiet_ticks_per_s");
        assert!(quiet > 0.0, "{r}");
        assert_eq!(
            quiet,
            num(r, "ticks_per_s"),
            "quiet = the row's own speed: {r}"
        );
        let under_load = num(l, "ticks_per_s");
        assert!(under_load > 0.0, "{r}");
        let want = under_load / quiet;
        let got = num(l, "ratio_to_quiet");
        assert!(
            (got - want).abs() <= 1e-9 * want.max(1.0),
            "ratio_to_quiet {got}, speeds give {want}: {r}"
        );
        assert_eq!(num(l, "runs"), num(r, "repeats"), "{r}");
        assert_eq!(
            num(l, "finished"),
            num(l, "runs"),
            "every loaded run finished: {r}"
        );
        assert!(l["errors"].as_array().is_some_and(Vec::is_empty), "{r}");
        assert_eq!(
            text(l, "trace_digest"),
            text(r, "trace_digest"),
            "the loaded run traces the quiet one: {r}"
        );
        assert_eq!(l["same_trace_as_quiet"].as_bool(), Some(true), "{r}");
        if text(r, "engine") == "processes" {
            assert!(!l["run_ids"].as_array().expect("run_ids").is_empty(), "{r}");
        }
        seen.insert((
            text(r, "scenario").to_string(),
            text(r, "engine").to_string(),
        ));
    }
    for scenario in ["swarm-1", "paper"] {
        for engine in ["inline", "processes"] {
            assert!(
                seen.contains(&(scenario.to_string(), engine.to_string())),
                "no {engine} row for {scenario}: {seen:?}"
            );
        }
    }
    let checks = doc["checks"].as_array().expect("checks");
    let named = |part: &str| {
        checks
            .iter()
            .find(|c| c["name"].as_str().is_some_and(|n| n.contains(part)))
            .unwrap_or_else(|| panic!("no check naming {part:?} in {checks:?}"))
    };
    let paper = named("goal 0.20");
    assert_eq!(num(paper, "limit"), 0.10, "the floor is the limit: {paper}");
    let finished = named("loaded runs finished");
    assert_eq!(finished["holds"].as_bool(), Some(true), "{finished}");

    // The bench killed and reaped its loops before it printed the document.
    let left = busy_loops();
    assert!(left.is_empty(), "busy loops left running: {left:?}");
    for pid in pids {
        let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        assert!(
            !String::from_utf8_lossy(&cmdline).contains("busy-loop"),
            "busy loop {pid} still there"
        );
    }
    let left = leftovers(&doc);
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
}

#[test]
fn channel_quick_json_has_core_and_process_rows() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let doc = run_json(&["bench", "channel", "--quick", "--json"]);
    assert_eq!(text(&doc, "bench"), "channel");
    assert_hardware(&doc);
    assert_eq!(num(&doc["settings"], "agents"), 100.0);
    let results = doc["results"].as_array().expect("results is an array");
    let mut seen = BTreeSet::new();
    for r in results {
        let mode = text(r, "mode");
        let graph = text(r, "graph");
        let phase = text(r, "phase");
        assert!(["core", "process", "inline"].contains(&mode), "{r}");
        assert!(["full", "sparse"].contains(&graph), "{r}");
        assert!(["staggered", "in-phase"].contains(&phase), "{r}");
        assert_eq!(num(r, "agents"), 100.0, "{r}");
        assert!(num(r, "links") >= 99.0, "{r}");
        for k in [
            "samples_per_s",
            "copies_per_s",
            "ns_per_sample",
            "ns_per_copy",
            "ticks_per_s",
        ] {
            assert!(num(r, k) > 0.0, "{k} in {r}");
        }
        // 100 senders at 10 Hz with dt = 0.01 s: ten samples a tick on average.
        let spt = num(r, "samples_per_tick");
        assert!((9.0..=11.0).contains(&spt), "{r}");
        if graph == "full" {
            assert_eq!(num(r, "links"), 99.0 * 99.0, "{r}");
            assert!(num(r, "copies_per_tick") > 900.0, "{r}");
        }
        if mode != "inline" {
            assert_ordered(r);
        }
        if mode == "core" {
            assert!(num(r, "fixed_us_per_tick") > 0.0, "{r}");
            assert!(num(r, "in_flight_peak") > 0.0, "{r}");
        }
        seen.insert((mode.to_string(), graph.to_string(), phase.to_string()));
    }
    for graph in ["full", "sparse"] {
        for phase in ["staggered", "in-phase"] {
            assert!(
                seen.contains(&("core".into(), graph.into(), phase.into())),
                "no core {graph} {phase} row: {seen:?}"
            );
        }
        for mode in ["process", "inline"] {
            assert!(
                seen.contains(&(mode.into(), graph.into(), "in-phase".into())),
                "no {mode} {graph} row: {seen:?}"
            );
        }
    }
    let left = leftovers(&doc);
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
}

#[test]
fn taps_quick_json_has_every_row_with_the_same_trace_and_a_tap_that_read() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let script = shoal_tests::repo_path("examples/python/pd_follower.py");
    let doc = run_json(&[
        "bench",
        "taps",
        "--quick",
        "--json",
        "--python",
        script.to_str().expect("utf-8"),
    ]);
    assert_eq!(text(&doc, "bench"), "taps");
    assert!(!text(&doc["hardware"], "cpu").is_empty(), "{doc}");
    let rows = doc["results"].as_array().expect("results");
    let labels: Vec<&str> = rows.iter().map(|r| text(r, "taps")).collect();
    let mut expected = vec!["none", "2 taps", "USV 2 joined", "USV 2 in Python"];
    if cfg!(feature = "zenoh") {
        expected.push("USV 2 zenoh lo");
        // The veth row needs `ip netns` (root); where it is refused the bench says so.
        let refused = doc["notes"].as_array().is_some_and(|notes| {
            notes.iter().any(|n| {
                n.as_str()
                    .is_some_and(|n| n.starts_with("no `USV 2 zenoh veth` row: "))
            })
        });
        if !refused {
            expected.push("USV 2 zenoh veth");
        }
    }
    assert_eq!(labels, expected);
    // USV 2 joined by hand traces the all-internal run; the Python agent is another controller.
    assert_eq!(rows[2]["trace_digest"], rows[0]["trace_digest"]);
    assert_ne!(rows[3]["trace_digest"], rows[0]["trace_digest"]);
    // Over zenoh it is the built-in agent again, one round trip a tick further away.
    for r in &rows[4..] {
        assert_eq!(r["trace_digest"], rows[0]["trace_digest"], "{r}");
        assert!(r["added_us_per_tick"].is_f64(), "{r}");
    }
    for r in &rows[..4] {
        assert!(r["added_us_per_tick"].is_null(), "{r}");
    }
    for r in rows {
        assert_eq!(r["same_trace"].as_bool(), Some(true), "{r}");
        assert!(num(r, "ticks_per_s") > 0.0, "{r}");
        assert_eq!(num(r, "ticks"), 10_000.0, "{r}");
    }
    // The untapped row has no reader; the reading tap of the other got messages, and what it
    // missed (if the machine starved it) is counted, never more than the run had.
    assert_eq!(num(&rows[0], "tap_messages"), 0.0);
    let (read, missed) = (num(&rows[1], "tap_messages"), num(&rows[1], "tap_missed"));
    assert!(read >= 1.0 && read + missed <= 10_001.0, "{}", rows[1]);
    assert!(leftovers(&doc).is_empty(), "{:?}", leftovers(&doc));
}
