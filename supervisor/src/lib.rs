//! The tsm-rt supervisor: runs scenarios, in one process (`simulate`) or as the three-process
//! stack, and writes their records.

#![warn(missing_docs)]

pub mod client;
pub mod model;
pub mod output;
pub mod record;
pub mod run;
pub mod simulate;
pub mod summarize;
pub mod sweep;
pub mod terminal;
pub mod top;
pub mod wire;

use std::path::Path;

use tsm_model::scenario::Scenario;

/// Runs `scenario` in-process and writes `trace.csv`, `summary.json` and `figures/` into `out`.
pub fn simulate_to_dir(
    scenario: &Scenario,
    out: &Path,
) -> Result<output::summary::Summary, output::stream::StreamError> {
    simulate_to_dir_with(scenario, out, true)
}

/// As [`simulate_to_dir`], drawing the figures only when `figures` is set.
pub fn simulate_to_dir_with(
    scenario: &Scenario,
    out: &Path,
    figures: bool,
) -> Result<output::summary::Summary, output::stream::StreamError> {
    simulate_streamed(scenario, out, figures, None)
}

/// Runs `scenario` in-process, streaming trace.csv (and, with `record`, an MCAP recording)
/// row by row, then writes summary.json and (when `figures`) figures/.
pub fn simulate_streamed(
    scenario: &Scenario,
    out: &Path,
    figures: bool,
    record: Option<&Path>,
) -> Result<output::summary::Summary, output::stream::StreamError> {
    use output::stream::{StreamError, TraceSink};
    // A fault simulate refuses leaves no output behind.
    if let Some(why) = simulate::refused_fault(scenario) {
        return Err(StreamError::Output(output::OutputError::Setup(why.into())));
    }
    output::create_dir(out)?;
    tsm_core::with_dof!(scenario.dof(), N => {
        let facts = record::writer::RunFacts {
            mode: "simulate".into(),
            t0_unix_ns: record::writer::unix_now_ns(),
            extra: Default::default(),
        };
        let mcap = match record {
            Some(p) => {
                let mut m = record::writer::McapRecorder::<N>::create(p, scenario)?;
                m.facts(&facts)?;
                Some(m)
            }
            None => None,
        };
        let run_columns = simulate::has_run_columns(scenario);
        let mut sink = TraceSink::<N>::create(
            out,
            scenario.dt,
            run_columns,
            scenario.link.is_some(),
            crate::output::robust::RobustColumns::of_scenario(scenario),
            figures,
            mcap,
        )?;
        let stop = simulate::drive::<N>(scenario, |row, sw| {
            if let Some(sw) = sw {
                sink.switch(sw);
            }
            sink.row(&row, None);
        })
        .map_err(|e| StreamError::Output(e.into()))?;
        if let Some(s) = &stop {
            sink.event(record::EventMsg::safety_stop(s.tick, &s.fault));
        }
        let outcome = tsm_model::outcome::Outcome::of(None, stop.map(|s| s.fault));
        let summary = sink.summary(scenario.display_name(), "simulate", outcome);
        sink.finish(out, scenario.display_name())?;
        summary.write(&out.join("summary.json"))?;
        Ok(summary)
    }, else Err(StreamError::Output(output::OutputError::Dof(scenario.dof()))))
}
