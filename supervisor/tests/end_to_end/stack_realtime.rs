//! The stack on the wall clock: a 1 kHz run, a live switch, the CLI verbs against a running
//! stack and against none. These tests share the machine's two cores, so they run one at a
//! time (a lock), and they assert behaviour, never speed.

use crate::common;
use common::*;

use std::path::Path;
use std::time::{Duration, Instant};

/// A real-time run. These tests look at misses, not at their enforcement (faults.rs does): a
/// stall of the machine must not end the run, so the N-miss policy is off.
fn realtime(scenario: impl AsRef<Path>, out: &Path, name: &str) -> Run {
    Run::new(scenario, out, name).realtime().without_miss_policy()
}

/// 1 kHz for 3 s on the standard arm: it finishes and reports its percentiles; without misses
/// its trace equals `simulate` bit for bit, with misses each one is counted and shows in the
/// trace's fallback column.
#[test]
fn realtime_1khz_run_reports_and_keeps_the_math() {
    let _g = serial();
    let base = tmp("rt1k");
    let name = stack_name("rt1k");
    let o = realtime("scenarios/standard/fig3_11.toml", &base.join("run"), &name).rate(1000).duration(3.0).output();
    check(&o, "realtime run");
    let s = summary(&base.join("run"));
    assert_eq!(s["ticks"], 3000);
    for key in ["latency_ns", "tick_jitter_ns", "compute_ns"] {
        check_percentiles(&s, key, "summary.json");
    }
    assert!(s["latency_ns"]["p50"].as_u64().unwrap() > 0);
    assert!(s["safety_stop"].is_null());
    // Hybrid children (the scenario's waits) and `auto`: an idle supervisor, no windows.
    assert_eq!(s["supervisor_sched"]["policy"], "idle");
    assert_eq!(s["supervisor_slicing"]["on"], false, "{}", s["supervisor_slicing"]);
    let misses = s["deadline_misses"].as_u64().unwrap();
    let (header, rows) = trace(&base.join("run"));
    let fb = header.iter().position(|h| h == "fallback").unwrap();
    let miss = header.iter().position(|h| h == "miss").unwrap();
    let fallback_rows = rows.iter().filter(|r| r[fb] != "none").count() as u64;
    let miss_rows = rows.iter().filter(|r| r[miss] != "none").count() as u64;
    assert_eq!(fallback_rows, misses, "every miss shows in the trace");
    assert_eq!(miss_rows, misses);
    for r in &rows {
        for v in &r[1..9] {
            assert!(v.parse::<f64>().unwrap().is_finite());
        }
    }
    eprintln!(
        "1 kHz realtime: {misses} misses; round trip p50 {} ns p99 {} ns; lateness p99 {} ns",
        s["latency_ns"]["p50"], s["latency_ns"]["p99"], s["tick_jitter_ns"]["p99"]
    );
    if misses == 0 {
        simulate(&root().join("scenarios/standard/fig3_11.toml"), &base.join("sim"), &["ticks=3000"]);
        assert_eq!(
            first_ten_columns(&base.join("sim")),
            first_ten_columns(&base.join("run")),
            "timing changed the math"
        );
    }
}

