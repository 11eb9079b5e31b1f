//! Real-time helpers shared by the processes: the monotonic clock, the three wait strategies,
//! core pinning, SCHED_FIFO and mlockall.
//!
//! Everything here that a loop calls per tick ([`now_ns`], [`WaitStrategy::wait_until`]) makes
//! no allocation and no syscall beyond reading the clock and, for `sleep`/`hybrid`, one
//! `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`.

use serde::Serialize;

/// CLOCK_MONOTONIC in ns (the same clock in every process of the machine).
#[inline]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid out-pointer; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `t_ns` (returns at once if it has passed).
#[inline]
pub fn sleep_until_ns(t_ns: u64) {
    let ts = libc::timespec { tv_sec: (t_ns / 1_000_000_000) as libc::time_t, tv_nsec: (t_ns % 1_000_000_000) as _ };
    loop {
        // SAFETY: valid timespec; a null remainder is allowed with TIMER_ABSTIME.
        let rc =
            unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) };
        if rc != libc::EINTR {
            break;
        }
    }
}

pub use tsm_core::WaitKind;

/// A wait strategy with its parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WaitStrategy {
    /// Which strategy.
    pub kind: WaitKind,
    /// `hybrid`: how long before the target to stop sleeping and spin, ns (see
    /// [`WaitStrategy::for_period`]).
    pub spin_margin_ns: u64,
    /// `sleep`: the nap between two polls of a sample, ns.
    pub poll_nap_ns: u64,
}

impl WaitStrategy {
    /// Default margins: hybrid wakes 200 µs early (above this VM's p99 timer lateness); sleep
    /// polls every 20 µs.
    pub const fn new(kind: WaitKind) -> Self {
        Self { kind, spin_margin_ns: 200_000, poll_nap_ns: 20_000 }
    }

    /// The strategy a loop of tick period `period_ns` uses: `hybrid`'s spin margin at most half
    /// the period. A margin of a whole period or more never sleeps, and hybrid would be spin:
    /// both children then fill both cores of a 2-core machine, and the supervisor's drain takes
    /// a core from one of them for a millisecond at a time (measured, 10 kHz, default margin
    /// 200 µs: the stack missed 4493 and 2897 of 50 000 ticks against the pair's 301 and 324;
    /// with the margin at half the period and the supervisor at SCHED_IDLE, 258 and 378 against
    /// 208 and 385; docs/performance.md, "How to read the numbers").
    #[must_use]
    pub fn for_period(mut self, period_ns: u64) -> Self {
        if period_ns > 0 {
            self.spin_margin_ns = self.spin_margin_ns.min(period_ns / 2);
        }
        self
    }

    /// The wait of a real-time loop of period `period_ns`: `kind` with a spin margin of
    /// `spin_margin_us` (`[realtime] spin_margin_us`, to the nearest ns), capped by
    /// [`Self::for_period`]. plant-proc, controller-proc and the bench's floors make theirs from
    /// the same scenario keys, so the floors wait as the stack does.
    #[must_use]
    pub fn for_realtime(kind: WaitKind, spin_margin_us: f64, period_ns: u64) -> Self {
        Self { spin_margin_ns: (spin_margin_us * 1e3).round() as u64, ..Self::new(kind) }.for_period(period_ns)
    }

    /// Waits until CLOCK_MONOTONIC reaches `t_ns` and returns the time of waking.
    #[inline]
    pub fn wait_until(&self, t_ns: u64) -> u64 {
        match self.kind {
            WaitKind::Spin => spin_until(t_ns),
            WaitKind::Sleep => {
                sleep_until_ns(t_ns);
                now_ns()
            }
            WaitKind::Hybrid => {
                if t_ns > self.spin_margin_ns {
                    let early = t_ns - self.spin_margin_ns;
                    if now_ns() < early {
                        sleep_until_ns(early);
                    }
                }
                spin_until(t_ns)
            }
        }
    }

    /// Between two polls of a wait that may last most of a period (the plant's `newest`
    /// gate holds out until the deadline for the tick's own torque): `hybrid` naps like
    /// `sleep`, so that a plant waiting most of its period is not taken for a CPU hog and
    /// preempted for whole scheduler time slices (4 ms here, measured: every ~10 ticks at
    /// 1 kHz under load while it spun); `spin` spins.
    #[inline]
    pub fn between_long_polls(&self) {
        match self.kind {
            WaitKind::Spin => std::hint::spin_loop(),
            WaitKind::Sleep | WaitKind::Hybrid => sleep_until_ns(now_ns() + self.poll_nap_ns),
        }
    }

    /// Between two polls of a sample: nothing (spin, hybrid) or a short sleep (sleep).
    #[inline]
    pub fn between_polls(&self) {
        match self.kind {
            WaitKind::Spin | WaitKind::Hybrid => std::hint::spin_loop(),
            WaitKind::Sleep => sleep_until_ns(now_ns() + self.poll_nap_ns),
        }
    }
}

#[inline]
fn spin_until(t_ns: u64) -> u64 {
    loop {
        let now = now_ns();
        if now >= t_ns {
            return now;
        }
        std::hint::spin_loop();
    }
}

/// What a process asked for of the scheduler, and what it got.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct RtSetup {
    /// The core the process is pinned to, if pinning took effect.
    pub pinned_core: Option<usize>,
    /// The SCHED_FIFO priority in effect, if any.
    pub fifo_priority: Option<i32>,
    /// Whether mlockall took effect.
    pub mlocked: bool,
    /// The thread's timer slack after setup, ns (PR_GET_TIMERSLACK; [`TIMER_SLACK_NS`] asked).
    pub timer_slack_ns: Option<u64>,
    /// Warnings for what was asked and not granted.
    pub warnings: Vec<String>,
}

