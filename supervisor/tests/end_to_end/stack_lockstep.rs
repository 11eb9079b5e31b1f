//! The three-process stack in lockstep: bit-identical to `simulate`, scheduled switches,
//! parallel stacks, allocation accounting, hand-started children, names in use.

use crate::common;
use common::*;

use std::path::{Path, PathBuf};

/// A lockstep run whose children sleep while they wait (they share two cores with other tests).
fn lockstep(scenario: &Path, out: &Path, name: &str) -> Run {
    Run::new(scenario, out, name).lockstep().wait("sleep")
}

fn thesis_files() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> =
        std::fs::read_dir(root().join("scenarios/thesis")).unwrap().map(|e| e.unwrap().path()).collect();
    v.sort();
    v
}

/// Every thesis scenario, four stacks at a time: the first ten columns equal `simulate` byte
/// for byte. This is also the "stacks in parallel under different names" test.
#[test]
fn lockstep_over_ipc_is_bit_identical_to_simulate() {
    let _g = common::shared();
    let files = thesis_files();
    assert_eq!(files.len(), 14);
    let base = tmp("bitident");
    for chunk in files.chunks(4) {
        let handles: Vec<_> = chunk
            .iter()
            .map(|f| {
                let f = f.clone();
                let base = base.clone();
                std::thread::spawn(move || {
                    let stem = f.file_stem().unwrap().to_string_lossy().into_owned();
                    let (sim, run) = (base.join(format!("sim-{stem}")), base.join(format!("run-{stem}")));
                    simulate(&f, &sim, &[]);
                    let o = lockstep(&f, &run, &stack_name(&stem)).output();
                    check(&o, &format!("run {stem}"));
                    assert_eq!(first_ten_columns(&sim), first_ten_columns(&run), "{stem}: trace differs from simulate");
                    let s = summary(&run);
                    assert_eq!(s["deadline_misses"], 0, "{stem}");
                    assert_eq!(s["records_lost"], 0, "{stem}");
                    assert_eq!(s["ticks"], 800, "{stem}");
                })
            })
            .collect();
        for h in handles {
            h.join().unwrap();
        }
    }
}

/// Eight stacks at once under different names do not interfere: each trace is its own case's.
#[test]
fn eight_stacks_in_parallel() {
    let _g = common::shared();
    let files = thesis_files();
    let base = tmp("eight");
    let handles: Vec<_> = files
        .iter()
        .take(8)
        .enumerate()
        .map(|(i, f)| {
            let f = f.clone();
            let base = base.clone();
            std::thread::spawn(move || {
                let (sim, run) = (base.join(format!("sim{i}")), base.join(format!("run{i}")));
                simulate(&f, &sim, &[]);
                check(&lockstep(&f, &run, &stack_name(&format!("p{i}"))).output(), "run");
                assert_eq!(first_ten_columns(&sim), first_ten_columns(&run), "{}", f.display());
            })
        })
        .collect();
    for h in handles {
        h.join().unwrap();
    }
}

/// A scheduled switch in lockstep goes through the controller's switch path and reproduces
/// identically run after run (and equals `simulate`).
#[test]
fn scheduled_switch_reproduces() {
    let _g = common::shared();
    let base = tmp("sched");
    let scenario = root().join("scenarios/default.toml");
    simulate(&scenario, &base.join("sim"), &["duration=5.0"]);
    check(&lockstep(&scenario, &base.join("a"), &stack_name("sa")).set("duration=5.0").output(), "run a");
    check(&lockstep(&scenario, &base.join("b"), &stack_name("sb")).set("duration=5.0").output(), "run b");
    let a = first_ten_columns(&base.join("a"));
    assert_eq!(a, first_ten_columns(&base.join("b")));
    assert_eq!(a, first_ten_columns(&base.join("sim")));
    let s = summary(&base.join("a"));
    let sw = &s["law_switches"][0];
    assert_eq!(sw["tick"], 4000);
    assert_eq!(sw["from"], "ch3");
    assert_eq!(sw["to"], "ch4");
    assert!(sw["torque_jump"][0].as_f64().unwrap().is_finite());
    assert!(sw["max_abs_error_next_1s"][0].as_f64().unwrap() < 0.01);
    let (_, rows) = trace(&base.join("a"));
    assert_eq!(rows[3999][9], "ch3");
    assert_eq!(rows[4000][9], "ch4");
}

