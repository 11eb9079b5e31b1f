//! Stalls: gaps between two consecutive wake-ups of a paced loop longer than
//! [`STALL_PERIODS`] periods, reported as events apart from the percentiles.
//!
//! A loop on the absolute schedule `t0 + k·h` that is held off the CPU for a while wakes late
//! once and then runs the ticks it missed back to back: a single stall becomes many late
//! ticks, and its weight in the percentiles depends on the rate. An event per stall (where it
//! began, how long the loop stood still) says what happened. The same rule is applied to
//! every paced kind (timer, pair, stack) from the tick lateness alone: wake-up `k` is at
//! `t0 + k·h + late_k`, so the gap to the previous wake-up is `h + late_k − late_{k−1}`.

use serde::{Deserialize, Serialize};

/// A gap longer than this many periods is a stall.
pub const STALL_PERIODS: u64 = 10;
/// Events kept per block (the rest are counted in `stalls_dropped`); preallocated, so that
/// the measuring loop never allocates.
pub const MAX_STALLS_PER_BLOCK: usize = 256;

/// One stall.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StallEvent {
    /// The block of the interleaved run it happened in (0 for a single run).
    pub block: u32,
    /// The tick whose wake-up ended the gap.
    pub tick: u64,
    /// The previous wake-up (where the loop stood still), ms after the block's tick 0 was due.
    pub start_ms: f64,
    /// The gap between the two wake-ups, ms.
    pub duration_ms: f64,
    /// The gap in tick periods (always > [`STALL_PERIODS`]).
    pub periods: f64,
}

/// Finds stalls in a sequence of tick latenesses, allocation-free after construction.
#[derive(Debug)]
pub struct StallWatch {
    period_ns: u64,
    block: u32,
    prev: Option<(u64, u64)>,
    events: Vec<StallEvent>,
    dropped: u64,
}

impl StallWatch {
    /// A watch for a loop of period `period_ns` in block `block`.
    pub fn new(period_ns: u64, block: u32) -> Self {
        Self { period_ns, block, prev: None, events: Vec::with_capacity(MAX_STALLS_PER_BLOCK), dropped: 0 }
    }

    /// Tick `k` woke `late_ns` after it was due.
    #[inline]
    pub fn observe(&mut self, k: u64, late_ns: u64) {
        let h = self.period_ns;
        let woke = k.saturating_mul(h).saturating_add(late_ns);
        if let Some((pk, prev_woke)) = self.prev {
            let gap = woke.saturating_sub(prev_woke);
            if k == pk + 1 && gap > STALL_PERIODS * h {
                if self.events.len() < MAX_STALLS_PER_BLOCK {
                    self.events.push(StallEvent {
                        block: self.block,
                        tick: k,
                        start_ms: prev_woke as f64 * 1e-6,
                        duration_ms: gap as f64 * 1e-6,
                        periods: gap as f64 / h as f64,
                    });
                } else {
                    self.dropped += 1;
                }
            }
        }
        self.prev = Some((k, woke));
    }

    /// The events found, and how many were not kept.
    pub fn finish(self) -> (Vec<StallEvent>, u64) {
        (self.events, self.dropped)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_gap_is_one_stall_and_its_catch_up_is_not() {
        let h = 100_000; // 10 kHz
        let mut w = StallWatch::new(h, 3);
        // On time, then tick 10 wakes 5 ms late (a 5.1 ms gap), the catch-up ticks after it
        // run back to back (lateness falling by almost a period per tick).
        let mut late = vec![0u64; 10];
        late.push(5_000_000);
        for i in 1..60u64 {
            late.push(5_000_000u64.saturating_sub(i * 99_000));
        }
        for (k, &l) in late.iter().enumerate() {
            w.observe(k as u64, l);
        }
        let (ev, dropped) = w.finish();
        assert_eq!(dropped, 0);
        assert_eq!(ev.len(), 1, "{ev:?}");
        assert_eq!(ev[0].block, 3);
        assert_eq!(ev[0].tick, 10);
        assert!((ev[0].start_ms - 0.9).abs() < 1e-9, "{ev:?}");
        assert!((ev[0].duration_ms - 5.1).abs() < 1e-9, "{ev:?}");
        assert!((ev[0].periods - 51.0).abs() < 1e-9);
        // A gap of exactly ten periods is not a stall; just over is.
        let mut w = StallWatch::new(h, 0);
        w.observe(0, 0);
        w.observe(1, 9 * h);
        w.observe(2, 18 * h + 1);
        let (ev, _) = w.finish();
        assert_eq!(ev.iter().map(|e| e.tick).collect::<Vec<_>>(), vec![2]);
    }
}
