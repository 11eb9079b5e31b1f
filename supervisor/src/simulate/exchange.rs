//! Lockstep's exchange of a state for its torque, in virtual time: what plant-proc and
//! controller-proc do with each state under `supervisor run --mode lockstep`, with every
//! compute and transport time 0, so that `simulate` gives lockstep's rows also where the
//! controller misbehaves (the injected faults).
//!
//! The plant (plant-proc's `await_torque`) sends the state at `t` and waits for the tick to
//! settle in its [`PlantNode`], re-sending the state every [`LOCKSTEP_RESEND_NS`] (a new
//! sequence number each time), until `t + realtime.lockstep_timeout_ms`, when the tick times
//! out. The controller (controller-proc's loop) takes the newest state sent when it is free; a
//! repeat of the state whose torque it sent last gets that torque again, addressed to the
//! repeat; any other state goes to its [`ControllerNode`], whose answer it carries out: the
//! torque (twice: a duplicate) after the delay, nothing (a drop), or a freeze, after which it
//! drops the states that came in meanwhile. The controller can be busy past the end of a tick
//! (a delay or a freeze longer than the timeout); its torques then arrive in a later tick.
//!
//! Ties: at one instant the controller acts before the plant (its answer at that instant
//! arrives at it), the plant takes every torque that has arrived before it looks at its
//! deadline, and its re-send comes after both (plant-proc re-sends once more than
//! `LOCKSTEP_RESEND_NS` has passed). A state sent at the instant the controller wakes from a
//! freeze is kept.

use std::collections::VecDeque;

use controller_proc::{Answer, ControllerNode};
use plant_proc::node::LOCKSTEP_RESEND_NS;
use plant_proc::PlantNode;
use tsm_model::scenario::Scenario;
use tsm_wire::ipc::{Diagnostics, StateSample, TorqueSample};

/// The exchange's clock and what is in flight between the two sides.
#[derive(Debug)]
pub(super) struct Exchange<const N: usize> {
    timeout_ns: u64,
    /// The plant's clock: when its next state goes out, ns.
    now: u64,
    /// When the controller can take its next state, ns (`u64::MAX`: never again).
    free_at: u64,
    /// States sent before this are dropped by a controller waking from a freeze, ns.
    frozen_until: u64,
    /// The newest state the controller has not taken, and when it was sent.
    untaken: Option<(u64, StateSample<N>)>,
    /// Torques on their way to the plant, with their arrival times, in arrival order.
    in_flight: VecDeque<(u64, TorqueSample<N>)>,
    /// The torque the controller sent last, as its process keeps it for a repeated state.
    last_torque: Option<TorqueSample<N>>,
}

impl<const N: usize> Exchange<N> {
    /// The exchange of `scenario` (its `realtime.lockstep_timeout_ms`), at time 0.
    pub(super) fn new(scenario: &Scenario) -> Self {
        Self {
            timeout_ns: (scenario.realtime.lockstep_timeout_ms * 1e6) as u64,
            now: 0,
            free_at: 0,
            frozen_until: 0,
            untaken: None,
            // A torque (and its duplicate) and the re-send of a repeat: never more in flight.
            in_flight: VecDeque::with_capacity(8),
            last_torque: None,
        }
    }

    /// The plant is held up for `ns` before its next state (an injected stall).
    pub(super) fn pause(&mut self, ns: u64) {
        self.now += ns;
    }

    /// The plant sends `state` at `t`: the controller takes it when free, unless it is frozen.
    fn send(&mut self, t: u64, state: StateSample<N>) {
        if t >= self.frozen_until {
            self.untaken = Some((t, state));
        }
    }

    /// The plant offers `state` and waits as lockstep does, until `plant` settles the tick or
    /// the lockstep timeout passes (returns whether it timed out). `on_answer` gets the
    /// diagnostics of every torque the controller computes, in order.
    pub(super) fn offer(
        &mut self,
        plant: &mut PlantNode<N>,
        controller: &mut ControllerNode<N>,
        state: StateSample<N>,
        mut on_answer: impl FnMut(&Diagnostics<N>),
    ) -> bool {
        let start = self.now;
        let deadline = start + self.timeout_ns;
        self.send(start, state);
        // The plant's first look at its torques, right after the send, then its re-sends.
        let mut first_look = Some(start);
        let mut resends: u64 = 1;
        loop {
            let resend = (resends * LOCKSTEP_RESEND_NS < self.timeout_ns).then(|| start + resends * LOCKSTEP_RESEND_NS);
            // A torque that came while the plant was held up is taken at its first look.
            let arrival = self.in_flight.front().map(|&(a, _)| a.max(start));
            let plant_at =
                [first_look, arrival, resend, Some(deadline)].into_iter().flatten().min().unwrap_or(deadline);
            if let Some(c) = self.untaken.map(|(sent, _)| sent.max(self.free_at)).filter(|&c| c <= plant_at) {
                self.controller_takes(c, controller, &mut on_answer);
                continue;
            }
            first_look = None;
            while self.in_flight.front().is_some_and(|&(a, _)| a <= plant_at) {
                if let Some((_, t)) = self.in_flight.pop_front() {
                    plant.offer(&t, 0);
                }
            }
            if plant.settled() {
                self.now = plant_at;
                return false;
            }
            if plant_at == deadline {
                self.now = deadline;
                return true;
            }
            if resend == Some(plant_at) {
                resends += 1;
                let repeat = plant.repeat_state(0);
                self.send(plant_at, repeat);
            }
        }
    }

    /// The controller, free at `c`, takes the newest state sent and answers it as
    /// controller-proc does.
    fn controller_takes(
        &mut self,
        c: u64,
        controller: &mut ControllerNode<N>,
        on_answer: &mut impl FnMut(&Diagnostics<N>),
    ) {
        let Some((_, state)) = self.untaken.take() else { return };
        self.free_at = c;
        if let Some(prev) = self.last_torque.filter(|p| p.tick == state.tick) {
            // A repeat of the state just answered: the same torque, addressed to the repeat.
            self.in_flight.push_back((c, TorqueSample { state_seq: state.seq, ..prev }));
            return;
        }
        match controller.answer(&state, 0, || 0) {
            Answer::Send { torque, diagnostics, twice, delay_ns } => {
                let at = c + delay_ns;
                for _ in 0..1 + u32::from(twice) {
                    self.in_flight.push_back((at, torque));
                }
                self.last_torque = Some(torque);
                self.free_at = at;
                on_answer(&diagnostics);
            }
            Answer::Drop => {}
            Answer::Freeze(ns) => {
                self.free_at = c + ns;
                self.frozen_until = c + ns;
            }
            // A killed controller answers nothing more (simulate refuses `kill-controller`,
            // whose restart is the supervisor's).
            Answer::Kill => self.free_at = u64::MAX,
        }
    }
}
