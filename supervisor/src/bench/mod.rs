//! `supervisor bench`: the deadline-miss benchmark with this machine's floors measured in the
//! same run (see the README, "Performance").
//!
//! For each wait strategy, in this order, side by side:
//! 1. floor 3, **hardware**: a ping-pong over one shared cache line between two processes;
//! 2. floor 2, **transport**: a raw iceoryx2 ping-pong with the stack's sample types;
//! 3. for each rate: floor 1, **timer** (a bare loop on the absolute tick schedule), then the
//!    **stack** itself (`supervisor run --mode realtime` as a subprocess).
//!
//! It writes `DIR/bench.json` ([`report::BenchReport`]), `DIR/stack/` (for each stack case the
//! derived scenario it ran and its own summary.json), `DIR/figures/*.png`, and prints a table
//! to stdout. Exit codes: 0 every case measured, 1 some case failed (its `error` says why),
//! 2 bad usage or bad input.

pub mod floors;
pub mod machine;
pub mod plots;
pub mod report;
pub mod stack;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use shared_types::rt::{core_count, now_ns, WaitKind};
use shared_types::scenario::Scenario;
use shared_types::Exit;

use self::floors::FloorConfig;
use self::report::{BenchReport, Case, CaseKind, Machine, RtFacts, RunSettings};

/// Rates of a full run, Hz.
pub const DEFAULT_RATES: [u32; 5] = [1000, 2000, 5000, 10_000, 20_000];
/// Rates of `--quick`, Hz.
pub const QUICK_RATES: [u32; 2] = [1000, 5000];
/// Seconds per case of a full run.
pub const DEFAULT_SECONDS: f64 = 5.0;
/// Seconds per case of `--quick`.
pub const QUICK_SECONDS: f64 = 1.0;

/// Arguments of `supervisor bench`.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// Tick rates, Hz, comma-separated [default: 1000,2000,5000,10000,20000; --quick: 1000,5000].
    #[arg(long, value_delimiter = ',', value_parser = clap::value_parser!(u32).range(1..=200_000))]
    pub rates: Option<Vec<u32>>,
    /// Ticks per case (round trips for the ping-pongs), instead of --duration.
    #[arg(long, conflicts_with = "duration", value_parser = clap::value_parser!(u64).range(1..))]
    pub ticks: Option<u64>,
    /// Seconds per case [default: 5; --quick: 1].
    #[arg(long, value_parser = parse_seconds)]
    pub duration: Option<f64>,
    /// Wait strategies, comma-separated: spin, hybrid, sleep [default: all three; --quick: spin,hybrid].
    #[arg(long, value_delimiter = ',')]
    pub wait: Option<Vec<WaitKind>>,
    /// A short run (under a minute): rates 1000,5000, waits spin,hybrid, 1 s per case.
    #[arg(long)]
    pub quick: bool,
    /// Scenario the stack runs; its `[realtime]` cores, SCHED_FIFO, mlockall, spin margin and
    /// deadline also apply to the floors [default: scenarios/default.toml in the current
    /// directory, else in the workspace of this executable].
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Measure the floors only.
    #[arg(long)]
    pub no_stack: bool,
    /// Run the stack cases with this controller in place of controller-proc (`supervisor run
    /// --external controller`): a shell command in which `{name}` is replaced by the stack
    /// NAME, `{dof}` by the arm's joints and `{wait}` by the case's wait strategy, e.g.
    /// `python3 clients/python/pd_controller.py --name {name} --wait {wait}`.
    #[arg(long, value_name = "CMD")]
    pub controller_cmd: Option<String>,
    /// Skip the PNG plots.
    #[arg(long)]
    pub no_figures: bool,
    /// Output directory (created): bench.json, stack/, figures/.
    #[arg(long)]
    pub out: PathBuf,
}

/// Which ping-pong a `bench-peer` answers.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerKind {
    /// iceoryx2 publish-subscribe.
    Transport,
    /// One shared-memory cache line.
    Hardware,
}

impl PeerKind {
    /// The name on the command line.
    pub const fn as_str(self) -> &'static str {
        match self {
            PeerKind::Transport => "transport",
            PeerKind::Hardware => "hardware",
        }
    }
}

