//! The plant's per-tick logic, free of ports and waiting. `plant-proc` drives it from its
//! iceoryx2 ports on its schedule; `supervisor simulate` drives it directly, so that simulate,
//! lockstep and real time run the same code.
//!
//! One tick `k`:
//! 1. [`PlantNode::begin`]: the state of tick `k` with the reference, after the envelope and
//!    safe-stop checks decide whether this is the last tick;
//! 2. [`PlantNode::offer`], for every torque that arrives: the torque gate. A torque for
//!    another tick or state is stale (counted, never applied), a repeat is a duplicate
//!    (counted), a non-finite one is refused;
//! 3. [`PlantNode::finish`]: the torque that answers tick `k`, or the fallback (hold, zero,
//!    damping) with a deadline miss counted, or the damping of a safe stop; the tick's record;
//!    the arm stepped over the tick.
//!
//! With `[link]` the torque of tick `k` goes through an emulated [`Link`] (delay, jitter,
//! loss; virtual time `t_k = k·period`, integer ns) and the arm is stepped under the newest
//! torque that has arrived: from the tick's start, and (RK4 models) piecewise from each
//! arrival inside the tick. The record's `u` is then the law's output for the tick's state,
//! `u_applied` and `age` what acted.
//!
//! With `path = "state"` or `"both"` the states go through a link too (sensor delay): the
//! state of tick `k` is sent at `t_k` and reaches the controller at its arrival time; the
//! caller takes the arrivals of each tick with [`PlantNode::next_delivery`] and offers the
//! torque answering each one, which enters the torque link at that arrival time (compute time
//! 0; `both`: delayed again, `state`: at once). The record's `u` is then NaN: the law's output
//! for the tick's state comes later, with that state's diagnostics.
//!
//! Nothing here allocates, locks, logs or reads a clock: the caller passes the times.

use nalgebra::SVector;
use tsm_model::reference::ReferenceGenerator;
use tsm_model::scenario::{AcceptPolicy, Fallback, LinkConfig, Scenario};
use tsm_wire::ipc::{self, FallbackCode, MissCode, StateSample, TickRecord, TorqueSample};

use crate::link::{Link, Sent};
use crate::{JointState, Plant, PlantModel};

/// How a run ended at its last tick.
#[derive(Debug, Clone, PartialEq)]
pub enum Ended {
    /// The scenario's last tick, or a stop.
    Normally,
    /// A safe stop brought the arm to rest (supervisor lost, envelope left, or asked for).
    SafeStop {
        /// Tick the safe stop began.
        from: u64,
        /// [`ipc::RECORD_SUPERVISOR_LOST`], [`ipc::RECORD_ENVELOPE`] or [`ipc::RECORD_SAFE_STOP`].
        reason: u32,
        /// Tick it ended.
        at: u64,
    },
    /// The plant state stopped being finite after this tick.
    NotFinite(u64),
}

impl Ended {
    /// The reason, in words, for a run that did not end normally.
    pub fn describe(&self) -> Option<String> {
        match self {
            Ended::Normally => None,
            Ended::SafeStop { from, reason, at } => {
                let why = match *reason {
                    ipc::RECORD_SUPERVISOR_LOST => "the supervisor went silent",
                    ipc::RECORD_ENVELOPE => "the arm left its envelope",
                    _ => "safe stop requested",
                };
                Some(format!("{why} at tick {from}; arm brought to rest by tick {at}"))
            }
            Ended::NotFinite(k) => Some(format!("plant state not finite after tick {k}")),
        }
    }
}

