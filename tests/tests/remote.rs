//! Runs opened to the network over zenoh (docs/protocol.md §8; the `zenoh` feature, which the
//! README's test command builds). A remote agent – `shoal agent --join … --connect ENDPOINT` –
//! drives USV 2 through the run's bridge and gives the all-local run's digests and events, also
//! from its own network and mount namespaces where it shares no memory with the run; killed, it
//! ends the run with exit 3 naming it; a join for a vehicle that is not external is refused and
//! the run goes on. The Python client over the `eclipse-zenoh` package (`.ci/run` installs it)
//! taps a run from outside its shared memory and reads every tick `trajectory.csv` holds, and
//! drives USV 2 from another process's zenoh session exactly as it does over iceoryx2.
#![cfg(feature = "zenoh")]

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use shoal_tests::{
    Background, Reaped, eventually, every_tick_scenario, external_run, metrics, python, repo_path,
    send_signal, shoal, shoal_bin, tap_lines_match_trajectory, wait_or_kill,
};

fn digests(dir: &Path) -> (String, String) {
    let m = metrics(dir);
    (
        m["trace_digest"].as_str().unwrap_or_default().to_string(),
        m["channel_digest"].as_str().unwrap_or_default().to_string(),
    )
}

/// A loopback endpoint on a port nobody listens on now (the kernel's pick, released at once).
fn free_endpoint(host: &str) -> String {
    let port = std::net::TcpListener::bind((host, 0))
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port");
    format!("tcp/{host}:{port}")
}

/// What a listening run printed after its id: the taps' secret, and (vehicle, secret) of each
/// of its `external` vehicles' attach lines.
fn secrets(run: &Background, external: usize) -> (String, Vec<(String, String)>) {
    let secret_in = |line: &str| {
        line.split_whitespace()
            .skip_while(|w| *w != "secret" && *w != "--secret")
            .nth(1)
            .map(str::to_string)
    };
    let line = run.next_line(Duration::from_secs(10)).unwrap_or_default();
    assert!(line.starts_with("listen: zenoh on"), "{line}");
    let tap = secret_in(&line).unwrap_or_else(|| panic!("no taps' secret in {line}"));
    let mut vehicles = Vec::new();
    for _ in 0..external {
        let line = run.next_line(Duration::from_secs(10)).unwrap_or_default();
        let name = line
            .split(" --vehicle \"")
            .nth(1)
            .and_then(|r| r.split('"').next())
            .unwrap_or_else(|| panic!("not an attach line: {line}"));
        let secret = secret_in(&line).unwrap_or_else(|| panic!("no secret in {line}"));
        vehicles.push((name.to_string(), secret));
    }
    (tap, vehicles)
}

/// The secret printed for `vehicle`.
fn secret_of<'a>(secrets: &'a [(String, String)], vehicle: &str) -> &'a str {
    secrets.iter().find(|(v, _)| v == vehicle).map_or_else(
        || panic!("no secret printed for {vehicle}"),
        |(_, s)| s.as_str(),
    )
}

/// The paper scenario in the background with USV 2 external, opened on `endpoint`.
fn listening_run(dir: &Path, endpoint: &str, args: &[&str]) -> Background {
    let listen = format!("--listen={endpoint}");
    external_run(dir, "USV 2", &[&[listen.as_str()][..], args].concat())
}

/// `shoal agent --join RUN --vehicle NAME --connect ENDPOINT --secret SECRET`, through `prefix`
/// (a namespace wrapper) if given.
fn remote_agent(
    prefix: &[&str],
    run_id: &str,
    vehicle: &str,
    endpoint: &str,
    secret: &str,
) -> Reaped {
    let bin = shoal_bin();
    let bin = bin.to_str().expect("utf-8");
    let args = [
        bin,
        "agent",
        "--join",
        run_id,
        "--vehicle",
        vehicle,
        "--connect",
        endpoint,
        "--secret",
        secret,
    ];
    let all: Vec<&str> = prefix.iter().chain(args.iter()).copied().collect();
    Reaped::new(
        Command::new(all[0])
            .args(&all[1..])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("shoal agent --join --connect"),
    )
}

/// The paper scenario, 20 s, all local: the reference the remote runs must equal.
fn local_reference(dir: &Path) {
    let out = shoal(
        &[
            "run",
            "--duration",
            "20",
            "--no-report",
            "--quiet",
            "--out",
            dir.to_str().expect("utf-8"),
        ],
        Duration::from_secs(120),
    );
    assert!(out.status.success(), "{}", shoal_tests::describe(&out));
}

