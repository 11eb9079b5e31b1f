//! The metrics of one sweep case, from its trace.

use serde::{Deserialize, Serialize};
use tsm_model::outcome::Fault;

use crate::output::nan::lossy;
use crate::simulate::Trace;

/// A run whose max‖e‖ after 2 s reaches this is counted as diverged, rad.
pub const DIVERGED_RAD: f64 = 1.0;

/// Band of `settling_time_s`, rad (as summary.json's).
pub const SETTLING_BAND: f64 = crate::output::summary::SETTLING_BAND;

/// How a case ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Outcome {
    /// Ran to its end with max‖e‖ after 2 s below [`DIVERGED_RAD`].
    Ok,
    /// A fault that is a divergence ([`Fault::is_divergence`]: the state or the torque
    /// stopped being finite, the arm left its envelope) stopped it, or max‖e‖ after 2 s ≥
    /// [`DIVERGED_RAD`].
    Diverged,
    /// Another fault stopped it early (a safety stop of the stack).
    SafetyStop,
}

impl Outcome {
    /// The name in sweep.csv.
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Ok => "ok",
            Outcome::Diverged => "diverged",
            Outcome::SafetyStop => "safety-stop",
        }
    }
}

/// Round-trip percentiles of a real-time case, ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RoundTrip {
    /// Median.
    pub p50: u64,
    /// 99th percentile.
    pub p99: u64,
    /// Largest.
    pub max: u64,
}

/// One case's metrics (sweep.csv's columns after the varied keys). It reads back with serde
/// as well (a number that was not finite, written as `null`, reads as NaN, or as `None` where
/// the field is optional).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseMetrics {
    /// max |eᵢ| over t ≥ 2 s, rad, per joint (null for a run that ended before).
    #[serde(deserialize_with = "lossy")]
    pub max_abs_e_after_2s: Option<Vec<f64>>,
    /// max ‖e‖₂ over t ≥ 2 s, rad.
    pub max_e_norm_after_2s: Option<f64>,
    /// RMS of ‖e‖₂ over the whole run, rad.
    #[serde(deserialize_with = "lossy")]
    pub rms_e: f64,
    /// 99th percentile of ‖u‖∞ over t ≥ 2 s (the torque applied to the plant), N·m.
    pub p99_abs_u: Option<f64>,
    /// Chattering index: mean of ‖u(k) − u(k−1)‖∞ over t ≥ 2 s (torque applied), N·m per tick.
    pub chatter: Option<f64>,
    /// First time after which ‖e‖∞ < 0.01 rad for the rest of the run, s.
    pub settling_time_s: Option<f64>,
    /// Deadline misses (0 in simulate and lockstep).
    pub deadline_misses: u64,
    /// Rows of the trace.
    pub ticks: u64,
    /// How the case ended.
    pub outcome: Outcome,
    /// Why it stopped early, if it did: the text of `stop`.
    pub stop_reason: Option<String>,
    /// The fault that stopped it early, typed (summary.json's `outcome.fault`).
    pub stop: Option<Fault>,
    /// Real time: the round trip state sent → torque received.
    pub roundtrip_ns: Option<RoundTrip>,
}

/// Why a trace.csv gives no [`Series`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SeriesError {
    /// The file is empty.
    #[error("empty trace.csv")]
    Empty,
    /// The header has no `t`.
    #[error("no t column")]
    NoTime,
    /// The header lacks the error or the torque columns.
    #[error("trace.csv lacks e or u columns")]
    NoErrorOrTorque,
}

/// A trace reduced to what the metrics need: per tick `t`, `e` and the torque applied.
#[derive(Debug, Clone, Default)]
pub struct Series {
    /// Joints.
    pub dof: usize,
    /// Times, s.
    pub t: Vec<f64>,
    /// Errors, `dof` per tick.
    pub e: Vec<f64>,
    /// Torque applied (with a link, `ua`; else `u`), `dof` per tick.
    pub u: Vec<f64>,
}

