//! The checks a scenario's values need beyond their types. Each section checks itself into a
//! [`ValidationError`] (the key and a [`Reason`]); [`Scenario::validate`] runs the sections in a
//! fixed order and reports the first refusal.

use super::arm::ArmInfo;
use super::error::{KeyPath, Reason, ScheduledEntry, ValidationError};
use super::joints::{Gravity, JointMatrix, PerJoint, ShapeError};
use super::limits::{MAX_LINK_US, MAX_STALL_MS, MAX_TICKS};
use super::link::{JitterKind, LinkConfig};
use super::schema::{
    Ch3Config, Ch4Config, FaultKind, FaultSpec, LimitsConfig, PlantConfig, PlantModelKind, RealtimeConfig,
    ReferenceConfig, ReferenceKind, SafetyConfig, Scenario, ScheduledSwitch, SlidingConfig, MAX_LAW_SWITCHES,
};
use crate::reference::ReferenceModel;

/// A section's verdict.
type Checked = Result<(), ValidationError>;

fn fail(key: KeyPath, reason: Reason) -> Checked {
    Err(ValidationError::new(key, reason))
}

/// A scalar given for every element: errors name the key without an index.
fn uniform(vals: &[f64]) -> bool {
    vals.iter().all(|v| v.to_bits() == vals[0].to_bits())
}

/// Every value finite.
fn finite(key: KeyPath, vals: &[f64]) -> Checked {
    match vals.iter().position(|v| !v.is_finite()) {
        Some(i) if !uniform(vals) => fail(key.index(i), Reason::NotFinite),
        Some(_) => fail(key, Reason::NotFinite),
        None => Ok(()),
    }
}

/// Every value finite and > 0; `what` names the values in the reason.
fn positive(key: KeyPath, vals: &[f64], what: &'static str) -> Checked {
    finite(key.clone(), vals)?;
    match vals.iter().position(|v| *v <= 0.0) {
        Some(i) if !uniform(vals) => fail(key.index(i), Reason::NotPositive { what, got: vals[i] }),
        Some(i) => fail(key, Reason::NotPositive { what, got: vals[i] }),
        None => Ok(()),
    }
}

/// A shape that fits the arm.
fn fits(key: &KeyPath, shape: Result<(), ShapeError>, arm: &ArmInfo) -> Checked {
    shape.or_else(|shape| fail(key.clone(), Reason::Shape { shape, arm: arm.source.clone() }))
}

/// A per-joint value of the arm's length, every entry finite.
fn per_joint(key: KeyPath, v: &PerJoint, arm: &ArmInfo) -> Checked {
    fits(&key, v.check_len(arm.dof), arm)?;
    finite(key, v.written())
}

/// A square matrix of the arm's size, every entry finite.
fn square(key: KeyPath, m: &JointMatrix, arm: &ArmInfo) -> Checked {
    fits(&key, m.check_shape(arm.dof), arm)?;
    finite(key, &m.written())
}

/// A boundary layer `δ`: finite and ≥ 0.
fn boundary_layer(key: KeyPath, delta: f64) -> Checked {
    finite(key.clone(), &[delta])?;
    if delta < 0.0 {
        return fail(key, Reason::NegativeBoundaryLayer { got: delta });
    }
    Ok(())
}

/// The time of a scheduled `entry` (`key`): `t` (s, finite, ≥ 0) or `tick`, not both.
fn scheduled_time(key: &KeyPath, entry: ScheduledEntry, t: Option<f64>, tick: Option<u64>) -> Checked {
    match (t, tick) {
        (Some(_), Some(_)) => fail(key.clone().key("t"), Reason::NotBoth { given: "t", other: "tick" }),
        (None, None) => fail(key.clone(), Reason::NoTime { entry }),
        (Some(t), None) if !(t.is_finite() && t >= 0.0) => fail(key.clone().key("t"), Reason::BadTime),
        _ => Ok(()),
    }
}

