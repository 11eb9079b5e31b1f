//! `supervisor top` against running stacks: interactively under tmux (the frame, the keys `l`,
//! `s`, `q` and Ctrl-C, a stack that ends under it), `--once`, and the refusals (no stack,
//! another user's stack). The stacks run at 200 Hz, far from what the machine can do: these
//! tests look at what top shows and does, not at timing. They wait on the stack's typed status
//! (`supervisor status --json`); top's own screen, which is what is under test, is polled.
//!
//! tmux is required: CI installs it (.ci/run), and without it these tests fail.

use crate::common;
use common::*;

use std::path::Path;
use std::process::{Child, Command, Output};
use std::time::{Duration, Instant};

/// A real-time stack `name` at 200 Hz for `seconds`, writing into `base/run` (its stdout and
/// stderr into files beside it).
fn start_stack(base: &Path, name: &str, seconds: f64) -> Child {
    Run::new("scenarios/standard/fig3_11.toml", base.join("run"), name)
        .realtime()
        .rate(200)
        .duration(seconds)
        // A stall of the loaded machine must not end the run: these tests are not about misses.
        .without_miss_policy()
        .stdout_to(base.join("stdout.txt"))
        .stderr_to(base.join("stderr.txt"))
        .spawn()
}

/// `supervisor stop --name NAME`, which must succeed.
fn stop(name: &str) {
    check(&supervisor().args(["stop", "--name", name]).output().unwrap(), "supervisor stop");
}

/// A tmux server of its own (a socket per test, no configuration), killed when dropped. Its
/// pane runs top, then prints top's exit status as `top exited CODE` and waits on the terminal
/// (`cat`), so that what top printed on leaving and how it exited stay readable.
struct Tmux {
    socket: String,
}

/// The line the pane prints after top left.
const EXITED: &str = "top exited ";

/// How long a frame may take to show what a test waits for.
const FRAME_LIMIT: Duration = Duration::from_secs(30);

impl Tmux {
    /// Starts `command` in a detached 120×50 session.
    fn start(tag: &str, command: &str) -> Self {
        let t = Tmux { socket: format!("tsm-top-{}-{tag}", std::process::id()) };
        let pane = format!("{command}; echo; echo \"{EXITED}$?\"; exec cat");
        let o = t.run(&["new-session", "-d", "-s", "top", "-x", "120", "-y", "50", &pane]);
        check(&o, "tmux new-session");
        t
    }

    fn run(&self, args: &[&str]) -> Output {
        Command::new("tmux")
            .arg("-L")
            .arg(&self.socket)
            .args(["-f", "/dev/null"])
            .args(args)
            .output()
            .expect("tmux runs (these tests require it: apt-get install tmux)")
    }

    /// The pane's text now.
    fn capture(&self) -> String {
        let o = self.run(&["capture-pane", "-p", "-t", "top"]);
        check(&o, "tmux capture-pane");
        String::from_utf8_lossy(&o.stdout).into_owned()
    }

    fn keys(&self, keys: &str) {
        check(&self.run(&["send-keys", "-t", "top", keys]), "tmux send-keys");
    }

    /// The frame, once `cond` holds for it (a panic with the last frame after [`FRAME_LIMIT`]).
    fn frame_where(&self, what: &str, cond: impl Fn(&str) -> bool) -> String {
        let start = Instant::now();
        loop {
            let f = self.capture();
            if cond(&f) {
                return f;
            }
            assert!(
                start.elapsed() < FRAME_LIMIT,
                "timed out after {FRAME_LIMIT:?} waiting for {what}; the last frame:\n{f}"
            );
            std::thread::sleep(POLL_INTERVAL);
        }
    }

    /// top's exit status and the pane's text after it left (a panic after [`FRAME_LIMIT`]).
    fn left(&self) -> (i32, String) {
        let pane = self.frame_where("top to leave", |f| f.contains(EXITED));
        let at = pane.find(EXITED).unwrap() + EXITED.len();
        let code = pane[at..].chars().take_while(|c| c.is_ascii_digit()).collect::<String>().parse().unwrap();
        (code, pane)
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = self.run(&["kill-server"]);
    }
}

/// The tick a frame shows (`tick K of N`).
fn tick_of(frame: &str) -> Option<u64> {
    frame.match_indices("tick ").find_map(|(at, _)| {
        let rest = &frame[at + 5..];
        let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
        (!digits.is_empty() && rest[digits.len()..].starts_with(" of ")).then(|| digits.parse().ok()).flatten()
    })
}

/// The K of "switched to LAW at tick K" in a frame.
fn switch_tick_of(frame: &str, law: &str) -> Option<u64> {
    let key = format!("switched to {law} at tick ");
    let at = frame.find(&key)? + key.len();
    frame[at..].chars().take_while(|c| c.is_ascii_digit()).collect::<String>().parse().ok()
}

