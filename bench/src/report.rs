//! `bench.json`: the typed report, the side-by-side ratios and targets, and the plain-text
//! table printed to stdout.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};
use tsm_core::WaitKind;
use tsm_runtime::machine::HostFacts;
use tsm_runtime::stats::Percentiles;

use crate::stalls::StallEvent;

/// What a case measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CaseKind {
    /// The real-time plant ⇄ controller loop of `supervisor run`.
    Stack,
    /// Floor 1: a bare loop waiting for the same absolute tick schedule (what cyclictest measures).
    Timer,
    /// Floor 2: a raw iceoryx2 ping-pong between two processes with the stack's sample types.
    Transport,
    /// Floor 3: a raw ping-pong over one shared-memory cache line between two processes.
    Hardware,
    /// The miss floor: two processes on the stack's schedule, cores, scheduling and wait
    /// strategy exchanging the stack's samples each tick, with no law, records or supervisor.
    Pair,
    /// Floor 4, the anchor: iceoryx2's own publish-subscribe benchmark loop, ported (two
    /// threads, samples loaned ahead, one clock pair per batch; the `anchor` module).
    Anchor,
}

impl CaseKind {
    /// The name used in files and tables.
    pub const fn as_str(self) -> &'static str {
        match self {
            CaseKind::Stack => "stack",
            CaseKind::Timer => "timer",
            CaseKind::Transport => "transport",
            CaseKind::Hardware => "hardware",
            CaseKind::Pair => "pair",
            CaseKind::Anchor => "anchor",
        }
    }
}

/// Labels of [`Percentiles::values`].
pub const PERCENTILE_LABELS: [&str; 6] = ["p50", "p90", "p99", "p99.9", "p99.99", "max"];

/// What a measuring process asked of the scheduler and got.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RtFacts {
    /// The core the process (thread) was pinned to, if pinning took effect.
    pub pinned_core: Option<usize>,
    /// The SCHED_FIFO priority in effect, if any.
    pub fifo_priority: Option<i32>,
    /// Whether mlockall took effect.
    pub mlocked: bool,
    /// What was asked and not granted.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
}

impl From<tsm_runtime::rt::RtSetup> for RtFacts {
    fn from(s: tsm_runtime::rt::RtSetup) -> Self {
        Self { pinned_core: s.pinned_core, fifo_priority: s.fifo_priority, mlocked: s.mlocked, warnings: s.warnings }
    }
}

/// A floor below this is too close to the clock's resolution for a ratio to mean anything:
/// `max(1 µs, 20 × the measured clock resolution)` (see [`ratio_floor_min_ns`]).
pub const RATIO_FLOOR_MIN_NS: u64 = 1_000;
/// The floor must be at least this many clock resolutions for a ratio.
pub const RATIO_FLOOR_RESOLUTIONS: u64 = 20;

/// The smallest floor value that gets a ratio, for a clock of resolution `clock_resolution_ns`.
pub fn ratio_floor_min_ns(clock_resolution_ns: u64) -> u64 {
    RATIO_FLOOR_MIN_NS.max(RATIO_FLOOR_RESOLUTIONS.saturating_mul(clock_resolution_ns))
}

/// The stack against a floor at one percentile: `ratio` (stack / floor) where the floor is at
/// least `min_floor_ns`, else `excess_us` (stack − floor, µs); exactly one of the two is set.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Versus {
    /// The stack's value, ns.
    pub stack_ns: u64,
    /// The floor's value, ns.
    pub floor_ns: u64,
    /// `stack_ns / floor_ns` (null where the floor is below the ratio threshold).
    pub ratio: Option<f64>,
    /// `(stack_ns − floor_ns) / 1000` (null where `ratio` is given).
    pub excess_us: Option<f64>,
}

impl Versus {
    /// The comparison of `stack` with `floor` under the threshold `min_floor_ns`.
    pub fn of(stack: u64, floor: u64, min_floor_ns: u64) -> Self {
        if floor >= min_floor_ns.max(1) {
            Self { stack_ns: stack, floor_ns: floor, ratio: Some(stack as f64 / floor as f64), excess_us: None }
        } else {
            Self { stack_ns: stack, floor_ns: floor, ratio: None, excess_us: Some((stack as f64 - floor as f64) / 1e3) }
        }
    }

    /// `1.23×` or `+4.56 µs`.
    pub fn show(&self) -> String {
        match (self.ratio, self.excess_us) {
            (Some(r), _) if r >= 1000.0 => format!("{r:.0}×"),
            (Some(r), _) if r >= 0.1 => format!("{r:.2}×"),
            (Some(r), _) => format!("{r:.4}×"),
            (None, Some(e)) => format!("{e:+.2}µs"),
            (None, None) => "-".into(),
        }
    }
}

/// Stack against floor at p50, p99 and p99.9.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RatioSet {
    /// At the median.
    pub p50: Versus,
    /// At p99.
    pub p99: Versus,
    /// At p99.9.
    pub p999: Versus,
}

impl RatioSet {
    /// The comparisons at p50, p99, p99.9.
    pub fn of(stack: &Percentiles, floor: &Percentiles, min_floor_ns: u64) -> Self {
        Self {
            p50: Versus::of(stack.p50, floor.p50, min_floor_ns),
            p99: Versus::of(stack.p99, floor.p99, min_floor_ns),
            p999: Versus::of(stack.p999, floor.p999, min_floor_ns),
        }
    }
}

/// The pair's misses need at least this many for a ratio of the stack's to them.
pub const MISS_RATIO_MIN: u64 = 10;

