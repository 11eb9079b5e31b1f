//! Helpers for the supervisor's end-to-end tests (`use crate::common;` in each module): run the
//! built binaries ([`Run`] for `supervisor run`), wait on a running stack's typed status
//! ([`wait_until`]) or on a file or process ([`poll`]), and read their outputs.
#![allow(dead_code)]

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

pub use supervisor::client::{ProcessHealth, StackState, StatsReport, StatusReport};
pub use tsm_core::LawId;
pub use tsm_model::outcome::{EpisodeKind, Fault, RunEnd};
pub use tsm_model::scenario::RunMode;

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
    let text = std::fs::read_to_string(dir.join("summary.json")).unwrap();
    // Every summary a test reads is also read as the typed struct: a key that drifts from it fails.
    typed_summary_of(&text, dir);
    serde_json::from_str(&text).unwrap()
}

/// `dir/summary.json` as the typed [`Summary`](supervisor::output::summary::Summary).
pub fn typed_summary(dir: &Path) -> supervisor::output::summary::Summary {
    typed_summary_of(&std::fs::read_to_string(dir.join("summary.json")).unwrap(), dir)
}

fn typed_summary_of(text: &str, dir: &Path) -> supervisor::output::summary::Summary {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("{}/summary.json as the typed Summary: {e}", dir.display()))
}

/// `dir/sweep.json` as the typed [`SweepReport`](supervisor::sweep::report::SweepReport).
pub fn sweep_report(dir: &Path) -> supervisor::sweep::report::SweepReport {
    let text = std::fs::read_to_string(dir.join("sweep.json")).unwrap();
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}/sweep.json as the typed SweepReport: {e}", dir.display()))
}

/// `o` exited 2 (bad usage or input) with exactly `message` on stderr, its one line.
pub fn refused_with(o: &Output, message: &str) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.trim_end(), message);
}

/// [`refused_with`] where one part of the message may vary, written `…` in `pattern`: stderr
/// is then one line that starts with what precedes it and ends with what follows it.
pub fn refused_like(o: &Output, pattern: &str) {
    let Some((head, tail)) = pattern.split_once('…') else { return refused_with(o, pattern) };
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    let said = err.trim_end();
    assert!(said.lines().count() == 1 && said.starts_with(head) && said.ends_with(tail), "`{said}` is not `{pattern}`");
}

/// What a verb aimed at no stack named `name` says (exit 2).
pub fn no_stack_message(name: &str) -> String {
    format!("error: {}", tsm_wire::stack::StackError::NoSuchStack(name.to_string()))
}

