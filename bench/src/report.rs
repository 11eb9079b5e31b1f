//! `bench.json`: the typed report, the side-by-side ratios, the floors and the targets, and
//! the plain-text table printed to stdout.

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

/// The round-trip margin: the stack's round trip within this factor of the paced pair's plus
/// the law's step (`1.2 × (pair + compute)`, at p50 and at p99). The pair against itself
/// resolves it at a percentile when its halves there are within this factor of each other.
pub const ROUNDTRIP_MARGIN: f64 = 1.2;

/// The goal for the transport floor against the anchor (iceoryx2's own benchmark loop), p50.
pub const ANCHOR_MARGIN: f64 = 1.2;

/// The misses margin's least value: the stack may miss this many percentage points of ticks
/// more than the pair, or the pair's halves' spread where that is larger (the misses target);
/// the knee's verdicts and the pair against itself use it alone.
pub const MISS_MARGIN_PCT: f64 = 0.01;

/// Rounding slack of the percentage comparisons.
const PCT_EPSILON: f64 = 1e-9;

/// Whether `pct` percentage points of ticks are within `margin_pct`, rounding slack allowed:
/// the one test behind the misses target, the knee's verdicts and the pair against itself, so
/// that a target and its resolvability cannot drift apart.
fn within_pct(pct: f64, margin_pct: f64) -> bool {
    pct <= margin_pct + PCT_EPSILON
}

/// Whether `pct` percentage points of ticks are within [`MISS_MARGIN_PCT`], with the rounding
/// slack of the misses target.
pub fn within_miss_margin(pct: f64) -> bool {
    within_pct(pct, MISS_MARGIN_PCT)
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
    /// `stack_pct − pair_pct`, percentage points of ticks (what the misses target and
    /// `--find-max-rate` judge).
    pub excess_pct: f64,
    /// `stack / pair` (null unless the pair missed at least [`MISS_RATIO_MIN`] ticks).
    pub ratio: Option<f64>,
}

/// The side-by-side comparisons of one stack case with the paced pair (same rate and wait
/// strategy), the comparisons the targets judge.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Ratios {
    /// Stack round trip against the paced pair's.
    pub roundtrip_vs_pair: Option<RatioSet>,
    /// Stack round trip against the paced pair's plus the stack's compute (the law's step),
    /// percentile by percentile: what the round-trip targets hold within 1.2×.
    #[serde(default)]
    pub roundtrip_vs_pair_plus_compute: Option<RatioSet>,
    /// Stack tick lateness against the paced pair's.
    pub lateness_vs_pair: Option<RatioSet>,
    /// Stack deadline misses against the paced pair's.
    pub misses_vs_pair: Option<MissesVersus>,
    /// The paced pair against itself: how far its own blocks beside this stack disagree.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pair_self: Option<PairSelf>,
}

/// The stack's deadline misses against the timer floor's (a bare loop, one process).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MissesVsTimer {
    /// The stack's misses.
    pub stack: u64,
    /// The timer's misses.
    pub timer: u64,
    /// `stack % − timer %` of their ticks, percentage points.
    pub excess_pct: f64,
}

/// One stack case against the floors that are not the stack's kind of loop (a back-to-back
/// ping-pong, a bare timer): numbers and ratios only, no verdict. They say where the stack's
/// time goes; the targets are judged against the paced pair ([`Ratios`], [`Targets`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Floors {
    /// Round trip against the transport floor (same wait strategy).
    pub roundtrip_vs_transport: Option<RatioSet>,
    /// Round trip against the transport floor plus the stack's compute, percentile by
    /// percentile.
    pub roundtrip_vs_transport_plus_compute: Option<RatioSet>,
    /// Round trip against the hardware floor (same wait strategy).
    pub roundtrip_vs_hardware: Option<RatioSet>,
    /// Tick lateness against the timer floor (same rate and wait strategy).
    pub lateness_vs_timer: Option<RatioSet>,
    /// Deadline misses against the timer floor's (same rate and wait strategy).
    pub misses_vs_timer: Option<MissesVsTimer>,
}

/// The paced pair against itself: the two halves of its blocks (even-numbered and
/// odd-numbered), each interleaved with the stack's blocks alike, are the same software
/// measured twice. The targets' margins applied to one half against the other say what this
/// run can resolve: a difference between stack and pair smaller than the halves' own is what
/// the machine does from one block to the next, not what tsm-rt does.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairSelf {
    /// The pair's misses in each half, % of its ticks: `[even, odd]`.
    pub misses_pct: [f64; 2],
    /// The halves' difference, percentage points (absolute).
    pub misses_spread_pct: f64,
    /// Whether that is within [`MISS_MARGIN_PCT`]: the pair meets `misses ≤ pair + 0.01 %`
    /// against itself, either way round.
    pub misses_margin_resolved: bool,
    /// The larger over the smaller of the halves' round-trip p50s (null where a half has none).
    #[serde(default)]
    pub roundtrip_p50_spread: Option<f64>,
    /// Whether that is within [`ROUNDTRIP_MARGIN`] (null without the spread).
    #[serde(default)]
    pub roundtrip_p50_margin_resolved: Option<bool>,
    /// The larger over the smaller of the halves' round-trip p99s (null where a half has none).
    pub roundtrip_p99_spread: Option<f64>,
    /// Whether that is within [`ROUNDTRIP_MARGIN`] (null without the spread).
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
    /// Their merged round-trip p50, ns (null without a round trip).
    #[serde(default)]
    pub roundtrip_p50_ns: Option<u64>,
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

