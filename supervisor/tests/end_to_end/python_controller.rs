//! A foreign controller in Python (PyPI `iceoryx2==0.10.0`, clients/python/) in place of
//! controller-proc, as real separate processes speaking the wire: the PD controller in lockstep
//! and real time at 1 kHz for 2 s, its ctypes layouts against `supervisor wire --json`, and
//! foreign controllers that never answer, answer the wrong tick, or die.
//!
//! Needs `TSM_PYTHON` = a Python with `iceoryx2==0.10.0` (`.ci/run` makes one in
//! target/py-venv). Without it the tests say so and pass, unless `TSM_REQUIRE_PYTHON=1`, which
//! makes them fail: CI sets it, so it cannot skip them silently.

use crate::common;
use common::*;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn python() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("TSM_PYTHON") {
        return Some(PathBuf::from(p));
    }
    assert!(
        std::env::var("TSM_REQUIRE_PYTHON").as_deref() != Ok("1"),
        "TSM_REQUIRE_PYTHON=1 but TSM_PYTHON is not set: point it at a Python with iceoryx2==0.10.0 \
         (python3 -m venv target/py-venv && target/py-venv/bin/pip install iceoryx2==0.10.0)"
    );
    eprintln!("skipped: TSM_PYTHON is not set (a Python with iceoryx2==0.10.0)");
    None
}

fn client(script: &str) -> PathBuf {
    root().join("clients/python").join(script)
}

/// `run` with its controller left to a foreign process (`--external controller`), which may
/// take a while to start (a Python interpreter importing iceoryx2).
fn foreign(run: Run) -> Run {
    run.args(["--external", "controller", "--ready-timeout", "30"])
}

fn start_python(py: &Path, script: &str, args: &[&str]) -> Child {
    Command::new(py).arg(client(script)).args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap()
}

/// A wide envelope, so that an arm under fallback torques falls without a safe stop.
const WIDE: [&str; 3] = ["limits.q_min=-1000", "limits.q_max=1000", "limits.qd_max=100000"];

/// The default scenario into `out` under stack `name`.
fn default_run(out: &Path, name: &str) -> Run {
    Run::new("scenarios/default.toml", out, name)
}

/// Runs the stack `run` with a Python controller; returns the outputs of (supervisor,
/// controller).
fn run_pair(py: &Path, run: Run, script: &str, args: &[&str]) -> (Output, Output) {
    let name = run.name().to_string();
    let sup = foreign(run).spawn();
    let mut a = vec!["--name", name.as_str()];
    a.extend_from_slice(args);
    let ctl = start_python(py, script, &a);
    let s = sup.wait_with_output().unwrap();
    let c = wait_bounded(ctl, Duration::from_secs(20));
    (s, c)
}

/// The output of `c` once it ended, or of its kill after `limit`.
fn wait_bounded(mut c: Child, limit: Duration) -> Output {
    let t = Instant::now();
    while matches!(c.try_wait(), Ok(None)) && t.elapsed() < limit {
        // The poll interval of this wait for the process's end.
        std::thread::sleep(POLL_INTERVAL);
    }
    if matches!(c.try_wait(), Ok(None)) {
        let _ = c.kill();
    }
    c.wait_with_output().unwrap()
}

/// trace.csv and summary.json are complete: one row per tick, every column present.
fn check_complete(out: &Path, ticks: u64) -> (serde_json::Value, Vec<String>, Vec<Vec<String>>) {
    let s = summary(out);
    let (header, rows) = trace(out);
    assert_eq!(s["ticks"], ticks, "{s}");
    assert_eq!(rows.len() as u64, ticks);
    assert!(rows.iter().all(|r| r.len() == header.len()), "rows with missing columns");
    assert_eq!(&header[..10], ["t", "qr1", "qr2", "q1", "q2", "e1", "e2", "u1", "u2", "law"]);
    for key in ["latency_ns", "compute_ns", "state_oneway_ns", "torque_oneway_ns"] {
        check_percentiles(&s, key, "python controller");
    }
    for key in ["deadline_misses", "misses_no_torque", "stale_torques", "fallback_ticks", "records_lost"] {
        assert!(s[key].is_u64(), "{key}: {s}");
    }
    // No diagnostics from a foreign controller: the law's columns are empty, the rest filled.
    let law = header.iter().position(|h| h == "law").unwrap();
    let branch = header.iter().position(|h| h == "branch").unwrap();
    assert!(rows.iter().all(|r| r[law].is_empty() && r[branch].is_empty()));
    assert!(rows.iter().all(|r| !r[7].is_empty() && !r[3].is_empty()));
    (s, header, rows)
}

