//! Faults, injected the way a user would (`[[fault]]` in the scenario): each is detected,
//! answered, and leaves complete, parseable, finite records and no shared-memory files behind.
//! The tests run one at a time (a lock): they share two cores and compare /dev/shm listings.

use crate::common;
use common::*;

use std::collections::BTreeSet;
use std::path::Path;
use std::time::{Duration, Instant};

/// /dev/shm entries of iceoryx2.
fn shm_files() -> BTreeSet<String> {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with("iox2_"))
                .collect()
        })
        .unwrap_or_default()
}

/// Services and nodes of stack `name` that iceoryx2 still lists.
fn leftovers(name: &str) -> Vec<String> {
    use iceoryx2::prelude::*;
    let cfg = tsm_wire::stack::iox_config();
    let prefix = format!("tsm-rt/{name}/");
    let mut out = leftover_services(name);
    let _ = iceoryx2::node::Node::<tsm_wire::stack::Ipc>::list(&cfg, |state| {
        use iceoryx2::node::NodeView;
        let details = match &state {
            NodeState::Alive(v) => v.details().clone(),
            NodeState::Dead(v) => v.details().clone(),
            _ => None,
        };
        if let Some(d) = details {
            if d.name().to_string().starts_with(&prefix) {
                out.push(format!("node {}", d.name()));
            }
        }
        CallbackProgression::Continue
    });
    out
}

/// A run whose fault kills the supervisor, to its end; returns when it ended, after asserting
/// that a signal ended it. Its stdio goes nowhere: the children inherit it, and a pipe would
/// make us wait for them too.
fn run_until_killed(run: Run) -> Instant {
    let status = run.stdio_null().status();
    assert_eq!(status.code(), None, "the supervisor was killed by a signal");
    Instant::now()
}

/// After every fault run: complete and parseable records, nothing non-finite, no leftovers.
fn check_records(out: &Path, name: &str) -> (serde_json::Value, Vec<String>, Vec<Vec<String>>) {
    let s = summary(out);
    let (header, rows) = trace(out);
    assert_eq!(rows.len() as u64, s["ticks"].as_u64().unwrap(), "trace.csv complete up to the last tick");
    for (k, r) in rows.iter().enumerate() {
        assert_eq!(r.len(), header.len(), "row {k} has every column");
        for v in &r[1..9] {
            assert!(v.parse::<f64>().unwrap().is_finite(), "row {k}: non-finite value {v}");
        }
    }
    let left = leftovers(name);
    assert!(left.is_empty(), "iceoryx2 resources of `{name}` left behind: {left:?}");
    (s, header, rows)
}

fn faults_of(s: &serde_json::Value, kind: &str) -> Vec<serde_json::Value> {
    s["faults"].as_array().unwrap().iter().filter(|f| f["kind"] == kind).cloned().collect()
}

