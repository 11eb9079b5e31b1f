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
    let scenes = c["scene"].as_array().unwrap();
    assert!(scenes.len() >= state.len() / 2, "the scene comes with the state");
    let scene_ch = c["channels"].as_array().unwrap().iter().find(|c| c["topic"] == "/scene").unwrap();
    assert_eq!(
        (scene_ch["encoding"].as_str(), scene_ch["schemaName"].as_str(), scene_ch["schemaEncoding"].as_str()),
        (Some("protobuf"), Some("foxglove.SceneUpdate"), Some("protobuf"))
    );
    // The thesis two-link arm by hand, at the q and q_r of each scene's tick in trace.csv: the
    // measured pose solid, the reference a translucent ghost.
    let r = plant_lengths(&out);
    for sc in scenes {
        let k = sc["tick"].as_u64().unwrap() as usize;
        let num = |name: &str| rows[k][col(name)].parse::<f64>().unwrap();
        let (arm, ghost) = (&sc["entities"]["arm"], &sc["entities"]["reference"]);
        assert_entity_points(arm, &planar_arm_points(r, [num("q1"), num("q2")]), 1e-12, &format!("tick {k}: arm"));
        let want = planar_arm_points(r, [num("qr1"), num("qr2")]);
        assert_entity_points(ghost, &want, 1e-12, &format!("tick {k}: reference"));
        assert_eq!(arm["color"][3], 1.0, "tick {k}: the measured arm is solid");
        let alpha = ghost["color"][3].as_f64().unwrap();
        assert!(alpha > 0.0 && alpha < 1.0, "tick {k}: the reference is a ghost (alpha {alpha})");
    }
    // Apart by far more than the points' 1e-12 check above: the error falls below 1e-3 within
    // about 1.2 s of this run but stays near 1e-8..1e-4 after, and the viewer may connect late.
    let e = |x: f64| x.abs() > 1e-9;
    assert!(
        scenes.iter().any(|sc| {
            let k = sc["tick"].as_u64().unwrap() as usize;
            e(rows[k][col("e1")].parse().unwrap()) || e(rows[k][col("e2")].parse().unwrap())
        }),
        "some scene shows a tracking error (the ghost apart from the arm)"
    );

    let s = summary(&out);
    let f = &s["foxglove"];
    assert_eq!(f["addr"], addr.as_str(), "{s}");
    assert_eq!(f["every_ticks"], 10);
    assert_eq!(f["offered"], 800, "{f}");
    assert_eq!(f["offered"].as_u64().unwrap(), f["served"].as_u64().unwrap() + f["dropped"].as_u64().unwrap(), "{f}");
    // A viewer that keeps up: the server reported no full backlog, and handed it at least what
    // it read (it left after 2 s, so the server handed it no more than the run's frames).
    assert_eq!(f["backlog_full_reports"], 0, "{f}");
    let handed = f["client_frames"].as_u64().unwrap();
    let read = c["frames"].as_u64().unwrap();
    assert!(handed >= read && read > 0, "handed {handed}, read {read}: {f}");
    assert_eq!(s["records_lost"], 0);
    assert!((rate - 100.0).abs() <= 10.0, "delivered {rate:.1} Hz, asked 100");
}

