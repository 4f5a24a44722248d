//! Golden traces: the paper scenario and every file in `scenarios/`, run by both engines, give
//! exactly these digests (the states' and the channel's), and the two engines write
//! byte-identical recordings.
//!
//! A pinned value may change only in a commit that changes the physics or the control law on
//! purpose (or the recording format), and that commit's message says why. A refactor, a speed-up
//! or a new transport must leave every value here as it is. To see the new values after such a
//! change, run this test: a mismatch prints the measured value next to the pinned one.

use std::path::Path;
use std::time::Duration;

use sha2::{Digest, Sha256};
use shoal_tests::{describe, metrics, repo_path, shoal};

/// (scenario, trace_digest, channel_digest, sha256 of trajectory.csv, sha256 of events.csv).
const GOLDEN: [(&str, &str, &str, &str, &str); 6] = [
    (
        "paper",
        "eaad75d63bb23c4f94835c2cd6c76e25f6d50380fe788c25cb7d1da22129cdf8",
        "991e237a4bc5fe5ff1f1f064f6b1726f5a229af642995a6f29dffacb269aaba3",
        "47ee0d95012815553f303943692bffc79fd4e29c400d83a5d35a17152087164e",
        "2e6579f8f599fb9c2c56db7506d8790ec1da69c8a532c87e460cb0151cb0f0dd",
    ),
    (
        "scenarios/line-periodic-baseline.toml",
        "2e13a32fcf9ecee7bd760abb1cefbb1074fe7fee7eb2c04544e0dcb567411589",
        "3ae6973699ffc06d325467aae5c25a3445c45b4f3ef643f399bcc7fac509c584",
        "40ac5c13864c04e0496250fac40d43aa08cbd2d94ded587b50d7c3e77285ce0c",
        "4d175fd26923ad903445705155d348c9ad7f5fb02140359ab6aa9c733a95b7ea",
    ),
    (
        "scenarios/open-loop-manoeuvre.toml",
        "94a4605be6e6de7463486291412e02a810617d9809e1beaf8328f640d371abed",
        // No network: the digest of nothing.
        "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855",
        "ff89c2d3778758692e7607d6015e0ba62434dc1ce5f45c8d31edb8aaf8f5156e",
        "720555faa49bf105d91f7ef2db91d9479c38eb5a4df72511778a55de6e794a33",
    ),
    (
        "scenarios/paper-thrust-limited.toml",
        "34d4862600cba4f075d75a9174224140b84bf552ffa62d0a98118d7a9ff3b070",
        "d205e2417a3604933647c81046ced47e2873d2173c09dc5d902754fdb587123a",
        "6c44b875cd1913907fa0af712a9a6ee547c70f801e4d433ad8e73d5e89e46fba",
        "a2e4eecfc387f5840192e406ca93ec4a6fdcfe48f14fc3e19fa116874e2b73e4",
    ),
    (
        "scenarios/swarm8-consensus-circle.toml",
        "c2d9bd0e0abe06aa64ff9d36e4ed1f5912fcc659e6d47ab49c9973a4f57bf462",
        "612d478d3cbe0ecdc854eb533b9eb050a55c7e569f62a60a96dfa63a71f016b3",
        "42fc9c7eacb16d6d0d9d0e092970e46af86f1140e7bf26646bcb8d95e8da59a8",
        "d5993d72da69b800bb7baaaf5562b48a8535feaae564cb04696aa9235e546218",
    ),
    (
        "scenarios/waypoints-leader.toml",
        "6980f96b2486c59c6b3ed37220230628dd124585589f3c14e7bff4beea543330",
        "7d4d2b2fab09c6ce32ca6c673dff89096d9d3b669ab97cd23c4fca769965eb8a",
        "fb800e06c2651b2195092a1c7880a18f4311a48ab5611ec845841d902196e252",
        "f6beb76ff722697b39936c7edbf91c737baa61dadc0286b8f716bbf4aecc8f26",
    ),
];

fn sha256_of(path: &Path) -> String {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Run `scenario` on `engine` into `dir`; returns (trace_digest, channel_digest, trajectory
/// hash, events hash).
fn run(scenario: &str, engine: &str, dir: &Path) -> (String, String, String, String) {
    let file = (scenario != "paper").then(|| repo_path(scenario));
    let mut args: Vec<&str> = vec!["run"];
    if let Some(f) = &file {
        args.push(f.to_str().expect("utf-8 path"));
    }
    let out_dir = dir.to_str().expect("utf-8 path");
    args.extend_from_slice(&[
        "--engine",
        engine,
        "--quiet",
        "--no-report",
        "--out",
        out_dir,
    ]);
    // Only a hang guard: the runs' own supervision names a hung process within seconds, and a
    // busy machine only slows them (the paper run takes ~3 s quiet, 250 s beside four busy loops).
    let out = shoal(&args, Duration::from_secs(900));
    assert!(
        out.status.success(),
        "{scenario} ({engine}): {}",
        describe(&out)
    );
    let m = metrics(dir);
    assert_eq!(m["engine"], engine);
    if engine == "processes" {
        // No lost wake-up: every wait of every process ended by a wake-up, none by the 100 ms
        // safety net, and every process reported (on the paper scenario: the plant, the channel
        // and six agents).
        let w = &m["wakeups"];
        assert_eq!(w["rescued"], 0, "{scenario}: lost wake-ups {w}");
        if scenario == "paper" {
            assert_eq!(w["processes_reporting"], 8, "{scenario}: {w}");
        }
    }
    (
        m["trace_digest"].as_str().expect("digest").to_string(),
        m["channel_digest"]
            .as_str()
            .expect("a channel_digest in metrics.json")
            .to_string(),
        sha256_of(&dir.join("trajectory.csv")),
        sha256_of(&dir.join("events.csv")),
    )
}

#[test]
fn every_scenario_gives_its_golden_trace_in_both_engines() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let mut wrong = Vec::new();
    for (i, (scenario, digest, channel, trajectory, events)) in GOLDEN.iter().enumerate() {
        for engine in ["inline", "processes"] {
            let got = run(scenario, engine, &tmp.path().join(format!("{i}-{engine}")));
            for (what, pinned, measured) in [
                ("trace_digest", digest, &got.0),
                ("channel_digest", channel, &got.1),
                ("trajectory.csv", trajectory, &got.2),
                ("events.csv", events, &got.3),
            ] {
                if measured != pinned {
                    wrong.push(format!(
                        "{scenario} ({engine}) {what}: measured {measured}, pinned {pinned}"
                    ));
                }
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "golden values differ:\n{}",
        wrong.join("\n")
    );
}
