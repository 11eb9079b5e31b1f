//! `supervisor top` against running stacks: interactively under tmux (the frame, the keys `l`,
//! `s` and `q`, a stack that ends under it), `--once`, and the refusals (no stack, another
//! user's stack). The stacks run at 200 Hz, far from what the machine can do: these tests look
//! at what top shows and does, not at timing.

use crate::common;
use common::*;

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use supervisor::client::request;
use tsm_wire::ipc::{ControlRequest, LawCode, RequestKind, RunState};

/// A real-time stack `name` at 200 Hz for `seconds`, writing into `out`.
fn start_stack(out: &Path, name: &str, seconds: &str) -> Child {
    supervisor()
        .args(["run", "--mode", "realtime", "--no-figures", "--quiet", "--name", name, "--scenario"])
        .arg(root().join("scenarios/standard/fig3_11.toml"))
        .arg("--out")
        .arg(out)
        .args(["--rate", "200", "--duration", seconds])
        // A stall of the loaded machine must not end the run: these tests are not about misses.
        .args(["--set", "safety.max_consecutive_misses=0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// `f` until it gives a value, or a panic naming `what` after `limit`.
fn wait_for<T>(what: &str, limit: Duration, mut f: impl FnMut() -> Option<T>) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(start.elapsed() < limit, "timed out after {limit:?} waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn status(name: &str) -> Option<tsm_wire::ipc::ControlResponse> {
    request(name, ControlRequest { kind: RequestKind::STATUS, law: LawCode::default() }, Duration::from_millis(500)).ok()
}

fn wait_running(name: &str) {
    wait_for(&format!("stack {name} running"), Duration::from_secs(20), || {
        status(name).filter(|r| r.state == RunState::RUNNING)
    });
}

/// A tmux server of its own (a socket per test), killed when dropped.
struct Tmux {
    socket: String,
}

impl Tmux {
    /// Starts `command` in a detached 120×50 session.
    fn start(tag: &str, command: &str) -> Self {
        let t = Tmux { socket: format!("tsm-top-{}-{tag}", std::process::id()) };
        let o = t.run(&["new-session", "-d", "-s", "top", "-x", "120", "-y", "50", command]);
        check(&o, "tmux new-session");
        t
    }

    fn run(&self, args: &[&str]) -> Output {
        Command::new("tmux").arg("-L").arg(&self.socket).args(args).output().expect("tmux runs (apt-get install tmux)")
    }

    /// The pane's text now (`None` once the session is gone).
    fn capture(&self) -> Option<String> {
        let o = self.run(&["capture-pane", "-p", "-t", "top"]);
        o.status.success().then(|| String::from_utf8_lossy(&o.stdout).into_owned())
    }

    fn keys(&self, keys: &str) {
        check(&self.run(&["send-keys", "-t", "top", keys]), "tmux send-keys");
    }

    /// Whether the session (top) is still there.
    fn alive(&self) -> bool {
        self.run(&["has-session", "-t", "top"]).status.success()
    }

    /// The frame, once `cond` holds for it (a panic with the last frame after `limit`).
    fn frame_where(&self, what: &str, limit: Duration, cond: impl Fn(&str) -> bool) -> String {
        let start = Instant::now();
        let mut last = String::new();
        loop {
            if let Some(f) = self.capture() {
                if cond(&f) {
                    return f;
                }
                last = f;
            }
            assert!(start.elapsed() < limit, "timed out after {limit:?} waiting for {what}; the last frame:\n{last}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = self.run(&["kill-server"]);
    }
}

/// The tick a frame shows (`tick K of N`).
fn tick_of(frame: &str) -> Option<u64> {
    let at = frame.find("tick ")?;
    let rest = &frame[at + 5..];
    let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
    rest[digits.len()..].starts_with(" of ").then(|| digits.parse().ok()).flatten()
}

fn top_command(name: &str) -> String {
    format!("{} top --name {name}", env!("CARGO_BIN_EXE_supervisor"))
}

/// The frame shows the stack's name, law and a growing tick; `l` switches the law (as
/// `supervisor status` sees), `q` leaves top and the stack running.
#[test]
fn top_under_tmux_shows_the_stack_switches_its_law_and_quits_leaving_it_running() {
    let _g = shared();
    let base = tmp("top-keys");
    let name = stack_name("top-keys");
    let mut child = start_stack(&base.join("run"), &name, "120");
    wait_running(&name);
    let tmux = Tmux::start("keys", &top_command(&name));
    let limit = Duration::from_secs(20);
    let first = tmux.frame_where("a frame with a tick", limit, |f| f.contains(&name) && tick_of(f).is_some());
    assert!(first.contains("law ch3"), "{first}");
    assert!(first.contains("round trip") && first.contains("joints") && first.contains("plant-proc"), "{first}");
    let k1 = tick_of(&first).unwrap();
    let later = tmux.frame_where("a later tick", limit, |f| tick_of(f).is_some_and(|k| k > k1));
    eprintln!("top showed tick {k1}, then {}", tick_of(&later).unwrap());

    tmux.keys("l");
    let r = wait_for("the law to switch", limit, || status(&name).filter(|r| r.active_law == LawCode::CH4));
    eprintln!("switched: status shows ch4 at tick {}", r.tick);
    let f = tmux.frame_where("the switch's result", limit, |f| f.contains("switched to ch4 at tick"));
    assert!(f.contains("law ch4"), "{f}");

    tmux.keys("q");
    wait_for("top to leave", limit, || (!tmux.alive()).then_some(()));
    let r = status(&name).expect("the stack still answers after top left");
    assert_eq!(r.state, RunState::RUNNING);
    assert!(child.try_wait().unwrap().is_none(), "the stack still runs");

    let stop = request(&name, ControlRequest { kind: RequestKind::STOP, law: LawCode::default() }, Duration::from_secs(2));
    assert!(stop.is_ok(), "{stop:?}");
    check(&child.wait_with_output().unwrap(), "the stopped run");
}

/// A stack that completes under top: top says so, from the run's summary.
#[test]
fn top_says_how_a_stack_that_ends_under_it_ended() {
    let _g = shared();
    let base = tmp("top-ends");
    let name = stack_name("top-ends");
    let child = start_stack(&base.join("run"), &name, "4");
    wait_running(&name);
    let tmux = Tmux::start("ends", &top_command(&name));
    let limit = Duration::from_secs(30);
    tmux.frame_where("a frame with a tick", limit, |f| tick_of(f).is_some());
    check(&child.wait_with_output().unwrap(), "the run");
    let f = tmux.frame_where("the outcome", limit, |f| f.contains("stack ended:"));
    let s = summary(&base.join("run"));
    assert_eq!(s["ended_by"], "completed");
    assert!(f.contains(&format!("stack ended: completed: {} ticks", s["ticks"])), "{f}");
    assert!(tmux.alive(), "top stays on the outcome until q");
    tmux.keys("q");
    wait_for("top to leave", limit, || (!tmux.alive()).then_some(()));
}

/// `s` asks first; `y` stops the stack through the stop request, and top shows the outcome.
#[test]
fn top_stops_the_stack_after_confirmation() {
    let _g = shared();
    let base = tmp("top-stop");
    let name = stack_name("top-stop");
    let child = start_stack(&base.join("run"), &name, "120");
    wait_running(&name);
    let tmux = Tmux::start("stop", &top_command(&name));
    let limit = Duration::from_secs(30);
    tmux.frame_where("a frame with a tick", limit, |f| tick_of(f).is_some());
    tmux.keys("s");
    tmux.frame_where("the question", limit, |f| f.contains("y stops it"));
    assert_eq!(status(&name).map(|r| r.state), Some(RunState::RUNNING), "asking stops nothing");
    tmux.keys("y");
    check(&child.wait_with_output().unwrap(), "the stopped run");
    let f = tmux.frame_where("the outcome", limit, |f| f.contains("stack ended:"));
    assert!(f.contains("stopped by a stop command"), "{f}");
    assert_eq!(summary(&base.join("run"))["ended_by"], "stop command");
}

/// `--once` prints one frame of a running stack and exits 0; without a stack it exits 2 at once.
#[test]
fn top_once_prints_a_frame_of_a_running_stack() {
    let _g = shared();
    let base = tmp("top-once");
    let name = stack_name("top-once");
    let child = start_stack(&base.join("run"), &name, "120");
    wait_running(&name);
    // The first records are drained within the supervisor's drain interval.
    wait_for("a drained tick", Duration::from_secs(20), || status(&name).filter(|r| r.tick > 0));
    let o = supervisor().args(["top", "--once", "--name", &name]).output().unwrap();
    check(&o, "top --once");
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains(&name) && text.contains("law ch3") && text.contains("state running"), "{text}");
    assert!(tick_of(&text).is_some_and(|k| k > 0), "{text}");
    for what in ["round trip", "tick lateness", "compute", "|e| rad", "|u| N·m", "plant-proc", "controller-proc", "faults and events"] {
        assert!(text.contains(what), "`{what}` missing:\n{text}");
    }
    // One line per joint of the two-link arm.
    let joints = text.lines().filter(|l| l.trim_start_matches('│').trim_start().starts_with(['1', '2'])).count();
    assert!(joints >= 2, "{text}");
    let o = supervisor().args(["top", "--once"]).output().unwrap();
    check(&o, "top --once (the list)");
    assert!(String::from_utf8_lossy(&o.stdout).contains(&name));

    let stop = request(&name, ControlRequest { kind: RequestKind::STOP, law: LawCode::default() }, Duration::from_secs(2));
    assert!(stop.is_ok(), "{stop:?}");
    check(&child.wait_with_output().unwrap(), "the stopped run");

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
    let child = start_stack(&base.join("run"), &name, "120");
    wait_running(&name);
    let o = Command::new("setpriv")
        .args(["--reuid=65534", "--regid=65534", "--clear-groups"])
        .arg(env!("CARGO_BIN_EXE_supervisor"))
        .args(["top", "--once", "--name", &name])
        .output()
        .expect("setpriv (util-linux) runs");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("belongs to another user (uid 0)"), "{err}");
    let stop = request(&name, ControlRequest { kind: RequestKind::STOP, law: LawCode::default() }, Duration::from_secs(2));
    assert!(stop.is_ok(), "{stop:?}");
    check(&child.wait_with_output().unwrap(), "the stopped run");
}
