//! `supervisor bench --find-max-rate`: the search for the knee ([`crate::knee`] says how a
//! rate is judged). Per wait strategy it climbs the ladder, descends below it where needed,
//! bisects each side's knee, and writes `DIR/max_rate.json`.

use std::path::PathBuf;

use tsm_core::Exit;
use tsm_runtime::machine::{self, HostFacts};
use tsm_runtime::rt::{now_ns, WaitKind};

use crate::interleave::{interleaved, Point, StackSide};
use crate::knee::{
    below_the_ladder, judge, knee, MaxRateReport, Step, WaitKnee, BISECT_RESOLUTION_HZ, BISECT_STEPS,
    DEFAULT_MIN_TICKS, DEFAULT_RATE_SECONDS, LADDER_HZ,
};
use crate::plan::{Plan, PlanError};
use crate::report::MISS_MARGIN_PCT;
use crate::stack;
use crate::timing::{deadline_ns, Amount};

fn loadavg() -> Option<String> {
    std::fs::read_to_string("/proc/loadavg").ok().map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
}

/// The amount per kind at `rate_hz`.
fn amount_at(rate_hz: u32, given: Option<f64>) -> Amount {
    Amount::Duration(given.unwrap_or_else(|| DEFAULT_RATE_SECONDS.max(DEFAULT_MIN_TICKS as f64 / f64::from(rate_hz))))
}

/// Measures one rate; with [`StackSide::None`] the pair alone.
fn step(plan: &Plan, side: &StackSide<'_>, wait: WaitKind, rate_hz: u32, given: Option<f64>, start: u64) -> Step {
    let deadline = deadline_ns(rate_hz, plan.scenario.realtime.deadline_us);
    let (pair, stack) =
        interleaved(plan, side, Point { rate_hz, wait, deadline_ns: deadline }, amount_at(rate_hz, given), start);
    judge(rate_hz, deadline, &pair, stack.as_ref())
}

fn search(plan: &Plan, side: &StackSide<'_>, wait: WaitKind, start: u64) -> WaitKnee {
    let given = plan.rate_duration_given;
    let ladder: Vec<u32> = if plan.rates_given {
        let mut r = plan.rates.clone();
        r.sort_unstable();
        r
    } else {
        LADDER_HZ.to_vec()
    };
    let mut steps: Vec<Step> = Vec::new();
    let pair_only = StackSide::None;
    for &rate in &ladder {
        let stack_failed = knee(&steps, |s| s.stack_ok).1.is_some();
        let s = step(plan, if stack_failed { &pair_only } else { side }, wait, rate, given, start);
        let pair_failed = !s.pair_ok;
        steps.push(s);
        if pair_failed {
            break;
        }
    }
    if !plan.rates_given {
        while let Some((rate, with_stack)) = below_the_ladder(&steps) {
            steps.push(step(plan, if with_stack { side } else { &pair_only }, wait, rate, given, start));
        }
    }
    // Sharpen each knee: the stack's (with the stack), then the pair's (the pair alone).
    for stack_side in [true, false] {
        for _ in 0..BISECT_STEPS {
            let (ok, failed) =
                if stack_side { knee(&steps, |s| s.stack_ok) } else { knee(&steps, |s| Some(s.pair_ok)) };
            let (Some(lo), Some(hi)) = (ok, failed) else { break };
            let mid = ((lo / 2 + hi / 2) / BISECT_RESOLUTION_HZ) * BISECT_RESOLUTION_HZ;
            if mid <= lo || mid >= hi || hi - lo <= BISECT_RESOLUTION_HZ {
                break;
            }
            let s = step(plan, if stack_side { side } else { &pair_only }, wait, mid, given, start);
            steps.push(s);
        }
    }
    steps.sort_by_key(|s| s.rate_hz);
    let (stack_max_rate_hz, stack_first_failed_hz) = knee(&steps, |s| s.stack_ok);
    let (pair_max_rate_hz, pair_first_failed_hz) = knee(&steps, |s| Some(s.pair_ok));
    WaitKnee { wait, stack_max_rate_hz, stack_first_failed_hz, pair_max_rate_hz, pair_first_failed_hz, steps }
}

/// What stops the search before it has a report.
#[derive(Debug, thiserror::Error)]
pub enum SearchError {
    /// The output directory could not be created.
    #[error("{}: {source}", path.display())]
    CreateDir {
        /// The directory.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The stack's plan could not be made (its scenario unreadable).
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// max_rate.json could not be serialized.
    #[error("{}: {source}", path.display())]
    Json {
        /// max_rate.json.
        path: PathBuf,
        /// The serializer's error.
        source: serde_json::Error,
    },
    /// max_rate.json could not be written.
    #[error("{}: {source}", path.display())]
    Write {
        /// max_rate.json.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
}

impl SearchError {
    /// The exit code: 2 for bad input (the output directory, the scenario), 1 where the
    /// measured report could not be written.
    pub fn exit(&self) -> Exit {
        match self {
            SearchError::CreateDir { .. } | SearchError::Plan(_) => Exit::Usage,
            SearchError::Json { .. } | SearchError::Write { .. } => Exit::Fault,
        }
    }
}

/// Runs the search and writes `DIR/max_rate.json`; returns the report and its path.
pub fn run(plan: &Plan) -> Result<(MaxRateReport, PathBuf), SearchError> {
    let started = now_ns();
    std::fs::create_dir_all(&plan.out).map_err(|source| SearchError::CreateDir { path: plan.out.clone(), source })?;
    let load_start = loadavg();
    let mut host = HostFacts::read();
    let sp = if plan.no_stack {
        None
    } else {
        let sp = plan.stack_plan()?;
        Some((stack::probe(&sp.exe), sp))
    };
    let side = match &sp {
        None => StackSide::None,
        Some((Err(why), _)) => StackSide::Unavailable(why),
        Some((Ok(()), sp)) => StackSide::Run(sp),
    };
    let waits = if plan.waits_given { plan.waits.clone() } else { vec![WaitKind::Spin, WaitKind::Hybrid] };
    let waits: Vec<WaitKnee> = waits.iter().map(|&w| search(plan, &side, w, started)).collect();
    host.finish();
    let report = MaxRateReport {
        criterion: format!(
            "pair: misses ≤ {MISS_MARGIN_PCT} % of ticks; stack: the pair sustains the rate and the stack's misses ≤ the pair's + {MISS_MARGIN_PCT} % of ticks"
        ),
        margin_pct: MISS_MARGIN_PCT,
        rate_duration_s: plan.rate_duration_given,
        blocks: plan.blocks,
        scenario: plan.scenario_path.display().to_string(),
        cores: tsm_runtime::rt::core_count(),
        kernel: machine::kernel(),
        loadavg: [load_start, loadavg()],
        host,
        waits,
        wall_s: (now_ns() - started) as f64 * 1e-9,
    };
    let json = plan.out.join("max_rate.json");
    let text =
        serde_json::to_string_pretty(&report).map_err(|source| SearchError::Json { path: json.clone(), source })?;
    std::fs::write(&json, text + "\n").map_err(|source| SearchError::Write { path: json.clone(), source })?;
    Ok((report, json))
}