/// The plant's per-tick logic for an arm of `N` joints.
#[derive(Debug, Clone)]
pub struct PlantNode<const N: usize> {
    plant: Plant<N>,
    reference: ReferenceGenerator<N>,
    x: JointState<N>,
    dt: f64,
    ticks: u64,
    fallback: Fallback,
    damping: SVector<f64, N>,
    q_min: SVector<f64, N>,
    q_max: SVector<f64, N>,
    qd_max: SVector<f64, N>,
    safe_stop_ticks: u64,
    /// The last torque applied (for `hold`).
    last_u: SVector<f64, N>,
    /// (tick, state sequence) of the last torque applied, to tell repeats from stale torques.
    last_applied: (u64, u64),
    /// A safe stop in progress: (first tick, reason flag).
    safe_stop: Option<(u64, u32)>,
    seq: u64,
    // The tick in progress.
    state: StateSample<N>,
    rec: TickRecord<N>,
    got: Option<TorqueSample<N>>,
    non_finite: bool,
    last: bool,
    /// The emulated `[link]`, if any.
    link: Option<Link<TorqueSample<N>>>,
    /// The tick in ns (the link's virtual clock).
    period_ns: u64,
    /// The torque gate: `this-tick` except in real time (see [`real_time`](Self::real_time)).
    accept: AcceptPolicy,
    /// `realtime.accept` of the scenario, for [`real_time`](Self::real_time).
    accept_cfg: AcceptPolicy,
    /// Real time with a `[link]`: `controller-proc` holds the torques for the link's delay;
    /// the node only records what acted (no virtual link).
    real_link: bool,
    /// `accept = "newest"`: (state sequence, send time) of the last [`SENT_RING`] ticks, to
    /// check an older tick's torque and to time its round trip.
    sent_ring: Vec<(u64, u64)>,
    /// The state link of `path = "state" | "both"` (virtual time), if any.
    state_link: Option<Link<StateSample<N>>>,
    /// The `[link]` carries the states (`path = "state" | "both"`), in any mode.
    states_linked: bool,
    /// The torques go through the link's draws (`path = "torque" | "both"`); with `state` the
    /// torque answering a delivered state acts from that state's arrival.
    torques_linked: bool,
    /// The state delivered last in this tick (state link), and whether its torque came.
    delivery: Option<Delivery<N>>,
}

/// A state the state link delivered to the controller.
#[derive(Debug, Clone, Copy)]
struct Delivery<const N: usize> {
    state: StateSample<N>,
    arrive_ns: u64,
    answered: bool,
}

/// Ticks back an `accept = "newest"` plant can take a torque from (older ones are stale).
pub const SENT_RING: usize = 4096;

impl<const N: usize> PlantNode<N> {
    /// The node of `scenario`: its plant, reference, fallback, envelope and safe-stop time.
    pub fn new(scenario: &Scenario) -> Result<Self, String> {
        let plant = Plant::<N>::try_from_scenario(scenario)?;
        let j = scenario.joints::<N>();
        let x = plant.initial_state();
        let period_ns = (scenario.dt * 1e9).round() as u64;
        Ok(Self {
            plant,
            reference: ReferenceGenerator::new(j.reference, scenario.dt),
            x,
            dt: scenario.dt,
            ticks: scenario.tick_count(),
            fallback: scenario.realtime.fallback,
            damping: j.damping,
            q_min: j.q_min,
            q_max: j.q_max,
            qd_max: j.qd_max,
            safe_stop_ticks: (scenario.safety.safe_stop_s / scenario.dt).ceil().max(1.0) as u64,
            last_u: SVector::zeros(),
            last_applied: (u64::MAX, 0),
            safe_stop: None,
            seq: 0,
            state: StateSample::default(),
            rec: TickRecord::default(),
            got: None,
            non_finite: false,
            last: false,
            link: scenario.link.as_ref().map(|c| {
                // `path = "state"`: the torque leaves at the state's arrival and acts at once.
                let torque_cfg = if c.path.torques() { c.clone() } else { LinkConfig::default() };
                Link::new(&torque_cfg, period_ns)
            }),
            period_ns,
            accept: AcceptPolicy::ThisTick,
            accept_cfg: scenario.realtime.accept,
            real_link: false,
            sent_ring: Vec::new(),
            state_link: scenario
                .link
                .as_ref()
                .filter(|c| c.path.states())
                .map(|c| Link::new(&c.for_states(), period_ns)),
            states_linked: scenario.link.as_ref().is_some_and(|c| c.path.states()),
            torques_linked: scenario.link.as_ref().is_none_or(|c| c.path.torques()),
            delivery: None,
        })
    }

    /// Switches the node to real time (before the first tick): the torque gate becomes the
    /// scenario's `realtime.accept`, and a `[link]` is no longer emulated here in virtual time
    /// (`controller-proc` holds each torque until it is due) — the records still carry what
    /// acted (`u_applied`, `age`). Allocates the `newest` gate's ring once, here.
    pub fn real_time(&mut self) {
        self.accept = self.accept_cfg;
        if self.link.take().is_some() {
            self.real_link = true;
        }
        self.state_link = None;
        if self.accept == AcceptPolicy::Newest {
            self.sent_ring = vec![(0, 0); SENT_RING];
        }
    }

    /// The tick of the torque in effect (the last applied), if any.
    fn applied_tick(&self) -> Option<u64> {
        (self.last_applied.0 != u64::MAX).then_some(self.last_applied.0)
    }

