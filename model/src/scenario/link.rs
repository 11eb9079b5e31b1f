//! `[link]`: an emulated link (delay, jitter, loss) on the torque path, the state path (sensor
//! delay) or both, for HIL latency testing. The semantics are docs/latency-margins.md's
//! ("The link's semantics"):
//!
//! - the torque computed from the state of tick k arrives at `a_k = t_k + c_k + d_k`
//!   (`c_k`, the compute time, is 0 in `simulate` and lockstep; `d_k` is `delay_us` plus a
//!   jitter draw);
//! - at any time the plant applies the newest torque that has arrived; one that arrives no
//!   earlier than a newer one is discarded (counted); before the first arrival it applies zero;
//! - times are integer nanoseconds, so `delay_us = m·dt` lands exactly on a tick.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

named_enum! {
    /// The distribution of the extra per-tick delay (all non-negative, scale `jitter_us`).
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, JsonSchema)]
    pub enum JitterKind {
        /// No jitter.
        #[default]
        None => "none",
        /// Uniform on `[0, jitter_us]`.
        Uniform => "uniform",
        /// Half-normal: `|N(0, jitter_us²)|`.
        Normal => "normal",
        /// Exponential with mean `jitter_us`.
        Exponential => "exponential",
    }
}

named_enum! {
    /// Which samples go through the emulated link.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, JsonSchema)]
    pub enum LinkPath {
        /// Controller → plant: the torque of tick k arrives at `t_k + c_k + d_k`.
        #[default]
        Torque => "torque",
        /// Plant → controller (sensor delay): the state of tick k reaches the controller at
        /// `t_k + d_k`, the controller answers it then, its torque arrives `c_k` later.
        State => "state",
        /// Both, each with its own draws of the same `delay_us`, `jitter` and `loss` (the round
        /// trip's constant part is twice `delay_us`).
        Both => "both",
    }
}

impl LinkPath {
    /// Whether the states go through the link.
    pub const fn states(self) -> bool {
        matches!(self, LinkPath::State | LinkPath::Both)
    }

    /// Whether the torques go through the link.
    pub const fn torques(self) -> bool {
        matches!(self, LinkPath::Torque | LinkPath::Both)
    }
}

/// `[link]`: present = the link is emulated (even with every value 0, so that a sweep's
/// zero-delay case runs the same code as the others).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct LinkConfig {
    /// Constant delay on the torque path, µs (≥ 0).
    #[schemars(range(min = 0, max = super::limits::MAX_LINK_US))]
    pub delay_us: f64,
    /// Scale of the extra per-tick delay, µs (≥ 0; needs `jitter` other than `none`).
    #[schemars(range(min = 0, max = super::limits::MAX_LINK_US))]
    pub jitter_us: f64,
    /// `none`, `uniform`, `normal` or `exponential`.
    pub jitter: JitterKind,
    /// Seed of the jitter and loss generators.
    pub seed: u64,
    /// Probability that a sample is lost, `[0, 1]`.
    #[schemars(range(min = 0, max = 1))]
    pub loss: f64,
    /// `torque` (default), `state` or `both`.
    pub path: LinkPath,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self { delay_us: 0.0, jitter_us: 0.0, jitter: JitterKind::None, seed: 0, loss: 0.0, path: LinkPath::Torque }
    }
}

/// Nanoseconds from microseconds, rounded to the nearest integer.
pub fn us_to_ns(us: f64) -> u64 {
    (us * 1e3).round() as u64
}

impl LinkConfig {
    /// The constant delay, ns.
    pub fn delay_ns(&self) -> u64 {
        us_to_ns(self.delay_us)
    }

    /// The link of one path: the torque path keeps `seed`; with `path = "both"` the state
    /// path draws from its own streams (`seed` mixed with a constant), so that the two paths'
    /// delays and losses are independent.
    pub fn for_states(&self) -> LinkConfig {
        let seed = if self.path == LinkPath::Both { self.seed ^ 0x5157_a7e5_0f5e_75a7 } else { self.seed };
        LinkConfig { seed, ..self.clone() }
    }
}
