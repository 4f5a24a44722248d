//! Unit tests of the scenario layer: the paper scenario, the example scenarios, every file in
//! `tests/bad_scenarios/` (each names the line and key its error must have), the resolved round
//! trip, the command-line adjustments, and a small fuzz over garbled copies of paper.toml.

use std::path::{Path, PathBuf};

use shoal_protocol::{FaultAction, LinkSelector};

use super::*;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn toml_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("dir entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    files
}

fn roundtrip(s: &Scenario) {
    let text = s.to_resolved_toml();
    let back = Scenario::from_toml_str(&text, "resolved.toml")
        .unwrap_or_else(|e| panic!("resolved {} does not load: {e}\n{text}", s.name));
    assert_eq!(&back, s, "round trip of {}\n{text}", s.name);
    // Resolving twice changes nothing.
    assert_eq!(back.to_resolved_toml(), text);
}

const MINIMAL: &str = r#"
[[vehicle]]
id = 1
name = "A"
kind = "usv"
model = "otter"
offset_ned_m = [-20.0, 0.0, 0.0]
spread_m = 5.0
"#;

#[test]
fn paper_by_name_is_the_embedded_scenario_unless_a_file_is_there() {
    // The test's working folder is the crate's, which has no file called `paper`.
    assert!(!Path::new(PAPER).exists());
    let named = Scenario::load_named(PAPER).expect("the embedded scenario by name");
    assert_eq!(named, Scenario::paper().expect("embedded paper.toml"));
    // Any other name that is no file is a file that cannot be read, as before.
    let e = Scenario::load_named("no-such-scenario").expect_err("no such file");
    assert!(
        e.to_string().starts_with("no-such-scenario: cannot read: "),
        "{e}"
    );
    // A path that exists is read as the file it is.
    let dir = tempfile::tempdir().expect("temp dir");
    let file = dir.path().join(PAPER);
    std::fs::write(&file, MINIMAL).expect("write");
    assert_eq!(
        Scenario::load_named(&file)
            .expect("the file")
            .vehicles
            .len(),
        1
    );
}

#[test]
fn paper_is_spec_section_3() {
    let s = Scenario::paper().expect("embedded paper.toml");
    assert_eq!(s.name, "paper");
    assert_eq!(s.seed, 1);
    assert_eq!(s.dt_s, 0.01);
    assert_eq!(s.duration_s, 800.0);
    assert_eq!(s.ticks(), 80_000);
    assert_eq!(s.metrics.window_s, [100.0, 800.0]);
    assert_eq!(s.environment.current_ned_mps, [0.3, 0.0, 0.0]);
    assert_eq!(s.leader.period_s, 0.1);
    assert_eq!(
        s.leader.trajectory,
        LeaderPath::Sine {
            speed_mps: 3.0,
            amplitude_m: 20.0,
            omega_radps: 0.1,
            start_ned_m: [0.0; 3]
        }
    );
    assert_eq!(s.trigger, Trigger::default());
    assert_eq!(s.trigger.hold, Hold::Formation);
    assert_eq!(s.control, Control::default());
    assert_eq!(s.control.reference, Reference::Leader);
    assert_eq!(s.control.feedforward, Feedforward::Nominal);
    assert_eq!(s.topology.p_link, 0.8);
    assert_eq!(s.topology.switch_period_s, 0.01);
    assert!(s.topology.enforce_spanning_tree);
    assert_eq!(s.topology.edges, None);
    assert_eq!(s.delay, Delay::default());
    assert_eq!(s.output.record_every, 10);

    let names: Vec<&str> = s.vehicles.iter().map(|v| v.name.as_str()).collect();
    assert_eq!(names, ["USV 1", "USV 2", "AUV 3", "AUV 4", "AUV 5"]);
    let offsets: Vec<[f64; 3]> = s.vehicles.iter().map(|v| v.offset_ned_m.unwrap()).collect();
    assert_eq!(
        offsets,
        [
            [-50.0, 50.0, 0.0],
            [-50.0, -50.0, 0.0],
            [-100.0, 75.0, 20.0],
            [-150.0, 0.0, 20.0],
            [-100.0, -75.0, 20.0]
        ]
    );
    for v in &s.vehicles {
        assert_eq!(
            v.id as usize,
            names.iter().position(|n| *n == v.name).unwrap() + 1
        );
        assert!(v.is_daftc());
        assert_eq!(
            v.start,
            Start::Spread {
                spread_m: 10.0,
                around: SpreadAround::Slot
            }
        );
        assert_eq!(v.buoyancy_ratio.is_some(), v.kind == VehicleKind::Auv);
    }
    assert_eq!(s.followers().count(), 5);

    let sched = s.fault_schedule();
    assert_eq!(sched.faults.len(), 2);
    assert_eq!(sched.faults[0].start_tick, 30_000);
    assert_eq!(
        sched.faults[0].action,
        FaultAction::Effectiveness {
            vehicle: 2,
            actuator: 0,
            value: 0.75
        }
    );
    assert_eq!(sched.faults[1].start_tick, 50_000);
    assert_eq!(
        sched.faults[1].action,
        FaultAction::Bias {
            vehicle: 4,
            actuator: 5,
            value: 5.0
        }
    );
    assert_eq!(sched.faults[1].end_tick, None);
}

