//! What the thesis's plant (4.4), `M(q) q̈ + h(q, q̇) = u(t) + d(t)`, and §1.3 add to a real
//! arm, as scenario sections:
//!
//! - `[[disturbance]]` ([`DisturbanceSpec`]): the bounded disturbance `d(t)` of (4.4), per
//!   joint, added to the plant's torque;
//! - `[plant.friction]` ([`FrictionConfig`]): viscous and smooth Coulomb friction per joint;
//! - `[sensor]` ([`SensorConfig`]): what the controller sees of `q` and `q̇` (encoder
//!   quantisation, additive position noise, a filtered-difference velocity);
//! - `[[payload]]` ([`PayloadSpec`]): a mass picked up and released by the last link.
//!
//! Their validation is here too; [`Scenario::validate`](super::Scenario::validate) runs it.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::arm::ArmInfo;
pub use super::error::RobustnessReason;
use super::error::{KeyPath, Reason, ValidationError};
use super::joints::PerJoint;
pub use super::kinds::DisturbanceKind;
use super::kinds::PlantModelKind;

/// `[[disturbance]]`: one term of `d(t)` in (4.4). Several add.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DisturbanceSpec {
    /// `constant`, `sine`, `noise`, `impulse` or `ramp`.
    pub kind: DisturbanceKind,
    /// Start, s (tick `round(t/dt)`; default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(range(min = 0))]
    pub t: Option<f64>,
    /// End, s (tick `round(until/dt)`, exclusive; default: the run's end).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(range(min = 0))]
    pub until: Option<f64>,
    /// Per joint, N·m (N for a prismatic joint): the level, the sine's amplitude, the noise's
    /// RMS, the impulse's magnitude, the ramp's final value.
    pub amplitude: PerJoint,
    /// `sine`: the frequency, Hz.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub frequency_hz: Option<f64>,
    /// `sine`: the phase at `t`, rad (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phase: Option<f64>,
    /// `noise`: the −3 dB bandwidth of the first-order shaping filter, Hz.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub bandwidth_hz: Option<f64>,
    /// `noise`: the generator's seed (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// `impulse`: how long it lasts, s; `ramp`: how long it takes to rise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub duration: Option<f64>,
}

impl DisturbanceSpec {
    /// A `constant` disturbance of `amplitude` from `t` on.
    pub fn constant(t: f64, amplitude: PerJoint) -> Self {
        Self {
            kind: DisturbanceKind::Constant,
            t: Some(t),
            until: None,
            amplitude,
            frequency_hz: None,
            phase: None,
            bandwidth_hz: None,
            seed: None,
            duration: None,
        }
    }
}

/// `[plant.friction]`: per joint, `τ_f = viscous·q̇ + coulomb·tanh(q̇ / velocity_scale)`,
/// opposing the motion. The tanh makes the Coulomb term smooth, so that RK4 stays well-posed.
/// The thesis's laws do not model friction (§1.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct FrictionConfig {
    /// Viscous coefficient, N·m·s/rad, per joint.
    #[schemars(range(min = 0))]
    pub viscous: PerJoint,
    /// Coulomb level, N·m, per joint.
    #[schemars(range(min = 0))]
    pub coulomb: PerJoint,
    /// The tanh's velocity scale, rad/s: the Coulomb term is 76 % of its level at this speed.
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub velocity_scale: f64,
}

impl Default for FrictionConfig {
    fn default() -> Self {
        Self { viscous: PerJoint::Same(0.0), coulomb: PerJoint::Same(0.0), velocity_scale: 0.01 }
    }
}

named_enum! {
    /// How the controller's `q̇` is obtained.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, JsonSchema)]
    pub enum VelocityMeasurement {
        /// The true `q̇`.
        #[default]
        True => "true",
        /// A first-order filtered difference of the measured positions, cut-off `cutoff_hz`.
        Filtered => "filtered",
    }
}