/// The faults of kind `kind` in `s`.
pub fn faults_of_kind(
    s: &supervisor::output::summary::Summary,
    kind: EpisodeKind,
) -> Vec<&supervisor::run::faults::FaultReport> {
    s.faults.iter().filter(|f| f.kind == kind).collect()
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

/// `supervisor run` as a test starts it: `Run::new(scenario, out, name)` with the run's flags
/// added by the methods below, then [`Run::spawn`], [`Run::output`] or [`Run::status`]. It
/// always passes `--quiet`, and `--no-figures` unless [`Run::figures`] is called. A relative
/// scenario path is taken from the workspace root.
pub struct Run {
    scenario: PathBuf,
    out: PathBuf,
    name: String,
    mode: Option<&'static str>,
    wait: Option<String>,
    rate: Option<String>,
    duration: Option<String>,
    sets: Vec<String>,
    args: Vec<OsString>,
    figures: bool,
    stdout: Option<Stdio>,
    stderr: Option<Stdio>,
}

impl Run {
    /// A run of `scenario` (from the workspace root unless absolute) into `out` under stack
    /// NAME `name`.
    pub fn new(scenario: impl AsRef<Path>, out: impl AsRef<Path>, name: &str) -> Self {
        Self {
            scenario: root().join(scenario),
            out: out.as_ref().to_path_buf(),
            name: name.to_string(),
            mode: None,
            wait: None,
            rate: None,
            duration: None,
            sets: Vec::new(),
            args: Vec::new(),
            figures: false,
            stdout: None,
            stderr: None,
        }
    }

    /// The stack's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// `--mode lockstep`.
    pub fn lockstep(mut self) -> Self {
        self.mode = Some("lockstep");
        self
    }

    /// `--mode realtime`.
    pub fn realtime(mut self) -> Self {
        self.mode = Some("realtime");
        self
    }

    /// `--wait KIND` (spin, sleep or hybrid).
    pub fn wait(mut self, kind: &str) -> Self {
        self.wait = Some(kind.to_string());
        self
    }

    /// `--rate HZ`.
    pub fn rate(mut self, hz: u32) -> Self {
        self.rate = Some(hz.to_string());
        self
    }

    /// `--duration S`.
    pub fn duration(mut self, seconds: f64) -> Self {
        self.duration = Some(seconds.to_string());
        self
    }

    /// `--set KEY=VALUE`.
    pub fn set(mut self, key_value: &str) -> Self {
        self.sets.push(key_value.to_string());
        self
    }

    /// `--set KEY=VALUE` for each.
    pub fn sets(mut self, key_values: &[&str]) -> Self {
        self.sets.extend(key_values.iter().map(|s| s.to_string()));
        self
    }

    /// `--set safety.max_consecutive_misses=0`: misses are counted, never enforced (for tests
    /// that look at misses, not at the N-miss policy, so that a stall of the machine cannot end
    /// the run).
    pub fn without_miss_policy(self) -> Self {
        self.set("safety.max_consecutive_misses=0")
    }

    /// `--record FILE`.
    pub fn record(self, file: impl AsRef<Path>) -> Self {
        self.arg("--record").arg(file.as_ref())
    }

    /// Draw figures/ (no `--no-figures`).
    pub fn figures(mut self) -> Self {
        self.figures = true;
        self
    }

    /// Any other argument of `supervisor run`.
    pub fn arg(mut self, a: impl Into<OsString>) -> Self {
        self.args.push(a.into());
        self
    }

    /// Other arguments of `supervisor run`.
    pub fn args<A: Into<OsString>>(mut self, args: impl IntoIterator<Item = A>) -> Self {
        self.args.extend(args.into_iter().map(Into::into));
        self
    }

    /// The supervisor's stdout goes to `file` (created). A file, not a pipe, for a run that
    /// goes on while the test does other things: the children inherit it, and nothing would
    /// read a pipe meanwhile.
    pub fn stdout_to(mut self, file: impl AsRef<Path>) -> Self {
        self.stdout = Some(create_file(file.as_ref()).into());
        self
    }

    /// The supervisor's stderr goes to `file` (created); see [`Run::stdout_to`].
    pub fn stderr_to(mut self, file: impl AsRef<Path>) -> Self {
        self.stderr = Some(create_file(file.as_ref()).into());
        self
    }

    /// The supervisor's stdout and stderr go nowhere: for a run whose end the test takes from
    /// the supervisor's exit alone, while its children (which inherit them) may live on.
    pub fn stdio_null(mut self) -> Self {
        self.stdout = Some(Stdio::null());
        self.stderr = Some(Stdio::null());
        self
    }

    /// The command line, stdio not set.
    pub fn command(&self) -> Command {
        let mut c = supervisor();
        c.arg("run").arg("--quiet").arg("--name").arg(&self.name);
        if !self.figures {
            c.arg("--no-figures");
        }
        if let Some(m) = self.mode {
            c.args(["--mode", m]);
        }
        if let Some(w) = &self.wait {
            c.args(["--wait", w]);
        }
        if let Some(r) = &self.rate {
            c.args(["--rate", r]);
        }
        if let Some(d) = &self.duration {
            c.args(["--duration", d]);
        }
        for s in &self.sets {
            c.args(["--set", s]);
        }
        c.arg("--scenario").arg(&self.scenario).arg("--out").arg(&self.out).args(&self.args);
        c
    }

    fn command_with_stdio(&mut self, default: fn() -> Stdio) -> Command {
        let mut c = self.command();
        c.stdout(self.stdout.take().unwrap_or_else(default));
        c.stderr(self.stderr.take().unwrap_or_else(default));
        c
    }

    /// Starts the run; stdout and stderr are piped unless sent elsewhere.
    pub fn spawn(mut self) -> Child {
        self.command_with_stdio(Stdio::piped).spawn().expect("supervisor run starts")
    }

    /// Runs it to its end; stdout and stderr are captured unless sent elsewhere.
    pub fn output(mut self) -> Output {
        self.command_with_stdio(Stdio::piped).output().expect("supervisor run starts")
    }

    /// Runs it to its end and gives its exit status only; stdout and stderr are inherited
    /// unless sent elsewhere.
    pub fn status(mut self) -> ExitStatus {
        self.command_with_stdio(Stdio::inherit).status().expect("supervisor run starts")
    }
}

fn create_file(path: &Path) -> std::fs::File {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).unwrap();
    }
    std::fs::File::create(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// How long [`wait_until`] and the waits built on [`poll`] wait by default before they fail: far
/// beyond any start-up here (a debug build beside other stacks starts in a few seconds).
pub const WAIT_DEADLINE: Duration = Duration::from_secs(30);

/// How often [`poll`] looks again: the poll interval inside a wait loop, not a wait of its own.
pub const POLL_INTERVAL: Duration = Duration::from_millis(10);

/// Calls `check` every [`POLL_INTERVAL`] until it returns `Some`, and returns that; panics
/// naming `what` after `deadline`.
pub fn poll<T>(what: &str, deadline: Duration, mut check: impl FnMut() -> Option<T>) -> T {
    let start = Instant::now();
    loop {
        if let Some(t) = check() {
            return t;
        }
        assert!(start.elapsed() < deadline, "timed out after {deadline:?} waiting for {what}");
        std::thread::sleep(POLL_INTERVAL);
    }
}

/// Why [`status`] has no report.
#[derive(Debug)]
pub enum NoStatus {
    /// `supervisor status` failed (no such stack, or no answer): its exit code and stderr.
    Failed(Option<i32>, String),
    /// Its JSON did not parse as a [`StatusReport`].
    Unreadable(String, String),
}

/// `supervisor status --name NAME --json`, deserialized.
pub fn status(name: &str) -> Result<StatusReport, NoStatus> {
    let o = supervisor().args(["status", "--name", name, "--json"]).output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    if !o.status.success() {
        return Err(NoStatus::Failed(o.status.code(), String::from_utf8_lossy(&o.stderr).into_owned()));
    }
    serde_json::from_str(&out).map_err(|e| NoStatus::Unreadable(e.to_string(), out))
}

/// `supervisor stats --name NAME --json`, deserialized; panics if the stack does not answer.
pub fn stats(name: &str) -> StatsReport {
    let o = supervisor().args(["stats", "--name", name, "--json"]).output().unwrap();
    check(&o, "stats --json");
    serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("stats --json: {e}: {}", String::from_utf8_lossy(&o.stdout)))
}