fn top_command(name: &str) -> String {
    format!("{} top --name {name}", env!("CARGO_BIN_EXE_supervisor"))
}

/// Whether the pane still shows top's screen (the terminal was not given back).
fn shows_top(pane: &str) -> bool {
    pane.contains("tsm-rt top:")
}

/// The frame shows the stack's name, law and a growing tick; `l` switches the law (as
/// `supervisor status` sees, at the tick top names, which summary.json confirms); `q` leaves
/// top, gives the terminal back and leaves the stack running.
#[test]
fn top_under_tmux_shows_the_stack_switches_its_law_and_quits_leaving_it_running() {
    let _g = shared();
    let base = tmp("top-keys");
    let name = stack_name("top-keys");
    let mut child = start_stack(&base, &name, 120.0);
    wait_until_tick(&name, 1);
    let tmux = Tmux::start("keys", &top_command(&name));
    let first = tmux.frame_where("a frame with the name and a tick", |f| f.contains(&name) && tick_of(f).is_some());
    assert!(first.contains("law ch3"), "{first}");
    assert!(first.contains("mode realtime") && first.contains("rate 200 Hz"), "{first}");
    for what in
        ["round trip", "tick lateness", "compute", "joints", "plant-proc", "controller-proc", "faults and events"]
    {
        assert!(first.contains(what), "`{what}` missing:\n{first}");
    }
    let k1 = tick_of(&first).unwrap();
    let later = tmux.frame_where("a later tick", |f| tick_of(f).is_some_and(|k| k > k1));
    eprintln!("top showed tick {k1}, then {}", tick_of(&later).unwrap());

    tmux.keys("l");
    let s = wait_until(&name, "on ch4", |s| s.active_law == Some(LawId::Ch4));
    eprintln!("switched: status shows ch4 at tick {}", s.tick);
    let f = tmux.frame_where("the switch's result", |f| switch_tick_of(f, "ch4").is_some() && f.contains("law ch4"));
    let k_switch = switch_tick_of(&f, "ch4").unwrap();
    let header = format!("last switch: to ch4 at tick {k_switch}");
    assert!(f.contains(&header), "the header names the switch (`{header}`):\n{f}");

    tmux.keys("q");
    let (code, pane) = tmux.left();
    assert_eq!(code, 0, "{pane}");
    assert!(pane.contains(&format!("top: left `{name}` running")), "{pane}");
    assert!(!shows_top(&pane), "the terminal is given back:\n{pane}");
    let s = status(&name).expect("the stack still answers after top left");
    assert_eq!(s.state, StackState::Running);
    assert!(child.try_wait().unwrap().is_none(), "the stack still runs");

    stop(&name);
    assert!(child.wait().unwrap().success());
    let switches = &summary(&base.join("run"))["law_switches"];
    assert_eq!(switches[0]["to"], "ch4", "{switches}");
    assert_eq!(switches[0]["tick"], k_switch, "top names the tick the switch took effect: {switches}");
}

/// A stack that ends under top (it completes, or on a loaded machine may stop on a fault):
/// top gives the terminal back, prints the run's typed outcome (summary.json's) and exits with
/// the run's exit code.
#[test]
fn top_says_how_a_stack_that_ends_under_it_ended() {
    let _g = shared();
    let base = tmp("top-ends");
    let name = stack_name("top-ends");
    let mut child = start_stack(&base, &name, 4.0);
    wait_until_tick(&name, 1);
    let tmux = Tmux::start("ends", &top_command(&name));
    tmux.frame_where("a frame with a tick", |f| tick_of(f).is_some());
    let run_code = child.wait().unwrap().code();
    let (code, pane) = tmux.left();
    let s = summary(&base.join("run"));
    let ending = match (s["outcome"]["end"].as_str(), s["safety_stop"].as_str()) {
        (Some("completed"), None) => {
            assert_eq!(s["ticks"], 800);
            format!("completed: 800 ticks, {} deadline misses", s["deadline_misses"])
        }
        (Some("fault"), Some(reason)) => format!("safety stop after {} ticks: {reason}", s["ticks"]),
        other => panic!("a 4 s run ends by completing or on a fault: {other:?}"),
    };
    let line = format!("top: stack `{name}` ended: {ending}");
    assert!(pane.contains(&line), "`{line}` missing:\n{pane}");
    assert_eq!(Some(code), run_code, "top exits as the run did: {pane}");
    assert!(!shows_top(&pane), "the terminal is given back:\n{pane}");
}

