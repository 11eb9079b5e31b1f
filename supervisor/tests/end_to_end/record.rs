//! Record and replay: MCAP recordings of `simulate` and `run`, read by the `mcap`
//! crate's own reader (and, in `record_python.rs`, by PyPI `mcap`), `inspect`, open-loop
//! `replay`, `summarize`, and what a killed supervisor leaves on disk.

use crate::common;
use common::*;

use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};
use std::time::{Duration, Instant};

fn simulate_record(scenario: &str, dir: &Path, set: &[&str]) -> PathBuf {
    let file = dir.join("run.mcap");
    let mut c = supervisor();
    c.args(["simulate", "--no-figures", "--scenario"]).arg(root().join(scenario)).arg("--out").arg(dir);
    c.arg("--record").arg(&file);
    for s in set {
        c.args(["--set", s]);
    }
    check(&c.output().unwrap(), "simulate --record");
    file
}

fn replay(file: &Path, out: &Path, extra: &[&str]) -> Output {
    supervisor().arg("replay").arg(file).arg("--out").arg(out).arg("--no-figures").args(extra).output().unwrap()
}

fn replay_stats(out: &Path) -> serde_json::Value {
    summary(out)["replay"].clone()
}

/// (topic → messages as JSON values) of a recording, read with the `mcap` crate's reader.
fn messages(file: &Path) -> std::collections::BTreeMap<String, Vec<serde_json::Value>> {
    let buf = std::fs::read(file).unwrap();
    // Read once: reading it per message would make this quadratic in the recording's length.
    let dt = v_dt(&buf);
    let mut out = std::collections::BTreeMap::<String, Vec<serde_json::Value>>::new();
    for m in mcap::MessageStream::new(&buf).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/scene" {
            // The arm drawn (protobuf; supervisor/tests/py/read_mcap.py decodes it): its log time.
            assert_eq!(m.channel.message_encoding, "protobuf");
            assert_eq!(m.channel.schema.as_ref().map(|s| s.name.as_str()), Some("foxglove.SceneUpdate"));
            out.entry(m.channel.topic.clone()).or_default().push(serde_json::json!({ "log_time": m.log_time }));
            continue;
        }
        assert_eq!(m.channel.message_encoding, "json");
        let schema = m.channel.schema.as_ref().expect("every channel has a schema");
        assert_eq!(schema.encoding, "jsonschema");
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        // Log time is the tick's ideal time.
        if let Some(k) = v["tick"].as_u64() {
            if m.channel.topic != "/events" {
                assert_eq!(m.log_time, (k as f64 * dt * 1e9).round() as u64, "{}", m.channel.topic);
            }
        }
        out.entry(m.channel.topic.clone()).or_default().push(v);
    }
    out
}

/// The recording's tick period (s), from its `tsm-rt` metadata.
fn v_dt(buf: &[u8]) -> f64 {
    let s = mcap::Summary::read(buf).unwrap().expect("summary");
    let idx = s.metadata_indexes.iter().find(|i| i.name == "tsm-rt").expect("tsm-rt metadata");
    mcap::read::metadata(buf, idx).unwrap().metadata["dt"].parse().unwrap()
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap()
}