/// The controller dies (kill -9) mid-run: the plant holds from the first missed tick, the
/// supervisor detects the death and restarts the controller, which resumes from the last
/// published estimates; with `safe-stop` the arm is brought to rest and the run ends (exit 1).
#[test]
fn controller_death_restart_and_safe_stop() {
    let _g = serial();
    let dir = tmp("fault-ctrl");
    let scenario =
        scenario_with(&dir, "scenarios/standard/fig3_11.toml", "[[fault]]\nkind = \"kill-controller\"\nt = 1.0\n");
    let name = stack_name("kc");
    let o = Run::new(&scenario, dir.join("restart"), &name).rate(200).duration(3.0).output();
    check(&o, "run with a controller death and restart");
    let (s, header, rows) = check_records(&dir.join("restart"), &name);
    let died = faults_of(&s, "controller-died");
    assert_eq!(died.len(), 1, "{}", s["faults"]);
    assert_eq!(died[0]["tick"], 200);
    assert!(died[0]["reaction"].as_str().unwrap().starts_with("restarted"));
    let detection = died[0]["detection_ms"].as_f64().unwrap();
    assert!(detection > 0.0 && detection < 1000.0, "detection {detection} ms");
    let fb = header.iter().position(|h| h == "fallback").unwrap();
    assert_eq!(rows[200][fb], "hold", "the plant holds from the first missed tick");
    // The restarted controller answers again: the torques of the last half of the run act (a
    // tick the machine delayed may still miss, alone).
    let answered = rows[300..].iter().filter(|r| r[fb] == "none").count();
    assert!(
        answered * 10 >= (rows.len() - 300) * 9,
        "the restarted controller answers again: {answered} of the last ticks"
    );
    assert!(s["deadline_misses"].as_u64().unwrap() >= 1);
    assert!(s["max_abs_error_after_2s"][0].as_f64().unwrap() < 0.01, "tracking resumed");
    eprintln!(
        "controller death detected in {detection:.2} ms; {} misses until the restart answered",
        s["deadline_misses"]
    );

    let name = stack_name("kc2");
    let o = Run::new(&scenario, dir.join("safe"), &name)
        .rate(200)
        .duration(3.0)
        .set("safety.on_controller_death=\"safe-stop\"")
        .output();
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
    let (_, header, rows) = check_records(&dir.join("safe"), &name);
    let fault = typed_summary(&dir.join("safe")).outcome.fault;
    assert!(matches!(fault, Some(Fault::ControllerDied { external: false, .. })), "{fault:?}");
    assert!(rows.len() < 600 && rows.len() > 200);
    let fb = header.iter().position(|h| h == "fallback").unwrap();
    assert_eq!(rows.last().unwrap()[fb], "damping", "the arm is brought to rest");
}

/// The plant dies: the supervisor stops the controller, writes everything up to the last
/// tick and exits 1 with the reason.
#[test]
fn plant_death() {
    let _g = serial();
    let dir = tmp("fault-plant");
    let scenario =
        scenario_with(&dir, "scenarios/standard/fig3_11.toml", "[[fault]]\nkind = \"kill-plant\"\nt = 0.5\n");
    let name = stack_name("kp");
    let o = Run::new(&scenario, dir.join("run"), &name).rate(200).duration(3.0).output();
    assert_eq!(o.status.code(), Some(1));
    let (s, _, rows) = check_records(&dir.join("run"), &name);
    assert_eq!(rows.len(), 100, "records up to the last tick before the death");
    assert_eq!(faults_of(&s, "plant-died").len(), 1);
    let fault = typed_summary(&dir.join("run")).outcome.fault;
    assert!(matches!(fault, Some(Fault::PlantDied { tick: 100, .. })), "{fault:?}");
    // The reason, as the terminal gives it: the typed fault's text on a line of its own.
    let err = String::from_utf8_lossy(&o.stderr);
    let said = format!("safety stop: {}", fault.unwrap());
    assert!(err.lines().any(|l| l == said), "no line `{said}` in {err}");
}

/// The supervisor dies (kill -9): plant and controller notice within about a second, bring
/// the arm to rest and exit; the next stack started on the machine removes the stale
/// resources, after which no /dev/shm or iceoryx2 files of the dead stack remain.
#[test]
fn supervisor_death_and_cleanup() {
    let _g = serial();
    let before = shm_files();
    let dir = tmp("fault-sup");
    let scenario =
        scenario_with(&dir, "scenarios/standard/fig3_11.toml", "[[fault]]\nkind = \"kill-supervisor\"\nt = 0.5\n");
    let name = stack_name("ks");
    let start = Instant::now();
    let killed_at = run_until_killed(Run::new(&scenario, dir.join("run"), &name).rate(200).duration(10.0));
    // The children notice and leave.
    let gone_after = children_gone(&name, killed_at, Duration::from_secs(5));
    eprintln!("children left {gone_after:?} after the supervisor's death (run started {:?} before)", killed_at - start);
    assert!(gone_after < Duration::from_millis(2500), "{gone_after:?}");
    // The dead supervisor's resources are stale until the next stack cleans them up.
    let other = stack_name("ks-next");
    let o = Run::new("scenarios/standard/fig3_11.toml", dir.join("next"), &other)
        .lockstep()
        .wait("sleep")
        .duration(0.1)
        .output();
    check(&o, "the next stack");
    let left = leftovers(&name);
    assert!(left.is_empty(), "left behind: {left:?}");
    let after = shm_files();
    let extra: Vec<_> = after.difference(&before).collect();
    assert!(extra.is_empty(), "/dev/shm files left behind: {extra:?}");
}

