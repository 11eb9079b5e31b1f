//! Scenario files: what one run simulates (plant, reference, both laws, timing).
//!
//! A scenario is a TOML file; every key has a default (the thesis's two-link case of §3.4), so
//! an empty file is a valid scenario. Unknown keys, wrong types and values that make no sense
//! are refused with a [`ScenarioError`] that names the file, the key, the reason and, where the
//! parser knows it, the line and column. The README documents every key.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::{Deserialize, Serialize};

use crate::arm::TwoLinkParams;
use tsm_core::law_id::LawId;

mod joints;
pub use joints::{GainMatrix, Gravity, JointMatrix, PerJoint};

mod arm;
pub use arm::{ArmInfo, JointSetup};

mod link;
pub use link::{us_to_ns, JitterKind, LinkConfig, LinkPath};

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

/// Plant models `plant-proc` can emulate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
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

/// `[plant]`: the arm and its initial state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantConfig {
    /// `thesis-appendix`, `planar-2link` or `urdf`.
    pub model: PlantModelKind,
    /// Link masses, kg (two-link models).
    pub masses: [f64; 2],
    /// Link lengths, m (two-link models).
    pub lengths: [f64; 2],
    /// Joint inertias, kg·m² (two-link models).
    pub inertias: [f64; 2],
    /// Gravity: `G`, m/s², or (URDF) a world-frame vector.
    pub gravity: Gravity,
    /// Initial joint angles `q(0)`, rad (default: (0.2, 2.0) for the two-link models, 0
    /// clamped into the joint limits for a URDF arm).
    pub q0: Option<PerJoint>,
    /// Initial joint velocities `q̇(0)`, rad/s (default 0).
    pub qd0: Option<PerJoint>,
    /// RK4 substeps per tick (`planar-2link` and `urdf`; the torque is held over the tick).
    pub substeps: u32,
    /// `urdf`: the URDF file, relative to the scenario file (resolved to an absolute path).
    pub urdf: Option<PathBuf>,
    /// `urdf`: rotor inertia reflected through each joint, kg·m² (default 0).
    pub armature: Option<PerJoint>,
    /// `urdf`: joints locked at a value (`lock = { panda_finger_joint1 = 0.0 }`), merged into
    /// their parent body as Pinocchio does.
    pub lock: BTreeMap<String, f64>,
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReferenceKind {
    /// The closed form of §3.4 (two joints).
    Thesis,
    /// The general linear model, discretized exactly.
    Linear,
}

/// `[reference]`: the reference model `q̈_r = Ar1 q_r + Ar2 q̇_r + Br1 r` (eq. 2.5), per joint
/// for an arm of any joint count.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlidingConfig {
    /// Numerator of the power `p1/p2` (odd, `p1 < p2`).
    pub p1: u32,
    /// Denominator of the power `p1/p2` (odd).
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VariantPreset {
    /// What the thesis code computes (used by `scenarios/thesis/`).
    Appendix,
    /// The equations as the proofs need them.
    Derived,
}

/// How `ε̃̇` (eq. 2.45) is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EpsDotForm {
    /// The code's `p·sign(ε)·|ε|^(p−1)·ε̇`, with the extra `sign(ε)` (reference note 6).
    AppendixSign,
    /// The true derivative `p·|ε|^(p−1)·ε̇` of `sign(ε)|ε|^p`.
    True,
}

/// Which matrix norm the laws use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NormKind {
    /// Frobenius everywhere, as the code (reference note 12).
    Frobenius,
    /// The induced 2-norm of §1.1 (matters for `‖C B M0⁻¹‖` only; vector norms are equal).
    Induced2,
}

/// What the law does at tick 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FirstTick {
    /// `u = 0` and no adaptation at tick 0, as the code (reference note 13).
    Zero,
    /// The law is evaluated from tick 0 on.
    Law,
}

/// `[variant]`: where the thesis code and the derivations differ, one switch each.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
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
    /// The equations as the proofs need them (the README says why `adapt_first` is `true`).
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ch3Config {
    /// Initial estimates `k̂1(0)..k̂7(0)`.
    pub k_hat0: PerElement<7>,
    /// Adaptive constants `η1..η7` (> 0).
    pub eta: PerElement<7>,
    /// Boundary layer `δ` (eq. 3.20); 0 = none.
    pub delta: f64,
}

impl Default for Ch3Config {
    fn default() -> Self {
        Self { k_hat0: PerElement::splat(5.0), eta: PerElement::splat(10.0), delta: 0.0 }
    }
}

/// `[ch4]`: the Chapter 4 law (Theorem 4.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ch4Config {
    /// Initial estimates `b̂0(0)..b̂2(0)`.
    pub b_hat0: PerElement<3>,
    /// Adaptive constants `κ0..κ2` (> 0).
    pub kappa: PerElement<3>,
    /// Boundary layer `δ` (eq. 4.26); 0 = none.
    pub delta: f64,
    /// Masses of the nominal model `M0, h0`, kg (two-link models; the rest is the plant's).
    pub nominal_masses: [f64; 2],
    /// Form of the nominal model; default: the plant's.
    pub nominal_model: Option<PlantModelKind>,
    /// URDF arm: the nominal model is the plant's URDF with every mass and inertia scaled by
    /// this factor (default 0.8, the thesis's 20 % mass error).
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct LimitsConfig {
    /// Torque saturation `|uᵢ| ≤ torque_max`, N·m; absent = none (a URDF arm: its effort
    /// limits). Counted when it acts.
    pub torque_max: Option<PerJoint>,
    /// Lower joint-angle limits, rad; leaving them triggers a safe stop (a URDF arm: its
    /// joint limits).
    pub q_min: Option<PerJoint>,
    /// Upper joint-angle limits, rad.
    pub q_max: Option<PerJoint>,
    /// Joint-velocity limits `|q̇ᵢ| ≤ qd_max`, rad/s (a URDF arm: its velocity limits).
    pub qd_max: Option<PerJoint>,
}

