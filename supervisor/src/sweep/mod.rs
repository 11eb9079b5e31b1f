//! `supervisor sweep`: a grid of runs over any scenario keys, with latency margins.
//!
//! ```text
//! supervisor sweep --scenario FILE --vary KEY=VALUES [--vary ...] --out DIR
//!     [--mode simulate|lockstep|realtime] [--jobs N] [--tolerance-rad X] [--keep-traces]
//! ```
//!
//! Every case is loaded and validated before the first one runs (bad input exits 2). In
//! `simulate` the cases run on a bounded pool of `--jobs` threads; `lockstep` and `realtime`
//! cases run one at a time as `supervisor run` children, because they measure the machine.
//! The outputs (`sweep.csv`, `sweep.json`, `figures/`) are in grid order and hold no times,
//! so the same sweep writes the same files byte for byte.

pub mod grid;
pub mod margins;
pub mod metrics;
pub mod report;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use rayon::prelude::*;
use tsm_core::Exit;
use tsm_model::scenario::Scenario;

use grid::Axis;
use metrics::{CaseMetrics, RoundTrip, Series};
use report::{CaseReport, SweepReport};

/// The arguments of `supervisor sweep`.
#[derive(clap::Args, Debug, Clone)]
pub struct SweepArgs {
    /// Scenario file (TOML).
    #[arg(long)]
    pub scenario: PathBuf,
    /// A key and its values: `KEY=start:stop:step` or `KEY=v1,v2,...` (repeatable; several
    /// make a Cartesian product). `realtime.rate` (Hz) keeps the run's duration.
    #[arg(long = "vary", value_name = "KEY=VALUES", required = true)]
    pub vary: Vec<String>,
    /// Output directory (created): sweep.csv, sweep.json, figures/, cases/ (--keep-traces).
    #[arg(long)]
    pub out: PathBuf,
    /// `simulate` (in-process, on a pool), `lockstep` or `realtime` (the stack, one at a time).
    #[arg(long, default_value = "simulate", value_parser = ["simulate", "lockstep", "realtime"])]
    pub mode: String,
    /// Simulate cases run at once (default: the machine's cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Absolute tolerance on max‖e‖ after 2 s, rad (default: 10× the zero-delay error of each
    /// combination of the other keys).
    #[arg(long)]
    pub tolerance_rad: Option<f64>,
    /// Keep each case's trace.csv and summary.json under DIR/cases/NNNN/.
    #[arg(long)]
    pub keep_traces: bool,
    /// Override a scenario key for every case (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Skip drawing figures/.
    #[arg(long)]
    pub no_figures: bool,
    /// No progress bar and no table.
    #[arg(long)]
    pub quiet: bool,
}

/// Why a sweep did not complete.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// Bad input, found before any case ran (exit 2).
    #[error("{0}")]
    Usage(String),
    /// A case or an output failed (exit 1).
    #[error("{0}")]
    Failed(String),
}

/// Every case of a sweep, loaded and validated.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The axes, in `--vary` order.
    pub axes: Vec<Axis>,
    /// For each case, its value index on every axis.
    pub cases: Vec<Vec<usize>>,
    /// For each case, the scenario it runs.
    pub scenarios: Vec<Scenario>,
    /// For each case, its `--set` overrides (the common ones first).
    pub sets: Vec<Vec<String>>,
    /// For each case, its tick rate when `realtime.rate` is varied.
    pub rates: Vec<Option<f64>>,
    /// Joints of the arm.
    pub dof: usize,
}

