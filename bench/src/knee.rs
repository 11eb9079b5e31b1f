//! `max_rate.json` and its verdicts: the knee of `supervisor bench --find-max-rate`. Per wait
//! strategy the rate is raised along a ladder (1, 2, 4, … 128 kHz, or `--rates`) and, at each
//! rate, the paced pair and the stack run interleaved in blocks (the `search` module runs
//! them). A rate is sustainable
//!
//! * for the **pair** when its misses are at most [`MISS_MARGIN_PCT`] % of its ticks;
//! * for the **stack** when the pair sustains it and the stack's misses exceed the pair's by
//!   at most [`MISS_MARGIN_PCT`] % of ticks (so the stack's highest rate is never above the
//!   pair's).
//!
//! Once the stack fails, the ladder goes on with the pair alone until the pair fails too.
//! Where the default ladder's lowest rung already fails (a side sustains no rate tried), the
//! rate is halved below it ([`below_the_ladder`]) down to [`LADDER_DOWN_MIN_HZ`], until both
//! sides have a sustained rate; then [`BISECT_STEPS`] bisections between the last sustained
//! and the first failed rate sharpen each knee. The highest sustainable rate of a side is the
//! highest sustained rate below its lowest failed one ([`knee`]). This module holds the
//! report ([`MaxRateReport`]), the verdicts and the table; it measures nothing.

use serde::{Deserialize, Serialize};
use tsm_core::WaitKind;
use tsm_runtime::machine::HostFacts;

use crate::report::{within_miss_margin, Case, Half, PairSelf, MISS_MARGIN_PCT};

/// The default ladder: 1 kHz doubled up to 128 kHz.
pub const LADDER_HZ: [u32; 8] = [1000, 2000, 4000, 8000, 16_000, 32_000, 64_000, 128_000];
/// Below the default ladder, the rate is halved down to this, Hz (at 10 000 ticks a side,
/// 80 s each).
pub const LADDER_DOWN_MIN_HZ: u32 = 125;
/// Bisections between the last sustained and the first failed rate, per side.
pub const BISECT_STEPS: u32 = 2;
/// Bisection stops when the two rates are this close, Hz.
pub const BISECT_RESOLUTION_HZ: u32 = 100;
/// Default seconds per kind per rate, at least.
pub const DEFAULT_RATE_SECONDS: f64 = 2.0;
/// Without `--rate-duration`, each rate runs at least this many ticks per kind, so that a
/// single miss is within [`MISS_MARGIN_PCT`] (1 in 10 000 is 0.01 %).
pub const DEFAULT_MIN_TICKS: u64 = 10_000;

/// One rate tried.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Step {
    /// Rate, Hz.
    pub rate_hz: u32,
    /// The deadline both sides were judged by, ns after the tick was due.
    pub deadline_ns: u64,
    /// Ticks of the pair (all blocks).
    pub pair_ticks: u64,
    /// The pair's misses.
    pub pair_misses: u64,
    /// The pair's misses, % of its ticks.
    pub pair_miss_pct: f64,
    /// The pair's stalls (gaps > 10 periods).
    pub pair_stalls: u64,
    /// The pair's round-trip p99, ns.
    pub pair_roundtrip_p99_ns: Option<u64>,
    /// Whether the pair sustains the rate (`pair_miss_pct ≤ 0.01`).
    pub pair_ok: bool,
    /// Ticks of the stack (null where the stack was not run: above its knee).
    pub stack_ticks: Option<u64>,
    /// The stack's misses.
    pub stack_misses: Option<u64>,
    /// The stack's misses, % of its ticks.
    pub stack_miss_pct: Option<f64>,
    /// The stack's stalls.
    pub stack_stalls: Option<u64>,
    /// The stack's round-trip p99, ns.
    pub stack_roundtrip_p99_ns: Option<u64>,
    /// `stack_miss_pct − pair_miss_pct`, percentage points.
    pub excess_pct: Option<f64>,
    /// Whether the stack sustains the rate (`pair_ok` and `excess_pct ≤ 0.01`).
    pub stack_ok: Option<bool>,
    /// The pair's halves at this rate (its even-numbered blocks, then its odd-numbered ones, as
    /// in bench.json's `halves`); null with one block.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pair_halves: Option<[Half; 2]>,
    /// The pair against itself at this rate (as bench.json's `ratios.pair_self`): where its
    /// halves differ by more than the margin, this rate's verdicts are finer than the
    /// machine's noise. Null with one block.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pair_self: Option<PairSelf>,
    /// Why a side could not be measured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// The knee of one wait strategy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WaitKnee {
    /// The wait strategy.
    pub wait: WaitKind,
    /// The highest rate the stack sustains (null: not even the lowest tried).
    pub stack_max_rate_hz: Option<u32>,
    /// The lowest rate the stack failed at (null: it sustained every rate tried).
    pub stack_first_failed_hz: Option<u32>,
    /// The highest rate the pair sustains.
    pub pair_max_rate_hz: Option<u32>,
    /// The lowest rate the pair failed at.
    pub pair_first_failed_hz: Option<u32>,
    /// Every rate tried, by rate.
    pub steps: Vec<Step>,
}