#[test]
fn python_layouts_match_wire_json() {
    let _g = common::shared();
    let Some(py) = python() else { return };
    for dof in 1..=7 {
        let d = dof.to_string();
        let o = Command::new(&py).arg(client("tsm_wire.py")).args(["--layout-json", "--dof", &d]).output().unwrap();
        check(&o, "tsm_wire.py --layout-json");
        let ours: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let o = supervisor().args(["wire", "--json", "--dof", &d]).output().unwrap();
        check(&o, "supervisor wire --json");
        let rust: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(ours["layout_version"], rust["layout_version"]);
        for (i, t) in ["StateSample", "TorqueSample"].iter().enumerate() {
            let r = rust["types"].as_array().unwrap().iter().find(|x| x["name"] == *t).unwrap();
            assert_eq!(&ours["types"][i], r, "dof {dof}: Python's {t} differs from the Rust type");
        }
    }
}

#[test]
fn python_pd_controller_in_lockstep_answers_every_tick() {
    let Some(py) = python() else { return };
    let _g = serial();
    let base = tmp("py-lockstep");
    let name = stack_name("pyls");
    let run = default_run(&base.join("out"), &name).lockstep().rate(1000).duration(2.0);
    let (s, c) = run_pair(&py, run, "pd_controller.py", &[]);
    check(&s, "supervisor run --external controller (lockstep)");
    check(&c, "pd_controller.py");
    let (sum, header, rows) = check_complete(&base.join("out"), 2000);
    assert_eq!(sum["deadline_misses"], 0, "{sum}");
    assert_eq!(sum["stale_torques"], 0);
    let fallback = header.iter().position(|h| h == "fallback").unwrap();
    assert!(rows.iter().all(|r| r[fallback] == "none"), "every tick answered and applied");
    assert!(String::from_utf8_lossy(&c.stderr).contains("answered 2000 states"));
    assert_eq!(leftover_services(&name), Vec::<String>::new());
}

#[test]
fn python_pd_controller_in_real_time_has_its_misses_counted() {
    let Some(py) = python() else { return };
    let _g = serial();
    let base = tmp("py-realtime");
    let name = stack_name("pyrt");
    let run = default_run(&base.join("out"), &name).realtime().rate(1000).duration(2.0).without_miss_policy();
    let (s, c) = run_pair(&py, run, "pd_controller.py", &[]);
    check(&s, "supervisor run --external controller (real time)");
    check(&c, "pd_controller.py");
    let (sum, header, rows) = check_complete(&base.join("out"), 2000);
    let fallback = header.iter().position(|h| h == "fallback").unwrap();
    let miss = header.iter().position(|h| h == "miss").unwrap();
    let missed = rows.iter().filter(|r| r[miss] != "none").count() as u64;
    assert_eq!(sum["deadline_misses"], missed, "misses in summary.json = rows marked in trace.csv");
    assert_eq!(sum["fallback_ticks"], rows.iter().filter(|r| r[fallback] != "none").count() as u64);
    assert!(missed < 2000, "most ticks are answered in time: {sum}");
    check_percentiles(&sum, "tick_jitter_ns", "real time");
    assert_eq!(leftover_services(&name), Vec::<String>::new());
}

#[test]
fn a_foreign_controller_that_never_answers_meets_the_miss_policy() {
    let Some(py) = python() else { return };
    let _g = serial();
    let base = tmp("py-silent");
    let name = stack_name("pysilent");
    let run = default_run(&base.join("out"), &name)
        .realtime()
        .rate(1000)
        .duration(2.0)
        .set("safety.max_consecutive_misses=50")
        .sets(&WIDE);
    let (s, _c) = run_pair(&py, run, "misbehaving_controller.py", &["--mode", "silent", "--max-s", "10"]);
    assert_eq!(s.status.code(), Some(1), "{}", String::from_utf8_lossy(&s.stderr));
    let sum = summary(&base.join("out"));
    let fault = typed_summary(&base.join("out")).outcome.fault;
    assert!(matches!(fault, Some(Fault::ConsecutiveMisses { max: 50, .. })), "{fault:?}");
    assert!(sum["misses_no_torque"].as_u64().unwrap() >= 50);
    assert_eq!(leftover_services(&name), Vec::<String>::new());
}

