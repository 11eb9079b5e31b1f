//! `[[disturbance]]`, `[plant.friction]` and `[sensor]` mean the same in `simulate` as in
//! lockstep: with every seed fixed, the two give the same trace rows, in the contract's ten
//! columns and in `d`, `qm`, `qdm` (lockstep's supervisor rebuilds those from the records).

use crate::common;
use common::*;

/// Every new key at once on fig4_44's standard arm, 1 s: a seeded noise, a sine, an impulse
/// and a ramp; viscous and Coulomb friction; a payload held from 0.3 s to 0.7 s; a quantised,
/// noisy encoder with a filtered velocity.
const ROBUST: &str = r#"
[plant.friction]
viscous = [0.2, 0.1]
coulomb = [0.3, 0.2]
velocity_scale = 0.05

[[disturbance]]
kind = "noise"
amplitude = [1.0, 0.5]
bandwidth_hz = 20.0
seed = 11

[[disturbance]]
kind = "sine"
t = 0.2
until = 0.8
amplitude = [2.0, 1.0]
frequency_hz = 2.0
phase = 0.3

[[disturbance]]
kind = "impulse"
t = 0.5
amplitude = [5.0, 0.0]
duration = 0.02

[[disturbance]]
kind = "ramp"
t = 0.6
amplitude = [0.0, 3.0]
duration = 0.1

[[payload]]
mass = 0.8
t = 0.3
until = 0.7

[sensor]
counts_per_rev = [4096, 16384]
noise_rms = 0.0005
seed = 5
velocity = "filtered"
cutoff_hz = 40.0
"#;

fn compared(dir: &std::path::Path) -> (Vec<String>, Vec<Vec<String>>) {
    let (header, rows) = trace(dir);
    let mut cols: Vec<usize> = (0..10).collect();
    for c in ["d1", "d2", "qm1", "qm2", "qdm1", "qdm2"] {
        cols.push(header.iter().position(|h| h == c).unwrap_or_else(|| panic!("{}: no `{c}` column", dir.display())));
    }
    let names = cols.iter().map(|&i| header[i].clone()).collect();
    (names, rows.iter().map(|r| cols.iter().map(|&i| r[i].clone()).collect()).collect())
}

#[test]
fn disturbances_friction_and_sensor_give_simulate_the_rows_of_lockstep() {
    let _g = serial();
    let dir = tmp("robustness-lockstep");
    std::fs::create_dir_all(&dir).unwrap();
    let base = std::fs::read_to_string(root().join("scenarios/standard/fig4_44.toml")).unwrap();
    let scenario = dir.join("robust.toml");
    std::fs::write(&scenario, format!("{}\n{ROBUST}", base.replace("ticks = 8000", "ticks = 1000"))).unwrap();
    simulate(&scenario, &dir.join("sim"), &[]);
    let o = supervisor()
        .args(["run", "--mode", "lockstep", "--wait", "sleep", "--no-figures", "--quiet"])
        .args(["--name", &stack_name("robust"), "--scenario"])
        .arg(&scenario)
        .arg("--out")
        .arg(dir.join("run"))
        .output()
        .unwrap();
    check(&o, "lockstep run");
    let (names, sim) = compared(&dir.join("sim"));
    let (_, run) = compared(&dir.join("run"));
    assert_eq!(sim.len(), 1000);
    assert_eq!(sim.len(), run.len());
    if let Some((k, (a, b))) = sim.iter().zip(&run).enumerate().find(|(_, (a, b))| a != b) {
        panic!("tick {k} differs in {names:?}:\n  simulate {a:?}\n  lockstep {b:?}");
    }
    // The keys acted: d is the sum of its terms (the impulse's 5 N·m on joint 1 at 0.5 s), and
    // the law saw other positions than the true ones.
    let col = |n: &str| names.iter().position(|h| h == n).unwrap();
    let num = |k: usize, n: &str| sim[k][col(n)].parse::<f64>().unwrap();
    assert!(num(505, "d1") - num(495, "d1") > 3.0, "the impulse is in d1");
    assert!((0..1000).filter(|&k| num(k, "qm1") != num(k, "q1")).count() > 900, "qm is measured, not q");
}

