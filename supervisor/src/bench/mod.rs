//! `supervisor bench`: the deadline-miss benchmark with this machine's floors measured in the
//! same run (see the README, "Performance").
//!
//! For each wait strategy, in this order, side by side:
//! 1. floor 3, **hardware**: a ping-pong over one shared cache line between two processes;
//! 2. floor 2, **transport**: a raw iceoryx2 ping-pong with the stack's sample types;
//! 3. for each rate: floor 1, **timer** (a bare loop on the absolute tick schedule), then the
//!    miss floor, the **pair** (two processes on the stack's schedule, [`pair`]), and the
//!    **stack** itself (`supervisor run --mode realtime` as a subprocess), interleaved in
//!    blocks: pair, stack, pair, stack, … (`--blocks`), so that a rare stall of the machine
//!    has the same chance to hit either.
//!
//! `--find-max-rate` instead searches, per wait strategy, for the highest rate the stack and
//! the pair sustain ([`knee`]).
//!
//! It writes `DIR/bench.json` ([`report::BenchReport`]), `DIR/stack/` (for each stack case the
//! derived scenario it ran and its own summary.json), `DIR/figures/*.png`, and prints a table
//! to stdout. Exit codes: 0 every case measured, 1 some case failed (its `error` says why),
//! 2 bad usage or bad input.

pub mod anchor;
pub mod floors;
pub mod knee;
pub mod machine;
pub mod pair;
pub mod plots;
pub mod report;
pub mod stack;
pub mod stalls;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use tsm_core::Exit;
use tsm_model::scenario::Scenario;
use tsm_runtime::rt::{core_count, now_ns, WaitKind};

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
/// Interleaved pair/stack blocks per rate and wait of a full run.
pub const DEFAULT_BLOCKS: u32 = 5;
/// Interleaved pair/stack blocks per rate and wait of `--quick`.
pub const QUICK_BLOCKS: u32 = 2;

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
    /// Measure the floors only (the pair included).
    #[arg(long)]
    pub no_stack: bool,
    /// Blocks per rate and wait: the pair and the stack alternate (pair, stack, pair, …),
    /// each block running 1/blocks of the case's duration [default: 5; --quick and
    /// --find-max-rate: 2].
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub blocks: Option<u32>,
    /// Find the knee instead: per wait strategy, raise the rate until the stack misses more
    /// than the paced pair + 0.01 % of ticks; writes max_rate.json and figures/max_rate.png.
    #[arg(long)]
    pub find_max_rate: bool,
    /// `--find-max-rate`: seconds of each kind (pair, stack) per rate tried, split into
    /// --blocks blocks [default: max(2 s, 10 000 ticks), so that one miss is within 0.01 %].
    #[arg(long, value_parser = parse_seconds, requires = "find_max_rate")]
    pub rate_duration: Option<f64>,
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
    /// The paced pair: iceoryx2 publish-subscribe on the tick schedule, napping between ticks
    /// like `controller-proc`.
    Pair,
}

