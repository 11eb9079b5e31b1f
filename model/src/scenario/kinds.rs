//! The kinds a scenario names by string: the plant's model, the injected faults and the
//! disturbances. They sit beneath the sections that use them and the errors that name them.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Plant models `plant-proc` can emulate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum PlantModelKind {
    /// The two-link arm exactly as the thesis code computes it (semi-implicit Euler, one step per tick).
    ThesisAppendix,
    /// The physically standard planar two-link arm, classic RK4.
    #[serde(rename = "planar-2link")]
    Planar2Link,
    /// A serial chain from a URDF file (rigid-body dynamics, classic RK4).
    Urdf,
}

impl PlantModelKind {
    /// The name used in scenario files.
    pub const fn as_str(self) -> &'static str {
        match self {
            PlantModelKind::ThesisAppendix => "thesis-appendix",
            PlantModelKind::Planar2Link => "planar-2link",
            PlantModelKind::Urdf => "urdf",
        }
    }
}

/// Faults the stack can inject into itself (`[[fault]]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// controller-proc kills itself (SIGKILL) at the tick.
    KillController,
    /// plant-proc kills itself (SIGKILL) at the tick.
    KillPlant,
    /// The supervisor kills itself (SIGKILL) once it has recorded the tick.
    KillSupervisor,
    /// controller-proc waits `delay_us` before sending each torque, for `ticks` ticks.
    DelayController,
    /// controller-proc sends no torque for `ticks` ticks.
    DropTorque,
    /// controller-proc sends NaN torques for `ticks` ticks.
    NanTorque,
    /// controller-proc stops answering (alive but silent) for `ticks` ticks' worth of time.
    FreezeController,
    /// controller-proc labels its torque with the previous tick, for `ticks` ticks.
    StaleTorque,
    /// controller-proc sends each torque twice, for `ticks` ticks.
    DuplicateTorque,
    /// plant-proc stalls for `ms` before the tick (a VM or host stall, as seen by the plant):
    /// it wakes `ms` late, and `realtime.overrun` decides what happens to the ticks it missed.
    StallPlant,
}

impl FaultKind {
    /// The name used in scenario files.
    pub const fn as_str(self) -> &'static str {
        match self {
            FaultKind::KillController => "kill-controller",
            FaultKind::KillPlant => "kill-plant",
            FaultKind::KillSupervisor => "kill-supervisor",
            FaultKind::DelayController => "delay-controller",
            FaultKind::DropTorque => "drop-torque",
            FaultKind::NanTorque => "nan-torque",
            FaultKind::FreezeController => "freeze-controller",
            FaultKind::StaleTorque => "stale-torque",
            FaultKind::DuplicateTorque => "duplicate-torque",
            FaultKind::StallPlant => "stall-plant",
        }
    }
}

/// The shape of a disturbance `d(t)` over its window `[t, until)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum DisturbanceKind {
    /// A step: `d = amplitude` from `t`.
    Constant,
    /// `d = amplitude · sin(2π·frequency_hz·(t_n − t) + phase)`.
    Sine,
    /// Band-limited Gaussian noise of RMS `amplitude` and bandwidth `bandwidth_hz`, from `seed`.
    Noise,
    /// `d = amplitude` for `duration` seconds from `t`.
    Impulse,
    /// From 0 at `t` to `amplitude` at `t + duration`, then `amplitude`.
    Ramp,
}

impl DisturbanceKind {
    /// The name used in scenario files.
    pub const fn as_str(self) -> &'static str {
        match self {
            DisturbanceKind::Constant => "constant",
            DisturbanceKind::Sine => "sine",
            DisturbanceKind::Noise => "noise",
            DisturbanceKind::Impulse => "impulse",
            DisturbanceKind::Ramp => "ramp",
        }
    }
}
