//! The `controller-proc` process: its ports, its waits and its signals. Each round it takes
//! the states and commands from its ports into the [`RunLoop`] (the [`ControllerNode`]'s laws,
//! switches and injected faults, the emulated link's queues, the repeat answer), waits where
//! the loop says, and publishes what the loop decides.
//!
//! Law switches arrive on the controller command service, either for the next tick boundary
//! (`supervisor switch`) or for a given tick (scheduled in the scenario); a switch takes effect
//! before the law step of its tick, so the torque of that tick is the new law's. The loop
//! allocates nothing, takes no lock and logs nothing.
//!
//! Real time with a `[link]`: torques and states wait in the [`LinkQueues`] until they are due,
//! while the loop goes on answering later states; the diagnostics go out at once and say what
//! the link did. In simulate and lockstep the plant emulates the link in virtual time instead.
//!
//! [`ControllerNode`]: crate::node::ControllerNode

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use tsm_model::scenario::{RunMode, Scenario};
use tsm_runtime::child::{core_for, LoopCounts, RunError};
use tsm_runtime::preloan::Preloaned;
use tsm_runtime::rt::{now_ns, setup_realtime, sleep_until_ns, RtSetup, WaitKind, WaitStrategy};
use tsm_runtime::signals;
use tsm_wire::ipc::{
    self, ControllerCommand, Diagnostics, Heartbeat, Lifecycle, LifecycleEvent, StateSample, TorqueSample,
};
use tsm_wire::stack::{create_node, port_error, ControllerServices, Ipc, LinkWake, StackError, StackServices};

use link_proc::inprocess::{InProcessLink, LinkSide};

use crate::controller::ControllerError;
use crate::link_queues::LinkQueues;
use crate::node::{Answer, ControllerNode};
use crate::resume::{ResumeError, ResumeState};
use crate::run_loop::{End, Next, NoState, Route, RunLoop, Timing};

/// Command line of `controller-proc`.
#[derive(clap::Parser, Debug)]
#[command(
    name = "controller-proc",
    version,
    about = "tsm-rt controller: the Chapter 3 and Chapter 4 laws, answering state samples with torques over iceoryx2"
)]
pub struct ControllerArgs {
    /// Stack name (the services `tsm-rt/NAME/*`, created by `supervisor run`).
    #[arg(long)]
    pub name: String,
    /// Scenario file (the supervisor passes the resolved one from its output directory).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Override a scenario key (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// How long to wait for the supervisor's services, s.
    #[arg(long, default_value_t = 30.0)]
    pub start_timeout: f64,
    /// Exit when no state sample arrived for this long after the first one, s (default: the
    /// scenario's `safety.heartbeat_timeout_ms`).
    #[arg(long)]
    pub idle_timeout: Option<f64>,
    /// This controller replaces one that died: resume from the state in FILE (written by the
    /// supervisor; see [`crate::resume`]): its law, its estimates, and no repeat of the injected
    /// faults at or before the last tick it answered.
    #[arg(long, value_name = "FILE")]
    pub resume: Option<PathBuf>,
    /// The plant is on another host, joined by a `link-proc` on this one (or by the link in
    /// this process, `--link-peer`): open only the services the link mirrors (no control
    /// service, no records), publish a heartbeat (`tsm-rt/NAME/heartbeat`) for the plant's
    /// supervisor, and wait up to 30 s (default) for states after a gap (a partition of the
    /// network is not the plant's end).
    #[arg(long)]
    pub remote: bool,
    /// Notify this host's `link-proc` (its `link-wake` event) after each publish, which wakes
    /// the link's sender to relay it at once (the plant is on another host).
    #[arg(long)]
    pub link_wake: bool,
    /// The link in this process, connecting to this endpoint of the plant's host (repeatable;
    /// tcp/HOST:PORT or udp/HOST:PORT): no `link-proc` on this host. controller-proc opens the
    /// Zenoh session and this host's side of the bridge itself (docs/two-hosts.md), and its loop
    /// puts each torque on Zenoh at once. Needs `--remote`; replaces `--link-wake`; needs a
    /// build with `--features link-proc/zenoh`.
    #[arg(long, value_name = "tcp|udp/HOST:PORT", requires = "remote", conflicts_with_all = ["link_wake", "link_listen"])]
    pub link_peer: Vec<String>,
    /// The link in this process, listening on this endpoint (repeatable; the plant's host
    /// connects with `supervisor run --link-peer`). As `--link-peer` otherwise.
    #[arg(long, value_name = "tcp|udp/ADDR:PORT", requires = "remote", conflicts_with = "link_wake")]
    pub link_listen: Vec<String>,
    /// The in-process link's TLS with mutual authentication: DIR holds ca.pem, cert.pem and
    /// key.pem (scripts/link-certs.sh; link-proc's `--tls`).
    #[arg(long, value_name = "DIR")]
    pub link_tls: Option<PathBuf>,
    /// The in-process link's user-password authentication: FILE has one `user:password` a
    /// line, the first this host's own (link-proc's `--users`).
    #[arg(long, value_name = "FILE")]
    pub link_users: Option<PathBuf>,
}

