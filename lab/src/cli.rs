//! The lab's subcommands of `shoal` (bench, sweep, sweep-merge, reproduce, and the hidden roles
//! the benches start: the far end of `shoal bench comm` and the busy loops of `--load`). The
//! `shoal` binary flattens [`LabCommand`] into its own command set and hands it to [`run`].

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Subcommand;
use shoal_engine::Stop;
use shoal_orchestrator::run;
use shoal_orchestrator::scenario::Scenario;
use shoal_orchestrator::{out, out_nolf};

use crate::bench;

/// The lab's subcommands.
#[derive(Subcommand)]
pub enum LabCommand {
    /// Benchmarks: the communication path, the lockstep, the channel, the live view. Prints a
    /// table, or one JSON document with --json.
    Bench {
        /// What to measure.
        #[command(subcommand)]
        what: BenchWhat,
    },
    /// Role: the far end of a `shoal bench comm` measurement.
    #[command(hide = true, name = "bench-peer")]
    BenchPeer {
        /// The measurement to serve, as `shoal bench comm` passes it: `comm`, then its
        /// KEY=VALUE settings (transport, payload, wait, …).
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Role: one CPU-bound busy loop of `shoal bench lockstep --load N` (spins until killed;
    /// refuses to run unless PARENT is its parent, and dies with it).
    #[command(hide = true, name = "busy-loop")]
    BusyLoop {
        /// Process id of the bench that started this loop: it must be this process's parent, and
        /// the loop exits when that process does.
        #[arg(long, value_name = "PID")]
        parent: u32,
    },
    /// Run a grid of settings × seeds on the inline engine (all cores): sweep.csv (one row per
    /// run) and sweep.md (mean ± sd per setting).
    Sweep {
        /// Scenario TOML file ("paper" for the embedded one).
        scenario: String,
        /// Seeds, A..B inclusive.
        #[arg(long, default_value = "1..20")]
        seeds: String,
        /// KEY=V1,V2,… (repeatable): every combination is run.
        #[arg(long = "set", value_name = "KEY=VALUES")]
        sets: Vec<String>,
        /// Shorten every run to S seconds.
        #[arg(long, value_name = "S", allow_negative_numbers = true)]
        duration: Option<f64>,
        /// Output folder (default runs/sweep-<scenario>-<id>/).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Write into a non-empty --out folder.
        #[arg(long)]
        force: bool,
        /// Run only slice K of N of the grid (K from 1 to N: runs i with i % N = K - 1) and
        /// write shard.json beside sweep.csv and sweep.md, for `shoal sweep-merge`.
        #[arg(long, value_name = "K/N")]
        shard: Option<String>,
    },
    /// Merge the folders of `shoal sweep … --shard K/N`, every K once, into the sweep.csv and
    /// sweep.md the sweep run in one go writes.
    SweepMerge {
        /// Shard folders (each holds a shard.json).
        #[arg(value_name = "DIR", required = true)]
        dirs: Vec<PathBuf>,
        /// Output folder (created, or an existing empty folder).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Write into a non-empty --out folder.
        #[arg(long)]
        force: bool,
    },
    /// The paper-vs-Shoal study over many seeds (Table 2 as mean ± sd, every trigger and hold,
    /// a DETM parameter sweep, probes): writes docs/reproduction.md.
    Reproduce {
        /// Seeds, A..B inclusive.
        #[arg(long, default_value = "1..20")]
        seeds: String,
        /// Markdown file to write.
        #[arg(long, default_value = "docs/reproduction.md")]
        out: PathBuf,
    },
}

/// What `shoal bench` measures.
#[derive(Subcommand)]
pub enum BenchWhat {
    /// Latency and throughput of iceoryx2 against a Unix socket and crossbeam, 64 B to 1 MiB.
    Comm {
        /// One JSON document instead of the table.
        #[arg(long)]
        json: bool,
        /// A short run (< 20 s) for tests.
        #[arg(long)]
        quick: bool,
        /// Also place the two ends on the same core and on different cores.
        #[arg(long)]
        pin: bool,
    },
    /// Ticks/s and per-tick latency of the process engine against the inline engine, 1 to 100
    /// followers and the paper scenario, and where the tick time goes.
    Lockstep {
        /// One JSON document instead of the table.
        #[arg(long)]
        json: bool,
        /// A short run (< 60 s) for tests: 1, 5 and 20 followers, few ticks, one repeat.
        #[arg(long)]
        quick: bool,
        /// Runs per case (default 5; 1 with --quick).
        #[arg(long, value_name = "N")]
        repeats: Option<usize>,
        /// Swarm sizes to run instead of 1,5,10,20,50,100 (--quick: 1,5,20), e.g. 1,5,200.
        #[arg(long, value_name = "LIST", value_delimiter = ',')]
        sizes: Option<Vec<usize>>,
        /// Then run every case again beside N CPU-bound busy loops (processes of their own,
        /// nice 0) and report loaded and quiet ticks/s and their ratio (0: no loaded phase).
        #[arg(long, value_name = "N", default_value_t = 0)]
        load: usize,
        /// Draw the figures (bench-*.png and .svg) into DIR and print the Markdown tables of
        /// BENCHMARKS.md instead of the table.
        #[arg(long, value_name = "DIR")]
        plot: Option<PathBuf>,
        /// With --plot: draw from this saved `shoal bench lockstep --json` instead of measuring.
        #[arg(long, value_name = "FILE", requires = "plot")]
        from: Option<PathBuf>,
        /// With --plot: saved `shoal bench comm --json` documents (e.g. one with --pin) for the
        /// latency-against-payload figure.
        #[arg(long, value_name = "FILE", requires = "plot")]
        comm: Vec<PathBuf>,
        /// With --plot: a saved `shoal bench channel --json` for its table and figure.
        #[arg(long, value_name = "FILE", requires = "plot")]
        channel: Option<PathBuf>,
    },
    /// Samples/s the channel routes through its delay queues with 100 agents at 10 Hz, in
    /// process (the channel core) and through the channel process of a real run.
    Channel {
        /// One JSON document instead of the table.
        #[arg(long)]
        json: bool,
        /// A short run (< 60 s) for tests.
        #[arg(long)]
        quick: bool,
    },
    /// Ticks/s of the paper run (process engine) with two taps on its records, one reading and
    /// one stopped, against the same run without a tap.
    Taps {
        /// One JSON document instead of the table.
        #[arg(long)]
        json: bool,
        /// A short run (< 30 s) for tests: the first 100 s, one repeat.
        #[arg(long)]
        quick: bool,
        /// Runs per row (default 3; 1 with --quick).
        #[arg(long, value_name = "N")]
        repeats: Option<usize>,
        /// The Python agent of the `USV 2 in Python` row, run as `python3 FILE RUN_ID`.
        #[arg(
            long,
            value_name = "FILE",
            default_value = "examples/python/pd_follower.py"
        )]
        python: PathBuf,
        /// Leave out the `USV 2 in Python` row.
        #[arg(long)]
        no_python: bool,
    },
    /// Ticks/s of the paper run with a stalled Foxglove viewer attached (`--live`) against the
    /// same run without a live view, on both engines.
    Live {
        /// One JSON document instead of the table.
        #[arg(long)]
        json: bool,
        /// A short run (< 30 s) for tests: the first 100 s, inline engine, one repeat.
        #[arg(long)]
        quick: bool,
        /// Runs per row (default 3; 1 with --quick).
        #[arg(long, value_name = "N")]
        repeats: Option<usize>,
    },
}