/// The round-trip margin: the stack's round trip within this factor of its floor (the p99 of
/// the pair's; the p50 of transport + compute; the p99 of pair + compute). The pair against
/// itself resolves it when its halves' p99s are within it too.
pub const ROUNDTRIP_MARGIN: f64 = 1.2;

/// The goal for the transport floor against the anchor (iceoryx2's own benchmark loop), p50.
pub const ANCHOR_MARGIN: f64 = 1.2;

/// The misses margin: the stack may miss at most this many percentage points of ticks more
/// than the pair (the misses target, the knee's verdicts, the pair against itself).
pub const MISS_MARGIN_PCT: f64 = 0.01;

/// Rounding slack of the percentage comparisons.
const PCT_EPSILON: f64 = 1e-9;

/// Whether `pct` percentage points of ticks are within [`MISS_MARGIN_PCT`], rounding slack
/// allowed: the one test behind the misses target, the knee's verdicts and the pair against
/// itself, so that a target and its resolvability cannot drift apart.
pub fn within_miss_margin(pct: f64) -> bool {
    pct <= MISS_MARGIN_PCT + PCT_EPSILON
}

/// The stack's deadline misses against the paced pair's at the same rate and wait.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MissesVersus {
    /// The stack's misses.
    pub stack: u64,
    /// The pair's misses.
    pub pair: u64,
    /// The stack's misses, % of its ticks.
    pub stack_pct: f64,
    /// The pair's misses, % of its ticks.
    pub pair_pct: f64,
    /// `stack_pct − pair_pct`, percentage points of ticks (what `--find-max-rate` judges).
    pub excess_pct: f64,
    /// `stack / pair` (null unless the pair missed at least [`MISS_RATIO_MIN`] ticks).
    pub ratio: Option<f64>,
}

/// The side-by-side comparisons of one stack case.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Ratios {
    /// Stack round trip against the paced pair's (same rate and wait strategy).
    pub roundtrip_vs_pair: Option<RatioSet>,
    /// Stack tick lateness against the paced pair's (same rate and wait strategy).
    pub lateness_vs_pair: Option<RatioSet>,
    /// Stack deadline misses against the paced pair's (same rate and wait strategy).
    pub misses_vs_pair: Option<MissesVersus>,
    /// Stack round trip against the transport floor (same wait strategy).
    pub roundtrip_vs_transport: Option<RatioSet>,
    /// Stack round trip against the hardware floor (same wait strategy).
    pub roundtrip_vs_hardware: Option<RatioSet>,
    /// Stack tick lateness against the timer floor (same rate and wait strategy).
    pub lateness_vs_timer: Option<RatioSet>,
    /// The paced pair against itself: how far its own blocks beside this stack disagree.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pair_self: Option<PairSelf>,
}

/// The paced pair against itself: the two halves of its blocks (even-numbered and
/// odd-numbered), each interleaved with the stack's blocks alike, are the same software
/// measured twice. The misses and p99 targets applied to one half against the other say what
/// this run can resolve: a difference between stack and pair smaller than the halves' own is
/// what the machine does from one block to the next, not what tsm-rt does.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairSelf {
    /// The pair's misses in each half, % of its ticks: `[even, odd]`.
    pub misses_pct: [f64; 2],
    /// The halves' difference, percentage points (absolute).
    pub misses_spread_pct: f64,
    /// Whether that is within the misses margin ([`MISS_MARGIN_PCT`]): the pair
    /// meets `misses ≤ pair + 0.01 %` against itself, either way round.
    pub misses_margin_resolved: bool,
    /// The larger over the smaller of the halves' round-trip p99s (null where a half has none).
    pub roundtrip_p99_spread: Option<f64>,
    /// Whether that is within 1.2×: the pair meets `roundtrip p99 ≤ 1.2×pair` against itself,
    /// either way round (null without the spread).
    pub roundtrip_p99_margin_resolved: Option<bool>,
}

/// One half of a pair case's blocks (`halves`: the even-numbered, then the odd-numbered).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct Half {
    /// Blocks in it.
    pub blocks: u32,
    /// Their ticks.
    pub ticks: u64,
    /// Their deadline misses.
    pub misses: u64,
    /// Their merged round-trip p99, ns (null without a round trip).
    pub roundtrip_p99_ns: Option<u64>,
}

/// `misses` of `ticks`, % (0 without ticks).
fn miss_pct(misses: u64, ticks: u64) -> f64 {
    if ticks == 0 {
        0.0
    } else {
        100.0 * misses as f64 / ticks as f64
    }
}

impl PairSelf {
    /// The pair against itself, from `pair`'s halves (none with fewer than two blocks).
    pub fn of(pair: &Case) -> Option<Self> {
        let [even, odd] = pair.halves?;
        let misses_pct = [miss_pct(even.misses, even.ticks), miss_pct(odd.misses, odd.ticks)];
        let misses_spread_pct = (misses_pct[0] - misses_pct[1]).abs();
        let roundtrip_p99_spread = match (even.roundtrip_p99_ns, odd.roundtrip_p99_ns) {
            (Some(a), Some(b)) if a > 0 && b > 0 => Some(a.max(b) as f64 / a.min(b) as f64),
            _ => None,
        };
        Some(Self {
            misses_pct,
            misses_spread_pct,
            misses_margin_resolved: within_miss_margin(misses_spread_pct),
            roundtrip_p99_spread,
            roundtrip_p99_margin_resolved: roundtrip_p99_spread.map(|x| x <= ROUNDTRIP_MARGIN),
        })
    }

    /// `pair against itself: its halves differ by 0.180 % (…)`, for the misses line.
    pub(crate) fn misses_note(&self) -> String {
        let verdict =
            if self.misses_margin_resolved { "within the margin" } else { "wider than the margin: unresolved here" };
        format!("pair against itself: its halves differ by {:.3} % ({verdict})", self.misses_spread_pct)
    }

