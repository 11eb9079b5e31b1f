//! The supervisor of one stack: a small state machine over typed parts.
//!
//! ```text
//!  Starting ──ready──▶ Running ──last record / stop / plant gone──▶ Stopping ──▶ written
//!     │ child exits, timeout, Ctrl-C                                    (children leave,
//!     ▼                                                                  outputs written)
//!   exit 1 or 2 (StartError::exit)
//! ```
//!
//! The parts: the [`ChildSet`] (plant and controller processes), the [`Ports`], the
//! [`RecordIngest`] (one path for every record, during the run and after a plant's death), the
//! [`ControlServer`] (the CLI verbs), the [`FaultPolicy`] (stack events → reactions) and the
//! restart from a typed [`ResumeState`](controller_proc::ResumeState) ([`restart`]). While
//! running, the supervisor sleeps in an iceoryx2 WaitSet: it wakes on the plant's "records
//! waiting" event (every [`RECORDS_NOTIFY_EVERY`] ticks and after the last record), on its
//! drain interval ([`drain_interval_ns`]), or on a signal (a child's SIGCHLD, SIGINT, SIGTERM).
//! Where it can take a core from a child (real time, not SCHED_IDLE), it works only inside each
//! tick's window, a quarter to three quarters of the period after the tick is due, and sleeps
//! to a window's start instead ([`slicing`](super::slicing)).

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use iceoryx2::prelude::{CallbackProgression, SignalHandlingMode, WaitSet, WaitSetBuilder, WaitSetGuard};
use tsm_core::Exit;
use tsm_model::outcome::{Outcome, RemoteLoss, RunEnd};
use tsm_model::scenario::{RunMode, Scenario};
use tsm_runtime::child::core_for;
use tsm_runtime::rt::now_ns;
use tsm_runtime::signals;
use tsm_wire::ipc;
use tsm_wire::ipc::{Health, LifecycleEvent, PlantCmd, Role, RunState, NEXT_TICK};
use tsm_wire::stack::{create_node, Ipc, StackError, StackServices, RECORDS_NOTIFY_EVERY};

use super::children::{ChildError, ChildSet, Which};
use super::control::{ControlServer, Live};
use super::ingest::{RecordIngest, Taken};
use super::policy::{FaultPolicy, Reaction, StackEvent};
use super::ports::{Ports, RecordsListener, JOIN_BACKLOG};
use super::remote::RemoteWatch;
use super::slicing::{Slicing, SlicingReport, WorkMeter};
use super::{drain_interval_ns, restart, sched, stats, RunArgs};
use crate::output::stream::{StreamError, TraceSink};
use crate::output::summary::{ChildRt, Percentiles, RunStats};
use crate::output::OutputError;
use crate::record::writer::{McapRecorder, RunFacts};
use crate::record::EventMsg;

