//! How a run ends, typed: what ended it ([`RunEnd`]), the fault that stopped it early
//! ([`Fault`], summary.json's `safety_stop` and `outcome.fault`), both together
//! ([`Outcome`], with the exit code it gives), and the kinds of the fault episodes a run
//! reports ([`EpisodeKind`], summary.json's `faults[].kind`).
//!
//! Each `Display` is the text summary.json and the terminal show: `safety_stop` is
//! `Fault::to_string()`, `ended_by` is `RunEnd::to_string()`. Programs decide on the variants
//! (e.g. [`Fault::is_divergence`]), never on that text.

use std::fmt;

use serde::{Deserialize, Serialize};
use tsm_core::Exit;

/// What ended a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RunEnd {
    /// The plant ran its last tick.
    Completed,
    /// `supervisor stop`.
    StopCommand,
    /// SIGINT or SIGTERM to the supervisor.
    Signal,
    /// A fault ([`Fault`]) stopped the run early.
    Fault,
    /// Not known: the summary was rebuilt from trace.csv (`supervisor summarize`).
    Unknown,
}

impl RunEnd {
    /// The text of summary.json's `ended_by`.
    pub fn as_str(self) -> &'static str {
        match self {
            RunEnd::Completed => "completed",
            RunEnd::StopCommand => "stop command",
            RunEnd::Signal => "signal",
            RunEnd::Fault => "fault",
            RunEnd::Unknown => "unknown",
        }
    }
}

impl fmt::Display for RunEnd {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Why the plant brought the arm to rest on its own ([`Fault::PlantSafeStop`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SafeStopCause {
    /// The supervisor's heartbeat went silent.
    SupervisorSilent,
    /// The arm left its envelope (`[limits]`).
    Envelope,
    /// A safe stop was asked for.
    Requested,
}

impl fmt::Display for SafeStopCause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            SafeStopCause::SupervisorSilent => "the supervisor went silent",
            SafeStopCause::Envelope => "the arm left its envelope",
            SafeStopCause::Requested => "safe stop requested",
        })
    }
}

/// How the supervisor saw that the controller on another host is gone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "cause", rename_all = "kebab-case")]
pub enum RemoteLoss {
    /// This host's link-proc exited.
    LinkProcExited {
        /// Its exit status.
        status: String,
    },
    /// The remote controller's heartbeat went silent for longer than its timeout.
    HeartbeatSilent {
        /// How long it had been silent, ms.
        silent_ms: f64,
        /// `safety.heartbeat_timeout_ms`.
        timeout_ms: f64,
    },
}

impl fmt::Display for RemoteLoss {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RemoteLoss::LinkProcExited { status } => write!(f, "this host's link-proc exited ({status})"),
            RemoteLoss::HeartbeatSilent { silent_ms, timeout_ms } => write!(
                f,
                "no heartbeat for {silent_ms:.0} ms (timeout {timeout_ms} ms; the controller, its host or the network is gone)"
            ),
        }
    }
}

/// The fault that stopped a run early (summary.json's `safety_stop`, as text, and
/// `outcome.fault`, typed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Fault {
    /// `max` deadline misses in a row (`safety.max_consecutive_misses`) under
    /// `on_consecutive_misses = "safety-stop"`.
    ConsecutiveMisses {
        /// The limit reached.
        max: u64,
        /// The first tick of the streak.
        from_tick: u64,
    },
    /// The controller died and was not restarted.
    ControllerDied {
        /// The first tick it did not answer.
        tick: u64,
        /// It was started by hand (or is foreign): tsm-rt does not restart it.
        external: bool,
    },
    /// The controller died and its restart failed.
    RestartFailed {
        /// The first tick the dead controller did not answer.
        tick: u64,
        /// Why the new controller-proc could not be started.
        error: String,
    },
    /// The controller on another host is lost.
    RemoteLost {
        /// The first tick not answered.
        tick: u64,
        /// How the loss was seen.
        why: RemoteLoss,
    },
    /// plant-proc ended before its last tick.
    PlantDied {
        /// The tick after its last record.
        tick: u64,
        /// Its exit status (or how its end was seen).
        exit: String,
        /// What it reported on failing (empty when it reported nothing).
        detail: String,
    },
    /// The arm left its envelope; the plant brought it to rest.
    EnvelopeLeft {
        /// The tick whose state left it.
        tick: u64,
    },
    /// The plant lost the supervisor's heartbeat and brought the arm to rest.
    SupervisorLost {
        /// The tick of the record that said so.
        tick: u64,
    },
    /// The law answered a torque that is not finite.
    NonFiniteTorque {
        /// The tick of the state it answered.
        tick: u64,
    },
    /// The plant's state stopped being finite.
    NonFiniteState {
        /// The last tick whose state was finite.
        tick: u64,
    },
    /// The plant brought the arm to rest on its own (`supervisor simulate`, which has no
    /// supervisor to report it otherwise).
    PlantSafeStop {
        /// Why.
        cause: SafeStopCause,
        /// The tick the safe stop began.
        from_tick: u64,
        /// The tick the arm was at rest.
        at_tick: u64,
    },
}

