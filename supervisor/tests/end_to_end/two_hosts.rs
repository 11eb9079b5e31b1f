//! Two hosts on one machine (`scripts/two-hosts.sh`): the plant side and the controller side
//! in two network namespaces joined by a veth pair, each with its own /dev/shm and
//! /tmp/iceoryx2, joined only by `link-proc` (the stack's services bridged over Zenoh), or on
//! the controller's side by the same bridge inside `controller-proc` (`--link-peer`,
//! `TSM_TWO_HOSTS_INPROCESS=1`), or on the plant's side inside `plant-proc` (`supervisor run
//! --link-inprocess`, `TSM_TWO_HOSTS_PLANT_INPROCESS=1`), or both.
//!
//! They need root (network namespaces, mounts); CI runs as root. Without the means to make
//! namespaces they are skipped with a note, or fail when `TSM_REQUIRE_TWO_HOSTS=1` (as
//! `.ci/run` sets). They run one at a time (a lock), each with its own stack, namespace and
//! veth names (`TSM_TWO_HOSTS_ID`).

use crate::common::*;

use std::collections::{HashMap, HashSet};
use std::io::Read as _;
use std::os::unix::fs::MetadataExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Whether network namespaces can be made here; panics instead of skipping when
/// `TSM_REQUIRE_TWO_HOSTS=1`.
fn namespaces_possible() -> bool {
    let probe = format!("tsmprobe{}", std::process::id() % 100_000);
    let ok =
        Command::new("ip").args(["netns", "add", &probe]).stderr(Stdio::null()).status().is_ok_and(|s| s.success())
            && Command::new("unshare").args(["-m", "true"]).status().is_ok_and(|s| s.success());
    let _ = Command::new("ip").args(["netns", "del", &probe]).stderr(Stdio::null()).status();
    if !ok {
        assert!(
            std::env::var("TSM_REQUIRE_TWO_HOSTS").as_deref() != Ok("1"),
            "TSM_REQUIRE_TWO_HOSTS=1 but network namespaces cannot be made here (root, iproute2, util-linux needed)"
        );
        eprintln!("skipped: network namespaces cannot be made here (needs root, ip, unshare)");
    }
    ok
}

/// A number unique to this test (namespace, veth and stack names).
fn unique_id(tag: u32) -> u32 {
    (std::process::id() % 500) * 100 + tag
}

fn bin_dir() -> PathBuf {
    Path::new(env!("CARGO_BIN_EXE_supervisor")).parent().unwrap().to_path_buf()
}

/// `scripts/two-hosts.sh SCENARIO OUT ARGS..`, started.
fn two_hosts(id: u32, scenario: &Path, out: &Path, state: &Path, args: &[&str], env: &[(&str, &str)]) -> Child {
    assert!(
        bin_dir().join("link-proc").is_file(),
        "no link-proc beside the supervisor: build it first (cargo build --release --features link-proc/zenoh)"
    );
    let mut c = Command::new(root().join("scripts/two-hosts.sh"));
    c.arg(scenario)
        .arg(out)
        .args(args)
        .env("TSM_RT_BIN_DIR", bin_dir())
        .env("TSM_TWO_HOSTS_ID", id.to_string())
        .env("TSM_TWO_HOSTS_STATE", state)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    for (k, v) in env {
        c.env(k, v);
    }
    c.spawn().unwrap()
}

/// `scripts/two-hosts.sh` run to its end, with `env` in its environment.
fn run_two_hosts_env(id: u32, scenario: &Path, out: &Path, args: &[&str], env: &[(&str, &str)]) -> Output {
    let state = out.with_extension("state");
    two_hosts(id, scenario, out, &state, args, env).wait_with_output().unwrap()
}

/// The script's environment for the controller host's link inside controller-proc.
const IN_PROCESS: &[(&str, &str)] = &[("TSM_TWO_HOSTS_INPROCESS", "1")];

/// The script's environment for the plant host's link inside plant-proc.
const PLANT_IN_PROCESS: &[(&str, &str)] = &[("TSM_TWO_HOSTS_PLANT_INPROCESS", "1")];

/// The script's environment for the link inside both processes.
const BOTH_IN_PROCESS: &[(&str, &str)] = &[("TSM_TWO_HOSTS_INPROCESS", "1"), ("TSM_TWO_HOSTS_PLANT_INPROCESS", "1")];

/// The commands (`/proc/PID/comm`) of the processes seen in each side's network namespace
/// while a run went on.
#[derive(Debug, Default)]
struct Seen {
    plant: HashSet<String>,
    controller: HashSet<String>,
}

impl Seen {
    /// The plant's side ran plant-proc (so the watch saw the run) and no link-proc.
    fn assert_no_link_proc_on_the_plant_side(&self) {
        assert!(self.plant.contains("plant-proc"), "no plant-proc seen on the plant's side: {self:?}");
        assert!(!self.plant.contains("link-proc"), "a link-proc ran on the plant's side: {self:?}");
    }

    /// The controller's side ran controller-proc and no link-proc.
    fn assert_no_link_proc_on_the_controller_side(&self) {
        assert!(
            self.controller.contains("controller-proc"),
            "no controller-proc seen on the controller's side: {self:?}"
        );
        assert!(!self.controller.contains("link-proc"), "a link-proc ran on the controller's side: {self:?}");
    }
}

/// The inode of network namespace `ns` (`ip netns` mounts it under /run/netns).
fn netns_inode(ns: &str) -> Option<u64> {
    std::fs::metadata(format!("/run/netns/{ns}")).ok().map(|m| m.ino())
}

/// Adds the command of every process in the network namespaces `plant` and `controller`
/// (inodes) to `seen`.
fn look(plant: u64, controller: u64, seen: &mut Seen) {
    let Ok(dir) = std::fs::read_dir("/proc") else { return };
    for e in dir.flatten() {
        let p = e.path();
        if !e.file_name().to_string_lossy().bytes().all(|b| b.is_ascii_digit()) {
            continue;
        }
        let Ok(ns) = std::fs::metadata(p.join("ns/net")) else { continue };
        let Ok(comm) = std::fs::read_to_string(p.join("comm")) else { continue };
        let comm = comm.trim().to_string();
        if ns.ino() == plant {
            seen.plant.insert(comm);
        } else if ns.ino() == controller {
            seen.controller.insert(comm);
        }
    }
}

