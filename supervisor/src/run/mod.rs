//! `supervisor run`: the three-process stack.
//!
//! The supervisor creates the stack's iceoryx2 services (the children only open them, with
//! retry, so start-up has no race), spawns `plant-proc` and `controller-proc` under the stack
//! NAME, waits until both say they are ready, sends the scheduled switches and START, then
//! watches: it drains the plant's per-tick records (a deep, preallocated record service),
//! aggregates the latencies with hdrhistogram, serves the CLI verbs over request-response,
//! forwards law switches, watches the children's liveness and stops the run in order on
//! `stop`, Ctrl-C or SIGTERM. At the end it writes trace.csv, summary.json and the figures.

pub mod children;
pub mod control;
pub mod faults;
pub mod foxglove;
pub mod ingest;
pub mod join;
pub mod policy;
pub mod ports;
pub mod recent;
pub mod remote;
pub mod restart;
pub mod sched;
pub mod slicing;
pub mod stalls;
pub mod stats;
pub mod supervisor;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use tsm_core::{Exit, LawId};
use tsm_model::scenario::{Fallback, RunMode, Scenario};
use tsm_runtime::rt::{now_ns, WaitKind};
use tsm_runtime::signals;
use tsm_wire::ipc::{self, RECORD_BUFFER};

use self::children::ChildError;
use self::supervisor::Supervisor;

/// The interval of the supervisor's WaitSet while a run goes on (it drains records, serves the
/// CLI, sends heartbeats), derived from the record buffer's headroom: a quarter of the time the
/// record buffer (65 536 ticks) takes to fill, at most `longest`, and at most a fifth of the
/// plant's heartbeat timeout `heartbeat_timeout_ns` (the heartbeat goes out on a wake-up);
/// never below 10 ms: beyond that the plant's "records waiting" event, every quarter buffer,
/// wakes it in time. Each wake-up costs the children's cores the loop's fixed work, with cold
/// caches: fewer of them disturb the children less. A child's death wakes it at once (SIGCHLD
/// interrupts the wait).
pub fn drain_interval_ns(rate_hz: f64, longest: u64, heartbeat_timeout_ns: u64) -> u64 {
    const SHORTEST: u64 = 10_000_000;
    let quarter_buffer_ns = (RECORD_BUFFER as f64 / 4.0 / rate_hz.max(1.0) * 1e9) as u64;
    longest.min(quarter_buffer_ns).min(heartbeat_timeout_ns / 5).max(SHORTEST)
}

/// The longest drain interval in real time: 100 ms (10 wake-ups a second; `top` refreshes at
/// 10 Hz, the CLI answers within it).
pub const REALTIME_DRAIN_LONGEST_NS: u64 = 100_000_000;

/// The longest drain interval in lockstep, which runs as fast as the pair can (the interval
/// is sized for 200 000 ticks a second): 20 ms.
pub const LOCKSTEP_DRAIN_LONGEST_NS: u64 = 20_000_000;

/// Arguments of `supervisor run`.
#[derive(clap::Args, Debug, Clone)]
pub struct RunArgs {
    /// Scenario file (TOML).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Output directory (created): trace.csv, summary.json, figures/, scenario.toml.
    #[arg(long)]
    pub out: PathBuf,
    /// Stack name (default: a fresh unique name, printed at start).
    #[arg(long)]
    pub name: Option<String>,
    /// `lockstep` (the plant steps when the torque has arrived) or `realtime` (wall clock).
    #[arg(long, value_parser = parse_mode)]
    pub mode: Option<RunMode>,
    /// Tick rate, Hz (sets dt = 1/rate; the run keeps its duration).
    #[arg(long)]
    pub rate: Option<f64>,
    /// Run length, s.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Law active at tick 0.
    #[arg(long)]
    pub law: Option<LawId>,
    /// Wait strategy of both children: spin, sleep or hybrid.
    #[arg(long)]
    pub wait: Option<WaitKind>,
    /// Torque deadline after the tick start, µs.
    #[arg(long)]
    pub deadline_us: Option<f64>,
    /// Fallback torque on a miss: hold, zero or damping.
    #[arg(long, value_parser = parse_fallback)]
    pub fallback: Option<Fallback>,
    /// Core to pin plant-proc to (-1: none).
    #[arg(long, allow_negative_numbers = true)]
    pub plant_core: Option<i64>,
    /// Core to pin controller-proc to (-1: none).
    #[arg(long, allow_negative_numbers = true)]
    pub controller_core: Option<i64>,
    /// SCHED_FIFO priority for both children (needs CAP_SYS_NICE; a warning otherwise).
    #[arg(long)]
    pub fifo: Option<i32>,
    /// mlockall in both children.
    #[arg(long)]
    pub mlock: bool,
    /// The supervisor's own scheduling: auto (default: idle unless a child spins), idle
    /// (SCHED_IDLE), nice19 or normal (the children keep theirs). Sets
    /// `realtime.supervisor_priority`.
    #[arg(long, value_name = "auto|idle|nice19|normal")]
    pub supervisor_priority: Option<tsm_model::scenario::SupervisorPriority>,
    /// Override a scenario key (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Do not spawn this process; wait for one started by hand (`plant` or `controller`).
    #[arg(long, value_parser = ["plant", "controller"])]
    pub external: Vec<String>,
    /// How long to wait for the children to be ready, s (default 10; 120 with --external).
    #[arg(long)]
    pub ready_timeout: Option<f64>,
    /// Skip drawing figures/.
    #[arg(long)]
    pub no_figures: bool,
    /// No live progress line.
    #[arg(long)]
    pub quiet: bool,
    /// Record the run into an MCAP file as it is drained (Foxglove opens it; `replay` and
    /// `inspect` read it). Default: the scenario's `[record] mcap`, taken in the output directory.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Two hosts (the controller on another, joined by link-proc).
    #[command(flatten)]
    pub link: remote::LinkArgs,
    /// Foxglove, live.
    #[command(flatten)]
    pub foxglove: foxglove::FoxgloveArgs,
}

