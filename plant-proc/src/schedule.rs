//! The plant's real-time schedule and what it does after a stall (`realtime.overrun`).
//!
//! Tick `k` is due at `anchor + (k − anchor_tick)·h`; at first the anchor is tick 0 at `t0`.
//! When the plant wakes for tick `k` more than one period `h` late:
//! * `catch-up`: nothing changes; the ticks still due run back to back, each late, until the
//!   loop meets the schedule again;
//! * `skip`: the `m = ⌊lateness / h⌋` ticks `k .. k+m−1` are skipped (advanced with the fallback
//!   torque by [`PlantNode::skip`](crate::PlantNode::skip)) and the schedule is re-anchored: tick
//!   `k+m` is due at the wake-up, the next ones a period apart from there. The run's last tick
//!   is never skipped (it carries the end of the run).
//!
//! Pure arithmetic on the times it is given: no clock, no allocation.

use tsm_model::scenario::OverrunPolicy;

/// The plant's tick schedule.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Schedule {
    anchor_tick: u64,
    anchor_ns: u64,
    period_ns: u64,
    policy: OverrunPolicy,
}

impl Schedule {
    /// Tick 0 due at `t0_ns`, ticks `period_ns` apart, stalls handled by `policy`.
    pub fn new(t0_ns: u64, period_ns: u64, policy: OverrunPolicy) -> Self {
        Self { anchor_tick: 0, anchor_ns: t0_ns, period_ns: period_ns.max(1), policy }
    }

    /// When tick `k` (not before the last re-anchoring) is due, ns.
    #[inline]
    pub fn due(&self, k: u64) -> u64 {
        self.anchor_ns + k.saturating_sub(self.anchor_tick) * self.period_ns
    }

    /// Tick `k` woke at `t_wake_ns`: the number of ticks from `k` on to skip (0 on time, under
    /// `catch-up`, or when `k` is `last_tick`). When it is `m > 0`, the schedule has been
    /// re-anchored so that tick `k + m` is due at `t_wake_ns`; the skipped ticks were due at
    /// `due(k) + j·h` (`j < m`) of the schedule before.
    #[inline]
    pub fn overrun(&mut self, k: u64, t_wake_ns: u64, last_tick: u64) -> u64 {
        if self.policy == OverrunPolicy::CatchUp {
            return 0;
        }
        let late = t_wake_ns.saturating_sub(self.due(k));
        if late <= self.period_ns {
            return 0;
        }
        let m = (late / self.period_ns).min(last_tick.saturating_sub(k));
        if m > 0 {
            self.anchor_tick = k + m;
            self.anchor_ns = t_wake_ns;
        }
        m
    }

    /// The tick length, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const H: u64 = 1_000_000;

    /// A loop of `ticks` ticks on a simulated clock that takes `work` per tick and stalls once
    /// for `stall` at tick `at`; returns (tick, due, woke) of every tick run and the ticks skipped.
    fn simulate(policy: OverrunPolicy, ticks: u64, at: u64, stall: u64) -> (Vec<(u64, u64, u64)>, Vec<u64>) {
        let work = H / 10;
        let mut s = Schedule::new(0, H, policy);
        let mut now = 0;
        let (mut ran, mut skipped) = (Vec::new(), Vec::new());
        let mut k = 0;
        while k < ticks {
            let mut due = s.due(k);
            if k == at {
                now = now.max(due) + stall;
            }
            now = now.max(due); // the wait returns at the due time, or at once when late
            let m = s.overrun(k, now, ticks - 1);
            for j in k..k + m {
                skipped.push(j);
            }
            if m > 0 {
                k += m;
                due = s.due(k);
                assert_eq!(due, now, "re-anchored at the wake-up");
            }
            ran.push((k, due, now));
            now += work;
            k += 1;
        }
        (ran, skipped)
    }

    #[test]
    fn skip_advances_over_a_stall_and_keeps_the_ticks_after_it_on_time() {
        // 5.5 periods stalled at tick 10: ticks 10..14 skipped, 15 runs at the wake-up.
        let (ran, skipped) = simulate(OverrunPolicy::Skip, 40, 10, 5 * H + H / 2);
        assert_eq!(skipped, (10..15).collect::<Vec<_>>());
        assert_eq!(ran.len() + skipped.len(), 40, "every tick is either run or skipped");
        let late: Vec<u64> = ran.iter().filter(|(_, due, woke)| woke > due).map(|r| r.0).collect();
        assert!(late.is_empty(), "no tick that runs is late: {late:?}");
        // After the stall, ticks are a period apart from the wake-up.
        let after: Vec<_> = ran.iter().filter(|r| r.0 >= 15).collect();
        assert_eq!(after[0].2, 10 * H + 5 * H + H / 2);
        assert!(after.windows(2).all(|w| w[1].1 - w[0].1 == H));
    }

    #[test]
    fn catch_up_runs_the_missed_ticks_back_to_back() {
        let (ran, skipped) = simulate(OverrunPolicy::CatchUp, 40, 10, 5 * H + H / 2);
        assert!(skipped.is_empty());
        assert_eq!(ran.len(), 40);
        let late: Vec<u64> = ran.iter().filter(|(_, due, woke)| woke > due).map(|r| r.0).collect();
        // Tick 10 wakes 5.5 h late; each next tick 0.9 h less late: 10..=16 are late.
        assert_eq!(late, (10..=16).collect::<Vec<_>>());
        // The late ones run back to back (one tick's work apart), not a period apart.
        let gaps: Vec<u64> = ran.windows(2).filter(|w| (11..=16).contains(&w[1].0)).map(|w| w[1].2 - w[0].2).collect();
        assert!(gaps.iter().all(|&g| g == H / 10), "{gaps:?}");
        // The schedule is never moved: the tick after the burst is due on the original grid.
        assert_eq!(ran[17].1, 17 * H);
    }

    #[test]
    fn a_tick_less_than_a_period_late_is_not_skipped_and_the_last_tick_never_is() {
        let mut s = Schedule::new(0, H, OverrunPolicy::Skip);
        assert_eq!(s.overrun(3, 3 * H + H, 100), 0, "exactly one period late: run it");
        assert_eq!(s.due(4), 4 * H);
        assert_eq!(s.overrun(8, 8 * H + 50 * H, 10), 2, "skips 8 and 9, never the last tick 10");
        assert_eq!(s.due(10), 58 * H);
    }
}