/// Run one lab subcommand to its exit status.
pub fn run(command: LabCommand) -> ExitCode {
    match command {
        LabCommand::Reproduce { seeds, out } => reproduce_command(&seeds, &out),
        LabCommand::BenchPeer { args } => {
            ExitCode::from(bench::comm::peer_main(&args).clamp(0, 255) as u8)
        }
        LabCommand::Bench { what } => bench_command(what),
        LabCommand::BusyLoop { parent } => ExitCode::from(bench::lockstep::busy_loop_main(parent)),
        LabCommand::Sweep {
            scenario,
            seeds,
            sets,
            duration,
            out,
            force,
            shard,
        } => sweep_command(
            &scenario,
            &seeds,
            &sets,
            duration,
            out,
            force,
            shard.as_deref(),
        ),
        LabCommand::SweepMerge { dirs, out, force } => sweep_merge_command(&dirs, &out, force),
    }
}

/// One-line error, exit 2: bad input, nothing started.
fn invalid(msg: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {msg}");
    ExitCode::from(2)
}

fn reproduce_command(seeds: &str, out: &std::path::Path) -> ExitCode {
    use crate::{reproduce, sweep};
    use std::io::IsTerminal;
    let seeds_list = match sweep::parse_seeds(seeds) {
        Ok(s) => s,
        Err(e) => return invalid(e),
    };
    let stop = match run::stop_on_signals() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(3);
        }
    };
    let bar = std::io::stderr()
        .is_terminal()
        .then(indicatif::ProgressBar::no_length);
    let results = match reproduce::run_study(&seeds_list, &stop, &|section, done, total| {
        if let Some(b) = &bar {
            b.set_length(total as u64);
            b.set_position(done as u64);
            b.set_message(section.to_string());
        } else if done == total {
            eprintln!("reproduce: {section}: {total} runs done");
        }
    }) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(if stop.requested() {
                stop.exit_code() as u8
            } else {
                3
            });
        }
    };
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let command = format!("shoal reproduce --seeds {seeds} --out {}", out.display());
    if let Err(e) = std::fs::write(out, reproduce::render(&results, &command)) {
        eprintln!("error: {}: {e}", out.display());
        return ExitCode::from(3);
    }
    out!("wrote {}", out.display());
    ExitCode::SUCCESS
}

