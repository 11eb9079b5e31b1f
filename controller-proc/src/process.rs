//! The `controller-proc` process: waits for each state sample, hands it to the
//! [`ControllerNode`] (the laws, switches and injected faults), publishes the torque. This file
//! holds only ports and waiting.
//!
//! Law switches arrive on the controller command service, either for the next tick boundary
//! (`supervisor switch`) or for a given tick (scheduled in the scenario); a switch takes effect
//! before the law step of its tick, so the torque of that tick is the new law's. The loop
//! allocates nothing, takes no lock and logs nothing.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use shared_types::child::{core_for, RunError};
use shared_types::ipc::{self, Lifecycle, LifecycleEvent, StateSample, TorqueSample};
use shared_types::rt::{now_ns, setup_realtime, WaitStrategy};
use shared_types::scenario::{RunMode, Scenario};
use shared_types::stack::{create_node, StackServices};
use shared_types::{alloc_count, signals};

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
    /// This controller replaces one that died after answering this tick: injected faults at
    /// or before it are not repeated.
    #[arg(long)]
    pub resume_after_tick: Option<u64>,
}

fn lifecycle(event: LifecycleEvent, detail: &str) -> Lifecycle {
    shared_types::child::lifecycle(ipc::Role::CONTROLLER, event, detail)
}

/// Runs `controller-proc` until the plant's last state or a stop.
pub fn run(args: ControllerArgs) -> ExitCode {
    shared_types::child::run_child("controller-proc", &args.name, &args.scenario, &args.set, |s| run_scenario(&args, s))
}

fn run_scenario(args: &ControllerArgs, s: &Scenario) -> Result<(), RunError> {
    shared_types::with_dof!(s.dof(), N => run_arm::<N>(args, s), else Err(RunError::Fault(format!("{} joints: not built for this DOF", s.dof()))))
}

fn run_arm<const N: usize>(args: &ControllerArgs, s: &Scenario) -> Result<(), RunError> {
    let rt = &s.realtime;
    let setup = setup_realtime(core_for(rt.controller_core, 1), rt.fifo_priority, rt.mlockall);
    for w in &setup.warnings {
        tracing::warn!("controller-proc {}: {w}", args.name);
    }
    let node = create_node(&args.name, "controller")?;
    let services = StackServices::<N>::open(&node, &args.name, Duration::from_secs_f64(args.start_timeout))?;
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

    let mut cnode = ControllerNode::<N>::new(s, true, args.resume_after_tick).map_err(RunError::Fault)?;
    let mut wait = WaitStrategy::new(rt.controller_wait);
    wait.spin_margin_ns = (rt.spin_margin_us * 1e3) as u64;
    let lockstep = rt.mode == RunMode::Lockstep;
    let period_ns = (s.dt * 1e9).round() as u64;
    let detail =
        format!("ready: core {:?}, fifo {:?}, mlock {}", setup.pinned_core, setup.fifo_priority, setup.mlocked);
    let _ = life_pub.send_copy(lifecycle(LifecycleEvent::READY, &detail));

    let idle_ns = (args.idle_timeout.unwrap_or(s.safety.heartbeat_timeout_ms * 1e-3) * 1e9) as u64;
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
        let mut newest: Option<StateSample<N>> = None;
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
            cnode.command(&cmd);
        }
        match cnode.answer(&state, t_recv, now_ns) {
            Answer::Kill => {
                // SAFETY: raise(2) on ourselves; SIGKILL is the point (a crash, no clean-up).
                unsafe { libc::raise(libc::SIGKILL) };
            }
            Answer::Freeze(ns) => {
                // Alive but silent: take no state and send nothing for the span.
                shared_types::rt::sleep_until_ns(now_ns() + ns);
                while let Ok(Some(_)) = state_sub.receive() {}
                last_state_at = Some(now_ns());
                continue;
            }
            Answer::Drop => {}
            Answer::Send { torque, twice, delay_ns } => {
                if delay_ns > 0 {
                    shared_types::rt::sleep_until_ns(now_ns() + delay_ns);
                }
                let _ = torque_pub.send_copy(TorqueSample { t_torque_sent_ns: now_ns(), ..torque });
                if twice {
                    let _ = torque_pub.send_copy(TorqueSample { t_torque_sent_ns: now_ns(), ..torque });
                }
            }
        }
        answered += 1;
        if answered == 2 {
            allocations_steady = Some(alloc_count::allocations());
        }
        if !lockstep && wait.kind != shared_types::rt::WaitKind::Spin {
            next_ideal = Some((state.t_ideal_ns + period_ns).saturating_sub(wait.spin_margin_ns));
        }
        if ControllerNode::is_last(&state) {
            break Ok("last tick answered");
        }
    };
    let steady = allocations_steady.map_or(0, |a| alloc_count::allocations() - a);
    // One torque sent per answered tick after the second (iceoryx2 allocates once per send).
    let sends = answered.saturating_sub(2);
    let (event, detail) = match &outcome {
        Ok(why) => (
            LifecycleEvent::EXITING,
            format!("{why}; {answered} ticks; iceoryx2 sends {sends}; steady-state allocations {steady}"),
        ),
        Err(e) => (
            LifecycleEvent::FAILED,
            format!("{e}; {answered} ticks; iceoryx2 sends {sends}; steady-state allocations {steady}"),
        ),
    };
    let _ = life_pub.send_copy(lifecycle(event, &detail));
    std::thread::sleep(Duration::from_millis(20));
    outcome.map(|_| ()).map_err(RunError::Fault)
}
