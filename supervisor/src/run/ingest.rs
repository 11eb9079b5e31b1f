//! Joining the plant's records with the controller's optional diagnostics, by tick.
//!
//! The plant's [`TickRecord`] says what was applied; the law's internals (law, `s`, estimates,
//! branch, saturation) come separately on the diagnostics service, which `controller-proc`
//! publishes right after each torque and a foreign controller may not publish at all. A record
//! is released as a trace row once its tick's diagnostics are in, or once it is clear they will
//! not come: diagnostics of a later tick arrived (they come in tick order), nobody publishes
//! diagnostics, or the record waited [`HOLD_NS`]. Released rows keep the records' order.

use std::collections::VecDeque;

use shared_types::ipc::{self, Diagnostics, FallbackCode, TickRecord};
use shared_types::LawId;

use crate::simulate::TraceRow;

/// Slots of the diagnostics ring (ticks the diagnostics may run ahead of the records).
const RING: usize = 16_384;

/// How long a record waits for its diagnostics at most, ns.
pub const HOLD_NS: u64 = 20_000_000;

/// The join of records and diagnostics.
pub struct DiagnosticsJoin<const N: usize> {
    ring: Vec<Option<Diagnostics<N>>>,
    newest: Option<u64>,
    last_applied: Option<Diagnostics<N>>,
    pending: VecDeque<(TickRecord<N>, u64)>,
    dt: f64,
    default_law: LawId,
    realtime: bool,
}

impl<const N: usize> DiagnosticsJoin<N> {
    /// An empty join for a run of tick `dt` whose first law is `default_law`.
    pub fn new(dt: f64, default_law: LawId, realtime: bool) -> Self {
        Self {
            ring: vec![None; RING],
            newest: None,
            last_applied: None,
            pending: VecDeque::with_capacity(4096),
            dt,
            default_law,
            realtime,
        }
    }

    /// A diagnostics sample arrived.
    pub fn diagnostics(&mut self, d: Diagnostics<N>) {
        // An injected stale torque carries tick k−1 (wrapping at 0): keep only plausible ticks.
        if d.tick == u64::MAX {
            return;
        }
        self.ring[(d.tick % RING as u64) as usize] = Some(d);
        self.newest = Some(self.newest.map_or(d.tick, |n| n.max(d.tick)));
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

    /// The next record that can be released, with its row. `published`: someone publishes
    /// diagnostics; `flush`: release everything (the run is over).
    pub fn next(&mut self, now_ns: u64, published: bool, flush: bool) -> Option<(TickRecord<N>, TraceRow<N>)> {
        let (r, at) = *self.pending.front()?;
        let slot = (r.tick % RING as u64) as usize;
        let found = self.ring[slot].filter(|d| d.tick == r.tick);
        let hopeless = !published || self.newest.is_some_and(|n| n > r.tick) || now_ns.saturating_sub(at) >= HOLD_NS;
        // Real time through a `[link]`: the tick's own diagnostics carry the law's output for
        // its state and what the link did with it, whether or not a torque acted this tick.
        let linked = self.realtime && r.flags & ipc::RECORD_LINK != 0;
        if found.is_none() && !hopeless && !flush && (r.fallback == FallbackCode::NONE || linked) {
            return None;
        }
        self.pending.pop_front();
        let row = TraceRow::of_record(&r, self.dt, self.default_law, true, self.realtime);
        if let (true, Some(d)) = (linked, found) {
            if r.fallback == FallbackCode::NONE {
                self.last_applied = Some(d);
            }
            let mut row = row.with_diagnostics(&d, true);
            row.u = d.u.into();
            if let Some(l) = &mut row.link {
                l.lost = d.link_lost != 0;
                l.discarded += d.link_discarded;
            }
            return Some((r, row));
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

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::ipc::LawCode;

    fn rec(tick: u64) -> TickRecord<2> {
        TickRecord { tick, ..TickRecord::default() }
    }

    #[test]
    fn records_wait_for_their_diagnostics_in_order() {
        let mut j = DiagnosticsJoin::<2>::new(0.001, LawId::Ch3, false);
        j.record(rec(0), 0);
        j.record(rec(1), 0);
        assert!(j.next(1, true, false).is_none(), "tick 0 waits");
        j.diagnostics(Diagnostics { tick: 0, law: LawCode::CH4, ..Diagnostics::default() });
        let (r, row) = j.next(1, true, false).unwrap();
        assert_eq!((r.tick, row.law, row.diagnostics), (0, LawId::Ch4, true));
        assert!(j.next(1, true, false).is_none(), "tick 1 waits");
        let (_, row) = j.next(HOLD_NS + 1, true, false).unwrap();
        assert_eq!((row.law, row.diagnostics, row.branch), (LawId::Ch4, true, None), "given up: last known");
    }

    #[test]
    fn without_a_publisher_rows_have_no_diagnostics() {
        let mut j = DiagnosticsJoin::<2>::new(0.001, LawId::Ch3, true);
        j.record(rec(0), 0);
        let (_, row) = j.next(0, false, false).unwrap();
        assert!(!row.diagnostics);
    }

    #[test]
    fn a_later_tick_releases_an_earlier_record() {
        let mut j = DiagnosticsJoin::<2>::new(0.001, LawId::Ch3, false);
        j.record(rec(5), 0);
        j.diagnostics(Diagnostics { tick: 6, ..Diagnostics::default() });
        assert!(j.next(0, true, false).is_some());
    }
}
