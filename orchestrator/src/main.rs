//! The `shoal` command line (SPEC §6). Every error is one line on stderr; exit codes: 0 ok,
//! 2 invalid input (nothing started), 3 runtime failure, 130 SIGINT, 143 SIGTERM.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use shoal_orchestrator::bench;
use shoal_orchestrator::processes::control::ChildRole;
use shoal_orchestrator::processes::engine::Pace;
use shoal_orchestrator::processes::roles;
use shoal_orchestrator::run::{self, EngineKind, RunEnd, RunRequest, Stop};
use shoal_orchestrator::scenario::Scenario;

#[derive(Parser)]
#[command(
    name = "shoal",
    version,
    about = "Multi-process USV-AUV swarm simulator: DAFTC formation control over iceoryx2"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario (the embedded paper scenario if none is given).
    Run {
        /// Scenario TOML file.
        scenario: Option<PathBuf>,
        #[arg(long, value_enum, default_value_t = EngineKind::Processes)]
        engine: EngineKind,
        /// max (as fast as possible), realtime, or a factor such as 5x (process engine).
        #[arg(long, default_value = "max")]
        pace: String,
        /// Replace the scenario's seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Shorten (or lengthen) the run to S seconds; the metrics window is clipped.
        #[arg(long, value_name = "S")]
        duration: Option<f64>,
        /// Merge a file of [[fault]] entries into the scenario.
        #[arg(long, value_name = "FILE")]
        faults: Option<PathBuf>,
        /// Run folder (created, or an existing empty folder).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Write into a non-empty --out folder.
        #[arg(long)]
        force: bool,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Validate a scenario and print its resolved summary.
    Check {
        /// Scenario TOML file.
        scenario: PathBuf,
    },
    /// Benchmarks: the communication path, the lockstep, the channel. Prints a table, or one JSON
    /// document with --json.
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
    /// Role: the far end of a `shoal bench comm` measurement.
    #[command(hide = true, name = "bench-peer")]
    BenchPeer {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// List the running simulations (process engine) with their run ids.
    Ps,
    /// Inject a fault into a running simulation: `kind=bias target="AUV 4" channel=yaw value=5`
    /// or a file of [[fault]] entries. It starts at the next tick boundary (or at its at_s).
    Inject { run_id: String, fault: String },
    /// Role: the plant process of a run (started by `shoal run`).
    #[command(hide = true)]
    Plant {
        #[arg(long)]
        run: String,
    },
    /// Role: the channel process of a run (started by `shoal run`).
    #[command(hide = true)]
    Channel {
        #[arg(long)]
        run: String,
    },
    /// Role: the agent process of node ID of a run (started by `shoal run`).
    #[command(hide = true)]
    Agent {
        #[arg(long)]
        id: u32,
        #[arg(long)]
        run: String,
    },
    /// Run the paper scenario under every trigger setting in both reference modes and write the
    /// paper-vs-Shoal comparison (docs/reproduction.md).
    Reproduce {
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Markdown file to write.
        #[arg(long, default_value = "docs/reproduction.md")]
        out: PathBuf,
    },
}

#[derive(Subcommand)]
enum BenchWhat {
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
}

/// One-line error, exit 2: bad input, nothing started.
fn invalid(msg: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {msg}");
    ExitCode::from(2)
}

fn load(path: Option<&PathBuf>) -> Result<Scenario, ExitCode> {
    match path {
        Some(p) => Scenario::load(p).map_err(invalid),
        None => Scenario::paper().map_err(invalid),
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            // Help and version are not errors; clap's usage errors exit 2 like any bad input.
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    match cli.command {
        Command::Check { scenario } => match Scenario::load(&scenario) {
            Ok(sc) => {
                println!("{}", sc.summary());
                println!("ok: {} is valid", scenario.display());
                ExitCode::SUCCESS
            }
            Err(e) => invalid(e),
        },
        Command::Reproduce { seed, out } => reproduce_command(seed, &out),
        Command::BenchPeer { args } => {
            ExitCode::from(bench::comm::peer_main(&args).clamp(0, 255) as u8)
        }
        Command::Bench { what } => bench_command(what),
        Command::Ps => ExitCode::from(shoal_orchestrator::processes::live::ps_main()),
        Command::Inject { run_id, fault } => ExitCode::from(
            shoal_orchestrator::processes::live::inject_main(&run_id, &fault),
        ),
        Command::Plant { run } => ExitCode::from(roles::main("plant", ChildRole::Plant, &run)),
        Command::Channel { run } => {
            ExitCode::from(roles::main("channel", ChildRole::Channel, &run))
        }
        Command::Agent { id, run } => {
            ExitCode::from(roles::main("agent", ChildRole::Agent { id }, &run))
        }
        Command::Run {
            scenario,
            engine,
            pace,
            seed,
            duration,
            faults,
            out,
            force,
            quiet,
        } => {
            let pace = match Pace::parse(&pace) {
                Ok(p) => p,
                Err(e) => return invalid(e),
            };
            let mut sc = match load(scenario.as_ref()) {
                Ok(s) => s,
                Err(code) => return code,
            };
            if let Some(f) = &faults
                && let Err(e) = sc.merge_faults_file(f)
            {
                return invalid(e);
            }
            if let Some(s) = seed
                && let Err(e) = sc.set_seed(s)
            {
                return invalid(e);
            }
            let mut notes = Vec::new();
            if let Some(d) = duration {
                match sc.clip_duration(d) {
                    Ok(n) => notes = n,
                    Err(e) => return invalid(e),
                }
            }
            let req = RunRequest {
                scenario: sc,
                engine,
                pace,
                out,
                force,
                quiet,
                notes,
            };
            run_command(req)
        }
    }
}

fn run_command(req: RunRequest) -> ExitCode {
    let run_id = run::new_run_id();
    let dir = match run::prepare_dir(req.out.as_deref(), req.force, &req.scenario.name, &run_id) {
        Ok(d) => d,
        Err(e) => return invalid(e),
    };
    let stop = match Stop::install() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(3);
        }
    };
    println!("run {run_id}");
    for n in &req.notes {
        println!("note: {n}");
    }
    match run::execute(&req, &dir, &run_id, &stop) {
        Ok(RunEnd::Done(m)) => {
            run::print_summary(&m, &dir);
            ExitCode::SUCCESS
        }
        Ok(RunEnd::Signalled(code)) => {
            eprintln!(
                "error: interrupted; the recording in {} is complete up to the last tick",
                dir.display()
            );
            ExitCode::from(code as u8)
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(3)
        }
    }
}

