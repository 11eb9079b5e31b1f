//! `bench.json`: the typed report, the side-by-side ratios and targets, and the plain-text
//! table printed to stdout.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};
use shared_types::rt::WaitKind;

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
}

impl CaseKind {
    /// The name used in files and tables.
    pub const fn as_str(self) -> &'static str {
        match self {
            CaseKind::Stack => "stack",
            CaseKind::Timer => "timer",
            CaseKind::Transport => "transport",
            CaseKind::Hardware => "hardware",
        }
    }
}

pub use crate::output::summary::{new_histogram, Percentiles};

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

impl From<shared_types::rt::RtSetup> for RtFacts {
    fn from(s: shared_types::rt::RtSetup) -> Self {
        Self { pinned_core: s.pinned_core, fifo_priority: s.fifo_priority, mlocked: s.mlocked, warnings: s.warnings }
    }
}

/// Stack / floor at p50, p99 and p99.9 (null where the floor is 0 or missing).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct RatioSet {
    /// At the median.
    pub p50: Option<f64>,
    /// At p99.
    pub p99: Option<f64>,
    /// At p99.9.
    pub p999: Option<f64>,
}

impl RatioSet {
    /// `stack / floor` at p50, p99, p99.9.
    pub fn of(stack: &Percentiles, floor: &Percentiles) -> Self {
        let r = |a: u64, b: u64| if b == 0 { None } else { Some(a as f64 / b as f64) };
        Self { p50: r(stack.p50, floor.p50), p99: r(stack.p99, floor.p99), p999: r(stack.p999, floor.p999) }
    }
}

/// The side-by-side ratios of one stack case.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Ratios {
    /// Stack round trip / transport round trip (same wait strategy).
    pub roundtrip_vs_transport: Option<RatioSet>,
    /// Stack round trip / hardware round trip (same wait strategy).
    pub roundtrip_vs_hardware: Option<RatioSet>,
    /// Stack tick lateness / timer lateness (same rate and wait strategy).
    pub lateness_vs_timer: Option<RatioSet>,
}

/// The targets for one stack case: reported, never asserted (null where a floor is
/// missing or the target does not apply).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct Targets {
    /// Round trip ≤ 1.2 × transport + compute, at p50 and at p99.
    pub roundtrip_within_1_2x_transport_plus_compute: Option<bool>,
    /// Tick lateness ≤ 1.1 × timer lateness at p50, p99 and p99.9.
    pub lateness_within_1_1x_timer: Option<bool>,
    /// Deadline misses ≤ the timer floor's (rates up to 10 kHz only).
    pub misses_at_most_timer: Option<bool>,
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
    /// Stack / floor ratios (stack cases).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ratios: Option<Ratios>,
    /// The targets (stack cases).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub targets: Option<Targets>,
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
            ratios: None,
            targets: None,
            wall_s: 0.0,
            steal_pct: None,
            rt: None,
            note: None,
            error: None,
        }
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
    /// Host settings: RT throttling, isolated cores, clock source, governor, CONFIG_HZ,
    /// preemption model, steal time before and after.
    #[serde(default)]
    pub host: Option<super::machine::HostFacts>,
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