/// A recorded `simulate` of a thesis case: exactly one state and one torque message per tick,
/// with q, q̇, q_r and u equal to trace.csv's bit for bit; the file is chunked, compressed and
/// indexed, with the scenario attached.
#[test]
fn recorded_simulate_has_one_state_and_one_torque_per_tick_equal_to_trace_csv() {
    let _g = common::shared();
    let dir = tmp("rec-sim");
    let file = simulate_record("scenarios/thesis/fig3_14.toml", &dir, &[]);
    let (head, rows) = trace(&dir);
    assert_eq!(rows.len(), 800);
    let col = |name: &str| head.iter().position(|h| h == name).unwrap();
    let m = messages(&file);
    let (states, torques) = (&m["/state"], &m["/torque"]);
    assert_eq!(states.len(), rows.len(), "one state message per tick");
    assert_eq!(torques.len(), rows.len(), "one torque message per tick");
    assert_eq!(m["/diagnostics"].len(), rows.len());
    for (k, row) in rows.iter().enumerate() {
        let (s, t) = (&states[k], &torques[k]);
        assert_eq!(s["tick"], k as u64);
        assert_eq!(t["tick"], k as u64);
        for j in 0..2 {
            let csv = |c: &str| row[col(&format!("{c}{}", j + 1))].parse::<f64>().unwrap();
            assert_eq!(f(&s["q"][j]).to_bits(), csv("q").to_bits(), "tick {k} q{}", j + 1);
            assert_eq!(f(&s["qd"][j]).to_bits(), csv("qd").to_bits(), "tick {k} qd{}", j + 1);
            assert_eq!(f(&s["qr"][j]).to_bits(), csv("qr").to_bits(), "tick {k} qr{}", j + 1);
            assert_eq!(f(&s["e"][j]).to_bits(), csv("e").to_bits(), "tick {k} e{}", j + 1);
            assert_eq!(f(&t["u"][j]).to_bits(), csv("u").to_bits(), "tick {k} u{}", j + 1);
            assert_eq!(f(&t["u_law"][j]).to_bits(), csv("u").to_bits(), "tick {k} u_law{}", j + 1);
        }
        assert_eq!(t["law"], row[col("law")].as_str());
    }
    let buf = std::fs::read(&file).unwrap();
    let s = mcap::Summary::read(&buf).unwrap().expect("a summary section");
    assert!(!s.chunk_indexes.is_empty(), "chunked, with a chunk index");
    assert!(s.chunk_indexes.iter().all(|c| c.compression == "zstd"), "zstd chunks");
    // At 100 Hz every tick's arm is drawn on /scene too.
    assert_eq!(m["/scene"].len(), rows.len());
    assert_eq!(s.stats.as_ref().unwrap().message_count, 4 * 800);
    assert!(s.attachment_indexes.iter().any(|a| a.name == "scenario.toml"));
}

/// `inspect`: channels, counts, time span, scenario name and law switches.
#[test]
fn inspect_shows_channels_counts_span_scenario_and_switches() {
    let _g = common::shared();
    let dir = tmp("rec-inspect");
    let file = simulate_record("scenarios/default.toml", &dir, &["duration=5"]);
    let o = supervisor().arg("inspect").arg(&file).output().unwrap();
    check(&o, "inspect");
    let text = String::from_utf8_lossy(&o.stdout);
    eprintln!("{text}");
    for want in
        ["complete", "scenario:  default", "/state", "/torque", "/diagnostics", "/events", "5000", "0 s .. 4.999 s"]
    {
        assert!(text.contains(want), "`{want}` missing:\n{text}");
    }
    assert!(text.contains("tick 4000 (t = 4 s): ch3 -> ch4"), "{text}");
}

/// Replay of an unchanged scenario gives exactly 0 on every tick, for a Chapter 3 case, a
/// Chapter 4 case and a run with a scheduled switch.
#[test]
fn replay_of_an_unchanged_scenario_is_exactly_zero_for_both_laws() {
    let _g = common::shared();
    for (case, set) in [
        ("scenarios/thesis/fig3_11.toml", vec![]),
        ("scenarios/thesis/fig4_38.toml", vec![]),
        ("scenarios/default.toml", vec!["duration=6"]),
    ] {
        let dir = tmp(&format!("rec-zero-{}", Path::new(case).file_stem().unwrap().to_string_lossy()));
        let file = simulate_record(case, &dir.join("sim"), &set);
        let o = replay(&file, &dir.join("replay"), &[]);
        check(&o, "replay");
        let r = replay_stats(&dir.join("replay"));
        assert_eq!(r["first_differing_tick"], serde_json::Value::Null, "{case}: {r}");
        assert_eq!(r["max_abs_diff"], serde_json::json!([0.0, 0.0]), "{case}");
        assert_eq!(r["rms_diff"], serde_json::json!([0.0, 0.0]), "{case}");
        assert_eq!(r["open_loop"], true);
        let diff = std::fs::read_to_string(dir.join("replay").join("replay_diff.csv")).unwrap();
        let lines: Vec<&str> = diff.lines().collect();
        assert_eq!(lines[0], "tick,t,u_recorded1,u_recorded2,u_replayed1,u_replayed2,du1,du2,recorded_fallback");
        assert_eq!(lines.len() as u64, 1 + summary(&dir.join("sim"))["ticks"].as_u64().unwrap());
        for l in &lines[1..] {
            let v: Vec<&str> = l.split(',').collect();
            assert_eq!((v[6], v[7]), ("0", "0"), "{case}: {l}");
        }
        // The replayed trace has the recorded states: its first columns equal the recording's
        // trace up to u.
        let (_, a) = trace(&dir.join("sim"));
        let (_, b) = trace(&dir.join("replay"));
        assert_eq!(a, b, "{case}: the replay's trace.csv is the recorded run's");
    }
}