/// The UR5's scene against the dynamics module's transforms: the points of the measured and
/// the reference arm at two ticks are the joint frames' origins that `supervisor model --eval`
/// computes (`frames`, `RigidArm::world_poses`) at the q and q_r of those ticks in trace.csv.
#[test]
fn the_ur5_scene_is_its_forward_kinematics() {
    let _g = serial();
    let base = tmp("foxglove-ur5");
    let name = stack_name("foxglove-ur5");
    let addr = format!("127.0.0.1:{}", free_port());
    let out = base.join("run");
    // Lockstep (the arm at its own 1 kHz, as fast as the machine goes), watched for 1 s, then
    // stopped: trace.csv has every tick up to the stop. The run is long enough (600 000 ticks)
    // to be stopped, not ended, in a release build, and its scenes few (one every 500 ticks)
    // so that the viewer decodes them at once and the stop comes in time.
    let mut child = Run::new("scenarios/robots/ur5_ch3.toml", &out, &name)
        .lockstep()
        .duration(600.0)
        .args(["--foxglove", &addr, "--foxglove-rate", "2"])
        .stdout_to(base.join("stdout.txt"))
        .stderr_to(base.join("stderr.txt"))
        .spawn();
    wait_until_tick(&name, 1);
    let c = client(&addr, 1.0, 0.0);
    check(&supervisor().args(["stop", "--name", &name]).output().unwrap(), "stop");
    assert!(child.wait().unwrap().success(), "{}", std::fs::read_to_string(base.join("stderr.txt")).unwrap());
    let scenes = c["scene"].as_array().unwrap();
    assert!(scenes.len() >= 2, "{} scenes", scenes.len());
    let (header, rows) = trace(&out);
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    // The first scene and one that the arm has moved since (the reference is a ramp).
    let picked = [&scenes[0], scenes.last().unwrap()];
    let joints = |k: usize, prefix: &str| -> Vec<f64> {
        (1..=6).map(|i| rows[k][col(&format!("{prefix}{i}"))].parse().unwrap()).collect()
    };
    let mut records = Vec::new();
    for sc in picked {
        let k = sc["tick"].as_u64().unwrap() as usize;
        records.push(serde_json::json!({ "q": joints(k, "q") }));
        records.push(serde_json::json!({ "q": joints(k, "qr") }));
    }
    assert_ne!(records[0], records[2], "the two poses differ");
    let input = base.join("poses.json");
    let fk = base.join("fk.json");
    std::fs::write(&input, serde_json::json!({ "records": records }).to_string()).unwrap();
    let o = supervisor()
        .arg("model")
        .arg(root().join("robots/ur5/ur5_robot.urdf"))
        .arg("--eval")
        .arg(&input)
        .arg("--out")
        .arg(&fk)
        .output()
        .unwrap();
    check(&o, "model --eval");
    let fk: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&fk).unwrap()).unwrap();
    let fk = fk["records"].as_array().unwrap();
    for (i, sc) in picked.iter().enumerate() {
        let k = sc["tick"].as_u64().unwrap();
        for (j, id) in ["arm", "reference"].into_iter().enumerate() {
            let frames = fk[2 * i + j]["frames"].as_array().unwrap();
            let mut want = vec![[0.0; 3]];
            want.extend(frames.iter().map(|p| {
                let p: Vec<f64> = p.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
                [p[0], p[1], p[2]]
            }));
            assert_eq!(want.len(), 7, "the base and six joint frames");
            assert_entity_points(&sc["entities"][id], &want, 1e-12, &format!("UR5 tick {k}: {id}"));
        }
        eprintln!("UR5 tick {k}: the scene's tool-side point {}", sc["entities"]["arm"]["points"][6]);
    }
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
    // The server's side: it reported the viewer's backlog full, and handed it more frames than
    // it read: those it dropped for it.
    let f = &s["foxglove"];
    let reports = f["backlog_full_reports"].as_u64().unwrap();
    let handed = f["client_frames"].as_u64().unwrap();
    let read = c["frames"].as_u64().unwrap();
    eprintln!("stalled viewer: {handed} frames handed to it, {read} read: {} dropped for it", handed - read);
    assert!(reports > 0, "the server reported the stalled viewer's backlog full: {f}");
    assert!(handed > read + 1000, "handed {handed}, read {read}: {f}");
    assert_eq!(f["offered"], 10_000, "the drain offered every tick at 1000 Hz: {f}");
}

/// The server's drops for a viewer that stalls are counted on the supervisor's side, in a
/// lockstep run (as fast as the machine goes, so that a busy machine cannot spoil it): the
/// server reports the viewer's backlog full, and it was handed thousands of frames more for the
/// viewer than the viewer read; the run keeps every record.
#[test]
fn a_stalled_viewers_lost_frames_are_counted() {
    let _g = shared();
    let base = tmp("foxglove-stall-ls");
    let name = stack_name("foxglove-stall-ls");
    let addr = format!("127.0.0.1:{}", free_port());
    let out = base.join("run");
    // 200 000 ticks: in a release build the run lasts past the viewer's connecting and its stall.
    let mut child = Run::new("scenarios/standard/fig3_11.toml", &out, &name)
        .lockstep()
        .duration(200.0)
        .args(["--foxglove", &addr, "--foxglove-rate", "1000"])
        .stdout_to(base.join("stdout.txt"))
        .stderr_to(base.join("stderr.txt"))
        .spawn();
    poll(&format!("the Foxglove server at {addr}"), Duration::from_secs(30), || {
        std::net::TcpStream::connect(&addr).ok().map(|_| ())
    });
    // Reads one frame, stalls 3 s, then reads on until the run ends.
    let c = client(&addr, 600.0, 3.0);
    assert_eq!(c["closed"], true, "the viewer read until the run ended");
    assert!(child.wait().unwrap().success(), "{}", std::fs::read_to_string(base.join("stderr.txt")).unwrap());
    let s = summary(&out);
    assert_eq!(s["ticks"], 200_000);
    assert_eq!(s["records_lost"], 0);
    assert_eq!(trace(&out).1.len(), 200_000, "every record in trace.csv");
    let f = &s["foxglove"];
    let handed = f["client_frames"].as_u64().unwrap();
    let read = c["frames"].as_u64().unwrap();
    eprintln!("stalled viewer, lockstep: {handed} frames handed to it, {read} read: {} lost; {f}", handed - read);
    assert_eq!(f["offered"], 200_000, "{f}");
    assert!(f["backlog_full_reports"].as_u64().unwrap() > 0, "the server reported the backlog full: {f}");
    assert!(handed > read + 1000, "handed {handed}, read {read}: {f}");
}