/// The children's steady-state loops allocate nothing of their own: every allocation they
/// counted is iceoryx2's one per sample sent (tests/tests/cross/ipc_alloc.rs).
#[test]
fn steady_state_loops_allocate_nothing_of_their_own() {
    let _g = common::shared();
    let base = tmp("alloc");
    let f = root().join("scenarios/thesis/fig4_44.toml");
    check(&lockstep(&f, &base.join("run"), &stack_name("alloc")).output(), "run");
    let s = summary(&base.join("run"));
    for role in ["plant", "controller"] {
        let allocs = s["steady_state_allocations"][role].as_u64().unwrap();
        let sends = s["iceoryx2_sends"][role].as_u64().unwrap();
        assert!(sends > 700, "{role}: {sends}");
        assert_eq!(allocs, sends, "{role}: {allocs} allocations for {sends} iceoryx2 sends");
    }
}

/// A controller started by hand (`--external controller`) joins the stack.
#[test]
fn a_hand_started_controller_joins() {
    let _g = common::shared();
    let base = tmp("external");
    let name = stack_name("ext");
    let f = root().join("scenarios/thesis/fig3_26.toml");
    let child = lockstep(&f, &base.join("run"), &name).args(["--external", "controller"]).spawn();
    // Until its controller comes, the stack answers as starting, its controller's health
    // `starting`. The resolved scenario is in the output directory by then: the supervisor
    // writes it before it creates the services.
    wait_until(&name, "starting, waiting for its hand-started controller", |s| {
        s.state == StackState::Starting && s.health.controller == ProcessHealth::Starting
    });
    let resolved = base.join("run/scenario.toml");
    assert!(resolved.is_file(), "{} is written before the stack answers", resolved.display());
    let controller = PathBuf::from(env!("CARGO_BIN_EXE_supervisor")).with_file_name("controller-proc");
    let c =
        std::process::Command::new(controller).args(["--name", &name, "--scenario"]).arg(&resolved).output().unwrap();
    check(&c, "controller-proc by hand");
    let o = child.wait_with_output().unwrap();
    check(&o, "supervisor with an external controller");
    simulate(&f, &base.join("sim"), &[]);
    assert_eq!(first_ten_columns(&base.join("sim")), first_ten_columns(&base.join("run")));
}

/// A hand-started controller that leaves right after answering the last state, while the
/// supervisor's drain is far behind, ended normally: the run completes without a
/// `controller-died`. The supervisor is held (SIGSTOP) while the plant, stalled for 3 s before
/// tick 100, and the controller run the other 9 900 ticks and exit; when it goes on, more
/// records wait than one drain takes (the join holds 8192), and the controller's ports are
/// gone. Plant and controller are both started by hand, so that the supervisor has no child
/// to reap: the plant counts as running until its last record is taken.
#[test]
fn a_controller_that_leaves_after_the_last_state_while_the_drain_lags_is_no_fault() {
    let _g = common::shared();
    let base = tmp("leaves");
    let name = stack_name("leaves");
    let scenario =
        scenario_with(&base, "scenarios/default.toml", "[[fault]]\nkind = \"stall-plant\"\ntick = 100\nms = 3000.0\n");
    let out = base.join("run");
    let sup = lockstep(&scenario, &out, &name)
        .duration(10.0)
        .set("safety.heartbeat_timeout_ms=120000")
        .args(["--external", "plant", "--external", "controller"])
        .spawn();
    wait_until(&name, "starting, waiting for its hand-started children", |s| s.state == StackState::Starting);
    let resolved = out.join("scenario.toml");
    let by_hand = |bin: &str| {
        std::process::Command::new(PathBuf::from(env!("CARGO_BIN_EXE_supervisor")).with_file_name(bin))
            .args(["--name", &name, "--scenario"])
            .arg(&resolved)
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let controller = by_hand("controller-proc");
    let plant = by_hand("plant-proc");
    // Records 0..=99 are taken; the plant is in its stall before tick 100.
    wait_until_tick(&name, 99);
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(sup.id() as i32, libc::SIGSTOP) };
    let c = controller.wait_with_output().unwrap();
    check(&c, "controller-proc by hand");
    let p = plant.wait_with_output().unwrap();
    check(&p, "plant-proc by hand");
    // SAFETY: as above.
    unsafe { libc::kill(sup.id() as i32, libc::SIGCONT) };
    let o = sup.wait_with_output().unwrap();
    let s = typed_summary(&out);
    assert_eq!(s.ticks, 10_000, "{:?}", s.outcome);
    assert!(faults_of_kind(&s, EpisodeKind::ControllerDied).is_empty(), "{:?}", s.faults);
    assert_eq!((s.outcome.end, s.outcome.fault), (RunEnd::Completed, None));
    check(&o, "supervisor whose controller left after the last state");
}

