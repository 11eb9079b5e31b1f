//! `supervisor run --foxglove` against a client written for the test from the protocol's
//! published spec (supervisor/tests/py/foxglove_client.py, PyPI `websockets`), and its refusals.
//!
//! The client runs in the virtual environment `.ci/run` makes (`TSM_PY_VENV`, default
//! target/py-venv, with `websockets`); without it these tests fail.

use crate::common;
use common::*;

use std::net::TcpListener;
use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

/// The venv's Python, which must have `websockets`.
fn venv_python() -> PathBuf {
    let venv = std::env::var_os("TSM_PY_VENV").map(PathBuf::from).unwrap_or_else(|| root().join("target/py-venv"));
    let venv = if venv.is_absolute() { venv } else { root().join(venv) };
    let py = venv.join("bin/python");
    let ok = Command::new(&py).args(["-c", "import websockets"]).output().is_ok_and(|o| o.status.success());
    assert!(ok, "{}: no Python with PyPI `websockets` (set TSM_PY_VENV; .ci/run makes one)", py.display());
    py
}

/// A loopback port free a moment ago.
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// The client's JSON after `seconds` of frames from `addr` (`stall`: seconds it stops reading
/// after the first frame).
fn client(addr: &str, seconds: f64, stall: f64) -> serde_json::Value {
    let o = Command::new(venv_python())
        .arg(root().join("supervisor/tests/py/foxglove_client.py"))
        .arg(format!("ws://{addr}"))
        .arg(seconds.to_string())
        .args(["--stall", &stall.to_string()])
        .output()
        .unwrap();
    check(&o, "foxglove_client.py");
    serde_json::from_slice(&o.stdout).unwrap()
}

