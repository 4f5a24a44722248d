//! `shoal bench comm --quick --json` through the real binary: one JSON document of the agreed
//! shape, every transport and wait strategy present, sane numbers, and nothing left in /dev/shm.
//! No timing is asserted (the machines are shared and noisy); the deadline only catches hangs.

use std::collections::BTreeSet;
use std::time::Duration;

use serde_json::Value;
use shoal_tests::{describe, shoal};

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

fn assert_ordered(row: &Value, obj: &Value, what: &str) {
    let p: Vec<f64> = ["p50_us", "p90_us", "p99_us", "p999_us", "max_us"]
        .iter()
        .map(|k| num(obj, k))
        .collect();
    assert!(p[0] > 0.0, "{what}: p50 must be positive: {row}");
    assert!(
        p.windows(2).all(|w| w[0] <= w[1]),
        "{what}: p50 <= p90 <= p99 <= p999 <= max violated: {p:?} in {row}"
    );
}

#[test]
fn quick_json_has_every_transport_and_leaves_no_shm_files() {
    let out = shoal(
        &["bench", "comm", "--quick", "--json"],
        Duration::from_secs(300),
    );
    assert_eq!(out.status.code(), Some(0), "{}", describe(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let doc: Value = serde_json::from_str(&stdout)
        .unwrap_or_else(|e| panic!("stdout is not ONE JSON document: {e}\n{}", describe(&out)));

    let hw = &doc["hardware"];
    assert!(!text(hw, "cpu").is_empty(), "{hw}");
    assert!(num(hw, "cores") >= 1.0, "{hw}");
    assert!(!text(hw, "kernel").is_empty(), "{hw}");
    assert!(hw["virtualized"].is_boolean(), "{hw}");

    let results = doc["results"].as_array().expect("results is an array");
    assert!(!results.is_empty());
    let mut seen = BTreeSet::new();
    let mut touches = BTreeSet::new();
    let mut types = BTreeSet::new();
    let mut pingpongs = BTreeSet::new();
    for r in results {
        if text(r, "metric") == "pingpong" {
            // iceoryx2's own method: busy-wait round trips, total / N / 2.
            assert_eq!(text(r, "wait"), "spin", "{r}");
            assert_eq!(text(r, "placement"), "unpinned", "no --pin: {r}");
            assert!(num(r, "latency_ns") > 0.0, "{r}");
            assert!(num(r, "iterations") >= 100.0, "{r}");
            assert!(r.get("gb_per_s").is_none(), "untouched: no GB/s: {r}");
            pingpongs.insert((
                text(r, "transport").to_string(),
                text(r, "ends").to_string(),
                num(r, "payload_bytes") as u64,
            ));
            continue;
        }
        let transport = text(r, "transport");
        assert!(["iceoryx2", "uds", "crossbeam"].contains(&transport), "{r}");
        let wait = text(r, "wait");
        assert!(["spin", "hybrid", "blocking"].contains(&wait), "{r}");
        assert!(
            ["same-core", "cross-core", "unpinned"].contains(&text(r, "placement")),
            "{r}"
        );
        assert_eq!(text(r, "placement"), "unpinned", "no --pin: {r}");
        assert_eq!(text(r, "metric"), "one_hop", "{r}");
        let touch = r["touch"].as_bool().expect("touch is a bool");
        assert!(num(r, "payload_bytes") >= 64.0, "{r}");
        assert!(num(r, "iterations") >= 1.0, "{r}");
        assert!(num(r, "msgs_per_s") > 0.0, "{r}");
        // GB/s only where the sender wrote every byte; otherwise the row says what moved.
        if touch {
            assert_eq!(text(r, "data"), "written", "{r}");
            assert!(num(r, "gb_per_s") > 0.0, "{r}");
        } else {
            assert!(r.get("gb_per_s").is_none(), "untouched: no GB/s: {r}");
            assert!(
                ["zero-copy", "kernel copy"].contains(&text(r, "data")),
                "{r}"
            );
        }
        assert_ordered(r, r, "one-hop");
        assert_ordered(r, &r["round_trip"], "round trip");
        seen.insert((transport.to_string(), wait.to_string()));
        touches.insert(touch);
        types.insert(text(r, "message_type").to_string());
    }
    for (t, w) in [
        ("iceoryx2", "spin"),
        ("iceoryx2", "hybrid"),
        ("iceoryx2", "blocking"),
        ("uds", "blocking"),
        ("crossbeam", "spin"),
        ("crossbeam", "hybrid"),
        ("crossbeam", "blocking"),
    ] {
        assert!(
            seen.contains(&(t.to_string(), w.to_string())),
            "missing {t} {w}; have {seen:?}"
        );
    }
    assert_eq!(touches.len(), 2, "both touched and untouched rows");
    assert!(
        types.contains("bytes") && types.contains("VehicleState"),
        "{types:?}"
    );
    // Both sizes the zero-copy claim needs are in a quick run.
    for bytes in [64.0, 1048576.0] {
        assert!(
            results
                .iter()
                .any(|r| text(r, "transport") == "iceoryx2" && num(r, "payload_bytes") == bytes),
            "no iceoryx2 row of {bytes} bytes"
        );
    }
    for t in ["iceoryx2", "uds"] {
        for ends in ["threads", "processes"] {
            for b in [64, 1 << 20] {
                assert!(
                    pingpongs.contains(&(t.to_string(), ends.to_string(), b)),
                    "missing pingpong {t} {ends} {b}; have {pingpongs:?}"
                );
            }
        }
    }
    assert!(
        pingpongs.contains(&("crossbeam".to_string(), "threads".to_string(), 64)),
        "{pingpongs:?}"
    );
    assert!(num(&doc["settings"], "clock_read_ns") > 0.0);
    // The claims are reported (whether they hold on a noisy machine is not asserted here).
    assert!(
        doc["checks"].as_array().is_some_and(|c| c.len() == 3),
        "{}",
        doc["checks"]
    );

    let prefix = text(&doc["settings"], "iceoryx2_prefix");
    assert!(prefix.starts_with("shoal_bench_"), "{prefix}");
    let left: Vec<String> = std::fs::read_dir("/dev/shm")
        .expect("/dev/shm")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(prefix))
        .collect();
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
}

#[test]
fn the_peer_role_started_by_hand_exits_2() {
    for args in [
        vec!["bench-peer"],
        vec![
            "bench-peer",
            "comm",
            "transport=iceoryx2",
            "wait=blocking",
            "payload=bytes",
            "size=64",
            "touch=0",
            "prefix=shoal_bench_0_",
            "root=/dev/shm/shoal_bench_0_root/",
            "service=shoal-bench/c0",
            "parent=1",
        ],
    ] {
        let out = shoal(&args, Duration::from_secs(10));
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", describe(&out));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.starts_with("error:"), "{args:?}: {err}");
    }
}