#[test]
fn defaults_are_the_paper_values() {
    let s = Scenario::from_toml_str(MINIMAL, "minimal.toml").unwrap();
    let paper = Scenario::paper().unwrap();
    assert_eq!(s.name, "minimal");
    assert_eq!(s.seed, paper.seed);
    assert_eq!(s.dt_s, paper.dt_s);
    assert_eq!(s.duration_s, paper.duration_s);
    assert_eq!(s.metrics, paper.metrics);
    assert_eq!(s.environment, paper.environment);
    assert_eq!(s.leader, paper.leader);
    assert_eq!(s.trigger, paper.trigger);
    assert_eq!(s.control, paper.control);
    assert_eq!(s.topology, paper.topology);
    assert_eq!(s.delay, paper.delay);
    assert_eq!(s.output, paper.output);
    assert!(s.faults.is_empty());
    roundtrip(&s);
}

#[test]
fn paper_round_trips() {
    roundtrip(&Scenario::paper().unwrap());
}

#[test]
fn example_scenarios_validate_and_round_trip() {
    let files = toml_files(&repo().join("scenarios"));
    assert!(files.len() >= 3, "expected the example scenarios");
    for f in files {
        let s = Scenario::load(&f).unwrap_or_else(|e| panic!("{e}"));
        roundtrip(&s);
        assert!(!s.summary().is_empty());
    }
}

#[test]
fn paper_file_on_disk_is_the_embedded_one() {
    let s = Scenario::load(repo().join("orchestrator/scenarios/paper.toml")).unwrap();
    assert_eq!(s, Scenario::paper().unwrap());
}

/// `# expect: LINE KEY` on the first line of each bad file.
fn expectation(path: &Path, text: &str) -> (usize, String) {
    let first = text.lines().next().unwrap_or_default();
    let rest = first.strip_prefix("# expect: ").unwrap_or_else(|| {
        panic!(
            "{}: first line must be `# expect: LINE KEY`",
            path.display()
        )
    });
    let (line, key) = rest
        .split_once(' ')
        .unwrap_or_else(|| panic!("{}: `# expect: LINE KEY`", path.display()));
    (
        line.parse().expect("expect line number"),
        key.trim().to_string(),
    )
}

#[test]
fn bad_scenarios_name_line_and_key() {
    let files = toml_files(&repo().join("tests/bad_scenarios"));
    assert!(files.len() >= 40, "only {} bad scenarios", files.len());
    let mut failures = Vec::new();
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        let (line, key) = expectation(f, &text);
        match Scenario::load(f) {
            Ok(_) => failures.push(format!("{}: accepted", f.display())),
            Err(e) => {
                let shown = e.to_string();
                let ok = e.line() == Some(line)
                    && e.key() == Some(key.as_str())
                    && e.file() == Some(f.display().to_string().as_str())
                    && !shown.contains('\n')
                    && shown.starts_with(&format!("{}:{line}: {key}: ", f.display()));
                if !ok {
                    failures.push(format!("expected {line} {key}, got: {shown}"));
                }
            }
        }
    }
    assert!(failures.is_empty(), "\n{}", failures.join("\n"));
}