/// What the supervisor does after too many consecutive deadline misses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum MissReaction {
    /// Bring the arm to rest and end the run (exit 1).
    #[default]
    SafetyStop,
    /// Switch to the other law.
    SwitchLaw,
}

/// What the supervisor does when controller-proc dies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DeathReaction {
    /// Start a new controller-proc that resumes from the last published estimates.
    #[default]
    Restart,
    /// Bring the arm to rest and end the run (exit 1).
    SafeStop,
}

/// `[safety]`: how the stack reacts to faults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    pub heartbeat_timeout_ms: f64,
    /// How long a safe stop damps the arm (or until ‖q̇‖ < 1e-3 rad/s), s.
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

/// Faults the stack can inject into itself (`[[fault]]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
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

/// `[[fault]]`: a fault injected at a time or tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    /// What.
    pub kind: FaultKind,
    /// When, s (rounded to the nearest tick).
    pub t: Option<f64>,
    /// When, tick (instead of `t`).
    pub tick: Option<u64>,
    /// For how many ticks (span faults; default 1).
    pub ticks: Option<u64>,
    /// `delay-controller`: the delay, µs.
    pub delay_us: Option<f64>,
    /// `stall-plant`: how long the plant stalls, ms.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ms: Option<f64>,
}

/// `[[switch]]`: a law switch scheduled at a time or tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduledSwitch {
    /// Time of the switch, s (rounded to the nearest tick).
    pub t: Option<f64>,
    /// Tick of the switch (instead of `t`).
    pub tick: Option<u64>,
    /// The law to switch to.
    pub law: LawId,
}

/// How the law that is switched in starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SwitchPolicy {
    /// Both laws step every tick; the inactive one in the shadow, so its estimates are warm.
    #[default]
    Warm,
    /// The incoming law restarts from its initial estimates.
    Reset,
}

/// `[controller]`: how the controller runs its two laws.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// `warm` or `reset`.
    pub switch_policy: SwitchPolicy,
}

/// How the stack runs: lockstep or on the wall clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RunMode {
    /// The plant steps only when the torque for the current tick has arrived.
    Lockstep,
    /// The plant ticks on an absolute CLOCK_MONOTONIC schedule and applies what arrived in time.
    #[default]
    Realtime,
}

impl RunMode {
    /// The name used in scenario files.
    pub const fn as_str(self) -> &'static str {
        match self {
            RunMode::Lockstep => "lockstep",
            RunMode::Realtime => "realtime",
        }
    }
}

/// What the plant applies when the torque of a tick is missing, late, stale or not finite.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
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

/// How the supervisor's watch loop is scheduled (the children are not affected).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SupervisorPriority {
    /// SCHED_IDLE: runs only when no normal task wants the core; never preempts a child.
    /// Nice 19 where SCHED_IDLE is refused.
    Idle,
    /// SCHED_OTHER at nice 19.
    #[serde(rename = "nice19")]
    Nice19,
    /// Unchanged (SCHED_OTHER, the nice it was started with).
    Normal,
    /// The default: `idle` in real time where neither child spins (`hybrid` and `sleep` leave
    /// the cores idle between ticks, and a child waking for its tick then takes the core back
    /// at once), `normal` where one does or in lockstep, where the children never wait for a
    /// clock (a lowered supervisor would starve beside busy children, and its heartbeat with
    /// it). See [`SupervisorPriority::effective`].
    #[default]
    Auto,
}

impl SupervisorPriority {
    /// The name used in scenario files and on the command line.
    pub const fn as_str(self) -> &'static str {
        match self {
            SupervisorPriority::Idle => "idle",
            SupervisorPriority::Nice19 => "nice19",
            SupervisorPriority::Normal => "normal",
            SupervisorPriority::Auto => "auto",
        }
    }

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

impl std::str::FromStr for SupervisorPriority {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "idle" => Ok(SupervisorPriority::Idle),
            "nice19" => Ok(SupervisorPriority::Nice19),
            "normal" => Ok(SupervisorPriority::Normal),
            "auto" => Ok(SupervisorPriority::Auto),
            o => Err(format!("unknown supervisor priority `{o}` (expected auto, idle, nice19 or normal)")),
        }
    }
}