impl Scenario {
    /// Checks the values that the types alone do not, in this order: the run's length,
    /// `[plant]`, `[reference]`, `[sliding]`, `[ch3]`, `[ch4]`, `[limits]`,
    /// `realtime.damping`, the values resolved for the arm's joint count, `[safety]`,
    /// `[[fault]]`, `[realtime]`, `[link]`, `[plant.friction]`, `[[disturbance]]`, `[sensor]`,
    /// `[[payload]]`, `[[switch]]`. The first refusal is the error.
    pub fn validate(&self) -> Result<(), ValidationError> {
        let arm = &self.arm;
        self.validate_length()?;
        self.plant.validate(arm, &self.ch4)?;
        self.reference.validate(arm, self.reference_kind())?;
        self.sliding.validate(arm)?;
        self.ch3.validate()?;
        self.ch4.validate(arm, self.plant.model)?;
        self.limits.validate(arm)?;
        self.realtime.validate_per_joint(arm)?;
        let dof = arm.dof;
        tsm_core::with_dof!(dof, N => self.validate_resolved::<N>()?,
            else return fail(KeyPath::new("plant"), Reason::Dof { arm: arm.source.clone(), dof }));
        self.safety.validate()?;
        for (i, f) in self.faults.iter().enumerate() {
            f.validate(i)?;
        }
        self.realtime.validate(self.dt)?;
        if let Some(link) = &self.link {
            link.validate()?;
        }
        self.validate_robustness()?;
        self.validate_switches()
    }

    /// `dt`, and `ticks` or `duration`.
    fn validate_length(&self) -> Checked {
        positive(KeyPath::new("dt"), &[self.dt], "the tick length dt")?;
        if let Some(d) = self.duration {
            positive(KeyPath::new("duration"), &[d], "the duration")?;
            if self.ticks.is_some() {
                return fail(KeyPath::new("duration"), Reason::NotBoth { given: "ticks", other: "duration" });
            }
        }
        if self.ticks == Some(0) {
            return fail(KeyPath::new("ticks"), Reason::Zero);
        }
        if self.tick_count() > MAX_TICKS {
            let key = if self.ticks.is_some() { "ticks" } else { "duration" };
            return fail(KeyPath::new(key), Reason::TooManyTicks);
        }
        Ok(())
    }

    /// The checks that need the per-joint values resolved for the arm's `N`.
    fn validate_resolved<const N: usize>(&self) -> Checked {
        let j = self.joints::<N>();
        if j.q_min.iter().zip(j.q_max.iter()).any(|(a, b)| a >= b) {
            return fail(KeyPath::new("limits").key("q_max"), Reason::EmptyJointRange);
        }
        if j.q0.iter().zip(j.q_min.iter()).any(|(q, m)| q < m) || j.q0.iter().zip(j.q_max.iter()).any(|(q, m)| q > m) {
            return fail(KeyPath::new("plant").key("q0"), Reason::InitialStateOutside);
        }
        if let ReferenceModel::Linear(r) = &j.reference {
            if !r.r.iter().all(|v| v.is_finite()) {
                return fail(KeyPath::new("reference").key("br1"), Reason::SingularBr1);
            }
        }
        Ok(())
    }

    /// `[plant.friction]`, `[[disturbance]]`, `[sensor]` and `[[payload]]`.
    fn validate_robustness(&self) -> Checked {
        if let Some(f) = &self.plant.friction {
            f.validate(&self.arm)?;
        }
        for (i, d) in self.disturbances.iter().enumerate() {
            d.validate(i, &self.arm, self.dt)?;
        }
        if let Some(s) = &self.sensor {
            s.validate(&self.arm)?;
        }
        for (i, p) in self.payloads.iter().enumerate() {
            p.validate(i, self.plant.model)?;
        }
        Ok(())
    }

    /// `[[switch]]`: at most [`MAX_LAW_SWITCHES`], each at a time inside the run.
    fn validate_switches(&self) -> Checked {
        if self.switches.len() > MAX_LAW_SWITCHES {
            return fail(
                KeyPath::new("switch"),
                Reason::TooManySwitches { count: self.switches.len(), max: MAX_LAW_SWITCHES },
            );
        }
        let ticks = self.tick_count();
        for (i, sw) in self.switches.iter().enumerate() {
            sw.validate(i)?;
            let tick = self.switch_tick(sw);
            if tick >= ticks {
                return fail(KeyPath::new("switch").index(i), Reason::PastEnd { tick, ticks });
            }
        }
        Ok(())
    }
}