/// `max_rate.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MaxRateReport {
    /// How a rate is judged.
    pub criterion: String,
    /// [`MISS_MARGIN_PCT`].
    pub margin_pct: f64,
    /// Seconds per kind per rate (`null`: the default, max(2 s, 10 000 ticks)).
    pub rate_duration_s: Option<f64>,
    /// Interleaved blocks per rate.
    pub blocks: u32,
    /// The scenario the stack ran.
    pub scenario: String,
    /// Cores this process may use.
    pub cores: usize,
    /// `uname -r`.
    pub kernel: String,
    /// /proc/loadavg at the start and at the end.
    pub loadavg: [Option<String>; 2],
    /// Host settings (RT throttling, isolated cores, …).
    pub host: HostFacts,
    /// Per wait strategy.
    pub waits: Vec<WaitKnee>,
    /// Wall time, s.
    pub wall_s: f64,
}

fn pct(m: u64, n: u64) -> f64 {
    if n == 0 {
        100.0
    } else {
        100.0 * m as f64 / n as f64
    }
}

/// A step from the pair's and the stack's cases.
pub fn judge(rate_hz: u32, deadline_ns: u64, pair: &Case, stack: Option<&Case>) -> Step {
    let mut errors = Vec::new();
    if let Some(e) = &pair.error {
        errors.push(format!("pair: {e}"));
    }
    let pair_misses = pair.misses.unwrap_or(pair.ticks);
    let pair_miss_pct = pct(pair_misses, pair.ticks);
    let pair_ok = pair.error.is_none() && within_miss_margin(pair_miss_pct);
    let stalls = |c: &Case| c.stalls.as_ref().map_or(0, |v| v.len() as u64) + c.stalls_dropped;
    let mut s = Step {
        rate_hz,
        deadline_ns,
        pair_ticks: pair.ticks,
        pair_misses,
        pair_miss_pct,
        pair_stalls: stalls(pair),
        pair_roundtrip_p99_ns: pair.roundtrip_ns.map(|p| p.p99),
        pair_ok,
        stack_ticks: None,
        stack_misses: None,
        stack_miss_pct: None,
        stack_stalls: None,
        stack_roundtrip_p99_ns: None,
        excess_pct: None,
        stack_ok: None,
        pair_halves: pair.halves,
        pair_self: PairSelf::of(pair),
        error: None,
    };
    if let Some(c) = stack {
        match &c.error {
            Some(e) => {
                errors.push(format!("stack: {e}"));
                s.stack_ok = Some(false);
            }
            None => {
                let m = c.misses.unwrap_or(c.ticks);
                let p = pct(m, c.ticks);
                let excess = p - pair_miss_pct;
                s.stack_ticks = Some(c.ticks);
                s.stack_misses = Some(m);
                s.stack_miss_pct = Some(p);
                s.stack_stalls = Some(stalls(c));
                s.stack_roundtrip_p99_ns = c.roundtrip_ns.map(|p| p.p99);
                s.excess_pct = Some(excess);
                s.stack_ok = Some(pair_ok && within_miss_margin(excess));
            }
        }
    }
    if !errors.is_empty() {
        s.error = Some(errors.join("; "));
    }
    s
}

/// The highest rate with `ok` below the lowest rate with `!ok` (rates with no verdict are
/// ignored), and that lowest failed rate.
pub fn knee(steps: &[Step], ok: impl Fn(&Step) -> Option<bool>) -> (Option<u32>, Option<u32>) {
    let failed = steps.iter().filter(|s| ok(s) == Some(false)).map(|s| s.rate_hz).min();
    let max =
        steps.iter().filter(|s| ok(s) == Some(true) && failed.is_none_or(|f| s.rate_hz < f)).map(|s| s.rate_hz).max();
    (max, failed)
}

