//! The `controller-proc` process: waits for each state sample, hands it to the
//! [`ControllerNode`] (the laws, switches and injected faults), publishes the torque. This file
//! holds only ports and waiting.
//!
//! Law switches arrive on the controller command service, either for the next tick boundary
//! (`supervisor switch`) or for a given tick (scheduled in the scenario); a switch takes effect
//! before the law step of its tick, so the torque of that tick is the new law's. The loop
//! allocates nothing, takes no lock and logs nothing.
//!
//! Real time with a `[link]`: each torque is held until it is due (its send time plus the
//! link's delay and jitter draw; or lost by the loss draw) in the [`Link`]'s queue,
//! preallocated for the longest delay the configuration allows, while the loop goes on
//! answering later states; the diagnostics go out at once and say what the link did
//! (`link_lost`, `link_discarded`). In simulate and lockstep the plant emulates the link in
//! virtual time instead.
//!
//! With `path = "state"` or `"both"` the received states wait in a second queue until they
//! are due (the plant's send time plus the delay and a draw, or lost); the loop answers the
//! newest due state (older due ones are discarded and counted), and its torque goes out at once
//! (`state`) or through the torque queue (`both`). A state the link lost gets diagnostics of
//! its own (`branch` none, `link_lost` 1), so that its row says so.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use tsm_model::link::{Link, Sent};
use tsm_model::scenario::{RunMode, Scenario};
use tsm_runtime::child::{core_for, LoopCounts, RunError};
use tsm_runtime::preloan::Preloaned;
use tsm_runtime::rt::{now_ns, setup_realtime, RtSetup, WaitKind, WaitStrategy};
use tsm_runtime::{alloc_count, signals};
use tsm_wire::ipc::{self, Heartbeat, Lifecycle, LifecycleEvent, StateSample, TorqueSample};
use tsm_wire::stack::{create_node, port_error, ControllerServices, LinkWake, StackServices};

use crate::node::{Answer, ControllerNode};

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
    /// The plant is on another host, joined by a `link-proc` on this one: open only the
    /// services the link mirrors (no control service, no records), publish a heartbeat
    /// (`tsm-rt/NAME/heartbeat`) for the plant's supervisor, and wait up to 30 s (default) for
    /// states after a gap (a partition of the network is not the plant's end).
    #[arg(long)]
    pub remote: bool,
    /// Notify this host's `link-proc` (its `link-wake` event) after each publish, so that a
    /// link run with `--wake event` relays at once.
    #[arg(long)]
    pub link_wake: bool,
}

fn lifecycle(event: LifecycleEvent, setup: &RtSetup, detail: &str) -> Lifecycle {
    tsm_runtime::child::lifecycle(ipc::Role::CONTROLLER, event, setup, detail)
}

/// Runs `controller-proc` until the plant's last state or a stop.
pub fn run(args: ControllerArgs) -> ExitCode {
    tsm_runtime::child::run_child("controller-proc", &args.name, &args.scenario, &args.set, |s| run_scenario(&args, s))
}

fn run_scenario(args: &ControllerArgs, s: &Scenario) -> Result<(), RunError> {
    tsm_core::with_dof!(s.dof(), N => run_arm::<N>(args, s), else Err(RunError::Fault(format!("{} joints: not built for this DOF", s.dof()))))
}

