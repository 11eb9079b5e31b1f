//! The CLI verbs aimed at a running stack: `switch`, `status`, `stats`, `stop`, `list`.
//!
//! Each opens the stack's control service (request-response) and waits for the supervisor's
//! answer. A NAME with no stack behind it is an error (exit 2) at once; a stack whose supervisor
//! does not answer within a second (it died) is an error too. Nothing here can hang.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use tsm_core::{Exit, LawId};
use tsm_wire::ipc::{self, ControlRequest, ControlResponse, Health, LawCode, RequestKind, ResponseStatus, RunState};
use tsm_wire::stack::{create_node, list_stacks, node_alive, open_control, StackError};

use crate::run::stats::{from_wire, table};

/// Why a request got no answer.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The NAME is not valid.
    #[error("{0}")]
    Name(#[from] ipc::InvalidStackName),
    /// No stack, or an iceoryx2 failure.
    #[error("{0}")]
    Stack(#[from] StackError),
    /// The supervisor did not answer in time.
    #[error("stack `{0}` does not answer (its supervisor has died or is stopping)")]
    NoAnswer(String),
    /// Sending failed.
    #[error("cannot send the request to `{name}`: {detail}")]
    Send {
        /// Stack.
        name: String,
        /// iceoryx2 error.
        detail: String,
    },
}

/// Sends `req` to the stack `name` and waits up to `timeout` for the answer.
pub fn request(name: &str, req: ControlRequest, timeout: Duration) -> Result<ControlResponse, ClientError> {
    ipc::validate_stack_name(name)?;
    let node = create_node(name, &format!("cli-{}", std::process::id()))?;
    let service = open_control(&node, name)?;
    let client = service
        .client_builder()
        .create()
        .map_err(|e| ClientError::Send { name: name.into(), detail: format!("{e:?}") })?;
    // Requests that change nothing when repeated (status, stats, stop) are sent again every
    // RESEND within the timeout, in case the first one met the server before it took this
    // client's connection; a switch is sent once.
    const RESEND: Duration = Duration::from_millis(250);
    let idempotent = matches!(req.kind, RequestKind::STATUS | RequestKind::STATS | RequestKind::STOP);
    let send = || client.send_copy(req).map_err(|e| ClientError::Send { name: name.into(), detail: format!("{e:?}") });
    let mut pending = send()?;
    let start = Instant::now();
    let mut sent_at = Instant::now();
    while start.elapsed() < timeout {
        if let Ok(Some(resp)) = pending.receive() {
            return Ok(*resp);
        }
        if idempotent && sent_at.elapsed() >= RESEND {
            pending = send()?;
            sent_at = Instant::now();
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    Err(ClientError::NoAnswer(name.into()))
}

fn fail(e: ClientError) -> ExitCode {
    eprintln!("error: {e}");
    ExitCode::from(Exit::Usage)
}

fn health_name(h: Health) -> &'static str {
    match h {
        Health::STARTING => "starting",
        Health::ALIVE => "alive",
        Health::EXITED => "exited",
        _ => "dead",
    }
}

fn state_name(s: RunState) -> &'static str {
    match s {
        RunState::STARTING => "starting",
        RunState::RUNNING => "running",
        _ => "stopping",
    }
}

fn law_name(code: LawCode) -> String {
    code.law().map_or("?".into(), |l| l.to_string())
}

/// `supervisor switch --name NAME --law LAW`: prints the tick at which the law took effect.
pub fn switch(name: &str, law: LawId) -> ExitCode {
    let req = ControlRequest { kind: RequestKind::SWITCH, law: LawCode::of(law) };
    match request(name, req, Duration::from_secs(5)) {
        Ok(r) if r.status.is_success() => {
            if r.status == ResponseStatus::ALREADY_ACTIVE {
                println!("{law} is already active (tick {})", r.switch_tick);
            } else {
                println!("switched to {law} at tick {}", r.switch_tick);
            }
            ExitCode::SUCCESS
        }
        Ok(r) => {
            eprintln!("error: switch to {law} refused: {}", ipc::get_text(&r.message));
            ExitCode::from(Exit::Fault)
        }
        Err(e) => fail(e),
    }
}

/// `supervisor status --name NAME`.
pub fn status(name: &str) -> ExitCode {
    match request(name, ControlRequest { kind: RequestKind::STATUS, law: LawCode::default() }, Duration::from_secs(1)) {
        Ok(r) => {
            println!("stack       {name}: {}", ipc::get_text(&r.message));
            println!("state       {}", state_name(r.state));
            println!("mode        {}", if r.realtime == 1 { "realtime" } else { "lockstep" });
            println!("active law  {}", law_name(r.active_law));
            println!("tick        {} of {}", r.tick, r.ticks_total);
            println!("rate        {} Hz", r.rate_hz);
            println!("misses      {}", r.deadline_misses);
            println!("plant-proc       {}", health_name(r.plant_health));
            println!("controller-proc  {}", health_name(r.controller_health));
            ExitCode::SUCCESS
        }
        Err(e) => fail(e),
    }
}

/// `supervisor stats --name NAME`.
pub fn stats(name: &str) -> ExitCode {
    match request(name, ControlRequest { kind: RequestKind::STATS, law: LawCode::default() }, Duration::from_secs(1)) {
        Ok(r) => {
            println!("stack {name}: tick {} of {}, {} deadline misses", r.tick, r.ticks_total, r.deadline_misses);
            print!(
                "{}",
                table(&[
                    ("round trip", from_wire(&r.roundtrip)),
                    ("tick lateness", from_wire(&r.lateness)),
                    ("compute", from_wire(&r.compute)),
                    ("state one-way", from_wire(&r.state_oneway)),
                    ("torque one-way", from_wire(&r.torque_oneway)),
                ])
            );
            ExitCode::SUCCESS
        }
        Err(e) => fail(e),
    }
}

/// `supervisor stop --name NAME`: asks for an orderly stop and waits until the stack is gone
/// (its output directory is then complete).
pub fn stop(name: &str) -> ExitCode {
    match request(name, ControlRequest { kind: RequestKind::STOP, law: LawCode::default() }, Duration::from_secs(1)) {
        Ok(r) => {
            println!("stopping `{name}` after tick {}", r.tick);
            let start = Instant::now();
            while start.elapsed() < Duration::from_secs(60) {
                if !list_stacks().unwrap_or_default().iter().any(|s| s == name) {
                    println!("stopped; its output directory is complete");
                    return ExitCode::SUCCESS;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            eprintln!("error: `{name}` acknowledged the stop but has not finished after 60 s");
            ExitCode::from(Exit::Fault)
        }
        Err(e) => fail(e),
    }
}

/// `supervisor list`: the stacks on this machine, with their state.
pub fn list() -> ExitCode {
    let stacks = match list_stacks() {
        Ok(s) => s,
        Err(e) => return fail(e.into()),
    };
    if stacks.is_empty() {
        println!("no tsm-rt stacks are running");
        return ExitCode::SUCCESS;
    }
    println!("{:<32} {:<10} {:<6} {:>10} {:>8}", "NAME", "STATE", "LAW", "TICK", "MISSES");
    for name in stacks {
        match request(
            &name,
            ControlRequest { kind: RequestKind::STATUS, law: LawCode::default() },
            Duration::from_millis(300),
        ) {
            Ok(r) => println!(
                "{:<32} {:<10} {:<6} {:>10} {:>8}",
                name,
                state_name(r.state),
                law_name(r.active_law),
                r.tick,
                r.deadline_misses
            ),
            Err(_) => {
                let why = match node_alive(&name, "supervisor") {
                    Some(false) | None => "stale (supervisor dead; cleaned up by the next stack)",
                    Some(true) => "not answering",
                };
                println!("{name:<32} {why}");
            }
        }
    }
    ExitCode::SUCCESS
}
