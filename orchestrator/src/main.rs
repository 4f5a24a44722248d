//! `shoal`, the command line of Shoal (the README lists its commands). Every error is one line on
//! stderr; exit codes: 0 ok, 2 invalid input (nothing started), 3 runtime failure, 130 SIGINT,
//! 143 SIGTERM.
//!
//! `shoal-orchestrator` owns the `shoal` command: the scenario schema and its validation, the
//! run plan built from a scenario, `shoal run` with either engine, the recorder and its sinks
//! (CSV, digest, metrics, MCAP), the report and the end-of-run summary, live fault injection on
//! the command line, and the lab (benches, sweeps, the reproduction study) in [`lab`].
//! The engines themselves live in `shoal-engine` (inline) and `shoal-processes` (processes).

mod checks;
mod font;
mod hardware;
mod lab;
mod live;
mod metrics;
mod plan;
mod record;
mod report;
mod run;
mod scenario;
mod summary;
mod term;

use crate::term::{out, out_nolf};
use std::path::PathBuf;
use std::process::ExitCode;

use crate::lab::bench;
use crate::run::{EngineKind, RunEnd, RunRequest};
use crate::scenario::Scenario;
use clap::{Parser, Subcommand};
use shoal_engine::Stop;
use shoal_processes::Pace;
use shoal_processes::control::ChildRole;
use shoal_processes::roles;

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
        #[arg(long, value_name = "S", allow_negative_numbers = true)]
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
        /// Skip the figures and report.html at the end.
        #[arg(long)]
        no_report: bool,
        /// Serve the run live to Foxglove (its WebSocket protocol) on ADDR, loopback by default;
        /// give an address as --live=HOST:PORT (port 0: any free port, printed).
        #[arg(
            long,
            value_name = "ADDR",
            num_args = 0..=1,
            require_equals = true,
            default_missing_value = crate::record::live::DEFAULT_ADDR
        )]
        live: Option<String>,
        /// Outside readers (taps, docs/protocol.md) each of states, records, channel-events and
        /// deliveries admits (process engine), at most 64.
        #[arg(long, value_name = "N", default_value_t = shoal_processes::ipc::DEFAULT_TAPS)]
        taps: usize,
        /// With --live: start the run only once a viewer subscribed to a topic.
        #[arg(long, requires = "live")]
        wait_viewer: bool,
        /// Drive vehicle NAME from outside (process engine; repeatable): the run starts no agent
        /// for it and waits for one to join (`shoal agent --join`, or your own, docs/protocol.md).
        #[arg(long, value_name = "NAME")]
        external: Vec<String>,
        /// How long start-up waits for each external vehicle's agent to join, s.
        #[arg(long, value_name = "S", default_value_t = shoal_processes::DEFAULT_JOIN_TIMEOUT.as_secs_f64())]
        join_timeout: f64,
        /// How long an external agent may take over one tick before the run declares it gone, s.
        #[arg(long, value_name = "S", default_value_t = shoal_processes::DEFAULT_TICK_TIMEOUT.as_secs_f64())]
        external_timeout: f64,
        /// Open the run to the network over zenoh at ENDPOINT (process engine; a build with the
        /// `zenoh` feature): its taps go out under shoal/<run id>/…, and an external vehicle's
        /// agent may join from another host with `shoal agent --join … --connect ENDPOINT`.
        #[arg(long, value_name = "ENDPOINT", num_args = 0..=1, require_equals = true,
              default_missing_value = DEFAULT_LISTEN)]
        listen: Option<String>,
    },
    /// Validate a scenario and print its resolved summary.
    Check {
        /// Scenario TOML file.
        scenario: PathBuf,
    },
    /// Benchmarks: the communication path, the lockstep, the channel, the live view. Prints a
    /// table, or one JSON document with --json.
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
    /// Role: one CPU-bound busy loop of `shoal bench lockstep --load N` (spins until killed;
    /// refuses to run unless PARENT is its parent, and dies with it).
    #[command(hide = true, name = "busy-loop")]
    BusyLoop {
        #[arg(long)]
        parent: u32,
    },
    /// Figures (PNG and SVG) and a self-contained report.html for a run folder.
    Report { run_dir: PathBuf },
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
    /// List the running simulations (process engine) with their run ids.
    Ps {
        /// One JSON document: every run with its iceoryx2 prefix and root, protocol version and
        /// vehicles (docs/protocol.md).
        #[arg(long)]
        json: bool,
    },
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
    /// Drive an external vehicle of a running simulation with the built-in agent (DAFTC or open
    /// loop, as its scenario says): `shoal agent --join RUN_ID --vehicle NAME`.
    Agent {
        /// The run to join (`shoal ps` lists them).
        #[arg(long, value_name = "RUN_ID", requires = "vehicle", conflicts_with_all = ["id", "run"])]
        join: Option<String>,
        /// The vehicle to drive, by its scenario name (e.g. "USV 2").
        #[arg(long, value_name = "NAME", requires = "join")]
        vehicle: Option<String>,
        /// Role: the node id of an agent the orchestrator starts.
        #[arg(long, hide = true, requires = "run")]
        id: Option<u32>,
        /// Role: the run id of an agent the orchestrator starts.
        #[arg(long, hide = true, requires = "id")]
        run: Option<String>,
        /// Join over zenoh through the run's bridge at ENDPOINT (a run started with --listen;
        /// a build with the `zenoh` feature) instead of over this machine's shared memory.
        #[arg(long, value_name = "ENDPOINT", requires_all = ["join", "secret"])]
        connect: Option<String>,
        /// With --connect: the vehicle's secret, as the run printed it (vehicle-<id>:<password>).
        #[arg(long, value_name = "SECRET", requires = "connect")]
        secret: Option<String>,
        /// Test hook: the protocol version the join claims.
        #[arg(long, hide = true, default_value_t = shoal_protocol::PROTOCOL_VERSION)]
        protocol_version: u32,
    },
    /// Role: the zenoh bridge of a run opened with --listen (started by `shoal run`).
    #[command(hide = true)]
    Bridge {
        #[arg(long)]
        run: String,
        #[arg(long)]
        listen: String,
        #[arg(long)]
        users: PathBuf,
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
                out!("{}", sc.summary());
                // The plausibility notes and the feasibility verdict, as a run prints them.
                for note in checks::before_run(&sc) {
                    out!("note: {note}");
                }
                out!("ok: {} is valid", scenario.display());
                ExitCode::SUCCESS
            }
            Err(e) => invalid(e),
        },
        Command::Reproduce { seeds, out } => reproduce_command(&seeds, &out),
        Command::BenchPeer { args } => {
            ExitCode::from(bench::comm::peer_main(&args).clamp(0, 255) as u8)
        }
        Command::Bench { what } => bench_command(what),
        Command::BusyLoop { parent } => ExitCode::from(bench::lockstep::busy_loop_main(parent)),
        Command::Ps { json } => ExitCode::from(crate::live::ps_main(json)),
        Command::Sweep {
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
        Command::SweepMerge { dirs, out, force } => sweep_merge_command(&dirs, &out, force),
        Command::Report { run_dir } => match crate::report::write_report(&run_dir) {
            Ok(summary) => {
                out!(
                    "wrote {} ({} figures)",
                    summary.html.display(),
                    summary.figures.len()
                );
                ExitCode::SUCCESS
            }
            Err(e) => invalid(e),
        },
        Command::Inject { run_id, fault } => {
            ExitCode::from(crate::live::inject_main(&run_id, &fault))
        }
        Command::Plant { run } => ExitCode::from(roles::main("plant", ChildRole::Plant, &run)),
        Command::Bridge { run, listen, users } => bridge(&run, &listen, &users),
        Command::Channel { run } => {
            ExitCode::from(roles::main("channel", ChildRole::Channel, &run))
        }
        Command::Agent {
            join,
            vehicle,
            id,
            run,
            connect,
            secret,
            protocol_version,
        } => match (join, vehicle, id, run) {
            (Some(run_id), Some(vehicle), _, _) => match (connect, secret) {
                (Some(endpoint), Some(secret)) => {
                    remote_join(&run_id, &vehicle, &endpoint, &secret, protocol_version)
                }
                _ => ExitCode::from(roles::join_main(&run_id, &vehicle, protocol_version)),
            },
            (_, _, Some(id), Some(run)) => {
                ExitCode::from(roles::main("agent", ChildRole::Agent { id }, &run))
            }
            _ => invalid("agent: give --join RUN_ID --vehicle NAME (shoal ps lists the runs)"),
        },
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
            no_report,
            live,
            taps,
            wait_viewer,
            external,
            join_timeout,
            external_timeout,
            listen,
        } => {
            if listen.is_some() {
                if !cfg!(feature = "zenoh") {
                    return invalid(WITHOUT_ZENOH);
                }
                if engine == EngineKind::Inline {
                    return invalid(
                        "--listen needs the process engine (the bridge is a tap of its services); drop --engine inline",
                    );
                }
            }
            let pace = match Pace::parse(&pace) {
                Ok(p) => p,
                Err(e) => return invalid(e),
            };
            if taps > shoal_processes::ipc::MAX_TAPS {
                return invalid(format!(
                    "--taps {taps}: at most {} outside readers",
                    shoal_processes::ipc::MAX_TAPS
                ));
            }
            let live = match live.as_deref().map(str::parse::<std::net::SocketAddr>) {
                None => None,
                Some(Ok(a)) => Some(a),
                Some(Err(e)) => {
                    return invalid(format!(
                        "--live={}: not an address HOST:PORT ({e})",
                        live.unwrap_or_default()
                    ));
                }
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
            if engine == EngineKind::Processes {
                // The leader's agent and one per vehicle: refused before anything is created.
                let agents = sc.vehicles.len() as u64 + 1;
                let limits = shoal_processes::capacity::machine_limits();
                if let Err(e) = shoal_processes::capacity::check(agents, limits) {
                    return invalid(e);
                }
            }
            let external =
                match external_agents(&sc, &external, engine, join_timeout, external_timeout) {
                    Ok(x) => x,
                    Err(e) => return invalid(e),
                };
            notes.extend(checks::before_run(&sc));
            let req = RunRequest {
                scenario: sc,
                engine,
                pace,
                out,
                force,
                quiet,
                notes,
                report: !no_report,
                live,
                wait_viewer,
                listen: match listen {
                    None => None,
                    Some(endpoint) => {
                        match shoal_processes::access::Listen::new(&endpoint, &external.ids) {
                            Ok(l) => Some(l),
                            Err(e) => {
                                return invalid(format!("--listen: drawing its secrets: {e}"));
                            }
                        }
                    }
                },
                taps,
                external,
            };
            run_command(req)
        }
    }
}

