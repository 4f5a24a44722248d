//! `shoal-orchestrator` owns what the orchestrator process does for a run: the scenario schema
//! and its validation, the run plan built from a scenario, `shoal run` with either engine, the
//! recorder and its sinks (CSV, digest, metrics, MCAP, the live view), the report and the
//! end-of-run summary, and live fault injection into a running swarm. The engines themselves live
//! in `shoal-engine` (inline) and `shoal-processes` (processes); the command line is the `shoal`
//! crate (`cli/`), and the lab (benches, sweeps, the reproduction study) is `shoal-lab`, which
//! only calls into this crate.

pub mod checks;
pub mod font;
pub mod hardware;
pub mod live;
pub mod metrics;
pub mod plan;
pub mod record;
pub mod report;
pub mod run;
pub mod scenario;
pub mod summary;
pub mod term;