impl Fault {
    /// The tick the fault is placed at: its first tick.
    pub fn tick(&self) -> u64 {
        match self {
            Fault::ConsecutiveMisses { from_tick: tick, .. }
            | Fault::PlantSafeStop { from_tick: tick, .. }
            | Fault::ControllerDied { tick, .. }
            | Fault::RestartFailed { tick, .. }
            | Fault::RemoteLost { tick, .. }
            | Fault::PlantDied { tick, .. }
            | Fault::EnvelopeLeft { tick }
            | Fault::SupervisorLost { tick }
            | Fault::NonFiniteTorque { tick }
            | Fault::NonFiniteState { tick } => *tick,
        }
    }

    /// Whether the fault says the closed loop went unstable: a torque or a state that is not
    /// finite, or the arm out of its envelope. The processes' deaths, losses and deadline
    /// misses are not.
    pub fn is_divergence(&self) -> bool {
        match self {
            Fault::NonFiniteTorque { .. } | Fault::NonFiniteState { .. } | Fault::EnvelopeLeft { .. } => true,
            Fault::PlantSafeStop { cause, .. } => *cause == SafeStopCause::Envelope,
            Fault::ConsecutiveMisses { .. }
            | Fault::ControllerDied { .. }
            | Fault::RestartFailed { .. }
            | Fault::RemoteLost { .. }
            | Fault::PlantDied { .. }
            | Fault::SupervisorLost { .. } => false,
        }
    }
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Fault::ConsecutiveMisses { max, from_tick } => {
                write!(f, "{max} consecutive deadline misses from tick {from_tick}")
            }
            Fault::ControllerDied { tick, external: true } => write!(f, "the external controller died at tick {tick}"),
            Fault::ControllerDied { tick, external: false } => write!(f, "controller-proc died at tick {tick}"),
            Fault::RestartFailed { tick, error } => {
                write!(f, "controller-proc died at tick {tick} and could not be restarted: {error}")
            }
            Fault::RemoteLost { tick, why } => write!(f, "the remote controller was lost at tick {tick}: {why}"),
            Fault::PlantDied { exit, detail, .. } if detail.is_empty() => {
                write!(f, "plant-proc ended before the last tick ({exit})")
            }
            Fault::PlantDied { exit, detail, .. } => {
                write!(f, "plant-proc ended before the last tick ({exit}): {detail}")
            }
            Fault::EnvelopeLeft { tick } => write!(f, "the arm left its envelope at tick {tick}"),
            Fault::SupervisorLost { tick } => write!(f, "the plant lost the supervisor at tick {tick}"),
            Fault::NonFiniteTorque { tick } => write!(f, "non-finite torque at tick {tick}"),
            Fault::NonFiniteState { tick } => write!(f, "plant state not finite after tick {tick}"),
            Fault::PlantSafeStop { cause, from_tick, at_tick } => {
                write!(f, "{cause} at tick {from_tick}; arm brought to rest by tick {at_tick}")
            }
        }
    }
}

/// How a run ended: what ended it and the fault that stopped it, if one did (summary.json's
/// `outcome`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Outcome {
    /// What ended the run.
    pub end: RunEnd,
    /// The fault that stopped it early (null: none).
    pub fault: Option<Fault>,
}

impl Outcome {
    /// A run that ended by `end` (a stop command, a signal), or by `fault` where there is one
    /// and `end` is not given: completed without either.
    pub fn of(end: Option<RunEnd>, fault: Option<Fault>) -> Self {
        let end = end.unwrap_or(if fault.is_some() { RunEnd::Fault } else { RunEnd::Completed });
        Self { end, fault }
    }

    /// A run whose end is not known (a summary rebuilt from trace.csv).
    pub fn unknown() -> Self {
        Self { end: RunEnd::Unknown, fault: None }
    }

