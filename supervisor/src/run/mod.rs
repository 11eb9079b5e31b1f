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
pub mod stats;

use std::io::IsTerminal;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitCode};
use std::time::{Duration, Instant};

use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use shared_types::ipc::{
    self, ControlResponse, ControllerCommand, FallbackCode, Health, LawCode, LifecycleEvent, MissCode, PlantCmd,
    PlantCommand, RequestKind, ResponseStatus, Role, RunState, TickRecord, NEXT_TICK, RECORD_BUFFER,
};
use shared_types::rt::{now_ns, WaitKind};
use shared_types::scenario::{Fallback, RunMode, Scenario};
use shared_types::stack::{create_node, StackError, StackServices};
use shared_types::{signals, Exit, LawId};

use crate::output::summary::{Percentiles, RunStats, Summary};
use crate::simulate::{LawSwitch, SafetyStop, Trace, TraceRow};
use faults::{Enforce, FaultReport, FaultTracker};
use stats::RunHistograms;

/// How often the supervisor drains records and serves the CLI while a run goes on. The record
/// buffer holds 65 536 ticks, so this costs no records; fewer wake-ups disturb the children less.
const SUPERVISOR_POLL_NS: u64 = 2_000_000;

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
    // Switches past a shortened run are dropped rather than refused.
    let n = s.tick_count();
    let keep: Vec<_> = s.switches.iter().filter(|sw| s.switch_tick(sw) < n).cloned().collect();
    s.switches = keep;
    s.validate().map_err(|(key, reason)| {
        format!("{}: key `{key}` (after the command-line flags): {reason}", args.scenario.display())
    })?;
    if s.link.is_some() && s.realtime.mode == RunMode::Realtime {
        return Err(format!(
            "{}: key `link`: the emulated link runs in simulate and lockstep; real-time link emulation is not built yet (use --mode lockstep)",
            args.scenario.display()
        ));
    }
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

