//! The plant's per-tick logic, free of ports, waiting and clocks. `plant-proc` drives it from
//! its iceoryx2 ports on its schedule; `supervisor simulate` drives it directly, so that
//! simulate, lockstep and real time run the same code.
//!
//! One tick `k`:
//! 0. [`PlantNode::action`]: the injected process faults due before the tick (`stall-plant`,
//!    `kill-plant`), as [`TickAction`]s for the driver to carry out;
//! 1. [`PlantNode::begin`]: the state of tick `k` with the reference, after the envelope and
//!    safe-stop checks decide whether this is the last tick;
//! 2. [`PlantNode::offer`], for every torque that arrives: the torque [`Gate`]. Under
//!    `this-tick`, a torque for another tick or state is stale (counted, never applied), a
//!    repeat is a duplicate (counted), a non-finite one is refused; under `newest`, see
//!    [`Gate::Newest`];
//! 3. [`PlantNode::finish`]: the torque that answers tick `k`, or the fallback (hold, zero,
//!    damping) with a deadline miss counted, or the damping of a safe stop; the tick's record;
//!    the arm stepped over the tick. Every tick, skipped, linked or not, ends in the same
//!    place (the record out, the run's end decided, the arm moved on).
//!
//! Where the `[link]` is depends on how the node keeps time ([`PlantNode::real_time`]). In
//! virtual time (simulate and lockstep) the node emulates it: with `path = "torque"` the torque
//! of tick `k` goes through an emulated [`Link`] (delay, jitter, loss; virtual time
//! `t_k = k·period`, integer ns) and the arm is stepped under the newest torque that has
//! arrived: from the tick's start, and (RK4 models) piecewise from each arrival inside the
//! tick. The record's `u` is then the law's output for the tick's state, `u_applied` and `age`
//! what acted.
//!
//! With `path = "state"` or `"both"` the states go through a link too (sensor delay): the
//! state of tick `k` is sent at `t_k` and reaches the controller at its arrival time; the
//! caller takes the arrivals of each tick with [`PlantNode::next_delivery`] and offers the
//! torque answering each one, which enters the torque link at that arrival time (compute time
//! 0; `both`: delayed again, `state`: at once). The record's `u` is then NaN: the law's output
//! for the tick's state comes later, with that state's diagnostics.
//!
//! In real time `controller-proc` holds the torques (and states) for the link's delay; the
//! node records what acted.
//!
//! Nothing here allocates per tick, locks, logs or reads a clock: the caller passes the times.

use nalgebra::SVector;
use tsm_model::dynamics::spatial::RigidInertia;
use tsm_model::outcome::{Fault, SafeStopCause};
use tsm_model::reference::ReferenceGenerator;
use tsm_model::robustness::{payload_inertia, Disturbance, Sensor};
use tsm_model::scenario::{AcceptPolicy, Fallback, FaultKind, LinkConfig, Scenario};
use tsm_wire::ipc::{self, FallbackCode, MissCode, StateSample, TickRecord, TorqueSample};

use crate::link::{Link, Sent};
use crate::{JointState, Plant, PlantError, PlantModel};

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
    /// The fault, for a run that did not end normally.
    pub fn fault(&self) -> Option<LoopFault> {
        match *self {
            Ended::Normally => None,
            Ended::SafeStop { from, reason, at } => {
                let cause = match reason {
                    ipc::RECORD_SUPERVISOR_LOST => SafeStopCause::SupervisorSilent,
                    ipc::RECORD_ENVELOPE => SafeStopCause::Envelope,
                    _ => SafeStopCause::Requested,
                };
                Some(LoopFault::SafeStop { cause, from, at })
            }
            Ended::NotFinite(k) => Some(LoopFault::NotFinite(k)),
        }
    }
}

/// Why the plant's loop ended before the scenario's last tick ([`Ended::fault`]). Its text is
/// the run's [`Fault`]'s (summary.json's `safety_stop`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{}", Fault::from(*self))]
pub enum LoopFault {
    /// A safe stop brought the arm to rest.
    SafeStop {
        /// Why.
        cause: SafeStopCause,
        /// Tick the safe stop began.
        from: u64,
        /// Tick the arm was at rest.
        at: u64,
    },
    /// The plant state stopped being finite after this tick.
    NotFinite(u64),
}

impl From<LoopFault> for Fault {
    fn from(f: LoopFault) -> Self {
        match f {
            LoopFault::SafeStop { cause, from, at } => Fault::PlantSafeStop { cause, from_tick: from, at_tick: at },
            LoopFault::NotFinite(tick) => Fault::NonFiniteState { tick },
        }
    }
}