    /// The exit code of the run: [`Exit::Fault`] when a fault stopped it, else
    /// [`Exit::Success`].
    pub fn exit(&self) -> Exit {
        if self.fault.is_some() {
            Exit::Fault
        } else {
            Exit::Success
        }
    }
}

/// The kind of a fault episode (summary.json's `faults[].kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EpisodeKind {
    /// Ticks without a torque by the deadline (real time).
    DeadlineMiss,
    /// Lockstep ticks whose torque did not come within `lockstep_timeout_ms`.
    LockstepTimeout,
    /// Torques that were not finite, refused.
    NonFiniteTorque,
    /// Torques that answered another tick, discarded.
    StaleTorque,
    /// Torques that repeated one already taken, discarded.
    DuplicateTorque,
    /// `safety.max_consecutive_misses` misses in a row.
    ConsecutiveMisses,
    /// The arm left its envelope.
    Envelope,
    /// The plant lost the supervisor's heartbeat.
    SupervisorLost,
    /// The plant is bringing the arm to rest.
    SafeStop,
    /// The controller died.
    ControllerDied,
    /// The controller on another host is lost.
    RemoteLost,
    /// The plant ended before its last tick.
    PlantDied,
}

impl EpisodeKind {
    /// Every kind, in the order above.
    pub const ALL: [EpisodeKind; 12] = [
        EpisodeKind::DeadlineMiss,
        EpisodeKind::LockstepTimeout,
        EpisodeKind::NonFiniteTorque,
        EpisodeKind::StaleTorque,
        EpisodeKind::DuplicateTorque,
        EpisodeKind::ConsecutiveMisses,
        EpisodeKind::Envelope,
        EpisodeKind::SupervisorLost,
        EpisodeKind::SafeStop,
        EpisodeKind::ControllerDied,
        EpisodeKind::RemoteLost,
        EpisodeKind::PlantDied,
    ];

    /// Its name in summary.json.
    pub fn as_str(self) -> &'static str {
        match self {
            EpisodeKind::DeadlineMiss => "deadline-miss",
            EpisodeKind::LockstepTimeout => "lockstep-timeout",
            EpisodeKind::NonFiniteTorque => "non-finite-torque",
            EpisodeKind::StaleTorque => "stale-torque",
            EpisodeKind::DuplicateTorque => "duplicate-torque",
            EpisodeKind::ConsecutiveMisses => "consecutive-misses",
            EpisodeKind::Envelope => "envelope",
            EpisodeKind::SupervisorLost => "supervisor-lost",
            EpisodeKind::SafeStop => "safe-stop",
            EpisodeKind::ControllerDied => "controller-died",
            EpisodeKind::RemoteLost => "remote-lost",
            EpisodeKind::PlantDied => "plant-died",
        }
    }
}