/// `--load N` beyond this is a typo, not a load: it would fork that many spinning processes.
const MAX_BUSY_LOOPS: usize = 64;

fn bench_command(what: BenchWhat) -> ExitCode {
    use std::io::IsTerminal;
    let stop = match run::stop_on_signals() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(3);
        }
    };
    match what {
        BenchWhat::Comm { json, quick, pin } => {
            let opts = bench::comm::CommOpts {
                quick,
                pin,
                progress: !json && std::io::stderr().is_terminal(),
                ..Default::default()
            };
            bench_outcome(bench::comm::run_until(&opts, &stop), &stop, |r| {
                Ok(if json { r.to_json() + "\n" } else { r.table() })
            })
        }
        BenchWhat::Lockstep {
            json,
            quick,
            repeats,
            sizes,
            load,
            plot,
            from,
            comm,
            channel,
        } => {
            if let (Some(dir), Some(file)) = (&plot, &from) {
                return match bench::plots::from_files(dir, file, &comm, channel.as_deref()) {
                    Ok(markdown) => {
                        out_nolf!("{markdown}");
                        ExitCode::SUCCESS
                    }
                    Err(e) => invalid(format!("{e:#}")),
                };
            }
            if sizes.as_ref().is_some_and(|v| v.contains(&0)) {
                return invalid("--sizes: every size must be at least 1 follower");
            }
            if load > MAX_BUSY_LOOPS {
                return invalid(format!(
                    "--load {load}: at most {MAX_BUSY_LOOPS} busy loops (each keeps a CPU busy)"
                ));
            }
            let opts = bench::lockstep::LockstepOpts {
                quick,
                repeats,
                sizes,
                load,
                progress: !json && std::io::stderr().is_terminal(),
                ..Default::default()
            };
            bench_outcome(
                bench::lockstep::run_until(&opts, &stop),
                &stop,
                |r| match &plot {
                    Some(dir) => bench::plots::draw(dir, r, &comm, channel.as_deref()),
                    None if json => Ok(r.to_json() + "\n"),
                    None => Ok(r.table()),
                },
            )
        }
        BenchWhat::Channel { json, quick } => {
            let opts = bench::channel::ChannelOpts {
                quick,
                progress: !json && std::io::stderr().is_terminal(),
                ..Default::default()
            };
            bench_outcome(bench::channel::run_until(&opts, &stop), &stop, |r| {
                Ok(if json { r.to_json() + "\n" } else { r.table() })
            })
        }
        BenchWhat::Live {
            json,
            quick,
            repeats,
        } => {
            let opts = bench::live::LiveOpts {
                quick,
                repeats,
                progress: !json && std::io::stderr().is_terminal(),
            };
            bench_outcome(bench::live::run_until(&opts, &stop), &stop, |r| {
                Ok(if json { r.to_json() + "\n" } else { r.table() })
            })
        }
        BenchWhat::Taps {
            json,
            quick,
            repeats,
            python,
            no_python,
        } => {
            let opts = bench::taps::TapsOpts {
                quick,
                repeats,
                progress: !json && std::io::stderr().is_terminal(),
                python_agent: (!no_python).then_some(python),
            };
            bench_outcome(bench::taps::run_until(&opts, &stop), &stop, |r| {
                Ok(if json { r.to_json() + "\n" } else { r.table() })
            })
        }
    }
}