/// The larger of two positive figures over the smaller (null where either is missing or 0).
fn spread(a: Option<u64>, b: Option<u64>) -> Option<f64> {
    match (a, b) {
        (Some(a), Some(b)) if a > 0 && b > 0 => Some(a.max(b) as f64 / a.min(b) as f64),
        _ => None,
    }
}

impl PairSelf {
    /// The pair against itself, from `pair`'s halves (none with fewer than two blocks).
    pub fn of(pair: &Case) -> Option<Self> {
        let [even, odd] = pair.halves?;
        let misses_pct = [miss_pct(even.misses, even.ticks), miss_pct(odd.misses, odd.ticks)];
        let misses_spread_pct = (misses_pct[0] - misses_pct[1]).abs();
        let roundtrip_p50_spread = spread(even.roundtrip_p50_ns, odd.roundtrip_p50_ns);
        let roundtrip_p99_spread = spread(even.roundtrip_p99_ns, odd.roundtrip_p99_ns);
        Some(Self {
            misses_pct,
            misses_spread_pct,
            misses_margin_resolved: within_miss_margin(misses_spread_pct),
            roundtrip_p50_spread,
            roundtrip_p50_margin_resolved: roundtrip_p50_spread.map(|x| x <= ROUNDTRIP_MARGIN),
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

    /// `pair against itself: its halves' p50s 1.05× apart, p99s 1.45× apart`, for the round-trip
    /// lines (empty without either spread).
    fn roundtrip_note(&self) -> String {
        let parts: Vec<String> = [("p50s", self.roundtrip_p50_spread), ("p99s", self.roundtrip_p99_spread)]
            .iter()
            .filter_map(|&(what, x)| Some(format!("{what} {:.2}× apart", x?)))
            .collect();
        if parts.is_empty() {
            String::new()
        } else {
            format!("pair against itself: its halves' {}", parts.join(", "))
        }
    }
}

/// A target's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// The stack meets the target.
    Met,
    /// The stack does not meet it, by more than the machine's own noise.
    Missed,
    /// The margin is finer than this run resolves: the pair against itself (its halves) is
    /// wider than the margin, or the pair has no halves to tell (one block).
    Unresolved,
    /// A figure the target needs is missing (no pair beside the stack, no compute time).
    #[default]
    NoFloor,
}

impl Verdict {
    /// The word in the table.
    pub const fn as_str(self) -> &'static str {
        match self {
            Verdict::Met => "met",
            Verdict::Missed => "MISSED",
            Verdict::Unresolved => "unresolved",
            Verdict::NoFloor => "no floor",
        }
    }
}

/// A round-trip target at one percentile: `stack ≤ 1.2 × (pair + compute)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct RoundtripTarget {
    /// The verdict: `unresolved` where the pair's halves at this percentile are more than
    /// [`ROUNDTRIP_MARGIN`] apart or the pair has no halves.
    pub verdict: Verdict,
    /// The stack's round trip at the percentile, ns.
    pub stack_ns: Option<u64>,
    /// `1.2 × (pair + compute)` at the percentile, ns.
    pub limit_ns: Option<f64>,
}

impl RoundtripTarget {
    /// The target for the stack's round trip `stack`, the pair's `pair` and the stack's compute
    /// `compute` at one percentile, where the pair against itself there is `resolved` (null:
    /// the pair has no halves, or a half no round trip).
    fn judge(stack: Option<u64>, pair: Option<u64>, compute: Option<u64>, resolved: Option<bool>) -> Self {
        let (Some(s), Some(p), Some(k)) = (stack, pair, compute) else {
            return Self { verdict: Verdict::NoFloor, stack_ns: stack, limit_ns: None };
        };
        let limit = ROUNDTRIP_MARGIN * (p as f64 + k as f64);
        let verdict = match resolved {
            Some(true) if s as f64 <= limit => Verdict::Met,
            Some(true) => Verdict::Missed,
            _ => Verdict::Unresolved,
        };
        Self { verdict, stack_ns: Some(s), limit_ns: Some(limit) }
    }
}

/// The misses target: `stack % − pair % ≤ max(0.01 %, the pair's halves' spread)` of ticks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct MissesTarget {
    /// The verdict: `unresolved` where the pair has no halves (one block) and the stack is
    /// more than 0.01 % over it, which the halves' spread might have covered.
    pub verdict: Verdict,
    /// `stack % − pair %` of ticks, percentage points.
    pub excess_pct: Option<f64>,
    /// `max(0.01, the halves' spread)`, percentage points (0.01 without halves).
    pub margin_pct: Option<f64>,
}

impl MissesTarget {
    /// The target for the misses `versus` the pair, with the pair against itself `pair_self`.
    fn judge(versus: Option<MissesVersus>, pair_self: Option<PairSelf>) -> Self {
        let Some(m) = versus else { return Self::default() };
        let margin = pair_self.map_or(MISS_MARGIN_PCT, |p| p.misses_spread_pct.max(MISS_MARGIN_PCT));
        let verdict = match (within_pct(m.excess_pct, margin), pair_self) {
            (true, _) => Verdict::Met,
            (false, Some(_)) => Verdict::Missed,
            (false, None) => Verdict::Unresolved,
        };
        Self { verdict, excess_pct: Some(m.excess_pct), margin_pct: Some(margin) }
    }
}

