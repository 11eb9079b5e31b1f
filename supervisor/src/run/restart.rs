//! The restart of a dead controller-proc, driven by a typed [`ResumeState`]: the last tick the
//! dead controller answered, its law and both laws' estimates, taken from the last trace row
//! whose torque came from the law. The state goes to `OUT/resume-<n>.toml` and the new
//! controller-proc reads it (`--resume FILE`, [`controller_proc::resume`]); the scheduled
//! switches still ahead are sent again.

use std::path::{Path, PathBuf};

use controller_proc::ResumeState;
use tsm_model::scenario::Scenario;

use super::children::{ChildError, ChildSet};
use super::ports::Ports;
use crate::simulate::TraceRow;

/// Why a dead controller could not be restarted.
#[derive(Debug, thiserror::Error)]
pub enum RestartError {
    /// The state to resume from cannot be written.
    #[error(transparent)]
    State(#[from] controller_proc::resume::ResumeError),
    /// The new controller-proc cannot be started.
    #[error(transparent)]
    Start(#[from] ChildError),
}

/// The state to resume from after the last row answered by the law (`None`: none was), and the
/// first tick the dead controller did not answer.
pub fn resume_state<const N: usize>(last_answered: Option<&TraceRow<N>>, s: &Scenario) -> (u64, ResumeState) {
    let tick = last_answered.map_or(0, |r| r.tick + 1);
    let state = match last_answered {
        Some(r) if r.diagnostics => ResumeState::after(r.tick, r.law, &r.estimates),
        // A row without the law's internals carries no estimates: the law only.
        Some(r) => ResumeState { after_tick: Some(r.tick), law: r.law, k_hat: None, b_hat: None },
        // Nothing answered yet: the scenario's law and initial estimates; the faults of tick 0
        // are not repeated.
        None => ResumeState { after_tick: Some(0), law: s.law, k_hat: None, b_hat: None },
    };
    (tick, state)
}

/// Where restart `n` (from 1) of the run in `out` keeps its state.
pub fn resume_path(out: &Path, n: u32) -> PathBuf {
    out.join(format!("resume-{n}.toml"))
}

/// Starts a new controller-proc from `state` (restart `n`), and sends it the scheduled switches
/// after `tick`.
pub fn restart<const N: usize>(
    children: &mut ChildSet,
    ports: &Ports<N>,
    s: &Scenario,
    out: &Path,
    n: u32,
    tick: u64,
    state: &ResumeState,
) -> Result<(), RestartError> {
    let path = resume_path(out, n);
    state.write(&path)?;
    children.restart_controller(&["--resume".to_string(), path.display().to_string()])?;
    for (at, law) in crate::simulate::scheduled_switches(s) {
        if at > tick {
            ports.switch_law(law, at);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use controller_proc::Estimates;
    use tsm_core::LawId;

    #[test]
    fn the_resume_state_is_the_last_answered_row() {
        let s = Scenario::default();
        let (tick, r) = resume_state::<2>(None, &s);
        assert_eq!((tick, r.after_tick, r.law, r.k_hat), (0, Some(0), s.law, None));
        let rec = tsm_wire::ipc::TickRecord::<2> { tick: 199, ..Default::default() };
        let mut row = crate::simulate::TraceRow::of_record(&rec, s.dt, s.law, true, false);
        let (_, r) = resume_state(Some(&row), &s);
        assert_eq!((r.after_tick, r.k_hat), (Some(199), None), "no diagnostics, no estimates");
        row.diagnostics = true;
        row.law = LawId::Ch4;
        row.estimates = Estimates { k_hat: [1.5; 7], b_hat: [0.25; 3] };
        let (tick, r) = resume_state(Some(&row), &s);
        assert_eq!(tick, 200);
        assert_eq!(
            r,
            ResumeState { after_tick: Some(199), law: LawId::Ch4, k_hat: Some([1.5; 7]), b_hat: Some([0.25; 3]) }
        );
    }
}
