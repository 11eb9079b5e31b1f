//! Fault bookkeeping of a run: every fault the supervisor sees becomes one entry of
//! summary.json's `faults`, with the tick, what, the reaction and the time it took to detect.
//!
//! The terminal stays readable: per-tick faults (deadline misses, stale, duplicate and
//! non-finite torques, lockstep timeouts) are logged one by one only at `debug`
//! (`RUST_LOG=debug`); at `info` the first of the run is a WARN line at once, and the rest are
//! summed into at most one WARN line per second with their counts and the worst tick lateness
//! ([`MissLog`]). Everything else (safety stops, envelope, deaths) is logged when it happens.

use serde::{Deserialize, Serialize};
use tsm_model::outcome::EpisodeKind;
use tsm_model::scenario::{Fallback, MissReaction};
use tsm_wire::ipc::{self, FallbackCode, MissCode, TickRecord};

/// One fault of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultReport {
    /// First tick of the fault.
    pub tick: u64,
    /// Its plant time, s.
    pub t: f64,
    /// What: `deadline-miss`, `lockstep-timeout`, `non-finite-torque`, `stale-torque`,
    /// `duplicate-torque`, `consecutive-misses`, `envelope`, `supervisor-lost`, `safe-stop`,
    /// `controller-died`, `remote-lost` or `plant-died`.
    pub kind: EpisodeKind,
    /// Details (ticks affected, counts, exit status).
    pub detail: String,
    /// What the stack did about it.
    pub reaction: String,
    /// Time from the fault to its detection by the supervisor, ms (where it can be measured).
    pub detection_ms: Option<f64>,
    /// Ticks the episode lasted.
    pub ticks: u64,
    /// Last tick of the episode (`tick + ticks − 1`).
    pub end_tick: u64,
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

/// The counts behind one aggregated WARN line.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MissCounts {
    /// Ticks without a usable torque (no torque, non-finite, lockstep timeout).
    pub misses: u64,
    /// Stale torques (another tick's) discarded.
    pub stale: u64,
    /// Duplicate torques discarded.
    pub duplicate: u64,
    /// The worst tick lateness (wake-up after the tick's ideal time) among the counted ticks, ns.
    pub worst_lateness_ns: u64,
}

impl MissCounts {
    fn is_empty(&self) -> bool {
        self.misses == 0 && self.stale == 0 && self.duplicate == 0
    }

    /// The counts as text (what a test parses back).
    pub fn counted(&self) -> String {
        format!(
            "{} deadline miss(es), {} stale torque(s), {} duplicate torque(s); worst tick lateness {:.3} ms",
            self.misses,
            self.stale,
            self.duplicate,
            self.worst_lateness_ns as f64 / 1e6
        )
    }

    /// The aggregated line.
    pub fn line(&self, window_s: f64) -> String {
        format!("in the last {window_s:.1} s: {}", self.counted())
    }
}

/// At most one WARN line per second for the per-tick faults; the first of the run at once.
#[derive(Debug)]
pub struct MissLog {
    pending: MissCounts,
    window_start: std::time::Instant,
    first_logged: bool,
    interval: std::time::Duration,
    /// What the WARN lines reported so far (the first one included): equals the run's totals
    /// once [`MissLog::flush`] has run.
    pub reported: MissCounts,
}

impl MissLog {
    /// A log that writes at most one aggregated line per `interval`.
    pub fn new(interval: std::time::Duration) -> Self {
        Self {
            pending: MissCounts::default(),
            window_start: std::time::Instant::now(),
            first_logged: false,
            interval,
            reported: MissCounts::default(),
        }
    }

    /// Counts one record's per-tick faults.
    fn count<const N: usize>(&mut self, r: &TickRecord<N>, first_line: impl FnOnce() -> String) {
        let misses = u64::from(r.miss != MissCode::NONE);
        let (stale, duplicate) = (u64::from(r.stale), u64::from(r.duplicate));
        if misses + stale + duplicate == 0 {
            return;
        }
        let lateness = r.t_wake_ns.saturating_sub(r.t_ideal_ns);
        if !self.first_logged {
            self.first_logged = true;
            let c = MissCounts { misses, stale, duplicate, worst_lateness_ns: lateness };
            tracing::warn!("first fault of the run: {}; {}", first_line(), c.counted());
            self.add_reported(&c);
            self.window_start = std::time::Instant::now();
            return;
        }
        self.pending.misses += misses;
        self.pending.stale += stale;
        self.pending.duplicate += duplicate;
        self.pending.worst_lateness_ns = self.pending.worst_lateness_ns.max(lateness);
        if self.window_start.elapsed() >= self.interval {
            self.flush();
        }
    }

    fn add_reported(&mut self, c: &MissCounts) {
        self.reported.misses += c.misses;
        self.reported.stale += c.stale;
        self.reported.duplicate += c.duplicate;
        self.reported.worst_lateness_ns = self.reported.worst_lateness_ns.max(c.worst_lateness_ns);
    }