/// In lockstep the plant waits for room in a full record buffer instead of dropping records
/// (record.rs shows none is lost), but never for a dead supervisor: killed at tick 5000 of a
/// fast 10 kHz lockstep run, the plant fills the buffer, waits at most the heartbeat timeout
/// (1 s), drops records from then on, notices the lost heartbeat and leaves with the controller.
#[test]
fn a_lockstep_plant_does_not_wait_for_a_dead_supervisor() {
    let _g = serial();
    let dir = tmp("fault-sup-lockstep");
    let scenario =
        scenario_with(&dir, "scenarios/standard/fig3_11.toml", "[[fault]]\nkind = \"kill-supervisor\"\nt = 0.5\n");
    let name = stack_name("ksl");
    // Far longer than the test: the run ends by the kill, never by its last tick.
    let run = Run::new(&scenario, dir.join("run"), &name).lockstep().wait("spin").rate(10_000).duration(600.0);
    let killed_at = run_until_killed(run);
    let gone_after = children_gone(&name, killed_at, Duration::from_secs(10));
    eprintln!("lockstep: children left {gone_after:?} after the supervisor's death");
    // Buffer fill (< 1 s at this pace) + the 1 s wait + the 1 s heartbeat timeout + the safe stop.
    assert!(gone_after < Duration::from_secs(5), "{gone_after:?}");
}

/// Late, stale, duplicated and non-finite torques and a hung controller: each counted and
/// answered by the deadline policy; after N consecutive misses the supervisor enforces
/// (switch law here, a safety stop below).
#[test]
fn bad_torques_and_a_hung_controller() {
    let _g = serial();
    let dir = tmp("fault-torques");
    let faults = r#"
[safety]
max_consecutive_misses = 10
on_consecutive_misses = "switch-law"

[[fault]]
kind = "delay-controller"
t = 0.5
ticks = 5
delay_us = 7000.0

[[fault]]
kind = "stale-torque"
t = 1.0
ticks = 3

[[fault]]
kind = "duplicate-torque"
t = 1.5
ticks = 4

[[fault]]
kind = "nan-torque"
t = 2.0
ticks = 2

[[fault]]
kind = "freeze-controller"
t = 2.5
ticks = 40
"#;
    let scenario = scenario_with(&dir, "scenarios/standard/fig3_11.toml", faults);
    let name = stack_name("bt");
    let o = Run::new(&scenario, dir.join("run"), &name).rate(200).duration(4.0).output();
    check(&o, "run with bad torques");
    let (s, header, rows) = check_records(&dir.join("run"), &name);
    for kind in ["deadline-miss", "stale-torque", "duplicate-torque", "non-finite-torque", "consecutive-misses"] {
        assert!(!faults_of(&s, kind).is_empty(), "no {kind} fault in {}", s["faults"]);
    }
    let nf = &faults_of(&s, "non-finite-torque")[0];
    assert_eq!(nf["tick"], 400);
    // Refused: the ticks are misses of kind `non-finite`, on the fallback.
    let miss = header.iter().position(|h| h == "miss").unwrap();
    let fallback = header.iter().position(|h| h == "fallback").unwrap();
    for k in [400, 401] {
        assert_eq!((rows[k][miss].as_str(), rows[k][fallback].as_str()), ("non-finite", "hold"), "row {k}");
    }
    let stale = header.iter().position(|h| h == "stale").unwrap();
    assert!(rows[200..205].iter().any(|r| r[stale] != "0"), "stale torques counted at the ticks they arrived");
    // Switched, not stopped: the run completed, and its first law switch, to ch4, came after
    // the streak began.
    let cm = &faults_of(&s, "consecutive-misses")[0];
    let typed = typed_summary(&dir.join("run"));
    assert_eq!((typed.outcome.end, &typed.outcome.fault), (RunEnd::Completed, &None));
    let first = &typed.law_switches[0];
    assert_eq!(first.to, LawId::Ch4, "the supervisor enforced the switch");
    assert!(first.tick > cm["tick"].as_u64().unwrap(), "{first:?} after {cm}");
    assert!(s["deadline_misses"].as_u64().unwrap() >= 40);
    // The terminal: per-tick faults in at most one WARN line per second (the first at once),
    // whose counts add up to exactly what summary.json counts.
    let stderr = String::from_utf8_lossy(&o.stderr);
    let (mut misses, mut stale, mut duplicate, mut lines) = (0u64, 0u64, 0u64, 0usize);
    for line in stderr.lines().filter(|l| l.contains("WARN")) {
        let Some(i) = line.find(" deadline miss(es), ") else { continue };
        let number_before = |end: usize| -> u64 {
            let head = &line[..end];
            let start = head.rfind(|c: char| !c.is_ascii_digit()).map_or(0, |p| p + 1);
            head[start..].parse().unwrap_or_else(|_| panic!("no count in {line:?}"))
        };
        let j = line.find(" stale torque(s), ").unwrap();
        let k = line.find(" duplicate torque(s)").unwrap();
        misses += number_before(i);
        stale += number_before(j);
        duplicate += number_before(k);
        lines += 1;
    }
    assert!(stderr.contains("first fault of the run: "), "{stderr}");
    assert_eq!(misses, s["deadline_misses"].as_u64().unwrap(), "{stderr}");
    assert_eq!(stale, s["stale_torques"].as_u64().unwrap(), "{stderr}");
    assert_eq!(duplicate, s["duplicate_torques"].as_u64().unwrap(), "{stderr}");
    assert!((2..=8).contains(&lines), "{lines} count lines over a 4 s run:\n{stderr}");
    let per_tick = stderr.lines().filter(|l| l.contains("WARN") && l.contains(": deadline-miss:")).count();
    assert!(per_tick <= 1, "per-tick deadline-miss lines at info:\n{stderr}");

    // The same hang with the default reaction: a safety stop, exit 1.
    let scenario = scenario_with(
        &dir,
        "scenarios/standard/fig3_11.toml",
        "[safety]\nmax_consecutive_misses = 10\n[[fault]]\nkind = \"freeze-controller\"\nt = 1.0\nticks = 60\n",
    );
    let name = stack_name("bt2");
    let o = Run::new(&scenario, dir.join("stop"), &name).rate(200).duration(4.0).output();
    assert_eq!(o.status.code(), Some(1));
    let (s, _, _) = check_records(&dir.join("stop"), &name);
    let fault = typed_summary(&dir.join("stop")).outcome.fault;
    assert_eq!(fault, Some(Fault::ConsecutiveMisses { max: 10, from_tick: 200 }));
    assert_eq!(faults_of(&s, "consecutive-misses")[0]["tick"], 200);
}