/// Parses the axes and loads every case (nothing runs).
pub fn plan(args: &SweepArgs) -> Result<Plan, SweepError> {
    let usage = SweepError::Usage;
    let mut axes: Vec<Axis> = Vec::new();
    for v in &args.vary {
        let axis = grid::parse_vary(v).map_err(|e| usage(format!("--vary {v}: {e}")))?;
        if axes.iter().any(|a| a.key == axis.key || (a.is_rate() && axis.is_rate())) {
            return Err(usage(format!("--vary {v}: `{}` is varied twice", axis.key)));
        }
        if axis.is_rate() {
            if let Some(bad) = axis.values.iter().zip(&axis.numbers).find(|(_, n)| !n.is_some_and(|r| r > 0.0)) {
                return Err(usage(format!("--vary {v}: the rate `{}` is not a number > 0 (Hz)", bad.0)));
            }
        }
        axes.push(axis);
    }
    if let Some(j) = args.jobs {
        if j == 0 {
            return Err(usage("--jobs: must be at least 1".into()));
        }
    }
    if let Some(t) = args.tolerance_rad {
        if !(t.is_finite() && t > 0.0) {
            return Err(usage(format!("--tolerance-rad: must be a number > 0, got {t}")));
        }
    }
    let cases = grid::product(&axes);
    let mut plan = Plan { axes, cases, scenarios: Vec::new(), sets: Vec::new(), rates: Vec::new(), dof: 0 };
    for c in &plan.cases {
        let mut sets = args.set.clone();
        let mut rate = None;
        for (a, &i) in plan.axes.iter().zip(c) {
            if a.is_rate() {
                rate = a.numbers[i];
            } else {
                sets.push(format!("{}={}", a.key, a.values[i]));
            }
        }
        let mut s = Scenario::load(&args.scenario, &sets).map_err(|e| {
            let what: Vec<String> =
                plan.axes.iter().zip(c).map(|(a, &i)| format!("{}={}", a.key, a.values[i])).collect();
            usage(format!("case {}: {e}", what.join(" ")))
        })?;
        if let Some(r) = rate {
            s.with_rate(r);
        }
        if plan.scenarios.is_empty() {
            plan.dof = s.dof();
        } else if s.dof() != plan.dof {
            return Err(usage("the cases have different joint counts".into()));
        }
        plan.scenarios.push(s);
        plan.sets.push(sets);
        plan.rates.push(rate);
    }
    Ok(plan)
}

/// The result of a sweep.
#[derive(Debug, Clone)]
pub struct SweepResult {
    /// sweep.json's contents.
    pub report: SweepReport,
    /// Wall time of the cases, s.
    pub wall_s: f64,
    /// Threads used (1 in lockstep and real time).
    pub jobs: usize,
}

fn progress(n: usize, quiet: bool) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::new(n as u64);
    if let Ok(style) =
        indicatif::ProgressStyle::with_template("{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} cases, ETA {eta}")
    {
        pb.set_style(style);
    }
    pb
}

fn case_dir(out: &Path, i: usize) -> PathBuf {
    out.join("cases").join(format!("{i:04}"))
}

fn simulate_case<const N: usize>(s: &Scenario, keep: Option<&Path>) -> Result<CaseMetrics, String> {
    let trace = crate::simulate::try_run::<N>(s)?;
    if let Some(dir) = keep {
        crate::output::create_dir(dir).map_err(|e| e.to_string())?;
        crate::output::write_all(dir, &trace, s.display_name(), "simulate", false).map_err(|e| e.to_string())?;
    }
    let series = Series::of(&trace);
    Ok(CaseMetrics::of(&series, trace.safety_stop.map(|s| s.reason), 0, None))
}

fn simulate_all<const N: usize>(plan: &Plan, args: &SweepArgs, jobs: usize) -> Result<Vec<CaseMetrics>, SweepError> {
    keep_freed_memory();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .map_err(|e| SweepError::Failed(format!("thread pool: {e}")))?;
    let pb = progress(plan.cases.len(), args.quiet);
    let results: Vec<Result<CaseMetrics, String>> = pool.install(|| {
        (0..plan.cases.len())
            .into_par_iter()
            .map(|i| {
                let keep = args.keep_traces.then(|| case_dir(&args.out, i));
                let r = simulate_case::<N>(&plan.scenarios[i], keep.as_deref());
                pb.inc(1);
                r
            })
            .collect()
    });
    pb.finish_and_clear();
    results.into_iter().enumerate().map(|(i, r)| r.map_err(|e| SweepError::Failed(format!("case {i}: {e}")))).collect()
}

/// Keeps freed heap memory in the process instead of returning it to the kernel: each case's
/// trace (megabytes) is otherwise an `mmap` and a `munmap`, and the page faults of refilling
/// it serialise the workers on the address space's lock. Measured, the 100-case standard-arm
/// sweep on 2 idle vCPUs: `--jobs 2` 0.32–0.34 s against 0.54 s for `--jobs 1` (1.6×) before,
/// 0.28 s (1.95×) with glibc's thresholds raised this way.
fn keep_freed_memory() {
    // SAFETY: mallopt(3) only sets glibc allocator parameters; called before the workers start.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
    }
}

