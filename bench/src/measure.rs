//! The default run of `supervisor bench`: for each wait strategy the hardware and transport
//! ping-pongs, then for each rate the timer floor and the pair and the stack interleaved; the
//! anchor once; the ratios and targets; `DIR/bench.json`.

use std::path::PathBuf;

use tsm_core::Exit;
use tsm_runtime::machine::{self, CpuTimes, HostFacts};
use tsm_runtime::rt::{core_count, now_ns, setup_realtime, WaitKind};

use crate::interleave::{interleaved, Point, StackSide};
use crate::pingpong::FloorConfig;
use crate::plan::{Plan, PlanError};
use crate::report::{self, BenchReport, Case, CaseKind, Machine, RtFacts, RunSettings};
use crate::timing::{deadline_ns, Amount};
use crate::{anchor, floors, stack};

/// What stops the default run before it has a report.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The stack's plan could not be made (its scenario unreadable).
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// The output directory or bench.json could not be written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The directory or file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// bench.json could not be serialized.
    #[error("{}: {source}", path.display())]
    Json {
        /// bench.json.
        path: PathBuf,
        /// The serializer's error.
        source: serde_json::Error,
    },
}

impl RunError {
    /// The exit code: 2, bad input (the scenario, the output directory) or an output that
    /// cannot be written, before anything is reported.
    pub fn exit(&self) -> Exit {
        match self {
            RunError::Plan(_) | RunError::Io { .. } | RunError::Json { .. } => Exit::Usage,
        }
    }
}

/// Measures one case, with its wall time and the CPU time stolen meanwhile.
fn measure(label: &str, f: impl FnOnce() -> Case) -> Case {
    eprint!("bench: {label} ... ");
    let before = CpuTimes::now();
    let t0 = now_ns();
    let mut case = f();
    case.wall_s = (now_ns() - t0) as f64 * 1e-9;
    case.steal_pct = before.zip(CpuTimes::now()).and_then(|(a, b)| a.steal_pct_until(&b));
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

/// Runs every case and writes `DIR/bench.json`; returns the report and whether some case
/// failed.
pub fn execute(plan: &Plan) -> Result<(BenchReport, bool), RunError> {
    std::fs::create_dir_all(&plan.out).map_err(|source| RunError::Io { path: plan.out.clone(), source })?;
    let started = now_ns();
    let cpu_start = CpuTimes::now();
    let mut host = HostFacts::read();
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
        let s = setup_realtime(None, None, true);
        bench_rt_warnings.extend(s.warnings);
    }
    let stack_plan = if plan.no_stack {
        None
    } else {
        let sp = plan.stack_plan()?;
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
                Some((Err(why), _)) => StackSide::Unavailable(why),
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
    let steal = cpu_start.zip(CpuTimes::now()).and_then(|(a, b)| a.steal_pct_until(&b));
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
    let text = serde_json::to_string_pretty(&report).map_err(|source| RunError::Json { path: json.clone(), source })?;
    std::fs::write(&json, text + "\n").map_err(|source| RunError::Io { path: json.clone(), source })?;
    Ok((report, failed))
}