    /// ` (pair against itself: its halves' p99s 1.45× apart, …)`, for the round-trip line
    /// (empty without the spread).
    fn p99_note(&self) -> String {
        match (self.roundtrip_p99_spread, self.roundtrip_p99_margin_resolved) {
            (Some(x), Some(ok)) => {
                let m = ROUNDTRIP_MARGIN;
                let verdict = if ok { format!("within {m}×") } else { format!("over {m}×: unresolved here") };
                format!(" (pair against itself: its halves' p99s {x:.2}× apart, {verdict})")
            }
            _ => String::new(),
        }
    }
}

/// The performance targets for one stack case: reported, never asserted (null where a floor
/// is missing or the target does not apply).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct Targets {
    /// Round trip ≤ 1.2 × transport + compute, at p50 and at p99.
    pub roundtrip_within_1_2x_transport_plus_compute: Option<bool>,
    /// Tick lateness ≤ 1.1 × timer lateness at p50, p99 and p99.9.
    pub lateness_within_1_1x_timer: Option<bool>,
    /// Deadline misses ≤ the timer floor's (rates up to 10 kHz only).
    pub misses_at_most_timer: Option<bool>,
    /// Deadline misses ≤ the paced pair's + 0.01 % of ticks (rates up to 10 kHz only).
    #[serde(default)]
    pub misses_within_pair_plus_0_01pct: Option<bool>,
    /// Round-trip p99 ≤ 1.2 × the paced pair's.
    #[serde(default)]
    pub roundtrip_p99_within_1_2x_pair: Option<bool>,
    /// Round-trip p50 ≤ 1.2 × (transport floor p50 + compute p50): the margin over the floor
    /// and the law's step together (`roundtrip_within_1_2x_transport_plus_compute` scales the
    /// floor alone and also asks it of p99).
    #[serde(default)]
    pub roundtrip_p50_within_1_2x_transport_and_compute: Option<bool>,
    /// Round-trip p99 ≤ 1.2 × (the paced pair's p99 + compute p99): the p99 target in the p50
    /// target's form, beside `roundtrip_p99_within_1_2x_pair`: the pair runs no law, so this
    /// one asks whether the stack adds more than its law's step.
    #[serde(default)]
    pub roundtrip_p99_within_1_2x_pair_and_compute: Option<bool>,
}

/// One measured case.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Case {
    /// What was measured.
    pub kind: CaseKind,
    /// Tick rate, Hz (null for the ping-pongs, which run back to back).
    pub rate_hz: Option<u32>,
    /// Wait (and polling) strategy.
    pub wait: WaitKind,
    /// Ticks (stack, timer) or round trips (ping-pongs) measured.
    pub ticks: u64,
    /// Deadline misses (null where no deadline applies).
    pub misses: Option<u64>,
    /// `misses / ticks` (null where no deadline applies).
    pub miss_rate: Option<f64>,
    /// The deadline after the ideal tick start, ns (stack, timer).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deadline_ns: Option<u64>,
    /// Round trip, ns: state published → torque received (stack), ping sent → pong received.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub roundtrip_ns: Option<Percentiles>,
    /// Tick lateness against the ideal absolute schedule, ns.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lateness_ns: Option<Percentiles>,
    /// Controller compute (law step) time, ns.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compute_ns: Option<Percentiles>,
    /// Transport floor: bytes of the state and torque samples it exchanged (the scenario
    /// arm's, as the stack sends them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sample_bytes: Option<[usize; 2]>,
    /// Stalls (gaps between wake-ups longer than 10 periods) as events (timer, pair, stack),
    /// apart from the percentiles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stalls: Option<Vec<StallEvent>>,
    /// Stalls beyond the kept events (more than 256 in a block).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub stalls_dropped: u64,
    /// The interleaved blocks this case was measured in (pair and stack), in run order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub blocks: Vec<Block>,
    /// The pair's blocks in two halves, even-numbered then odd-numbered (pair cases of two
    /// blocks or more): the pair measured twice, for [`PairSelf`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub halves: Option<[Half; 2]>,
    /// Stack against its floors (stack cases).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ratios: Option<Ratios>,
    /// Transport floor against the anchor (iceoryx2's own benchmark loop, kind `anchor`) of
    /// the same run: p50 / the anchor's p50 (transport cases; the goal is ≤ [`ANCHOR_MARGIN`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p50_vs_anchor: Option<f64>,
    /// The performance targets (stack cases).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub targets: Option<Targets>,
    /// CPU time the supervisor itself used (getrusage of `supervisor run`, its children
    /// excluded) over all blocks, s (stack cases).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub supervisor_cpu_s: Option<f64>,
    /// The same per simulated second (per second of plant time), s/s (stack cases).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub supervisor_cpu_per_s: Option<f64>,
    /// `--foxglove`: what the viewer beside the stack read and the stack's server served,
    /// over all blocks (stack cases).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub viewer: Option<crate::viewer::ViewerStats>,
    /// Wall time of the measurement, s.
    pub wall_s: f64,
    /// Share of the machine's CPU time stolen by the hypervisor during the case, % (from
    /// /proc/stat; null where unknown).
    pub steal_pct: Option<f64>,
    /// Scheduler facts of the measuring processes: for floors, [`RtFacts`] of each side; for the
    /// stack, the `rt` object of its summary.json.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rt: Option<serde_json::Value>,
    /// Something worth knowing about the case that did not stop it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    /// Why the case could not be measured (its figures are then missing).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

