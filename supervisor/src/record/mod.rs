//! Recorded runs: MCAP files that Foxglove opens ([`writer`]), read back ([`reader`]) for
//! `supervisor inspect` and fed to a controller again by `supervisor replay` ([`replay`]).
//!
//! Messages are JSON with a JSON Schema per channel (Foxglove plots JSON fields without
//! plug-ins, and every MCAP reader decodes it without generated code). Log time is the tick's
//! ideal time `k·h` from the start of the run, in ns; publish time is when the value was
//! measured on the same time base (`run`: the plant's CLOCK_MONOTONIC against the START time;
//! `simulate`: equal to the log time). The wall-clock time of tick 0 is in the `tsm-rt`
//! metadata record (`t0_unix_ns`).

pub mod inspect;
pub mod reader;
pub mod replay;
pub mod writer;

use serde::{Deserialize, Serialize};
use tsm_model::outcome::{EpisodeKind, Fault};

/// Topic of the per-tick state: q, q̇ and the reference.
pub const TOPIC_STATE: &str = "/state";
/// Topic of the per-tick torque: the law's and the applied one.
pub const TOPIC_TORQUE: &str = "/torque";
/// Topic of the law's per-tick diagnostics: s, k̂, b̂, branch.
pub const TOPIC_DIAGNOSTICS: &str = "/diagnostics";
/// Topic of the per-tick timing (`run` only): round trip, compute, lateness.
pub const TOPIC_TIMING: &str = "/timing";
/// Topic of the events: law switches, faults, misses, safety stops.
pub const TOPIC_EVENTS: &str = "/events";
/// Name of the metadata record with the run's and the machine's facts.
pub const METADATA_NAME: &str = "tsm-rt";
/// Name of the attachment holding the resolved scenario (TOML).
pub const SCENARIO_ATTACHMENT: &str = "scenario.toml";

/// `/state`: the plant state at `t = k·h` and the reference the controller was given.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateMsg<V> {
    /// Tick `k`.
    pub tick: u64,
    /// `t = k·h`, s.
    pub t: f64,
    /// Joint angles, rad.
    pub q: V,
    /// Joint velocities, rad/s.
    pub qd: V,
    /// Reference `q_r`, rad.
    pub qr: V,
    /// Reference `q̇_r`, rad/s.
    pub qdr: V,
    /// Reference `q̈_r`, rad/s².
    pub qddr: V,
    /// Reference input `r`.
    pub r: V,
    /// Error `e = q − q_r`, rad.
    pub e: V,
}

/// `/torque`: what the law answered and what the plant applied over `[t, t+h)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TorqueMsg<V> {
    /// Tick `k`.
    pub tick: u64,
    /// Law of the torque (the last known under a fallback).
    pub law: String,
    /// Applied torque, N·m.
    pub u: V,
    /// The law's torque (null when the plant applied a fallback instead).
    pub u_law: Option<V>,
    /// `none`, `hold`, `zero` or `damping`.
    pub fallback: String,
    /// Whether the torque limit clipped `u`.
    pub saturated: bool,
}

/// `/diagnostics`: the law's internals at this tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticsMsg<V> {
    /// Tick `k`.
    pub tick: u64,
    /// Active law.
    pub law: String,
    /// Sliding variable.
    pub s: V,
    /// `k̂1..k̂7`.
    pub k_hat: V,
    /// `b̂0..b̂2`.
    pub b_hat: V,
    /// `first-tick`, `otherwise`, `switching`, `boundary-layer` or `fallback`.
    pub branch: String,
}

/// `/timing`: what the stack measured at this tick (`run` only).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimingMsg {
    /// Tick `k`.
    pub tick: u64,
    /// State sent → torque received by the plant, ns (0 without a torque).
    pub roundtrip_ns: u64,
    /// Law step, ns.
    pub compute_ns: u64,
    /// Wake-up − ideal tick time, ns (0 in lockstep).
    pub lateness_ns: u64,
    /// `none`, `no-torque` or `non-finite`.
    pub miss: String,
    /// Torques discarded as stale at this tick.
    pub stale: u32,
    /// Torques discarded as repeats at this tick.
    pub duplicate: u32,
}

/// What an `/events` message reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EventKind {
    /// A law switch took effect.
    LawSwitch,
    /// A fault episode began (summary.json's `faults`).
    Fault,
    /// A tick without a usable torque (`run` only).
    Miss,
    /// The fault that stopped the run.
    SafetyStop,
}

impl EventKind {
    /// Its name in the recording.
    pub fn as_str(self) -> &'static str {
        match self {
            EventKind::LawSwitch => "law-switch",
            EventKind::Fault => "fault",
            EventKind::Miss => "miss",
            EventKind::SafetyStop => "safety-stop",
        }
    }
}

impl std::fmt::Display for EventKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// `/events`: something that happened at a tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventMsg {
    /// Tick.
    pub tick: u64,
    /// Its time, s.
    pub t: f64,
    /// `law-switch`, `fault`, `miss` or `safety-stop`.
    pub kind: EventKind,
    /// Free text (the fault's kind, details and reaction, the miss's kind, the stop's reason).
    pub detail: String,
    /// `fault`: the episode's kind (summary.json's `faults[].kind`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub episode: Option<EpisodeKind>,
    /// `safety-stop`: the fault that stopped the run (summary.json's `outcome.fault`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stop: Option<Fault>,
    /// `law-switch`: the law before.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from: Option<String>,
    /// `law-switch`: the law after.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub to: Option<String>,
}