#[test]
fn every_bad_file_tests_something_different() {
    let files = toml_files(&repo().join("tests/bad_scenarios"));
    let mut messages = std::collections::BTreeMap::new();
    for f in &files {
        let e = Scenario::load(f).unwrap_err().to_string();
        let without_file = e.split_once(':').map(|(_, r)| r.to_string()).unwrap();
        if let Some(other) = messages.insert(without_file.clone(), f.clone()) {
            panic!(
                "{} and {} give the same error: {without_file}",
                other.display(),
                f.display()
            );
        }
    }
}

#[test]
fn io_errors_name_the_file() {
    let e = Scenario::load("/nonexistent/dir/x.toml").unwrap_err();
    assert!(matches!(e, ScenarioError::Io { .. }));
    assert!(
        e.to_string()
            .starts_with("/nonexistent/dir/x.toml: cannot read:")
    );
}

/// Byte-level LCG: deterministic, no dependency.
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0 >> 33
    }
}

fn assert_clean(text: &str) {
    match Scenario::from_toml_str(text, "fuzz.toml") {
        Ok(s) => roundtrip(&s),
        Err(e) => {
            let shown = e.to_string();
            assert!(!shown.contains('\n'), "multi-line error: {shown}");
            assert!(shown.starts_with("fuzz.toml:"), "{shown}");
        }
    }
}

#[test]
fn garbled_paper_never_panics() {
    let paper = PAPER_TOML;
    for cut in (0..paper.len())
        .filter(|&i| paper.is_char_boundary(i))
        .step_by(7)
    {
        assert_clean(&paper[..cut]);
    }
    let junk: &[&str] = &[
        "\"",
        "[",
        "]",
        "=",
        "\n",
        "#",
        "-",
        "1e999",
        "nan",
        "{",
        ",",
        "[[vehicle]]",
        "x",
        "0",
        "'",
        ".",
        "inf",
        "-1",
        "true",
        "[[fault]]",
    ];
    let mut rng = Lcg(7);
    for _ in 0..1500 {
        let mut s = paper.to_string();
        for _ in 0..(1 + rng.next() % 3) {
            let mut at = (rng.next() as usize) % s.len();
            while !s.is_char_boundary(at) {
                at -= 1;
            }
            let mut end = (at + (rng.next() as usize % 6)).min(s.len());
            while !s.is_char_boundary(end) {
                end -= 1;
            }
            let j = junk[(rng.next() as usize) % junk.len()];
            s.replace_range(at..end.max(at), j);
        }
        assert_clean(&s);
    }
}

#[test]
fn hostile_inputs_are_errors() {
    for text in [
        format!("a = {}1{}", "[".repeat(50_000), "]".repeat(50_000)),
        format!("name = {:?}\n{MINIMAL}", "x".repeat(100_000)),
        format!(
            "{MINIMAL}\n[[fault]]\nat_s = 1e300\nuntil_s = 1e308\ntarget = 1\nkind = \"bias\"\nchannel = \"surge\"\nvalue = 1.0\n"
        ),
        format!(
            "{MINIMAL}\n[[fault]]\nat_s = 1.0\ntarget = 99999999999999999\nkind = \"agent_crash\"\n"
        ),
        "\u{feff}name = \"x\"".to_string(),
        "\0".to_string(),
        String::new(),
    ] {
        assert_clean(&text);
    }
}

