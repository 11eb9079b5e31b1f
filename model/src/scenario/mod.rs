//! Scenario files: what one run simulates (plant, reference, both laws, timing).
//!
//! A scenario is a TOML file; every key has a default (the thesis's two-link case of §3.4), so
//! an empty file is a valid scenario. Unknown keys, wrong types and values that make no sense
//! are refused with a [`ScenarioError`] that names the file, the key, the reason and, where the
//! parser knows it, the line and column. docs/scenarios.md documents every key.
//!
//! The parts, each using only those listed before it:
//! - `kinds`, `limits`: the kinds named by string ([`PlantModelKind`], [`FaultKind`],
//!   [`DisturbanceKind`]) and the limits validation holds a scenario to;
//! - `joints`, `link`, `arm`: the per-joint value types ([`PerJoint`], [`JointMatrix`],
//!   [`GainMatrix`], [`Gravity`]), the `[link]` section ([`LinkConfig`]) and the arm
//!   ([`ArmInfo`]);
//! - `error`: [`ScenarioError`], and the [`ValidationError`] of a refused value (a
//!   [`KeyPath`] and a [`Reason`], [`RobustnessReason`] among them);
//! - `robustness`: `[[disturbance]]`, `[plant.friction]`, `[sensor]` and `[[payload]]`, with
//!   their checks;
//! - `schema`: the serde types of the other sections and of the whole [`Scenario`];
//! - `setup`: every per-joint value resolved for the arm's `N` ([`JointSetup`]);
//! - `validate`: each section's checks, run by [`Scenario::validate`];
//! - `json_schema`: the JSON Schema of the file ([`scenario_schema`]);
//! - `load`: reading the file, the `--set` overrides, the URDF arm, and the line and column of
//!   a refused key ([`Scenario::load`], [`Scenario::parse`]).

/// An enum that a scenario names by string, with the name of each variant written once: serde
/// reads and writes it (`#[serde(rename)]`, the JSON Schema's too) and `as_str` returns it, so
/// that the two cannot disagree.
///
/// ```text
/// named_enum! {
///     #[derive(Debug, Clone, Copy, Serialize, Deserialize, JsonSchema)]
///     pub enum RunMode {
///         Lockstep => "lockstep",
///         Realtime => "realtime",
///     }
/// }
/// ```
macro_rules! named_enum {
    (
        $(#[$meta:meta])*
        $vis:vis enum $name:ident {
            $( $(#[$vmeta:meta])* $variant:ident => $text:literal, )+
        }
    ) => {
        $(#[$meta])*
        $vis enum $name {
            $( $(#[$vmeta])* #[serde(rename = $text)] $variant, )+
        }

        impl $name {
            /// The name used in scenario files (and, where it is a flag's value, on the
            /// command line).
            pub const fn as_str(self) -> &'static str {
                match self {
                    $( $name::$variant => $text, )+
                }
            }
        }
    };
}

mod arm;
mod error;
mod joints;
mod json_schema;
mod kinds;
mod limits;
mod link;
mod load;
pub use load::lookup as lookup_key;
mod robustness;
mod schema;
mod setup;
mod validate;

pub use arm::{ArmInfo, ArmSource};
pub use error::{KeyPath, KeySegment, OverrideError, Reason, ScenarioError, ScheduledEntry, ValidationError};
pub use joints::{GainMatrix, Gravity, JointMatrix, PerJoint, ShapeError};
pub use json_schema::{scenario_schema, scenario_schema_text};
pub use link::{us_to_ns, JitterKind, LinkConfig, LinkPath};
pub use robustness::{
    inertia_matrix, window_ticks, DisturbanceKind, DisturbanceSpec, FrictionConfig, PayloadSpec, RobustnessReason,
    SensorConfig, VelocityMeasurement,
};
pub use schema::{
    AcceptPolicy, Ch3Config, Ch4Config, ControllerConfig, DeathReaction, EpsDotForm, Fallback, FaultKind, FaultSpec,
    FirstTick, LawVariant, LimitsConfig, MissReaction, NormKind, OverrunPolicy, PerElement, PlantConfig,
    PlantModelKind, RealtimeConfig, RecordConfig, ReferenceConfig, ReferenceKind, RunMode, SafetyConfig, Scenario,
    ScheduledSwitch, SlidingConfig, SupervisorPriority, SwitchPolicy, UnknownPriority, VariantConfig, VariantPreset,
    MAX_LAW_SWITCHES,
};
pub use setup::JointSetup;

#[cfg(test)]
mod tests;
