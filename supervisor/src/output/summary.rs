//! `summary.json`: the figures of merit of one run.

use std::path::Path;

use serde::Serialize;

use super::{io_err, OutputError};
use crate::simulate::Trace;
use shared_types::LawId;

/// A histogram for ns values from 1 ns to 100 s at 3 significant digits (0.1 %); larger values
/// are clamped by `saturating_record`.
pub fn new_histogram() -> hdrhistogram::Histogram<u64> {
    hdrhistogram::Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("valid histogram bounds")
}

/// Percentiles of a latency distribution, ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize, Default)]
pub struct Percentiles {
    /// Median.
    pub p50: u64,
    /// 90th percentile.
    pub p90: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// 99.99th percentile.
    pub p9999: u64,
    /// Maximum.
    pub max: u64,
    /// Number of samples (a p99.99 needs well over 10⁴ to mean anything).
    #[serde(default)]
    pub count: u64,
}

impl Percentiles {
    /// The six figures in order p50, p90, p99, p99.9, p99.99, max.
    pub fn values(&self) -> [u64; 6] {
        [self.p50, self.p90, self.p99, self.p999, self.p9999, self.max]
    }

    /// Whether p50 ≤ p90 ≤ p99 ≤ p99.9 ≤ p99.99 ≤ max.
    pub fn ordered(&self) -> bool {
        self.values().windows(2).all(|w| w[0] <= w[1])
    }

    /// The percentiles of an hdrhistogram.
    pub fn of(h: &hdrhistogram::Histogram<u64>) -> Self {
        if h.is_empty() {
            return Self::default();
        }
        Self {
            p50: h.value_at_quantile(0.50),
            p90: h.value_at_quantile(0.90),
            p99: h.value_at_quantile(0.99),
            p999: h.value_at_quantile(0.999),
            p9999: h.value_at_quantile(0.9999),
            max: h.max(),
            count: h.len(),
        }
    }
}

/// A law switch and its transient.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SwitchReport {
    /// First tick of the new law.
    pub tick: u64,
    /// Its time, s.
    pub t: f64,
    /// Law before.
    pub from: LawId,
    /// Law after.
    pub to: LawId,
    /// |u(k) − u(k−1)| at the switch tick, N·m.
    pub torque_jump: Vec<f64>,
    /// max |eᵢ| over the second after the switch, rad.
    pub max_abs_error_next_1s: Vec<f64>,
    /// max |eᵢ| over the second before the switch, rad (for comparison).
    pub max_abs_error_prev_1s: Vec<f64>,
}

/// What only `supervisor run` measures.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct RunStats {
    /// `lockstep` or `realtime`.
    pub run_mode: String,
    /// Stack name.
    pub name: String,
    /// Tick rate, Hz.
    pub rate_hz: f64,
    /// Deadline used by the plant, ns after the tick start (real-time).
    pub deadline_ns: Option<u64>,
    /// Round trip state published → torque received by the plant.
    pub latency_ns: Percentiles,
    /// Tick lateness against the ideal schedule (real-time only; empty in lockstep).
    pub tick_jitter_ns: Percentiles,
    /// Controller compute time (law step).
    pub compute_ns: Percentiles,
    /// State one-way latency (plant send → controller receive).
    pub state_oneway_ns: Percentiles,
    /// Torque one-way latency (controller send → plant receive).
    pub torque_oneway_ns: Percentiles,
    /// Misses by kind.
    pub misses_no_torque: u64,
    /// Misses by kind.
    pub misses_non_finite: u64,
    /// Ticks on which a fallback torque was applied.
    pub fallback_ticks: u64,
    /// Torques discarded because they answered another tick.
    pub stale_torques: u64,
    /// Torques discarded as repeats.
    pub duplicate_torques: u64,
    /// Ticks the supervisor never received a record of (counted, never silently dropped).
    pub records_lost: u64,
    /// What the children reported of their set-up (pinning, FIFO, mlock, deadline).
    pub rt: std::collections::BTreeMap<String, String>,
    /// Heap allocations in the steady-state loops (tick 1 on), as the children counted them.
    pub steady_state_allocations: std::collections::BTreeMap<String, u64>,
    /// Samples the children sent over the same span: iceoryx2 0.10 allocates once per send,
    /// so `steady_state_allocations − iceoryx2_sends` is what tsm-rt's own code allocated.
    pub iceoryx2_sends: std::collections::BTreeMap<String, u64>,
    /// Why the run ended: `completed`, `stop command`, `signal`, or a fault.
    pub ended_by: String,
}