#[test]
fn targets_by_name_and_native_channels() {
    let text = format!(
        "{}\n{}",
        Scenario::paper().unwrap().to_resolved_toml(),
        r#"
[[fault]]
at_s = 10.0
until_s = 20.0
target = "USV 1"
kind = "stuck"
channel = "yaw"
value = 3.0

[[fault]]
at_s = 10.0
target = "AUV 3"
kind = "ramp"
of = "bias"
channel = "pitch"
value = 2.0
until_s = 30.0

[[fault]]
at_s = 12.0
kind = "loss"
link_class = "acoustic"
probability = 0.5

[[fault]]
at_s = 13.0
kind = "delay_spike"
from = 0
to = 1
extra_s = 0.5

[[fault]]
at_s = 14.0
kind = "loss"
probability = 0.1

[[fault]]
at_s = 15.0
target = "leader"
kind = "agent_crash"
until_s = 16.0

[[fault]]
at_s = 900.0
target = 1
kind = "agent_crash"
"#
    );
    let s = Scenario::from_toml_str(&text, "t.toml").unwrap_or_else(|e| panic!("{e}"));
    let sched = s.fault_schedule();
    // The fault at 900 s is past the 800 s end: left out, indices keep their file positions.
    assert_eq!(sched.faults.len(), 8);
    assert!(sched.faults.iter().all(|f| f.index < 8));
    let f = &sched.faults[2];
    assert_eq!(
        f.action,
        FaultAction::Stuck {
            vehicle: 1,
            actuator: 2,
            value: 3.0
        }
    );
    assert_eq!((f.start_tick, f.end_tick), (1000, Some(2000)));
    assert!(matches!(
        sched.faults[3].action,
        FaultAction::Ramp {
            vehicle: 3,
            actuator: 4,
            ..
        }
    ));
    assert!(matches!(
        sched.faults[4].action,
        FaultAction::Loss {
            links: LinkSelector::Acoustic,
            ..
        }
    ));
    assert!(matches!(
        sched.faults[5].action,
        FaultAction::DelaySpike {
            links: LinkSelector::Link { from: 0, to: 1 },
            ..
        }
    ));
    assert!(matches!(
        sched.faults[6].action,
        FaultAction::Loss {
            links: LinkSelector::All,
            ..
        }
    ));
    assert_eq!(
        sched.faults[7].action,
        FaultAction::AgentCrash { vehicle: 0 }
    );
    assert!(!sched.agent_alive(0, 1500));
    assert!(sched.agent_alive(0, 1600));
    assert!(s.summary().contains("never fires"));
    roundtrip(&s);
}

#[test]
fn channel_indices() {
    use Actuator::*;
    let usv: Vec<Option<usize>> = Actuator::ALL
        .iter()
        .map(|c| c.native_index(VehicleKind::Usv))
        .collect();
    assert_eq!(usv, [Some(0), Some(1), None, None, None, Some(2)]);
    for (i, c) in Actuator::ALL.iter().enumerate() {
        assert_eq!(c.native_index(VehicleKind::Auv), Some(i));
        assert_eq!(Actuator::from_native(VehicleKind::Auv, i), Some(*c));
    }
    assert_eq!(Actuator::from_native(VehicleKind::Usv, 2), Some(Yaw));
}

#[test]
fn clip_duration_follows_spec_6() {
    let mut s = Scenario::paper().unwrap();
    let notes = s.clip_duration(400.0).unwrap();
    assert_eq!(s.metrics.window_s, [100.0, 400.0]);
    assert_eq!(s.ticks(), 40_000);
    assert_eq!(
        s.fault_schedule().faults.len(),
        1,
        "the 500 s bias never fires"
    );
    assert!(
        notes.iter().any(|n| n.contains("clipped to [100, 400]")),
        "{notes:?}"
    );
    assert!(notes.iter().any(|n| n.contains("fault[1]")), "{notes:?}");
    roundtrip(&s);

    let mut s = Scenario::paper().unwrap();
    let notes = s.clip_duration(50.0).unwrap();
    assert_eq!(s.metrics.window_s, [0.0, 50.0]);
    assert!(notes[0].contains("using [0, 50] s"), "{notes:?}");
    assert!(s.fault_schedule().faults.is_empty());
    roundtrip(&s);

    let mut s = Scenario::paper().unwrap();
    for bad in [0.015, 0.0, -5.0, f64::NAN, f64::INFINITY] {
        let e = s.clip_duration(bad).unwrap_err().to_string();
        assert!(e.starts_with("--duration: "), "{e}");
    }
    assert_eq!(
        s,
        Scenario::paper().unwrap(),
        "a refused clip changes nothing"
    );
    // Lengthening is allowed and leaves the window alone.
    assert!(s.clip_duration(1000.0).unwrap().is_empty());
    assert_eq!(s.metrics.window_s, [100.0, 800.0]);
}

#[test]
fn set_seed_keeps_the_resolved_file_loadable() {
    let mut s = Scenario::paper().unwrap();
    s.set_seed(42).unwrap();
    assert_eq!(s.seed, 42);
    roundtrip(&s);
    s.set_seed(i64::MAX as u64).unwrap();
    roundtrip(&s);
    let e = s.set_seed(u64::MAX).unwrap_err().to_string();
    assert!(e.starts_with("--seed: "), "{e}");
}