/// The next rate below the ladder, and whether the stack runs there too: half the lowest
/// rate tried, while a side has no sustained rate yet and the half is at least
/// [`LADDER_DOWN_MIN_HZ`]. The stack runs until it has a sustained rate (it never has one
/// where the pair has none).
pub fn below_the_ladder(steps: &[Step]) -> Option<(u32, bool)> {
    let lowest = steps.iter().map(|s| s.rate_hz).min()?;
    let stack_sustains = steps.iter().any(|s| s.stack_ok == Some(true));
    let pair_sustains = steps.iter().any(|s| s.pair_ok);
    let next = lowest / 2;
    (!(stack_sustains && pair_sustains) && next >= LADDER_DOWN_MIN_HZ).then_some((next, !stack_sustains))
}

fn hz(r: Option<u32>) -> String {
    r.map_or_else(|| "none".to_string(), |r| format!("{r} Hz"))
}

/// `; the pair against itself resolved the 0.01 % margin at 1 of 3 rates`, for a knee's line
/// (empty where no step has halves: one block).
fn resolved_note(steps: &[Step]) -> String {
    let judged: Vec<bool> = steps.iter().filter_map(|s| s.pair_self.map(|p| p.misses_margin_resolved)).collect();
    if judged.is_empty() {
        return String::new();
    }
    let resolved = judged.iter().filter(|&&r| r).count();
    let rates = if judged.len() == 1 { "rate" } else { "rates" };
    format!(
        "; the pair against itself resolved the {MISS_MARGIN_PCT} % margin at {resolved} of {} {rates}",
        judged.len()
    )
}

