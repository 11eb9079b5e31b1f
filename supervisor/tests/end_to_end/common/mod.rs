//! Helpers for the supervisor's end-to-end tests (`use crate::common;` in each module): run the built binaries, read
//! their outputs.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Who runs beside whom. All the supervisor's end-to-end tests are one test binary (one
/// thin-LTO link instead of thirteen), so the harness may run any two of them at once. Every
/// test takes one of these two guards first:
/// - [`serial`] (exclusive): tests whose timing another stack's spinning children would
///   disturb on two cores, or that compare /dev/shm listings, run with no other test at all;
/// - [`shared`]: every other test; these run beside each other, as the harness schedules them.
///
/// The lock prefers a waiting `serial` test over new `shared` ones (std's RwLock on Linux), so
/// the exclusive tests are not starved.
static STACKS: std::sync::RwLock<()> = std::sync::RwLock::new(());

/// The calling test runs alone (see [`STACKS`]).
pub fn serial() -> std::sync::RwLockWriteGuard<'static, ()> {
    STACKS.write().unwrap_or_else(|e| e.into_inner())
}

/// The calling test may run beside other `shared` tests, never beside a `serial` one.
pub fn shared() -> std::sync::RwLockReadGuard<'static, ()> {
    STACKS.read().unwrap_or_else(|e| e.into_inner())
}

/// The supervisor binary under test (plant-proc and controller-proc sit beside it).
pub fn supervisor() -> Command {
    Command::new(env!("CARGO_BIN_EXE_supervisor"))
}

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

/// A fresh, empty scratch directory for one test.
pub fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tsm-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A stack name unique to this test process.
pub fn stack_name(tag: &str) -> String {
    format!("t{}-{tag}", std::process::id())
}

/// Panics with the output of a failed command.
pub fn check(o: &Output, what: &str) {
    assert!(
        o.status.success(),
        "{what} failed ({}):\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// `supervisor simulate` of a scenario into `out` (extra `--set`s allowed).
pub fn simulate(scenario: &Path, out: &Path, set: &[&str]) {
    let mut c = supervisor();
    c.args(["simulate", "--no-figures", "--scenario"]).arg(scenario).arg("--out").arg(out);
    for s in set {
        c.args(["--set", s]);
    }
    check(&c.output().unwrap(), "simulate");
}

/// The first ten columns of trace.csv, as text lines.
pub fn first_ten_columns(dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
    text.lines().map(|l| l.split(',').take(10).collect::<Vec<_>>().join(",")).collect()
}

/// The rows of trace.csv as (header, rows of fields).
pub fn trace(dir: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    (header, lines.map(|l| l.split(',').map(String::from).collect()).collect())
}

/// summary.json.
pub fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// The keys of a percentile object (summary.json's `*_ns`, bench.json's cases), in order.
pub const PERCENTILES: [&str; 6] = ["p50", "p90", "p99", "p999", "p9999", "max"];

/// `v[key]` is a percentile object: six ns counts, in order (`label` says whose).
pub fn check_percentiles(v: &serde_json::Value, key: &str, label: &str) {
    let p = &v[key];
    assert!(p.is_object(), "{label}: `{key}` missing: {v}");
    let vals: Vec<u64> = PERCENTILES
        .iter()
        .map(|k| p[k].as_u64().unwrap_or_else(|| panic!("{label}: {key}.{k} is not an ns count: {p}")))
        .collect();
    assert!(vals.windows(2).all(|w| w[0] <= w[1]), "{label}: {key} percentiles out of order: {p}");
}

/// A scenario of the repository (`base`, from the workspace root) with extra TOML appended
/// (faults, safety settings), written into `dir`.
pub fn scenario_with(dir: &Path, base: &str, extra: &str) -> PathBuf {
    let text = std::fs::read_to_string(root().join(base)).unwrap();
    let path = dir.join("scenario-in.toml");
    std::fs::write(&path, format!("{text}\n{extra}\n")).unwrap();
    path
}

/// Services of stack `name` that iceoryx2 still lists, as `service NAME`.
pub fn leftover_services(name: &str) -> Vec<String> {
    use iceoryx2::prelude::*;
    let prefix = format!("tsm-rt/{name}/");
    let mut out = Vec::new();
    let _ = tsm_wire::stack::Ipc::list(&tsm_wire::stack::iox_config(), |d| {
        let n = d.static_details.name().to_string();
        if n.starts_with(&prefix) {
            out.push(format!("service {n}"));
        }
        CallbackProgression::Continue
    });
    out
}

/// `bin` (plant-proc or controller-proc, beside the supervisor binary) started on its own as
/// stack `name` on scenarios/default.toml, with a 2 s start timeout; its output (stderr piped).
pub fn start_alone(bin: &str, name: &str) -> Output {
    Command::new(PathBuf::from(env!("CARGO_BIN_EXE_supervisor")).with_file_name(bin))
        .args(["--name", name, "--start-timeout", "2", "--scenario"])
        .arg(root().join("scenarios/default.toml"))
        .stderr(std::process::Stdio::piped())
        .output()
        .unwrap()
}

/// A real-time run is judged on what the software did, not on what the VM's host took: a
/// try that the machine spoiled is run again. `tries` runs `attempt` (given the try's number,
/// from 1) until one returns no reason, or until the last try, which is judged whatever it
/// met; each spoiled try's reason is printed. Every try gets the machine's steal time over it
/// (/proc/stat), and a try during which more than [`SPOILING_STEAL_PCT`] of the CPU time was
/// stolen is spoiled whatever `attempt` says.
pub fn tries<T>(tries: u32, mut attempt: impl FnMut(u32) -> (T, Option<String>)) -> T {
    use tsm_runtime::machine::CpuTimes;
    let mut n = 1;
    loop {
        let before = CpuTimes::now();
        let (t, reason) = attempt(n);
        let steal = before.zip(CpuTimes::now()).and_then(|(a, b)| a.steal_pct_until(&b));
        let reason = match steal {
            Some(pct) if pct > SPOILING_STEAL_PCT => Some(format!("{pct:.1} % of the CPU time was stolen")),
            _ => reason,
        };
        match reason {
            Some(why) if n < tries => {
                eprintln!("try {n} of {tries}: the machine spoiled it ({why}); run again");
                n += 1;
            }
            Some(why) => {
                eprintln!("try {n} of {tries}, the last: judged although the machine spoiled it ({why})");
                return t;
            }
            None => return t,
        }
    }
}

/// A plant stall longer than this many ticks at once is the machine holding the plant off its
/// core, and spoils a real-time try (see [`tries`]; seen here: 22 ms at t = 2.01 s).
pub const MACHINE_STALL_TICKS: u64 = 5;

/// The stall events of a run's summary.json longer than [`MACHINE_STALL_TICKS`].
pub fn machine_stalls(summary: &serde_json::Value) -> Vec<serde_json::Value> {
    summary["stalls"]
        .as_array()
        .map(|v| v.iter().filter(|e| e["ticks_skipped"].as_u64().unwrap_or(0) > MACHINE_STALL_TICKS).cloned().collect())
        .unwrap_or_default()
}

/// Steal time over a try above which the try is run again, % (see [`tries`]). Measured on
/// the 2-vCPU VM: 0–6 % on a quiet host; the real-time tests failed on timing at 20–24 %.
pub const SPOILING_STEAL_PCT: f64 = 10.0;
