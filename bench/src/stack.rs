//! The stack case: the real plant ⇄ controller loop, run through the public CLI
//! (`<exe> run ... --mode realtime`) as a subprocess, read back from its `summary.json` and
//! the timing columns of its `trace.csv`.
//!
//! The bench does not reimplement the stack. It only writes a derived copy of the scenario so
//! that the run is valid and comparable at every rate: `dt = 1/rate`, the bench's duration,
//! the deadline the timer floor is judged by (`[realtime] deadline_us`), no enforcement of
//! consecutive misses (`[safety] max_consecutive_misses = 0`: the bench counts them), and no
//! scheduled law switch at or past the end of the (shorter) run.

use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::time::Duration;

use hdrhistogram::Histogram;
use serde::Deserialize;
use tsm_model::trace::{Columns, RowError};
use tsm_runtime::rt::{now_ns, WaitKind};
use tsm_runtime::stats::{new_histogram, Percentiles};

use crate::pingpong::unique_name;
use crate::report::{Case, CaseKind};
use crate::stalls::{StallEvent, StallWatch};
use crate::timing::{period_ns, ticks_at, Amount};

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
    /// Run the stack with `--foxglove` on a free loopback port and a viewer connected
    /// ([`crate::viewer`]).
    pub foxglove: bool,
}

