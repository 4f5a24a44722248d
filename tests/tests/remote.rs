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
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use shoal_tests::{
    Background, eventually, every_tick_scenario, metrics, python, repo_path, send_signal, shoal,
    shoal_bin, trajectory_xy, wait_or_kill,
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

/// The paper scenario in the background with USV 2 external, opened on `endpoint`.
fn listening_run(dir: &Path, endpoint: &str, args: &[&str]) -> Background {
    let common = [
        "run",
        "--no-report",
        "--quiet",
        "--out",
        dir.to_str().expect("utf-8"),
        "--external",
        "USV 2",
    ];
    let listen = format!("--listen={endpoint}");
    Background::start(&[&common[..], &[listen.as_str()], args].concat())
}

/// `shoal agent --join RUN --vehicle NAME --connect ENDPOINT`, through `prefix` (a namespace
/// wrapper) if given.
fn remote_agent(prefix: &[&str], run_id: &str, vehicle: &str, endpoint: &str) -> Child {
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
    ];
    let all: Vec<&str> = prefix.iter().chain(args.iter()).copied().collect();
    Command::new(all[0])
        .args(&all[1..])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("shoal agent --join --connect")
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
    let mut attach = String::new();
    while !attach.starts_with("attach:") {
        attach = run.next_line(Duration::from_secs(10)).unwrap_or_default();
        assert!(!attach.is_empty(), "no attach line");
    }
    assert!(
        attach.contains(&format!(
            "shoal agent --join {} --vehicle \"USV 2\" --connect {endpoint}",
            run.run_id
        )),
        "{attach}"
    );
    let mut agent = remote_agent(&[], &run.run_id, "USV 2", &endpoint);
    let status = wait_or_kill(&mut agent, Duration::from_secs(120), "the remote agent");
    let (code, err, _) = run.wait(Duration::from_secs(120));
    assert_eq!(code, Some(0), "{err}");
    assert!(status.success(), "the remote agent exited {status}");
    assert_eq!(digests(&remote), digests(&local));
    let events = |d: &Path| std::fs::read(d.join("events.csv")).expect("events.csv");
    assert!(events(&remote) == events(&local), "events.csv differs");
}

/// A network namespace with a veth pair to this one (10.231.x.1 here, .2 there), removed on
/// drop. None where the machine does not allow it (not root, no `ip`).
struct Netns {
    name: String,
    host_ip: String,
}

impl Netns {
    fn create() -> Result<Self, String> {
        let tag = std::process::id() % 250 + 1;
        let name = format!("shoal-test-{}", std::process::id());
        let (host, peer) = (format!("shv{tag}a"), format!("shv{tag}b"));
        let host_ip = format!("10.231.{tag}.1");
        let ns = Self {
            name: name.clone(),
            host_ip: host_ip.clone(),
        };
        let peer_ip = format!("10.231.{tag}.2/24");
        let host_cidr = format!("{host_ip}/24");
        let steps: [&[&str]; 8] = [
            &["ip", "netns", "add", &name],
            &[
                "ip", "link", "add", &host, "type", "veth", "peer", "name", &peer,
            ],
            &["ip", "link", "set", &peer, "netns", &name],
            &["ip", "addr", "add", &host_cidr, "dev", &host],
            &["ip", "link", "set", &host, "up"],
            &[
                "ip", "netns", "exec", &name, "ip", "addr", "add", &peer_ip, "dev", &peer,
            ],
            &[
                "ip", "netns", "exec", &name, "ip", "link", "set", &peer, "up",
            ],
            &[
                "ip", "netns", "exec", &name, "ip", "link", "set", "lo", "up",
            ],
        ];
        for step in steps {
            let out = Command::new(step[0])
                .args(&step[1..])
                .output()
                .map_err(|e| format!("{}: {e}", step.join(" ")))?;
            if !out.status.success() {
                return Err(format!(
                    "{}: {}",
                    step.join(" "),
                    String::from_utf8_lossy(&out.stderr).trim()
                ));
            }
        }
        Ok(ns)
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        // Deleting the namespace deletes its end of the pair, and with it ours.
        let _ = Command::new("ip")
            .args(["netns", "delete", &self.name])
            .output();
    }
}

#[test]
fn a_remote_agent_in_its_own_network_and_mount_namespaces_maps_nothing_of_the_run_and_gives_its_digests()
 {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (local, remote) = (tmp.path().join("local"), tmp.path().join("remote"));
    local_reference(&local);
    let ns = Netns::create();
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
    let prefix: Vec<&str> = prefix.iter().map(String::as_str).collect();
    let mut agent = remote_agent(&prefix, &run.run_id, "USV 2", &endpoint);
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
    let status = wait_or_kill(&mut agent, Duration::from_secs(120), "the remote agent");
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
    let agent = remote_agent(&[], &run.run_id, "USV 2", &endpoint);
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
    let _ = agent.wait_with_output();
    assert_eq!(code, Some(3), "{err}");
    assert!(
        err.contains("the remote agent of USV 2 (through the zenoh bridge, pid")
            && err.contains("its zenoh session closed at tick"),
        "{err}"
    );
    assert_eq!(metrics(&tmp.path().join("r"))["complete"], false);
}