#[test]
fn faults_file_merges_and_errors_name_it() {
    let mut s = Scenario::paper().unwrap();
    s.merge_faults_str(
        "[[fault]]\nat_s = 100.0\ntarget = \"AUV 5\"\nkind = \"effectiveness\"\nchannel = \"heave\"\nvalue = 0.5\n",
        "extra.toml",
    )
    .unwrap();
    assert_eq!(s.faults.len(), 3);
    assert_eq!(
        s.faults[2].action,
        FaultAction::Effectiveness {
            vehicle: 5,
            actuator: 2,
            value: 0.5
        }
    );
    roundtrip(&s);

    let before = s.clone();
    let cases = [
        (
            "[[fault]]\nat_s = 1.0\ntarget = 9\nkind = \"bias\"\nchannel = \"surge\"\nvalue = 1.0\n",
            "extra.toml:3: fault[0].target: no vehicle has this id (got 9)",
        ),
        (
            "name = \"x\"\n",
            "extra.toml:1: name: unknown key (expected `fault`)",
        ),
        (
            "[[fault]]\nat_s = 400.0\ntarget = 2\nkind = \"stuck\"\nchannel = \"surge\"\nvalue = 1.0\n",
            "extra.toml:2: fault[0].at_s: overlaps fault[0] of the scenario",
        ),
        ("[[fault]\n", "extra.toml:1: syntax: "),
    ];
    for (text, want) in cases {
        let e = s
            .merge_faults_str(text, "extra.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with(want), "{e}\nwanted {want}");
        assert_eq!(s, before, "a refused merge changes nothing");
    }
    let e = s.merge_faults_file("/nonexistent/f.toml").unwrap_err();
    assert!(
        e.to_string()
            .starts_with("/nonexistent/f.toml: cannot read")
    );
}

#[test]
fn vehicle_overrides_merge_single_keys() {
    let text = format!(
        "{MINIMAL}\n[vehicle.control]\nk = 2.0\nreference = \"consensus\"\n[vehicle.trigger]\nhold = \"zoh\"\n"
    );
    let s = Scenario::from_toml_str(&text, "o.toml").unwrap();
    let v = &s.vehicles[0];
    let c = s.vehicle_control(v);
    assert_eq!(c.k, 2.0);
    assert_eq!(c.reference, Reference::Consensus);
    assert_eq!(c.k_s, s.control.k_s);
    let t = s.vehicle_trigger(v);
    assert_eq!(t.hold, Hold::Zoh);
    assert_eq!(t.kind, s.trigger.kind);
    assert_eq!(v.control.keys(), ["reference", "k"]);
    assert!(s.summary().contains("control.k = 2.0"), "{}", s.summary());
    roundtrip(&s);
}

#[test]
fn with_set_replaces_one_key() {
    let s = Scenario::paper().unwrap();
    let t = s.with_set("control.k", "2.5").unwrap();
    assert_eq!(t.control.k, 2.5);
    let t = s.with_set("vehicle[2].spread_m", "4").unwrap();
    assert_eq!(
        t.vehicles[2].start,
        Start::Spread {
            spread_m: 4.0,
            around: SpreadAround::Slot
        }
    );
    let t = s.with_set("vehicle[0].control.k_s", "3").unwrap();
    assert_eq!(t.vehicle_control(&t.vehicles[0]).k_s, 3.0);
    let t = s.with_set("trigger.hold", "zoh").unwrap();
    assert_eq!(t.trigger.hold, Hold::Zoh);
    let t = s.with_set("delay.radio_s[1]", "0.5").unwrap();
    assert_eq!(t.delay.radio_s, [0.1, 0.5]);
    let e = s.with_set("control.k", "-1").unwrap_err().to_string();
    assert_eq!(e, "--set control.k=-1: control.k: must be > 0 (got -1)");
    // A heartbeat as long as the neighbour timeout would let neighbours drop a quiet follower.
    let consensus = s.with_set("control.reference", "consensus").unwrap();
    let e = consensus
        .with_set("control.heartbeat_s", "5")
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        "--set control.heartbeat_s=5: control.heartbeat_s: must be below neighbor_timeout_s (5 s) in consensus mode, or neighbours drop a quiet follower as dead (got 5)"
    );
    assert!(
        s.with_set("control.heartbeat_s", "5").is_ok(),
        "leader mode: no heartbeat"
    );
    // Checked together, a heartbeat valid only with a longer timeout passes in either order;
    // an invalid combination names the --set of the key it is about.
    let (heartbeat, timeout) = (
        ("control.heartbeat_s", "30"),
        ("control.neighbor_timeout_s", "500"),
    );
    assert!(consensus.with_sets(&[heartbeat, timeout]).is_ok());
    assert!(consensus.with_sets(&[timeout, heartbeat]).is_ok());
    let e = consensus
        .with_sets(&[("control.neighbor_timeout_s", "20"), heartbeat])
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("--set control.heartbeat_s=30: control.heartbeat_s: must be below"),
        "{e}"
    );
    assert!(s.with_set("vehicle[9].spread_m", "1").is_err());
    assert!(s.with_set("a..b", "1").is_err());
    assert!(s.with_set("control.nope", "1").is_err());
}

