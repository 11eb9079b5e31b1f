//! The recording read by a reader tsm-rt did not write: PyPI `mcap` in a virtual environment.
//!
//! `.ci/run` creates it (`python3 -m venv target/py-venv && target/py-venv/bin/pip install
//! mcap`) and sets `TSM_PY_VENV=target/py-venv` and `TSM_REQUIRE_PYTHON=1`. Without
//! `TSM_PY_VENV` the test looks for `target/py-venv`; when neither has a Python with `mcap`, it
//! is skipped with a note, unless `TSM_REQUIRE_PYTHON=1`, when it fails.

use crate::common;
use common::*;

use std::path::PathBuf;

fn venv_python() -> Option<PathBuf> {
    let venv = std::env::var_os("TSM_PY_VENV").map(PathBuf::from).unwrap_or_else(|| root().join("target/py-venv"));
    let venv = if venv.is_absolute() { venv } else { root().join(venv) };
    let py = venv.join("bin/python");
    let ok =
        std::process::Command::new(&py).args(["-c", "import mcap.reader"]).output().is_ok_and(|o| o.status.success());
    ok.then_some(py)
}

/// PyPI `mcap` lists the channels and schemas of a recorded `simulate` of a thesis case with a
/// switch, decodes every message, and the counts and a sample of values match trace.csv.
#[test]
fn pypi_mcap_reads_a_recording() {
    let _g = common::shared();
    let Some(py) = venv_python() else {
        let required = std::env::var("TSM_REQUIRE_PYTHON").is_ok_and(|v| v == "1");
        assert!(!required, "TSM_REQUIRE_PYTHON=1 but no Python with PyPI `mcap` at TSM_PY_VENV or target/py-venv");
        eprintln!("SKIPPED: no virtual environment with PyPI `mcap` (set TSM_PY_VENV; .ci/run makes one)");
        return;
    };
    let dir = tmp("rec-python");
    let file = dir.join("run.mcap");
    let o = supervisor()
        .args(["simulate", "--no-figures", "--scenario"])
        .arg(root().join("scenarios/thesis/fig4_32.toml"))
        .arg("--out")
        .arg(&dir)
        .arg("--record")
        .arg(&file)
        .args(["--set", "switch=[{tick = 300, law = \"ch3\"}]"])
        .output()
        .unwrap();
    check(&o, "simulate --record");
    let o = std::process::Command::new(&py)
        .arg(root().join("supervisor/tests/py/read_mcap.py"))
        .arg(&file)
        .output()
        .unwrap();
    check(&o, "read_mcap.py");
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let topics: Vec<&str> = v["channels"].as_array().unwrap().iter().map(|c| c["topic"].as_str().unwrap()).collect();
    assert_eq!(topics, ["/state", "/torque", "/diagnostics", "/timing", "/events", "/scene"]);
    for c in v["channels"].as_array().unwrap() {
        if c["topic"] == "/scene" {
            assert_eq!(c["message_encoding"], "protobuf");
            assert_eq!(c["schema_encoding"], "protobuf");
            assert_eq!(c["schema"], "foxglove.SceneUpdate");
            continue;
        }
        assert_eq!(c["message_encoding"], "json");
        assert_eq!(c["schema_encoding"], "jsonschema");
        assert!(c["schema"].as_str().unwrap().starts_with("tsm_rt."));
    }
    let (head, rows) = trace(&dir);
    let n = rows.len() as u64;
    assert_eq!(n, 800);
    assert_eq!(v["counts"]["/state"], n);
    assert_eq!(v["counts"]["/torque"], n);
    assert_eq!(v["counts"]["/diagnostics"], n);
    assert_eq!(v["counts"]["/events"], 1, "the switch");
    assert_eq!(v["counts"]["/scene"], n, "at 100 Hz the arm of every tick");
    assert_eq!(v["message_count"], 4 * n + 1);
    assert!(v["chunk_count"].as_u64().unwrap() >= 1);
    assert_eq!(v["metadata"]["tsm-rt"]["scenario"], "fig4_32");
    assert_eq!(v["metadata"]["tsm-rt"]["dof"], "2");
    assert_eq!(v["attachments"], serde_json::json!(["scenario.toml"]));
    let ev = &v["messages"]["/events"][0]["value"];
    assert_eq!(
        (ev["kind"].as_str(), ev["tick"].as_u64(), ev["to"].as_str()),
        (Some("law-switch"), Some(300), Some("ch3"))
    );
    let col = |name: &str| head.iter().position(|h| h == name).unwrap();
    let states = v["messages"]["/state"].as_array().unwrap();
    let torques = v["messages"]["/torque"].as_array().unwrap();
    for k in [0_usize, 1, 2, 150, 299, 300, 301, 555, 799] {
        let (s, t, row) = (&states[k], &torques[k], &rows[k]);
        assert_eq!(s["log_time"].as_u64().unwrap(), (k as f64 * 0.01 * 1e9).round() as u64);
        assert_eq!(s["value"]["tick"], k as u64);
        for j in 1..=2 {
            let csv = |c: &str| row[col(&format!("{c}{j}"))].parse::<f64>().unwrap();
            assert_eq!(s["value"]["q"][j - 1].as_f64().unwrap(), csv("q"), "tick {k}");
            assert_eq!(s["value"]["qr"][j - 1].as_f64().unwrap(), csv("qr"), "tick {k}");
            assert_eq!(t["value"]["u"][j - 1].as_f64().unwrap(), csv("u"), "tick {k}");
        }
        assert_eq!(t["value"]["law"], row[col("law")].as_str());
    }
    eprintln!("PyPI mcap read {} messages in {} chunk(s)", v["message_count"], v["chunk_count"]);
}