/// The performance targets of one stack case, judged against the paced pair at the same rate
/// and wait with the law's step counted: reported, never asserted.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Targets {
    /// Round-trip p50 ≤ 1.2 × (pair p50 + compute p50).
    pub roundtrip_p50: RoundtripTarget,
    /// Round-trip p99 ≤ 1.2 × (pair p99 + compute p99).
    pub roundtrip_p99: RoundtripTarget,
    /// Misses − the pair's ≤ max(0.01 %, the pair's halves' spread) of ticks.
    pub misses: MissesTarget,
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
    /// Stack against the paced pair (stack cases).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ratios: Option<Ratios>,
    /// Stack against the other floors, with no verdict (stack cases).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub floors: Option<Floors>,
    /// Transport floor against the anchor (iceoryx2's own benchmark loop, kind `anchor`) of
    /// the same run: p50 / the anchor's p50 (transport cases; the goal is ≤ [`ANCHOR_MARGIN`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p50_vs_anchor: Option<f64>,
    /// The performance targets, judged against the paced pair (stack cases).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub targets: Option<Targets>,
    /// CPU time the supervisor itself used (getrusage of `supervisor run`, its children
    /// excluded) over all blocks, s (stack cases).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub supervisor_cpu_s: Option<f64>,
    /// The part of it while the loop ran (START to the last record taken; the start-up and the
    /// outputs overlap no tick), s (stack cases).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub supervisor_cpu_running_s: Option<f64>,
    /// That per simulated second (per second of plant time), s/s: the share of one core the
    /// supervisor took from the loop (stack cases).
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
            floors: None,
            p50_vs_anchor: None,
            targets: None,
            supervisor_cpu_s: None,
            supervisor_cpu_running_s: None,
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

/// `a + b` percentile by percentile (the form the round-trip targets add the law's step in;
/// not the percentiles of a sum), with `a`'s count.
fn plus(a: &Percentiles, b: &Percentiles) -> Percentiles {
    Percentiles {
        p50: a.p50 + b.p50,
        p90: a.p90 + b.p90,
        p99: a.p99 + b.p99,
        p999: a.p999 + b.p999,
        p9999: a.p9999 + b.p9999,
        max: a.max + b.max,
        count: a.count,
    }
}

