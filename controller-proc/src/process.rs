//! The `controller-proc` process: waits for each state sample, steps the active law, publishes
//! the torque.
//!
//! Law switches arrive on the controller command service, either for the next tick boundary
//! (`supervisor switch`) or for a given tick (scheduled in the scenario); a switch takes effect
//! before the law step of its tick, so the torque of that tick is the new law's. The loop
//! allocates nothing, takes no lock and logs nothing.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use nalgebra::Vector2;
use shared_types::child::{core_for, RunError};
use shared_types::ipc::law_code;
use shared_types::ipc::{self, lifecycle_event, ControllerCommand, Lifecycle, TorqueSample, NEXT_TICK};
use shared_types::reference::ReferencePoint;
use shared_types::rt::{now_ns, setup_realtime, WaitStrategy};
use shared_types::scenario::{FaultKind, RunMode, Scenario};
use shared_types::stack::{create_node, StackServices};
use shared_types::{alloc_count, signals, LawId};

use crate::law::Branch;
use crate::Controller;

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
    /// This controller replaces one that died after answering this tick: injected faults at
    /// or before it are not repeated.
    #[arg(long)]
    pub resume_after_tick: Option<u64>,
}

fn lifecycle(event: u32, detail: &str) -> Lifecycle {
    shared_types::child::lifecycle(ipc::role::CONTROLLER, event, detail)
}

/// The wire code of a branch.
pub fn branch_code(b: Branch) -> u32 {
    match b {
        Branch::FirstTick => 0,
        Branch::Otherwise => 1,
        Branch::Switching => 2,
        Branch::BoundaryLayer => 3,
    }
}

/// The branch of a wire code (`None`: no law output, e.g. a fallback's 255).
pub fn branch_of(code: u32) -> Option<Branch> {
    match code {
        0 => Some(Branch::FirstTick),
        1 => Some(Branch::Otherwise),
        2 => Some(Branch::Switching),
        3 => Some(Branch::BoundaryLayer),
        _ => None,
    }
}

/// Runs `controller-proc` until the plant's last state or a stop.
pub fn run(args: ControllerArgs) -> ExitCode {
    shared_types::child::run_child("controller-proc", &args.name, &args.scenario, &args.set, |s| run_scenario(&args, s))
}

/// Pending scheduled switches, kept sorted by tick in a fixed array (no allocation).
struct Pending {
    items: [(u64, LawId); 64],
    len: usize,
}

impl Pending {
    fn push(&mut self, tick: u64, law: LawId) {
        if self.len == self.items.len() {
            return;
        }
        let mut i = self.len;
        while i > 0 && self.items[i - 1].0 > tick {
            self.items[i] = self.items[i - 1];
            i -= 1;
        }
        self.items[i] = (tick, law);
        self.len += 1;
    }

    /// The last law due at or before `tick`, removing every due entry.
    fn due(&mut self, tick: u64) -> Option<LawId> {
        let n = self.items[..self.len].iter().take_while(|(t, _)| *t <= tick).count();
        if n == 0 {
            return None;
        }
        let law = self.items[n - 1].1;
        self.items.copy_within(n..self.len, 0);
        self.len -= n;
        Some(law)
    }
}

/// A fault the controller injects into itself, resolved to ticks.
#[derive(Debug, Clone, Copy)]
struct Injected {
    kind: FaultKind,
    from: u64,
    to: u64,
    delay_ns: u64,
    done: bool,
}

/// The faults of `s` that the controller executes, at ticks after `resume_after`.
fn controller_faults(s: &Scenario, resume_after: Option<u64>) -> Vec<Injected> {
    s.faults
        .iter()
        .filter(|f| {
            matches!(
                f.kind,
                FaultKind::KillController
                    | FaultKind::DelayController
                    | FaultKind::DropTorque
                    | FaultKind::NanTorque
                    | FaultKind::FreezeController
                    | FaultKind::StaleTorque
                    | FaultKind::DuplicateTorque
            )
        })
        .map(|f| {
            let from = s.fault_tick(f);
            Injected {
                kind: f.kind,
                from,
                to: from + f.ticks.unwrap_or(1),
                delay_ns: (f.delay_us.unwrap_or(0.0) * 1e3) as u64,
                done: false,
            }
        })
        .filter(|f| resume_after.is_none_or(|k| f.from > k))
        .collect()
}