/// The vehicles driven from outside: the scenario's `external = true` ones and every
/// `--external NAME`, with the two timeouts.
fn external_agents(
    sc: &Scenario,
    names: &[String],
    engine: EngineKind,
    join_timeout: f64,
    external_timeout: f64,
) -> Result<shoal_processes::ExternalAgents, String> {
    let mut ids: Vec<u32> = sc
        .vehicles
        .iter()
        .filter(|v| v.external)
        .map(|v| v.id)
        .collect();
    for name in names {
        let Some(v) = sc.vehicles.iter().find(|v| &v.name == name) else {
            let all: Vec<&str> = sc.vehicles.iter().map(|v| v.name.as_str()).collect();
            return Err(format!(
                "--external {name:?}: no such vehicle in {} (it has {})",
                sc.name,
                all.join(", ")
            ));
        };
        if !ids.contains(&v.id) {
            ids.push(v.id);
        }
    }
    ids.sort_unstable();
    if !ids.is_empty() && engine == EngineKind::Inline {
        return Err(
            "external vehicles need the process engine (an agent joins over iceoryx2); drop \
             --engine inline"
                .to_string(),
        );
    }
    if !ids.is_empty() {
        shoal_processes::check_externals(&crate::plan::build(sc), &ids)
            .map_err(|e| e.to_string())?;
    }
    let secs = |flag: &str, s: f64| {
        if s.is_finite() && s > 0.0 {
            Ok(std::time::Duration::from_secs_f64(s))
        } else {
            Err(format!("{flag} {s}: a time in seconds > 0"))
        }
    };
    Ok(shoal_processes::ExternalAgents {
        ids,
        join_timeout: secs("--join-timeout", join_timeout)?,
        tick_timeout: secs("--external-timeout", external_timeout)?,
    })
}