/// `[sensor]`: what the controller sees. The measured position is
/// `qm = Δ·round((q + n)/Δ)`, `Δ = 2π / counts_per_rev`, `n ~ N(0, noise_rms²)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Encoder counts per revolution, per joint (absent: no quantisation).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schemars(range(min = 1))]
    pub counts_per_rev: Option<PerJoint>,
    /// RMS of the additive position noise, rad, per joint (absent or 0: none).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schemars(range(min = 0))]
    pub noise_rms: Option<PerJoint>,
    /// The noise generator's seed.
    pub seed: u64,
    /// `true` or `filtered`.
    pub velocity: VelocityMeasurement,
    /// `filtered`: the cut-off of the difference's first-order filter, Hz.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub cutoff_hz: Option<f64>,
}

/// `[[payload]]`: a rigid body held by the last link from `t` (picked up) to `until`
/// (released). The controller is not told.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PayloadSpec {
    /// Its mass, kg (≥ 0; 0 carries nothing).
    #[schemars(range(min = 0))]
    pub mass: f64,
    /// Its centre of mass in the last link's frame, m (default the frame's origin). Two-link
    /// plants: at the tip of link 2, where the model's point mass `m2` sits.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub xyz: Option<[f64; 3]>,
    /// Its rotational inertia about its centre of mass, in the last link's frame,
    /// `[ixx, ixy, ixz, iyy, iyz, izz]`, kg·m² (default 0: a point mass; URDF arms).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inertia: Option<[f64; 6]>,
    /// Picked up, s (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(range(min = 0))]
    pub t: Option<f64>,
    /// Released, s (default: never).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(range(min = 0))]
    pub until: Option<f64>,
}

type Checked = Result<(), ValidationError>;

fn fail(key: KeyPath, reason: RobustnessReason) -> Checked {
    Err(ValidationError::new(key, Reason::Robustness(Box::new(reason))))
}

fn not_finite(key: KeyPath) -> Checked {
    Err(ValidationError::new(key, Reason::NotFinite))
}

/// A finite time ≥ 0.
fn time(key: KeyPath, t: Option<f64>) -> Checked {
    match t {
        Some(t) if !(t.is_finite() && t >= 0.0) => Err(ValidationError::new(key, Reason::BadTime)),
        _ => Ok(()),
    }
}

/// `t` and `until` of an entry at `key`.
fn window(key: &KeyPath, t: Option<f64>, until: Option<f64>) -> Checked {
    time(key.clone().key("t"), t)?;
    time(key.clone().key("until"), until)?;
    let t0 = t.unwrap_or(0.0);
    match until {
        Some(u) if u <= t0 => fail(key.clone().key("until"), RobustnessReason::UntilBeforeStart { t: t0, until: u }),
        _ => Ok(()),
    }
}

/// A per-joint value of the arm's length, every entry finite.
fn per_joint(key: KeyPath, v: &PerJoint, arm: &ArmInfo) -> Checked {
    if let Err(shape) = v.check_len(arm.dof) {
        return Err(ValidationError::new(key, Reason::Shape { shape, arm: arm.source.clone() }));
    }
    let vals = v.written();
    match vals.iter().position(|x| !x.is_finite()) {
        Some(i) if matches!(v, PerJoint::Each(_)) => not_finite(key.index(i)),
        Some(_) => not_finite(key),
        None => Ok(()),
    }
}

/// Every entry ≥ 0 (after [`per_joint`]); `what` names them.
fn non_negative(key: KeyPath, v: &PerJoint, what: &'static str) -> Checked {
    match v.written().iter().position(|x| *x < 0.0) {
        Some(i) if matches!(v, PerJoint::Each(_)) => Err(ValidationError::new(key.index(i), Reason::Negative { what })),
        Some(_) => Err(ValidationError::new(key, Reason::Negative { what })),
        None => Ok(()),
    }
}

/// A finite value > 0.
fn positive(key: KeyPath, v: f64, what: &'static str) -> Checked {
    if !v.is_finite() {
        return not_finite(key);
    }
    if v <= 0.0 {
        return Err(ValidationError::new(key, Reason::NotPositive { what, got: v }));
    }
    Ok(())
}