#[test]
fn a_remote_join_for_a_vehicle_that_is_not_external_is_refused_and_the_run_goes_on() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let endpoint = free_endpoint("127.0.0.1");
    let run = listening_run(&tmp.path().join("r"), &endpoint, &["--duration", "10"]);
    let intruder = remote_agent(&[], &run.run_id, "AUV 3", &endpoint);
    let out = intruder.wait_with_output().expect("the refused agent");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("error: AUV 3: the run refused the join: AUV 3 is not driven from outside"),
        "{err}"
    );
    let mut agent = remote_agent(&[], &run.run_id, "USV 2", &endpoint);
    let status = wait_or_kill(&mut agent, Duration::from_secs(120), "the remote agent");
    let (code, err, _) = run.wait(Duration::from_secs(120));
    assert_eq!(code, Some(0), "{err}");
    assert!(status.success(), "{status}");
    assert!(
        err.contains("refused a join from pid"),
        "the run does not log the refusal: {err}"
    );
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

#[test]
fn the_python_zenoh_tap_reads_every_tick_that_trajectory_csv_holds() {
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
    let reader = python(&[
        "-m",
        "shoal.remote",
        &run.run_id,
        "--connect",
        &endpoint,
        "--records",
        "--precise",
    ])
    .spawn()
    .expect("python3");
    let pid = reader.id();
    // It is a client of the bridge's zenoh session, never of the run's shared memory.
    std::thread::sleep(Duration::from_secs(2));
    let (_, shared) = maps_of(pid, &run.run_id);
    assert!(
        shared.is_empty(),
        "the zenoh tap maps the run's memory: {shared:?}"
    );
    let (code, stderr, _) = run.wait(Duration::from_secs(120));
    assert_eq!(code, Some(0), "{stderr}");
    let out = reader.wait_with_output().expect("reader");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(0), "{err}");
    // Every tick from the one it first read to the last (2000: t = 20 s), none missed.
    assert!(err.contains(" 0 missed"), "{err}");
    assert!(err.contains("..2000, "), "{err}");
    let recorded = trajectory_xy(&dir);
    let mut ticks = 0;
    for line in stdout.lines() {
        let mut parts = line.split(" | ");
        let tick: u64 = parts
            .next()
            .and_then(|h| h.split_whitespace().nth(1))
            .and_then(|t| t.parse().ok())
            .unwrap_or_else(|| panic!("not a tap line: {line}"));
        let mut vehicles = 0;
        for v in parts {
            let f: Vec<&str> = v.split_whitespace().collect();
            let id: u32 = f[0].parse().expect("id");
            let read: (f64, f64) = (f[3].parse().expect("x"), f[5].parse().expect("y"));
            let row = recorded
                .get(&(tick, id))
                .unwrap_or_else(|| panic!("tick {tick} vehicle {id} is not in trajectory.csv"));
            assert_eq!(read, *row, "tick {tick} vehicle {id}");
            vehicles += 1;
        }
        assert_eq!(vehicles, 3, "tick {tick}");
        ticks += 1;
    }
    // At 5x (500 ticks/s) Python's start-up costs a few hundred ticks, not the run.
    assert!(ticks >= 1000, "{ticks} ticks read");
}

/// `examples/python/pd_follower.py RUN --vehicle "USV 2" [--connect ENDPOINT]`.
fn python_pd_follower(run_id: &str, connect: Option<&str>) -> std::process::Child {
    let example = repo_path("examples/python/pd_follower.py");
    let mut args = vec![
        example.to_str().expect("utf-8"),
        run_id,
        "--vehicle",
        "USV 2",
    ];
    if let Some(endpoint) = connect {
        args.extend(["--connect", endpoint]);
    }
    python(&args).spawn().expect("python3")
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
    let status = wait_or_kill(&mut agent, Duration::from_secs(120), "the Python agent");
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
    let agent = python_pd_follower(&run.run_id, Some(&endpoint));
    let pid = agent.id();
    std::thread::sleep(Duration::from_secs(2));
    let (_, shared) = maps_of(pid, &run.run_id);
    assert!(
        shared.is_empty(),
        "the remote Python agent maps the run's memory: {shared:?}"
    );
    let out = agent.wait_with_output().expect("the remote Python agent");
    let (code, err, _) = run.wait(Duration::from_secs(120));
    assert_eq!(code, Some(0), "{err}");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(digests(&remote), digests(&local));
}