/// Beside spinning children `auto` keeps the supervisor at normal priority, so it works only
/// in each tick's window (a quarter to three quarters of the period after the tick is due):
/// summary.json says so, the loop napped between windows (200 records of a 20 ms interval at
/// 10 kHz take longer than one 50 µs window), its stretches of work are window-sized (without
/// windows each would be a whole interval's records, hundreds of µs), and no record is lost.
#[test]
fn beside_spinning_children_the_supervisor_works_in_tick_windows_and_loses_no_record() {
    let _g = serial();
    let base = tmp("rtwin");
    let name = stack_name("rtwin");
    let out = base.join("run");
    let o = realtime("scenarios/default.toml", &out, &name).rate(10_000).duration(1.0).wait("spin").output();
    check(&o, "10 kHz spin run");
    let s = summary(&out);
    assert_eq!(s["ticks"], 10_000);
    assert_eq!(s["records_lost"], 0);
    assert_eq!(s["supervisor_sched"]["notes"][0], "auto: normal (realtime, plant spin, controller spin)");
    let w = &s["supervisor_slicing"];
    assert_eq!(w["on"], true, "{w}");
    assert_eq!((w["window_us"][0].as_f64(), w["window_us"][1].as_f64()), (Some(25.0), Some(75.0)), "{w}");
    assert_eq!(w["timer_slack_ns"], 1, "{w}");
    assert!(w["naps"].as_u64().unwrap() > 0, "{w}");
    check_percentiles(w, "work_ns", "supervisor_slicing");
    let work = &w["work_ns"];
    assert!(work["count"].as_u64().unwrap() > 100, "{w}");
    // Half a period is the window; twice it is room for a loaded machine, far below the
    // hundreds of µs of a whole interval's records.
    assert!(work["p50"].as_u64().unwrap() <= 100_000, "{w}");
    let (header, rows) = trace(&out);
    assert_eq!(rows.len(), 10_000, "every tick's row is in trace.csv");
    let t = header.iter().position(|h| h == "t").unwrap();
    for (k, r) in rows.iter().enumerate() {
        let tk = r[t].parse::<f64>().unwrap();
        assert!((tk - k as f64 * 1e-4).abs() < 1e-9, "row {k} is tick {tk} s: rows in tick order, none missing");
    }
    let miss = header.iter().position(|h| h == "miss").unwrap();
    let miss_rows = rows.iter().filter(|r| r[miss] != "none").count() as u64;
    assert_eq!(miss_rows, s["deadline_misses"].as_u64().unwrap(), "every miss shows in the trace");
    eprintln!("10 kHz spin: {} misses; windows {w}", s["deadline_misses"]);
}

/// The supervisor in windows drains in one go once the last record it took was made more than
/// half the record buffer's ticks ago (`unsliced_drains`). Here the plant stalls 3.5 s at
/// 10 kHz (35 000 ticks, over half of the 65 536-record buffer) and then skips those ticks with
/// the damping fallback: their records come in one burst, and none is lost.
#[test]
fn after_a_long_silence_the_windowed_supervisor_drains_in_one_go_and_loses_no_record() {
    let _g = serial();
    let base = tmp("rtwin-burst");
    let scenario =
        scenario_with(&base, "scenarios/default.toml", "[[fault]]\nkind = \"stall-plant\"\nt = 0.5\nms = 3500\n");
    let out = base.join("run");
    let o = realtime(&scenario, &out, &stack_name("rtburst"))
        .rate(10_000)
        .duration(5.0)
        .wait("spin")
        .sets(&["realtime.overrun=skip", "realtime.fallback=damping"])
        .output();
    check(&o, "10 kHz spin run with a 3.5 s plant stall");
    let s = summary(&out);
    let w = &s["supervisor_slicing"];
    assert_eq!(w["on"], true, "{w}");
    assert!(w["unsliced_drains"].as_u64().unwrap() >= 1, "{w}");
    assert_eq!(s["records_lost"], 0);
    assert_eq!(s["ticks"], 50_000);
    // The injected stall, at tick 5000, or at a stall of the machine's just before it that
    // runs into it (the ticks skipped then count both).
    let at = |e: &&serde_json::Value| (4_900..=5_000).contains(&e["tick"].as_u64().unwrap());
    let stall: Vec<_> = s["stalls"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| at(e) && e["ticks_skipped"].as_u64().unwrap() >= 35_000 - 1)
        .collect();
    assert_eq!(stall.len(), 1, "{}", s["stalls"]);
    let skipped = stall[0]["ticks_skipped"].as_u64().unwrap();
    assert_eq!(trace(&out).1.len(), 50_000, "every tick's row is in trace.csv");
    eprintln!("a 3.5 s stall at 10 kHz: {skipped} ticks skipped; windows {w}");
}