impl DisturbanceSpec {
    /// `disturbance[i]` for `arm` at tick length `dt`.
    pub(super) fn validate(&self, i: usize, arm: &ArmInfo, dt: f64) -> Checked {
        let key = KeyPath::new("disturbance").index(i);
        window(&key, self.t, self.until)?;
        per_joint(key.clone().key("amplitude"), &self.amplitude, arm)?;
        let kind = self.kind;
        let needs = |k: &'static str, given: bool| -> Checked {
            if given {
                Ok(())
            } else {
                fail(key.clone(), RobustnessReason::Needs { kind, key: k })
            }
        };
        let refuse = |k: &'static str, given: bool| -> Checked {
            if given {
                fail(key.clone().key(k), RobustnessReason::NotTaken { kind, key: k })
            } else {
                Ok(())
            }
        };
        let (f, ph, bw, seed, dur) = (
            self.frequency_hz.is_some(),
            self.phase.is_some(),
            self.bandwidth_hz.is_some(),
            self.seed.is_some(),
            self.duration.is_some(),
        );
        match kind {
            DisturbanceKind::Constant => {
                for (k, g) in
                    [("frequency_hz", f), ("phase", ph), ("bandwidth_hz", bw), ("seed", seed), ("duration", dur)]
                {
                    refuse(k, g)?;
                }
            }
            DisturbanceKind::Sine => {
                needs("frequency_hz", f)?;
                for (k, g) in [("bandwidth_hz", bw), ("seed", seed), ("duration", dur)] {
                    refuse(k, g)?;
                }
                let fk = key.clone().key("frequency_hz");
                positive(fk, self.frequency_hz.unwrap_or(0.0), "a frequency")?;
                if self.phase.is_some_and(|p| !p.is_finite()) {
                    return not_finite(key.clone().key("phase"));
                }
            }
            DisturbanceKind::Noise => {
                needs("bandwidth_hz", bw)?;
                for (k, g) in [("frequency_hz", f), ("phase", ph), ("duration", dur)] {
                    refuse(k, g)?;
                }
                if let Some(j) = self.amplitude.written().iter().position(|a| *a < 0.0) {
                    let got = self.amplitude.written()[j];
                    let k = key.clone().key("amplitude");
                    let k = if matches!(self.amplitude, PerJoint::Each(_)) { k.index(j) } else { k };
                    return fail(k, RobustnessReason::NegativeRms { got });
                }
                let b = self.bandwidth_hz.unwrap_or(0.0);
                let bk = key.clone().key("bandwidth_hz");
                positive(bk.clone(), b, "a bandwidth")?;
                let nyquist = 0.5 / dt;
                if b >= nyquist {
                    return fail(bk, RobustnessReason::AboveNyquist { got: b, nyquist });
                }
            }
            DisturbanceKind::Impulse | DisturbanceKind::Ramp => {
                needs("duration", dur)?;
                for (k, g) in [("frequency_hz", f), ("phase", ph), ("bandwidth_hz", bw), ("seed", seed)] {
                    refuse(k, g)?;
                }
                positive(key.clone().key("duration"), self.duration.unwrap_or(0.0), "a duration")?;
            }
        }
        Ok(())
    }
}

impl FrictionConfig {
    /// `[plant.friction]` for `arm`.
    pub(super) fn validate(&self, arm: &ArmInfo) -> Checked {
        let key = |k: &'static str| KeyPath::new("plant").key("friction").key(k);
        per_joint(key("viscous"), &self.viscous, arm)?;
        non_negative(key("viscous"), &self.viscous, "viscous coefficients")?;
        per_joint(key("coulomb"), &self.coulomb, arm)?;
        non_negative(key("coulomb"), &self.coulomb, "Coulomb levels")?;
        positive(key("velocity_scale"), self.velocity_scale, "the velocity scale")
    }
}