fn run_scenario(args: &ControllerArgs, s: &Scenario) -> Result<(), RunError> {
    let rt = &s.realtime;
    let setup = setup_realtime(core_for(rt.controller_core, 1), rt.fifo_priority, rt.mlockall);
    for w in &setup.warnings {
        tracing::warn!("controller-proc {}: {w}", args.name);
    }
    let node = create_node(&args.name, "controller")?;
    let services = StackServices::open(&node, &args.name, Duration::from_secs_f64(args.start_timeout))?;
    let state_sub = services.state.subscriber_builder().create().map_err(|e| format!("state subscriber: {e:?}"))?;
    let torque_pub = services.torque.publisher_builder().create().map_err(|e| format!("torque publisher: {e:?}"))?;
    let cmd_sub =
        services.controller_cmd.subscriber_builder().create().map_err(|e| format!("command subscriber: {e:?}"))?;
    let life_pub = services
        .lifecycle
        .publisher_builder()
        .backpressure_strategy(BackpressureStrategy::DiscardData)
        .create()
        .map_err(|e| format!("lifecycle publisher: {e:?}"))?;

    let mut controller = Controller::from_scenario(s);
    let mut wait = WaitStrategy::new(rt.controller_wait);
    wait.spin_margin_ns = (rt.spin_margin_us * 1e3) as u64;
    let lockstep = rt.mode == RunMode::Lockstep;
    let period_ns = (s.dt * 1e9).round() as u64;
    let detail =
        format!("ready: core {:?}, fifo {:?}, mlock {}", setup.pinned_core, setup.fifo_priority, setup.mlocked);
    let _ = life_pub.send_copy(lifecycle(lifecycle_event::READY, &detail));

    let mut pending = Pending { items: [(0, LawId::Ch3); 64], len: 0 };
    let mut next_tick_switch: Option<LawId> = None;
    let idle_ns = (args.idle_timeout.unwrap_or(s.safety.heartbeat_timeout_ms * 1e-3) * 1e9) as u64;
    // Injected faults: resolved before the loop (the loop only reads this array).
    let mut faults = controller_faults(s, args.resume_after_tick);
    let start_deadline = now_ns() + (args.start_timeout * 1e9) as u64;
    let mut last_state_at: Option<u64> = None;
    let mut next_ideal: Option<u64> = None;
    let mut answered: u64 = 0;
    let mut allocations_steady: Option<u64> = None;

    let outcome = loop {
        if signals::stop_requested() {
            break Ok("stopped by signal");
        }
        // Real-time hybrid/sleep: nap until shortly before the next tick is due.
        if let (false, Some(t)) = (lockstep, next_ideal) {
            if now_ns() < t {
                wait.wait_until(t);
            }
        }
        // Take the newest state; older ones are stale (the plant would refuse their torque).
        let mut newest: Option<ipc::StateSample> = None;
        while let Ok(Some(sample)) = state_sub.receive() {
            newest = Some(*sample);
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
        let t_recv = now_ns();
        last_state_at = Some(t_recv);
        if state.tick == u64::MAX {
            break Ok("plant finished");
        }
        // Commands: switches for the next tick boundary or a given tick.
        while let Ok(Some(cmd)) = cmd_sub.receive() {
            let c: ControllerCommand = *cmd;
            if let Some(law) = law_code::law(c.law) {
                if c.at_tick == NEXT_TICK {
                    next_tick_switch = Some(law);
                } else {
                    pending.push(c.at_tick, law);
                }
            }
        }
        if let Some(law) = pending.due(state.tick) {
            controller.switch_to(law);
        }
        if let Some(law) = next_tick_switch.take() {
            controller.switch_to(law);
        }
        let reference = ReferencePoint {
            qr: Vector2::from(state.qr),
            qdr: Vector2::from(state.qdr),
            qddr: Vector2::from(state.qddr),
            r: Vector2::from(state.r),
        };
        // Injected faults active at this tick.
        let k = state.tick;
        let (mut drop_it, mut nan, mut stale, mut duplicate, mut delay_ns, mut freeze_ns) =
            (false, false, false, false, 0, 0);
        for f in faults.iter_mut().filter(|f| !f.done && f.from <= k && k < f.to) {
            match f.kind {
                FaultKind::KillController => {
                    // SAFETY: raise(2) on ourselves; SIGKILL is the point (a crash, no clean-up).
                    unsafe { libc::raise(libc::SIGKILL) };
                }
                FaultKind::FreezeController => {
                    freeze_ns = (f.to - f.from) * period_ns.max(1_000_000);
                    f.done = true;
                }
                FaultKind::DropTorque => drop_it = true,
                FaultKind::NanTorque => nan = true,
                FaultKind::StaleTorque => stale = true,
                FaultKind::DuplicateTorque => duplicate = true,
                FaultKind::DelayController => delay_ns = f.delay_ns,
                _ => {}
            }
        }
        if freeze_ns > 0 {
            // Alive but silent: take no state and send nothing for the span.
            shared_types::rt::sleep_until_ns(now_ns() + freeze_ns);
            while let Ok(Some(_)) = state_sub.receive() {}
            last_state_at = Some(now_ns());
            continue;
        }
        let t_compute = now_ns();
        let out = controller.step(state.tick, &Vector2::from(state.q), &Vector2::from(state.qd), &reference);
        let compute_ns = now_ns() - t_compute;
        let est = controller.estimates();
        let mut u: [f64; 2] = out.u.into();
        if nan {
            u = [f64::NAN; 2];
        }
        let torque = TorqueSample {
            tick: if stale { state.tick.wrapping_sub(1) } else { state.tick },
            state_seq: state.seq,
            u,
            s: out.s.into(),
            k_hat: est.k_hat,
            b_hat: est.b_hat,
            t_state_received_ns: t_recv,
            t_torque_sent_ns: 0,
            compute_ns,
            law: law_code::of(out.law),
            branch: branch_code(out.branch),
            saturated: u32::from(out.saturated),
            reserved: 0,
        };
        if delay_ns > 0 {
            shared_types::rt::sleep_until_ns(now_ns() + delay_ns);
        }
        if !drop_it {
            let _ = torque_pub.send_copy(TorqueSample { t_torque_sent_ns: now_ns(), ..torque });
            if duplicate {
                let _ = torque_pub.send_copy(TorqueSample { t_torque_sent_ns: now_ns(), ..torque });
            }
        }
        answered += 1;
        if answered == 2 {
            allocations_steady = Some(alloc_count::allocations());
        }
        if !lockstep && wait.kind != shared_types::rt::WaitKind::Spin {
            next_ideal = Some((state.t_ideal_ns + period_ns).saturating_sub(wait.spin_margin_ns));
        }
        if state.flags & ipc::STATE_LAST != 0 {
            break Ok("last tick answered");
        }
    };
    let steady = allocations_steady.map_or(0, |a| alloc_count::allocations() - a);
    // One torque sent per answered tick after the second (iceoryx2 allocates once per send).
    let sends = answered.saturating_sub(2);
    let (event, detail) = match &outcome {
        Ok(why) => (
            lifecycle_event::EXITING,
            format!("{why}; {answered} ticks; iceoryx2 sends {sends}; steady-state allocations {steady}"),
        ),
        Err(e) => (
            lifecycle_event::FAILED,
            format!("{e}; {answered} ticks; iceoryx2 sends {sends}; steady-state allocations {steady}"),
        ),
    };
    let _ = life_pub.send_copy(lifecycle(event, &detail));
    std::thread::sleep(Duration::from_millis(20));
    outcome.map(|_| ()).map_err(RunError::Fault)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pending_switches_fire_in_tick_order() {
        let mut p = Pending { items: [(0, LawId::Ch3); 64], len: 0 };
        p.push(400, LawId::Ch4);
        p.push(100, LawId::Ch4);
        p.push(200, LawId::Ch3);
        assert_eq!(p.due(50), None);
        assert_eq!(p.due(100), Some(LawId::Ch4));
        assert_eq!(p.due(399), Some(LawId::Ch3));
        assert_eq!(p.due(1000), Some(LawId::Ch4));
        assert_eq!(p.due(1001), None);
    }
}