/// Why this build cannot run the stack case.
#[derive(Debug, thiserror::Error)]
pub enum ProbeError {
    /// `<exe> run --help` could not be started.
    #[error("cannot start `{} run --help`: {source}", exe.display())]
    Start {
        /// This executable.
        exe: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// `<exe> run --help` failed.
    #[error("`supervisor run` is not available in this build ({status}: {first}); the stack case needs it")]
    NoRun {
        /// How it exited.
        status: ExitStatus,
        /// The first line of its stderr.
        first: String,
    },
}

/// Checks that this build has the `run` subcommand (`<exe> run --help` succeeds).
pub fn probe(exe: &Path) -> Result<(), ProbeError> {
    let out = Command::new(exe)
        .args(["run", "--help"])
        .stdin(Stdio::null())
        .output()
        .map_err(|source| ProbeError::Start { exe: exe.to_path_buf(), source })?;
    if out.status.success() {
        return Ok(());
    }
    let err = String::from_utf8_lossy(&out.stderr);
    let first = err.lines().find(|l| !l.trim().is_empty()).unwrap_or("").trim().to_string();
    Err(ProbeError::NoRun { status: out.status, first })
}

/// What stopped one block of the stack.
#[derive(Debug, thiserror::Error)]
pub enum StackError {
    /// A directory could not be created.
    #[error("cannot create {}: {source}", path.display())]
    CreateDir {
        /// The directory.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A table the derived scenario sets a key in is something else in the scenario.
    #[error("scenario: `{0}` is not a table")]
    NotATable(&'static str),
    /// The derived scenario could not be serialized.
    #[error("cannot write the derived scenario: {0}")]
    Derive(toml::ser::Error),
    /// A file could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A log file could not be created.
    #[error("cannot create a log in {}: {source}", dir.display())]
    Log {
        /// The block's temporary directory.
        dir: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// `supervisor run` could not be started.
    #[error("cannot start `{shown}`: {source}")]
    Start {
        /// The command line.
        shown: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// No free loopback port for `--foxglove`, or the viewer's thread could not start.
    #[error("--foxglove: cannot set up the viewer: {0}")]
    ViewerSetup(std::io::Error),
    /// The viewer could not watch the run.
    #[error(transparent)]
    Viewer(#[from] crate::viewer::ViewerError),
    /// The `--controller-cmd` controller could not be started.
    #[error("cannot start the controller `{line}`: {source}")]
    Controller {
        /// Its command line.
        line: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The run did not finish within a minute past its duration, and was killed.
    #[error("`{shown}` did not finish within {secs:.0} s (killed)")]
    Timeout {
        /// The command line.
        shown: String,
        /// The limit, s.
        secs: f64,
    },
    /// Waiting for the run failed.
    #[error("cannot wait for the stack: {0}")]
    Wait(std::io::Error),
    /// The run failed without writing a summary.
    #[error("`{shown}` failed ({status}): {tail}")]
    Failed {
        /// The command line.
        shown: String,
        /// How it exited.
        status: ExitStatus,
        /// The last lines of its stderr.
        tail: String,
    },
    /// The run succeeded but its summary.json cannot be read.
    #[error("`{shown}` wrote no {}: {source}", path.display())]
    NoSummary {
        /// The command line.
        shown: String,
        /// summary.json.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// summary.json is not what `supervisor run` writes.
    #[error("{}: not the expected summary: {source}", path.display())]
    Summary {
        /// summary.json.
        path: PathBuf,
        /// The parser's error.
        source: serde_json::Error,
    },
    /// summary.json has no real-time percentiles.
    #[error("{}: no `{key}` (was the run in real-time mode?)", path.display())]
    Missing {
        /// summary.json.
        path: PathBuf,
        /// The key.
        key: &'static str,
    },
    /// A percentile of summary.json is negative or not finite.
    #[error("summary.json: `{key}` has a value that is not a finite ns count: {values:?}")]
    NotFinite {
        /// The key.
        key: &'static str,
        /// Its six values.
        values: [f64; 6],
    },
    /// trace.csv could not be read.
    #[error(transparent)]
    Trace(#[from] TraceError),
}

/// Why a stack run's trace.csv could not be read.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Read {
        /// trace.csv.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A row is not a `supervisor run` row of the arm.
    #[error("{} line {line}: {source}", path.display())]
    Row {
        /// trace.csv.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with it.
        source: RowError,
    },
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
    fn to_ns(&self, key: &'static str) -> Result<Percentiles, StackError> {
        let values = [self.p50, self.p90, self.p99, self.p999, self.p9999, self.max];
        if values.iter().any(|v| !v.is_finite() || *v < 0.0) {
            return Err(StackError::NotFinite { key, values });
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
    /// The part of it while the loop ran, s.
    #[serde(default)]
    supervisor_cpu_running_s: Option<f64>,
    /// `--foxglove`: what the live server served.
    #[serde(default)]
    foxglove: Option<FoxgloveSummary>,
}

/// The keys of summary.json's `foxglove` that the bench reads.
#[derive(Debug, Deserialize)]
struct FoxgloveSummary {
    served: u64,
    dropped: u64,
    #[serde(default)]
    client_frames: u64,
    #[serde(default)]
    backlog_full_reports: u64,
}

fn seconds(amount: Amount, rate_hz: u32) -> f64 {
    match amount {
        Amount::Duration(s) => s,
        Amount::Ticks(n) => n as f64 / f64::from(rate_hz),
    }
}

/// The derived scenario for one case; returns its text and how many switches were dropped.
fn derived_scenario(
    table: &toml::Table,
    rate_hz: u32,
    secs: f64,
    deadline_ns: u64,
) -> Result<(String, usize), StackError> {
    let mut t = table.clone();
    let dt = 1.0 / f64::from(rate_hz);
    let ticks = ticks_at(Amount::Duration(secs), rate_hz);
    t.insert("dt".into(), toml::Value::Float(dt));
    t.remove("ticks");
    t.insert("duration".into(), toml::Value::Float(secs));
    let rt = t.entry("realtime").or_insert_with(|| toml::Value::Table(toml::Table::new()));
    let toml::Value::Table(rt) = rt else { return Err(StackError::NotATable("realtime")) };
    rt.insert("deadline_us".into(), toml::Value::Float(deadline_ns as f64 / 1e3));
    // The bench counts misses; it must not end the run when they pile up.
    let safety = t.entry("safety").or_insert_with(|| toml::Value::Table(toml::Table::new()));
    let toml::Value::Table(safety) = safety else { return Err(StackError::NotATable("safety")) };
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
    toml::to_string(&t).map(|s| (s, dropped)).map_err(StackError::Derive)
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

/// One block of the stack: its summary.json as a case, and its trace.csv's figures.
pub struct StackBlock {
    /// The case, from summary.json.
    pub case: Case,
    /// The per-tick figures, from trace.csv.
    pub trace: TraceStats,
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
) -> Result<StackBlock, StackError> {
    let mut case = Case::new(CaseKind::Stack, Some(rate_hz), wait);
    case.deadline_ns = Some(deadline_ns);
    let name = unique_name();
    let tmp = std::env::temp_dir().join(format!("tsm-rt-{name}"));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|source| StackError::CreateDir { path: tmp.clone(), source })?;
    let block = Block { rate_hz, wait, amount, deadline_ns, index };
    let result = run_in(plan, &block, &mut case, &name, &tmp);
    let _ = std::fs::remove_dir_all(&tmp);
    Ok(StackBlock { case, trace: result? })
}

/// What one stack block runs.
struct Block {
    rate_hz: u32,
    wait: WaitKind,
    amount: Amount,
    deadline_ns: u64,
    index: u32,
}

/// Reads trace.csv of a `supervisor run` at `rate_hz` of an arm of `dof` joints: the timing
/// columns of every row ([`tsm_model::trace::run_timing`]).
fn read_trace(path: &Path, dof: usize, rate_hz: u32, index: u32) -> Result<TraceStats, TraceError> {
    let text = std::fs::read_to_string(path).map_err(|source| TraceError::Read { path: path.to_path_buf(), source })?;
    let dt = 1.0 / f64::from(rate_hz);
    let cols = Columns { dof, run: true, link: false };
    let mut stats = TraceStats {
        roundtrip: new_histogram(),
        lateness: new_histogram(),
        compute: new_histogram(),
        stalls: Vec::new(),
        stalls_dropped: 0,
    };
    let mut watch = StallWatch::new(period_ns(rate_hz), index);
    for (i, line) in text.lines().enumerate().skip(1) {
        let x = tsm_model::trace::run_timing(line, cols, dt).map_err(|source| TraceError::Row {
            path: path.to_path_buf(),
            line: i + 1,
            source,
        })?;
        stats.lateness.saturating_record(x.lateness_ns);
        watch.observe(x.tick, x.lateness_ns);
        if x.roundtrip_ns > 0 {
            stats.roundtrip.saturating_record(x.roundtrip_ns);
            stats.compute.saturating_record(x.compute_ns.max(1));
        }
    }
    (stats.stalls, stats.stalls_dropped) = watch.finish();
    Ok(stats)
}

fn run_in(plan: &StackPlan, block: &Block, case: &mut Case, name: &str, tmp: &Path) -> Result<TraceStats, StackError> {
    let Block { rate_hz, wait, amount, deadline_ns, index } = *block;
    let secs = seconds(amount, rate_hz);
    let (text, dropped) = derived_scenario(&plan.table, rate_hz, secs, deadline_ns)?;
    // Kept beside bench.json, so that the command in an error can be run again by hand.
    std::fs::create_dir_all(&plan.keep_dir)
        .map_err(|source| StackError::CreateDir { path: plan.keep_dir.clone(), source })?;
    let scenario = plan.keep_dir.join(format!("{rate_hz}hz-{wait}.scenario.toml"));
    std::fs::write(&scenario, text).map_err(|source| StackError::Write { path: scenario.clone(), source })?;
    let out = tmp.join("out");
    let log = |n: &str| {
        std::fs::File::create(tmp.join(n)).map_err(|source| StackError::Log { dir: tmp.to_path_buf(), source })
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
    // Watched: the server on a loopback port free a moment ago.
    let foxglove = if plan.foxglove {
        let port =
            std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).map_err(StackError::ViewerSetup)?;
        cmd.args(["--foxglove", &port.to_string()]);
        Some(port)
    } else {
        None
    };
    let shown = format!(
        "{} run --scenario {} --mode realtime --rate {rate_hz} --duration {secs} --wait {wait} --name {name} --out {} --no-figures{}",
        plan.exe.display(),
        scenario.display(),
        out.display(),
        foxglove.map_or(String::new(), |a| format!(" --foxglove {a}"))
    );
    let mut child = match cmd.spawn() {
        Ok(c) => c,
        Err(source) => return Err(StackError::Start { shown, source }),
    };
    let viewer = match foxglove.map(crate::viewer::Viewer::start).transpose() {
        Ok(v) => v,
        Err(e) => {
            let _ = child.kill();
            let _ = child.wait();
            return Err(StackError::ViewerSetup(e));
        }
    };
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
                Err(source) => {
                    let _ = child.kill();
                    let _ = child.wait();
                    return Err(StackError::Controller { line, source });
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
                return Err(StackError::Timeout { shown, secs: secs + 60.0 });
            }
            Err(e) => return Err(StackError::Wait(e)),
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
    let watched = viewer.map(crate::viewer::Viewer::finish).transpose()?;
    let stderr = std::fs::read_to_string(tmp.join("stderr.log")).unwrap_or_default();
    let tail = || {
        let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
        lines[lines.len().saturating_sub(4)..].join(" | ")
    };
    let summary_path = out.join("summary.json");
    let text = match std::fs::read_to_string(&summary_path) {
        Ok(t) => t,
        Err(_) if !status.success() => return Err(StackError::Failed { shown, status, tail: tail() }),
        Err(source) => return Err(StackError::NoSummary { shown, path: summary_path, source }),
    };
    // Keep the summary beside bench.json (the trace of every case would be large).
    let kept = plan.keep_dir.join(format!("{rate_hz}hz-{wait}-block{index}.summary.json"));
    let _ = std::fs::write(&kept, &text);
    let summary: StackSummary =
        serde_json::from_str(&text).map_err(|source| StackError::Summary { path: summary_path.clone(), source })?;
    let need = |p: &Option<WirePercentiles>, key: &'static str| -> Result<Percentiles, StackError> {
        p.as_ref().ok_or_else(|| StackError::Missing { path: summary_path.clone(), key })?.to_ns(key)
    };
    case.ticks = summary.ticks;
    case.roundtrip_ns = Some(need(&summary.latency_ns, "latency_ns")?);
    case.lateness_ns = Some(need(&summary.tick_jitter_ns, "tick_jitter_ns")?);
    case.compute_ns = Some(need(&summary.compute_ns, "compute_ns")?);
    case.set_misses(summary.deadline_misses);
    case.rt = summary.rt;
    case.supervisor_cpu_s = summary.supervisor_cpu_s.filter(|c| c.is_finite());
    case.supervisor_cpu_running_s = summary.supervisor_cpu_running_s.filter(|c| c.is_finite());
    case.supervisor_cpu_per_s =
        case.supervisor_cpu_running_s.map(|c| c / (case.ticks.max(1) as f64 / f64::from(rate_hz)));
    let mut notes = Vec::new();
    if let Some(mut v) = watched {
        if let Some(f) = &summary.foxglove {
            (v.served, v.dropped, v.client_frames, v.backlog_full_reports) =
                (f.served, f.dropped, f.client_frames, f.backlog_full_reports);
        }
        notes.push("watched: `--foxglove` with a viewer subscribed to every channel".to_string());
        case.viewer = Some(v);
    }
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
    Ok(read_trace(&out.join("trace.csv"), plan.dof, rate_hz, index)?)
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
