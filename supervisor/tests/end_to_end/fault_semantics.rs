//! An injected fault means the same in `simulate` as in lockstep: each controller fault kind
//! of the fault matrix, injected into fig3_26 at tick 300, gives `supervisor simulate` and
//! `supervisor run --mode lockstep` the same trace rows, in the contract's ten columns and the
//! plant gate's (fallback, miss, stale, duplicate).
//!
//! The lockstep timeout is 1 s (9 re-sends of a state without its torque, 100 ms apart), and
//! every injected time is at least 50 ms away from a re-send or the timeout, so that the
//! stack's outcome does not hang on its scheduling.

use crate::common;
use common::*;

/// A value lockstep shows: (row, column, value).
type Shows = (usize, &'static str, &'static str);

/// The faults, each with what lockstep shows for it at ticks 300–302, so that a fault without
/// effect cannot pass unnoticed.
const CASES: &[(&str, &[Shows])] = &[
    // Refused by the gate: a non-finite miss with the fallback.
    ("kind = \"nan-torque\"\nticks = 3", &[(300, "miss", "non-finite"), (302, "fallback", "hold")]),
    // No torque: the tick times out.
    ("kind = \"drop-torque\"\nticks = 3", &[(300, "miss", "no-torque"), (302, "fallback", "hold")]),
    // The torque to the state and to each of its 9 re-sends is stale; the tick times out.
    ("kind = \"stale-torque\"\nticks = 3", &[(300, "stale", "10"), (302, "miss", "no-torque")]),
    // The copy is discarded.
    ("kind = \"duplicate-torque\"\nticks = 3", &[(300, "duplicate", "1"), (300, "miss", "none")]),
    // Frozen 1.25 s (125 ticks of 10 ms): tick 300 times out, tick 301 is answered on the
    // re-send after the freeze.
    ("kind = \"freeze-controller\"\nticks = 125", &[(300, "miss", "no-torque"), (301, "miss", "none")]),
    // 250 ms late: the torque answers a state re-sent meanwhile (stale); the re-send's acts.
    ("kind = \"delay-controller\"\nticks = 3\ndelay_us = 250000.0", &[(300, "stale", "1"), (302, "miss", "none")]),
];

/// The columns compared: the contract's ten and the gate's.
const GATE: [&str; 4] = ["fallback", "miss", "stale", "duplicate"];

fn compared(dir: &std::path::Path) -> (Vec<String>, Vec<Vec<String>>) {
    let (header, rows) = trace(dir);
    let mut cols: Vec<usize> = (0..10).collect();
    for c in GATE {
        cols.push(header.iter().position(|h| h == c).unwrap_or_else(|| panic!("{}: no `{c}` column", dir.display())));
    }
    let names = cols.iter().map(|&i| header[i].clone()).collect();
    (names, rows.iter().map(|r| cols.iter().map(|&i| r[i].clone()).collect()).collect())
}

#[test]
fn each_injected_fault_gives_simulate_the_rows_of_lockstep() {
    let _g = serial();
    let base = tmp("fault-semantics");
    // Every case runs; the failures are reported together.
    let mut failures = Vec::new();
    for (i, (fault, shows)) in CASES.iter().enumerate() {
        let dir = base.join(format!("case{i}"));
        std::fs::create_dir_all(&dir).unwrap();
        let extra = format!("[realtime]\nlockstep_timeout_ms = 1000.0\n\n[[fault]]\ntick = 300\n{fault}\n");
        let scenario = scenario_with(&dir, "scenarios/thesis/fig3_26.toml", &extra);
        simulate(&scenario, &dir.join("sim"), &[]);
        let o = supervisor()
            .args(["run", "--mode", "lockstep", "--wait", "sleep", "--no-figures", "--quiet"])
            .args(["--name", &stack_name(&format!("fs{i}")), "--scenario"])
            .arg(&scenario)
            .arg("--out")
            .arg(dir.join("run"))
            .output()
            .unwrap();
        check(&o, &format!("lockstep run with {fault:?}"));
        let (names, sim) = compared(&dir.join("sim"));
        let (_, run) = compared(&dir.join("run"));
        if sim.len() != run.len() {
            failures.push(format!("{fault:?}: {} rows in simulate, {} in lockstep", sim.len(), run.len()));
        }
        if let Some((k, (a, b))) = sim.iter().zip(&run).enumerate().find(|(_, (a, b))| a != b) {
            failures.push(format!("{fault:?}: tick {k} differs in {names:?}:\n  simulate {a:?}\n  lockstep {b:?}"));
        }
        for &(k, col, want) in *shows {
            let c = names.iter().position(|n| n == col).unwrap();
            if run[k][c] != want {
                failures.push(format!("{fault:?}: lockstep's {col} at tick {k} is {}, not {want}", run[k][c]));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The faults that act on a process have no meaning without processes: simulate refuses them
/// (exit 2, naming the fault) and writes nothing.
#[test]
fn simulate_refuses_the_process_faults() {
    let _g = shared();
    let base = tmp("fault-refused");
    use supervisor::simulate::RefusedFault;
    let process = |kind| RefusedFault::Process { index: 0, kind };
    for (i, (fault, refused)) in [
        ("kind = \"kill-controller\"", process("kill-controller")),
        ("kind = \"kill-plant\"", process("kill-plant")),
        ("kind = \"kill-supervisor\"", process("kill-supervisor")),
        ("kind = \"stall-plant\"\nms = 1500", RefusedFault::LongStall { index: 0, ms: 1500.0, limit: 1000.0 }),
    ]
    .iter()
    .enumerate()
    {
        let dir = base.join(format!("case{i}"));
        std::fs::create_dir_all(&dir).unwrap();
        let scenario =
            scenario_with(&dir, "scenarios/thesis/fig3_26.toml", &format!("[[fault]]\ntick = 300\n{fault}\n"));
        let out = dir.join("sim");
        let o = supervisor()
            .args(["simulate", "--no-figures", "--scenario"])
            .arg(&scenario)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        refused_with(&o, &format!("error: {refused}"));
        assert!(!out.join("trace.csv").exists(), "{fault}: output written");
    }
    // A short plant stall pauses the plant in virtual time: the rows are those without it.
    let dir = base.join("stall");
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = scenario_with(
        &dir,
        "scenarios/thesis/fig3_26.toml",
        "[[fault]]\nkind = \"stall-plant\"\ntick = 300\nms = 55\n",
    );
    simulate(&scenario, &dir.join("stalled"), &[]);
    simulate(&root().join("scenarios/thesis/fig3_26.toml"), &dir.join("plain"), &[]);
    assert_eq!(first_ten_columns(&dir.join("stalled")), first_ten_columns(&dir.join("plain")));
}
