//! The serde types of every scenario section, their defaults (the thesis's two-link case of
//! §3.4) and what they resolve to ([`VariantConfig::resolve`], [`Scenario::tick_count`], …).
//! The per-joint value types are in [`joints`](super::joints), `[link]` in
//! [`link`](super::link), the arm in [`arm`](super::arm).

use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;

use schemars::JsonSchema;
use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::{Deserialize, Serialize};

use super::arm::ArmInfo;
use super::joints::{GainMatrix, Gravity, JointMatrix, PerJoint};
pub use super::kinds::{FaultKind, PlantModelKind};
pub use super::limits::MAX_LAW_SWITCHES;
use super::link::LinkConfig;
use super::robustness::{DisturbanceSpec, FrictionConfig, PayloadSpec, SensorConfig};
use crate::arm::TwoLinkParams;
use tsm_core::law_id::LawId;

/// A number or an array of exactly `N` numbers (`eta = 10` or `eta = [10, 10, 10, 10, 10, 10, 10]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerElement<const N: usize>(pub [f64; N]);

impl<const N: usize> Serialize for PerElement<N> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeSeq;
        let mut seq = s.serialize_seq(Some(N))?;
        for v in &self.0 {
            seq.serialize_element(v)?;
        }
        seq.end()
    }
}

impl<const N: usize> PerElement<N> {
    /// The same value for every element.
    pub const fn splat(v: f64) -> Self {
        Self([v; N])
    }
}

impl<'de, const N: usize> Deserialize<'de> for PerElement<N> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V<const N: usize>;
        impl<'de, const N: usize> Visitor<'de> for V<N> {
            type Value = PerElement<N>;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                write!(f, "a number or an array of {N} numbers")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Self::Value, E> {
                Ok(PerElement([v; N]))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Self::Value, E> {
                Ok(PerElement([v as f64; N]))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Self::Value, E> {
                Ok(PerElement([v as f64; N]))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
                let mut out = [0.0; N];
                for (i, slot) in out.iter_mut().enumerate() {
                    *slot = seq.next_element::<f64>()?.ok_or_else(|| de::Error::invalid_length(i, &self))?;
                }
                if seq.next_element::<de::IgnoredAny>()?.is_some() {
                    return Err(de::Error::invalid_length(N + 1, &self));
                }
                Ok(PerElement(out))
            }
        }
        d.deserialize_any(V::<N>)
    }
}

/// `[plant]`: the arm and its initial state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PlantConfig {
    /// `thesis-appendix`, `planar-2link` or `urdf`.
    pub model: PlantModelKind,
    /// Link masses, kg (two-link models).
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub masses: [f64; 2],
    /// Link lengths, m (two-link models).
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub lengths: [f64; 2],
    /// Joint inertias, kg·m² (two-link models).
    #[schemars(extend("minimum" = 0))]
    pub inertias: [f64; 2],
    /// Gravity: `G`, m/s², or (URDF) a world-frame vector.
    pub gravity: Gravity,
    /// Initial joint angles `q(0)`, rad (default: (0.2, 2.0) for the two-link models, 0
    /// clamped into the joint limits for a URDF arm).
    pub q0: Option<PerJoint>,
    /// Initial joint velocities `q̇(0)`, rad/s (default 0).
    pub qd0: Option<PerJoint>,
    /// RK4 substeps per tick (`planar-2link` and `urdf`; the torque is held over the tick).
    #[schemars(range(min = 1))]
    pub substeps: u32,
    /// `urdf`: the URDF file, relative to the scenario file (resolved to an absolute path).
    pub urdf: Option<PathBuf>,
    /// `urdf`: rotor inertia reflected through each joint, kg·m² (default 0).
    #[schemars(extend("minimum" = 0))]
    pub armature: Option<PerJoint>,
    /// `urdf`: joints locked at a value (`lock = { panda_finger_joint1 = 0.0 }`), merged into
    /// their parent body as Pinocchio does.
    pub lock: BTreeMap<String, f64>,
    /// `[plant.friction]`: viscous and smooth Coulomb friction per joint (absent: none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub friction: Option<FrictionConfig>,
}

