//! The fault policy of a run: every stack event the supervisor sees (a drained record, a
//! child's death, a restart's outcome) goes in as a [`StackEvent`], and comes out as the
//! [`Reaction`] the supervisor carries out. It owns the run's [`FaultTracker`] (the fault
//! episodes of summary.json) and the one fault that ends the run, if any.

use tsm_model::scenario::{DeathReaction, FaultKind, Scenario};
use tsm_wire::ipc::{self, TickRecord};

use super::faults::{Enforce, FaultReport, FaultTracker};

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
    RestartFailed(String),
    /// The remote controller (on another host) is lost: its heartbeat went silent or this
    /// host's link-proc died.
    RemoteLost {
        /// The first tick not answered.
        tick: u64,
        /// How it was seen.
        why: String,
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
    /// The fault that ends the run (summary.json's `safety_stop`), if any.
    pub fault: Option<String>,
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

    fn safe_stop(&mut self, fault: impl FnOnce() -> String) -> Reaction {
        self.fault.get_or_insert_with(fault);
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
                let (reaction, fault) = if self.external_controller {
                    (
                        "safe stop: arm brought to rest, run ended (no restart: tsm-rt cannot restart a controller it did not start)",
                        format!("the external controller died at tick {tick}"),
                    )
                } else {
                    ("safe stop: arm brought to rest, run ended", format!("controller-proc died at tick {tick}"))
                };
                self.push_death(Death { tick, status, detection_ms }, reaction.into());
                // Sent even after an earlier safe stop: the controller's death ends the run.
                self.fault.get_or_insert(fault);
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
                self.fault.get_or_insert_with(|| {
                    format!("controller-proc died at tick {tick} and could not be restarted: {e}")
                });
                self.safe_stop_sent = true;
                Reaction::SafeStop
            }
            StackEvent::RemoteLost { tick, why, detection_ms } => {
                self.push_event(
                    tick,
                    "remote-lost",
                    format!("the remote controller is lost: {why}"),
                    "safe stop: arm brought to rest, run ended (a controller on another host is not restarted from here)".into(),
                    detection_ms,
                );
                self.fault.get_or_insert_with(|| format!("the remote controller was lost at tick {tick}: {why}"));
                // Sent even after an earlier safe stop: the loss ends the run.
                self.safe_stop_sent = true;
                Reaction::SafeStop
            }
            StackEvent::PlantDied { tick, why, detail, detection_ms } => {
                let detail = if detail.is_empty() { String::new() } else { format!(": {detail}") };
                if self.fault.is_none() {
                    self.push_event(
                        tick,
                        "plant-died",
                        format!("plant-proc exited ({why}){detail}"),
                        "controller stopped; records written up to the last tick".into(),
                        detection_ms,
                    );
                }
                self.fault.get_or_insert_with(|| format!("plant-proc ended before the last tick ({why}){detail}"));
                Reaction::EndRun
            }
        }
    }

    fn push_death(&mut self, d: Death, reaction: String) {
        let who = if self.external_controller { "the external controller" } else { "controller-proc" };
        self.push_event(d.tick, "controller-died", format!("{who} exited: {}", d.status), reaction, d.detection_ms);
    }

    /// Reports a one-tick stack event (a death or a loss) at `tick`.
    fn push_event(&mut self, tick: u64, kind: &str, detail: String, reaction: String, detection_ms: Option<f64>) {
        self.tracker.push(FaultReport {
            tick,
            t: tick as f64 * self.dt,
            kind: kind.into(),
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
                let (max, tick) = (self.max_consecutive, r.tick);
                self.safe_stop(|| format!("{max} consecutive deadline misses from tick {}", tick + 1 - max))
            }
            Enforce::SwitchLaw => Reaction::SwitchLaw,
            _ => Reaction::Nothing,
        };
        if r.flags & (ipc::RECORD_ENVELOPE | ipc::RECORD_SUPERVISOR_LOST) != 0 {
            self.fault.get_or_insert_with(|| {
                if r.flags & ipc::RECORD_ENVELOPE != 0 {
                    format!("the arm left its envelope at tick {}", r.tick)
                } else {
                    format!("the plant lost the supervisor at tick {}", r.tick)
                }
            });
        }
        // A record that also needs a stop or a switch kills on the next one.
        if reaction == Reaction::Nothing && self.kill_self_at.is_some_and(|k| r.tick >= k) {
            return Reaction::KillSelf;
        }
        reaction
    }
}