impl Case {
    /// An empty case of `kind`, to be filled in.
    pub fn new(kind: CaseKind, rate_hz: Option<u32>, wait: WaitKind) -> Self {
        Self {
            kind,
            rate_hz,
            wait,
            ticks: 0,
            misses: None,
            miss_rate: None,
            deadline_ns: None,
            roundtrip_ns: None,
            lateness_ns: None,
            compute_ns: None,
            sample_bytes: None,
            stalls: None,
            stalls_dropped: 0,
            blocks: Vec::new(),
            halves: None,
            ratios: None,
            p50_vs_anchor: None,
            targets: None,
            supervisor_cpu_s: None,
            supervisor_cpu_per_s: None,
            viewer: None,
            wall_s: 0.0,
            steal_pct: None,
            rt: None,
            note: None,
            error: None,
        }
    }

    /// A case of `kind` that could not be measured, and why.
    pub fn failed(kind: CaseKind, wait: WaitKind, error: &dyn std::fmt::Display) -> Self {
        let mut case = Self::new(kind, None, wait);
        case.error = Some(error.to_string());
        case
    }

    /// Sets `misses` and `miss_rate`.
    pub fn set_misses(&mut self, misses: u64) {
        self.misses = Some(misses);
        self.miss_rate = Some(if self.ticks == 0 { 0.0 } else { misses as f64 / self.ticks as f64 });
    }

    /// A short label, e.g. `stack 1000 Hz spin`.
    pub fn label(&self) -> String {
        match self.rate_hz {
            Some(r) => format!("{} {r} Hz {}", self.kind.as_str(), self.wait),
            None => format!("{} {}", self.kind.as_str(), self.wait),
        }
    }
}

fn is_zero(v: &u64) -> bool {
    *v == 0
}

/// One block of an interleaved measurement (pair and stack alternate: P S P S …).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Block {
    /// Its place among the blocks of this rate and wait (0, 1, …); pair and stack blocks of
    /// the same index ran one right after the other, the pair first.
    pub index: u32,
    /// When it started, s after the bench started.
    pub started_s: f64,
    /// Its wall time, s (the stack's includes starting and stopping `supervisor run`).
    pub wall_s: f64,
    /// Ticks measured.
    pub ticks: u64,
    /// Deadline misses.
    pub misses: u64,
    /// Stalls found in it.
    pub stalls: u64,
    /// Its round-trip p99, ns (pair and stack blocks; null without a round trip).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub roundtrip_p99_ns: Option<u64>,
}

/// Facts about the machine and the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Machine {
    /// Cores this process may run on.
    pub cores: usize,
    /// `uname -r`.
    pub kernel: String,
    /// `model name` of /proc/cpuinfo.
    pub cpu_model: String,
    /// Hypervisor or "none", from /proc/cpuinfo's `hypervisor` flag and /sys/class/dmi.
    pub virtualization: String,
    /// Whether SCHED_FIFO was in effect in every floor measurement.
    pub sched_fifo: bool,
    /// Whether mlockall was in effect in every floor measurement.
    pub mlockall: bool,
    /// Whether the two sides of every floor were pinned to cores (different cores for the
    /// ping-pongs on machines with 2+ cores).
    pub pinned: bool,
    /// What was asked of the scheduler and not granted.
    pub rt_warnings: Vec<String>,
    /// Clock source (/sys/devices/system/clocksource/clocksource0/current_clocksource).
    pub clocksource: String,
    /// The CPU time stolen by the hypervisor over the whole bench, %.
    pub steal_pct: Option<f64>,
    /// The clock's resolution as measured: the median step between two consecutive
    /// CLOCK_MONOTONIC reads, ns.
    #[serde(default)]
    pub clock_resolution_ns: u64,
    /// Floors below this get the excess (stack − floor, µs) instead of a ratio:
    /// `max(1 µs, 20 × clock_resolution_ns)`.
    #[serde(default)]
    pub ratio_floor_min_ns: u64,
    /// Host settings: RT throttling, isolated cores, clock source, governor, CONFIG_HZ,
    /// preemption model, steal time before and after.
    #[serde(default)]
    pub host: Option<HostFacts>,
}

/// The settings of the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSettings {
    /// The scenario the stack ran.
    pub scenario: String,
    /// Rates, Hz.
    pub rates_hz: Vec<u32>,
    /// Wait strategies.
    pub waits: Vec<WaitKind>,
    /// Seconds per case (when `ticks_per_case` is null).
    pub duration_s: Option<f64>,
    /// Ticks (or round trips) per case.
    pub ticks_per_case: Option<u64>,
    /// `hybrid`: how long before a target the wait stops sleeping and spins, ns.
    pub spin_margin_ns: u64,
    /// `sleep`: the nap between two polls, ns.
    pub poll_nap_ns: u64,
    /// Core of the plant-side process (the timer loop and the ping side), if pinned.
    pub plant_core: Option<usize>,
    /// Core of the controller-side process (the pong side), if pinned.
    pub controller_core: Option<usize>,
    /// Whether `--quick` was given.
    pub quick: bool,
    /// Interleaved blocks per rate and wait (pair and stack alternate, each block
    /// `1 / blocks` of the case's duration or ticks).
    #[serde(default)]
    pub blocks: u32,
    /// Wall time of the whole bench, s.
    pub wall_s: f64,
}

/// The whole `bench.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BenchReport {
    /// Machine facts.
    pub machine: Machine,
    /// The run's settings.
    pub settings: RunSettings,
    /// Every case, floors first.
    pub cases: Vec<Case>,
}