/// Fills in `ratios` and `targets` of every stack case from the floors measured beside it.
pub fn add_ratios(cases: &mut [Case]) {
    let mut filled = Vec::new();
    for (i, c) in cases.iter().enumerate() {
        if c.kind != CaseKind::Stack || c.error.is_some() {
            continue;
        }
        let transport = find(cases, CaseKind::Transport, None, c.wait).and_then(|f| f.roundtrip_ns);
        let hardware = find(cases, CaseKind::Hardware, None, c.wait).and_then(|f| f.roundtrip_ns);
        let timer = find(cases, CaseKind::Timer, c.rate_hz, c.wait);
        let ratio = |s: Option<Percentiles>, f: Option<Percentiles>| Some(RatioSet::of(&s?, &f?));
        let ratios = Ratios {
            roundtrip_vs_transport: ratio(c.roundtrip_ns, transport),
            roundtrip_vs_hardware: ratio(c.roundtrip_ns, hardware),
            lateness_vs_timer: ratio(c.lateness_ns, timer.and_then(|t| t.lateness_ns)),
        };
        let rt_target = match (c.roundtrip_ns, transport, c.compute_ns) {
            (Some(s), Some(f), Some(k)) => Some(
                s.p50 as f64 <= 1.2 * f.p50 as f64 + k.p50 as f64 && s.p99 as f64 <= 1.2 * f.p99 as f64 + k.p99 as f64,
            ),
            _ => None,
        };
        let late_target = match (c.lateness_ns, timer.and_then(|t| t.lateness_ns)) {
            (Some(s), Some(f)) => Some(
                [(s.p50, f.p50), (s.p99, f.p99), (s.p999, f.p999)].iter().all(|&(a, b)| a as f64 <= 1.1 * b as f64),
            ),
            _ => None,
        };
        let miss_target = match (c.rate_hz, c.misses, timer.and_then(|t| t.misses)) {
            (Some(r), Some(s), Some(f)) if r <= 10_000 => Some(s <= f),
            _ => None,
        };
        let targets = Targets {
            roundtrip_within_1_2x_transport_plus_compute: rt_target,
            lateness_within_1_1x_timer: late_target,
            misses_at_most_timer: miss_target,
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

fn ratio(r: Option<f64>) -> String {
    r.map_or_else(|| "-".to_string(), |v| if v >= 1000.0 { format!("{v:.0}") } else { format!("{v:.2}") })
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
    let stacks: Vec<&Case> = report.cases.iter().filter(|c| c.kind == CaseKind::Stack && c.ratios.is_some()).collect();
    if !stacks.is_empty() {
        let _ = writeln!(out);
        let _ = writeln!(out, "stack / floor, side by side (targets are reported, not enforced)");
        let _ = writeln!(
            out,
            "{:>6} {:<7} {:<22} {:>8} {:>8} {:>8}   target",
            "rate", "wait", "ratio", "p50", "p99", "p99.9"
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
                    "roundtrip / transport",
                    r.roundtrip_vs_transport,
                    format!(
                        "roundtrip ≤ 1.2×transport + compute: {}",
                        yes_no(t.roundtrip_within_1_2x_transport_plus_compute)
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
            for (i, (name, set, target)) in rows.iter().enumerate() {
                let s = set.unwrap_or_default();
                let _ = writeln!(
                    out,
                    "{:>6} {:<7} {:<22} {:>8} {:>8} {:>8}   {}",
                    if i == 0 { rate.as_str() } else { "" },
                    if i == 0 { c.wait.as_str() } else { "" },
                    name,
                    ratio(s.p50),
                    ratio(s.p99),
                    ratio(s.p999),
                    target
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
    fn percentiles_of_a_histogram_are_ordered() {
        let mut h = new_histogram();
        for v in 0..100_000u64 {
            h.saturating_record(v * 7 % 10_007);
        }
        h.saturating_record(u64::MAX);
        let q = Percentiles::of(&h);
        assert!(q.ordered(), "{q:?}");
        assert_eq!(q.count, 100_001);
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
        let mut cases = vec![transport, other, timer, stack];
        add_ratios(&mut cases);
        let r = cases[3].ratios.unwrap();
        assert_eq!(r.roundtrip_vs_transport.unwrap().p50, Some(1.1));
        assert_eq!(r.lateness_vs_timer.unwrap().p99, Some(2.0));
        assert!(r.roundtrip_vs_hardware.is_none());
        let t = cases[3].targets.unwrap();
        assert_eq!(t.roundtrip_within_1_2x_transport_plus_compute, Some(true));
        assert_eq!(t.lateness_within_1_1x_timer, Some(false));
        assert_eq!(t.misses_at_most_timer, Some(false));
    }
}
