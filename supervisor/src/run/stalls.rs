//! Stall events of a run: the plant woke more than a period late and, under
//! `realtime.overrun = "skip"`, skipped ticks (records flagged [`ipc::RECORD_SKIPPED`]). One
//! stall is one event however many ticks it skipped; summary.json lists the first
//! [`STALLS_KEPT`] and counts them all.

use serde::Serialize;
use shared_types::ipc::{self, TickRecord};

/// Stall events kept in summary.json (the count covers all).
pub const STALLS_KEPT: usize = 1000;

/// One stall of the plant.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StallEvent {
    /// The first tick skipped.
    pub tick: u64,
    /// Its plant time, s.
    pub t: f64,
    /// Ticks skipped in a row.
    pub ticks_skipped: u64,
    /// How late the plant woke for the first skipped tick (the stall, as the plant saw it), ms.
    pub duration_ms: f64,
}

/// The stalls seen in the records, bounded.
#[derive(Debug, Clone, Default)]
pub struct StallLog {
    /// The first [`STALLS_KEPT`] events.
    pub events: Vec<StallEvent>,
    /// All events.
    pub count: u64,
    /// All ticks skipped.
    pub ticks_skipped: u64,
    dt: f64,
    /// The last tick of the event in progress, and whether that event is kept.
    open: Option<(u64, bool)>,
}

impl StallLog {
    /// An empty log for a run of tick `dt`.
    pub fn new(dt: f64) -> Self {
        Self { dt, ..Self::default() }
    }

    /// Takes one record (in tick order).
    pub fn record<const N: usize>(&mut self, r: &TickRecord<N>) {
        if r.flags & ipc::RECORD_SKIPPED == 0 {
            self.open = None;
            return;
        }
        self.ticks_skipped += 1;
        match self.open {
            Some((last, kept)) if r.tick == last + 1 => {
                if kept {
                    if let Some(e) = self.events.last_mut() {
                        e.ticks_skipped += 1;
                    }
                }
                self.open = Some((r.tick, kept));
            }
            _ => {
                self.count += 1;
                let kept = self.events.len() < STALLS_KEPT;
                if kept {
                    self.events.push(StallEvent {
                        tick: r.tick,
                        t: r.tick as f64 * self.dt,
                        ticks_skipped: 1,
                        duration_ms: r.t_wake_ns.saturating_sub(r.t_ideal_ns) as f64 / 1e6,
                    });
                }
                self.open = Some((r.tick, kept));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(tick: u64, skipped: bool) -> TickRecord<2> {
        TickRecord {
            tick,
            t_ideal_ns: tick * 1_000_000,
            t_wake_ns: if skipped { 12_500_000 } else { tick * 1_000_000 },
            flags: if skipped { ipc::RECORD_SKIPPED } else { 0 },
            ..TickRecord::default()
        }
    }

    #[test]
    fn consecutive_skipped_ticks_are_one_event() {
        let mut log = StallLog::new(0.001);
        for k in 0..30 {
            log.record(&rec(k, (5..12).contains(&k) || (20..22).contains(&k)));
        }
        assert_eq!(log.count, 2);
        assert_eq!(log.ticks_skipped, 9);
        assert_eq!(log.events[0], StallEvent { tick: 5, t: 0.005, ticks_skipped: 7, duration_ms: 7.5 });
        assert_eq!((log.events[1].tick, log.events[1].ticks_skipped), (20, 2));
    }

    #[test]
    fn storage_is_bounded_and_the_count_is_not() {
        let mut log = StallLog::new(0.001);
        for k in 0..(3 * STALLS_KEPT as u64 + 10) {
            log.record(&rec(k, k % 3 == 0));
        }
        assert_eq!(log.events.len(), STALLS_KEPT);
        assert_eq!(log.count, STALLS_KEPT as u64 + 4);
        assert_eq!(log.ticks_skipped, log.count);
    }
}
