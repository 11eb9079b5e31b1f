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

impl std::str::FromStr for WaitKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "spin" => Ok(WaitKind::Spin),
            "sleep" => Ok(WaitKind::Sleep),
            "hybrid" => Ok(WaitKind::Hybrid),
            o => Err(format!("unknown wait strategy `{o}` (expected spin, sleep or hybrid)")),
        }
    }
}

impl std::fmt::Display for WaitKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}
