//! Fault bookkeeping of a run: every fault the supervisor sees becomes one entry of
//! summary.json's `faults` (and a log line), with the tick, what, the reaction and the time it
//! took to detect.

use serde::Serialize;
use shared_types::ipc::{self, FallbackCode, MissCode, TickRecord};
use shared_types::scenario::{Fallback, MissReaction};

/// One fault of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultReport {
    /// First tick of the fault.
    pub tick: u64,
    /// Its plant time, s.
    pub t: f64,
    /// What: `deadline-miss`, `non-finite-torque`, `stale-torque`, `duplicate-torque`,
    /// `controller-died`, `plant-died`, `consecutive-misses`, `envelope`, `safe-stop`.
    pub kind: String,
    /// Details (ticks affected, counts, exit status).
    pub detail: String,
    /// What the stack did about it.
    pub reaction: String,
    /// Time from the fault to its detection by the supervisor, ms (where it can be measured).
    pub detection_ms: Option<f64>,
    /// Ticks the episode lasted.
    pub ticks: u64,
}

/// An episode of one kind that is still going on.
#[derive(Debug, Clone)]
struct Open {
    index: usize,
    last_tick: u64,
    count: u64,
}

/// What the supervisor must do after a record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Enforce {
    /// Nothing.
    Nothing,
    /// Bring the arm to rest and end the run.
    SafetyStop,
    /// Switch to the other law.
    SwitchLaw,
}

/// Turns the per-tick records into fault episodes.
#[derive(Debug)]
pub struct FaultTracker {
    /// The faults so far.
    pub faults: Vec<FaultReport>,
    dt: f64,
    fallback: &'static str,
    open: [Option<Open>; 5],
    consecutive_misses: u64,
    max_consecutive: u64,
    reaction: MissReaction,
    enforced_in_streak: bool,
    flags_seen: u32,
}

const MISS: usize = 0;
const NON_FINITE: usize = 1;
const STALE: usize = 2;
const DUPLICATE: usize = 3;
const TIMEOUT: usize = 4;

impl FaultTracker {
    /// A tracker for a run at tick length `dt`.
    pub fn new(dt: f64, fallback: Fallback, max_consecutive: u64, reaction: MissReaction) -> Self {
        Self {
            faults: Vec::new(),
            dt,
            fallback: match fallback {
                Fallback::Hold => "fallback hold",
                Fallback::Zero => "fallback zero",
                Fallback::Damping => "fallback damping",
            },
            open: Default::default(),
            consecutive_misses: 0,
            max_consecutive,
            reaction,
            enforced_in_streak: false,
            flags_seen: 0,
        }
    }

    /// Adds a fault entry and logs it.
    pub fn push(&mut self, f: FaultReport) -> usize {
        tracing::warn!(
            "fault at tick {} ({:.3} s): {}: {}; reaction: {}{}",
            f.tick,
            f.t,
            f.kind,
            f.detail,
            f.reaction,
            f.detection_ms.map_or(String::new(), |d| format!("; detected in {d:.2} ms"))
        );
        self.faults.push(f);
        self.faults.len() - 1
    }

    fn episode(&mut self, slot: usize, tick: u64, n: u64, kind: &str, reaction: &str, detection_ms: Option<f64>) {
        if let Some(o) = &mut self.open[slot] {
            if tick <= o.last_tick + 1 {
                o.last_tick = tick;
                o.count += n;
                let f = &mut self.faults[o.index];
                f.ticks = tick - f.tick + 1;
                f.detail = format!("{} over {} tick(s)", o.count, f.ticks);
                return;
            }
        }
        let index = self.push(FaultReport {
            tick,
            t: tick as f64 * self.dt,
            kind: kind.into(),
            detail: format!("{n} over 1 tick(s)"),
            reaction: reaction.into(),
            detection_ms,
            ticks: 1,
        });
        self.open[slot] = Some(Open { index, last_tick: tick, count: n });
    }

    /// Takes one record; returns what the supervisor must enforce.
    pub fn record<const N: usize>(&mut self, r: &TickRecord<N>) -> Enforce {
        // Detection time of a miss: the deadline passed and the record reached us; we see the
        // record when we drain, so measure from the tick's ideal time.
        let fallback = self.fallback;
        let detect = |r: &TickRecord<N>| Some(shared_types::rt::now_ns().saturating_sub(r.t_ideal_ns) as f64 / 1e6);
        match r.miss {
            MissCode::NO_TORQUE if r.flags & ipc::RECORD_LOCKSTEP_TIMEOUT != 0 => {
                self.episode(TIMEOUT, r.tick, 1, "lockstep-timeout", fallback, detect(r))
            }
            MissCode::NO_TORQUE => self.episode(MISS, r.tick, 1, "deadline-miss", fallback, detect(r)),
            MissCode::NON_FINITE => {
                self.episode(NON_FINITE, r.tick, 1, "non-finite-torque", &format!("refused; {fallback}"), detect(r))
            }
            _ => {}
        }
        if r.stale > 0 {
            self.episode(STALE, r.tick, u64::from(r.stale), "stale-torque", "discarded, never applied", None);
        }
        if r.duplicate > 0 {
            self.episode(DUPLICATE, r.tick, u64::from(r.duplicate), "duplicate-torque", "discarded", None);
        }
        for (flag, kind, reaction) in [
            (ipc::RECORD_ENVELOPE, "envelope", "safe stop: arm brought to rest, run ended"),
            (ipc::RECORD_SUPERVISOR_LOST, "supervisor-lost", "plant brought the arm to rest and exited"),
            (ipc::RECORD_SAFE_STOP, "safe-stop", "damping torque until at rest, then end"),
        ] {
            if r.flags & flag != 0 && self.flags_seen & flag == 0 {
                self.flags_seen |= flag;
                let detail = match flag {
                    ipc::RECORD_ENVELOPE => {
                        format!("q = ({:.4}, {:.4}) rad, q̇ = ({:.4}, {:.4}) rad/s", r.q[0], r.q[1], r.qd[0], r.qd[1])
                    }
                    _ => "plant in safe-stop".to_string(),
                };
                self.push(FaultReport {
                    tick: r.tick,
                    t: r.tick as f64 * self.dt,
                    kind: kind.into(),
                    detail,
                    reaction: reaction.into(),
                    detection_ms: None,
                    ticks: 1,
                });
            }
        }
        if r.miss != MissCode::NONE && r.flags & ipc::RECORD_SAFE_STOP == 0 {
            self.consecutive_misses += 1;
        } else if r.fallback == FallbackCode::NONE {
            self.consecutive_misses = 0;
            self.enforced_in_streak = false;
        }
        if self.max_consecutive > 0 && self.consecutive_misses >= self.max_consecutive && !self.enforced_in_streak {
            self.enforced_in_streak = true;
            let (enforce, reaction) = match self.reaction {
                MissReaction::SafetyStop => (Enforce::SafetyStop, "safety stop: arm brought to rest, run ended"),
                MissReaction::SwitchLaw => (Enforce::SwitchLaw, "switched to the other law"),
            };
            let first = r.tick + 1 - self.consecutive_misses;
            self.push(FaultReport {
                tick: first,
                t: first as f64 * self.dt,
                kind: "consecutive-misses".into(),
                detail: format!(
                    "{} consecutive deadline misses (limit {})",
                    self.consecutive_misses, self.max_consecutive
                ),
                reaction: reaction.into(),
                detection_ms: Some((r.tick + 1 - first) as f64 * self.dt * 1e3),
                ticks: self.consecutive_misses,
            });
            return enforce;
        }
        Enforce::Nothing
    }
}