/// Whether anything `pid` maps lies under run `run_id`'s iceoryx2 objects (`/dev/shm/shoal_<run
/// id>_…`), and how many mappings it has at all (so that an empty read cannot pass).
fn maps_of(pid: u32, run_id: &str) -> (usize, Vec<String>) {
    let maps = std::fs::read_to_string(format!("/proc/{pid}/maps")).unwrap_or_default();
    let needle = format!("shoal_{run_id}_");
    let shared = maps
        .lines()
        .filter(|l| l.contains(&needle))
        .map(str::to_string)
        .collect();
    (maps.lines().count(), shared)
}

#[test]
fn usv_2_driven_over_zenoh_on_loopback_gives_the_all_local_digests_and_events() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (local, remote) = (tmp.path().join("local"), tmp.path().join("remote"));
    local_reference(&local);
    let endpoint = free_endpoint("127.0.0.1");
    let run = listening_run(&remote, &endpoint, &["--duration", "20"]);
    let (_, vehicles) = secrets(&run, 1);
    let mut agent = remote_agent(
        &[],
        &run.run_id,
        "USV 2",
        &endpoint,
        secret_of(&vehicles, "USV 2"),
    );
    let status = wait_or_kill(agent.child(), Duration::from_secs(120), "the remote agent");
    let (code, err, _) = run.wait(Duration::from_secs(120));
    assert_eq!(code, Some(0), "{err}");
    assert!(status.success(), "the remote agent exited {status}");
    assert_eq!(digests(&remote), digests(&local));
    let events = |d: &Path| std::fs::read(d.join("events.csv")).expect("events.csv");
    assert!(events(&remote) == events(&local), "events.csv differs");
}

#[test]
fn a_remote_agent_in_its_own_network_and_mount_namespaces_maps_nothing_of_the_run_and_gives_its_digests()
 {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (local, remote) = (tmp.path().join("local"), tmp.path().join("remote"));
    local_reference(&local);
    let ns = shoal_processes::remote::netns::VethNamespace::create("test");
    // Inside: `ip netns exec` joins the namespace, `unshare --mount` gives the agent a mount
    // namespace of its own with a fresh tmpfs on /dev/shm; every step execs, so the child's pid
    // is the agent's.
    let (endpoint, prefix): (String, Vec<String>) = match &ns {
        Ok(ns) => {
            eprintln!(
                "namespaces: the remote agent runs in network namespace {} over a veth pair",
                ns.name
            );
            (
                free_endpoint(&ns.host_ip),
                [
                    "ip",
                    "netns",
                    "exec",
                    &ns.name,
                    "unshare",
                    "--mount",
                    "--propagation",
                    "private",
                    "sh",
                    "-c",
                    "mount -t tmpfs tmpfs /dev/shm && exec \"$0\" \"$@\"",
                ]
                .map(String::from)
                .to_vec(),
            )
        }
        Err(why) => {
            eprintln!(
                "namespaces: not available here ({why}); the remote agent runs on loopback, \
                 with the same maps check"
            );
            (free_endpoint("127.0.0.1"), Vec::new())
        }
    };
    let run = listening_run(&remote, &endpoint, &["--duration", "20", "--pace", "4x"]);
    let (_, vehicles) = secrets(&run, 1);
    let prefix: Vec<&str> = prefix.iter().map(String::as_str).collect();
    let mut agent = remote_agent(
        &prefix,
        &run.run_id,
        "USV 2",
        &endpoint,
        secret_of(&vehicles, "USV 2"),
    );
    let pid = agent.id();
    // Look while it drives the vehicle: its own /dev/shm, nothing of the run's.
    assert!(
        eventually(Duration::from_secs(30), || {
            let ps = shoal(&["ps", "--json"], Duration::from_secs(10));
            let doc: serde_json::Value = serde_json::from_slice(&ps.stdout).unwrap_or_default();
            doc["runs"].as_array().is_some_and(|runs| {
                runs.iter().any(|r| {
                    r["run_id"] == run.run_id.as_str()
                        && r["tick"].as_u64().is_some_and(|t| t > 200)
                })
            })
        }),
        "the run never passed tick 200"
    );
    let (mappings, shared) = maps_of(pid, &run.run_id);
    assert!(mappings > 10, "read only {mappings} mappings of pid {pid}");
    assert!(
        shared.is_empty(),
        "the remote agent maps the run's memory: {shared:?}"
    );
    if ns.is_ok() {
        let own = std::fs::read_link(format!("/proc/{pid}/ns/net")).ok();
        let ours = std::fs::read_link("/proc/self/ns/net").ok();
        assert_ne!(own, ours, "the agent shares our network namespace");
    }
    let status = wait_or_kill(agent.child(), Duration::from_secs(120), "the remote agent");
    let (code, err, _) = run.wait(Duration::from_secs(120));
    assert_eq!(code, Some(0), "{err}");
    assert!(status.success(), "the remote agent exited {status}");
    assert_eq!(digests(&remote), digests(&local));
}