/// Envelopes: leaving the joint-velocity limit triggers the safe stop (exit 1).
#[test]
fn leaving_the_envelope_stops_safely() {
    let _g = serial();
    let dir = tmp("fault-env");
    // Starting off the reference, the arm moves faster than 0.3 rad/s within the first second.
    let scenario = scenario_with(&dir, "scenarios/standard/fig3_14.toml", "[limits]\nqd_max = 0.3\n");
    let name = stack_name("env");
    let o = Run::new(&scenario, dir.join("run"), &name).rate(200).duration(4.0).output();
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
    let (s, header, rows) = check_records(&dir.join("run"), &name);
    let env = faults_of(&s, "envelope");
    assert_eq!(env.len(), 1, "{}", s["faults"]);
    let fault = typed_summary(&dir.join("run")).outcome.fault;
    assert!(matches!(fault, Some(Fault::EnvelopeLeft { .. })), "{fault:?}");
    let fb = header.iter().position(|h| h == "fallback").unwrap();
    assert_eq!(rows.last().unwrap()[fb], "damping");
    assert!(rows.len() < 800);

    // The joint-angle limit: q1 starts at 0.4 rad and rises towards the reference (1.25 rad).
    let scenario =
        scenario_with(&dir, "scenarios/standard/fig3_14.toml", "[limits]\nq_min = [-1.0, -1.0]\nq_max = [0.6, 3.0]\n");
    let name = stack_name("env-q");
    let o = Run::new(&scenario, dir.join("q"), &name).rate(200).duration(4.0).output();
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
    let (s, header, rows) = check_records(&dir.join("q"), &name);
    let env = faults_of(&s, "envelope");
    assert_eq!(env.len(), 1, "{}", s["faults"]);
    let k = env[0]["tick"].as_u64().unwrap() as usize;
    let q1 = header.iter().position(|h| h == "q1").unwrap();
    assert!(rows[k][q1].parse::<f64>().unwrap() > 0.6, "detected at the tick the state left the envelope");
    assert!(rows[k - 1][q1].parse::<f64>().unwrap() <= 0.6);
}

