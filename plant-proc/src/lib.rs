//! The plant side of tsm-rt: models of the arm that `plant-proc` emulates.
//!
//! A [`PlantModel`] advances the arm's [`JointState`] by one tick under a torque held over the
//! tick. Three models are provided, picked by `[plant] model`:
//!
//! * [`ThesisAppendixPlant`]: exactly the thesis code's plant (appendices B and C): one
//!   semi-implicit Euler step per tick, `q̈ = M\f + M\g + M\u` as three solves, the code's `f`
//!   and `g` (reference notes 1–4). `scenarios/thesis/` use it to reproduce the figures.
//! * [`Planar2LinkPlant`]: the physically standard arm
//!   `q̈ = M(q)⁻¹ (u − C(q, q̇) q̇ − G(q))`, classic RK4 with a configurable number of substeps.
//! * [`UrdfPlant`]: any serial arm from a URDF, rigid-body dynamics (ABA), classic RK4.
//!
//! [`PlantNode`] holds the plant's per-tick logic (torque gate, fallback, safe stop, envelope,
//! the emulated link, the injected process faults as [`TickAction`]s) that `plant-proc` and
//! `supervisor simulate` both drive.
//!
//! ```
//! use nalgebra::Vector2;
//! use plant_proc::{Plant, PlantModel};
//! use tsm_model::scenario::Scenario;
//!
//! let scenario = Scenario::default();
//! let mut plant = Plant::<2>::from_scenario(&scenario);
//! let x0 = plant.initial_state();
//! let x1 = plant.step(&x0, &Vector2::zeros());
//! assert!(x1.q != x0.q); // gravity acts
//! ```

#![warn(missing_docs)]

pub use tsm_model::link;
pub mod node;
pub mod process;
pub mod schedule;

#[cfg(test)]
mod robustness_tests;

use nalgebra::{SVector, Vector2};
use tsm_model::arm::{ArmDynamics, Planar2LinkArm, ThesisAppendixArm, TwoLinkParams};
use tsm_model::dynamics::spatial::RigidInertia;
use tsm_model::dynamics::UrdfError;
use tsm_model::numerics::solve_spd;
use tsm_model::robustness::Friction;
use tsm_model::scenario::{PlantModelKind, Scenario};
use tsm_model::urdf_arm::{rigid_arm_for, RigidArm};

pub use node::{LoopFault, PlantNode, TickAction};
pub use schedule::Schedule;

pub use tsm_model::arm::JointState;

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
    /// With a disturbance or friction, `u` is the sum `u + d − τ_f(q̇)` the caller formed: the
    /// code's `Mmatrix\control_input` term takes it in place of `u`.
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

/// One classic RK4 step of `arm` over `dt`, in `substeps` equal pieces, with the torque `u`
/// held over the step. Allocates nothing.
#[inline]
pub fn rk4<const N: usize, A: ArmDynamics<N>>(
    arm: &A,
    x: &JointState<N>,
    u: &SVector<f64, N>,
    dt: f64,
    substeps: u32,
) -> JointState<N> {
    rk4_with(arm, x, u, None, dt, substeps)
}

/// [`rk4`] with `friction`'s torque `τ_f(q̇)` taken from `u` at every stage (none: exactly
/// [`rk4`]). Allocates nothing.
#[inline]
pub fn rk4_with<const N: usize, A: ArmDynamics<N>>(
    arm: &A,
    x: &JointState<N>,
    u: &SVector<f64, N>,
    friction: Option<&Friction<N>>,
    dt: f64,
    substeps: u32,
) -> JointState<N> {
    let h = dt / f64::from(substeps);
    let acc = |q: &SVector<f64, N>, qd: &SVector<f64, N>| match friction {
        None => arm.acceleration(q, qd, u),
        Some(f) => arm.acceleration(q, qd, &(u - f.torque(qd))),
    };
    let (mut q, mut qd) = (x.q, x.qd);
    for _ in 0..substeps {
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
        rk4(&self.arm, x, u, self.dt, self.substeps)
    }

    fn dt(&self) -> f64 {
        self.dt
    }
}

/// A URDF arm (rigid-body dynamics, forward dynamics by ABA) integrated by classic RK4,
/// `substeps` per tick.
#[derive(Debug, Clone)]
pub struct UrdfPlant<const N: usize> {
    arm: RigidArm<N>,
    dt: f64,
    substeps: u32,
}