/// With `--set ch3.eta=30` the replayed torque differs, and it starts at the first tick the
/// change can affect: the first tick where a closed-loop simulate with the same change departs
/// (up to it both runs saw the same states). On the default scenario (ch3, switched to ch4 at
/// 4 s), a change of the Chapter 4 law starts exactly at the switch.
#[test]
fn replay_with_a_changed_parameter_differs_from_the_first_tick_it_can_affect() {
    let _g = common::shared();
    let dir = tmp("rec-changed");
    let file = simulate_record("scenarios/thesis/fig3_14.toml", &dir.join("sim"), &[]);
    simulate(&root().join("scenarios/thesis/fig3_14.toml"), &dir.join("sim30"), &["ch3.eta=30"]);
    let (_, a) = trace(&dir.join("sim"));
    let (_, b) = trace(&dir.join("sim30"));
    let first = (0..a.len()).find(|&k| a[k][7..9] != b[k][7..9]).expect("eta changes the torque") as u64;
    check(&replay(&file, &dir.join("replay"), &["--set", "ch3.eta=30"]), "replay --set ch3.eta=30");
    let r = replay_stats(&dir.join("replay"));
    eprintln!("eta 10 -> 30: {r}");
    assert_eq!(r["first_differing_tick"], first, "{r}");
    assert!(f(&r["max_abs_diff"][0]) > 0.0 && f(&r["rms_diff"][1]) > 0.0, "{r}");

    let file = simulate_record("scenarios/default.toml", &dir.join("default"), &["duration=6"]);
    check(&replay(&file, &dir.join("replay4"), &["--set", "ch4.kappa=30"]), "replay --set ch4.kappa=30");
    let r = replay_stats(&dir.join("replay4"));
    eprintln!("ch4 kappa 10 -> 30 on the default run: {r}");
    assert_eq!(r["first_differing_tick"], 4000, "{r}");
}

/// A live switch (`supervisor switch` during a lockstep run over IPC), recorded with `--record`:
/// the recording holds the switch, and replaying it gives exactly 0.
#[test]
fn replay_of_a_run_with_a_live_switch_is_exactly_zero() {
    let _g = serial();
    let dir = tmp("rec-live");
    let name = stack_name("rec-live");
    let file = dir.join("run.mcap");
    // Lockstep runs unpaced, as fast as the pair can: the run must outlast the `switch`
    // command's start and answer, or the switch cannot take effect ("the run ended before the
    // switch took effect"). It is sent once the stack has drained its first tick; 60 000 ticks
    // (60 s at 1 kHz) leave it more than a second even at 50 000 ticks a second.
    let child = Run::new("scenarios/standard/fig3_11.toml", dir.join("run"), &name)
        .lockstep()
        .wait("sleep")
        .duration(60.0)
        .record(&file)
        .spawn();
    wait_until_tick(&name, 1);
    let o = supervisor().args(["switch", "--name", &name, "--law", "ch4"]).output().unwrap();
    check(&o, "switch");
    let o = child.wait_with_output().unwrap();
    check(&o, "run --record");
    let s = summary(&dir.join("run"));
    let tick = s["law_switches"][0]["tick"].as_u64().expect("one live switch");
    let out = supervisor().arg("inspect").arg(&file).output().unwrap();
    check(&out, "inspect");
    assert!(String::from_utf8_lossy(&out.stdout).contains(&format!("tick {tick} ")), "the switch is recorded");
    let m = messages(&file);
    assert_eq!(m["/state"].len() as u64, s["ticks"].as_u64().unwrap());
    assert_eq!(m["/timing"].len() as u64, s["ticks"].as_u64().unwrap());
    check(&replay(&file, &dir.join("replay"), &[]), "replay");
    let r = replay_stats(&dir.join("replay"));
    eprintln!("live switch at tick {tick}: {r}");
    assert_eq!(r["first_differing_tick"], serde_json::Value::Null, "{r}");
    assert_eq!(r["max_abs_diff"], serde_json::json!([0.0, 0.0]));
    assert_eq!(r["compared_ticks"], s["ticks"]);
}

