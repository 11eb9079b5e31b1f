//! `supervisor simulate`: plant, reference and controller stepped in lockstep in one process.
//!
//! This is the fast, deterministic path that reproduces the thesis. It drives the same
//! per-tick nodes as the IPC stack, [`PlantNode`] and [`ControllerNode`], without ports or
//! clocks, so that lockstep over IPC produces the same trace byte for byte.
//!
//! The scenario's injected faults mean what they mean in lockstep: the controller node runs
//! with them, and every state is exchanged for its torque as lockstep exchanges it, in virtual
//! time ([`exchange`]): each torque goes through the plant's gate, a missing, stale or
//! non-finite one is a counted miss with the fallback (a non-finite torque from the law too),
//! and the plant waits out `realtime.lockstep_timeout_ms`, re-sending the state, where
//! lockstep waits. Per kind:
//!
//! * `nan-torque`: refused by the gate, a `non-finite` miss with the fallback;
//! * `drop-torque`: no torque; the tick times out, a `no-torque` miss with the fallback (the
//!   law stepped once on the tick's state);
//! * `stale-torque`: each torque, to the state and to each re-send of it, is stale; the tick
//!   times out as for a drop;
//! * `duplicate-torque`: the copy is counted as a duplicate at its tick;
//! * `freeze-controller`: the controller drops the states sent while it is frozen and answers
//!   the first one after (a re-send); what it never answered before the timeout is a miss;
//! * `delay-controller`: the torque arrives `delay_us` after its state; lockstep waits for it,
//!   so a delay shorter than a re-send changes nothing, a longer one makes the torque answer a
//!   superseded state (stale, then the re-sent state's answer acts), one past the timeout is
//!   a miss, its torque stale when it arrives;
//! * `stall-plant`: the plant pauses in virtual time before the tick; nothing waits on its
//!   clock, so the rows do not change (a stall of `safety.heartbeat_timeout_ms` or more, after
//!   which lockstep's controller gives the plant up, is refused);
//! * `kill-controller`, `kill-plant`, `kill-supervisor`: refused (exit 2), [`refused_fault`]:
//!   simulate runs no processes, and what follows a death (a restart, the records a dead
//!   plant leaves) is the supervisor's.
//!
//! The supervisor's reactions to the records (the consecutive-miss policy, restarts) are not
//! part of the per-tick core; simulate applies none.

mod exchange;

use controller_proc::law::Branch;
use controller_proc::node::branch_of;
use controller_proc::{ControllerNode, Estimates};
use nalgebra::SVector;
use plant_proc::node::Ended;
use plant_proc::{JointState, LoopFault, PlantError, PlantNode, TickAction};
use tsm_core::LawId;
use tsm_model::outcome::Fault;
use tsm_model::scenario::{FaultKind, Scenario};
use tsm_wire::ipc::{self, ControllerCommand, Diagnostics, LawCode, TickRecord};

use exchange::Exchange;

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
    /// `d(t_k)` of (4.4) applied over the row's step (scenarios with `[[disturbance]]`).
    pub d: Option<SVector<f64, N>>,
    /// The measured state the law saw (scenarios with a `[sensor]`).
    pub measured: Option<JointState<N>>,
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
        let fault = ended?.fault()?;
        let tick = match fault {
            LoopFault::NotFinite(k) => k + 1,
            LoopFault::SafeStop { at, .. } => at,
        };
        Some(Self { tick, fault: fault.into() })
    }
}