#[test]
fn a_foreign_controller_that_answers_the_wrong_tick_is_stale_and_never_applied() {
    let Some(py) = python() else { return };
    let _g = serial();
    let base = tmp("py-wrong");
    let name = stack_name("pywrong");
    let run =
        default_run(&base.join("out"), &name).realtime().rate(1000).duration(0.5).without_miss_policy().sets(&WIDE);
    let (s, c) = run_pair(&py, run, "misbehaving_controller.py", &["--mode", "wrong-tick"]);
    check(&s, "supervisor run with a wrong-tick controller");
    check(&c, "misbehaving_controller.py --mode wrong-tick");
    let sum = summary(&base.join("out"));
    let (header, rows) = trace(&base.join("out"));
    let fallback = header.iter().position(|h| h == "fallback").unwrap();
    assert!(rows.iter().all(|r| r[fallback] != "none"), "a wrong-tick torque is never applied");
    assert!(sum["stale_torques"].as_u64().unwrap() > 100, "{sum}");
    assert_eq!(sum["deadline_misses"], 500);
}

#[test]
fn a_foreign_controller_that_dies_is_reported_and_not_restarted() {
    let Some(py) = python() else { return };
    let _g = serial();
    let base = tmp("py-die");
    let name = stack_name("pydie");
    let run = default_run(&base.join("out"), &name).realtime().rate(1000).duration(2.0).sets(&WIDE);
    let (s, _c) = run_pair(&py, run, "misbehaving_controller.py", &["--mode", "die", "--at", "300"]);
    assert_eq!(s.status.code(), Some(1), "{}", String::from_utf8_lossy(&s.stderr));
    let sum = typed_summary(&base.join("out"));
    let died = faults_of_kind(&sum, EpisodeKind::ControllerDied);
    assert_eq!(died.len(), 1, "{:?}", sum.faults);
    let tick = died[0].tick;
    assert!((295..=305).contains(&tick), "died at about tick 300: {tick}");
    // Not restarted: the death of the external controller stopped the run, at that tick; no
    // controller answered after it.
    assert_eq!(sum.outcome.fault, Some(Fault::ControllerDied { tick, external: true }));
    let (header, rows) = trace(&base.join("out"));
    let fallback = header.iter().position(|h| h == "fallback").unwrap();
    assert!(rows[tick as usize..].iter().all(|r| r[fallback] != "none"), "a torque applied after the death");
}

#[test]
fn a_seven_joint_plant_refuses_a_two_joint_python_layout() {
    let Some(py) = python() else { return };
    let _g = serial();
    let base = tmp("py-dof");
    let name = stack_name("pydof");
    let mut sup =
        foreign(Run::new("scenarios/robots/panda_ch3.toml", base.join("out"), &name).lockstep().duration(0.1)).spawn();
    let c = wait_bounded(
        start_python(&py, "pd_controller.py", &["--name", &name, "--dof", "2", "--open-timeout", "30"]),
        Duration::from_secs(40),
    );
    let _ = sup.kill();
    let so = sup.wait_with_output().unwrap();
    eprintln!("supervisor {}: {}", so.status, String::from_utf8_lossy(&so.stderr));
    // Exit 2, the message its last line (iceoryx2's Python binding may note its configuration
    // before it).
    let message = format!(
        "pd_controller: error: incompatible types: service `tsm-rt/{name}/state` carries \
             `tsm-rt/StateSample/v5/dof7` but this client sends `tsm-rt/StateSample/v5/dof2` (check --dof and the \
             layout version)"
    );
    let err = String::from_utf8_lossy(&c.stderr);
    assert_eq!(c.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().last(), Some(message.as_str()), "{err}");
}

#[test]
fn the_bench_runs_its_stack_cases_with_a_foreign_controller() {
    let Some(py) = python() else { return };
    let _g = serial();
    let base = tmp("py-bench");
    let cmd = format!(
        "{} {} --name {{name}} --dof {{dof}} --wait {{wait}}",
        py.display(),
        client("pd_controller.py").display()
    );
    let o = supervisor()
        .args([
            "bench",
            "--rates",
            "1000",
            "--wait",
            "spin",
            "--duration",
            "0.5",
            "--no-figures",
            "--controller-cmd",
            &cmd,
        ])
        .arg("--out")
        .arg(base.join("bench"))
        .output()
        .unwrap();
    check(&o, "supervisor bench --controller-cmd");
    let b: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(base.join("bench/bench.json")).unwrap()).unwrap();
    let stack: Vec<&serde_json::Value> =
        b["cases"].as_array().unwrap().iter().filter(|c| c["kind"] == "stack").collect();
    assert_eq!(stack.len(), 1, "{b}");
    let c = stack[0];
    assert!(c["error"].is_null(), "{c}");
    assert_eq!(c["ticks"], 500, "{c}");
    assert!(c["note"].as_str().unwrap_or_default().contains("pd_controller.py"), "{c}");
    check_percentiles(c, "roundtrip_ns", "foreign stack case");
    assert!(c["misses"].is_u64(), "{c}");
}