/// Bad input exits 2 with a message naming the file: not MCAP, truncated, a scenario whose
/// DOF does not match the recording.
#[test]
fn bad_recordings_and_mismatched_scenarios_exit_2() {
    let _g = common::shared();
    let dir = tmp("rec-bad");
    let file = simulate_record("scenarios/thesis/fig3_11.toml", &dir.join("sim"), &[]);
    let not_mcap = dir.join("not.mcap");
    std::fs::write(&not_mcap, "t,q1\n0,1\n").unwrap();
    let truncated = dir.join("truncated.mcap");
    let bytes = std::fs::read(&file).unwrap();
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    // The messages, exactly (`…`: where the file breaks off and what of it is readable).
    let (not_mcap_s, truncated_s, file_s) = (not_mcap.display(), truncated.display(), file.display());
    let ur5 = root().join("scenarios/robots/ur5_ch3.toml");
    let not_an_mcap = format!("error: {not_mcap_s}: not an MCAP file (it does not start with the MCAP magic bytes)");
    let cases: Vec<(Vec<String>, String)> = vec![
        (vec!["replay".into(), not_mcap.display().to_string()], not_an_mcap.clone()),
        (vec!["inspect".into(), not_mcap.display().to_string()], not_an_mcap),
        (
            vec!["replay".into(), truncated.display().to_string()],
            format!(
                "error: {truncated_s}: truncated MCAP file (…, are readable (`supervisor inspect` shows them, \
                 `replay --recover` replays them)"
            ),
        ),
        (
            vec!["replay".into(), file.display().to_string(), "--scenario".into(), ur5.display().to_string()],
            format!("error: {}: the scenario's arm has 6 joints but the recording {file_s} has 2", ur5.display()),
        ),
        (
            vec!["replay".into(), file.display().to_string(), "--set".into(), "ch3.eta=-1".into()],
            format!("error: {file_s}:scenario.toml: key `ch3.eta`: an adaptive constant η must be > 0, got -1"),
        ),
    ];
    for (args, want) in cases {
        let mut c = supervisor();
        c.args(&args);
        if args[0] == "replay" {
            c.arg("--out").arg(dir.join("o"));
        }
        let o = c.output().unwrap();
        refused_like(&o, &want);
    }
}

/// kill -9 of the supervisor mid-run (the `kill-supervisor` fault: SIGKILL to itself while it
/// drains tick 2500 of a 1 kHz real-time run): the rows wait in `trace.spool` during a
/// real-time loop, so trace.csv holds its header only and the spool the rows; `summarize`
/// writes them out (every tick from 0 up to at most 1 s before the kill, whole rows), removes
/// the spool and rebuilds summary.json; the unfinished MCAP file is recovered up to its last
/// chunk (`inspect` says so, its states equal trace.csv's).
#[test]
fn a_killed_supervisor_leaves_a_spool_summarize_writes_out_and_a_recoverable_mcap() {
    let _g = serial();
    let dir = tmp("rec-kill");
    let scenario =
        scenario_with(&dir, "scenarios/standard/fig3_11.toml", "[[fault]]\nkind = \"kill-supervisor\"\nt = 2.5\n");
    let name = stack_name("rec-kill");
    let out = dir.join("run");
    let status = Run::new(&scenario, &out, &name)
        .realtime()
        .duration(6.0)
        .without_miss_policy()
        .record(out.join("run.mcap"))
        .stdio_null()
        .status();
    assert_eq!(status.code(), None, "the supervisor was killed by a signal");
    // The children notice the lost heartbeat and leave (faults.rs tests how fast).
    children_gone(&name, Instant::now(), Duration::from_secs(10));
    let (head, rows) = trace(&out);
    assert!(rows.is_empty(), "trace.csv holds its header only: {} rows", rows.len());
    let spool = out.join("trace.spool");
    let spooled = std::fs::metadata(&spool).expect("the killed run left trace.spool").len();
    assert!(spooled > 16, "the spool holds rows ({spooled} bytes)");

    assert!(!out.join("summary.json").exists());
    let o = supervisor().arg("summarize").arg(&out).arg("--no-figures").output().unwrap();
    check(&o, "summarize");
    assert!(!spool.exists(), "summarize removed the spool");
    let text = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    assert!(text.ends_with('\n'), "trace.csv ends in a whole row");
    let (head_after, rows) = trace(&out);
    assert_eq!(head_after, head);
    assert!(rows.iter().all(|r| r.len() == head.len()), "no torn row");
    for (k, r) in rows.iter().enumerate() {
        assert_eq!(r[0].parse::<f64>().unwrap(), k as f64 * 0.001, "row {k} is tick {k}");
    }
    // The kill came while the supervisor drained tick 2500 (t = 2.5 s).
    eprintln!("trace.spool held {} ticks after the kill at tick 2500", rows.len());
    assert!(rows.len() >= 1500, "only {} rows: more than 1 s before the kill is lost", rows.len());
    assert!(rows.len() <= 2501);
    let s = summary(&out);
    assert_eq!(s["ticks"].as_u64().unwrap(), rows.len() as u64);
    assert_eq!(s["mode"], "run");
    assert!(s["latency_ns"]["p50"].as_u64().unwrap() > 0, "{s}");

    let o = supervisor().arg("inspect").arg(out.join("run.mcap")).output().unwrap();
    check(&o, "inspect of the unfinished file");
    let text = String::from_utf8_lossy(&o.stdout);
    eprintln!("{text}");
    assert!(text.contains("UNFINISHED, recovered"), "{text}");
    let rec = supervisor::record::reader::read(&out.join("run.mcap"), true).unwrap();
    assert!(rec.damage.is_some());
    assert!(rec.states.len() >= 1500, "the recording holds {} ticks", rec.states.len());
    assert!(rec.states.len() <= rows.len() + 600);
    for s in rec.states.iter().take(rows.len()) {
        let row = &rows[s.tick as usize];
        assert_eq!(s.q[0].to_bits(), row[3].parse::<f64>().unwrap().to_bits());
    }
    // A strict read refuses it; `replay --recover` replays what is there.
    let o = supervisor().arg("replay").arg(out.join("run.mcap")).arg("--out").arg(dir.join("r")).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
    let o = replay(&out.join("run.mcap"), &dir.join("r"), &["--recover"]);
    check(&o, "replay --recover");
}