/// Bad input: contradictory scenarios, a second stack under a used NAME (see
/// stack_lockstep.rs), CLI verbs aimed at no stack (stack_realtime.rs), processes built with
/// different sample types, and a full /dev/shm: exit 2 (or 1 for a child) with a message that
/// names what and where.
#[test]
fn bad_input_is_refused_clearly() {
    let _g = serial();
    let dir = tmp("badinput");
    // Exactly `error: FILE:LINE:COL: key `KEY`: REASON` (the position where the key has one; a
    // trailing `…` stands for serde's list of the variants).
    for (extra, message) in [
        (
            "[realtime]\ndeadline_us = 5000.0\n",
            "key `realtime.deadline_us`: the deadline (5000 µs) is longer than the tick (1000 µs)",
        ),
        ("[limits]\nq_min = [0.5, 0.0]\n", "key `plant.q0`: the initial state is outside the joint-angle limits"),
        (
            "[[fault]]\nkind = \"delay-controller\"\nt = 1.0\n",
            "key `fault[0].delay_us`: delay-controller needs `delay_us`",
        ),
        ("[[fault]]\nkind = \"explode\"\nt = 1.0\n", "key `fault[0].kind`: unknown variant `explode`, …"),
    ] {
        let scenario = scenario_with(&dir, "scenarios/standard/fig3_11.toml", extra);
        let o = Run::new(&scenario, dir.join("o"), &stack_name("bad")).output();
        assert_eq!(o.status.code(), Some(2), "{extra}");
        let err = String::from_utf8_lossy(&o.stderr);
        let said = err.trim_end();
        let rest = said.strip_prefix(&format!("error: {}", scenario.display())).unwrap_or_else(|| panic!("{said}"));
        // `:LINE:COL` where the key has a position.
        let position = rest.split(": ").next().unwrap_or_default();
        let numbers: Vec<&str> = position.split(':').skip(1).collect();
        assert!(
            position.is_empty() || (numbers.len() == 2 && numbers.iter().all(|n| n.parse::<u32>().is_ok())),
            "{extra}: {said}"
        );
        let reason = &rest[position.len()..];
        match message.strip_suffix('…') {
            Some(head) => assert!(reason.starts_with(&format!(": {head}")), "{extra}: {said}"),
            None => assert_eq!(reason, format!(": {message}"), "{extra}"),
        }
    }
    let o = Run::new("scenarios/default.toml", dir.join("o"), "bad/name").output();
    assert_eq!(o.status.code(), Some(2));
    let o = Run::new("scenarios/default.toml", dir.join("o"), &stack_name("rate")).rate(0).output();
    refused_with(&o, "error: --rate: must be a positive number of Hz, got 0");
}

/// A peer built with different sample types is refused with a message naming both.
#[test]
fn different_sample_types_are_refused() {
    use iceoryx2::prelude::*;
    let _g = serial();
    /// A state sample of an incompatible build.
    #[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
    #[type_name("tsm-rt/StateSample/v0")]
    #[repr(C)]
    struct OldState {
        tick: u64,
        q: [f64; 2],
    }
    let name = stack_name("types");
    let node = tsm_wire::stack::create_node(&name, "supervisor").unwrap();
    let names = tsm_wire::ipc::ServiceNames::of(&name);
    let _state = node
        .service_builder(&ServiceName::new(&names.state).unwrap())
        .publish_subscribe::<OldState>()
        .create()
        .unwrap();
    let o = start_alone("plant-proc", &name);
    let refused = tsm_wire::stack::StackError::IncompatibleTypes {
        service: names.state.clone(),
        ours: "tsm-rt/StateSample/v5/dof2".into(),
        theirs: "tsm-rt/StateSample/v0".into(),
    };
    refused_with(&o, &format!("plant-proc: error: {refused}"));
}

