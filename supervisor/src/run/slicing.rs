//! The watch loop's work in windows of each tick, where it can take a core from a child.
//!
//! In real time, a supervisor that runs at `normal` (or `nice19`) priority preempts whichever
//! child shares its core when it wakes: with spinning children (`auto` picks `normal` then)
//! that is always one of them. Drained in one go, the 200 records of a 20 ms interval at
//! 10 kHz held that child off its core for half a millisecond or more: five ticks or more
//! missed at once, the bulk of the stack's misses above the paced pair's with `spin` at 5 and
//! 10 kHz (413 stalls of 10 kHz ticks in 8 s, about one per wake-up).
//!
//! So there, the loop works only inside a window of each tick: from a quarter to three
//! quarters of the period after the tick is due ([`Slicing::window`]). By then the tick's
//! round trip and plant step are done (a few µs here at p99) and both children only wait for
//! the next tick, so taking a core from one of them costs it nothing. The loop sleeps to the
//! next window's start when a window closes with records still waiting, and its long waits
//! end at a window's start too. The ticks' times come from the records (`t_ideal_ns` of the
//! last one taken), so the windows follow the plant's schedule after a re-anchoring stall.
//! A SCHED_IDLE supervisor (`idle`, and `auto` where no child spins) never preempts a child,
//! so it does not slice, nor does lockstep, which has no schedule.
//!
//! The windows give the supervisor half of one core's time at most: beyond that its drain
//! falls behind and the records wait in iceoryx2's record buffer (`RECORD_BUFFER` = 65 536
//! records, 3.3 s at 20 kHz). Before they could be lost the loop stops slicing: once the
//! records waiting pass half the buffer it drains in one go, as a supervisor without windows
//! does. summary.json's `run.supervisor_slicing` says what was used and measured.

use hdrhistogram::Histogram;
use tsm_model::scenario::{RunMode, SupervisorPriority};
use tsm_runtime::stats::Percentiles;

pub use crate::output::summary::SlicingReport;

/// The windows of the tick schedule in which the watch loop works.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Slicing {
    /// The tick period h, ns.
    pub period_ns: u64,
    /// A window opens this long after its tick is due: h/4.
    pub open_ns: u64,
    /// And closes this long after: 3h/4.
    pub close_ns: u64,
}

impl Slicing {
    /// The windows of a run: `Some` in real time where the supervisor's effective priority
    /// (`auto` resolved) lets it preempt a child, `None` otherwise.
    pub fn for_run(mode: RunMode, effective: SupervisorPriority, period_ns: u64) -> Option<Self> {
        if mode != RunMode::Realtime || effective == SupervisorPriority::Idle || period_ns < 4 {
            return None;
        }
        Some(Self { period_ns, open_ns: period_ns / 4, close_ns: period_ns / 4 * 3 })
    }

    /// The time a window must still have for the loop to write trace.csv's rows out: half a
    /// window (50 µs at 5 kHz; a 32 KiB write into the page cache takes about 10 µs here).
    pub fn write_room_ns(&self) -> u64 {
        (self.close_ns - self.open_ns) / 2
    }

    /// Whether `now_ns` is inside a window with [`Self::write_room_ns`] left.
    pub fn has_room(&self, due_ns: u64, now_ns: u64) -> bool {
        let (start, end) = self.window(due_ns, now_ns);
        start <= now_ns && end.saturating_sub(now_ns) >= self.write_room_ns()
    }

    /// The window in which the loop may work at `now_ns`, as (start, end): `now_ns` and the
    /// end of the open window if one is open, else the next one. `due_ns`: when some tick was
    /// due (the schedule's anchor; before it, the first window is that tick's).
    pub fn window(&self, due_ns: u64, now_ns: u64) -> (u64, u64) {
        let since = now_ns.saturating_sub(due_ns);
        let tick_due = due_ns + since / self.period_ns * self.period_ns;
        let phase = now_ns.saturating_sub(tick_due);
        if now_ns < tick_due + self.open_ns {
            (tick_due + self.open_ns, tick_due + self.close_ns)
        } else if phase < self.close_ns {
            (now_ns, tick_due + self.close_ns)
        } else {
            (tick_due + self.period_ns + self.open_ns, tick_due + self.period_ns + self.close_ns)
        }
    }
}

/// Measures the loop's stretches of work (from a wake-up to the next sleep).
pub struct WorkMeter {
    woke_ns: u64,
    hist: Histogram<u64>,
}

impl WorkMeter {
    /// A meter whose first stretch starts at `now_ns`.
    pub fn new(now_ns: u64) -> Self {
        Self { woke_ns: now_ns, hist: Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("valid bounds") }
    }

