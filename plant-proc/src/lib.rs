//! The plant side of tsm-rt: models of the arm that `plant-proc` emulates.
//!
//! A [`PlantModel`] advances the arm's [`JointState`] by one tick under a torque held over the
//! tick. Two models are provided (see the README for why two):
//!
//! * [`ThesisAppendixPlant`]: exactly the thesis code's plant (appendices B and C): one
//!   semi-implicit Euler step per tick, `q̈ = M\f + M\g + M\u` as three solves, the code's `f`
//!   and `g` (reference notes 1–4). `scenarios/thesis/` use it to reproduce the figures.
//! * [`Planar2LinkPlant`]: the physically standard arm
//!   `q̈ = M(q)⁻¹ (u − C(q, q̇) q̇ − G(q))`, classic RK4 with a configurable number of substeps.
//!
//! ```
//! use nalgebra::Vector2;
//! use plant_proc::{Plant, PlantModel};
//! use shared_types::scenario::Scenario;
//!
//! let scenario = Scenario::default();
//! let mut plant = Plant::from_scenario(&scenario);
//! let x0 = plant.initial_state();
//! let x1 = plant.step(&x0, &Vector2::zeros());
//! assert!(x1.q != x0.q); // gravity acts
//! ```

#![warn(missing_docs)]

pub mod process;

use nalgebra::{SVector, Vector2};
use shared_types::arm::{ArmDynamics, Planar2LinkArm, ThesisAppendixArm, TwoLinkParams};
use shared_types::numerics::solve_spd;
use shared_types::scenario::{PlantModelKind, Scenario};

pub use shared_types::arm::JointState;

/// An arm model advanced one tick at a time. `step` allocates nothing.
pub trait PlantModel<const N: usize> {
    /// The state one tick after `x` with the torque `u` held over the tick.
    fn step(&mut self, x: &JointState<N>, u: &SVector<f64, N>) -> JointState<N>;
    /// The tick length, s.
    fn dt(&self) -> f64;
}

/// The thesis code's plant: semi-implicit Euler, `q̈ = M\f + M\g + M\u` (appendices B, C).
#[derive(Debug, Clone)]
pub struct ThesisAppendixPlant {
    arm: ThesisAppendixArm,
    dt: f64,
}

impl ThesisAppendixPlant {
    /// The plant with parameters `params` and tick `dt`.
    pub fn new(params: TwoLinkParams, dt: f64) -> Self {
        Self { arm: ThesisAppendixArm::plant(params), dt }
    }
}

impl PlantModel<2> for ThesisAppendixPlant {
    /// `q̇ ← q̇ + h (M\f + M\g + M\u)`, then `q ← q + h q̇` with the new `q̇` (reference note 1).
    fn step(&mut self, x: &JointState<2>, u: &Vector2<f64>) -> JointState<2> {
        let m = self.arm.params.mass_matrix(x.q[1]);
        let f = self.arm.coriolis(&x.q, &x.qd);
        let g = self.arm.gravity(&x.q);
        let nan = Vector2::repeat(f64::NAN);
        let mf = solve_spd(&m, &f).unwrap_or(nan);
        let mg = solve_spd(&m, &g).unwrap_or(nan);
        let mu = solve_spd(&m, u).unwrap_or(nan);
        let qd = x.qd + (mf + mg + mu) * self.dt;
        let q = x.q + qd * self.dt;
        JointState { q, qd }
    }

    fn dt(&self) -> f64 {
        self.dt
    }
}

/// The standard planar two-link arm integrated by classic RK4, `substeps` per tick.
#[derive(Debug, Clone)]
pub struct Planar2LinkPlant {
    arm: Planar2LinkArm,
    dt: f64,
    substeps: u32,
}

impl Planar2LinkPlant {
    /// The plant with parameters `params`, tick `dt` and `substeps` RK4 steps per tick.
    pub fn new(params: TwoLinkParams, dt: f64, substeps: u32) -> Self {
        Self { arm: Planar2LinkArm { params }, dt, substeps: substeps.max(1) }
    }

    /// The arm's dynamic terms (for its energy, say).
    pub fn arm(&self) -> &Planar2LinkArm {
        &self.arm
    }
}

impl PlantModel<2> for Planar2LinkPlant {
    fn step(&mut self, x: &JointState<2>, u: &Vector2<f64>) -> JointState<2> {
        let h = self.dt / f64::from(self.substeps);
        let acc = |q: &Vector2<f64>, qd: &Vector2<f64>| self.arm.acceleration(q, qd, u);
        let (mut q, mut qd) = (x.q, x.qd);
        for _ in 0..self.substeps {
            let k1q = qd;
            let k1v = acc(&q, &qd);
            let k2q = qd + k1v * (0.5 * h);
            let k2v = acc(&(q + k1q * (0.5 * h)), &k2q);
            let k3q = qd + k2v * (0.5 * h);
            let k3v = acc(&(q + k2q * (0.5 * h)), &k3q);
            let k4q = qd + k3v * h;
            let k4v = acc(&(q + k3q * h), &k4q);
            q += (k1q + k2q * 2.0 + k3q * 2.0 + k4q) * (h / 6.0);
            qd += (k1v + k2v * 2.0 + k3v * 2.0 + k4v) * (h / 6.0);
        }
        JointState { q, qd }
    }

    fn dt(&self) -> f64 {
        self.dt
    }
}

/// The two models, as an enum so that stepping needs no allocation or dynamic dispatch.
#[derive(Debug, Clone)]
pub enum PlantKind {
    /// `thesis-appendix`.
    ThesisAppendix(ThesisAppendixPlant),
    /// `planar-2link`.
    Planar2Link(Planar2LinkPlant),
}

/// The plant a scenario names, with its initial state.
#[derive(Debug, Clone)]
pub struct Plant {
    /// The model.
    pub model: PlantKind,
    x0: JointState<2>,
}

impl Plant {
    /// The plant of `scenario` (`[plant]`, `dt`).
    pub fn from_scenario(scenario: &Scenario) -> Self {
        let p = &scenario.plant;
        let model = match p.model {
            PlantModelKind::ThesisAppendix => {
                PlantKind::ThesisAppendix(ThesisAppendixPlant::new(p.params(), scenario.dt))
            }
            PlantModelKind::Planar2Link => {
                PlantKind::Planar2Link(Planar2LinkPlant::new(p.params(), scenario.dt, p.substeps))
            }
        };
        Self { model, x0: JointState { q: Vector2::from(p.q0), qd: Vector2::from(p.qd0) } }
    }

    /// `q(0)`, `q̇(0)` of the scenario.
    pub fn initial_state(&self) -> JointState<2> {
        self.x0
    }
}

impl PlantModel<2> for Plant {
    #[inline]
    fn step(&mut self, x: &JointState<2>, u: &Vector2<f64>) -> JointState<2> {
        match &mut self.model {
            PlantKind::ThesisAppendix(p) => p.step(x, u),
            PlantKind::Planar2Link(p) => p.step(x, u),
        }
    }

    fn dt(&self) -> f64 {
        match &self.model {
            PlantKind::ThesisAppendix(p) => p.dt(),
            PlantKind::Planar2Link(p) => p.dt(),
        }
    }
}
