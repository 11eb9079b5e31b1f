//! The kinds a scenario names by string: the plant's model, the injected faults and the
//! disturbances. They sit beneath the sections that use them and the errors that name them.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

named_enum! {
    /// Plant models `plant-proc` can emulate.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
    pub enum PlantModelKind {
        /// The two-link arm exactly as the thesis code computes it (semi-implicit Euler, one step per tick).
        ThesisAppendix => "thesis-appendix",
        /// The physically standard planar two-link arm, classic RK4.
        Planar2Link => "planar-2link",
        /// A serial chain from a URDF file (rigid-body dynamics, classic RK4).
        Urdf => "urdf",
    }
}

named_enum! {
    /// Faults the stack can inject into itself (`[[fault]]`).
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
    pub enum FaultKind {
        /// controller-proc kills itself (SIGKILL) at the tick.
        KillController => "kill-controller",
        /// plant-proc kills itself (SIGKILL) at the tick.
        KillPlant => "kill-plant",
        /// The supervisor kills itself (SIGKILL) once it has recorded the tick.
        KillSupervisor => "kill-supervisor",
        /// controller-proc waits `delay_us` before sending each torque, for `ticks` ticks.
        DelayController => "delay-controller",
        /// controller-proc sends no torque for `ticks` ticks.
        DropTorque => "drop-torque",
        /// controller-proc sends NaN torques for `ticks` ticks.
        NanTorque => "nan-torque",
        /// controller-proc stops answering (alive but silent) for `ticks` ticks' worth of time.
        FreezeController => "freeze-controller",
        /// controller-proc labels its torque with the previous tick, for `ticks` ticks.
        StaleTorque => "stale-torque",
        /// controller-proc sends each torque twice, for `ticks` ticks.
        DuplicateTorque => "duplicate-torque",
        /// plant-proc stalls for `ms` before the tick (a VM or host stall, as seen by the plant):
        /// it wakes `ms` late, and `realtime.overrun` decides what happens to the ticks it missed.
        StallPlant => "stall-plant",
    }
}

named_enum! {
    /// The shape of a disturbance `d(t)` over its window `[t, until)`.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
    pub enum DisturbanceKind {
        /// A step: `d = amplitude` from `t`.
        Constant => "constant",
        /// `d = amplitude · sin(2π·frequency_hz·(t_n − t) + phase)`.
        Sine => "sine",
        /// Band-limited Gaussian noise of RMS `amplitude` and bandwidth `bandwidth_hz`, from `seed`.
        Noise => "noise",
        /// `d = amplitude` for `duration` seconds from `t`.
        Impulse => "impulse",
        /// From 0 at `t` to `amplitude` at `t + duration`, then `amplitude`.
        Ramp => "ramp",
    }
}
