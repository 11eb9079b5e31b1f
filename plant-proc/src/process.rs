//! The `plant-proc` process: owns the tick, publishes the state, applies the torque.
//!
//! Per tick `k` (see the README, "The stack"):
//! 1. wait for the tick (real-time: the absolute CLOCK_MONOTONIC schedule `t0 + k·h`;
//!    lockstep: at once);
//! 2. publish the state of tick `k` with the reference;
//! 3. poll the torque service until the torque answering tick `k` arrives or the deadline
//!    passes; torques for other ticks are stale (counted, never applied), repeats are
//!    duplicates (counted), non-finite torques are refused;
//! 4. apply it over the tick, or the configured fallback (hold, zero, damping) and count a
//!    deadline miss;
//! 5. publish the tick's record to the supervisor, step the arm.
//!
//! The loop allocates nothing, takes no lock, logs nothing and makes no syscall beyond the
//! clock reads and the wait.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use nalgebra::Vector2;
use shared_types::child::{core_for, RunError};
use shared_types::ipc::{
    self, fallback_code, lifecycle_event, miss_code, plant_cmd, Lifecycle, StateSample, TickRecord,
};
use shared_types::rt::{now_ns, setup_realtime, WaitStrategy};
use shared_types::scenario::{Fallback, RunMode, Scenario};
use shared_types::stack::{create_node, StackServices};
use shared_types::{alloc_count, signals};

use crate::{JointState, Plant, PlantModel};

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
}

fn lifecycle(event: u32, detail: &str) -> Lifecycle {
    shared_types::child::lifecycle(ipc::role::PLANT, event, detail)
}

/// Runs `plant-proc` to the end of the scenario or a stop.
pub fn run(args: PlantArgs) -> ExitCode {
    shared_types::child::run_child("plant-proc", &args.name, &args.scenario, &args.set, |s| run_scenario(&args, s))
}

/// Fixed knobs of one run, resolved from the scenario.
struct Knobs {
    period_ns: u64,
    deadline_ns: u64,
    lockstep: bool,
    fallback: Fallback,
    damping: Vector2<f64>,
    wait: WaitStrategy,
    ticks: u64,
    heartbeat_timeout_ns: u64,
    safe_stop_ticks: u64,
    q_min: [f64; 2],
    q_max: [f64; 2],
    qd_max: [f64; 2],
}

impl Knobs {
    /// Whether a state is inside the joint-angle and velocity envelope.
    fn inside(&self, x: &JointState<2>) -> bool {
        (0..2).all(|i| x.q[i] >= self.q_min[i] && x.q[i] <= self.q_max[i] && x.qd[i].abs() <= self.qd_max[i])
    }
}

/// Lockstep: how often the plant re-sends the state while it waits (a restarted controller
/// that missed the first one picks up the repeat).
const LOCKSTEP_RESEND_NS: u64 = 100_000_000;

