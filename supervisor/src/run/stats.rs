//! Latency statistics of a run, aggregated with hdrhistogram off the hot path (from the
//! records the plant publishes).

use hdrhistogram::Histogram;
use shared_types::ipc::{TickRecord, WirePercentiles};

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
}

use crate::output::summary::new_histogram as hist;

impl Default for RunHistograms {
    fn default() -> Self {
        Self { roundtrip: hist(), lateness: hist(), compute: hist(), state_oneway: hist(), torque_oneway: hist() }
    }
}

impl RunHistograms {
    /// Adds one tick's timings (`realtime`: whether lateness applies).
    pub fn add<const N: usize>(&mut self, r: &TickRecord<N>, realtime: bool) {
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

/// CPU time of this process alone (utime + stime of /proc/self/stat, its children excluded), s.
pub fn own_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name (which may hold spaces) start after the last ')'.
    let rest = &stat[stat.rfind(')')? + 2..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // rest starts at field 3 (state): utime is field 14, stime field 15.
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    (hz > 0).then(|| (utime + stime) / hz as f64)
}
