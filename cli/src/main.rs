//! `shoal`, the command line of Shoal (the README lists its commands): the orchestrator process
//! (`shoal run` and the product's commands, from `shoal-orchestrator`), every role it starts
//! (plant, channel, agent, bridge: `shoal-processes`), and the lab's commands (`shoal-lab`).
//! Every error is one line on stderr; exit codes: 0 ok, 2 invalid input (nothing started),
//! 3 runtime failure, 130 SIGINT, 143 SIGTERM.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use shoal_orchestrator::run::{self, EngineKind, RunEnd, RunRequest};
use shoal_orchestrator::scenario::Scenario;
use shoal_orchestrator::{checks, out};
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
    Run(RunArgs),
    /// Validate a scenario and print its resolved summary.
    Check {
        /// Scenario TOML file, or `paper`: the embedded paper scenario (unless a file of that
        /// name is here).
        scenario: PathBuf,
    },
    /// Figures (PNG and SVG) and a self-contained report.html for a run folder.
    Report { run_dir: PathBuf },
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
    Agent(AgentArgs),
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
    #[command(flatten)]
    Lab(shoal_lab::cli::LabCommand),
}

// No doc comment: clap would take it for the subcommand's about text instead of the variant's.
#[derive(clap::Args)]
struct RunArgs {
    /// Scenario TOML file, or `paper`: the embedded paper scenario (unless a file of that name
    /// is here; no scenario runs it too).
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
    /// give an address as --live=HOST:PORT, with the `=` (port 0: any free port, printed).
    // Some(None): given without a value, which means the default address.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, require_equals = true)]
    live: Option<Option<String>>,
    /// Outside readers (taps, docs/protocol.md) each of states, records, channel-events and
    /// deliveries admits (process engine), at most 64.
    #[arg(long, value_name = "N", default_value_t = shoal_transport::ipc::DEFAULT_TAPS)]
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
    /// agent may join from another host with `shoal agent --join … --connect ENDPOINT`. Give
    /// an endpoint as --listen=ENDPOINT, with the `=` (default: tcp/127.0.0.1:7447).
    // Some(None): given without a value, which means DEFAULT_LISTEN.
    #[arg(long, value_name = "ENDPOINT", num_args = 0..=1, require_equals = true)]
    listen: Option<Option<String>>,
}

// No doc comment, as for RunArgs.
#[derive(clap::Args)]
struct AgentArgs {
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
}

fn invalid(msg: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {msg}");
    ExitCode::from(2)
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
        Command::Run(args) => run_subcommand(args),
        Command::Check { scenario } => check_subcommand(&scenario),
        Command::Lab(lab) => shoal_lab::cli::run(lab),
        Command::Ps { json } => ExitCode::from(shoal_orchestrator::live::ps_main(json)),
        Command::Report { run_dir } => report_subcommand(&run_dir),
        Command::Inject { run_id, fault } => {
            ExitCode::from(shoal_orchestrator::live::inject_main(&run_id, &fault))
        }
        Command::Plant { run } => ExitCode::from(roles::main("plant", ChildRole::Plant, &run)),
        Command::Bridge { run, listen, users } => bridge(&run, &listen, &users),
        Command::Channel { run } => {
            ExitCode::from(roles::main("channel", ChildRole::Channel, &run))
        }
        Command::Agent(args) => agent_subcommand(args),
    }
}

fn check_subcommand(scenario: &Path) -> ExitCode {
    match Scenario::load_named(scenario) {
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
    }
}

fn report_subcommand(run_dir: &Path) -> ExitCode {
    match shoal_orchestrator::report::write_report(run_dir) {
        Ok(summary) => {
            out!(
                "wrote {} ({} figures)",
                summary.html.display(),
                summary.figures.len()
            );
            ExitCode::SUCCESS
        }
        Err(e) => invalid(e),
    }
}

/// `shoal agent`: one that joins a run from outside (over shared memory or, with --connect,
/// over zenoh), or the role of an agent the orchestrator started.
fn agent_subcommand(args: AgentArgs) -> ExitCode {
    match (args.join, args.vehicle, args.id, args.run) {
        (Some(run_id), Some(vehicle), _, _) => match (args.connect, args.secret) {
            (Some(endpoint), Some(secret)) => {
                remote_join(&run_id, &vehicle, &endpoint, &secret, args.protocol_version)
            }
            _ => ExitCode::from(roles::join_main(&run_id, &vehicle, args.protocol_version)),
        },
        (_, _, Some(id), Some(run)) => {
            ExitCode::from(roles::main("agent", ChildRole::Agent { id }, &run))
        }
        _ => invalid("agent: give --join RUN_ID --vehicle NAME (shoal ps lists the runs)"),
    }
}

fn run_subcommand(args: RunArgs) -> ExitCode {
    match run_request(args) {
        Ok(req) => run_command(req),
        Err(code) => code,
    }
}