fn run_command(req: RunRequest) -> ExitCode {
    let run_id = run::new_run_id();
    let dir = match run::prepare_dir(req.out.as_deref(), req.force, &req.scenario.name, &run_id) {
        Ok(d) => d,
        Err(e) => return invalid(e),
    };
    let stop = match run::stop_on_signals() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(3);
        }
    };
    out!("run {run_id}");
    if let Some(l) = &req.listen {
        out!(
            "listen: zenoh on {}, keys shoal/{run_id}/…; taps connect with the secret {}",
            l.endpoint,
            l.tap
        );
    }
    for id in &req.external.ids {
        if let Some(v) = req.scenario.vehicles.iter().find(|v| v.id == *id) {
            let remote = match req.listen.as_ref().and_then(|l| Some((l, l.vehicle(*id)?))) {
                Some((l, secret)) => format!(" --connect {} --secret {secret}", l.endpoint),
                None => String::new(),
            };
            out!(
                "attach: {} is driven from outside; start its agent with: shoal agent --join {run_id} --vehicle {:?}{remote}",
                v.name,
                v.name
            );
        }
    }
    for n in &req.notes {
        out!("note: {n}");
    }
    match run::execute(&req, &dir, &run_id, &stop) {
        Ok(RunEnd::Done(m)) => {
            run::print_summary(&m, &dir, req.notes.len());
            if req.report {
                run::write_report(&dir);
            }
            ExitCode::SUCCESS
        }
        Ok(RunEnd::Stopped {
            exit_code,
            line,
            metrics,
        }) => {
            eprintln!("error: {line}");
            if req.report && metrics.is_some() {
                run::write_report(&dir);
            }
            ExitCode::from(exit_code)
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(3)
        }
    }
}

