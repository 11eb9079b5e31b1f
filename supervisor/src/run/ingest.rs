//! Record ingest: the plant's records, joined with the controller's optional diagnostics by
//! tick ([`DiagnosticsJoin`]), then taken one by one through ONE path ([`RecordIngest`]), the
//! same while the run goes on and when the records left by a dead plant are flushed: the trace
//! row, the counters of summary.json (misses, fallback, stale, duplicate, lost records), the
//! histograms, the stalls, the law switches and the fault policy.
//!
//! The join:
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
use tsm_wire::ipc::{self, Diagnostics, FallbackCode, MissCode, TickRecord};

use super::policy::{FaultPolicy, Reaction, StackEvent};
use super::stalls::StallLog;
use super::stats::RunHistograms;
use crate::output::stream::TraceSink;
use crate::record::writer::Stamps;
use crate::simulate::{state_linked_row, LawSwitch, TraceRow};

/// Slots of the diagnostics ring (ticks the diagnostics may run ahead of the records).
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
        }
    }

    /// Behind a state link whose longest delay is `delay_ns`: a record waits (real time) up to
    /// [`HOLD_NS`] past it for its state's diagnostics.
    pub fn hold_for_state_link(&mut self, delay_ns: u64) {
        self.state_hold_ns = HOLD_NS + delay_ns;
    }

    /// A diagnostics sample arrived.
    pub fn diagnostics(&mut self, d: Diagnostics<N>) {
        // An injected stale torque carries tick k−1 (wrapping at 0): keep only plausible ticks.
        if d.tick == u64::MAX {
            return;
        }
        self.ring[(d.tick % RING as u64) as usize] = Some(d);
        self.newest = Some(self.newest.map_or(d.tick, |n| n.max(d.tick)));
        if d.branch != ipc::BranchCode::NONE {
            self.newest_computed = Some(self.newest_computed.map_or(d.tick, |n| n.max(d.tick)));
        }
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
        if r.flags & ipc::RECORD_LINK_STATE != 0 {
            // Lockstep has no clock to give up on: a later tick's diagnostics or the end tell.
            let waited = self.realtime && now_ns.saturating_sub(at) >= self.state_hold_ns;
            let later = self.newest_computed.is_some_and(|n| n > r.tick);
            if found.is_none() && published && !later && !waited && !flush {
                return None;
            }
            self.pending.pop_front();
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
        self.pending.pop_front();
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

/// The per-tick counts of summary.json that the records carry.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IngestCounts {
    /// Ticks without a torque by the deadline.
    pub misses_no_torque: u64,
    /// Ticks whose torque was refused as non-finite.
    pub misses_non_finite: u64,
    /// Ticks on a fallback torque.
    pub fallback_ticks: u64,
    /// Stale torques discarded.
    pub stale_torques: u64,
    /// Duplicate torques discarded.
    pub duplicate_torques: u64,
    /// Ticks whose record never reached the supervisor.
    pub records_lost: u64,
}

impl IngestCounts {
    /// Deadline misses (no torque or a refused one).
    pub fn misses(&self) -> u64 {
        self.misses_no_torque + self.misses_non_finite
    }
}

/// One record taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Taken {
    /// Its tick.
    pub tick: u64,
    /// The law switched to at this tick, if it did.
    pub switched_to: Option<LawId>,
    /// What the fault policy asks for after it.
    pub reaction: Reaction,
    /// The plant's last record.
    pub last: bool,
}

/// Takes the drained records, in tick order, into the trace, the counts, the histograms, the
/// stalls and the fault policy.
pub struct RecordIngest<const N: usize> {
    join: DiagnosticsJoin<N>,
    expected: u64,
    realtime: bool,
    /// Tick 0's ideal time (the recording's time base).
    t0_ns: u64,
    /// The counts so far.
    pub counts: IngestCounts,
    /// The latency histograms.
    pub hist: RunHistograms,
    /// The stalls.
    pub stalls: StallLog,
    /// When the last torque from the law was sent (for the controller's death detection), ns.
    pub last_torque_sent_ns: u64,
    /// When the plant made the last record (for its death detection), ns.
    pub last_record_ns: u64,
    /// The law of the last torque that came from the law.
    pub active_law: LawId,
    /// The last tick taken.
    pub tick: Option<u64>,
    /// When the last tick taken was due on the plant's schedule (`t_ideal_ns`), ns; 0 before
    /// the first.
    pub last_due_ns: u64,
}