impl fmt::Display for EpisodeKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The texts summary.json and the tests compare.
    #[test]
    fn faults_read_as_the_reasons_summary_json_gives() {
        let cases: [(Fault, &str); 13] = [
            (Fault::ConsecutiveMisses { max: 500, from_tick: 1234 }, "500 consecutive deadline misses from tick 1234"),
            (Fault::ControllerDied { tick: 7, external: false }, "controller-proc died at tick 7"),
            (Fault::ControllerDied { tick: 7, external: true }, "the external controller died at tick 7"),
            (
                Fault::RestartFailed { tick: 9, error: "cannot start x".into() },
                "controller-proc died at tick 9 and could not be restarted: cannot start x",
            ),
            (
                Fault::RemoteLost { tick: 3, why: RemoteLoss::LinkProcExited { status: "signal: 9 (SIGKILL)".into() } },
                "the remote controller was lost at tick 3: this host's link-proc exited (signal: 9 (SIGKILL))",
            ),
            (
                Fault::RemoteLost { tick: 3, why: RemoteLoss::HeartbeatSilent { silent_ms: 1203.6, timeout_ms: 1000.0 } },
                "the remote controller was lost at tick 3: no heartbeat for 1204 ms (timeout 1000 ms; the controller, its host or the network is gone)",
            ),
            (
                Fault::PlantDied { tick: 5, exit: "exit status: 1".into(), detail: String::new() },
                "plant-proc ended before the last tick (exit status: 1)",
            ),
            (
                Fault::PlantDied { tick: 5, exit: "exit status: 1".into(), detail: "boom".into() },
                "plant-proc ended before the last tick (exit status: 1): boom",
            ),
            (Fault::EnvelopeLeft { tick: 11 }, "the arm left its envelope at tick 11"),
            (Fault::SupervisorLost { tick: 12 }, "the plant lost the supervisor at tick 12"),
            (Fault::NonFiniteTorque { tick: 13 }, "non-finite torque at tick 13"),
            (Fault::NonFiniteState { tick: 14 }, "plant state not finite after tick 14"),
            (
                Fault::PlantSafeStop { cause: SafeStopCause::Envelope, from_tick: 20, at_tick: 80 },
                "the arm left its envelope at tick 20; arm brought to rest by tick 80",
            ),
        ];
        for (fault, text) in cases {
            assert_eq!(fault.to_string(), text);
            let json = serde_json::to_string(&fault).unwrap();
            assert_eq!(serde_json::from_str::<Fault>(&json).unwrap(), fault, "{json}");
        }
    }

    #[test]
    fn the_json_of_a_fault_is_tagged_by_its_kind() {
        let v = serde_json::to_value(Fault::ConsecutiveMisses { max: 5, from_tick: 40 }).unwrap();
        assert_eq!(v, serde_json::json!({"kind": "consecutive-misses", "max": 5, "from_tick": 40}));
        let v = serde_json::to_value(Fault::RemoteLost {
            tick: 2,
            why: RemoteLoss::HeartbeatSilent { silent_ms: 1500.0, timeout_ms: 1000.0 },
        })
        .unwrap();
        assert_eq!(
            v,
            serde_json::json!({"kind": "remote-lost", "tick": 2,
                "why": {"cause": "heartbeat-silent", "silent_ms": 1500.0, "timeout_ms": 1000.0}})
        );
        let o = Outcome::of(None, Some(Fault::EnvelopeLeft { tick: 3 }));
        assert_eq!(
            serde_json::to_value(&o).unwrap(),
            serde_json::json!({"end": "fault", "fault": {"kind": "envelope-left", "tick": 3}})
        );
        assert_eq!(serde_json::to_value(Outcome::of(None, None)).unwrap()["end"], "completed");
        assert_eq!(serde_json::to_value(Outcome::unknown()).unwrap()["fault"], serde_json::Value::Null);
    }

    #[test]
    fn only_an_unstable_loop_is_a_divergence() {
        let diverged = [
            Fault::NonFiniteTorque { tick: 1 },
            Fault::NonFiniteState { tick: 1 },
            Fault::EnvelopeLeft { tick: 1 },
            Fault::PlantSafeStop { cause: SafeStopCause::Envelope, from_tick: 1, at_tick: 2 },
        ];
        assert!(diverged.iter().all(Fault::is_divergence));
        let not = [
            Fault::ConsecutiveMisses { max: 3, from_tick: 1 },
            Fault::ControllerDied { tick: 1, external: false },
            Fault::RestartFailed { tick: 1, error: "non-finite envelope".into() },
            Fault::PlantDied { tick: 1, exit: "exit status: 1".into(), detail: "state not finite".into() },
            Fault::SupervisorLost { tick: 1 },
            Fault::PlantSafeStop { cause: SafeStopCause::SupervisorSilent, from_tick: 1, at_tick: 2 },
        ];
        assert!(!not.iter().any(Fault::is_divergence));
    }

    #[test]
    fn ends_and_exit_codes() {
        let texts: Vec<String> =
            [RunEnd::Completed, RunEnd::StopCommand, RunEnd::Signal, RunEnd::Fault, RunEnd::Unknown]
                .iter()
                .map(ToString::to_string)
                .collect();
        assert_eq!(texts, ["completed", "stop command", "signal", "fault", "unknown"]);
        assert_eq!(serde_json::to_value(RunEnd::StopCommand).unwrap(), "stop-command");
        let stopped = Outcome::of(Some(RunEnd::StopCommand), Some(Fault::SupervisorLost { tick: 4 }));
        assert_eq!((stopped.end, stopped.exit()), (RunEnd::StopCommand, Exit::Fault));
        assert_eq!(Outcome::of(Some(RunEnd::Signal), None).exit(), Exit::Success);
    }

    #[test]
    fn episode_kinds_keep_their_names() {
        for k in EpisodeKind::ALL {
            assert_eq!(serde_json::to_value(k).unwrap(), k.as_str());
            assert_eq!(serde_json::from_value::<EpisodeKind>(k.as_str().into()).unwrap(), k);
        }
    }
}
