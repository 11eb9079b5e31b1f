//! What top shows of a stack, from the supervisor's WATCH answers: the latest [`Snapshot`], the
//! round trip's recent history for the sparkline, and, once the stack is gone, how its run
//! ended ([`Ending`]: the typed outcome of its summary.json).

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use tsm_core::{Exit, LawId};
use tsm_model::outcome::{Outcome, RunEnd};
use tsm_wire::ipc::{self, ControlResponse, Health, RunState, WatchEventKind, WirePercentiles};

/// Polls whose round trip the sparkline keeps.
pub const HISTORY: usize = 240;

/// p50, p99 and max of a latency, ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Spread {
    /// Median.
    pub p50: u64,
    /// 99th percentile.
    pub p99: u64,
    /// Maximum.
    pub max: u64,
    /// Samples.
    pub count: u64,
}

impl From<&WirePercentiles> for Spread {
    fn from(w: &WirePercentiles) -> Self {
        Self { p50: w.values[0], p99: w.values[2], max: w.values[5], count: w.count }
    }
}

/// One latency over the last second and over the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Timing {
    /// The last second.
    pub recent: Spread,
    /// The whole run.
    pub run: Spread,
}

/// An event of the run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Event {
    /// Its tick.
    pub tick: u64,
    /// A law switch (else a fault).
    pub law_switch: bool,
    /// What happened.
    pub text: String,
}

/// A stack as one WATCH answer shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    /// Stack name and scenario, as the supervisor names them.
    pub title: String,
    /// Starting, running, stopping.
    pub state: RunState,
    /// Real time (else lockstep).
    pub realtime: bool,
    /// The active law.
    pub law: Option<LawId>,
    /// The last tick drained.
    pub tick: u64,
    /// Ticks of the run.
    pub ticks_total: u64,
    /// Tick rate, Hz.
    pub rate_hz: f64,
    /// Deadline misses over the run.
    pub misses: u64,
    /// Deadline misses over the last second.
    pub misses_recent: u64,
    /// Ticks drained over the last second.
    pub ticks_recent: u64,
    /// Round trip state sent → torque received.
    pub roundtrip: Timing,
    /// Tick lateness.
    pub lateness: Timing,
    /// Controller compute.
    pub compute: Timing,
    /// `|e|` per joint at the last tick.
    pub abs_e: Vec<f64>,
    /// `|u|` per joint at the last tick.
    pub abs_u: Vec<f64>,
    /// The newest events, oldest first.
    pub events: Vec<Event>,
    /// Events of the run so far.
    pub events_total: u64,
    /// The last law switch (its tick and the law switched to), if there was one.
    pub last_switch: Option<(u64, Option<LawId>)>,
    /// plant-proc's health.
    pub plant: Health,
    /// controller-proc's health.
    pub controller: Health,
    /// The run's output directory.
    pub out_dir: PathBuf,
}

impl Snapshot {
    /// The snapshot of a WATCH answer.
    pub fn of(r: &ControlResponse) -> Self {
        let dof = (r.dof as usize).min(r.abs_e.len());
        let shown = (r.events_total as usize).min(r.events.len());
        let events = r.events[..shown]
            .iter()
            .map(|e| Event {
                tick: e.tick,
                law_switch: e.kind == WatchEventKind::LAW_SWITCH,
                text: ipc::get_text(&e.text),
            })
            .collect();
        Self {
            title: ipc::get_text(&r.message),
            state: r.state,
            realtime: r.realtime == 1,
            law: r.active_law.law(),
            tick: r.tick,
            ticks_total: r.ticks_total,
            rate_hz: r.rate_hz,
            misses: r.deadline_misses,
            misses_recent: r.recent_misses,
            ticks_recent: r.recent_ticks,
            roundtrip: Timing { recent: (&r.recent_roundtrip).into(), run: (&r.roundtrip).into() },
            lateness: Timing { recent: (&r.recent_lateness).into(), run: (&r.lateness).into() },
            compute: Timing { recent: (&r.recent_compute).into(), run: (&r.compute).into() },
            abs_e: r.abs_e[..dof].to_vec(),
            abs_u: r.abs_u[..dof].to_vec(),
            events,
            events_total: r.events_total,
            last_switch: (r.last_switch.kind == WatchEventKind::LAW_SWITCH)
                .then(|| (r.last_switch.tick, r.last_switch.law.law())),
            plant: r.plant_health,
            controller: r.controller_health,
            out_dir: PathBuf::from(ipc::get_text(&r.out_dir)),
        }
    }
}

/// The round trip's recent p99 of each poll, µs, newest last.
#[derive(Debug, Clone, Default)]
pub struct History {
    roundtrip_p99_us: VecDeque<u64>,
}

impl History {
    /// Adds a poll's snapshot.
    pub fn push(&mut self, s: &Snapshot) {
        if self.roundtrip_p99_us.len() == HISTORY {
            self.roundtrip_p99_us.pop_front();
        }
        self.roundtrip_p99_us.push_back(s.roundtrip.recent.p99.div_ceil(1000));
    }

    /// The last `width` values, oldest first.
    pub fn roundtrip(&self, width: usize) -> Vec<u64> {
        let skip = self.roundtrip_p99_us.len().saturating_sub(width);
        self.roundtrip_p99_us.iter().skip(skip).copied().collect()
    }
}

