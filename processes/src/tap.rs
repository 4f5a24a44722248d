//! A tap in Rust: a reader of a running simulation's `records` from outside its lockstep
//! (docs/protocol.md §7), on a thread of its own with its own iceoryx2 node. `shoal bench taps`
//! measures what taps cost a run with it; it is also the shortest Rust example of attaching to a
//! run by its id.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use shoal_protocol::VehicleRecord;
use shoal_transport::names;

use crate::registry;
use shoal_transport::ipc::{self, IpcError};

/// What a tap does once attached.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TapMode {
    /// Read every message as it comes (polling every millisecond).
    Read,
    /// Attach and never read: a reader that stopped.
    Hold,
}

/// What a tap saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TapReport {
    /// Whether it attached before it was told to stop.
    pub attached: bool,
    /// `records` messages read.
    pub messages: u64,
    /// The first and last tick read.
    pub ticks: Option<(u64, u64)>,
    /// Ticks between the first and the last read that it did not get.
    pub missed: u64,
}

/// Attach to run `run_id`'s `records` as soon as the run has created it, and read (or hold)
/// until `stop` is set. Fails only on an iceoryx2 error after attaching.
pub fn spawn(
    run_id: &str,
    mode: TapMode,
    stop: Arc<AtomicBool>,
) -> JoinHandle<Result<TapReport, IpcError>> {
    let run_id = run_id.to_string();
    std::thread::spawn(move || tap(&run_id, mode, &stop))
}

fn tap(run_id: &str, mode: TapMode, stop: &AtomicBool) -> Result<TapReport, IpcError> {
    let cfg = ipc::run_config(&registry::iox_prefix(run_id), &registry::iox_root(run_id))?;
    let mut report = TapReport::default();
    // The run creates its services after it registers; until then opening fails.
    let (_node, _service, sub) = loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(report);
        }
        let attached =
            ipc::run_node(&cfg, &format!("tap-{}", std::process::id())).and_then(|node| {
                let service = ipc::open_ticked::<VehicleRecord>(&node, names::RECORDS)?;
                let sub = ipc::subscriber(&service, "tap subscriber")?;
                Ok((node, service, sub))
            });
        match attached {
            Ok(t) => break t,
            Err(_) => std::thread::sleep(Duration::from_millis(2)),
        }
    };
    report.attached = true;
    while !stop.load(Ordering::Relaxed) {
        if mode == TapMode::Hold {
            std::thread::sleep(Duration::from_millis(10));
            continue;
        }
        match sub.receive().map_err(|e| IpcError::new("tap receive", e))? {
            Some(sample) => {
                let tick = sample.user_header().tick;
                report.messages += 1;
                report.ticks = Some(match report.ticks {
                    None => (tick, tick),
                    Some((first, _)) => (first, tick),
                });
            }
            None => std::thread::sleep(Duration::from_millis(1)),
        }
    }
    if let Some((first, last)) = report.ticks {
        report.missed = (last - first + 1).saturating_sub(report.messages);
    }
    Ok(report)
}
