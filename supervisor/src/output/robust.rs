//! The columns `[[disturbance]]` and `[sensor]` add to trace.csv, after all the others:
//! `d1..dN` (the disturbance `d(t_k)` of (4.4) applied over the row's step), then `qm1..qmN`,
//! `qdm1..qdmN` (the measured state the law saw at the row's tick; `q`, `qd` stay the true
//! state). Each group is there only when the scenario has its section, so a trace without them
//! is unchanged.
//!
//! `simulate` takes the values from the plant node itself. `supervisor run` receives the
//! plant's records, which carry the true state only; it rebuilds the same values from the
//! scenario with the plant's own models ([`Disturbance`], [`Sensor`]), fed each row's tick and
//! true state in tick order, as the plant fed them (the seeded draws come in the same order).
//! The lockstep-against-simulate tests check that the two agree to the bit.

use plant_proc::JointState;
use tsm_model::robustness::{Disturbance, Sensor};
use tsm_model::scenario::Scenario;

use crate::simulate::TraceRow;

/// What fills the columns of rows that do not carry them.
#[derive(Debug, Clone)]
pub struct RobustColumns<const N: usize> {
    disturbance: Option<Disturbance<N>>,
    sensor: Option<Sensor<N>>,
}

impl<const N: usize> RobustColumns<N> {
    /// The columns of `scenario` (none without `[[disturbance]]` and `[sensor]`).
    pub fn of_scenario(scenario: &Scenario) -> Self {
        Self { disturbance: Disturbance::of_scenario(scenario), sensor: Sensor::of_scenario(scenario) }
    }

    /// No columns.
    pub fn none() -> Self {
        Self { disturbance: None, sensor: None }
    }

    /// The header's part (`,d1..,dN`, `,qm1..,qmN,qdm1..,qdmN`).
    pub fn header(&self) -> String {
        header(N, self.disturbance.is_some(), self.sensor.is_some())
    }

    /// `row` with the columns filled where it lacks them (called for every row, in tick
    /// order).
    pub fn fill(&mut self, row: &mut TraceRow<N>) {
        if let (Some(d), None) = (&mut self.disturbance, &row.d) {
            row.d = Some(d.at(row.tick));
        }
        if let (Some(s), None) = (&mut self.sensor, &row.measured) {
            row.measured = Some(s.measure(row.tick, &row.x));
        }
    }
}

/// The header's part for `n` joints with the disturbance's and the sensor's columns.
pub fn header(n: usize, disturbance: bool, sensor: bool) -> String {
    let mut h = String::new();
    let mut group = |prefix: &str| {
        for j in 1..=n {
            h.push_str(&format!(",{prefix}{j}"));
        }
    };
    if disturbance {
        group("d");
    }
    if sensor {
        group("qm");
        group("qdm");
    }
    h
}

/// The measured state of a row, for a caller that has it (the plant node's state sample).
pub fn measured<const N: usize>(q: [f64; N], qd: [f64; N]) -> JointState<N> {
    JointState { q: q.into(), qd: qd.into() }
}