    /// Writes the pending counts as one WARN line (at the end of a run, or when a second has
    /// passed).
    pub fn flush(&mut self) {
        if !self.pending.is_empty() {
            let window = self.window_start.elapsed().as_secs_f64();
            tracing::warn!("{}", self.pending.line(window));
            let c = self.pending;
            self.add_reported(&c);
        }
        self.pending = MissCounts::default();
        self.window_start = std::time::Instant::now();
    }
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
    /// The aggregated terminal lines of the per-tick faults.
    pub miss_log: MissLog,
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
            miss_log: MissLog::new(std::time::Duration::from_secs(1)),
        }
    }

    /// Adds a fault entry and logs it (WARN).
    pub fn push(&mut self, f: FaultReport) -> usize {
        tracing::warn!("{}", Self::text(&f));
        self.faults.push(f);
        self.faults.len() - 1
    }

    /// Adds a per-tick fault entry; its line goes to `debug` only (the aggregated WARN lines of
    /// [`MissLog`] carry it at `info`).
    fn push_quiet(&mut self, f: FaultReport) -> usize {
        tracing::debug!("{}", Self::text(&f));
        self.faults.push(f);
        self.faults.len() - 1
    }

    fn text(f: &FaultReport) -> String {
        format!(
            "fault at tick {} ({:.3} s): {}: {}; reaction: {}{}",
            f.tick,
            f.t,
            f.kind,
            f.detail,
            f.reaction,
            f.detection_ms.map_or(String::new(), |d| format!("; detected in {d:.2} ms"))
        )
    }

    fn episode(
        &mut self,
        slot: usize,
        tick: u64,
        n: u64,
        kind: EpisodeKind,
        reaction: &str,
        detection_ms: Option<f64>,
    ) {
        if let Some(o) = &mut self.open[slot] {
            if tick <= o.last_tick + 1 {
                // The detail is written when the episode closes (no text per tick).
                o.last_tick = tick;
                o.count += n;
                let f = &mut self.faults[o.index];
                f.ticks = tick - f.tick + 1;
                f.end_tick = tick;
                return;
            }
            self.close(slot);
        }
        let index = self.push_quiet(FaultReport {
            tick,
            t: tick as f64 * self.dt,
            kind,
            detail: format!("{n} over 1 tick(s)"),
            reaction: reaction.into(),
            detection_ms,
            ticks: 1,
            end_tick: tick,
        });
        self.open[slot] = Some(Open { index, last_tick: tick, count: n });
    }

    /// Writes the detail of the episode open in `slot` ("COUNT over TICKS tick(s)").
    fn close(&mut self, slot: usize) {
        if let Some(o) = &self.open[slot] {
            let f = &mut self.faults[o.index];
            if f.ticks > 1 {
                f.detail = format!("{} over {} tick(s)", o.count, f.ticks);
            }
        }
    }

    /// The faults so far, each episode's detail up to date (those still open included).
    pub fn faults(&mut self) -> &[FaultReport] {
        for slot in 0..self.open.len() {
            self.close(slot);
        }
        &self.faults
    }

    /// Takes one record; returns what the supervisor must enforce.
    pub fn record<const N: usize>(&mut self, r: &TickRecord<N>) -> Enforce {
        // Detection time of a miss: the deadline passed and the record reached us; we see the
        // record when we drain, so measure from the tick's ideal time.
        let fallback = self.fallback;
        let detect = |r: &TickRecord<N>| Some(tsm_runtime::rt::now_ns().saturating_sub(r.t_ideal_ns) as f64 / 1e6);
        match r.miss {
            MissCode::NO_TORQUE if r.flags & ipc::RECORD_LOCKSTEP_TIMEOUT != 0 => {
                self.episode(TIMEOUT, r.tick, 1, EpisodeKind::LockstepTimeout, fallback, detect(r))
            }
            MissCode::NO_TORQUE => self.episode(MISS, r.tick, 1, EpisodeKind::DeadlineMiss, fallback, detect(r)),
            MissCode::NON_FINITE => {
                let reaction = format!("refused; {fallback}");
                self.episode(NON_FINITE, r.tick, 1, EpisodeKind::NonFiniteTorque, &reaction, detect(r))
            }
            _ => {}
        }
        if r.stale > 0 {
            let n = u64::from(r.stale);
            self.episode(STALE, r.tick, n, EpisodeKind::StaleTorque, "discarded, never applied", None);
        }
        if r.duplicate > 0 {
            self.episode(DUPLICATE, r.tick, u64::from(r.duplicate), EpisodeKind::DuplicateTorque, "discarded", None);
        }
        let faults = &self.faults;
        self.miss_log.count(r, || faults.last().map(Self::text).unwrap_or_default());
        for (flag, kind, reaction) in [
            (ipc::RECORD_ENVELOPE, EpisodeKind::Envelope, "safe stop: arm brought to rest, run ended"),
            (ipc::RECORD_SUPERVISOR_LOST, EpisodeKind::SupervisorLost, "plant brought the arm to rest and exited"),
            (ipc::RECORD_SAFE_STOP, EpisodeKind::SafeStop, "damping torque until at rest, then end"),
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
                    kind,
                    detail,
                    reaction: reaction.into(),
                    detection_ms: None,
                    ticks: 1,
                    end_tick: r.tick,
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
                kind: EpisodeKind::ConsecutiveMisses,
                detail: format!(
                    "{} consecutive deadline misses (limit {})",
                    self.consecutive_misses, self.max_consecutive
                ),
                reaction: reaction.into(),
                detection_ms: Some((r.tick + 1 - first) as f64 * self.dt * 1e3),
                ticks: self.consecutive_misses,
                end_tick: r.tick,
            });
            return enforce;
        }
        Enforce::Nothing
    }
}
