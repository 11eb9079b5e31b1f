//! `[[disturbance]]`, `[plant.friction]` and `[sensor]` mean the same in `simulate` as in
//! lockstep: with every seed fixed, the two give the same trace rows, in the contract's ten
//! columns and in `d`, `qm`, `qdm` (lockstep's supervisor rebuilds those from the records).

use crate::common;
use common::*;

/// Every new key at once on fig4_44's standard arm, 1 s: a seeded noise, a sine, an impulse
/// and a ramp; viscous and Coulomb friction; a quantised, noisy encoder with a filtered
/// velocity.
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
