//! The CLI verbs aimed at a running stack: `switch`, `status`, `stats`, `stop`, `list`.
//!
//! Each opens the stack's control service (request-response) and waits for the supervisor's
//! answer. A NAME with no stack behind it is an error (exit 2) at once; a stack whose supervisor
//! does not answer within a second (it died) is an error too. Nothing here can hang.
//!
//! `status` and `stats` answer as text for people, or (`--json`) as a [`StatusReport`] or
//! [`StatsReport`] for tests and scripts, built from the same typed [`ControlResponse`].

use std::process::ExitCode;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use tsm_core::{Exit, LawId};
use tsm_model::scenario::RunMode;
use tsm_wire::ipc::{self, ControlRequest, ControlResponse, Health, LawCode, RequestKind, ResponseStatus, RunState};
use tsm_wire::stack::{create_node, list_stacks, node_alive, open_control, StackError};

use crate::output::summary::Percentiles;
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

/// The state of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StackState {
    /// The children are starting (the ready handshake).
    Starting,
    /// Ticking.
    Running,
    /// Finished or stopping.
    Stopping,
}

impl From<RunState> for StackState {
    /// A code this build does not know is read as stopping.
    fn from(s: RunState) -> Self {
        match s {
            RunState::STARTING => Self::Starting,
            RunState::RUNNING => Self::Running,
            _ => Self::Stopping,
        }
    }
}

impl StackState {
    /// The word `status` prints.
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::Starting => "starting",
            Self::Running => "running",
            Self::Stopping => "stopping",
        }
    }
}

/// The health of one child process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ProcessHealth {
    /// Not started, or not ready yet.
    Starting,
    /// Running.
    Alive,
    /// Exited normally.
    Exited,
    /// Died or failed.
    Dead,
}

impl From<Health> for ProcessHealth {
    /// A code this build does not know is read as dead.
    fn from(h: Health) -> Self {
        match h {
            Health::STARTING => Self::Starting,
            Health::ALIVE => Self::Alive,
            Health::EXITED => Self::Exited,
            _ => Self::Dead,
        }
    }
}

impl ProcessHealth {
    /// The word `status` prints.
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::Starting => "starting",
            Self::Alive => "alive",
            Self::Exited => "exited",
            Self::Dead => "dead",
        }
    }
}

/// The health of the stack's two children.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct StackHealth {
    /// `plant-proc`.
    pub plant: ProcessHealth,
    /// `controller-proc` (or the foreign or remote controller in its place).
    pub controller: ProcessHealth,
}

/// What `supervisor status --name NAME --json` prints: the state of a running stack.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatusReport {
    /// The stack's name.
    pub name: String,
    /// The supervisor's description of the stack, for people (its name and scenario).
    pub description: String,
    /// Starting, running or stopping.
    pub state: StackState,
    /// Lockstep or real time.
    pub mode: RunMode,
    /// The active law (`None` for a code this build does not know).
    pub active_law: Option<LawId>,
    /// The last tick the supervisor drained (0 before the first).
    pub tick: u64,
    /// The ticks of the run.
    pub ticks_total: u64,
    /// The tick rate, Hz.
    pub rate_hz: f64,
    /// Deadline misses so far.
    pub deadline_misses: u64,
    /// Each child's health.
    pub health: StackHealth,
}

impl StatusReport {
    /// The report of the answer `r` of stack `name` to a STATUS request.
    pub fn of(name: &str, r: &ControlResponse) -> Self {
        Self {
            name: name.to_string(),
            description: ipc::get_text(&r.message),
            state: r.state.into(),
            mode: if r.realtime == 1 { RunMode::Realtime } else { RunMode::Lockstep },
            active_law: r.active_law.law(),
            tick: r.tick,
            ticks_total: r.ticks_total,
            rate_hz: r.rate_hz,
            deadline_misses: r.deadline_misses,
            health: StackHealth { plant: r.plant_health.into(), controller: r.controller_health.into() },
        }
    }