impl<const N: usize> RecordIngest<N> {
    /// The ingest of a run of tick `dt` whose first law is `law`.
    pub fn new(dt: f64, law: LawId, realtime: bool) -> Self {
        Self {
            join: DiagnosticsJoin::new(dt, law, realtime),
            expected: 0,
            realtime,
            t0_ns: 0,
            counts: IngestCounts::default(),
            hist: RunHistograms::default(),
            stalls: StallLog::new(dt),
            last_torque_sent_ns: 0,
            last_record_ns: 0,
            active_law: law,
            tick: None,
            last_due_ns: 0,
        }
    }

    /// A time at which some tick was due on the plant's schedule: the last tick taken's, else
    /// tick 0's (`t0`), ns.
    pub fn schedule_anchor_ns(&self) -> u64 {
        if self.last_due_ns > 0 {
            self.last_due_ns
        } else {
            self.t0_ns
        }
    }

    /// When tick 0 was due, ns (0 before the start).
    pub fn t0_ns(&self) -> u64 {
        self.t0_ns
    }

    /// Tick 0 is due at `t0_ns` (the recording's publish times count from it).
    pub fn started(&mut self, t0_ns: u64) {
        self.t0_ns = t0_ns;
    }

    /// The join, to fill from the ports.
    pub fn join_mut(&mut self) -> &mut DiagnosticsJoin<N> {
        &mut self.join
    }

    /// Records waiting in the join.
    pub fn backlog(&self) -> usize {
        self.join.backlog()
    }

    /// Takes the next record the join releases (`published`: someone publishes diagnostics;
    /// `flush`: the plant is gone, release everything) into `sink` and `policy`. `None` when no
    /// record can be released now.
    pub fn take_next(
        &mut self,
        now_ns: u64,
        published: bool,
        flush: bool,
        sink: &mut TraceSink<N>,
        policy: &mut FaultPolicy,
    ) -> Option<Taken> {
        loop {
            let (r, row) = self.join.next(now_ns, published, flush)?;
            if let Some(t) = self.take(&r, &row, sink, policy) {
                return Some(t);
            }
        }
    }