impl Series {
    /// The series of a trace.
    pub fn of<const N: usize>(trace: &Trace<N>) -> Self {
        let mut s = Series {
            dof: N,
            t: Vec::with_capacity(trace.rows.len()),
            e: Vec::with_capacity(N * trace.rows.len()),
            u: Vec::with_capacity(N * trace.rows.len()),
        };
        for r in &trace.rows {
            s.t.push(r.t);
            s.e.extend(r.e.iter());
            match &r.link {
                Some(l) => s.u.extend(l.u_applied.iter()),
                None => s.u.extend(r.u.iter()),
            }
        }
        s
    }

    /// The series of a trace.csv's text (columns `t`, `e1..eN`, and `ua1..uaN` or `u1..uN`).
    pub fn parse_csv(text: &str) -> Result<Self, SeriesError> {
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().ok_or(SeriesError::Empty)?.split(',').collect();
        let col = |name: &str| header.iter().position(|h| *h == name);
        let dof = (1..).take_while(|j| col(&format!("e{j}")).is_some()).count();
        let t = col("t").ok_or(SeriesError::NoTime)?;
        let e: Vec<usize> = (1..=dof).filter_map(|j| col(&format!("e{j}"))).collect();
        let prefix = if col("ua1").is_some() { "ua" } else { "u" };
        let u: Vec<usize> = (1..=dof).filter_map(|j| col(&format!("{prefix}{j}"))).collect();
        if u.len() != dof || dof == 0 {
            return Err(SeriesError::NoErrorOrTorque);
        }
        let mut s = Series { dof, ..Series::default() };
        for line in lines {
            let f: Vec<&str> = line.split(',').collect();
            let num = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(f64::NAN);
            s.t.push(num(t));
            s.e.extend(e.iter().map(|&i| num(i)));
            s.u.extend(u.iter().map(|&i| num(i)));
        }
        Ok(s)
    }
}

fn nearest_rank(v: &mut [f64], p: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    Some(crate::output::summary::quantile(v, p))
}

impl CaseMetrics {
    /// The metrics of `s`; `stop`: the fault that ended the run early, if one did.
    pub fn of(s: &Series, stop: Option<Fault>, deadline_misses: u64, roundtrip_ns: Option<RoundTrip>) -> Self {
        let n = s.dof;
        let after = |t: f64| t >= 2.0 - 1e-9;
        let mut max_e: Option<Vec<f64>> = None;
        let mut max_norm: Option<f64> = None;
        let (mut sq, mut late_u, mut dus) = (0.0, Vec::new(), Vec::new());
        let mut settled_since = None;
        for (k, &t) in s.t.iter().enumerate() {
            let e = &s.e[k * n..(k + 1) * n];
            let u = &s.u[k * n..(k + 1) * n];
            let norm2: f64 = e.iter().map(|v| v * v).sum();
            sq += norm2;
            let inf = e.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
            if inf < SETTLING_BAND && inf.is_finite() {
                settled_since.get_or_insert(t);
            } else {
                settled_since = None;
            }
            if after(t) {
                let m = max_e.get_or_insert_with(|| vec![0.0; n]);
                for (m, v) in m.iter_mut().zip(e) {
                    *m = if v.is_finite() { m.max(v.abs()) } else { f64::INFINITY };
                }
                let nm = if norm2.is_finite() { norm2.sqrt() } else { f64::INFINITY };
                max_norm = Some(max_norm.map_or(nm, |m: f64| m.max(nm)));
                late_u.push(u.iter().fold(0.0_f64, |m, v| m.max(v.abs())));
                if k > 0 {
                    let prev = &s.u[(k - 1) * n..k * n];
                    dus.push(u.iter().zip(prev).fold(0.0_f64, |m, (a, b)| m.max((a - b).abs())));
                }
            }
        }
        let rms_e = if s.t.is_empty() { f64::NAN } else { (sq / s.t.len() as f64).sqrt() };
        // A non-finite state or torque, or the envelope left: the loop went unstable.
        let diverged_stop = stop.as_ref().is_some_and(Fault::is_divergence);
        let outcome = if diverged_stop || max_norm.is_some_and(|m| m.is_nan() || m >= DIVERGED_RAD) {
            Outcome::Diverged
        } else if stop.is_some() {
            Outcome::SafetyStop
        } else {
            Outcome::Ok
        };
        let chatter = if dus.is_empty() { None } else { Some(dus.iter().sum::<f64>() / dus.len() as f64) };
        CaseMetrics {
            max_abs_e_after_2s: max_e,
            max_e_norm_after_2s: max_norm,
            rms_e,
            p99_abs_u: nearest_rank(&mut late_u, 0.99),
            chatter,
            settling_time_s: settled_since,
            deadline_misses,
            ticks: s.t.len() as u64,
            outcome,
            stop_reason: stop.as_ref().map(Fault::to_string),
            stop,
            roundtrip_ns,
        }
    }

