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

use tsm_model::robustness::{Disturbance, Sensor};
use tsm_model::scenario::Scenario;

use crate::simulate::TraceRow;

/// What fills the columns of rows that do not carry them, and the payload events whose
/// transients summary.json reports.
#[derive(Debug, Clone)]
pub struct RobustColumns<const N: usize> {
    disturbance: Option<Disturbance<N>>,
    sensor: Option<Sensor<N>>,
    /// (payload index, attach, tick), in tick order.
    payload_events: Vec<(usize, bool, u64)>,
}

impl<const N: usize> RobustColumns<N> {
    /// The columns of `scenario` (none without `[[disturbance]]` and `[sensor]`).
    pub fn of_scenario(scenario: &Scenario) -> Self {
        let mut payload_events = Vec::new();
        for (i, p) in scenario.payloads.iter().enumerate() {
            let (start, end) = tsm_model::scenario::window_ticks(p.t, p.until, scenario.dt);
            payload_events.push((i, true, start));
            if end < scenario.tick_count() {
                payload_events.push((i, false, end));
            }
        }
        payload_events.sort_by_key(|&(i, _, k)| (k, i));
        Self { disturbance: Disturbance::of_scenario(scenario), sensor: Sensor::of_scenario(scenario), payload_events }
    }

    /// No columns.
    pub fn none() -> Self {
        Self { disturbance: None, sensor: None, payload_events: Vec::new() }
    }

    /// The payload events, as (payload index, attach, tick) in tick order.
    pub fn payload_events(&self) -> &[(usize, bool, u64)] {
        &self.payload_events
    }

    /// The header's part (`,d1..,dN`, `,qm1..,qmN,qdm1..,qdmN`).
    pub fn header(&self) -> String {
        header(N, self.disturbance.is_some(), self.sensor.is_some())
    }

    /// Whether [`Self::fill`] has anything to add (a disturbance or a sensor).
    pub fn fills(&self) -> bool {
        self.disturbance.is_some() || self.sensor.is_some()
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