impl PlantConfig {
    /// `[plant]` for `arm`, with the keys that only a URDF plant takes, `[ch4]`'s nominal-model
    /// ones among them.
    fn validate(&self, arm: &ArmInfo, ch4: &Ch4Config) -> Checked {
        let key = |k: &'static str| KeyPath::new("plant").key(k);
        if self.is_two_link() {
            positive(key("masses"), &self.masses, "a mass")?;
            positive(key("lengths"), &self.lengths, "a length")?;
            finite(key("inertias"), &self.inertias)?;
            if self.inertias.iter().any(|j| *j < 0.0) {
                return fail(key("inertias"), Reason::Negative { what: "inertias" });
            }
            if let Gravity::Vector(_) = self.gravity {
                return fail(key("gravity"), Reason::GravityVector);
            }
            for (k, given) in [
                (key("urdf"), self.urdf.is_some()),
                (key("armature"), self.armature.is_some()),
                (key("lock"), !self.lock.is_empty()),
                (KeyPath::new("ch4").key("nominal_mass_scale"), ch4.nominal_mass_scale.is_some()),
                (KeyPath::new("ch4").key("nominal_urdf"), ch4.nominal_urdf.is_some()),
            ] {
                if given {
                    return fail(k, Reason::UrdfOnly { model: self.model });
                }
            }
        } else if let Some(a) = &self.armature {
            per_joint(key("armature"), a, arm)?;
            if a.written().iter().any(|j| *j < 0.0) {
                return fail(key("armature"), Reason::Negative { what: "armature (rotor inertia)" });
            }
        }
        finite(key("gravity"), &self.gravity.written())?;
        if let Some(q0) = &self.q0 {
            per_joint(key("q0"), q0, arm)?;
        }
        if let Some(qd0) = &self.qd0 {
            per_joint(key("qd0"), qd0, arm)?;
        }
        if self.substeps == 0 {
            return fail(key("substeps"), Reason::Zero);
        }
        if self.model == PlantModelKind::ThesisAppendix && self.substeps != 1 {
            return fail(key("substeps"), Reason::EulerSubsteps);
        }
        Ok(())
    }
}

impl ReferenceConfig {
    /// `[reference]` for `arm`, with the reference `kind` in force.
    fn validate(&self, arm: &ArmInfo, kind: ReferenceKind) -> Checked {
        let key = |k: &'static str| KeyPath::new("reference").key(k);
        square(key("ar1"), &self.ar1, arm)?;
        square(key("ar2"), &self.ar2, arm)?;
        square(key("br1"), &self.br1, arm)?;
        if self.r.is_some() && self.target.is_some() {
            return fail(key("target"), Reason::NotBoth { given: "r", other: "target" });
        }
        for (k, v) in [("r", &self.r), ("target", &self.target), ("qr0", &self.qr0)] {
            if let Some(v) = v {
                per_joint(key(k), v, arm)?;
            }
        }
        per_joint(key("qdr0"), &self.qdr0, arm)?;
        if kind == ReferenceKind::Thesis {
            if arm.dof != 2 {
                return fail(key("kind"), Reason::ThesisJoints { arm: arm.source.clone(), dof: arm.dof });
            }
            let is = |m: &JointMatrix, a: f64| m.to_matrix::<2>() == nalgebra::Matrix2::from_diagonal_element(a);
            let vec_is = |v: &Option<PerJoint>, x: [f64; 2]| v.as_ref().is_none_or(|v| v.to_vec(2) == x);
            for (k, same) in [
                ("ar1", is(&self.ar1, -4.0)),
                ("ar2", is(&self.ar2, -5.0)),
                ("br1", is(&self.br1, 1.0)),
                ("r", vec_is(&self.r, [5.0, 5.0])),
                ("target", self.target.is_none()),
                ("qr0", vec_is(&self.qr0, [0.2, 2.0])),
                ("qdr0", self.qdr0.to_vec(2) == [0.0, 0.0]),
            ] {
                if !same {
                    return fail(key(k), Reason::ThesisValues);
                }
            }
        }
        Ok(())
    }
}