/// The timer slack [`setup_realtime`] asks for, ns. A SCHED_OTHER thread's default is 50 µs:
/// its `clock_nanosleep` may return up to that late, which is a whole `hybrid` margin at
/// 10 kHz (measured: with the margin at 50 µs the timer floor woke 7–11 µs late at p50).
pub const TIMER_SLACK_NS: u64 = 1;

/// Sets the calling thread's timer slack to [`TIMER_SLACK_NS`] (threads it starts later
/// inherit it) and returns the slack read back (PR_GET_TIMERSLACK; `None` where unreadable).
pub fn set_timer_slack() -> std::io::Result<Option<u64>> {
    // SAFETY: plain prctl calls on the calling thread.
    if unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, TIMER_SLACK_NS as libc::c_ulong, 0, 0, 0) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: as above; PR_GET_TIMERSLACK returns the slack (ns) or -1.
    let slack = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) };
    Ok(u64::try_from(slack).ok())
}

/// Pins the calling thread to `core`, sets SCHED_FIFO `priority` and locks memory, as asked,
/// and sets the timer slack to [`TIMER_SLACK_NS`] (threads it starts later inherit it).
/// What is not permitted is reported in [`RtSetup::warnings`], never fatal.
pub fn setup_realtime(core: Option<usize>, fifo_priority: Option<i32>, mlock: bool) -> RtSetup {
    let mut out = RtSetup::default();
    match set_timer_slack() {
        Ok(slack) => out.timer_slack_ns = slack,
        Err(e) => out.warnings.push(format!("timer slack not set ({e})")),
    }
    if let Some(c) = core {
        let cores = core_affinity::get_core_ids().unwrap_or_default();
        match cores.iter().find(|id| id.id == c) {
            Some(id) if core_affinity::set_for_current(*id) => out.pinned_core = Some(c),
            Some(_) => out.warnings.push(format!("could not pin to core {c}")),
            None => out.warnings.push(format!("no core {c} on this machine ({} cores)", cores.len())),
        }
    }
    if let Some(p) = fifo_priority {
        let param = libc::sched_param { sched_priority: p };
        // SAFETY: valid pointer to a sched_param; pid 0 is the calling thread.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if rc == 0 {
            out.fifo_priority = Some(p);
        } else {
            out.warnings.push(format!(
                "SCHED_FIFO priority {p} not granted ({}); running SCHED_OTHER",
                std::io::Error::last_os_error()
            ));
        }
    }
    if mlock {
        // SAFETY: plain syscall.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if rc == 0 {
            out.mlocked = true;
        } else {
            out.warnings.push(format!("mlockall not granted ({})", std::io::Error::last_os_error()));
        }
    }
    out
}

/// Number of cores this process may run on.
pub fn core_count() -> usize {
    core_affinity::get_core_ids().map_or(1, |c| c.len()).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hybrid_margin_is_at_most_half_the_period() {
        let w = WaitStrategy::new(WaitKind::Hybrid);
        assert_eq!(w.spin_margin_ns, 200_000);
        assert_eq!(w.for_period(1_000_000).spin_margin_ns, 200_000, "1 kHz: the configured margin");
        assert_eq!(w.for_period(400_000).spin_margin_ns, 200_000, "2.5 kHz: exactly half");
        assert_eq!(w.for_period(200_000).spin_margin_ns, 100_000, "5 kHz");
        assert_eq!(w.for_period(100_000).spin_margin_ns, 50_000, "10 kHz");
        assert_eq!(w.for_period(0), w, "no period (ping-pongs): unchanged");
        // A scenario's margin (µs) is capped at half the period as well, and rounded to the ns.
        let r = WaitStrategy::for_realtime(WaitKind::Hybrid, 200.0, 100_000);
        assert_eq!((r.kind, r.spin_margin_ns), (WaitKind::Hybrid, 50_000), "the scenario's margin, capped");
        assert_eq!(WaitStrategy::for_realtime(WaitKind::Spin, 12.3456, 1_000_000).spin_margin_ns, 12_346, "to the ns");
        // Kind and nap are kept.
        let s = WaitStrategy::new(WaitKind::Sleep).for_period(100_000);
        assert_eq!((s.kind, s.poll_nap_ns), (WaitKind::Sleep, 20_000));
    }

    /// The slack is set on the calling thread and read back; a thread it starts inherits it.
    #[test]
    fn setup_sets_the_timer_slack_and_threads_inherit_it() {
        std::thread::spawn(|| {
            let s = setup_realtime(None, None, false);
            assert_eq!(s.timer_slack_ns, Some(TIMER_SLACK_NS), "{:?}", s.warnings);
            let inherited = std::thread::spawn(|| {
                // SAFETY: plain prctl.
                unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) }
            })
            .join()
            .unwrap();
            assert_eq!(inherited, TIMER_SLACK_NS as libc::c_int);
        })
        .join()
        .unwrap();
    }

    #[test]
    fn clock_is_monotonic_and_waits_do_not_return_early() {
        for kind in [WaitKind::Spin, WaitKind::Sleep, WaitKind::Hybrid] {
            let w = WaitStrategy::new(kind);
            let target = now_ns() + 300_000;
            let woke = w.wait_until(target);
            assert!(woke >= target, "{kind}");
            assert!(now_ns() >= woke);
        }
        assert_eq!("hybrid".parse::<WaitKind>(), Ok(WaitKind::Hybrid));
        assert!("nap".parse::<WaitKind>().is_err());
    }
}
