//! `supervisor run`: the three-process stack.
//!
//! The supervisor creates the stack's iceoryx2 services (the children only open them, with
//! retry, so start-up has no race), spawns `plant-proc` and `controller-proc` under the stack
//! NAME, waits until both say they are ready, sends the scheduled switches and START, then
//! watches: it drains the plant's per-tick records (a deep, preallocated record service),
//! aggregates the latencies with hdrhistogram, serves the CLI verbs over request-response,
//! forwards law switches, watches the children's liveness and stops the run in order on
//! `stop`, Ctrl-C or SIGTERM. At the end it writes trace.csv, summary.json and the figures.

pub mod faults;
pub mod ingest;
pub mod sched;
pub mod stalls;
pub mod stats;

use std::io::IsTerminal;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitCode};
use std::time::{Duration, Instant};

use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use shared_types::child::core_for;
use shared_types::ipc::{
    self, ControlResponse, ControllerCommand, FallbackCode, Health, LawCode, LifecycleEvent, MissCode, PlantCmd,
    PlantCommand, RequestKind, ResponseStatus, Role, RunState, TickRecord, NEXT_TICK, RECORD_BUFFER,
};
use shared_types::rt::{now_ns, WaitKind};
use shared_types::scenario::{Fallback, RunMode, Scenario};
use shared_types::stack::{create_node, port_error, StackError, StackServices};
use shared_types::{signals, Exit, LawId};

use crate::output::stream::TraceSink;
use crate::output::summary::{ChildRt, Percentiles, RunStats};
use crate::record::writer::{McapRecorder, RunFacts, Stamps};
use crate::record::EventMsg;
use crate::simulate::LawSwitch;
use faults::{Enforce, FaultReport, FaultTracker};
use ingest::DiagnosticsJoin;
use stats::RunHistograms;

/// How often the supervisor drains records and serves the CLI while a run goes on. The record
/// buffer holds 65 536 ticks, so this costs no records; fewer wake-ups disturb the children less.
/// How often the supervisor wakes to drain records and serve the CLI: 20 ms, or less where the
/// record buffer would fill beyond a quarter in that time (above ~800 kHz, i.e. never at the
/// rates tsm-rt runs). A child's death wakes it at once (SIGCHLD interrupts the sleep).
pub fn drain_interval_ns(rate_hz: f64) -> u64 {
    const LONGEST: u64 = 20_000_000;
    let quarter_buffer_ns = (RECORD_BUFFER as f64 / 4.0 / rate_hz.max(1.0) * 1e9) as u64;
    LONGEST.min(quarter_buffer_ns).max(1_000_000)
}

/// Most records held in the diagnostics join at once (the rest wait in the record buffer).
const JOIN_BACKLOG: usize = 8192;

/// Longest stretch the supervisor drains (and writes) records before it serves the CLI and
/// sends a heartbeat again.
const DRAIN_BUDGET: Duration = Duration::from_millis(50);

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
    /// The supervisor's own scheduling: idle (SCHED_IDLE), nice19 or normal (the children
    /// keep theirs). Sets `realtime.supervisor_priority`.
    #[arg(long, value_name = "idle|nice19|normal")]
    pub supervisor_priority: Option<shared_types::scenario::SupervisorPriority>,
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
}

fn parse_mode(s: &str) -> Result<RunMode, String> {
    match s {
        "lockstep" => Ok(RunMode::Lockstep),
        "realtime" => Ok(RunMode::Realtime),
        o => Err(format!("unknown mode `{o}` (expected lockstep or realtime)")),
    }
}

fn parse_fallback(s: &str) -> Result<Fallback, String> {
    match s {
        "hold" => Ok(Fallback::Hold),
        "zero" => Ok(Fallback::Zero),
        "damping" => Ok(Fallback::Damping),
        o => Err(format!("unknown fallback `{o}` (expected hold, zero or damping)")),
    }
}

/// A fresh stack name: `run-<pid>-<time>`.
pub fn fresh_name() -> String {
    format!("run-{}-{:x}", std::process::id(), now_ns() % 0xffff_ffff)
}

/// The scenario of a run: the file, `--set`, then the dedicated flags.
pub fn resolve_scenario(args: &RunArgs) -> Result<Scenario, String> {
    let mut s = Scenario::load(&args.scenario, &args.set).map_err(|e| e.to_string())?;
    if let Some(rate) = args.rate {
        if !(rate.is_finite() && rate > 0.0) {
            return Err(format!("--rate: must be a positive number of Hz, got {rate}"));
        }
        s.with_rate(rate);
    }
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(format!("--duration: must be a positive number of seconds, got {d}"));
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
    s.validate().map_err(|(key, reason)| {
        format!("{}: key `{key}` (after the command-line flags): {reason}", args.scenario.display())
    })?;
    Ok(s)
}

/// Where the child binaries are: `$TSM_RT_BIN_DIR`, else beside this executable.
pub fn child_binary(name: &str) -> Result<PathBuf, String> {
    let dir = match std::env::var_os("TSM_RT_BIN_DIR") {
        Some(d) => PathBuf::from(d),
        None => std::env::current_exe()
            .map_err(|e| format!("cannot locate the supervisor executable: {e}"))?
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default(),
    };
    let path = dir.join(name);
    if path.is_file() {
        Ok(path)
    } else {
        Err(format!(
            "cannot find `{name}` in {} (build the workspace: cargo build --release, or set TSM_RT_BIN_DIR)",
            dir.display()
        ))
    }
}

