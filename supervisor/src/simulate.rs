//! `supervisor simulate`: plant, reference and controller stepped in lockstep in one process.
//!
//! This is the fast, deterministic path that reproduces the thesis. It drives the same
//! per-tick nodes as the IPC stack, [`PlantNode`] and [`ControllerNode`], without ports or
//! clocks, so that lockstep over IPC produces the same trace byte for byte.

use controller_proc::law::Branch;
use controller_proc::node::branch_of;
use controller_proc::{Answer, ControllerNode, Estimates};
use nalgebra::SVector;
use plant_proc::node::Ended;
use plant_proc::{JointState, PlantNode};
use tsm_core::LawId;
use tsm_model::outcome::{Fault, SafeStopCause};
use tsm_model::scenario::Scenario;
use tsm_wire::ipc::{self, ControllerCommand, Diagnostics, LawCode, TickRecord};

/// One row of `trace.csv`: the values at `t = k·h` and the torque applied over `[t, t+h)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceRow<const N: usize> {
    /// Tick `k`.
    pub tick: u64,
    /// `t = k·h`, s.
    pub t: f64,
    /// Reference `q_r`.
    pub qr: SVector<f64, N>,
    /// Plant state.
    pub x: JointState<N>,
    /// Error `e = q − q_r`.
    pub e: SVector<f64, N>,
    /// Applied torque.
    pub u: SVector<f64, N>,
    /// Law that produced `u`.
    pub law: LawId,
    /// Sliding variable of that law.
    pub s: SVector<f64, N>,
    /// Which branch of the law acted (`None`: no law output; the plant applied a fallback).
    pub branch: Option<Branch>,
    /// Whether the torque limit clipped `u`.
    pub saturated: bool,
    /// Both laws' estimates after this tick's adaptation.
    pub estimates: Estimates,
    /// Whether `law`, `s`, `branch`, `saturated` and `estimates` come from the controller's
    /// diagnostics (false: a controller that publishes none; trace.csv leaves them empty).
    pub diagnostics: bool,
    /// What the stack measured at this tick (`supervisor run` only).
    pub run: Option<RunColumns>,
    /// What acted on the plant through an emulated `[link]` (scenarios with one).
    pub link: Option<LinkColumns<N>>,
}

/// The columns a `[link]` adds to a trace row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkColumns<const N: usize> {
    /// The torque in effect at the tick's start (the newest arrived by then; zero before the
    /// first arrival).
    pub u_applied: SVector<f64, N>,
    /// Age in ticks of the newest torque applied over the tick (`None` before the first).
    pub age: Option<u32>,
    /// Samples lost at this tick: its torque (torque path), or its state and the torque of a
    /// state that reached the controller in it (state path).
    pub lost: u32,
    /// Torques discarded at this tick because a newer one arrives no later.
    pub discarded: u32,
}

/// The columns `supervisor run` adds to a trace row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RunColumns {
    /// Fallback applied.
    pub fallback: ipc::FallbackCode,
    /// Deadline miss.
    pub miss: ipc::MissCode,
    /// The plant skipped the tick after a stall (`realtime.overrun = "skip"`; its record is
    /// flagged `RECORD_SKIPPED`, its miss is `no-torque`): trace.csv's `miss` says `skipped`.
    pub skipped: bool,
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
    /// Why (summary.json's `safety_stop` is its text).
    pub fault: Fault,
}

impl SafetyStop {
    /// The stop of a plant that ended as `ended` says (none where it has not ended, or ended
    /// normally).
    fn of_plant(ended: Option<Ended>) -> Option<Self> {
        match ended? {
            Ended::Normally => None,
            Ended::NotFinite(k) => Some(Self { tick: k + 1, fault: Fault::NonFiniteState { tick: k } }),
            Ended::SafeStop { from, reason, at } => {
                let cause = match reason {
                    ipc::RECORD_SUPERVISOR_LOST => SafeStopCause::SupervisorSilent,
                    ipc::RECORD_ENVELOPE => SafeStopCause::Envelope,
                    _ => SafeStopCause::Requested,
                };
                Some(Self { tick: at, fault: Fault::PlantSafeStop { cause, from_tick: from, at_tick: at } })
            }
        }
    }
}

/// Why the plant or the controller of a scenario cannot be built (a URDF that cannot be read,
/// say): their own message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct BuildError(pub String);