fn f64s(v: &serde_json::Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

/// Connect, read the advertised channels, subscribe; 2 s of /state equal the trace.csv rows of
/// the same ticks, bit for bit, delivered at `--foxglove-rate` within 10 %; the scene comes with
/// them; summary.json counts what was served.
#[test]
fn foxglove_serves_the_state_that_trace_csv_has() {
    let _g = serial();
    let base = tmp("foxglove-state");
    let name = stack_name("foxglove-state");
    let addr = format!("127.0.0.1:{}", free_port());
    let out = base.join("run");
    let mut child = Run::new("scenarios/standard/fig3_11.toml", &out, &name)
        .realtime()
        .rate(1000)
        .duration(8.0)
        .without_miss_policy()
        .args(["--foxglove", &addr, "--foxglove-rate", "100"])
        .stdout_to(base.join("stdout.txt"))
        .stderr_to(base.join("stderr.txt"))
        .spawn();
    wait_until_tick(&name, 1);
    let c = client(&addr, 2.0, 0.0);
    assert!(child.wait().unwrap().success(), "{}", std::fs::read_to_string(base.join("stderr.txt")).unwrap());

    let topics: Vec<&str> = c["channels"].as_array().unwrap().iter().map(|c| c["topic"].as_str().unwrap()).collect();
    assert_eq!(topics, ["/diagnostics", "/events", "/scene", "/state", "/timing", "/torque"], "{}", c["channels"]);
    let state = c["state"].as_array().unwrap();
    assert!(state.len() >= 150, "2 s at 100 Hz: {} messages", state.len());
    let (header, rows) = trace(&out);
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    for m in state {
        let k = m["tick"].as_u64().unwrap();
        assert_eq!(k % 10, 0, "every 10th tick of 1 kHz at 100 Hz");
        let row = &rows[k as usize];
        let num = |name: &str| row[col(name)].parse::<f64>().unwrap();
        assert_eq!(m["t"].as_f64().unwrap(), num("t"), "tick {k}");
        for (key, prefix) in [("q", "q"), ("qr", "qr"), ("e", "e")] {
            let got = f64s(&m[key]);
            let want: Vec<f64> = (1..=2).map(|i| num(&format!("{prefix}{i}"))).collect();
            assert_eq!(got, want, "tick {k}: {key}");
        }
    }
    let at = |m: &serde_json::Value| m["at"].as_f64().unwrap();
    let span = at(state.last().unwrap()) - at(&state[0]);
    let rate = (state.len() - 1) as f64 / span;
    eprintln!("foxglove: {} /state messages over {span:.3} s: {rate:.1} Hz", state.len());
    assert!((rate - 100.0).abs() <= 10.0, "delivered {rate:.1} Hz, asked 100");
    assert!(c["scene"].as_array().unwrap().len() >= state.len() / 2, "the scene comes with the state");

    let s = summary(&out);
    let f = &s["foxglove"];
    assert_eq!(f["addr"], addr.as_str(), "{s}");
    assert_eq!(f["every_ticks"], 10);
    assert_eq!(f["offered"], 800, "{f}");
    assert_eq!(f["offered"].as_u64().unwrap(), f["served"].as_u64().unwrap() + f["dropped"].as_u64().unwrap(), "{f}");
    assert_eq!(s["records_lost"], 0);
}

/// A viewer that stalls mid-run changes nothing in the run: every record is there. The server
/// drops the frames the stalled viewer could not take (the ticks it reads jump after the stall).
#[test]
fn a_stalled_viewer_loses_no_record() {
    let _g = serial();
    let base = tmp("foxglove-stall");
    let name = stack_name("foxglove-stall");
    let addr = format!("127.0.0.1:{}", free_port());
    let out = base.join("run");
    let mut child = Run::new("scenarios/standard/fig3_11.toml", &out, &name)
        .realtime()
        .rate(1000)
        .duration(10.0)
        .without_miss_policy()
        .args(["--foxglove", &addr, "--foxglove-rate", "1000"])
        .stdout_to(base.join("stdout.txt"))
        .stderr_to(base.join("stderr.txt"))
        .spawn();
    wait_until_tick(&name, 1);
    // Reads one frame, stalls 5 s, then reads on until the run ends.
    let c = client(&addr, 60.0, 5.0);
    assert_eq!(c["closed"], true, "the viewer read until the run ended");
    assert!(child.wait().unwrap().success());
    let s = summary(&out);
    assert_eq!(s["ticks"], 10_000);
    assert_eq!(s["records_lost"], 0);
    let (_, rows) = trace(&out);
    assert_eq!(rows.len(), 10_000);
    let ticks: Vec<u64> = c["state"].as_array().unwrap().iter().map(|m| m["tick"].as_u64().unwrap()).collect();
    let gap = ticks.windows(2).map(|w| w[1] - w[0]).max().unwrap_or(0);
    eprintln!("stalled viewer: {} /state frames read, largest jump {gap} ticks; server {}", ticks.len(), s["foxglove"]);
    assert!(ticks.len() >= 2, "the viewer read on after its stall: {ticks:?}");
    assert!(gap > 1000, "the frames of the stall were dropped for the viewer: largest jump {gap} ticks");
}

/// A lockstep run with a viewer connected writes the same trace.csv rows as one without: time,
/// reference, state, error and torque. The `law` column is left out: in a long lockstep run the
/// supervisor's drain falls behind the controller's diagnostics, with a viewer or without, and
/// rows whose diagnostics were overwritten leave the law's internals empty (a known defect of the
/// diagnostics join, not of the viewer).
#[test]
fn a_viewer_does_not_change_a_lockstep_trace() {
    let _g = shared();
    let base = tmp("foxglove-lockstep");
    let with = base.join("with");
    let without = base.join("without");
    let addr = format!("127.0.0.1:{}", free_port());
    let name = stack_name("foxglove-ls");
    // 120 000 ticks: lockstep runs as fast as the processes go, some seconds in a release build.
    let mut child = Run::new("scenarios/default.toml", &with, &name)
        .lockstep()
        .duration(120.0)
        .args(["--foxglove", &addr])
        .stdout_to(base.join("stdout.txt"))
        .stderr_to(base.join("stderr.txt"))
        .spawn();
    // The server is bound before any child starts: the viewer connects as early as it can.
    poll(&format!("the Foxglove server at {addr}"), Duration::from_secs(30), || {
        std::net::TcpStream::connect(&addr).ok().map(|_| ())
    });
    // Reads for 3 s or until the run ends, whichever comes first.
    let c = client(&addr, 3.0, 0.0);
    assert!(!c["state"].as_array().unwrap().is_empty(), "the viewer saw the run");
    assert!(child.wait().unwrap().success(), "{}", std::fs::read_to_string(base.join("stderr.txt")).unwrap());
    let o =
        Run::new("scenarios/default.toml", &without, &stack_name("foxglove-ls2")).lockstep().duration(120.0).output();
    check(&o, "run without a viewer");
    let physics = |dir: &PathBuf| -> Vec<String> {
        first_ten_columns(dir).iter().map(|l| l.rsplit_once(',').map_or(l.as_str(), |(a, _)| a).to_string()).collect()
    };
    let (a, b) = (physics(&with), physics(&without));
    assert_eq!(a.len(), 120_001, "a header and every tick");
    assert!(a == b, "the rows differ first at line {:?}", a.iter().zip(&b).position(|(x, y)| x != y));
}

/// A port in use exits 2 naming the address; a non-loopback address without
/// `--foxglove-public` exits 2 saying so.
#[test]
fn foxglove_refuses_a_port_in_use_and_a_public_address() {
    let _g = shared();
    let base = tmp("foxglove-refuse");
    let taken = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let o = Run::new("scenarios/default.toml", base.join("a"), &stack_name("fg-taken"))
        .args(["--foxglove", &addr])
        .output();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains(&format!("--foxglove {addr}: cannot serve there")), "{err}");
    let o = Run::new("scenarios/default.toml", base.join("b"), &stack_name("fg-public"))
        .args(["--foxglove", "0.0.0.0:18765"])
        .output();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--foxglove 0.0.0.0:18765: not a loopback address") && err.contains("--foxglove-public"),
        "{err}"
    );
}
