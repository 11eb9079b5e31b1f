//! The emulated `[link]` on the controller's side, in real time: the torques it holds until
//! they are due, the states it holds until they are due, and what either queue lost or
//! discarded, said on the diagnostics. In simulate and lockstep the plant emulates the link in
//! virtual time, and [`LinkQueues::none`] holds nothing.
//!
//! Torque path (`path = "torque" | "both"`): each torque is held until its send time plus the
//! link's delay and jitter draw (or lost by the loss draw), in a [`Link`] queue preallocated for
//! the longest delay the configuration allows; its diagnostics say what the link did
//! (`link_lost`, `link_discarded`).
//!
//! State path (`path = "state" | "both"`): each received state is held until the plant's send
//! time plus the delay and a draw (or lost); the newest due state is answered and the older due
//! ones are discarded, counted on that answer's diagnostics. A state the link lost gets
//! diagnostics of its own (`branch` none, `link_lost` 1), so that its row says so.
//!
//! Nothing here allocates after [`LinkQueues::new`].

use tsm_model::link::{Link, Sent};
use tsm_model::scenario::LinkConfig;
use tsm_wire::ipc::{self, Diagnostics, StateSample, TorqueSample};

/// The tick of the plant's end-of-run sample; it never waits in the state queue.
pub const PLANT_END: u64 = u64::MAX;

/// What became of a received state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Intake<const N: usize> {
    /// Not behind a state link (there is none, or it is the plant's end): a candidate for the
    /// answer now.
    Direct(StateSample<N>),
    /// Held by the state link until it is due.
    Held,
    /// Lost by the state link: these diagnostics say so.
    Lost(Diagnostics<N>),
}

/// The controller's link queues: torques out, states in, each present when `[link]` routes
/// that path through the link.
#[derive(Debug, Clone)]
pub struct LinkQueues<const N: usize> {
    torques: Option<Link<TorqueSample<N>>>,
    states: Option<Link<StateSample<N>>>,
    /// States the state queue discarded since the last answer.
    states_discarded: u32,
}

impl<const N: usize> LinkQueues<N> {
    /// No queues: every torque goes out at once and every state is answered as it comes.
    pub fn none() -> Self {
        Self { torques: None, states: None, states_discarded: 0 }
    }

    /// The queues of `link` (`None`: no `[link]`) for a loop of period `period_ns`.
    pub fn new(link: Option<&LinkConfig>, period_ns: u64) -> Self {
        Self {
            torques: link.filter(|c| c.path.torques()).map(|c| Link::new(c, period_ns)),
            states: link.filter(|c| c.path.states()).map(|c| Link::new(&c.for_states(), period_ns)),
            states_discarded: 0,
        }
    }

    /// Whether torques wait in a queue.
    pub fn holds_torques(&self) -> bool {
        self.torques.is_some()
    }

    /// Whether `st` goes into the state queue.
    pub fn delays_state(&self, st: &StateSample<N>) -> bool {
        self.states.is_some() && st.tick != PLANT_END
    }