impl SlidingConfig {
    /// `[sliding]` for `arm`.
    fn validate(&self, arm: &ArmInfo) -> Checked {
        let key = |k: &'static str| KeyPath::new("sliding").key(k);
        for (k, v) in [("p1", self.p1), ("p2", self.p2)] {
            if v % 2 == 0 {
                return fail(key(k), Reason::EvenPower { got: v });
            }
        }
        if self.p1 >= self.p2 {
            return fail(key("p1"), Reason::PowerOrder { p1: self.p1, p2: self.p2 });
        }
        square(key("c1"), &self.c1, arm)?;
        square(key("c2"), &self.c2, arm)
    }
}

impl Ch3Config {
    /// `[ch3]`.
    fn validate(&self) -> Checked {
        let key = |k: &'static str| KeyPath::new("ch3").key(k);
        finite(key("k_hat0"), &self.k_hat0.0)?;
        positive(key("eta"), &self.eta.0, "an adaptive constant η")?;
        boundary_layer(key("delta"), self.delta)
    }
}

impl Ch4Config {
    /// `[ch4]` for `arm` and the plant's `model`.
    fn validate(&self, arm: &ArmInfo, model: PlantModelKind) -> Checked {
        let key = |k: &'static str| KeyPath::new("ch4").key(k);
        finite(key("b_hat0"), &self.b_hat0.0)?;
        positive(key("kappa"), &self.kappa.0, "an adaptive constant κ")?;
        boundary_layer(key("delta"), self.delta)?;
        positive(key("nominal_masses"), &self.nominal_masses, "a nominal mass")?;
        if let Some(scale) = self.nominal_mass_scale {
            positive(key("nominal_mass_scale"), &[scale], "the nominal mass scale")?;
            if self.nominal_urdf.is_some() {
                return fail(
                    key("nominal_urdf"),
                    Reason::NotBoth { given: "nominal_mass_scale", other: "nominal_urdf" },
                );
            }
        }
        match (self.nominal_model, model) {
            (Some(PlantModelKind::Urdf), m) if m != PlantModelKind::Urdf => {
                return fail(key("nominal_model"), Reason::UrdfNominalModel)
            }
            (Some(m), PlantModelKind::Urdf) if m != PlantModelKind::Urdf => {
                return fail(key("nominal_model"), Reason::TwoLinkNominalModel)
            }
            _ => {}
        }
        fits(&key("k_gain"), self.k_gain.check_shape(arm.dof), arm)?;
        finite(key("k_gain"), &self.k_gain.written())
    }
}

impl LimitsConfig {
    /// `[limits]` for `arm` (the values against one another: [`Scenario::validate`]).
    fn validate(&self, arm: &ArmInfo) -> Checked {
        let key = |k: &'static str| KeyPath::new("limits").key(k);
        for (k, v) in
            [("torque_max", &self.torque_max), ("qd_max", &self.qd_max), ("q_min", &self.q_min), ("q_max", &self.q_max)]
        {
            if let Some(v) = v {
                per_joint(key(k), v, arm)?;
            }
        }
        if let Some(t) = &self.torque_max {
            positive(key("torque_max"), t.written(), "a torque limit")?;
        }
        if let Some(t) = &self.qd_max {
            positive(key("qd_max"), t.written(), "a velocity limit")?;
        }
        Ok(())
    }
}

impl SafetyConfig {
    /// `[safety]`.
    fn validate(&self) -> Checked {
        let key = |k: &'static str| KeyPath::new("safety").key(k);
        positive(key("heartbeat_timeout_ms"), &[self.heartbeat_timeout_ms], "the heartbeat timeout")?;
        positive(key("safe_stop_s"), &[self.safe_stop_s], "the safe-stop time")
    }
}

