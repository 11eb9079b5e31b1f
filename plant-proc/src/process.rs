//! The `plant-proc` process: owns the tick, publishes the state, applies the torque.
//!
//! Per tick `k` (see the README, "The stack"):
//! 1. wait for the tick (real-time: the absolute CLOCK_MONOTONIC schedule `t0 + k·h`;
//!    lockstep: at once); a wake-up more than a period late is an overrun, handled by
//!    `realtime.overrun` ([`Schedule`]): `catch-up` runs the missed ticks back to back, `skip`
//!    advances the arm over them with the fallback torque (records flagged skipped) and
//!    re-anchors the schedule;
//! 2. publish the state of tick `k` with the reference;
//! 3. poll the torque service until the torque answering tick `k` arrives or the deadline
//!    passes; torques for other ticks are stale (counted, never applied), repeats are
//!    duplicates (counted), non-finite torques are refused;
//! 4. apply it over the tick, or the configured fallback (hold, zero, damping) and count a
//!    deadline miss;
//! 5. publish the tick's record to the supervisor, step the arm.
//!
//! Lockstep behind a state link (`[link] path = "state" | "both"`): step 2 publishes, instead
//! of the tick's own state, each state that reaches the controller within the tick (the
//! node's virtual link), and step 3 waits for the torque of each in turn.
//!
//! Steps 2–5 are [`PlantNode`]'s; this file holds only the ports, the schedule and the waiting.
//! The loop allocates nothing, takes no lock, logs nothing and makes no syscall beyond the
//! clock reads and the wait.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use nalgebra::SVector;
use tsm_model::scenario::{RunMode, Scenario};
use tsm_runtime::child::{core_for, LoopCounts, RunError};
use tsm_runtime::preloan::Preloaned;
use tsm_runtime::rt::{now_ns, setup_realtime, RtSetup, WaitStrategy};
use tsm_runtime::{alloc_count, signals};
use tsm_wire::ipc::{self, Lifecycle, LifecycleEvent, PlantCmd, StateSample, TorqueSample};
use tsm_wire::stack::{create_node, port_error, Ipc, LinkWake, StackServices, RECORDS_NOTIFY_EVERY};

use crate::{JointState, Plant, PlantModel, PlantNode, Schedule};

/// Command line of `plant-proc`.
#[derive(clap::Parser, Debug)]
#[command(
    name = "plant-proc",
    version,
    about = "tsm-rt plant emulator: the two-link arm, ticking and exchanging state and torque over iceoryx2"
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
    /// Notify this host's `link-proc` (its `link-wake` event) after each state, so that a link
    /// run with `--wake event` relays it at once (the controller is on another host).
    #[arg(long)]
    pub link_wake: bool,
}

fn lifecycle(event: LifecycleEvent, setup: &RtSetup, detail: &str) -> Lifecycle {
    tsm_runtime::child::lifecycle(ipc::Role::PLANT, event, setup, detail)
}

/// Runs `plant-proc` to the end of the scenario or a stop.
pub fn run(args: PlantArgs) -> ExitCode {
    tsm_runtime::child::run_child("plant-proc", &args.name, &args.scenario, &args.set, |s| run_scenario(&args, s))
}

/// Lockstep: how often the plant re-sends the state while it waits (a restarted controller
/// that missed the first one picks up the repeat).
const LOCKSTEP_RESEND_NS: u64 = 100_000_000;

fn run_scenario(args: &PlantArgs, s: &Scenario) -> Result<(), RunError> {
    tsm_core::with_dof!(s.dof(), N => run_arm::<N>(args, s), else Err(RunError::Fault(format!("{} joints: not built for this DOF", s.dof()))))
}

