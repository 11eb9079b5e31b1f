//! Record ingest: the plant's records, joined with the controller's optional diagnostics by
//! tick ([`DiagnosticsJoin`]), then taken one by one through ONE path ([`RecordIngest`]), the
//! same while the run goes on and when the records left by a dead plant are flushed: the trace
//! row, the counters of summary.json (misses, fallback, stale, duplicate, lost records), the
//! histograms, the stalls, the law switches and the fault policy.

use tsm_core::LawId;
use tsm_wire::ipc::{self, FallbackCode, MissCode, TickRecord};

use super::join::DiagnosticsJoin;
pub use super::join::HOLD_NS;
use super::policy::{FaultPolicy, Reaction, StackEvent};
use super::stalls::StallLog;
use super::stats::RunHistograms;
use crate::output::stream::TraceSink;
use crate::record::writer::Stamps;
use crate::simulate::{LawSwitch, TraceRow};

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

    /// Rows released without their diagnostics although they were published (the join's
    /// count).
    pub fn diagnostics_missing(&self) -> u64 {
        self.join.diagnostics_missing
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
    use tsm_wire::ipc::Diagnostics;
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
        let sink =
            TraceSink::<2>::create(&dir, s.dt, true, false, crate::output::robust::RobustColumns::none(), false, None)
                .unwrap();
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

    /// Diagnostics further ahead of the records than the ring holds wait until the records
    /// catch up, so that none is overwritten; a row whose diagnostics never came is counted.
    #[test]
    fn diagnostics_far_ahead_wait_for_the_records() {
        const RING: u64 = 16_384;
        let mut j = DiagnosticsJoin::<2>::new(0.001, LawId::Ch3, false);
        let d = |tick| Diagnostics { tick, law: LawCode::CH4, ..Diagnostics::default() };
        for k in 0..RING {
            assert!(j.diagnostics(d(k)), "tick {k} fits");
        }
        assert!(!j.diagnostics(d(RING)), "one ring ahead of tick 0: held");
        assert!(!j.has_room(), "still held while tick 0 waits");
        j.record(rec(0), 0);
        let (_, row) = j.next(1, true, false).unwrap();
        assert!(row.diagnostics && row.law == LawId::Ch4, "tick 0 kept its own diagnostics");
        assert!(j.has_room(), "tick 0 released: the held sample takes its slot");
        j.record(rec(1), 0);
        j.record(rec(RING), 0);
        assert!(j.next(1, true, false).unwrap().1.diagnostics);
        assert_eq!(j.diagnostics_missing, 0);
        // Tick RING's own diagnostics are in; tick RING + 1's never come.
        assert!(j.next(1, true, false).unwrap().1.diagnostics);
        j.record(rec(RING + 1), 0);
        assert_eq!(j.next(HOLD_NS + 1, true, false).unwrap().0.tick, RING + 1, "given up after the hold");
        assert_eq!(j.diagnostics_missing, 1);
    }

    #[test]
    fn a_later_tick_releases_an_earlier_record() {
        let mut j = DiagnosticsJoin::<2>::new(0.001, LawId::Ch3, false);
        j.record(rec(5), 0);
        j.diagnostics(Diagnostics { tick: 6, ..Diagnostics::default() });
        assert!(j.next(0, true, false).is_some());
    }
}