impl SensorConfig {
    /// `[sensor]` for `arm`.
    pub(super) fn validate(&self, arm: &ArmInfo) -> Checked {
        let key = |k: &'static str| KeyPath::new("sensor").key(k);
        if let Some(c) = &self.counts_per_rev {
            per_joint(key("counts_per_rev"), c, arm)?;
            if let Some(j) = c.written().iter().position(|v| *v < 1.0 || v.fract() != 0.0) {
                let k =
                    if matches!(c, PerJoint::Each(_)) { key("counts_per_rev").index(j) } else { key("counts_per_rev") };
                return fail(k, RobustnessReason::Counts { got: c.written()[j] });
            }
        }
        if let Some(n) = &self.noise_rms {
            per_joint(key("noise_rms"), n, arm)?;
            if let Some(j) = n.written().iter().position(|v| *v < 0.0) {
                let k = if matches!(n, PerJoint::Each(_)) { key("noise_rms").index(j) } else { key("noise_rms") };
                return fail(k, RobustnessReason::NegativeRms { got: n.written()[j] });
            }
        }
        match (self.velocity, self.cutoff_hz) {
            (VelocityMeasurement::Filtered, Some(f)) => positive(key("cutoff_hz"), f, "a cut-off frequency"),
            (VelocityMeasurement::Filtered, None) => fail(key("velocity"), RobustnessReason::Cutoff),
            (VelocityMeasurement::True, Some(_)) => fail(key("cutoff_hz"), RobustnessReason::Cutoff),
            (VelocityMeasurement::True, None) => Ok(()),
        }
    }

    /// Whether the controller sees the true state (no quantisation, no noise, true velocity).
    pub fn is_neutral(&self) -> bool {
        self.counts_per_rev.is_none()
            && self.noise_rms.as_ref().is_none_or(|n| n.written().iter().all(|v| *v == 0.0))
            && self.velocity == VelocityMeasurement::True
    }
}

impl PayloadSpec {
    /// `payload[i]` on a plant of `model`.
    pub(super) fn validate(&self, i: usize, model: PlantModelKind) -> Checked {
        let key = KeyPath::new("payload").index(i);
        window(&key, self.t, self.until)?;
        if !self.mass.is_finite() {
            return not_finite(key.clone().key("mass"));
        }
        if self.mass < 0.0 {
            // 0 carries nothing (a sweep's first value).
            return Err(ValidationError::new(key.clone().key("mass"), Reason::Negative { what: "a payload's mass" }));
        }
        if let Some(p) = self.xyz {
            if let Some(j) = p.iter().position(|v| !v.is_finite()) {
                return not_finite(key.clone().key("xyz").index(j));
            }
        }
        if let Some(m) = self.inertia {
            if let Some(j) = m.iter().position(|v| !v.is_finite()) {
                return not_finite(key.clone().key("inertia").index(j));
            }
            if inertia_matrix(&m).cholesky().is_none() {
                return fail(key.clone().key("inertia"), RobustnessReason::NotPositiveDefinite);
            }
        }
        if model != PlantModelKind::Urdf {
            let off = self.xyz.is_some_and(|p| p != [0.0; 3]);
            if off || self.inertia.is_some() {
                let k = key.clone().key(if off { "xyz" } else { "inertia" });
                return fail(k, RobustnessReason::TwoLinkPayload { model });
            }
        }
        Ok(())
    }
}

/// The symmetric 3×3 matrix of `[ixx, ixy, ixz, iyy, iyz, izz]`.
pub fn inertia_matrix(i: &[f64; 6]) -> nalgebra::Matrix3<f64> {
    let [xx, xy, xz, yy, yz, zz] = *i;
    nalgebra::Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz)
}