/// Arguments of the hidden `supervisor bench-peer` (the far side of a ping-pong).
#[derive(clap::Args, Debug, Clone)]
pub struct PeerArgs {
    /// Which ping-pong.
    #[arg(long, value_enum)]
    pub kind: PeerKind,
    /// transport: the channel name (services `tsm-rt/<channel>/ping|pong`); hardware: the
    /// shared file to map.
    #[arg(long)]
    pub channel: String,
    /// Polling strategy.
    #[arg(long, default_value = "spin")]
    pub wait: WaitKind,
    /// `hybrid` spin margin, ns.
    #[arg(long)]
    pub spin_margin_ns: Option<u64>,
    /// `sleep` nap between polls, ns.
    #[arg(long)]
    pub poll_nap_ns: Option<u64>,
    /// Core to pin to.
    #[arg(long)]
    pub core: Option<usize>,
    /// SCHED_FIFO priority.
    #[arg(long)]
    pub fifo_priority: Option<i32>,
    /// mlockall.
    #[arg(long)]
    pub mlockall: bool,
    /// transport: joints of the samples (the scenario arm's).
    #[arg(long, default_value_t = 2)]
    pub dof: usize,
    /// Give up after this many seconds without a ping.
    #[arg(long, default_value_t = 20.0)]
    pub idle_timeout: f64,
}

/// How long each case runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Amount {
    /// A number of ticks (round trips for the ping-pongs).
    Ticks(u64),
    /// Seconds.
    Duration(f64),
}

fn parse_seconds(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("`{s}` is not a number of seconds"))?;
    if v.is_finite() && v > 0.0 && v <= 3600.0 {
        Ok(v)
    } else {
        Err(format!("the duration must be > 0 and ≤ 3600 s, got {s}"))
    }
}

/// What can stop the bench before it measures anything.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// No scenario file was found.
    #[error("no scenario: scenarios/default.toml is neither in the current directory nor beside this executable's workspace; pass --scenario FILE")]
    NoScenario,
    /// The scenario is invalid.
    #[error("{0}")]
    Scenario(#[from] shared_types::scenario::ScenarioError),
    /// A file could not be read or written.
    #[error("{path}: {reason}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The OS error.
        reason: String,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> BenchError + '_ {
    move |e| BenchError::Io { path: path.to_path_buf(), reason: e.to_string() }
}

/// `scenarios/default.toml` in the current directory, else in the workspace this executable
/// was built in (`<ws>/target/<profile>/supervisor`).
fn default_scenario(exe: &Path) -> Option<PathBuf> {
    let rel = Path::new("scenarios").join("default.toml");
    if rel.is_file() {
        return Some(rel);
    }
    exe.ancestors().skip(1).map(|d| d.join(&rel)).find(|p| p.is_file())
}

/// The core of a role: `-1` none, a number that core, unset: `default` on machines with 2+
/// cores (as `plant-proc` and `controller-proc` choose).
fn role_core(configured: Option<i64>, default: usize) -> Option<usize> {
    match configured {
        Some(c) if c < 0 => None,
        Some(c) => Some(c as usize),
        None if core_count() >= 2 => Some(default),
        None => None,
    }
}

/// The deadline after the ideal tick start at `rate_hz`: the scenario's
/// `[realtime] deadline_us`, else `plant-proc`'s default with its 5 µs floor for its own work:
/// `max(period − 5 µs, period / 2)`.
pub fn deadline_ns(rate_hz: u32, configured_us: Option<f64>) -> u64 {
    let period = floors::period_ns(rate_hz);
    match configured_us {
        Some(us) => ((us * 1e3).round() as u64).min(period),
        None => period.saturating_sub(5_000).max(period / 2),
    }
}

/// The resolved plan of one bench.
struct Plan {
    rates: Vec<u32>,
    waits: Vec<WaitKind>,
    amount: Amount,
    scenario_path: PathBuf,
    scenario: Scenario,
    floors: FloorConfig,
    quick: bool,
    no_stack: bool,
    no_figures: bool,
    controller_cmd: Option<String>,
    out: PathBuf,
}

fn dedup<T: PartialEq + Copy>(v: Vec<T>) -> Vec<T> {
    let mut out = Vec::new();
    for x in v {
        if !out.contains(&x) {
            out.push(x);
        }
    }
    out
}