    /// The loop goes to sleep at `now_ns`: the stretch since its wake-up ends.
    pub fn sleeps(&mut self, now_ns: u64) {
        self.hist.saturating_record(now_ns.saturating_sub(self.woke_ns).max(1));
    }

    /// When the current stretch began.
    pub fn woke_ns(&self) -> u64 {
        self.woke_ns
    }

    /// The loop woke at `now_ns`.
    pub fn woke(&mut self, now_ns: u64) {
        self.woke_ns = now_ns;
    }

    /// The stretches measured.
    pub fn percentiles(&self) -> Percentiles {
        Percentiles::of(&self.hist)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const US: u64 = 1000;

    #[test]
    fn only_a_supervisor_that_can_preempt_a_child_in_real_time_works_in_windows() {
        assert_eq!(Slicing::for_run(RunMode::Lockstep, SupervisorPriority::Normal, 100 * US), None);
        assert_eq!(Slicing::for_run(RunMode::Realtime, SupervisorPriority::Idle, 100 * US), None);
        for p in [SupervisorPriority::Normal, SupervisorPriority::Nice19] {
            let s = Slicing::for_run(RunMode::Realtime, p, 100 * US).expect("windows");
            assert_eq!((s.open_ns, s.close_ns), (25 * US, 75 * US), "10 kHz: a quarter to three quarters");
        }
    }

    #[test]
    fn the_window_is_the_open_one_or_the_next_on_the_anchored_schedule() {
        let s = Slicing::for_run(RunMode::Realtime, SupervisorPriority::Normal, 100 * US).unwrap();
        let due = 1_000_000 * US + 7; // any anchor: a tick due then
                                      // Before the anchor: that tick's window.
        assert_eq!(s.window(due, due - 500 * US), (due + 25 * US, due + 75 * US));
        // At the tick and before its window opens: the window ahead.
        assert_eq!(s.window(due, due), (due + 25 * US, due + 75 * US));
        assert_eq!(s.window(due, due + 24 * US), (due + 25 * US, due + 75 * US));
        // Inside: now, to the close.
        assert_eq!(s.window(due, due + 25 * US), (due + 25 * US, due + 75 * US));
        assert_eq!(s.window(due, due + 60 * US), (due + 60 * US, due + 75 * US));
        // At or after the close: the next tick's.
        assert_eq!(s.window(due, due + 75 * US), (due + 125 * US, due + 175 * US));
        assert_eq!(s.window(due, due + 99 * US), (due + 125 * US, due + 175 * US));
        // Many ticks on: the same phase.
        let k = 123_456;
        assert_eq!(
            s.window(due, due + k * 100 * US + 30 * US),
            (due + k * 100 * US + 30 * US, due + k * 100 * US + 75 * US)
        );
        assert_eq!(
            s.window(due, due + k * 100 * US + 80 * US),
            (due + (k + 1) * 100 * US + 25 * US, due + (k + 1) * 100 * US + 75 * US)
        );
        // Whatever now is, the window never starts before it and always ends after its start.
        for now in (due - 300 * US..due + 300 * US).step_by(7_001) {
            let (a, b) = s.window(due, now);
            assert!(a >= now && b > a, "{now}: {a}..{b}");
            let phase = (a - due) % (100 * US);
            assert!((25 * US..75 * US).contains(&phase), "{now}: starts at phase {phase}");
        }
    }

    #[test]
    fn a_write_goes_out_only_from_a_window_with_half_of_it_left() {
        let s = Slicing::for_run(RunMode::Realtime, SupervisorPriority::Normal, 200 * US).unwrap();
        assert_eq!(s.write_room_ns(), 50 * US, "5 kHz: half of the 100 µs window");
        let due = 77 * US;
        // Before the window, and in its second half: no room.
        assert!(!s.has_room(due, due + 10 * US));
        assert!(!s.has_room(due, due + 101 * US));
        assert!(!s.has_room(due, due + 180 * US));
        // From its opening to its middle: room.
        assert!(s.has_room(due, due + 50 * US));
        assert!(s.has_room(due, due + 100 * US));
        // Every tick alike.
        assert!(s.has_room(due, due + 1000 * 200 * US + 60 * US));
        assert!(!s.has_room(due, due + 1000 * 200 * US + 120 * US));
    }

    #[test]
    fn the_meter_measures_each_stretch_from_wake_up_to_sleep() {
        let mut m = WorkMeter::new(1_000);
        m.sleeps(31_000);
        m.woke(100_000);
        m.sleeps(110_000);
        let p = m.percentiles();
        assert_eq!(p.count, 2);
        assert!(p.max.abs_diff(30_000) <= 30, "{p:?}");
        assert!(p.p50.abs_diff(10_000) <= 10, "{p:?}");
    }
}
