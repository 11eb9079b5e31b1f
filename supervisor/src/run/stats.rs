//! Latency statistics of a run, aggregated with hdrhistogram off the hot path (from the
//! records the plant publishes).

use hdrhistogram::Histogram;
use tsm_wire::ipc::{TickRecord, WirePercentiles};

use super::recent::RecentWindow;
use crate::output::summary::Percentiles;

/// The histograms of one run, ns.
pub struct RunHistograms {
    /// State sent → torque received by the plant.
    pub roundtrip: Histogram<u64>,
    /// Wake-up lateness against the ideal tick time (real-time only).
    pub lateness: Histogram<u64>,
    /// Law step time.
    pub compute: Histogram<u64>,
    /// State sent → received by the controller.
    pub state_oneway: Histogram<u64>,
    /// Torque sent → received by the plant.
    pub torque_oneway: Histogram<u64>,
    /// The last second of ticks and the last tick's |e|, |u| (`supervisor top`).
    pub recent: RecentWindow,
}

use crate::output::summary::new_histogram as hist;

impl Default for RunHistograms {
    fn default() -> Self {
        Self {
            roundtrip: hist(),
            lateness: hist(),
            compute: hist(),
            state_oneway: hist(),
            torque_oneway: hist(),
            recent: RecentWindow::default(),
        }
    }
}

impl RunHistograms {
    /// Adds one tick's timings (`realtime`: whether lateness applies).
    pub fn add<const N: usize>(&mut self, r: &TickRecord<N>, realtime: bool) {
        self.recent.push(r, realtime);
        if realtime {
            self.lateness.saturating_record(r.t_wake_ns.saturating_sub(r.t_ideal_ns).max(1));
        }
        if r.t_torque_received_ns != 0 {
            self.roundtrip.saturating_record(r.t_torque_received_ns.saturating_sub(r.t_state_sent_ns).max(1));
            self.compute.saturating_record(r.compute_ns.max(1));
            self.state_oneway.saturating_record(r.t_state_received_ns.saturating_sub(r.t_state_sent_ns).max(1));
            self.torque_oneway.saturating_record(r.t_torque_received_ns.saturating_sub(r.t_torque_sent_ns).max(1));
        }
    }
}

/// Percentiles for the wire.
pub fn wire(h: &Histogram<u64>) -> WirePercentiles {
    let p = Percentiles::of(h);
    WirePercentiles { values: [p.p50, p.p90, p.p99, p.p999, p.p9999, p.max], count: p.count }
}

/// Percentiles from the wire.
pub fn from_wire(w: &WirePercentiles) -> Percentiles {
    let v = w.values;
    Percentiles { p50: v[0], p90: v[1], p99: v[2], p999: v[3], p9999: v[4], max: v[5], count: w.count }
}

/// A plain-text table of percentiles (µs), one row per metric.
pub fn table(rows: &[(&str, Percentiles)]) -> String {
    let mut s = format!(
        "{:<16} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10} {:>9}\n",
        "metric (µs)", "p50", "p90", "p99", "p99.9", "p99.99", "max", "samples"
    );
    let us = |v: u64| format!("{:.1}", v as f64 / 1e3);
    for (name, p) in rows {
        s.push_str(&format!(
            "{:<16} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10} {:>9}\n",
            name,
            us(p.p50),
            us(p.p90),
            us(p.p99),
            us(p.p999),
            us(p.p9999),
            us(p.max),
            p.count
        ));
    }
    s
}

/// CPU time of this process alone (user + system, all its threads, its children excluded), s.
/// From getrusage(RUSAGE_SELF), which the kernel gives to the microsecond; /proc/self/stat has
/// the same figure in clock ticks (10 ms at CONFIG_HZ=100), too coarse for a supervisor that
/// uses about 10 ms per second.
pub fn own_cpu_seconds() -> Option<f64> {
    // SAFETY: a zeroed rusage is a valid out-parameter.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: valid pointer to a rusage.
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return None;
    }
    let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    Some(s(u.ru_utime) + s(u.ru_stime))
}

/// The process's CPU time over one span (from [`CpuSpan::start`] to [`CpuSpan::stop`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct CpuSpan {
    started: Option<f64>,
    stopped: Option<f64>,
}

impl CpuSpan {
    /// The span starts now.
    pub fn start(&mut self) {
        self.started = own_cpu_seconds();
    }

    /// The span ends now.
    pub fn stop(&mut self) {
        self.stopped = own_cpu_seconds();
    }

    /// The CPU time between start and stop, s; NaN if either is unknown.
    pub fn seconds(&self) -> f64 {
        match (self.started, self.stopped) {
            (Some(a), Some(b)) => (b - a).max(0.0),
            _ => f64::NAN,
        }
    }
}

#[cfg(test)]
mod cpu_tests {
    /// The figure moves in steps far finer than a 10 ms clock tick.
    #[test]
    fn own_cpu_time_is_finer_than_a_clock_tick() {
        let a = super::own_cpu_seconds().unwrap();
        let t = std::time::Instant::now();
        let mut x = 0_u64;
        let b = loop {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
            let b = super::own_cpu_seconds().unwrap();
            if b > a || t.elapsed() > std::time::Duration::from_secs(5) {
                break b;
            }
        };
        assert!(b > a && b - a < 0.002, "{a} → {b}");
    }

    /// A span counts the CPU time inside it, not before it; an unfinished one is unknown.
    #[test]
    fn a_span_counts_only_its_own_time() {
        let busy = |ms: u64| {
            let t = std::time::Instant::now();
            let mut x = 0_u64;
            while t.elapsed() < std::time::Duration::from_millis(ms) {
                x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
            }
        };
        busy(30);
        let mut span = super::CpuSpan::default();
        assert!(span.seconds().is_nan());
        span.start();
        assert!(span.seconds().is_nan());
        busy(10);
        span.stop();
        let (inside, all) = (span.seconds(), super::own_cpu_seconds().unwrap());
        assert!(inside > 0.0 && inside < all, "{inside} of {all}");
        assert!(all - inside >= 0.01, "the 30 ms before the span are outside it: {inside} of {all}");
    }
}