fn plan(args: BenchArgs) -> Result<Plan, BenchError> {
    let exe = std::env::current_exe().map_err(io_err(Path::new("current executable")))?;
    let rates =
        dedup(args.rates.unwrap_or_else(|| if args.quick { QUICK_RATES.to_vec() } else { DEFAULT_RATES.to_vec() }));
    let waits = dedup(args.wait.unwrap_or_else(|| {
        if args.quick {
            vec![WaitKind::Spin, WaitKind::Hybrid]
        } else {
            vec![WaitKind::Spin, WaitKind::Hybrid, WaitKind::Sleep]
        }
    }));
    let amount = match (args.ticks, args.duration) {
        (Some(n), _) => Amount::Ticks(n),
        (None, Some(s)) => Amount::Duration(s),
        (None, None) => Amount::Duration(if args.quick { QUICK_SECONDS } else { DEFAULT_SECONDS }),
    };
    let scenario_path = match args.scenario {
        Some(p) => p,
        None => default_scenario(&exe).ok_or(BenchError::NoScenario)?,
    };
    let scenario = Scenario::load(&scenario_path, &[])?;
    let rt = &scenario.realtime;
    let floors = FloorConfig {
        exe,
        plant_core: role_core(rt.plant_core, 0),
        controller_core: role_core(rt.controller_core, 1),
        fifo_priority: rt.fifo_priority,
        mlockall: rt.mlockall,
        spin_margin_ns: (rt.spin_margin_us * 1e3).round() as u64,
        poll_nap_ns: shared_types::rt::WaitStrategy::new(WaitKind::Sleep).poll_nap_ns,
        dof: scenario.dof(),
    };
    Ok(Plan {
        rates,
        waits,
        amount,
        scenario_path,
        scenario,
        floors,
        quick: args.quick,
        no_stack: args.no_stack,
        no_figures: args.no_figures,
        controller_cmd: args.controller_cmd,
        out: args.out,
    })
}

/// Measures one case, with its wall time and the CPU time stolen meanwhile.
fn measure(label: &str, f: impl FnOnce() -> Case) -> Case {
    eprint!("bench: {label} ... ");
    let before = machine::CpuTimes::now();
    let t0 = now_ns();
    let mut case = f();
    case.wall_s = (now_ns() - t0) as f64 * 1e-9;
    case.steal_pct = before.zip(machine::CpuTimes::now()).and_then(|(a, b)| a.steal_pct_until(&b));
    match &case.error {
        None => eprintln!("{:.1} s", case.wall_s),
        Some(e) => eprintln!("failed: {e}"),
    }
    case
}

fn facts_of(case: &Case) -> Vec<RtFacts> {
    let Some(serde_json::Value::Object(m)) = &case.rt else { return Vec::new() };
    m.values().filter_map(|v| serde_json::from_value(v.clone()).ok()).collect()
}

fn machine_facts(cases: &[Case], floors: &FloorConfig, steal_pct: Option<f64>) -> Machine {
    let facts: Vec<RtFacts> = cases.iter().filter(|c| c.kind != CaseKind::Stack).flat_map(facts_of).collect();
    let any = !facts.is_empty();
    let mut warnings: Vec<String> = facts.iter().flat_map(|f| f.warnings.iter().cloned()).collect();
    warnings.sort();
    warnings.dedup();
    let pinned = any
        && floors.plant_core.is_some()
        && floors.controller_core.is_some()
        && floors.plant_core != floors.controller_core
        && facts.iter().all(|f| f.pinned_core.is_some());
    Machine {
        cores: core_count(),
        kernel: machine::kernel(),
        cpu_model: machine::cpu_model(),
        virtualization: machine::virtualization(),
        sched_fifo: any && facts.iter().all(|f| f.fifo_priority.is_some()),
        mlockall: any && facts.iter().all(|f| f.mlocked),
        pinned,
        rt_warnings: warnings,
        clocksource: machine::clocksource(),
        steal_pct,
        host: None,
    }
}

