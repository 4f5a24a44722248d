//! The inline engine: the crate's one tick loop (`Lockstep`) in one thread, feeding a sink. It is
//! the reference the process engine must match bit for bit, the fast path for tests and sweeps,
//! and the baseline the process engine is measured against.

use std::time::Instant;

use crate::lockstep::{Lockstep, StepError};
use crate::phases::Probe;
use crate::plan::RunPlan;
use crate::sink::{LoopOutcome, TickSink};
use crate::stop::{Interrupted, Stop};

/// Why an inline run ended early.
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    /// A core failed.
    #[error(transparent)]
    Step(#[from] StepError),
    /// The sink failed (a full disk).
    #[error("writing the recording: {0}")]
    Sink(std::io::Error),
    /// The run's [`Stop`] was set.
    #[error(transparent)]
    Interrupted(#[from] Interrupted),
}

/// Ticks between looks at the stop token and the progress hook.
const POLL_TICKS: u64 = 256;

/// Run `plan` to the end, feeding `sink` ticks 0..K−1, with `probe` around every phase.
/// `progress(k)` is called every few hundred ticks.
pub fn run_probed(
    plan: &RunPlan,
    sink: &mut impl TickSink,
    stop: &Stop,
    probe: &mut impl Probe,
    mut progress: impl FnMut(u64),
) -> Result<LoopOutcome, EngineError> {
    let setup = Instant::now();
    let mut cores = Lockstep::new(plan)?;
    let startup_s = setup.elapsed().as_secs_f64();
    let started = Instant::now();
    for k in 0..plan.ticks {
        if k.is_multiple_of(POLL_TICKS) {
            stop.check()?;
            progress(k);
        }
        let out = cores.step(k, probe)?;
        sink.tick(k, out.records, out.events)?;
    }
    Ok(LoopOutcome {
        ticks: plan.ticks,
        wall_s: started.elapsed().as_secs_f64(),
        startup_s,
        final_states: cores.states().to_vec(),
        channel_digest: Some(cores.channel_digest()),
    })
}

/// [`run_probed`] with no probe.
pub fn run(
    plan: &RunPlan,
    sink: &mut impl TickSink,
    stop: &Stop,
    progress: impl FnMut(u64),
) -> Result<LoopOutcome, EngineError> {
    run_probed(plan, sink, stop, &mut (), progress)
}

// By hand rather than `#[from]`, which would make the I/O error also the error's source: the
// one-line report (`{e:#}`) would then print its text twice.
impl From<std::io::Error> for EngineError {
    fn from(e: std::io::Error) -> Self {
        EngineError::Sink(e)
    }
}