fn find(cases: &[Case], kind: CaseKind, rate: Option<u32>, wait: WaitKind) -> Option<&Case> {
    cases.iter().find(|c| c.kind == kind && c.rate_hz == rate && c.wait == wait && c.error.is_none())
}

/// Fills in `ratios` and `targets` of every stack case from the floors measured beside it;
/// floors below `min_floor_ns` get the excess in µs instead of a ratio.
pub fn add_ratios(cases: &mut [Case], min_floor_ns: u64) {
    let anchor = cases.iter().find(|c| c.kind == CaseKind::Anchor && c.error.is_none()).and_then(|c| c.roundtrip_ns);
    for c in cases.iter_mut().filter(|c| c.kind == CaseKind::Transport) {
        c.p50_vs_anchor = match (c.roundtrip_ns, anchor) {
            (Some(t), Some(a)) if a.p50 > 0 => Some(t.p50 as f64 / a.p50 as f64),
            _ => None,
        };
    }
    let mut filled = Vec::new();
    for (i, c) in cases.iter().enumerate() {
        if c.kind != CaseKind::Stack || c.error.is_some() {
            continue;
        }
        let transport = find(cases, CaseKind::Transport, None, c.wait).and_then(|f| f.roundtrip_ns);
        let hardware = find(cases, CaseKind::Hardware, None, c.wait).and_then(|f| f.roundtrip_ns);
        let timer = find(cases, CaseKind::Timer, c.rate_hz, c.wait);
        let pair = find(cases, CaseKind::Pair, c.rate_hz, c.wait);
        let ratio = |s: Option<Percentiles>, f: Option<Percentiles>| Some(RatioSet::of(&s?, &f?, min_floor_ns));
        let misses_vs_pair = match (c.misses, pair.and_then(|p| p.misses)) {
            (Some(s), Some(f)) => {
                let (stack_pct, pair_pct) = (miss_pct(s, c.ticks), miss_pct(f, pair.map_or(0, |p| p.ticks)));
                Some(MissesVersus {
                    stack: s,
                    pair: f,
                    stack_pct,
                    pair_pct,
                    excess_pct: stack_pct - pair_pct,
                    ratio: (f >= MISS_RATIO_MIN).then(|| s as f64 / f as f64),
                })
            }
            _ => None,
        };
        let ratios = Ratios {
            roundtrip_vs_pair: ratio(c.roundtrip_ns, pair.and_then(|p| p.roundtrip_ns)),
            lateness_vs_pair: ratio(c.lateness_ns, pair.and_then(|p| p.lateness_ns)),
            misses_vs_pair,
            roundtrip_vs_transport: ratio(c.roundtrip_ns, transport),
            roundtrip_vs_hardware: ratio(c.roundtrip_ns, hardware),
            lateness_vs_timer: ratio(c.lateness_ns, timer.and_then(|t| t.lateness_ns)),
            pair_self: pair.and_then(PairSelf::of),
        };
        let rt_target = match (c.roundtrip_ns, transport, c.compute_ns) {
            (Some(s), Some(f), Some(k)) => Some(
                s.p50 as f64 <= ROUNDTRIP_MARGIN * f.p50 as f64 + k.p50 as f64
                    && s.p99 as f64 <= ROUNDTRIP_MARGIN * f.p99 as f64 + k.p99 as f64,
            ),
            _ => None,
        };
        let late_target = match (c.lateness_ns, timer.and_then(|t| t.lateness_ns)) {
            (Some(s), Some(f)) => Some(
                [(s.p50, f.p50), (s.p99, f.p99), (s.p999, f.p999)].iter().all(|&(a, b)| a as f64 <= 1.1 * b as f64),
            ),
            _ => None,
        };
        let up_to_10k = c.rate_hz.is_some_and(|r| r <= 10_000);
        let miss_target = match (c.misses, timer.and_then(|t| t.misses)) {
            (Some(s), Some(f)) if up_to_10k => Some(s <= f),
            _ => None,
        };
        let pair_rt = pair.and_then(|p| p.roundtrip_ns);
        let targets = Targets {
            roundtrip_within_1_2x_transport_plus_compute: rt_target,
            lateness_within_1_1x_timer: late_target,
            misses_at_most_timer: miss_target,
            misses_within_pair_plus_0_01pct: misses_vs_pair
                .filter(|_| up_to_10k)
                .map(|m| within_miss_margin(m.excess_pct)),
            roundtrip_p99_within_1_2x_pair: match (c.roundtrip_ns, pair_rt) {
                (Some(s), Some(f)) => Some(s.p99 as f64 <= ROUNDTRIP_MARGIN * f.p99 as f64),
                _ => None,
            },
            roundtrip_p50_within_1_2x_transport_and_compute: match (c.roundtrip_ns, transport, c.compute_ns) {
                (Some(s), Some(f), Some(k)) => Some(s.p50 as f64 <= ROUNDTRIP_MARGIN * (f.p50 as f64 + k.p50 as f64)),
                _ => None,
            },
            roundtrip_p99_within_1_2x_pair_and_compute: match (c.roundtrip_ns, pair_rt, c.compute_ns) {
                (Some(s), Some(f), Some(k)) => Some(s.p99 as f64 <= ROUNDTRIP_MARGIN * (f.p99 as f64 + k.p99 as f64)),
                _ => None,
            },
        };
        filled.push((i, ratios, targets));
    }
    for (i, r, t) in filled {
        cases[i].ratios = Some(r);
        cases[i].targets = Some(t);
    }
}

/// ns as µs with three significant-ish digits.
fn us(ns: u64) -> String {
    let v = ns as f64 / 1000.0;
    if v >= 1000.0 {
        format!("{v:.0}")
    } else if v >= 100.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

fn yes_no(b: Option<bool>) -> &'static str {
    match b {
        Some(true) => "yes",
        Some(false) => "NO",
        None => "n/a",
    }
}