/// Why a stack did not start; [`StartError::exit`] gives its exit code.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// An output (the directory, scenario.toml, trace.csv, the recording) cannot be made.
    #[error(transparent)]
    Output(#[from] StreamError),
    /// `--foxglove` cannot serve (a non-loopback address, the port in use).
    #[error(transparent)]
    Foxglove(#[from] super::foxglove::FoxgloveError),
    /// The resolved scenario does not serialise as TOML.
    #[error("cannot write the resolved scenario: {0}")]
    ResolvedScenario(#[from] toml::ser::Error),
    /// The stack's node, services or ports cannot be made.
    #[error(transparent)]
    Stack(#[from] StackError),
    /// A child cannot be started.
    #[error(transparent)]
    Child(#[from] ChildError),
    /// A child exited before it said it was ready.
    #[error("{role} exited during start-up ({status})")]
    ChildExited {
        /// `plant`, `controller` or `link-proc`.
        role: &'static str,
        /// Its exit status.
        status: String,
        /// It exited with [`Exit::Usage`]: it refused its input (link-proc an endpoint it does
        /// not take, say), as it said before exiting.
        refused_input: bool,
    },
    /// The children were not all ready within `--ready-timeout`.
    #[error("start-up timed out waiting for {}", waiting.join(" and "))]
    TimedOut {
        /// The roles not ready.
        waiting: Vec<&'static str>,
        /// Every one of them is started by hand or on another host.
        by_hand: bool,
    },
    /// SIGINT or SIGTERM came before the children were ready.
    #[error("start-up interrupted waiting for {}", waiting.join(" and "))]
    Interrupted {
        /// The roles not ready.
        waiting: Vec<&'static str>,
    },
}

impl StartError {
    /// The exit code. Bad input (2): an output path that cannot be written (the outputs are
    /// opened before any child starts), a name in use, a process of other sample types under
    /// the name, a /dev/shm without room for a stack (refused by its statvfs check before any
    /// segment is made), a child binary that is not built, a child that exits refusing its
    /// input (its own exit 2), and a hand-started or remote process that did not come within
    /// the timeout. A failure (1): a child that dies (any other exit, or a signal) or never
    /// gets ready during start-up, a start-up interrupted by a signal, iceoryx2 refusing a
    /// node, service or port for another reason, and the OS refusing to start a child.
    pub fn exit(&self) -> Exit {
        match self {
            StartError::Output(_) => Exit::Usage,
            StartError::Foxglove(e) => e.exit(),
            StartError::Stack(e) => stack_exit(e),
            StartError::Child(e) => e.exit(),
            StartError::ChildExited { refused_input: true, .. } | StartError::TimedOut { by_hand: true, .. } => {
                Exit::Usage
            }
            StartError::ResolvedScenario(_)
            | StartError::ChildExited { refused_input: false, .. }
            | StartError::TimedOut { by_hand: false, .. }
            | StartError::Interrupted { .. } => Exit::Fault,
        }
    }
}

/// The exit code of a stack that iceoryx2 would not set up: the set-ups the stack refuses are
/// bad input (2), any other iceoryx2 failure is a failure (1).
fn stack_exit(e: &StackError) -> Exit {
    match e {
        StackError::NameInUse(_)
        | StackError::NoSuchStack(_)
        | StackError::IncompatibleTypes { .. }
        | StackError::OutOfMemory { .. } => Exit::Usage,
        StackError::Port { .. } | StackError::Iox { .. } => Exit::Fault,
    }
}

/// Longest stretch the supervisor drains (and writes) records before it serves the CLI and
/// sends a heartbeat again.
const DRAIN_BUDGET: Duration = Duration::from_millis(50);
const DRAIN_BUDGET_NS: u64 = DRAIN_BUDGET.as_nanos() as u64;

/// Records (and diagnostics) moved into the join per pass of a drain in windows: a few, so
/// that the window's close is checked every few records.
const SLICE_BATCH: usize = 4;
const _: () = assert!(SLICE_BATCH < JOIN_BACKLOG);

/// The buffer of trace.csv's rows where the loop works in windows (in real time they are
/// spooled in binary, [`crate::output::spool`], and the spool's bytes go out as follows). A write(2) into the page cache is not
/// preempted on this PREEMPT_NONE kernel, so the loop writes the rows out itself, from inside
/// a window with room for the write, once [`SLICE_WRITE_AT`] bytes wait ([`Slicing::write_room_ns`]);
/// the buffer fills by itself (a write wherever it happens) only if no window had the room
/// for twice that long. Few large writes cost the kernel far less per byte than many small
/// ones (`dd` of 40 MB into ext4's page cache here: 45 ms in 4 KiB writes, 10 ms in 64 KiB
/// ones), and trace.csv's page-cache writes in 4 KiB pieces were a sixth of the supervisor's
/// CPU time at 5 kHz with `spin` (perf).
const SLICE_WRITE_BUFFER: usize = 64 * 1024;

/// The bytes of the spool that wait before the loop writes them out in a window.
const SLICE_WRITE_AT: usize = SLICE_WRITE_BUFFER / 2;

/// How often the supervisor tells the plant it is alive.
const HEARTBEAT: Duration = Duration::from_millis(100);

/// How often a hand-started controller's liveness is read from its ports.
const LIVENESS_CHECK: Duration = Duration::from_millis(100);

/// Longest a controller's end waits for its verdict while the records made before it was seen
/// are still being taken (a drain that far behind): after it, the end is a death.
const CONTROLLER_END_GRACE_NS: u64 = 1_000_000_000;

/// The supervisor of one stack of an `N`-joint arm.
pub struct Supervisor<const N: usize> {
    scenario: Scenario,
    out: PathBuf,
    /// Kept alive for the run: its services and ports live as long as the node.
    _node: iceoryx2::node::Node<Ipc>,
    /// Kept alive for the run (the ports are made from it); its dynamic configuration shows
    /// the controller's ports.
    services: StackServices<N>,
    ports: Ports<N>,
    children: ChildSet,
    live: Live,
    /// trace.csv, the recording, the online summary and figures, fed as records are taken.
    sink: TraceSink<N>,
    ingest: RecordIngest<N>,
    control: ControlServer,
    policy: FaultPolicy,
    run: RunStats,
    /// A stop command or a signal ended the run.
    ended_by: Option<RunEnd>,
    /// The plant's last record is in (or the plant is gone).
    done: bool,
    /// When the controller was first seen gone, ns, while its end waits for its verdict
    /// ([`Self::judge_controller_end`]).
    controller_gone_ns: Option<u64>,
    /// Two hosts: the remote controller's heartbeat.
    remote: Option<RemoteWatch>,
    /// `--foxglove`: the live server's thread.
    foxglove: Option<super::foxglove::LiveServer>,
    /// The tick windows the watch loop works in, where it can preempt a child (`None`
    /// elsewhere).
    slicing: Option<Slicing>,
    slicing_report: SlicingReport,
    /// The watch loop's stretches of work between sleeps.
    meter: WorkMeter,
    /// The supervisor's CPU time while the loop runs.
    cpu_running: stats::CpuSpan,
}

impl<const N: usize> Supervisor<N> {
    /// Creates the outputs, the services and the ports, then starts the children.
    pub fn start(args: &RunArgs, name: String, scenario: Scenario) -> Result<Self, StartError> {
        let output = |e: OutputError| StartError::Output(e.into());
        crate::output::create_dir(&args.out).map_err(output)?;
        let resolved = args.out.join("scenario.toml");
        let text = toml::to_string(&scenario)?;
        std::fs::write(&resolved, text).map_err(|e| output(crate::output::io_err(&resolved)(e)))?;
        // The outputs are opened before any child starts, so a bad path is bad input.
        let record = args.record.clone().or_else(|| scenario.record.mcap.as_ref().map(|p| args.out.join(p)));
        super::foxglove::check_rate(&args.foxglove)?;
        let mcap = match &record {
            Some(p) => Some(
                McapRecorder::<N>::create(p, &scenario)
                    .map_err(StreamError::from)?
                    .scene_rate(args.foxglove.foxglove_rate),
            ),
            None => None,
        };
        let mut sink = TraceSink::<N>::create(
            &args.out,
            scenario.dt,
            true,
            scenario.link.is_some(),
            crate::output::robust::RobustColumns::of_scenario(&scenario),
            !args.no_figures,
            mcap,
        )?;
        // The server is bound before any child starts: a port in use is bad input.
        let foxglove = match super::foxglove::start::<N>(&args.foxglove, &scenario)? {
            Some((feed, server)) => {
                sink.set_live(feed);
                Some(server)
            }
            None => None,
        };

        let node = create_node(&name, "supervisor")?;
        let services = StackServices::create(&node, &name)?;
        // The supervisor's ports exist before any child starts, so that no ready message is
        // sent before its receiver exists.
        let mut ports = Ports::new(&services)?;
        if args.link.remote_controller {
            ports.wake_link_after_commands(&node, &name)?;
        }
        let remote = if args.link.remote_controller {
            let timeout = Duration::from_secs_f64(scenario.safety.heartbeat_timeout_ms / 1e3);
            Some(RemoteWatch::create(&node, &name, timeout)?)
        } else {
            None
        };
        let children =
            ChildSet::start(&name, &resolved, &args.external, args.link.remote_controller.then_some(&args.link))?;
        let realtime = scenario.realtime.mode == RunMode::Realtime;
        let live = Live {
            name: name.clone(),
            scenario: scenario.display_name().to_string(),
            state: RunState::STARTING,
            active_law: scenario.law,
            tick: None,
            ticks_total: scenario.tick_count(),
            misses: 0,
            rate_hz: scenario.rate_hz(),
            realtime,
            plant: Health::STARTING,
            controller: Health::STARTING,
        };
        let run = RunStats {
            run_mode: if realtime { "realtime".into() } else { "lockstep".into() },
            name,
            rate_hz: scenario.rate_hz(),
            ..RunStats::default()
        };
        let rt = &scenario.realtime;
        let effective = rt.supervisor_priority.effective(rt.mode, rt.plant_wait, rt.controller_wait);
        let slicing = Slicing::for_run(rt.mode, effective, (scenario.dt * 1e9).round() as u64);
        if rt.mode == RunMode::Realtime {
            // In real time the rows' text waits until the loop has ended.
            sink.spool_rows(if slicing.is_some() { SLICE_WRITE_BUFFER } else { crate::output::stream::WRITE_CHUNK })?;
        }
        let mut ingest = RecordIngest::new(scenario.dt, scenario.law, realtime);
        if let Some(l) = scenario.link.as_ref().filter(|l| l.path.states()) {
            // The state's diagnostics come after the state path's delay (and the jitter's tail).
            ingest.join_mut().hold_for_state_link(l.delay_ns() + tsm_model::scenario::us_to_ns(40.0 * l.jitter_us));
        }
        Ok(Self {
            ingest,
            policy: FaultPolicy::new(&scenario, children.external_controller),
            control: ControlServer::new().with_out_dir(&args.out),
            out: args.out.clone(),
            _node: node,
            services,
            ports,
            children,
            live,
            sink,
            run,
            ended_by: None,
            done: false,
            controller_gone_ns: None,
            remote,
            foxglove,
            slicing,
            slicing_report: SlicingReport::default(),
            meter: WorkMeter::new(now_ns()),
            cpu_running: stats::CpuSpan::default(),
            scenario,
        })
    }

    fn realtime(&self) -> bool {
        self.scenario.realtime.mode == RunMode::Realtime
    }

    /// Runs the stack through its phases and writes the outputs.
    pub fn supervise(mut self, args: &RunArgs) -> ExitCode {
        let realtime = self.realtime();
        // Lockstep runs as fast as the pair can: size the interval for 200 000 ticks a second.
        let heartbeat_timeout_ns = (self.scenario.safety.heartbeat_timeout_ms * 1e6) as u64;
        let drain_ns = if realtime {
            drain_interval_ns(self.scenario.rate_hz(), super::REALTIME_DRAIN_LONGEST_NS, heartbeat_timeout_ns)
        } else {
            drain_interval_ns(200_000.0, super::LOCKSTEP_DRAIN_LONGEST_NS, heartbeat_timeout_ns)
        };
        let s = &self.scenario;
        eprintln!(
            "tsm-rt: stack `{}`: {} ({} ticks at {} Hz, {}), output {}",
            self.live.name,
            s.display_name(),
            s.tick_count(),
            s.rate_hz(),
            if realtime { "realtime" } else { "lockstep" },
            self.out.display()
        );
        // The watch loop goes low now that the children run (restarts come from the spawner).
        let rt = &s.realtime;
        let child_cores: Vec<usize> =
            [core_for(rt.plant_core, 0), core_for(rt.controller_core, 1)].into_iter().flatten().collect();
        let loops = sched::ChildLoops { mode: rt.mode, plant: rt.plant_wait, controller: rt.controller_wait };
        let supervisor_sched = sched::lower(rt.supervisor_priority, loops, &child_cores);
        for n in &supervisor_sched.notes {
            tracing::debug!("supervisor scheduling: {n}");
        }
        self.run.supervisor_sched = Some(supervisor_sched);
        if let Some(sl) = self.slicing {
            // The loop sleeps to a window's start, a fraction of a period away: without this,
            // the default 50 µs slack of a SCHED_OTHER thread would move each wake-up.
            self.slicing_report = SlicingReport {
                on: true,
                window_us: [sl.open_ns as f64 / 1e3, sl.close_ns as f64 / 1e3],
                timer_slack_ns: tsm_runtime::rt::set_timer_slack().ok().flatten(),
                ..SlicingReport::default()
            };
        }
        self.run.drain_interval_ms = drain_ns as f64 / 1e6;

        // Starting.
        if let Err(e) = self.start_up(args) {
            self.children.kill_all();
            eprintln!("error: {e}");
            return ExitCode::from(e.exit());
        }
        self.cpu_running.start();
        self.begin();
        // Running.
        let progress = !args.quiet && std::io::stderr().is_terminal();
        self.watch(drain_ns, progress);
        self.cpu_running.stop();
        if progress {
            crate::terminal::end_progress();
        }
        // Stopping: the controller leaves on the plant's last state; wait, then insist.
        self.live.state = RunState::STOPPING;
        let (ports, run) = (&self.ports, &mut self.run);
        self.children.leave(Duration::from_secs(3), |children| drain_lifecycle(ports, children, run));
        self.sync_live();
        self.control.finish(&self.ports, &self.live, &self.ingest.hist);
        self.slicing_report.work_ns = self.meter.percentiles();
        self.run.supervisor_slicing = Some(self.slicing_report.clone());
        self.write()
    }

    /// The ready handshake: both children ready, or why not.
    fn start_up(&mut self, args: &RunArgs) -> Result<(), StartError> {
        let waits_for_other = !args.external.is_empty() || args.link.remote_controller;
        let ready_timeout =
            Duration::from_secs_f64(args.ready_timeout.unwrap_or(if waits_for_other { 120.0 } else { 10.0 }));
        if self.remote.is_some() {
            eprintln!(
                "tsm-rt: stack `{}`: waiting for its controller on the other host (controller-proc --remote --name {} beside a link-proc --name {})",
                self.live.name, self.live.name, self.live.name
            );
        }
        let t_start = Instant::now();
        while !self.children.all_ready() {
            drain_lifecycle(&self.ports, &mut self.children, &mut self.run);
            self.children.poll();
            // A controller-proc we started also says ready on the lifecycle service, once it
            // can answer; we wait for that, so that START does not outrun its set-up.
            if let Some(r) = &mut self.remote {
                // The remote controller: its lifecycle READY (above) or its first heartbeat.
                let ports = &self.ports;
                if r.poll(|| ports.receive_failed()) && !self.children.controller.ready {
                    self.children.controller.ready = true;
                    self.children.controller.health = Health::ALIVE;
                }
            } else {
                self.children.note_external_controller_ready(self.services.controller_peer());
            }
            if let Some(c) = self.children.ended() {
                return Err(StartError::ChildExited {
                    role: c.role,
                    status: c.exit.clone().unwrap_or_default(),
                    refused_input: c.exit_code == Some(i32::from(Exit::Usage.code())),
                });
            }
            if signals::stop_requested() {
                return Err(StartError::Interrupted { waiting: self.children.waiting() });
            }
            if t_start.elapsed() > ready_timeout {
                let by_hand = self.children.waiting_by_hand();
                return Err(StartError::TimedOut { waiting: self.children.waiting(), by_hand });
            }
            self.serve();
            std::thread::sleep(Duration::from_millis(1));
        }
        Ok(())
    }

    /// The scheduled switches (the same path as `supervisor switch`), then START.
    fn begin(&mut self) {
        for (tick, law) in crate::simulate::scheduled_switches(&self.scenario) {
            self.ports.switch_law(law, tick);
        }
        // Let the command reach the controller before the first state does.
        std::thread::sleep(Duration::from_millis(5));
        let t0 = now_ns() + 20_000_000;
        let realtime = self.realtime();
        self.sink.record_facts(&RunFacts {
            mode: format!("run ({})", if realtime { "realtime" } else { "lockstep" }),
            t0_unix_ns: crate::record::writer::unix_now_ns() + t0.saturating_sub(now_ns()),
            extra: [
                ("stack".to_string(), self.live.name.clone()),
                ("rate_hz".to_string(), self.scenario.rate_hz().to_string()),
            ]
            .into_iter()
            .collect(),
        });
        self.ingest.started(t0);
        self.ports.start_plant(t0);
        self.live.state = RunState::RUNNING;
    }

    /// Running: drain, serve, watch the children, then sleep in the WaitSet until the plant's
    /// event, the drain interval or a signal.
    fn watch(&mut self, drain_ns: u64, progress: bool) {
        let interval = Duration::from_nanos(drain_ns);
        let listener = self.ports.take_records_listener();
        let waitset = WaitSetBuilder::new().signal_handling_mode(SignalHandlingMode::Disabled).create::<Ipc>();
        // Without a WaitSet (an iceoryx2 resource limit) the loop sleeps for its interval: the
        // plant's event is a shortcut, the interval alone is enough.
        let waker = match (&waitset, &listener) {
            (Ok(ws), Some(l)) => match (ws.attach_notification(l), ws.attach_interval(interval)) {
                (Ok(records), Ok(tick)) => Some((ws, l, records, tick)),
                (n, t) => {
                    tracing::warn!(
                        "the watch loop sleeps for its interval: cannot attach to a WaitSet ({:?}, {:?})",
                        n.err(),
                        t.err()
                    );
                    None
                }
            },
            (Err(e), _) => {
                tracing::warn!("the watch loop sleeps for its interval: no WaitSet ({e:?})");
                None
            }
            (Ok(_), None) => None,
        };
        let mut last_heartbeat = Instant::now();
        let mut last_liveness_check = Instant::now();
        let mut last_progress = Instant::now();
        self.meter.woke(now_ns());
        while !self.done {
            // Records, then the diagnostics (sent after their torque, so before the record of
            // the next tick), joined by tick; at most DRAIN_BUDGET of them at a time, so that
            // heartbeats, the CLI and the liveness checks keep their pace however far behind
            // the writing is.
            let behind = self.drain_sliced();
            // In windows, the periodic flush waits for one with room for its write.
            if self.slicing.is_none_or(|sl| sl.has_room(self.ingest.schedule_anchor_ns(), now_ns())) {
                self.sink.maybe_flush();
            }
            drain_lifecycle(&self.ports, &mut self.children, &mut self.run);
            self.serve();
            if self.control.stop_sent() && self.ended_by.is_none() {
                self.ended_by = Some(RunEnd::StopCommand);
            }
            if signals::stop_requested() && !self.control.stop_sent() {
                self.control.stop(&self.ports);
                self.ended_by = Some(RunEnd::Signal);
            }
            if last_heartbeat.elapsed() >= HEARTBEAT {
                last_heartbeat = Instant::now();
                self.ports.plant(PlantCmd::HEARTBEAT);
            }
            self.children.poll();
            if self.remote.is_some() {
                self.watch_remote();
            } else if self.children.external_controller && last_liveness_check.elapsed() >= LIVENESS_CHECK {
                last_liveness_check = Instant::now();
                self.children.check_external_controller(self.services.controller_peer());
            }
            let records_waiting = self.ingest.backlog() > 0 || self.ports.records_waiting();
            let ending = self.done || self.control.stop_sent() || self.policy.safe_stop_sent();
            if !self.done && self.children.controller_died(ending) {
                self.judge_controller_end(records_waiting);
            }
            // A plant that ran ahead of the writer may have ended normally: first take every
            // record it left (the drain above sees its last-tick flag), then judge.
            if self.children.plant_gone() && !self.done && !records_waiting {
                self.on_plant_death();
            }
            if progress && last_progress.elapsed() > Duration::from_millis(250) {
                last_progress = Instant::now();
                let rt99 = self.ingest.hist.roundtrip.value_at_quantile(0.99) as f64 / 1e3;
                crate::terminal::show_progress(format!(
                    "  tick {:>8}/{}  misses {:>6}  law {}  p99 round trip {:>8.1} µs ",
                    self.live.tick.map_or(0, |t| t + 1),
                    self.live.ticks_total,
                    self.live.misses,
                    self.live.active_law,
                    rt99
                ));
            }
            if !self.done && !behind {
                self.meter.sleeps(now_ns());
                self.wait(waker.as_ref().map(|(ws, l, records, _)| (*ws, *l, records)), drain_ns);
                self.meter.woke(now_ns());
            }
        }
    }

    /// Sleeps until the plant's records event, the WaitSet's interval or a signal (SIGCHLD of a
    /// dead child, SIGINT, SIGTERM interrupt the wait: `WaitSetRunResult::Interrupt`); without
    /// a WaitSet, or should a wait fail, for the interval or until a signal.
    fn wait(&self, waker: Option<(&WaitSet<Ipc>, &RecordsListener, &WaitSetGuard<'_, '_, Ipc>)>, drain_ns: u64) {
        if let Some(sl) = self.slicing {
            // In windows: wake at a window's start, about an interval from now (a signal cuts
            // it short). The records event is not waited for: it would wake the loop at any
            // phase; the plant's buffer holds far more than an interval.
            let (start, _) = sl.window(self.ingest.schedule_anchor_ns(), now_ns() + drain_ns);
            signals::sleep_until_ns_or_signal(start);
            return;
        }
        if let Some((ws, listener, records)) = waker {
            let mut failed_takes = 0;
            let woke = ws.wait_and_process_once_with_timeout(
                |id| {
                    // Consume the notifications, or the WaitSet reports them again at once.
                    if id.has_event_from(records) && listener.try_wait(|_| {}).is_err() {
                        failed_takes += 1;
                    }
                    CallbackProgression::Continue
                },
                // The interval attachment paces the loop; a timeout of the same length from
                // each wait's start would add a wake-up out of phase with it.
                Duration::from_nanos(drain_ns.saturating_mul(2)),
            );
            for _ in 0..failed_takes {
                self.ports.receive_failed();
            }
            if woke.is_ok() {
                return;
            }
            self.ports.receive_failed();
        }
        signals::sleep_until_ns_or_signal(now_ns() + drain_ns);
    }

    /// Drains as [`Self::drain`] does; where the loop works in windows ([`Slicing`]), only
    /// inside them, sleeping to the next window's start while records wait, for at most
    /// [`DRAIN_BUDGET`]. A loop whose records waiting pass half the record buffer drains in
    /// one go instead, so that none is lost. Returns whether records were left waiting.
    fn drain_sliced(&mut self) -> bool {
        let Some(sl) = self.slicing else { return self.drain(false, None) };
        let started = now_ns();
        loop {
            let now = now_ns();
            // The ticks since the last record taken was made: about the records waiting (a
            // plant that stopped making records counts too).
            let since = if self.ingest.last_record_ns > 0 { self.ingest.last_record_ns } else { started };
            if now.saturating_sub(since) / sl.period_ns > tsm_wire::ipc::RECORD_BUFFER as u64 / 2 {
                self.slicing_report.unsliced_drains += 1;
                return self.drain(false, None);
            }
            let (start, end) = sl.window(self.ingest.schedule_anchor_ns(), now);
            if start > now {
                self.nap_until(start);
                continue;
            }
            let behind = self.drain(false, Some(end));
            let after = now_ns();
            if after > end + sl.period_ns / 10 {
                self.slicing_report.overruns += 1;
            }
            if !behind || self.done || after.saturating_sub(started) >= DRAIN_BUDGET_NS {
                return behind;
            }
            let (next, _) = sl.window(self.ingest.schedule_anchor_ns(), after.max(end));
            self.nap_until(next);
        }
    }

    /// Sleeps (a signal cuts it short) until `t_ns`, a window's start.
    fn nap_until(&mut self, t_ns: u64) {
        self.meter.sleeps(now_ns());
        signals::sleep_until_ns_or_signal(t_ns);
        self.meter.woke(now_ns());
        self.slicing_report.naps += 1;
    }

    /// Takes the records the join releases, through the one ingest path, and carries out what
    /// each asks for. `flush`: the plant is gone (release everything; no budget). `until`: stop
    /// at this time (the window's close; records are then moved [`SLICE_BATCH`] at a time, in
    /// passes until none waits), else after [`DRAIN_BUDGET`]. Returns whether records were left
    /// waiting (the time ran out or the join is full).
    fn drain(&mut self, flush: bool, until: Option<u64>) -> bool {
        let behind = self.take_records(flush, until);
        self.record_new_faults();
        behind
    }

    /// [`Self::drain`] without the faults' events.
    fn take_records(&mut self, flush: bool, until: Option<u64>) -> bool {
        let batch = if until.is_some() { SLICE_BATCH } else { usize::MAX };
        let published = !flush && self.services.diagnostics_published();
        let started = Instant::now();
        let mut taken = 0_u64;
        loop {
            // The clock is read once per SLICE_BATCH records: a window's close is overshot by
            // a few records' time at most, and a record's hold for its diagnostics by as much.
            let mut now = now_ns();
            if until.is_some_and(|end| now >= end) {
                return true;
            }
            let more = self.ports.drain_records(self.ingest.join_mut(), batch);
            self.ports.drain_diagnostics(self.ingest.join_mut(), batch);
            while let Some(t) = self.ingest.take_next(now, published, flush, &mut self.sink, &mut self.policy) {
                self.after_record(t);
                taken += 1;
                if (taken as usize).is_multiple_of(SLICE_BATCH) {
                    now = now_ns();
                    if until.is_some_and(|end| now >= end) {
                        return true;
                    }
                }
                if let Some(end) = until {
                    self.write_in_window(end);
                }
                // The diagnostics published while this batch is taken (a record waits for its
                // own at most HOLD_NS from when it was drained, and a batch can take longer).
                if taken.is_multiple_of(64) {
                    self.ports.drain_diagnostics(self.ingest.join_mut(), batch);
                }
                if until.is_none() && !flush && taken.is_multiple_of(256) && started.elapsed() > DRAIN_BUDGET {
                    return true;
                }
            }
            // One pass without a window (the join holds up to JOIN_BACKLOG); in one, passes
            // until the records are taken or the window closes.
            if until.is_none() || !more || self.done {
                return more;
            }
        }
    }

    /// In a window closing at `end`: writes trace.csv's rows out once [`SLICE_WRITE_AT`] bytes
    /// wait (or a flush is due) and the window has room for the write.
    fn write_in_window(&mut self, end: u64) {
        let Some(sl) = self.slicing else { return };
        let waiting = self.sink.csv_buffered();
        if waiting == 0 || (waiting < SLICE_WRITE_AT && !self.sink.flush_due()) {
            return;
        }
        if end.saturating_sub(now_ns()) >= sl.write_room_ns() {
            if self.sink.flush_due() {
                self.sink.flush();
            } else {
                self.sink.write_csv();
            }
        }
    }

    /// The faults the policy reported since the last call, as events of the recording.
    fn record_new_faults(&mut self) {
        let new: Vec<_> = self.policy.new_faults().to_vec();
        for f in new {
            let text = format!("{}: {}; reaction: {}", f.kind, f.detail, f.reaction);
            self.control.event(f.tick, ipc::WatchEventKind::FAULT, ipc::LawCode::default(), &text);
            self.sink.event(EventMsg::fault(f.tick, f.kind, text));
        }
    }

    fn sync_live(&mut self) {
        self.live.active_law = self.ingest.active_law;
        self.live.tick = self.ingest.tick;
        self.live.misses = self.ingest.counts.misses();
        self.live.plant = self.children.plant.health;
        self.live.controller = self.children.controller.health;
    }

    fn serve(&mut self) {
        self.sync_live();
        self.control.serve(&self.ports, &self.live, &mut self.ingest.hist);
    }

    /// What a taken record asks for.
    fn after_record(&mut self, t: Taken) {
        self.sync_live();
        if let Some(law) = t.switched_to {
            // Answer the `switch` requests this satisfies.
            self.control.switched(&self.ports, law, t.tick, &self.live, &self.ingest.hist);
        }
        self.carry_out(t.reaction);
        if t.last {
            self.done = true;
        }
    }

    fn carry_out(&mut self, reaction: Reaction) {
        match reaction {
            Reaction::Nothing => {}
            Reaction::SafeStop => self.ports.plant(PlantCmd::SAFE_STOP),
            Reaction::SwitchLaw => self.ports.switch_law(self.ingest.active_law.other(), NEXT_TICK),
            Reaction::RestartController => {
                let (tick, state) = restart::resume_state(self.sink.last_answered(), &self.scenario);
                let n = self.policy.restarts() + 1;
                let event =
                    match restart::restart(&mut self.children, &self.ports, &self.scenario, &self.out, n, tick, &state)
                    {
                        Ok(()) => StackEvent::<'_, N>::Restarted,
                        Err(e) => StackEvent::RestartFailed(e),
                    };
                let next = self.policy.react(event);
                self.carry_out(next);
            }
            Reaction::EndRun => {
                // Stop the controller in order.
                self.children.terminate_controller();
                self.done = true;
            }
            Reaction::KillSelf => {
                // SAFETY: raise(2) on ourselves: the injected supervisor crash.
                unsafe { libc::raise(libc::SIGKILL) };
            }
        }
    }

    /// Two hosts: the remote controller's heartbeat and this host's link-proc. A silent
    /// heartbeat or a dead link-proc, while the plant runs, is a `RemoteLost` (once).
    fn watch_remote(&mut self) {
        let Some(r) = &mut self.remote else { return };
        let ports = &self.ports;
        r.poll(|| ports.receive_failed());
        let ending = self.done || self.control.stop_sent() || self.policy.safe_stop_sent();
        if r.lost_reported || ending || self.children.plant_gone() {
            return;
        }
        let why = match (self.children.link_ended(), r.silent_for()) {
            (Some(status), _) => RemoteLoss::LinkProcExited { status },
            (None, Some(d)) => RemoteLoss::HeartbeatSilent {
                silent_ms: d.as_secs_f64() * 1e3,
                timeout_ms: self.scenario.safety.heartbeat_timeout_ms,
            },
            (None, None) => return,
        };
        r.lost_reported = true;
        self.children.controller.health = Health::DEAD;
        self.children.controller.exit = Some(why.to_string());
        let tick = self.sink.last_answered().map_or(0, |r| r.tick + 1);
        let sent = self.ingest.last_torque_sent_ns;
        let detection_ms = (sent > 0).then(|| now_ns().saturating_sub(sent) as f64 / 1e6);
        tracing::warn!("remote controller lost at tick {tick}: {why}");
        let event: StackEvent<'_, N> = StackEvent::RemoteLost { tick, why, detection_ms };
        let reaction = self.policy.react(event);
        self.carry_out(reaction);
    }

    /// The controller is gone while the plant runs and its last record is not taken. A
    /// controller that answered the last state and left ended normally, but its end can be
    /// seen before the writer takes the last tick's records: so, as for the plant, the verdict
    /// waits while records wait. It waits only for the records made before the end was seen:
    /// once one made after it is taken and the run goes on, once none waits, or after
    /// [`CONTROLLER_END_GRACE_NS`], the end is a death ([`Self::on_controller_death`]). The
    /// last record, taken first, ends the run instead (`done`), and no death is reported. In
    /// real time an end seen before the last tick can be due is a death at once.
    fn judge_controller_end(&mut self, records_waiting: bool) {
        let now = now_ns();
        let seen = *self.controller_gone_ns.get_or_insert(now);
        let past_it = self.ingest.last_record_ns > seen;
        let before_the_last_tick = self.last_tick_due_earliest_ns().is_some_and(|due| seen < due);
        if !records_waiting || past_it || before_the_last_tick || now.saturating_sub(seen) >= CONTROLLER_END_GRACE_NS {
            self.controller_gone_ns = None;
            self.on_controller_death();
        }
    }

    /// Real time: the earliest the last tick can be due, t0 + (N − 1)·h (a stall only delays
    /// it), ns. `None` in lockstep, which keeps no clock, and before the start.
    fn last_tick_due_earliest_ns(&self) -> Option<u64> {
        let t0 = self.ingest.t0_ns();
        if !self.realtime() || t0 == 0 {
            return None;
        }
        let period_ns = (self.scenario.dt * 1e9).round() as u64;
        Some(t0 + self.live.ticks_total.saturating_sub(1) * period_ns)
    }

    /// The controller died while the plant runs: restart it or bring the arm to rest.
    fn on_controller_death(&mut self) {
        let detected = now_ns();
        // The first tick the dead controller did not answer.
        let tick = self.sink.last_answered().map_or(0, |r| r.tick + 1);
        let status = self.children.controller.exit.clone().unwrap_or_default();
        self.children.controller.health = Health::STARTING;
        let sent = self.ingest.last_torque_sent_ns;
        let detection_ms = (sent > 0).then(|| detected.saturating_sub(sent) as f64 / 1e6);
        let event: StackEvent<'_, N> = StackEvent::ControllerDied { tick, status, detection_ms };
        let reaction = self.policy.react(event);
        self.carry_out(reaction);
    }

    /// The plant is gone before its last record: take what it left (the same ingest path,
    /// flushing), then end.
    fn on_plant_death(&mut self) {
        self.drain(true, None);
        drain_lifecycle(&self.ports, &mut self.children, &mut self.run);
        let why = self.children.plant.exit.clone().unwrap_or_else(|| "vanished".into());
        let detail = self.children.plant.detail.clone();
        let tick = self.sink.last().map_or(0, |r| r.tick + 1);
        let last = self.ingest.last_record_ns;
        let detection_ms = (last > 0).then(|| now_ns().saturating_sub(last) as f64 / 1e6);
        let event: StackEvent<'_, N> = StackEvent::PlantDied { tick, why, detail, detection_ms };
        let reaction = self.policy.react(event);
        self.carry_out(reaction);
    }

    /// Writes trace.csv, summary.json, the figures and the recording; the exit code of the run.
    fn write(mut self) -> ExitCode {
        self.record_new_faults();
        let s = &self.scenario;
        let c = self.ingest.counts;
        let run = &mut self.run;
        run.misses_no_torque = c.misses_no_torque;
        run.misses_non_finite = c.misses_non_finite;
        run.fallback_ticks = c.fallback_ticks;
        run.stale_torques = c.stale_torques;
        run.duplicate_torques = c.duplicate_torques;
        run.records_lost = c.records_lost;
        run.diagnostics_missing = self.ingest.diagnostics_missing();
        run.send_failures.insert("supervisor".into(), self.ports.send_failures.get());
        run.receive_failures.insert("supervisor".into(), self.ports.receive_failures.get());

        let outcome = Outcome::of(self.ended_by, self.policy.fault.clone());
        if let Some(f) = &outcome.fault {
            let tick = self.sink.last().map_or(0, |r| r.tick + 1);
            self.sink.event(EventMsg::safety_stop(tick, f));
        }
        // The live server serves what is left in its queue, then stops.
        let live = self.sink.take_live();
        if let Some(server) = self.foxglove.take() {
            let f = server.finish(live);
            println!(
                "foxglove: {} rows served, {} dropped (queue full), {} offered; {} frames handed to clients, \
                 {} reports of a client's backlog full",
                f.served, f.dropped, f.offered, f.client_frames, f.backlog_full_reports
            );
            self.run.foxglove = Some(f);
        }
        // The rows spooled during the loop become trace.csv's text now, before the CPU is read.
        self.run.trace_spooled = self.sink.write_spooled();
        let run = &mut self.run;
        run.ended_by = outcome.end.to_string();
        run.supervisor_cpu_s = stats::own_cpu_seconds().unwrap_or(f64::NAN);
        let plant_seconds = self.sink.last().map_or(0.0, |r| r.t + s.dt);
        run.supervisor_cpu_running_s = self.cpu_running.seconds();
        run.supervisor_cpu_per_s =
            if plant_seconds > 0.0 { run.supervisor_cpu_running_s / plant_seconds } else { f64::NAN };
        run.overrun = match s.realtime.overrun {
            tsm_model::scenario::OverrunPolicy::Skip => "skip".into(),
            tsm_model::scenario::OverrunPolicy::CatchUp => "catch-up".into(),
        };
        let stalls = std::mem::take(&mut self.ingest.stalls);
        run.stall_count = stalls.count;
        run.ticks_skipped = stalls.ticks_skipped;
        run.ticks_caught_up = stalls.ticks_caught_up;
        run.stalls = stalls.events;
        let hist = &self.ingest.hist;
        run.latency_ns = Percentiles::of(&hist.roundtrip);
        run.tick_jitter_ns = Percentiles::of(&hist.lateness);
        run.compute_ns = Percentiles::of(&hist.compute);
        run.state_oneway_ns = Percentiles::of(&hist.state_oneway);
        run.torque_oneway_ns = Percentiles::of(&hist.torque_oneway);
        let mut summary = self.sink.summary(s.display_name(), "run", outcome.clone());
        summary.run = Some(run.clone());
        self.policy.tracker.miss_log.flush();
        summary.faults = self.policy.tracker.faults().to_vec();
        let title = s.display_name().to_string();
        let run = self.run.clone();
        let written =
            self.sink.finish(&self.out, &title).and_then(|()| Ok(summary.write(&self.out.join("summary.json"))?));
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
        if let Some(f) = &outcome.fault {
            eprintln!("safety stop: {f}");
        }
        ExitCode::from(outcome.exit())
    }
}

/// Takes the children's lifecycle messages: ready, and what they report on leaving.
fn drain_lifecycle<const N: usize>(ports: &Ports<N>, children: &mut ChildSet, run: &mut RunStats) {
    loop {
        let l = match ports.lifecycle.receive() {
            Ok(Some(sample)) => *sample,
            Ok(None) => break,
            Err(_) => {
                ports.receive_failed();
                break;
            }
        };
        let which = match l.role {
            Role::PLANT => Which::Plant,
            Role::CONTROLLER => Which::Controller,
            _ => continue,
        };
        let c = children.get_mut(which);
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

// The plant's notification cadence is part of this file's contract (see the module text).
const _: () = assert!(RECORDS_NOTIFY_EVERY > 0);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn start_errors_exit_by_their_variant() {
        let exited = StartError::ChildExited { role: "plant", status: "exit status: 3".into(), refused_input: false };
        assert_eq!(
            (exited.exit(), exited.to_string().as_str()),
            (Exit::Fault, "plant exited during start-up (exit status: 3)")
        );
        let ours = StartError::TimedOut { waiting: vec!["plant", "controller"], by_hand: false };
        assert_eq!(
            (ours.exit(), ours.to_string().as_str()),
            (Exit::Fault, "start-up timed out waiting for plant and controller")
        );
        assert_eq!(StartError::TimedOut { waiting: vec!["controller"], by_hand: true }.exit(), Exit::Usage);
        assert_eq!(StartError::Interrupted { waiting: vec!["controller"] }.exit(), Exit::Fault);
        let refused =
            StartError::ChildExited { role: "link-proc", status: "exit status: 2".into(), refused_input: true };
        assert_eq!(refused.exit(), Exit::Usage);
        assert_eq!(StartError::Stack(StackError::NameInUse("a".into())).exit(), Exit::Usage);
        let full = StackError::OutOfMemory { service: "the stack".into(), detail: "0.2 MiB free".into() };
        assert_eq!(StartError::Stack(full).exit(), Exit::Usage);
        let iox = StackError::Iox { what: "node".into(), detail: "InternalError".into() };
        assert_eq!(StartError::Stack(iox).exit(), Exit::Fault);
        let missing =
            ChildError::NotFound { name: "plant-proc".into(), dir: "/x".into(), build: "cargo build --release" };
        assert_eq!(StartError::Child(missing).exit(), Exit::Usage);
        let refused =
            ChildError::Spawn { path: "/x/plant-proc".into(), source: std::io::ErrorKind::PermissionDenied.into() };
        assert_eq!(StartError::Child(refused).exit(), Exit::Fault);
        let out = OutputError::Io { path: "/x".into(), source: std::io::ErrorKind::NotFound.into() };
        assert_eq!(StartError::Output(out.into()).exit(), Exit::Usage);
    }
}
