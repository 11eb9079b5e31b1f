//! Any arm through the stack: URDF arms of 6 and 7 joints in lockstep (≡ `simulate` byte for
//! byte) and in real time, and sample types that carry the DOF.

use crate::common;
use common::*;

use std::path::Path;

/// The columns `simulate` writes (t, qr, q, e, u, law, qd, s, estimates, branch, saturated),
/// as text lines.
fn simulate_columns(dir: &Path, n: usize) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
    text.lines().map(|l| l.split(',').take(n).collect::<Vec<_>>().join(",")).collect()
}

/// URDF arms in lockstep over IPC, UR5 and Panda, both laws, with and without a boundary layer:
/// equal to `simulate` in every column `simulate` writes, byte for byte.
#[test]
fn urdf_arms_in_lockstep() {
    let _g = serial();
    let base = tmp("robots-lockstep");
    let handles: Vec<_> = ["ur5_ch3_bl", "ur5_ch4", "panda_ch4_bl", "panda_ch3"]
        .into_iter()
        .map(|stem| {
            let base = base.clone();
            std::thread::spawn(move || {
                let f = root().join(format!("scenarios/robots/{stem}.toml"));
                let (sim, out) = (base.join(format!("sim-{stem}")), base.join(format!("run-{stem}")));
                simulate(&f, &sim, &["duration=2.0"]);
                let o = Run::new(&f, &out, &stack_name(stem)).lockstep().wait("sleep").duration(2.0).output();
                check(&o, stem);
                let dof = if stem.starts_with("ur5") { 6 } else { 7 };
                let (header, _) = trace(&sim);
                assert_eq!(header.len(), 4 * dof + 2 + 2 * dof + 12, "{stem}: {header:?}");
                assert_eq!(header[1], "qr1");
                assert_eq!(header[4 * dof + 1], "law");
                let (a, b) = (simulate_columns(&sim, header.len()), simulate_columns(&out, header.len()));
                assert_eq!(a.len(), 2001, "{stem}");
                assert_eq!(b.len(), 2001, "{stem}");
                assert_eq!(a, b, "{stem}: lockstep differs from simulate");
                let s = summary(&out);
                assert_eq!(s["dof"], dof, "{stem}");
                assert_eq!(s["max_abs_torque"].as_array().unwrap().len(), dof, "{stem}");
                assert_eq!(s["deadline_misses"], 0, "{stem}");
                assert_eq!(s["records_lost"], 0, "{stem}");
                // Zero heap allocations of tsm-rt's own per tick for N = 6, 7: every one the
                // children counted is iceoryx2's one per sample sent.
                for role in ["plant", "controller"] {
                    let allocs = s["steady_state_allocations"][role].as_u64().unwrap();
                    let sends = s["iceoryx2_sends"][role].as_u64().unwrap();
                    assert!(sends > 1900, "{stem} {role}: {sends}");
                    assert_eq!(allocs, sends, "{stem} {role}: {allocs} allocations for {sends} sends");
                }
            })
        })
        .collect();
    for h in handles {
        h.join().unwrap();
    }
}

/// UR5 and Panda at 1 kHz in real time for 3 s: each run completes and reports its
/// latencies; the figures have one file per joint and quantity.
#[test]
fn ur5_and_panda_realtime_1khz_complete() {
    // Not beside the lockstep runs of this file, whose spinning children take both cores.
    let _g = serial();
    // A failed try that the VM stalled into the safety policy's 100 consecutive misses (a
    // starved machine has given a safety stop at tick 810 after 595 misses, worst tick
    // lateness 12.6 ms, where a quiet run misses 11 to 22 ticks) or into the plant's heartbeat
    // timeout on the supervisor, or in which the plant was held off its core for more than
    // MACHINE_STALL_TICKS ticks at once, is the machine's, not the stack's: it is run again,
    // three tries in all, and the last is judged (`common::tries`). Any other failure, and
    // every check below, is judged on the first try that was not spoiled (or the last).
    for (stem, dof) in [("ur5_ch3_bl", 6), ("panda_ch4_bl", 7)] {
        let out = tmp(&format!("robots-rt-{stem}"));
        let (c, s) = tries(3, |n| {
            let c = Run::new(format!("scenarios/robots/{stem}.toml"), &out, &stack_name(&format!("rt-{stem}-{n}")))
                .duration(3.0)
                .figures()
                .output();
            let s = summary(&out);
            eprintln!(
                "{stem} 1 kHz real time, try {n}: exit {:?}, misses {}, round trip {}, compute {}",
                c.status.code(),
                s["deadline_misses"],
                s["latency_ns"],
                s["compute_ns"]
            );
            let long = machine_stalls(&s);
            // The safety stops that a starved machine causes: the N-miss policy, and the plant's
            // heartbeat timeout on a supervisor that got no CPU (beside a build: "the plant lost
            // the supervisor at tick 1636").
            let starved = matches!(
                typed_summary(&out).outcome.fault,
                Some(Fault::ConsecutiveMisses { .. } | Fault::SupervisorLost { .. })
            );
            let spoiled = if c.status.success() {
                None
            } else if starved {
                Some(format!("a safety stop of a starved machine: {}", s["safety_stop"]))
            } else if !long.is_empty() {
                Some(format!("the plant stalled: {long:?}"))
            } else {
                None
            };
            ((c, s), spoiled)
        });
        assert_eq!(c.status.code(), Some(0), "{stem}: {}", String::from_utf8_lossy(&c.stderr));
        assert_eq!(s["ticks"], 3000, "{stem}");
        assert_eq!(s["run_mode"], "realtime");
        check_percentiles(&s, "latency_ns", stem);
        check_percentiles(&s, "compute_ns", stem);
        for j in 1..=dof {
            for q in ["tracking", "error", "torque"] {
                assert!(out.join(format!("figures/{q}_joint{j}.png")).is_file(), "{stem}: {q}_joint{j}");
            }
        }
        assert!(!out.join(format!("figures/tracking_joint{}.png", dof + 1)).exists());
    }
}

