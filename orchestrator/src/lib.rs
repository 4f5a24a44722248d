//! `shoal-orchestrator` owns the `shoal` command: scenario schema and validation, the lockstep
//! clock, the inline engine, process supervision, recording, metrics and reports.