impl From<String> for BuildError {
    fn from(message: String) -> Self {
        Self(message)
    }
}

/// The result of a run.
#[derive(Debug, Clone)]
pub struct Trace<const N: usize> {
    /// Whether the rows carry [`RunColumns`] (written as extra columns).
    pub has_run_columns: bool,
    /// Tick length, s.
    pub dt: f64,
    /// One row per tick, complete up to the end or the safety stop.
    pub rows: Vec<TraceRow<N>>,
    /// Switches in order.
    pub switches: Vec<LawSwitch>,
    /// Set when the run stopped early.
    pub safety_stop: Option<SafetyStop>,
}

impl<const N: usize> Trace<N> {
    /// An empty trace with room for `ticks` rows.
    pub fn with_capacity(dt: f64, ticks: u64, has_run_columns: bool) -> Self {
        Self { has_run_columns, dt, rows: Vec::with_capacity(ticks as usize), switches: Vec::new(), safety_stop: None }
    }

    /// Appends the row of a record, noting a law switch when the law changed.
    pub fn push(&mut self, row: TraceRow<N>, first_law: LawId) {
        let prev = self.rows.last().map_or(first_law, |r| r.law);
        if row.law != prev {
            self.switches.push(LawSwitch { tick: row.tick, from: prev, to: row.law });
        }
        self.rows.push(row);
    }
}

impl<const N: usize> TraceRow<N> {
    /// The row of a plant's record (`run`: with the stack's columns; `realtime`: lateness is
    /// measured), without the law's internals: `law` is `default_law` until
    /// [`with_diagnostics`](Self::with_diagnostics) says otherwise.
    pub fn of_record(r: &TickRecord<N>, dt: f64, default_law: LawId, run: bool, realtime: bool) -> Self {
        let q = SVector::from(r.q);
        let qr = SVector::from(r.qr);
        TraceRow {
            tick: r.tick,
            t: r.tick as f64 * dt,
            qr,
            x: JointState { q, qd: SVector::from(r.qd) },
            e: q - qr,
            u: SVector::from(r.u),
            law: default_law,
            s: SVector::zeros(),
            branch: None,
            saturated: false,
            estimates: Estimates { k_hat: [0.0; 7], b_hat: [0.0; 3] },
            diagnostics: false,
            run: run.then(|| RunColumns {
                fallback: r.fallback,
                miss: r.miss,
                skipped: r.flags & ipc::RECORD_SKIPPED != 0,
                stale: r.stale,
                duplicate: r.duplicate,
                roundtrip_ns: if r.t_torque_received_ns != 0 {
                    r.t_torque_received_ns.saturating_sub(r.t_state_sent_ns)
                } else {
                    0
                },
                lateness_ns: if realtime { r.t_wake_ns.saturating_sub(r.t_ideal_ns) } else { 0 },
                compute_ns: r.compute_ns,
            }),
            link: (r.flags & ipc::RECORD_LINK != 0).then(|| LinkColumns {
                u_applied: SVector::from(r.u_applied),
                age: (r.age != ipc::AGE_NONE).then_some(r.age),
                lost: r.link_lost,
                discarded: r.link_discarded,
            }),
        }
    }
}

impl<const N: usize> TraceRow<N> {
    /// The row with the law's internals of `d`: those of the applied torque (`applied`), or,
    /// under a fallback, the last applied torque's law and estimates (no `s`, no branch).
    pub fn with_diagnostics(mut self, d: &Diagnostics<N>, applied: bool) -> Self {
        self.law = d.law.law().unwrap_or(self.law);
        self.estimates = Estimates { k_hat: d.k_hat, b_hat: d.b_hat };
        if applied {
            self.s = SVector::from(d.s);
            self.branch = branch_of(d.branch);
            self.saturated = d.saturated != 0;
        }
        self.diagnostics = true;
        self
    }
}