/// The plain-text table printed to stdout: machine, one row per measured quantity, then the
/// ratios and targets of the stack cases.
pub fn table(report: &BenchReport) -> String {
    let m = &report.machine;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "machine: {} cores, {}, kernel {}, {}; SCHED_FIFO {}, mlockall {}, pinned {}; steal {}",
        m.cores,
        m.cpu_model,
        m.kernel,
        m.virtualization,
        if m.sched_fifo { "yes" } else { "no" },
        if m.mlockall { "yes" } else { "no" },
        if m.pinned { "yes" } else { "no" },
        m.steal_pct.map_or_else(|| "unknown".to_string(), |s| format!("{s:.2} %")),
    );
    if let Some(h) = &m.host {
        let _ = writeln!(out, "{}", h.line());
    }
    for w in &m.rt_warnings {
        let _ = writeln!(out, "warning: {w}");
    }
    let _ = writeln!(out, "all times in µs");
    let _ = writeln!(
        out,
        "{:<10} {:<10} {:>6} {:<7} {:>8} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "kind", "quantity", "rate", "wait", "ticks", "misses", "p50", "p90", "p99", "p99.9", "p99.99", "max"
    );
    for c in &report.cases {
        let rate = c.rate_hz.map_or_else(|| "-".to_string(), |r| r.to_string());
        let misses = c.misses.map_or_else(|| "-".to_string(), |m| m.to_string());
        if let Some(e) = &c.error {
            let _ = writeln!(
                out,
                "{:<10} {:<10} {:>6} {:<7} error: {}",
                c.kind.as_str(),
                "-",
                rate,
                c.wait.as_str(),
                e.lines().next().unwrap_or("")
            );
            continue;
        }
        let rows = [("roundtrip", c.roundtrip_ns), ("lateness", c.lateness_ns), ("compute", c.compute_ns)];
        let mut first = true;
        for (name, p) in rows {
            let Some(p) = p else { continue };
            let v = p.values().map(us);
            let (ticks, miss) =
                if first { (c.ticks.to_string(), misses.clone()) } else { (String::new(), String::new()) };
            first = false;
            let _ = writeln!(
                out,
                "{:<10} {:<10} {:>6} {:<7} {:>8} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
                c.kind.as_str(),
                name,
                rate,
                c.wait.as_str(),
                ticks,
                miss,
                v[0],
                v[1],
                v[2],
                v[3],
                v[4],
                v[5]
            );
        }
    }
    let against_anchor: Vec<&Case> = report.cases.iter().filter(|c| c.p50_vs_anchor.is_some()).collect();
    if !against_anchor.is_empty() {
        let _ = writeln!(out);
        let _ = writeln!(
            out,
            "transport floor against the anchor (iceoryx2's own benchmark loop, batch means), p50; goal ≤ {ANCHOR_MARGIN}×"
        );
        for c in against_anchor {
            let x = c.p50_vs_anchor.unwrap_or(f64::NAN);
            let _ = writeln!(out, "  {:<24} {x:>6.2}×   {}", c.label(), if x <= ANCHOR_MARGIN { "yes" } else { "NO" });
        }
    }
    let watched: Vec<&Case> = report.cases.iter().filter(|c| c.supervisor_cpu_per_s.is_some()).collect();
    if !watched.is_empty() {
        let _ = writeln!(out);
        let _ = writeln!(out, "supervisor CPU time (its own, children excluded), per simulated second");
        for c in watched {
            let _ = writeln!(
                out,
                "  {:<24} {:>8.3} ms/s ({:.3} s over {} ticks)",
                c.label(),
                c.supervisor_cpu_per_s.unwrap_or(f64::NAN) * 1e3,
                c.supervisor_cpu_s.unwrap_or(f64::NAN),
                c.ticks
            );
        }
    }
    let stalled: Vec<&Case> =
        report.cases.iter().filter(|c| c.stalls.as_ref().is_some_and(|v| !v.is_empty())).collect();
    if !stalled.is_empty() {
        let _ = writeln!(out);
        let _ = writeln!(out, "stalls (gaps between wake-ups > 10 periods), apart from the percentiles");
        for c in stalled {
            let ev = c.stalls.as_deref().unwrap_or_default();
            let worst = ev.iter().map(|e| e.duration_ms).fold(0.0f64, f64::max);
            let total: f64 = ev.iter().map(|e| e.duration_ms).sum();
            let first: Vec<String> = ev
                .iter()
                .take(4)
                .map(|e| {
                    format!("block {} tick {} at {:.1} ms for {:.2} ms", e.block, e.tick, e.start_ms, e.duration_ms)
                })
                .collect();
            let _ = writeln!(
                out,
                "  {:<24} {:>4} stalls, {:.2} ms in all, worst {:.2} ms{}: {}{}",
                c.label(),
                ev.len() as u64 + c.stalls_dropped,
                total,
                worst,
                if c.stalls_dropped > 0 { format!(" ({} not kept)", c.stalls_dropped) } else { String::new() },
                first.join("; "),
                if ev.len() > 4 { "; …" } else { "" }
            );
        }
    }
    let stacks: Vec<&Case> = report.cases.iter().filter(|c| c.kind == CaseKind::Stack && c.ratios.is_some()).collect();
    if !stacks.is_empty() {
        let _ = writeln!(out);
        let _ = writeln!(
            out,
            "stack against its floors, side by side: N.NN× = stack / floor; +N.NNµs = stack − floor where the floor is below {:.2} µs (ratio threshold); targets are reported, not enforced",
            m.ratio_floor_min_ns as f64 / 1e3
        );
        let _ = writeln!(
            out,
            "{:>6} {:<7} {:<22} {:>11} {:>11} {:>11}   target",
            "rate", "wait", "vs", "p50", "p99", "p99.9"
        );
        for c in stacks {
            let r = c.ratios.unwrap_or_default();
            let t = c.targets.unwrap_or_default();
            let rate = c.rate_hz.map_or_else(|| "-".to_string(), |r| r.to_string());
            let timer_misses = report
                .cases
                .iter()
                .find(|f| f.kind == CaseKind::Timer && f.rate_hz == c.rate_hz && f.wait == c.wait)
                .and_then(|f| f.misses)
                .map_or_else(|| "-".to_string(), |m| m.to_string());
            let stack_misses = c.misses.map_or_else(|| "-".to_string(), |m| m.to_string());
            let rows = [
                (
                    "roundtrip / pair",
                    r.roundtrip_vs_pair,
                    format!(
                        "roundtrip p99 ≤ {ROUNDTRIP_MARGIN}×pair: {}{}",
                        yes_no(t.roundtrip_p99_within_1_2x_pair),
                        r.pair_self.map_or_else(String::new, |p| p.p99_note())
                    ),
                ),
                (
                    "lateness / pair",
                    r.lateness_vs_pair,
                    format!(
                        "roundtrip p99 ≤ {ROUNDTRIP_MARGIN}×(pair + compute): {}",
                        yes_no(t.roundtrip_p99_within_1_2x_pair_and_compute)
                    ),
                ),
                (
                    "roundtrip / transport",
                    r.roundtrip_vs_transport,
                    format!(
                        "roundtrip ≤ {m}×transport + compute: {}; p50 ≤ {m}×(transport + compute): {}",
                        yes_no(t.roundtrip_within_1_2x_transport_plus_compute),
                        yes_no(t.roundtrip_p50_within_1_2x_transport_and_compute),
                        m = ROUNDTRIP_MARGIN
                    ),
                ),
                (
                    "lateness / timer",
                    r.lateness_vs_timer,
                    format!("lateness ≤ 1.1×timer: {}", yes_no(t.lateness_within_1_1x_timer)),
                ),
                (
                    "roundtrip / hardware",
                    r.roundtrip_vs_hardware,
                    format!("misses ≤ timer's ({stack_misses} vs {timer_misses}): {}", yes_no(t.misses_at_most_timer)),
                ),
            ];
            let cell = |v: Option<Versus>| v.map_or_else(|| "-".to_string(), |v| v.show());
            for (i, (name, set, target)) in rows.iter().enumerate() {
                let _ = writeln!(
                    out,
                    "{:>6} {:<7} {:<22} {:>11} {:>11} {:>11}   {}",
                    if i == 0 { rate.as_str() } else { "" },
                    if i == 0 { c.wait.as_str() } else { "" },
                    name,
                    cell(set.map(|s| s.p50)),
                    cell(set.map(|s| s.p99)),
                    cell(set.map(|s| s.p999)),
                    target
                );
            }
            if let Some(mv) = r.misses_vs_pair {
                let _ = writeln!(
                    out,
                    "{:>6} {:<7} {:<22} stack {} ({:.3} %) vs pair {} ({:.3} %): {:+.3} % of ticks{}   misses ≤ pair + {MISS_MARGIN_PCT} %: {}{}",
                    "",
                    "",
                    "misses / pair",
                    mv.stack,
                    mv.stack_pct,
                    mv.pair,
                    mv.pair_pct,
                    mv.excess_pct,
                    mv.ratio.map_or_else(String::new, |x| format!(", {x:.2}×")),
                    yes_no(t.misses_within_pair_plus_0_01pct),
                    r.pair_self.map_or_else(String::new, |p| format!("; {}", p.misses_note()))
                );
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(v: u64) -> Percentiles {
        Percentiles { p50: v, p90: 2 * v, p99: 3 * v, p999: 4 * v, p9999: 5 * v, max: 6 * v, count: 10 }
    }

    #[test]
    fn ratios_and_targets_come_from_the_matching_floors() {
        let mut stack = Case::new(CaseKind::Stack, Some(1000), WaitKind::Spin);
        stack.ticks = 100;
        stack.roundtrip_ns = Some(p(1100));
        stack.lateness_ns = Some(p(100));
        stack.compute_ns = Some(p(100));
        stack.set_misses(1);
        let mut transport = Case::new(CaseKind::Transport, None, WaitKind::Spin);
        transport.roundtrip_ns = Some(p(1000));
        let mut other = Case::new(CaseKind::Transport, None, WaitKind::Hybrid);
        other.roundtrip_ns = Some(p(1));
        let mut timer = Case::new(CaseKind::Timer, Some(1000), WaitKind::Spin);
        timer.lateness_ns = Some(p(50));
        timer.misses = Some(0);
        let mut pair = Case::new(CaseKind::Pair, Some(1000), WaitKind::Spin);
        pair.ticks = 200;
        pair.roundtrip_ns = Some(p(1000));
        pair.lateness_ns = Some(p(20));
        pair.set_misses(20);
        let mut cases = vec![transport, other, timer, pair, stack];
        add_ratios(&mut cases, 1000);
        let r = cases[4].ratios.unwrap();
        assert_eq!(r.roundtrip_vs_transport.unwrap().p50.ratio, Some(1.1));
        assert_eq!(r.roundtrip_vs_pair.unwrap().p99.ratio, Some(1.1));
        // Timer and pair lateness floors are below 1 µs: the excess, not a ratio.
        let late = r.lateness_vs_timer.unwrap().p99;
        assert_eq!((late.ratio, late.excess_us), (None, Some(0.15)));
        let late = r.lateness_vs_pair.unwrap().p50;
        assert_eq!((late.ratio, late.excess_us), (None, Some(0.08)));
        assert!(r.roundtrip_vs_hardware.is_none());
        let m = r.misses_vs_pair.unwrap();
        assert_eq!((m.stack, m.pair, m.stack_pct, m.pair_pct), (1, 20, 1.0, 10.0));
        assert_eq!(m.excess_pct, -9.0);
        assert_eq!(m.ratio, Some(0.05));
        let t = cases[4].targets.unwrap();
        assert_eq!(t.roundtrip_within_1_2x_transport_plus_compute, Some(true));
        assert_eq!(t.lateness_within_1_1x_timer, Some(false));
        assert_eq!(t.misses_at_most_timer, Some(false));
        assert_eq!(t.misses_within_pair_plus_0_01pct, Some(true));
        assert_eq!(t.roundtrip_p99_within_1_2x_pair, Some(true));
        // 3300 ≤ 1.2 × (3000 + 300).
        assert_eq!(t.roundtrip_p99_within_1_2x_pair_and_compute, Some(true));
        assert_eq!(ratio_floor_min_ns(20), 1000);
        assert_eq!(ratio_floor_min_ns(80), 1600);
    }

    /// One tick more than the pair in 10 000 is exactly the 0.01 % margin: within it, though
    /// 0.07 − 0.06 is 0.010000000000000009 in f64 (`within_miss_margin`'s rounding slack);
    /// two ticks are not.
    #[test]
    fn the_misses_target_holds_at_exactly_the_margin() {
        let target = |stack_misses: u64| {
            let mut stack = Case::new(CaseKind::Stack, Some(1000), WaitKind::Spin);
            stack.ticks = 10_000;
            stack.set_misses(stack_misses);
            let mut pair = Case::new(CaseKind::Pair, Some(1000), WaitKind::Spin);
            pair.ticks = 10_000;
            pair.set_misses(6);
            let mut cases = vec![pair, stack];
            add_ratios(&mut cases, 1000);
            let excess = cases[1].ratios.unwrap().misses_vs_pair.unwrap().excess_pct;
            (excess, cases[1].targets.unwrap().misses_within_pair_plus_0_01pct)
        };
        let (excess, within) = target(7);
        assert!(excess > MISS_MARGIN_PCT, "the f64 excess is over the margin's literal: {excess}");
        assert_eq!(within, Some(true), "{excess}");
        assert_eq!(target(8).1, Some(false));
        assert_eq!(target(6).1, Some(true));
    }

    fn half(blocks: u32, ticks: u64, misses: u64, p99: Option<u64>) -> Half {
        Half { blocks, ticks, misses, roundtrip_p99_ns: p99 }
    }

    #[test]
    fn the_pair_against_itself_compares_the_halves_of_its_blocks() {
        let mut pair = Case::new(CaseKind::Pair, Some(5000), WaitKind::Hybrid);
        assert_eq!(PairSelf::of(&pair), None, "fewer than two blocks: no halves");
        // 23 and 14 misses in 5000 ticks each: 0.46 % and 0.28 %, 0.18 points apart.
        pair.halves = Some([half(1, 5000, 23, Some(30_000)), half(1, 5000, 14, Some(20_000))]);
        let s = PairSelf::of(&pair).unwrap();
        assert_eq!(s.misses_pct, [0.46, 0.28]);
        assert!((s.misses_spread_pct - 0.18).abs() < 1e-12, "{s:?}");
        assert!(!s.misses_margin_resolved);
        assert_eq!((s.roundtrip_p99_spread, s.roundtrip_p99_margin_resolved), (Some(1.5), Some(false)));
        assert_eq!(
            s.misses_note(),
            "pair against itself: its halves differ by 0.180 % (wider than the margin: unresolved here)"
        );

        // One miss more in 10 000 ticks is the margin itself, either way round; p99s 1.2× apart
        // are within.
        pair.halves = Some([half(3, 30_000, 6, Some(10_000)), half(2, 20_000, 6, Some(12_000))]);
        let s = PairSelf::of(&pair).unwrap();
        assert!((s.misses_spread_pct - 0.01).abs() < 1e-12 && s.misses_margin_resolved, "{s:?}");
        assert_eq!(s.roundtrip_p99_margin_resolved, Some(true), "{s:?}");
        pair.halves = Some([half(3, 30_000, 6, None), half(2, 20_000, 7, Some(12_000))]);
        let s = PairSelf::of(&pair).unwrap();
        assert!(!s.misses_margin_resolved, "0.015 points apart: {s:?}");
        assert_eq!((s.roundtrip_p99_spread, s.p99_note()), (None, String::new()), "a half without a p99");

        // add_ratios puts it beside the stack it alternated with.
        pair.halves = Some([half(1, 5000, 23, Some(30_000)), half(1, 5000, 14, Some(20_000))]);
        pair.ticks = 10_000;
        pair.set_misses(37);
        let mut stack = Case::new(CaseKind::Stack, Some(5000), WaitKind::Hybrid);
        stack.ticks = 10_000;
        stack.set_misses(40);
        let mut cases = vec![pair, stack];
        add_ratios(&mut cases, 1000);
        let r = cases[1].ratios.unwrap();
        assert_eq!(r.pair_self, PairSelf::of(&cases[0]));
        let note = r.pair_self.unwrap().p99_note();
        assert_eq!(note, " (pair against itself: its halves' p99s 1.50× apart, over 1.2×: unresolved here)");
    }
}