    /// Whether the node emulates a `[link]`.
    pub fn emulates_link(&self) -> bool {
        self.link.is_some()
    }

    /// Whether the node emulates a state link: the caller must take each tick's deliveries
    /// with [`next_delivery`](Self::next_delivery) instead of handing the tick's own state to
    /// the controller.
    pub fn emulates_state_link(&self) -> bool {
        self.state_link.is_some()
    }

    /// The ticks before this one have their fate settled on the state link (arrived, lost or
    /// discarded): every tick before the oldest state still in flight, else every tick up to
    /// the current one. Without a state link, every tick up to the current one.
    pub fn states_settled_before(&self) -> u64 {
        let next = self.state.tick + 1;
        self.state_link.as_ref().and_then(|l| l.oldest_in_flight()).map_or(next, |j| j.min(next))
    }

    /// The next state that reaches the controller in this tick (`[t_k, t_k + h)`), in arrival
    /// order; the torque answering it goes to [`offer`](Self::offer). An earlier delivery of
    /// the tick left unanswered is a miss.
    pub fn next_delivery(&mut self) -> Option<StateSample<N>> {
        self.close_delivery();
        let end = self.state.tick * self.period_ns + self.period_ns;
        let (_, arrive_ns, state) = self.state_link.as_mut()?.pop_arrival_before(end)?;
        self.delivery = Some(Delivery { state, arrive_ns, answered: false });
        Some(state)
    }

    /// A delivery without its torque is this tick's miss.
    fn close_delivery(&mut self) {
        if let Some(d) = self.delivery.take() {
            if !d.answered && self.safe_stop.is_none() && self.rec.miss == MissCode::NONE {
                self.rec.miss = MissCode::NO_TORQUE;
            }
        }
    }

    /// The emulated link (its totals: lost, discarded), if any.
    pub fn link(&self) -> Option<&Link<TorqueSample<N>>> {
        self.link.as_ref()
    }

    /// The plant model (for its start-up timing, say).
    pub fn plant_mut(&mut self) -> &mut Plant<N> {
        &mut self.plant
    }

    /// The number of ticks of the run.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Whether a state is inside the joint-angle and velocity envelope.
    fn inside(&self, x: &JointState<N>) -> bool {
        (0..N).all(|i| x.q[i] >= self.q_min[i] && x.q[i] <= self.q_max[i] && x.qd[i].abs() <= self.qd_max[i])
    }

    /// Begins a safe stop at the next [`begin`](Self::begin) (`reason`: a `RECORD_*` flag),
    /// unless one is in progress.
    pub fn request_safe_stop(&mut self, k: u64, reason: u32) {
        if self.safe_stop.is_none() {
            self.safe_stop = Some((k, reason));
        }
    }

    /// Whether a safe stop is in progress.
    pub fn safe_stopping(&self) -> bool {
        self.safe_stop.is_some()
    }

    /// Begins tick `k` (ideal time `t_ideal_ns`, woken at `t_wake_ns`; `stop`: a stop was
    /// asked for) and returns its state sample (`t_sent_ns` is the caller's to set).
    pub fn begin(&mut self, k: u64, t_ideal_ns: u64, t_wake_ns: u64, stop: bool) -> StateSample<N> {
        if self.safe_stop.is_none() && !self.inside(&self.x) {
            self.safe_stop = Some((k, ipc::RECORD_ENVELOPE));
        }
        // A safe stop ends when the arm is at rest or its time is up.
        let resting = self
            .safe_stop
            .is_some_and(|(from, _)| k >= from + self.safe_stop_ticks || (k > from && self.x.qd.norm() < 1e-3));
        self.last = k + 1 == self.ticks || stop || resting;
        let r = self.reference.at(k);
        self.seq += 1;
        let x = self.x;
        self.state = StateSample {
            tick: k,
            seq: self.seq,
            t_ideal_ns,
            t_sent_ns: 0,
            plant_time: k as f64 * self.dt,
            q: x.q.into(),
            qd: x.qd.into(),
            qr: r.qr.into(),
            qdr: r.qdr.into(),
            qddr: r.qddr.into(),
            r: r.r.into(),
            flags: if self.last { ipc::STATE_LAST } else { 0 },
            reserved: 0,
        };
        self.rec = TickRecord {
            tick: k,
            t: k as f64 * self.dt,
            qr: r.qr.into(),
            q: x.q.into(),
            qd: x.qd.into(),
            t_ideal_ns,
            t_wake_ns,
            flags: if self.last { ipc::RECORD_LAST } else { 0 },
            ..TickRecord::default()
        };
        if let Some((_, reason)) = self.safe_stop {
            self.rec.flags |= ipc::RECORD_SAFE_STOP | reason;
        }
        self.got = None;
        self.non_finite = false;
        self.delivery = None;
        if let Some(link) = &mut self.state_link {
            // The state of tick k leaves at t_k (virtual time).
            match link.send(k, k * self.period_ns, self.state) {
                Sent::Lost => self.rec.link_lost += 1,
                Sent::Queued { discarded, .. } => self.rec.link_discarded += discarded,
            }
        }
        self.state
    }