impl EventMsg {
    /// An event of `kind` at `tick` (its time 0 until the sink fills it in).
    pub fn new(tick: u64, kind: EventKind, detail: String) -> Self {
        Self { tick, t: 0.0, kind, detail, episode: None, stop: None, from: None, to: None }
    }

    /// A fault episode of `episode` that began at `tick`.
    pub fn fault(tick: u64, episode: EpisodeKind, detail: String) -> Self {
        Self { episode: Some(episode), ..Self::new(tick, EventKind::Fault, detail) }
    }

    /// The fault that stopped the run, at `tick`; its detail is the fault's text.
    pub fn safety_stop(tick: u64, fault: &Fault) -> Self {
        Self { stop: Some(fault.clone()), ..Self::new(tick, EventKind::SafetyStop, fault.to_string()) }
    }
}

fn array(len: usize, what: &str) -> serde_json::Value {
    serde_json::json!({"type": "array", "items": {"type": "number"}, "minItems": len, "maxItems": len, "description": what})
}

fn object(title: &str, props: serde_json::Value, required: &[&str]) -> Vec<u8> {
    serde_json::to_vec(&serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": props,
        "required": required,
    }))
    .expect("a JSON value serialises")
}

/// The JSON Schemas of the channels for an arm of `n` joints: (topic, schema name, schema).
pub fn schemas(n: usize) -> Vec<(&'static str, &'static str, Vec<u8>)> {
    let int = |d: &str| serde_json::json!({"type": "integer", "minimum": 0, "description": d});
    let num = |d: &str| serde_json::json!({"type": "number", "description": d});
    let text = |d: &str| serde_json::json!({"type": "string", "description": d});
    vec![
        (
            TOPIC_STATE,
            "tsm_rt.State",
            object(
                "tsm_rt.State",
                serde_json::json!({
                    "tick": int("tick k"), "t": num("k·h, s"),
                    "q": array(n, "joint angles, rad"), "qd": array(n, "joint velocities, rad/s"),
                    "qr": array(n, "reference, rad"), "qdr": array(n, "reference velocity, rad/s"),
                    "qddr": array(n, "reference acceleration, rad/s²"), "r": array(n, "reference input"),
                    "e": array(n, "error q − q_r, rad"),
                }),
                &["tick", "t", "q", "qd", "qr", "qdr", "qddr", "r", "e"],
            ),
        ),
        (
            TOPIC_TORQUE,
            "tsm_rt.Torque",
            object(
                "tsm_rt.Torque",
                serde_json::json!({
                    "tick": int("tick k"), "law": text("ch3 or ch4"),
                    "u": array(n, "applied torque over [t, t+h), N·m"),
                    "u_law": {"type": ["array", "null"], "items": {"type": "number"}, "description": "the law's torque, N·m (null under a fallback)"},
                    "fallback": text("none, hold, zero or damping"),
                    "saturated": {"type": "boolean", "description": "the torque limit clipped u"},
                }),
                &["tick", "law", "u", "u_law", "fallback", "saturated"],
            ),
        ),
        (
            TOPIC_DIAGNOSTICS,
            "tsm_rt.Diagnostics",
            object(
                "tsm_rt.Diagnostics",
                serde_json::json!({
                    "tick": int("tick k"), "law": text("active law"),
                    "s": array(n, "sliding variable"), "k_hat": array(7, "Chapter 3 estimates k̂1..k̂7"),
                    "b_hat": array(3, "Chapter 4 estimates b̂0..b̂2"),
                    "branch": text("first-tick, otherwise, switching, boundary-layer or fallback"),
                }),
                &["tick", "law", "s", "k_hat", "b_hat", "branch"],
            ),
        ),
        (
            TOPIC_TIMING,
            "tsm_rt.Timing",
            object(
                "tsm_rt.Timing",
                serde_json::json!({
                    "tick": int("tick k"), "roundtrip_ns": int("state sent → torque received, ns"),
                    "compute_ns": int("law step, ns"), "lateness_ns": int("wake-up − ideal tick time, ns"),
                    "miss": text("none, no-torque or non-finite"),
                    "stale": int("stale torques discarded"), "duplicate": int("repeated torques discarded"),
                }),
                &["tick", "roundtrip_ns", "compute_ns", "lateness_ns", "miss", "stale", "duplicate"],
            ),
        ),
        (
            TOPIC_EVENTS,
            "tsm_rt.Event",
            object(
                "tsm_rt.Event",
                serde_json::json!({
                    "tick": int("tick"), "t": num("s"), "kind": text("law-switch, fault, miss or safety-stop"),
                    "detail": text("details"),
                    "episode": text("fault: the episode's kind (summary.json's faults[].kind)"),
                    "stop": {"type": "object", "description": "safety-stop: the fault that stopped the run (summary.json's outcome.fault), tagged by its kind"},
                    "from": text("law before (law-switch)"), "to": text("law after (law-switch)"),
                }),
                &["tick", "t", "kind", "detail"],
            ),
        ),
    ]
}

/// The log time of tick `k` at tick length `dt`: `k·h` in ns.
pub fn log_time(k: u64, dt: f64) -> u64 {
    (k as f64 * dt * 1e9).round() as u64
}