#[test]
fn a_remote_agent_killed_mid_run_ends_the_run_with_exit_3_naming_it() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let endpoint = free_endpoint("127.0.0.1");
    let run = listening_run(
        &tmp.path().join("r"),
        &endpoint,
        &["--duration", "60", "--pace", "5x"],
    );
    let (_, vehicles) = secrets(&run, 1);
    let agent = remote_agent(
        &[],
        &run.run_id,
        "USV 2",
        &endpoint,
        secret_of(&vehicles, "USV 2"),
    );
    assert!(
        eventually(Duration::from_secs(30), || {
            run.stderr_so_far().contains("USV 2: an agent joined")
        }),
        "the remote agent never joined: {}",
        run.stderr_so_far()
    );
    std::thread::sleep(Duration::from_millis(500));
    send_signal(agent.id(), "KILL");
    let (code, err, _) = run.wait(Duration::from_secs(60));
    let _ = agent.output();
    assert_eq!(code, Some(3), "{err}");
    assert!(
        err.contains("the remote agent of USV 2 (through the zenoh bridge, pid")
            && err.contains("its zenoh session closed at tick"),
        "{err}"
    );
    assert_eq!(metrics(&tmp.path().join("r"))["complete"], false);
}

#[test]
fn a_run_whose_endpoint_is_taken_fails_at_start_up_naming_it() {
    let holder = std::net::TcpListener::bind("127.0.0.1:0").expect("a port");
    let port = holder.local_addr().expect("addr").port();
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = shoal(
        &[
            "run",
            "--duration",
            "2",
            "--no-report",
            "--quiet",
            "--out",
            tmp.path().join("r").to_str().expect("utf-8"),
            &format!("--listen=tcp/127.0.0.1:{port}"),
        ],
        Duration::from_secs(60),
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    assert!(
        err.contains(&format!(
            "the zenoh bridge could not listen on tcp/127.0.0.1:{port}"
        )),
        "{err}"
    );
    drop(holder);
}

/// `python3 -m shoal.remote RUN --connect ENDPOINT --secret TAP --records [--precise]`.
fn zenoh_tap(run_id: &str, endpoint: &str, secret: &str, precise: bool) -> Reaped {
    let mut args = vec!["-m", "shoal.remote", run_id, "--connect", endpoint];
    args.extend(["--secret", secret, "--records"]);
    if precise {
        args.push("--precise");
    }
    Reaped::new(python(&args).spawn().expect("python3"))
}

#[test]
fn the_python_zenoh_tap_reads_every_tick_that_trajectory_csv_holds_beside_a_stopped_one() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let scenario = every_tick_scenario(tmp.path());
    let dir = tmp.path().join("run");
    let endpoint = free_endpoint("127.0.0.1");
    let run = Background::start(&[
        "run",
        scenario.to_str().expect("utf-8"),
        "--pace",
        "5x",
        "--quiet",
        "--no-report",
        "--out",
        dir.to_str().expect("utf-8"),
        &format!("--listen={endpoint}"),
    ]);
    let (tap, _) = secrets(&run, 0);
    // A second remote reader, stopped for the whole run: the bridge drops what it cannot take.
    let stopped = zenoh_tap(&run.run_id, &endpoint, &tap, false);
    let reader = zenoh_tap(&run.run_id, &endpoint, &tap, true);
    let pid = reader.id();
    // It is a client of the bridge's zenoh session, never of the run's shared memory.
    std::thread::sleep(Duration::from_secs(2));
    send_signal(stopped.id(), "STOP");
    let (_, shared) = maps_of(pid, &run.run_id);
    assert!(
        shared.is_empty(),
        "the zenoh tap maps the run's memory: {shared:?}"
    );
    let (code, stderr, _) = run.wait(Duration::from_secs(120));
    assert_eq!(code, Some(0), "{stderr}");
    let out = reader.output();
    send_signal(stopped.id(), "CONT");
    drop(stopped);
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(0), "{err}");
    // Every tick from the one it first read to the last (2000: t = 20 s), none missed.
    assert!(err.contains(" 0 missed"), "{err}");
    assert!(err.contains("..2000, "), "{err}");
    let ticks = tap_lines_match_trajectory(&stdout, &dir, 3);
    // At 5x (500 ticks/s) Python's start-up costs a few hundred ticks, not the run.
    assert!(ticks >= 1000, "{ticks} ticks read");
}