    /// Tick `k` skipped after a stall (`overrun = "skip"`; due at `t_ideal_ns`, the plant woke
    /// at `t_wake_ns`): its state is offered to no one; the arm is advanced over it with the
    /// fallback torque (the damping of a safe stop during one), as for a deadline miss, and
    /// its record is flagged [`ipc::RECORD_SKIPPED`]. Returns the record and how the run
    /// ended, as [`finish`](Self::finish) does.
    pub fn skip(&mut self, k: u64, t_ideal_ns: u64, t_wake_ns: u64) -> (TickRecord<N>, Option<Ended>) {
        self.begin(k, t_ideal_ns, t_wake_ns, false);
        self.rec.flags |= ipc::RECORD_SKIPPED;
        self.finish(false)
    }

    /// The state of this tick was sent at `t_sent_ns`.
    pub fn sent(&mut self, t_sent_ns: u64) {
        self.rec.t_state_sent_ns = t_sent_ns;
        if !self.sent_ring.is_empty() {
            self.sent_ring[(self.state.tick % SENT_RING as u64) as usize] = (self.seq, t_sent_ns);
        }
    }

    /// A repeat of this tick's state (lockstep: a restarted controller picks it up), with a
    /// new sequence number.
    pub fn repeat_state(&mut self, t_sent_ns: u64) -> StateSample<N> {
        self.seq += 1;
        if let Some(d) = &mut self.delivery {
            // Through a state link: the state delivered, which the torque must answer.
            d.state.seq = self.seq;
            d.state.t_sent_ns = t_sent_ns;
            return d.state;
        }
        self.state.seq = self.seq;
        self.state.t_sent_ns = t_sent_ns;
        self.state
    }

    /// The torque gate: takes `t` (received at `t_received_ns`) if it answers this tick's
    /// state, and counts it as stale, duplicate or non-finite otherwise.
    pub fn offer(&mut self, t: &TorqueSample<N>, t_received_ns: u64) {
        if self.accept == AcceptPolicy::Newest {
            return self.offer_newest(t, t_received_ns);
        }
        if self.state_link.is_some() {
            return self.offer_delivered(t, t_received_ns);
        }
        let k = self.state.tick;
        if self.safe_stop.is_some() {
            // The controller's torques are not used while the arm is brought to rest.
        } else if t.tick == self.last_applied.0 && t.state_seq == self.last_applied.1 && k > 0 {
            // A repeat of the torque already applied at the previous tick.
            self.rec.duplicate += 1;
        } else if t.tick != k || t.state_seq != self.seq {
            self.rec.stale += 1;
        } else if self.got.is_some() || self.non_finite {
            self.rec.duplicate += 1;
        } else if t.u.iter().all(|v| v.is_finite()) {
            self.rec.t_torque_received_ns = t_received_ns;
            self.got = Some(*t);
        } else {
            self.non_finite = true;
        }
    }

    /// The gate behind a state link: takes `t` if it answers the state just delivered, and
    /// sends it into the torque link at that state's arrival time.
    fn offer_delivered(&mut self, t: &TorqueSample<N>, t_received_ns: u64) {
        if self.safe_stop.is_some() {
            return;
        }
        let Some(d) = &mut self.delivery else {
            self.rec.stale += 1;
            return;
        };
        if t.tick != d.state.tick || t.state_seq != d.state.seq {
            self.rec.stale += 1;
        } else if d.answered {
            self.rec.duplicate += 1;
        } else if !t.u.iter().all(|v| v.is_finite()) {
            d.answered = true;
            self.non_finite = true;
            self.rec.miss = MissCode::NON_FINITE;
        } else {
            d.answered = true;
            let link = self.link.as_mut().expect("a state link comes with a torque link");
            let sent = if self.torques_linked {
                link.send(t.tick, d.arrive_ns, *t)
            } else {
                link.send_at(t.tick, d.arrive_ns, *t)
            };
            match sent {
                Sent::Lost => self.rec.link_lost += 1,
                Sent::Queued { discarded, .. } => self.rec.link_discarded += discarded,
            }
            self.rec.t_torque_received_ns = t_received_ns;
            self.rec.t_state_received_ns = t.t_state_received_ns;
            self.rec.t_torque_sent_ns = t.t_torque_sent_ns;
            self.rec.compute_ns = t.compute_ns;
            self.rec.state_seq = t.state_seq;
        }
    }

