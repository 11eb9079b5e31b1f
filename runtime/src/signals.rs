//! SIGINT/SIGTERM as a flag that loops poll (an atomic load; no syscall).

use std::sync::atomic::{AtomicBool, Ordering};

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

/// Installs the handler for SIGINT and SIGTERM (and ignores SIGPIPE).
pub fn install() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        let handler = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
        libc::signal(libc::SIGPIPE, libc::SIG_IGN);
    }
}

extern "C" fn on_child(_: libc::c_int) {}

/// Makes a child's death interrupt [`sleep_until_ns_or_signal`] (a SIGCHLD handler that does
/// nothing; SIGCHLD is otherwise ignored by default and would not wake a sleep).
pub fn wake_on_child_exit() {
    // SAFETY: an empty handler is async-signal-safe.
    unsafe {
        let mut sa: libc::sigaction = std::mem::zeroed();
        sa.sa_sigaction = on_child as extern "C" fn(libc::c_int) as libc::sighandler_t;
        // SA_RESTART restarts other interrupted calls; clock_nanosleep never restarts (signal(7)).
        sa.sa_flags = libc::SA_NOCLDSTOP | libc::SA_RESTART;
        libc::sigemptyset(&mut sa.sa_mask);
        libc::sigaction(libc::SIGCHLD, &sa, std::ptr::null_mut());
    }
}

/// Sleeps until `t_ns` (CLOCK_MONOTONIC), or less when a signal arrives (SIGCHLD with
/// [`wake_on_child_exit`], SIGINT, SIGTERM): the supervisor's long drain interval then does
/// not delay noticing a dead child or a stop request.
pub fn sleep_until_ns_or_signal(t_ns: u64) {
    let ts = libc::timespec { tv_sec: (t_ns / 1_000_000_000) as libc::time_t, tv_nsec: (t_ns % 1_000_000_000) as _ };
    // SAFETY: valid timespec; a null remainder is allowed with TIMER_ABSTIME.
    unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) };
}

/// Whether SIGINT or SIGTERM arrived.
#[inline]
pub fn stop_requested() -> bool {
    STOP.load(Ordering::Relaxed)
}

/// The flag SIGINT and SIGTERM set, for code that takes a stop as an `AtomicBool` (the
/// in-process link's wait for the other host).
pub fn stop_flag() -> &'static AtomicBool {
    &STOP
}