/// One `supervisor run` child per case, one at a time.
fn run_all(plan: &Plan, args: &SweepArgs) -> Result<Vec<CaseMetrics>, SweepError> {
    let fail = SweepError::Failed;
    let exe = std::env::current_exe().map_err(|e| fail(format!("cannot find the supervisor binary: {e}")))?;
    let pb = progress(plan.cases.len(), args.quiet);
    let mut out = Vec::with_capacity(plan.cases.len());
    for i in 0..plan.cases.len() {
        let dir = case_dir(&args.out, i);
        let mut cmd = std::process::Command::new(&exe);
        cmd.arg("run").arg("--scenario").arg(&args.scenario).arg("--out").arg(&dir);
        cmd.args(["--mode", args.mode.as_str(), "--no-figures", "--quiet"]);
        for s in &plan.sets[i] {
            cmd.arg("--set").arg(s);
        }
        if let Some(r) = plan.rates[i] {
            cmd.arg("--rate").arg(format!("{r}"));
        }
        let output = cmd.output().map_err(|e| fail(format!("case {i}: cannot start supervisor run: {e}")))?;
        if !matches!(output.status.code(), Some(0 | 1)) {
            return Err(fail(format!(
                "case {i}: supervisor run exited with {}: {}",
                output.status,
                String::from_utf8_lossy(&output.stderr).trim()
            )));
        }
        let read = |name: &str| {
            std::fs::read_to_string(dir.join(name))
                .map_err(|e| fail(format!("case {i}: {}: {e}", dir.join(name).display())))
        };
        let summary: serde_json::Value =
            serde_json::from_str(&read("summary.json")?).map_err(|e| fail(format!("case {i}: summary.json: {e}")))?;
        let series = Series::parse_csv(&read("trace.csv")?).map_err(|e| fail(format!("case {i}: {e}")))?;
        let lat = &summary["latency_ns"];
        let roundtrip = lat["p50"].as_u64().map(|p50| RoundTrip {
            p50,
            p99: lat["p99"].as_u64().unwrap_or(0),
            max: lat["max"].as_u64().unwrap_or(0),
        });
        let stop = summary["safety_stop"].as_str().map(str::to_string);
        out.push(CaseMetrics::of(&series, stop, summary["deadline_misses"].as_u64().unwrap_or(0), roundtrip));
        if !args.keep_traces {
            let _ = std::fs::remove_dir_all(&dir);
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    if !args.keep_traces {
        let _ = std::fs::remove_dir(args.out.join("cases"));
    }
    Ok(out)
}

/// Plans, runs every case and writes the outputs.
pub fn execute(args: &SweepArgs) -> Result<SweepResult, SweepError> {
    let plan = plan(args)?;
    crate::output::create_dir(&args.out).map_err(|e| SweepError::Usage(e.to_string()))?;
    let simulate = args.mode == "simulate";
    let jobs = if simulate {
        args.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
    } else {
        1
    };
    let started = Instant::now();
    let metrics = if simulate {
        tsm_core::with_dof!(plan.dof, N => simulate_all::<N>(&plan, args, jobs)?, else return Err(SweepError::Usage(format!("{} joints: tsm-rt is built for 1 to {}", plan.dof, tsm_core::dof::MAX_DOF))))
    } else {
        run_all(&plan, args)?
    };
    let wall_s = started.elapsed().as_secs_f64();
    let margin_axis = margins::margin_axis(&plan.axes);
    let margins = margin_axis
        .map(|m| margins::margins(&plan.axes, m, &plan.cases, &metrics, args.tolerance_rad))
        .unwrap_or_default();
    let report = SweepReport {
        scenario: args.scenario.display().to_string(),
        mode: args.mode.clone(),
        keys: plan.axes.iter().map(|a| a.key.clone()).collect(),
        cases: plan
            .cases
            .iter()
            .zip(metrics)
            .enumerate()
            .map(|(index, (c, metrics))| CaseReport {
                index,
                values: plan.axes.iter().zip(c).map(|(a, &i)| (a.key.clone(), a.values[i].clone())).collect(),
                metrics,
            })
            .collect(),
        margin_key: margin_axis.map(|m| plan.axes[m].key.clone()),
        margins,
    };
    let realtime = args.mode == "realtime";
    report.write(&args.out, plan.dof, realtime).map_err(|e| SweepError::Failed(e.to_string()))?;
    if !args.no_figures {
        report::figures(&args.out.join("figures"), &plan.axes, &plan.cases, &report, realtime)
            .map_err(|e| SweepError::Failed(e.to_string()))?;
    }
    Ok(SweepResult { report, wall_s, jobs })
}

/// `supervisor sweep`.
pub fn run(args: SweepArgs) -> ExitCode {
    match execute(&args) {
        Ok(r) => {
            if !args.quiet {
                print!("{}", report::table(&r.report));
            }
            println!(
                "{} cases in {:.3} s ({} mode, {} job{}); wrote {}",
                r.report.cases.len(),
                r.wall_s,
                r.report.mode,
                r.jobs,
                if r.jobs == 1 { "" } else { "s" },
                args.out.display()
            );
            ExitCode::SUCCESS
        }
        Err(e @ SweepError::Usage(_)) => {
            eprintln!("error: {e}");
            ExitCode::from(Exit::Usage)
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(Exit::Fault)
        }
    }
}
