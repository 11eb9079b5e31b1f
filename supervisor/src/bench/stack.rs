//! The stack case: the real plant ⇄ controller loop, run through the public CLI
//! (`<exe> run ... --mode realtime`) as a subprocess, read back from its `summary.json`.
//!
//! The bench does not reimplement the stack. It only writes a derived copy of the scenario so
//! that the run is valid and comparable at every rate: `dt = 1/rate`, the bench's duration,
//! the deadline the timer floor is judged by (`[realtime] deadline_us`), no enforcement of
//! consecutive misses (`[safety] max_consecutive_misses = 0`: the bench counts them), and no scheduled law
//! switch at or past the end of the (shorter) run.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use serde::Deserialize;
use tsm_runtime::rt::{now_ns, WaitKind};

use super::floors::{ticks_at, unique_name};
use hdrhistogram::Histogram;

use super::report::{new_histogram, Case, CaseKind, Percentiles};
use super::stalls::{StallEvent, StallWatch};
use super::Amount;

/// Where and how to run the stack.
#[derive(Debug, Clone)]
pub struct StackPlan {
    /// This executable.
    pub exe: PathBuf,
    /// The scenario file as given (the cases run derived copies of it, kept in `keep_dir`).
    pub scenario: PathBuf,
    /// Its TOML table.
    pub table: toml::Table,
    /// Where the derived scenarios and the stacks' summaries are kept (`<out>/stack/`).
    pub keep_dir: PathBuf,
    /// A controller command to run in place of controller-proc (`{name}`, `{dof}`, `{wait}`).
    pub controller_cmd: Option<String>,
    /// Joints of the arm (for `{dof}`).
    pub dof: usize,
}

/// Checks that this build has the `run` subcommand (`<exe> run --help` succeeds).
pub fn probe(exe: &Path) -> Result<(), String> {
    let out = Command::new(exe)
        .args(["run", "--help"])
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("cannot start `{} run --help`: {e}", exe.display()))?;
    if out.status.success() {
        return Ok(());
    }
    let err = String::from_utf8_lossy(&out.stderr);
    let first = err.lines().find(|l| !l.trim().is_empty()).unwrap_or("").trim().to_string();
    Err(format!("`supervisor run` is not available in this build ({}: {first}); the stack case needs it", out.status))
}

/// The percentile objects of summary.json, lenient about integers written as floats.
#[derive(Debug, Deserialize)]
struct WirePercentiles {
    p50: f64,
    p90: f64,
    p99: f64,
    p999: f64,
    p9999: f64,
    max: f64,
    #[serde(default)]
    count: Option<f64>,
}

impl WirePercentiles {
    fn to_ns(&self, what: &str) -> Result<Percentiles, String> {
        let vals = [self.p50, self.p90, self.p99, self.p999, self.p9999, self.max];
        if vals.iter().any(|v| !v.is_finite() || *v < 0.0) {
            return Err(format!("summary.json: `{what}` has a value that is not a finite ns count: {vals:?}"));
        }
        let ns = |v: f64| v.round() as u64;
        Ok(Percentiles {
            p50: ns(self.p50),
            p90: ns(self.p90),
            p99: ns(self.p99),
            p999: ns(self.p999),
            p9999: ns(self.p9999),
            max: ns(self.max),
            count: self.count.map_or(0, ns),
        })
    }
}

/// The keys of the stack's summary.json that the bench reads.
#[derive(Debug, Deserialize)]
struct StackSummary {
    ticks: u64,
    deadline_misses: u64,
    latency_ns: Option<WirePercentiles>,
    tick_jitter_ns: Option<WirePercentiles>,
    compute_ns: Option<WirePercentiles>,
    #[serde(default)]
    rt: Option<serde_json::Value>,
    #[serde(default)]
    safety_stop: Option<String>,
    /// The deadline the plant used, ns after the tick start.
    #[serde(default)]
    deadline_ns: Option<u64>,
    /// The supervisor's own CPU time, s.
    #[serde(default)]
    supervisor_cpu_s: Option<f64>,
}

fn seconds(amount: Amount, rate_hz: u32) -> f64 {
    match amount {
        Amount::Duration(s) => s,
        Amount::Ticks(n) => n as f64 / f64::from(rate_hz),
    }
}