/// What the driver of the node does before a tick: an injected process fault (`[[fault]]`
/// of kind `stall-plant` or `kill-plant`), returned by [`PlantNode::action`]. `plant-proc`
/// carries it out on itself; `supervisor simulate` in virtual time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TickAction {
    /// Nothing (more) before the tick: run it.
    Run,
    /// `stall-plant`: the plant is held up this long before the tick (a VM or host stall, as
    /// seen by the plant), ns.
    Stall {
        /// How long, ns.
        ns: u64,
    },
    /// `kill-plant`: the plant dies before the tick (SIGKILL, no clean-up).
    Kill,
}

/// The torque gate: which torque answers a tick (the scenario's `realtime.accept` in real
/// time, `this-tick` in virtual time).
#[derive(Debug, Clone)]
pub enum Gate {
    /// Only the torque answering this tick's state (tick and state sequence); any other is
    /// stale, counted and never applied.
    ThisTick,
    /// HIL zero-order hold: the newest torque that answers a state of the last [`SENT_RING`]
    /// ticks and is newer than the torque in effect and than any taken this tick. An older
    /// one is discarded (counted in `link_discarded` with a `[link]`, as stale without); a
    /// repeat of the one taken or in effect is a duplicate; a non-finite one is refused. The
    /// ring holds each tick's (state sequence, send time), to check a torque and to time its
    /// round trip.
    Newest(Box<[(u64, u64)]>),
}

/// Where the scenario's `[link]` is, and how the node deals with it. The variants differ in
/// size (a link holds its random draws and its queue), which is of no account: one per node,
/// made once, never moved on the tick's path.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)]
enum LinkMode<const N: usize> {
    /// No `[link]`.
    Direct,
    /// Virtual time, `path = "torque"`: each tick's torque goes through the emulated link.
    Torques(Link<TorqueSample<N>>),
    /// Virtual time, `path = "state" | "both"`: the states go through a link first.
    States(StateLink<N>),
    /// Real time: `controller-proc` holds the torques (`states`: and the states) for the
    /// link's delay; the node only records what acted.
    Held {
        /// The link carries the states (`path = "state" | "both"`).
        states: bool,
    },
}

/// The emulated state path: the states' link, the torques' link after it, and the state
/// delivered last in this tick.
#[derive(Debug, Clone)]
struct StateLink<const N: usize> {
    states: Link<StateSample<N>>,
    torques: Link<TorqueSample<N>>,
    /// `path = "both"`: the torque answering a delivered state goes through the link's draws
    /// too; `"state"`: it acts from that state's arrival.
    torques_delayed: bool,
    delivery: Option<Delivery<N>>,
}

/// A state the state link delivered to the controller.
#[derive(Debug, Clone, Copy)]
struct Delivery<const N: usize> {
    state: StateSample<N>,
    arrive_ns: u64,
    answered: bool,
}

/// The joint-angle and velocity envelope.
#[derive(Debug, Clone, Copy)]
struct Envelope<const N: usize> {
    q_min: SVector<f64, N>,
    q_max: SVector<f64, N>,
    qd_max: SVector<f64, N>,
}

impl<const N: usize> Envelope<N> {
    fn inside(&self, x: &JointState<N>) -> bool {
        (0..N).all(|i| x.q[i] >= self.q_min[i] && x.q[i] <= self.q_max[i] && x.qd[i].abs() <= self.qd_max[i])
    }
}

/// A safe stop in progress.
#[derive(Debug, Clone, Copy)]
struct SafeStop {
    /// Its first tick.
    from: u64,
    /// Why: a `RECORD_*` flag.
    reason: u32,
}

/// The tick in progress.
#[derive(Debug, Clone, Copy, Default)]
struct InProgress<const N: usize> {
    state: StateSample<N>,
    rec: TickRecord<N>,
    /// The torque the gate took.
    got: Option<TorqueSample<N>>,
    /// A non-finite torque answering this tick was refused.
    refused: bool,
    /// The run's last tick.
    last: bool,
}

/// The plant's per-tick logic for an arm of `N` joints.
#[derive(Debug, Clone)]
pub struct PlantNode<const N: usize> {
    plant: Plant<N>,
    reference: ReferenceGenerator<N>,
    x: JointState<N>,
    dt: f64,
    ticks: u64,
    /// The tick in ns (the link's virtual clock).
    period_ns: u64,
    fallback: Fallback,
    damping: SVector<f64, N>,
    envelope: Envelope<N>,
    safe_stop_ticks: u64,
    gate: Gate,
    link: LinkMode<N>,
    /// `realtime.accept` of the scenario, the gate of [`real_time`](Self::real_time).
    accept: AcceptPolicy,
    /// The last torque applied (for `hold`).
    last_u: SVector<f64, N>,
    /// (tick, state sequence) of the last torque applied, to tell repeats from stale torques.
    last_applied: Option<(u64, u64)>,
    safe_stop: Option<SafeStop>,
    seq: u64,
    tick: InProgress<N>,
    /// The injected process faults (tick, action), in tick order, and the next one due.
    actions: Vec<(u64, TickAction)>,
    next_action: usize,
    /// `[[disturbance]]`: `d(t)` of (4.4), evaluated at each tick's start.
    disturbance: Option<Disturbance<N>>,
    /// `[sensor]`: what the state sent to the controller holds.
    sensor: Option<Sensor<N>>,
    /// `[[payload]]`: (first tick held, first tick released, inertia about the last link's
    /// frame origin).
    payloads: Vec<(u64, u64, RigidInertia)>,
}

