//! The controller's run, round by round, free of ports and waiting. [`RunLoop`] takes in the
//! received states, picks the state to answer (the newest, or the newest due behind a state
//! link), answers a repeated state with the same torque ([`RepeatAnswer`]), steps the
//! [`ControllerNode`] and routes its torque (out at once, or into the torque queue of the
//! [`LinkQueues`]), and says when the loop may nap, when a heartbeat is due and when the run is
//! over. `controller-proc` drives it from its ports, in lockstep and in real time alike (in
//! lockstep it has no link queues and never naps); `supervisor simulate` drives the
//! [`ControllerNode`] directly.
//!
//! Every method takes the time as an argument or reads it from a `clock` closure only where
//! the answer needs it, so that the loop reads the clock no more often than it must. Nothing
//! here allocates, locks or logs after [`RunLoop::new`].

use tsm_runtime::alloc_count;
use tsm_runtime::child::LoopCounts;
use tsm_wire::ipc::{self, ControllerCommand, Diagnostics, Heartbeat, StateSample, TorqueSample};

use crate::link_queues::{Intake, LinkQueues, PLANT_END};
use crate::node::{Answer, ControllerNode};

/// How a run ended as it should.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum End {
    /// A stop signal.
    Stopped,
    /// The plant sent its end.
    PlantFinished,
    /// The plant's last tick was answered.
    LastTick,
}

impl End {
    /// The lifecycle message's detail.
    pub fn reason(self) -> &'static str {
        match self {
            End::Stopped => "stopped by signal",
            End::PlantFinished => "plant finished",
            End::LastTick => "last tick answered",
        }
    }
}

/// No state came from the plant in time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum NoState {
    /// None for longer than the idle timeout after the last one.
    #[error("no state from the plant (plant dead?)")]
    Silent,
    /// None before the start timeout.
    #[error("no state from the plant before the start timeout")]
    NeverStarted,
}

/// The answer to a repeat of the state just answered (lockstep: the plant sends a state again
/// after 100 ms without a torque, e.g. when the answer is still crossing a slow link): the same
/// torque again, addressed to the repeat. Stepping the law again would advance its adaptation
/// twice and lose the run's determinism.
#[derive(Debug, Clone, Copy, Default)]
pub struct RepeatAnswer<const N: usize> {
    last: Option<TorqueSample<N>>,
}

impl<const N: usize> RepeatAnswer<N> {
    /// Remembers `torque`, just sent, as the answer to a repeat of its tick (the torque's tick:
    /// an injected stale torque is remembered under the tick before).
    pub fn remember(&mut self, torque: TorqueSample<N>) {
        self.last = Some(torque);
    }

    /// The torque that answers `state` if it repeats the tick last remembered: the same torque,
    /// with the repeat's `state_seq`, received at the first `clock` read, sent at the second.
    /// `None` (and no clock read) for any other tick.
    pub fn answer(&self, state: &StateSample<N>, mut clock: impl FnMut() -> u64) -> Option<TorqueSample<N>> {
        let prev = self.last.filter(|p| p.tick == state.tick)?;
        let t_recv = clock();
        Some(TorqueSample { state_seq: state.seq, t_state_received_ns: t_recv, t_torque_sent_ns: clock(), ..prev })
    }
}

/// What the loop does next with the states it took in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Next<const N: usize> {
    /// No state to answer: poll again.
    Idle,
    /// The run is over.
    Over(Result<End, NoState>),
    /// Send this torque again (a [`RepeatAnswer`]); nothing else this round.
    Repeat(TorqueSample<N>),
    /// Read the commands, then [`RunLoop::answer`] this state.
    Answer(StateSample<N>),
}

/// Where the torque of an [`Answer::Send`] goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Route<const N: usize> {
    /// Send `torque` now (`twice`: a second copy after it), then `diagnostics`.
    Now {
        /// The torque.
        torque: TorqueSample<N>,
        /// Send it a second time.
        twice: bool,
        /// Its diagnostics.
        diagnostics: Diagnostics<N>,
    },
    /// The torque queue holds it: send what is due now, then `diagnostics` (they say what the
    /// link did).
    Held {
        /// Its diagnostics.
        diagnostics: Diagnostics<N>,
    },
}

