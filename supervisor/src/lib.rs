//! The tsm-rt supervisor: runs scenarios, in one process (`simulate`) or as the three-process
//! stack, and writes their records.

#![warn(missing_docs)]

pub mod bench;
pub mod client;
pub mod model;
pub mod output;
pub mod run;
pub mod simulate;
pub mod sweep;

use std::path::Path;

use shared_types::scenario::Scenario;

/// Runs `scenario` in-process and writes `trace.csv`, `summary.json` and `figures/` into `out`.
pub fn simulate_to_dir(scenario: &Scenario, out: &Path) -> Result<output::summary::Summary, output::OutputError> {
    simulate_to_dir_with(scenario, out, true)
}

/// As [`simulate_to_dir`], drawing the figures only when `figures` is set.
pub fn simulate_to_dir_with(
    scenario: &Scenario,
    out: &Path,
    figures: bool,
) -> Result<output::summary::Summary, output::OutputError> {
    output::create_dir(out)?;
    shared_types::with_dof!(scenario.dof(), N => {
        let trace = simulate::try_run::<N>(scenario).map_err(output::OutputError::Setup)?;
        output::write_all(out, &trace, scenario.display_name(), "simulate", figures)
    }, else Err(output::OutputError::Setup(format!("{} joints: tsm-rt is built for 1 to {}", scenario.dof(), shared_types::dof::MAX_DOF))))
}