/// A second stack under a NAME in use is refused with exit 2, and the first runs on until its
/// `stop`.
#[test]
fn a_name_in_use_is_refused() {
    let _g = common::shared();
    let base = tmp("inuse");
    let name = stack_name("inuse");
    let f = root().join("scenarios/standard/fig3_11.toml");
    // The first stack's misses are not what this test is about: with the N-miss policy on, a
    // stall of the machine beside the parallel tests could end it in a safety stop (exit 1)
    // before its `stop`, so the policy is off; its 10 s leave room for the second stack's
    // refusal and the `stop`. Its stderr goes to a file (see `Run::stderr_to`).
    let first_err = base.join("a.stderr");
    let mut first = Run::new(&f, base.join("a"), &name)
        .realtime()
        .wait("sleep")
        .duration(10.0)
        .without_miss_policy()
        .stdio_null()
        .stderr_to(&first_err)
        .spawn();
    wait_until_running(&name);
    let o = lockstep(&f, &base.join("b"), &name).output();
    refused_with(&o, &format!("error: {}", tsm_wire::stack::StackError::NameInUse(name.clone())));
    check(&supervisor().args(["stop", "--name", &name]).output().unwrap(), "stop");
    let status = first.wait().unwrap();
    let first_text = std::fs::read_to_string(&first_err).unwrap_or_default();
    assert!(status.success(), "the first stack ended with {status}:\n{first_text}");
    assert_eq!(summary(&base.join("a"))["ended_by"], "stop command", "{first_text}");
}

/// The quiet supervisor drains only every 100 ms in real time (20 ms in lockstep): at 20 kHz,
/// in lockstep (which runs as fast as the pair can) and in real time (misses allowed, the N-miss
/// policy off), no record is lost, and every tick is in trace.csv; in lockstep every row also
/// has its own diagnostics (the law column), none missing.
#[test]
fn no_record_is_lost_at_20_khz_with_the_longest_drain_interval() {
    // Alone, and its real-time half with the supervisor at normal priority: `auto` beside
    // hybrid children is SCHED_IDLE, and when the pair falls behind at 20 kHz (catching up
    // back to back, both cores busy) an idle supervisor can be starved past the plant's
    // heartbeat timeout ("the plant lost the supervisor"). That is the scheduling's concern;
    // what this test checks is the drain.
    let _g = common::serial();
    let out = tmp("realtime-20khz");
    let f = root().join("scenarios/default.toml");
    let o = Run::new(&f, &out, &stack_name("r20k"))
        .realtime()
        .wait("hybrid")
        .rate(20_000)
        .duration(2.0)
        .without_miss_policy()
        .set("realtime.supervisor_priority=normal")
        .output();
    check(&o, "20 kHz real time");
    let s = summary(&out);
    assert_eq!(s["drain_interval_ms"], 100.0, "{s}");
    assert_eq!(s["records_lost"], 0);
    assert_eq!(s["ticks"], 40_000);
    assert_eq!(trace(&out).1.len(), 40_000);

    let out = tmp("lockstep-20khz");
    let f = root().join("scenarios/default.toml");
    let o = lockstep(&f, &out, &stack_name("l20k")).rate(20_000).duration(3.0).output();
    check(&o, "20 kHz lockstep");
    let s = summary(&out);
    assert_eq!(s["drain_interval_ms"], 20.0, "{s}");
    assert_eq!(s["records_lost"], 0);
    assert_eq!(s["ticks"], 60_000);
    let (header, rows) = trace(&out);
    assert_eq!(rows.len(), 60_000);
    for (k, r) in rows.iter().enumerate().step_by(997) {
        assert!((r[0].parse::<f64>().unwrap() - k as f64 / 20_000.0).abs() < 1e-9, "row {k}: {}", r[0]);
    }
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let (law, branch, fallback) = (col("law"), col("branch"), col("fallback"));
    let without: Vec<usize> = rows.iter().enumerate().filter(|(_, r)| r[law].is_empty()).map(|(k, _)| k).collect();
    assert!(
        without.is_empty(),
        "{} rows without their law, the first {:?}",
        without.len(),
        &without[..without.len().min(5)]
    );
    // A row whose own diagnostics never came carries the last known ones (its branch reads
    // `fallback` though a torque acted), and is counted.
    let without_own = rows.iter().filter(|r| r[fallback] == "none" && r[branch] == "fallback").count();
    assert_eq!(s["diagnostics_missing"], without_own as u64, "{s}");
}