/// Ticks back an `accept = "newest"` plant can take a torque from (older ones are stale).
pub const SENT_RING: usize = 4096;

/// Lockstep: how often the plant re-sends the state while it waits for its torque (a restarted
/// controller that missed the first one picks up the repeat), ns. The re-sends of a tick are at
/// `j·LOCKSTEP_RESEND_NS` after its state, for every `j ≥ 1` before the lockstep timeout.
pub const LOCKSTEP_RESEND_NS: u64 = 100_000_000;

/// The injected process faults of `scenario`, as (tick, action) in tick order (at one tick a
/// stall before a kill).
fn process_faults(scenario: &Scenario) -> Vec<(u64, TickAction)> {
    let mut v: Vec<(u64, TickAction)> = scenario
        .faults
        .iter()
        .filter_map(|f| match f.kind {
            FaultKind::StallPlant => {
                Some((scenario.fault_tick(f), TickAction::Stall { ns: (f.ms.unwrap_or(0.0) * 1e6) as u64 }))
            }
            FaultKind::KillPlant => Some((scenario.fault_tick(f), TickAction::Kill)),
            _ => None,
        })
        .collect();
    v.sort_by_key(|&(k, a)| (k, matches!(a, TickAction::Kill)));
    v
}

impl<const N: usize> PlantNode<N> {
    /// The node of `scenario` in virtual time (see [`real_time`](Self::real_time)): its
    /// plant, reference, fallback, envelope, safe-stop time and injected process faults.
    pub fn new(scenario: &Scenario) -> Result<Self, PlantError> {
        let plant = Plant::<N>::try_from_scenario(scenario)?;
        let j = scenario.joints::<N>();
        let x = plant.initial_state();
        let period_ns = (scenario.dt * 1e9).round() as u64;
        let link = match &scenario.link {
            None => LinkMode::Direct,
            Some(c) if c.path.states() => LinkMode::States(StateLink {
                states: Link::new(&c.for_states(), period_ns),
                // `path = "state"`: the torque leaves at the state's arrival and acts at once.
                torques: if c.path.torques() {
                    Link::new(c, period_ns)
                } else {
                    Link::new(&LinkConfig::default(), period_ns)
                },
                torques_delayed: c.path.torques(),
                delivery: None,
            }),
            Some(c) => LinkMode::Torques(Link::new(c, period_ns)),
        };
        Ok(Self {
            plant,
            reference: ReferenceGenerator::new(j.reference, scenario.dt),
            x,
            dt: scenario.dt,
            ticks: scenario.tick_count(),
            period_ns,
            fallback: scenario.realtime.fallback,
            damping: j.damping,
            envelope: Envelope { q_min: j.q_min, q_max: j.q_max, qd_max: j.qd_max },
            safe_stop_ticks: (scenario.safety.safe_stop_s / scenario.dt).ceil().max(1.0) as u64,
            gate: Gate::ThisTick,
            link,
            accept: scenario.realtime.accept,
            last_u: SVector::zeros(),
            last_applied: None,
            safe_stop: None,
            seq: 0,
            tick: InProgress::default(),
            actions: process_faults(scenario),
            next_action: 0,
            disturbance: Disturbance::of_scenario(scenario),
            sensor: Sensor::of_scenario(scenario),
            payloads: scenario
                .payloads
                .iter()
                .map(|p| {
                    let (start, end) = tsm_model::scenario::window_ticks(p.t, p.until, scenario.dt);
                    (start, end, payload_inertia(p))
                })
                .collect(),
        })
    }

    /// Switches the node to real time (before the first tick): the torque gate becomes the
    /// scenario's `realtime.accept`, and a `[link]` is no longer emulated here in virtual time
    /// (`controller-proc` holds each torque until it is due) — the records still carry what
    /// acted (`u_applied`, `age`). Allocates the `newest` gate's ring once, here.
    pub fn real_time(&mut self) {
        self.gate = match self.accept {
            AcceptPolicy::ThisTick => Gate::ThisTick,
            AcceptPolicy::Newest => Gate::Newest(vec![(0, 0); SENT_RING].into_boxed_slice()),
        };
        self.link = match &self.link {
            LinkMode::Direct => LinkMode::Direct,
            LinkMode::Torques(_) => LinkMode::Held { states: false },
            LinkMode::States(_) => LinkMode::Held { states: true },
            LinkMode::Held { states } => LinkMode::Held { states: *states },
        };
    }