impl Default for PlantConfig {
    fn default() -> Self {
        let p = TwoLinkParams::THESIS;
        Self {
            model: PlantModelKind::ThesisAppendix,
            masses: p.masses,
            lengths: p.lengths,
            inertias: p.inertias,
            gravity: Gravity::Magnitude(p.gravity),
            q0: None,
            qd0: None,
            substeps: 1,
            urdf: None,
            armature: None,
            lock: BTreeMap::new(),
            friction: None,
        }
    }
}

impl PlantConfig {
    /// The two-link arm's physical parameters (`G` is the magnitude of `gravity`).
    pub fn params(&self) -> TwoLinkParams {
        let gravity = match self.gravity {
            Gravity::Magnitude(g) => g,
            Gravity::Vector(v) => (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt(),
        };
        TwoLinkParams { masses: self.masses, lengths: self.lengths, inertias: self.inertias, gravity }
    }

    /// Whether the model is one of the two-link arms of §3.4.
    pub fn is_two_link(&self) -> bool {
        self.model != PlantModelKind::Urdf
    }
}

/// Reference trajectory kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum ReferenceKind {
    /// The closed form of §3.4 (two joints).
    Thesis,
    /// The general linear model, discretized exactly.
    Linear,
}

/// `[reference]`: the reference model `q̈_r = Ar1 q_r + Ar2 q̇_r + Br1 r` (eq. 2.5), per joint
/// for an arm of any joint count.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ReferenceConfig {
    /// `thesis` (closed form, two joints, needs the defaults below) or `linear`; default
    /// `thesis` for the two-link models, `linear` for a URDF arm.
    pub kind: Option<ReferenceKind>,
    /// `Ar1`: a number (times I), the diagonal, or rows.
    pub ar1: JointMatrix,
    /// `Ar2`.
    pub ar2: JointMatrix,
    /// `Br1`.
    pub br1: JointMatrix,
    /// Constant reference input `r` (default 5, or from `target`).
    pub r: Option<PerJoint>,
    /// Instead of `r`: the rest position the reference settles to, rad
    /// (`r = −Br1⁻¹ Ar1 target`).
    pub target: Option<PerJoint>,
    /// `q_r(0)`, rad (default (0.2, 2.0) for the two-link models, `q(0)` for a URDF arm).
    pub qr0: Option<PerJoint>,
    /// `q̇_r(0)`, rad/s.
    pub qdr0: PerJoint,
}

impl Default for ReferenceConfig {
    fn default() -> Self {
        Self {
            kind: None,
            ar1: JointMatrix::Scaled(-4.0),
            ar2: JointMatrix::Scaled(-5.0),
            br1: JointMatrix::Scaled(1.0),
            r: None,
            target: None,
            qr0: None,
            qdr0: PerJoint::Same(0.0),
        }
    }
}

/// `[sliding]`: the terminal sliding variable `s = C1 ε̃ + C2 ε̇` (eqs. 2.37–2.41).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SlidingConfig {
    /// Numerator of the power `p1/p2` (odd, `p1 < p2`).
    #[schemars(extend("not" = { "multipleOf": 2 }))]
    pub p1: u32,
    /// Denominator of the power `p1/p2` (odd).
    #[schemars(extend("not" = { "multipleOf": 2 }))]
    pub p2: u32,
    /// `C1`: a number (times I), the diagonal, or rows.
    pub c1: JointMatrix,
    /// `C2`.
    pub c2: JointMatrix,
}

impl Default for SlidingConfig {
    fn default() -> Self {
        Self { p1: 3, p2: 5, c1: JointMatrix::Scaled(1.0), c2: JointMatrix::Scaled(1.0) }
    }
}

/// Named presets of the law variant switches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum VariantPreset {
    /// What the thesis code computes (used by `scenarios/thesis/`).
    Appendix,
    /// The equations as the proofs need them.
    Derived,
}

/// How `ε̃̇` (eq. 2.45) is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum EpsDotForm {
    /// The code's `p·sign(ε)·|ε|^(p−1)·ε̇`, with the extra `sign(ε)` (reference note 6).
    AppendixSign,
    /// The true derivative `p·|ε|^(p−1)·ε̇` of `sign(ε)|ε|^p`.
    True,
}

/// Which matrix norm the laws use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum NormKind {
    /// Frobenius everywhere, as the code (reference note 12).
    Frobenius,
    /// The induced 2-norm of §1.1 (matters for `‖C B M0⁻¹‖` only; vector norms are equal).
    Induced2,
}