/// `[realtime]`: how `supervisor run` runs the stack (ignored by `simulate`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeConfig {
    /// `lockstep` or `realtime`.
    pub mode: RunMode,
    /// Deadline for the torque after the tick start, µs; default: the period less the plant's
    /// own work (its step and record, measured at start-up).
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
    pub spin_margin_us: f64,
    /// Core to pin plant-proc to (default 0 on machines with 2+ cores; -1 = no pinning).
    pub plant_core: Option<i64>,
    /// Core to pin controller-proc to (default 1 on machines with 2+ cores; -1 = no pinning).
    pub controller_core: Option<i64>,
    /// SCHED_FIFO priority for both children (1–99), if wanted and permitted.
    pub fifo_priority: Option<i32>,
    /// mlockall in both children.
    pub mlockall: bool,
    /// Lockstep: how long the plant waits for a torque before it declares the controller lost, ms.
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
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordConfig {
    /// An MCAP file to record the run into (a relative path is taken in the output directory;
    /// `--record` on the command line wins).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mcap: Option<std::path::PathBuf>,
}

/// A whole scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// A short name (default: the file stem).
    pub name: Option<String>,
    /// Free text.
    pub description: Option<String>,
    /// The law active at tick 0: `ch3` or `ch4`.
    pub law: LawId,
    /// Tick length `h`, s.
    pub dt: f64,
    /// Number of ticks `N` (rows of trace.csv).
    pub ticks: Option<u64>,
    /// Run length, s, instead of `ticks` (`ticks = round(duration / dt)`).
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
    pub switches: Vec<ScheduledSwitch>,
    /// `[record]`: what `run` and `simulate` record beside trace.csv.
    pub record: RecordConfig,
    /// An emulated link on the torque path, the state path or both (absent: none).
    pub link: Option<LinkConfig>,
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
            arm: ArmInfo::two_link(),
        }
    }
}

/// A scenario that cannot be used, with where and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{file}: cannot read: {reason}")]
    Io {
        /// The file.
        file: PathBuf,
        /// The OS error.
        reason: String,
    },
    /// A `--set KEY=VALUE` override is malformed.
    #[error("--set {arg}: {reason}")]
    Override {
        /// The override as given.
        arg: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The file is not valid TOML, or a key is unknown or of the wrong type or value.
    #[error("{}", format_invalid(file, key, *line_col, reason))]
    Invalid {
        /// The file.
        file: PathBuf,
        /// The dotted key (`ch3.eta`), empty for the whole file.
        key: String,
        /// 1-based line and column, where known.
        line_col: Option<(usize, usize)>,
        /// Why.
        reason: String,
    },
}

fn format_invalid(file: &Path, key: &str, line_col: Option<(usize, usize)>, reason: &str) -> String {
    let mut s = file.display().to_string();
    if let Some((l, c)) = line_col {
        s.push_str(&format!(":{l}:{c}"));
    }
    if key.is_empty() {
        format!("{s}: {reason}")
    } else {
        format!("{s}: key `{key}`: {reason}")
    }
}

impl ScenarioError {
    /// The dotted key the error is about (empty when it is about the whole file).
    pub fn key(&self) -> &str {
        match self {
            ScenarioError::Invalid { key, .. } => key,
            _ => "",
        }
    }
}

/// Converts a byte offset into a 1-based (line, column).
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let col = before.rfind('\n').map_or(before.chars().count(), |p| before[p + 1..].chars().count()) + 1;
    (line, col)
}

/// Finds the span of a dotted key's value in a TOML text (for errors found after parsing).
fn key_span(text: &str, key: &str) -> Option<std::ops::Range<usize>> {
    use toml::de::{DeTable, DeValue};
    let root = DeTable::parse(text).ok()?;
    let mut parts = key.split('.').peekable();
    let mut table = root.get_ref();
    while let Some(part) = parts.next() {
        let (name, index) = match part.find('[') {
            Some(p) => (&part[..p], part[p + 1..part.len() - 1].parse::<usize>().ok()),
            None => (part, None),
        };
        let (k, v) = table.iter().find(|(k, _)| k.get_ref().as_ref() == name)?;
        let mut value = v;
        if let Some(i) = index {
            if let DeValue::Array(a) = value.get_ref() {
                value = a.get(i)?;
            }
        }
        if parts.peek().is_none() {
            return Some(value.span());
        }
        match value.get_ref() {
            DeValue::Table(t) => table = t,
            _ => return Some(k.span()),
        }
    }
    None
}

/// Splits `KEY=VALUE` and applies it to a TOML table (`VALUE` is TOML; a bare word is a string).
fn apply_override(table: &mut toml::Table, arg: &str) -> Result<(), ScenarioError> {
    let err = |reason: &str| ScenarioError::Override { arg: arg.to_string(), reason: reason.to_string() };
    let (key, value) = arg.split_once('=').ok_or_else(|| err("expected KEY=VALUE"))?;
    let key = key.trim();
    if key.is_empty() || key.split('.').any(str::is_empty) {
        return Err(err("empty key"));
    }
    let value = value.trim();
    let parsed: toml::Value = match format!("v = {value}").parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").expect("parsed key"),
        Err(_) => toml::Value::String(value.to_string()),
    };
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().expect("non-empty key");
    let mut cur = table;
    for p in parts {
        let entry = cur.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = match entry {
            toml::Value::Table(t) => t,
            _ => return Err(err(&format!("`{p}` is not a table"))),
        };
    }
    cur.insert(last.to_string(), parsed);
    Ok(())
}

