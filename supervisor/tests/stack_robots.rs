//! Any arm through the stack: URDF arms of 6 and 7 joints in lockstep (≡ `simulate` byte for
//! byte) and in real time, and sample types that carry the DOF.

mod common;
use common::*;

use std::path::{Path, PathBuf};
use std::process::Stdio;

fn run(scenario: &Path, out: &Path, name: &str, extra: &[&str]) -> std::process::Output {
    let mut c = supervisor();
    c.args(["run", "--no-figures", "--quiet", "--name", name, "--scenario"])
        .arg(scenario)
        .arg("--out")
        .arg(out)
        .args(extra);
    c.output().unwrap()
}

/// The columns `simulate` writes (t, qr, q, e, u, law, qd, s, estimates, branch, saturated),
/// as text lines.
fn simulate_columns(dir: &Path, n: usize) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
    text.lines().map(|l| l.split(',').take(n).collect::<Vec<_>>().join(",")).collect()
}

/// UR5 and Panda, both laws: lockstep over IPC equals `simulate` in every column `simulate`
/// writes, byte for byte.
#[test]
fn ur5_and_panda_lockstep_is_bit_identical_to_simulate() {
    let base = tmp("robots-lockstep");
    let handles: Vec<_> = ["ur5_ch3_bl", "ur5_ch4", "panda_ch4_bl", "panda_ch3"]
        .into_iter()
        .map(|stem| {
            let base = base.clone();
            std::thread::spawn(move || {
                let f = root().join(format!("scenarios/robots/{stem}.toml"));
                let (sim, out) = (base.join(format!("sim-{stem}")), base.join(format!("run-{stem}")));
                simulate(&f, &sim, &["duration=2.0"]);
                let o = run(&f, &out, &stack_name(stem), &["--mode", "lockstep", "--wait", "sleep", "--duration", "2"]);
                check(&o, stem);
                let dof = if stem.starts_with("ur5") { 6 } else { 7 };
                let (header, _) = trace(&sim);
                assert_eq!(header.len(), 4 * dof + 2 + 2 * dof + 12, "{stem}: {header:?}");
                assert_eq!(header[1], "qr1");
                assert_eq!(header[4 * dof + 1], "law");
                let (a, b) = (simulate_columns(&sim, header.len()), simulate_columns(&out, header.len()));
                assert_eq!(a.len(), 2001, "{stem}");
                assert_eq!(a, b, "{stem}: lockstep differs from simulate");
                let s = summary(&out);
                assert_eq!(s["dof"], dof, "{stem}");
                assert_eq!(s["max_abs_torque"].as_array().unwrap().len(), dof, "{stem}");
                assert_eq!(s["deadline_misses"], 0, "{stem}");
                assert_eq!(s["records_lost"], 0, "{stem}");
            })
        })
        .collect();
    for h in handles {
        h.join().unwrap();
    }
}

/// The Panda at 1 kHz in real time for 3 s: completes and reports its latencies; the figures
/// have one file per joint and quantity.
#[test]
fn panda_realtime_1khz_completes() {
    let out = tmp("robots-rt");
    let c = supervisor()
        .args(["run", "--quiet", "--name", &stack_name("panda-rt"), "--duration", "3", "--scenario"])
        .arg(root().join("scenarios/robots/panda_ch4_bl.toml"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    // A VM stall can trip the consecutive-miss enforcement; the run must still end in order.
    let s = summary(&out);
    eprintln!(
        "panda 1 kHz real time: exit {:?}, misses {}, round trip {}, compute {}",
        c.status.code(),
        s["deadline_misses"],
        s["latency_ns"],
        s["compute_ns"]
    );
    assert_eq!(c.status.code(), Some(0), "{}", String::from_utf8_lossy(&c.stderr));
    assert_eq!(s["ticks"], 3000);
    assert_eq!(s["run_mode"], "realtime");
    check_percentiles(&s, "latency_ns", "panda");
    check_percentiles(&s, "compute_ns", "panda");
    for j in 1..=7 {
        for q in ["tracking", "error", "torque"] {
            assert!(out.join(format!("figures/{q}_joint{j}.png")).is_file(), "{q}_joint{j}");
        }
    }
}

/// A 7-joint plant's services refuse a 2-joint controller: the incompatible-types message
/// names both type names, exit 2.
#[test]
fn a_two_joint_controller_and_a_seven_joint_plant_refuse_each_other() {
    let name = stack_name("dof");
    let node = shared_types::stack::create_node(&name, "supervisor").unwrap();
    let _services = shared_types::stack::StackServices::<7>::create(&node, &name).unwrap();
    let controller = PathBuf::from(env!("CARGO_BIN_EXE_supervisor")).with_file_name("controller-proc");
    let o = std::process::Command::new(controller)
        .args(["--name", &name, "--start-timeout", "2", "--scenario"])
        .arg(root().join("scenarios/default.toml"))
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("tsm-rt/StateSample/v2/dof7") && err.contains("tsm-rt/StateSample/v2/dof2"), "{err}");
}