/// The loop's timing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timing {
    /// The tick, ns.
    pub period_ns: u64,
    /// Nap until this long before the next tick's ideal time, ns (`None`: no nap to the tick,
    /// as in lockstep or with `spin`).
    pub nap_margin_ns: Option<u64>,
    /// Nap until the next arrival in a link queue (not with `spin`).
    pub nap_to_arrivals: bool,
    /// The run is over when no state came for this long after the last one, ns.
    pub idle_ns: u64,
    /// The run is over when no state came by this time, ns.
    pub start_deadline_ns: u64,
}

/// The controller's run without its ports: the [`ControllerNode`], the [`LinkQueues`], the
/// [`RepeatAnswer`], the timing, and what the loop counted.
#[derive(Debug, Clone)]
pub struct RunLoop<const N: usize> {
    node: ControllerNode<N>,
    links: LinkQueues<N>,
    repeat: RepeatAnswer<N>,
    timing: Timing,
    /// A state that bypassed the state queue this round, the newest.
    direct: Option<StateSample<N>>,
    last_state_at: Option<u64>,
    next_ideal: Option<u64>,
    last_ideal: u64,
    answered: u64,
    hb: Heartbeat,
    next_hb: u64,
    /// The allocation count after the second answer (the steady state's start).
    steady_from: Option<u64>,
    hb_sends_steady: u64,
}

impl<const N: usize> RunLoop<N> {
    /// The loop of `node` behind `links` (in lockstep, [`LinkQueues::none`]).
    pub fn new(node: ControllerNode<N>, links: LinkQueues<N>, timing: Timing) -> Self {
        Self {
            node,
            links,
            repeat: RepeatAnswer::default(),
            timing,
            direct: None,
            last_state_at: None,
            next_ideal: None,
            last_ideal: 0,
            answered: 0,
            hb: Heartbeat {
                seq: 0,
                t_sent_ns: 0,
                last_tick: u64::MAX,
                answered: 0,
                pid: std::process::id(),
                role: ipc::Role::CONTROLLER,
            },
            next_hb: 0,
            steady_from: None,
            hb_sends_steady: 0,
        }
    }

    /// The heartbeat to send at `now_ns`, if one is due (every
    /// [`HEARTBEAT_PERIOD_MS`](ipc::HEARTBEAT_PERIOD_MS)).
    pub fn heartbeat(&mut self, now_ns: u64) -> Option<Heartbeat> {
        if now_ns < self.next_hb {
            return None;
        }
        self.next_hb = now_ns + ipc::HEARTBEAT_PERIOD_MS * 1_000_000;
        let hb = Heartbeat { t_sent_ns: now_ns, answered: self.answered, ..self.hb };
        self.hb.seq += 1;
        if self.steady_from.is_some() {
            self.hb_sends_steady += 1;
        }
        Some(hb)
    }

    /// When the loop may nap until: shortly before the next tick is due, or the next arrival in
    /// a link queue, whichever comes first (`None`: do not nap).
    pub fn nap_until(&self) -> Option<u64> {
        match (self.next_ideal, self.links.next_arrival()) {
            (Some(t), Some(d)) => Some(t.min(d)),
            (t, d) => t.or(d.filter(|_| self.timing.nap_to_arrivals)),
        }
    }

    /// The next torque the torque queue releases by `now_ns` (call until `None`).
    pub fn pop_due_torque(&mut self, now_ns: u64) -> Option<TorqueSample<N>> {
        self.links.pop_due_torque(now_ns)
    }

    /// Takes in a received state (`clock` is read when it enters the state queue): the
    /// diagnostics to send at once when the state link lost it.
    pub fn receive(&mut self, st: StateSample<N>, mut clock: impl FnMut() -> u64) -> Option<Diagnostics<N>> {
        let now = if self.links.delays_state(&st) { clock() } else { 0 };
        match self.links.intake(st, now) {
            Intake::Direct(st) => {
                self.direct = Some(st);
                None
            }
            Intake::Held => {
                self.last_state_at = Some(now);
                None
            }
            Intake::Lost(d) => {
                self.last_state_at = Some(now);
                Some(d)
            }
        }
    }