fn reproduce_command(seeds: &str, out: &std::path::Path) -> ExitCode {
    use crate::lab::{reproduce, sweep};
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

fn sweep_command(
    scenario: &str,
    seeds: &str,
    sets: &[String],
    duration: Option<f64>,
    out: Option<PathBuf>,
    force: bool,
    shard: Option<&str>,
) -> ExitCode {
    use crate::lab::{shard as shards, sweep};
    use std::io::IsTerminal;
    let shard = match shard.map(sweep::Shard::parse).transpose() {
        Ok(s) => s,
        Err(e) => return invalid(e),
    };
    let mut base = match if scenario == "paper" {
        Scenario::paper()
    } else {
        Scenario::load(std::path::Path::new(scenario))
    } {
        Ok(s) => s,
        Err(e) => return invalid(e),
    };
    if let Some(d) = duration
        && let Err(e) = base.clip_duration(d)
    {
        return invalid(e);
    }
    let seeds = match sweep::parse_seeds(seeds) {
        Ok(s) => s,
        Err(e) => return invalid(e),
    };
    let axes: Vec<sweep::Axis> = match sets.iter().map(|a| sweep::parse_set(a)).collect() {
        Ok(a) => a,
        Err(e) => return invalid(e),
    };
    let mut jobs = match sweep::plan(&base, &seeds, &sweep::settings(&axes)) {
        Ok(j) => j,
        Err(e) => return invalid(e),
    };
    let grid = sweep::Grid::new(scenario, &base, &seeds, sets, duration, jobs.len());
    // Of the whole plan, before the slicing: every shard of one sweep records the same one.
    let fingerprint = shard.map(|_| shards::fingerprint(&jobs));
    if let Some(s) = shard {
        jobs.retain(|j| s.owns(j.index));
    }
    let id = run::new_run_id();
    let dir = match run::prepare_dir(
        out.as_deref().or(Some(
            &PathBuf::from("runs").join(format!("sweep-{}-{id}", base.name)),
        )),
        force,
        &base.name,
        &id,
    ) {
        Ok(d) => d,
        Err(e) => return invalid(e),
    };
    if shard.is_some()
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
    let total = jobs.len();
    let slice = shard.map_or_else(String::new, |s| format!("shard {s}, {total} of "));
    out!(
        "sweep {id}: {slice}{} runs ({} settings × {} seeds) into {}",
        grid.runs,
        grid.runs / seeds.len().max(1),
        seeds.len(),
        dir.display()
    );
    let bar = std::io::stderr().is_terminal().then(|| {
        let b = indicatif::ProgressBar::new(total as u64);
        if let Ok(style) = indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} runs ETA {eta}",
        ) {
            b.set_style(style);
        }
        b
    });
    let runs = sweep::run(jobs, &stop, &|done, _| {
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
    // An interrupted sweep still writes the runs it finished, and says so in sweep.md.
    let interrupted = stop.requested();
    let done = runs.len();
    let note = match (shard, interrupted) {
        (None, false) => String::new(),
        (None, true) => format!("; interrupted after {done} of {total} runs"),
        (Some(s), false) => format!("; shard {s} of a {}-run sweep", grid.runs),
        (Some(s), true) => format!(
            "; shard {s} of a {}-run sweep, interrupted after {done} of its {total} runs",
            grid.runs
        ),
    };
    let md = match sweep::write_outputs(&dir, &runs, &axes, &grid.header(done, &note)) {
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

fn sweep_merge_command(dirs: &[PathBuf], out: &std::path::Path, force: bool) -> ExitCode {
    use crate::lab::{shard, sweep};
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

/// Where `shoal run --listen` listens when no endpoint is given: loopback only.
const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

const WITHOUT_ZENOH: &str = "this shoal was built without the zenoh feature: build it with \
                             `cargo build --release --features zenoh`";

#[cfg(feature = "zenoh")]
fn bridge(run_id: &str, listen: &str, users: &std::path::Path) -> ExitCode {
    ExitCode::from(shoal_processes::remote::bridge::main(run_id, listen, users))
}

#[cfg(not(feature = "zenoh"))]
fn bridge(_run_id: &str, _listen: &str, _users: &std::path::Path) -> ExitCode {
    invalid(WITHOUT_ZENOH)
}

#[cfg(feature = "zenoh")]
fn remote_join(
    run_id: &str,
    vehicle: &str,
    endpoint: &str,
    secret: &str,
    version: u32,
) -> ExitCode {
    ExitCode::from(shoal_processes::remote::remote_agent::main(
        run_id, vehicle, endpoint, secret, version,
    ))
}

#[cfg(not(feature = "zenoh"))]
fn remote_join(
    _run_id: &str,
    _vehicle: &str,
    _endpoint: &str,
    _secret: &str,
    _version: u32,
) -> ExitCode {
    invalid(WITHOUT_ZENOH)
}