impl Scenario {
    /// Reads and validates a scenario file, applying `--set KEY=VALUE` overrides first.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Scenario, ScenarioError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ScenarioError::Io { file: path.to_path_buf(), reason: e.to_string() })?;
        let mut scenario = Self::parse(&text, path, overrides)?;
        if scenario.name.is_none() {
            scenario.name = path.file_stem().map(|s| s.to_string_lossy().into_owned());
        }
        Ok(scenario)
    }

    /// Parses and validates scenario text; `file` names it in errors.
    pub fn parse(text: &str, file: &Path, overrides: &[String]) -> Result<Scenario, ScenarioError> {
        let invalid =
            |key: String, span: Option<std::ops::Range<usize>>, reason: String, src: &str| ScenarioError::Invalid {
                file: file.to_path_buf(),
                key,
                line_col: span.map(|s| line_col(src, s.start)),
                reason,
            };
        // With overrides, the text is re-rendered from the patched table; positions then refer
        // to the original file only where the key was not overridden, so they are dropped.
        let owned;
        let (src, positions) = if overrides.is_empty() {
            (text, true)
        } else {
            let mut table: toml::Table = text
                .parse()
                .map_err(|e: toml::de::Error| invalid(String::new(), e.span(), e.message().to_string(), text))?;
            for o in overrides {
                apply_override(&mut table, o)?;
            }
            owned = toml::to_string(&table)
                .map_err(|e| ScenarioError::Override { arg: overrides.join(" "), reason: e.to_string() })?;
            (owned.as_str(), false)
        };
        let de = toml::Deserializer::parse(src)
            .map_err(|e| invalid(String::new(), e.span(), e.message().to_string(), src))?;
        let scenario: Scenario = serde_path_to_error::deserialize(de).map_err(|e| {
            let key = e.path().to_string();
            let key = if key == "." { String::new() } else { key };
            let inner = e.into_inner();
            let span = if positions { inner.span() } else { None };
            invalid(key, span, inner.message().to_string(), src)
        })?;
        let mut scenario = scenario;
        if let Err((key, reason)) = scenario.resolve_arm(file).and_then(|()| scenario.validate()) {
            let span = if positions { key_span(src, &key) } else { None };
            return Err(invalid(key, span, reason, src));
        }
        Ok(scenario)
    }

    /// Checks the values that the types alone do not; returns the offending key and why.
    pub fn validate(&self) -> Result<(), (String, String)> {
        fn fail<T>(key: &str, reason: impl Into<String>) -> Result<T, (String, String)> {
            Err((key.to_string(), reason.into()))
        }
        /// A scalar given for every element: errors name the key without an index.
        fn uniform(vals: &[f64]) -> bool {
            vals.iter().all(|v| v.to_bits() == vals[0].to_bits())
        }
        fn finite(key: &str, vals: &[f64]) -> Result<(), (String, String)> {
            match vals.iter().position(|v| !v.is_finite()) {
                Some(i) if !uniform(vals) => fail(&format!("{key}[{i}]"), "must be a finite number"),
                Some(_) => fail(key, "must be a finite number"),
                None => Ok(()),
            }
        }
        fn positive(key: &str, vals: &[f64], what: &str) -> Result<(), (String, String)> {
            finite(key, vals)?;
            match vals.iter().position(|v| *v <= 0.0) {
                Some(i) if !uniform(vals) => {
                    fail(&format!("{key}[{i}]"), format!("{what} must be > 0, got {}", vals[i]))
                }
                Some(i) => fail(key, format!("{what} must be > 0, got {}", vals[i])),
                None => Ok(()),
            }
        }
        let dof = self.arm.dof;
        let arm = self.arm.describe();
        let per_joint = |key: &str, v: &PerJoint| -> Result<(), (String, String)> {
            v.check_len(dof).map_err(|r| (key.to_string(), format!("{r} for {arm}")))?;
            finite(key, v.written())
        };
        let square = |key: &str, m: &JointMatrix| -> Result<(), (String, String)> {
            m.check_shape(dof).map_err(|r| (key.to_string(), format!("{r} for {arm}")))?;
            finite(key, &m.written())
        };

        positive("dt", &[self.dt], "the tick length dt")?;
        if let Some(d) = self.duration {
            positive("duration", &[d], "the duration")?;
            if self.ticks.is_some() {
                return fail("duration", "give `ticks` or `duration`, not both");
            }
        }
        if self.ticks == Some(0) {
            return fail("ticks", "must be at least 1");
        }
        if self.tick_count() > 100_000_000 {
            return fail(if self.ticks.is_some() { "ticks" } else { "duration" }, "more than 10^8 ticks");
        }

        let p = &self.plant;
        if p.is_two_link() {
            positive("plant.masses", &p.masses, "a mass")?;
            positive("plant.lengths", &p.lengths, "a length")?;
            finite("plant.inertias", &p.inertias)?;
            if p.inertias.iter().any(|j| *j < 0.0) {
                return fail("plant.inertias", "inertias must be ≥ 0");
            }
            if let Gravity::Vector(_) = p.gravity {
                return fail("plant.gravity", "a two-link arm takes the magnitude G, not a vector");
            }
            for (key, given) in [
                ("plant.urdf", p.urdf.is_some()),
                ("plant.armature", p.armature.is_some()),
                ("plant.lock", !p.lock.is_empty()),
                ("ch4.nominal_mass_scale", self.ch4.nominal_mass_scale.is_some()),
                ("ch4.nominal_urdf", self.ch4.nominal_urdf.is_some()),
            ] {
                if given {
                    return fail(key, format!("applies to `model = \"urdf\"` only, not {}", p.model.as_str()));
                }
            }
        } else if let Some(a) = &p.armature {
            per_joint("plant.armature", a)?;
            if a.written().iter().any(|j| *j < 0.0) {
                return fail("plant.armature", "armature (rotor inertia) must be ≥ 0");
            }
        }
        finite("plant.gravity", &p.gravity.written())?;
        if let Some(q0) = &p.q0 {
            per_joint("plant.q0", q0)?;
        }
        if let Some(qd0) = &p.qd0 {
            per_joint("plant.qd0", qd0)?;
        }
        if p.substeps == 0 {
            return fail("plant.substeps", "must be at least 1");
        }
        if p.model == PlantModelKind::ThesisAppendix && p.substeps != 1 {
            return fail(
                "plant.substeps",
                "the thesis-appendix model does one Euler step per tick; substeps apply to planar-2link and urdf",
            );
        }

        let r = &self.reference;
        square("reference.ar1", &r.ar1)?;
        square("reference.ar2", &r.ar2)?;
        square("reference.br1", &r.br1)?;
        if r.r.is_some() && r.target.is_some() {
            return fail("reference.target", "give `r` or `target`, not both");
        }
        for (key, v) in [("reference.r", &r.r), ("reference.target", &r.target), ("reference.qr0", &r.qr0)] {
            if let Some(v) = v {
                per_joint(key, v)?;
            }
        }
        per_joint("reference.qdr0", &r.qdr0)?;
        if self.reference_kind() == ReferenceKind::Thesis {
            if dof != 2 {
                return fail(
                    "reference.kind",
                    format!(
                        "the thesis closed form is for two joints; {arm} has {dof}: set reference.kind = \"linear\""
                    ),
                );
            }
            let is = |m: &JointMatrix, a: f64| m.to_matrix::<2>() == nalgebra::Matrix2::from_diagonal_element(a);
            let vec_is = |v: &Option<PerJoint>, x: [f64; 2]| v.as_ref().is_none_or(|v| v.to_vec(2) == x);
            for (key, same) in [
                ("reference.ar1", is(&r.ar1, -4.0)),
                ("reference.ar2", is(&r.ar2, -5.0)),
                ("reference.br1", is(&r.br1, 1.0)),
                ("reference.r", vec_is(&r.r, [5.0, 5.0])),
                ("reference.target", r.target.is_none()),
                ("reference.qr0", vec_is(&r.qr0, [0.2, 2.0])),
                ("reference.qdr0", r.qdr0.to_vec(2) == [0.0, 0.0]),
            ] {
                if !same {
                    return fail(key, "the thesis closed form holds only for Ar1 = -4I, Ar2 = -5I, Br1 = I, r = (5, 5), qr0 = (0.2, 2.0), qdr0 = 0; set reference.kind = \"linear\" to change it");
                }
            }
        }

        let s = &self.sliding;
        for (key, v) in [("sliding.p1", s.p1), ("sliding.p2", s.p2)] {
            if v % 2 == 0 {
                return fail(key, format!("must be a positive odd integer (eq. 2.41), got {v}"));
            }
        }
        if s.p1 >= s.p2 {
            return fail("sliding.p1", format!("p1 must be less than p2 (eq. 2.41), got p1 = {}, p2 = {}", s.p1, s.p2));
        }
        square("sliding.c1", &s.c1)?;
        square("sliding.c2", &s.c2)?;

        finite("ch3.k_hat0", &self.ch3.k_hat0.0)?;
        positive("ch3.eta", &self.ch3.eta.0, "an adaptive constant η")?;
        finite("ch3.delta", &[self.ch3.delta])?;
        if self.ch3.delta < 0.0 {
            return fail("ch3.delta", format!("the boundary layer δ must be ≥ 0 (0 = none), got {}", self.ch3.delta));
        }
        finite("ch4.b_hat0", &self.ch4.b_hat0.0)?;
        positive("ch4.kappa", &self.ch4.kappa.0, "an adaptive constant κ")?;
        finite("ch4.delta", &[self.ch4.delta])?;
        if self.ch4.delta < 0.0 {
            return fail("ch4.delta", format!("the boundary layer δ must be ≥ 0 (0 = none), got {}", self.ch4.delta));
        }
        positive("ch4.nominal_masses", &self.ch4.nominal_masses, "a nominal mass")?;
        if let Some(scale) = self.ch4.nominal_mass_scale {
            positive("ch4.nominal_mass_scale", &[scale], "the nominal mass scale")?;
            if self.ch4.nominal_urdf.is_some() {
                return fail("ch4.nominal_urdf", "give `nominal_mass_scale` or `nominal_urdf`, not both");
            }
        }
        match (self.ch4.nominal_model, p.model) {
            (Some(PlantModelKind::Urdf), m) if m != PlantModelKind::Urdf => {
                return fail("ch4.nominal_model", "a URDF nominal model needs a URDF plant")
            }
            (Some(m), PlantModelKind::Urdf) if m != PlantModelKind::Urdf => {
                return fail("ch4.nominal_model", "a URDF plant's nominal model is a URDF (scaled, or `nominal_urdf`)")
            }
            _ => {}
        }
        self.ch4.k_gain.check_shape(dof).map_err(|r| ("ch4.k_gain".to_string(), format!("{r} for {arm}")))?;
        finite("ch4.k_gain", &self.ch4.k_gain.written())?;

        let l = &self.limits;
        for (key, v) in [
            ("limits.torque_max", &l.torque_max),
            ("limits.qd_max", &l.qd_max),
            ("limits.q_min", &l.q_min),
            ("limits.q_max", &l.q_max),
        ] {
            if let Some(v) = v {
                per_joint(key, v)?;
            }
        }
        if let Some(t) = &l.torque_max {
            positive("limits.torque_max", t.written(), "a torque limit")?;
        }
        if let Some(t) = &l.qd_max {
            positive("limits.qd_max", t.written(), "a velocity limit")?;
        }
        per_joint("realtime.damping", &self.realtime.damping)?;
        tsm_core::with_dof!(dof, N => self.validate_joints::<N>()?, else return fail("plant", format!("{arm} has {dof} moving joints; tsm-rt runs arms of 1 to {} joints", tsm_core::dof::MAX_DOF)));
        let sf = &self.safety;
        positive("safety.heartbeat_timeout_ms", &[sf.heartbeat_timeout_ms], "the heartbeat timeout")?;
        positive("safety.safe_stop_s", &[sf.safe_stop_s], "the safe-stop time")?;
        for (i, f) in self.faults.iter().enumerate() {
            let key = format!("fault[{i}]");
            match (f.t, f.tick) {
                (Some(_), Some(_)) => return fail(&format!("{key}.t"), "give `t` or `tick`, not both"),
                (None, None) => return fail(&key, "a fault needs `t` (s) or `tick`"),
                (Some(t), None) if !(t.is_finite() && t >= 0.0) => {
                    return fail(&format!("{key}.t"), "must be a finite time ≥ 0")
                }
                _ => {}
            }
            if f.ticks == Some(0) {
                return fail(&format!("{key}.ticks"), "must be at least 1");
            }
            match (f.kind, f.delay_us) {
                (FaultKind::DelayController, None) => {
                    return fail(&format!("{key}.delay_us"), "delay-controller needs `delay_us`")
                }
                (FaultKind::DelayController, Some(d)) if !(d.is_finite() && d > 0.0) => {
                    return fail(&format!("{key}.delay_us"), "must be > 0")
                }
                (k, Some(_)) if k != FaultKind::DelayController => {
                    return fail(&format!("{key}.delay_us"), "only delay-controller takes `delay_us`")
                }
                _ => {}
            }
            match (f.kind, f.ms) {
                (FaultKind::StallPlant, None) => return fail(&format!("{key}.ms"), "stall-plant needs `ms`"),
                (FaultKind::StallPlant, Some(ms)) if !(ms.is_finite() && ms > 0.0 && ms <= 60_000.0) => {
                    return fail(&format!("{key}.ms"), "must be > 0 and at most 60000 (ms)")
                }
                (k, Some(_)) if k != FaultKind::StallPlant => {
                    return fail(&format!("{key}.ms"), "only stall-plant takes `ms`")
                }
                _ => {}
            }
        }

        let rt = &self.realtime;
        if let Some(d) = rt.deadline_us {
            positive("realtime.deadline_us", &[d], "the deadline")?;
            if d * 1e-6 > self.dt {
                return fail(
                    "realtime.deadline_us",
                    format!("the deadline ({d} µs) is longer than the tick ({} µs)", self.dt * 1e6),
                );
            }
        }
        if !(rt.spin_margin_us.is_finite() && rt.spin_margin_us >= 0.0) {
            return fail("realtime.spin_margin_us", "must be a finite number ≥ 0");
        }
        if let Some(p) = rt.fifo_priority {
            if !(1..=99).contains(&p) {
                return fail("realtime.fifo_priority", format!("SCHED_FIFO priorities are 1 to 99, got {p}"));
            }
        }
        positive("realtime.lockstep_timeout_ms", &[rt.lockstep_timeout_ms], "the lockstep timeout")?;
        if let Some(link) = &self.link {
            link.validate()?;
        }

        let n = self.tick_count();
        for (i, sw) in self.switches.iter().enumerate() {
            let key = format!("switch[{i}]");
            match (sw.t, sw.tick) {
                (Some(_), Some(_)) => return fail(&format!("{key}.t"), "give `t` or `tick`, not both"),
                (None, None) => return fail(&key, "a switch needs `t` (s) or `tick`"),
                (Some(t), None) if !(t.is_finite() && t >= 0.0) => {
                    return fail(&format!("{key}.t"), "must be a finite time ≥ 0")
                }
                _ => {}
            }
            let tick = self.switch_tick(sw);
            if tick >= n {
                return fail(&key, format!("tick {tick} is past the end of the run ({n} ticks)"));
            }
        }
        Ok(())
    }

    /// The checks that need the per-joint values resolved for the arm's `N`.
    fn validate_joints<const N: usize>(&self) -> Result<(), (String, String)> {
        let fail = |key: &str, reason: &str| Err((key.to_string(), reason.to_string()));
        let j = self.joints::<N>();
        if j.q_min.iter().zip(j.q_max.iter()).any(|(a, b)| a >= b) {
            return fail("limits.q_max", "each q_max must be greater than its q_min");
        }
        if j.q0.iter().zip(j.q_min.iter()).any(|(q, m)| q < m) || j.q0.iter().zip(j.q_max.iter()).any(|(q, m)| q > m) {
            return fail("plant.q0", "the initial state is outside the joint-angle limits");
        }
        if let crate::reference::ReferenceModel::Linear(r) = &j.reference {
            if !r.r.iter().all(|v| v.is_finite()) {
                return fail("reference.br1", "Br1 must be invertible to reach `target`");
            }
        }
        Ok(())
    }

    /// Reads the arm the plant model describes: a URDF plant's file (resolved relative to the
    /// scenario `file` and rewritten as an absolute path, so that a resolved scenario written
    /// elsewhere still finds it) and its joints.
    fn resolve_arm(&mut self, file: &Path) -> Result<(), (String, String)> {
        let base = file.parent().unwrap_or(Path::new("."));
        let absolute = |p: &Path| -> PathBuf {
            let joined = if p.is_absolute() { p.to_path_buf() } else { base.join(p) };
            std::fs::canonicalize(&joined).unwrap_or(joined)
        };
        if let Some(n) = &self.ch4.nominal_urdf {
            self.ch4.nominal_urdf = Some(absolute(n));
        }
        if self.plant.model != PlantModelKind::Urdf {
            self.arm = ArmInfo::two_link();
            return Ok(());
        }
        let Some(path) = &self.plant.urdf else {
            return Err((
                "plant.urdf".into(),
                "`model = \"urdf\"` needs `urdf = PATH` (relative to the scenario file)".into(),
            ));
        };
        let path = absolute(path);
        self.arm = ArmInfo::from_urdf(&path, &self.plant).map_err(|e| ("plant.urdf".to_string(), e))?;
        self.plant.urdf = Some(path);
        if let Some(n) = &self.ch4.nominal_urdf {
            let nominal = ArmInfo::from_urdf(n, &self.plant).map_err(|e| ("ch4.nominal_urdf".to_string(), e))?;
            if nominal.dof != self.arm.dof {
                return Err((
                    "ch4.nominal_urdf".into(),
                    format!(
                        "{} has {} moving joints, the plant's {} has {}",
                        nominal.describe(),
                        nominal.dof,
                        self.arm.describe(),
                        self.arm.dof
                    ),
                ));
            }
        }
        Ok(())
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

    /// The reference model of `[reference]` for the arm's `N` joints.
    pub fn reference_model<const N: usize>(&self) -> crate::reference::ReferenceModel<N> {
        self.joints::<N>().reference
    }

    /// The display name.
    pub fn display_name(&self) -> &str {
        self.name.as_deref().unwrap_or("scenario")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::parse(text, Path::new("s.toml"), &[])
    }

    #[test]
    fn an_empty_file_is_the_thesis_case() {
        let s = parse("").unwrap();
        assert_eq!(s.tick_count(), 800);
        assert_eq!(s.dt, 0.01);
        assert_eq!(s.law, LawId::Ch3);
        assert_eq!(s.law_variant(), LawVariant::APPENDIX);
    }

    #[test]
    fn scalars_and_arrays_both_fill_per_element_values() {
        let s = parse("[ch3]\neta = 30\nk_hat0 = [1, 2, 3, 4, 5, 6, 7]\n").unwrap();
        assert_eq!(s.ch3.eta.0, [30.0; 7]);
        assert_eq!(s.ch3.k_hat0.0[6], 7.0);
        let e = parse("[ch3]\nk_hat0 = [1, 2]\n").unwrap_err();
        assert_eq!(e.key(), "ch3.k_hat0");
    }

    #[test]
    fn errors_name_the_key_and_position() {
        let e = parse("dt = 0.01\n[ch3]\netaa = 3\n").unwrap_err();
        assert_eq!(e.key(), "ch3.etaa");
        let msg = e.to_string();
        assert!(msg.starts_with("s.toml:3:"), "{msg}");
        assert!(msg.contains("etaa"), "{msg}");

        let e = parse("dt = \"fast\"\n").unwrap_err();
        assert_eq!(e.key(), "dt");
        assert!(e.to_string().starts_with("s.toml:1:6"), "{e}");

        let e = parse("[ch3]\ndelta = -0.1\n").unwrap_err();
        assert_eq!(e.key(), "ch3.delta");
        assert!(e.to_string().starts_with("s.toml:2:9"), "{e}");
    }

    #[test]
    fn bad_values_are_refused() {
        for (text, key) in [
            ("dt = 0", "dt"),
            ("dt = -1", "dt"),
            ("[sliding]\np1 = 2", "sliding.p1"),
            ("[sliding]\np1 = 5\np2 = 3", "sliding.p1"),
            ("[sliding]\np2 = 4", "sliding.p2"),
            ("[ch3]\neta = 0", "ch3.eta"),
            ("[ch3]\neta = [1, 1, 1, -1, 1, 1, 1]", "ch3.eta[3]"),
            ("[ch4]\nkappa = -2", "ch4.kappa"),
            ("[ch4]\ndelta = -1", "ch4.delta"),
            ("law = \"ch5\"", "law"),
            ("[plant]\nmodel = \"scara\"", "plant.model"),
            ("[reference]\nr = [1, 1]", "reference.r"),
            ("ticks = 10\nduration = 1.0", "duration"),
            ("ticks = 10\n[[switch]]\ntick = 10\nlaw = \"ch4\"", "switch[0]"),
            ("[plant]\nsubsteps = 4", "plant.substeps"),
            ("[realtime]\noverrun = \"later\"", "realtime.overrun"),
            ("[realtime]\nsupervisor_priority = \"high\"", "realtime.supervisor_priority"),
            ("[[fault]]\nkind = \"stall-plant\"\nt = 1.0", "fault[0].ms"),
            ("[[fault]]\nkind = \"stall-plant\"\nt = 1.0\nms = -5", "fault[0].ms"),
            ("[[fault]]\nkind = \"drop-torque\"\nt = 1.0\nms = 5", "fault[0].ms"),
        ] {
            let e = parse(text).expect_err(text);
            assert_eq!(e.key(), key, "{text}: {e}");
        }
    }

    #[test]
    fn the_overrun_policy_and_supervisor_priority_are_keys() {
        let s = parse("").unwrap();
        assert_eq!(s.realtime.overrun, OverrunPolicy::Skip);
        assert_eq!(s.realtime.supervisor_priority, SupervisorPriority::Auto);
        // `auto`: idle unless a child spins.
        use tsm_core::WaitKind::{Hybrid, Sleep, Spin};
        use RunMode::{Lockstep, Realtime};
        let auto = SupervisorPriority::Auto;
        assert_eq!(auto.effective(Realtime, Hybrid, Hybrid), SupervisorPriority::Idle);
        assert_eq!(auto.effective(Realtime, Sleep, Hybrid), SupervisorPriority::Idle);
        assert_eq!(auto.effective(Realtime, Spin, Hybrid), SupervisorPriority::Normal);
        assert_eq!(auto.effective(Realtime, Hybrid, Spin), SupervisorPriority::Normal);
        assert_eq!(auto.effective(Lockstep, Hybrid, Hybrid), SupervisorPriority::Normal);
        assert_eq!(auto.effective(Lockstep, Sleep, Sleep), SupervisorPriority::Normal);
        for p in [SupervisorPriority::Idle, SupervisorPriority::Nice19, SupervisorPriority::Normal] {
            assert_eq!(p.effective(Realtime, Spin, Spin), p);
            assert_eq!(p.effective(Lockstep, Hybrid, Sleep), p);
        }
        let s = parse("[realtime]\nsupervisor_priority = \"auto\"\n").unwrap();
        assert_eq!(s.realtime.supervisor_priority, SupervisorPriority::Auto);
        let s = parse("[realtime]\noverrun = \"catch-up\"\nsupervisor_priority = \"nice19\"\n").unwrap();
        assert_eq!(s.realtime.overrun, OverrunPolicy::CatchUp);
        assert_eq!(s.realtime.supervisor_priority, SupervisorPriority::Nice19);
        let s = Scenario::parse(
            "",
            Path::new("s.toml"),
            &["realtime.overrun=catch-up".into(), "realtime.supervisor_priority=normal".into()],
        )
        .unwrap();
        assert_eq!(s.realtime.overrun, OverrunPolicy::CatchUp);
        assert_eq!(s.realtime.supervisor_priority, SupervisorPriority::Normal);
        // A bad value names the file, line and column, and the values allowed.
        let e = parse("dt = 0.001\n[realtime]\noverrun = \"later\"\n").unwrap_err();
        assert!(matches!(e, ScenarioError::Invalid { .. }), "{e:?}");
        let msg = e.to_string();
        assert!(msg.starts_with("s.toml:3:11: key `realtime.overrun`"), "{msg}");
        assert!(msg.contains("catch-up") && msg.contains("skip"), "{msg}");
        let e = Scenario::parse("", Path::new("s.toml"), &["realtime.overrun=later".into()]).unwrap_err();
        assert_eq!(e.key(), "realtime.overrun");
        let s = parse("[[fault]]\nkind = \"stall-plant\"\nt = 0.5\nms = 40\n").unwrap();
        assert_eq!((s.faults[0].kind, s.faults[0].ms), (FaultKind::StallPlant, Some(40.0)));
    }

    #[test]
    fn overrides_change_any_key() {
        let s = Scenario::parse(
            "[plant]\nq0 = [0.2, 2.0]\n",
            Path::new("s.toml"),
            &["plant.q0=[0.4, 1.8]".into(), "law=ch4".into(), "ch3.delta=0.06".into()],
        )
        .unwrap();
        assert_eq!(s.joints::<2>().q0, nalgebra::Vector2::new(0.4, 1.8));
        assert_eq!(s.law, LawId::Ch4);
        assert_eq!(s.ch3.delta, 0.06);
        let e = Scenario::parse("", Path::new("s.toml"), &["ch3.delta=-1".into()]).unwrap_err();
        assert_eq!(e.key(), "ch3.delta");
        // An overridden key has no line in the file: the message names the key, no position.
        assert!(e.to_string().starts_with("s.toml: key `ch3.delta`: "), "{e}");
        assert!(Scenario::parse("", Path::new("s.toml"), &["nokey".into()]).is_err());
    }
}
