//! The paced pair and the stack at one rate and wait, interleaved in blocks (pair, stack, pair,
//! stack, …) so that a rare stall of the machine has the same chance to hit either; the
//! blocks' histograms merged into one case per side.

use hdrhistogram::Histogram;
use tsm_runtime::machine::CpuTimes;
use tsm_runtime::rt::{now_ns, WaitKind};
use tsm_runtime::stats::{new_histogram, Percentiles};

use crate::plan::Plan;
use crate::report::{Block, Case, CaseKind, Half};
use crate::stack::{ProbeError, StackBlock, StackPlan};
use crate::timing::{ticks_at, Amount};
use crate::{pair, stack};

/// How the stack side of an interleaved measurement runs.
pub enum StackSide<'a> {
    /// `--no-stack`.
    None,
    /// This build cannot run it: why.
    Unavailable(&'a ProbeError),
    /// Run it with this plan.
    Run(&'a StackPlan),
}

/// A rate, wait strategy and deadline to measure at.
#[derive(Debug, Clone, Copy)]
pub struct Point {
    /// Tick rate, Hz.
    pub rate_hz: u32,
    /// Wait strategy.
    pub wait: WaitKind,
    /// The deadline after the tick was due, ns.
    pub deadline_ns: u64,
}

/// `amount` split into `blocks` blocks (at least one tick each).
fn per_block(amount: Amount, blocks: u32, rate_hz: u32) -> Amount {
    let b = u64::from(blocks.max(1));
    match amount {
        Amount::Ticks(n) => Amount::Ticks(n.div_ceil(b).max(1)),
        Amount::Duration(s) => Amount::Ticks(ticks_at(Amount::Duration(s / b as f64), rate_hz)),
    }
}

/// Why two blocks' histograms could not be merged.
#[derive(Debug, thiserror::Error)]
#[error("merging block histograms: {0:?}")]
pub struct MergeError(hdrhistogram::AdditionError);

/// Adds `from` into `into`, both made by [`new_histogram`].
fn merge(into: &mut Histogram<u64>, from: &Histogram<u64>) -> Result<(), MergeError> {
    into.add(from).map_err(MergeError)
}

/// A histogram's percentiles (none when it is empty: no round trip).
fn percentiles(h: &Histogram<u64>) -> Option<Percentiles> {
    (!h.is_empty()).then(|| Percentiles::of(h))
}

/// A block's round-trip p99, ns (none without a round trip).
fn p99(h: &Histogram<u64>) -> Option<u64> {
    percentiles(h).map(|p| p.p99)
}

/// The paced pair and the stack at one rate and wait, interleaved in `plan.blocks` blocks
/// (pair, stack, pair, stack, …), each `amount / blocks` long; returns the merged pair case
/// and the merged stack case (none with `--no-stack`).
pub fn interleaved(
    plan: &Plan,
    stack_side: &StackSide<'_>,
    at: Point,
    amount: Amount,
    bench_start: u64,
) -> (Case, Option<Case>) {
    let Point { rate_hz, wait, deadline_ns } = at;
    let block_amount = per_block(amount, plan.blocks, rate_hz);
    let block_ticks = ticks_at(block_amount, rate_hz);
    let since = |t: u64| (t - bench_start) as f64 * 1e-9;
    let before = CpuTimes::now();

    let mut pair = Case::new(CaseKind::Pair, Some(rate_hz), wait);
    pair.deadline_ns = Some(deadline_ns);
    let mut pair_h = (new_histogram(), new_histogram());
    let mut pair_stalls = Vec::new();
    let mut pair_misses = 0u64;
    // The pair against itself: its even-numbered and its odd-numbered blocks.
    let mut halves = [Half::default(); 2];
    let mut half_h = [new_histogram(), new_histogram()];

    let mut stack = match stack_side {
        StackSide::None => None,
        StackSide::Unavailable(why) => {
            let mut c = Case::new(CaseKind::Stack, Some(rate_hz), wait);
            c.deadline_ns = Some(deadline_ns);
            c.error = Some(why.to_string());
            Some(c)
        }
        StackSide::Run(_) => {
            let mut c = Case::new(CaseKind::Stack, Some(rate_hz), wait);
            c.deadline_ns = Some(deadline_ns);
            Some(c)
        }
    };
    let mut stack_h = (new_histogram(), new_histogram(), new_histogram());
    let mut stack_stalls = Vec::new();
    let mut stack_misses = 0u64;
    let mut stack_notes: Vec<String> = Vec::new();

    for index in 0..plan.blocks {
        let n = plan.blocks;
        if pair.error.is_none() {
            eprint!("bench: pair {rate_hz} Hz, {wait}, block {}/{n} ... ", index + 1);
            let t = now_ns();
            let at = pair::BlockAt { rate_hz, wait, ticks: block_ticks, deadline_ns, index };
            match pair::block(&plan.floors, at) {
                Ok(b) => {
                    let wall = (now_ns() - t) as f64 * 1e-9;
                    eprintln!("{wall:.1} s, {} misses", b.misses);
                    let half = (index % 2) as usize;
                    let merged = merge(&mut pair_h.0, &b.roundtrip)
                        .and_then(|()| merge(&mut pair_h.1, &b.lateness))
                        .and_then(|()| merge(&mut half_h[half], &b.roundtrip));
                    halves[half].blocks += 1;
                    halves[half].ticks += b.ticks;
                    halves[half].misses += b.misses;
                    if let Err(e) = merged {
                        pair.error = Some(e.to_string());
                    }
                    pair.blocks.push(Block {
                        index,
                        started_s: since(t),
                        wall_s: wall,
                        ticks: b.ticks,
                        misses: b.misses,
                        stalls: b.stalls.len() as u64 + b.stalls_dropped,
                        roundtrip_p99_ns: p99(&b.roundtrip),
                    });
                    pair.ticks += b.ticks;
                    pair.wall_s += wall;
                    pair_misses += b.misses;
                    pair_stalls.extend(b.stalls);
                    pair.stalls_dropped += b.stalls_dropped;
                    pair.sample_bytes = Some(b.sample_bytes);
                    if pair.rt.is_none() {
                        pair.rt = Some(b.rt);
                    }
                }
                Err(e) => {
                    eprintln!("failed: {e}");
                    pair.error = Some(e.to_string());
                }
            }
        }
        let (StackSide::Run(sp), Some(sc)) = (stack_side, stack.as_mut()) else { continue };
        if sc.error.is_some() {
            continue;
        }
        eprint!("bench: stack {rate_hz} Hz, {wait}, block {}/{n} ... ", index + 1);
        let t = now_ns();
        let block = stack::run_block(sp, rate_hz, wait, block_amount, deadline_ns, index);
        let wall = (now_ns() - t) as f64 * 1e-9;
        match block {
            Ok(StackBlock { case: c, trace: tr }) => {
                let misses = c.misses.unwrap_or(0);
                match c.supervisor_cpu_per_s {
                    Some(cpu) => eprintln!("{wall:.1} s, {misses} misses, supervisor CPU {:.3} ms/s", cpu * 1e3),
                    None => eprintln!("{wall:.1} s, {misses} misses"),
                }
                if let Some(cpu) = c.supervisor_cpu_s {
                    sc.supervisor_cpu_s = Some(sc.supervisor_cpu_s.unwrap_or(0.0) + cpu);
                }
                if let Some(cpu) = c.supervisor_cpu_running_s {
                    sc.supervisor_cpu_running_s = Some(sc.supervisor_cpu_running_s.unwrap_or(0.0) + cpu);
                }
                if let Some(v) = &c.viewer {
                    sc.viewer.get_or_insert_with(Default::default).add(v);
                }
                let merged = merge(&mut stack_h.0, &tr.roundtrip)
                    .and_then(|()| merge(&mut stack_h.1, &tr.lateness))
                    .and_then(|()| merge(&mut stack_h.2, &tr.compute));
                if let Err(e) = merged {
                    sc.error = Some(e.to_string());
                }
                sc.blocks.push(Block {
                    index,
                    started_s: since(t),
                    wall_s: wall,
                    ticks: c.ticks,
                    misses,
                    stalls: tr.stalls.len() as u64 + tr.stalls_dropped,
                    roundtrip_p99_ns: p99(&tr.roundtrip),
                });
                sc.ticks += c.ticks;
                sc.wall_s += wall;
                stack_misses += misses;
                stack_stalls.extend(tr.stalls);
                sc.stalls_dropped += tr.stalls_dropped;
                if sc.rt.is_none() {
                    sc.rt = c.rt;
                }
                if let Some(d) = c.deadline_ns {
                    sc.deadline_ns = Some(d);
                }
                for note in c.note.iter().flat_map(|n| n.split("; ")) {
                    if !stack_notes.iter().any(|x| x == note) {
                        stack_notes.push(note.to_string());
                    }
                }
            }
            Err(e) => {
                eprintln!("failed: {e}");
                sc.error = Some(e.to_string());
            }
        }
    }
    let steal = before.zip(CpuTimes::now()).and_then(|(a, b)| a.steal_pct_until(&b));
    if pair.error.is_none() {
        pair.roundtrip_ns = Some(Percentiles::of(&pair_h.0));
        pair.lateness_ns = Some(Percentiles::of(&pair_h.1));
        pair.set_misses(pair_misses);
        pair.stalls = Some(pair_stalls);
        if pair.blocks.len() >= 2 {
            for (h, hist) in halves.iter_mut().zip(&half_h) {
                let p = percentiles(hist);
                h.roundtrip_p50_ns = p.map(|p| p.p50);
                h.roundtrip_p99_ns = p.map(|p| p.p99);
            }
            pair.halves = Some(halves);
        }
    }
    pair.steal_pct = steal;
    if let Some(sc) = stack.as_mut() {
        if sc.error.is_none() {
            sc.roundtrip_ns = Some(Percentiles::of(&stack_h.0));
            sc.lateness_ns = Some(Percentiles::of(&stack_h.1));
            sc.compute_ns = Some(Percentiles::of(&stack_h.2));
            sc.set_misses(stack_misses);
            sc.stalls = Some(stack_stalls);
            sc.supervisor_cpu_per_s =
                sc.supervisor_cpu_running_s.map(|c| c / (sc.ticks.max(1) as f64 / f64::from(rate_hz)));
            if !stack_notes.is_empty() {
                sc.note = Some(stack_notes.join("; "));
            }
        }
        sc.steal_pct = steal;
    }
    (pair, stack)
}