/// The row of a record whose state went through a state link ([`ipc::RECORD_LINK_STATE`]):
/// the law's output and internals from the diagnostics of the row's own state (`found`), as
/// without a link; when that state never reached the law (lost or discarded on the link, or
/// still in flight at the end), `u` is NaN (trace.csv: `NaN`) and the law and estimates are
/// those of the last row that had them (`last`, updated here). The same in `simulate` and in
/// the stack's join, so that lockstep gives simulate's trace.
pub fn state_linked_row<const N: usize>(
    row: TraceRow<N>,
    found: Option<&Diagnostics<N>>,
    last: &mut Option<Diagnostics<N>>,
) -> TraceRow<N> {
    let mut row = match found {
        Some(d) if d.branch != ipc::BranchCode::NONE => {
            *last = Some(*d);
            let mut row = row.with_diagnostics(d, true);
            row.u = SVector::from(d.u);
            row
        }
        _ => {
            let mut row = match last {
                Some(d) => row.with_diagnostics(d, false),
                None => row,
            };
            row.u = SVector::repeat(f64::NAN);
            row
        }
    };
    if let (Some(d), Some(l)) = (found, &mut row.link) {
        // Real time: what controller-proc's links did with this tick's state and torque.
        l.lost += d.link_lost;
        l.discarded += d.link_discarded;
    }
    row
}

/// Scheduled switches of a scenario as (tick, law), sorted by tick.
pub fn scheduled_switches(scenario: &Scenario) -> Vec<(u64, LawId)> {
    let mut v: Vec<(u64, LawId)> = scenario.switches.iter().map(|s| (scenario.switch_tick(s), s.law)).collect();
    v.sort_by_key(|(k, _)| *k);
    v
}

/// Steps the whole scenario in lockstep through the plant and controller nodes. The per-tick
/// work allocates nothing beyond the preallocated trace. Injected faults are the stack's:
/// `simulate` runs without them.
///
/// # Panics
/// When `N` is not the scenario's DOF or a URDF cannot be read (see [`try_run`]).
pub fn run<const N: usize>(scenario: &Scenario) -> Trace<N> {
    try_run(scenario).unwrap_or_else(|e| panic!("{e}"))
}

/// [`run`], or why the plant or controller cannot be built.
pub fn try_run<const N: usize>(scenario: &Scenario) -> Result<Trace<N>, BuildError> {
    let mut trace = Trace::with_capacity(scenario.dt, scenario.tick_count(), false);
    trace.safety_stop = drive::<N>(scenario, |row, sw| {
        if let Some(sw) = sw {
            trace.switches.push(sw);
        }
        trace.rows.push(row);
    })?;
    Ok(trace)
}

/// Steps the whole scenario and hands each row to `on_row`, with the law switch that takes
/// effect at it (if any), in tick order; returns why the run stopped early, if it did.
/// Allocates nothing per tick itself.
pub fn drive<const N: usize>(
    scenario: &Scenario,
    mut on_row: impl FnMut(TraceRow<N>, Option<LawSwitch>),
) -> Result<Option<SafetyStop>, BuildError> {
    let n = scenario.tick_count();
    let mut plant = PlantNode::<N>::new(scenario)?;
    let mut controller = ControllerNode::<N>::new(scenario, false, None)?;
    // Scheduled switches take the path of the stack's: commands to the controller.
    for (tick, law) in scheduled_switches(scenario) {
        controller.command(&ControllerCommand { law: LawCode::of(law), reserved: 0, at_tick: tick, id: 0 });
    }
    // The law's internals of the last applied torque (carried through fallback rows).
    let mut last_applied = Diagnostics::<N> { law: LawCode::of(scenario.law), ..Diagnostics::default() };
    let mut prev_law = scenario.law;
    let mut push = |row: TraceRow<N>| {
        let sw = (row.law != prev_law).then_some(LawSwitch { tick: row.tick, from: prev_law, to: row.law });
        prev_law = row.law;
        on_row(row, sw);
    };
    if plant.emulates_state_link() {
        return drive_state_linked(scenario, plant, controller, push);
    }
    for k in 0..n {
        let state = plant.begin(k, 0, 0, false);
        let mut diagnostics = None;
        if let Answer::Send { torque, diagnostics: d, .. } = controller.answer(&state, 0, || 0) {
            if !torque.u.iter().all(|v| v.is_finite()) {
                let mut row = TraceRow::of_record(&plant.finish(false).0, scenario.dt, scenario.law, false, false)
                    .with_diagnostics(&last_applied, false);
                row.u = SVector::from(torque.u);
                push(row);
                return Ok(Some(SafetyStop { tick: k, fault: Fault::NonFiniteTorque { tick: k } }));
            }
            plant.offer(&torque, 0);
            diagnostics = Some(d);
        }
        let (rec, ended) = plant.finish(false);
        let row = TraceRow::of_record(&rec, scenario.dt, scenario.law, false, false);
        let row = match diagnostics {
            Some(d) if rec.fallback == ipc::FallbackCode::NONE => {
                last_applied = d;
                row.with_diagnostics(&d, true)
            }
            _ => row.with_diagnostics(&last_applied, false),
        };
        push(row);
        if let Some(stop) = SafetyStop::of_plant(ended) {
            return Ok(Some(stop));
        }
    }
    Ok(None)
}