/// A full /dev/shm: inside a private mount namespace with a 256 KiB tmpfs on /dev/shm the
/// stack cannot create its services, and says so (exit 2), instead of crashing.
#[test]
fn a_full_dev_shm_is_reported() {
    let _g = serial();
    let probe = std::process::Command::new("unshare").args(["-m", "true"]).output();
    assert!(
        probe.as_ref().is_ok_and(|o| o.status.success()),
        "this test needs `unshare -m` (util-linux, root): {probe:?}"
    );
    let dir = tmp("fullshm");
    let run = Run::new("scenarios/default.toml", dir.join("o"), &stack_name("shm")).command();
    let script = format!("mount -t tmpfs -o size=256k tmpfs /dev/shm && exec {}", shell_line(&run));
    let o = std::process::Command::new("unshare").args(["-m", "sh", "-c", &script]).output().unwrap();
    // docs/faults.md quotes this message: `not enough shared memory for the stack: /dev/shm has 0.2
    // MiB free, a stack needs about 38.1 MiB (free some: `df -h /dev/shm`)`.
    let (head, tail) =
        ("error: not enough shared memory for the stack: /dev/shm has ", " MiB (free some: `df -h /dev/shm`)");
    refused_like(&o, &format!("{head}…{tail}"));
    let err = String::from_utf8_lossy(&o.stderr);
    let sizes = err.trim_end().strip_prefix(head).and_then(|m| m.strip_suffix(tail)).unwrap();
    let (free, need) = sizes.split_once(" MiB free, a stack needs about ").unwrap_or_else(|| panic!("{err}"));
    let (free, need): (f64, f64) = (free.parse().unwrap(), need.parse().unwrap());
    assert!(free < need, "{err}");
}