/// The derived scenario for one case; returns its text and how many switches were dropped.
fn derived_scenario(table: &toml::Table, rate_hz: u32, secs: f64, deadline_ns: u64) -> Result<(String, usize), String> {
    let mut t = table.clone();
    let dt = 1.0 / f64::from(rate_hz);
    let ticks = ticks_at(Amount::Duration(secs), rate_hz);
    t.insert("dt".into(), toml::Value::Float(dt));
    t.remove("ticks");
    t.insert("duration".into(), toml::Value::Float(secs));
    let rt = t.entry("realtime").or_insert_with(|| toml::Value::Table(toml::Table::new()));
    let toml::Value::Table(rt) = rt else { return Err("scenario: `realtime` is not a table".into()) };
    rt.insert("deadline_us".into(), toml::Value::Float(deadline_ns as f64 / 1e3));
    // The bench counts misses; it must not end the run when they pile up.
    let safety = t.entry("safety").or_insert_with(|| toml::Value::Table(toml::Table::new()));
    let toml::Value::Table(safety) = safety else { return Err("scenario: `safety` is not a table".into()) };
    safety.insert("max_consecutive_misses".into(), toml::Value::Integer(0));
    let mut dropped = 0;
    if let Some(toml::Value::Array(switches)) = t.get_mut("switch") {
        let before = switches.len();
        switches.retain(|sw| {
            let tick = match (sw.get("tick").and_then(toml::Value::as_integer), sw.get("t")) {
                (Some(k), _) => k as f64,
                (None, Some(v)) => v.as_float().or_else(|| v.as_integer().map(|i| i as f64)).unwrap_or(0.0) / dt,
                (None, None) => 0.0,
            };
            tick.round() < ticks as f64
        });
        dropped = before - switches.len();
        if switches.is_empty() {
            t.remove("switch");
        }
    }
    toml::to_string(&t).map(|s| (s, dropped)).map_err(|e| format!("cannot write the derived scenario: {e}"))
}

/// The per-tick figures of one stack run, read back from its trace.csv: what lets blocks of
/// the stack be merged, and stalls be found, exactly as for the pair.
pub struct TraceStats {
    /// State sent → torque received, ns, for every tick with a torque.
    pub roundtrip: Histogram<u64>,
    /// Wake-up − due time, ns, every tick.
    pub lateness: Histogram<u64>,
    /// Law step, ns, for every tick with a torque.
    pub compute: Histogram<u64>,
    /// Stalls found in the lateness sequence.
    pub stalls: Vec<StallEvent>,
    /// Stalls not kept.
    pub stalls_dropped: u64,
}

/// Runs the stack at `rate_hz` with `wait` for `amount` as block `index` and reads its
/// summary.json (into the case) and trace.csv (into the [`TraceStats`]).
pub fn run_block(
    plan: &StackPlan,
    rate_hz: u32,
    wait: WaitKind,
    amount: Amount,
    deadline_ns: u64,
    index: u32,
) -> (Case, Option<TraceStats>) {
    let mut case = Case::new(CaseKind::Stack, Some(rate_hz), wait);
    case.deadline_ns = Some(deadline_ns);
    let name = unique_name();
    let tmp = std::env::temp_dir().join(format!("tsm-rt-{name}"));
    let _ = std::fs::remove_dir_all(&tmp);
    if let Err(e) = std::fs::create_dir_all(&tmp) {
        case.error = Some(format!("cannot create {}: {e}", tmp.display()));
        return (case, None);
    }
    let block = Block { rate_hz, wait, amount, deadline_ns, index };
    let result = run_in(plan, &block, &mut case, &name, &tmp);
    let _ = std::fs::remove_dir_all(&tmp);
    match result {
        Ok(t) => (case, Some(t)),
        Err(e) => {
            case.error = Some(e);
            (case, None)
        }
    }
}

/// What one stack block runs.
struct Block {
    rate_hz: u32,
    wait: WaitKind,
    amount: Amount,
    deadline_ns: u64,
    index: u32,
}

/// Reads trace.csv of a run at `rate_hz` of an arm of `dof` joints.
fn read_trace(path: &Path, dof: usize, rate_hz: u32, index: u32) -> Result<TraceStats, String> {
    tsm_core::with_dof!(dof, N => read_trace_n::<N>(path, rate_hz, index),
        else Err(format!("{dof} joints: not built for this DOF")))
}

