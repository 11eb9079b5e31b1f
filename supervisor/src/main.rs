//! `supervisor`: the tsm-rt entry point (see `supervisor --help` and the README).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use tsm_core::Exit;
use tsm_model::scenario::Scenario;

#[derive(Parser, Debug)]
#[command(
    name = "supervisor",
    version,
    about = "tsm-rt: adaptive terminal sliding mode control of serial arms (the thesis's two-link arm, or any URDF arm of 1 to 7 joints), simulated in one process or run as a real-time multi-process stack"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// One process, no IPC, deterministic: plant, reference and law stepped in lockstep.
    Simulate {
        /// Scenario file (TOML).
        #[arg(long)]
        scenario: PathBuf,
        /// Output directory (created): trace.csv, summary.json, figures/.
        #[arg(long)]
        out: PathBuf,
        /// Override a scenario key, e.g. `--set plant.q0=[0.4,1.8]` (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Skip drawing figures/.
        #[arg(long)]
        no_figures: bool,
        /// Record the run into an MCAP file (Foxglove opens it; `replay` and `inspect` read it).
        #[arg(long, value_name = "FILE.mcap")]
        record: Option<PathBuf>,
    },
    /// Start plant-proc and controller-proc joined by iceoryx2 under NAME and supervise them.
    Run(Box<supervisor::run::RunArgs>),
    /// Ask the running stack NAME to change law at the next tick boundary.
    Switch {
        /// Stack name.
        #[arg(long)]
        name: String,
        /// Law to switch to: ch3 or ch4.
        #[arg(long)]
        law: tsm_core::LawId,
    },
    /// Active law, tick, rate, deadline misses and each process's health.
    Status {
        /// Stack name.
        #[arg(long)]
        name: String,
        /// Print one JSON object (state, mode, active_law, tick, health, ...) instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Latency and jitter percentiles so far.
    Stats {
        /// Stack name.
        #[arg(long)]
        name: String,
        /// Print one JSON object (the percentiles in ns) instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Orderly stop; the run's output directory is complete afterwards.
    Stop {
        /// Stack name.
        #[arg(long)]
        name: String,
    },
    /// The stacks running on this machine.
    List,
    /// A live terminal monitor of a running stack: state, timing, joints, faults; keys switch
    /// its law (`l`) and stop it (`s`).
    Top(supervisor::top::TopArgs),
    /// A recording at a glance: channels, message counts, time span, scenario, law switches.
    Inspect(supervisor::record::inspect::InspectArgs),
    /// Open-loop replay of a recording's states into a (changed) controller; diff of the torques.
    Replay(supervisor::record::replay::ReplayArgs),
    /// Rebuild summary.json (and figures/) of an output directory from its trace.csv.
    Summarize(supervisor::summarize::SummarizeArgs),
    /// The serial chain of a URDF, and its dynamics on given states (`--eval`).
    Model(supervisor::model::ModelArgs),
    /// A grid of runs over scenario keys, with latency margins.
    Sweep(supervisor::sweep::SweepArgs),
    /// The deadline-miss benchmark.
    Bench(tsm_bench::BenchArgs),
    /// The wire layouts a foreign process writes against (services, QoS, sample fields).
    Wire(supervisor::wire::WireArgs),
    /// The JSON Schema of the scenario file (docs/scenario.schema.json is this output).
    Schema,
    /// Internal: the far side of a benchmark ping-pong.
    #[command(hide = true)]
    BenchPeer(tsm_bench::PeerArgs),
    /// Internal: every verb and flag as Markdown (docs/cli.md is this output).
    #[command(hide = true)]
    HelpMarkdown,
}

/// The log on stderr (`RUST_LOG`, default `info`), and the counter of the foxglove crate's
/// reports of a full client backlog (`supervisor run --foxglove`'s `backlog_full_reports`),
/// which sees those events whatever `RUST_LOG` says.
fn init_logging() {
    use supervisor::run::foxglove::{BacklogFullCounter, SEND_LOSSY_TARGET};
    use tracing_subscriber::prelude::*;
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let log = tracing_subscriber::fmt::layer().with_writer(supervisor::terminal::LogWriter).with_filter(filter);
    let backlog = tracing_subscriber::filter::Targets::new().with_target(SEND_LOSSY_TARGET, tracing::Level::INFO);
    let _ = tracing_subscriber::registry().with(log).with(BacklogFullCounter.with_filter(backlog)).try_init();
}

fn load_scenario(path: &std::path::Path, set: &[String]) -> Result<Scenario, ExitCode> {
    Scenario::load(path, set).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(Exit::Usage)
    })
}

fn simulate(scenario: PathBuf, out: PathBuf, set: Vec<String>, no_figures: bool, record: Option<PathBuf>) -> ExitCode {
    let scenario = match load_scenario(&scenario, &set) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let record = record.or_else(|| scenario.record.mcap.as_ref().map(|p| out.join(p)));
    let result = supervisor::simulate_streamed(&scenario, &out, !no_figures, record.as_deref());
    match result {
        Ok(summary) => {
            println!("{}", supervisor::output::summary::one_line(&summary));
            println!("wrote {}", out.display());
            if let Some(r) = &record {
                println!("recorded {}", r.display());
            }
            if let Some(fault) = &summary.outcome.fault {
                eprintln!("safety stop: {fault}");
            }
            ExitCode::from(summary.outcome.exit())
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(Exit::Usage)
        }
    }
}

fn main() -> ExitCode {
    init_logging();
    let cli = Cli::parse();
    match cli.command {
        Command::Simulate { scenario, out, set, no_figures, record } => {
            simulate(scenario, out, set, no_figures, record)
        }
        Command::Run(args) => supervisor::run::run(*args),
        Command::Switch { name, law } => supervisor::client::switch(&name, law),
        Command::Status { name, json } => supervisor::client::status(&name, supervisor::client::Format::json_if(json)),
        Command::Stats { name, json } => supervisor::client::stats(&name, supervisor::client::Format::json_if(json)),
        Command::Stop { name } => supervisor::client::stop(&name),
        Command::List => supervisor::client::list(),
        Command::Top(args) => supervisor::top::run(args),
        Command::Inspect(args) => supervisor::record::inspect::run(args),
        Command::Replay(args) => supervisor::record::replay::run(args),
        Command::Summarize(args) => supervisor::summarize::run(args),
        Command::Model(args) => supervisor::model::run(args),
        Command::Sweep(args) => supervisor::sweep::run(args),
        Command::Bench(args) => tsm_bench::run(args),
        Command::BenchPeer(args) => tsm_bench::peer(args),
        Command::Wire(args) => supervisor::wire::run(args),
        Command::Schema => {
            print!("{}", tsm_model::scenario::scenario_schema_text());
            ExitCode::SUCCESS
        }
        Command::HelpMarkdown => {
            print!("{}", clap_markdown::help_markdown::<Cli>());
            ExitCode::SUCCESS
        }
    }
}