fn spawn(role: &'static str, binary: &str, name: &str, scenario: &Path, extra: &[String]) -> Result<ChildProc, String> {
    let path = child_binary(binary)?;
    let child = std::process::Command::new(&path)
        .arg("--name")
        .arg(name)
        .arg("--scenario")
        .arg(scenario)
        .args(extra)
        // Own process group: a terminal's Ctrl-C reaches the supervisor only, which stops the
        // children in order.
        .process_group(0)
        .spawn()
        .map_err(|e| format!("cannot start {}: {e}", path.display()))?;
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

struct Supervisor<const N: usize> {
    name: String,
    scenario: Scenario,
    out: PathBuf,
    /// Kept alive for the run: its services and ports live as long as the node.
    _node: iceoryx2::node::Node<shared_types::stack::Ipc>,
    /// Kept alive for the run (the ports below are made from it).
    _services: StackServices<N>,
    ports: Option<Ports<N>>,
    children: Vec<ChildProc>,
    live: Live,
}

impl<const N: usize> Supervisor<N> {
    fn start(args: &RunArgs, name: String, scenario: Scenario) -> Result<Self, (Exit, String)> {
        let usage = |m: String| (Exit::Usage, m);
        crate::output::create_dir(&args.out).map_err(|e| usage(e.to_string()))?;
        let resolved = args.out.join("scenario.toml");
        let text = toml::to_string(&scenario).map_err(|e| usage(format!("cannot write the resolved scenario: {e}")))?;
        std::fs::write(&resolved, text).map_err(|e| usage(format!("{}: {e}", resolved.display())))?;

        let node = create_node(&name, "supervisor").map_err(|e| usage(e.to_string()))?;
        let services = match StackServices::create(&node, &name) {
            Ok(s) => s,
            Err(e @ StackError::NameInUse(_)) => return Err(usage(e.to_string())),
            Err(e) => return Err(usage(e.to_string())),
        };
        // The supervisor's ports exist before any child starts, so that no ready message is
        // sent before its receiver exists.
        let ports = Ports::new(&services).map_err(usage)?;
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
                match spawn(role_name, binary, &name, &resolved, &[]) {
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
            _services: services,
            ports: Some(ports),
            children,
            live,
        })
    }

    fn supervise(mut self, args: &RunArgs) -> ExitCode {
        let s = self.scenario.clone();
        let realtime = s.realtime.mode == RunMode::Realtime;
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
        let ports = self.ports.take().expect("ports are made at start");
        let mut trace = Trace {
            has_run_columns: true,
            dt: s.dt,
            rows: Vec::with_capacity(n as usize),
            switches: Vec::new(),
            safety_stop: None,
        };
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
            let _ = ports.ctrl_cmd.send_copy(ControllerCommand {
                law: LawCode::of(law),
                reserved: 0,
                at_tick: tick,
                id: 0,
            });
        }
        // Let the command reach the controller before the first state does.
        std::thread::sleep(Duration::from_millis(5));
        let t0 = now_ns() + 20_000_000;
        let _ = ports.plant_cmd.send_copy(PlantCommand { kind: PlantCmd::START, reserved: 0, t0_ns: t0 });
        self.live.state = RunState::RUNNING;

        // 3. Watch.
        let mut expected: u64 = 0;
        while !done {
            // Records.
            let mut drained = 0;
            while let Ok(Some(sample)) = ports.record.receive() {
                let r: TickRecord<N> = *sample;
                drop(sample);
                if r.tick > expected {
                    run.records_lost += r.tick - expected;
                }
                if r.tick < expected && !trace.rows.is_empty() {
                    continue;
                }
                expected = r.tick + 1;
                let row = TraceRow::of_record(&r, s.dt, s.law, true, realtime);
                if let Some(prev) = trace.rows.last() {
                    if prev.law != row.law && r.fallback == FallbackCode::NONE {
                        trace.switches.push(LawSwitch { tick: r.tick, from: prev.law, to: row.law });
                        // Answer the `switch` requests this satisfies.
                        let mut i = 0;
                        while i < pending_switches.len() {
                            if pending_switches[i].1 == row.law {
                                let (req, _) = pending_switches.swap_remove(i);
                                let mut resp = self.response(&hist);
                                resp.status = ResponseStatus::OK;
                                resp.switch_tick = r.tick;
                                let _ = req.send_copy(resp);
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
                if r.t_torque_sent_ns != 0 {
                    last_torque_sent_ns = r.t_torque_sent_ns;
                }
                last_record_ns = r.t_state_sent_ns.max(r.t_wake_ns);
                match tracker.record(&r) {
                    Enforce::SafetyStop if !safe_stop_sent => {
                        let _ =
                            ports.plant_cmd.send_copy(PlantCommand { kind: PlantCmd::SAFE_STOP, ..Default::default() });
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
                        let _ = ports.ctrl_cmd.send_copy(ControllerCommand {
                            law: LawCode::of(other),
                            reserved: 0,
                            at_tick: NEXT_TICK,
                            id: 0,
                        });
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
                trace.rows.push(row);
                if r.flags & ipc::RECORD_LAST != 0 {
                    done = true;
                }
                drained += 1;
                if drained > 100_000 {
                    break;
                }
            }
            self.drain_lifecycle(&ports, &mut run);
            self.serve(&ports, &mut pending_switches, &mut stop_sent, &hist);
            if stop_sent && ended_by.is_none() {
                ended_by = Some("stop command".into());
            }
            if signals::stop_requested() && !stop_sent {
                let _ = ports.plant_cmd.send_copy(PlantCommand { kind: PlantCmd::STOP, ..Default::default() });
                stop_sent = true;
                ended_by = Some("signal".into());
            }
            if last_heartbeat.elapsed() >= Duration::from_millis(100) {
                last_heartbeat = Instant::now();
                let _ = ports.plant_cmd.send_copy(PlantCommand { kind: PlantCmd::HEARTBEAT, ..Default::default() });
            }
            for c in &mut self.children {
                c.poll();
            }
            if external_controller && last_liveness_check.elapsed() >= Duration::from_millis(100) {
                last_liveness_check = Instant::now();
                if self.children[1].health == Health::ALIVE
                    && shared_types::stack::node_alive(&self.name, "controller") == Some(false)
                {
                    self.children[1].health = Health::DEAD;
                    self.children[1].exit = Some("its iceoryx2 node is dead".into());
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
                let last_answered =
                    trace.rows.iter().rev().find(|r| r.run.is_some_and(|x| x.fallback == FallbackCode::NONE));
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
                    match spawn("controller", "controller-proc", &self.name, &resolved, &extra) {
                        Ok(c) => {
                            restarts += 1;
                            self.children[1] = c;
                            // Scheduled switches still ahead go to the new controller.
                            for (at, l) in crate::simulate::scheduled_switches(&s) {
                                if at > tick {
                                    let _ = ports.ctrl_cmd.send_copy(ControllerCommand {
                                        law: LawCode::of(l),
                                        reserved: 0,
                                        at_tick: at,
                                        id: 0,
                                    });
                                }
                            }
                            format!("restarted controller-proc (restart {restarts} of {}), estimates restored from the last published torque; plant on fallback meanwhile", s.safety.max_restarts)
                        }
                        Err(e) => {
                            let _ = ports
                                .plant_cmd
                                .send_copy(PlantCommand { kind: PlantCmd::SAFE_STOP, ..Default::default() });
                            safe_stop_sent = true;
                            fault.get_or_insert_with(|| {
                                format!("controller-proc died at tick {tick} and could not be restarted: {e}")
                            });
                            "restart failed; safe stop".into()
                        }
                    }
                } else {
                    let _ = ports.plant_cmd.send_copy(PlantCommand { kind: PlantCmd::SAFE_STOP, ..Default::default() });
                    safe_stop_sent = true;
                    fault.get_or_insert_with(|| format!("controller-proc died at tick {tick}"));
                    "safe stop: arm brought to rest, run ended".into()
                };
                tracker.push(FaultReport {
                    tick,
                    t: tick as f64 * s.dt,
                    kind: "controller-died".into(),
                    detail: format!("controller-proc exited: {status}"),
                    reaction,
                    detection_ms,
                    ticks: 1,
                });
            }
            let plant_gone = !self.children[0].alive() || self.children[0].health == Health::EXITED;
            if plant_gone && !done {
                // Take what is still buffered, then end.
                while let Ok(Some(sample)) = ports.record.receive() {
                    let r: TickRecord<N> = *sample;
                    if r.tick >= expected {
                        run.records_lost += r.tick - expected;
                        expected = r.tick + 1;
                        hist.add(&r, realtime);
                        trace.rows.push(TraceRow::of_record(&r, s.dt, s.law, true, realtime));
                    }
                }
                self.drain_lifecycle(&ports, &mut run);
                let why = self.children[0].exit.clone().unwrap_or_else(|| "vanished".into());
                let detail = self.children[0].detail.clone();
                let detail = if detail.is_empty() { String::new() } else { format!(": {detail}") };
                let tick = trace.rows.last().map_or(0, |r| r.tick + 1);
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
                eprint!(
                    "\r  tick {:>8}/{n}  misses {:>6}  law {}  p99 round trip {:>8.1} µs ",
                    self.live.tick.map_or(0, |t| t + 1),
                    self.live.misses,
                    self.live.active_law,
                    rt99
                );
            }
            if !done {
                shared_types::rt::sleep_until_ns(now_ns() + SUPERVISOR_POLL_NS);
            }
        }
        if progress {
            eprintln!();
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
            let _ = req.send_copy(resp);
        }

        // 5. Records.
        if let Some(f) = &fault {
            let tick = trace.rows.last().map_or(0, |r| r.tick + 1);
            trace.safety_stop = Some(SafetyStop { tick, reason: f.clone() });
        }
        run.ended_by = ended_by.unwrap_or_else(|| if fault.is_some() { "fault".into() } else { "completed".into() });
        run.latency_ns = Percentiles::of(&hist.roundtrip);
        run.tick_jitter_ns = Percentiles::of(&hist.lateness);
        run.compute_ns = Percentiles::of(&hist.compute);
        run.state_oneway_ns = Percentiles::of(&hist.state_oneway);
        run.torque_oneway_ns = Percentiles::of(&hist.torque_oneway);
        let mut summary = Summary::of(&trace, s.display_name(), "run");
        summary.run = Some(run.clone());
        summary.faults = tracker.faults.clone();
        let written = crate::output::write_trace_and_figures(&self.out, &trace, s.display_name(), !args.no_figures)
            .and_then(|()| summary.write(&self.out.join("summary.json")));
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
        while let Ok(Some(sample)) = ports.lifecycle.receive() {
            let l = *sample;
            let idx = match l.role {
                Role::PLANT => 0,
                Role::CONTROLLER => 1,
                _ => continue,
            };
            let detail = ipc::get_text(&l.detail);
            let c = &mut self.children[idx];
            match l.event {
                LifecycleEvent::READY => {
                    c.ready = true;
                    c.health = Health::ALIVE;
                    if l.role == Role::PLANT {
                        run.deadline_ns = number_after(&detail, "deadline ");
                    }
                    run.rt.insert(c.role.to_string(), detail.clone());
                }
                LifecycleEvent::EXITING | LifecycleEvent::FAILED => {
                    if let Some(n) = number_after(&detail, "steady-state allocations ") {
                        run.steady_state_allocations.insert(c.role.to_string(), n);
                    }
                    if let Some(n) = number_after(&detail, "iceoryx2 sends ") {
                        run.iceoryx2_sends.insert(c.role.to_string(), n);
                    }
                    if l.event == LifecycleEvent::FAILED {
                        tracing::warn!("{} reports: {detail}", c.role);
                    }
                    c.detail = detail;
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
        while let Ok(Some(req)) = ports.server.receive() {
            let kind = req.kind;
            let law = req.law.law();
            let mut resp = self.response(hist);
            match kind {
                RequestKind::STATUS | RequestKind::STATS => {
                    let _ = req.send_copy(resp);
                }
                RequestKind::STOP => {
                    if !*stop_sent {
                        let _ = ports.plant_cmd.send_copy(PlantCommand { kind: PlantCmd::STOP, ..Default::default() });
                        *stop_sent = true;
                    }
                    let _ = req.send_copy(resp);
                }
                RequestKind::SWITCH => match law {
                    Some(l) if self.live.state != RunState::RUNNING => {
                        resp.status = ResponseStatus::NOT_RUNNING;
                        ipc::put_text(&mut resp.message, &format!("the stack is not running; cannot switch to {l}"));
                        let _ = req.send_copy(resp);
                    }
                    Some(l) if l == self.live.active_law && pending.is_empty() => {
                        resp.status = ResponseStatus::ALREADY_ACTIVE;
                        resp.switch_tick = self.live.tick.unwrap_or(0);
                        ipc::put_text(&mut resp.message, &format!("{l} is already active"));
                        let _ = req.send_copy(resp);
                    }
                    Some(l) => {
                        let _ = ports.ctrl_cmd.send_copy(ControllerCommand {
                            law: LawCode::of(l),
                            reserved: 0,
                            at_tick: NEXT_TICK,
                            id: 0,
                        });
                        pending.push((req, l));
                    }
                    None => {
                        resp.status = ResponseStatus::BAD_LAW;
                        ipc::put_text(&mut resp.message, "unknown law");
                        let _ = req.send_copy(resp);
                    }
                },
                _ => {
                    resp.status = ResponseStatus::UNKNOWN_REQUEST;
                    ipc::put_text(&mut resp.message, "unknown request");
                    let _ = req.send_copy(resp);
                }
            }
        }
    }
}

/// The number right after `key` in `text`.
fn number_after(text: &str, key: &str) -> Option<u64> {
    let rest = &text[text.find(key)? + key.len()..];
    rest.split(|c: char| !c.is_ascii_digit()).next()?.parse().ok()
}

/// A `switch` request held until its switch shows in the records.
type PendingRequest =
    iceoryx2::active_request::ActiveRequest<shared_types::stack::Ipc, ipc::ControlRequest, (), ControlResponse, ()>;

/// The supervisor's ports.
struct Ports<const N: usize> {
    record: iceoryx2::port::subscriber::Subscriber<shared_types::stack::Ipc, TickRecord<N>, ()>,
    lifecycle: iceoryx2::port::subscriber::Subscriber<shared_types::stack::Ipc, ipc::Lifecycle, ()>,
    plant_cmd: iceoryx2::port::publisher::Publisher<shared_types::stack::Ipc, PlantCommand, ()>,
    ctrl_cmd: iceoryx2::port::publisher::Publisher<shared_types::stack::Ipc, ControllerCommand, ()>,
    server: iceoryx2::port::server::Server<shared_types::stack::Ipc, ipc::ControlRequest, (), ControlResponse, ()>,
}

impl<const N: usize> Ports<N> {
    fn new(s: &StackServices<N>) -> Result<Self, String> {
        fn e(what: &'static str) -> impl Fn(String) -> String {
            move |err| format!("{what}: {err}")
        }
        Ok(Self {
            record: s
                .record
                .subscriber_builder()
                .buffer_size(RECORD_BUFFER)
                .create()
                .map_err(|x| e("record subscriber")(format!("{x:?}")))?,
            lifecycle: s
                .lifecycle
                .subscriber_builder()
                .create()
                .map_err(|x| e("lifecycle subscriber")(format!("{x:?}")))?,
            plant_cmd: s
                .plant_cmd
                .publisher_builder()
                .backpressure_strategy(BackpressureStrategy::DiscardData)
                .create()
                .map_err(|x| e("plant command publisher")(format!("{x:?}")))?,
            ctrl_cmd: s
                .controller_cmd
                .publisher_builder()
                .backpressure_strategy(BackpressureStrategy::DiscardData)
                .create()
                .map_err(|x| e("controller command publisher")(format!("{x:?}")))?,
            server: s
                .control
                .as_ref()
                .expect("the supervisor creates the control service")
                .server_builder()
                .create()
                .map_err(|x| e("control server")(format!("{x:?}")))?,
        })
    }
}