/// One child process and what the supervisor knows of it.
struct ChildProc {
    role: &'static str,
    child: Option<Child>,
    health: Health,
    ready: bool,
    detail: String,
    exit: Option<String>,
}

impl ChildProc {
    fn poll(&mut self) {
        if let Some(c) = &mut self.child {
            if let Ok(Some(status)) = c.try_wait() {
                self.exit = Some(status.to_string());
                self.health = if status.success() { Health::EXITED } else { Health::DEAD };
                self.child = None;
            }
        }
    }

    fn alive(&self) -> bool {
        self.health == Health::ALIVE || self.health == Health::STARTING
    }
}

/// The live state the control server reports.
struct Live {
    name: String,
    state: RunState,
    active_law: LawId,
    tick: Option<u64>,
    ticks_total: u64,
    misses: u64,
    rate_hz: f64,
    realtime: bool,
}

/// Starts a child from the spawner thread, so that it does not inherit the watch loop's low
/// priority (see [`sched`]).
fn spawn(
    spawner: &sched::Spawner,
    role: &'static str,
    binary: &str,
    name: &str,
    scenario: &Path,
    extra: &[String],
) -> Result<ChildProc, String> {
    let path = child_binary(binary)?;
    let (name, scenario, extra) = (name.to_string(), scenario.to_path_buf(), extra.to_vec());
    let child = spawner.run(move || {
        std::process::Command::new(&path)
            .arg("--name")
            .arg(name)
            .arg("--scenario")
            .arg(scenario)
            .args(extra)
            // Own process group: a terminal's Ctrl-C reaches the supervisor only, which stops
            // the children in order.
            .process_group(0)
            .spawn()
            .map_err(|e| format!("cannot start {}: {e}", path.display()))
    })?;
    Ok(ChildProc {
        role,
        child: Some(child),
        health: Health::STARTING,
        ready: false,
        detail: String::new(),
        exit: None,
    })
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
    let scenario = match resolve_scenario(&args) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(Exit::Usage);
        }
    };
    warn_if_throttled(&scenario);
    shared_types::with_dof!(scenario.dof(), N => match Supervisor::<N>::start(&args, name, scenario) {
        Ok(sup) => sup.supervise(&args),
        Err((code, msg)) => {
            eprintln!("error: {msg}");
            ExitCode::from(code)
        }
    }, else {
        eprintln!("error: {} joints: tsm-rt is built for 1 to {}", scenario.dof(), shared_types::dof::MAX_DOF);
        ExitCode::from(Exit::Usage)
    })
}

/// Warns, before the children start, when RT throttling will stop them: SCHED_FIFO and both
/// children spinning on a machine with no core left over.
fn warn_if_throttled(scenario: &Scenario) {
    let rt = &scenario.realtime;
    if rt.mode != shared_types::scenario::RunMode::Realtime {
        return;
    }
    let spinning =
        [rt.plant_wait, rt.controller_wait].iter().filter(|w| **w == shared_types::rt::WaitKind::Spin).count();
    let host = crate::bench::machine::HostFacts::read();
    if let Some(w) = crate::bench::machine::throttle_warning(
        &host,
        rt.fifo_priority.is_some(),
        spinning,
        shared_types::rt::core_count(),
    ) {
        tracing::warn!("{w}");
    }
}

struct Supervisor<const N: usize> {
    name: String,
    scenario: Scenario,
    out: PathBuf,
    /// Kept alive for the run: its services and ports live as long as the node.
    _node: iceoryx2::node::Node<shared_types::stack::Ipc>,
    /// Kept alive for the run (the ports below are made from it); its dynamic configuration
    /// shows the controller's ports.
    services: StackServices<N>,
    ports: Option<Ports<N>>,
    children: Vec<ChildProc>,
    live: Live,
    /// trace.csv, the recording, the online summary and figures, fed as records are drained.
    sink: Option<TraceSink<N>>,
    /// Starts the children (and restarts) at the supervisor's original priority.
    spawner: sched::Spawner,
}

impl<const N: usize> Supervisor<N> {
    fn start(args: &RunArgs, name: String, scenario: Scenario) -> Result<Self, (Exit, String)> {
        let usage = |m: String| (Exit::Usage, m);
        crate::output::create_dir(&args.out).map_err(|e| usage(e.to_string()))?;
        let resolved = args.out.join("scenario.toml");
        let text = toml::to_string(&scenario).map_err(|e| usage(format!("cannot write the resolved scenario: {e}")))?;
        std::fs::write(&resolved, text).map_err(|e| usage(format!("{}: {e}", resolved.display())))?;
        // The outputs are opened before any child starts, so a bad path is bad input.
        let record = args.record.clone().or_else(|| scenario.record.mcap.as_ref().map(|p| args.out.join(p)));
        let mcap = match &record {
            Some(p) => Some(McapRecorder::<N>::create(p, &scenario).map_err(|e| usage(e.to_string()))?),
            None => None,
        };
        let sink =
            TraceSink::<N>::create(&args.out, scenario.dt, true, scenario.link.is_some(), !args.no_figures, mcap)
                .map_err(|e| usage(e.to_string()))?;

        let node = create_node(&name, "supervisor").map_err(|e| usage(e.to_string()))?;
        let services = match StackServices::create(&node, &name) {
            Ok(s) => s,
            Err(e @ StackError::NameInUse(_)) => return Err(usage(e.to_string())),
            Err(e) => return Err(usage(e.to_string())),
        };
        // The supervisor's ports exist before any child starts, so that no ready message is
        // sent before its receiver exists.
        let ports = Ports::new(&services).map_err(|e| usage(e.to_string()))?;
        let spawner = sched::Spawner::start();
        let mut children = Vec::new();
        for (role_name, binary) in [("plant", "plant-proc"), ("controller", "controller-proc")] {
            if args.external.iter().any(|e| e == role_name) {
                children.push(ChildProc {
                    role: role_name,
                    child: None,
                    health: Health::STARTING,
                    ready: false,
                    detail: "external".into(),
                    exit: None,
                });
            } else {
                match spawn(&spawner, role_name, binary, &name, &resolved, &[]) {
                    Ok(c) => children.push(c),
                    Err(e) => {
                        for c in &mut children {
                            if let Some(ch) = &mut c.child {
                                let _ = ch.kill();
                                let _ = ch.wait();
                            }
                        }
                        return Err(usage(e));
                    }
                }
            }
        }
        let live = Live {
            name: name.clone(),
            state: RunState::STARTING,
            active_law: scenario.law,
            tick: None,
            ticks_total: scenario.tick_count(),
            misses: 0,
            rate_hz: scenario.rate_hz(),
            realtime: scenario.realtime.mode == RunMode::Realtime,
        };
        Ok(Self {
            name,
            scenario,
            out: args.out.clone(),
            _node: node,
            services,
            ports: Some(ports),
            children,
            live,
            sink: Some(sink),
            spawner,
        })
    }