    /// What to do with the states taken in since the last call: the state to answer (the
    /// newest, older ones are stale: the plant would refuse their torque), a repeat, the end
    /// of the run, or nothing yet.
    pub fn next(&mut self, mut clock: impl FnMut() -> u64) -> Next<N> {
        let direct = self.direct.take();
        let Some(state) = self.links.due_state(direct, &mut clock) else {
            let now = clock();
            return match self.last_state_at {
                Some(t) if now.saturating_sub(t) > self.timing.idle_ns => Next::Over(Err(NoState::Silent)),
                None if now > self.timing.start_deadline_ns => Next::Over(Err(NoState::NeverStarted)),
                _ => Next::Idle,
            };
        };
        if state.tick == PLANT_END {
            return Next::Over(Ok(End::PlantFinished));
        }
        match self.repeat.answer(&state, clock) {
            Some(again) => {
                self.last_state_at = Some(again.t_state_received_ns);
                Next::Repeat(again)
            }
            None => Next::Answer(state),
        }
    }

    /// A command for the node: a law switch.
    pub fn command(&mut self, c: &ControllerCommand) {
        self.node.command(c);
    }

    /// The node's answer to `state`, received at the first `clock` read (see
    /// [`ControllerNode::answer`]: one more read after the law step).
    #[inline]
    pub fn answer(&mut self, state: &StateSample<N>, mut clock: impl FnMut() -> u64) -> Answer<N> {
        let t_recv = clock();
        self.last_state_at = Some(t_recv);
        self.node.answer(state, t_recv, clock)
    }

    /// An injected freeze ended at `now_ns` (the states that came during it were dropped).
    pub fn thawed(&mut self, now_ns: u64) {
        self.last_state_at = Some(now_ns);
    }

    /// Where the torque of an [`Answer::Send`] goes, once its injected delay (`delay_ns`) is
    /// over: into the torque queue at a `clock` read, or out now (stamped at a `clock` read
    /// after a delay; remembered for a repeat). The diagnostics count the states the state
    /// queue discarded since the last answer and what the torque queue did.
    pub fn route(
        &mut self,
        torque: TorqueSample<N>,
        mut diagnostics: Diagnostics<N>,
        twice: bool,
        delay_ns: u64,
        mut clock: impl FnMut() -> u64,
    ) -> Route<N> {
        self.links.count_states_discarded(&mut diagnostics);
        if self.links.holds_torques() {
            self.links.hold_torque(torque, 1 + u32::from(twice), clock(), &mut diagnostics);
            return Route::Held { diagnostics };
        }
        let torque = if delay_ns > 0 { TorqueSample { t_torque_sent_ns: clock(), ..torque } } else { torque };
        self.repeat.remember(torque);
        Route::Now { torque, twice, diagnostics }
    }

    /// `state` was answered (sent or dropped): counts it, sets the next nap, and says whether
    /// that was the plant's last tick.
    pub fn answered(&mut self, state: &StateSample<N>) -> Option<End> {
        self.answered += 1;
        self.hb.last_tick = state.tick;
        if self.answered == 2 {
            self.steady_from = Some(alloc_count::allocations());
        }
        if let Some(margin) = self.timing.nap_margin_ns {
            self.next_ideal = Some((state.t_ideal_ns + self.timing.period_ns).saturating_sub(margin));
        }
        self.last_ideal = state.t_ideal_ns;
        ControllerNode::is_last(state).then_some(End::LastTick)
    }

    /// After the run: the next torque arrival by the end of the last answered tick (the plant
    /// waits for torques until that tick's deadline).
    pub fn drain_arrival(&self) -> Option<u64> {
        self.links.next_torque_before(self.last_ideal + self.timing.period_ns)
    }

    /// States answered.
    pub fn answered_count(&self) -> u64 {
        self.answered
    }