/// `s` asks first; `y` stops the stack through the stop request; top prints the outcome.
#[test]
fn top_stops_the_stack_after_confirmation() {
    let _g = shared();
    let base = tmp("top-stop");
    let name = stack_name("top-stop");
    let mut child = start_stack(&base, &name, 120.0);
    wait_until_tick(&name, 1);
    let tmux = Tmux::start("stop", &top_command(&name));
    tmux.frame_where("a frame with a tick", |f| tick_of(f).is_some());
    tmux.keys("s");
    tmux.frame_where("the question", |f| f.contains("y stops it"));
    tmux.keys("n");
    tmux.frame_where("the cancellation", |f| f.contains("stop cancelled"));
    let k = status(&name).expect("the stack answers").tick;
    wait_until(&name, "running on after the cancelled stop", |s| s.state == StackState::Running && s.tick > k);
    tmux.keys("s");
    tmux.frame_where("the question again", |f| f.contains("y stops it"));
    tmux.keys("y");
    assert!(child.wait().unwrap().success());
    let (code, pane) = tmux.left();
    assert_eq!(code, 0, "{pane}");
    assert!(pane.contains(&format!("top: stack `{name}` ended: stopped by a stop command after")), "{pane}");
    assert_eq!(summary(&base.join("run"))["outcome"]["end"], "stop-command");
}

/// Ctrl-C leaves top like `q`: the terminal given back, the stack running.
#[test]
fn ctrl_c_leaves_top_and_the_stack_running() {
    let _g = shared();
    let base = tmp("top-ctrl-c");
    let name = stack_name("top-ctrl-c");
    let mut child = start_stack(&base, &name, 120.0);
    wait_until_tick(&name, 1);
    let tmux = Tmux::start("ctrl-c", &top_command(&name));
    tmux.frame_where("a frame with a tick", |f| tick_of(f).is_some());
    tmux.keys("C-c");
    let (code, pane) = tmux.left();
    assert_eq!(code, 0, "{pane}");
    assert!(!shows_top(&pane), "the terminal is given back:\n{pane}");
    assert!(pane.contains(&format!("top: left `{name}` running")), "{pane}");
    let k = status(&name).expect("the stack still answers").tick;
    wait_until(&name, "running on after top left", |s| s.state == StackState::Running && s.tick > k);
    stop(&name);
    assert!(child.wait().unwrap().success());
}

/// `--once` prints one frame of a running stack and exits 0; the list without `--name`; without
/// a stack it exits 2 at once, interactive or not.
#[test]
fn top_once_prints_a_frame_of_a_running_stack() {
    let _g = shared();
    let base = tmp("top-once");
    let name = stack_name("top-once");
    let mut child = start_stack(&base, &name, 120.0);
    let s = wait_until_tick(&name, 1);
    let o = supervisor().args(["top", "--once", "--name", &name]).output().unwrap();
    check(&o, "top --once");
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains(&name) && text.contains("law ch3") && text.contains("state running"), "{text}");
    assert!(tick_of(&text).is_some_and(|k| k >= s.tick), "{text}");
    assert!(text.contains(&format!("of {}", s.ticks_total)), "{text}");
    for what in [
        "round trip",
        "tick lateness",
        "compute",
        "|e| rad",
        "|u| N·m",
        "plant-proc",
        "controller-proc",
        "faults and events",
    ] {
        assert!(text.contains(what), "`{what}` missing:\n{text}");
    }
    // One row per joint of the two-link arm.
    let joints = text.lines().filter(|l| l.trim_start_matches('│').trim_start().starts_with(['1', '2'])).count();
    assert!(joints >= 2, "{text}");
    let o = supervisor().args(["top", "--once"]).output().unwrap();
    check(&o, "top --once (the list)");
    assert!(String::from_utf8_lossy(&o.stdout).contains(&name));

    stop(&name);
    assert!(child.wait().unwrap().success());

    let t = Instant::now();
    let o = supervisor().args(["top", "--once", "--name", &name]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains(&format!("no stack named `{name}` is running")), "{err}");
    assert!(t.elapsed() < Duration::from_secs(2), "took {:?}", t.elapsed());
    let o = supervisor().args(["top", "--name", &name]).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "interactive top refuses a missing stack before taking the terminal");
}

/// A user who cannot reach this user's stacks is told whose they are (exit 2).
#[test]
fn top_aimed_at_another_users_stack_says_so() {
    let _g = shared();
    // SAFETY: geteuid has no preconditions.
    assert_eq!(unsafe { libc::geteuid() }, 0, "this test runs as root, to run top as another user");
    let base = tmp("top-user");
    let name = stack_name("top-user");
    let mut child = start_stack(&base, &name, 120.0);
    wait_until_running(&name);
    let o = Command::new("setpriv")
        .args(["--reuid=65534", "--regid=65534", "--clear-groups"])
        .arg(env!("CARGO_BIN_EXE_supervisor"))
        .args(["top", "--once", "--name", &name])
        .output()
        .expect("setpriv (util-linux) runs");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("belongs to another user (uid 0)"), "{err}");
    stop(&name);
    assert!(child.wait().unwrap().success());
}
