//! The orchestrator's children: started by re-executing our own binary with a role subcommand,
//! in their own process group (a terminal Ctrl-C reaches only the orchestrator, which stops them
//! in order), killed with SIGKILL if the orchestrator itself dies, stderr kept in the run folder,
//! and always reaped.

use std::fs::File;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use crate::control::{ChildInit, ChildRole, send_init};

/// One running child.
pub(crate) struct ChildProc {
    /// What it runs.
    pub(crate) role: ChildRole,
    child: Child,
    /// Kept open for the life of the run: closing it tells the child we are gone.
    stdin: Option<ChildStdin>,
    /// Its stderr, `logs/<role>.log` in the run folder.
    log: PathBuf,
    /// Set once the child was reaped.
    pub(crate) status: Option<ExitStatus>,
    /// Whether its death is expected (a scripted `agent_crash`, or shutdown).
    pub(crate) expected_exit: bool,
    /// Whether it said it is ready (its ports are open); until then it is starting up and
    /// is not judged hung.
    pub(crate) joined: bool,
    /// Whether it said it has run its part (its last tick, or its scripted crash tick).
    pub(crate) said_done: bool,
}

/// The argv of a role: the role first, then its run handle (docs/design.md §6.1).
fn role_args(role: ChildRole, run_id: &str) -> Vec<String> {
    match role {
        ChildRole::Plant => vec!["plant".into(), "--run".into(), run_id.into()],
        ChildRole::Channel => vec!["channel".into(), "--run".into(), run_id.into()],
        ChildRole::Agent { id } => vec![
            "agent".into(),
            "--id".into(),
            id.to_string(),
            "--run".into(),
            run_id.into(),
        ],
    }
}

fn log_name(role: ChildRole) -> String {
    match role {
        ChildRole::Plant => "plant.log".into(),
        ChildRole::Channel => "channel.log".into(),
        ChildRole::Agent { id } => format!("agent-{id}.log"),
    }
}

impl ChildProc {
    /// Start `role` and hand it its start-up message.
    pub(crate) fn spawn(exe: &Path, logs: &Path, init: &ChildInit) -> std::io::Result<Self> {
        let log = logs.join(log_name(init.role));
        let err = File::options().create(true).append(true).open(&log)?;
        let mut cmd = Command::new(exe);
        cmd.args(role_args(init.role, &init.run_id))
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::from(err))
            .process_group(0);
        dies_with_us(&mut cmd);
        let mut child = cmd.spawn()?;
        let mut stdin = child.stdin.take();
        if let Some(s) = stdin.as_mut()
            && let Err(e) = send_init(s, init)
        {
            let _ = child.kill();
            let _ = child.wait();
            return Err(std::io::Error::other(e.to_string()));
        }
        Ok(Self {
            role: init.role,
            child,
            stdin,
            log,
            status: None,
            expected_exit: false,
            joined: false,
            said_done: false,
        })
    }

    /// Its pid.
    pub(crate) fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Reap if it exited; returns its status once known.
    pub(crate) fn poll(&mut self) -> Option<ExitStatus> {
        if self.status.is_none()
            && let Ok(Some(s)) = self.child.try_wait()
        {
            self.status = Some(s);
            self.stdin = None;
        }
        self.status
    }

    /// SIGKILL if not reaped yet; does not reap it (`poll` and `kill_and_reap` do).
    fn kill(&mut self) {
        if self.status.is_none() {
            let _ = self.child.kill();
        }
    }

    /// SIGKILL (if still running) and reap.
    pub(crate) fn kill_and_reap(&mut self) {
        self.kill();
        if self.status.is_none() {
            self.status = self.child.wait().ok();
        }
        self.stdin = None;
    }

    /// What the kernel says of it: its one-letter state (`/proc/<pid>/stat`) and the time it
    /// spent runnable but waiting for a CPU (`/proc/<pid>/schedstat`, absent on kernels built
    /// without it). None once it is gone.
    pub(crate) fn sched(&self) -> Option<(char, Option<u64>)> {
        let stat = std::fs::read_to_string(format!("/proc/{}/stat", self.pid())).ok()?;
        let state = proc_state(&stat)?;
        let run_delay = std::fs::read_to_string(format!("/proc/{}/schedstat", self.pid()))
            .ok()
            .and_then(|t| t.split_whitespace().nth(1)?.parse().ok());
        Some((state, run_delay))
    }

    /// The last non-empty line the child wrote to stderr (its one-line error, if it had one).
    pub(crate) fn last_error_line(&self) -> Option<String> {
        let text = std::fs::read_to_string(&self.log).ok()?;
        error_line(&text)
    }

    /// How it ended, for an error message: "exited with status 3", "was killed by signal 9
    /// (SIGKILL)".
    pub(crate) fn describe_exit(&self) -> String {
        use std::os::unix::process::ExitStatusExt;
        match self.status {
            None => "is still running".into(),
            Some(s) => match (s.code(), s.signal()) {
                (Some(c), _) => format!("exited with status {c}"),
                (None, Some(sig)) => format!("was killed by signal {sig} ({})", signal_name(sig)),
                _ => "ended".into(),
            },
        }
    }
}