/// The shipped robustness sweep, in simulate mode: Chapter 3 and Chapter 4 under a constant
/// disturbance, a payload and an encoder's resolution, each with its margins per law.
#[test]
fn the_robustness_sweep_gives_both_laws_their_margins() {
    let _g = shared();
    let base = tmp("robustness-sweep");
    let sweep = |vary: &str, tag: &str| -> serde_json::Value {
        let out = base.join(tag);
        let o = supervisor()
            .args(["sweep", "--scenario"])
            .arg(root().join("scenarios/sweeps/robustness.toml"))
            .args(["--mode", "simulate", "--quiet", "--vary", vary, "--vary", "law=ch3,ch4", "--out"])
            .arg(&out)
            .output()
            .unwrap();
        check(&o, &format!("sweep over {vary}"));
        serde_json::from_slice(&std::fs::read(out.join("sweep.json")).unwrap()).unwrap()
    };
    let margin = |j: &serde_json::Value, law: &str, field: &str| -> Option<f64> {
        let m = j["margins"].as_array().unwrap();
        let m = m.iter().find(|m| m["others"][0][1] == law).unwrap_or_else(|| panic!("no {law} margin: {j}"));
        m[field].as_f64()
    };
    // A constant disturbance from 2 s: Chapter 4 (fig4_44's case at 100 Hz) leaves the
    // tolerance first and diverges within the range; Chapter 3 holds further.
    let d = sweep("disturbance.0.amplitude=0,5,10,25,40", "d");
    assert_eq!(d["cases"].as_array().unwrap().len(), 10);
    let (d3, d4) = (margin(&d, "ch3", "largest_within_tolerance"), margin(&d, "ch4", "largest_within_tolerance"));
    assert!(d3.unwrap() >= d4.unwrap(), "ch3 {d3:?} against ch4 {d4:?}");
    assert_eq!(margin(&d, "ch4", "smallest_diverged"), Some(25.0));
    // A payload at link 2's tip.
    let p = sweep("payload.0.mass=0,1,3", "payload");
    assert!(margin(&p, "ch4", "smallest_diverged").is_some_and(|m| m <= 3.0), "{p}");
    // The encoder: a descending margin, from the finest encoder down.
    let e = sweep("sensor.counts_per_rev=256,4096,65536", "encoder");
    for law in ["ch3", "ch4"] {
        assert_eq!(margin(&e, law, "smallest_within_tolerance"), Some(256.0), "{e}");
        assert_eq!(margin(&e, law, "largest_within_tolerance"), None);
    }
}

/// As the encoder's counts per revolution grow (2^12 … 2^24), the tracking error converges to
/// the unquantised run's.
#[test]
fn the_tracking_error_converges_to_the_unquantised_as_counts_grow() {
    let _g = shared();
    let dir = tmp("robustness-counts");
    let scenario = root().join("scenarios/thesis/fig4_44.toml");
    let err = |out: &str, set: &[&str]| {
        let d = dir.join(out);
        simulate(&scenario, &d, set);
        let s = summary(&d);
        s["max_abs_error_after_2s"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect::<Vec<_>>()
    };
    let exact = err("exact", &[]);
    let mut gaps = Vec::new();
    for bits in [12, 16, 20, 24] {
        let e = err(&format!("b{bits}"), &[&format!("sensor.counts_per_rev={}", 1u64 << bits)]);
        gaps.push(e.iter().zip(&exact).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max));
    }
    assert!(gaps[3] < 1e-5 * exact.iter().cloned().fold(0.0, f64::max).max(1e-3), "{gaps:?}");
    assert!(gaps[3] <= gaps[0], "{gaps:?}");
}

/// The thesis's claim (Theorem 4.1 with a bounded d): on the standard arm at 1 kHz,
/// Chapter 4 with a 1 N·m, 1 Hz sine disturbance on both joints still converges: max|e| after
/// 2 s stays within twice the undisturbed run's boundary-layer band, and below 1 mrad.
/// Chapter 3 on the same case is run and must end normally; its figure is in the docs.
#[test]
fn chapter_4_converges_under_a_bounded_sine_disturbance() {
    let _g = shared();
    let dir = tmp("robustness-claim");
    let sine = "disturbance=[{kind=\"sine\",amplitude=1.0,frequency_hz=1.0}]";
    let err = |fig: &str, set: &[&str], out: &str| {
        let d = dir.join(out);
        simulate(&root().join(format!("scenarios/standard/{fig}.toml")), &d, set);
        let s = summary(&d);
        assert_eq!(s["safety_stop"], serde_json::Value::Null, "{out}: {s}");
        s["max_abs_error_after_2s"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).fold(0.0, f64::max)
    };
    let (bare, disturbed) = (err("fig4_44", &[], "ch4"), err("fig4_44", &[sine], "ch4-d"));
    assert!(disturbed > bare, "the disturbance acts: {disturbed} against {bare}");
    assert!(disturbed < 2.0 * bare && disturbed < 1e-3, "ch4 under d: {disturbed} rad against {bare} undisturbed");
    let ch3 = err("fig3_26", &[sine], "ch3-d");
    assert!(ch3.is_finite());
}

/// `supervisor summarize` reads a trace with the `d`, `qm`, `qdm` columns and rebuilds the
/// same summary, the payload events included.
#[test]
fn summarize_rebuilds_a_robustness_runs_summary() {
    let _g = shared();
    let dir = tmp("robustness-summarize");
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = dir.join("s.toml");
    std::fs::write(
        &scenario,
        "law = \"ch4\"\n[[disturbance]]\nkind = \"sine\"\namplitude = [2.0, 1.0]\nfrequency_hz = 1.0\n\
         [sensor]\ncounts_per_rev = 4096\n[[payload]]\nmass = 0.5\nt = 3.0\nuntil = 5.0\n",
    )
    .unwrap();
    let out = dir.join("out");
    simulate(&scenario, &out, &[]);
    let before = summary(&out);
    assert_eq!(before["payload_events"].as_array().map(Vec::len), Some(2), "{before}");
    std::fs::copy(&scenario, out.join("scenario.toml")).unwrap();
    check(&supervisor().arg("summarize").arg(&out).output().unwrap(), "summarize");
    let after = summary(&out);
    for k in ["ticks", "max_abs_error_after_2s", "max_abs_torque", "payload_events"] {
        assert_eq!(before[k], after[k], "{k}");
    }
}