/// What the law does at tick 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum FirstTick {
    /// `u = 0` and no adaptation at tick 0, as the code (reference note 13).
    Zero,
    /// The law is evaluated from tick 0 on.
    Law,
}

/// `[variant]`: where the thesis code and the derivations differ, one switch each.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct VariantConfig {
    /// `appendix` or `derived`: sets every switch below that is not given.
    pub preset: VariantPreset,
    /// `appendix-sign` or `true`.
    pub eps_dot: Option<EpsDotForm>,
    /// `frobenius` or `induced2`.
    pub norm: Option<NormKind>,
    /// `zero` or `law`.
    pub first_tick: Option<FirstTick>,
    /// Whether `u(n)` uses the estimates after this tick's adaptation step (`true`, the
    /// code's order) or before it (`false`, the zero-order-hold discretisation of the text's
    /// continuous laws).
    pub adapt_first: Option<bool>,
}

impl Default for VariantConfig {
    fn default() -> Self {
        Self { preset: VariantPreset::Appendix, eps_dot: None, norm: None, first_tick: None, adapt_first: None }
    }
}

/// The resolved variant switches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LawVariant {
    /// Form of `ε̃̇`.
    pub eps_dot: EpsDotForm,
    /// Matrix norm.
    pub norm: NormKind,
    /// Behaviour at tick 0.
    pub first_tick: FirstTick,
    /// `u(n)` from `k̂(n+1)` (adapt first, the code) or from `k̂(n)` (zero-order hold).
    pub adapt_first: bool,
}

impl LawVariant {
    /// The thesis code's arithmetic.
    pub const APPENDIX: Self = Self {
        eps_dot: EpsDotForm::AppendixSign,
        norm: NormKind::Frobenius,
        first_tick: FirstTick::Zero,
        adapt_first: true,
    };
    /// The equations as the proofs need them (docs/thesis.md, "`variant.adapt_first`", says
    /// why `adapt_first` is `true`).
    pub const DERIVED: Self =
        Self { eps_dot: EpsDotForm::True, norm: NormKind::Induced2, first_tick: FirstTick::Law, adapt_first: true };
}

impl VariantConfig {
    /// The preset with the explicit switches applied.
    pub fn resolve(&self) -> LawVariant {
        let base = match self.preset {
            VariantPreset::Appendix => LawVariant::APPENDIX,
            VariantPreset::Derived => LawVariant::DERIVED,
        };
        LawVariant {
            eps_dot: self.eps_dot.unwrap_or(base.eps_dot),
            norm: self.norm.unwrap_or(base.norm),
            first_tick: self.first_tick.unwrap_or(base.first_tick),
            adapt_first: self.adapt_first.unwrap_or(base.adapt_first),
        }
    }
}

/// `[ch3]`: the Chapter 3 law (Theorem 3.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Ch3Config {
    /// Initial estimates `k̂1(0)..k̂7(0)`.
    pub k_hat0: PerElement<7>,
    /// Adaptive constants `η1..η7` (> 0).
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub eta: PerElement<7>,
    /// Boundary layer `δ` (eq. 3.20); 0 = none.
    #[schemars(range(min = 0))]
    pub delta: f64,
}

impl Default for Ch3Config {
    fn default() -> Self {
        Self { k_hat0: PerElement::splat(5.0), eta: PerElement::splat(10.0), delta: 0.0 }
    }
}

/// `[ch4]`: the Chapter 4 law (Theorem 4.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Ch4Config {
    /// Initial estimates `b̂0(0)..b̂2(0)`.
    pub b_hat0: PerElement<3>,
    /// Adaptive constants `κ0..κ2` (> 0).
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub kappa: PerElement<3>,
    /// Boundary layer `δ` (eq. 4.26); 0 = none.
    #[schemars(range(min = 0))]
    pub delta: f64,
    /// Masses of the nominal model `M0, h0`, kg (two-link models; the rest is the plant's).
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub nominal_masses: [f64; 2],
    /// Form of the nominal model; default: the plant's.
    pub nominal_model: Option<PlantModelKind>,
    /// URDF arm: the nominal model is the plant's URDF with every mass and inertia scaled by
    /// this factor (default 0.8, the thesis's 20 % mass error).
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub nominal_mass_scale: Option<f64>,
    /// URDF arm: a second URDF for the nominal model (same joints), relative to the scenario.
    pub nominal_urdf: Option<PathBuf>,
    /// Feedback gain `K = [K1 K2]`, eq. 4.9: `[k1, k2]` for `[k1·I k2·I]`, or N rows of 2N.
    pub k_gain: GainMatrix,
}