/// A whole real-time run, beside spinning children (a windowed supervisor) and hybrid ones:
/// trace.csv is written from the spool after the loop, every tick once, summary.json says so
/// (`trace_spooled`), and no spool is left. Lockstep writes trace.csv as it goes (no spool).
#[test]
fn a_real_time_run_writes_trace_csv_from_its_spool_after_the_loop() {
    let _g = serial();
    let dir = tmp("rec-spool");
    for wait in ["spin", "hybrid"] {
        let out = dir.join(wait);
        let o = Run::new("scenarios/standard/fig3_11.toml", &out, &stack_name("rec-spool"))
            .realtime()
            .wait(wait)
            .duration(0.5)
            .without_miss_policy()
            .output();
        check(&o, wait);
        assert!(!out.join("trace.spool").exists());
        let (_, rows) = trace(&out);
        assert_eq!(rows.len(), 500, "{wait}");
        for (k, r) in rows.iter().enumerate() {
            assert_eq!(r[0].parse::<f64>().unwrap(), k as f64 * 0.001, "{wait}: row {k} is tick {k}");
        }
        let s = summary(&out);
        let spooled = &s["trace_spooled"];
        assert_eq!(spooled["rows"].as_u64(), Some(500), "{wait}: {s}");
        assert_eq!(spooled["rows_written"].as_u64(), Some(500), "{wait}: {s}");
        assert!(spooled["written_after_s"].as_f64().unwrap() > 0.0, "{wait}: {s}");
    }
    let out = dir.join("lockstep");
    let o =
        Run::new("scenarios/standard/fig3_11.toml", &out, &stack_name("rec-spool")).lockstep().duration(0.5).output();
    check(&o, "lockstep");
    let s = summary(&out);
    assert!(s.get("trace_spooled").is_none(), "{s}");
    assert_eq!(trace(&out).1.len(), 500);
}

/// A real-time run ended by a `kill-plant` fault: the supervisor finishes the recording, so it
/// has its summary section and index, holds every tick of trace.csv and the fault event.
#[test]
fn a_kill_plant_fault_leaves_a_complete_mcap() {
    let _g = serial();
    let dir = tmp("rec-kp");
    let scenario =
        scenario_with(&dir, "scenarios/standard/fig3_11.toml", "[[fault]]\nkind = \"kill-plant\"\nt = 1.0\n");
    let out = dir.join("run");
    let o = Run::new(&scenario, &out, &stack_name("rec-kp"))
        .realtime()
        .duration(3.0)
        .without_miss_policy()
        .record(out.join("run.mcap"))
        .output();
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
    let (_, rows) = trace(&out);
    assert_eq!(rows.len(), 1000, "records up to the last tick before the death");
    let buf = std::fs::read(out.join("run.mcap")).unwrap();
    let s = mcap::Summary::read(&buf).unwrap().expect("a finished file has its summary section");
    assert!(!s.chunk_indexes.is_empty());
    let m = messages(&out.join("run.mcap"));
    assert_eq!(m["/state"].len(), 1000);
    let events = &m["/events"];
    assert!(events.iter().any(|e| e["kind"] == "fault" && e["episode"] == "plant-died"), "{events:?}");
    assert!(events.iter().any(|e| e["kind"] == "safety-stop" && e["stop"]["kind"] == "plant-died"), "{events:?}");
}

