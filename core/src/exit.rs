//! The exit codes of every tsm-rt program (`supervisor`, `plant-proc`, `controller-proc`).

use std::process::ExitCode;

/// How a tsm-rt program ends, as its process exit code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Exit {
    /// The run or verb succeeded (0).
    Success = 0,
    /// A run that ended in a fault or a safety stop, failed checks, or a verb the stack refused
    /// or could not complete (1).
    Fault = 1,
    /// Bad usage or bad input, including a set-up the stack refuses (2).
    Usage = 2,
}

impl Exit {
    /// The numeric exit code.
    pub fn code(self) -> u8 {
        self as u8
    }
}

impl From<Exit> for ExitCode {
    fn from(e: Exit) -> Self {
        ExitCode::from(e.code())
    }
}

#[cfg(test)]
mod tests {
    use super::Exit;

    #[test]
    fn codes_are_the_documented_ones() {
        assert_eq!(Exit::Success.code(), 0);
        assert_eq!(Exit::Fault.code(), 1);
        assert_eq!(Exit::Usage.code(), 2);
    }
}
