//! The `plant-proc` process: owns the tick, publishes the state, applies the torque.
//!
//! Per tick `k` (docs/WIRE.md, "What the plant does with each torque", from the outside):
//! 1. carry out the injected process faults of the tick ([`PlantNode::action`]: a stall, a
//!    kill);
//! 2. wait for the tick (real time: the absolute CLOCK_MONOTONIC schedule `t0 + k·h`;
//!    lockstep: at once); a wake-up more than a period late is an overrun, handled by
//!    `realtime.overrun` ([`Schedule`]): `catch-up` runs the missed ticks back to back, `skip`
//!    advances the arm over them with the fallback torque (records flagged skipped) and
//!    re-anchors the schedule;
//! 3. publish the state of tick `k` with the reference;
//! 4. poll the torque service, offering each torque to the node's gate, until the tick is
//!    settled or the deadline passes (lockstep: the lockstep timeout, re-sending the state
//!    every [`LOCKSTEP_RESEND_NS`]);
//! 5. finish the tick in the node (the torque or the fallback, the arm stepped) and publish
//!    its record to the supervisor.
//!
//! Lockstep behind a state link (`[link] path = "state" | "both"`): step 3 publishes, instead
//! of the tick's own state, each state that reaches the controller within the tick (the
//! node's virtual link), and step 4 waits for the torque of each in turn.
//!
//! Every decision of a tick is [`PlantNode`]'s; this file holds only the ports, the schedule,
//! the waits and the signals. The loop allocates nothing, takes no lock, logs nothing and makes
//! no syscall beyond the clock reads and the wait.
//!
//! Two hosts with the plant host's link in this process (`--link-listen`/`--link-peer`):
//! step 3 puts the state on Zenoh itself, after the controller commands waiting
//! ([`InProcessLink::send_waiting`]): the one exception, Zenoh's put allocates. Before the first
//! tick the loop takes those services from the link's sender thread and after the last gives
//! them back ([`link_proc::inprocess::Handoff`]); nothing of that runs per tick.

use std::path::PathBuf;
use std::process::ExitCode;
use std::rc::Rc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use nalgebra::SVector;
use tsm_model::scenario::{AcceptPolicy, RealtimeConfig, RunMode, Scenario};
use tsm_runtime::child::{core_for, LoopCounts, RunError};
use tsm_runtime::preloan::Preloaned;
use tsm_runtime::rt::{now_ns, setup_realtime, sleep_until_ns, RtSetup, WaitStrategy};
use tsm_runtime::{alloc_count, signals};
use tsm_wire::ipc::{self, Lifecycle, LifecycleEvent, PlantCmd, PlantCommand, StateSample, TickRecord, TorqueSample};
use tsm_wire::stack::{create_node, port_error, Ipc, LinkWake, StackServices, RECORDS_NOTIFY_EVERY};

use link_proc::config::LinkOptions;
use link_proc::inprocess::{InProcessLink, LinkSide};

use crate::node::{Ended, TickAction, LOCKSTEP_RESEND_NS};
use crate::{JointState, LoopFault, Plant, PlantError, PlantModel, PlantNode, Schedule};

