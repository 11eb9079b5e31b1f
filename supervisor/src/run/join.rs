//! The join of the plant's records with the controller's diagnostics, by tick.
//!
//! The plant's [`TickRecord`] says what was applied; the law's internals (law, `s`, estimates,
//! branch, saturation) come separately on the diagnostics service, which `controller-proc`
//! publishes right after each torque and a foreign controller may not publish at all. A record
//! is released as a trace row once its tick's diagnostics are in, or once it is clear they will
//! not come: diagnostics of a later tick arrived (they come in tick order), nobody publishes
//! diagnostics, or the record waited [`HOLD_NS`]. Released rows keep the records' order.
//! Behind a state link (`[link] path = "state" | "both"`) a tick's diagnostics come when its
//! state reaches the controller, after the link's delay: its record waits for them (real time:
//! [`HOLD_NS`] plus the link's longest delay), and its row takes the law's output from them
//! ([`state_linked_row`]).

use std::collections::VecDeque;

use tsm_core::LawId;
use tsm_wire::ipc::{self, Diagnostics, FallbackCode, TickRecord};

use crate::simulate::{state_linked_row, TraceRow};

/// Slots of the diagnostics ring (ticks the diagnostics may run ahead of the records). A
/// sample further ahead of the oldest record waiting is held back (in the subscriber's
/// buffer, as deep as the record buffer) until the records catch up.
const RING: usize = 16_384;

/// How long a record waits for its diagnostics at most, ns.
pub const HOLD_NS: u64 = 20_000_000;

/// The join of records and diagnostics.
pub struct DiagnosticsJoin<const N: usize> {
    ring: Vec<Option<Diagnostics<N>>>,
    newest: Option<u64>,
    /// The newest tick whose state the law computed (a state link's lost states get
    /// diagnostics at once, ahead of older states still in flight).
    newest_computed: Option<u64>,
    last_applied: Option<Diagnostics<N>>,
    pending: VecDeque<(TickRecord<N>, u64)>,
    dt: f64,
    default_law: LawId,
    realtime: bool,
    /// How long a state-linked record waits for its diagnostics in real time, ns.
    state_hold_ns: u64,
    /// A diagnostics sample taken from the subscriber too far ahead of the records to fit the
    /// ring yet.
    held: Option<Diagnostics<N>>,
    /// The tick after the last record released.
    released_next: u64,
    /// Rows released without their tick's diagnostics although the controller publishes them
    /// and its torque acted (their law columns carry the last known values).
    pub diagnostics_missing: u64,
}

impl<const N: usize> DiagnosticsJoin<N> {
    /// An empty join for a run of tick `dt` whose first law is `default_law`.
    pub fn new(dt: f64, default_law: LawId, realtime: bool) -> Self {
        Self {
            ring: vec![None; RING],
            newest: None,
            newest_computed: None,
            last_applied: None,
            pending: VecDeque::with_capacity(4096),
            dt,
            default_law,
            realtime,
            state_hold_ns: HOLD_NS,
            held: None,
            released_next: 0,
            diagnostics_missing: 0,
        }
    }

    /// Behind a state link whose longest delay is `delay_ns`: a record waits (real time) up to
    /// [`HOLD_NS`] past it for its state's diagnostics.
    pub fn hold_for_state_link(&mut self, delay_ns: u64) {
        self.state_hold_ns = HOLD_NS + delay_ns;
    }

    /// Whether more diagnostics may be taken now: a sample held back (too far ahead of the
    /// records) goes into the ring first, if it fits now.
    pub fn has_room(&mut self) -> bool {
        match self.held.take() {
            Some(d) => self.diagnostics(d),
            None => true,
        }
    }