    fn supervise(mut self, args: &RunArgs) -> ExitCode {
        let s = self.scenario.clone();
        let realtime = s.realtime.mode == RunMode::Realtime;
        // Lockstep runs as fast as the pair can: size the interval for 200 000 ticks a second.
        let drain_ns = drain_interval_ns(if realtime { s.rate_hz() } else { 200_000.0 });
        let n = s.tick_count();
        eprintln!(
            "tsm-rt: stack `{}`: {} ({} ticks at {} Hz, {}), output {}",
            self.name,
            s.display_name(),
            n,
            s.rate_hz(),
            if realtime { "realtime" } else { "lockstep" },
            self.out.display()
        );
        // The watch loop goes low now that the children run (restarts come from the spawner).
        let rt = &s.realtime;
        let child_cores: Vec<usize> =
            [core_for(rt.plant_core, 0), core_for(rt.controller_core, 1)].into_iter().flatten().collect();
        let supervisor_sched = sched::lower(rt.supervisor_priority, &child_cores);
        for n in &supervisor_sched.notes {
            tracing::debug!("supervisor scheduling: {n}");
        }
        let mut stalls = stalls::StallLog::new(s.dt);
        let ports = self.ports.take().expect("ports are made at start");
        let mut sink = self.sink.take().expect("the sink is made at start");
        let mut faults_recorded = 0_usize;
        let mut hist = RunHistograms::default();
        let mut run = RunStats {
            run_mode: if realtime { "realtime".into() } else { "lockstep".into() },
            name: self.name.clone(),
            rate_hz: s.rate_hz(),
            ..RunStats::default()
        };
        let mut pending_switches: Vec<(PendingRequest, LawId)> = Vec::new();
        let mut stop_sent = false;
        let mut ended_by: Option<String> = None;
        let mut fault: Option<String> = None;
        let mut tracker = FaultTracker::new(
            s.dt,
            s.realtime.fallback,
            s.safety.max_consecutive_misses,
            s.safety.on_consecutive_misses,
        );
        let mut safe_stop_sent = false;
        let mut restarts = 0_u32;
        let mut last_heartbeat = Instant::now();
        let mut last_liveness_check = Instant::now();
        let mut last_torque_sent_ns: u64 = 0;
        let mut last_record_ns: u64 = 0;
        let kill_self_at: Option<u64> = s
            .faults
            .iter()
            .filter(|f| f.kind == shared_types::scenario::FaultKind::KillSupervisor)
            .map(|f| s.fault_tick(f))
            .min();
        let external_controller = args.external.iter().any(|e| e == "controller");
        let mut done = false;
        let mut last_progress = Instant::now();
        let progress = !args.quiet && std::io::stderr().is_terminal();

        // 1. Ready handshake.
        let ready_timeout =
            Duration::from_secs_f64(args.ready_timeout.unwrap_or(if args.external.is_empty() { 10.0 } else { 120.0 }));
        let t_start = Instant::now();
        while !self.children.iter().all(|c| c.ready) {
            self.drain_lifecycle(&ports, &mut run);
            for c in &mut self.children {
                c.poll();
            }
            // The controller is ready when it subscribes to the state and publishes torques:
            // iceoryx2's port counts, no message of tsm-rt's own (a foreign controller sends none).
            // A controller-proc we started also says ready on the lifecycle service, once it can
            // answer; we wait for that, so that START does not outrun its set-up.
            if external_controller && !self.children[1].ready && self.services.controller_peer().ready() {
                self.children[1].ready = true;
                self.children[1].health = Health::ALIVE;
            }
            if let Some(c) = self.children.iter().find(|c| !c.alive()) {
                let msg = format!("{} exited during start-up ({})", c.role, c.exit.clone().unwrap_or_default());
                self.kill_children();
                eprintln!("error: {msg}");
                return ExitCode::from(Exit::Usage);
            }
            if signals::stop_requested() || t_start.elapsed() > ready_timeout {
                let why = if signals::stop_requested() { "interrupted" } else { "timed out" };
                let waiting: Vec<&str> = self.children.iter().filter(|c| !c.ready).map(|c| c.role).collect();
                self.kill_children();
                eprintln!("error: start-up {why} waiting for {}", waiting.join(" and "));
                return ExitCode::from(Exit::Usage);
            }
            self.serve(&ports, &mut pending_switches, &mut stop_sent, &hist);
            std::thread::sleep(Duration::from_millis(1));
        }

        // 2. Scheduled switches (the same path as `supervisor switch`), then START.
        for (tick, law) in crate::simulate::scheduled_switches(&s) {
            ports.count(ports.ctrl_cmd.send_copy(ControllerCommand {
                law: LawCode::of(law),
                reserved: 0,
                at_tick: tick,
                id: 0,
            }));
        }
        // Let the command reach the controller before the first state does.
        std::thread::sleep(Duration::from_millis(5));
        let t0 = now_ns() + 20_000_000;
        sink.record_facts(&RunFacts {
            mode: format!("run ({})", if realtime { "realtime" } else { "lockstep" }),
            t0_unix_ns: crate::record::writer::unix_now_ns() + t0.saturating_sub(now_ns()),
            extra: [("stack".to_string(), self.name.clone()), ("rate_hz".to_string(), s.rate_hz().to_string())]
                .into_iter()
                .collect(),
        });
        // Publish times of the recording, on the log-time base (tick 0 ideally at t0).
        let stamps = |r: &TickRecord<N>| Stamps {
            state_ns: r.t_state_sent_ns.saturating_sub(t0),
            torque_ns: if r.t_torque_received_ns != 0 { r.t_torque_received_ns } else { r.t_state_sent_ns }
                .saturating_sub(t0),
        };
        ports.count(ports.plant_cmd.send_copy(PlantCommand { kind: PlantCmd::START, reserved: 0, t0_ns: t0 }));
        self.live.state = RunState::RUNNING;

        // 3. Watch.
        let mut expected: u64 = 0;
        let mut join = DiagnosticsJoin::<N>::new(s.dt, s.law, realtime);
        while !done {
            // Records, then the diagnostics (sent after their torque, so before the record of
            // the next tick), joined by tick; at most DRAIN_BUDGET of them at a time, so that
            // heartbeats, the CLI and the liveness checks keep their pace however far behind
            // the writing is.
            let mut drained = 0;
            let drain_started = Instant::now();
            // A full join leaves records in the buffer: no sleep before the next round.
            let mut behind = ports.drain_records(&mut join);
            ports.drain_diagnostics(&mut join);
            let published = self.services.diagnostics_published();
            while let Some((r, row)) = join.next(now_ns(), published, false) {
                if r.tick > expected {
                    run.records_lost += r.tick - expected;
                }
                if r.tick < expected && sink.ticks() > 0 {
                    continue;
                }
                expected = r.tick + 1;
                if let Some(prev) = sink.last().map(|p| p.law) {
                    if prev != row.law && r.fallback == FallbackCode::NONE {
                        sink.switch(LawSwitch { tick: r.tick, from: prev, to: row.law });
                        // Answer the `switch` requests this satisfies.
                        let mut i = 0;
                        while i < pending_switches.len() {
                            if pending_switches[i].1 == row.law {
                                let (req, _) = pending_switches.swap_remove(i);
                                let mut resp = self.response(&hist);
                                resp.status = ResponseStatus::OK;
                                resp.switch_tick = r.tick;
                                ports.count(req.send_copy(resp));
                            } else {
                                i += 1;
                            }
                        }
                    }
                }
                if r.fallback == FallbackCode::NONE {
                    self.live.active_law = row.law;
                } else {
                    run.fallback_ticks += 1;
                }
                match r.miss {
                    MissCode::NO_TORQUE => run.misses_no_torque += 1,
                    MissCode::NON_FINITE => run.misses_non_finite += 1,
                    _ => {}
                }
                run.stale_torques += u64::from(r.stale);
                run.duplicate_torques += u64::from(r.duplicate);
                hist.add(&r, realtime);
                stalls.record(&r);
                if r.t_torque_sent_ns != 0 {
                    last_torque_sent_ns = r.t_torque_sent_ns;
                }
                last_record_ns = r.t_state_sent_ns.max(r.t_wake_ns);
                match tracker.record(&r) {
                    Enforce::SafetyStop if !safe_stop_sent => {
                        ports.count(
                            ports.plant_cmd.send_copy(PlantCommand { kind: PlantCmd::SAFE_STOP, ..Default::default() }),
                        );
                        safe_stop_sent = true;
                        fault.get_or_insert_with(|| {
                            format!(
                                "{} consecutive deadline misses from tick {}",
                                s.safety.max_consecutive_misses,
                                r.tick + 1 - s.safety.max_consecutive_misses
                            )
                        });
                    }
                    Enforce::SwitchLaw => {
                        let other = self.live.active_law.other();
                        ports.count(ports.ctrl_cmd.send_copy(ControllerCommand {
                            law: LawCode::of(other),
                            reserved: 0,
                            at_tick: NEXT_TICK,
                            id: 0,
                        }));
                    }
                    _ => {}
                }
                if r.flags & (ipc::RECORD_ENVELOPE | ipc::RECORD_SUPERVISOR_LOST) != 0 {
                    fault.get_or_insert_with(|| {
                        if r.flags & ipc::RECORD_ENVELOPE != 0 {
                            format!("the arm left its envelope at tick {}", r.tick)
                        } else {
                            format!("the plant lost the supervisor at tick {}", r.tick)
                        }
                    });
                }
                if kill_self_at.is_some_and(|k| r.tick >= k) {
                    // SAFETY: raise(2) on ourselves: the injected supervisor crash.
                    unsafe { libc::raise(libc::SIGKILL) };
                }
                self.live.tick = Some(r.tick);
                self.live.misses = run.misses_no_torque + run.misses_non_finite;
                sink.row(&row, Some(stamps(&r)));
                if r.flags & ipc::RECORD_LAST != 0 {
                    done = true;
                }
                drained += 1;
                if drained % 256 == 0 && drain_started.elapsed() > DRAIN_BUDGET {
                    behind = true;
                    break;
                }
            }
            record_faults(&mut sink, &tracker, &mut faults_recorded);
            sink.maybe_flush();
            self.drain_lifecycle(&ports, &mut run);
            self.serve(&ports, &mut pending_switches, &mut stop_sent, &hist);
            if stop_sent && ended_by.is_none() {
                ended_by = Some("stop command".into());
            }
            if signals::stop_requested() && !stop_sent {
                ports.count(ports.plant_cmd.send_copy(PlantCommand { kind: PlantCmd::STOP, ..Default::default() }));
                stop_sent = true;
                ended_by = Some("signal".into());
            }
            if last_heartbeat.elapsed() >= Duration::from_millis(100) {
                last_heartbeat = Instant::now();
                ports
                    .count(ports.plant_cmd.send_copy(PlantCommand { kind: PlantCmd::HEARTBEAT, ..Default::default() }));
            }
            for c in &mut self.children {
                c.poll();
            }
            if external_controller && last_liveness_check.elapsed() >= Duration::from_millis(100) {
                last_liveness_check = Instant::now();
                // A controller we did not start: dead when its torque publisher is gone or the
                // node that holds it is dead (iceoryx2's dynamic configuration and node list).
                let peer = self.services.controller_peer();
                if self.children[1].health == Health::ALIVE && (peer.dead || peer.torque_publishers == 0) {
                    self.children[1].health = Health::DEAD;
                    self.children[1].exit = Some(if peer.dead {
                        "the iceoryx2 node holding its torque publisher is dead".into()
                    } else {
                        "its torque publisher is gone".into()
                    });
                }
            }
            // The controller died while the plant runs: restart it or bring the arm to rest.
            let controller_died = self.children[1].health == Health::DEAD
                || (self.children[1].health == Health::EXITED
                    && self.children[0].alive()
                    && !done
                    && !stop_sent
                    && !safe_stop_sent);
            if controller_died && !done && self.children[0].alive() {
                let detected = now_ns();
                // The first tick the dead controller did not answer.
                let last_answered = sink.last_answered().copied();
                let tick = last_answered.map_or(0, |r| r.tick + 1);
                let status = self.children[1].exit.clone().unwrap_or_default();
                self.children[1].health = Health::STARTING;
                let detection_ms =
                    (last_torque_sent_ns > 0).then(|| detected.saturating_sub(last_torque_sent_ns) as f64 / 1e6);
                let restart = s.safety.on_controller_death == shared_types::scenario::DeathReaction::Restart
                    && restarts < s.safety.max_restarts
                    && !external_controller;
                let reaction = if restart {
                    let (law, est) = last_answered.map_or((s.law, None), |r| (r.law, Some(r.estimates)));
                    let mut extra = vec![
                        "--resume-after-tick".to_string(),
                        tick.saturating_sub(1).to_string(),
                        "--set".into(),
                        format!("law={law}"),
                    ];
                    if let Some(e) = est {
                        let arr = |v: &[f64]| {
                            format!("[{}]", v.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>().join(", "))
                        };
                        extra.extend([
                            "--set".into(),
                            format!("ch3.k_hat0={}", arr(&e.k_hat)),
                            "--set".into(),
                            format!("ch4.b_hat0={}", arr(&e.b_hat)),
                        ]);
                    }
                    let resolved = self.out.join("scenario.toml");
                    match spawn(&self.spawner, "controller", "controller-proc", &self.name, &resolved, &extra) {
                        Ok(c) => {
                            restarts += 1;
                            self.children[1] = c;
                            // Scheduled switches still ahead go to the new controller.
                            for (at, l) in crate::simulate::scheduled_switches(&s) {
                                if at > tick {
                                    ports.count(ports.ctrl_cmd.send_copy(ControllerCommand {
                                        law: LawCode::of(l),
                                        reserved: 0,
                                        at_tick: at,
                                        id: 0,
                                    }));
                                }
                            }
                            format!("restarted controller-proc (restart {restarts} of {}), estimates restored from the last published torque; plant on fallback meanwhile", s.safety.max_restarts)
                        }
                        Err(e) => {
                            ports.count(
                                ports
                                    .plant_cmd
                                    .send_copy(PlantCommand { kind: PlantCmd::SAFE_STOP, ..Default::default() }),
                            );
                            safe_stop_sent = true;
                            fault.get_or_insert_with(|| {
                                format!("controller-proc died at tick {tick} and could not be restarted: {e}")
                            });
                            "restart failed; safe stop".into()
                        }
                    }
                } else {
                    ports.count(
                        ports.plant_cmd.send_copy(PlantCommand { kind: PlantCmd::SAFE_STOP, ..Default::default() }),
                    );
                    safe_stop_sent = true;
                    if external_controller {
                        fault.get_or_insert_with(|| format!("the external controller died at tick {tick}"));
                        "safe stop: arm brought to rest, run ended (no restart: tsm-rt cannot restart a controller it did not start)".into()
                    } else {
                        fault.get_or_insert_with(|| format!("controller-proc died at tick {tick}"));
                        "safe stop: arm brought to rest, run ended".into()
                    }
                };
                let who = if external_controller { "the external controller" } else { "controller-proc" };
                tracker.push(FaultReport {
                    tick,
                    t: tick as f64 * s.dt,
                    kind: "controller-died".into(),
                    detail: format!("{who} exited: {status}"),
                    reaction,
                    detection_ms,
                    ticks: 1,
                });
            }
            let plant_gone = !self.children[0].alive() || self.children[0].health == Health::EXITED;
            // A plant that ran ahead of the writer may have ended normally: first take every
            // record it left (the normal path above sees its last-tick flag), then judge.
            let records_waiting = join.backlog() > 0 || ports.record.has_samples().unwrap_or(false);
            if plant_gone && !done && !records_waiting {
                // Take what is still buffered, then end.
                let _ = ports.drain_records(&mut join);
                ports.drain_diagnostics(&mut join);
                while let Some((r, row)) = join.next(now_ns(), false, true) {
                    if r.tick >= expected {
                        run.records_lost += r.tick - expected;
                        expected = r.tick + 1;
                        hist.add(&r, realtime);
                        stalls.record(&r);
                        sink.row(&row, Some(stamps(&r)));
                    }
                }
                self.drain_lifecycle(&ports, &mut run);
                let why = self.children[0].exit.clone().unwrap_or_else(|| "vanished".into());
                let detail = self.children[0].detail.clone();
                let detail = if detail.is_empty() { String::new() } else { format!(": {detail}") };
                let tick = sink.last().map_or(0, |r| r.tick + 1);
                if fault.is_none() {
                    tracker.push(FaultReport {
                        tick,
                        t: tick as f64 * s.dt,
                        kind: "plant-died".into(),
                        detail: format!("plant-proc exited ({why}){detail}"),
                        reaction: "controller stopped; records written up to the last tick".into(),
                        detection_ms: (last_record_ns > 0)
                            .then(|| now_ns().saturating_sub(last_record_ns) as f64 / 1e6),
                        ticks: 1,
                    });
                }
                fault.get_or_insert_with(|| format!("plant-proc ended before the last tick ({why}){detail}"));
                // Stop the controller in order.
                if let Some(c) = &self.children[1].child {
                    // SAFETY: kill(2) with SIGTERM on our own child.
                    unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
                }
                done = true;
            }
            if progress && last_progress.elapsed() > Duration::from_millis(250) {
                last_progress = Instant::now();
                let rt99 = hist.roundtrip.value_at_quantile(0.99) as f64 / 1e3;
                crate::terminal::show_progress(format!(
                    "  tick {:>8}/{n}  misses {:>6}  law {}  p99 round trip {:>8.1} µs ",
                    self.live.tick.map_or(0, |t| t + 1),
                    self.live.misses,
                    self.live.active_law,
                    rt99
                ));
            }
            if !done && !behind {
                shared_types::signals::sleep_until_ns_or_signal(now_ns() + drain_ns);
            }
        }
        if progress {
            crate::terminal::end_progress();
        }
        self.live.state = RunState::STOPPING;

        // 4. Children leave: the controller on the plant's last state; wait, then insist.
        let deadline = Instant::now() + Duration::from_secs(3);
        while self.children.iter().any(|c| c.child.is_some()) && Instant::now() < deadline {
            self.drain_lifecycle(&ports, &mut run);
            for c in &mut self.children {
                c.poll();
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        self.drain_lifecycle(&ports, &mut run);
        for c in &mut self.children {
            if let Some(ch) = &mut c.child {
                tracing::warn!("{} did not exit; killing it", c.role);
                let _ = ch.kill();
                let _ = ch.wait();
                c.child = None;
            }
        }
        for (req, _) in pending_switches.drain(..) {
            let mut resp = self.response(&hist);
            resp.status = ResponseStatus::RUN_ENDED;
            ipc::put_text(&mut resp.message, "the run ended before the switch took effect");
            ports.count(req.send_copy(resp));
        }
        run.send_failures.insert("supervisor".into(), ports.send_failures.get());
        run.receive_failures.insert("supervisor".into(), ports.receive_failures.get());

        // 5. Records.
        record_faults(&mut sink, &tracker, &mut faults_recorded);
        if let Some(f) = &fault {
            let tick = sink.last().map_or(0, |r| r.tick + 1);
            sink.event(EventMsg { tick, t: 0.0, kind: "safety-stop".into(), detail: f.clone(), from: None, to: None });
        }
        run.ended_by = ended_by.unwrap_or_else(|| if fault.is_some() { "fault".into() } else { "completed".into() });
        run.supervisor_cpu_s = stats::own_cpu_seconds().unwrap_or(f64::NAN);
        let plant_seconds = sink.last().map_or(0.0, |r| r.t + s.dt);
        run.supervisor_cpu_per_s = if plant_seconds > 0.0 { run.supervisor_cpu_s / plant_seconds } else { f64::NAN };
        run.drain_interval_ms = drain_ns as f64 / 1e6;
        run.supervisor_sched = Some(supervisor_sched);
        run.overrun = match s.realtime.overrun {
            shared_types::scenario::OverrunPolicy::Skip => "skip".into(),
            shared_types::scenario::OverrunPolicy::CatchUp => "catch-up".into(),
        };
        run.stall_count = stalls.count;
        run.ticks_skipped = stalls.ticks_skipped;
        run.stalls = stalls.events;
        run.latency_ns = Percentiles::of(&hist.roundtrip);
        run.tick_jitter_ns = Percentiles::of(&hist.lateness);
        run.compute_ns = Percentiles::of(&hist.compute);
        run.state_oneway_ns = Percentiles::of(&hist.state_oneway);
        run.torque_oneway_ns = Percentiles::of(&hist.torque_oneway);
        let mut summary = sink.summary(s.display_name(), "run", fault.clone());
        summary.run = Some(run.clone());
        tracker.miss_log.flush();
        summary.faults = tracker.faults.clone();
        let written =
            sink.finish(&self.out, s.display_name()).and_then(|()| Ok(summary.write(&self.out.join("summary.json"))?));
        if let Err(e) = written {
            eprintln!("error: {e}");
            return ExitCode::from(Exit::Fault);
        }
        println!("{}", crate::output::summary::one_line(&summary));
        println!(
            "deadline misses {} (no torque {}, non-finite {}), stale {}, duplicate {}, records lost {}",
            summary.deadline_misses,
            run.misses_no_torque,
            run.misses_non_finite,
            run.stale_torques,
            run.duplicate_torques,
            run.records_lost
        );
        print!(
            "{}",
            stats::table(&[
                ("round trip", run.latency_ns),
                ("tick lateness", run.tick_jitter_ns),
                ("compute", run.compute_ns),
                ("state one-way", run.state_oneway_ns),
                ("torque one-way", run.torque_oneway_ns),
            ])
        );
        println!("wrote {}", self.out.display());
        match &fault {
            Some(f) => {
                eprintln!("safety stop: {f}");
                ExitCode::from(Exit::Fault)
            }
            None => ExitCode::SUCCESS,
        }
    }

    fn kill_children(&mut self) {
        for c in &mut self.children {
            if let Some(ch) = &mut c.child {
                let _ = ch.kill();
                let _ = ch.wait();
            }
            c.child = None;
        }
    }

    fn drain_lifecycle(&mut self, ports: &Ports<N>, run: &mut RunStats) {
        loop {
            let l = match ports.lifecycle.receive() {
                Ok(Some(sample)) => *sample,
                Ok(None) => break,
                Err(_) => {
                    ports.receive_failures.set(ports.receive_failures.get() + 1);
                    break;
                }
            };
            let idx = match l.role {
                Role::PLANT => 0,
                Role::CONTROLLER => 1,
                _ => continue,
            };
            let c = &mut self.children[idx];
            let role = c.role.to_string();
            match l.event {
                LifecycleEvent::READY => {
                    c.ready = true;
                    c.health = Health::ALIVE;
                    if l.role == Role::PLANT {
                        run.deadline_ns = Some(l.deadline_ns);
                    }
                    run.rt.insert(role, ChildRt::of(&l).with_sched_read_back());
                }
                LifecycleEvent::EXITING | LifecycleEvent::FAILED => {
                    run.steady_state_allocations.insert(role.clone(), l.steady_state_allocations);
                    run.iceoryx2_sends.insert(role.clone(), l.iceoryx2_sends);
                    run.send_failures.insert(role.clone(), l.send_failures);
                    run.receive_failures.insert(role, l.receive_failures);
                    let detail = ipc::get_text(&l.detail);
                    if l.event == LifecycleEvent::FAILED {
                        tracing::warn!("{} reports: {detail}", c.role);
                        c.detail = detail;
                    }
                }
                _ => {}
            }
        }
    }

    fn response(&self, hist: &RunHistograms) -> ControlResponse {
        let l = &self.live;
        let mut r = ControlResponse {
            status: ResponseStatus::OK,
            state: l.state,
            active_law: LawCode::of(l.active_law),
            plant_health: self.children[0].health,
            controller_health: self.children[1].health,
            realtime: u32::from(l.realtime),
            tick: l.tick.unwrap_or(0),
            ticks_total: l.ticks_total,
            switch_tick: 0,
            deadline_misses: l.misses,
            rate_hz: l.rate_hz,
            roundtrip: stats::wire(&hist.roundtrip),
            lateness: stats::wire(&hist.lateness),
            compute: stats::wire(&hist.compute),
            state_oneway: stats::wire(&hist.state_oneway),
            torque_oneway: stats::wire(&hist.torque_oneway),
            ..ControlResponse::default()
        };
        ipc::put_text(&mut r.message, &format!("{} ({})", l.name, self.scenario.display_name()));
        r
    }

    fn serve(
        &mut self,
        ports: &Ports<N>,
        pending: &mut Vec<(PendingRequest, LawId)>,
        stop_sent: &mut bool,
        hist: &RunHistograms,
    ) {
        loop {
            let req = match ports.server.receive() {
                Ok(Some(req)) => req,
                Ok(None) => break,
                Err(_) => {
                    ports.receive_failures.set(ports.receive_failures.get() + 1);
                    break;
                }
            };
            let kind = req.kind;
            let law = req.law.law();
            let mut resp = self.response(hist);
            match kind {
                RequestKind::STATUS | RequestKind::STATS => {
                    ports.count(req.send_copy(resp));
                }
                RequestKind::STOP => {
                    if !*stop_sent {
                        ports.count(
                            ports.plant_cmd.send_copy(PlantCommand { kind: PlantCmd::STOP, ..Default::default() }),
                        );
                        *stop_sent = true;
                    }
                    ports.count(req.send_copy(resp));
                }
                RequestKind::SWITCH => match law {
                    Some(l) if self.live.state != RunState::RUNNING => {
                        resp.status = ResponseStatus::NOT_RUNNING;
                        ipc::put_text(&mut resp.message, &format!("the stack is not running; cannot switch to {l}"));
                        ports.count(req.send_copy(resp));
                    }
                    Some(l) if l == self.live.active_law && pending.is_empty() => {
                        resp.status = ResponseStatus::ALREADY_ACTIVE;
                        resp.switch_tick = self.live.tick.unwrap_or(0);
                        ipc::put_text(&mut resp.message, &format!("{l} is already active"));
                        ports.count(req.send_copy(resp));
                    }
                    Some(l) => {
                        ports.count(ports.ctrl_cmd.send_copy(ControllerCommand {
                            law: LawCode::of(l),
                            reserved: 0,
                            at_tick: NEXT_TICK,
                            id: 0,
                        }));
                        pending.push((req, l));
                    }
                    None => {
                        resp.status = ResponseStatus::BAD_LAW;
                        ipc::put_text(&mut resp.message, "unknown law");
                        ports.count(req.send_copy(resp));
                    }
                },
                _ => {
                    resp.status = ResponseStatus::UNKNOWN_REQUEST;
                    ipc::put_text(&mut resp.message, "unknown request");
                    ports.count(req.send_copy(resp));
                }
            }
        }
    }
}

/// Writes the faults the tracker has opened since the last call as recording events.
fn record_faults<const N: usize>(sink: &mut TraceSink<N>, tracker: &FaultTracker, seen: &mut usize) {
    for f in &tracker.faults[(*seen).min(tracker.faults.len())..] {
        sink.event(EventMsg {
            tick: f.tick,
            t: 0.0,
            kind: "fault".into(),
            detail: format!("{}: {}; reaction: {}", f.kind, f.detail, f.reaction),
            from: None,
            to: None,
        });
    }
    *seen = tracker.faults.len();
}

/// A `switch` request held until its switch shows in the records.
type PendingRequest =
    iceoryx2::active_request::ActiveRequest<shared_types::stack::Ipc, ipc::ControlRequest, (), ControlResponse, ()>;

/// The supervisor's ports, and what they failed to send or receive.
struct Ports<const N: usize> {
    record: iceoryx2::port::subscriber::Subscriber<shared_types::stack::Ipc, TickRecord<N>, ()>,
    diagnostics: iceoryx2::port::subscriber::Subscriber<shared_types::stack::Ipc, ipc::Diagnostics<N>, ()>,
    lifecycle: iceoryx2::port::subscriber::Subscriber<shared_types::stack::Ipc, ipc::Lifecycle, ()>,
    plant_cmd: iceoryx2::port::publisher::Publisher<shared_types::stack::Ipc, PlantCommand, ()>,
    ctrl_cmd: iceoryx2::port::publisher::Publisher<shared_types::stack::Ipc, ControllerCommand, ()>,
    server: iceoryx2::port::server::Server<shared_types::stack::Ipc, ipc::ControlRequest, (), ControlResponse, ()>,
    send_failures: std::cell::Cell<u64>,
    receive_failures: std::cell::Cell<u64>,
}

impl<const N: usize> Ports<N> {
    fn new(s: &StackServices<N>) -> Result<Self, StackError> {
        let n = &s.names;
        Ok(Self {
            record: s
                .record
                .subscriber_builder()
                .buffer_size(RECORD_BUFFER)
                .create()
                .map_err(port_error("subscriber", &n.record))?,
            diagnostics: s
                .diagnostics
                .subscriber_builder()
                .create()
                .map_err(port_error("subscriber", &n.diagnostics))?,
            lifecycle: s.lifecycle.subscriber_builder().create().map_err(port_error("subscriber", &n.lifecycle))?,
            plant_cmd: s
                .plant_cmd
                .publisher_builder()
                .backpressure_strategy(BackpressureStrategy::DiscardData)
                .create()
                .map_err(port_error("publisher", &n.plant_cmd))?,
            ctrl_cmd: s
                .controller_cmd
                .publisher_builder()
                .backpressure_strategy(BackpressureStrategy::DiscardData)
                .create()
                .map_err(port_error("publisher", &n.controller_cmd))?,
            server: s
                .control
                .as_ref()
                .expect("the supervisor creates the control service")
                .server_builder()
                .create()
                .map_err(port_error("server", &n.control))?,
            send_failures: std::cell::Cell::new(0),
            receive_failures: std::cell::Cell::new(0),
        })
    }

    /// Counts a failed send.
    fn count<T, E>(&self, sent: Result<T, E>) {
        if sent.is_err() {
            self.send_failures.set(self.send_failures.get() + 1);
        }
    }

    /// Moves the records waiting in the record service into `join`, up to [`JOIN_BACKLOG`]
    /// held; true when it stopped there (more may wait).
    fn drain_records(&self, join: &mut DiagnosticsJoin<N>) -> bool {
        let now = now_ns();
        // Bounded: what the writer has not taken yet stays in iceoryx2's record buffer.
        while join.backlog() < JOIN_BACKLOG {
            match self.record.receive() {
                Ok(Some(sample)) => join.record(*sample, now),
                Ok(None) => return false,
                Err(_) => {
                    self.receive_failures.set(self.receive_failures.get() + 1);
                    return false;
                }
            }
        }
        true
    }

    /// Moves every diagnostics sample waiting into `join`.
    fn drain_diagnostics(&self, join: &mut DiagnosticsJoin<N>) {
        loop {
            match self.diagnostics.receive() {
                Ok(Some(sample)) => join.diagnostics(*sample),
                Ok(None) => break,
                Err(_) => {
                    self.receive_failures.set(self.receive_failures.get() + 1);
                    break;
                }
            }
        }
    }
}