/// `examples/python/pd_follower.py RUN --vehicle "USV 2" [--connect ENDPOINT --secret S]`.
fn python_pd_follower(run_id: &str, connect: Option<(&str, &str)>) -> Reaped {
    let example = repo_path("examples/python/pd_follower.py");
    let mut args = vec![
        example.to_str().expect("utf-8"),
        run_id,
        "--vehicle",
        "USV 2",
    ];
    if let Some((endpoint, secret)) = connect {
        args.extend(["--connect", endpoint, "--secret", secret]);
    }
    Reaped::new(python(&args).spawn().expect("python3"))
}

#[test]
fn a_python_controller_over_zenoh_gives_the_trace_it_gives_over_iceoryx2() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (local, remote) = (tmp.path().join("local"), tmp.path().join("remote"));
    let common = [
        "run",
        "--duration",
        "10",
        "--no-report",
        "--quiet",
        "--external",
        "USV 2",
    ];
    let run =
        Background::start(&[&common[..], &["--out", local.to_str().expect("utf-8")]].concat());
    let mut agent = python_pd_follower(&run.run_id, None);
    let status = wait_or_kill(agent.child(), Duration::from_secs(120), "the Python agent");
    let (code, err, _) = run.wait(Duration::from_secs(120));
    assert_eq!(code, Some(0), "{err}");
    assert!(status.success(), "{status}");

    let endpoint = free_endpoint("127.0.0.1");
    let listen = format!("--listen={endpoint}");
    let run = Background::start(
        &[
            &common[..],
            &["--out", remote.to_str().expect("utf-8"), &listen],
        ]
        .concat(),
    );
    let (_, vehicles) = secrets(&run, 1);
    let agent = python_pd_follower(
        &run.run_id,
        Some((&endpoint, secret_of(&vehicles, "USV 2"))),
    );
    let pid = agent.id();
    std::thread::sleep(Duration::from_secs(2));
    let (_, shared) = maps_of(pid, &run.run_id);
    assert!(
        shared.is_empty(),
        "the remote Python agent maps the run's memory: {shared:?}"
    );
    let out = agent.output();
    let (code, err, _) = run.wait(Duration::from_secs(120));
    assert_eq!(code, Some(0), "{err}");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(digests(&remote), digests(&local));
}

/// A zenoh client of its own, in Python, logged in as `secret` (or as nobody): it tries what its
/// credential must not allow and prints what got through, one `name count` line each.
const INTRUDER: &str = r#"
import json, struct, sys, time, zenoh
run, endpoint, secret, seconds = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
cfg = zenoh.Config()
cfg.insert_json5("mode", '"client"')
cfg.insert_json5("connect/endpoints", json.dumps([endpoint]))
cfg.insert_json5("connect/exit_on_failure", "true")
cfg.insert_json5("scouting/multicast/enabled", "false")
cfg.insert_json5("transport/shared_memory/enabled", "false")
if secret != "-":
    user, password = secret.split(":", 1)
    cfg.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
    cfg.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
try:
    s = zenoh.open(cfg)
except Exception as e:
    print("session refused", flush=True)
    sys.exit(0)
print("session open", flush=True)
heard = {"records": 0, "auv3-ticks": 0}
def count(name):
    def on(sample):
        heard[name] += 1
    return on
subs = [s.declare_subscriber(f"shoal/{run}/records", count("records")),
        s.declare_subscriber(f"shoal/{run}/agent/3/tick", count("auv3-ticks"))]
joins = list(s.get(f"shoal/{run}/join/3", payload=bytes(64), timeout=2.0))
print("join-3 replies", sum(1 for r in joins if r.ok is not None), flush=True)
# Forged commands for AUV 3, every tick, with a thrust that would wreck the trace.
forged = s.declare_publisher(f"shoal/{run}/agent/3/command")
until = time.monotonic() + seconds
while time.monotonic() < until:
    for k in range(0, 1001, 7):
        forged.put(struct.pack("<QII6d", k, 3, 0, *([5e3] * 6)) + bytes(504 - 64))
    time.sleep(0.01)
for name, n in heard.items():
    print(name, n, flush=True)