    /// The torque gate.
    pub fn gate(&self) -> &Gate {
        &self.gate
    }

    /// The next injected process fault due before tick `k`, once each (at one tick a stall
    /// comes before a kill); [`TickAction::Run`] when none is left for `k`. The driver calls
    /// it for every tick, the ones a stall makes it skip included, until it says `Run`.
    pub fn action(&mut self, k: u64) -> TickAction {
        while self.actions.get(self.next_action).is_some_and(|&(at, _)| at < k) {
            self.next_action += 1;
        }
        match self.actions.get(self.next_action) {
            Some(&(at, a)) if at == k => {
                self.next_action += 1;
                a
            }
            _ => TickAction::Run,
        }
    }

    /// The tick of the torque in effect (the last applied), if any.
    fn applied_tick(&self) -> Option<u64> {
        self.last_applied.map(|(j, _)| j)
    }

    /// Whether the node emulates a `[link]`.
    pub fn emulates_link(&self) -> bool {
        matches!(self.link, LinkMode::Torques(_) | LinkMode::States(_))
    }

    /// Whether the node emulates a state link: the caller must take each tick's deliveries
    /// with [`next_delivery`](Self::next_delivery) instead of handing the tick's own state to
    /// the controller.
    pub fn emulates_state_link(&self) -> bool {
        matches!(self.link, LinkMode::States(_))
    }

    /// The ticks before this one have their fate settled on the state link (arrived, lost or
    /// discarded): every tick before the oldest state still in flight, else every tick up to
    /// the current one. Without a state link, every tick up to the current one.
    pub fn states_settled_before(&self) -> u64 {
        let next = self.tick.state.tick + 1;
        match &self.link {
            LinkMode::States(s) => s.states.oldest_in_flight().map_or(next, |j| j.min(next)),
            _ => next,
        }
    }

    /// The next state that reaches the controller in this tick (`[t_k, t_k + h)`), in arrival
    /// order; the torque answering it goes to [`offer`](Self::offer). An earlier delivery of
    /// the tick left unanswered is a miss.
    pub fn next_delivery(&mut self) -> Option<StateSample<N>> {
        self.close_delivery();
        let end = self.tick.state.tick * self.period_ns + self.period_ns;
        let LinkMode::States(s) = &mut self.link else { return None };
        let (_, arrive_ns, state) = s.states.pop_arrival_before(end)?;
        s.delivery = Some(Delivery { state, arrive_ns, answered: false });
        Some(state)
    }

    /// A delivery without its torque is this tick's miss.
    fn close_delivery(&mut self) {
        let LinkMode::States(s) = &mut self.link else { return };
        if let Some(d) = s.delivery.take() {
            if !d.answered && self.safe_stop.is_none() && self.tick.rec.miss == MissCode::NONE {
                self.tick.rec.miss = MissCode::NO_TORQUE;
            }
        }
    }

    /// The emulated torque link (its totals: lost, discarded), if any.
    pub fn link(&self) -> Option<&Link<TorqueSample<N>>> {
        match &self.link {
            LinkMode::Torques(l) => Some(l),
            LinkMode::States(s) => Some(&s.torques),
            LinkMode::Direct | LinkMode::Held { .. } => None,
        }
    }

    /// `d(t_k)` of the tick in progress (`None`: no `[[disturbance]]`).
    pub fn disturbance(&self) -> Option<&SVector<f64, N>> {
        self.plant.disturbance()
    }

    /// The plant model (for its start-up timing, say).
    pub fn plant_mut(&mut self) -> &mut Plant<N> {
        &mut self.plant
    }

    /// The number of ticks of the run.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Begins a safe stop at the next [`begin`](Self::begin) (`reason`: a `RECORD_*` flag),
    /// unless one is in progress.
    pub fn request_safe_stop(&mut self, k: u64, reason: u32) {
        if self.safe_stop.is_none() {
            self.safe_stop = Some(SafeStop { from: k, reason });
        }
    }

    /// Whether a safe stop is in progress.
    pub fn safe_stopping(&self) -> bool {
        self.safe_stop.is_some()
    }

