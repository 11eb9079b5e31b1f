//! What `plant-proc` and `controller-proc` share as processes of a stack: their exit codes,
//! how they end early, their lifecycle messages and their default cores.

use crate::ipc::{put_text, Lifecycle};
use crate::stack::StackError;

/// Exit code of a run that ended in a fault.
pub const EXIT_FAULT: u8 = 1;
/// Exit code of bad usage or bad input (including a set-up the stack refuses).
pub const EXIT_USAGE: u8 = 2;

/// Why a child process ends early.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Set-up failed: no stack of that name, other sample types, no shared memory (bad input).
    #[error("{0}")]
    Setup(#[from] StackError),
    /// A fault during the run.
    #[error("{0}")]
    Fault(String),
}

impl From<String> for RunError {
    fn from(s: String) -> Self {
        RunError::Fault(s)
    }
}

impl RunError {
    /// The process exit code for this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            RunError::Setup(_) => EXIT_USAGE,
            RunError::Fault(_) => EXIT_FAULT,
        }
    }
}

/// A lifecycle message of this process.
pub fn lifecycle(role: u32, event: u32, detail: &str) -> Lifecycle {
    let mut l = Lifecycle { role, event, pid: std::process::id(), ..Lifecycle::default() };
    put_text(&mut l.detail, detail);
    l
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