/// A flag value `supervisor run` does not know.
#[derive(Debug, thiserror::Error)]
pub enum FlagError {
    /// `--mode`.
    #[error("unknown mode `{0}` (expected lockstep or realtime)")]
    Mode(String),
    /// `--fallback`.
    #[error("unknown fallback `{0}` (expected hold, zero or damping)")]
    Fallback(String),
}

fn parse_mode(s: &str) -> Result<RunMode, FlagError> {
    match s {
        "lockstep" => Ok(RunMode::Lockstep),
        "realtime" => Ok(RunMode::Realtime),
        o => Err(FlagError::Mode(o.to_string())),
    }
}

fn parse_fallback(s: &str) -> Result<Fallback, FlagError> {
    match s {
        "hold" => Ok(Fallback::Hold),
        "zero" => Ok(Fallback::Zero),
        "damping" => Ok(Fallback::Damping),
        o => Err(FlagError::Fallback(o.to_string())),
    }
}

/// Why the scenario of a run is refused (all bad input, exit 2).
#[derive(Debug, thiserror::Error)]
pub enum ResolveError {
    /// The file does not load.
    #[error(transparent)]
    Load(#[from] tsm_model::scenario::ScenarioError),
    /// `--rate` is not a positive number.
    #[error("--rate: must be a positive number of Hz, got {0}")]
    Rate(f64),
    /// `--duration` is not a positive number.
    #[error("--duration: must be a positive number of seconds, got {0}")]
    Duration(f64),
    /// The scenario with the flags applied does not validate.
    #[error("{}: key `{key}` (after the command-line flags): {reason}", file.display())]
    Invalid {
        /// The scenario file.
        file: PathBuf,
        /// The key.
        key: tsm_model::scenario::KeyPath,
        /// Why.
        reason: Box<tsm_model::scenario::Reason>,
    },
}

/// A fresh stack name: `run-<pid>-<time>`.
pub fn fresh_name() -> String {
    format!("run-{}-{:x}", std::process::id(), now_ns() % 0xffff_ffff)
}

/// The scenario of a run: the file, `--set`, then the dedicated flags.
pub fn resolve_scenario(args: &RunArgs) -> Result<Scenario, ResolveError> {
    let mut s = Scenario::load(&args.scenario, &args.set)?;
    if let Some(rate) = args.rate {
        if !(rate.is_finite() && rate > 0.0) {
            return Err(ResolveError::Rate(rate));
        }
        s.with_rate(rate);
    }
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(ResolveError::Duration(d));
        }
        s.with_duration(d);
    }
    if let Some(l) = args.law {
        s.law = l;
    }
    let rt = &mut s.realtime;
    if let Some(m) = args.mode {
        rt.mode = m;
    }
    if let Some(w) = args.wait {
        rt.plant_wait = w;
        rt.controller_wait = w;
    }
    if args.deadline_us.is_some() {
        rt.deadline_us = args.deadline_us;
    }
    if let Some(f) = args.fallback {
        rt.fallback = f;
    }
    if args.plant_core.is_some() {
        rt.plant_core = args.plant_core;
    }
    if args.controller_core.is_some() {
        rt.controller_core = args.controller_core;
    }
    if args.fifo.is_some() {
        rt.fifo_priority = args.fifo;
    }
    rt.mlockall |= args.mlock;
    if let Some(p) = args.supervisor_priority {
        rt.supervisor_priority = p;
    }
    // Switches past a shortened run are dropped rather than refused.
    let n = s.tick_count();
    let keep: Vec<_> = s.switches.iter().filter(|sw| s.switch_tick(sw) < n).cloned().collect();
    s.switches = keep;
    s.validate().map_err(|e| ResolveError::Invalid {
        file: args.scenario.clone(),
        key: e.key,
        reason: Box::new(e.reason),
    })?;
    Ok(s)
}

