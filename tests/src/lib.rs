//! `shoal-tests` holds end-to-end tests that start the real `shoal` binary
//! (`target/<profile>/shoal`, built by the README's test command), plus the helpers they share:
//! locating the binary, running it with a deadline, reading a run folder.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The workspace root (this crate lives in `<root>/tests`).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// `target/<profile>/shoal`, the binary the README's test command builds before the tests run.
pub fn shoal_bin() -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join("target"));
    let profile = if cfg!(debug_assertions) {
        "debug"
    } else {
        "release"
    };
    let bin = target.join(profile).join("shoal");
    assert!(
        bin.exists(),
        "{} is missing: build it first (cargo build --release)",
        bin.display()
    );
    // `cargo test` does not rebuild another package's binary: a test run after an edit without
    // the build would test yesterday's program and pass or fail for the wrong reason.
    static FRESH: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    if let Err(e) = FRESH.get_or_init(|| fresh(&bin)) {
        panic!("{e}");
    }
    bin
}

/// Wait for `child` to exit; past `deadline` kill it, reap it and panic naming `what`.
pub fn wait_or_kill(
    child: &mut std::process::Child,
    deadline: Duration,
    what: &str,
) -> std::process::ExitStatus {
    let start = Instant::now();
    loop {
        if let Ok(Some(s)) = child.try_wait() {
            return s;
        }
        if start.elapsed() > deadline {
            interrupt_then_kill(child);
            panic!("{what} did not end within {deadline:?}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// `kill -SIG PID` (`sig` as `9`, `STOP`, `CONT`), which must succeed: a test signalling its
/// own child (or one of a run's), where the signal is the whole point.
pub fn send_signal(pid: u32, sig: &str) {
    let ok = Command::new("kill")
        .arg(format!("-{sig}"))
        .arg(pid.to_string())
        .status()
        .is_ok_and(|s| s.success());
    assert!(ok, "kill -{sig} {pid} failed");
}

/// Stop a child that overran its test's deadline: SIGINT first, so that a shoal run reaps its
/// own children and removes its files, then SIGKILL after 5 s. Reaps it.
pub fn interrupt_then_kill(child: &mut std::process::Child) {
    let _ = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(5) {
        if let Ok(Some(_)) = child.try_wait() {
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = child.kill();
    let _ = child.wait();
}

/// `Err` when a source file of the program is newer than `bin`.
fn fresh(bin: &Path) -> Result<(), String> {
    let mtime = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    let built = mtime(bin).ok_or_else(|| format!("{}: cannot read its time", bin.display()))?;
    let root = workspace_root();
    let mut stack: Vec<PathBuf> = [
        "protocol",
        "channel",
        "plant",
        "agents",
        "engine",
        "transport",
        "processes",
        "orchestrator",
        "lab",
        "cli",
    ]
    .iter()
    .map(|c| root.join(c))
    .collect();
    stack.push(root.join("Cargo.lock"));
    while let Some(p) = stack.pop() {
        if p.is_dir() {
            // A crate's own integration tests are not part of the binary.
            if p.file_name().is_some_and(|n| n == "tests") {
                continue;
            }
            if let Ok(entries) = std::fs::read_dir(&p) {
                stack.extend(entries.filter_map(|e| e.ok()).map(|e| e.path()));
            }
            continue;
        }
        let source = p
            .extension()
            .is_some_and(|x| x == "rs" || x == "toml" || x == "lock");
        if source && mtime(&p).is_some_and(|t| t > built) {
            return Err(format!(
                "{} is older than {}: run `cargo build --release` before the tests (the \
                 README's test command does)",
                bin.display(),
                p.display()
            ));
        }
    }
    Ok(())
}

/// A path inside the repository.
pub fn repo_path(rel: &str) -> PathBuf {
    workspace_root().join(rel)
}

/// Run `shoal ARGS` to completion with a deadline; panics (naming the command) if it hangs.
pub fn shoal(args: &[&str], deadline: Duration) -> Output {
    let mut child = Command::new(shoal_bin())
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start shoal {args:?}: {e}"));
    let start = Instant::now();
    loop {
        match child.try_wait() {
            Ok(Some(_)) => break,
            Ok(None) if start.elapsed() > deadline => {
                interrupt_then_kill(&mut child);
                let out = child.wait_with_output();
                panic!("shoal {args:?} did not finish within {deadline:?}: {out:?}");
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(20)),
            Err(e) => panic!("waiting for shoal {args:?}: {e}"),
        }
    }
    child
        .wait_with_output()
        .unwrap_or_else(|e| panic!("collecting shoal {args:?}: {e}"))
}

/// The parsed `metrics.json` of a run folder.
pub fn metrics(dir: &Path) -> serde_json::Value {
    let path = dir.join("metrics.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Text of a finished command, for assertion messages.
pub fn describe(out: &Output) -> String {
    format!(
        "status {:?}\n--- stdout\n{}\n--- stderr\n{}",
        out.status.code(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// `shoal run --no-report --quiet --out DIR --external VEHICLE ARGS…` (the paper scenario) in the
/// background.
pub fn external_run(dir: &std::path::Path, vehicle: &str, args: &[&str]) -> Background {
    let common = [
        "run",
        "--no-report",
        "--quiet",
        "--out",
        dir.to_str().expect("utf-8"),
        "--external",
        vehicle,
    ];
    Background::start(&[&common[..], args].concat())
}

/// A `shoal run` (or `shoal sweep`) started in the background, with its id (the first line it
/// prints).
pub struct Background {
    pub child: std::process::Child,
    pub run_id: String,
    stdout: std::sync::mpsc::Receiver<String>,
    /// Everything it has written to stderr so far (read by a thread, so it never blocks).
    stderr: std::sync::Arc<std::sync::Mutex<String>>,
}

impl Background {
    /// Start `shoal ARGS` and wait (up to 10 s) for its `run <id>` line.
    pub fn start(args: &[&str]) -> Self {
        Self::start_with_env(args, &[])
    }

    /// Like `start`, with extra environment variables (the test hooks).
    pub fn start_with_env(args: &[&str], env: &[(&str, &str)]) -> Self {
        use std::io::BufRead;
        let mut child = Command::new(shoal_bin())
            .args(args)
            .envs(env.iter().copied())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start shoal {args:?}: {e}"));
        let out = child.stdout.take().expect("piped stdout");
        let stderr = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
        if let Some(err) = child.stderr.take() {
            let sink = std::sync::Arc::clone(&stderr);
            std::thread::spawn(move || {
                for line in std::io::BufReader::new(err).lines().map_while(Result::ok) {
                    let mut all = sink
                        .lock()
                        .unwrap_or_else(std::sync::PoisonError::into_inner);
                    all.push_str(&line);
                    all.push('\n');
                }
            });
        }
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let first = rx
            .recv_timeout(Duration::from_secs(10))
            .unwrap_or_else(|_| panic!("shoal {args:?} printed no run id"));
        // `run <id>` or `sweep <id>: …`
        let run_id = match first.split_whitespace().collect::<Vec<_>>()[..] {
            ["run", id, ..] | ["sweep", id, ..] => id.trim_end_matches(':').to_string(),
            _ => panic!("first line is not the run id: {first}"),
        };
        Self {
            child,
            run_id,
            stdout: rx,
            stderr,
        }
    }

    /// The next line the process prints on stdout, if one comes within `deadline`.
    pub fn next_line(&self, deadline: Duration) -> Option<String> {
        self.stdout.recv_timeout(deadline).ok()
    }

    /// Wait for the process to end (at most `deadline`), returning its exit code and stderr.
    pub fn wait(mut self, deadline: Duration) -> (Option<i32>, String, String) {
        let status = wait_or_kill(
            &mut self.child,
            deadline,
            &format!("shoal run {}", self.run_id),
        );
        // The reader threads see end of file once the process is gone, each in its own time:
        // read until they have (a loaded machine may take a while), not what has arrived so far.
        let until = Instant::now() + Duration::from_secs(10);
        while std::sync::Arc::strong_count(&self.stderr) > 1 && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        let err = self.stderr_so_far();
        let mut out: Vec<String> = Vec::new();
        while let Ok(line) = self
            .stdout
            .recv_timeout(until.saturating_duration_since(Instant::now()))
        {
            out.push(line);
        }
        (status.code(), err, out.join("\n"))
    }

    /// What it has written to stderr so far.
    pub fn stderr_so_far(&self) -> String {
        self.stderr
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone()
    }

    pub fn signal(&self, sig: i32) {
        send_signal(self.child.id(), &sig.to_string());
    }
}

/// A test that fails half-way still stops its `shoal`.
impl Drop for Background {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Processes whose command line names `--run <id>` (the children of that run), as (pid, argv).
pub fn run_children(run_id: &str) -> Vec<(u32, Vec<String>)> {
    processes_where(|argv| argv.windows(2).any(|w| w[0] == "--run" && w[1] == run_id))
}

/// Live processes whose argv satisfies `wanted`, as (pid, argv). A zombie has an empty
/// cmdline, so this only sees live ones.
pub fn processes_where(wanted: impl Fn(&[String]) -> bool) -> Vec<(u32, Vec<String>)> {
    let mut out = Vec::new();
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in dir.filter_map(|e| e.ok()) {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(raw) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let argv: Vec<String> = raw
            .split(|&b| b == 0)
            .filter(|a| !a.is_empty())
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        if wanted(&argv) {
            out.push((pid, argv));
        }
    }
    out
}

/// Entries in /dev/shm that belong to run `run_id`.
pub fn shm_entries(run_id: &str) -> Vec<String> {
    let prefix = format!("shoal_{run_id}_");
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .filter_map(|e| e.file_name().into_string().ok())
                .filter(|n| n.starts_with(&prefix))
                .collect()
        })
        .unwrap_or_default()
}

/// Poll `cond` every 20 ms for at most `deadline`.
pub fn eventually(deadline: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let start = Instant::now();
    while start.elapsed() < deadline {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    cond()
}

/// `python3 ARGS` with the checkout's client package first on the path.
pub fn python(args: &[&str]) -> Command {
    let mut c = Command::new("python3");
    c.args(args)
        .env("PYTHONPATH", repo_path("python"))
        // No __pycache__ folders in the checkout.
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    c
}

/// x and y of every vehicle at every tick of a run's trajectory.csv.
pub fn trajectory_xy(dir: &Path) -> std::collections::BTreeMap<(u64, u32), (f64, f64)> {
    let text = std::fs::read_to_string(dir.join("trajectory.csv")).expect("trajectory.csv");
    let mut out = std::collections::BTreeMap::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let t: f64 = f[0].parse().expect("t");
        let id: u32 = f[1].parse().expect("id");
        let xy = (f[2].parse().expect("x"), f[3].parse().expect("y"));
        out.insert(((t / 0.01).round() as u64, id), xy);
    }
    out
}

/// Three followers in a line, 20 s, every tick recorded.
pub fn every_tick_scenario(dir: &Path) -> std::path::PathBuf {
    let mut s = String::from(
        "name = \"line-3\"\nseed = 1\ndt_s = 0.01\nduration_s = 20.0\n\n\
         [metrics]\nwindow_s = [0.0, 20.0]\n\n[output]\nrecord_every = 1\n\n\
         [control]\nreference = \"leader\"\n\n",
    );
    for (id, kind, model, z) in [
        (1, "usv", "otter", 0.0),
        (2, "auv", "remus100", 15.0),
        (3, "usv", "otter", 0.0),
    ] {
        s.push_str(&format!(
            "[[vehicle]]\nid = {id}\nname = \"{} {id}\"\nkind = \"{kind}\"\nmodel = \"{model}\"\n\
             offset_ned_m = [-20.0, {:?}, {z:?}]\nspread_m = 5.0\n\n",
            kind.to_uppercase(),
            20.0 * (id as f64 - 2.0)
        ));
    }
    let path = dir.join("line-3.toml");
    std::fs::write(&path, s).expect("scenario");
    path
}

/// A child process the test owns: killed and reaped if the test ends before it does, so that a
/// failed assertion leaves nothing running.
pub struct Reaped(Option<std::process::Child>);

impl Reaped {
    /// Own `child`.
    pub fn new(child: std::process::Child) -> Self {
        Self(Some(child))
    }

    /// Its pid.
    pub fn id(&self) -> u32 {
        self.0.as_ref().map_or(0, std::process::Child::id)
    }

    /// The child itself (to wait for it).
    pub fn child(&mut self) -> &mut std::process::Child {
        self.0
            .as_mut()
            .expect("a reaped child is gone only once dropped")
    }

    /// Wait for it and collect what it printed.
    pub fn output(mut self) -> Output {
        let child = self
            .0
            .take()
            .expect("a reaped child is gone only once dropped");
        child.wait_with_output().expect("the child's output")
    }
}

impl Drop for Reaped {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Check every line a tap printed with `--precise` (`tick K t T s | ID KIND x X y Y | …`)
/// against the run's `trajectory.csv` in `dir`, bit for bit, `vehicles` to a line; returns how
/// many lines (ticks) it read.
pub fn tap_lines_match_trajectory(stdout: &str, dir: &Path, vehicles: usize) -> usize {
    let recorded = trajectory_xy(dir);
    let mut ticks = 0;
    for line in stdout.lines() {
        let mut parts = line.split(" | ");
        let tick: u64 = parts
            .next()
            .and_then(|h| h.split_whitespace().nth(1))
            .and_then(|t| t.parse().ok())
            .unwrap_or_else(|| panic!("not a tap line: {line}"));
        let mut seen = 0;
        for v in parts {
            let f: Vec<&str> = v.split_whitespace().collect();
            let id: u32 = f[0].parse().expect("id");
            let read: (f64, f64) = (f[3].parse().expect("x"), f[5].parse().expect("y"));
            let row = recorded
                .get(&(tick, id))
                .unwrap_or_else(|| panic!("tick {tick} vehicle {id} is not in trajectory.csv"));
            assert_eq!(read, *row, "tick {tick} vehicle {id}");
            seen += 1;
        }
        assert_eq!(seen, vehicles, "tick {tick}: {line}");
        ticks += 1;
    }
    ticks
}