/// [`drive`] behind a state link: each tick the controller answers the states that reach it
/// in that tick; a row waits until its own state's fate is settled (answered, lost or
/// discarded), then takes the law's output of its state ([`state_linked_row`]). Rows leave in
/// tick order, as the stack's join releases them.
fn drive_state_linked<const N: usize>(
    scenario: &Scenario,
    mut plant: PlantNode<N>,
    mut controller: ControllerNode<N>,
    mut push: impl FnMut(TraceRow<N>),
) -> Result<Option<SafetyStop>, BuildError> {
    use std::collections::VecDeque;
    let link = scenario.link.as_ref().expect("a state link");
    let tail_ns = link.delay_ns() + tsm_model::scenario::us_to_ns(40.0 * link.jitter_us);
    let room = (tail_ns / ((scenario.dt * 1e9).round() as u64).max(1)) as usize + 8;
    // Rows waiting for their state's diagnostics, and the diagnostics not yet matched (both in
    // tick order).
    let mut rows: VecDeque<TraceRow<N>> = VecDeque::with_capacity(room);
    let mut answers: VecDeque<Diagnostics<N>> = VecDeque::with_capacity(room);
    let mut last: Option<Diagnostics<N>> = None;
    let mut release = |rows: &mut VecDeque<TraceRow<N>>, answers: &mut VecDeque<Diagnostics<N>>, before: u64| {
        while let Some(row) = rows.front().filter(|r| r.tick < before).copied() {
            rows.pop_front();
            while answers.front().is_some_and(|d| d.tick < row.tick) {
                answers.pop_front();
            }
            let found = answers.front().filter(|d| d.tick == row.tick).copied();
            if found.is_some() {
                answers.pop_front();
            }
            push(state_linked_row(row, found.as_ref(), &mut last));
        }
    };
    let mut non_finite = None;
    for k in 0..scenario.tick_count() {
        plant.begin(k, 0, 0, false);
        while let Some(state) = plant.next_delivery() {
            if let Answer::Send { torque, diagnostics, .. } = controller.answer(&state, 0, || 0) {
                if !torque.u.iter().all(|v| v.is_finite()) {
                    non_finite.get_or_insert(state.tick);
                }
                plant.offer(&torque, 0);
                answers.push_back(diagnostics);
            }
        }
        let (rec, ended) = plant.finish(false);
        rows.push_back(TraceRow::of_record(&rec, scenario.dt, scenario.law, false, false));
        let stop = match non_finite {
            Some(j) => Some(SafetyStop { tick: k, fault: Fault::NonFiniteTorque { tick: j } }),
            None => SafetyStop::of_plant(ended),
        };
        let last_tick = stop.is_some() || k + 1 == scenario.tick_count();
        release(&mut rows, &mut answers, if last_tick { u64::MAX } else { plant.states_settled_before() });
        if stop.is_some() {
            return Ok(stop);
        }
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plant's end reads as plant-proc itself describes it.
    #[test]
    fn a_plants_stop_reads_as_the_plant_says() {
        assert_eq!(SafetyStop::of_plant(None), None);
        assert_eq!(SafetyStop::of_plant(Some(Ended::Normally)), None);
        for reason in [ipc::RECORD_SUPERVISOR_LOST, ipc::RECORD_ENVELOPE, ipc::RECORD_SAFE_STOP] {
            let ended = Ended::SafeStop { from: 20, reason, at: 80 };
            let stop = SafetyStop::of_plant(Some(ended.clone())).unwrap();
            assert_eq!((stop.tick, Some(stop.fault.to_string())), (80, ended.describe()));
            assert_eq!(stop.fault.is_divergence(), reason == ipc::RECORD_ENVELOPE);
        }
        let ended = Ended::NotFinite(41);
        let stop = SafetyStop::of_plant(Some(ended.clone())).unwrap();
        assert_eq!((stop.tick, Some(stop.fault.to_string())), (42, ended.describe()));
    }
}
