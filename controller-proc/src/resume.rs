//! The typed state a restarted controller resumes from.
//!
//! When `controller-proc` dies mid-run, the supervisor starts a new one that must continue where
//! the dead one stopped: at the next tick boundary, with the law and the adaptive estimates of the
//! last torque the plant applied (the estimates come from that tick's diagnostics). The
//! supervisor writes a [`ResumeState`] to a small TOML file in the run's output directory and
//! passes it as `controller-proc --resume FILE`; the new controller reads it before it opens its
//! ports and applies it with [`Controller::switch_to`] and [`Controller::restore`]. The file
//! stays in the output directory as a record of the restart.
//!
//! A file rather than `--set` overrides of the scenario: the estimates are state, not
//! configuration (the scenario's `k_hat0`/`b_hat0` stay what a `reset` switch restarts from),
//! every f64 round-trips exactly (TOML floats are printed with Rust's shortest round-trip form),
//! and a field the controller does not know is refused instead of silently becoming a scenario
//! key.

use std::path::Path;

use serde::{Deserialize, Serialize};
use tsm_core::LawId;

use crate::{Controller, Estimates};

/// Where a restarted controller picks up.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResumeState {
    /// The last tick the dead controller answered (`None`: it answered none); injected faults
    /// at or before it are not repeated.
    pub after_tick: Option<u64>,
    /// The law of the last applied torque.
    pub law: LawId,
    /// `k̂1..k̂7` of the Chapter 3 law after that tick (`None`: the scenario's initial ones).
    pub k_hat: Option<[f64; 7]>,
    /// `b̂0..b̂2` of the Chapter 4 law after that tick.
    pub b_hat: Option<[f64; 3]>,
}

/// Reading or writing a resume file failed.
#[derive(Debug, thiserror::Error)]
pub enum ResumeError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not a resume state.
    #[error("{path}: not a resume state: {reason}")]
    Parse {
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
}

impl ResumeState {
    /// The state after tick `after_tick` of `law` with both laws' `estimates`.
    pub fn after(after_tick: u64, law: LawId, estimates: &Estimates) -> Self {
        Self { after_tick: Some(after_tick), law, k_hat: Some(estimates.k_hat), b_hat: Some(estimates.b_hat) }
    }

    /// Writes the state to `path` (TOML).
    pub fn write(&self, path: &Path) -> Result<(), ResumeError> {
        let text = toml::to_string(self)
            .map_err(|e| ResumeError::Parse { path: path.display().to_string(), reason: e.to_string() })?;
        std::fs::write(path, text).map_err(|source| ResumeError::Io { path: path.display().to_string(), source })
    }

    /// Reads the state from `path`.
    pub fn read(path: &Path) -> Result<Self, ResumeError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| ResumeError::Io { path: path.display().to_string(), source })?;
        toml::from_str(&text)
            .map_err(|e| ResumeError::Parse { path: path.display().to_string(), reason: e.to_string() })
    }

    /// Puts `controller` into this state: the law first (a `reset` switch policy restarts the
    /// incoming law from its initial estimates), then the estimates.
    pub fn apply<const N: usize>(&self, controller: &mut Controller<N>) {
        controller.switch_to(self.law);
        let mut e = controller.estimates();
        if let Some(k) = self.k_hat {
            e.k_hat = k;
        }
        if let Some(b) = self.b_hat {
            e.b_hat = b;
        }
        controller.restore(&e);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tsm_model::scenario::Scenario;

    #[test]
    fn a_resume_file_round_trips_every_bit_and_restores_the_controller() {
        let e =
            Estimates { k_hat: [0.1, 1.0 / 3.0, 5e-300, 7.0, 2.5, f64::MIN_POSITIVE, 9.75], b_hat: [0.05, 0.2, 1e10] };
        let r = ResumeState::after(41, LawId::Ch4, &e);
        let path = std::env::temp_dir().join(format!("tsm-resume-{}.toml", std::process::id()));
        r.write(&path).unwrap();
        let back = ResumeState::read(&path).unwrap();
        std::fs::remove_file(&path).ok();
        assert_eq!(back, r);
        let mut c = Controller::<2>::from_scenario(&Scenario::default());
        assert_eq!(c.active(), LawId::Ch3);
        back.apply(&mut c);
        assert_eq!(c.active(), LawId::Ch4);
        assert_eq!(c.estimates(), e);
    }

    #[test]
    fn an_unknown_field_is_refused() {
        let path = std::env::temp_dir().join(format!("tsm-resume-bad-{}.toml", std::process::id()));
        std::fs::write(&path, "law = \"ch3\"\nk_hat0 = [1.0]\n").unwrap();
        let e = ResumeState::read(&path).unwrap_err();
        std::fs::remove_file(&path).ok();
        assert!(matches!(e, ResumeError::Parse { .. }), "{e}");
    }
}