/// Polls `supervisor status --name NAME --json` until its typed status satisfies `cond`, and
/// returns that status; panics after [`WAIT_DEADLINE`] naming `what` was awaited and the last
/// status (or failure) seen. A stack that does not exist yet is waited for.
pub fn wait_until(name: &str, what: &str, cond: impl Fn(&StatusReport) -> bool) -> StatusReport {
    wait_until_within(name, what, WAIT_DEADLINE, cond)
}

/// [`wait_until`] with its own deadline.
pub fn wait_until_within(
    name: &str,
    what: &str,
    deadline: Duration,
    cond: impl Fn(&StatusReport) -> bool,
) -> StatusReport {
    let start = Instant::now();
    loop {
        let last = status(name);
        if let Ok(s) = &last {
            if cond(s) {
                return s.clone();
            }
        }
        assert!(start.elapsed() < deadline, "stack `{name}`: not {what} after {deadline:?}; last status: {last:?}");
        std::thread::sleep(POLL_INTERVAL);
    }
}

/// Waits until stack `name` runs (its children are ready and START was sent).
pub fn wait_until_running(name: &str) -> StatusReport {
    wait_until(name, "running", |s| s.state == StackState::Running)
}

/// Waits until stack `name` runs and its supervisor has drained tick `k` or a later one.
pub fn wait_until_tick(name: &str, k: u64) -> StatusReport {
    wait_until(name, &format!("running past tick {k}"), |s| s.state == StackState::Running && s.tick >= k)
}