impl<const N: usize> UrdfPlant<N> {
    /// The plant of `arm` with tick `dt` and `substeps` RK4 steps per tick.
    pub fn new(arm: RigidArm<N>, dt: f64, substeps: u32) -> Self {
        Self { arm, dt, substeps: substeps.max(1) }
    }

    /// The arm's dynamics.
    pub fn arm(&self) -> &RigidArm<N> {
        &self.arm
    }
}

impl<const N: usize> PlantModel<N> for UrdfPlant<N> {
    fn step(&mut self, x: &JointState<N>, u: &SVector<f64, N>) -> JointState<N> {
        rk4(&self.arm, x, u, self.dt, self.substeps)
    }

    fn dt(&self) -> f64 {
        self.dt
    }
}

/// Why the plant of a scenario cannot be built ([`Plant::try_from_scenario`],
/// [`PlantNode::new`]).
#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    /// A two-link model (`thesis-appendix`, `planar-2link`) asked for another number of joints.
    #[error("{model} is a two-joint model, not {dof}")]
    TwoJointModel {
        /// The model, as the scenario names it.
        model: &'static str,
        /// The joints asked for (the plant's `N`).
        dof: usize,
    },
    /// `model = "urdf"` on an arm that was not read from a URDF.
    #[error("a URDF plant without its URDF")]
    NoUrdf,
    /// The URDF cannot be read, or is not a serial chain of `N` moving joints.
    #[error(transparent)]
    Urdf(#[from] UrdfError),
}

/// The models, as an enum so that stepping needs no allocation or dynamic dispatch. The
/// two-link models exist for `N = 2` only.
#[derive(Debug, Clone)]
pub enum PlantKind<const N: usize> {
    /// `thesis-appendix`.
    ThesisAppendix(ThesisAppendixPlant),
    /// `planar-2link`.
    Planar2Link(Planar2LinkPlant),
    /// `urdf`.
    Urdf(UrdfPlant<N>),
}

/// The plant a scenario names, with its initial state, the disturbance `d` of (4.4) in effect
/// and its friction.
#[derive(Debug, Clone)]
pub struct Plant<const N: usize> {
    /// The model.
    pub model: PlantKind<N>,
    x0: JointState<N>,
    /// `d(t_n)`, added to the torque of every step while set (`None`: no `[[disturbance]]`).
    disturbance: Option<SVector<f64, N>>,
    /// `[plant.friction]`.
    friction: Option<Friction<N>>,
    /// The last body as the model has it without a payload: link 2's mass (two-link models)
    /// or the last body's spatial inertia (URDF).
    bare: RigidInertia,
}

impl<const N: usize> Plant<N> {
    /// The plant of `scenario` (`[plant]`, `dt`).
    ///
    /// # Panics
    /// When `N` is not the scenario's DOF or its URDF cannot be read (see
    /// [`Plant::try_from_scenario`]).
    pub fn from_scenario(scenario: &Scenario) -> Self {
        Self::try_from_scenario(scenario).unwrap_or_else(|e| panic!("{e}"))
    }

    /// The plant of `scenario`, or why it cannot be built.
    pub fn try_from_scenario(scenario: &Scenario) -> Result<Self, PlantError> {
        let p = &scenario.plant;
        if p.is_two_link() && N != 2 {
            return Err(PlantError::TwoJointModel { model: p.model.as_str(), dof: N });
        }
        let model = match p.model {
            PlantModelKind::ThesisAppendix => {
                PlantKind::ThesisAppendix(ThesisAppendixPlant::new(p.params(), scenario.dt))
            }
            PlantModelKind::Planar2Link => {
                PlantKind::Planar2Link(Planar2LinkPlant::new(p.params(), scenario.dt, p.substeps))
            }
            PlantModelKind::Urdf => {
                let path = scenario.arm.urdf().ok_or(PlantError::NoUrdf)?;
                let arm = rigid_arm_for::<N>(path, p)?;
                PlantKind::Urdf(UrdfPlant::new(arm, scenario.dt, p.substeps))
            }
        };
        let j = scenario.joints::<N>();
        let friction = p.friction.as_ref().map(Friction::of_config);
        let disturbance = (!scenario.disturbances.is_empty()).then(SVector::zeros);
        let bare = match &model {
            PlantKind::ThesisAppendix(p) => RigidInertia { m: p.arm.params.masses[1], ..RigidInertia::ZERO },
            PlantKind::Planar2Link(p) => RigidInertia { m: p.arm.params.masses[1], ..RigidInertia::ZERO },
            PlantKind::Urdf(p) => p.arm.bodies[N - 1].inertia,
        };
        Ok(Self { model, x0: JointState { q: j.q0, qd: j.qd0 }, disturbance, friction, bare })
    }

