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
use tsm_model::scenario::{Scenario, ScenarioError};

use crate::output::summary::Summary;
use crate::output::OutputError;
use crate::simulate::BuildError;
use grid::{Axis, VaryError};
use metrics::{CaseMetrics, RoundTrip, Series, SeriesError};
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

/// Why a sweep did not complete; [`SweepError::exit`] gives its exit code.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// A `--vary` that does not parse.
    #[error("--vary {arg}: {source}")]
    Vary {
        /// The argument.
        arg: String,
        /// Why.
        source: VaryError,
    },
    /// A key varied by two `--vary`s.
    #[error("--vary {arg}: `{key}` is varied twice")]
    VariedTwice {
        /// The second argument.
        arg: String,
        /// The key.
        key: String,
    },
    /// A varied rate that is not a number > 0.
    #[error("--vary {arg}: the rate `{value}` is not a number > 0 (Hz)")]
    Rate {
        /// The argument.
        arg: String,
        /// The value.
        value: String,
    },
    /// `--jobs 0`.
    #[error("--jobs: must be at least 1")]
    NoJobs,
    /// A `--tolerance-rad` that is not a number > 0.
    #[error("--tolerance-rad: must be a number > 0, got {0}")]
    Tolerance(f64),
    /// A case whose scenario does not load.
    #[error("case {case}: {source}")]
    Case {
        /// The case's values (`KEY=VALUE ...`).
        case: String,
        /// Why.
        source: ScenarioError,
    },
    /// Cases of different joint counts.
    #[error("the cases have different joint counts")]
    MixedDof,
    /// A joint count this build does not handle.
    #[error("{0} joints: tsm-rt is built for 1 to {max}", max = tsm_core::dof::MAX_DOF)]
    Dof(usize),
    /// The output directory cannot be made.
    #[error(transparent)]
    OutDir(OutputError),
    /// The simulate pool cannot be made.
    #[error("thread pool: {0}")]
    ThreadPool(#[from] rayon::ThreadPoolBuildError),
    /// A simulate case failed.
    #[error("case {case}: {source}")]
    Simulate {
        /// The case's index.
        case: usize,
        /// Why.
        source: CaseError,
    },
    /// The supervisor's own binary cannot be found (to run the cases).
    #[error("cannot find the supervisor binary: {0}")]
    OwnExecutable(std::io::Error),
    /// A `supervisor run` case cannot be started.
    #[error("case {case}: cannot start supervisor run: {source}")]
    StartRun {
        /// The case's index.
        case: usize,
        /// The OS error.
        source: std::io::Error,
    },
    /// A `supervisor run` case exited with neither 0 nor 1.
    #[error("case {case}: supervisor run exited with {status}: {stderr}")]
    RunFailed {
        /// The case's index.
        case: usize,
        /// Its exit status.
        status: std::process::ExitStatus,
        /// What it wrote on stderr.
        stderr: String,
    },
    /// An output of a `supervisor run` case cannot be read.
    #[error("case {case}: {}: {source}", path.display())]
    Read {
        /// The case's index.
        case: usize,
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A case's summary.json does not read as a [`Summary`].
    #[error("case {case}: summary.json: {source}")]
    Summary {
        /// The case's index.
        case: usize,
        /// The decoder's error.
        source: serde_json::Error,
    },
    /// A case's trace.csv gives no series.
    #[error("case {case}: {source}")]
    Trace {
        /// The case's index.
        case: usize,
        /// Why.
        source: SeriesError,
    },
    /// sweep.csv, sweep.json or a figure cannot be written.
    #[error(transparent)]
    Output(OutputError),
}

impl SweepError {
    /// The exit code: bad input, found before any case ran (2); a case or an output that
    /// failed (1).
    pub fn exit(&self) -> Exit {
        match self {
            SweepError::Vary { .. }
            | SweepError::VariedTwice { .. }
            | SweepError::Rate { .. }
            | SweepError::NoJobs
            | SweepError::Tolerance(_)
            | SweepError::Case { .. }
            | SweepError::MixedDof
            | SweepError::Dof(_)
            | SweepError::OutDir(_) => Exit::Usage,
            SweepError::ThreadPool(_)
            | SweepError::Simulate { .. }
            | SweepError::OwnExecutable(_)
            | SweepError::StartRun { .. }
            | SweepError::RunFailed { .. }
            | SweepError::Read { .. }
            | SweepError::Summary { .. }
            | SweepError::Trace { .. }
            | SweepError::Output(_) => Exit::Fault,
        }
    }
}

/// Why a simulate case failed.
#[derive(Debug, thiserror::Error)]
pub enum CaseError {
    /// Its plant or controller cannot be built.
    #[error(transparent)]
    Build(#[from] BuildError),
    /// Its kept outputs (`--keep-traces`) cannot be written.
    #[error(transparent)]
    Output(#[from] OutputError),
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
    let mut axes: Vec<Axis> = Vec::new();
    for v in &args.vary {
        let axis = grid::parse_vary(v).map_err(|source| SweepError::Vary { arg: v.clone(), source })?;
        if axes.iter().any(|a| a.key == axis.key || (a.is_rate() && axis.is_rate())) {
            return Err(SweepError::VariedTwice { arg: v.clone(), key: axis.key });
        }
        if axis.is_rate() {
            if let Some(bad) = axis.values.iter().zip(&axis.numbers).find(|(_, n)| !n.is_some_and(|r| r > 0.0)) {
                return Err(SweepError::Rate { arg: v.clone(), value: bad.0.clone() });
            }
        }
        axes.push(axis);
    }
    if args.jobs == Some(0) {
        return Err(SweepError::NoJobs);
    }
    if let Some(t) = args.tolerance_rad {
        if !(t.is_finite() && t > 0.0) {
            return Err(SweepError::Tolerance(t));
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
        let mut s = Scenario::load(&args.scenario, &sets).map_err(|source| {
            let what: Vec<String> =
                plan.axes.iter().zip(c).map(|(a, &i)| format!("{}={}", a.key, a.values[i])).collect();
            SweepError::Case { case: what.join(" "), source }
        })?;
        if let Some(r) = rate {
            s.with_rate(r);
        }
        if plan.scenarios.is_empty() {
            plan.dof = s.dof();
        } else if s.dof() != plan.dof {
            return Err(SweepError::MixedDof);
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

fn simulate_case<const N: usize>(s: &Scenario, keep: Option<&Path>) -> Result<CaseMetrics, CaseError> {
    let trace = crate::simulate::try_run::<N>(s)?;
    if let Some(dir) = keep {
        crate::output::create_dir(dir)?;
        crate::output::write_all(dir, &trace, s.display_name(), "simulate", false)?;
    }
    let series = Series::of(&trace);
    Ok(CaseMetrics::of(&series, trace.safety_stop.map(|s| s.fault), 0, None))
}

fn simulate_all<const N: usize>(plan: &Plan, args: &SweepArgs, jobs: usize) -> Result<Vec<CaseMetrics>, SweepError> {
    keep_freed_memory();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(jobs).build()?;
    let pb = progress(plan.cases.len(), args.quiet);
    let results: Vec<Result<CaseMetrics, CaseError>> = pool.install(|| {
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
    results.into_iter().enumerate().map(|(case, r)| r.map_err(|source| SweepError::Simulate { case, source })).collect()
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
    let exe = std::env::current_exe().map_err(SweepError::OwnExecutable)?;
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
        let output = cmd.output().map_err(|source| SweepError::StartRun { case: i, source })?;
        if !matches!(output.status.code(), Some(0 | 1)) {
            return Err(SweepError::RunFailed {
                case: i,
                status: output.status,
                stderr: String::from_utf8_lossy(&output.stderr).trim().to_string(),
            });
        }
        let read = |name: &str| {
            let path = dir.join(name);
            std::fs::read_to_string(&path).map_err(|source| SweepError::Read { case: i, path, source })
        };
        let summary: Summary =
            serde_json::from_str(&read("summary.json")?).map_err(|source| SweepError::Summary { case: i, source })?;
        let series = Series::parse_csv(&read("trace.csv")?).map_err(|source| SweepError::Trace { case: i, source })?;
        let roundtrip = summary.run.as_ref().map(|r| RoundTrip {
            p50: r.latency_ns.p50,
            p99: r.latency_ns.p99,
            max: r.latency_ns.max,
        });
        out.push(CaseMetrics::of(&series, summary.outcome.fault, summary.deadline_misses, roundtrip));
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
    crate::output::create_dir(&args.out).map_err(SweepError::OutDir)?;
    let simulate = args.mode == "simulate";
    let jobs = if simulate {
        args.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
    } else {
        1
    };
    let started = Instant::now();
    let metrics = if simulate {
        tsm_core::with_dof!(plan.dof, N => simulate_all::<N>(&plan, args, jobs)?, else return Err(SweepError::Dof(plan.dof)))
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
    report.write(&args.out, plan.dof, realtime).map_err(SweepError::Output)?;
    if !args.no_figures {
        report::figures(&args.out.join("figures"), &plan.axes, &plan.cases, &report, realtime)
            .map_err(SweepError::Output)?;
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
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit())
        }
    }
}