impl Default for Ch4Config {
    fn default() -> Self {
        Self {
            b_hat0: PerElement::splat(0.5),
            kappa: PerElement::splat(10.0),
            delta: 0.0,
            nominal_masses: [0.4, 1.2],
            nominal_model: None,
            nominal_mass_scale: None,
            nominal_urdf: None,
            k_gain: GainMatrix::Scaled(-4.0, -5.0),
        }
    }
}

/// `[limits]`: the safety envelope.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct LimitsConfig {
    /// Torque saturation `|uᵢ| ≤ torque_max`, N·m; absent = none (a URDF arm: its effort
    /// limits). Counted when it acts.
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub torque_max: Option<PerJoint>,
    /// Lower joint-angle limits, rad; leaving them triggers a safe stop (a URDF arm: its
    /// joint limits).
    pub q_min: Option<PerJoint>,
    /// Upper joint-angle limits, rad.
    pub q_max: Option<PerJoint>,
    /// Joint-velocity limits `|q̇ᵢ| ≤ qd_max`, rad/s (a URDF arm: its velocity limits).
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub qd_max: Option<PerJoint>,
}

/// What the supervisor does after too many consecutive deadline misses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum MissReaction {
    /// Bring the arm to rest and end the run (exit 1).
    #[default]
    SafetyStop,
    /// Switch to the other law.
    SwitchLaw,
}

/// What the supervisor does when controller-proc dies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum DeathReaction {
    /// Start a new controller-proc that resumes from the last published estimates.
    #[default]
    Restart,
    /// Bring the arm to rest and end the run (exit 1).
    SafeStop,
}

/// `[safety]`: how the stack reacts to faults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Consecutive deadline misses that the supervisor enforces (0 = never).
    pub max_consecutive_misses: u64,
    /// `safety-stop` or `switch-law`.
    pub on_consecutive_misses: MissReaction,
    /// `restart` or `safe-stop`.
    pub on_controller_death: DeathReaction,
    /// Restarts allowed before a controller death becomes a safe stop.
    pub max_restarts: u32,
    /// A child that hears nothing from the supervisor for this long puts the plant in a safe
    /// state and exits, ms.
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub heartbeat_timeout_ms: f64,
    /// How long a safe stop damps the arm (or until ‖q̇‖ < 1e-3 rad/s), s.
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub safe_stop_s: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            max_consecutive_misses: 100,
            on_consecutive_misses: MissReaction::SafetyStop,
            on_controller_death: DeathReaction::Restart,
            max_restarts: 3,
            heartbeat_timeout_ms: 1000.0,
            safe_stop_s: 1.0,
        }
    }
}

/// `[[fault]]`: a fault injected at a time or tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    /// What.
    pub kind: FaultKind,
    /// When, s (rounded to the nearest tick).
    #[schemars(range(min = 0))]
    pub t: Option<f64>,
    /// When, tick (instead of `t`).
    pub tick: Option<u64>,
    /// For how many ticks (span faults; default 1).
    #[schemars(range(min = 1))]
    pub ticks: Option<u64>,
    /// `delay-controller`: the delay, µs.
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub delay_us: Option<f64>,
    /// `stall-plant`: how long the plant stalls, ms.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(extend("exclusiveMinimum" = 0, "maximum" = super::limits::MAX_STALL_MS))]
    pub ms: Option<f64>,
}

/// `[[switch]]`: a law switch scheduled at a time or tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ScheduledSwitch {
    /// Time of the switch, s (rounded to the nearest tick).
    #[schemars(range(min = 0))]
    pub t: Option<f64>,
    /// Tick of the switch (instead of `t`).
    pub tick: Option<u64>,
    /// The law to switch to.
    pub law: LawId,
}

/// How the law that is switched in starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum SwitchPolicy {
    /// Both laws step every tick; the inactive one in the shadow, so its estimates are warm.
    #[default]
    Warm,
    /// The incoming law restarts from its initial estimates.
    Reset,
}

/// `[controller]`: how the controller runs its two laws.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// `warm` or `reset`.
    pub switch_policy: SwitchPolicy,
}