fn execute(plan: &Plan) -> Result<(BenchReport, bool), BenchError> {
    std::fs::create_dir_all(&plan.out).map_err(io_err(&plan.out))?;
    let started = now_ns();
    let cpu_start = machine::CpuTimes::now();
    let mut host = machine::HostFacts::read();
    let mut bench_rt_warnings = Vec::new();
    // A configuration that RT throttling will stop gets its warning before it runs: the floors
    // and the stack spin on both sides, so `spin` with SCHED_FIFO covers two cores.
    if plan.waits.contains(&WaitKind::Spin) {
        if let Some(w) = machine::throttle_warning(&host, plan.floors.fifo_priority.is_some(), 2, core_count()) {
            tracing::warn!("{w}");
            bench_rt_warnings.push(w);
        }
    }
    if plan.floors.mlockall {
        // Process-wide; the peers lock themselves.
        let s = shared_types::rt::setup_realtime(None, None, true);
        bench_rt_warnings.extend(s.warnings);
    }
    let stack_plan = if plan.no_stack {
        None
    } else {
        let text = std::fs::read_to_string(&plan.scenario_path).map_err(io_err(&plan.scenario_path))?;
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| BenchError::Io {
            path: plan.scenario_path.clone(),
            reason: e.message().to_string(),
        })?;
        let sp = stack::StackPlan {
            exe: plan.floors.exe.clone(),
            scenario: plan.scenario_path.clone(),
            table,
            keep_dir: plan.out.join("stack"),
            controller_cmd: plan.controller_cmd.clone(),
            dof: plan.scenario.dof(),
        };
        Some((stack::probe(&sp.exe), sp))
    };

    let configured_deadline = plan.scenario.realtime.deadline_us;
    let mut cases = Vec::new();
    for &wait in &plan.waits {
        let f = &plan.floors;
        cases.push(measure(&format!("hardware ping-pong, {wait}"), || floors::hardware(f, wait, plan.amount)));
        cases.push(measure(&format!("transport ping-pong, {wait}"), || floors::transport(f, wait, plan.amount)));
        for &rate in &plan.rates {
            let deadline = deadline_ns(rate, configured_deadline);
            cases.push(measure(&format!("timer {rate} Hz, {wait}"), || {
                floors::timer(f, rate, wait, plan.amount, deadline)
            }));
            match &stack_plan {
                None => {}
                Some((Err(why), _)) => {
                    let mut c = Case::new(CaseKind::Stack, Some(rate), wait);
                    c.deadline_ns = Some(deadline);
                    c.error = Some(why.clone());
                    cases.push(c);
                }
                Some((Ok(()), sp)) => cases.push(measure(&format!("stack {rate} Hz, {wait}"), || {
                    stack::run_case(sp, rate, wait, plan.amount, deadline)
                })),
            }
        }
    }
    report::add_ratios(&mut cases);
    let steal = cpu_start.zip(machine::CpuTimes::now()).and_then(|(a, b)| a.steal_pct_until(&b));
    let mut machine = machine_facts(&cases, &plan.floors, steal);
    machine.rt_warnings.extend(bench_rt_warnings);
    host.finish();
    machine.host = Some(host);
    let failed = cases.iter().any(|c| c.error.is_some());
    let report = BenchReport {
        machine,
        settings: RunSettings {
            scenario: plan.scenario_path.display().to_string(),
            rates_hz: plan.rates.clone(),
            waits: plan.waits.clone(),
            duration_s: match plan.amount {
                Amount::Duration(s) => Some(s),
                Amount::Ticks(_) => None,
            },
            ticks_per_case: match plan.amount {
                Amount::Ticks(n) => Some(n),
                Amount::Duration(_) => None,
            },
            spin_margin_ns: plan.floors.spin_margin_ns,
            poll_nap_ns: plan.floors.poll_nap_ns,
            plant_core: plan.floors.plant_core,
            controller_core: plan.floors.controller_core,
            quick: plan.quick,
            wall_s: (now_ns() - started) as f64 * 1e-9,
        },
        cases,
    };
    let json = plan.out.join("bench.json");
    let text = serde_json::to_string_pretty(&report)
        .map_err(|e| BenchError::Io { path: json.clone(), reason: e.to_string() })?;
    std::fs::write(&json, text + "\n").map_err(io_err(&json))?;
    Ok((report, failed))
}

/// Runs `supervisor bench`.
pub fn run(args: BenchArgs) -> ExitCode {
    let plan = match plan(args) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(Exit::Usage);
        }
    };
    let (report, failed) = match execute(&plan) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(Exit::Usage);
        }
    };
    let mut failed = failed;
    if !plan.no_figures {
        if let Err(e) = plots::write_all(&plan.out.join("figures"), &report) {
            eprintln!("error: figures: {e}");
            failed = true;
        }
    }
    print!("{}", report::table(&report));
    println!("wrote {}", plan.out.join("bench.json").display());
    if failed {
        eprintln!("bench: some cases failed; see their `error` in bench.json");
        ExitCode::from(Exit::Fault)
    } else {
        ExitCode::SUCCESS
    }
}

/// Runs the hidden ping-pong peer.
pub fn peer(args: PeerArgs) -> ExitCode {
    floors::peer(args)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deadlines_follow_plant_proc() {
        assert_eq!(deadline_ns(1000, None), 995_000);
        assert_eq!(deadline_ns(200_000, None), 2_500);
        assert_eq!(deadline_ns(1000, Some(800.0)), 800_000);
        assert_eq!(deadline_ns(1000, Some(5000.0)), 1_000_000);
    }
}