/// The table printed to stdout.
pub fn table(r: &MaxRateReport) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(out, "{}", r.host.line());
    let _ = writeln!(
        out,
        "load average {} at the start, {} at the end",
        r.loadavg[0].as_deref().unwrap_or("?"),
        r.loadavg[1].as_deref().unwrap_or("?")
    );
    let _ = writeln!(out, "criterion: {}", r.criterion);
    let _ = writeln!(
        out,
        "{:<7} {:>7} {:>20} {:>20} {:>9} {:>6} {:>6} {:>8} {:>8}",
        "wait", "rate", "pair misses", "stack misses", "excess %", "pair", "stack", "stalls P", "stalls S"
    );
    for w in &r.waits {
        for s in &w.steps {
            let stack = match (s.stack_misses, s.stack_ticks) {
                (Some(m), Some(n)) => format!("{m}/{n} ({:.3} %)", pct(m, n)),
                _ => "-".into(),
            };
            let verdict = |b: Option<bool>| match b {
                Some(true) => "ok",
                Some(false) => "FAIL",
                None => "-",
            };
            let _ = writeln!(
                out,
                "{:<7} {:>7} {:>20} {:>20} {:>9} {:>6} {:>6} {:>8} {:>8}{}{}",
                w.wait.as_str(),
                s.rate_hz,
                format!("{}/{} ({:.3} %)", s.pair_misses, s.pair_ticks, s.pair_miss_pct),
                stack,
                s.excess_pct.map_or_else(|| "-".into(), |e| format!("{e:+.3}")),
                verdict(Some(s.pair_ok)),
                verdict(s.stack_ok),
                s.pair_stalls,
                s.stack_stalls.map_or_else(|| "-".into(), |n| n.to_string()),
                s.pair_self.map_or_else(String::new, |p| format!("   {}", p.misses_note())),
                s.error.as_ref().map_or_else(String::new, |e| format!("  error: {}", e.lines().next().unwrap_or("")))
            );
        }
        let _ = writeln!(
            out,
            "{}: the stack sustains up to {} (fails at {}), the pair up to {} (fails at {}){}",
            w.wait,
            hz(w.stack_max_rate_hz),
            hz(w.stack_first_failed_hz),
            hz(w.pair_max_rate_hz),
            hz(w.pair_first_failed_hz),
            resolved_note(&w.steps)
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(rate_hz: u32, pair_ok: bool, stack_ok: Option<bool>) -> Step {
        let mut pair = Case::new(crate::report::CaseKind::Pair, Some(rate_hz), WaitKind::Spin);
        pair.ticks = 10_000;
        pair.set_misses(if pair_ok { 1 } else { 2 });
        let mut st = judge(rate_hz, 1, &pair, None);
        st.stack_ok = stack_ok;
        st
    }

    #[test]
    fn the_knee_is_below_the_first_failure() {
        let steps =
            [s(1000, true, Some(true)), s(2000, true, Some(false)), s(4000, true, Some(true)), s(8000, false, None)];
        assert_eq!(knee(&steps, |s| s.stack_ok), (Some(1000), Some(2000)));
        assert_eq!(knee(&steps, |s| Some(s.pair_ok)), (Some(4000), Some(8000)));
        assert_eq!(knee(&steps[..1], |s| s.stack_ok), (Some(1000), None));
        assert_eq!(knee(&[s(1000, false, Some(false))], |s| s.stack_ok), (None, Some(1000)));
    }

    #[test]
    fn below_a_failed_ladder_the_rate_halves_until_both_sides_sustain_one() {
        // Both fail at 1 kHz: halve, the stack along.
        assert_eq!(below_the_ladder(&[s(1000, false, Some(false)), s(2000, false, None)]), Some((500, true)));
        // The pair sustains 500 Hz, the stack does not: on down, the stack along.
        let steps = [s(500, true, Some(false)), s(1000, false, Some(false))];
        assert_eq!(below_the_ladder(&steps), Some((250, true)));
        // The stack sustains 250 Hz (so the pair does): done.
        let steps = [s(250, true, Some(true)), s(500, true, Some(false)), s(1000, false, Some(false))];
        assert_eq!(below_the_ladder(&steps), None);
        // The ladder itself had sustained rates: nothing below it.
        assert_eq!(below_the_ladder(&[s(1000, true, Some(true)), s(2000, false, Some(false))]), None);
        // The stack sustains somewhere (a stack run is never needed) but not the pair: impossible
        // by the rule, yet the descent would go on with the pair alone.
        assert_eq!(below_the_ladder(&[s(1000, false, Some(true))]), Some((500, false)));
        // Never below the floor.
        assert_eq!(below_the_ladder(&[s(125, false, Some(false))]), None);
        assert_eq!(below_the_ladder(&[]), None);
    }

    #[test]
    fn a_step_carries_the_pair_against_itself_and_the_knee_counts_the_rates_it_resolves() {
        use crate::report::CaseKind;
        let half =
            |misses: u64| Half { blocks: 1, ticks: 10_000, misses, roundtrip_p50_ns: None, roundtrip_p99_ns: None };
        let step = |rate_hz: u32, odd_misses: u64| {
            let mut pair = Case::new(CaseKind::Pair, Some(rate_hz), WaitKind::Spin);
            pair.ticks = 20_000;
            pair.set_misses(1 + odd_misses);
            pair.halves = Some([half(1), half(odd_misses)]);
            judge(rate_hz, 1, &pair, None)
        };
        // 0.01 % and 0.02 %: one tick apart in 10 000, within the margin.
        let within = step(1000, 2);
        assert_eq!(within.pair_halves, Some([half(1), half(2)]));
        let p = within.pair_self.unwrap();
        assert_eq!(p.misses_pct, [0.01, 0.02]);
        assert!(p.misses_margin_resolved, "{p:?}");
        // 0.01 % and 0.04 %: wider.
        let wider = step(2000, 4);
        assert!(!wider.pair_self.unwrap().misses_margin_resolved);
        // One block: no halves, no verdict on the noise, and nothing to count.
        let one_block = s(4000, true, None);
        assert_eq!((one_block.pair_halves, one_block.pair_self), (None, None));
        assert_eq!(
            resolved_note(&[within, wider, one_block.clone()]),
            "; the pair against itself resolved the 0.01 % margin at 1 of 2 rates"
        );
        assert_eq!(
            resolved_note(&[step(1000, 1), one_block.clone()]),
            "; the pair against itself resolved the 0.01 % margin at 1 of 1 rate"
        );
        assert_eq!(resolved_note(&[one_block]), "");
    }

    #[test]
    fn a_step_judges_the_stack_against_the_pair() {
        use crate::report::CaseKind;
        let mut pair = Case::new(CaseKind::Pair, Some(1000), WaitKind::Spin);
        pair.ticks = 10_000;
        pair.set_misses(1); // 0.01 %: sustained
        let mut stack = Case::new(CaseKind::Stack, Some(1000), WaitKind::Spin);
        stack.ticks = 10_000;
        stack.set_misses(2); // 0.02 %: 0.01 points more, still within
        let st = judge(1000, 995_000, &pair, Some(&stack));
        assert!(st.pair_ok);
        assert_eq!(st.stack_ok, Some(true));
        stack.set_misses(3);
        assert_eq!(judge(1000, 995_000, &pair, Some(&stack)).stack_ok, Some(false));
        pair.set_misses(2);
        stack.set_misses(2);
        let st = judge(1000, 995_000, &pair, Some(&stack));
        assert!(!st.pair_ok);
        assert_eq!(st.stack_ok, Some(false), "never sustained where the pair is not");
    }
}