    /// The next arrival in either queue.
    pub fn next_arrival(&self) -> Option<u64> {
        let torque = self.torques.as_ref().and_then(|l| l.next_arrival_before(u64::MAX));
        let state = self.states.as_ref().and_then(|l| l.next_arrival_before(u64::MAX));
        match (torque, state) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// The next torque arrival before `t_end_ns`.
    pub fn next_torque_before(&self, t_end_ns: u64) -> Option<u64> {
        self.torques.as_ref().and_then(|l| l.next_arrival_before(t_end_ns))
    }

    /// Takes the next torque due by `now_ns`, in the order they arrive (the plant keeps the
    /// newest and counts the ones it supersedes). Call until `None` to release all of them.
    pub fn pop_due_torque(&mut self, now_ns: u64) -> Option<TorqueSample<N>> {
        let l = self.torques.as_mut()?;
        let a = l.next_arrival_before(now_ns + 1)?;
        l.deliver(a);
        l.current().map(|(_, t)| *t)
    }

    /// Puts `copies` of `torque` into the torque queue at `now_ns` (their `t_torque_sent_ns`),
    /// and writes what the link did into `diagnostics`: `link_lost` 1 when a copy was lost, and
    /// the torques it discarded added to `link_discarded`. Without a torque queue, nothing.
    pub fn hold_torque(&mut self, torque: TorqueSample<N>, copies: u32, now_ns: u64, diagnostics: &mut Diagnostics<N>) {
        let Some(l) = self.torques.as_mut() else { return };
        for _ in 0..copies {
            match l.send(torque.tick, now_ns, TorqueSample { t_torque_sent_ns: now_ns, ..torque }) {
                Sent::Lost => diagnostics.link_lost = 1,
                Sent::Queued { discarded, .. } => diagnostics.link_discarded += discarded,
            }
        }
    }

    /// Takes in a received state at `now_ns`: into the state queue (sent at the plant's
    /// `t_sent_ns`, or at `now_ns` when it carries none), or [`Intake::Direct`] when it does not
    /// go through the link.
    pub fn intake(&mut self, st: StateSample<N>, now_ns: u64) -> Intake<N> {
        let Some(l) = self.states.as_mut().filter(|_| st.tick != PLANT_END) else { return Intake::Direct(st) };
        let sent_at = if st.t_sent_ns != 0 { st.t_sent_ns } else { now_ns };
        match l.send(st.tick, sent_at, st) {
            Sent::Lost => Intake::Lost(lost_state(&st)),
            Sent::Queued { discarded, .. } => {
                self.states_discarded += discarded;
                Intake::Held
            }
        }
    }

    /// The state to answer: the newest of `direct` (a state that bypassed the queue) and the
    /// states due from the queue by a `clock` read (none without a state queue). Each one it
    /// supersedes is counted as discarded. The plant's end is answered as it comes: the queue
    /// is left as it is.
    pub fn due_state(&mut self, direct: Option<StateSample<N>>, clock: impl FnOnce() -> u64) -> Option<StateSample<N>> {
        let mut newest = direct;
        let Some(l) = self.states.as_mut().filter(|_| newest.is_none_or(|st| st.tick != PLANT_END)) else {
            return newest;
        };
        let now_ns = clock();
        while let Some((_, _, st)) = l.pop_arrival_before(now_ns + 1) {
            self.states_discarded += u32::from(newest.is_some());
            newest = Some(st);
        }
        newest
    }

    /// Adds the states discarded since the last answer to `diagnostics.link_discarded`, and
    /// starts counting anew.
    pub fn count_states_discarded(&mut self, diagnostics: &mut Diagnostics<N>) {
        diagnostics.link_discarded += std::mem::take(&mut self.states_discarded);
    }
}

/// The diagnostics of a state the state link lost: it never reached the law.
pub fn lost_state<const N: usize>(st: &StateSample<N>) -> Diagnostics<N> {
    Diagnostics {
        tick: st.tick,
        state_seq: st.seq,
        s: [f64::NAN; N],
        branch: ipc::BranchCode::NONE,
        link_lost: 1,
        u: [f64::NAN; N],
        ..Diagnostics::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tsm_model::scenario::{LinkConfig, LinkPath};

    const MS: u64 = 1_000_000;

    fn cfg(path: LinkPath, delay_us: f64) -> LinkConfig {
        LinkConfig { path, delay_us, ..LinkConfig::default() }
    }

    fn state(tick: u64, t_sent_ns: u64) -> StateSample<2> {
        StateSample { tick, seq: tick + 100, t_sent_ns, ..StateSample::default() }
    }

    fn torque(tick: u64) -> TorqueSample<2> {
        TorqueSample { tick, u: [tick as f64, 0.0], ..TorqueSample::default() }
    }

    #[test]
    fn without_queues_everything_passes_at_once() {
        let mut q = LinkQueues::<2>::none();
        assert!(!q.holds_torques());
        assert!(!q.delays_state(&state(3, MS)));
        assert_eq!(q.intake(state(3, MS), 0), Intake::Direct(state(3, MS)));
        assert_eq!(q.due_state(Some(state(3, MS)), || 0), Some(state(3, MS)));
        let mut d = Diagnostics::<2>::default();
        q.hold_torque(torque(3), 1, 0, &mut d);
        assert_eq!(q.pop_due_torque(u64::MAX - 1), None);
        assert_eq!(q.next_arrival(), None);
        assert_eq!((d.link_lost, d.link_discarded), (0, 0));
    }

    #[test]
    fn a_torque_is_released_when_due_and_not_before() {
        let mut q = LinkQueues::<2>::new(Some(&cfg(LinkPath::Torque, 3_000.0)), MS);
        let mut d = Diagnostics::<2>::default();
        q.hold_torque(torque(1), 1, 10 * MS, &mut d);
        q.hold_torque(torque(2), 1, 11 * MS, &mut d);
        assert_eq!(q.next_arrival(), Some(13 * MS));
        assert_eq!(q.pop_due_torque(13 * MS - 1), None);
        let t = q.pop_due_torque(13 * MS).expect("due");
        assert_eq!((t.tick, t.t_torque_sent_ns), (1, 10 * MS));
        assert_eq!(q.pop_due_torque(13 * MS), None, "tick 2 is due at 14 ms");
        assert_eq!(q.next_torque_before(14 * MS), None);
        assert_eq!(q.next_torque_before(14 * MS + 1), Some(14 * MS));
        assert_eq!(q.pop_due_torque(20 * MS).map(|t| t.tick), Some(2));
        assert_eq!((d.link_lost, d.link_discarded), (0, 0));
    }

    #[test]
    fn a_duplicate_torque_discards_its_first_copy_and_says_so() {
        let mut q = LinkQueues::<2>::new(Some(&cfg(LinkPath::Torque, 1_000.0)), MS);
        let mut d = Diagnostics::<2>::default();
        q.hold_torque(torque(5), 2, 0, &mut d);
        assert_eq!(d.link_discarded, 1, "the second copy arrives no later than the first");
        assert_eq!(q.pop_due_torque(MS).map(|t| t.tick), Some(5));
        assert_eq!(q.pop_due_torque(MS), None, "one copy left the queue");
    }

    #[test]
    fn a_lost_torque_sets_link_lost() {
        let mut q = LinkQueues::<2>::new(Some(&LinkConfig { loss: 1.0, ..cfg(LinkPath::Torque, 0.0) }), MS);
        let mut d = Diagnostics::<2>::default();
        q.hold_torque(torque(1), 1, 0, &mut d);
        assert_eq!(d.link_lost, 1);
        assert_eq!(q.pop_due_torque(u64::MAX - 1), None);
    }

    #[test]
    fn the_newest_due_state_is_answered_and_the_older_due_ones_are_counted() {
        let mut q = LinkQueues::<2>::new(Some(&cfg(LinkPath::State, 2_000.0)), MS);
        assert!(!q.holds_torques());
        for k in 0..3 {
            assert!(q.delays_state(&state(k, k * MS)));
            assert_eq!(q.intake(state(k, k * MS), k * MS), Intake::Held);
        }
        // Due: 0 at 2 ms, 1 at 3 ms, 2 at 4 ms.
        assert_eq!(q.due_state(None, || 2 * MS - 1), None);
        assert_eq!(q.due_state(None, || 3 * MS).map(|s| s.tick), Some(1), "0 and 1 are due");
        let mut d = Diagnostics::<2>::default();
        q.count_states_discarded(&mut d);
        assert_eq!(d.link_discarded, 1, "state 0 was superseded by state 1");
        q.count_states_discarded(&mut d);
        assert_eq!(d.link_discarded, 1, "counted once");
        assert_eq!(q.due_state(None, || 10 * MS).map(|s| s.tick), Some(2));
        let mut d = Diagnostics::<2>::default();
        q.count_states_discarded(&mut d);
        assert_eq!(d.link_discarded, 0);
    }

    #[test]
    fn a_state_overtaken_in_the_queue_is_counted_on_the_next_answer() {
        let mut q = LinkQueues::<2>::new(Some(&cfg(LinkPath::State, 2_000.0)), MS);
        assert_eq!(q.intake(state(0, 5 * MS), 5 * MS), Intake::Held);
        // Sent earlier by the plant's clock, so it arrives first: state 0 can never act.
        assert_eq!(q.intake(state(1, MS), 5 * MS), Intake::Held);
        assert_eq!(q.due_state(None, || 100 * MS).map(|s| s.tick), Some(1));
        let mut d = Diagnostics::<2>::default();
        q.count_states_discarded(&mut d);
        assert_eq!(d.link_discarded, 1);
    }

    #[test]
    fn a_state_without_a_send_time_is_sent_when_received() {
        let mut q = LinkQueues::<2>::new(Some(&cfg(LinkPath::State, 2_000.0)), MS);
        assert_eq!(q.intake(state(0, 0), 7 * MS), Intake::Held);
        assert_eq!(q.next_arrival(), Some(9 * MS));
    }

    #[test]
    fn the_plant_end_bypasses_the_state_queue_and_leaves_it_alone() {
        let mut q = LinkQueues::<2>::new(Some(&cfg(LinkPath::Both, 1_000.0)), MS);
        assert!(q.holds_torques());
        assert_eq!(q.intake(state(0, 0), 0), Intake::Held);
        let end = StateSample::<2> { tick: PLANT_END, flags: ipc::STATE_LAST, ..StateSample::default() };
        assert!(!q.delays_state(&end));
        assert_eq!(q.intake(end, 0), Intake::Direct(end));
        assert_eq!(q.due_state(Some(end), || 10 * MS), Some(end));
        assert_eq!(q.next_arrival(), Some(MS), "state 0 still waits");
    }

    #[test]
    fn a_lost_state_gets_diagnostics_of_its_own() {
        let mut q = LinkQueues::<2>::new(Some(&LinkConfig { loss: 1.0, ..cfg(LinkPath::State, 0.0) }), MS);
        let Intake::Lost(d) = q.intake(state(4, MS), MS) else { panic!("not lost") };
        assert_eq!((d.tick, d.state_seq, d.link_lost, d.branch), (4, 104, 1, ipc::BranchCode::NONE));
        assert!(d.u.iter().chain(&d.s).all(|v| v.is_nan()));
        assert_eq!(q.due_state(None, || u64::MAX - 1), None);
    }
}