/// The pids of the plant-proc and controller-proc of stack `name`.
pub fn pids_of_stack(name: &str) -> Vec<i32> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() else { continue };
        if let Ok(cmd) = std::fs::read(e.path().join("cmdline")) {
            let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
            if cmd.contains(&format!("--name {name} "))
                && (cmd.contains("plant-proc") || cmd.contains("controller-proc"))
            {
                out.push(pid);
            }
        }
    }
    out
}

/// Waits until no process of stack `name` is left; returns how long after `since` that was.
/// Panics after `limit` (from `since`), naming the processes left.
pub fn children_gone(name: &str, since: Instant, limit: Duration) -> Duration {
    loop {
        let left = pids_of_stack(name);
        if left.is_empty() {
            return since.elapsed();
        }
        assert!(since.elapsed() < limit, "children of `{name}` still alive after {limit:?}: {left:?}");
        std::thread::sleep(POLL_INTERVAL);
    }
}

/// The thesis two-link arm by hand: the points its links join at (q1, q2), base first, in the
/// x–z plane (z up, q1 from the x axis, q2 relative to link 1), link lengths `r`.
pub fn planar_arm_points(r: [f64; 2], q: [f64; 2]) -> Vec<[f64; 3]> {
    let elbow = [r[0] * q[0].cos(), 0.0, r[0] * q[0].sin()];
    let tip = [elbow[0] + r[1] * (q[0] + q[1]).cos(), 0.0, elbow[2] + r[1] * (q[0] + q[1]).sin()];
    vec![[0.0; 3], elbow, tip]
}

/// One entity of a scene as supervisor/tests/py/scene_pb.py decodes it (`points`, `spheres`,
/// `color`, `frame_id`): its line and its spheres go through `want`, within `tol` m.
pub fn assert_entity_points(entity: &serde_json::Value, want: &[[f64; 3]], tol: f64, what: &str) {
    assert_eq!(entity["frame_id"], "world", "{what}");
    assert_eq!(entity["line_type"], 0, "{what}: a line strip");
    for key in ["points", "spheres"] {
        let got: Vec<Vec<f64>> = entity[key]
            .as_array()
            .unwrap_or_else(|| panic!("{what}: no {key}: {entity}"))
            .iter()
            .map(|p| p.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect())
            .collect();
        assert_eq!(got.len(), want.len(), "{what}: {key} {got:?}");
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            for c in 0..3 {
                assert!((g[c] - w[c]).abs() <= tol, "{what}: {key}[{i}] = {g:?}, forward kinematics {w:?}");
            }
        }
    }
}

/// The link lengths of a run's resolved scenario (`DIR/scenario.toml`, `[plant] lengths`).
pub fn plant_lengths(dir: &Path) -> [f64; 2] {
    let text = std::fs::read_to_string(dir.join("scenario.toml")).unwrap();
    let t: toml::Table = text.parse().unwrap();
    let l = t["plant"]["lengths"].as_array().unwrap();
    [l[0].as_float().unwrap(), l[1].as_float().unwrap()]
}