/// Command line of `plant-proc`.
#[derive(clap::Parser, Debug)]
#[command(
    name = "plant-proc",
    version,
    about = "tsm-rt plant emulator: the scenario's arm (`[plant] model`: a two-link arm or any URDF arm), ticking and exchanging state and torque over iceoryx2"
)]
pub struct PlantArgs {
    /// Stack name (the services `tsm-rt/NAME/*`, created by `supervisor run`).
    #[arg(long)]
    pub name: String,
    /// Scenario file (the supervisor passes the resolved one from its output directory).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Override a scenario key (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// How long to wait for the supervisor's services and START, s.
    #[arg(long, default_value_t = 30.0)]
    pub start_timeout: f64,
    /// Notify this host's `link-proc` (its `link-wake` event) after each state, which wakes the
    /// link's sender to relay it at once (the controller is on another host).
    #[arg(long)]
    pub link_wake: bool,
    /// The plant host's side of the link in this process, listening on this endpoint
    /// (repeatable; tcp/ADDR:PORT or udp/ADDR:PORT; the controller's host connects): no
    /// `link-proc` on this host. plant-proc opens the Zenoh session and the plant's side of
    /// the bridge on the supervisor's services (docs/two-hosts.md), its loop puts each state,
    /// and the controller commands before it, on Zenoh at once, and a sender thread carries the
    /// commands while the loop does not run. `supervisor run --remote-controller
    /// --link-inprocess` starts it so. Replaces `--link-wake`; needs a build with `--features
    /// link-proc/zenoh`.
    #[arg(long, value_name = "tcp|udp/ADDR:PORT", conflicts_with_all = ["link_wake", "link_peer"])]
    pub link_listen: Vec<String>,
    /// The link in this process, connecting to this endpoint of the controller's host
    /// (repeatable). As `--link-listen` otherwise.
    #[arg(long, value_name = "tcp|udp/HOST:PORT", conflicts_with = "link_wake")]
    pub link_peer: Vec<String>,
    /// The in-process link's TLS with mutual authentication: DIR holds ca.pem, cert.pem and
    /// key.pem (scripts/link-certs.sh; link-proc's `--tls`).
    #[arg(long, value_name = "DIR")]
    pub link_tls: Option<PathBuf>,
    /// The in-process link's user-password authentication: FILE has one `user:password` a
    /// line, the first this host's own (link-proc's `--users`).
    #[arg(long, value_name = "FILE")]
    pub link_users: Option<PathBuf>,
}

impl PlantArgs {
    /// The link's options when it runs in this process (`--link-listen` or `--link-peer`).
    pub fn in_process_link(&self) -> Option<LinkOptions> {
        (!self.link_peer.is_empty() || !self.link_listen.is_empty()).then(|| LinkOptions {
            listen: self.link_listen.clone(),
            peer: self.link_peer.clone(),
            tls: self.link_tls.clone(),
            users: self.link_users.clone(),
        })
    }

    /// Checks what clap cannot: the link's authentication only with the link in this process,
    /// and its endpoints and files before the wait for the supervisor's services.
    fn check_link(&self) -> Result<(), RunError> {
        let Some(options) = self.in_process_link() else {
            if self.link_tls.is_some() || self.link_users.is_some() {
                return Err(RunError::Usage("--link-tls and --link-users need --link-listen or --link-peer".into()));
            }
            return Ok(());
        };
        let usage = |e: link_proc::config::ConfigError| RunError::Usage(e.to_string());
        let security = options.security().map_err(usage)?;
        link_proc::config::zenoh_json(&options.endpoints(), &security).map_err(usage)?;
        Ok(())
    }
}

