//! The controller's per-tick logic, free of ports and waiting: [`ControllerNode::answer`] turns
//! the state of tick `k` into the torque that answers it. `controller-proc` drives it through
//! its [`RunLoop`](crate::run_loop::RunLoop) (which adds the link queues and the repeat answer)
//! from its iceoryx2 ports; `supervisor simulate` drives it directly, so that simulate,
//! lockstep and real time run the same code.
//!
//! It holds the [`Controller`] (both laws), the law switches waiting for their tick, and the
//! faults the scenario injects into the controller.

use tsm_core::LawId;
use tsm_model::reference::ReferencePoint;
use tsm_model::scenario::{FaultKind, Scenario};
use tsm_wire::ipc::{self, BranchCode, ControllerCommand, Diagnostics, LawCode, StateSample, TorqueSample, NEXT_TICK};

use crate::controller::ControllerError;
use crate::law::Branch;
use crate::{ControlOutput, Controller};

/// The wire code of a branch.
pub fn branch_code(b: Branch) -> BranchCode {
    match b {
        Branch::FirstTick => BranchCode::FIRST_TICK,
        Branch::Otherwise => BranchCode::OTHERWISE,
        Branch::Switching => BranchCode::SWITCHING,
        Branch::BoundaryLayer => BranchCode::BOUNDARY_LAYER,
    }
}

/// The branch of a wire code (`None`: no law output, e.g. a fallback's [`BranchCode::NONE`]).
pub fn branch_of(code: BranchCode) -> Option<Branch> {
    match code {
        BranchCode::FIRST_TICK => Some(Branch::FirstTick),
        BranchCode::OTHERWISE => Some(Branch::Otherwise),
        BranchCode::SWITCHING => Some(Branch::Switching),
        BranchCode::BOUNDARY_LAYER => Some(Branch::BoundaryLayer),
        _ => None,
    }
}

/// Pending scheduled switches, kept sorted by tick in a fixed array (no allocation).
#[derive(Debug, Clone)]
struct Pending {
    items: [(u64, LawId); tsm_model::scenario::MAX_LAW_SWITCHES],
    len: usize,
}

impl Pending {
    fn new() -> Self {
        Self { items: [(0, LawId::Ch3); tsm_model::scenario::MAX_LAW_SWITCHES], len: 0 }
    }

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

/// What the controller does with one state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Answer<const N: usize> {
    /// Send `torque` (`twice`: an injected duplicate) after waiting `delay_ns` (an injected
    /// delay; 0 normally), then its `diagnostics`.
    Send {
        /// The torque, its `t_torque_sent_ns` the clock read after the law step (a torque that
        /// leaves later, after an injected delay or through the link, is stamped anew).
        torque: TorqueSample<N>,
        /// The law's internals behind it (the optional diagnostics service).
        diagnostics: Diagnostics<N>,
        /// Send it a second time.
        twice: bool,
        /// Hold it this long first, ns.
        delay_ns: u64,
    },
    /// An injected drop: the law stepped, nothing is sent.
    Drop,
    /// An injected freeze: take no state and send nothing for this long, ns.
    Freeze(u64),
    /// An injected crash: the process kills itself.
    Kill,
}

/// The controller's per-tick logic for an arm of `N` joints.
#[derive(Debug, Clone)]
pub struct ControllerNode<const N: usize> {
    controller: Controller<N>,
    pending: Pending,
    next_tick_switch: Option<LawId>,
    faults: Vec<Injected>,
    period_ns: u64,
    /// The tick the law last stepped on, and its output: another state of that tick (lockstep
    /// re-sends a state it has no torque for) gets the same output, not a second adaptation.
    stepped: Option<(u64, ControlOutput<N>)>,
}

impl<const N: usize> ControllerNode<N> {
    /// The node of `scenario`; `faults`: with the scenario's injected controller faults
    /// (controller-proc and `simulate`; a replay runs without them).
    /// `resume_after`: this node replaces a controller that answered up to that tick, so
    /// faults at or before it are not repeated.
    pub fn new(scenario: &Scenario, faults: bool, resume_after: Option<u64>) -> Result<Self, ControllerError> {
        Ok(Self {
            controller: Controller::try_from_scenario(scenario)?,
            pending: Pending::new(),
            next_tick_switch: None,
            faults: if faults { controller_faults(scenario, resume_after) } else { Vec::new() },
            period_ns: (scenario.dt * 1e9).round() as u64,
            stepped: None,
        })
    }

    /// The controller.
    pub fn controller(&self) -> &Controller<N> {
        &self.controller
    }

    /// The controller, to restore estimates or switch law before the first tick.
    pub fn controller_mut(&mut self) -> &mut Controller<N> {
        &mut self.controller
    }

    /// Queues a law switch: for a given tick, or for the next tick boundary.
    pub fn command(&mut self, c: &ControllerCommand) {
        if let Some(law) = c.law.law() {
            if c.at_tick == NEXT_TICK {
                self.next_tick_switch = Some(law);
            } else {
                self.pending.push(c.at_tick, law);
            }
        }
    }