/// `supervisor switch` during a real-time run takes effect at exactly one tick, which it
/// prints, and which shows in the law column, in summary.json's law_switches and in the
/// stack's status.
#[test]
fn live_switch_takes_effect_at_one_tick() {
    let _g = serial();
    let base = tmp("switch");
    let name = stack_name("switch");
    // 1000 ticks: the switch is sent from tick 100 on, and takes effect within the run.
    let child = realtime("scenarios/standard/fig3_11.toml", &base.join("run"), &name).rate(500).duration(2.0).spawn();
    // Some ticks of Chapter 3 first, so that the switch's tick is well inside the run.
    wait_until_tick(&name, 100);
    let o = supervisor().args(["switch", "--name", &name, "--law", "ch4"]).output().unwrap();
    check(&o, "switch");
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    let tick: usize = text.trim().rsplit(' ').next().unwrap().parse().unwrap_or_else(|_| panic!("{text}"));
    let st = wait_until(&name, "on ch4", |s| s.active_law == Some(LawId::Ch4));
    assert!(st.tick >= tick as u64, "the stack reports ch4 from tick {tick} on: {st:?}");
    check(&child.wait_with_output().unwrap(), "run");
    let (header, rows) = trace(&base.join("run"));
    let fb = header.iter().position(|h| h == "fallback").unwrap();
    assert!(tick > 0 && tick < rows.len());
    for (k, r) in rows.iter().enumerate() {
        if r[fb] == "none" {
            assert_eq!(r[9], if k < tick { "ch3" } else { "ch4" }, "tick {k} (switch at {tick})");
        }
    }
    let s = summary(&base.join("run"));
    assert_eq!(s["law_switches"].as_array().unwrap().len(), 1);
    assert_eq!(s["law_switches"][0]["tick"], tick as u64);
    assert_eq!(s["law_switches"][0]["to"], "ch4");
    eprintln!("switch ch3 → ch4 at tick {tick}: {}", s["law_switches"][0]);
}

/// status, stats and stop answer within 100 ms while a run goes on, as text and as JSON (the
/// typed reports: the run's mode, rate, law, ticks and the children's health); list shows the
/// stack; the output directory is complete after stop.
#[test]
fn cli_verbs_answer_a_running_stack() {
    let _g = serial();
    let base = tmp("cli");
    let name = stack_name("cli");
    let child = realtime("scenarios/standard/fig3_11.toml", &base.join("run"), &name).rate(200).duration(30.0).spawn();
    let st = wait_until_running(&name);
    assert_eq!(st.name, name);
    assert_eq!(st.mode, RunMode::Realtime, "{st:?}");
    assert_eq!(st.active_law, Some(LawId::Ch3), "{st:?}");
    assert_eq!((st.rate_hz, st.ticks_total), (200.0, 6000), "{st:?}");
    assert_eq!(st.health.plant, ProcessHealth::Alive, "{st:?}");
    assert_eq!(st.health.controller, ProcessHealth::Alive, "{st:?}");
    let text = supervisor().args(["status", "--name", &name]).output().unwrap();
    check(&text, "status");
    let text = String::from_utf8_lossy(&text.stdout);
    for line in ["state       running", "mode        realtime", "active law  ch3", "rate        200 Hz"] {
        assert!(text.contains(line), "`{line}` missing from the text status:\n{text}");
    }
    wait_until_tick(&name, 10);
    let later = stats(&name);
    assert_eq!((later.name.as_str(), later.ticks_total), (name.as_str(), 6000), "{later:?}");
    assert!(later.tick >= st.tick, "{later:?} after {st:?}");
    assert!(later.roundtrip_ns.count > 0 && later.roundtrip_ns.p50 > 0, "{later:?}");
    for verb in ["status", "stats"] {
        // The verb's own process start is not the stack's answer time: time the request itself.
        let t = Instant::now();
        let o = supervisor().args([verb, "--name", &name]).output().unwrap();
        let took = t.elapsed();
        check(&o, verb);
        eprintln!("{verb} answered (whole CLI process) in {took:?}");
        assert!(took < Duration::from_millis(1000), "{verb} took {took:?}");
    }
    use tsm_wire::ipc::{ControlRequest, LawCode, RequestKind};
    for (verb, kind) in [("status", RequestKind::STATUS), ("stats", RequestKind::STATS)] {
        let t = Instant::now();
        let r = supervisor::client::request(
            &name,
            ControlRequest { kind, law: LawCode::default() },
            Duration::from_millis(100),
        );
        assert!(r.is_ok(), "{verb} request did not answer within 100 ms");
        eprintln!("{verb} request answered in {:?}", t.elapsed());
    }
    let o = supervisor().args(["stats", "--name", &name]).output().unwrap();
    assert!(String::from_utf8_lossy(&o.stdout).contains("round trip"));
    let o = supervisor().arg("list").output().unwrap();
    check(&o, "list");
    assert!(String::from_utf8_lossy(&o.stdout).contains(&name));
    // The stop request itself answers within 100 ms; `supervisor stop` then waits until the
    // stack is gone and its files are complete.
    let t = Instant::now();
    let r = supervisor::client::request(
        &name,
        ControlRequest { kind: RequestKind::STOP, law: LawCode::default() },
        Duration::from_millis(100),
    );
    assert!(r.is_ok(), "stop request did not answer within 100 ms");
    eprintln!("stop request answered in {:?}", t.elapsed());
    let out = child.wait_with_output().unwrap();
    check(&out, "stopped run");
    // A second stop once the stack is gone finds no stack: exit 2, at once. (A second stop
    // while the first is still under way: `a_second_stop_during_the_first_waits_for_it`.)
    let t = Instant::now();
    let o = supervisor().args(["stop", "--name", &name]).output().unwrap();
    refused_with(&o, &no_stack_message(&name));
    assert!(t.elapsed() < Duration::from_secs(1), "took {:?}", t.elapsed());
    let s = summary(&base.join("run"));
    assert_eq!(s["ended_by"], "stop command");
    let ticks = s["ticks"].as_u64().unwrap();
    assert!(ticks > 0 && ticks < 6000);
    let (_, rows) = trace(&base.join("run"));
    assert_eq!(rows.len() as u64, ticks, "trace complete up to the stop");
    // Gone from the list.
    let o = supervisor().arg("list").output().unwrap();
    assert!(!String::from_utf8_lossy(&o.stdout).contains(&name));
}