    /// Begins tick `k` (ideal time `t_ideal_ns`, woken at `t_wake_ns`; `stop`: a stop was
    /// asked for) and returns its state sample (`t_sent_ns` is the caller's to set).
    pub fn begin(&mut self, k: u64, t_ideal_ns: u64, t_wake_ns: u64, stop: bool) -> StateSample<N> {
        if self.safe_stop.is_none() && !self.envelope.inside(&self.x) {
            self.safe_stop = Some(SafeStop { from: k, reason: ipc::RECORD_ENVELOPE });
        }
        // A safe stop ends when the arm is at rest or its time is up.
        let resting = self
            .safe_stop
            .is_some_and(|s| k >= s.from + self.safe_stop_ticks || (k > s.from && self.x.qd.norm() < 1e-3));
        let last = k + 1 == self.ticks || stop || resting;
        let r = self.reference.at(k);
        self.seq += 1;
        let x = self.x;
        if let Some(d) = &mut self.disturbance {
            // d(t_k), held over the step from tick k to k + 1.
            self.plant.set_disturbance(d.at(k));
        }
        if self.payloads.iter().any(|&(a, b, _)| a == k || b == k) {
            // A payload picked up or released: the last link carries those held from tick k.
            let load = self
                .payloads
                .iter()
                .filter(|&&(a, b, _)| a <= k && k < b)
                .fold(RigidInertia::ZERO, |sum, (_, _, i)| sum + *i);
            self.plant.carry(&load);
        }
        // What the controller sees: the measured state (the true one without a `[sensor]`).
        let seen = match &mut self.sensor {
            Some(s) => s.measure(k, &x),
            None => x,
        };
        let state = StateSample {
            tick: k,
            seq: self.seq,
            t_ideal_ns,
            t_sent_ns: 0,
            plant_time: k as f64 * self.dt,
            q: seen.q.into(),
            qd: seen.qd.into(),
            qr: r.qr.into(),
            qdr: r.qdr.into(),
            qddr: r.qddr.into(),
            r: r.r.into(),
            flags: if last { ipc::STATE_LAST } else { 0 },
            reserved: 0,
        };
        let mut rec = TickRecord {
            tick: k,
            t: k as f64 * self.dt,
            qr: r.qr.into(),
            q: x.q.into(),
            qd: x.qd.into(),
            t_ideal_ns,
            t_wake_ns,
            flags: if last { ipc::RECORD_LAST } else { 0 },
            ..TickRecord::default()
        };
        if let Some(s) = self.safe_stop {
            rec.flags |= ipc::RECORD_SAFE_STOP | s.reason;
        }
        if let LinkMode::States(s) = &mut self.link {
            s.delivery = None;
            // The state of tick k leaves at t_k (virtual time).
            match s.states.send(k, k * self.period_ns, state) {
                Sent::Lost => rec.link_lost += 1,
                Sent::Queued { discarded, .. } => rec.link_discarded += discarded,
            }
        }
        self.tick = InProgress { state, rec, got: None, refused: false, last };
        state
    }

    /// Tick `k` skipped after a stall (`overrun = "skip"`; due at `t_ideal_ns`, the plant woke
    /// at `t_wake_ns`): its state is offered to no one; the arm is advanced over it with the
    /// fallback torque (the damping of a safe stop during one), as for a deadline miss, and
    /// its record is flagged [`ipc::RECORD_SKIPPED`]. Returns the record and how the run
    /// ended, as [`finish`](Self::finish) does.
    pub fn skip(&mut self, k: u64, t_ideal_ns: u64, t_wake_ns: u64) -> (TickRecord<N>, Option<Ended>) {
        self.begin(k, t_ideal_ns, t_wake_ns, false);
        self.tick.rec.flags |= ipc::RECORD_SKIPPED;
        self.finish(false)
    }

    /// The state of this tick was sent at `t_sent_ns`.
    pub fn sent(&mut self, t_sent_ns: u64) {
        self.tick.rec.t_state_sent_ns = t_sent_ns;
        if let Gate::Newest(ring) = &mut self.gate {
            ring[(self.tick.state.tick % SENT_RING as u64) as usize] = (self.seq, t_sent_ns);
        }
    }

    /// A repeat of this tick's state (lockstep: a restarted controller picks it up), with a
    /// new sequence number.
    pub fn repeat_state(&mut self, t_sent_ns: u64) -> StateSample<N> {
        self.seq += 1;
        if let Some(d) = match &mut self.link {
            LinkMode::States(s) => s.delivery.as_mut(),
            _ => None,
        } {
            // Through a state link: the state delivered, which the torque must answer.
            d.state.seq = self.seq;
            d.state.t_sent_ns = t_sent_ns;
            return d.state;
        }
        self.tick.state.seq = self.seq;
        self.tick.state.t_sent_ns = t_sent_ns;
        self.tick.state
    }

    /// The torque gate: takes `t` (received at `t_received_ns`) if it answers this tick's
    /// state, and counts it as stale, duplicate or non-finite otherwise. During a safe stop the
    /// controller's torques are not used.
    pub fn offer(&mut self, t: &TorqueSample<N>, t_received_ns: u64) {
        if self.safe_stop.is_some() {
            return;
        }
        if let LinkMode::States(_) = self.link {
            return self.offer_delivered(t, t_received_ns);
        }
        match self.gate {
            Gate::ThisTick => self.offer_this_tick(t, t_received_ns),
            Gate::Newest(_) => self.offer_newest(t, t_received_ns),
        }
    }

