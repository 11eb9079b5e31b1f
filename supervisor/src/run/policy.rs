//! The fault policy of a run: every stack event the supervisor sees (a drained record, a
//! child's death, a restart's outcome) goes in as a [`StackEvent`], and comes out as the
//! [`Reaction`] the supervisor carries out. It owns the run's [`FaultTracker`] (the fault
//! episodes of summary.json) and the one fault that ends the run, if any.

use tsm_model::outcome::{EpisodeKind, Fault, RemoteLoss};
use tsm_model::scenario::{DeathReaction, FaultKind, Scenario};
use tsm_wire::ipc::{self, TickRecord};

use super::faults::{Enforce, FaultReport, FaultTracker};
use super::restart::RestartError;

/// What happened in the stack.
#[derive(Debug)]
pub enum StackEvent<'a, const N: usize> {
    /// A record was drained (in tick order).
    Record(&'a TickRecord<N>),
    /// The controller died while the plant runs; `tick` is the first tick it did not answer.
    ControllerDied {
        /// The first tick the dead controller did not answer.
        tick: u64,
        /// Its exit status (or how its death was seen).
        status: String,
        /// Last torque sent → death noticed, ms.
        detection_ms: Option<f64>,
    },
    /// The new controller-proc started.
    Restarted,
    /// The new controller-proc could not be started.
    RestartFailed(RestartError),
    /// The remote controller (on another host) is lost: its heartbeat went silent or this
    /// host's link-proc died.
    RemoteLost {
        /// The first tick not answered.
        tick: u64,
        /// How it was seen.
        why: RemoteLoss,
        /// Last torque sent → loss noticed, ms.
        detection_ms: Option<f64>,
    },
    /// The plant ended before its last tick.
    PlantDied {
        /// The tick after the last record.
        tick: u64,
        /// Its exit status.
        why: String,
        /// What it reported on failing (may be empty).
        detail: String,
        /// Last record → death noticed, ms.
        detection_ms: Option<f64>,
    },
}

/// What the supervisor does about a [`StackEvent`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reaction {
    /// Nothing.
    Nothing,
    /// Bring the arm to rest (plant SAFE_STOP) and end the run.
    SafeStop,
    /// Switch to the other law at the next tick.
    SwitchLaw,
    /// Start a new controller-proc, resuming where the dead one stopped.
    RestartController,
    /// The plant is gone: stop the controller and end the run.
    EndRun,
    /// The injected supervisor crash (`kill-supervisor`).
    KillSelf,
}

/// A controller death waiting for its restart's outcome.
#[derive(Debug)]
struct Death {
    tick: u64,
    status: String,
    detection_ms: Option<f64>,
}

/// Stack events → reactions, and the faults of the run.
#[derive(Debug)]
pub struct FaultPolicy {
    /// The fault episodes (summary.json's `faults`).
    pub tracker: FaultTracker,
    /// The fault that ends the run (summary.json's `safety_stop` and `outcome.fault`), if any.
    pub fault: Option<Fault>,
    dt: f64,
    max_consecutive: u64,
    on_controller_death: DeathReaction,
    max_restarts: u32,
    restarts: u32,
    external_controller: bool,
    safe_stop_sent: bool,
    kill_self_at: Option<u64>,
    death: Option<Death>,
    recorded: usize,
}

impl FaultPolicy {
    /// The policy of scenario `s`; `external_controller`: the controller was started by hand
    /// (it is never restarted).
    pub fn new(s: &Scenario, external_controller: bool) -> Self {
        Self {
            tracker: FaultTracker::new(
                s.dt,
                s.realtime.fallback,
                s.safety.max_consecutive_misses,
                s.safety.on_consecutive_misses,
            ),
            fault: None,
            dt: s.dt,
            max_consecutive: s.safety.max_consecutive_misses,
            on_controller_death: s.safety.on_controller_death,
            max_restarts: s.safety.max_restarts,
            restarts: 0,
            external_controller,
            safe_stop_sent: false,
            kill_self_at: s
                .faults
                .iter()
                .filter(|f| f.kind == FaultKind::KillSupervisor)
                .map(|f| s.fault_tick(f))
                .min(),
            death: None,
            recorded: 0,
        }
    }