    /// Makes the last link carry `load` (a spatial inertia about the last link's frame origin,
    /// in its coordinates; [`RigidInertia::ZERO`]: nothing) in place of what it carried: a
    /// URDF arm's last body becomes its own inertia plus `load`, so M, h and g change through
    /// the dynamics; a two-link arm's link-2 point mass `m2` at the tip becomes `m2 + load.m`
    /// (validation allows a two-link payload only there). Not on the tick's path: called
    /// when a payload is picked up or released.
    pub fn carry(&mut self, load: &RigidInertia) {
        let bare = self.bare;
        match &mut self.model {
            PlantKind::ThesisAppendix(p) => p.arm.params.masses[1] = bare.m + load.m,
            PlantKind::Planar2Link(p) => p.arm.params.masses[1] = bare.m + load.m,
            PlantKind::Urdf(p) => p.arm.bodies[N - 1].inertia = if load.m == 0.0 { bare } else { bare + *load },
        }
    }

    /// Sets `d(t_n)` for the steps that follow (a plant built without `[[disturbance]]`
    /// ignores it).
    #[inline]
    pub fn set_disturbance(&mut self, d: SVector<f64, N>) {
        if let Some(slot) = &mut self.disturbance {
            *slot = d;
        }
    }

    /// `d(t_n)` in effect (`None`: no `[[disturbance]]`).
    pub fn disturbance(&self) -> Option<&SVector<f64, N>> {
        self.disturbance.as_ref()
    }

    /// The friction of `[plant.friction]`.
    pub fn friction(&self) -> Option<&Friction<N>> {
        self.friction.as_ref()
    }

    /// The torque acting on the joints from `u`: `u + d` with a disturbance, else `u` itself.
    #[inline]
    fn with_disturbance(&self, u: &SVector<f64, N>) -> SVector<f64, N> {
        match &self.disturbance {
            Some(d) => u + d,
            None => *u,
        }
    }

    /// The thesis-appendix model's torque: `u + d − τ_f(q̇)` at the step's start.
    #[inline]
    fn euler_torque(&self, x: &JointState<N>, u: &SVector<f64, N>) -> Vector2<f64> {
        let mut u = self.with_disturbance(u);
        if let Some(f) = &self.friction {
            u -= f.torque(&x.qd);
        }
        Vector2::new(u[0], u[1])
    }

    /// `q(0)`, `q̇(0)` of the scenario.
    pub fn initial_state(&self) -> JointState<N> {
        self.x0
    }

    /// Whether the model integrates a tick piecewise when a torque arrives inside it (RK4
    /// models); the thesis-appendix model takes one Euler step per tick with the torque in
    /// effect at its start.
    pub fn splits_ticks(&self) -> bool {
        !matches!(self.model, PlantKind::ThesisAppendix(_))
    }

    /// The state `tau` seconds after `x` with `u` held: one RK4 step of the plant's substeps
    /// over `tau` (a piece of a tick); the thesis-appendix model, one Euler step of `tau`.
    pub fn step_for(&mut self, x: &JointState<N>, u: &SVector<f64, N>, tau: f64) -> JointState<N> {
        self.advance(x, u, tau)
    }

    /// The state `tau` after `x` under `u` (with `d` and friction).
    #[inline]
    fn advance(&self, x: &JointState<N>, u: &SVector<f64, N>, tau: f64) -> JointState<N> {
        match &self.model {
            PlantKind::ThesisAppendix(p) => {
                let mut piece = ThesisAppendixPlant { arm: p.arm, dt: tau };
                widen(&piece.step(&narrow(x), &self.euler_torque(x, u)))
            }
            PlantKind::Planar2Link(p) => {
                let u = self.with_disturbance(u);
                let f = self.friction.as_ref().map(|f| Friction {
                    viscous: Vector2::new(f.viscous[0], f.viscous[1]),
                    coulomb: Vector2::new(f.coulomb[0], f.coulomb[1]),
                    velocity_scale: f.velocity_scale,
                });
                widen(&rk4_with(&p.arm, &narrow(x), &Vector2::new(u[0], u[1]), f.as_ref(), tau, p.substeps))
            }
            PlantKind::Urdf(p) => {
                rk4_with(&p.arm, x, &self.with_disturbance(u), self.friction.as_ref(), tau, p.substeps)
            }
        }
    }
}

