//! Running simulations on this machine: one small JSON file per process-engine run, for
//! `shoal ps` and `shoal inject`, and for cleaning up after runs that died without doing it
//! themselves (their iceoryx2 files are under a prefix only that run uses, so nothing else would
//! ever remove them).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};
pub use shoal_transport::ipc::{iox_prefix, iox_root, remove_iox_files};

/// What `shoal ps` shows about a run, rewritten by its orchestrator as it goes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunEntry {
    /// The run id: its iceoryx2 prefix and the entry's file name.
    pub run_id: String,
    /// The orchestrator's pid.
    pub pid: u32,
    /// `/proc/<pid>/stat` start time, so a recycled pid is not mistaken for the run.
    pub(crate) pid_start: u64,
    /// The scenario's name.
    pub scenario: String,
    /// The pace as `shoal run --pace` spells it (`max`, `realtime`, `5x`).
    pub pace: String,
    /// The run folder.
    pub out_dir: String,
    /// K, the run's ticks.
    pub ticks: u64,
    /// Tick length, s.
    pub dt: f64,
    /// The recorder's next tick at the last heartbeat (every tick before it is recorded).
    pub tick: u64,
    /// Wall-clock start, s since the Unix epoch (entries are listed in this order).
    pub(crate) started_unix_s: f64,
    /// The process protocol it speaks (`shoal_protocol::PROTOCOL_VERSION`; 0: written by a
    /// Shoal from before the version existed).
    #[serde(default)]
    pub protocol_version: u32,
    /// Its vehicles (closed-loop and open-loop), in id order.
    #[serde(default)]
    pub vehicles: Vec<RunVehicle>,
}

/// One vehicle of a running simulation, as `shoal ps --json` lists it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunVehicle {
    /// Its id (its agent's id, and its plant index's key).
    pub id: u32,
    /// Its name in the scenario.
    pub name: String,
    /// `usv` or `auv`.
    pub kind: shoal_protocol::VehicleKind,
    /// Driven by an agent outside the run (not yet possible: always false).
    pub external: bool,
}

/// `<tmp>/shoal/runs`.
pub(crate) fn registry_dir() -> PathBuf {
    std::env::temp_dir().join("shoal").join("runs")
}

fn entry_path(run_id: &str) -> PathBuf {
    registry_dir().join(format!("{run_id}.json"))
}

/// Start time of a process from `/proc/<pid>/stat` (field 22), if it is alive.
pub(crate) fn process_start(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command may contain spaces and parentheses: fields start after the last ')'.
    let rest = stat.rsplit_once(')')?.1;
    rest.split_whitespace().nth(19)?.parse().ok()
}

/// Whether process `pid` exists and has not ended (a zombie, dead but not reaped, has).
pub(crate) fn pid_alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|stat| {
            let state = stat
                .rsplit_once(')')?
                .1
                .split_whitespace()
                .next()?
                .chars()
                .next()?;
            Some(!matches!(state, 'Z' | 'X' | 'x'))
        })
        .unwrap_or(false)
}

impl RunEntry {
    /// Whether its orchestrator is still running (same pid, same start time).
    pub fn alive(&self) -> bool {
        process_start(self.pid) == Some(self.pid_start)
    }

    /// Write atomically (readers never see half a file).
    pub(crate) fn store(&self) -> std::io::Result<()> {
        let dir = registry_dir();
        std::fs::create_dir_all(&dir)?;
        let tmp = dir.join(format!(".{}.{}.tmp", self.run_id, std::process::id()));
        std::fs::write(
            &tmp,
            serde_json::to_vec_pretty(self).map_err(std::io::Error::other)?,
        )?;
        std::fs::rename(tmp, entry_path(&self.run_id))
    }
}

/// Remove the entry of a run (best effort).
pub(crate) fn remove_entry(run_id: &str) {
    let _ = std::fs::remove_file(entry_path(run_id));
}

/// Every registered run (alive or not).
pub fn entries() -> Vec<RunEntry> {
    let Ok(dir) = std::fs::read_dir(registry_dir()) else {
        return Vec::new();
    };
    let mut out: Vec<RunEntry> = dir
        .filter_map(|e| e.ok())
        .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
        .filter_map(|e| std::fs::read(e.path()).ok())
        .filter_map(|b| serde_json::from_slice(&b).ok())
        .collect();
    out.sort_by(|a, b| a.started_unix_s.total_cmp(&b.started_unix_s));
    out
}

/// Clean up after runs whose orchestrator is gone: registered ones, and any `shoal_<id>_…`
/// objects in /dev/shm whose run is not alive. Returns the run ids cleaned. A run registers
/// before it creates any file, and each candidate is checked against its own entry right before
/// removal, so a run starting concurrently is never mistaken for a dead one.
pub(crate) fn clean_stale() -> Vec<String> {
    let mut ids: Vec<String> = entries()
        .into_iter()
        .filter(|e| !e.alive())
        .map(|e| e.run_id)
        .collect();
    if let Ok(dir) = std::fs::read_dir("/dev/shm") {
        for e in dir.filter_map(|e| e.ok()) {
            let name = e.file_name();
            let Some(rest) = name.to_str().and_then(|n| n.strip_prefix("shoal_")) else {
                continue;
            };
            let Some(id) = rest.split('_').next() else {
                continue;
            };
            if id.len() == 8
                && id.chars().all(|c| c.is_ascii_hexdigit())
                && !ids.iter().any(|x| x == id)
            {
                ids.push(id.to_string());
            }
        }
    }
    ids.retain(|id| !entry_alive(id));
    for id in &ids {
        remove_iox_files(id);
        remove_entry(id);
    }
    ids
}

fn entry_alive(run_id: &str) -> bool {
    std::fs::read(entry_path(run_id))
        .ok()
        .and_then(|b| serde_json::from_slice::<RunEntry>(&b).ok())
        .is_some_and(|e| e.alive())
}

/// The registry entry of a live run, by id.
pub fn find_live(run_id: &str) -> Option<RunEntry> {
    entries()
        .into_iter()
        .find(|e| e.run_id == run_id && e.alive())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn own_process_start_is_readable_and_stable() {
        let me = std::process::id();
        let a = process_start(me).expect("own stat");
        assert_eq!(process_start(me), Some(a));
        assert_eq!(process_start(u32::MAX - 1), None);
    }
}