    /// The `this-tick` gate.
    fn offer_this_tick(&mut self, t: &TorqueSample<N>, t_received_ns: u64) {
        let tick = &mut self.tick;
        if self.last_applied == Some((t.tick, t.state_seq)) {
            // A repeat of the torque already applied at the previous tick.
            tick.rec.duplicate += 1;
        } else if t.tick != tick.state.tick || t.state_seq != self.seq {
            tick.rec.stale += 1;
        } else if tick.got.is_some() || tick.refused {
            tick.rec.duplicate += 1;
        } else if t.u.iter().all(|v| v.is_finite()) {
            tick.rec.t_torque_received_ns = t_received_ns;
            tick.got = Some(*t);
        } else {
            tick.refused = true;
        }
    }

    /// The gate behind a state link: takes `t` if it answers the state just delivered, and
    /// sends it into the torque link at that state's arrival time.
    fn offer_delivered(&mut self, t: &TorqueSample<N>, t_received_ns: u64) {
        let LinkMode::States(s) = &mut self.link else { return };
        let rec = &mut self.tick.rec;
        let Some(d) = &mut s.delivery else {
            rec.stale += 1;
            return;
        };
        if t.tick != d.state.tick || t.state_seq != d.state.seq {
            rec.stale += 1;
        } else if d.answered {
            rec.duplicate += 1;
        } else if !t.u.iter().all(|v| v.is_finite()) {
            d.answered = true;
            self.tick.refused = true;
            rec.miss = MissCode::NON_FINITE;
        } else {
            d.answered = true;
            let sent = if s.torques_delayed {
                s.torques.send(t.tick, d.arrive_ns, *t)
            } else {
                s.torques.send_at(t.tick, d.arrive_ns, *t)
            };
            match sent {
                Sent::Lost => rec.link_lost += 1,
                Sent::Queued { discarded, .. } => rec.link_discarded += discarded,
            }
            rec.t_torque_received_ns = t_received_ns;
            rec.t_state_received_ns = t.t_state_received_ns;
            rec.t_torque_sent_ns = t.t_torque_sent_ns;
            rec.compute_ns = t.compute_ns;
            rec.state_seq = t.state_seq;
        }
    }

    /// The `newest` gate (see [`Gate::Newest`]).
    fn offer_newest(&mut self, t: &TorqueSample<N>, t_received_ns: u64) {
        let Gate::Newest(ring) = &self.gate else { return };
        let k = self.tick.state.tick;
        let j = t.tick;
        let known = j <= k && k - j < SENT_RING as u64 && ring[(j % SENT_RING as u64) as usize].0 == t.state_seq;
        let held = matches!(self.link, LinkMode::Held { .. });
        let applied = self.applied_tick();
        let tick = &mut self.tick;
        if !known {
            tick.rec.stale += 1;
            return;
        }
        if self.last_applied == Some((j, t.state_seq))
            || tick.got.is_some_and(|g| (g.tick, g.state_seq) == (j, t.state_seq))
        {
            tick.rec.duplicate += 1;
            return;
        }
        let newest = tick.got.map(|g| g.tick).or(applied);
        // An older torque than the newest taken or in effect, or one superseded before it
        // could act: discarded.
        let discard = |rec: &mut TickRecord<N>| {
            if held {
                rec.link_discarded += 1;
            } else {
                rec.stale += 1;
            }
        };
        if newest.is_some_and(|n| j <= n) {
            discard(&mut tick.rec);
            return;
        }
        if !t.u.iter().all(|v| v.is_finite()) {
            tick.refused |= j == k;
            return;
        }
        if tick.got.is_some() {
            discard(&mut tick.rec);
        }
        tick.rec.t_torque_received_ns = t_received_ns;
        tick.got = Some(*t);
    }

    /// Whether the tick needs no more torques: one was taken or refused (under `newest`: the
    /// one answering this tick, nothing can be newer), or a safe stop is in progress.
    pub fn settled(&self) -> bool {
        if self.safe_stop.is_some() {
            return true;
        }
        if let LinkMode::States(s) = &self.link {
            return s.delivery.is_none_or(|d| d.answered);
        }
        let t = &self.tick;
        match self.gate {
            Gate::ThisTick => t.got.is_some() || t.refused,
            Gate::Newest(_) => t.got.is_some_and(|g| g.tick == t.state.tick) || t.refused,
        }
    }

    /// Ends the tick: applies the torque taken, or the fallback (`lockstep_timeout`: the
    /// lockstep wait ran out), steps the arm and returns the tick's record, and how the run
    /// ended if this was its last tick.
    pub fn finish(&mut self, lockstep_timeout: bool) -> (TickRecord<N>, Option<Ended>) {
        let next = if let LinkMode::States(_) = self.link {
            self.apply_delivered(lockstep_timeout)
        } else {
            self.apply(lockstep_timeout)
        };
        self.end_tick(next)
    }