    /// Whether the plant was told to bring the arm to rest.
    pub fn safe_stop_sent(&self) -> bool {
        self.safe_stop_sent
    }

    /// Restarts so far.
    pub fn restarts(&self) -> u32 {
        self.restarts
    }

    /// The faults opened since the last call (to write as recording events).
    pub fn new_faults(&mut self) -> &[FaultReport] {
        let from = self.recorded.min(self.tracker.faults.len());
        self.recorded = self.tracker.faults.len();
        &self.tracker.faults[from..]
    }

    fn safe_stop(&mut self, fault: Fault) -> Reaction {
        self.fault.get_or_insert(fault);
        if self.safe_stop_sent {
            return Reaction::Nothing;
        }
        self.safe_stop_sent = true;
        Reaction::SafeStop
    }

    /// The reaction to `event`.
    pub fn react<const N: usize>(&mut self, event: StackEvent<'_, N>) -> Reaction {
        match event {
            StackEvent::Record(r) => self.record(r),
            StackEvent::ControllerDied { tick, status, detection_ms } => {
                let restart = self.on_controller_death == DeathReaction::Restart
                    && self.restarts < self.max_restarts
                    && !self.external_controller;
                if restart {
                    self.death = Some(Death { tick, status, detection_ms });
                    return Reaction::RestartController;
                }
                let reaction = if self.external_controller {
                    "safe stop: arm brought to rest, run ended (no restart: tsm-rt cannot restart a controller it did not start)"
                } else {
                    "safe stop: arm brought to rest, run ended"
                };
                self.push_death(Death { tick, status, detection_ms }, reaction.into());
                // Sent even after an earlier safe stop: the controller's death ends the run.
                self.fault.get_or_insert(Fault::ControllerDied { tick, external: self.external_controller });
                self.safe_stop_sent = true;
                Reaction::SafeStop
            }
            StackEvent::Restarted => {
                self.restarts += 1;
                if let Some(d) = self.death.take() {
                    let reaction = format!("restarted controller-proc (restart {} of {}), estimates restored from the last published torque; plant on fallback meanwhile", self.restarts, self.max_restarts);
                    self.push_death(d, reaction);
                }
                Reaction::Nothing
            }
            StackEvent::RestartFailed(e) => {
                let tick = self.death.as_ref().map_or(0, |d| d.tick);
                if let Some(d) = self.death.take() {
                    self.push_death(d, "restart failed; safe stop".into());
                }
                self.fault.get_or_insert_with(|| Fault::RestartFailed { tick, error: e.to_string() });
                self.safe_stop_sent = true;
                Reaction::SafeStop
            }
            StackEvent::RemoteLost { tick, why, detection_ms } => {
                self.push_event(
                    tick,
                    EpisodeKind::RemoteLost,
                    format!("the remote controller is lost: {why}"),
                    "safe stop: arm brought to rest, run ended (a controller on another host is not restarted from here)".into(),
                    detection_ms,
                );
                self.fault.get_or_insert(Fault::RemoteLost { tick, why });
                // Sent even after an earlier safe stop: the loss ends the run.
                self.safe_stop_sent = true;
                Reaction::SafeStop
            }
            StackEvent::PlantDied { tick, why, detail, detection_ms } => {
                if self.fault.is_none() {
                    let reported = if detail.is_empty() { String::new() } else { format!(": {detail}") };
                    self.push_event(
                        tick,
                        EpisodeKind::PlantDied,
                        format!("plant-proc exited ({why}){reported}"),
                        "controller stopped; records written up to the last tick".into(),
                        detection_ms,
                    );
                }
                self.fault.get_or_insert(Fault::PlantDied { tick, exit: why, detail });
                Reaction::EndRun
            }
        }
    }