    /// The `newest` gate: takes `t` if it answers a state of the last [`SENT_RING`] ticks
    /// and is newer than the torque in effect and than any taken this tick. An older one is
    /// discarded (counted in `link_discarded` with a `[link]`, as stale without); a repeat of
    /// the one taken or in effect is a duplicate; a non-finite one is refused.
    fn offer_newest(&mut self, t: &TorqueSample<N>, t_received_ns: u64) {
        let k = self.state.tick;
        let j = t.tick;
        if self.safe_stop.is_some() {
            return;
        }
        let known =
            j <= k && k - j < SENT_RING as u64 && self.sent_ring[(j % SENT_RING as u64) as usize].0 == t.state_seq;
        if !known {
            self.rec.stale += 1;
            return;
        }
        let repeat = |at: Option<(u64, u64)>| at == Some((j, t.state_seq));
        if repeat(self.applied_tick().map(|a| (a, self.last_applied.1)))
            || repeat(self.got.map(|g| (g.tick, g.state_seq)))
        {
            self.rec.duplicate += 1;
            return;
        }
        let newest = self.got.map(|g| g.tick).or(self.applied_tick());
        if newest.is_some_and(|n| j <= n) {
            if self.real_link {
                self.rec.link_discarded += 1;
            } else {
                self.rec.stale += 1;
            }
            return;
        }
        if !t.u.iter().all(|v| v.is_finite()) {
            self.non_finite |= j == k;
            return;
        }
        if self.got.is_some() {
            // Superseded before it could act.
            if self.real_link {
                self.rec.link_discarded += 1;
            } else {
                self.rec.stale += 1;
            }
        }
        self.rec.t_torque_received_ns = t_received_ns;
        self.got = Some(*t);
    }

    /// Whether the tick needs no more torques: one was taken or refused (under `newest`: the
    /// one answering this tick, nothing can be newer), or a safe stop is in progress.
    pub fn settled(&self) -> bool {
        if self.state_link.is_some() {
            return self.delivery.is_none_or(|d| d.answered) || self.safe_stop.is_some();
        }
        match self.accept {
            AcceptPolicy::ThisTick => self.got.is_some() || self.non_finite || self.safe_stop.is_some(),
            AcceptPolicy::Newest => {
                self.got.is_some_and(|g| g.tick == self.state.tick) || self.non_finite || self.safe_stop.is_some()
            }
        }
    }