/// A second `supervisor stop` while the first is still under way (the plant has not reached its
/// next tick yet) is served like the first: it exits 0 once the stack is gone, and the output
/// directory is complete when it returns. At 1 Hz the first stop, sent just after a tick, leaves
/// the stack running for most of a second, so the second one lands inside it.
#[test]
fn a_second_stop_during_the_first_waits_for_it() {
    use supervisor::client::request;
    use tsm_wire::ipc::{ControlRequest, LawCode, RequestKind};
    let _g = serial();
    let base = tmp("stop2");
    let name = stack_name("stop2");
    let out = base.join("run");
    let child = realtime("scenarios/standard/fig3_11.toml", &out, &name).rate(1).duration(30.0).spawn();
    let k = wait_until_running(&name).tick;
    // Just after a tick: the first tick drained after `k`. The typed status is asked for
    // in-process here, every POLL_INTERVAL: a `status --json` process per poll, and its start,
    // would come too late after the tick for both stops to land within the second.
    // Answered in the supervisor's next window, at most half a period (500 ms) away.
    let tick = || supervisor::client::status_report(&name, Duration::from_secs(2)).expect("status").tick;
    poll(&format!("`{name}` past tick {k}"), Duration::from_secs(3), || (tick() > k).then_some(()));
    let first =
        request(&name, ControlRequest { kind: RequestKind::STOP, law: LawCode::default() }, Duration::from_millis(500));
    let stopped_after = first.expect("the first stop is answered").tick;
    let t = Instant::now();
    let o = supervisor().args(["stop", "--name", &name]).output().unwrap();
    eprintln!("second stop: {:?} after {:?}", o.status, t.elapsed());
    check(&o, "second stop");
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(said.contains(&format!("stopping `{name}` after tick {stopped_after}")), "{said}");
    assert!(said.contains("stopped; its output directory is complete"), "{said}");
    // Complete on return, before the supervisor's exit is even collected.
    let s = summary(&out);
    assert_eq!(s["ended_by"], "stop command");
    assert_eq!(s["ticks"].as_u64().unwrap(), stopped_after + 2, "the stop ends the run after the next tick");
    assert_eq!(trace(&out).1.len() as u64, stopped_after + 2);
    check(&child.wait_with_output().unwrap(), "stopped run");
}