/// Print a finished bench's `render`ing, or end as the error (exit 3) or the signal (130/143).
fn bench_outcome<R>(
    result: anyhow::Result<R>,
    stop: &Stop,
    render: impl FnOnce(&R) -> anyhow::Result<String>,
) -> ExitCode {
    match result.and_then(|r| render(&r)) {
        Ok(text) => {
            out_nolf!("{text}");
            ExitCode::SUCCESS
        }
        Err(e) if e.is::<shoal_engine::Interrupted>() => ExitCode::from(stop.exit_code() as u8),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(3)
        }
    }
}

/// A parsed `shoal sweep`: the grid and the jobs of this shard.
struct SweepPlan {
    base: Scenario,
    seeds: Vec<u64>,
    axes: Vec<crate::sweep::Axis>,
    jobs: Vec<crate::sweep::Job>,
    grid: crate::sweep::Grid,
    shard: Option<crate::sweep::Shard>,
    /// Of the whole plan, before the slicing: every shard of one sweep records the same one.
    fingerprint: Option<String>,
}

/// Parse the arguments and build every run's scenario, so that a mistake is refused before
/// anything runs.
fn plan_sweep(
    scenario: &str,
    seeds: &str,
    sets: &[String],
    duration: Option<f64>,
    shard: Option<&str>,
) -> Result<SweepPlan, String> {
    use crate::{shard as shards, sweep};
    let shard = shard.map(sweep::Shard::parse).transpose()?;
    let mut base =
        Scenario::load_named(std::path::Path::new(scenario)).map_err(|e| e.to_string())?;
    if let Some(d) = duration {
        base.clip_duration(d).map_err(|e| e.to_string())?;
    }
    let seeds = sweep::parse_seeds(seeds)?;
    let axes: Vec<sweep::Axis> = sets
        .iter()
        .map(|a| sweep::parse_set(a))
        .collect::<Result<_, _>>()?;
    let mut jobs = sweep::plan(&base, &seeds, &sweep::settings(&axes))?;
    let grid = sweep::Grid::new(scenario, &base, &seeds, sets, duration, jobs.len());
    let fingerprint = shard.map(|_| shards::fingerprint(&jobs));
    if let Some(s) = shard {
        jobs.retain(|j| s.owns(j.index));
    }
    Ok(SweepPlan {
        base,
        seeds,
        axes,
        jobs,
        grid,
        shard,
        fingerprint,
    })
}

fn sweep_command(
    scenario: &str,
    seeds: &str,
    sets: &[String],
    duration: Option<f64>,
    out: Option<PathBuf>,
    force: bool,
    shard: Option<&str>,
) -> ExitCode {
    use crate::shard as shards;
    let plan = match plan_sweep(scenario, seeds, sets, duration, shard) {
        Ok(p) => p,
        Err(e) => return invalid(e),
    };
    let id = run::new_run_id();
    let dir = match run::prepare_dir(
        out.as_deref().or(Some(
            &PathBuf::from("runs").join(format!("sweep-{}-{id}", plan.base.name)),
        )),
        force,
        &plan.base.name,
        &id,
    ) {
        Ok(d) => d,
        Err(e) => return invalid(e),
    };
    if plan.shard.is_some()
        && let Err(e) = shards::remove_stale(&dir)
    {
        return invalid(e);
    }
    let stop = match run::stop_on_signals() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(3);
        }
    };
    let total = plan.jobs.len();
    let slice = plan
        .shard
        .map_or_else(String::new, |s| format!("shard {s}, {total} of "));
    out!(
        "sweep {id}: {slice}{} runs ({} settings × {} seeds) into {}",
        plan.grid.runs,
        plan.grid.runs / plan.seeds.len().max(1),
        plan.seeds.len(),
        dir.display()
    );
    let SweepPlan {
        axes,
        jobs,
        grid,
        shard,
        fingerprint,
        ..
    } = plan;
    let runs = run_sweep_jobs(&id, jobs, &stop);
    // An interrupted sweep still writes the runs it finished, and says so in sweep.md.
    let interrupted = stop.requested();
    let done = runs.len();
    let note = sweep_note(shard, interrupted, done, total, grid.runs);
    let md = match crate::sweep::write_outputs(&dir, &runs, &axes, &grid.header(done, &note)) {
        Ok(md) => md,
        Err(e) => {
            eprintln!("error: {}: {e}", dir.display());
            return ExitCode::from(3);
        }
    };
    if let (Some(s), Some(fp)) = (shard, fingerprint) {
        // Written interrupted or not, so that a merge names an interrupted shard as such.
        let file = shards::ShardFile::new(grid, fp, s, interrupted, runs);
        if let Err(e) = shards::write(&dir, &file) {
            eprintln!("error: {e}");
            return ExitCode::from(3);
        }
    }
    if interrupted {
        let merge = if shard.is_some() {
            " (recorded as interrupted: sweep-merge refuses it)"
        } else {
            ""
        };
        eprintln!(
            "error: interrupted after {done} of {total} runs; they are in {}{merge}",
            dir.display()
        );
        return ExitCode::from(stop.exit_code() as u8);
    }
    out_nolf!("{md}");
    out!(
        "wrote {} and {}",
        dir.join("sweep.csv").display(),
        dir.join("sweep.md").display()
    );
    ExitCode::SUCCESS
}