    /// A diagnostics sample arrived. False when it is too far ahead of the oldest record
    /// waiting to take a ring slot yet: it is held, and taken first by [`Self::has_room`];
    /// take no more until then.
    pub fn diagnostics(&mut self, d: Diagnostics<N>) -> bool {
        // An injected stale torque carries tick k−1 (wrapping at 0): keep only plausible ticks.
        if d.tick == u64::MAX {
            return true;
        }
        let oldest = self.pending.front().map_or(self.released_next, |(r, _)| r.tick);
        if d.tick >= oldest.saturating_add(RING as u64) {
            self.held = Some(d);
            return false;
        }
        self.ring[(d.tick % RING as u64) as usize] = Some(d);
        self.newest = Some(self.newest.map_or(d.tick, |n| n.max(d.tick)));
        if d.branch != ipc::BranchCode::NONE {
            self.newest_computed = Some(self.newest_computed.map_or(d.tick, |n| n.max(d.tick)));
        }
        true
    }

    /// A record arrived at `now_ns`.
    pub fn record(&mut self, r: TickRecord<N>, now_ns: u64) {
        self.pending.push_back((r, now_ns));
    }

    /// Records waiting for their diagnostics or to be taken.
    pub fn backlog(&self) -> usize {
        self.pending.len()
    }

    /// The law's internals of the last applied torque, if any came.
    pub fn last_applied(&self) -> Option<&Diagnostics<N>> {
        self.last_applied.as_ref()
    }

    /// Releases the oldest record waiting, that of tick `tick`.
    fn release_front(&mut self, tick: u64) {
        self.pending.pop_front();
        self.released_next = self.released_next.max(tick + 1);
    }

    /// The next record that can be released, with its row. `published`: someone publishes
    /// diagnostics; `flush`: release everything (the run is over).
    pub fn next(&mut self, now_ns: u64, published: bool, flush: bool) -> Option<(TickRecord<N>, TraceRow<N>)> {
        let (r, at) = *self.pending.front()?;
        let slot = (r.tick % RING as u64) as usize;
        let found = self.ring[slot].filter(|d| d.tick == r.tick);
        if r.flags & ipc::RECORD_LINK_STATE != 0 {
            // Lockstep has no clock to give up on: a later tick's diagnostics or the end tell.
            let waited = self.realtime && now_ns.saturating_sub(at) >= self.state_hold_ns;
            let later = self.newest_computed.is_some_and(|n| n > r.tick);
            if found.is_none() && published && !later && !waited && !flush {
                return None;
            }
            self.release_front(r.tick);
            let row = TraceRow::of_record(&r, self.dt, self.default_law, true, self.realtime);
            return Some((r, state_linked_row(row, found.as_ref(), &mut self.last_applied)));
        }
        let hopeless = !published || self.newest.is_some_and(|n| n > r.tick) || now_ns.saturating_sub(at) >= HOLD_NS;
        // Real time through a `[link]`: the tick's own diagnostics carry the law's output for
        // its state and what the link did with it, whether or not a torque acted this tick.
        let linked = self.realtime && r.flags & ipc::RECORD_LINK != 0;
        if found.is_none() && !hopeless && !flush && (r.fallback == FallbackCode::NONE || linked) {
            return None;
        }
        self.release_front(r.tick);
        let row = TraceRow::of_record(&r, self.dt, self.default_law, true, self.realtime);
        if let (true, Some(d)) = (linked, found) {
            if r.fallback == FallbackCode::NONE {
                self.last_applied = Some(d);
            }
            let mut row = row.with_diagnostics(&d, true);
            row.u = d.u.into();
            if let Some(l) = &mut row.link {
                l.lost = d.link_lost;
                l.discarded += d.link_discarded;
            }
            return Some((r, row));
        }
        if found.is_none() && published && r.fallback == FallbackCode::NONE {
            self.diagnostics_missing += 1;
        }
        let row = match found {
            Some(d) if r.fallback == FallbackCode::NONE => {
                self.last_applied = Some(d);
                row.with_diagnostics(&d, true)
            }
            _ => match &self.last_applied {
                Some(d) => row.with_diagnostics(d, false),
                None => row,
            },
        };
        Some((r, row))
    }
}