/// Why `plant-proc` stopped short of its run.
#[derive(Debug, thiserror::Error)]
pub enum RunFault {
    /// The plant cannot be built.
    #[error(transparent)]
    Plant(#[from] PlantError),
    /// The supervisor sent no START within `--start-timeout`.
    #[error("no START from the supervisor")]
    NoStart,
    /// The loop ended before the last tick.
    #[error(transparent)]
    Loop(#[from] LoopFault),
}

impl From<RunFault> for RunError {
    fn from(e: RunFault) -> Self {
        RunError::Fault(e.to_string())
    }
}

fn lifecycle(event: LifecycleEvent, setup: &RtSetup, detail: &str) -> Lifecycle {
    tsm_runtime::child::lifecycle(ipc::Role::PLANT, event, setup, detail)
}

/// Runs `plant-proc` to the end of the scenario or a stop.
pub fn run(args: PlantArgs) -> ExitCode {
    tsm_runtime::child::run_child("plant-proc", &args.name, &args.scenario, &args.set, |s| run_scenario(&args, s))
}

fn run_scenario(args: &PlantArgs, s: &Scenario) -> Result<(), RunError> {
    tsm_core::with_dof!(s.dof(), N => run_arm::<N>(args, s), else Err(RunError::Dof(s.dof())))
}

/// How long plant-proc with the link in-process waits, after its last message, for the remote
/// controller's last lifecycle message to cross (what `link-proc --plant` is given by the
/// supervisor after the plant's exit).
const LINK_LINGER: Duration = Duration::from_millis(500);

/// Where the plant host's link runs, as [`open_link`] found it.
enum Link {
    /// Not in this process: one host, or this host's `link-proc`.
    Elsewhere,
    /// In this process, open.
    InProcess(Rc<InProcessLink>),
    /// A stop came while the link waited for the services.
    Stopped,
}

/// Opens the link in this process when asked (`--link-listen`/`--link-peer`): on the
/// supervisor's services (they exist: `StackServices::open` waited for them), and before the
/// real-time set-up, so that Zenoh's threads and the link's sender do not take the loop's core
/// and priority.
fn open_link(args: &PlantArgs) -> Result<Link, RunError> {
    let Some(options) = args.in_process_link() else { return Ok(Link::Elsewhere) };
    let timeout = Duration::from_secs_f64(args.start_timeout);
    match InProcessLink::open(&args.name, LinkSide::Plant, &options, timeout, signals::stop_flag()) {
        Ok(Some(link)) => {
            tracing::info!("plant-proc {}: bridging {}", args.name, link.describe());
            Ok(Link::InProcess(Rc::new(link)))
        }
        Ok(None) => Ok(Link::Stopped),
        Err(e) if e.is_usage() => Err(RunError::Usage(e.to_string())),
        Err(e) => Err(RunError::Fault(e.to_string())),
    }
}

fn run_arm<const N: usize>(args: &PlantArgs, s: &Scenario) -> Result<(), RunError> {
    args.check_link()?;
    let rt = &s.realtime;
    let node = create_node(&args.name, "plant")?;
    let services = StackServices::<N>::open(&node, &args.name, Duration::from_secs_f64(args.start_timeout))?;
    let link = match open_link(args)? {
        Link::Elsewhere => None,
        Link::InProcess(l) => Some(l),
        Link::Stopped => return Ok(()),
    };
    let setup = setup_realtime(core_for(rt.plant_core, 0), rt.fifo_priority, rt.mlockall);
    for w in &setup.warnings {
        tracing::warn!("plant-proc {}: {w}", args.name);
    }
    let lockstep = rt.mode == RunMode::Lockstep;
    let ports = Ports::<N>::open(&node, services, args, s, lockstep, link)?;
    let mut pnode = PlantNode::<N>::new(s).map_err(RunFault::from)?;
    if !lockstep {
        // Real time: the scenario's torque gate; a `[link]` is held by controller-proc.
        pnode.real_time();
    }
    let period_ns = (s.dt * 1e9).round() as u64;
    let deadline_ns = deadline_ns(rt, period_ns, pnode.plant_mut());
    let mut l = TickLoop {
        ports,
        newest: !lockstep && rt.accept == AcceptPolicy::Newest,
        node: pnode,
        counts: LoopCounts::default(),
        wait: WaitStrategy::for_realtime(rt.plant_wait, rt.spin_margin_us, period_ns),
        lockstep,
        period_ns,
        deadline_ns,
        lockstep_timeout_ns: (rt.lockstep_timeout_ms * 1e6) as u64,
        heartbeat_timeout_ns: (s.safety.heartbeat_timeout_ms * 1e6) as u64,
        last_heartbeat: 0,
        sends_steady: 0,
    };
    let ready = Lifecycle { deadline_ns, ..lifecycle(LifecycleEvent::READY, &setup, "ports open") };
    l.announce(ready);
    let Some(t0) = l.await_start(args.start_timeout, &setup)? else { return Ok(()) };
    // The link in this process: the loop puts what leaves this host from here on (once, not
    // per tick).
    if let Some(link) = &l.ports.link {
        link.loop_begins();
    }
    let allocations_at_start = alloc_count::allocations();
    let (outcome, allocations_steady) = l.run(Schedule::new(t0, period_ns, rt.overrun));
    let steady = alloc_count::allocations() - allocations_steady.unwrap_or(0).max(allocations_at_start);
    // Let the controller stop even when the loop ended early.
    let end = StateSample { tick: u64::MAX, flags: ipc::STATE_LAST, ..StateSample::default() };
    if l.ports.state.publisher().send_copy(end).is_err() {
        l.counts.send_failures += 1;
    }
    l.ports.link_wake.notify();
    // The link's sender thread carries what comes from now on (the supervisor's commands).
    let lifecycles_at_end = l.ports.link.as_ref().map(|link| {
        link.loop_ends();
        link.carried("lifecycle")
    });
    // The last record is out: wake the supervisor now rather than at its next interval.
    if l.ports.records_event.notify().is_err() {
        l.counts.send_failures += 1;
    }
    l.counts.send_failures += l.ports.link_wake.failed();
    l.counts.iceoryx2_sends = l.sends_steady;
    l.counts.steady_state_allocations = steady;
    let (event, detail) = match &outcome {
        Ok(()) => (LifecycleEvent::EXITING, "done".to_string()),
        Err(e) => (LifecycleEvent::FAILED, e.to_string()),
    };
    let last = l.counts.into_lifecycle(Lifecycle { deadline_ns, ..lifecycle(event, &setup, &detail) });
    let _ = l.ports.lifecycle.send_copy(last);
    // Give the subscribers a moment to take the last samples before the ports go away.
    std::thread::sleep(Duration::from_millis(20));
    // With the link in this process it goes with it: first the remote controller's last
    // lifecycle message (its counts, after its last diagnostics), or the linger's end.
    if let (Some(link), Some(at_end)) = (&l.ports.link, lifecycles_at_end) {
        let until = std::time::Instant::now() + LINK_LINGER;
        while link.carried("lifecycle") == at_end && std::time::Instant::now() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        // Its publish to the supervisor, after the count.
        std::thread::sleep(Duration::from_millis(5));
    }
    outcome.map_err(|e| RunFault::Loop(e).into())
}

/// The default deadline: the period less the plant's own work after it (step + record),
/// measured here as the worst of 200 warm steps, with a 5 µs floor; or `realtime.deadline_us`.
fn deadline_ns<const N: usize>(rt: &RealtimeConfig, period_ns: u64, plant: &mut Plant<N>) -> u64 {
    match rt.deadline_us {
        Some(us) => (us * 1e3).round() as u64,
        None => period_ns.saturating_sub(measure_step_ns(plant).max(5_000)).max(period_ns / 2),
    }
}

/// The ports of the plant.
struct Ports<const N: usize> {
    /// The next state sample is loaned ahead, off the round trip (tsm_runtime::preloan).
    state: Preloaned<StateSample<N>>,
    torque: Subscriber<Ipc, TorqueSample<N>, ()>,
    record: Publisher<Ipc, TickRecord<N>, ()>,
    cmd: Subscriber<Ipc, PlantCommand, ()>,
    records_event: Notifier<Ipc>,
    lifecycle: Publisher<Ipc, Lifecycle, ()>,
    /// After a state that should cross to another host: one syscall (this host's link-proc's
    /// event), or the in-process link's puts on Zenoh (the controller commands waiting, then
    /// the state).
    link_wake: LinkWake,
    /// The link in this process (`--link-listen`/`--link-peer`), for the handoff around the
    /// loop; its send is `link_wake`'s.
    link: Option<Rc<InProcessLink>>,
}

impl<const N: usize> Ports<N> {
    fn open(
        node: &Node<Ipc>,
        services: StackServices<N>,
        args: &PlantArgs,
        s: &Scenario,
        lockstep: bool,
        link: Option<Rc<InProcessLink>>,
    ) -> Result<Self, RunError> {
        let timeout = Duration::from_secs_f64(args.start_timeout);
        let names = &services.names;
        let state =
            Preloaned::new(services.state.publisher_builder().create().map_err(port_error("publisher", &names.state))?);
        let link_wake = match &link {
            // The remote link's exception to a loop that allocates nothing: the put is the
            // link's transport (`Bridge::send_waiting`).
            Some(l) => {
                let l = l.clone();
                LinkWake::in_process(Box::new(move || l.send_waiting()))
            }
            None => LinkWake::open(node, &args.name, args.link_wake, timeout)?,
        };
        let torque = services.torque.subscriber_builder().create().map_err(port_error("subscriber", &names.torque))?;
        let record = services.record.publisher_builder().backpressure_strategy(BackpressureStrategy::DiscardData);
        let record = if lockstep {
            // A lockstep run keeps no clock and its records are its result: when the
            // supervisor's record buffer is full, the plant waits for room (iceoryx2's adaptive
            // wait) rather than drop a record, for at most the heartbeat timeout. A supervisor
            // that takes no record for that long is taken as gone; from then on records that
            // find the buffer full are dropped at once (the supervisor, if it comes back, counts
            // them as lost).
            let limit = Duration::from_secs_f64(s.safety.heartbeat_timeout_ms / 1e3);
            let given_up = Arc::new(AtomicBool::new(false));
            record.set_backpressure_handler(move |info: &BackpressureInfo| {
                if given_up.load(Ordering::Relaxed) {
                    BackpressureAction::DiscardData
                } else if info.elapsed_time >= limit {
                    given_up.store(true, Ordering::Relaxed);
                    BackpressureAction::DiscardData
                } else {
                    BackpressureAction::Retry
                }
            })
        } else {
            // Real time: the plant never waits for the recorder; a full buffer loses the record,
            // which the supervisor counts (`records_lost`).
            record
        };
        Ok(Self {
            state,
            torque,
            record: record.create().map_err(port_error("publisher", &names.record))?,
            cmd: services
                .plant_cmd
                .subscriber_builder()
                .create()
                .map_err(port_error("subscriber", &names.plant_cmd))?,
            records_event: services
                .records_event
                .notifier_builder()
                .create()
                .map_err(port_error("notifier", &names.record))?,
            lifecycle: services
                .lifecycle
                .publisher_builder()
                .backpressure_strategy(BackpressureStrategy::DiscardData)
                .create()
                .map_err(port_error("publisher", &names.lifecycle))?,
            link_wake,
            link,
        })
    }
}

/// The plant's tick loop: the ports, the node and the loop's times and counts.
struct TickLoop<const N: usize> {
    ports: Ports<N>,
    node: PlantNode<N>,
    counts: LoopCounts,
    wait: WaitStrategy,
    lockstep: bool,
    /// `accept = "newest"` in real time: the plant holds out until the deadline, napping
    /// longer between polls.
    newest: bool,
    period_ns: u64,
    deadline_ns: u64,
    lockstep_timeout_ns: u64,
    heartbeat_timeout_ns: u64,
    last_heartbeat: u64,
    /// iceoryx2 0.10 allocates once per sample sent (see tests/tests/cross/ipc_alloc.rs): the
    /// sends of the steady state (tick 1 on), so that the report can tell those from any of ours.
    sends_steady: u64,
}

impl<const N: usize> TickLoop<N> {
    /// Sends a lifecycle message (a failed one is counted).
    fn announce(&mut self, l: Lifecycle) {
        if self.ports.lifecycle.send_copy(l).is_err() {
            self.counts.send_failures += 1;
        }
    }

    /// Waits for START (the supervisor sends it once both children are ready): tick 0's time,
    /// or `None` when a stop came first.
    fn await_start(&mut self, timeout_s: f64, setup: &RtSetup) -> Result<Option<u64>, RunError> {
        let deadline = now_ns() + (timeout_s * 1e9) as u64;
        let stopped = lifecycle(LifecycleEvent::EXITING, setup, "stopped before start");
        loop {
            if signals::stop_requested() {
                let _ = self.ports.lifecycle.send_copy(stopped);
                return Ok(None);
            }
            match self.ports.cmd.receive() {
                Ok(Some(cmd)) => match cmd.kind {
                    PlantCmd::START => {
                        self.last_heartbeat = now_ns();
                        return Ok(Some(if cmd.t0_ns == 0 { now_ns() } else { cmd.t0_ns }));
                    }
                    PlantCmd::STOP => {
                        let _ = self.ports.lifecycle.send_copy(stopped);
                        return Ok(None);
                    }
                    _ => {}
                },
                Ok(None) => {}
                Err(_) => self.counts.receive_failures += 1,
            }
            if now_ns() > deadline {
                let fault = RunFault::NoStart;
                let _ = self.ports.lifecycle.send_copy(lifecycle(LifecycleEvent::FAILED, setup, &fault.to_string()));
                return Err(fault.into());
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Runs the ticks on `schedule` to the end of the run; returns how it ended (why, if not
    /// normally) and the allocation count when the steady state began (after tick 0, which may
    /// still map the peers' segments).
    fn run(&mut self, mut schedule: Schedule) -> (Result<(), LoopFault>, Option<u64>) {
        let ticks = self.node.ticks();
        let mut allocations_steady = None;
        let mut k: u64 = 0;
        while k < ticks {
            if k >= 1 && allocations_steady.is_none() {
                allocations_steady = Some(alloc_count::allocations());
            }
            let due = if self.lockstep { now_ns() } else { schedule.due(k) };
            self.carry_out(k, due);
            let t_wake = if self.lockstep { due } else { self.wait.wait_until(due) };
            let stop = self.commands(k);
            let skipped = if self.lockstep || stop { 0 } else { schedule.overrun(k, t_wake, ticks - 1) };
            for j in k..k + skipped {
                if j > k {
                    self.carry_out(j, due + (j - k) * self.period_ns);
                }
                let (rec, ended) = self.node.skip(j, due + (j - k) * self.period_ns, t_wake);
                if let Some(end) = self.end_tick(rec, ended) {
                    return (end, allocations_steady);
                }
            }
            if skipped > 0 {
                // The tick after the skipped ones is due at the wake-up (the schedule was
                // re-anchored there): it goes through the top of the loop like any other.
                k += skipped;
                continue;
            }
            let (rec, ended) = self.tick(k, due, t_wake, stop);
            if let Some(end) = self.end_tick(rec, ended) {
                return (end, allocations_steady);
            }
            k += 1;
        }
        (Ok(()), allocations_steady)
    }

    /// The injected process faults due before tick `k` (due at `due`): a stall holds the
    /// plant up past the tick's time, as the host would; a kill is a crash.
    fn carry_out(&mut self, k: u64, due: u64) {
        loop {
            match self.node.action(k) {
                TickAction::Run => return,
                TickAction::Stall { ns } => sleep_until_ns(due.max(now_ns()) + ns),
                // SAFETY: raise(2) on ourselves; SIGKILL is the point (a crash, no clean-up).
                TickAction::Kill => unsafe {
                    libc::raise(libc::SIGKILL);
                },
            }
        }
    }

    /// Takes the supervisor's commands (each is also its heartbeat); returns whether a stop was
    /// asked for. A safe stop is asked for of the node, and begins at tick `k` when the
    /// supervisor has been silent for the heartbeat timeout.
    fn commands(&mut self, k: u64) -> bool {
        let mut stop = signals::stop_requested();
        loop {
            match self.ports.cmd.receive() {
                Ok(Some(cmd)) => {
                    self.last_heartbeat = now_ns();
                    match cmd.kind {
                        PlantCmd::STOP => stop = true,
                        PlantCmd::SAFE_STOP => self.node.request_safe_stop(k, ipc::RECORD_SAFE_STOP),
                        _ => {}
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    self.counts.receive_failures += 1;
                    break;
                }
            }
        }
        if now_ns().saturating_sub(self.last_heartbeat) > self.heartbeat_timeout_ns {
            self.node.request_safe_stop(k, ipc::RECORD_SUPERVISOR_LOST);
        }
        stop
    }

    /// Tick `k` (due at `t_ideal`, woken at `t_wake`): its state out, the torques in until the
    /// tick is settled or its deadline passes, the tick finished. Behind an emulated state link
    /// (lockstep) the controller gets the states that reach it in this tick, one by one, each
    /// answered (or timed out) before the next.
    fn tick(&mut self, k: u64, t_ideal: u64, t_wake: u64, stop: bool) -> (TickRecord<N>, Option<Ended>) {
        let state = self.node.begin(k, t_ideal, t_wake, stop);
        if self.node.emulates_state_link() {
            let mut timed_out = false;
            while let Some(delivered) = self.node.next_delivery() {
                let t_sent = self.send_state(k, delivered);
                timed_out |= self.await_torque(k, t_sent + self.lockstep_timeout_ns);
                self.ports.state.reload();
            }
            return self.node.finish(timed_out);
        }
        let t_sent = self.send_state(k, state);
        self.node.sent(t_sent);
        let deadline = if self.lockstep { t_sent + self.lockstep_timeout_ns } else { t_ideal + self.deadline_ns };
        let timed_out = self.await_torque(k, deadline);
        self.node.finish(self.lockstep && timed_out)
    }

    /// Publishes a state of tick `k`; returns its send time.
    fn send_state(&mut self, k: u64, state: StateSample<N>) -> u64 {
        let t_sent = now_ns();
        if self.ports.state.send(StateSample { t_sent_ns: t_sent, ..state }).is_err() {
            self.counts.send_failures += 1;
        }
        self.ports.link_wake.notify();
        self.sends_steady += u64::from(k >= 1);
        t_sent
    }

    /// The end of every tick, run or skipped: its record out, the next state sample loaned,
    /// the supervisor woken every [`RECORDS_NOTIFY_EVERY`] ticks; how the run ended, if it did.
    fn end_tick(&mut self, rec: TickRecord<N>, ended: Option<Ended>) -> Option<Result<(), LoopFault>> {
        self.counts.ticks += 1;
        if self.ports.record.send_copy(rec).is_err() {
            self.counts.send_failures += 1;
        }
        self.sends_steady += u64::from(rec.tick >= 1);
        // The next tick's state sample, loaned while nothing waits on this process.
        self.ports.state.reload();
        // One notify (a syscall) per RECORDS_NOTIFY_EVERY ticks, a quarter of the record
        // buffer: rare enough to cost nothing per tick, often enough that the supervisor never
        // sleeps past a full buffer. Its drain interval does the rest.
        if (rec.tick + 1).is_multiple_of(RECORDS_NOTIFY_EVERY) && self.ports.records_event.notify().is_err() {
            self.counts.send_failures += 1;
        }
        ended.map(|e| e.fault().map_or(Ok(()), Err))
    }

    /// Polls the torque service of tick `k`, offering every torque to the node's gate, until
    /// the tick is settled (returns false) or `deadline` passes (returns true). Lockstep
    /// re-sends the state every [`LOCKSTEP_RESEND_NS`] (a restarted controller picks up the
    /// repeat); `newest` naps longer between polls (the plant holds out until the deadline).
    fn await_torque(&mut self, k: u64, deadline: u64) -> bool {
        let mut last_send = now_ns();
        loop {
            loop {
                match self.ports.torque.receive() {
                    Ok(Some(sample)) => self.node.offer(&sample, now_ns()),
                    Ok(None) => break,
                    Err(_) => {
                        self.counts.receive_failures += 1;
                        break;
                    }
                }
            }
            let now = now_ns();
            if self.node.settled() {
                return false;
            }
            if now >= deadline {
                return true;
            }
            if self.lockstep && now - last_send > LOCKSTEP_RESEND_NS {
                last_send = now;
                if self.ports.state.publisher().send_copy(self.node.repeat_state(now)).is_err() {
                    self.counts.send_failures += 1;
                }
                self.ports.link_wake.notify();
                self.sends_steady += u64::from(k >= 1);
            }
            if self.newest {
                self.wait.between_long_polls();
            } else {
                self.wait.between_polls();
            }
        }
    }
}

/// The worst of 200 warm plant steps, ns (for the default deadline).
fn measure_step_ns<const N: usize>(plant: &mut Plant<N>) -> u64 {
    let x: JointState<N> = plant.initial_state();
    let u = SVector::<f64, N>::from_fn(|i, _| if i % 2 == 0 { 1.0 } else { -1.0 });
    let mut worst = 0;
    for _ in 0..200 {
        let t = now_ns();
        std::hint::black_box(plant.step(&x, &u));
        worst = worst.max(now_ns() - t);
    }
    worst * 2
}

#[cfg(test)]
mod tests {
    use tsm_core::Exit;
    use tsm_model::outcome::SafeStopCause;

    use super::*;

    /// Each way `plant-proc` stops short reads as it always has and exits 1 (a fault).
    #[test]
    fn each_run_fault_has_its_text_and_exits_1() {
        assert_eq!(RunError::Dof(9).to_string(), "9 joints: not built for this DOF");
        assert_eq!(RunError::Dof(9).exit_code(), Exit::Fault);
        let envelope = LoopFault::SafeStop { cause: SafeStopCause::Envelope, from: 3, at: 9 };
        for (fault, text) in [
            (RunFault::NoStart, "no START from the supervisor"),
            (PlantError::NoUrdf.into(), "a URDF plant without its URDF"),
            (RunFault::from(LoopFault::NotFinite(7)), "plant state not finite after tick 7"),
            (envelope.into(), "the arm left its envelope at tick 3; arm brought to rest by tick 9"),
        ] {
            assert_eq!(fault.to_string(), text);
            let e = RunError::from(fault);
            assert!(matches!(&e, RunError::Fault(t) if t == text), "{e:?}");
            assert_eq!(e.exit_code(), Exit::Fault);
        }
    }
}
