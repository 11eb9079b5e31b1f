//! Stall events of a run: the plant woke more than a period late. Under
//! `realtime.overrun = "skip"` it skipped the ticks it missed (records flagged
//! [`ipc::RECORD_SKIPPED`]); under `catch-up` it ran them back to back, each woken more than a
//! period behind its due time. One stall is one event however many ticks it took;
//! summary.json lists the first [`STALLS_KEPT`] and counts them all.

use serde::Serialize;
use tsm_wire::ipc::{self, TickRecord};

/// Stall events kept in summary.json (the count covers all).
pub const STALLS_KEPT: usize = 1000;

/// One stall of the plant.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct StallEvent {
    /// The first tick skipped (`skip`) or woken more than a period late (`catch-up`).
    pub tick: u64,
    /// Its plant time, s.
    pub t: f64,
    /// Ticks skipped in a row (`skip`; 0 under `catch-up`).
    pub ticks_skipped: u64,
    /// Ticks run back to back, each woken more than a period behind its due time (`catch-up`;
    /// 0 under `skip`).
    pub ticks_caught_up: u64,
    /// How late the plant woke for the event's first tick (the stall, as the plant saw it), ms.
    pub duration_ms: f64,
}

/// What one tick says about stalls.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TickStall {
    /// On time, or less than a period late.
    None,
    /// Skipped after a stall.
    Skipped,
    /// Run more than a period behind its due time (catching up).
    Late,
}

impl TickStall {
    /// How a tick of period `period_ns` that woke `lateness_ns` behind its due time stands
    /// (`skipped`: its record is flagged [`ipc::RECORD_SKIPPED`]).
    pub fn of(skipped: bool, lateness_ns: u64, period_ns: u64) -> Self {
        if skipped {
            TickStall::Skipped
        } else if lateness_ns > period_ns {
            TickStall::Late
        } else {
            TickStall::None
        }
    }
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
    /// All ticks run more than a period late while catching up.
    pub ticks_caught_up: u64,
    dt: f64,
    period_ns: u64,
    /// The event in progress: its last tick, its kind, and whether it is kept.
    open: Option<(u64, TickStall, bool)>,
}

impl StallLog {
    /// An empty log for a run of tick `dt` (s).
    pub fn new(dt: f64) -> Self {
        Self { dt, period_ns: (dt * 1e9).round() as u64, ..Self::default() }
    }

    /// Takes one record (in tick order).
    pub fn record<const N: usize>(&mut self, r: &TickRecord<N>) {
        self.row(r.tick, r.flags & ipc::RECORD_SKIPPED != 0, r.t_wake_ns.saturating_sub(r.t_ideal_ns));
    }

    /// Takes one tick (in tick order) of what trace.csv says: whether it was skipped, and its
    /// lateness (ns).
    pub fn row(&mut self, tick: u64, skipped: bool, lateness_ns: u64) {
        let stall = TickStall::of(skipped, lateness_ns, self.period_ns);
        match stall {
            TickStall::None => {
                self.open = None;
                return;
            }
            TickStall::Skipped => self.ticks_skipped += 1,
            TickStall::Late => self.ticks_caught_up += 1,
        }
        let (skipped, caught_up) = (u64::from(stall == TickStall::Skipped), u64::from(stall == TickStall::Late));
        match self.open {
            Some((last, kind, kept)) if tick == last + 1 && kind == stall => {
                if kept {
                    if let Some(e) = self.events.last_mut() {
                        e.ticks_skipped += skipped;
                        e.ticks_caught_up += caught_up;
                    }
                }
                self.open = Some((tick, kind, kept));
            }
            _ => {
                self.count += 1;
                let kept = self.events.len() < STALLS_KEPT;
                if kept {
                    self.events.push(StallEvent {
                        tick,
                        t: tick as f64 * self.dt,
                        ticks_skipped: skipped,
                        ticks_caught_up: caught_up,
                        duration_ms: lateness_ns as f64 / 1e6,
                    });
                }
                self.open = Some((tick, stall, kept));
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
        assert_eq!(log.ticks_caught_up, 0);
        assert_eq!(
            log.events[0],
            StallEvent { tick: 5, t: 0.005, ticks_skipped: 7, ticks_caught_up: 0, duration_ms: 7.5 }
        );
        assert_eq!((log.events[1].tick, log.events[1].ticks_skipped), (20, 2));
    }

    /// Under catch-up a stall of 7.5 periods at tick 5 leaves ticks 5.. late by 7.5 ms, then
    /// (run back to back, 0.1 ms each) 6.6, 5.7, … ms: one event until a tick is at most a
    /// period late.
    #[test]
    fn a_caught_up_stall_is_one_event_of_its_late_ticks() {
        let h = 1_000_000u64;
        let lateness: Vec<u64> = (0..30u64)
            .scan(0u64, |late, k| {
                if k == 5 {
                    *late = 7_500_000;
                }
                let now = *late;
                *late = late.saturating_sub(h - 100_000);
                Some(now)
            })
            .collect();
        let mut log = StallLog::new(0.001);
        let mut from_rows = StallLog::new(0.001);
        for (k, &late) in (0u64..).zip(&lateness) {
            log.record(&TickRecord::<2> {
                tick: k,
                t_ideal_ns: k * h,
                t_wake_ns: k * h + late,
                ..TickRecord::default()
            });
            // The same tick as trace.csv's columns give it.
            from_rows.row(k, false, late);
        }
        // Lateness 7.5, 6.6, 5.7, 4.8, 3.9, 3.0, 2.1, 1.2 ms are > 1 ms: ticks 5..=12.
        assert_eq!(log.count, 1);
        assert_eq!(log.ticks_caught_up, 8);
        assert_eq!(log.ticks_skipped, 0);
        assert_eq!(
            log.events[0],
            StallEvent { tick: 5, t: 0.005, ticks_skipped: 0, ticks_caught_up: 8, duration_ms: 7.5 }
        );
        assert_eq!(from_rows.events, log.events);
        assert_eq!((from_rows.count, from_rows.ticks_caught_up), (1, 8));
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