named_enum! {
    /// How the stack runs: lockstep or on the wall clock.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, JsonSchema)]
    pub enum RunMode {
        /// The plant steps only when the torque for the current tick has arrived.
        Lockstep => "lockstep",
        /// The plant ticks on an absolute CLOCK_MONOTONIC schedule and applies what arrived in time.
        #[default]
        Realtime => "realtime",
    }
}

/// What the plant applies when the torque of a tick is missing, late, stale or not finite.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Fallback {
    /// The last torque applied.
    #[default]
    Hold,
    /// Zero torque.
    Zero,
    /// A damping torque `−D q̇`.
    Damping,
}

/// What the plant does when it wakes more than one period behind its schedule (a stall).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum OverrunPolicy {
    /// Run the missed ticks back to back until the schedule is met again (each late, each
    /// offering its state to the controller).
    CatchUp,
    /// Advance the arm over the missed ticks with the fallback torque (each recorded as a
    /// miss flagged `RECORD_SKIPPED`), re-anchor the schedule at the wake-up and go on: one
    /// stall event, the ticks after it on time.
    #[default]
    Skip,
}

/// Which torque the plant applies in real time (`realtime.accept`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum AcceptPolicy {
    /// Only the torque answering this tick's state, by the deadline (a strict deadline: any
    /// other is stale, counted and never applied).
    #[default]
    ThisTick,
    /// HIL zero-order hold: the newest torque that has arrived by the deadline, whatever tick
    /// it answers (its age in ticks is recorded); a tick misses only when nothing newer than
    /// the torque in effect arrived.
    Newest,
}

named_enum! {
    /// How the supervisor's watch loop is scheduled (the children are not affected).
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, JsonSchema)]
    pub enum SupervisorPriority {
        /// SCHED_IDLE: runs only when no normal task wants the core; never preempts a child.
        /// Nice 19 where SCHED_IDLE is refused.
        Idle => "idle",
        /// SCHED_OTHER at nice 19.
        Nice19 => "nice19",
        /// Unchanged (SCHED_OTHER, the nice it was started with).
        Normal => "normal",
        /// The default: `idle` in real time where neither child spins (`hybrid` and `sleep` leave
        /// the cores idle between ticks, and a child waking for its tick then takes the core back
        /// at once), `normal` where one does or in lockstep, where the children never wait for a
        /// clock (a lowered supervisor would starve beside busy children, and its heartbeat with
        /// it). See [`SupervisorPriority::effective`].
        #[default]
        Auto => "auto",
    }
}

impl SupervisorPriority {
    /// What `auto` means in `mode` for children waiting with `plant` and `controller`: `idle`
    /// in real time unless one of them spins, else `normal`. The other settings are themselves.
    pub const fn effective(
        self,
        mode: RunMode,
        plant: tsm_core::WaitKind,
        controller: tsm_core::WaitKind,
    ) -> SupervisorPriority {
        use tsm_core::WaitKind;
        match self {
            SupervisorPriority::Auto => {
                if matches!(mode, RunMode::Lockstep)
                    || matches!(plant, WaitKind::Spin)
                    || matches!(controller, WaitKind::Spin)
                {
                    SupervisorPriority::Normal
                } else {
                    SupervisorPriority::Idle
                }
            }
            p => p,
        }
    }
}

/// A supervisor priority that is not `auto`, `idle`, `nice19` or `normal`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown supervisor priority `{0}` (expected auto, idle, nice19 or normal)")]
pub struct UnknownPriority(pub String);

impl std::str::FromStr for SupervisorPriority {
    type Err = UnknownPriority;
    fn from_str(s: &str) -> Result<Self, UnknownPriority> {
        match s {
            "idle" => Ok(SupervisorPriority::Idle),
            "nice19" => Ok(SupervisorPriority::Nice19),
            "normal" => Ok(SupervisorPriority::Normal),
            "auto" => Ok(SupervisorPriority::Auto),
            o => Err(UnknownPriority(o.to_string())),
        }
    }
}