s.close()
"#;

#[test]
fn without_the_runs_secrets_nobody_joins_taps_or_publishes_and_the_run_is_unaffected() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (local, remote) = (tmp.path().join("local"), tmp.path().join("remote"));
    let common = ["run", "--duration", "10", "--no-report", "--quiet"];
    let out = shoal(
        &[&common[..], &["--out", local.to_str().expect("utf-8")]].concat(),
        Duration::from_secs(120),
    );
    assert!(out.status.success(), "{}", shoal_tests::describe(&out));

    let endpoint = free_endpoint("127.0.0.1");
    let listen = format!("--listen={endpoint}");
    let run = Background::start(
        &[
            &common[..],
            &[
                "--out",
                remote.to_str().expect("utf-8"),
                &listen,
                "--pace",
                "2x",
            ],
            &["--external", "USV 2", "--external", "AUV 3"],
        ]
        .concat(),
    );
    let (tap, vehicles) = secrets(&run, 2);
    let (usv2, auv3) = (secret_of(&vehicles, "USV 2"), secret_of(&vehicles, "AUV 3"));
    // A wrong password, and USV 2's secret used for AUV 3: refused, exit 2, one line each.
    let refused = |vehicle: &str, secret: &str| {
        let out = remote_agent(&[], &run.run_id, vehicle, &endpoint, secret).output();
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert_eq!(out.status.code(), Some(2), "{vehicle} with {secret}: {err}");
        err
    };
    let err = refused("USV 2", &format!("vehicle-2:{}", "0".repeat(32)));
    assert!(err.contains("it refused the secret"), "{err}");
    let err = refused("AUV 3", usv2);
    assert!(
        err.contains("the run refused the join: this secret admits USV 2, not AUV 3"),
        "{err}"
    );
    // The protocol version is checked over zenoh as over iceoryx2.
    let out = Command::new(shoal_bin())
        .args([
            "agent",
            "--join",
            &run.run_id,
            "--vehicle",
            "USV 2",
            "--connect",
            &endpoint,
        ])
        .args(["--secret", usv2, "--protocol-version", "99"])
        .output()
        .expect("shoal agent");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("protocol version 99 is not this run's"),
        "{err}"
    );
    // The real agents join; beside them, a client with no credential, one with USV 2's and one
    // with the taps' try to tap, to join as AUV 3 and to command AUV 3 for the whole run.
    let mut agents = [
        remote_agent(&[], &run.run_id, "USV 2", &endpoint, usv2),
        remote_agent(&[], &run.run_id, "AUV 3", &endpoint, auv3),
    ];
    let intruders = ["-", usv2, tap.as_str()].map(|secret| {
        Reaped::new(
            python(&["-c", INTRUDER, &run.run_id, &endpoint, secret, "6"])
                .spawn()
                .expect("python3"),
        )
    });
    for a in &mut agents {
        let status = wait_or_kill(a.child(), Duration::from_secs(120), "a remote agent");
        assert!(status.success(), "{status}");
    }
    let (code, err, _) = run.wait(Duration::from_secs(120));
    assert_eq!(code, Some(0), "{err}");
    let [nobody, usv2_user, tap_user] = intruders.map(|i| {
        let out = i.output();
        String::from_utf8_lossy(&out.stdout).into_owned()
    });
    assert_eq!(nobody.trim(), "session refused", "no credential: {nobody}");
    assert_eq!(
        usv2_user.lines().collect::<Vec<_>>(),
        [
            "session open",
            "join-3 replies 0",
            "records 0",
            "auv3-ticks 0"
        ],
        "USV 2's credential"
    );
    // The taps' user hears the records (what it is for), and nothing else.
    let lines: Vec<&str> = tap_user.lines().collect();
    assert_eq!(
        lines[..2],
        ["session open", "join-3 replies 0"],
        "the taps' credential"
    );
    let records: u64 = lines
        .get(2)
        .and_then(|l| l.strip_prefix("records "))
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(
        records > 100,
        "the taps' user heard {records} records: {tap_user}"
    );
    assert_eq!(lines.get(3), Some(&"auv3-ticks 0"), "{tap_user}");
    // Nothing of it reached the run: the all-local run's digests.
    assert_eq!(digests(&remote), digests(&local));
    // The bridge logged both refusals: the wrong password and the session without one.
    let log = std::fs::read_to_string(remote.join("logs/bridge.log")).expect("bridge.log");
    assert!(log.contains("Invalid password"), "{log}");
    assert!(log.contains("Expected extension"), "{log}");
}