/// How a stack that top watched ended: the typed outcome of its summary.json, or why there is
/// none.
#[derive(Debug, Clone, PartialEq)]
pub enum Ending {
    /// The run's summary.json: its outcome, its ticks and its deadline misses.
    Ran {
        /// What ended it and the fault that stopped it, if one did.
        outcome: Outcome,
        /// Ticks.
        ticks: u64,
        /// Deadline misses.
        misses: u64,
    },
    /// The supervisor died: no summary.json.
    Died,
    /// summary.json is there but unreadable.
    Unreadable(String),
}

impl Ending {
    /// The ending the summary.json in `out_dir` records; `Died` without one.
    pub fn read(out_dir: &Path) -> Self {
        #[derive(serde::Deserialize)]
        struct Ended {
            outcome: Outcome,
            #[serde(default)]
            ticks: u64,
            #[serde(default)]
            deadline_misses: u64,
        }
        let path = out_dir.join("summary.json");
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Self::Died,
            Err(e) => return Self::Unreadable(format!("{}: {e}", path.display())),
        };
        match serde_json::from_str::<Ended>(&text) {
            Ok(s) => Self::Ran { outcome: s.outcome, ticks: s.ticks, misses: s.deadline_misses },
            Err(e) => Self::Unreadable(format!("{}: {e}", path.display())),
        }
    }

    /// The exit code top gives after it: the run's ([`Outcome::exit`]: 1 after a fault);
    /// 1 when its supervisor died or its summary cannot be read.
    pub fn exit(&self) -> Exit {
        match self {
            Self::Ran { outcome, .. } => outcome.exit(),
            Self::Died | Self::Unreadable(_) => Exit::Fault,
        }
    }

    /// One line for people.
    pub fn describe(&self) -> String {
        match self {
            Self::Ran { outcome, ticks, misses } => match (&outcome.fault, outcome.end) {
                (Some(f), _) => format!("safety stop after {ticks} ticks: {f}"),
                (None, RunEnd::Completed) => format!("completed: {ticks} ticks, {misses} deadline misses"),
                (None, RunEnd::StopCommand) => format!("stopped by a stop command after {ticks} ticks"),
                (None, RunEnd::Signal) => format!("stopped by a signal after {ticks} ticks"),
                (None, end) => format!("ended ({end}) after {ticks} ticks"),
            },
            Self::Died => "its supervisor died: no summary.json".to_string(),
            Self::Unreadable(why) => format!("ended; its summary is unreadable: {why}"),
        }
    }
}

/// A health for people.
pub fn health_name(h: Health) -> &'static str {
    match h {
        Health::STARTING => "starting",
        Health::ALIVE => "alive",
        Health::EXITED => "exited",
        _ => "dead",
    }
}

/// A run state for people.
pub fn state_name(s: RunState) -> &'static str {
    match s {
        RunState::STARTING => "starting",
        RunState::RUNNING => "running",
        _ => "stopping",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tsm_model::outcome::Fault;

    #[test]
    fn a_watch_answer_becomes_a_snapshot() {
        let mut r = ControlResponse { dof: 2, events_total: 11, tick: 41, ..ControlResponse::default() };
        r.abs_e[..2].copy_from_slice(&[0.1, 0.2]);
        r.recent_roundtrip.values = [1, 2, 3, 4, 5, 6];
        for (i, e) in r.events.iter_mut().enumerate() {
            e.tick = i as u64;
            e.kind = if i == 0 { WatchEventKind::LAW_SWITCH } else { WatchEventKind::FAULT };
            ipc::put_text(&mut e.text, &format!("event {i}"));
        }
        let s = Snapshot::of(&r);
        assert_eq!(s.abs_e, [0.1, 0.2]);
        assert_eq!(s.events.len(), ipc::WATCH_EVENTS);
        assert!(s.events[0].law_switch && !s.events[1].law_switch);
        assert_eq!(s.events[7].text, "event 7");
        assert_eq!((s.roundtrip.recent.p50, s.roundtrip.recent.p99, s.roundtrip.recent.max), (1, 3, 6));
        let mut h = History::default();
        for _ in 0..HISTORY + 5 {
            h.push(&s);
        }
        assert_eq!(h.roundtrip(10), vec![1; 10]);
        assert_eq!(h.roundtrip(1000).len(), HISTORY);
    }

    #[test]
    fn the_ending_is_the_typed_outcome_of_summary_json() {
        let dir = std::env::temp_dir().join(format!("tsm-top-outcome-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        assert_eq!(Ending::read(&dir), Ending::Died);
        let write = |o: &Outcome, ticks: u64| {
            let v = serde_json::json!({"outcome": o, "ticks": ticks, "deadline_misses": 1, "ended_by": "ignored"});
            std::fs::write(dir.join("summary.json"), v.to_string()).unwrap();
        };
        let completed = Outcome::of(None, None);
        write(&completed, 10);
        let e = Ending::read(&dir);
        assert_eq!(e, Ending::Ran { outcome: completed, ticks: 10, misses: 1 });
        assert_eq!((e.describe().as_str(), e.exit()), ("completed: 10 ticks, 1 deadline misses", Exit::Success));
        write(&Outcome::of(Some(RunEnd::StopCommand), None), 5);
        assert_eq!(Ending::read(&dir).describe(), "stopped by a stop command after 5 ticks");
        let fault = Fault::EnvelopeLeft { tick: 3 };
        write(&Outcome::of(None, Some(fault.clone())), 3);
        let e = Ending::read(&dir);
        assert_eq!(e.describe(), format!("safety stop after 3 ticks: {fault}"));
        assert_eq!(e.exit(), Exit::Fault);
        std::fs::write(dir.join("summary.json"), "{").unwrap();
        assert!(matches!(Ending::read(&dir), Ending::Unreadable(_)));
        std::fs::remove_dir_all(&dir).ok();
    }
}