    /// Ends the tick: applies the torque taken, or the fallback (`lockstep_timeout`: the
    /// lockstep wait ran out), steps the arm and returns the tick's record, and how the run
    /// ended if this was its last tick.
    pub fn finish(&mut self, lockstep_timeout: bool) -> (TickRecord<N>, Option<Ended>) {
        if self.state_link.is_some() {
            return self.finish_state_linked(lockstep_timeout);
        }
        let held = self.applied_tick();
        let rec = &mut self.rec;
        let x = self.x;
        let u = match self.got {
            _ if self.safe_stop.is_some() => {
                rec.fallback = FallbackCode::DAMPING;
                -self.damping.component_mul(&x.qd)
            }
            Some(t) => {
                if self.accept == AcceptPolicy::Newest {
                    // The round trip of the torque applied: from its own state's send.
                    rec.t_state_sent_ns = self.sent_ring[(t.tick % SENT_RING as u64) as usize].1;
                }
                rec.t_state_received_ns = t.t_state_received_ns;
                rec.t_torque_sent_ns = t.t_torque_sent_ns;
                rec.compute_ns = t.compute_ns;
                rec.state_seq = t.state_seq;
                rec.fallback = FallbackCode::NONE;
                rec.miss = MissCode::NONE;
                self.last_applied = (t.tick, t.state_seq);
                SVector::from(t.u)
            }
            None => {
                rec.miss = if self.non_finite { MissCode::NON_FINITE } else { MissCode::NO_TORQUE };
                if lockstep_timeout && !self.non_finite {
                    rec.flags |= ipc::RECORD_LOCKSTEP_TIMEOUT;
                }
                let (code, u) = match self.fallback {
                    Fallback::Hold => (FallbackCode::HOLD, self.last_u),
                    Fallback::Zero => (FallbackCode::ZERO, SVector::zeros()),
                    Fallback::Damping => (FallbackCode::DAMPING, -self.damping.component_mul(&x.qd)),
                };
                rec.fallback = code;
                u
            }
        };
        rec.u = u.into();
        self.last_u = u;
        let k = rec.tick;
        if self.real_link {
            rec.flags |= ipc::RECORD_LINK;
            rec.u_applied = rec.u;
            if self.states_linked {
                // The law's output for this tick's state comes with its diagnostics.
                rec.flags |= ipc::RECORD_LINK_STATE;
                rec.u = [f64::NAN; N];
            }
            let acting = match self.got {
                Some(t) if self.safe_stop.is_none() => Some(t.tick),
                None if self.safe_stop.is_none() && self.fallback == Fallback::Hold => held,
                _ => None,
            };
            rec.age = acting.map_or(ipc::AGE_NONE, |j| (k - j).min(u64::from(u32::MAX - 1)) as u32);
        }
        let linked = match &mut self.link {
            Some(link) if self.safe_stop.is_none() => {
                Some(Self::through_link(link, &mut self.plant, rec, self.got.as_ref(), &x, k, self.period_ns))
            }
            Some(_) => {
                // A safe stop damps the arm directly, past the link.
                rec.flags |= ipc::RECORD_LINK;
                rec.u_applied = rec.u;
                rec.age = ipc::AGE_NONE;
                None
            }
            None => None,
        };
        let rec = *rec;
        if self.last {
            let ended = match self.safe_stop {
                Some((from, reason)) => Ended::SafeStop { from, reason, at: k },
                None => Ended::Normally,
            };
            return (rec, Some(ended));
        }
        self.x = linked.unwrap_or_else(|| self.plant.step(&x, &u));
        if !self.x.is_finite() {
            return (rec, Some(Ended::NotFinite(k)));
        }
        (rec, None)
    }
}

impl<const N: usize> PlantNode<N> {
    /// [`finish`](Self::finish) behind a state link (virtual time): the torques were sent into
    /// the torque link as their states arrived; the arm is stepped under what has arrived.
    fn finish_state_linked(&mut self, lockstep_timeout: bool) -> (TickRecord<N>, Option<Ended>) {
        self.close_delivery();
        let x = self.x;
        let k = self.state.tick;
        let rec = &mut self.rec;
        rec.flags |= ipc::RECORD_LINK | ipc::RECORD_LINK_STATE;
        if lockstep_timeout && rec.miss == MissCode::NO_TORQUE {
            rec.flags |= ipc::RECORD_LOCKSTEP_TIMEOUT;
        }
        let next = if self.safe_stop.is_some() {
            // A safe stop damps the arm directly, past the link.
            rec.fallback = FallbackCode::DAMPING;
            let u = -self.damping.component_mul(&x.qd);
            rec.u_applied = u.into();
            rec.age = ipc::AGE_NONE;
            self.plant.step(&x, &u)
        } else {
            let link = self.link.as_mut().expect("a state link comes with a torque link");
            Self::through_link(link, &mut self.plant, rec, None, &x, k, self.period_ns)
        };
        // No law output for this tick's state yet: it comes with the state's diagnostics.
        rec.u = [f64::NAN; N];
        self.last_u = SVector::from(rec.u_applied);
        let rec = *rec;
        if self.last {
            let ended = match self.safe_stop {
                Some((from, reason)) => Ended::SafeStop { from, reason, at: k },
                None => Ended::Normally,
            };
            return (rec, Some(ended));
        }
        self.x = next;
        if !self.x.is_finite() {
            return (rec, Some(Ended::NotFinite(k)));
        }
        (rec, None)
    }