    fn push_death(&mut self, d: Death, reaction: String) {
        let who = if self.external_controller { "the external controller" } else { "controller-proc" };
        self.push_event(
            d.tick,
            EpisodeKind::ControllerDied,
            format!("{who} exited: {}", d.status),
            reaction,
            d.detection_ms,
        );
    }

    /// Reports a one-tick stack event (a death or a loss) at `tick`.
    fn push_event(
        &mut self,
        tick: u64,
        kind: EpisodeKind,
        detail: String,
        reaction: String,
        detection_ms: Option<f64>,
    ) {
        self.tracker.push(FaultReport {
            tick,
            t: tick as f64 * self.dt,
            kind,
            detail,
            reaction,
            detection_ms,
            ticks: 1,
            end_tick: tick,
        });
    }

    fn record<const N: usize>(&mut self, r: &TickRecord<N>) -> Reaction {
        let reaction = match self.tracker.record(r) {
            Enforce::SafetyStop if !self.safe_stop_sent => {
                let max = self.max_consecutive;
                self.safe_stop(Fault::ConsecutiveMisses { max, from_tick: r.tick + 1 - max })
            }
            Enforce::SwitchLaw => Reaction::SwitchLaw,
            _ => Reaction::Nothing,
        };
        if r.flags & (ipc::RECORD_ENVELOPE | ipc::RECORD_SUPERVISOR_LOST) != 0 {
            self.fault.get_or_insert(if r.flags & ipc::RECORD_ENVELOPE != 0 {
                Fault::EnvelopeLeft { tick: r.tick }
            } else {
                Fault::SupervisorLost { tick: r.tick }
            });
        }
        // A record that also needs a stop or a switch kills on the next one.
        if reaction == Reaction::Nothing && self.kill_self_at.is_some_and(|k| r.tick >= k) {
            return Reaction::KillSelf;
        }
        reaction
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn death(policy: &mut FaultPolicy) -> Reaction {
        policy.react::<2>(StackEvent::ControllerDied { tick: 40, status: "signal: 9".into(), detection_ms: None })
    }

    #[test]
    fn the_fault_that_ends_the_run_is_the_first_and_typed() {
        let mut s = Scenario::default();
        s.safety.on_controller_death = DeathReaction::SafeStop;
        let mut p = FaultPolicy::new(&s, true);
        assert_eq!(death(&mut p), Reaction::SafeStop);
        assert_eq!(p.fault, Some(Fault::ControllerDied { tick: 40, external: true }));
        assert_eq!(p.tracker.faults[0].kind, EpisodeKind::ControllerDied);
        let why = "exit status: 1".to_string();
        let r = p.react::<2>(StackEvent::PlantDied { tick: 41, why, detail: String::new(), detection_ms: None });
        assert_eq!(
            (r, p.fault.as_ref().map(Fault::to_string).as_deref()),
            (Reaction::EndRun, Some("the external controller died at tick 40"))
        );

        let mut p = FaultPolicy::new(&s, false);
        let why = "exit status: 1".to_string();
        p.react::<2>(StackEvent::PlantDied { tick: 7, why, detail: "boom".into(), detection_ms: None });
        let fault = p.fault.clone().unwrap();
        assert_eq!(fault, Fault::PlantDied { tick: 7, exit: "exit status: 1".into(), detail: "boom".into() });
        assert_eq!(p.tracker.faults[0].detail, "plant-proc exited (exit status: 1): boom");
    }

    #[test]
    fn a_record_out_of_the_envelope_ends_the_run_there() {
        let mut p = FaultPolicy::new(&Scenario::default(), false);
        let r = TickRecord::<2> { tick: 12, flags: ipc::RECORD_ENVELOPE, ..Default::default() };
        p.react(StackEvent::Record(&r));
        assert_eq!(p.fault, Some(Fault::EnvelopeLeft { tick: 12 }));
        assert!(p.fault.as_ref().is_some_and(Fault::is_divergence));
        assert_eq!(p.tracker.faults[0].kind, EpisodeKind::Envelope);
    }
}