/// Fault injection on a 6-joint arm: NaN torques for 3 ticks are refused (fallback, counted),
/// and a killed controller is restarted with the estimates of its last torque.
#[test]
fn faults_on_a_six_joint_arm() {
    let _g = serial();
    let dir = tmp("robots-faults");
    let f = dir.join("ur5_faults.toml");
    let text = std::fs::read_to_string(root().join("scenarios/robots/ur5_ch4_bl.toml")).unwrap();
    let urdf = root().join("robots/ur5/ur5_robot.urdf");
    let text = text.replace("../../robots/ur5/ur5_robot.urdf", urdf.to_str().unwrap());
    std::fs::write(
        &f,
        format!("{text}\n[[fault]]\nkind = \"nan-torque\"\nt = 0.5\nticks = 3\n\n[[fault]]\nkind = \"kill-controller\"\nt = 1.0\n"),
    )
    .unwrap();
    let out = dir.join("run");
    let c = Run::new(&f, &out, &stack_name("ur5f")).rate(200).duration(2.0).output();
    assert_eq!(c.status.code(), Some(0), "{}", String::from_utf8_lossy(&c.stderr));
    let s = summary(&out);
    let kinds: Vec<&str> = s["faults"].as_array().unwrap().iter().map(|f| f["kind"].as_str().unwrap()).collect();
    assert!(kinds.contains(&"controller-died"), "{kinds:?}");
    assert_eq!(s["ticks"], 400);
    let (h, rows) = trace(&out);
    // The NaN torques answer the states of ticks 100–102 (t = 0.5 s at 200 Hz). Each of those
    // ticks is a miss and applies the fallback: `non-finite` where its NaN torque came in
    // time; one that came after its tick is discarded as stale, and its tick is a `no-torque`
    // miss (seen once at 20–24 % steal: 2 of the 3 counted non-finite). The summary counts
    // the `non-finite` rows.
    let miss = h.iter().position(|c| c == "miss").unwrap();
    let fallback = h.iter().position(|c| c == "fallback").unwrap();
    for r in &rows[100..103] {
        assert!(["non-finite", "no-torque"].contains(&r[miss].as_str()), "t = {}: miss {}", r[0], r[miss]);
        assert_ne!(r[fallback], "none", "t = {}", r[0]);
    }
    let non_finite = rows.iter().filter(|r| r[miss] == "non-finite").count();
    assert_eq!(s["misses_non_finite"], non_finite as u64, "{s}");
    let late = rows[100..103].iter().filter(|r| r[miss] == "no-torque").count();
    assert_eq!(non_finite + late, 3, "non-finite misses outside ticks 100–102: {non_finite} refused, {late} late");
    assert!(rows.iter().all(|r| r[1..25].iter().all(|v| v.parse::<f64>().is_ok_and(f64::is_finite))));
}

/// A 7-joint plant's services refuse a 2-joint controller: the incompatible-types message
/// names both type names, exit 2.
#[test]
fn a_two_joint_controller_and_a_seven_joint_plant_refuse_each_other() {
    let _g = common::shared();
    let name = stack_name("dof");
    let node = tsm_wire::stack::create_node(&name, "supervisor").unwrap();
    let _services = tsm_wire::stack::StackServices::<7>::create(&node, &name).unwrap();
    let o = start_alone("controller-proc", &name);
    let refused = tsm_wire::stack::StackError::IncompatibleTypes {
        service: tsm_wire::ipc::ServiceNames::of(&name).state,
        ours: "tsm-rt/StateSample/v5/dof2".into(),
        theirs: "tsm-rt/StateSample/v5/dof7".into(),
    };
    refused_with(&o, &format!("controller-proc: error: {refused}"));
}