#[inline]
fn narrow<const N: usize>(x: &JointState<N>) -> JointState<2> {
    JointState { q: Vector2::new(x.q[0], x.q[1]), qd: Vector2::new(x.qd[0], x.qd[1]) }
}

#[inline]
fn widen<const N: usize>(x: &JointState<2>) -> JointState<N> {
    let w = |v: &Vector2<f64>| SVector::<f64, N>::from_fn(|i, _| if i < 2 { v[i] } else { 0.0 });
    JointState { q: w(&x.q), qd: w(&x.qd) }
}

impl<const N: usize> PlantModel<N> for Plant<N> {
    #[inline]
    fn step(&mut self, x: &JointState<N>, u: &SVector<f64, N>) -> JointState<N> {
        let dt = self.dt();
        self.advance(x, u, dt)
    }

    fn dt(&self) -> f64 {
        match &self.model {
            PlantKind::ThesisAppendix(p) => p.dt(),
            PlantKind::Planar2Link(p) => p.dt(),
            PlantKind::Urdf(p) => p.dt(),
        }
    }
}

#[cfg(test)]
mod error_tests {
    use std::path::{Path, PathBuf};

    use tsm_model::dynamics::UrdfError;
    use tsm_model::scenario::{ArmSource, PlantModelKind, Scenario};

    use crate::{Plant, PlantError, PlantNode};

    fn ur5() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../robots/ur5/ur5_robot.urdf").canonicalize().unwrap()
    }

    /// A scenario of the UR5 (six joints).
    fn ur5_scenario() -> Scenario {
        let text = format!("[plant]\nmodel = \"urdf\"\nurdf = \"{}\"\n", ur5().display());
        Scenario::parse(&text, Path::new("s.toml"), &[]).unwrap_or_else(|e| panic!("{e}"))
    }

    /// A two-link model built for three joints is refused, named as the scenario names it.
    #[test]
    fn a_two_link_model_of_another_dof_is_a_two_joint_model() {
        let mut s = Scenario::default();
        for (model, name) in
            [(PlantModelKind::ThesisAppendix, "thesis-appendix"), (PlantModelKind::Planar2Link, "planar-2link")]
        {
            s.plant.model = model;
            let e = Plant::<3>::try_from_scenario(&s).unwrap_err();
            assert!(matches!(e, PlantError::TwoJointModel { model: m, dof: 3 } if m == name), "{e:?}");
            assert_eq!(e.to_string(), format!("{name} is a two-joint model, not 3"));
            let e = PlantNode::<3>::new(&s).unwrap_err();
            assert_eq!(e.to_string(), format!("{name} is a two-joint model, not 3"));
        }
    }

    /// `model = "urdf"` on an arm not read from a URDF.
    #[test]
    fn a_urdf_model_of_the_two_link_arm_has_no_urdf() {
        let mut s = Scenario::default();
        s.plant.model = PlantModelKind::Urdf;
        let e = Plant::<2>::try_from_scenario(&s).unwrap_err();
        assert!(matches!(e, PlantError::NoUrdf), "{e:?}");
        assert_eq!(e.to_string(), "a URDF plant without its URDF");
        assert!(matches!(PlantNode::<2>::new(&s).unwrap_err(), PlantError::NoUrdf));
    }

    /// A URDF that has gone since the scenario was loaded, or that has another number of
    /// moving joints than the plant: the URDF's own error, its text unchanged.
    #[test]
    fn a_urdf_that_cannot_be_read_or_has_other_joints_is_the_urdfs_error() {
        let mut s = ur5_scenario();
        assert!(Plant::<6>::try_from_scenario(&s).is_ok());
        let e = Plant::<2>::try_from_scenario(&s).unwrap_err();
        assert!(matches!(e, PlantError::Urdf(UrdfError::DofMismatch { dof: 6, expected: 2, .. })), "{e:?}");
        assert_eq!(e.to_string(), format!("{}: the chain has 6 moving joints, expected 2", ur5().display()));
        s.arm.source = ArmSource::Urdf("/nonexistent/robot.urdf".into());
        let e = PlantNode::<6>::new(&s).unwrap_err();
        assert!(matches!(e, PlantError::Urdf(UrdfError::Unreadable { .. })), "{e:?}");
        assert_eq!(
            e.to_string(),
            "/nonexistent/robot.urdf: cannot read the URDF: No such file or directory (os error 2)"
        );
    }
}