/// [`run_two_hosts_env`], watching which processes run on each side (every 10 ms, from the
/// namespaces' creation to the script's end).
fn run_two_hosts_watched(id: u32, scenario: &Path, out: &Path, args: &[&str], env: &[(&str, &str)]) -> (Output, Seen) {
    let state = out.with_extension("state");
    let _ = std::fs::remove_file(&state);
    let mut child = two_hosts(id, scenario, out, &state, args, env);
    let pipe = |mut r: Box<dyn std::io::Read + Send>| {
        std::thread::spawn(move || {
            let mut v = Vec::new();
            let _ = r.read_to_end(&mut v);
            v
        })
    };
    let stdout = pipe(Box::new(child.stdout.take().unwrap()));
    let stderr = pipe(Box::new(child.stderr.take().unwrap()));
    let mut seen = Seen::default();
    let mut inodes = None;
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if inodes.is_none() {
            let st = read_state(&state);
            if let (Some(p), Some(c)) = (st.get("NS_PLANT"), st.get("NS_CONTROLLER")) {
                inodes = netns_inode(p).zip(netns_inode(c));
            }
        }
        if let Some((p, c)) = inodes {
            look(p, c, &mut seen);
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    (Output { status, stdout: stdout.join().unwrap(), stderr: stderr.join().unwrap() }, seen)
}

/// The controller's side ran with its link inside controller-proc: the script started a
/// controller-proc there and no link-proc (its state file has the one's pid, not the
/// other's).
fn assert_no_link_proc_on_the_controller_side(out: &Path) {
    let st = read_state(&out.with_extension("state"));
    assert!(st.contains_key("CONTROLLER_PID"), "{st:?}");
    assert!(!st.contains_key("LINK_PID"), "a link-proc ran on the controller's side: {st:?}");
}

/// The remote controller's last lifecycle message (its loop's counts) reached the supervisor:
/// the plant's last state crossed to it, and the link was still up when its answer crossed
/// back (summary.json has the counts only from that message).
fn assert_remote_controller_ended(s: &serde_json::Value) {
    assert!(
        s["send_failures"]["controller"].is_u64() && s["iceoryx2_sends"]["controller"].is_u64(),
        "no last lifecycle message of the remote controller: {} {}",
        s["send_failures"],
        s["iceoryx2_sends"]
    );
}

/// The KEY=VALUE lines the script writes.
fn read_state(state: &Path) -> HashMap<String, String> {
    std::fs::read_to_string(state)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| l.split_once('=').map(|(k, v)| (k.to_string(), v.to_string())))
        .collect()
}