/// Aimed at a NAME with no stack, every verb says so and exits 2 within a second.
#[test]
fn cli_verbs_aimed_at_no_stack_exit_2_quickly() {
    let _g = common::shared();
    let name = stack_name("nobody");
    for args in [
        vec!["status", "--name", &name],
        vec!["status", "--name", &name, "--json"],
        vec!["stats", "--name", &name],
        vec!["stats", "--name", &name, "--json"],
        vec!["stop", "--name", &name],
        vec!["switch", "--name", &name, "--law", "ch4"],
    ] {
        let t = Instant::now();
        let o = supervisor().args(&args).output().unwrap();
        let took = t.elapsed();
        refused_with(&o, &no_stack_message(&name));
        assert!(took < Duration::from_secs(1), "{args:?} took {took:?}");
    }
    let o = supervisor().args(["switch", "--name", &name, "--law", "ch5"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
}

/// Ctrl-C (SIGINT) to the supervisor stops the run in order, as `stop` does, with complete files.
#[test]
fn sigint_stops_in_order() {
    let _g = serial();
    let base = tmp("sigint");
    let name = stack_name("sigint");
    let child = realtime("scenarios/standard/fig4_32.toml", &base.join("run"), &name).rate(200).duration(30.0).spawn();
    // Some ticks in, so that the files the stop completes hold rows.
    wait_until_tick(&name, 20);
    // SAFETY: plain kill(2) on our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let o = child.wait_with_output().unwrap();
    check(&o, "interrupted run");
    let s = summary(&base.join("run"));
    assert_eq!(s["ended_by"], "signal");
    let (_, rows) = trace(&base.join("run"));
    assert_eq!(rows.len() as u64, s["ticks"].as_u64().unwrap());
    assert!(!rows.is_empty() && rows.len() < 6000);
    let o = supervisor().args(["status", "--name", &name]).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "the stack is gone");
}

/// Real time through a `[link]` of 3 ticks at 1 kHz with `accept = "newest"` (HIL zero-order
/// hold): controller-proc holds each torque 3 ms after computing it, the plant applies the
/// newest arrived.
/// - Every applied torque's round trip is at least the delay (by construction: exact).
/// - The plant applies torques of age 3: the most common age, at at least half the ticks
///   after the first three. A tick at which the plant decided late (it woke late, or its nap
///   between polls overslept) takes the next torque too, of age 2, and the tick after it
///   gets nothing new; a slow controller gives ages of 4 and more. Measured at load average
///   3.2–3.6 on the 2 vCPUs: age 3 at 60–90 % of the ticks; the half leaves room for that.
/// - Tracking matches `simulate` with the same delay: the joint angles within 2·10⁻³ rad of
///   it over the whole run and max|e| after 2 s at most 3× its. Timing noise moves a few
///   torques by a tick; `simulate` with 4 ticks of delay instead of 3 is itself 2.2× worse
///   in max|e| after 2 s on joint 2, so 3× allows about one tick of noise at the worst tick.
/// - The trace's `u` columns are the law's outputs for each row's state (the diagnostics'),
///   equal to `simulate`'s at the rows where the state matches exactly (tick 0).
#[test]
fn a_realtime_link_of_three_ticks_applies_torques_of_age_three_and_tracks_like_simulate() {
    realtime_link_of_three_ticks("torque");
}

/// The same on the state path (sensor delay): controller-proc holds each state 3 ms before
/// the law sees it, then answers at once; the plant's round trip runs from the applied
/// torque's own state, so it includes the sensor delay.
#[test]
fn a_realtime_state_link_of_three_ticks_applies_torques_of_age_three_and_tracks_like_simulate() {
    realtime_link_of_three_ticks("state");
}

fn realtime_link_of_three_ticks(path: &str) {
    let _g = serial();
    let base = tmp(&format!("rt-link-{path}"));
    let f = root().join("scenarios/sweeps/standard_bl_1khz.toml");
    let p = format!("link.path={path}");
    let set = ["link.delay_us=3000", "ticks=3000", &p];
    simulate(&f, &base.join("sim"), &set);
    let name = stack_name("rtlink");
    // Each try is checked in two parts. What the link guarantees holds on every try, or the
    // test fails at once: every applied torque's round trip is at least the delay, the counts
    // agree with the trace. What depends on when the machine let the processes run (the law's
    // output for the first state, the ages, the tracking, the states passed over) is a verdict: a try whose verdict fails, in which the VM held the plant off its core for more
    // than MACHINE_STALL_TICKS ticks at once (seen here: 22 ms at t = 2.01 s, which alone
    // triples max|e| after 2 s), or in which it took more than a tenth of the CPU time as steal
    // (seen: 20–24 %, max|e| 5.8× simulate's), is run again, three tries in all, and the last
    // try's verdict is the test's (`common::tries`). Measured on the quiet VM (steal 0.35 %),
    // before the retry on a verdict: 1 of 29 tries failed it (max|e| after 2 s 5.1× simulate's
    // on joint 1), the first run after a build.
    let verdict = tries(3, |_| {
        let o = realtime(&f, &base.join("run"), &name).rate(1000).set("realtime.accept=newest").sets(&set).output();
        check(&o, "real time with a link");
        let s = summary(&base.join("run"));
        let long = machine_stalls(&s);
        let verdict = check_link_of_three_ticks(path, &base);
        let spoiled = match (&verdict, long.is_empty()) {
            (_, false) => Some(format!("the plant stalled: {long:?}")),
            (Err(e), true) => Some(e.0.clone()),
            (Ok(()), true) => None,
        };
        (verdict, spoiled)
    });
    if let Err(e) = verdict {
        panic!("{}", e.0);
    }
}

/// A timing-dependent check of a try that failed, and why.
#[derive(Debug, Clone)]
struct TimingFailed(String);

/// Checks a try of [`realtime_link_of_three_ticks`] (its run in `base/run`, simulate's in
/// `base/sim`): asserts what the link guarantees, and returns the timing-dependent checks'
/// verdict.
fn check_link_of_three_ticks(path: &str, base: &Path) -> Result<(), TimingFailed> {
    let (h, run) = trace(&base.join("run"));
    let (_, sim) = trace(&base.join("sim"));
    assert_eq!(run.len(), 3000);
    assert_eq!(sim.len(), 3000);
    let col = |c: &str| h.iter().position(|x| x == c).unwrap_or_else(|| panic!("no column {c}"));
    let (rt_at, age_at, q1, q2) = (col("roundtrip_ns"), col("age"), col("q1"), col("q2"));
    let f64_at = |r: &Vec<String>, i: usize| r[i].parse::<f64>().unwrap();
    let mut applied = 0;
    for r in &run {
        let rt: u64 = r[rt_at].parse().unwrap();
        if rt > 0 {
            applied += 1;
            assert!(rt >= 3_000_000, "a round trip of {rt} ns under a 3 ms link at t = {}", r[0]);
        }
    }
    let s = summary(&base.join("run"));
    let none = run.iter().filter(|r| r[age_at] == "-1").count();
    assert_eq!(s["link"]["ticks_without_torque"], none as u64, "{}", s["link"]);
    assert!(s["latency_ns"]["p50"].as_f64().unwrap() >= 3e6, "{}", s["latency_ns"]);
    let u1 = col("u1");
    if path == "state" {
        assert_eq!(run.last().unwrap()[u1], "NaN", "the last state cannot have reached the law");
    }
    // The verdict.
    let fail = |ok: bool, why: String| if ok { Ok(()) } else { Err(TimingFailed(why)) };
    // The first state reaches the law unless the machine held the controller off past the
    // next one (the newest state is the one answered).
    fail(
        run[0][u1] == sim[0][u1],
        format!("the law's output for the first state: {} (simulate {})", run[0][u1], sim[0][u1]),
    )?;
    fail(applied > 2000, format!("{applied} ticks with a torque"))?;
    let ages: Vec<i64> = run[3..].iter().map(|r| r[age_at].parse().unwrap()).collect();
    let three = ages.iter().filter(|a| **a == 3).count();
    let most = (0..40).max_by_key(|a| ages.iter().filter(|x| **x == *a).count()).unwrap();
    fail(most == 3, format!("the most common age is {most}, not 3"))?;
    fail(three * 2 >= ages.len(), format!("age 3 at {three} of {} ticks", ages.len()))?;
    let dq = run
        .iter()
        .zip(&sim)
        .map(|(a, b)| (f64_at(a, q1) - f64_at(b, q1)).abs().max((f64_at(a, q2) - f64_at(b, q2)).abs()))
        .fold(0.0, f64::max);
    fail(dq < 2e-3, format!("joint angles {dq} rad from simulate's"))?;
    let e_run = s["max_abs_error_after_2s"].as_array().unwrap().clone();
    let e_sim = summary(&base.join("sim"))["max_abs_error_after_2s"].as_array().unwrap().clone();
    for (a, b) in e_run.iter().zip(&e_sim) {
        let (a, b) = (a.as_f64().unwrap(), b.as_f64().unwrap());
        fail(a <= 3.0 * b, format!("max|e| after 2 s {a} against simulate's {b}"))?;
    }
    if path == "state" {
        // A row whose state reached the law has its output. The last rows' states were still
        // on their way at the end; elsewhere a state is passed over only when the controller
        // woke late and found a newer one due as well (counted as discarded): at most 1 %.
        let nan = run.iter().filter(|r| r[u1] == "NaN").count();
        fail((1..=30).contains(&nan), format!("{nan} rows without a law output"))?;
    }
    Ok(())
}
