//! The names of the three wait strategies, as scenario files and the command line spell them.

use serde::{Deserialize, Serialize};

/// How a loop waits for a point in time or for a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum WaitKind {
    /// Busy-poll: lowest latency, burns a core.
    Spin,
    /// `clock_nanosleep` to absolute times (and short sleeps between polls).
    Sleep,
    /// Sleep until shortly before, then spin.
    #[default]
    Hybrid,
}

impl WaitKind {
    /// The name used on the command line and in files.
    pub const fn as_str(self) -> &'static str {
        match self {
            WaitKind::Spin => "spin",
            WaitKind::Sleep => "sleep",
            WaitKind::Hybrid => "hybrid",
        }
    }
}

/// A wait strategy name that is none of `spin`, `sleep`, `hybrid`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnknownWaitKind(pub String);

impl std::fmt::Display for UnknownWaitKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "unknown wait strategy `{}` (expected spin, sleep or hybrid)", self.0)
    }
}

impl std::error::Error for UnknownWaitKind {}

impl std::str::FromStr for WaitKind {
    type Err = UnknownWaitKind;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "spin" => Ok(WaitKind::Spin),
            "sleep" => Ok(WaitKind::Sleep),
            "hybrid" => Ok(WaitKind::Hybrid),
            o => Err(UnknownWaitKind(o.to_string())),
        }
    }
}

impl std::fmt::Display for WaitKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}