    /// The tick through the link: sends this tick's torque (if one was taken), takes what has
    /// arrived by `t_k`, fills the record's link fields and returns the state at `t_k + h`
    /// under the newest arrived torque (zero before the first arrival): the thesis-appendix
    /// model with the torque in effect at `t_k`, the RK4 models piecewise, split at each
    /// arrival inside the tick.
    fn through_link(
        link: &mut Link<TorqueSample<N>>,
        plant: &mut Plant<N>,
        rec: &mut TickRecord<N>,
        got: Option<&TorqueSample<N>>,
        x: &JointState<N>,
        k: u64,
        period_ns: u64,
    ) -> JointState<N> {
        let t_k = k * period_ns;
        rec.flags |= ipc::RECORD_LINK;
        if let Some(t) = got {
            match link.send(k, t_k, *t) {
                Sent::Lost => rec.link_lost = 1,
                Sent::Queued { discarded, .. } => rec.link_discarded += discarded,
            }
        }
        link.deliver(t_k);
        let applied =
            |link: &Link<TorqueSample<N>>| link.current().map_or(SVector::zeros(), |(_, t)| SVector::from(t.u));
        let mut u = applied(link);
        rec.u_applied = u.into();
        let next = if plant.splits_ticks() {
            let end = t_k + period_ns;
            let (mut t, mut xs, mut split) = (t_k, *x, false);
            while let Some(a) = link.next_arrival_before(end) {
                xs = plant.step_for(&xs, &u, (a - t) as f64 * 1e-9);
                link.deliver(a);
                u = applied(link);
                (t, split) = (a, true);
            }
            if split {
                plant.step_for(&xs, &u, (end - t) as f64 * 1e-9)
            } else {
                plant.step(x, &u)
            }
        } else {
            plant.step(x, &u)
        };
        rec.age = link.current().map_or(ipc::AGE_NONE, |(j, _)| (k - j).min(u64::from(u32::MAX - 1)) as u32);
        next
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{PlantModel, Schedule};
    use tsm_model::scenario::OverrunPolicy;
    use tsm_wire::ipc::{FallbackCode, MissCode};

    fn torque(k: u64, seq: u64) -> TorqueSample<2> {
        TorqueSample { tick: k, state_seq: seq, u: [1.0, -0.5], ..TorqueSample::default() }
    }

    /// The plant loop on a simulated clock (a controller that answers at once, 0.1 h of work a
    /// tick), stalled for 5.5 h at tick 10: the records it publishes.
    fn run(policy: OverrunPolicy) -> Vec<TickRecord<2>> {
        let h = 1_000_000;
        let mut s = Scenario::default();
        s.realtime.fallback = Fallback::Hold;
        s.ticks = Some(40);
        let mut node = PlantNode::<2>::new(&s).unwrap();
        let mut schedule = Schedule::new(0, h, policy);
        let (mut now, mut k, mut out) = (0, 0, Vec::new());
        while k < 40 {
            let mut due = schedule.due(k);
            if k == 10 {
                now = now.max(due) + 5 * h + h / 2;
            }
            now = now.max(due);
            let m = schedule.overrun(k, now, 39);
            for j in k..k + m {
                out.push(node.skip(j, due + (j - k) * h, now).0);
            }
            k += m;
            if m > 0 {
                due = schedule.due(k);
            }
            let state = node.begin(k, due, now, false);
            node.offer(&torque(k, state.seq), now);
            out.push(node.finish(false).0);
            now += h / 10;
            k += 1;
        }
        out
    }

    #[test]
    fn skip_flags_the_missed_ticks_and_advances_the_arm_with_the_fallback() {
        let recs = run(OverrunPolicy::Skip);
        assert_eq!(recs.iter().map(|r| r.tick).collect::<Vec<_>>(), (0..40).collect::<Vec<_>>(), "complete, in order");
        let skipped: Vec<u64> = recs.iter().filter(|r| r.flags & ipc::RECORD_SKIPPED != 0).map(|r| r.tick).collect();
        assert_eq!(skipped, (10..15).collect::<Vec<_>>());
        for r in recs.iter().filter(|r| r.flags & ipc::RECORD_SKIPPED != 0) {
            assert_eq!((r.miss, r.fallback), (MissCode::NO_TORQUE, FallbackCode::HOLD));
            assert_eq!(r.u, [1.0, -0.5], "hold: the last torque applied");
        }
        let misses = recs.iter().filter(|r| r.miss != MissCode::NONE).count();
        assert_eq!(misses, 5, "the skipped ticks are the only misses");
        let late = recs.iter().filter(|r| r.flags & ipc::RECORD_SKIPPED == 0 && r.t_wake_ns > r.t_ideal_ns).count();
        assert_eq!(late, 0, "every tick run is on its (re-anchored) schedule");
        // The arm went through the skipped ticks: the state of tick 15 is tick 14's stepped.
        let mut plant = Plant::<2>::from_scenario(&Scenario::default());
        let x14 = JointState { q: SVector::from(recs[14].q), qd: SVector::from(recs[14].qd) };
        let x15 = plant.step(&x14, &SVector::from(recs[14].u));
        assert_eq!(recs[15].q, <[f64; 2]>::from(x15.q));
    }

    #[test]
    fn catch_up_runs_every_tick_late_instead() {
        let recs = run(OverrunPolicy::CatchUp);
        assert_eq!(recs.len(), 40);
        assert!(recs.iter().all(|r| r.flags & ipc::RECORD_SKIPPED == 0 && r.miss == MissCode::NONE));
        let late: Vec<u64> = recs.iter().filter(|r| r.t_wake_ns > r.t_ideal_ns).map(|r| r.tick).collect();
        assert_eq!(late, (10..=16).collect::<Vec<_>>(), "the stall becomes a burst of late ticks");
    }

    /// The `newest` gate in real time with a `[link]`: an older tick's torque acts (its age and
    /// its own state's round trip recorded), one older than the torque in effect or superseded
    /// within the tick is discarded, a repeat is a duplicate, a tick with nothing newer misses
    /// and holds.
    #[test]
    fn the_newest_gate_takes_the_newest_arrived_and_counts_the_rest() {
        let mut s = Scenario::default();
        s.realtime.fallback = Fallback::Hold;
        s.realtime.accept = AcceptPolicy::Newest;
        s.link = Some(tsm_model::scenario::LinkConfig::default());
        s.ticks = Some(10);
        let mut node = PlantNode::<2>::new(&s).unwrap();
        node.real_time();
        assert!(!node.emulates_link(), "the controller holds the torques in real time");
        let mut seqs = Vec::new();
        let tick = |node: &mut PlantNode<2>, k: u64, offers: &[(u64, u64)], seqs: &mut Vec<u64>| {
            let st = node.begin(k, k * 1000, k * 1000, false);
            node.sent(k * 1000 + 10);
            seqs.push(st.seq);
            for &(j, seq) in offers {
                node.offer(
                    &TorqueSample { tick: j, state_seq: seq, u: [j as f64, 0.0], ..TorqueSample::default() },
                    k * 1000 + 500,
                );
            }
            node.finish(false).0
        };
        let r0 = tick(&mut node, 0, &[], &mut seqs);
        assert_eq!(
            (r0.miss, r0.age, r0.flags & ipc::RECORD_LINK),
            (MissCode::NO_TORQUE, ipc::AGE_NONE, ipc::RECORD_LINK)
        );
        let r1 = tick(&mut node, 1, &[], &mut seqs);
        assert_eq!(r1.age, ipc::AGE_NONE);
        // Tick 2: the torques of ticks 0 and 1 arrive; 1 supersedes 0 before it acts.
        let (s0, s1) = (seqs[0], seqs[1]);
        let r2 = tick(&mut node, 2, &[(0, s0), (1, s1)], &mut seqs);
        assert_eq!((r2.miss, r2.age, r2.link_discarded, r2.u), (MissCode::NONE, 1, 1, [1.0, 0.0]));
        assert_eq!(r2.t_state_sent_ns, 1010, "the round trip runs from tick 1's state");
        // Tick 3: tick 0's again (older than the one in effect), tick 1's again (a repeat), a
        // wrong sequence number (stale): nothing newer, a miss that holds tick 1's torque.
        let r3 = tick(&mut node, 3, &[(0, s0), (1, s1), (2, 999)], &mut seqs);
        assert_eq!((r3.miss, r3.fallback, r3.age), (MissCode::NO_TORQUE, FallbackCode::HOLD, 2));
        assert_eq!((r3.link_discarded, r3.duplicate, r3.stale, r3.u), (1, 1, 1, [1.0, 0.0]));
        // Tick 4: its own torque settles the tick at once, age 0.
        let st = node.begin(4, 4000, 4000, false);
        node.sent(4010);
        assert!(!node.settled());
        node.offer(&TorqueSample { tick: 3, state_seq: seqs[3], u: [3.0, 0.0], ..TorqueSample::default() }, 4100);
        assert!(!node.settled(), "holds out for the tick's own torque");
        node.offer(&TorqueSample { tick: 4, state_seq: st.seq, u: [4.0, 0.0], ..TorqueSample::default() }, 4200);
        assert!(node.settled());
        let r4 = node.finish(false).0;
        assert_eq!((r4.age, r4.link_discarded, r4.u), (0, 1, [4.0, 0.0]));
    }
}