fn reproduce_command(seed: u64, out: &std::path::Path) -> ExitCode {
    use shoal_orchestrator::reproduce;
    let mut base = match Scenario::paper() {
        Ok(s) => s,
        Err(e) => return invalid(e),
    };
    if let Err(e) = base.set_seed(seed) {
        return invalid(e);
    }
    let stop = match Stop::install() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(3);
        }
    };
    let runs = reproduce::runs_dir(seed);
    let results = match reproduce::run_grid(&base, &reproduce::grid(), &runs, &stop) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(if stop.requested() {
                stop.exit_code() as u8
            } else {
                3
            });
        }
    };
    let command = format!("shoal reproduce --seed {seed} --out {}", out.display());
    let doc = reproduce::render(&results, seed, &command);
    if let Err(e) = std::fs::write(out, doc) {
        eprintln!("error: {}: {e}", out.display());
        return ExitCode::from(3);
    }
    println!(
        "wrote {} ({} runs in {})",
        out.display(),
        results.len(),
        runs.display()
    );
    ExitCode::SUCCESS
}

fn bench_command(what: BenchWhat) -> ExitCode {
    use std::io::IsTerminal;
    let stop = match Stop::install() {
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
            match bench::comm::run_until(&opts, &|| !stop.requested()) {
                Ok(report) => {
                    if json {
                        println!("{}", report.to_json());
                    } else {
                        print!("{}", report.table());
                    }
                    ExitCode::SUCCESS
                }
                Err(e) if e.is::<bench::comm::Interrupted>() => {
                    ExitCode::from(stop.exit_code() as u8)
                }
                Err(e) => {
                    eprintln!("error: {e:#}");
                    ExitCode::from(3)
                }
            }
        }
    }
}