#[test]
fn graph_helpers() {
    let s = Scenario::paper().unwrap();
    let g = graph::base_graph(s.topology.edges.as_deref(), &s.vehicles).unwrap();
    // Fully connected: the leader to every follower, every follower to every other, none into
    // the leader.
    for from in 0..=5u32 {
        for to in 0..=5u32 {
            assert_eq!(g.has_link(from, to), to != 0 && from != to, "{from}->{to}");
        }
    }
    assert!(g.unreachable_followers().is_empty());
}

#[test]
fn open_loop_only_scenario_is_valid() {
    let text = r#"
duration_s = 60.0
[[vehicle]]
id = 1
name = "plant check"
kind = "auv"
model = "remus100"
controller = "open_loop"
initial_pose = [0.0, 0.0, 5.0, 0.0, 0.0, 0.0]
initial_velocity = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
tau_schedule = [{ at_s = 0.0, tau = [10.0, 0.0, 0.0, 0.0, 0.0, 0.0] }]
"#;
    let s = Scenario::from_toml_str(text, "ol.toml").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.followers().count(), 0);
    let g = graph::base_graph(s.topology.edges.as_deref(), &s.vehicles).unwrap();
    assert!(
        !g.has_link(0, 1),
        "an open_loop vehicle is not in the graph"
    );
    assert_eq!(
        s.metrics.window_s,
        [0.0, 60.0],
        "default window clipped to the run"
    );
    roundtrip(&s);
}

#[test]
#[ignore = "prints every bad-scenario message for review"]
fn print_bad_messages() {
    for f in toml_files(&repo().join("tests/bad_scenarios")) {
        println!("{}", Scenario::load(&f).unwrap_err());
    }
    println!("{}", Scenario::paper().unwrap().summary());
    for f in toml_files(&repo().join("scenarios")) {
        println!("{}", Scenario::load(&f).unwrap().summary());
    }
    println!("{}", Scenario::paper().unwrap().to_resolved_toml());
}

/// The ```toml blocks of docs/scenario.md under `heading`.
fn doc_blocks(heading: &str) -> Vec<String> {
    let doc = std::fs::read_to_string(repo().join("docs/scenario.md")).unwrap();
    let section = doc
        .split("\n## ")
        .find(|s| s.starts_with(heading))
        .unwrap_or_else(|| panic!("no section {heading}"));
    section
        .split("```toml\n")
        .skip(1)
        .map(|b| b.split("```").next().unwrap_or_default().to_string())
        .collect()
}

#[test]
fn doc_examples_are_valid() {
    let example = &doc_blocks("A complete example")[0];
    let s = Scenario::from_toml_str(example, "docs/scenario.md").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.metrics.window_s, [100.0, 300.0]);
    roundtrip(&s);

    let script = &doc_blocks("Fault scripts")[0];
    let mut paper = Scenario::paper().unwrap();
    paper
        .merge_faults_str(script, "extra-faults.toml")
        .unwrap_or_else(|e| panic!("{e}"));

    let faults = doc_blocks("`[[fault]]`").concat();
    let mut paper = Scenario::paper().unwrap();
    paper.faults.clear();
    paper
        .merge_faults_str(&faults, "faults.md")
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(paper.faults.len(), 3);
}