/// Final adaptive estimates of both laws.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FinalEstimates {
    /// `k̂1..k̂7`.
    pub k_hat: [f64; 7],
    /// `b̂0..b̂2`.
    pub b_hat: [f64; 3],
}

/// The contents of `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Scenario name.
    pub scenario: String,
    /// `simulate` or `run`.
    pub mode: String,
    /// Tick length, s.
    pub dt: f64,
    /// Rows in trace.csv.
    pub ticks: u64,
    /// Law switches that took effect, with their transients.
    pub law_switches: Vec<SwitchReport>,
    /// Joints of the arm (the length of every per-joint array).
    pub dof: usize,
    /// max |eᵢ| over t ≥ 2 s, rad, per joint (null when the run is shorter).
    pub max_abs_error_after_2s: Option<Vec<f64>>,
    /// max |uᵢ| over the run, N·m, per joint.
    pub max_abs_torque: Vec<f64>,
    /// 99th percentile of |uᵢ| over t ≥ 2 s, N·m (robust against the single-tick spikes of
    /// the terminal-sliding singularity).
    pub p99_abs_torque_after_2s: Option<Vec<f64>>,
    /// First time after which |eᵢ| < 0.01 rad for the rest of the run, s, per joint.
    pub settling_time_s: Vec<Option<f64>>,
    /// Ticks whose torque the limit clipped.
    pub saturation_ticks: u64,
    /// Deadline misses (always 0 in lockstep).
    pub deadline_misses: u64,
    /// Adaptive estimates after the last tick.
    pub final_estimates: FinalEstimates,
    /// Null, or why the run stopped early.
    pub safety_stop: Option<String>,
    /// Every fault of the run: tick, kind, detail, reaction, detection time.
    pub faults: Vec<crate::run::faults::FaultReport>,
    /// `supervisor run` only.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub run: Option<RunStats>,
    /// Scenarios with a `[link]` only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub link: Option<LinkSummary>,
}

/// What the emulated `[link]` did over the run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LinkSummary {
    /// Torques lost.
    pub lost: u64,
    /// Torques discarded because a newer one arrived no later.
    pub discarded: u64,
    /// Ticks before the first arrival (the link's zero fallback acted).
    pub ticks_without_torque: u64,
    /// Largest age of a torque applied, ticks.
    pub max_age: Option<u32>,
}

impl LinkSummary {
    /// The link totals of a trace's rows, if it has a link.
    pub fn of<const N: usize>(trace: &Trace<N>) -> Option<Self> {
        trace.rows.first()?.link?;
        let mut s = LinkSummary { lost: 0, discarded: 0, ticks_without_torque: 0, max_age: None };
        for l in trace.rows.iter().filter_map(|r| r.link) {
            s.lost += u64::from(l.lost);
            s.discarded += u64::from(l.discarded);
            s.ticks_without_torque += u64::from(l.age.is_none());
            s.max_age = s.max_age.max(l.age);
        }
        Some(s)
    }
}

/// Error band used for `settling_time_s`, rad.
pub const SETTLING_BAND: f64 = 0.01;

/// The p-quantile (nearest rank) of `v`, which it sorts.
pub fn quantile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let rank = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len());
    v[rank - 1]
}