impl FaultSpec {
    /// `[[fault]]` number `index`.
    fn validate(&self, index: usize) -> Checked {
        let entry = KeyPath::new("fault").index(index);
        let key = |k: &'static str| entry.clone().key(k);
        scheduled_time(&entry, ScheduledEntry::Fault, self.t, self.tick)?;
        if self.ticks == Some(0) {
            return fail(key("ticks"), Reason::Zero);
        }
        use FaultKind::{DelayController, StallPlant};
        match (self.kind, self.delay_us) {
            (DelayController, None) => {
                return fail(key("delay_us"), Reason::FaultNeeds { kind: DelayController, key: "delay_us" })
            }
            (DelayController, Some(d)) if !(d.is_finite() && d > 0.0) => {
                return fail(key("delay_us"), Reason::BadDelay)
            }
            (k, Some(_)) if k != DelayController => {
                return fail(key("delay_us"), Reason::FaultOnly { kind: DelayController, key: "delay_us" })
            }
            _ => {}
        }
        match (self.kind, self.ms) {
            (StallPlant, None) => fail(key("ms"), Reason::FaultNeeds { kind: StallPlant, key: "ms" }),
            (StallPlant, Some(ms)) if !(ms.is_finite() && ms > 0.0 && ms <= MAX_STALL_MS) => {
                fail(key("ms"), Reason::BadStall)
            }
            (k, Some(_)) if k != StallPlant => fail(key("ms"), Reason::FaultOnly { kind: StallPlant, key: "ms" }),
            _ => Ok(()),
        }
    }
}

impl RealtimeConfig {
    /// `realtime.damping` for `arm`.
    fn validate_per_joint(&self, arm: &ArmInfo) -> Checked {
        per_joint(KeyPath::new("realtime").key("damping"), &self.damping, arm)
    }

    /// The rest of `[realtime]`, for ticks of `dt` s.
    fn validate(&self, dt: f64) -> Checked {
        let key = |k: &'static str| KeyPath::new("realtime").key(k);
        if let Some(d) = self.deadline_us {
            positive(key("deadline_us"), &[d], "the deadline")?;
            if d * 1e-6 > dt {
                return fail(key("deadline_us"), Reason::DeadlinePastTick { deadline_us: d, tick_us: dt * 1e6 });
            }
        }
        if !(self.spin_margin_us.is_finite() && self.spin_margin_us >= 0.0) {
            return fail(key("spin_margin_us"), Reason::NotFiniteOrNegative);
        }
        if let Some(p) = self.fifo_priority {
            if !(1..=99).contains(&p) {
                return fail(key("fifo_priority"), Reason::FifoPriority { got: p });
            }
        }
        positive(key("lockstep_timeout_ms"), &[self.lockstep_timeout_ms], "the lockstep timeout")
    }
}

impl LinkConfig {
    /// `[link]`: delays and scales finite, ≥ 0 and at most 60 s, a distribution for a
    /// jitter, a loss probability.
    pub fn validate(&self) -> Result<(), ValidationError> {
        let key = |k: &'static str| KeyPath::new("link").key(k);
        if !(self.delay_us.is_finite() && self.delay_us >= 0.0) {
            return fail(key("delay_us"), Reason::BadLinkDelay { got: self.delay_us });
        }
        if self.delay_us > MAX_LINK_US {
            return fail(key("delay_us"), Reason::OverMinute { got: self.delay_us });
        }
        if !(self.jitter_us.is_finite() && self.jitter_us >= 0.0) {
            return fail(key("jitter_us"), Reason::BadJitterScale { got: self.jitter_us });
        }
        if self.jitter_us > MAX_LINK_US {
            return fail(key("jitter_us"), Reason::OverMinute { got: self.jitter_us });
        }
        if self.jitter_us > 0.0 && self.jitter == JitterKind::None {
            return fail(key("jitter"), Reason::NoJitterDistribution);
        }
        if !(self.loss.is_finite() && (0.0..=1.0).contains(&self.loss)) {
            return fail(key("loss"), Reason::NotProbability { got: self.loss });
        }
        Ok(())
    }
}

impl ScheduledSwitch {
    /// `[[switch]]` number `index` on its own (its tick against the run:
    /// [`Scenario::validate`]).
    fn validate(&self, index: usize) -> Checked {
        scheduled_time(&KeyPath::new("switch").index(index), ScheduledEntry::Switch, self.t, self.tick)
    }
}