/// `[realtime]`: how `supervisor run` runs the stack (ignored by `simulate`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeConfig {
    /// `lockstep` or `realtime`.
    pub mode: RunMode,
    /// Deadline for the torque after the tick start, µs; default: the period less the plant's
    /// own work (its step and record, measured at start-up).
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub deadline_us: Option<f64>,
    /// `hold`, `zero` or `damping`.
    pub fallback: Fallback,
    /// `D` of the damping fallback, N·m·s/rad, per joint.
    pub damping: PerJoint,
    /// Wait strategy of plant-proc: `spin`, `sleep` or `hybrid`.
    pub plant_wait: tsm_core::WaitKind,
    /// Wait strategy of controller-proc.
    pub controller_wait: tsm_core::WaitKind,
    /// `hybrid`: how long before a tick to stop sleeping and spin, µs.
    #[schemars(range(min = 0))]
    pub spin_margin_us: f64,
    /// Core to pin plant-proc to (default 0 on machines with 2+ cores; -1 = no pinning).
    pub plant_core: Option<i64>,
    /// Core to pin controller-proc to (default 1 on machines with 2+ cores; -1 = no pinning).
    pub controller_core: Option<i64>,
    /// SCHED_FIFO priority for both children (1–99), if wanted and permitted.
    #[schemars(range(min = 1, max = 99))]
    pub fifo_priority: Option<i32>,
    /// mlockall in both children.
    pub mlockall: bool,
    /// Lockstep: how long the plant waits for a torque before it declares the controller lost, ms.
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub lockstep_timeout_ms: f64,
    /// `skip` or `catch-up`: what the plant does with the ticks a stall made it miss.
    pub overrun: OverrunPolicy,
    /// `this-tick` or `newest`: which torque the plant applies.
    pub accept: AcceptPolicy,
    /// `idle`, `nice19` or `normal`: the supervisor's own scheduling.
    pub supervisor_priority: SupervisorPriority,
}

impl Default for RealtimeConfig {
    fn default() -> Self {
        Self {
            mode: RunMode::Realtime,
            deadline_us: None,
            fallback: Fallback::Hold,
            damping: PerJoint::Same(5.0),
            plant_wait: tsm_core::WaitKind::Hybrid,
            controller_wait: tsm_core::WaitKind::Hybrid,
            spin_margin_us: 200.0,
            plant_core: None,
            controller_core: None,
            fifo_priority: None,
            mlockall: false,
            lockstep_timeout_ms: 2000.0,
            overrun: OverrunPolicy::default(),
            accept: AcceptPolicy::default(),
            supervisor_priority: SupervisorPriority::default(),
        }
    }
}

/// `[record]`: recordings of a run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RecordConfig {
    /// An MCAP file to record the run into (a relative path is taken in the output directory;
    /// `--record` on the command line wins).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mcap: Option<std::path::PathBuf>,
}

/// A whole scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// A short name (default: the file stem).
    pub name: Option<String>,
    /// Free text.
    pub description: Option<String>,
    /// The law active at tick 0: `ch3` or `ch4`.
    pub law: LawId,
    /// Tick length `h`, s.
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub dt: f64,
    /// Number of ticks `N` (rows of trace.csv; default 800).
    #[schemars(range(min = 1, max = super::limits::MAX_TICKS))]
    pub ticks: Option<u64>,
    /// Run length, s, instead of `ticks` (`ticks = round(duration / dt)`).
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub duration: Option<f64>,
    /// The plant.
    pub plant: PlantConfig,
    /// The reference model.
    pub reference: ReferenceConfig,
    /// The sliding variable.
    pub sliding: SlidingConfig,
    /// Text-versus-code switches.
    pub variant: VariantConfig,
    /// Chapter 3 law.
    pub ch3: Ch3Config,
    /// Chapter 4 law.
    pub ch4: Ch4Config,
    /// Safety envelope.
    pub limits: LimitsConfig,
    /// Controller settings.
    pub controller: ControllerConfig,
    /// How `supervisor run` runs the stack.
    pub realtime: RealtimeConfig,
    /// Fault reactions.
    pub safety: SafetyConfig,
    /// Injected faults.
    #[serde(rename = "fault")]
    pub faults: Vec<FaultSpec>,
    /// Scheduled law switches.
    #[serde(rename = "switch")]
    #[schemars(length(max = MAX_LAW_SWITCHES))]
    pub switches: Vec<ScheduledSwitch>,
    /// `[record]`: what `run` and `simulate` record beside trace.csv.
    pub record: RecordConfig,
    /// An emulated link on the torque path, the state path or both (absent: none).
    pub link: Option<LinkConfig>,
    /// `[[disturbance]]`: the disturbance `d(t)` of (4.4), the sum of these terms.
    #[serde(rename = "disturbance", skip_serializing_if = "Vec::is_empty")]
    pub disturbances: Vec<DisturbanceSpec>,
    /// `[sensor]`: what the controller sees of the state (absent: the true state).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor: Option<SensorConfig>,
    /// `[[payload]]`: masses held by the last link over a time window.
    #[serde(rename = "payload", skip_serializing_if = "Vec::is_empty")]
    pub payloads: Vec<PayloadSpec>,
    /// The arm the plant model describes: its DOF and joint limits (resolved on load; a URDF
    /// arm is read from its file).
    #[serde(skip)]
    pub arm: ArmInfo,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            name: None,
            description: None,
            law: LawId::Ch3,
            dt: 0.01,
            ticks: None,
            duration: None,
            plant: PlantConfig::default(),
            reference: ReferenceConfig::default(),
            sliding: SlidingConfig::default(),
            variant: VariantConfig::default(),
            ch3: Ch3Config::default(),
            ch4: Ch4Config::default(),
            limits: LimitsConfig::default(),
            controller: ControllerConfig::default(),
            realtime: RealtimeConfig::default(),
            safety: SafetyConfig::default(),
            faults: Vec::new(),
            switches: Vec::new(),
            record: RecordConfig::default(),
            link: None,
            disturbances: Vec::new(),
            sensor: None,
            payloads: Vec::new(),
            arm: ArmInfo::two_link(),
        }
    }
}