/// The overrun policy: the plant stalls 55 ms at tick 50 of a 100 Hz run
/// (5.5 periods). `skip`: the missed ticks are advanced with the fallback, counted as misses
/// and as one stall event, and the ticks after it are on time again. `catch-up`: no tick is
/// skipped; the missed ones run back to back, each late by more than a period.
#[test]
fn a_plant_stall_is_skipped_or_caught_up() {
    let _g = serial();
    let dir = tmp("stall");
    let scenario =
        scenario_with(&dir, "scenarios/default.toml", "[[fault]]\nkind = \"stall-plant\"\nt = 0.5\nms = 55\n");
    let period_ns = 10_000_000_u64;
    let lateness = |rows: &[Vec<String>], header: &[String]| -> Vec<u64> {
        let at = header.iter().position(|h| h == "lateness_ns").unwrap();
        rows.iter().map(|r| r[at].parse().unwrap()).collect()
    };

    let name = stack_name("skip");
    let out = dir.join("skip");
    let o = Run::new(&scenario, &out, &name).rate(100).duration(1.5).set("realtime.overrun=skip").output();
    check(&o, "run with a plant stall, skip");
    let (s, header, rows) = check_records(&out, &name);
    assert_eq!(s["overrun"], "skip");
    let stalls = s["stalls"].as_array().unwrap();
    assert_eq!(s["stall_count"].as_u64().unwrap(), stalls.len() as u64, "every event kept (far below the bound)");
    let sum: u64 = stalls.iter().map(|e| e["ticks_skipped"].as_u64().unwrap()).sum();
    assert_eq!(s["ticks_skipped"].as_u64().unwrap(), sum);
    let ours: Vec<_> = stalls.iter().filter(|e| e["tick"] == 50).collect();
    assert_eq!(ours.len(), 1, "the stall is one event: {stalls:?}");
    let skipped = ours[0]["ticks_skipped"].as_u64().unwrap();
    // ⌊(55 ms + wake-up delay) / 10 ms⌋: 5 unless the machine added 5 ms more.
    assert!((5..=6).contains(&skipped), "{stalls:?}");
    assert!(ours[0]["duration_ms"].as_f64().unwrap() >= 55.0, "{stalls:?}");
    assert!(s["deadline_misses"].as_u64().unwrap() >= sum, "skipped ticks are misses");
    let late = lateness(&rows, &header);
    let miss = header.iter().position(|h| h == "miss").unwrap();
    for (k, row) in rows.iter().enumerate().skip(50).take(skipped as usize) {
        assert_eq!(row[miss], "skipped", "skipped tick {k} is a miss with a row of its own, marked");
    }
    let marked = rows.iter().filter(|r| r[miss] == "skipped").count() as u64;
    assert_eq!(marked, sum, "trace.csv marks exactly the ticks summary.json counts as skipped");
    summarize_gives_the_same_stalls(&out, &s);
    // The tick the plant resumed at is due at the wake-up: on time, as are the ones after it
    // (apart from any other stall the machine caused, each its own event).
    let resumed = 50 + skipped as usize;
    assert!(late[resumed] < period_ns, "tick {resumed} late by {} ns", late[resumed]);
    let other_stalls = stalls.len() - 1;
    let late_after = late[resumed..].iter().filter(|&&l| l > period_ns).count();
    assert!(late_after <= other_stalls * 10, "{late_after} ticks a period late after the stall");

    let name = stack_name("catchup");
    let out = dir.join("catch-up");
    let o = Run::new(&scenario, &out, &name).rate(100).duration(1.5).set("realtime.overrun=catch-up").output();
    check(&o, "run with a plant stall, catch-up");
    let (s, header, rows) = check_records(&out, &name);
    assert_eq!(s["overrun"], "catch-up");
    assert_eq!(s["ticks_skipped"].as_u64(), Some(0));
    let late = lateness(&rows, &header);
    // Ticks 50..=54 all run, back to back, each still more than a period behind.
    for (k, l) in late.iter().enumerate().take(55).skip(50) {
        assert!(*l > period_ns, "tick {k} late by {l} ns only");
    }
    assert!(late[50] >= 55_000_000, "the stall shows as the first late tick's lateness: {}", late[50]);
    // Under catch-up the stall is an event too: its first tick, how late the plant woke, and
    // the ticks run more than a period behind until the schedule was met again.
    let stalls = s["stalls"].as_array().unwrap();
    let ours: Vec<_> = stalls.iter().filter(|e| e["tick"] == 50).collect();
    assert_eq!(ours.len(), 1, "the stall is one event: {stalls:?}");
    assert_eq!(ours[0]["ticks_skipped"], 0);
    assert_eq!(ours[0]["duration_ms"].as_f64().unwrap(), late[50] as f64 / 1e6);
    let caught_up = late.iter().skip(50).take_while(|&&l| l > period_ns).count() as u64;
    assert!(caught_up >= 5, "{caught_up}");
    assert_eq!(ours[0]["ticks_caught_up"].as_u64(), Some(caught_up), "{stalls:?}");
    let all_late = late.iter().filter(|&&l| l > period_ns).count() as u64;
    assert_eq!(s["ticks_caught_up"].as_u64(), Some(all_late));
    assert_eq!(s["stall_count"].as_u64().unwrap(), stalls.len() as u64);
    summarize_gives_the_same_stalls(&out, &s);
}

/// `supervisor summarize` rebuilds the stalls from trace.csv (its `miss` = `skipped` and its
/// `lateness_ns`) as the run counted them from the records.
fn summarize_gives_the_same_stalls(out: &std::path::Path, s: &serde_json::Value) {
    let o = supervisor().args(["summarize", "--no-figures"]).arg(out).output().unwrap();
    check(&o, "summarize");
    let again: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for key in ["stalls", "stall_count", "ticks_skipped", "ticks_caught_up"] {
        assert_eq!(again[key], s[key], "{key}");
    }
}

/// Fields of /proc/PID/stat after the command name: (ppid, nice, policy).
fn proc_sched(pid: u32) -> Option<(u32, i64, u32)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let f: Vec<&str> = stat[stat.rfind(')')? + 2..].split_whitespace().collect();
    Some((f.get(1)?.parse().ok()?, f.get(16)?.parse().ok()?, f.get(38)?.parse().ok()?))
}