impl ControllerArgs {
    /// The link's options when it runs in this process (`--link-peer` or `--link-listen`).
    pub fn in_process_link(&self) -> Option<link_proc::config::LinkOptions> {
        (!self.link_peer.is_empty() || !self.link_listen.is_empty()).then(|| link_proc::config::LinkOptions {
            listen: self.link_listen.clone(),
            peer: self.link_peer.clone(),
            tls: self.link_tls.clone(),
            users: self.link_users.clone(),
        })
    }

    /// Checks what clap cannot: the link's authentication only with the link in this process.
    fn check_link(&self) -> Result<(), RunError> {
        if (self.link_tls.is_some() || self.link_users.is_some()) && self.in_process_link().is_none() {
            return Err(RunError::Usage("--link-tls and --link-users need --link-peer or --link-listen".into()));
        }
        Ok(())
    }
}

/// Why `controller-proc` stopped short of its run.
#[derive(Debug, thiserror::Error)]
pub enum RunFault {
    /// The resume file cannot be read.
    #[error(transparent)]
    Resume(#[from] ResumeError),
    /// The controller cannot be built.
    #[error(transparent)]
    Controller(#[from] ControllerError),
    /// No state came from the plant in time.
    #[error(transparent)]
    NoState(#[from] NoState),
}

impl From<RunFault> for RunError {
    fn from(e: RunFault) -> Self {
        RunError::Fault(e.to_string())
    }
}

fn lifecycle(event: LifecycleEvent, setup: &RtSetup, detail: &str) -> Lifecycle {
    tsm_runtime::child::lifecycle(ipc::Role::CONTROLLER, event, setup, detail)
}

/// Runs `controller-proc` until the plant's last state or a stop.
pub fn run(args: ControllerArgs) -> ExitCode {
    tsm_runtime::child::run_child("controller-proc", &args.name, &args.scenario, &args.set, |s| run_scenario(&args, s))
}

fn run_scenario(args: &ControllerArgs, s: &Scenario) -> Result<(), RunError> {
    tsm_core::with_dof!(s.dof(), N => run_arm::<N>(args, s), else Err(RunError::Dof(s.dof())))
}

/// Where the link of a remote controller runs, as [`open_link`] found it.
enum Link {
    /// Not in this process: one host, or this host's `link-proc`.
    Elsewhere,
    /// In this process, open.
    InProcess(Box<InProcessLink>),
    /// A stop came while the link waited for the plant's host.
    Stopped,
}

/// Opens the link in this process when asked (`--link-peer`/`--link-listen`): before the
/// ports, whose services the bridge creates, and before the real-time set-up, so that Zenoh's
/// threads do not take the loop's core and priority.
fn open_link(args: &ControllerArgs) -> Result<Link, RunError> {
    args.check_link()?;
    let Some(options) = args.in_process_link() else { return Ok(Link::Elsewhere) };
    let timeout = Duration::from_secs_f64(args.start_timeout);
    match InProcessLink::open(&args.name, LinkSide::Controller, &options, timeout, signals::stop_flag()) {
        Ok(Some(link)) => {
            tracing::info!("controller-proc {}: bridging {}", args.name, link.describe());
            Ok(Link::InProcess(Box::new(link)))
        }
        Ok(None) => Ok(Link::Stopped),
        Err(e) if e.is_usage() => Err(RunError::Usage(e.to_string())),
        Err(e) => Err(RunError::Fault(e.to_string())),
    }
}

fn run_arm<const N: usize>(args: &ControllerArgs, s: &Scenario) -> Result<(), RunError> {
    let rt = &s.realtime;
    let link = match open_link(args)? {
        Link::Elsewhere => None,
        Link::InProcess(l) => Some(l),
        Link::Stopped => return Ok(()),
    };
    let setup = setup_realtime(core_for(rt.controller_core, 1), rt.fifo_priority, rt.mlockall);
    for w in &setup.warnings {
        tracing::warn!("controller-proc {}: {w}", args.name);
    }
    // The laws first: the torque publisher (our "ready") only appears once we can answer.
    let cnode = controller_node::<N>(args, s)?;
    let mut ports = Ports::<N>::open(args, link)?;
    let lockstep = rt.mode == RunMode::Lockstep;
    let period_ns = (s.dt * 1e9).round() as u64;
    let wait = wait_strategy(args, s, period_ns);
    ports.lifecycle(lifecycle(LifecycleEvent::READY, &setup, "ports open"));
    ports.link_wake.notify();
    // In lockstep the plant emulates the link in virtual time.
    let links = if lockstep { LinkQueues::none() } else { LinkQueues::new(s.link.as_ref(), period_ns) };
    let mut rl = RunLoop::new(cnode, links, timing(args, s, lockstep, &wait));

    let outcome = loop {
        if signals::stop_requested() {
            break Ok(End::Stopped);
        }
        ports.heartbeat(&mut rl);
        // Real-time hybrid/sleep: nap until shortly before the next tick is due (or the next
        // sample a link queue holds is).
        if let Some(t) = rl.nap_until() {
            if now_ns() < t {
                wait.wait_until(t);
            }
        }
        if ports.release(&mut rl, now_ns()) {
            ports.link_wake.notify();
        }
        ports.receive_states(&mut rl);
        let state = match rl.next(now_ns) {
            Next::Idle => {
                wait.between_polls();
                continue;
            }
            Next::Over(outcome) => break outcome,
            Next::Repeat(again) => {
                ports.send_again(again);
                continue;
            }
            Next::Answer(state) => state,
        };
        ports.receive_commands(&mut rl);
        // Two clock reads per answer: the state taken (the law step's start), and after the
        // step (its end, and the torque's send time). See `ControllerNode::answer`.
        match rl.answer(&state, now_ns) {
            Answer::Kill => {
                // SAFETY: raise(2) on ourselves; SIGKILL is the point (a crash, no clean-up).
                unsafe { libc::raise(libc::SIGKILL) };
            }
            Answer::Freeze(ns) => {
                // Alive but silent: take no state and send nothing for the span.
                sleep_until_ns(now_ns() + ns);
                ports.drop_states();
                rl.thawed(now_ns());
                continue;
            }
            Answer::Drop => {}
            Answer::Send { torque, diagnostics, twice, delay_ns } => {
                if delay_ns > 0 {
                    // An injected delay: the torque leaves after it.
                    sleep_until_ns(now_ns() + delay_ns);
                }
                match rl.route(torque, diagnostics, twice, delay_ns, now_ns) {
                    Route::Now { torque, twice, diagnostics } => ports.send_now(torque, twice, diagnostics),
                    Route::Held { diagnostics } => {
                        // A zero delay is due now.
                        ports.release(&mut rl, now_ns());
                        ports.diagnostics(diagnostics);
                        ports.link_wake.notify();
                    }
                }
            }
        }
        if let Some(end) = rl.answered(&state) {
            break Ok(end);
        }
    };
    // The plant waits for torques until its last tick's deadline: release what falls due by
    // the end of that tick.
    if outcome.is_ok() {
        while let Some(a) = rl.drain_arrival() {
            wait.wait_until(a);
            ports.release(&mut rl, now_ns());
            ports.link_wake.notify();
        }
    }
    rl.count(&mut ports.counts);
    let last = match &outcome {
        Ok(end) => lifecycle(LifecycleEvent::EXITING, &setup, end.reason()),
        Err(e) => lifecycle(LifecycleEvent::FAILED, &setup, &e.to_string()),
    };
    ports.finish(last, args);
    outcome.map(|_| ()).map_err(|e| RunFault::from(e).into())
}

/// The node of `s`, resumed from `--resume` when given.
fn controller_node<const N: usize>(args: &ControllerArgs, s: &Scenario) -> Result<ControllerNode<N>, RunFault> {
    let resume = args.resume.as_deref().map(ResumeState::read).transpose()?;
    let mut cnode = ControllerNode::<N>::new(s, true, resume.and_then(|r| r.after_tick))?;
    if let Some(r) = &resume {
        r.apply(cnode.controller_mut());
    }
    Ok(cnode)
}

/// How the loop waits for states.
fn wait_strategy(args: &ControllerArgs, s: &Scenario, period_ns: u64) -> WaitStrategy {
    let rt = &s.realtime;
    // Across two hosts a state comes when the network brings it, not on this host's clock:
    // hybrid (sleep to the next state's time, then spin) would spin through most of each tick
    // on a core the link's processes need (measured: controller-proc 84 % of a core at 1 kHz).
    // It naps between polls there, as `sleep` does; `spin` stays spin.
    let kind = if args.remote && rt.controller_wait == WaitKind::Hybrid {
        tracing::info!("controller-proc {}: remote: hybrid polls for states as sleep does", args.name);
        WaitKind::Sleep
    } else {
        rt.controller_wait
    };
    WaitStrategy::for_realtime(kind, rt.spin_margin_us, period_ns)
}

/// The loop's timing; its start timeout runs from now.
fn timing(args: &ControllerArgs, s: &Scenario, lockstep: bool, wait: &WaitStrategy) -> Timing {
    let default_idle_s = if args.remote { 30.0 } else { s.safety.heartbeat_timeout_ms * 1e-3 };
    let spin = wait.kind == WaitKind::Spin;
    Timing {
        period_ns: (s.dt * 1e9).round() as u64,
        nap_margin_ns: (!lockstep && !spin).then_some(wait.spin_margin_ns),
        nap_to_arrivals: !spin,
        idle_ns: (args.idle_timeout.unwrap_or(default_idle_s) * 1e9) as u64,
        start_deadline_ns: now_ns() + (args.start_timeout * 1e9) as u64,
    }
}

/// The ports of `controller-proc`, and what their sends and receives counted.
struct Ports<const N: usize> {
    /// The next torque sample is loaned ahead, off the round trip (tsm_runtime::preloan).
    torque_pub: Preloaned<TorqueSample<N>>,
    state_sub: Subscriber<Ipc, StateSample<N>, ()>,
    diag_pub: Publisher<Ipc, Diagnostics<N>, ()>,
    life_pub: Publisher<Ipc, Lifecycle, ()>,
    cmd_sub: Subscriber<Ipc, ControllerCommand, ()>,
    /// Remote: the heartbeat for the plant's supervisor.
    hb_pub: Option<Publisher<Ipc, Heartbeat, ()>>,
    /// After a publish that should cross to the plant's host: one syscall (this host's
    /// link-proc's event), or the in-process link's puts on Zenoh.
    link_wake: LinkWake,
    counts: LoopCounts,
    _services: ControllerServices<N>,
    _node: Node<Ipc>,
}

impl<const N: usize> Ports<N> {
    /// Opens the services and the ports. The torque publisher comes last: the supervisor sees
    /// the controller ready when the state has a subscriber and the torque a publisher, so
    /// everything else must exist by then. With `link`, the link runs in this process and has
    /// created the services already.
    fn open(args: &ControllerArgs, link: Option<Box<InProcessLink>>) -> Result<Self, StackError> {
        let node = create_node(&args.name, "controller")?;
        let start_timeout = Duration::from_secs_f64(args.start_timeout);
        let services: ControllerServices<N> = if args.remote {
            ControllerServices::open_remote(&node, &args.name, start_timeout)?
        } else {
            StackServices::<N>::open(&node, &args.name, start_timeout)?.into()
        };
        let names = &services.names;
        let link_wake = match link {
            // The remote link's exception to a loop that allocates nothing: the put is the
            // link's transport (`Bridge::send_waiting`).
            Some(link) => LinkWake::in_process(Box::new(move || link.send_waiting())),
            None => LinkWake::open(&node, &args.name, args.link_wake, start_timeout)?,
        };
        let hb_pub = match &services.heartbeat {
            Some(h) => Some(
                h.publisher_builder()
                    .backpressure_strategy(BackpressureStrategy::DiscardData)
                    .create()
                    .map_err(port_error("publisher", &names.heartbeat))?,
            ),
            None => None,
        };
        let cmd_sub = services
            .controller_cmd
            .subscriber_builder()
            .create()
            .map_err(port_error("subscriber", &names.controller_cmd))?;
        let life_pub = services
            .lifecycle
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(port_error("publisher", &names.lifecycle))?;
        let diag_pub = services
            .diagnostics
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(port_error("publisher", &names.diagnostics))?;
        let state_sub = services.state.subscriber_builder().create().map_err(port_error("subscriber", &names.state))?;
        let torque_pub =
            services.torque.publisher_builder().create().map_err(port_error("publisher", &names.torque))?;
        Ok(Self {
            torque_pub: Preloaned::new(torque_pub),
            state_sub,
            diag_pub,
            life_pub,
            cmd_sub,
            hb_pub,
            link_wake,
            counts: LoopCounts::default(),
            _services: services,
            _node: node,
        })
    }

    /// The last lifecycle message, `last` with the loop's counts, and a moment for it to leave.
    fn finish(&mut self, last: Lifecycle, args: &ControllerArgs) {
        self.counts.send_failures += self.link_wake.failed();
        let _ = self.life_pub.send_copy(self.counts.into_lifecycle(last));
        // This wake cannot be counted in the lifecycle message it carries: a failure is said here.
        let failed_before = self.link_wake.failed();
        self.link_wake.notify();
        if self.link_wake.failed() > failed_before {
            if self.link_wake.is_in_process() {
                tracing::warn!(
                    "controller-proc {}: the last lifecycle message could not be put on the link",
                    args.name
                );
            } else {
                tracing::warn!(
                    "controller-proc {}: the wake of link-proc after the last lifecycle message failed (is link-proc gone?)",
                    args.name
                );
            }
        }
        // Across a link the relay needs a moment more to carry the last messages.
        std::thread::sleep(Duration::from_millis(if args.remote { 200 } else { 20 }));
    }

    fn sent<T, E>(&mut self, r: Result<T, E>) {
        if r.is_err() {
            self.counts.send_failures += 1;
        }
    }

    fn lifecycle(&mut self, l: Lifecycle) {
        let r = self.life_pub.send_copy(l);
        self.sent(r);
    }

    fn diagnostics(&mut self, d: Diagnostics<N>) {
        let r = self.diag_pub.send_copy(d);
        self.sent(r);
    }

    /// Remote: the heartbeat, on its period (a clock read per round; a send every 100 ms).
    fn heartbeat(&mut self, rl: &mut RunLoop<N>) {
        let Some(p) = &self.hb_pub else { return };
        if let Some(hb) = rl.heartbeat(now_ns()) {
            let r = p.send_copy(hb);
            self.sent(r);
            self.link_wake.notify();
        }
    }

    /// Sends every torque the torque queue releases by `now`, one by one in the order they
    /// arrive; returns whether it sent any.
    fn release(&mut self, rl: &mut RunLoop<N>, now: u64) -> bool {
        let mut released = false;
        while let Some(t) = rl.pop_due_torque(now) {
            released = true;
            let r = self.torque_pub.publisher().send_copy(TorqueSample { t_torque_sent_ns: now_ns(), ..t });
            self.sent(r);
        }
        released
    }

    /// Takes every state received into `rl`; the diagnostics of a state the link lost go out
    /// at once.
    fn receive_states(&mut self, rl: &mut RunLoop<N>) {
        loop {
            match self.state_sub.receive() {
                Ok(Some(sample)) => {
                    if let Some(d) = rl.receive(*sample, now_ns) {
                        self.diagnostics(d);
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    self.counts.receive_failures += 1;
                    break;
                }
            }
        }
    }

    /// Drops every state received (an injected freeze).
    fn drop_states(&self) {
        while let Ok(Some(_)) = self.state_sub.receive() {}
    }

    /// Commands: switches for the next tick boundary or a given tick.
    fn receive_commands(&mut self, rl: &mut RunLoop<N>) {
        loop {
            match self.cmd_sub.receive() {
                Ok(Some(cmd)) => rl.command(&cmd),
                Ok(None) => break,
                Err(_) => {
                    self.counts.receive_failures += 1;
                    break;
                }
            }
        }
    }

    /// A repeat answer: the torque again.
    fn send_again(&mut self, torque: TorqueSample<N>) {
        let r = self.torque_pub.send_and_reload(torque);
        self.sent(r);
        self.link_wake.notify();
    }

    /// The torque (`twice`: and a copy), then its diagnostics, after the torque so that the
    /// round trip waits for neither (the link is woken once, after both); then the next
    /// torque sample is loaned.
    fn send_now(&mut self, torque: TorqueSample<N>, twice: bool, diagnostics: Diagnostics<N>) {
        let r = self.torque_pub.send(torque);
        self.sent(r);
        if twice {
            let r = self.torque_pub.publisher().send_copy(torque);
            self.sent(r);
        }
        self.diagnostics(diagnostics);
        self.link_wake.notify();
        self.torque_pub.reload();
    }
}