/// Waits until the supervisor of the two-host run whose state file is `state` has drained
/// more than `ticks` ticks, from its typed status (`supervisor status --json`, asked inside
/// the supervisor's namespaces, `nsenter`: the plant's side has its own /dev/shm and
/// /tmp/iceoryx2). A real-time run writes trace.csv's rows only after its loop (they wait in
/// trace.spool), so the file cannot tell.
fn wait_for_ticks(state: &Path, ticks: u64, timeout: Duration) {
    let t = Instant::now();
    let mut last = String::new();
    while t.elapsed() < timeout {
        let st = read_state(state);
        if let (Some(pid), Some(name)) = (st.get("SUPERVISOR_PID"), st.get("NAME")) {
            let o = Command::new("nsenter")
                .args(["--target", pid, "--mount", "--net", env!("CARGO_BIN_EXE_supervisor")])
                .args(["status", "--name", name, "--json"])
                .output()
                .unwrap();
            match serde_json::from_slice::<StatusReport>(&o.stdout) {
                Ok(s) if s.state == StackState::Running && s.tick > ticks => return,
                Ok(s) => last = format!("{:?} at tick {}", s.state, s.tick),
                Err(_) => last = String::from_utf8_lossy(&o.stderr).into_owned(),
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    panic!("{}: the run did not pass tick {ticks} in {timeout:?}; last status: {last}", state.display());
}

fn text(o: &Output) -> String {
    format!("stdout:\n{}\nstderr:\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// The columns both traces have that do not depend on timing (the state, the torques, the
/// law and its internals).
fn deterministic_columns(dir: &Path, header: &[String]) -> Vec<Vec<String>> {
    let (h, rows) = trace(dir);
    let idx: Vec<usize> = header.iter().map(|c| h.iter().position(|x| x == c).unwrap()).collect();
    rows.iter().map(|r| idx.iter().map(|&i| r[i].clone()).collect()).collect()
}

/// The flags of a real-time run at 1 kHz for `seconds` across the two hosts: the newest torque
/// is applied (the zero-order hold of a HIL rig; see the 3 s test), no figures, quiet.
fn realtime_args(seconds: &'static str) -> Vec<&'static str> {
    vec![
        "--mode",
        "realtime",
        "--rate",
        "1000",
        "--duration",
        seconds,
        "--set",
        "realtime.accept=newest",
        "--no-figures",
        "--quiet",
    ]
}

fn faults_of(s: &serde_json::Value, kind: &str) -> Vec<serde_json::Value> {
    s["faults"].as_array().unwrap().iter().filter(|f| f["kind"] == kind).cloned().collect()
}

/// `supervisor run --link-inprocess` needs `--remote-controller` (and that, a side of the
/// link): bad usage, exit 2 with the reason, before any child starts. Needs no namespaces.
#[test]
fn the_link_inprocess_flag_without_a_remote_controller_is_bad_usage() {
    let base = tmp("2h-inprocess-usage");
    let f = root().join("scenarios/default.toml");
    for (extra, says) in [
        (&["--link-inprocess"][..], "need --remote-controller"),
        (&["--link-inprocess", "--link-listen", "tcp/127.0.0.1:7447"][..], "need --remote-controller"),
        (&["--remote-controller", "--link-inprocess"][..], "--remote-controller needs --link-listen"),
    ] {
        let o = supervisor()
            .args(["run", "--scenario"])
            .arg(&f)
            .arg("--out")
            .arg(base.join("run"))
            .args(extra)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{extra:?}\n{}", text(&o));
        assert!(String::from_utf8_lossy(&o.stderr).contains(says), "{extra:?}\n{}", text(&o));
    }
}

/// Lockstep across the two namespaces is byte-identical to `simulate` on a thesis case: every
/// column of trace.csv that does not hold a time (the state, the reference, the error, the
/// torques, the law and its internals), and the trace has all 800 rows.
#[test]
fn lockstep_across_two_namespaces_is_byte_identical_to_simulate() {
    lockstep_like_simulate("2h-lockstep", 1, &[], false);
}

/// The same with the controller host's link inside controller-proc (no link-proc there).
#[test]
fn lockstep_with_the_link_in_controller_proc_is_byte_identical_to_simulate() {
    if let Some((out, seen)) = lockstep_like_simulate("2h-lockstep-inproc", 14, IN_PROCESS, false) {
        assert_no_link_proc_on_the_controller_side(&out);
        seen.assert_no_link_proc_on_the_controller_side();
    }
}

/// The same with the plant host's link inside plant-proc (`supervisor run --link-inprocess`),
/// on fig3_11 with two scheduled switches, the first at tick 1 (its command published just
/// before START, so that it crosses by the link's sender thread or ahead of tick 0's state
/// from the plant's loop), the second at tick 400: no link-proc runs on the plant's side.
#[test]
fn lockstep_with_the_link_in_plant_proc_is_byte_identical_to_simulate() {
    if let Some((_, seen)) = lockstep_like_simulate("2h-lockstep-plant-inproc", 16, PLANT_IN_PROCESS, true) {
        seen.assert_no_link_proc_on_the_plant_side();
        assert!(seen.controller.contains("link-proc"), "the controller's side ran its link-proc: {seen:?}");
    }
}

/// The same with the link inside both processes: no link-proc on either side.
#[test]
fn lockstep_with_the_link_in_both_processes_is_byte_identical_to_simulate() {
    if let Some((out, seen)) = lockstep_like_simulate("2h-lockstep-both-inproc", 17, BOTH_IN_PROCESS, true) {
        seen.assert_no_link_proc_on_the_plant_side();
        seen.assert_no_link_proc_on_the_controller_side();
        assert_no_link_proc_on_the_controller_side(&out);
    }
}

/// Lockstep on fig3_11 (`switching`: with a switch to ch4 at tick 1 and back at tick 400)
/// across the namespaces against `simulate` (see the test above); returns the run's output
/// directory and what ran on each side (`None`: skipped).
fn lockstep_like_simulate(tag: &str, id_tag: u32, env: &[(&str, &str)], switching: bool) -> Option<(PathBuf, Seen)> {
    let _g = serial();
    if !namespaces_possible() {
        return None;
    }
    let base = tmp(tag);
    let mut f = root().join("scenarios/thesis/fig3_11.toml");
    if switching {
        let text = std::fs::read_to_string(&f).unwrap()
            + "\n[[switch]]\nt = 0.01\nlaw = \"ch4\"\n\n[[switch]]\nt = 4.0\nlaw = \"ch3\"\n";
        f = base.join("fig3_11_switching.toml");
        std::fs::write(&f, text).unwrap();
    }
    simulate(&f, &base.join("sim"), &[]);
    let (o, seen) = run_two_hosts_watched(
        unique_id(id_tag),
        &f,
        &base.join("run"),
        &["--mode", "lockstep", "--wait", "sleep", "--no-figures", "--quiet"],
        env,
    );
    check(&o, &format!("two hosts, lockstep {env:?}"));
    let (h_sim, _) = trace(&base.join("sim"));
    let (h_run, _) = trace(&base.join("run"));
    let common: Vec<String> = h_sim.iter().filter(|c| h_run.contains(c)).cloned().collect();
    for c in ["t", "q1", "q2", "u1", "u2", "law", "s1", "s2", "k1", "k7"] {
        assert!(common.iter().any(|x| x == c), "column {c} in both traces: {common:?}");
    }
    let sim = deterministic_columns(&base.join("sim"), &common);
    let run = deterministic_columns(&base.join("run"), &common);
    assert_eq!(run.len(), 800);
    assert_eq!(sim, run, "the trace across two hosts differs from simulate");
    assert_eq!(first_ten_columns(&base.join("sim")), first_ten_columns(&base.join("run")));
    let s = summary(&base.join("run"));
    assert_eq!(s["deadline_misses"], 0);
    assert_eq!(s["records_lost"], 0);
    assert_eq!(s["safety_stop"], serde_json::Value::Null);
    let ticks = |s: &serde_json::Value| -> Vec<u64> {
        s["law_switches"].as_array().unwrap().iter().map(|w| w["tick"].as_u64().unwrap()).collect()
    };
    assert_eq!(ticks(&s), if switching { vec![1, 400] } else { vec![] }, "{}", s["law_switches"]);
    assert_eq!(ticks(&s), ticks(&summary(&base.join("sim"))));
    assert_remote_controller_ended(&s);
    Some((base.join("run"), seen))
}

/// Real time at 1 kHz for 3 s across the two namespaces completes, with its round trip
/// reported (state sent → torque received, both on the plant's host). The plant applies the
/// newest torque (`realtime.accept = "newest"`, the zero-order hold of a HIL rig): a round
/// trip through the two links and TCP does not always answer within the tick on a loaded
/// 2-vCPU machine, and under the strict this-tick rule the N-miss policy could end the run.
#[test]
fn realtime_1khz_for_3s_across_two_namespaces_completes_with_its_round_trip() {
    realtime_1khz_for_3s("2h-rt", 2, &[], &[]);
}

/// The same over Zenoh's UDP link (`--link-proto udp`: datagrams, no retransmission; a lost
/// one is a lost sample, which the plant counts as a miss).
#[test]
fn realtime_1khz_for_3s_over_udp_completes_with_its_round_trip() {
    realtime_1khz_for_3s("2h-rt-udp", 11, &["--link-proto", "udp"], &[]);
}

/// The same with the controller host's link inside controller-proc: its loop puts each
/// torque on Zenoh itself, and the round trip is counted as through link-proc.
#[test]
fn realtime_1khz_for_3s_with_the_link_in_controller_proc_completes_with_its_round_trip() {
    if let Some((out, seen)) = realtime_1khz_for_3s("2h-rt-inproc", 15, &[], IN_PROCESS) {
        assert_no_link_proc_on_the_controller_side(&out);
        seen.assert_no_link_proc_on_the_controller_side();
    }
}

/// The same with the plant host's link inside plant-proc: its loop puts each state on Zenoh
/// itself, and no link-proc runs on the plant's side.
#[test]
fn realtime_1khz_for_3s_with_the_link_in_plant_proc_completes_with_its_round_trip() {
    if let Some((_, seen)) = realtime_1khz_for_3s("2h-rt-plant-inproc", 18, &[], PLANT_IN_PROCESS) {
        seen.assert_no_link_proc_on_the_plant_side();
    }
}

/// The same with the link inside both processes: no link-proc on either side.
#[test]
fn realtime_1khz_for_3s_with_the_link_in_both_processes_completes_with_its_round_trip() {
    if let Some((out, seen)) = realtime_1khz_for_3s("2h-rt-both-inproc", 19, &[], BOTH_IN_PROCESS) {
        seen.assert_no_link_proc_on_the_plant_side();
        seen.assert_no_link_proc_on_the_controller_side();
        assert_no_link_proc_on_the_controller_side(&out);
    }
}

/// Returns the run's output directory and what ran on each side (`None`: skipped).
fn realtime_1khz_for_3s(tag: &str, id_tag: u32, link: &[&str], env: &[(&str, &str)]) -> Option<(PathBuf, Seen)> {
    let _g = serial();
    if !namespaces_possible() {
        return None;
    }
    let base = tmp(tag);
    let f = root().join("scenarios/default.toml");
    let mut args = realtime_args("3");
    args.extend(link);
    let (o, seen) = run_two_hosts_watched(unique_id(id_tag), &f, &base.join("run"), &args, env);
    check(&o, &format!("two hosts, real time {link:?} {env:?}"));
    let s = summary(&base.join("run"));
    assert_eq!(s["ticks"], 3000, "{s}");
    assert_eq!(s["safety_stop"], serde_json::Value::Null);
    assert_remote_controller_ended(&s);
    let rt = &s["latency_ns"];
    let p50 = rt["p50"].as_f64().unwrap();
    // A hop through two link-procs and Zenoh over a veth: more than shared memory's few µs;
    // measured 0.5–1.1 ms at load 2.6–3.1 on the 2-vCPU VM, 5.4 ms at load 4 (README).
    assert!(p50 > 10_000.0 && p50 < 10_000_000.0, "round trip p50 {p50} ns");
    assert!(rt["p99"].as_f64().unwrap() >= p50);
    let (h, rows) = trace(&base.join("run"));
    let at = h.iter().position(|c| c == "roundtrip_ns").unwrap();
    let answered = rows.iter().filter(|r| r[at].parse::<u64>().unwrap_or(0) > 0).count();
    // Measured: 548 of 3000 at load 3.1 (each applied torque is a newer one than the last).
    assert!(answered > 300, "{answered} of 3000 ticks got a new torque across the link");
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("round trip"), "{out}");
    Some((base.join("run"), seen))
}

/// A `[link]` delay of 3 ticks on top of the network: the round trip grows by the delay (p50
/// within −0.3 / +1.0 ms of 3 ms more than without), and tracking matches `simulate` with the
/// same delay: joint angles within 2·10⁻² rad of it over the run, and max|e| after 2 s under
/// 5·10⁻³ rad on each joint (simulate's: 1.2·10⁻⁵ and 1.0·10⁻⁴). Looser than the same-host
/// test (2·10⁻³ rad, 3× simulate's error): the network adds 0.2–1 ms and its jitter to the
/// emulated 3 ms, so torques land one tick later than in simulate, and not always the same
/// ones (measured on the 2-vCPU VM: 7.7·10⁻³ rad apart, max|e| 3.4·10⁻⁴ and 2.9·10⁻³ rad).
#[test]
fn a_link_delay_of_3_ticks_adds_to_the_round_trip_and_tracks_like_simulate() {
    link_delay_of_3_ticks("2h-delay", &[]);
}

/// The same with the plant host's link inside plant-proc.
#[test]
fn a_link_delay_of_3_ticks_with_the_link_in_plant_proc_adds_to_the_round_trip() {
    link_delay_of_3_ticks("2h-delay-plant-inproc", PLANT_IN_PROCESS);
}

fn link_delay_of_3_ticks(tag: &str, env: &[(&str, &str)]) {
    let _g = serial();
    if !namespaces_possible() {
        return;
    }
    let base = tmp(tag);
    let f = root().join("scenarios/sweeps/standard_bl_1khz.toml");
    simulate(&f, &base.join("sim"), &["link.delay_us=3000", "ticks=3000"]);
    let common = [
        "--mode",
        "realtime",
        "--rate",
        "1000",
        "--set",
        "ticks=3000",
        "--set",
        "realtime.accept=newest",
        "--no-figures",
        "--quiet",
    ];
    // The pair of runs is about the link, not the machine: a try whose run without a [link]
    // had a round trip p50 over 2 ms (the network's is 0.2–1 ms; seen at 20–24 % steal: 3.0 ms,
    // which leaves no room to see the delay), or during which the VM took more than a tenth of
    // the CPU time, is run again, three tries in all; the last is judged (`common::tries`).
    let plain = tries(3, |_| {
        let o = run_two_hosts_env(unique_id(3), &f, &base.join("plain"), &common, env);
        check(&o, "two hosts, no [link]");
        let mut args = common.to_vec();
        args.extend(["--set", "link.delay_us=3000"]);
        let o = run_two_hosts_env(unique_id(4), &f, &base.join("run"), &args, env);
        check(&o, "two hosts with a 3-tick [link]");
        let plain = summary(&base.join("plain"))["latency_ns"]["p50"].as_f64().unwrap();
        (plain, (plain > 2e6).then(|| format!("the round trip p50 without a [link] was {plain} ns")))
    });
    let s = summary(&base.join("run"));
    let delayed = s["latency_ns"]["p50"].as_f64().unwrap();
    let grew = delayed - plain;
    assert!((2.7e6..=4.0e6).contains(&grew), "round trip p50 {plain} ns → {delayed} ns: grew by {grew} ns, not 3 ms");
    let (h, run) = trace(&base.join("run"));
    let (_, sim) = trace(&base.join("sim"));
    assert_eq!(run.len(), 3000);
    let col = |c: &str| h.iter().position(|x| x == c).unwrap();
    let (q1, q2) = (col("q1"), col("q2"));
    let v = |r: &Vec<String>, i: usize| r[i].parse::<f64>().unwrap();
    let dq = run
        .iter()
        .zip(&sim)
        .map(|(a, b)| (v(a, q1) - v(b, q1)).abs().max((v(a, q2) - v(b, q2)).abs()))
        .fold(0.0, f64::max);
    assert!(dq < 2e-2, "joint angles {dq} rad from simulate's");
    let e_run = s["max_abs_error_after_2s"].as_array().unwrap().clone();
    let e_sim = summary(&base.join("sim"))["max_abs_error_after_2s"].as_array().unwrap().clone();
    assert_eq!(e_run.len(), 2);
    for (a, b) in e_run.iter().zip(&e_sim) {
        assert!(a.as_f64().unwrap() < 5e-3, "max|e| after 2 s {a} rad (simulate's {b})");
    }
}

/// Runs the default scenario in real time across two hosts and calls `act` with the script's
/// state once `after_rows` ticks are in; returns the output and the output directory.
fn realtime_with(
    id: u32,
    tag: &str,
    extra: &[&str],
    after_rows: usize,
    env: &[(&str, &str)],
    act: impl FnOnce(&HashMap<String, String>),
) -> (Output, PathBuf) {
    let mut args = realtime_args("8");
    args.extend(extra);
    realtime_with_args(id, tag, &args, after_rows, env, act)
}

/// [`realtime_with`] with the whole of `supervisor run`'s flags given.
fn realtime_with_args(
    id: u32,
    tag: &str,
    args: &[&str],
    after_rows: usize,
    env: &[(&str, &str)],
    act: impl FnOnce(&HashMap<String, String>),
) -> (Output, PathBuf) {
    let base = tmp(tag);
    let out = base.join("run");
    let state = base.join("state");
    let f = root().join("scenarios/default.toml");
    let child = two_hosts(id, &f, &out, &state, args, env);
    wait_for_ticks(&state, after_rows as u64, Duration::from_secs(60));
    act(&read_state(&state));
    (child.wait_with_output().unwrap(), out)
}

/// The plant's side of the veth down for 2 s, then up again.
fn cut_for_2_s(st: &HashMap<String, String>) {
    let (ns, veth) = (&st["NS_PLANT"], &st["VETH_PLANT"]);
    let down = Command::new("ip").args(["-n", ns, "link", "set", veth, "down"]).status().unwrap();
    assert!(down.success());
    std::thread::sleep(Duration::from_secs(2));
    let up = Command::new("ip").args(["-n", ns, "link", "set", veth, "up"]).status().unwrap();
    assert!(up.success());
}

/// Every row from tick 0 to the last one, in order, and summary.json's ticks agree.
fn assert_complete_records(out: &Path) {
    let (h, rows) = trace(out);
    let t = h.iter().position(|c| c == "t").unwrap();
    let s = summary(out);
    assert_eq!(rows.len() as u64, s["ticks"].as_u64().unwrap());
    for (k, r) in rows.iter().enumerate() {
        let tk = r[t].parse::<f64>().unwrap();
        assert!((tk - k as f64 * 1e-3).abs() < 1e-9, "row {k} has t = {tk}");
    }
    assert_eq!(s["records_lost"], 0);
}

/// A partition (the veth down for 2 s) in the middle of a real-time run: the plant applies
/// its fallback (rows marked), counts the misses, and the N-miss policy (500 consecutive, the
/// default scenario's) stops the run safely; the records are complete up to the stop.
#[test]
fn a_partition_of_2_s_falls_back_counts_misses_and_stops_safely() {
    partition_stops_safely("2h-partition", 5, &[]);
}

/// The same with the plant host's link inside plant-proc: its loop's puts of the state into a
/// full Zenoh queue drop at once, and the plant runs on to the safe stop.
#[test]
fn a_partition_of_2_s_with_the_link_in_plant_proc_falls_back_counts_misses_and_stops_safely() {
    partition_stops_safely("2h-partition-plant-inproc", 24, PLANT_IN_PROCESS);
}

fn partition_stops_safely(tag: &str, id_tag: u32, env: &[(&str, &str)]) {
    let _g = serial();
    if !namespaces_possible() {
        return;
    }
    let (o, out) = realtime_with(unique_id(id_tag), tag, &[], 1500, env, cut_for_2_s);
    assert_eq!(o.status.code(), Some(1), "a safety stop exits 1\n{}", text(&o));
    let s = summary(&out);
    assert!(s["deadline_misses"].as_u64().unwrap() >= 500, "{}", s["deadline_misses"]);
    let stop = s["safety_stop"].as_str().unwrap_or_default();
    assert!(stop.contains("500 consecutive deadline misses"), "safety_stop: {stop}");
    let (h, rows) = trace(&out);
    let fb = h.iter().position(|c| c == "fallback").unwrap();
    let marked = rows.iter().filter(|r| !r[fb].is_empty() && r[fb] != "none" && r[fb] != "0").count();
    assert!(marked >= 500, "{marked} rows on the fallback");
    assert_complete_records(&out);
}

/// A partition of 2 s that heals, under a policy that lets the run go on (the N-miss limit
/// and the heartbeat timeout beyond the partition) and the strict torque gate
/// (`realtime.accept = "this-tick"`): the plant falls back at once and counts the misses,
/// summary.json has the partition as one deadline-miss episode (its first tick, its last and
/// the ticks it covered, at least 1.9 s of them), torques act again after it, and the run
/// completes. No torque older than the gate allows acts after the heal: every row that applied
/// one got its own tick's, within the tick and the plant's last poll of it (the samples the
/// partition held back reach the plant as stale torques, which are discarded and counted).
#[test]
fn a_partition_of_2_s_that_heals_is_one_episode_and_the_run_resumes() {
    partition_that_heals("2h-heal", 13, &[]);
}

/// The same with the plant host's link inside plant-proc: the plant's loop puts its states
/// into Zenoh's queue through the partition (dropped when it is full, as link-proc's sender's
/// are) and the run resumes after it.
#[test]
fn a_partition_of_2_s_that_heals_with_the_link_in_plant_proc_is_one_episode_and_the_run_resumes() {
    partition_that_heals("2h-heal-plant-inproc", 20, PLANT_IN_PROCESS);
}

fn partition_that_heals(tag: &str, id_tag: u32, env: &[(&str, &str)]) {
    // The tick (1 ms) and the plant's last poll of it: with `hybrid` it naps 20 µs between
    // polls, and a nap's wake-up can be late, so the torque of its own tick is taken up to
    // ~0.1 ms past the deadline (seen on a quiet machine: 1.006–1.089 ms, five of 8000 ticks). A
    // sample the partition held back is seconds old.
    const WITHIN_TICK_NS: u64 = 1_200_000;
    // Held back by the partition: a sample sent before the cut arrives at the heal, 2 s old. A
    // try whose plant took its own tick's torques later than WITHIN_TICK_NS (the machine held it
    // off its core) is run again; what must hold on every try is that nothing that old is
    // applied.
    const HELD_BACK_NS: u64 = 100_000_000;
    let _g = serial();
    if !namespaces_possible() {
        return;
    }
    let args = [
        "--mode",
        "realtime",
        "--rate",
        "1000",
        "--duration",
        "8",
        "--set",
        "realtime.accept=this-tick",
        "--set",
        "safety.max_consecutive_misses=100000",
        "--set",
        "safety.heartbeat_timeout_ms=10000",
        "--no-figures",
        "--quiet",
    ];
    // A try in which the plant saw an applied torque only after its tick (the machine held the
    // plant off its core) is spoiled and run again; the last is judged (`common::tries`).
    let (o, out) = tries(3, |n| {
        let (o, out) = realtime_with_args(unique_id(id_tag), &format!("{tag}-{n}"), &args, 1500, env, cut_for_2_s);
        let late = if o.status.success() && out.join("trace.csv").is_file() {
            let (h, rows) = trace(&out);
            let (fb, rt) =
                (h.iter().position(|x| x == "fallback").unwrap(), h.iter().position(|x| x == "roundtrip_ns").unwrap());
            rows.iter().filter(|r| r[fb] == "none" && r[rt].parse::<u64>().unwrap_or(0) >= WITHIN_TICK_NS).count()
        } else {
            0
        };
        let s = summary(&out);
        let stalls = machine_stalls(&s);
        let reason = if !stalls.is_empty() {
            Some(format!("plant stalls {stalls:?}"))
        } else {
            (late > 0).then(|| format!("{late} applied torques seen after their tick"))
        };
        ((o, out), reason)
    });
    check(&o, "two hosts, a partition that heals");
    let s = summary(&out);
    assert_eq!(s["ticks"], 8000, "{s}");
    assert_eq!(s["safety_stop"], serde_json::Value::Null);
    assert_eq!(faults_of(&s, "remote-lost"), Vec::<serde_json::Value>::new(), "{}", s["faults"]);
    let long: Vec<_> =
        faults_of(&s, "deadline-miss").into_iter().filter(|f| f["ticks"].as_u64().unwrap() >= 1000).collect();
    assert_eq!(long.len(), 1, "the partition is one episode: {long:?}");
    let e = &long[0];
    let (first, ticks, last) =
        (e["tick"].as_u64().unwrap(), e["ticks"].as_u64().unwrap(), e["end_tick"].as_u64().unwrap());
    assert_eq!(last, first + ticks - 1, "{e}");
    assert!(ticks >= 1900, "the episode covers the 2 s partition: {e}");
    assert!(last < 8000 - 500, "the episode ends well before the run: {e}");
    let (h, rows) = trace(&out);
    let col = |c: &str| h.iter().position(|x| x == c).unwrap();
    let (fb, rt, stale) = (col("fallback"), col("roundtrip_ns"), col("stale"));
    let applied = |r: &Vec<String>| r[fb] == "none";
    let resumed = rows[last as usize + 1..].iter().filter(|r| applied(r)).count();
    assert!(resumed >= 300, "{resumed} ticks after the partition applied a torque");
    let mut late = 0;
    for (k, r) in rows.iter().enumerate().filter(|(_, r)| applied(r)) {
        let rtt: u64 = r[rt].parse().unwrap();
        assert!(rtt > 0 && rtt < HELD_BACK_NS, "tick {k} applied a torque with a round trip of {rtt} ns");
        late += usize::from(rtt >= WITHIN_TICK_NS);
    }
    eprintln!("{late} applied torques taken more than {WITHIN_TICK_NS} ns after their state (the last try)");
    let stale_after: u64 = rows[first as usize..].iter().map(|r| r[stale].parse::<u64>().unwrap_or(0)).sum();
    eprintln!("the partition: ticks {first}..={last}; {stale_after} stale torques discarded from its start");
    assert_complete_records(&out);
}

/// The remote controller killed (SIGKILL) mid-run: its heartbeat goes silent and the
/// supervisor reports `remote-lost` and stops safely (the N-miss policy is set out of reach,
/// so that the heartbeat is what detects it).
#[test]
fn a_killed_remote_controller_is_detected_by_its_heartbeat() {
    killed_remote_controller("2h-kill-ctl", 6, &[]);
}

/// The same with the plant host's link inside plant-proc.
#[test]
fn a_killed_remote_controller_is_detected_by_its_heartbeat_with_the_link_in_plant_proc() {
    killed_remote_controller("2h-kill-ctl-plant-inproc", 21, PLANT_IN_PROCESS);
}

fn killed_remote_controller(tag: &str, id_tag: u32, env: &[(&str, &str)]) {
    let _g = serial();
    if !namespaces_possible() {
        return;
    }
    let (o, out) =
        realtime_with(unique_id(id_tag), tag, &["--set", "safety.max_consecutive_misses=100000"], 1000, env, |st| {
            let pid: i32 = st["CONTROLLER_PID"].parse().unwrap();
            // SAFETY: kill(2) on the controller-proc the script started for this test.
            assert_eq!(unsafe { libc::kill(pid, libc::SIGKILL) }, 0);
        });
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let s = summary(&out);
    let lost = faults_of(&s, "remote-lost");
    assert_eq!(lost.len(), 1, "{}", s["faults"]);
    assert!(lost[0]["detail"].as_str().unwrap().contains("no heartbeat"), "{}", lost[0]);
    let ms = lost[0]["detection_ms"].as_f64().unwrap();
    // The timeout runs from the last heartbeat, which is up to one heartbeat period (100 ms)
    // older than the last torque.
    assert!((900.0..3000.0).contains(&ms), "detected {ms} ms after the last torque (timeout 1000 ms)");
    assert!(s["safety_stop"].as_str().unwrap().contains("remote controller was lost"), "{}", s["safety_stop"]);
    assert_complete_records(&out);
}

/// The plant host's link-proc killed (SIGKILL): the supervisor sees its child die and reports
/// `remote-lost` at once, and stops safely.
#[test]
fn a_killed_link_proc_is_detected() {
    let _g = serial();
    if !namespaces_possible() {
        return;
    }
    let (o, out) = realtime_with(
        unique_id(7),
        "2h-kill-link",
        &["--set", "safety.max_consecutive_misses=100000"],
        1000,
        &[],
        |st| {
            let sup: u32 = st["SUPERVISOR_PID"].parse().unwrap();
            let link = children_named(sup, "link-proc");
            assert_eq!(link.len(), 1, "the supervisor's link-proc: {link:?}");
            // SAFETY: kill(2) on the link-proc of this test's supervisor.
            assert_eq!(unsafe { libc::kill(link[0] as i32, libc::SIGKILL) }, 0);
        },
    );
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let s = summary(&out);
    let lost = faults_of(&s, "remote-lost");
    assert_eq!(lost.len(), 1, "{}", s["faults"]);
    assert!(lost[0]["detail"].as_str().unwrap().contains("link-proc exited"), "{}", lost[0]);
    assert!(lost[0]["detection_ms"].as_f64().unwrap() < 500.0, "{}", lost[0]);
    assert_complete_records(&out);
}

/// plant-proc killed (SIGKILL) with the plant host's link inside it: the link goes with it,
/// the supervisor sees its child die and reports `plant-died` (no `remote-lost`: there is no
/// link-proc to wait for), exits 1 well before the 8 s run would have ended, and the records
/// are complete up to the death.
#[test]
fn a_killed_plant_proc_with_the_link_inside_it_is_the_plants_death() {
    let _g = serial();
    if !namespaces_possible() {
        return;
    }
    let mut killed = None;
    let (o, out) = realtime_with(unique_id(23), "2h-kill-plant-inproc", &[], 1000, PLANT_IN_PROCESS, |st| {
        let sup: u32 = st["SUPERVISOR_PID"].parse().unwrap();
        assert_eq!(children_named(sup, "link-proc"), Vec::<u32>::new(), "a link-proc on the plant's side");
        let plant = children_named(sup, "plant-proc");
        assert_eq!(plant.len(), 1, "the supervisor's plant-proc: {plant:?}");
        // SAFETY: kill(2) on the plant-proc of this test's supervisor.
        assert_eq!(unsafe { libc::kill(plant[0] as i32, libc::SIGKILL) }, 0);
        killed = Some(Instant::now());
    });
    let after = killed.unwrap().elapsed();
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(after < Duration::from_secs(6), "the two hosts ended {after:?} after the kill");
    let s = summary(&out);
    assert_eq!(faults_of(&s, "plant-died").len(), 1, "{}", s["faults"]);
    assert_eq!(faults_of(&s, "remote-lost"), Vec::<serde_json::Value>::new(), "{}", s["faults"]);
    let (h, rows) = trace(&out);
    let t = h.iter().position(|c| c == "t").unwrap();
    assert!(rows.len() >= 1000 && rows.len() < 8000, "{} rows", rows.len());
    for (k, r) in rows.iter().enumerate() {
        assert!((r[t].parse::<f64>().unwrap() - k as f64 * 1e-3).abs() < 1e-9, "row {k}");
    }
}

/// The child processes of `pid` (any of its threads) whose command is `comm`.
fn children_named(pid: u32, comm: &str) -> Vec<u32> {
    let mut found = Vec::new();
    for task in std::fs::read_dir(format!("/proc/{pid}/task")).unwrap().flatten() {
        let children = std::fs::read_to_string(task.path().join("children")).unwrap_or_default();
        for c in children.split_whitespace().filter_map(|c| c.parse::<u32>().ok()) {
            if std::fs::read_to_string(format!("/proc/{c}/comm")).is_ok_and(|s| s.trim() == comm) {
                found.push(c);
            }
        }
    }
    found
}

/// A controller built for other sample types (a six-joint arm against the plant's two) finds
/// the mirrors of the plant's services and is refused with the incompatible-types message;
/// the plant's supervisor never sees it ready.
#[test]
fn a_peer_with_other_sample_types_is_refused() {
    peer_with_other_sample_types("2h-types", 8, &[]);
}

/// The same with the plant host's link inside plant-proc: it describes the services as
/// link-proc --plant does.
#[test]
fn a_peer_with_other_sample_types_is_refused_with_the_link_in_plant_proc() {
    peer_with_other_sample_types("2h-types-plant-inproc", 22, PLANT_IN_PROCESS);
}

fn peer_with_other_sample_types(tag: &str, id_tag: u32, env: &[(&str, &str)]) {
    let _g = serial();
    if !namespaces_possible() {
        return;
    }
    let base = tmp(tag);
    let out = base.join("run");
    let f = root().join("scenarios/thesis/fig3_11.toml");
    let other = root().join("scenarios/robots/ur5_ch3.toml");
    assert!(other.is_file());
    let other = other.display().to_string();
    let mut env = env.to_vec();
    env.push(("TSM_TWO_HOSTS_CONTROLLER_SCENARIO", &other));
    let child = two_hosts(
        unique_id(id_tag),
        &f,
        &out,
        &base.join("state"),
        &["--mode", "lockstep", "--no-figures", "--quiet", "--ready-timeout", "15"],
        &env,
    );
    let o = child.wait_with_output().unwrap();
    let all = text(&o);
    assert_eq!(o.status.code(), Some(2), "{all}");
    // The wire version (`/vN/`) is whatever this build's is: the types differ in the joints.
    let refused = all.lines().find(|l| l.contains("but this build sends")).unwrap_or_default();
    assert!(
        refused.contains("carries `tsm-rt/StateSample/v")
            && refused.contains("/dof2` but this build sends `tsm-rt/StateSample/v")
            && refused.contains("/dof6`"),
        "{all}"
    );
    assert!(all.contains("start-up timed out waiting for controller"), "{all}");
}

/// A stack across two namespaces, run for 12 s at 1 kHz over `proto` (tcp or udp) with the
/// link's authentication `link_flag` (`--link-tls` or `--link-users`, given the directory of
/// `scripts/link-certs.sh`), while a third namespace, wired to the plant's, tries to join it: for each of `strangers`
/// (what, and its link-proc's authentication flags given that directory) a link-proc and a
/// `controller-proc --remote` for the same stack, one after the other.
struct BesideStrangers {
    out: PathBuf,
    stack: Output,
    attempts: Vec<(&'static str, Output)>,
}

fn beside_strangers(
    tag: &str,
    id_tag: u32,
    proto: &str,
    link_flag: &str,
    strangers: impl Fn(&Path) -> Vec<(&'static str, String)>,
) -> BesideStrangers {
    let base = tmp(tag);
    let certs = base.join("certs");
    let o = Command::new(root().join("scripts/link-certs.sh")).arg(&certs).output().unwrap();
    check(&o, "link-certs.sh");
    let out = base.join("run");
    let state = base.join("state");
    let id = unique_id(id_tag);
    let f = root().join("scenarios/default.toml");
    let certs_s = certs.display().to_string();
    let mut args = realtime_args("12");
    args.extend(["--link-proto", proto, link_flag, &certs_s]);
    let child = two_hosts(id, &f, &out, &state, &args, &[]);
    wait_for_ticks(&state, 500, Duration::from_secs(60));
    let st = read_state(&state);
    let stranger = Stranger::wire(id, &st["NS_PLANT"]);
    let bin = bin_dir();
    assert_eq!(st["PROTO"], proto);
    let endpoint = format!("{proto}/{}:{}", st["IP_PLANT"], st["PORT"]);
    let scenario = out.join("scenario.toml");
    // The control: the stranger reaches the plant's link port, so a refusal below is the
    // authentication's and not the network's. Over TCP the connection is made. Over UDP there
    // is no handshake to see; a TCP probe of the same address and port is answered with a
    // reset (nothing listens on TCP there), which shows that the plant's host is reached.
    let reach = Command::new("ip")
        .args(["netns", "exec", &stranger.ns, "bash", "-c"])
        .arg(format!("exec 3<>/dev/tcp/{}/{}", st["IP_PLANT"], st["PORT"]))
        .output()
        .unwrap();
    let reached = match proto {
        "tcp" => reach.status.success(),
        _ => String::from_utf8_lossy(&reach.stderr).contains("Connection refused"),
    };
    assert!(
        reached,
        "the stranger's namespace cannot reach {endpoint}: its refusals would prove nothing\n{}",
        text(&reach)
    );
    let attempt = |auth: &str| {
        let script = format!(
            "mount -t tmpfs tmpfs /dev/shm && mount -t tmpfs tmpfs /tmp/iceoryx2 && \
             {bin}/link-proc --name {name} --peer {endpoint} {auth} & link=$!; \
             {bin}/controller-proc --name {name} --scenario {sc} --remote --start-timeout 5; rc=$?; \
             kill -TERM $link; wait $link; exit $rc",
            bin = bin.display(),
            name = st["NAME"],
            sc = scenario.display()
        );
        Command::new("ip")
            .args(["netns", "exec", &stranger.ns, "unshare", "-m", "--propagation", "private", "sh", "-c", &script])
            .output()
            .unwrap()
    };
    let attempts = strangers(&certs).into_iter().map(|(what, auth)| (what, attempt(&auth))).collect();
    let stack = child.wait_with_output().unwrap();
    drop(stranger);
    BesideStrangers { out, stack, attempts }
}

impl BesideStrangers {
    /// Every stranger was refused in the handshake: no mirror of the plant's services ever
    /// appeared on its side (its controller-proc gave up with "no stack named …"), so none of
    /// its samples could reach the plant; and no second controller's torques came.
    fn assert_refused(&self) -> serde_json::Value {
        for (what, a) in &self.attempts {
            assert_eq!(a.status.code(), Some(2), "the stranger with {what}:\n{}", text(a));
            assert!(
                String::from_utf8_lossy(&a.stderr).contains("no stack named"),
                "the stranger with {what} saw the plant's services:\n{}",
                text(a)
            );
        }
        let s = summary(&self.out);
        assert_eq!(s["duplicate_torques"], 0, "torques from a second controller:\n{}", text(&self.stack));
        s
    }

    /// The stack ran all its 12 000 ticks beside the strangers: no safety stop, no
    /// `remote-lost` fault.
    fn assert_ran_to_its_end(&self, s: &serde_json::Value) {
        check(&self.stack, "the stack beside the strangers");
        assert_eq!(s["ticks"], 12000);
        assert_eq!(s["safety_stop"], serde_json::Value::Null);
        assert_eq!(faults_of(s, "remote-lost"), Vec::<serde_json::Value>::new(), "{}", s["faults"]);
    }
}

/// No stranger gets in: the link runs over TLS with mutual authentication (certificates from
/// `scripts/link-certs.sh`). The strangers come with a certificate of another CA and over plain
/// TCP without one; both are refused, and the real controller, with the link's certificate,
/// runs the stack meanwhile.
#[test]
fn a_stranger_without_the_links_certificate_is_refused() {
    let _g = serial();
    if !namespaces_possible() {
        return;
    }
    let r = beside_strangers("2h-stranger", 9, "tcp", "--link-tls", |certs| {
        vec![
            ("a certificate of another CA", format!("--tls {}", certs.join("stranger").display())),
            ("no certificate", String::new()),
        ]
    });
    let s = r.assert_refused();
    let o = &r.stack;
    // Upstream's TLS link is unsound (zenoh issue #2557: its TlsStream is read and written from
    // two tasks at once, which rustls does not support). A stranger's failed handshake can then
    // abort the listening link-proc: seen once in three runs here, "memory allocation of
    // 140022644856976 bytes failed" in `<rustls::Error as Clone>::clone` under
    // `LinkUnicastTls::write_all`. The stranger still gets nothing in, and the plant's side
    // must then stop safely, by whichever comes first: the N-miss policy (the link is dead
    // while the aborting process prints its backtrace) or `remote-lost` (its exit). Otherwise
    // the stack runs to its end. The abort is known by its message in the link's stderr.
    // (`--link-users`, below, has no such branch.)
    let link_died = text(o).contains("memory allocation of");
    if link_died {
        assert_eq!(o.status.code(), Some(1), "{}", text(o));
        let stop = s["safety_stop"].as_str().unwrap_or_default();
        assert!(
            stop.contains("consecutive deadline misses") || stop.contains("remote controller was lost"),
            "the plant's side did not stop safely after its link died: {stop}"
        );
        assert_complete_records(&r.out);
        eprintln!("note: the plant's link-proc died beside the strangers (zenoh #2557); the stack stopped safely");
    } else {
        check(o, "the stack beside the strangers");
        assert_eq!(s["ticks"], 12000);
        assert_eq!(s["safety_stop"], serde_json::Value::Null);
    }
}

/// The allow-list beside TLS: Zenoh's user-password authentication (`--link-users`, files from
/// `scripts/link-certs.sh`; a connecting peer proves with an HMAC of a fresh nonce that it knows
/// a listed user's password). A stranger that presents the controller's user with another
/// password, and one that presents no user, are refused in the handshake; no TLS is involved,
/// so the stack must run to its end beside them.
#[test]
fn a_stranger_without_the_links_password_is_refused_and_the_run_goes_on() {
    let _g = serial();
    if !namespaces_possible() {
        return;
    }
    let r = beside_strangers("2h-stranger-users", 10, "tcp", "--link-users", |certs| {
        vec![
            (
                "the controller's user and another password",
                format!("--users {}", certs.join("stranger/users").display()),
            ),
            ("no user", String::new()),
        ]
    });
    let s = r.assert_refused();
    r.assert_ran_to_its_end(&s);
}

/// TLS over UDP: with `--link-tls` and `--link-proto udp` the link runs QUIC (quinn, TLS 1.3,
/// mutual authentication with the same certificates). The strangers come with a certificate of
/// another CA over QUIC and over plain UDP without one; both are refused. QUIC's TLS state is
/// quinn's own, not the TLS link's shared `TlsStream` of zenoh #2557, so the stack must run to
/// its end beside them, with no safe-stop branch.
#[test]
fn a_stranger_without_the_links_certificate_over_quic_is_refused_and_the_run_goes_on() {
    let _g = serial();
    if !namespaces_possible() {
        return;
    }
    let r = beside_strangers("2h-stranger-quic", 12, "udp", "--link-tls", |certs| {
        vec![
            ("a certificate of another CA, over QUIC", format!("--tls {}", certs.join("stranger").display())),
            ("no certificate, over plain UDP", String::new()),
        ]
    });
    let s = r.assert_refused();
    r.assert_ran_to_its_end(&s);
}

/// A third namespace wired to the plant's by a veth pair of its own (removed on drop).
struct Stranger {
    ns: String,
    veth: String,
}

impl Stranger {
    fn wire(id: u32, plant_ns: &str) -> Self {
        let (ns, veth, peer) = (format!("tsmS{id}"), format!("tvS{id}"), format!("tvT{id}"));
        let net = format!("10.250.{}", id % 250);
        let ip = |args: &[&str]| {
            let s = Command::new("ip").args(args).status().unwrap();
            assert!(s.success(), "ip {args:?}");
        };
        let me = Self { ns: ns.clone(), veth: veth.clone() };
        ip(&["netns", "add", &ns]);
        ip(&["link", "add", &veth, "type", "veth", "peer", "name", &peer]);
        ip(&["link", "set", &veth, "netns", &ns]);
        ip(&["link", "set", &peer, "netns", plant_ns]);
        ip(&["-n", &ns, "addr", "add", &format!("{net}.2/24"), "dev", &veth]);
        ip(&["-n", plant_ns, "addr", "add", &format!("{net}.1/24"), "dev", &peer]);
        ip(&["-n", &ns, "link", "set", "lo", "up"]);
        ip(&["-n", &ns, "link", "set", &veth, "up"]);
        ip(&["-n", plant_ns, "link", "set", &peer, "up"]);
        ip(&["-n", &ns, "route", "add", "default", "via", &format!("{net}.1")]);
        me
    }
}

impl Drop for Stranger {
    fn drop(&mut self) {
        let _ = Command::new("ip").args(["netns", "del", &self.ns]).status();
        let _ = Command::new("ip").args(["link", "del", &self.veth]).stderr(Stdio::null()).status();
    }
}

/// `scripts/two-hosts-bench.sh OUT 1 none tcp --blocks 2` measures every case: the stack on
/// shared memory, the stack across the namespaces through the bridge (link-proc on both sides,
/// the controller's inside controller-proc, both inside the processes) and the paced Zenoh pair
/// in the same namespaces, interleaved in two blocks each; each case has its percentiles,
/// ticks, misses and the machine's steal, the pair its two halves, and the pair lost no ping.
#[test]
fn the_two_hosts_bench_measures_every_case() {
    let _g = serial();
    if !namespaces_possible() {
        return;
    }
    let out = tmp("2h-bench");
    let o = Command::new(root().join("scripts/two-hosts-bench.sh"))
        .arg(&out)
        .args(["1", "none", "tcp", "--blocks", "2"])
        .env("TSM_RT_BIN_DIR", bin_dir())
        .output()
        .unwrap();
    check(&o, "two-hosts-bench.sh");
    let b: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("bench.json")).unwrap()).unwrap();
    assert_eq!((b["proto"].as_str(), b["rate_hz"].as_u64(), b["blocks"].as_u64()), (Some("tcp"), Some(1000), Some(2)));
    for case in ["shm", "bridge", "bridge-inprocess", "bridge-inprocess-both", "zenoh-pair"] {
        let c = &b["cases"][case];
        let p50 = c["p50"].as_f64().unwrap_or_else(|| panic!("{case}: {c}"));
        assert!(p50 > 1_000.0 && p50 <= c["p99"].as_f64().unwrap(), "{case}: {c}");
        assert!(c["p99"].as_f64().unwrap() <= c["p999"].as_f64().unwrap(), "{case}: {c}");
        assert!(c["misses"].is_u64(), "{case}: {c}");
        assert!(c["steal_pct"].is_number() || c["steal_pct"].is_null(), "{case}: {c}");
    }
    assert_eq!(b["cases"]["shm"]["ticks"], 1000);
    for case in ["bridge", "bridge-inprocess", "bridge-inprocess-both", "zenoh-pair"] {
        assert_eq!(b["cases"][case]["ticks"], 1000, "{case}: two blocks of 500 ticks");
    }
    let halves = b["cases"]["zenoh-pair"]["halves"].as_array().unwrap();
    assert_eq!(halves.len(), 2);
    for h in halves {
        assert_eq!((h["blocks"].as_u64(), h["ticks"].as_u64()), (Some(1), Some(500)), "{h}");
        assert!(h["misses"].is_u64() && h["p99"].as_u64().unwrap() >= h["p50"].as_u64().unwrap(), "{h}");
    }
    let pair = &b["cases"]["zenoh-pair"];
    assert_eq!((pair["pings_sent"].as_u64(), pair["pings_lost"].as_u64()), (Some(1000), Some(0)), "{pair}");
}