/// Run the jobs with a progress bar on a terminal, else a line per finished run.
fn run_sweep_jobs(
    id: &str,
    jobs: Vec<crate::sweep::Job>,
    stop: &Stop,
) -> Vec<crate::sweep::SweepRun> {
    use std::io::IsTerminal;
    let total = jobs.len();
    let bar = std::io::stderr().is_terminal().then(|| {
        let b = indicatif::ProgressBar::new(total as u64);
        if let Ok(style) = indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} runs ETA {eta}",
        ) {
            b.set_style(style);
        }
        b
    });
    let runs = crate::sweep::run(jobs, stop, &|done, _| {
        if let Some(b) = &bar {
            b.set_position(done as u64);
        } else {
            // Into a log: one line per finished run, so that a long sweep shows it is alive.
            eprintln!("sweep {id}: {done} of {total} runs done");
        }
    });
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    runs
}

/// What sweep.md's header adds about a shard or an interruption.
fn sweep_note(
    shard: Option<crate::sweep::Shard>,
    interrupted: bool,
    done: usize,
    total: usize,
    grid_runs: usize,
) -> String {
    match (shard, interrupted) {
        (None, false) => String::new(),
        (None, true) => format!("; interrupted after {done} of {total} runs"),
        (Some(s), false) => format!("; shard {s} of a {grid_runs}-run sweep"),
        (Some(s), true) => format!(
            "; shard {s} of a {grid_runs}-run sweep, interrupted after {done} of its {total} runs"
        ),
    }
}

fn sweep_merge_command(dirs: &[PathBuf], out: &std::path::Path, force: bool) -> ExitCode {
    use crate::{shard, sweep};
    let mut files = Vec::with_capacity(dirs.len());
    for d in dirs {
        match shard::read(d) {
            Ok(f) => files.push((d.clone(), f)),
            Err(e) => return invalid(e),
        }
    }
    let (grid, runs) = match shard::merge(&files) {
        Ok(x) => x,
        Err(e) => return invalid(e),
    };
    // `merge` has parsed these already.
    let axes = match grid.axes() {
        Ok(a) => a,
        Err(e) => return invalid(e),
    };
    let dir = match run::prepare_dir(Some(out), force, &grid.scenario_name, "") {
        Ok(d) => d,
        Err(e) => return invalid(e),
    };
    let md = match sweep::write_outputs(&dir, &runs, &axes, &grid.header(runs.len(), "")) {
        Ok(md) => md,
        Err(e) => {
            eprintln!("error: {}: {e}", dir.display());
            return ExitCode::from(3);
        }
    };
    out_nolf!("{md}");
    out!(
        "wrote {} and {} ({} runs from {} shards)",
        dir.join("sweep.csv").display(),
        dir.join("sweep.md").display(),
        runs.len(),
        files.len()
    );
    ExitCode::SUCCESS
}