    /// The text `supervisor status` prints.
    pub fn text(&self) -> String {
        let mode = if self.mode == RunMode::Realtime { "realtime" } else { "lockstep" };
        [
            format!("stack       {}: {}", self.name, self.description),
            format!("state       {}", self.state.as_str()),
            format!("mode        {mode}"),
            format!("active law  {}", law_name(self.active_law)),
            format!("tick        {} of {}", self.tick, self.ticks_total),
            format!("rate        {} Hz", self.rate_hz),
            format!("misses      {}", self.deadline_misses),
            format!("plant-proc       {}", self.health.plant.as_str()),
            format!("controller-proc  {}", self.health.controller.as_str()),
        ]
        .into_iter()
        .map(|l| l + "\n")
        .collect()
    }
}

/// What `supervisor stats --name NAME --json` prints: the latency and jitter percentiles of a
/// running stack so far, ns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatsReport {
    /// The stack's name.
    pub name: String,
    /// The last tick the supervisor drained (0 before the first).
    pub tick: u64,
    /// The ticks of the run.
    pub ticks_total: u64,
    /// Deadline misses so far.
    pub deadline_misses: u64,
    /// Round trip, state sent to torque received.
    pub roundtrip_ns: Percentiles,
    /// Tick lateness against the ideal schedule (real time only).
    pub lateness_ns: Percentiles,
    /// The controller's compute time.
    pub compute_ns: Percentiles,
    /// The state's one-way latency.
    pub state_oneway_ns: Percentiles,
    /// The torque's one-way latency.
    pub torque_oneway_ns: Percentiles,
}

impl StatsReport {
    /// The report of the answer `r` of stack `name` to a STATS request.
    pub fn of(name: &str, r: &ControlResponse) -> Self {
        Self {
            name: name.to_string(),
            tick: r.tick,
            ticks_total: r.ticks_total,
            deadline_misses: r.deadline_misses,
            roundtrip_ns: from_wire(&r.roundtrip),
            lateness_ns: from_wire(&r.lateness),
            compute_ns: from_wire(&r.compute),
            state_oneway_ns: from_wire(&r.state_oneway),
            torque_oneway_ns: from_wire(&r.torque_oneway),
        }
    }

    /// The text `supervisor stats` prints.
    pub fn text(&self) -> String {
        format!(
            "stack {}: tick {} of {}, {} deadline misses\n{}",
            self.name,
            self.tick,
            self.ticks_total,
            self.deadline_misses,
            table(&[
                ("round trip", self.roundtrip_ns),
                ("tick lateness", self.lateness_ns),
                ("compute", self.compute_ns),
                ("state one-way", self.state_oneway_ns),
                ("torque one-way", self.torque_oneway_ns),
            ])
        )
    }
}

/// How `status` and `stats` print their answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Aligned text for people.
    Text,
    /// One JSON object ([`StatusReport`], [`StatsReport`]).
    Json,
}

impl Format {
    /// [`Format::Json`] when `json`, else [`Format::Text`].
    pub const fn json_if(json: bool) -> Self {
        if json {
            Self::Json
        } else {
            Self::Text
        }
    }
}

/// The status of stack `name`, waiting up to `timeout` for its answer.
pub fn status_report(name: &str, timeout: Duration) -> Result<StatusReport, ClientError> {
    let r = request(name, ControlRequest { kind: RequestKind::STATUS, law: LawCode::default() }, timeout)?;
    Ok(StatusReport::of(name, &r))
}

/// The percentiles of stack `name` so far, waiting up to `timeout` for its answer.
pub fn stats_report(name: &str, timeout: Duration) -> Result<StatsReport, ClientError> {
    let r = request(name, ControlRequest { kind: RequestKind::STATS, law: LawCode::default() }, timeout)?;
    Ok(StatsReport::of(name, &r))
}