/// A jittered, lossy `[link]` in lockstep over IPC: the plant node emulates it in the same
/// virtual time as `simulate`, so the whole trace, link columns included, matches byte for byte.
#[test]
fn a_link_in_lockstep_is_bit_identical_to_simulate() {
    let _g = common::shared();
    let f = root().join("scenarios/sweeps/thesis_bl.toml");
    let base = tmp("link-lockstep");
    let set = [
        "law=ch4",
        "link.delay_us=20000",
        "link.jitter=uniform",
        "link.jitter_us=15000",
        "link.loss=0.1",
        "link.seed=4",
    ];
    simulate(&f, &base.join("sim"), &set);
    let o = lockstep(&f, &base.join("run"), &stack_name("link")).sets(&set).output();
    check(&o, "run with a link");
    let (h_sim, sim) = trace(&base.join("sim"));
    let (h_run, run) = trace(&base.join("run"));
    let link_cols = ["ua1", "ua2", "age", "lost", "discarded"];
    for c in link_cols {
        assert!(h_sim.iter().any(|h| h == c) && h_run.iter().any(|h| h == c), "{c}");
    }
    assert_eq!(sim.len(), run.len());
    let pick = |h: &[String], rows: &[Vec<String>]| -> Vec<Vec<String>> {
        let idx: Vec<usize> = (0..10).chain(link_cols.iter().map(|c| h.iter().position(|x| x == c).unwrap())).collect();
        rows.iter().map(|r| idx.iter().map(|&i| r[i].clone()).collect()).collect()
    };
    assert_eq!(pick(&h_sim, &sim), pick(&h_run, &run));
    assert_eq!(summary(&base.join("sim"))["link"], summary(&base.join("run"))["link"]);
    // `supervisor summarize` reads the link columns back into the same totals.
    let o = supervisor().args(["summarize", "--no-figures"]).arg(base.join("run")).output().unwrap();
    check(&o, "summarize a linked trace");
    assert_eq!(summary(&base.join("sim"))["link"], summary(&base.join("run"))["link"]);
}

/// The state path (`path = "state"`, `"both"`) in lockstep over IPC: the plant publishes the
/// states as they reach the controller in virtual time and waits for each one's torque; the
/// join takes each row's law output from its own state's diagnostics, which come ticks later.
/// Every column simulate writes matches byte for byte, the law's internals and the NaN `u` of
/// the rows whose state never reached the law included.
#[test]
fn a_state_link_in_lockstep_is_bit_identical_to_simulate() {
    let _g = common::shared();
    let f = root().join("scenarios/sweeps/thesis_bl.toml");
    for path in ["state", "both"] {
        let base = tmp(&format!("state-link-lockstep-{path}"));
        let p = format!("link.path={path}");
        let set = [
            "law=ch4",
            "link.delay_us=10000",
            "link.jitter=uniform",
            "link.jitter_us=15000",
            "link.loss=0.1",
            "link.seed=9",
            &p,
        ];
        simulate(&f, &base.join("sim"), &set);
        let o = lockstep(&f, &base.join("run"), &stack_name("slink")).sets(&set).output();
        check(&o, "run with a state link");
        let (h_sim, sim) = trace(&base.join("sim"));
        let (h_run, run) = trace(&base.join("run"));
        assert_eq!(sim.len(), run.len(), "{path}");
        let idx: Vec<usize> =
            h_sim.iter().map(|c| h_run.iter().position(|x| x == c).unwrap_or_else(|| panic!("{c}"))).collect();
        let nan_rows = sim.iter().filter(|r| r[7] == "NaN").count();
        assert!(nan_rows > 10, "{path}: lost states leave rows without a law output ({nan_rows})");
        for (k, (a, b)) in sim.iter().zip(&run).enumerate() {
            let b: Vec<&String> = idx.iter().map(|&i| &b[i]).collect();
            let a: Vec<&String> = a.iter().collect();
            assert_eq!(a, b, "{path}: row {k}");
        }
        assert_eq!(summary(&base.join("sim"))["link"], summary(&base.join("run"))["link"], "{path}");
        let s = summary(&base.join("run"));
        assert_eq!(s["records_lost"], 0, "{path}: {s}");
    }
}