    /// The end of every tick, whatever the mode: the record as it stands, the run's end at
    /// its last tick, else the arm moved to `next` (the end, if that is not finite).
    fn end_tick(&mut self, next: JointState<N>) -> (TickRecord<N>, Option<Ended>) {
        let rec = self.tick.rec;
        let k = rec.tick;
        if self.tick.last {
            let ended = match self.safe_stop {
                Some(s) => Ended::SafeStop { from: s.from, reason: s.reason, at: k },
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

    /// The torque of this tick by the gate: the damping of a safe stop; the torque taken;
    /// else the fallback, with the miss (no torque or refused) in the record.
    fn torque(&mut self, lockstep_timeout: bool) -> SVector<f64, N> {
        let x = self.x;
        let tick = &mut self.tick;
        let rec = &mut tick.rec;
        if self.safe_stop.is_some() {
            rec.fallback = FallbackCode::DAMPING;
            return -self.damping.component_mul(&x.qd);
        }
        if let Some(t) = tick.got {
            if let Gate::Newest(ring) = &self.gate {
                // The round trip of the torque applied: from its own state's send.
                rec.t_state_sent_ns = ring[(t.tick % SENT_RING as u64) as usize].1;
            }
            rec.t_state_received_ns = t.t_state_received_ns;
            rec.t_torque_sent_ns = t.t_torque_sent_ns;
            rec.compute_ns = t.compute_ns;
            rec.state_seq = t.state_seq;
            rec.fallback = FallbackCode::NONE;
            rec.miss = MissCode::NONE;
            self.last_applied = Some((t.tick, t.state_seq));
            return SVector::from(t.u);
        }
        rec.miss = if tick.refused { MissCode::NON_FINITE } else { MissCode::NO_TORQUE };
        if lockstep_timeout && !tick.refused {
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

    /// [`finish`](Self::finish) without a state link: the gate's torque, through the torque
    /// link if one is emulated; returns the state at the tick's end.
    fn apply(&mut self, lockstep_timeout: bool) -> JointState<N> {
        let held = self.applied_tick();
        let u = self.torque(lockstep_timeout);
        self.last_u = u;
        let x = self.x;
        let stopping = self.safe_stop.is_some();
        let tick = &mut self.tick;
        let rec = &mut tick.rec;
        rec.u = u.into();
        match &mut self.link {
            LinkMode::Held { states } => {
                rec.flags |= ipc::RECORD_LINK;
                rec.u_applied = rec.u;
                if *states {
                    // The law's output for this tick's state comes with its diagnostics.
                    rec.flags |= ipc::RECORD_LINK_STATE;
                    rec.u = [f64::NAN; N];
                }
                let acting = match tick.got {
                    Some(t) if !stopping => Some(t.tick),
                    None if !stopping && self.fallback == Fallback::Hold => held,
                    _ => None,
                };
                rec.age = acting.map_or(ipc::AGE_NONE, |j| age(rec.tick, j));
                self.plant.step(&x, &u)
            }
            LinkMode::Torques(link) if !stopping => {
                Self::through_link(link, &mut self.plant, rec, tick.got.as_ref(), &x, self.period_ns)
            }
            LinkMode::Torques(_) => {
                // A safe stop damps the arm directly, past the link.
                rec.flags |= ipc::RECORD_LINK;
                rec.u_applied = rec.u;
                rec.age = ipc::AGE_NONE;
                self.plant.step(&x, &u)
            }
            LinkMode::Direct | LinkMode::States(_) => self.plant.step(&x, &u),
        }
    }

    /// [`finish`](Self::finish) behind a state link (virtual time): the torques were sent into
    /// the torque link as their states arrived; the arm is stepped under what has arrived.
    fn apply_delivered(&mut self, lockstep_timeout: bool) -> JointState<N> {
        self.close_delivery();
        let x = self.x;
        let rec = &mut self.tick.rec;
        rec.flags |= ipc::RECORD_LINK | ipc::RECORD_LINK_STATE;
        if lockstep_timeout && rec.miss == MissCode::NO_TORQUE {
            rec.flags |= ipc::RECORD_LOCKSTEP_TIMEOUT;
        }
        let next = match &mut self.link {
            LinkMode::States(s) if self.safe_stop.is_none() => {
                Self::through_link(&mut s.torques, &mut self.plant, rec, None, &x, self.period_ns)
            }
            _ => {
                // A safe stop damps the arm directly, past the link.
                rec.fallback = FallbackCode::DAMPING;
                let u = -self.damping.component_mul(&x.qd);
                rec.u_applied = u.into();
                rec.age = ipc::AGE_NONE;
                self.plant.step(&x, &u)
            }
        };
        // No law output for this tick's state yet: it comes with the state's diagnostics.
        rec.u = [f64::NAN; N];
        self.last_u = SVector::from(rec.u_applied);
        next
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
        period_ns: u64,
    ) -> JointState<N> {
        let k = rec.tick;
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
        rec.age = link.current().map_or(ipc::AGE_NONE, |&(j, _)| age(k, j));
        next
    }
}

/// The age in ticks at tick `k` of the torque answering tick `j`, as the record carries it.
fn age(k: u64, j: u64) -> u32 {
    (k - j).min(u64::from(u32::MAX - 1)) as u32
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

    /// How a run ended, as the loop's fault: each safe-stop reason and a non-finite state,
    /// with their texts; a normal end is none.
    #[test]
    fn each_end_but_a_normal_one_is_a_loop_fault_with_its_text() {
        assert_eq!(Ended::Normally.fault(), None);
        for (reason, cause, text) in [
            (
                ipc::RECORD_SUPERVISOR_LOST,
                SafeStopCause::SupervisorSilent,
                "the supervisor went silent at tick 20; arm brought to rest by tick 80",
            ),
            (
                ipc::RECORD_ENVELOPE,
                SafeStopCause::Envelope,
                "the arm left its envelope at tick 20; arm brought to rest by tick 80",
            ),
            (
                ipc::RECORD_SAFE_STOP,
                SafeStopCause::Requested,
                "safe stop requested at tick 20; arm brought to rest by tick 80",
            ),
        ] {
            let f = Ended::SafeStop { from: 20, reason, at: 80 }.fault().unwrap();
            assert_eq!(f, LoopFault::SafeStop { cause, from: 20, at: 80 });
            assert_eq!(f.to_string(), text);
        }
        let f = Ended::NotFinite(41).fault().unwrap();
        assert_eq!(f, LoopFault::NotFinite(41));
        assert_eq!(f.to_string(), "plant state not finite after tick 41");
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

    /// The injected process faults come out once each, at their tick, a stall before a kill.
    #[test]
    fn process_faults_are_actions_at_their_ticks() {
        let mut s = Scenario::default();
        let fault = |kind, tick, ms| tsm_model::scenario::FaultSpec {
            kind,
            t: None,
            tick: Some(tick),
            ticks: None,
            delay_us: None,
            ms,
        };
        s.faults = vec![
            fault(FaultKind::KillPlant, 7, None),
            fault(FaultKind::StallPlant, 7, Some(2.5)),
            fault(FaultKind::StallPlant, 3, Some(1.0)),
            fault(FaultKind::NanTorque, 5, None),
        ];
        let mut node = PlantNode::<2>::new(&s).unwrap();
        let mut seen = Vec::new();
        for k in 0..10 {
            loop {
                match node.action(k) {
                    TickAction::Run => break,
                    a => seen.push((k, a)),
                }
            }
        }
        assert_eq!(
            seen,
            [(3, TickAction::Stall { ns: 1_000_000 }), (7, TickAction::Stall { ns: 2_500_000 }), (7, TickAction::Kill)]
        );
    }

    /// The `this-tick` gate: another tick's or state's torque is stale, a second one a
    /// duplicate, a non-finite one refused (a miss with the fallback, settled at once), and a
    /// tick the lockstep wait gave up on is flagged.
    #[test]
    fn the_this_tick_gate_counts_and_refuses() {
        let mut s = Scenario::default();
        s.realtime.fallback = Fallback::Hold;
        s.ticks = Some(10);
        let mut node = PlantNode::<2>::new(&s).unwrap();
        let st = node.begin(0, 0, 0, false);
        node.offer(&torque(1, st.seq), 0);
        node.offer(&torque(0, st.seq + 1), 0);
        assert!(!node.settled());
        node.offer(&torque(0, st.seq), 0);
        assert!(node.settled());
        node.offer(&torque(0, st.seq), 0);
        let r0 = node.finish(false).0;
        assert_eq!((r0.stale, r0.duplicate, r0.miss, r0.u), (2, 1, MissCode::NONE, [1.0, -0.5]));
        // Tick 1: the copy of tick 0's torque is a duplicate; a NaN torque is refused.
        let st = node.begin(1, 0, 0, false);
        node.offer(&torque(0, st.seq - 1), 0);
        node.offer(&TorqueSample { u: [f64::NAN, 0.0], ..torque(1, st.seq) }, 0);
        assert!(node.settled(), "a refused torque settles the tick");
        let r1 = node.finish(false).0;
        assert_eq!((r1.duplicate, r1.miss, r1.fallback, r1.u), (1, MissCode::NON_FINITE, FallbackCode::HOLD, r0.u));
        assert_eq!(r1.flags & ipc::RECORD_LOCKSTEP_TIMEOUT, 0);
        // Tick 2: nothing came before the lockstep timeout.
        node.begin(2, 0, 0, false);
        let r2 = node.finish(true).0;
        assert_eq!((r2.miss, r2.fallback), (MissCode::NO_TORQUE, FallbackCode::HOLD));
        assert_ne!(r2.flags & ipc::RECORD_LOCKSTEP_TIMEOUT, 0);
    }
}