fn print_report<T: Serialize>(report: &T, text: impl FnOnce(&T) -> String, format: Format) {
    match format {
        Format::Text => print!("{}", text(report)),
        Format::Json => println!("{}", serde_json::to_string_pretty(report).expect("a report serializes")),
    }
}

fn state_name(s: RunState) -> &'static str {
    StackState::from(s).as_str()
}

fn law_name(law: Option<LawId>) -> String {
    law.map_or("?".into(), |l| l.to_string())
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

/// `supervisor status --name NAME [--json]`.
pub fn status(name: &str, format: Format) -> ExitCode {
    match status_report(name, Duration::from_secs(1)) {
        Ok(r) => {
            print_report(&r, StatusReport::text, format);
            ExitCode::SUCCESS
        }
        Err(e) => fail(e),
    }
}

/// `supervisor stats --name NAME [--json]`.
pub fn stats(name: &str, format: Format) -> ExitCode {
    match stats_report(name, Duration::from_secs(1)) {
        Ok(r) => {
            print_report(&r, StatsReport::text, format);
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
                law_name(r.active_law.law()),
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

#[cfg(test)]
mod tests {
    use super::*;

    fn response() -> ControlResponse {
        let mut r = ControlResponse {
            status: ResponseStatus::OK,
            state: RunState::RUNNING,
            active_law: LawCode::CH4,
            plant_health: Health::ALIVE,
            controller_health: Health::DEAD,
            realtime: 1,
            tick: 41,
            ticks_total: 3000,
            deadline_misses: 2,
            rate_hz: 1000.0,
            ..ControlResponse::default()
        };
        r.roundtrip.values = [1, 2, 3, 4, 5, 6];
        r.roundtrip.count = 40;
        ipc::put_text(&mut r.message, "s1 (fig3_11)");
        r
    }

    #[test]
    fn the_status_report_is_the_response_in_json_and_in_text() {
        let report = StatusReport::of("s1", &response());
        let json = serde_json::to_value(&report).unwrap();
        assert_eq!(
            json,
            serde_json::json!({
                "name": "s1",
                "description": "s1 (fig3_11)",
                "state": "running",
                "mode": "realtime",
                "active_law": "ch4",
                "tick": 41,
                "ticks_total": 3000,
                "rate_hz": 1000.0,
                "deadline_misses": 2,
                "health": { "plant": "alive", "controller": "dead" }
            })
        );
        assert_eq!(serde_json::from_value::<StatusReport>(json).unwrap(), report);
        assert_eq!(
            report.text(),
            "stack       s1: s1 (fig3_11)\nstate       running\nmode        realtime\nactive law  ch4\n\
             tick        41 of 3000\nrate        1000 Hz\nmisses      2\nplant-proc       alive\n\
             controller-proc  dead\n"
        );
    }

    #[test]
    fn a_response_before_the_first_tick_reads_as_starting_with_no_law_code() {
        let report = StatusReport::of("s", &ControlResponse::default());
        assert_eq!(report.state, StackState::Starting);
        assert_eq!(report.active_law, None);
        assert_eq!(report.health, StackHealth { plant: ProcessHealth::Starting, controller: ProcessHealth::Starting });
        assert_eq!(report.mode, RunMode::Lockstep);
        assert!(report.text().contains("\nactive law  ?\n"), "{}", report.text());
    }

    #[test]
    fn the_stats_report_carries_the_percentiles_in_ns() {
        let report = StatsReport::of("s1", &response());
        assert_eq!(report.roundtrip_ns.values(), [1, 2, 3, 4, 5, 6]);
        assert_eq!(report.roundtrip_ns.count, 40);
        let back: StatsReport = serde_json::from_str(&serde_json::to_string(&report).unwrap()).unwrap();
        assert_eq!(back, report);
        assert!(
            report.text().starts_with("stack s1: tick 41 of 3000, 2 deadline misses\nmetric (µs)"),
            "{}",
            report.text()
        );
    }
}