impl PeerKind {
    /// The name on the command line.
    pub const fn as_str(self) -> &'static str {
        match self {
            PeerKind::Transport => "transport",
            PeerKind::Hardware => "hardware",
            PeerKind::Pair => "pair",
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
    /// pair: the tick period, ns (`hybrid` and `sleep` nap until shortly before the next tick).
    #[arg(long)]
    pub period_ns: Option<u64>,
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
    Scenario(#[from] tsm_model::scenario::ScenarioError),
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
pub(crate) struct Plan {
    blocks: u32,
    find_max_rate: bool,
    rate_duration_given: Option<f64>,
    rates_given: bool,
    waits_given: bool,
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
    let rates_given = args.rates.is_some();
    let waits_given = args.wait.is_some();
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
        poll_nap_ns: tsm_runtime::rt::WaitStrategy::new(WaitKind::Sleep).poll_nap_ns,
        dof: scenario.dof(),
    };
    Ok(Plan {
        blocks: args.blocks.unwrap_or(if args.quick || args.find_max_rate { QUICK_BLOCKS } else { DEFAULT_BLOCKS }),
        find_max_rate: args.find_max_rate,
        rate_duration_given: args.rate_duration,
        rates_given,
        waits_given,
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
        clock_resolution_ns: 0,
        ratio_floor_min_ns: 0,
        host: None,
    }
}

/// How the stack cases run: the scenario's table, where their files are kept.
fn stack_plan(plan: &Plan) -> Result<stack::StackPlan, BenchError> {
    let text = std::fs::read_to_string(&plan.scenario_path).map_err(io_err(&plan.scenario_path))?;
    let table: toml::Table = text.parse().map_err(|e: toml::de::Error| BenchError::Io {
        path: plan.scenario_path.clone(),
        reason: e.message().to_string(),
    })?;
    Ok(stack::StackPlan {
        exe: plan.floors.exe.clone(),
        scenario: plan.scenario_path.clone(),
        table,
        keep_dir: plan.out.join("stack"),
        controller_cmd: plan.controller_cmd.clone(),
        dof: plan.scenario.dof(),
    })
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
        let s = tsm_runtime::rt::setup_realtime(None, None, true);
        bench_rt_warnings.extend(s.warnings);
    }
    let stack_plan = if plan.no_stack {
        None
    } else {
        let sp = stack_plan(plan)?;
        Some((stack::probe(&sp.exe), sp))
    };

    let configured_deadline = plan.scenario.realtime.deadline_us;
    let mut cases = Vec::new();
    // The anchor (iceoryx2's own loop) busy-polls whatever the wait strategy: once per run.
    cases.push(measure("anchor: iceoryx2's benchmark loop", || anchor::anchor(&plan.floors, plan.amount)));
    for &wait in &plan.waits {
        let f = &plan.floors;
        cases.push(measure(&format!("hardware ping-pong, {wait}"), || floors::hardware(f, wait, plan.amount)));
        cases.push(measure(&format!("transport ping-pong, {wait}"), || floors::transport(f, wait, plan.amount)));
        for &rate in &plan.rates {
            let deadline = deadline_ns(rate, configured_deadline);
            cases.push(measure(&format!("timer {rate} Hz, {wait}"), || {
                floors::timer(f, rate, wait, plan.amount, deadline)
            }));
            let stack = match &stack_plan {
                None => StackSide::None,
                Some((Err(why), _)) => StackSide::Unavailable(why.clone()),
                Some((Ok(()), sp)) => StackSide::Run(sp),
            };
            let (pair, stack) =
                interleaved(plan, &stack, Point { rate_hz: rate, wait, deadline_ns: deadline }, plan.amount, started);
            cases.push(pair);
            cases.extend(stack);
        }
    }
    let clock_resolution = machine::clock_resolution_ns();
    let min_floor = report::ratio_floor_min_ns(clock_resolution);
    report::add_ratios(&mut cases, min_floor);
    let steal = cpu_start.zip(machine::CpuTimes::now()).and_then(|(a, b)| a.steal_pct_until(&b));
    let mut machine = machine_facts(&cases, &plan.floors, steal);
    machine.clock_resolution_ns = clock_resolution;
    machine.ratio_floor_min_ns = min_floor;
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
            blocks: plan.blocks,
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
    if plan.find_max_rate {
        return knee::run(&plan);
    }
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

/// How the stack side of an interleaved measurement runs.
pub(crate) enum StackSide<'a> {
    /// `--no-stack`.
    None,
    /// This build cannot run it: why.
    Unavailable(String),
    /// Run it with this plan.
    Run(&'a stack::StackPlan),
}

/// A rate, wait strategy and deadline to measure at.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Point {
    pub rate_hz: u32,
    pub wait: WaitKind,
    pub deadline_ns: u64,
}

/// `amount` split into `blocks` blocks (at least one tick each).
fn per_block(amount: Amount, blocks: u32, rate_hz: u32) -> Amount {
    let b = u64::from(blocks.max(1));
    match amount {
        Amount::Ticks(n) => Amount::Ticks(n.div_ceil(b).max(1)),
        Amount::Duration(s) => Amount::Ticks(floors::ticks_at(Amount::Duration(s / b as f64), rate_hz)),
    }
}

/// Adds `from` into `into`, both made by [`report::new_histogram`].
fn merge(into: &mut hdrhistogram::Histogram<u64>, from: &hdrhistogram::Histogram<u64>) -> Result<(), String> {
    into.add(from).map_err(|e| format!("merging block histograms: {e:?}"))
}

/// A block's round-trip p99, ns (none without a round trip).
fn p99(h: &hdrhistogram::Histogram<u64>) -> Option<u64> {
    (!h.is_empty()).then(|| report::Percentiles::of(h).p99)
}

/// The paced pair and the stack at one rate and wait, interleaved in `plan.blocks` blocks
/// (pair, stack, pair, stack, …), each `amount / blocks` long; returns the merged pair case
/// and the merged stack case (none with `--no-stack`).
pub(crate) fn interleaved(
    plan: &Plan,
    stack_side: &StackSide<'_>,
    at: Point,
    amount: Amount,
    bench_start: u64,
) -> (Case, Option<Case>) {
    let Point { rate_hz, wait, deadline_ns } = at;
    let block_amount = per_block(amount, plan.blocks, rate_hz);
    let block_ticks = floors::ticks_at(block_amount, rate_hz);
    let since = |t: u64| (t - bench_start) as f64 * 1e-9;
    let before = machine::CpuTimes::now();

    let mut pair = Case::new(CaseKind::Pair, Some(rate_hz), wait);
    pair.deadline_ns = Some(deadline_ns);
    let mut pair_h = (report::new_histogram(), report::new_histogram());
    let mut pair_stalls = Vec::new();
    let mut pair_misses = 0u64;
    // The pair against itself: its even-numbered and its odd-numbered blocks.
    let mut halves = [report::Half::default(); 2];
    let mut half_h = [report::new_histogram(), report::new_histogram()];

    let mut stack = match stack_side {
        StackSide::None => None,
        StackSide::Unavailable(why) => {
            let mut c = Case::new(CaseKind::Stack, Some(rate_hz), wait);
            c.deadline_ns = Some(deadline_ns);
            c.error = Some(why.clone());
            Some(c)
        }
        StackSide::Run(_) => {
            let mut c = Case::new(CaseKind::Stack, Some(rate_hz), wait);
            c.deadline_ns = Some(deadline_ns);
            Some(c)
        }
    };
    let mut stack_h = (report::new_histogram(), report::new_histogram(), report::new_histogram());
    let mut stack_stalls = Vec::new();
    let mut stack_misses = 0u64;
    let mut stack_notes: Vec<String> = Vec::new();

    for index in 0..plan.blocks {
        let n = plan.blocks;
        if pair.error.is_none() {
            eprint!("bench: pair {rate_hz} Hz, {wait}, block {}/{n} ... ", index + 1);
            let t = now_ns();
            match pair::block(&plan.floors, rate_hz, wait, block_ticks, deadline_ns, index) {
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
                        pair.error = Some(e);
                    }
                    pair.blocks.push(report::Block {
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
                    pair.error = Some(e);
                }
            }
        }
        let (StackSide::Run(sp), Some(sc)) = (stack_side, stack.as_mut()) else { continue };
        if sc.error.is_some() {
            continue;
        }
        eprint!("bench: stack {rate_hz} Hz, {wait}, block {}/{n} ... ", index + 1);
        let t = now_ns();
        let (c, trace) = stack::run_block(sp, rate_hz, wait, block_amount, deadline_ns, index);
        let wall = (now_ns() - t) as f64 * 1e-9;
        match (c.error, trace) {
            (None, Some(tr)) => {
                let misses = c.misses.unwrap_or(0);
                match c.supervisor_cpu_per_s {
                    Some(cpu) => eprintln!("{wall:.1} s, {misses} misses, supervisor CPU {:.3} ms/s", cpu * 1e3),
                    None => eprintln!("{wall:.1} s, {misses} misses"),
                }
                if let Some(cpu) = c.supervisor_cpu_s {
                    sc.supervisor_cpu_s = Some(sc.supervisor_cpu_s.unwrap_or(0.0) + cpu);
                }
                let merged = merge(&mut stack_h.0, &tr.roundtrip)
                    .and_then(|()| merge(&mut stack_h.1, &tr.lateness))
                    .and_then(|()| merge(&mut stack_h.2, &tr.compute));
                if let Err(e) = merged {
                    sc.error = Some(e);
                }
                sc.blocks.push(report::Block {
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
            (e, _) => {
                let e = e.unwrap_or_else(|| "no trace".into());
                eprintln!("failed: {e}");
                sc.error = Some(e);
            }
        }
    }
    let steal = before.zip(machine::CpuTimes::now()).and_then(|(a, b)| a.steal_pct_until(&b));
    if pair.error.is_none() {
        pair.roundtrip_ns = Some(report::Percentiles::of(&pair_h.0));
        pair.lateness_ns = Some(report::Percentiles::of(&pair_h.1));
        pair.set_misses(pair_misses);
        pair.stalls = Some(pair_stalls);
        if pair.blocks.len() >= 2 {
            for (h, hist) in halves.iter_mut().zip(&half_h) {
                h.roundtrip_p99_ns = p99(hist);
            }
            pair.halves = Some(halves);
        }
    }
    pair.steal_pct = steal;
    if let Some(sc) = stack.as_mut() {
        if sc.error.is_none() {
            sc.roundtrip_ns = Some(report::Percentiles::of(&stack_h.0));
            sc.lateness_ns = Some(report::Percentiles::of(&stack_h.1));
            sc.compute_ns = Some(report::Percentiles::of(&stack_h.2));
            sc.set_misses(stack_misses);
            sc.stalls = Some(stack_stalls);
            sc.supervisor_cpu_per_s = sc.supervisor_cpu_s.map(|c| c / (sc.ticks.max(1) as f64 / f64::from(rate_hz)));
            if !stack_notes.is_empty() {
                sc.note = Some(stack_notes.join("; "));
            }
        }
        sc.steal_pct = steal;
    }
    (pair, stack)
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