impl Scenario {
    /// The arm's joint count.
    pub fn dof(&self) -> usize {
        self.arm.dof
    }

    /// The reference kind in force (`thesis` for the two-link models, `linear` for URDF arms,
    /// unless given).
    pub fn reference_kind(&self) -> ReferenceKind {
        self.reference.kind.unwrap_or(if self.plant.model == PlantModelKind::Urdf {
            ReferenceKind::Linear
        } else {
            ReferenceKind::Thesis
        })
    }

    /// The number of ticks of the run (default 800).
    pub fn tick_count(&self) -> u64 {
        match (self.ticks, self.duration) {
            (Some(n), _) => n,
            (None, Some(d)) => (d / self.dt).round().max(1.0) as u64,
            (None, None) => 800,
        }
    }

    /// The tick at which a scheduled switch takes effect.
    pub fn switch_tick(&self, sw: &ScheduledSwitch) -> u64 {
        match (sw.tick, sw.t) {
            (Some(k), _) => k,
            (None, Some(t)) => (t / self.dt).round() as u64,
            (None, None) => 0,
        }
    }

    /// The resolved variant switches.
    pub fn law_variant(&self) -> LawVariant {
        self.variant.resolve()
    }

    /// The first tick of an injected fault.
    pub fn fault_tick(&self, f: &FaultSpec) -> u64 {
        match (f.tick, f.t) {
            (Some(k), _) => k,
            (None, Some(t)) => (t / self.dt).round() as u64,
            (None, None) => 0,
        }
    }

    /// The tick rate `1/dt`, Hz.
    pub fn rate_hz(&self) -> f64 {
        1.0 / self.dt
    }

    /// The same run at another tick rate: `dt = 1/rate`, the same duration (ticks rescaled)
    /// and switch times kept in seconds.
    pub fn with_rate(&mut self, rate_hz: f64) {
        let duration = self.tick_count() as f64 * self.dt;
        let old_dt = self.dt;
        self.dt = 1.0 / rate_hz;
        self.ticks = Some((duration / self.dt).round().max(1.0) as u64);
        self.duration = None;
        for sw in &mut self.switches {
            if let Some(k) = sw.tick.take() {
                sw.t = Some(k as f64 * old_dt);
            }
        }
        for f in &mut self.faults {
            if let Some(k) = f.tick.take() {
                f.t = Some(k as f64 * old_dt);
            }
        }
    }

    /// The same run for `seconds`.
    pub fn with_duration(&mut self, seconds: f64) {
        self.ticks = Some((seconds / self.dt).round().max(1.0) as u64);
        self.duration = None;
    }

    /// The display name.
    pub fn display_name(&self) -> &str {
        self.name.as_deref().unwrap_or("scenario")
    }
}