/// Where the child binaries are: `$TSM_RT_BIN_DIR`, else beside this executable.
pub fn child_binary(name: &str) -> Result<PathBuf, ChildError> {
    let dir = match std::env::var_os("TSM_RT_BIN_DIR") {
        Some(d) => PathBuf::from(d),
        None => std::env::current_exe()
            .map_err(ChildError::OwnExecutable)?
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default(),
    };
    let path = dir.join(name);
    if path.is_file() {
        Ok(path)
    } else {
        // The link is behind the cargo feature `zenoh` of link-proc (its build time).
        let build = if name == "link-proc" {
            "cargo build --release --features link-proc/zenoh"
        } else {
            "cargo build --release"
        };
        Err(ChildError::NotFound { name: name.to_string(), dir, build })
    }
}

/// Runs `supervisor run`.
pub fn run(args: RunArgs) -> ExitCode {
    signals::install();
    signals::wake_on_child_exit();
    let name = args.name.clone().unwrap_or_else(fresh_name);
    if let Err(e) = ipc::validate_stack_name(&name) {
        eprintln!("error: --name: {e}");
        return ExitCode::from(Exit::Usage);
    }
    if let Err(e) = args.link.check() {
        eprintln!("error: {e}");
        return ExitCode::from(Exit::Usage);
    }
    if args.link.remote_controller && args.external.iter().any(|e| e == "controller") {
        eprintln!("error: --remote-controller and --external controller exclude each other");
        return ExitCode::from(Exit::Usage);
    }
    let scenario = match resolve_scenario(&args) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(Exit::Usage);
        }
    };
    warn_if_throttled(&scenario);
    tsm_core::with_dof!(scenario.dof(), N => match Supervisor::<N>::start(&args, name, scenario) {
        Ok(sup) => sup.supervise(&args),
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit())
        }
    }, else {
        eprintln!("error: {} joints: tsm-rt is built for 1 to {}", scenario.dof(), tsm_core::dof::MAX_DOF);
        ExitCode::from(Exit::Usage)
    })
}

/// Warns, before the children start, when RT throttling will stop them: SCHED_FIFO and both
/// children spinning on a machine with no core left over.
fn warn_if_throttled(scenario: &Scenario) {
    let rt = &scenario.realtime;
    if rt.mode != tsm_model::scenario::RunMode::Realtime {
        return;
    }
    let spinning = [rt.plant_wait, rt.controller_wait].iter().filter(|w| **w == tsm_core::WaitKind::Spin).count();
    let host = tsm_runtime::machine::HostFacts::read();
    if let Some(w) = tsm_runtime::machine::throttle_warning(
        &host,
        rt.fifo_priority.is_some(),
        spinning,
        tsm_runtime::rt::core_count(),
    ) {
        tracing::warn!("{w}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The interval follows the record buffer's headroom and the heartbeat, within its bounds.
    #[test]
    fn the_drain_interval_follows_the_buffer_and_the_heartbeat() {
        let second = 1_000_000_000;
        let ms = 1_000_000;
        // 1 kHz and 5 kHz: the buffer fills in 65 s and 13 s; the longest interval rules.
        assert_eq!(drain_interval_ns(1000.0, REALTIME_DRAIN_LONGEST_NS, second), 100 * ms);
        assert_eq!(drain_interval_ns(5000.0, REALTIME_DRAIN_LONGEST_NS, second), 100 * ms);
        // 200 kHz: a quarter of the buffer is 82 ms.
        assert_eq!(drain_interval_ns(200_000.0, REALTIME_DRAIN_LONGEST_NS, second), 81_920_000);
        // A 250 ms heartbeat timeout: a fifth of it.
        assert_eq!(drain_interval_ns(1000.0, REALTIME_DRAIN_LONGEST_NS, 250 * ms), 50 * ms);
        // Never below 10 ms; lockstep at most 20 ms.
        assert_eq!(drain_interval_ns(10_000_000.0, REALTIME_DRAIN_LONGEST_NS, second), 10 * ms);
        assert_eq!(drain_interval_ns(200_000.0, LOCKSTEP_DRAIN_LONGEST_NS, second), 20 * ms);
    }
}
