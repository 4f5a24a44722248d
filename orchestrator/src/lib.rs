//! `shoal-orchestrator` owns the `shoal` command: scenario schema and validation, the run plan
//! that configures every core, the lockstep clock, the inline engine, process supervision,
//! recording, metrics and reports.

pub mod bench;
pub mod inline;
pub mod mcap_out;
pub mod metrics;
pub mod plan;
pub mod processes;
pub mod record;
pub mod report;
pub mod reproduce;
pub mod roster;
pub mod run;
pub mod scenario;
pub mod summary;
pub mod sweep;