impl Summary {
    /// The summary of a trace.
    pub fn of<const N: usize>(trace: &Trace<N>, scenario: &str, mode: &str) -> Self {
        let after = |t: f64| t >= 2.0 - 1e-9;
        let mut max_err: Option<Vec<f64>> = None;
        let mut max_u = vec![0.0_f64; N];
        let mut late_u: Vec<Vec<f64>> = vec![Vec::new(); N];
        let mut settled_since: Vec<Option<f64>> = vec![None; N];
        for r in &trace.rows {
            for j in 0..N {
                max_u[j] = max_u[j].max(r.u[j].abs());
                if after(r.t) {
                    let m = max_err.get_or_insert_with(|| vec![0.0; N]);
                    m[j] = m[j].max(r.e[j].abs());
                    late_u[j].push(r.u[j].abs());
                }
                if r.e[j].abs() < SETTLING_BAND {
                    settled_since[j].get_or_insert(r.t);
                } else {
                    settled_since[j] = None;
                }
            }
        }
        let p99 =
            if late_u[0].is_empty() { None } else { Some(late_u.iter_mut().map(|v| quantile(v, 0.99)).collect()) };
        let last = trace.rows.last();
        let est = last.map(|r| r.estimates).unwrap_or_default();
        Summary {
            scenario: scenario.to_string(),
            mode: mode.to_string(),
            dt: trace.dt,
            ticks: trace.rows.len() as u64,
            dof: N,
            law_switches: trace.switches.iter().map(|sw| switch_report(trace, sw)).collect(),
            max_abs_error_after_2s: max_err,
            max_abs_torque: max_u,
            p99_abs_torque_after_2s: p99,
            settling_time_s: settled_since,
            saturation_ticks: trace.rows.iter().filter(|r| r.saturated).count() as u64,
            deadline_misses: trace
                .rows
                .iter()
                .filter(|r| r.run.is_some_and(|x| x.miss != shared_types::ipc::MissCode::NONE))
                .count() as u64,
            final_estimates: FinalEstimates { k_hat: est.k_hat, b_hat: est.b_hat },
            safety_stop: trace.safety_stop.as_ref().map(|s| s.reason.clone()),
            faults: Vec::new(),
            run: None,
            link: LinkSummary::of(trace),
        }
    }

    /// Writes `summary.json` (pretty-printed).
    pub fn write(&self, path: &Path) -> Result<(), OutputError> {
        let text = serde_json::to_string_pretty(self)
            .map_err(|source| OutputError::Json { path: path.to_path_buf(), source })?;
        std::fs::write(path, text + "\n").map_err(io_err(path))
    }
}

/// The transient of one switch, from the trace.
fn switch_report<const N: usize>(trace: &Trace<N>, sw: &crate::simulate::LawSwitch) -> SwitchReport {
    let k = sw.tick as usize;
    let rows = &trace.rows;
    let jump = match (k.checked_sub(1).and_then(|p| rows.get(p)), rows.get(k)) {
        (Some(a), Some(b)) => (0..N).map(|j| (b.u[j] - a.u[j]).abs()).collect(),
        _ => vec![0.0; N],
    };
    let second = (1.0 / trace.dt).round() as usize;
    let band = |from: usize, to: usize| -> Vec<f64> {
        let mut m = vec![0.0_f64; N];
        for r in &rows[from.min(rows.len())..to.min(rows.len())] {
            for (m, e) in m.iter_mut().zip(r.e.iter()) {
                *m = m.max(e.abs());
            }
        }
        m
    };
    SwitchReport {
        tick: sw.tick,
        t: sw.tick as f64 * trace.dt,
        from: sw.from,
        to: sw.to,
        torque_jump: jump,
        max_abs_error_next_1s: band(k, k + second),
        max_abs_error_prev_1s: band(k.saturating_sub(second), k),
    }
}

/// A one-line digest of a summary for the terminal.
pub fn one_line(s: &Summary) -> String {
    let list = |v: &[f64], prec: usize, exp: bool| {
        let items: Vec<String> =
            v.iter().map(|x| if exp { format!("{x:.prec$e}") } else { format!("{x:.prec$}") }).collect();
        format!("({})", items.join(", "))
    };
    let err = s.max_abs_error_after_2s.as_deref().map_or("n/a".to_string(), |e| format!("{} rad", list(e, 3, true)));
    format!(
        "{}: {} ticks, max|e| after 2 s {}, max|u| {} N·m, {} law switch(es)",
        s.scenario,
        s.ticks,
        err,
        list(&s.max_abs_torque, 2, false),
        s.law_switches.len()
    )
}