fn signal_name(sig: i32) -> &'static str {
    match sig {
        libc::SIGKILL => "SIGKILL",
        libc::SIGTERM => "SIGTERM",
        libc::SIGINT => "SIGINT",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGABRT => "SIGABRT",
        libc::SIGBUS => "SIGBUS",
        _ => "signal",
    }
}

/// The child `cmd` starts dies with the orchestrator even if it is SIGKILLed (the stdin watch is
/// the second line of defence).
fn dies_with_us(cmd: &mut Command) {
    // SAFETY: prctl is async-signal-safe; this runs between fork and exec in the child.
    unsafe {
        cmd.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
}

/// The zenoh bridge of a run opened to the network (`shoal run --listen`): not part of the
/// lockstep, so not a `ChildProc`. It is started once the run's services exist, and stopped
/// (stdin closed, then SIGKILL after `grace`) before the run's files are removed.
pub(crate) struct BridgeProc {
    child: Child,
    stdin: Option<ChildStdin>,
    log: PathBuf,
}

/// The first word the bridge prints on stdout once it listens.
pub(crate) const BRIDGE_LISTENING: &str = "listening";

/// How long the bridge has to open its zenoh session and say it listens.
const BRIDGE_STARTUP: Duration = Duration::from_secs(15);

impl BridgeProc {
    /// Start `shoal bridge --run RUN_ID --listen ENDPOINT --users FILE` and wait until it
    /// listens; the error is the bridge's own one-line reason (from `logs/bridge.log`).
    pub(crate) fn start(
        exe: &Path,
        logs: &Path,
        run_id: &str,
        access: &crate::access::Listen,
    ) -> Result<Self, String> {
        // zenoh reads its user dictionary from a file: ours alone, and gone once the bridge
        // has opened its session (or failed to).
        let users = crate::registry::registry_dir().join(format!("{run_id}.zenoh-users"));
        let _ = std::fs::remove_file(&users);
        access
            .write_users(&users)
            .map_err(|e| format!("{}: {e}", users.display()))?;
        let started = Self::spawn(exe, logs, run_id, &access.endpoint, &users);
        let _ = std::fs::remove_file(&users);
        started
    }

    fn spawn(
        exe: &Path,
        logs: &Path,
        run_id: &str,
        listen: &str,
        users: &Path,
    ) -> Result<Self, String> {
        use std::io::{BufRead, BufReader};
        let log = logs.join("bridge.log");
        let err = File::options()
            .create(true)
            .append(true)
            .open(&log)
            .map_err(|e| format!("{}: {e}", log.display()))?;
        let mut cmd = Command::new(exe);
        cmd.args(["bridge", "--run", run_id, "--listen", listen, "--users"])
            .arg(users)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::from(err))
            .process_group(0);
        dies_with_us(&mut cmd);
        let mut child = cmd
            .spawn()
            .map_err(|e| format!("cannot start the zenoh bridge: {e}"))?;
        let stdin = child.stdin.take();
        let stdout = child.stdout.take();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut first = String::new();
            if let Some(out) = stdout {
                let _ = BufReader::new(out).read_line(&mut first);
            }
            let _ = tx.send(first);
        });
        let mut bridge = Self {
            child,
            stdin,
            log: log.clone(),
        };
        match rx.recv_timeout(BRIDGE_STARTUP) {
            Ok(line) if line.starts_with(BRIDGE_LISTENING) => Ok(bridge),
            outcome => {
                bridge.stop(Duration::ZERO);
                let why = std::fs::read_to_string(&log)
                    .ok()
                    .and_then(|t| error_line(&t))
                    .unwrap_or_else(|| match outcome {
                        Err(_) => format!(
                            "it did not listen within {:.0} s",
                            BRIDGE_STARTUP.as_secs_f64()
                        ),
                        Ok(_) => "it ended without a word".into(),
                    });
                Err(format!(
                    "the zenoh bridge could not listen on {listen}: {why}"
                ))
            }
        }
    }

    /// Its pid: the pid of every join it made for a remote agent.
    pub(crate) fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Its last `error:` line (why a remote agent's seat ended), if it wrote one.
    pub(crate) fn last_error_line(&self) -> Option<String> {
        let text = std::fs::read_to_string(&self.log).ok()?;
        error_line(&text).filter(|l| l.starts_with("error:"))
    }

    /// Close its stdin (the run is over), give it `grace` to leave, then SIGKILL; always reaps.
    pub(crate) fn stop(&mut self, grace: Duration) {
        self.stdin = None;
        let until = Instant::now() + grace;
        while Instant::now() < until {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for BridgeProc {
    fn drop(&mut self) {
        self.stop(Duration::ZERO);
    }
}

/// Ask every child to stop (SIGTERM), give them `grace` to exit, then SIGKILL and reap the rest.
pub(crate) fn shut_down(children: &mut [ChildProc], grace: Duration) {
    for c in children.iter_mut() {
        c.expected_exit = true;
        if c.poll().is_none() {
            // SAFETY: plain kill(2) on our own child's pid.
            unsafe {
                libc::kill(c.pid() as i32, libc::SIGTERM);
            }
        }
    }
    let until = Instant::now() + grace;
    while Instant::now() < until && children.iter_mut().any(|c| c.poll().is_none()) {
        std::thread::sleep(Duration::from_millis(5));
    }
    for c in children.iter_mut() {
        c.kill_and_reap();
    }
}

/// The state letter of a `/proc/<pid>/stat` line: the field after the command name, which is in
/// parentheses and may itself hold spaces and parentheses.
fn proc_state(stat: &str) -> Option<char> {
    let after = &stat[stat.rfind(')')? + 1..];
    after.trim_start().chars().next()
}

/// The line of a child's stderr that says why it failed: its one-line `error:`, or for a panic
/// the panic's message (not the backtrace that follows it).
fn error_line(text: &str) -> Option<String> {
    let lines: Vec<&str> = text.lines().map(str::trim).collect();
    if let Some(i) = lines.iter().rposition(|l| l.contains("panicked at")) {
        let message = lines.get(i + 1).copied().unwrap_or("");
        return Some(format!("panicked: {message}"));
    }
    lines
        .iter()
        .rev()
        .find(|l| !l.is_empty())
        .map(|l| l.to_string())
}

#[cfg(test)]
mod tests {
    use super::{error_line, proc_state};

    #[test]
    fn the_state_is_read_after_the_last_parenthesis() {
        assert_eq!(proc_state("812 (shoal) T 1 812 812 0 -1"), Some('T'));
        assert_eq!(proc_state("9 (a (b) c) S 1 9"), Some('S'));
        assert_eq!(proc_state("garbage"), None);
    }

    #[test]
    fn the_error_line_is_the_reason_not_the_backtrace() {
        assert_eq!(
            error_line("warning: x\nerror: agent 4: no states for tick 7\n\n").as_deref(),
            Some("error: agent 4: no states for tick 7")
        );
        let panic = "\nthread 'main' (37) panicked at src/x.rs:1:2:\noverflow when adding\nstack \
                     backtrace:\n   0: f\nnote: Some details are omitted\n";
        assert_eq!(
            error_line(panic).as_deref(),
            Some("panicked: overflow when adding")
        );
        assert_eq!(error_line(""), None);
    }
}
