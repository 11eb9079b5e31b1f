//! Names of the two tracking laws.

use serde::{Deserialize, Serialize};

/// One of the two adaptive terminal-sliding-mode tracking laws.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
#[repr(u8)]
pub enum LawId {
    /// Chapter 3: model-free, seven adaptive bounds `k̂1..k̂7` (Theorem 3.1).
    #[default]
    Ch3 = 3,
    /// Chapter 4: nominal model plus adaptive compensator, bounds `b̂0..b̂2` (Theorem 4.1).
    Ch4 = 4,
}

impl LawId {
    /// `"ch3"` or `"ch4"`, as in `trace.csv`'s `law` column.
    pub const fn as_str(self) -> &'static str {
        match self {
            LawId::Ch3 => "ch3",
            LawId::Ch4 => "ch4",
        }
    }

    /// The other law.
    pub const fn other(self) -> Self {
        match self {
            LawId::Ch3 => LawId::Ch4,
            LawId::Ch4 => LawId::Ch3,
        }
    }
}

impl std::fmt::Display for LawId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A law name that is neither `ch3` nor `ch4`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnknownLaw(pub String);

impl std::fmt::Display for UnknownLaw {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "unknown law `{}` (expected `ch3` or `ch4`)", self.0)
    }
}

impl std::error::Error for UnknownLaw {}

impl std::str::FromStr for LawId {
    type Err = UnknownLaw;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "ch3" => Ok(LawId::Ch3),
            "ch4" => Ok(LawId::Ch4),
            other => Err(UnknownLaw(other.to_string())),
        }
    }
}