fn run_scenario(args: &PlantArgs, s: &Scenario) -> Result<(), RunError> {
    let rt = &s.realtime;
    let setup = setup_realtime(core_for(rt.plant_core, 0), rt.fifo_priority, rt.mlockall);
    for w in &setup.warnings {
        tracing::warn!("plant-proc {}: {w}", args.name);
    }
    let node = create_node(&args.name, "plant")?;
    let services = StackServices::open(&node, &args.name, Duration::from_secs_f64(args.start_timeout))?;
    let state_pub = services.state.publisher_builder().create().map_err(|e| format!("state publisher: {e:?}"))?;
    let torque_sub = services.torque.subscriber_builder().create().map_err(|e| format!("torque subscriber: {e:?}"))?;
    let record_pub = services
        .record
        .publisher_builder()
        .backpressure_strategy(BackpressureStrategy::DiscardData)
        .create()
        .map_err(|e| format!("record publisher: {e:?}"))?;
    let cmd_sub = services.plant_cmd.subscriber_builder().create().map_err(|e| format!("command subscriber: {e:?}"))?;
    let life_pub = services
        .lifecycle
        .publisher_builder()
        .backpressure_strategy(BackpressureStrategy::DiscardData)
        .create()
        .map_err(|e| format!("lifecycle publisher: {e:?}"))?;

    let mut plant = Plant::from_scenario(s);
    let period_ns = (s.dt * 1e9).round() as u64;
    // Default deadline: the period less the plant's own work after it (step + record),
    // measured here as the worst of 200 warm steps, with a 5 µs floor.
    let overhead_ns = measure_step_ns(&mut plant).max(5_000);
    let deadline_ns = match rt.deadline_us {
        Some(us) => (us * 1e3).round() as u64,
        None => period_ns.saturating_sub(overhead_ns).max(period_ns / 2),
    };
    let mut wait = WaitStrategy::new(rt.plant_wait);
    wait.spin_margin_ns = (rt.spin_margin_us * 1e3) as u64;
    let knobs = Knobs {
        period_ns,
        deadline_ns,
        lockstep: rt.mode == RunMode::Lockstep,
        fallback: rt.fallback,
        damping: Vector2::from(rt.damping.0),
        wait,
        ticks: s.tick_count(),
        heartbeat_timeout_ns: (s.safety.heartbeat_timeout_ms * 1e6) as u64,
        safe_stop_ticks: (s.safety.safe_stop_s / s.dt).ceil().max(1.0) as u64,
        q_min: s.limits.q_min.map_or([f64::NEG_INFINITY; 2], |v| v.0),
        q_max: s.limits.q_max.map_or([f64::INFINITY; 2], |v| v.0),
        qd_max: s.limits.qd_max.map_or([f64::INFINITY; 2], |v| v.0),
    };
    let kill_ticks: Vec<u64> = s
        .faults
        .iter()
        .filter(|f| f.kind == shared_types::scenario::FaultKind::KillPlant)
        .map(|f| s.fault_tick(f))
        .collect();
    let detail = format!(
        "ready: core {:?}, fifo {:?}, mlock {}, deadline {} ns",
        setup.pinned_core, setup.fifo_priority, setup.mlocked, knobs.deadline_ns
    );
    let _ = life_pub.send_copy(lifecycle(lifecycle_event::READY, &detail));

    // Wait for START (the supervisor sends it once both children are ready).
    let start_deadline = now_ns() + (args.start_timeout * 1e9) as u64;
    let t0 = loop {
        if signals::stop_requested() {
            let _ = life_pub.send_copy(lifecycle(lifecycle_event::EXITING, "stopped before start"));
            return Ok(());
        }
        if let Ok(Some(cmd)) = cmd_sub.receive() {
            match cmd.kind {
                plant_cmd::START => break if cmd.t0_ns == 0 { now_ns() } else { cmd.t0_ns },
                plant_cmd::STOP => {
                    let _ = life_pub.send_copy(lifecycle(lifecycle_event::EXITING, "stopped before start"));
                    return Ok(());
                }
                _ => {}
            }
        }
        if now_ns() > start_deadline {
            let msg = "no START from the supervisor";
            let _ = life_pub.send_copy(lifecycle(lifecycle_event::FAILED, msg));
            return Err(RunError::Fault(msg.into()));
        }
        std::thread::sleep(Duration::from_millis(1));
    };

    let mut reference = shared_types::reference::ReferenceGenerator::new(s.reference_model(), s.dt);
    let mut x = plant.initial_state();
    let mut last_u = Vector2::<f64>::zeros();
    let mut last_torque = ipc::TorqueSample { law: ipc::law_code::of(s.law), ..Default::default() };
    let mut seq: u64 = 0;
    let mut outcome: Result<(), String> = Ok(());
    let mut last_heartbeat = now_ns();
    // (tick, state sequence) of the last torque applied, to tell repeats from stale torques.
    let mut last_applied: (u64, u64) = (u64::MAX, 0);
    // A safe stop in progress: (first tick, reason flag).
    let mut safe_stop: Option<(u64, u32)> = None;
    let allocations_at_start = alloc_count::allocations();
    let mut allocations_steady = 0;
    // iceoryx2 0.10 allocates once per sample sent (see tests/tests/ipc_alloc.rs): count the
    // sends of the steady state so that the report can tell those from any of ours.
    let mut sends_steady: u64 = 0;

    for k in 0..knobs.ticks {
        if k == 1 {
            // The first tick may still map the peers' segments; steady state starts after it.
            allocations_steady = alloc_count::allocations();
        }
        let last = k + 1 == knobs.ticks;
        let t_ideal = if knobs.lockstep { now_ns() } else { t0 + k * knobs.period_ns };
        let t_wake = if knobs.lockstep { t_ideal } else { knobs.wait.wait_until(t_ideal) };
        let mut stop = signals::stop_requested();
        while let Ok(Some(cmd)) = cmd_sub.receive() {
            last_heartbeat = now_ns();
            match cmd.kind {
                plant_cmd::STOP => stop = true,
                plant_cmd::SAFE_STOP if safe_stop.is_none() => safe_stop = Some((k, ipc::RECORD_SAFE_STOP)),
                _ => {}
            }
        }
        if safe_stop.is_none() && now_ns().saturating_sub(last_heartbeat) > knobs.heartbeat_timeout_ns {
            safe_stop = Some((k, ipc::RECORD_SUPERVISOR_LOST));
        }
        if kill_ticks.contains(&k) {
            // SAFETY: raise(2) on ourselves; an injected crash.
            unsafe { libc::raise(libc::SIGKILL) };
        }
        if safe_stop.is_none() && !knobs.inside(&x) {
            safe_stop = Some((k, ipc::RECORD_ENVELOPE));
        }
        // A safe stop ends when the arm is at rest or its time is up.
        let resting =
            safe_stop.is_some_and(|(from, _)| k >= from + knobs.safe_stop_ticks || (k > from && x.qd.norm() < 1e-3));
        let last = last || stop || resting;

        let r = reference.at(k);
        seq += 1;
        let state = StateSample {
            tick: k,
            seq,
            t_ideal_ns: t_ideal,
            t_sent_ns: 0,
            plant_time: k as f64 * s.dt,
            q: x.q.into(),
            qd: x.qd.into(),
            qr: r.qr.into(),
            qdr: r.qdr.into(),
            qddr: r.qddr.into(),
            r: r.r.into(),
            flags: if last { ipc::STATE_LAST } else { 0 },
            reserved: 0,
        };
        let t_sent = now_ns();
        let _ = state_pub.send_copy(StateSample { t_sent_ns: t_sent, ..state });
        if k >= 1 {
            sends_steady += 2; // this state and this tick's record
        }

        // Wait for the torque answering this tick, until the deadline.
        let deadline = if knobs.lockstep {
            t_sent + (s.realtime.lockstep_timeout_ms * 1e6) as u64
        } else {
            t_ideal + knobs.deadline_ns
        };
        let mut rec = TickRecord {
            tick: k,
            t: k as f64 * s.dt,
            qr: r.qr.into(),
            q: x.q.into(),
            qd: x.qd.into(),
            t_ideal_ns: t_ideal,
            t_wake_ns: t_wake,
            t_state_sent_ns: t_sent,
            flags: if last { ipc::RECORD_LAST } else { 0 },
            ..TickRecord::default()
        };
        if let Some((_, reason)) = safe_stop {
            rec.flags |= ipc::RECORD_SAFE_STOP | reason;
        }
        let mut got: Option<ipc::TorqueSample> = None;
        let mut non_finite = false;
        let mut last_send = t_sent;
        loop {
            if safe_stop.is_some() {
                // The controller's torques are not used while the arm is brought to rest.
                while let Ok(Some(_)) = torque_sub.receive() {}
                break;
            }
            while let Ok(Some(sample)) = torque_sub.receive() {
                let t = *sample;
                if t.tick == last_applied.0 && t.state_seq == last_applied.1 && k > 0 {
                    // A repeat of the torque already applied at the previous tick.
                    rec.duplicate += 1;
                } else if t.tick != k || t.state_seq != seq {
                    rec.stale += 1;
                } else if got.is_some() || non_finite {
                    rec.duplicate += 1;
                } else if t.u.iter().all(|v| v.is_finite()) {
                    rec.t_torque_received_ns = now_ns();
                    got = Some(t);
                } else {
                    non_finite = true;
                }
            }
            let now = now_ns();
            if got.is_some() || non_finite || now >= deadline {
                break;
            }
            if knobs.lockstep && now - last_send > LOCKSTEP_RESEND_NS {
                seq += 1;
                last_send = now;
                let _ = state_pub.send_copy(StateSample { seq, t_sent_ns: now, ..state });
            }
            knobs.wait.between_polls();
        }

        let u = match got {
            _ if safe_stop.is_some() => {
                rec.law = last_torque.law;
                rec.branch = 255;
                rec.k_hat = last_torque.k_hat;
                rec.b_hat = last_torque.b_hat;
                rec.fallback = fallback_code::DAMPING;
                -knobs.damping.component_mul(&x.qd)
            }
            Some(t) => {
                rec.t_state_received_ns = t.t_state_received_ns;
                rec.t_torque_sent_ns = t.t_torque_sent_ns;
                rec.compute_ns = t.compute_ns;
                rec.law = t.law;
                rec.branch = t.branch;
                rec.saturated = t.saturated;
                rec.s = t.s;
                rec.k_hat = t.k_hat;
                rec.b_hat = t.b_hat;
                rec.fallback = fallback_code::NONE;
                rec.miss = miss_code::NONE;
                last_torque = t;
                last_applied = (t.tick, t.state_seq);
                Vector2::from(t.u)
            }
            None => {
                rec.miss = if non_finite { miss_code::NON_FINITE } else { miss_code::NO_TORQUE };
                if knobs.lockstep && !non_finite {
                    rec.flags |= ipc::RECORD_LOCKSTEP_TIMEOUT;
                }
                rec.law = last_torque.law;
                rec.branch = 255;
                rec.k_hat = last_torque.k_hat;
                rec.b_hat = last_torque.b_hat;
                let (code, u) = match knobs.fallback {
                    Fallback::Hold => (fallback_code::HOLD, last_u),
                    Fallback::Zero => (fallback_code::ZERO, Vector2::zeros()),
                    Fallback::Damping => (fallback_code::DAMPING, -knobs.damping.component_mul(&x.qd)),
                };
                rec.fallback = code;
                u
            }
        };
        rec.u = u.into();
        last_u = u;
        let _ = record_pub.send_copy(rec);

        if last {
            if let Some((from, reason)) = safe_stop {
                let why = match reason {
                    ipc::RECORD_SUPERVISOR_LOST => "the supervisor went silent",
                    ipc::RECORD_ENVELOPE => "the arm left its envelope",
                    _ => "safe stop requested",
                };
                outcome = Err(format!("{why} at tick {from}; arm brought to rest by tick {k}"));
            }
            break;
        }
        x = plant.step(&x, &u);
        if !x.is_finite() {
            outcome = Err(format!("plant state not finite after tick {k}"));
            break;
        }
    }
    let steady = alloc_count::allocations() - allocations_steady.max(allocations_at_start);
    // Let the controller stop even when the loop ended early.
    let _ = state_pub.send_copy(StateSample { tick: u64::MAX, flags: ipc::STATE_LAST, ..StateSample::default() });
    let detail = match &outcome {
        Ok(()) => format!("done; iceoryx2 sends {sends_steady}; steady-state allocations {steady}"),
        Err(e) => format!("{e}; iceoryx2 sends {sends_steady}; steady-state allocations {steady}"),
    };
    let event = if outcome.is_ok() { lifecycle_event::EXITING } else { lifecycle_event::FAILED };
    let _ = life_pub.send_copy(lifecycle(event, &detail));
    // Give the subscribers a moment to take the last samples before the ports go away.
    std::thread::sleep(Duration::from_millis(20));
    outcome.map_err(RunError::Fault)
}

/// The worst of 200 warm plant steps, ns (for the default deadline).
fn measure_step_ns(plant: &mut Plant) -> u64 {
    let x: JointState<2> = plant.initial_state();
    let u = Vector2::new(1.0, -1.0);
    let mut worst = 0;
    for _ in 0..200 {
        let t = now_ns();
        std::hint::black_box(plant.step(&x, &u));
        worst = worst.max(now_ns() - t);
    }
    worst * 2
}