/// The supervisor's peak private memory (RssAnon, sampled every 5 ms while it runs), KiB. Not
/// ru_maxrss: that counts the shared-memory pages of the record buffer the plant and supervisor
/// touch, which depend on how far the writer lags within the fixed buffer, not on the run's length.
/// Also gives the last VmHWM read (peak RSS, shared pages included), for the log.
fn peak_anon_kib(mut c: std::process::Command) -> (u64, u64, std::process::ExitStatus) {
    let mut child = c.stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let status_file = format!("/proc/{}/status", child.id());
    let field = |text: &str, name: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
    };
    let (mut peak, mut hwm) = (0, 0);
    loop {
        if let Ok(text) = std::fs::read_to_string(&status_file) {
            peak = peak.max(field(&text, "RssAnon:").unwrap_or(0));
            hwm = hwm.max(field(&text, "VmHWM:").unwrap_or(0));
        }
        if let Some(status) = child.try_wait().unwrap() {
            assert!(peak > 0, "no RssAnon read from {status_file}");
            return (peak, hwm, status);
        }
        // The sampling interval of the measurement, not a wait.
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Memory stays bounded: a 60 s lockstep run at 10 kHz (600 000 ticks, recorded, figures
/// drawn): the supervisor's private memory peaks within 10 % of that of a 6 s one.
#[test]
fn memory_of_a_60_s_run_is_that_of_a_6_s_run() {
    let _g = serial();
    let dir = tmp("rec-mem");
    let mut rss = Vec::new();
    for d in [6_u64, 60] {
        let out = dir.join(format!("run{d}"));
        let c = Run::new("scenarios/standard/fig3_11.toml", &out, &stack_name(&format!("mem{d}")))
            .lockstep()
            .wait("spin")
            .rate(10_000)
            .duration(d as f64)
            .record(out.join("run.mcap"))
            .figures()
            .command();
        let (kib, hwm, status) = peak_anon_kib(c);
        assert!(status.success(), "{d} s run: {status}");
        let s = summary(&out);
        assert_eq!(s["ticks"].as_u64().unwrap(), d * 10_000);
        assert_eq!(s["records_lost"], 0);
        eprintln!("{d} s at 10 kHz, lockstep, recorded: supervisor's peak RssAnon {kib} KiB (VmHWM {hwm} KiB)");
        rss.push(kib as f64);
        let _ = std::fs::remove_dir_all(&out);
    }
    assert!(rss[1] <= 1.1 * rss[0], "peak RssAnon {} KiB (60 s) against {} KiB (6 s)", rss[1], rss[0]);
}

/// Behind a state link (`path = "state"`, 2 ticks of sensor delay) the last rows' states never
/// reached the law: trace.csv has `NaN` there, the recording `u_law` null (as under a
/// fallback). The law was stepped on the same states in the same order, only later, so the
/// open-loop replay is exactly zero on every row that has a law output, and the others are
/// counted as the recording's fallbacks.
#[test]
fn replay_of_a_sensor_delayed_run_is_exactly_zero_where_the_law_answered() {
    let _g = serial();
    let dir = tmp("rec-state-link");
    let file =
        simulate_record("scenarios/thesis/fig4_38.toml", &dir.join("sim"), &["link.path=state", "link.delay_us=20000"]);
    let o = replay(&file, &dir.join("replay"), &[]);
    check(&o, "replay of a state-linked recording");
    let r = replay_stats(&dir.join("replay"));
    assert_eq!(r["first_differing_tick"], serde_json::Value::Null, "{r}");
    assert_eq!(r["max_abs_diff"], serde_json::json!([0.0, 0.0]), "{r}");
    let (h, rows) = trace(&dir.join("sim"));
    let u1 = h.iter().position(|c| c == "u1").unwrap();
    let nan = rows.iter().filter(|row| row[u1] == "NaN").count();
    assert_eq!(nan, 2, "the last two states were on their way");
    let diff = std::fs::read_to_string(dir.join("replay").join("replay_diff.csv")).unwrap();
    let fallbacks = diff.lines().skip(1).filter(|l| l.ends_with(",1")).count();
    assert_eq!(fallbacks, nan, "rows without a law output are not compared");
}