/// The start tick `round(t/dt)` and the end tick `round(until/dt)` (exclusive; `u64::MAX`
/// without `until`) of an entry.
pub fn window_ticks(t: Option<f64>, until: Option<f64>, dt: f64) -> (u64, u64) {
    let start = (t.unwrap_or(0.0) / dt).round() as u64;
    let end = until.map_or(u64::MAX, |u| (u / dt).round() as u64);
    (start, end)
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use crate::scenario::Scenario;

    fn refused(text: &str) -> (String, String) {
        let e = Scenario::parse(text, Path::new("s.toml"), &[]).map(|_| ()).unwrap_err();
        (e.key(), e.to_string())
    }

    /// Each refusal names the file, the line and column of the value, the key and the reason.
    #[test]
    fn bad_values_are_refused_with_their_key_and_position() {
        for (text, key, at, why) in [
            (
                "[[disturbance]]\nkind = \"noise\"\namplitude = -1\nbandwidth_hz = 5\n",
                "disturbance[0].amplitude",
                "s.toml:3:13",
                "RMS must be ≥ 0",
            ),
            (
                "[[disturbance]]\nkind = \"noise\"\namplitude = 1\nbandwidth_hz = -5\n",
                "disturbance[0].bandwidth_hz",
                "s.toml:4:16",
                "bandwidth must be > 0",
            ),
            (
                "[[disturbance]]\nkind = \"noise\"\namplitude = 1\nbandwidth_hz = 60\n",
                "disturbance[0].bandwidth_hz",
                "s.toml:4:16",
                "Nyquist",
            ),
            (
                "[[disturbance]]\nkind = \"constant\"\nt = 2.0\nuntil = 1.0\namplitude = 1\n",
                "disturbance[0].until",
                "s.toml:4:9",
                "must be after `t`",
            ),
            (
                "[[disturbance]]\nkind = \"constant\"\namplitude = [1, 2, 3]\n",
                "disturbance[0].amplitude",
                "s.toml:3:13",
                "expected 2 values",
            ),
            ("[[disturbance]]\nkind = \"sine\"\namplitude = 1\n", "disturbance[0]", "s.toml:", "needs `frequency_hz`"),
            (
                "[[disturbance]]\nkind = \"constant\"\namplitude = 1\nseed = 3\n",
                "disturbance[0].seed",
                "s.toml:4:8",
                "does not take `seed`",
            ),
            ("[sensor]\ncounts_per_rev = 0\n", "sensor.counts_per_rev", "s.toml:2:18", "whole number ≥ 1"),
            ("[sensor]\ncounts_per_rev = [4096, 10.5]\n", "sensor.counts_per_rev[1]", "s.toml:2:", "10.5"),
            ("[sensor]\nnoise_rms = -0.1\n", "sensor.noise_rms", "s.toml:2:13", "RMS must be ≥ 0"),
            ("[sensor]\nvelocity = \"filtered\"\n", "sensor.velocity", "s.toml:2:12", "needs `cutoff_hz`"),
            ("[plant.friction]\nviscous = [-1, 0]\n", "plant.friction.viscous[0]", "s.toml:2:", "≥ 0"),
            ("[plant.friction]\nvelocity_scale = 0\n", "plant.friction.velocity_scale", "s.toml:2:18", "> 0"),
            ("[[payload]]\nmass = -1\n", "payload[0].mass", "s.toml:2:8", "≥ 0"),
            ("[[payload]]\nmass = 1\nxyz = [0.1, 0, 0]\n", "payload[0].xyz", "s.toml:3:7", "link 2's tip"),
            ("[[payload]]\nmass = 1\nt = 3\nuntil = 2\n", "payload[0].until", "s.toml:4:9", "must be after"),
        ] {
            let (k, msg) = refused(text);
            assert_eq!(k, key, "{text:?}: {msg}");
            assert!(msg.starts_with(at), "{text:?}: {msg}");
            assert!(msg.contains(&format!("key `{key}`")) && msg.contains(why), "{text:?}: {msg}");
        }
    }

    /// A payload inertia that is not positive definite is refused (on a URDF arm; a two-link
    /// arm refuses any inertia, tested above through `xyz`).
    #[test]
    fn a_payload_inertia_must_be_positive_definite() {
        let spec = super::PayloadSpec {
            mass: 1.0,
            xyz: None,
            inertia: Some([1.0, 2.0, 0.0, 1.0, 0.0, 1.0]),
            t: None,
            until: None,
        };
        let e = spec.validate(0, super::PlantModelKind::Urdf).unwrap_err();
        assert_eq!(e.key.to_string(), "payload[0].inertia");
        assert!(e.to_string().contains("positive definite"), "{e}");
        let ok = super::PayloadSpec { inertia: Some([1.0, 0.1, 0.0, 1.0, 0.0, 1.0]), ..spec };
        assert!(ok.validate(0, super::PlantModelKind::Urdf).is_ok());
    }
}
