//! Latency margins: for every combination of the other varied keys, the largest value of the
//! margin key (a delay or a jitter) up to which every case tracks within the tolerance, and the
//! smallest at which the run diverges.

use serde::{Deserialize, Serialize};

use super::grid::Axis;
use super::metrics::{CaseMetrics, Outcome};

/// The keys a margin is taken over, in order of preference.
pub const MARGIN_KEYS: [&str; 2] = ["link.delay_us", "link.jitter_us"];

/// Where a group's tolerance came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ToleranceBasis {
    /// `--tolerance-rad`.
    Absolute,
    /// 10× max‖e‖ after 2 s of the group's case at margin value 0.
    TenTimesZero,
    /// 10× that of the group's smallest margin value (the group has no 0).
    TenTimesSmallest,
    /// The reference case has no error after 2 s (it ended early or is shorter than 2 s).
    Undefined,
}

/// The margin of one combination of the other keys.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Margin {
    /// The other keys and their values.
    pub others: Vec<(String, String)>,
    /// The margin key.
    pub key: String,
    /// max‖e‖ after 2 s allowed, rad.
    pub tolerance_rad: Option<f64>,
    /// How it was set.
    pub tolerance_basis: ToleranceBasis,
    /// max‖e‖ after 2 s of the reference case (margin value 0, or the smallest), rad.
    pub reference_error_rad: Option<f64>,
    /// The largest value up to which every case (from the smallest) is within the tolerance.
    pub largest_within_tolerance: Option<f64>,
    /// The smallest value at which the run diverged.
    pub smallest_diverged: Option<f64>,
    /// Values swept in this group.
    pub values: usize,
}

/// Which axis margins are taken over: the first varied delay or jitter, else the first
/// numeric axis; `None` when no axis is numeric.
pub fn margin_axis(axes: &[Axis]) -> Option<usize> {
    MARGIN_KEYS
        .iter()
        .find_map(|k| axes.iter().position(|a| a.key == *k && a.numeric()))
        .or_else(|| axes.iter().position(Axis::numeric))
}

/// The margins over axis `m` for cases `cases` (value indices) with metrics `metrics`.
pub fn margins(
    axes: &[Axis],
    m: usize,
    cases: &[Vec<usize>],
    metrics: &[CaseMetrics],
    tolerance_rad: Option<f64>,
) -> Vec<Margin> {
    // Groups in order of first appearance.
    let mut groups: Vec<(Vec<usize>, Vec<usize>)> = Vec::new();
    for (i, c) in cases.iter().enumerate() {
        let others: Vec<usize> = c.iter().enumerate().filter(|(a, _)| *a != m).map(|(_, v)| *v).collect();
        match groups.iter_mut().find(|(o, _)| *o == others) {
            Some((_, members)) => members.push(i),
            None => groups.push((others, vec![i])),
        }
    }
    let value = |i: usize| axes[m].numbers[cases[i][m]].expect("numeric margin axis");
    groups
        .into_iter()
        .map(|(_, mut members)| {
            members.sort_by(|a, b| value(*a).total_cmp(&value(*b)));
            let first = members[0];
            let others = axes
                .iter()
                .enumerate()
                .filter(|(a, _)| *a != m)
                .map(|(a, axis)| (axis.key.clone(), axis.values[cases[first][a]].clone()))
                .collect();
            let reference_error = metrics[first].max_e_norm_after_2s.filter(|_| metrics[first].outcome == Outcome::Ok);
            let (tolerance, basis) = match (tolerance_rad, reference_error) {
                (Some(t), _) => (Some(t), ToleranceBasis::Absolute),
                (None, Some(e)) if value(first) == 0.0 => (Some(10.0 * e), ToleranceBasis::TenTimesZero),
                (None, Some(e)) => (Some(10.0 * e), ToleranceBasis::TenTimesSmallest),
                (None, None) => (None, ToleranceBasis::Undefined),
            };
            let mut largest = None;
            if let Some(tol) = tolerance {
                for &i in &members {
                    if !metrics[i].within(tol) {
                        break;
                    }
                    largest = Some(value(i));
                }
            }
            let smallest_diverged =
                members.iter().find(|&&i| metrics[i].outcome == Outcome::Diverged).map(|&i| value(i));
            Margin {
                others,
                key: axes[m].key.clone(),
                tolerance_rad: tolerance,
                tolerance_basis: basis,
                reference_error_rad: reference_error,
                largest_within_tolerance: largest,
                smallest_diverged,
                values: members.len(),
            }
        })
        .collect()
}
