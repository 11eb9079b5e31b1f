//! What `plant-proc` and `controller-proc` share as processes of a stack: their exit codes,
//! how they end early, their lifecycle messages and their default cores.

use std::path::Path;
use std::process::ExitCode;

use crate::rt::RtSetup;
use tsm_core::Exit;
use tsm_model::scenario::Scenario;
use tsm_wire::ipc::{put_text, validate_stack_name, Lifecycle, LifecycleEvent, Role};
use tsm_wire::stack::StackError;

/// Why a child process ends early.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Set-up failed: no stack of that name, other sample types, no shared memory, a port that
    /// cannot be made (bad input, exit 2).
    #[error("{0}")]
    Setup(#[from] StackError),
    /// The scenario's arm has a number of joints this build has no process for.
    #[error("{0} joints: not built for this DOF")]
    Dof(usize),
    /// A fault during the run.
    #[error("{0}")]
    Fault(String),
    /// Bad usage found after the command line was parsed (a flag this build cannot honour,
    /// an endpoint that cannot be used): exit 2.
    #[error("{0}")]
    Usage(String),
}

impl RunError {
    /// The process exit code for this error.
    pub fn exit_code(&self) -> Exit {
        match self {
            RunError::Setup(_) | RunError::Usage(_) => Exit::Usage,
            RunError::Dof(_) | RunError::Fault(_) => Exit::Fault,
        }
    }
}

/// A lifecycle message of this process: its real-time set-up in typed fields, `detail` for
/// people only.
pub fn lifecycle(role: Role, event: LifecycleEvent, setup: &RtSetup, detail: &str) -> Lifecycle {
    let mut l = Lifecycle {
        role,
        event,
        pid: std::process::id(),
        pinned_core: setup.pinned_core.map_or(-1, |c| c as i32),
        fifo_priority: setup.fifo_priority.unwrap_or(0),
        mlocked: u32::from(setup.mlocked),
        ..Lifecycle::default()
    };
    put_text(&mut l.detail, detail);
    l
}

/// What a child's loop counted, for its EXITING / FAILED message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LoopCounts {
    /// Ticks handled.
    pub ticks: u64,
    /// iceoryx2 sends of the steady state.
    pub iceoryx2_sends: u64,
    /// Heap allocations of the steady state.
    pub steady_state_allocations: u64,
    /// Sends iceoryx2 refused.
    pub send_failures: u64,
    /// Receives iceoryx2 refused.
    pub receive_failures: u64,
}

impl LoopCounts {
    /// Writes the counts into `l`.
    pub fn into_lifecycle(self, mut l: Lifecycle) -> Lifecycle {
        l.ticks = self.ticks;
        l.iceoryx2_sends = self.iceoryx2_sends;
        l.steady_state_allocations = self.steady_state_allocations;
        l.send_failures = self.send_failures;
        l.receive_failures = self.receive_failures;
        l
    }
}

/// The core to pin to: the configured one (negative: none), else `default` on machines with
/// two or more cores.
pub fn core_for(configured: Option<i64>, default: usize) -> Option<usize> {
    match configured {
        Some(c) if c < 0 => None,
        Some(c) => Some(c as usize),
        None if crate::rt::core_count() >= 2 => Some(default),
        None => None,
    }
}

/// Logs to stderr through `tracing`, at the level `RUST_LOG` sets (default `info`).
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).try_init();
}

/// The common frame of a child process `who`: signal handling, the stack name and the scenario
/// checked (exit 2 with a message when bad), then `body`, whose error sets the exit code.
pub fn run_child(
    who: &str,
    name: &str,
    scenario: &Path,
    set: &[String],
    body: impl FnOnce(&Scenario) -> Result<(), RunError>,
) -> ExitCode {
    crate::signals::install();
    if let Err(e) = validate_stack_name(name) {
        eprintln!("{who}: error: {e}");
        return ExitCode::from(Exit::Usage);
    }
    let scenario = match Scenario::load(scenario, set) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{who}: error: {e}");
            return ExitCode::from(Exit::Usage);
        }
    };
    match body(&scenario) {
        Ok(()) => ExitCode::from(Exit::Success),
        Err(e) => {
            eprintln!("{who}: error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