/// Why `simulate` cannot run a scenario: its plant or controller cannot be built (a URDF that
/// cannot be read, say), or it injects a fault simulate refuses ([`refused_fault`]).
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// The plant node refused the scenario.
    #[error(transparent)]
    Plant(#[from] PlantError),
    /// The controller node refused the scenario.
    #[error(transparent)]
    Controller(#[from] controller_proc::ControllerError),
    /// A fault simulate does not run.
    #[error(transparent)]
    Refused(#[from] RefusedFault),
}

/// A fault of the scenario that `simulate` does not run (see [`refused_fault`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RefusedFault {
    /// A fault that kills a process.
    #[error(
        "fault[{index}]: simulate cannot run a {kind} fault: it runs no processes, and what follows a death is the supervisor's; run it with `supervisor run --mode lockstep`"
    )]
    Process {
        /// Its index in `[[fault]]`.
        index: usize,
        /// Its kind, as the scenario names it.
        kind: &'static str,
    },
    /// A plant stall long enough for the controller to give the plant up.
    #[error(
        "fault[{index}]: a stall-plant of {ms} ms: simulate cannot run it: the controller gives the plant up after safety.heartbeat_timeout_ms = {limit} ms without a state, and its restart is the supervisor's; run it with `supervisor run --mode lockstep`"
    )]
    LongStall {
        /// Its index in `[[fault]]`.
        index: usize,
        /// The stall, ms.
        ms: f64,
        /// `safety.heartbeat_timeout_ms`.
        limit: f64,
    },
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
            d: None,
            measured: None,
        }
    }

    /// The row with the disturbance and measured state the plant node had at its tick.
    fn with_robustness(mut self, d: Option<&SVector<f64, N>>, measured: Option<JointState<N>>) -> Self {
        self.d = d.copied();
        self.measured = measured;
        self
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

/// Why `simulate` refuses one of `scenario`'s injected faults, if it does: the kinds that kill
/// a process (simulate runs none, and what follows a death is the supervisor's), and a plant
/// stall long enough for lockstep's controller to give the plant up
/// (`safety.heartbeat_timeout_ms`).
pub fn refused_fault(scenario: &Scenario) -> Option<RefusedFault> {
    scenario.faults.iter().enumerate().find_map(|(index, f)| {
        let kind = match f.kind {
            FaultKind::KillController => "kill-controller",
            FaultKind::KillPlant => "kill-plant",
            FaultKind::KillSupervisor => "kill-supervisor",
            FaultKind::StallPlant => {
                let (ms, limit) = (f.ms.unwrap_or(0.0), scenario.safety.heartbeat_timeout_ms);
                return (ms >= limit).then_some(RefusedFault::LongStall { index, ms, limit });
            }
            _ => return None,
        };
        Some(RefusedFault::Process { index, kind })
    })
}

/// Whether `simulate`'s rows carry the plant gate's columns (fallback, miss, stale, duplicate;
/// the timing columns 0): for a scenario with injected faults, as `supervisor run`'s do.
pub fn has_run_columns(scenario: &Scenario) -> bool {
    !scenario.faults.is_empty()
}

/// Steps the whole scenario in lockstep through the plant and controller nodes, with its
/// injected faults as lockstep runs them (see the module). The per-tick work allocates nothing
/// beyond the preallocated trace.
///
/// # Panics
/// When `N` is not the scenario's DOF, a URDF cannot be read or a fault is refused (see
/// [`try_run`]).
pub fn run<const N: usize>(scenario: &Scenario) -> Trace<N> {
    try_run(scenario).unwrap_or_else(|e| panic!("{e}"))
}

/// [`run`], or why the plant or controller cannot be built or a fault cannot be simulated.
pub fn try_run<const N: usize>(scenario: &Scenario) -> Result<Trace<N>, BuildError> {
    let mut trace = Trace::with_capacity(scenario.dt, scenario.tick_count(), has_run_columns(scenario));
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
    if let Some(why) = refused_fault(scenario) {
        return Err(why.into());
    }
    let mut plant = PlantNode::<N>::new(scenario)?;
    let mut controller = ControllerNode::<N>::new(scenario, true, None)?;
    // Scheduled switches take the path of the stack's: commands to the controller.
    for (tick, law) in scheduled_switches(scenario) {
        controller.command(&ControllerCommand { law: LawCode::of(law), reserved: 0, at_tick: tick, id: 0 });
    }
    let mut prev_law = scenario.law;
    let mut push = |row: TraceRow<N>| {
        let sw = (row.law != prev_law).then_some(LawSwitch { tick: row.tick, from: prev_law, to: row.law });
        prev_law = row.law;
        on_row(row, sw);
    };
    let mut ticks = Ticks { scenario, exchange: Exchange::new(scenario), run_columns: has_run_columns(scenario) };
    if plant.emulates_state_link() {
        return ticks.state_linked(plant, controller, push);
    }
    // The law's internals of the last applied torque (carried through fallback rows).
    let mut last_applied = Diagnostics::<N> { law: LawCode::of(scenario.law), ..Diagnostics::default() };
    for k in 0..scenario.tick_count() {
        ticks.actions(&mut plant, k)?;
        let state = plant.begin(k, 0, 0, false);
        let (d, seen) = (plant.disturbance().copied(), ticks.sensed(&state));
        let mut diagnostics = None;
        let timed_out = ticks.exchange.offer(&mut plant, &mut controller, state, |d| {
            if d.tick == k {
                diagnostics = Some(*d);
            }
        });
        let (rec, ended) = plant.finish(timed_out);
        let row = ticks.row(&rec).with_robustness(d.as_ref(), seen);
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

/// What every tick of [`drive`] shares: the scenario, lockstep's exchange in virtual time and
/// the rows' columns.
struct Ticks<'a, const N: usize> {
    scenario: &'a Scenario,
    exchange: Exchange<N>,
    run_columns: bool,
}

impl<const N: usize> Ticks<'_, N> {
    /// Carries out the injected process faults before tick `k` (a stall pauses the plant in
    /// virtual time; a kill is refused before the run).
    fn actions(&mut self, plant: &mut PlantNode<N>, k: u64) -> Result<(), BuildError> {
        loop {
            match plant.action(k) {
                TickAction::Run => return Ok(()),
                TickAction::Stall { ns } => self.exchange.pause(ns),
                TickAction::Kill => {
                    let why = refused_fault(self.scenario).expect("a kill fault is refused before the run");
                    return Err(why.into());
                }
            }
        }
    }

    /// The measured state in `state` (what the law sees), for a scenario with a `[sensor]`.
    fn sensed(&self, state: &ipc::StateSample<N>) -> Option<JointState<N>> {
        self.scenario.sensor.is_some().then(|| JointState { q: state.q.into(), qd: state.qd.into() })
    }

    /// The row of a record, without the law's internals.
    fn row(&self, rec: &TickRecord<N>) -> TraceRow<N> {
        TraceRow::of_record(rec, self.scenario.dt, self.scenario.law, self.run_columns, false)
    }

    /// [`drive`] behind a state link: each tick the controller answers the states that reach
    /// it in that tick; a row waits until its own state's fate is settled (answered, lost or
    /// discarded), then takes the law's output of its state ([`state_linked_row`]). Rows leave
    /// in tick order, as the stack's join releases them.
    fn state_linked(
        &mut self,
        mut plant: PlantNode<N>,
        mut controller: ControllerNode<N>,
        mut push: impl FnMut(TraceRow<N>),
    ) -> Result<Option<SafetyStop>, BuildError> {
        use std::collections::VecDeque;
        let scenario = self.scenario;
        let link = scenario.link.as_ref().expect("a state link");
        let tail_ns = link.delay_ns() + tsm_model::scenario::us_to_ns(40.0 * link.jitter_us);
        let room = (tail_ns / ((scenario.dt * 1e9).round() as u64).max(1)) as usize + 8;
        // Rows waiting for their state's diagnostics, and the diagnostics not yet matched
        // (both in tick order).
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
        for k in 0..scenario.tick_count() {
            self.actions(&mut plant, k)?;
            let state = plant.begin(k, 0, 0, false);
            let (d, seen) = (plant.disturbance().copied(), self.sensed(&state));
            let mut timed_out = false;
            while let Some(state) = plant.next_delivery() {
                timed_out |= self.exchange.offer(&mut plant, &mut controller, state, |d| answers.push_back(*d));
            }
            let (rec, ended) = plant.finish(timed_out);
            rows.push_back(self.row(&rec).with_robustness(d.as_ref(), seen));
            let stop = SafetyStop::of_plant(ended);
            let last_tick = stop.is_some() || k + 1 == scenario.tick_count();
            release(&mut rows, &mut answers, if last_tick { u64::MAX } else { plant.states_settled_before() });
            if stop.is_some() {
                return Ok(stop);
            }
        }
        Ok(None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plant's end is the run's fault: a safe stop at the tick the arm is at rest, a state
    /// that is not finite at the tick after the last finite one; the text is plant-proc's.
    #[test]
    fn a_plants_stop_reads_as_the_plant_says() {
        use tsm_model::outcome::SafeStopCause;
        assert_eq!(SafetyStop::of_plant(None), None);
        assert_eq!(SafetyStop::of_plant(Some(Ended::Normally)), None);
        for (reason, cause) in [
            (ipc::RECORD_SUPERVISOR_LOST, SafeStopCause::SupervisorSilent),
            (ipc::RECORD_ENVELOPE, SafeStopCause::Envelope),
            (ipc::RECORD_SAFE_STOP, SafeStopCause::Requested),
        ] {
            let ended = Ended::SafeStop { from: 20, reason, at: 80 };
            let stop = SafetyStop::of_plant(Some(ended.clone())).unwrap();
            assert_eq!((stop.tick, &stop.fault), (80, &Fault::PlantSafeStop { cause, from_tick: 20, at_tick: 80 }));
            assert_eq!(Some(stop.fault.to_string()), ended.fault().map(|f| f.to_string()));
            assert_eq!(stop.fault.is_divergence(), reason == ipc::RECORD_ENVELOPE);
        }
        let ended = Ended::NotFinite(41);
        let stop = SafetyStop::of_plant(Some(ended.clone())).unwrap();
        assert_eq!((stop.tick, &stop.fault), (42, &Fault::NonFiniteState { tick: 41 }));
        assert_eq!(Some(stop.fault.to_string()), ended.fault().map(|f| f.to_string()));
    }
}