fn read_trace_n<const N: usize>(path: &Path, rate_hz: u32, index: u32) -> Result<TraceStats, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let dt = 1.0 / f64::from(rate_hz);
    let mut stats = TraceStats {
        roundtrip: new_histogram(),
        lateness: new_histogram(),
        compute: new_histogram(),
        stalls: Vec::new(),
        stalls_dropped: 0,
    };
    let mut watch = StallWatch::new(super::floors::period_ns(rate_hz), index);
    for (i, line) in text.lines().enumerate().skip(1) {
        let row = crate::output::trace::parse_row::<N>(line, dt, true, false)
            .map_err(|e| format!("{} line {}: {e}", path.display(), i + 1))?;
        let Some(x) = row.run else { return Err(format!("{} line {}: no run columns", path.display(), i + 1)) };
        stats.lateness.saturating_record(x.lateness_ns);
        watch.observe(row.tick, x.lateness_ns);
        if x.roundtrip_ns > 0 {
            stats.roundtrip.saturating_record(x.roundtrip_ns);
            stats.compute.saturating_record(x.compute_ns.max(1));
        }
    }
    (stats.stalls, stats.stalls_dropped) = watch.finish();
    Ok(stats)
}

fn run_in(plan: &StackPlan, block: &Block, case: &mut Case, name: &str, tmp: &Path) -> Result<TraceStats, String> {
    let Block { rate_hz, wait, amount, deadline_ns, index } = *block;
    let secs = seconds(amount, rate_hz);
    let (text, dropped) = derived_scenario(&plan.table, rate_hz, secs, deadline_ns)?;
    // Kept beside bench.json, so that the command in an error can be run again by hand.
    std::fs::create_dir_all(&plan.keep_dir).map_err(|e| format!("cannot create {}: {e}", plan.keep_dir.display()))?;
    let scenario = plan.keep_dir.join(format!("{rate_hz}hz-{wait}.scenario.toml"));
    std::fs::write(&scenario, text).map_err(|e| format!("cannot write {}: {e}", scenario.display()))?;
    let out = tmp.join("out");
    let log = |n: &str| {
        std::fs::File::create(tmp.join(n)).map_err(|e| format!("cannot create a log in {}: {e}", tmp.display()))
    };
    let mut cmd = Command::new(&plan.exe);
    cmd.arg("run")
        .arg("--scenario")
        .arg(&scenario)
        .args(["--mode", "realtime", "--rate", &rate_hz.to_string(), "--duration", &secs.to_string()])
        .args(["--wait", wait.as_str(), "--name", name])
        .arg("--out")
        .arg(&out)
        .arg("--no-figures")
        .stdin(Stdio::null())
        .stdout(log("stdout.log")?)
        .stderr(log("stderr.log")?);
    if plan.controller_cmd.is_some() {
        cmd.args(["--external", "controller", "--ready-timeout", "30"]);
    }
    let shown = format!(
        "{} run --scenario {} --mode realtime --rate {rate_hz} --duration {secs} --wait {wait} --name {name} --out {} --no-figures",
        plan.exe.display(),
        scenario.display(),
        out.display()
    );
    let mut child = cmd.spawn().map_err(|e| format!("cannot start `{shown}`: {e}"))?;
    // The foreign controller beside it: it opens the services with retry, and the supervisor
    // sees it ready when its torque publisher appears.
    let mut foreign = match &plan.controller_cmd {
        Some(template) => {
            let line = template
                .replace("{name}", name)
                .replace("{dof}", &plan.dof.to_string())
                .replace("{wait}", wait.as_str());
            match Command::new("sh")
                .args(["-c", &line])
                .stdin(Stdio::null())
                .stdout(log("controller.stdout.log")?)
                .stderr(log("controller.stderr.log")?)
                .spawn()
            {
                Ok(c) => Some(c),
                Err(e) => {
                    let _ = child.kill();
                    let _ = child.wait();
                    return Err(format!("cannot start the controller `{line}`: {e}"));
                }
            }
        }
        None => None,
    };
    let limit_ns = ((secs + 60.0) * 1e9) as u64;
    let start = now_ns();
    let status = loop {
        match child.try_wait() {
            Ok(Some(s)) => break s,
            Ok(None) if now_ns() - start < limit_ns => std::thread::sleep(Duration::from_millis(20)),
            Ok(None) => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(format!("`{shown}` did not finish within {:.0} s (killed)", secs + 60.0));
            }
            Err(e) => return Err(format!("cannot wait for the stack: {e}")),
        }
    };
    if let Some(c) = &mut foreign {
        // It leaves on the last state; insist after a grace period.
        let until = now_ns() + 3_000_000_000;
        while matches!(c.try_wait(), Ok(None)) && now_ns() < until {
            std::thread::sleep(Duration::from_millis(20));
        }
        if matches!(c.try_wait(), Ok(None)) {
            let _ = c.kill();
        }
        let _ = c.wait();
    }
    let stderr = std::fs::read_to_string(tmp.join("stderr.log")).unwrap_or_default();
    let tail = || {
        let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
        lines[lines.len().saturating_sub(4)..].join(" | ")
    };
    let summary_path = out.join("summary.json");
    let text = match std::fs::read_to_string(&summary_path) {
        Ok(t) => t,
        Err(_) if !status.success() => return Err(format!("`{shown}` failed ({status}): {}", tail())),
        Err(e) => return Err(format!("`{shown}` wrote no {}: {e}", summary_path.display())),
    };
    // Keep the summary beside bench.json (the trace of every case would be large).
    let kept = plan.keep_dir.join(format!("{rate_hz}hz-{wait}-block{index}.summary.json"));
    let _ = std::fs::write(&kept, &text);
    let summary: StackSummary = serde_json::from_str(&text)
        .map_err(|e| format!("{}: not the expected summary: {e}", summary_path.display()))?;
    let need = |p: &Option<WirePercentiles>, key: &str| -> Result<Percentiles, String> {
        p.as_ref()
            .ok_or_else(|| format!("{}: no `{key}` (was the run in real-time mode?)", summary_path.display()))?
            .to_ns(key)
    };
    case.ticks = summary.ticks;
    case.roundtrip_ns = Some(need(&summary.latency_ns, "latency_ns")?);
    case.lateness_ns = Some(need(&summary.tick_jitter_ns, "tick_jitter_ns")?);
    case.compute_ns = Some(need(&summary.compute_ns, "compute_ns")?);
    case.set_misses(summary.deadline_misses);
    case.rt = summary.rt;
    case.supervisor_cpu_s = summary.supervisor_cpu_s.filter(|c| c.is_finite());
    case.supervisor_cpu_per_s = case.supervisor_cpu_s.map(|c| c / (case.ticks.max(1) as f64 / f64::from(rate_hz)));
    let mut notes = Vec::new();
    if let Some(c) = &plan.controller_cmd {
        notes.push(format!("controller: `{c}` (in place of controller-proc)"));
    }
    if let Some(reason) = summary.safety_stop {
        notes.push(format!("the run ended in a safety stop: {reason}"));
    } else if !status.success() {
        notes.push(format!("`supervisor run` exited with {status}: {}", tail()));
    }
    if let Some(d) = summary.deadline_ns.filter(|&d| d != deadline_ns) {
        notes.push(format!(
            "the plant used a deadline of {d} ns, not the {deadline_ns} ns the timer floor is judged by"
        ));
        case.deadline_ns = Some(d);
    }
    if dropped > 0 {
        notes.push(format!("{dropped} scheduled law switch(es) past the end of the {secs} s run left out"));
    }
    if !notes.is_empty() {
        case.note = Some(notes.join("; "));
    }
    read_trace(&out.join("trace.csv"), plan.dof, rate_hz, index)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_derived_scenario_is_valid_at_the_bench_rate() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
        let text = std::fs::read_to_string(root.join("scenarios/default.toml")).unwrap();
        let table: toml::Table = text.parse().unwrap();
        let (derived, dropped) = derived_scenario(&table, 5000, 1.0, 195_000).unwrap();
        assert_eq!(dropped, 1, "the switch at t = 4 s is past a 1 s run");
        let s = tsm_model::scenario::Scenario::parse(&derived, Path::new("derived.toml"), &[]).unwrap();
        assert_eq!(s.tick_count(), 5000);
        assert_eq!(s.realtime.deadline_us, Some(195.0));
        let (_, dropped) = derived_scenario(&table, 1000, 5.0, 995_000).unwrap();
        assert_eq!(dropped, 0);
    }
}