fn run_arm<const N: usize>(args: &PlantArgs, s: &Scenario) -> Result<(), RunError> {
    let rt = &s.realtime;
    let setup = setup_realtime(core_for(rt.plant_core, 0), rt.fifo_priority, rt.mlockall);
    for w in &setup.warnings {
        tracing::warn!("plant-proc {}: {w}", args.name);
    }
    let node = create_node(&args.name, "plant")?;
    let services = StackServices::<N>::open(&node, &args.name, Duration::from_secs_f64(args.start_timeout))?;
    let names = &services.names;
    // The next state sample is loaned ahead, off the round trip (tsm_runtime::preloan).
    let mut state_pub =
        Preloaned::new(services.state.publisher_builder().create().map_err(port_error("publisher", &names.state))?);
    // One syscall after a state that should cross to another host.
    let link_wake = LinkWake::open(&node, &args.name, args.link_wake, Duration::from_secs_f64(args.start_timeout))?;
    let torque_sub = services.torque.subscriber_builder().create().map_err(port_error("subscriber", &names.torque))?;
    let lockstep = rt.mode == RunMode::Lockstep;
    let record_pub = services.record.publisher_builder().backpressure_strategy(BackpressureStrategy::DiscardData);
    let record_pub = if lockstep {
        // A lockstep run keeps no clock and its records are its result: when the supervisor's
        // record buffer is full, the plant waits for room (iceoryx2's adaptive wait) rather than
        // drop a record, for at most the heartbeat timeout. A supervisor that takes no record
        // for that long is taken as gone; from then on records that find the buffer full are
        // dropped at once (the supervisor, if it comes back, counts them as lost).
        let limit = Duration::from_secs_f64(s.safety.heartbeat_timeout_ms / 1e3);
        let given_up = Arc::new(AtomicBool::new(false));
        record_pub.set_backpressure_handler(move |info: &BackpressureInfo| {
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
        record_pub
    };
    let record_pub = record_pub.create().map_err(port_error("publisher", &names.record))?;
    let cmd_sub =
        services.plant_cmd.subscriber_builder().create().map_err(port_error("subscriber", &names.plant_cmd))?;
    let records_notifier =
        services.records_event.notifier_builder().create().map_err(port_error("notifier", &names.record))?;
    let life_pub = services
        .lifecycle
        .publisher_builder()
        .backpressure_strategy(BackpressureStrategy::DiscardData)
        .create()
        .map_err(port_error("publisher", &names.lifecycle))?;

    let mut pnode = PlantNode::<N>::new(s).map_err(RunError::Fault)?;
    if !lockstep {
        // Real time: the scenario's torque gate; a `[link]` is held by controller-proc.
        pnode.real_time();
    }
    let newest = !lockstep && s.realtime.accept == tsm_model::scenario::AcceptPolicy::Newest;
    let period_ns = (s.dt * 1e9).round() as u64;
    // Default deadline: the period less the plant's own work after it (step + record),
    // measured here as the worst of 200 warm steps, with a 5 µs floor.
    let overhead_ns = measure_step_ns(pnode.plant_mut()).max(5_000);
    let deadline_ns = match rt.deadline_us {
        Some(us) => (us * 1e3).round() as u64,
        None => period_ns.saturating_sub(overhead_ns).max(period_ns / 2),
    };
    let mut wait = WaitStrategy::for_realtime(rt.plant_wait, rt.spin_margin_us, period_ns);
    let lockstep_timeout_ns = (rt.lockstep_timeout_ms * 1e6) as u64;
    let heartbeat_timeout_ns = (s.safety.heartbeat_timeout_ms * 1e6) as u64;
    let ticks = pnode.ticks();
    let kill_ticks: Vec<u64> = s
        .faults
        .iter()
        .filter(|f| f.kind == tsm_model::scenario::FaultKind::KillPlant)
        .map(|f| s.fault_tick(f))
        .collect();
    // Injected plant stalls: (tick, ns).
    let stalls: Vec<(u64, u64)> = s
        .faults
        .iter()
        .filter(|f| f.kind == tsm_model::scenario::FaultKind::StallPlant)
        .map(|f| (s.fault_tick(f), (f.ms.unwrap_or(0.0) * 1e6) as u64))
        .collect();
    let mut counts = LoopCounts::default();
    let ready = Lifecycle { deadline_ns, ..lifecycle(LifecycleEvent::READY, &setup, "ports open") };
    if life_pub.send_copy(ready).is_err() {
        counts.send_failures += 1;
    }

    // Wait for START (the supervisor sends it once both children are ready).
    let start_deadline = now_ns() + (args.start_timeout * 1e9) as u64;
    let t0 = loop {
        if signals::stop_requested() {
            let _ = life_pub.send_copy(lifecycle(LifecycleEvent::EXITING, &setup, "stopped before start"));
            return Ok(());
        }
        match cmd_sub.receive() {
            Ok(Some(cmd)) => match cmd.kind {
                PlantCmd::START => break if cmd.t0_ns == 0 { now_ns() } else { cmd.t0_ns },
                PlantCmd::STOP => {
                    let _ = life_pub.send_copy(lifecycle(LifecycleEvent::EXITING, &setup, "stopped before start"));
                    return Ok(());
                }
                _ => {}
            },
            Ok(None) => {}
            Err(_) => counts.receive_failures += 1,
        }
        if now_ns() > start_deadline {
            let msg = "no START from the supervisor";
            let _ = life_pub.send_copy(lifecycle(LifecycleEvent::FAILED, &setup, msg));
            return Err(RunError::Fault(msg.into()));
        }
        std::thread::sleep(Duration::from_millis(1));
    };

    let mut outcome: Result<(), String> = Ok(());
    let mut last_heartbeat = now_ns();
    let allocations_at_start = alloc_count::allocations();
    let mut allocations_steady = 0;
    // iceoryx2 0.10 allocates once per sample sent (see tests/tests/cross/ipc_alloc.rs): count the
    // sends of the steady state so that the report can tell those from any of ours.
    let mut sends_steady: u64 = 0;

    let mut schedule = Schedule::new(t0, period_ns, rt.overrun);
    let mut k: u64 = 0;
    let mut steady = false;
    'run: while k < ticks {
        if k >= 1 && !steady {
            // The first tick may still map the peers' segments; steady state starts after it.
            steady = true;
            allocations_steady = alloc_count::allocations();
        }
        let mut t_ideal = if lockstep { now_ns() } else { schedule.due(k) };
        if let Some(&(_, ns)) = stalls.iter().find(|(at, _)| *at == k) {
            // The injected stall: the plant is held up past the tick's time, as by the host.
            tsm_runtime::rt::sleep_until_ns(t_ideal.max(now_ns()) + ns);
        }
        let t_wake = if lockstep { t_ideal } else { wait.wait_until(t_ideal) };
        let mut stop = signals::stop_requested();
        loop {
            match cmd_sub.receive() {
                Ok(Some(cmd)) => {
                    last_heartbeat = now_ns();
                    match cmd.kind {
                        PlantCmd::STOP => stop = true,
                        PlantCmd::SAFE_STOP => pnode.request_safe_stop(k, ipc::RECORD_SAFE_STOP),
                        _ => {}
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    counts.receive_failures += 1;
                    break;
                }
            }
        }
        if now_ns().saturating_sub(last_heartbeat) > heartbeat_timeout_ns {
            pnode.request_safe_stop(k, ipc::RECORD_SUPERVISOR_LOST);
        }
        if !lockstep && !stop {
            let skipped = schedule.overrun(k, t_wake, ticks - 1);
            for j in k..k + skipped {
                if kill_ticks.contains(&j) {
                    // SAFETY: raise(2) on ourselves; the injected crash of a tick a stall
                    // made the plant skip still happens at that tick.
                    unsafe { libc::raise(libc::SIGKILL) };
                }
                let (rec, ended) = pnode.skip(j, t_ideal + (j - k) * period_ns, t_wake);
                counts.ticks += 1;
                if j >= 1 {
                    sends_steady += 1; // this tick's record
                }
                if record_pub.send_copy(rec).is_err() {
                    counts.send_failures += 1;
                }
                if let Some(ended) = ended {
                    if let Some(why) = ended.describe() {
                        outcome = Err(why);
                    }
                    break 'run;
                }
            }
            if skipped > 0 {
                k += skipped;
                t_ideal = schedule.due(k);
            }
        }
        if kill_ticks.contains(&k) {
            // SAFETY: raise(2) on ourselves; an injected crash.
            unsafe { libc::raise(libc::SIGKILL) };
        }
        let state = pnode.begin(k, t_ideal, t_wake, stop);
        if pnode.emulates_state_link() {
            // Lockstep behind a state link: the controller gets the states that reach it in
            // this tick, one by one, each answered (or timed out) before the next.
            let mut timed_out = false;
            while let Some(delivered) = pnode.next_delivery() {
                let t_sent = now_ns();
                if state_pub.send_and_reload(StateSample { t_sent_ns: t_sent, ..delivered }).is_err() {
                    counts.send_failures += 1;
                }
                link_wake.notify();
                if k >= 1 {
                    sends_steady += 1;
                }
                let deadline = t_sent + lockstep_timeout_ns;
                timed_out |= await_torque(
                    &torque_sub,
                    state_pub.publisher(),
                    &mut pnode,
                    deadline,
                    true,
                    false,
                    &mut wait,
                    &mut counts,
                    &link_wake,
                );
            }
            let (rec, ended) = pnode.finish(timed_out);
            counts.ticks += 1;
            if record_pub.send_copy(rec).is_err() {
                counts.send_failures += 1;
            }
            if k >= 1 {
                sends_steady += 1; // this tick's record
            }
            if (k + 1).is_multiple_of(RECORDS_NOTIFY_EVERY) && records_notifier.notify().is_err() {
                counts.send_failures += 1;
            }
            if let Some(ended) = ended {
                if let Some(why) = ended.describe() {
                    outcome = Err(why);
                }
                break;
            }
            k += 1;
            continue;
        }
        let t_sent = now_ns();
        if state_pub.send(StateSample { t_sent_ns: t_sent, ..state }).is_err() {
            counts.send_failures += 1;
        }
        link_wake.notify();
        pnode.sent(t_sent);
        if k >= 1 {
            sends_steady += 2; // this state and this tick's record
        }

        // Wait for the torque answering this tick, until the deadline.
        let deadline = if lockstep { t_sent + lockstep_timeout_ns } else { t_ideal + deadline_ns };
        let timed_out = await_torque(
            &torque_sub,
            state_pub.publisher(),
            &mut pnode,
            deadline,
            lockstep,
            newest,
            &mut wait,
            &mut counts,
            &link_wake,
        );
        let (rec, ended) = pnode.finish(lockstep && timed_out);
        counts.ticks += 1;
        if record_pub.send_copy(rec).is_err() {
            counts.send_failures += 1;
        }
        // The next tick's state sample, loaned while nothing waits on this process.
        state_pub.reload();
        // One notify (a syscall) per RECORDS_NOTIFY_EVERY ticks, a quarter of the record buffer:
        // rare enough to cost nothing per tick, often enough that the supervisor never sleeps
        // past a full buffer. Its drain interval does the rest.
        if (k + 1).is_multiple_of(RECORDS_NOTIFY_EVERY) && records_notifier.notify().is_err() {
            counts.send_failures += 1;
        }
        if let Some(ended) = ended {
            if let Some(why) = ended.describe() {
                outcome = Err(why);
            }
            break;
        }
        k += 1;
    }
    let steady = alloc_count::allocations() - allocations_steady.max(allocations_at_start);
    // Let the controller stop even when the loop ended early.
    if state_pub
        .publisher()
        .send_copy(StateSample { tick: u64::MAX, flags: ipc::STATE_LAST, ..StateSample::default() })
        .is_err()
    {
        counts.send_failures += 1;
    }
    link_wake.notify();
    // The last record is out: wake the supervisor now rather than at its next interval.
    if records_notifier.notify().is_err() {
        counts.send_failures += 1;
    }
    counts.send_failures += link_wake.failed();
    counts.iceoryx2_sends = sends_steady;
    counts.steady_state_allocations = steady;
    let (event, detail) = match &outcome {
        Ok(()) => (LifecycleEvent::EXITING, "done"),
        Err(e) => (LifecycleEvent::FAILED, e.as_str()),
    };
    let _ = life_pub.send_copy(counts.into_lifecycle(Lifecycle { deadline_ns, ..lifecycle(event, &setup, detail) }));
    // Give the subscribers a moment to take the last samples before the ports go away.
    std::thread::sleep(Duration::from_millis(20));
    outcome.map_err(RunError::Fault)
}

/// Polls the torque service, offering every torque to the node's gate, until the tick is
/// settled (returns false) or `deadline` passes (returns true). Lockstep re-sends the state
/// every [`LOCKSTEP_RESEND_NS`] (a restarted controller picks up the repeat); `newest` naps
/// longer between polls (the plant holds out until the deadline).
#[allow(clippy::too_many_arguments)]
fn await_torque<const N: usize>(
    torque_sub: &Subscriber<Ipc, TorqueSample<N>, ()>,
    state_pub: &Publisher<Ipc, StateSample<N>, ()>,
    pnode: &mut PlantNode<N>,
    deadline: u64,
    lockstep: bool,
    newest: bool,
    wait: &mut WaitStrategy,
    counts: &mut LoopCounts,
    link_wake: &LinkWake,
) -> bool {
    let mut last_send = now_ns();
    loop {
        loop {
            match torque_sub.receive() {
                Ok(Some(sample)) => pnode.offer(&sample, now_ns()),
                Ok(None) => break,
                Err(_) => {
                    counts.receive_failures += 1;
                    break;
                }
            }
        }
        let now = now_ns();
        if pnode.settled() {
            return false;
        }
        if now >= deadline {
            return true;
        }
        if lockstep && now - last_send > LOCKSTEP_RESEND_NS {
            last_send = now;
            if state_pub.send_copy(pnode.repeat_state(now)).is_err() {
                counts.send_failures += 1;
            }
            link_wake.notify();
        }
        if newest {
            wait.between_long_polls();
        } else {
            wait.between_polls();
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
