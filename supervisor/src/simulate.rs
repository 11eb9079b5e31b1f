//! `supervisor simulate`: plant, reference and controller stepped in lockstep in one process.
//!
//! This is the fast, deterministic path that reproduces the thesis. The IPC stack runs the
//! same three pieces in separate processes and must produce the same trace.

use controller_proc::law::Branch;
use controller_proc::{Controller, Estimates};
use nalgebra::Vector2;
use plant_proc::{JointState, Plant, PlantModel};
use shared_types::reference::ReferenceGenerator;
use shared_types::scenario::Scenario;
use shared_types::LawId;

/// One row of `trace.csv`: the values at `t = k·h` and the torque applied over `[t, t+h)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceRow {
    /// Tick `k`.
    pub tick: u64,
    /// `t = k·h`, s.
    pub t: f64,
    /// Reference `q_r`.
    pub qr: Vector2<f64>,
    /// Plant state.
    pub x: JointState<2>,
    /// Error `e = q − q_r`.
    pub e: Vector2<f64>,
    /// Applied torque.
    pub u: Vector2<f64>,
    /// Law that produced `u`.
    pub law: LawId,
    /// Sliding variable of that law.
    pub s: Vector2<f64>,
    /// Which branch of the law acted (`None`: no law output; the plant applied a fallback).
    pub branch: Option<Branch>,
    /// Whether the torque limit clipped `u`.
    pub saturated: bool,
    /// Both laws' estimates after this tick's adaptation.
    pub estimates: Estimates,
    /// What the stack measured at this tick (`supervisor run` only).
    pub run: Option<RunColumns>,
}

/// The columns `supervisor run` adds to a trace row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RunColumns {
    /// Fallback applied (`shared_types::ipc::fallback_code`).
    pub fallback: u32,
    /// Deadline miss (`shared_types::ipc::miss_code`).
    pub miss: u32,
    /// Stale torques discarded at this tick.
    pub stale: u32,
    /// Duplicate torques discarded at this tick.
    pub duplicate: u32,
    /// Round trip state sent → torque received, ns (0 without a torque).
    pub roundtrip_ns: u64,
    /// Tick lateness against the ideal schedule, ns (0 in lockstep).
    pub lateness_ns: u64,
    /// Law step time, ns.
    pub compute_ns: u64,
}

/// A law switch that took effect.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LawSwitch {
    /// First tick of the new law.
    pub tick: u64,
    /// Law before.
    pub from: LawId,
    /// Law after.
    pub to: LawId,
}

/// Why a run stopped before its last tick.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyStop {
    /// Tick at which it was detected.
    pub tick: u64,
    /// Why.
    pub reason: String,
}

/// The result of a run.
#[derive(Debug, Clone, Default)]
pub struct Trace {
    /// Whether the rows carry [`RunColumns`] (written as extra columns).
    pub has_run_columns: bool,
    /// Tick length, s.
    pub dt: f64,
    /// One row per tick, complete up to the end or the safety stop.
    pub rows: Vec<TraceRow>,
    /// Switches in order.
    pub switches: Vec<LawSwitch>,
    /// Set when the run stopped early.
    pub safety_stop: Option<SafetyStop>,
}

/// The reference generator a scenario describes.
pub fn reference_for(scenario: &Scenario) -> ReferenceGenerator {
    ReferenceGenerator::new(scenario.reference_model(), scenario.dt)
}

/// Scheduled switches of a scenario as (tick, law), sorted by tick.
pub fn scheduled_switches(scenario: &Scenario) -> Vec<(u64, LawId)> {
    let mut v: Vec<(u64, LawId)> = scenario.switches.iter().map(|s| (scenario.switch_tick(s), s.law)).collect();
    v.sort_by_key(|(k, _)| *k);
    v
}

/// Steps the whole scenario in lockstep. The per-tick work allocates nothing beyond the
/// preallocated trace.
pub fn run(scenario: &Scenario) -> Trace {
    let n = scenario.tick_count();
    let mut plant = Plant::from_scenario(scenario);
    let mut controller = Controller::from_scenario(scenario);
    let mut reference = reference_for(scenario);
    let schedule = scheduled_switches(scenario);
    let mut next_switch = 0;
    let mut trace = Trace {
        has_run_columns: false,
        dt: scenario.dt,
        rows: Vec::with_capacity(n as usize),
        switches: Vec::with_capacity(schedule.len()),
        safety_stop: None,
    };
    let mut x = plant.initial_state();
    for k in 0..n {
        while next_switch < schedule.len() && schedule[next_switch].0 == k {
            let from = controller.active();
            let to = schedule[next_switch].1;
            if controller.switch_to(to) {
                trace.switches.push(LawSwitch { tick: k, from, to });
            }
            next_switch += 1;
        }
        let r = reference.at(k);
        let out = controller.step(k, &x.q, &x.qd, &r);
        trace.rows.push(TraceRow {
            tick: k,
            t: k as f64 * scenario.dt,
            qr: r.qr,
            x,
            e: x.q - r.qr,
            u: out.u,
            law: out.law,
            s: out.s,
            branch: Some(out.branch),
            saturated: out.saturated,
            estimates: controller.estimates(),
            run: None,
        });
        if !out.u.iter().all(|v| v.is_finite()) {
            trace.safety_stop = Some(SafetyStop { tick: k, reason: format!("non-finite torque at tick {k}") });
            break;
        }
        x = plant.step(&x, &out.u);
        if !x.is_finite() {
            trace.safety_stop =
                Some(SafetyStop { tick: k + 1, reason: format!("plant state not finite after tick {k}") });
            break;
        }
    }
    trace
}