/// Everything `shoal run` checks before it creates anything, in the order it reports it.
fn run_request(args: RunArgs) -> Result<RunRequest, ExitCode> {
    misplaced_value(&args).map_err(invalid)?;
    let listen = args
        .listen
        .clone()
        .map(|l| l.unwrap_or_else(|| DEFAULT_LISTEN.to_string()));
    if listen.is_some() {
        if !cfg!(feature = "zenoh") {
            return Err(invalid(WITHOUT_ZENOH));
        }
        if args.engine == EngineKind::Inline {
            return Err(invalid(
                "--listen needs the process engine (the bridge is a tap of its services); drop --engine inline",
            ));
        }
    }
    let pace = Pace::parse(&args.pace).map_err(invalid)?;
    if args.taps > shoal_transport::ipc::MAX_TAPS {
        return Err(invalid(format!(
            "--taps {}: at most {} outside readers",
            args.taps,
            shoal_transport::ipc::MAX_TAPS
        )));
    }
    let live = live_addr(args.live.as_ref()).map_err(invalid)?;
    let (sc, mut notes) = scenario_of(&args)?;
    let external = external_agents(
        &sc,
        &args.external,
        args.engine,
        args.join_timeout,
        args.external_timeout,
    )
    .map_err(invalid)?;
    notes.extend(checks::before_run(&sc));
    let listen = match listen {
        None => None,
        Some(endpoint) => Some(
            shoal_processes::access::Listen::new(&endpoint, &external.ids)
                .map_err(|e| invalid(format!("--listen: drawing its secrets: {e}")))?,
        ),
    };
    Ok(RunRequest {
        scenario: sc,
        engine: args.engine,
        pace,
        out: args.out,
        force: args.force,
        quiet: args.quiet,
        notes,
        report: !args.no_report,
        live,
        wait_viewer: args.wait_viewer,
        listen,
        taps: args.taps,
        external,
    })
}

/// Where `--live` serves, if it was given.
fn live_addr(live: Option<&Option<String>>) -> Result<Option<std::net::SocketAddr>, String> {
    let Some(addr) = live else {
        return Ok(None);
    };
    let addr = addr.as_deref().unwrap_or(LIVE_ADDR);
    addr.parse()
        .map(Some)
        .map_err(|e| format!("--live={addr}: not an address HOST:PORT ({e})"))
}

/// The scenario to run with `--faults`, `--seed` and `--duration` applied (and the notes
/// `--duration` has), if this machine can hold its processes.
fn scenario_of(args: &RunArgs) -> Result<(Scenario, Vec<String>), ExitCode> {
    let mut sc = match &args.scenario {
        Some(p) => Scenario::load_named(p),
        None => Scenario::paper(),
    }
    .map_err(invalid)?;
    if let Some(f) = &args.faults {
        sc.merge_faults_file(f).map_err(invalid)?;
    }
    if let Some(s) = args.seed {
        sc.set_seed(s).map_err(invalid)?;
    }
    let mut notes = Vec::new();
    if let Some(d) = args.duration {
        notes = sc.clip_duration(d).map_err(invalid)?;
    }
    if args.engine == EngineKind::Processes {
        // The leader's agent and one per vehicle: refused before anything is created.
        let agents = sc.vehicles.len() as u64 + 1;
        let limits = shoal_processes::capacity::machine_limits();
        shoal_processes::capacity::check(agents, limits).map_err(invalid)?;
    }
    Ok((sc, notes))
}

/// `--listen ENDPOINT` or `--live ADDR` with a space: both take an optional value, which needs
/// the `=`, so clap gave the flag its default and the value to the scenario. Caught when the
/// scenario is no file and its name looks like what the flag takes.
fn misplaced_value(args: &RunArgs) -> Result<(), String> {
    let Some(path) = &args.scenario else {
        return Ok(());
    };
    let (Some(value), false) = (path.to_str(), path.exists()) else {
        return Ok(());
    };
    let bare_listen = matches!(args.listen, Some(None));
    let bare_live = matches!(args.live, Some(None));
    let endpoint = ["tcp/", "tls/", "udp/"]
        .iter()
        .any(|p| value.starts_with(p));
    let flag = match (bare_listen, bare_live) {
        (true, true) if endpoint => "--listen",
        (true, true) if is_host_port(value) => "--live",
        (true, false) if endpoint || is_host_port(value) => "--listen",
        (false, true) if endpoint || is_host_port(value) => "--live",
        _ => return Ok(()),
    };
    Err(format!(
        "{flag} takes its value with '=': did you mean {flag}={value}?"
    ))
}

/// `127.0.0.1:8765`, `[::1]:8765` or `localhost:8765`.
fn is_host_port(s: &str) -> bool {
    if s.parse::<std::net::SocketAddr>().is_ok() {
        return true;
    }
    s.rsplit_once(':').is_some_and(|(host, port)| {
        !host.is_empty()
            && host
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '.' || c == '-')
            && port.parse::<u16>().is_ok()
    })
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
        shoal_processes::check_externals(&shoal_orchestrator::plan::build(sc), &ids)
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

/// Where `shoal run --listen` listens when no endpoint is given: loopback only.
const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

/// Where `shoal run --live` serves when no address is given.
const LIVE_ADDR: &str = shoal_orchestrator::record::live::DEFAULT_ADDR;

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