    /// Whether the case tracks within `tolerance` rad (max‖e‖ after 2 s) and ran to its end.
    pub fn within(&self, tolerance: f64) -> bool {
        self.outcome == Outcome::Ok && self.max_e_norm_after_2s.is_some_and(|m| m <= tolerance)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tsm_model::outcome::{RemoteLoss, SafeStopCause};

    fn tracking() -> Series {
        let t: Vec<f64> = (0..400).map(|k| k as f64 * 0.01).collect();
        Series { dof: 1, e: vec![1e-4; t.len()], u: vec![0.5; t.len()], t }
    }

    #[test]
    fn a_case_diverges_by_the_faults_variant_not_its_text() {
        let s = tracking();
        assert_eq!(CaseMetrics::of(&s, None, 0, None).outcome, Outcome::Ok);
        for f in [
            Fault::NonFiniteTorque { tick: 3 },
            Fault::NonFiniteState { tick: 3 },
            Fault::EnvelopeLeft { tick: 3 },
            Fault::PlantSafeStop { cause: SafeStopCause::Envelope, from_tick: 3, at_tick: 9 },
        ] {
            assert_eq!(CaseMetrics::of(&s, Some(f.clone()), 0, None).outcome, Outcome::Diverged, "{f}");
        }
        // A plant that died reporting a non-finite state in its own words is a safety stop.
        let died = Fault::PlantDied { tick: 3, exit: "exit status: 1".into(), detail: "state not finite".into() };
        let m = CaseMetrics::of(&s, Some(died.clone()), 0, None);
        assert_eq!((m.outcome, m.stop_reason.as_deref()), (Outcome::SafetyStop, Some(died.to_string().as_str())));
        let lost = Fault::RemoteLost { tick: 1, why: RemoteLoss::LinkProcExited { status: "envelope".into() } };
        assert_eq!(CaseMetrics::of(&s, Some(lost), 0, None).outcome, Outcome::SafetyStop);
    }

    #[test]
    fn metrics_read_back_as_they_were_written() {
        let mut s = tracking();
        let m = CaseMetrics::of(&s, Some(Fault::ConsecutiveMisses { max: 5, from_tick: 2 }), 7, None);
        let back: CaseMetrics = serde_json::from_str(&serde_json::to_string(&m).unwrap()).unwrap();
        assert_eq!(back, m);
        // Infinite errors are written as null and read as NaN.
        s.e[399] = f64::INFINITY;
        let m = CaseMetrics::of(&s, None, 0, None);
        let back: CaseMetrics = serde_json::from_str(&serde_json::to_string(&m).unwrap()).unwrap();
        assert_eq!(back.outcome, Outcome::Diverged);
        assert!(back.rms_e.is_nan() && back.max_abs_e_after_2s.is_some_and(|v| v[0].is_nan()));
    }
}
