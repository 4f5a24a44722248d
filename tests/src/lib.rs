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
    bin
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
                let _ = child.kill();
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