/// A command as one `sh` line, each word in single quotes.
fn shell_line(c: &std::process::Command) -> String {
    std::iter::once(c.get_program())
        .chain(c.get_args())
        .map(|w| format!("'{}'", w.to_string_lossy().replace('\'', "'\\''")))
        .collect::<Vec<_>>()
        .join(" ")
}

fn children_of(pid: u32) -> Vec<u32> {
    std::fs::read_dir("/proc")
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok())
        .filter(|&p| proc_sched(p).is_some_and(|(ppid, _, _)| ppid == pid))
        .collect()
}

/// The supervisor's priority: its watch loop runs SCHED_IDLE or at nice 19 when asked (and
/// SCHED_IDLE under `auto` beside hybrid children), as the kernel shows it from outside (/proc)
/// and as summary.json reports it; its children, the controller restarted after a crash
/// included, are not SCHED_IDLE and keep the nice value of whoever started the supervisor.
#[test]
fn the_supervisor_runs_low_and_its_children_do_not() {
    let _g = serial();
    const SCHED_IDLE: u32 = 5;
    let own_nice = proc_sched(std::process::id()).unwrap().1;
    let dir = tmp("prio");
    let scenario =
        scenario_with(&dir, "scenarios/standard/fig3_11.toml", "[[fault]]\nkind = \"kill-controller\"\nt = 1.0\n");
    // `auto` (the default) beside hybrid children (the scenario's waits) is idle.
    for (priority, policy, nice) in [("idle", "idle", own_nice), ("nice19", "other", 19), ("auto", "idle", own_nice)] {
        let name = stack_name(&format!("prio-{priority}"));
        let out = dir.join(priority);
        let mut child = Run::new(&scenario, &out, &name)
            .rate(200)
            .duration(3.0)
            .args(["--supervisor-priority", priority])
            .stdio_null()
            .spawn();
        let pid = child.id();
        let mut seen_supervisor = None;
        let mut seen_children = std::collections::BTreeMap::new();
        // The children are sampled every 100 ms (a sampling interval, not a wait) until the run
        // ends, which catches the controller killed at 1 s and its replacement. The watch loop
        // lowers itself before the ready handshake: once the stack says it runs, the
        // supervisor's scheduling is the one it keeps, and it is sampled then.
        while child.try_wait().unwrap().is_none() {
            for c in children_of(pid) {
                if let Some((_, n, p)) = proc_sched(c) {
                    seen_children.insert(c, (n, p));
                }
            }
            if seen_supervisor.is_none() && status(&name).is_ok_and(|s| s.state == StackState::Running) {
                seen_supervisor = proc_sched(pid).map(|(_, n, p)| (n, p));
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let status = child.wait().unwrap();
        // Plant, controller and the restarted controller.
        assert!(seen_children.len() >= 3, "{priority}: children seen {seen_children:?}");
        for (c, (n, p)) in &seen_children {
            assert_ne!(*p, SCHED_IDLE, "{priority}: child {c} runs SCHED_IDLE");
            assert_eq!(*n, own_nice, "{priority}: child {c} runs at nice {n}");
        }
        assert!(status.success(), "{priority}: the run failed ({status})");
        let s = summary(&out);
        let sup = &s["supervisor_sched"];
        assert_eq!(sup["requested"], priority);
        assert_eq!((sup["policy"].as_str().unwrap(), sup["nice"].as_i64().unwrap()), (policy, nice), "{sup}");
        let (n, p) = seen_supervisor.expect("the supervisor was sampled while it ran");
        assert_eq!(p == SCHED_IDLE, policy == "idle", "{priority}: /proc shows policy {p}, summary.json {sup}");
        assert_eq!(n, nice, "{priority}: /proc shows nice {n}, summary.json {sup}");
        let restarted = s["rt"]["controller"]["pid"].as_u64().unwrap() as u32;
        assert!(seen_children.contains_key(&restarted), "the restarted controller's pid is reported");
        assert_eq!(faults_of(&s, "controller-died").len(), 1);
        for role in ["plant", "controller"] {
            let rt = &s["rt"][role];
            assert_eq!((rt["policy"].as_str(), rt["nice"].as_i64()), (Some("other"), Some(own_nice)), "{role}: {rt}");
        }
    }
}