/// `run --record` writes `/scene` as the live server draws it, decimated the same way: a
/// lockstep run of 500 ticks at 1 kHz has the arm of every 10th tick (100 Hz), each scene
/// (decoded from its protobuf by hand, supervisor/tests/py/scene_pb.py) the two-link arm's
/// forward kinematics at the q of its tick in trace.csv, solid, and at q_r, a translucent ghost.
#[test]
fn a_recorded_run_draws_the_arm_on_scene() {
    let _g = common::shared();
    let py = venv_python().expect("a Python with PyPI `mcap` (set TSM_PY_VENV; .ci/run makes one)");
    let dir = tmp("rec-scene");
    let out = dir.join("run");
    let file = dir.join("run.mcap");
    let o = Run::new("scenarios/standard/fig3_11.toml", &out, &stack_name("rec-scene"))
        .lockstep()
        .duration(0.5)
        .record(&file)
        .output();
    check(&o, "run --record");
    let o = std::process::Command::new(&py)
        .arg(root().join("supervisor/tests/py/read_mcap.py"))
        .arg(&file)
        .output()
        .unwrap();
    check(&o, "read_mcap.py");
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (head, rows) = trace(&out);
    assert_eq!(rows.len(), 500);
    assert_eq!(v["counts"]["/state"], 500);
    assert_eq!(v["counts"]["/scene"], 50, "every 10th of 500 ticks: {}", v["counts"]);
    let col = |name: &str| head.iter().position(|h| h == name).unwrap();
    let r = plant_lengths(&out);
    let scenes = v["messages"]["/scene"].as_array().unwrap();
    for (i, m) in scenes.iter().enumerate() {
        let k = m["value"]["tick"].as_u64().unwrap();
        assert_eq!(k, 10 * i as u64, "scene {i}");
        assert_eq!(m["log_time"].as_u64().unwrap(), k * 1_000_000, "scene {i}: its tick's log time");
        let row = &rows[k as usize];
        let num = |name: &str| row[col(name)].parse::<f64>().unwrap();
        let e = &m["value"]["entities"];
        assert_entity_points(
            &e["arm"],
            &planar_arm_points(r, [num("q1"), num("q2")]),
            1e-12,
            &format!("tick {k}: arm"),
        );
        let want = planar_arm_points(r, [num("qr1"), num("qr2")]);
        assert_entity_points(&e["reference"], &want, 1e-12, &format!("tick {k}: reference"));
        assert_eq!(e["arm"]["color"][3], 1.0);
        assert!(e["reference"]["color"][3].as_f64().unwrap() < 1.0, "the reference is a ghost");
    }
    eprintln!("recorded /scene: {} scenes, the last at tick {}", scenes.len(), scenes.last().unwrap()["value"]["tick"]);
}