fn run_arm<const N: usize>(args: &ControllerArgs, s: &Scenario) -> Result<(), RunError> {
    let rt = &s.realtime;
    let setup = setup_realtime(core_for(rt.controller_core, 1), rt.fifo_priority, rt.mlockall);
    for w in &setup.warnings {
        tracing::warn!("controller-proc {}: {w}", args.name);
    }
    // The laws first: the torque publisher (our "ready") only appears once we can answer.
    let resume = args.resume.as_deref().map(crate::resume::ResumeState::read).transpose();
    let resume = resume.map_err(|e| RunError::Fault(e.to_string()))?;
    let mut cnode = ControllerNode::<N>::new(s, true, resume.and_then(|r| r.after_tick)).map_err(RunError::Fault)?;
    if let Some(r) = &resume {
        r.apply(cnode.controller_mut());
    }
    let node = create_node(&args.name, "controller")?;
    let start_timeout = Duration::from_secs_f64(args.start_timeout);
    let services: ControllerServices<N> = if args.remote {
        ControllerServices::open_remote(&node, &args.name, start_timeout)?
    } else {
        StackServices::<N>::open(&node, &args.name, start_timeout)?.into()
    };
    // One syscall after a publish that should cross to the plant's host.
    let link_wake = LinkWake::open(&node, &args.name, args.link_wake, start_timeout)?;
    let hb_pub = match &services.heartbeat {
        Some(h) => Some(
            h.publisher_builder()
                .backpressure_strategy(BackpressureStrategy::DiscardData)
                .create()
                .map_err(port_error("publisher", &services.names.heartbeat))?,
        ),
        None => None,
    };
    // The torque publisher comes last: the supervisor sees the controller ready when the state
    // has a subscriber and the torque a publisher, so everything else must exist by then.
    let names = &services.names;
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
    // The next torque sample is loaned ahead, off the round trip (tsm_runtime::preloan).
    let mut torque_pub =
        Preloaned::new(services.torque.publisher_builder().create().map_err(port_error("publisher", &names.torque))?);

    let lockstep = rt.mode == RunMode::Lockstep;
    let period_ns = (s.dt * 1e9).round() as u64;
    // Across two hosts a state comes when the network brings it, not on this host's clock:
    // hybrid (sleep to the next state's time, then spin) would spin through most of each tick
    // on a core the link's processes need (measured: controller-proc 84 % of a core at 1 kHz).
    // It naps between polls there, as `sleep` does; `spin` stays spin.
    let wait_kind = if args.remote && rt.controller_wait == WaitKind::Hybrid {
        tracing::info!("controller-proc {}: remote: hybrid polls for states as sleep does", args.name);
        WaitKind::Sleep
    } else {
        rt.controller_wait
    };
    let wait = WaitStrategy::for_realtime(wait_kind, rt.spin_margin_us, period_ns);
    let mut counts = LoopCounts::default();
    if life_pub.send_copy(lifecycle(LifecycleEvent::READY, &setup, "ports open")).is_err() {
        counts.send_failures += 1;
    }
    link_wake.notify();

    let default_idle_s = if args.remote { 30.0 } else { s.safety.heartbeat_timeout_ms * 1e-3 };
    let idle_ns = (args.idle_timeout.unwrap_or(default_idle_s) * 1e9) as u64;
    let hb_period_ns = ipc::HEARTBEAT_PERIOD_MS * 1_000_000;
    let mut hb = Heartbeat {
        seq: 0,
        t_sent_ns: 0,
        last_tick: u64::MAX,
        answered: 0,
        pid: std::process::id(),
        role: ipc::Role::CONTROLLER,
    };
    let mut next_hb: u64 = 0;
    let mut hb_sends_steady: u64 = 0;
    let start_deadline = now_ns() + (args.start_timeout * 1e9) as u64;
    let mut last_state_at: Option<u64> = None;
    let mut next_ideal: Option<u64> = None;
    let mut answered: u64 = 0;
    let mut allocations_steady: Option<u64> = None;
    let mut link: Option<Link<TorqueSample<N>>> =
        if lockstep { None } else { s.link.as_ref().filter(|c| c.path.torques()).map(|c| Link::new(c, period_ns)) };
    // The state path (`path = "state" | "both"`), and the states it discarded since the last
    // answer (counted on the next answer's diagnostics).
    let mut state_link: Option<Link<StateSample<N>>> = if lockstep {
        None
    } else {
        s.link.as_ref().filter(|c| c.path.states()).map(|c| Link::new(&c.for_states(), period_ns))
    };
    let mut states_discarded: u32 = 0;
    let mut last_ideal: u64 = 0;
    let mut last_torque: Option<TorqueSample<N>> = None;

    let outcome = loop {
        if signals::stop_requested() {
            break Ok("stopped by signal");
        }
        // Remote: the heartbeat, on its period (a clock read per round; a send every 100 ms).
        if let Some(p) = &hb_pub {
            let now = now_ns();
            if now >= next_hb {
                next_hb = now + hb_period_ns;
                hb.t_sent_ns = now;
                hb.answered = answered;
                if p.send_copy(hb).is_err() {
                    counts.send_failures += 1;
                }
                if allocations_steady.is_some() {
                    hb_sends_steady += 1;
                }
                hb.seq += 1;
                link_wake.notify();
            }
        }
        // Real-time hybrid/sleep: nap until shortly before the next tick is due (or the next
        // torque held by the link is).
        let due = link.as_ref().and_then(|l| l.next_arrival_before(u64::MAX));
        let due = match (due, state_link.as_ref().and_then(|l| l.next_arrival_before(u64::MAX))) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        let nap = match (next_ideal, due) {
            (Some(t), Some(d)) => Some(t.min(d)),
            (t, d) => t.or(d.filter(|_| wait.kind != tsm_core::WaitKind::Spin)),
        };
        if let (false, Some(t)) = (lockstep, nap) {
            if now_ns() < t {
                wait.wait_until(t);
            }
        }
        if let Some(l) = &mut link {
            if release_due(l, now_ns(), torque_pub.publisher(), &mut counts) > 0 {
                link_wake.notify();
            }
        }
        // Take the newest state; older ones are stale (the plant would refuse their torque).
        // Behind a state link every state enters the link's queue instead, and the newest one
        // due by now is answered (older due ones are discarded, counted on its diagnostics).
        let mut newest: Option<StateSample<N>> = None;
        loop {
            match state_sub.receive() {
                Ok(Some(sample)) => match &mut state_link {
                    // The plant's end bypasses the link.
                    Some(sl) if sample.tick != u64::MAX => {
                        let st = *sample;
                        last_state_at = Some(now_ns());
                        let sent_at = if st.t_sent_ns != 0 { st.t_sent_ns } else { now_ns() };
                        match sl.send(st.tick, sent_at, st) {
                            Sent::Lost => {
                                if diag_pub.send_copy(lost_state(&st)).is_err() {
                                    counts.send_failures += 1;
                                }
                            }
                            Sent::Queued { discarded, .. } => states_discarded += discarded,
                        }
                    }
                    _ => newest = Some(*sample),
                },
                Ok(None) => break,
                Err(_) => {
                    counts.receive_failures += 1;
                    break;
                }
            }
        }
        if let (Some(sl), false) = (&mut state_link, newest.is_some_and(|st| st.tick == u64::MAX)) {
            let now = now_ns();
            while let Some((_, _, st)) = sl.pop_arrival_before(now + 1) {
                states_discarded += u32::from(newest.is_some());
                newest = Some(st);
            }
        }
        let Some(state) = newest else {
            let now = now_ns();
            match last_state_at {
                Some(t) if now - t > idle_ns => break Err("no state from the plant (plant dead?)".to_string()),
                None if now > start_deadline => {
                    break Err("no state from the plant before the start timeout".to_string())
                }
                _ => {}
            }
            wait.between_polls();
            continue;
        };
        if state.tick == u64::MAX {
            break Ok("plant finished");
        }
        // A repeat of the state just answered (lockstep: the plant re-sends after 100 ms without
        // a torque, e.g. when the answer is still crossing a slow link): the same torque again,
        // addressed to the repeat. Stepping the law again would advance its adaptation twice
        // and lose the run's determinism.
        if let Some(prev) = last_torque.filter(|p| p.tick == state.tick) {
            let t_recv = now_ns();
            last_state_at = Some(t_recv);
            let again =
                TorqueSample { state_seq: state.seq, t_state_received_ns: t_recv, t_torque_sent_ns: now_ns(), ..prev };
            if torque_pub.send_and_reload(again).is_err() {
                counts.send_failures += 1;
            }
            link_wake.notify();
            continue;
        }
        // Commands: switches for the next tick boundary or a given tick.
        loop {
            match cmd_sub.receive() {
                Ok(Some(cmd)) => cnode.command(&cmd),
                Ok(None) => break,
                Err(_) => {
                    counts.receive_failures += 1;
                    break;
                }
            }
        }
        // Two clock reads per answer: here (the state taken, the law step's start) and after
        // the step (its end, and the torque's send time). See `ControllerNode::answer`.
        let t_recv = now_ns();
        last_state_at = Some(t_recv);
        match cnode.answer(&state, t_recv, now_ns) {
            Answer::Kill => {
                // SAFETY: raise(2) on ourselves; SIGKILL is the point (a crash, no clean-up).
                unsafe { libc::raise(libc::SIGKILL) };
            }
            Answer::Freeze(ns) => {
                // Alive but silent: take no state and send nothing for the span.
                tsm_runtime::rt::sleep_until_ns(now_ns() + ns);
                while let Ok(Some(_)) = state_sub.receive() {} // dropped on purpose: a freeze
                last_state_at = Some(now_ns());
                continue;
            }
            Answer::Drop => {}
            Answer::Send { torque, mut diagnostics, twice, delay_ns } if link.is_some() => {
                diagnostics.link_discarded += std::mem::take(&mut states_discarded);
                if delay_ns > 0 {
                    tsm_runtime::rt::sleep_until_ns(now_ns() + delay_ns);
                }
                let l = link.as_mut().expect("matched");
                let now = now_ns();
                for _ in 0..1 + u32::from(twice) {
                    match l.send(torque.tick, now, TorqueSample { t_torque_sent_ns: now, ..torque }) {
                        Sent::Lost => diagnostics.link_lost = 1,
                        Sent::Queued { discarded, .. } => diagnostics.link_discarded += discarded,
                    }
                }
                // A zero delay is due now.
                release_due(l, now_ns(), torque_pub.publisher(), &mut counts);
                if diag_pub.send_copy(diagnostics).is_err() {
                    counts.send_failures += 1;
                }
                link_wake.notify();
            }
            Answer::Send { torque, mut diagnostics, twice, delay_ns } => {
                diagnostics.link_discarded += std::mem::take(&mut states_discarded);
                let torque = if delay_ns > 0 {
                    // An injected delay: the torque leaves after it.
                    tsm_runtime::rt::sleep_until_ns(now_ns() + delay_ns);
                    TorqueSample { t_torque_sent_ns: now_ns(), ..torque }
                } else {
                    torque
                };
                last_torque = Some(torque);
                if torque_pub.send(torque).is_err() {
                    counts.send_failures += 1;
                }
                if twice && torque_pub.publisher().send_copy(torque).is_err() {
                    counts.send_failures += 1;
                }
                // After the torque, so that the round trip waits for neither (the link is woken
                // once, after both).
                if diag_pub.send_copy(diagnostics).is_err() {
                    counts.send_failures += 1;
                }
                link_wake.notify();
                torque_pub.reload();
            }
        }
        answered += 1;
        hb.last_tick = state.tick;
        if answered == 2 {
            allocations_steady = Some(alloc_count::allocations());
        }
        if !lockstep && wait.kind != tsm_core::WaitKind::Spin {
            next_ideal = Some((state.t_ideal_ns + period_ns).saturating_sub(wait.spin_margin_ns));
        }
        last_ideal = state.t_ideal_ns;
        if ControllerNode::is_last(&state) {
            break Ok("last tick answered");
        }
    };
    // The plant waits for torques until its last tick's deadline: release what falls due by
    // the end of that tick.
    if let (Some(l), Ok(_)) = (&mut link, &outcome) {
        while let Some(a) = l.next_arrival_before(last_ideal + period_ns) {
            wait.wait_until(a);
            release_due(l, now_ns(), torque_pub.publisher(), &mut counts);
            link_wake.notify();
        }
    }
    let steady = allocations_steady.map_or(0, |a| alloc_count::allocations() - a);
    // A torque and its diagnostics per answered tick after the second (iceoryx2 allocates once
    // per send).
    counts.ticks = answered;
    counts.send_failures += link_wake.failed();
    counts.iceoryx2_sends = 2 * answered.saturating_sub(2) + hb_sends_steady;
    counts.steady_state_allocations = steady;
    let (event, detail) = match &outcome {
        Ok(why) => (LifecycleEvent::EXITING, why.to_string()),
        Err(e) => (LifecycleEvent::FAILED, e.clone()),
    };
    let _ = life_pub.send_copy(counts.into_lifecycle(lifecycle(event, &setup, &detail)));
    // This wake cannot be counted in the lifecycle message it carries: a failure is said here.
    let failed_before = link_wake.failed();
    link_wake.notify();
    if link_wake.failed() > failed_before {
        tracing::warn!(
            "controller-proc {}: the wake of link-proc after the last lifecycle message failed (is link-proc gone?)",
            args.name
        );
    }
    // Across a link the relay needs a moment more to carry the last messages.
    std::thread::sleep(Duration::from_millis(if args.remote { 200 } else { 20 }));
    outcome.map(|_| ()).map_err(RunError::Fault)
}

/// The diagnostics of a state the state link lost: it never reached the law.
fn lost_state<const N: usize>(st: &StateSample<N>) -> ipc::Diagnostics<N> {
    ipc::Diagnostics {
        tick: st.tick,
        state_seq: st.seq,
        s: [f64::NAN; N],
        branch: ipc::BranchCode::NONE,
        link_lost: 1,
        u: [f64::NAN; N],
        ..ipc::Diagnostics::default()
    }
}

/// Sends every torque the link holds that is due by `now`, one by one in the order they
/// arrive (the plant keeps the newest and counts the ones it supersedes).
fn release_due<const N: usize>(
    link: &mut Link<TorqueSample<N>>,
    now: u64,
    torque_pub: &iceoryx2::port::publisher::Publisher<iceoryx2::service::ipc::Service, TorqueSample<N>, ()>,
    counts: &mut LoopCounts,
) -> u32 {
    let mut released = 0;
    while let Some(a) = link.next_arrival_before(now + 1) {
        link.deliver(a);
        if let Some((_, t)) = link.current() {
            released += 1;
            if torque_pub.send_copy(TorqueSample { t_torque_sent_ns: now_ns(), ..*t }).is_err() {
                counts.send_failures += 1;
            }
        }
    }
    released
}