/// Fills in `ratios`, `floors` and `targets` of every stack case from the floors measured
/// beside it; floors below `min_floor_ns` get the excess in µs instead of a ratio.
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
        let pair_rt = pair.and_then(|p| p.roundtrip_ns);
        let ratio = |s: Option<Percentiles>, f: Option<Percentiles>| Some(RatioSet::of(&s?, &f?, min_floor_ns));
        let with_compute = |f: Option<Percentiles>| Some(plus(&f?, &c.compute_ns?));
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
        let pair_self = pair.and_then(PairSelf::of);
        let ratios = Ratios {
            roundtrip_vs_pair: ratio(c.roundtrip_ns, pair_rt),
            roundtrip_vs_pair_plus_compute: ratio(c.roundtrip_ns, with_compute(pair_rt)),
            lateness_vs_pair: ratio(c.lateness_ns, pair.and_then(|p| p.lateness_ns)),
            misses_vs_pair,
            pair_self,
        };
        let floors = Floors {
            roundtrip_vs_transport: ratio(c.roundtrip_ns, transport),
            roundtrip_vs_transport_plus_compute: ratio(c.roundtrip_ns, with_compute(transport)),
            roundtrip_vs_hardware: ratio(c.roundtrip_ns, hardware),
            lateness_vs_timer: ratio(c.lateness_ns, timer.and_then(|t| t.lateness_ns)),
            misses_vs_timer: match (c.misses, timer.and_then(|t| t.misses)) {
                (Some(s), Some(t)) => Some(MissesVsTimer {
                    stack: s,
                    timer: t,
                    excess_pct: miss_pct(s, c.ticks) - miss_pct(t, timer.map_or(0, |t| t.ticks)),
                }),
                _ => None,
            },
        };
        let at = |f: fn(&Percentiles) -> u64| {
            (c.roundtrip_ns.as_ref().map(f), pair_rt.as_ref().map(f), c.compute_ns.as_ref().map(f))
        };
        let (s50, p50, k50) = at(|p| p.p50);
        let (s99, p99, k99) = at(|p| p.p99);
        let targets = Targets {
            roundtrip_p50: RoundtripTarget::judge(
                s50,
                p50,
                k50,
                pair_self.and_then(|p| p.roundtrip_p50_margin_resolved),
            ),
            roundtrip_p99: RoundtripTarget::judge(
                s99,
                p99,
                k99,
                pair_self.and_then(|p| p.roundtrip_p99_margin_resolved),
            ),
            misses: MissesTarget::judge(misses_vs_pair, pair_self),
        };
        filled.push((i, ratios, floors, targets));
    }
    for (i, r, f, t) in filled {
        cases[i].ratios = Some(r);
        cases[i].floors = Some(f);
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

/// The plain-text table printed to stdout: machine, one row per measured quantity, then the
/// stack cases' targets at a glance and their side-by-side lines.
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
        let _ =
            writeln!(out, "supervisor CPU time (its own, children excluded) while the loop ran, per simulated second");
        for c in watched {
            let _ = writeln!(
                out,
                "  {:<24} {:>8.3} ms/s ({:.3} s over {} ticks; {:.3} s with start-up and outputs)",
                c.label(),
                c.supervisor_cpu_per_s.unwrap_or(f64::NAN) * 1e3,
                c.supervisor_cpu_running_s.unwrap_or(f64::NAN),
                c.ticks,
                c.supervisor_cpu_s.unwrap_or(f64::NAN),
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
    let stacks: Vec<&Case> = report.cases.iter().filter(|c| c.kind == CaseKind::Stack && c.targets.is_some()).collect();
    if !stacks.is_empty() {
        targets_at_a_glance(&mut out, report, &stacks);
        side_by_side(&mut out, &stacks, m.ratio_floor_min_ns);
    }
    out
}

/// The targets at a glance: one line per rate × wait with the three verdicts, the supervisor's
/// CPU share of one core, and the misses.
fn targets_at_a_glance(out: &mut String, report: &BenchReport, stacks: &[&Case]) {
    let _ = writeln!(out);
    let _ = writeln!(
        out,
        "targets, against the paced pair with the law's step counted: round trip p50 and p99 ≤ {ROUNDTRIP_MARGIN} × (pair + compute); misses − pair's ≤ max({MISS_MARGIN_PCT} %, the pair's halves' spread) of ticks; unresolved: the margin is finer than the pair against itself resolves"
    );
    let _ = writeln!(
        out,
        "{:>6} {:<7} {:<11} {:<11} {:<11} {:>24}   misses: stack / pair",
        "rate", "wait", "p50", "p99", "misses", "supervisor CPU, 1 core"
    );
    for c in stacks {
        let t = c.targets.unwrap_or_default();
        let cpu = c
            .supervisor_cpu_per_s
            .map_or_else(|| "-".to_string(), |x| format!("{:.2} % ({:.1} ms/s)", 100.0 * x, 1e3 * x));
        let of = |m: Option<u64>, ticks: u64| m.map_or_else(|| "-".to_string(), |m| format!("{m} of {ticks}"));
        let pair = find(&report.cases, CaseKind::Pair, c.rate_hz, c.wait);
        let misses = match pair {
            Some(p) if p.ticks == c.ticks => format!("{} / {} of {}", of_count(c.misses), of_count(p.misses), c.ticks),
            Some(p) => format!("{} / {}", of(c.misses, c.ticks), of(p.misses, p.ticks)),
            None => format!("{} / -", of(c.misses, c.ticks)),
        };
        let _ = writeln!(
            out,
            "{:>6} {:<7} {:<11} {:<11} {:<11} {:>24}   {}",
            c.rate_hz.map_or_else(|| "-".to_string(), |r| r.to_string()),
            c.wait.as_str(),
            t.roundtrip_p50.verdict.as_str(),
            t.roundtrip_p99.verdict.as_str(),
            t.misses.verdict.as_str(),
            cpu,
            misses
        );
    }
}

/// A count or `-`.
fn of_count(v: Option<u64>) -> String {
    v.map_or_else(|| "-".to_string(), |v| v.to_string())
}

/// `limit 12.34 µs` or `no limit`.
fn limit_us(t: &RoundtripTarget) -> String {
    t.limit_ns.map_or_else(|| "no limit".to_string(), |l| format!("limit {:.2} µs", l / 1e3))
}

/// The detailed lines: each stack case against the pair (what the targets judge, with their
/// limits and margins) and against the other floors (no verdict).
fn side_by_side(out: &mut String, stacks: &[&Case], ratio_floor_min_ns: u64) {
    let _ = writeln!(out);
    let _ = writeln!(
        out,
        "stack against its floors, side by side: N.NN× = stack / floor; +N.NNµs = stack − floor where the floor is below {:.2} µs (ratio threshold); the targets are judged on the pair's lines, the other floors carry no verdict",
        ratio_floor_min_ns as f64 / 1e3
    );
    let _ = writeln!(out, "{:>6} {:<7} {:<33} {:>11} {:>11} {:>11}", "rate", "wait", "vs", "p50", "p99", "p99.9");
    for c in stacks {
        let r = c.ratios.unwrap_or_default();
        let f = c.floors.unwrap_or_default();
        let t = c.targets.unwrap_or_default();
        let rate = c.rate_hz.map_or_else(|| "-".to_string(), |r| r.to_string());
        let pair_note = r.pair_self.map_or_else(String::new, |p| p.roundtrip_note());
        let plus_compute = format!(
            "p50 ≤ {m}×: {} ({}), p99 ≤ {m}×: {} ({}){}",
            t.roundtrip_p50.verdict.as_str(),
            limit_us(&t.roundtrip_p50),
            t.roundtrip_p99.verdict.as_str(),
            limit_us(&t.roundtrip_p99),
            if pair_note.is_empty() { String::new() } else { format!("; {pair_note}") },
            m = ROUNDTRIP_MARGIN
        );
        let rows = [
            ("roundtrip / pair", r.roundtrip_vs_pair, String::new()),
            ("roundtrip / (pair + compute)", r.roundtrip_vs_pair_plus_compute, plus_compute),
            ("lateness / pair", r.lateness_vs_pair, String::new()),
            ("roundtrip / transport", f.roundtrip_vs_transport, String::new()),
            ("roundtrip / (transport + compute)", f.roundtrip_vs_transport_plus_compute, String::new()),
            ("roundtrip / hardware", f.roundtrip_vs_hardware, String::new()),
            ("lateness / timer", f.lateness_vs_timer, String::new()),
        ];
        let cell = |v: Option<Versus>| v.map_or_else(|| "-".to_string(), |v| v.show());
        for (i, (name, set, note)) in rows.iter().enumerate() {
            let line = format!(
                "{:>6} {:<7} {:<33} {:>11} {:>11} {:>11}   {}",
                if i == 0 { rate.as_str() } else { "" },
                if i == 0 { c.wait.as_str() } else { "" },
                name,
                cell(set.map(|s| s.p50)),
                cell(set.map(|s| s.p99)),
                cell(set.map(|s| s.p999)),
                note
            );
            let _ = writeln!(out, "{}", line.trim_end());
        }
        if let Some(mv) = r.misses_vs_pair {
            let spread = r.pair_self.map_or_else(
                || "the pair has no halves: one block".to_string(),
                |p| format!("pair against itself: its halves differ by {:.3} %", p.misses_spread_pct),
            );
            let _ = writeln!(
                out,
                "{:>6} {:<7} {:<33} stack {} ({:.3} %) vs pair {} ({:.3} %): {:+.3} % of ticks{}; margin {} ({spread}): {}",
                "",
                "",
                "misses / pair",
                mv.stack,
                mv.stack_pct,
                mv.pair,
                mv.pair_pct,
                mv.excess_pct,
                mv.ratio.map_or_else(String::new, |x| format!(", {x:.2}×")),
                t.misses.margin_pct.map_or_else(|| "-".to_string(), |m| format!("{m:.3} %")),
                t.misses.verdict.as_str()
            );
        }
        if let Some(mt) = f.misses_vs_timer {
            let _ = writeln!(
                out,
                "{:>6} {:<7} {:<33} stack {} vs timer {}: {:+.3} % of ticks",
                "", "", "misses / timer", mt.stack, mt.timer, mt.excess_pct
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(v: u64) -> Percentiles {
        Percentiles { p50: v, p90: 2 * v, p99: 3 * v, p999: 4 * v, p9999: 5 * v, max: 6 * v, count: 10 }
    }

    fn half(blocks: u32, ticks: u64, misses: u64, p50: Option<u64>, p99: Option<u64>) -> Half {
        Half { blocks, ticks, misses, roundtrip_p50_ns: p50, roundtrip_p99_ns: p99 }
    }

    /// A stack case at 1 kHz spin: `ticks` ticks, `misses` of them missed, round trip `p(rt)`
    /// and compute `p(compute)`.
    fn stack(ticks: u64, misses: u64, rt: u64, compute: Option<u64>) -> Case {
        let mut c = Case::new(CaseKind::Stack, Some(1000), WaitKind::Spin);
        c.ticks = ticks;
        c.set_misses(misses);
        c.roundtrip_ns = Some(p(rt));
        c.lateness_ns = Some(p(100));
        c.compute_ns = compute.map(p);
        c
    }

    /// The pair beside [`stack`]: `ticks`, `misses`, round trip `p(rt)`, and its halves.
    fn pair(ticks: u64, misses: u64, rt: u64, halves: Option<[Half; 2]>) -> Case {
        let mut c = Case::new(CaseKind::Pair, Some(1000), WaitKind::Spin);
        c.ticks = ticks;
        c.set_misses(misses);
        c.roundtrip_ns = Some(p(rt));
        c.lateness_ns = Some(p(20));
        c.halves = halves;
        c
    }

    /// Halves that agree: no misses in either, round trips 1.1× apart at p50 and p99.
    fn agreeing(ticks: u64) -> Option<[Half; 2]> {
        Some([half(1, ticks / 2, 0, Some(1000), Some(3000)), half(1, ticks / 2, 0, Some(1100), Some(3300))])
    }

    /// `stack` judged beside `others`: its targets.
    fn targets_of(stack: Case, others: Vec<Case>) -> Targets {
        let mut cases = others;
        cases.push(stack);
        add_ratios(&mut cases, 1000);
        cases.last().unwrap().targets.unwrap()
    }

    #[test]
    fn ratios_floors_and_targets_come_from_the_matching_floors() {
        let s = stack(100, 1, 1100, Some(100));
        let mut transport = Case::new(CaseKind::Transport, None, WaitKind::Spin);
        transport.roundtrip_ns = Some(p(1000));
        let mut other = Case::new(CaseKind::Transport, None, WaitKind::Hybrid);
        other.roundtrip_ns = Some(p(1));
        let mut timer = Case::new(CaseKind::Timer, Some(1000), WaitKind::Spin);
        timer.ticks = 100;
        timer.lateness_ns = Some(p(50));
        timer.set_misses(0);
        let pr = pair(200, 20, 1000, agreeing(200));
        let mut cases = vec![transport, other, timer, pr, s];
        add_ratios(&mut cases, 1000);
        let r = cases[4].ratios.unwrap();
        assert_eq!(r.roundtrip_vs_pair.unwrap().p99.ratio, Some(1.1));
        assert_eq!(r.roundtrip_vs_pair_plus_compute.unwrap().p50.ratio, Some(1.0));
        // The pair's lateness floor is below 1 µs: the excess, not a ratio.
        let late = r.lateness_vs_pair.unwrap().p50;
        assert_eq!((late.ratio, late.excess_us), (None, Some(0.08)));
        let m = r.misses_vs_pair.unwrap();
        assert_eq!((m.stack, m.pair, m.stack_pct, m.pair_pct), (1, 20, 1.0, 10.0));
        assert_eq!(m.excess_pct, -9.0);
        assert_eq!(m.ratio, Some(0.05));

        let f = cases[4].floors.unwrap();
        assert_eq!(f.roundtrip_vs_transport.unwrap().p50.ratio, Some(1.1));
        assert_eq!(f.roundtrip_vs_transport_plus_compute.unwrap().p99.ratio, Some(1.0));
        assert!(f.roundtrip_vs_hardware.is_none());
        let late = f.lateness_vs_timer.unwrap().p99;
        assert_eq!((late.ratio, late.excess_us), (None, Some(0.15)));
        assert_eq!(f.misses_vs_timer, Some(MissesVsTimer { stack: 1, timer: 0, excess_pct: 1.0 }));

        let t = cases[4].targets.unwrap();
        assert_eq!(
            t.roundtrip_p50,
            RoundtripTarget { verdict: Verdict::Met, stack_ns: Some(1100), limit_ns: Some(1320.0) }
        );
        assert_eq!(t.roundtrip_p99.verdict, Verdict::Met);
        assert_eq!(t.misses, MissesTarget { verdict: Verdict::Met, excess_pct: Some(-9.0), margin_pct: Some(0.01) });
        assert_eq!(ratio_floor_min_ns(20), 1000);
        assert_eq!(ratio_floor_min_ns(80), 1600);
    }

    /// p50 and p99 each within 1.2 × (pair + compute), or not; the limits are those numbers.
    #[test]
    fn the_roundtrip_targets_count_the_laws_step() {
        // Limits: p50 1.2 × (1000 + 100) = 1320, p99 1.2 × (3000 + 300) = 3960.
        let t = targets_of(stack(10_000, 0, 1300, Some(100)), vec![pair(10_000, 0, 1000, agreeing(10_000))]);
        assert_eq!((t.roundtrip_p50.verdict, t.roundtrip_p99.verdict), (Verdict::Met, Verdict::Met), "{t:?}");
        assert_eq!((t.roundtrip_p50.limit_ns, t.roundtrip_p99.limit_ns), (Some(1320.0), Some(3960.0)));
        // 1400 > 1320 and 4200 > 3960; without the step (1.2 × 1000 = 1200) 1300 would have missed.
        let t = targets_of(stack(10_000, 0, 1400, Some(100)), vec![pair(10_000, 0, 1000, agreeing(10_000))]);
        assert_eq!((t.roundtrip_p50.verdict, t.roundtrip_p99.verdict), (Verdict::Missed, Verdict::Missed), "{t:?}");
        assert_eq!(t.roundtrip_p99.stack_ns, Some(4200));
    }

    /// Where the pair's halves at a percentile are more than 1.2× apart, or the pair has no
    /// halves, the round-trip target there is unresolved, whichever way it would have fallen.
    #[test]
    fn a_roundtrip_target_finer_than_the_pair_against_itself_is_unresolved() {
        let wide_p99 = Some([half(1, 5000, 0, Some(1000), Some(3000)), half(1, 5000, 0, Some(1100), Some(4000))]);
        let t = targets_of(stack(10_000, 0, 1400, Some(100)), vec![pair(10_000, 0, 1000, wide_p99)]);
        assert_eq!((t.roundtrip_p50.verdict, t.roundtrip_p99.verdict), (Verdict::Missed, Verdict::Unresolved));
        assert_eq!(t.roundtrip_p99.limit_ns, Some(3960.0), "the limit is still given");
        let t = targets_of(stack(10_000, 0, 1000, Some(100)), vec![pair(10_000, 0, 1000, wide_p99)]);
        assert_eq!((t.roundtrip_p50.verdict, t.roundtrip_p99.verdict), (Verdict::Met, Verdict::Unresolved));
        let t = targets_of(stack(10_000, 0, 1000, Some(100)), vec![pair(10_000, 0, 1000, None)]);
        assert_eq!((t.roundtrip_p50.verdict, t.roundtrip_p99.verdict), (Verdict::Unresolved, Verdict::Unresolved));
        // A half without a round trip resolves nothing either.
        let blind = Some([half(1, 5000, 0, None, None), half(1, 5000, 0, Some(1000), Some(3000))]);
        let t = targets_of(stack(10_000, 0, 1000, Some(100)), vec![pair(10_000, 0, 1000, blind)]);
        assert_eq!(t.roundtrip_p50.verdict, Verdict::Unresolved);
    }

    /// One tick more than the pair in 10 000 is exactly the 0.01 % margin: within it, though
    /// 0.07 − 0.06 is 0.010000000000000009 in f64 (the rounding slack); two ticks are not.
    #[test]
    fn the_misses_target_holds_at_exactly_the_margin() {
        let target = |stack_misses: u64| {
            let halves = Some([half(1, 5000, 3, Some(1000), Some(3000)), half(1, 5000, 3, Some(1000), Some(3000))]);
            targets_of(stack(10_000, stack_misses, 1000, Some(100)), vec![pair(10_000, 6, 1000, halves)]).misses
        };
        let t = target(7);
        let excess = t.excess_pct.unwrap();
        assert!(excess > MISS_MARGIN_PCT, "the f64 excess is over the margin's literal: {excess}");
        assert_eq!((t.verdict, t.margin_pct), (Verdict::Met, Some(MISS_MARGIN_PCT)), "{t:?}");
        assert_eq!(target(8).verdict, Verdict::Missed);
        assert_eq!(target(6).verdict, Verdict::Met);
        assert_eq!(target(0).verdict, Verdict::Met);
    }

    /// The margin is the pair's halves' spread where that is wider than 0.01 %.
    #[test]
    fn the_misses_margin_widens_to_the_pair_against_itself() {
        // Halves 0.46 % and 0.28 % of 5000 ticks: 0.18 points apart.
        let halves = Some([half(1, 5000, 23, Some(1000), Some(3000)), half(1, 5000, 14, Some(1000), Some(3000))]);
        let target =
            |m: u64| targets_of(stack(10_000, m, 1000, Some(100)), vec![pair(10_000, 37, 1000, halves)]).misses;
        // 0.37 % + 0.18 % = 0.55 %: 55 misses are within, 56 are not.
        let t = target(55);
        assert_eq!(t.verdict, Verdict::Met, "{t:?}");
        assert!((t.margin_pct.unwrap() - 0.18).abs() < 1e-12, "{t:?}");
        assert_eq!(target(56).verdict, Verdict::Missed);
        // 0.01 % alone would have missed at 39 misses.
        assert_eq!(target(39).verdict, Verdict::Met);
    }

    /// Without halves (one block) the spread is unknown: within 0.01 % is met whatever it is;
    /// beyond, the spread might have covered it, so unresolved, not missed.
    #[test]
    fn the_misses_target_without_halves_is_unresolved_beyond_the_least_margin() {
        let target = |m: u64| targets_of(stack(10_000, m, 1000, Some(100)), vec![pair(10_000, 6, 1000, None)]).misses;
        assert_eq!(target(7).verdict, Verdict::Met);
        let t = target(50);
        assert_eq!((t.verdict, t.margin_pct), (Verdict::Unresolved, Some(MISS_MARGIN_PCT)), "{t:?}");
    }

    /// No pair beside the stack (or no compute time): no target can be judged; the other
    /// floors are still compared.
    #[test]
    fn without_the_pair_no_target_is_judged() {
        let mut transport = Case::new(CaseKind::Transport, None, WaitKind::Spin);
        transport.roundtrip_ns = Some(p(1000));
        // A pair at another rate is not this stack's.
        let mut elsewhere = pair(10_000, 0, 1000, agreeing(10_000));
        elsewhere.rate_hz = Some(2000);
        let mut cases = vec![transport, elsewhere, stack(10_000, 3, 1100, Some(100))];
        add_ratios(&mut cases, 1000);
        let t = cases[2].targets.unwrap();
        assert_eq!(
            (t.roundtrip_p50.verdict, t.roundtrip_p99.verdict, t.misses.verdict),
            (Verdict::NoFloor, Verdict::NoFloor, Verdict::NoFloor)
        );
        assert_eq!((t.roundtrip_p50.stack_ns, t.roundtrip_p50.limit_ns), (Some(1100), None));
        assert_eq!(t.misses, MissesTarget { verdict: Verdict::NoFloor, excess_pct: None, margin_pct: None });
        let r = cases[2].ratios.unwrap();
        assert_eq!((r.roundtrip_vs_pair, r.misses_vs_pair, r.pair_self), (None, None, None));
        assert!(cases[2].floors.unwrap().roundtrip_vs_transport.is_some());

        let t = targets_of(stack(10_000, 0, 1000, None), vec![pair(10_000, 0, 1000, agreeing(10_000))]);
        assert_eq!((t.roundtrip_p50.verdict, t.roundtrip_p99.verdict), (Verdict::NoFloor, Verdict::NoFloor));
        assert_eq!(t.misses.verdict, Verdict::Met, "the misses target needs no compute time");
    }

    #[test]
    fn verdicts_are_written_as_words() {
        let json = serde_json::to_string(&[Verdict::Met, Verdict::Missed, Verdict::Unresolved, Verdict::NoFloor]);
        assert_eq!(json.unwrap(), r#"["met","missed","unresolved","no_floor"]"#);
        let t = targets_of(stack(10_000, 0, 1300, Some(100)), vec![pair(10_000, 0, 1000, None)]);
        let v = serde_json::to_value(t).unwrap();
        let mut keys: Vec<&String> = v.as_object().unwrap().keys().collect();
        keys.sort();
        assert_eq!(keys, ["misses", "roundtrip_p50", "roundtrip_p99"], "exactly the three targets");
        assert_eq!(v["roundtrip_p50"]["verdict"], "unresolved");
        assert_eq!(serde_json::from_value::<Targets>(v).unwrap(), t);
    }

    fn report_of(cases: Vec<Case>) -> BenchReport {
        let machine = Machine {
            cores: 2,
            kernel: "k".into(),
            cpu_model: "cpu".into(),
            virtualization: "none".into(),
            sched_fifo: false,
            mlockall: false,
            pinned: false,
            rt_warnings: Vec::new(),
            clocksource: "tsc".into(),
            steal_pct: None,
            clock_resolution_ns: 20,
            ratio_floor_min_ns: 1000,
            host: None,
        };
        let settings = RunSettings {
            scenario: "s.toml".into(),
            rates_hz: vec![1000],
            waits: vec![WaitKind::Spin],
            duration_s: Some(10.0),
            ticks_per_case: None,
            spin_margin_ns: 0,
            poll_nap_ns: 0,
            plant_core: None,
            controller_core: None,
            quick: false,
            blocks: 2,
            wall_s: 1.0,
        };
        BenchReport { machine, settings, cases }
    }

    /// One line per rate × wait: the three verdicts, the supervisor's share of a core, the
    /// misses of stack and pair.
    #[test]
    fn the_table_gives_each_stacks_verdicts_on_one_line() {
        let mut s = stack(10_000, 12, 1300, Some(100));
        s.supervisor_cpu_per_s = Some(0.0316);
        let mut hybrid = stack(10_000, 0, 1000, Some(100));
        hybrid.wait = WaitKind::Hybrid;
        let mut cases = vec![pair(10_000, 6, 1000, agreeing(10_000)), s, hybrid];
        add_ratios(&mut cases, 1000);
        let text = table(&report_of(cases));
        let lines: Vec<&str> = text.lines().collect();
        let head = lines.iter().position(|l| l.starts_with("targets, against the paced pair")).expect(&text);
        let row: Vec<&str> = lines[head + 2].split_whitespace().collect();
        assert_eq!(row[..5], ["1000", "spin", "met", "met", "MISSED"], "{text}");
        assert!(lines[head + 2].contains("3.16 % (31.6 ms/s)   12 / 6 of 10000"), "{text}");
        let row: Vec<&str> = lines[head + 3].split_whitespace().collect();
        assert_eq!(
            row,
            ["1000", "hybrid", "no", "floor", "no", "floor", "no", "floor", "-", "0", "of", "10000", "/", "-"],
            "{text}"
        );
        let detail = lines.iter().find(|l| l.contains("misses / pair")).expect(&text);
        let said = "+0.060 % of ticks; margin 0.010 % (pair against itself: its halves differ by 0.000 %): MISSED";
        assert!(detail.ends_with(said), "{detail}");
        assert!(text.contains("p50 ≤ 1.2×: met (limit 1.32 µs), p99 ≤ 1.2×: met (limit 3.96 µs)"), "{text}");
    }

    #[test]
    fn the_pair_against_itself_compares_the_halves_of_its_blocks() {
        let mut pr = Case::new(CaseKind::Pair, Some(5000), WaitKind::Hybrid);
        assert_eq!(PairSelf::of(&pr), None, "fewer than two blocks: no halves");
        // 23 and 14 misses in 5000 ticks each: 0.46 % and 0.28 %, 0.18 points apart.
        pr.halves =
            Some([half(1, 5000, 23, Some(10_000), Some(30_000)), half(1, 5000, 14, Some(11_000), Some(20_000))]);
        let s = PairSelf::of(&pr).unwrap();
        assert_eq!(s.misses_pct, [0.46, 0.28]);
        assert!((s.misses_spread_pct - 0.18).abs() < 1e-12, "{s:?}");
        assert!(!s.misses_margin_resolved);
        assert_eq!((s.roundtrip_p99_spread, s.roundtrip_p99_margin_resolved), (Some(1.5), Some(false)));
        assert_eq!((s.roundtrip_p50_spread, s.roundtrip_p50_margin_resolved), (Some(1.1), Some(true)));
        assert_eq!(
            s.misses_note(),
            "pair against itself: its halves differ by 0.180 % (wider than the margin: unresolved here)"
        );
        assert_eq!(s.roundtrip_note(), "pair against itself: its halves' p50s 1.10× apart, p99s 1.50× apart");

        // One miss more in 10 000 ticks is the margin itself, either way round; p99s 1.2× apart
        // are within.
        pr.halves = Some([half(3, 30_000, 6, None, Some(10_000)), half(2, 20_000, 6, None, Some(12_000))]);
        let s = PairSelf::of(&pr).unwrap();
        assert!((s.misses_spread_pct - 0.01).abs() < 1e-12 && s.misses_margin_resolved, "{s:?}");
        assert_eq!(s.roundtrip_p99_margin_resolved, Some(true), "{s:?}");
        assert_eq!(s.roundtrip_note(), "pair against itself: its halves' p99s 1.20× apart");
        pr.halves = Some([half(3, 30_000, 6, None, None), half(2, 20_000, 7, None, Some(12_000))]);
        let s = PairSelf::of(&pr).unwrap();
        assert!(!s.misses_margin_resolved, "0.015 points apart: {s:?}");
        assert_eq!((s.roundtrip_p99_spread, s.roundtrip_note()), (None, String::new()), "a half without a p99");

        // add_ratios puts it beside the stack it alternated with.
        pr.halves = Some([half(1, 5000, 23, None, Some(30_000)), half(1, 5000, 14, None, Some(20_000))]);
        pr.ticks = 10_000;
        pr.set_misses(37);
        let mut s = Case::new(CaseKind::Stack, Some(5000), WaitKind::Hybrid);
        s.ticks = 10_000;
        s.set_misses(40);
        let mut cases = vec![pr, s];
        add_ratios(&mut cases, 1000);
        let r = cases[1].ratios.unwrap();
        assert_eq!(r.pair_self, PairSelf::of(&cases[0]));
    }
}