    /// Writes the loop's counts into `counts`: the ticks answered, and the steady state's
    /// iceoryx2 sends (a torque and its diagnostics per answer after the second, and the
    /// heartbeats; iceoryx2 allocates once per send) and heap allocations.
    pub fn count(&self, counts: &mut LoopCounts) {
        counts.ticks = self.answered;
        counts.iceoryx2_sends = 2 * self.answered.saturating_sub(2) + self.hb_sends_steady;
        counts.steady_state_allocations = self.steady_from.map_or(0, |a| alloc_count::allocations() - a);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tsm_model::scenario::{LinkConfig, LinkPath, Scenario};

    const MS: u64 = 1_000_000;

    /// A state away from the reference, so that a law step adapts the estimates.
    fn state(tick: u64, seq: u64) -> StateSample<2> {
        StateSample { tick, seq, t_ideal_ns: tick * MS, q: [0.2, 2.0], qd: [0.1, -0.3], ..StateSample::default() }
    }

    fn timing() -> Timing {
        Timing {
            period_ns: MS,
            nap_margin_ns: None,
            nap_to_arrivals: false,
            idle_ns: 10 * MS,
            start_deadline_ns: 50 * MS,
        }
    }

    fn run_loop(links: LinkQueues<2>) -> RunLoop<2> {
        let node = ControllerNode::<2>::new(&Scenario::default(), true, None).unwrap();
        RunLoop::new(node, links, timing())
    }

    /// A clock that reads 1, 2, 3, … µs.
    fn ticking() -> impl FnMut() -> u64 {
        let mut t = 0;
        move || {
            t += 1_000;
            t
        }
    }

    /// Answers `st` as the process does without injected faults: the torque sent at once.
    fn answer_now(l: &mut RunLoop<2>, st: &StateSample<2>, clock: &mut impl FnMut() -> u64) -> TorqueSample<2> {
        let Answer::Send { torque, diagnostics, twice, delay_ns } = l.answer(st, &mut *clock) else {
            panic!("no torque")
        };
        let Route::Now { torque: sent, .. } = l.route(torque, diagnostics, twice, delay_ns, &mut *clock) else {
            panic!("held")
        };
        assert_eq!(sent, torque);
        l.answered(st);
        sent
    }

    #[test]
    fn a_repeat_answer_is_the_same_torque_for_the_same_tick_only() {
        let mut r = RepeatAnswer::<2>::default();
        let reads = std::cell::Cell::new(0);
        let mut clock = || {
            reads.set(reads.get() + 1);
            reads.get() * 10
        };
        assert_eq!(r.answer(&state(3, 7), &mut clock), None, "nothing answered yet");
        let t = TorqueSample { tick: 3, state_seq: 7, u: [1.5, -2.0], compute_ns: 42, ..TorqueSample::default() };
        r.remember(t);
        assert_eq!(r.answer(&state(4, 8), &mut clock), None, "another tick");
        assert_eq!(reads.get(), 0, "no clock read without a repeat");
        let again = r.answer(&state(3, 9), &mut clock).expect("a repeat");
        assert_eq!(again, TorqueSample { state_seq: 9, t_state_received_ns: 10, t_torque_sent_ns: 20, ..t });
    }

    #[test]
    fn a_repeated_state_gets_the_same_torque_without_a_second_law_step() {
        let mut l = run_loop(LinkQueues::none());
        let mut clock = ticking();
        let mut sent = [TorqueSample::default(); 2];
        for k in 0..2 {
            assert_eq!(l.receive(state(k, k), &mut clock), None);
            let Next::Answer(st) = l.next(&mut clock) else { panic!("no state to answer") };
            sent[k as usize] = answer_now(&mut l, &st, &mut clock);
        }
        let estimates = l.node.controller().estimates();
        // Tick 1 again, as the lockstep plant re-sends it.
        l.receive(state(1, 5), &mut clock);
        let Next::Repeat(again) = l.next(&mut clock) else { panic!("not answered as a repeat") };
        assert_eq!(again.u, sent[1].u);
        assert_eq!((again.tick, again.state_seq), (1, 5));
        assert!(again.t_torque_sent_ns > again.t_state_received_ns);
        assert_eq!(l.node.controller().estimates(), estimates, "the law did not step again");
        assert_eq!(l.answered_count(), 2);
        // The next tick is answered by the law.
        l.receive(state(2, 6), &mut clock);
        assert!(matches!(l.next(&mut clock), Next::Answer(st) if st.tick == 2));
    }

    #[test]
    fn the_newest_state_is_answered() {
        let mut l = run_loop(LinkQueues::none());
        let mut clock = ticking();
        for k in 0..3 {
            l.receive(state(k, k), &mut clock);
        }
        assert!(matches!(l.next(&mut clock), Next::Answer(st) if st.tick == 2));
        assert_eq!(l.next(&mut clock), Next::Idle);
    }

    #[test]
    fn a_torque_behind_the_link_is_held_and_not_answered_again() {
        let cfg = LinkConfig { delay_us: 3_000.0, path: LinkPath::Torque, ..LinkConfig::default() };
        let mut l = run_loop(LinkQueues::new(Some(&cfg), MS));
        let mut clock = || 10 * MS;
        l.receive(state(0, 0), &mut clock);
        let Next::Answer(st) = l.next(&mut clock) else { panic!("no state to answer") };
        let Answer::Send { torque, diagnostics, twice, delay_ns } = l.answer(&st, &mut clock) else { panic!() };
        assert!(matches!(l.route(torque, diagnostics, twice, delay_ns, &mut clock), Route::Held { .. }));
        assert_eq!(l.answered(&st), None);
        assert_eq!(l.pop_due_torque(13 * MS - 1), None);
        assert_eq!(l.nap_until(), None, "no nap to arrivals with spin");
        assert_eq!(l.drain_arrival(), None, "due after the end of tick 0");
        let t = l.pop_due_torque(13 * MS).expect("due at 13 ms");
        assert_eq!((t.tick, t.t_torque_sent_ns, t.u), (0, 10 * MS, torque.u));
        // The plant sends tick 0 again: the held torque is not remembered for a repeat.
        l.receive(state(0, 1), &mut clock);
        assert!(matches!(l.next(&mut clock), Next::Answer(_)));
    }

    #[test]
    fn the_run_ends_on_the_plant_end_its_last_tick_or_silence() {
        let mut l = run_loop(LinkQueues::none());
        let mut now = 0;
        assert_eq!(l.next(|| now), Next::Idle);
        now = 50 * MS + 1;
        assert_eq!(l.next(|| now), Next::Over(Err(NoState::NeverStarted)));
        l.receive(state(0, 0), || now);
        let Next::Answer(st) = l.next(|| now) else { panic!() };
        l.answer(&st, || now);
        assert_eq!(l.answered(&st), None);
        now += 10 * MS;
        assert_eq!(l.next(|| now), Next::Idle, "exactly the idle timeout");
        now += 1;
        assert_eq!(l.next(|| now), Next::Over(Err(NoState::Silent)));
        let last = StateSample { flags: ipc::STATE_LAST, ..state(1, 1) };
        assert_eq!(l.answered(&last), Some(End::LastTick));
        l.receive(StateSample { tick: PLANT_END, ..StateSample::default() }, || now);
        assert_eq!(l.next(|| now), Next::Over(Ok(End::PlantFinished)));
    }

    #[test]
    fn the_loop_naps_to_the_next_tick_or_arrival() {
        let cfg = LinkConfig { delay_us: 500.0, path: LinkPath::State, ..LinkConfig::default() };
        let node = ControllerNode::<2>::new(&Scenario::default(), true, None).unwrap();
        let t = Timing { nap_margin_ns: Some(100_000), nap_to_arrivals: true, ..timing() };
        let mut l = RunLoop::new(node, LinkQueues::new(Some(&cfg), MS), t);
        assert_eq!(l.nap_until(), None);
        l.answered(&state(4, 4));
        assert_eq!(l.nap_until(), Some(5 * MS - 100_000));
        l.receive(StateSample { t_sent_ns: 4 * MS, ..state(5, 5) }, || 4 * MS);
        assert_eq!(l.nap_until(), Some(4 * MS + 500_000), "the state is due first");
    }

    #[test]
    fn a_heartbeat_is_due_once_a_period() {
        let mut l = run_loop(LinkQueues::none());
        let p = ipc::HEARTBEAT_PERIOD_MS * MS;
        let hb = l.heartbeat(5).expect("the first at once");
        assert_eq!((hb.seq, hb.t_sent_ns, hb.last_tick, hb.answered), (0, 5, u64::MAX, 0));
        assert_eq!(l.heartbeat(p + 4), None);
        l.answered(&state(7, 7));
        let hb = l.heartbeat(p + 5).expect("one period later");
        assert_eq!((hb.seq, hb.last_tick, hb.answered), (1, 7, 1));
    }
}
