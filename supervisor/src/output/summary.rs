//! `summary.json`: the figures of merit of one run.

use std::path::Path;

use serde::Serialize;

use super::{io_err, OutputError};
use crate::simulate::{LawSwitch, Trace};

/// Percentiles of a latency distribution, ns.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Percentiles {
    /// Median.
    pub p50: u64,
    /// 90th percentile.
    pub p90: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// Maximum.
    pub max: u64,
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
    /// Law switches that took effect.
    pub law_switches: Vec<LawSwitch>,
    /// max |eᵢ| over t ≥ 2 s, rad (null when the run is shorter).
    pub max_abs_error_after_2s: Option<[f64; 2]>,
    /// max |uᵢ| over the run, N·m.
    pub max_abs_torque: [f64; 2],
    /// 99th percentile of |uᵢ| over t ≥ 2 s, N·m (robust against the single-tick spikes of
    /// the terminal-sliding singularity).
    pub p99_abs_torque_after_2s: Option<[f64; 2]>,
    /// First time after which |eᵢ| < 0.01 rad for the rest of the run, s.
    pub settling_time_s: [Option<f64>; 2],
    /// Ticks whose torque the limit clipped.
    pub saturation_ticks: u64,
    /// Deadline misses (always 0 in lockstep).
    pub deadline_misses: u64,
    /// Adaptive estimates after the last tick.
    pub final_estimates: FinalEstimates,
    /// Null, or why the run stopped early.
    pub safety_stop: Option<String>,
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
    pub fn of(trace: &Trace, scenario: &str, mode: &str) -> Self {
        let after = |t: f64| t >= 2.0 - 1e-9;
        let mut max_err: Option<[f64; 2]> = None;
        let mut max_u = [0.0_f64; 2];
        let mut late_u: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
        let mut settled_since: [Option<f64>; 2] = [None, None];
        for r in &trace.rows {
            for j in 0..2 {
                max_u[j] = max_u[j].max(r.u[j].abs());
                if after(r.t) {
                    let m = max_err.get_or_insert([0.0; 2]);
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
        let p99 = if late_u[0].is_empty() {
            None
        } else {
            Some([quantile(&mut late_u[0], 0.99), quantile(&mut late_u[1], 0.99)])
        };
        let last = trace.rows.last();
        let est = last.map(|r| r.estimates).unwrap_or_default();
        Summary {
            scenario: scenario.to_string(),
            mode: mode.to_string(),
            dt: trace.dt,
            ticks: trace.rows.len() as u64,
            law_switches: trace.switches.clone(),
            max_abs_error_after_2s: max_err,
            max_abs_torque: max_u,
            p99_abs_torque_after_2s: p99,
            settling_time_s: settled_since,
            saturation_ticks: trace.rows.iter().filter(|r| r.saturated).count() as u64,
            deadline_misses: 0,
            final_estimates: FinalEstimates { k_hat: est.k_hat, b_hat: est.b_hat },
            safety_stop: trace.safety_stop.as_ref().map(|s| s.reason.clone()),
        }
    }

    /// Writes `summary.json` (pretty-printed).
    pub fn write(&self, path: &Path) -> Result<(), OutputError> {
        let text = serde_json::to_string_pretty(self)
            .map_err(|source| OutputError::Json { path: path.to_path_buf(), source })?;
        std::fs::write(path, text + "\n").map_err(io_err(path))
    }
}

/// A one-line digest of a summary for the terminal.
pub fn one_line(s: &Summary) -> String {
    let err = s.max_abs_error_after_2s.map_or("n/a".to_string(), |e| format!("({:.3e}, {:.3e}) rad", e[0], e[1]));
    format!(
        "{}: {} ticks, max|e| after 2 s {}, max|u| ({:.2}, {:.2}) N·m, {} law switch(es)",
        s.scenario,
        s.ticks,
        err,
        s.max_abs_torque[0],
        s.max_abs_torque[1],
        s.law_switches.len()
    )
}