    /// Takes one released record; `None` for a repeat of a tick already taken.
    fn take(
        &mut self,
        r: &TickRecord<N>,
        row: &TraceRow<N>,
        sink: &mut TraceSink<N>,
        policy: &mut FaultPolicy,
    ) -> Option<Taken> {
        if r.tick > self.expected {
            self.counts.records_lost += r.tick - self.expected;
        }
        if r.tick < self.expected && sink.ticks() > 0 {
            return None;
        }
        self.expected = r.tick + 1;
        let mut switched_to = None;
        if let Some(prev) = sink.last().map(|p| p.law) {
            if prev != row.law && r.fallback == FallbackCode::NONE {
                sink.switch(LawSwitch { tick: r.tick, from: prev, to: row.law });
                switched_to = Some(row.law);
            }
        }
        if r.fallback == FallbackCode::NONE {
            self.active_law = row.law;
        } else {
            self.counts.fallback_ticks += 1;
        }
        match r.miss {
            MissCode::NO_TORQUE => self.counts.misses_no_torque += 1,
            MissCode::NON_FINITE => self.counts.misses_non_finite += 1,
            _ => {}
        }
        self.counts.stale_torques += u64::from(r.stale);
        self.counts.duplicate_torques += u64::from(r.duplicate);
        self.hist.add(r, self.realtime);
        self.stalls.record(r);
        if r.t_torque_sent_ns != 0 {
            self.last_torque_sent_ns = r.t_torque_sent_ns;
        }
        self.last_record_ns = r.t_state_sent_ns.max(r.t_wake_ns);
        if r.t_ideal_ns > 0 {
            self.last_due_ns = r.t_ideal_ns;
        }
        let reaction = policy.react(StackEvent::Record(r));
        self.tick = Some(r.tick);
        // Publish times of the recording, on the log-time base (tick 0 ideally at t0).
        let stamps = Stamps {
            state_ns: r.t_state_sent_ns.saturating_sub(self.t0_ns),
            torque_ns: if r.t_torque_received_ns != 0 { r.t_torque_received_ns } else { r.t_state_sent_ns }
                .saturating_sub(self.t0_ns),
        };
        sink.row(row, Some(stamps));
        Some(Taken { tick: r.tick, switched_to, reaction, last: r.flags & ipc::RECORD_LAST != 0 })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tsm_wire::ipc::{FallbackCode, LawCode, MissCode};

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

    fn ingest_fixture(name: &str) -> (RecordIngest<2>, FaultPolicy, TraceSink<2>, std::path::PathBuf) {
        let dir = std::env::temp_dir().join(format!("tsm-ingest-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let s = tsm_model::scenario::Scenario::default();
        let sink = TraceSink::<2>::create(&dir, s.dt, true, false, false, None).unwrap();
        (RecordIngest::new(s.dt, s.law, true), FaultPolicy::new(&s, false), sink, dir)
    }

    fn missed(tick: u64) -> TickRecord<2> {
        TickRecord { tick, miss: MissCode::NO_TORQUE, fallback: FallbackCode::HOLD, ..TickRecord::default() }
    }

    /// The records a dead plant left are taken through the same path as during the run: the
    /// misses just before its death are counted (the old after-death copy skipped the miss,
    /// fallback, stale and duplicate counters and the fault episodes).
    #[test]
    fn the_drain_after_a_plant_death_counts_what_the_run_counts() {
        for flush in [false, true] {
            let (mut ingest, mut policy, mut sink, dir) = ingest_fixture(if flush { "flush" } else { "run" });
            for k in 0..5 {
                ingest.join_mut().record(rec(k), 0);
            }
            // Ticks 5..8 missed their deadline, tick 6 also saw a stale torque; 9 is lost.
            for k in 5..8 {
                ingest.join_mut().record(TickRecord { stale: u32::from(k == 6), ..missed(k) }, 0);
            }
            ingest.join_mut().record(rec(10), 0);
            let mut taken = Vec::new();
            // During the run nobody publishes diagnostics here; after a death everything is
            // flushed: both release every record.
            while let Some(t) = ingest.take_next(0, false, flush, &mut sink, &mut policy) {
                taken.push(t.tick);
            }
            assert_eq!(taken, [0, 1, 2, 3, 4, 5, 6, 7, 10], "flush {flush}");
            let c = ingest.counts;
            assert_eq!(
                (c.misses_no_torque, c.fallback_ticks, c.stale_torques, c.records_lost),
                (3, 3, 1, 2),
                "flush {flush}: {c:?}"
            );
            let kinds: Vec<&str> = policy.tracker.faults.iter().map(|f| f.kind.as_str()).collect();
            assert_eq!(kinds, ["deadline-miss", "stale-torque"], "flush {flush}");
            assert_eq!(ingest.hist.lateness.len(), 9);
            assert_eq!(sink.ticks(), 9);
            std::fs::remove_dir_all(dir).ok();
        }
    }

    #[test]
    fn a_repeated_tick_is_taken_once() {
        let (mut ingest, mut policy, mut sink, dir) = ingest_fixture("repeat");
        for k in [0, 1, 1, 2] {
            ingest.join_mut().record(rec(k), 0);
        }
        let mut n = 0;
        while ingest.take_next(0, false, true, &mut sink, &mut policy).is_some() {
            n += 1;
        }
        assert_eq!((n, ingest.counts.records_lost, ingest.tick), (3, 0, Some(2)));
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn a_later_tick_releases_an_earlier_record() {
        let mut j = DiagnosticsJoin::<2>::new(0.001, LawId::Ch3, false);
        j.record(rec(5), 0);
        j.diagnostics(Diagnostics { tick: 6, ..Diagnostics::default() });
        assert!(j.next(0, true, false).is_some());
    }
}