/// A lockstep run with a viewer connected writes the same trace.csv rows as one without: time,
/// reference, state, error, torque and law. In both, every row has its law, and the rows whose
/// own diagnostics never came (their branch reads `fallback` though a torque acted) are exactly
/// those summary.json counts.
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
    for dir in [&with, &without] {
        let (header, rows) = trace(dir);
        let col = |name: &str| header.iter().position(|h| h == name).unwrap();
        let (law, branch, fallback) = (col("law"), col("branch"), col("fallback"));
        assert!(rows.iter().all(|r| !r[law].is_empty()), "{}: a row without its law", dir.display());
        let without_own = rows.iter().filter(|r| r[fallback] == "none" && r[branch] == "fallback").count() as u64;
        let counted = typed_summary(dir).run.map(|r| r.diagnostics_missing);
        assert_eq!(counted, Some(without_own), "{}: the rows without their own diagnostics are counted", dir.display());
    }
    let (a, b) = (first_ten_columns(&with), first_ten_columns(&without));
    assert_eq!(a.len(), 120_001, "a header and every tick");
    assert!(a == b, "the rows differ first at line {:?}", a.iter().zip(&b).position(|(x, y)| x != y));
    // The scenes the viewer saw: the two-link arm by hand at each scene's tick's q and q_r.
    let scenes = c["scene"].as_array().unwrap();
    assert!(!scenes.is_empty(), "the viewer saw the arm");
    let (header, rows) = trace(&with);
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let r = plant_lengths(&with);
    for sc in scenes {
        let k = sc["tick"].as_u64().unwrap() as usize;
        let num = |name: &str| rows[k][col(name)].parse::<f64>().unwrap();
        let want = planar_arm_points(r, [num("q1"), num("q2")]);
        assert_entity_points(&sc["entities"]["arm"], &want, 1e-12, &format!("tick {k}: arm"));
        let want = planar_arm_points(r, [num("qr1"), num("qr2")]);
        assert_entity_points(&sc["entities"]["reference"], &want, 1e-12, &format!("tick {k}: reference"));
    }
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

/// docs/foxglove-layout.json, the layout a user imports: a 3D panel showing /scene in the frame
/// `world`, and plots whose every path is a field of a channel the server serves (the schemas
/// of the recording and the live server); the layout tree places every panel it configures.
#[test]
fn the_layout_in_docs_plots_what_the_server_serves() {
    let text = std::fs::read_to_string(root().join("docs/foxglove-layout.json")).unwrap();
    let layout: serde_json::Value = serde_json::from_str(&text).unwrap();
    let panels = layout["configById"].as_object().unwrap();
    let three_d = &panels["3D!arm"];
    assert_eq!(three_d["followTf"], "world");
    assert_eq!(three_d["topics"]["/scene"]["visible"], true);
    let schemas: std::collections::BTreeMap<&str, serde_json::Value> = supervisor::record::schemas(2)
        .into_iter()
        .map(|(topic, _, schema)| (topic, serde_json::from_slice(&schema).unwrap()))
        .collect();
    let mut plotted = Vec::new();
    for (id, cfg) in panels.iter().filter(|(id, _)| id.starts_with("Plot!")) {
        for p in cfg["paths"].as_array().unwrap() {
            let path = p["value"].as_str().unwrap();
            let (topic, field) = path.split_once('.').unwrap_or_else(|| panic!("{id}: `{path}` names no field"));
            let field = field.split('[').next().unwrap();
            let schema = schemas.get(topic).unwrap_or_else(|| panic!("{id}: `{path}`: no channel {topic}"));
            assert!(schema["properties"].get(field).is_some(), "{id}: `{path}`: {topic} has no field {field}");
            plotted.push(path.to_string());
        }
    }
    for want in ["/state.q[0]", "/state.qr[0]", "/state.e[1]", "/torque.u[1]", "/timing.roundtrip_ns"] {
        assert!(plotted.iter().any(|p| p == want), "{want} is not plotted: {plotted:?}");
    }
    fn leaves(v: &serde_json::Value, out: &mut Vec<String>) {
        match v {
            serde_json::Value::String(s) => out.push(s.clone()),
            serde_json::Value::Object(o) => {
                for k in ["first", "second"] {
                    leaves(&o[k], out);
                }
            }
            other => panic!("not a layout node: {other}"),
        }
    }
    let mut placed = Vec::new();
    leaves(&layout["layout"], &mut placed);
    placed.sort();
    let configured: Vec<String> = panels.keys().cloned().collect();
    assert_eq!(placed, configured, "every configured panel is placed, once");
}