    /// The answer to `state`, taken at `t_recv_ns`. `clock` is read once, after the law step:
    /// that time is the torque's `t_torque_sent_ns` (the caller sends it at once), and
    /// `compute_ns` is the span from `t_recv_ns` to it, so that a tick costs two clock reads on
    /// the round trip's critical path (each read there costs 0.1–0.25 µs of round trip on the
    /// 2-vCPU VM, docs/HOST_DISTURBANCES.md). `simulate` passes 0 and a clock that reads 0.
    /// Allocates nothing.
    #[inline]
    pub fn answer(&mut self, state: &StateSample<N>, t_recv_ns: u64, mut clock: impl FnMut() -> u64) -> Answer<N> {
        if let Some(law) = self.pending.due(state.tick) {
            self.controller.switch_to(law);
        }
        if let Some(law) = self.next_tick_switch.take() {
            self.controller.switch_to(law);
        }
        let k = state.tick;
        let (mut drop_it, mut nan, mut stale, mut duplicate, mut delay_ns) = (false, false, false, false, 0);
        for f in self.faults.iter_mut().filter(|f| !f.done && f.from <= k && k < f.to) {
            match f.kind {
                FaultKind::KillController => return Answer::Kill,
                FaultKind::FreezeController => {
                    f.done = true;
                    return Answer::Freeze((f.to - f.from) * self.period_ns.max(1_000_000));
                }
                FaultKind::DropTorque => drop_it = true,
                FaultKind::NanTorque => nan = true,
                FaultKind::StaleTorque => stale = true,
                FaultKind::DuplicateTorque => duplicate = true,
                FaultKind::DelayController => delay_ns = f.delay_ns,
                _ => {}
            }
        }
        let out = match self.stepped {
            Some((tick, out)) if tick == k => out,
            _ => {
                let reference = ReferencePoint {
                    qr: state.qr.into(),
                    qdr: state.qdr.into(),
                    qddr: state.qddr.into(),
                    r: state.r.into(),
                };
                let out = self.controller.step(k, &state.q.into(), &state.qd.into(), &reference);
                self.stepped = Some((k, out));
                out
            }
        };
        let t_done = clock();
        let compute_ns = t_done.saturating_sub(t_recv_ns);
        if drop_it {
            return Answer::Drop;
        }
        let est = self.controller.estimates();
        let tick = if stale { state.tick.wrapping_sub(1) } else { state.tick };
        let torque = TorqueSample {
            tick,
            state_seq: state.seq,
            u: if nan { [f64::NAN; N] } else { out.u.into() },
            t_state_received_ns: t_recv_ns,
            t_torque_sent_ns: t_done,
            compute_ns,
            flags: 0,
            reserved: 0,
        };
        let diagnostics = Diagnostics {
            tick,
            state_seq: state.seq,
            s: out.s.into(),
            k_hat: est.k_hat,
            b_hat: est.b_hat,
            law: LawCode::of(out.law),
            branch: branch_code(out.branch),
            saturated: u32::from(out.saturated),
            link_lost: 0,
            link_discarded: 0,
            reserved: 0,
            u: torque.u,
        };
        Answer::Send { torque, diagnostics, twice: duplicate, delay_ns }
    }

    /// Whether `state` is the plant's last.
    pub fn is_last(state: &StateSample<N>) -> bool {
        state.flags & ipc::STATE_LAST != 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A repeat of a state the law answered (lockstep re-sends a state it got no torque for,
    /// e.g. under an injected drop) is answered again without a second adaptation step.
    #[test]
    fn a_repeated_state_is_not_stepped_twice() {
        let s = Scenario {
            faults: vec![tsm_model::scenario::FaultSpec {
                kind: FaultKind::DropTorque,
                t: None,
                tick: Some(1),
                ticks: Some(1),
                delay_us: None,
                ms: None,
            }],
            ..Scenario::default()
        };
        let mut node = ControllerNode::<2>::new(&s, true, None).unwrap();
        let state = |tick, seq| StateSample::<2> { tick, seq, q: [0.3, 1.9], ..StateSample::default() };
        assert!(matches!(node.answer(&state(0, 1), 0, || 0), Answer::Send { .. }));
        assert_eq!(node.answer(&state(1, 2), 0, || 0), Answer::Drop);
        let once = node.controller().estimates();
        assert_eq!(node.answer(&state(1, 3), 0, || 0), Answer::Drop, "the drop spans the tick");
        assert_eq!(node.controller().estimates(), once, "no second step for tick 1");
        let Answer::Send { torque, .. } = node.answer(&state(2, 4), 0, || 0) else { panic!("tick 2 is answered") };
        assert_eq!((torque.tick, torque.state_seq), (2, 4));
        assert_ne!(node.controller().estimates(), once, "tick 2 steps");
    }

    #[test]
    fn pending_switches_fire_in_tick_order() {
        let mut p = Pending::new();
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
