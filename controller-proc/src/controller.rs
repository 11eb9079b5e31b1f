//! The controller: both laws built from one scenario, the active one chosen per tick.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix2, SMatrix, SVector, Vector2};
use tsm_core::LawId;
use tsm_model::arm::{ArmDynamics, Planar2LinkArm, ThesisAppendixArm};
use tsm_model::reference::ReferencePoint;
use tsm_model::scenario::{PlantModelKind, Scenario, SwitchPolicy};

use crate::ch3::{Ch3Law, Ch3Params};
use crate::ch4::{Ch4Law, Ch4Params};
use crate::law::{Branch, LawInput, LawOutput};
use crate::sliding::SlidingSurface;

/// Chapter 4's nominal model, in the form the plant is written in.
#[derive(Debug, Clone, PartialEq)]
pub enum NominalArm<const N: usize> {
    /// Appendix C's nominal model (its `f2` has the opposite sign of the plant's, note 5).
    /// Two joints.
    ThesisAppendix(ThesisAppendixArm),
    /// The standard two-link arm with nominal masses.
    Planar2Link(Planar2LinkArm),
    /// A URDF arm: the plant's chain with scaled masses, or a second URDF.
    Rigid(tsm_model::urdf_arm::RigidArm<N>),
}

/// The first two entries of `v` (the two-link models have `N = 2`).
#[inline]
fn narrow<const N: usize>(v: &SVector<f64, N>) -> Vector2<f64> {
    Vector2::new(v[0], v[1])
}

#[inline]
fn widen<const N: usize>(v: Vector2<f64>) -> SVector<f64, N> {
    SVector::from_fn(|i, _| if i < 2 { v[i] } else { 0.0 })
}

#[inline]
fn widen_m<const N: usize>(m: Matrix2<f64>) -> SMatrix<f64, N, N> {
    SMatrix::from_fn(|i, j| if i < 2 && j < 2 { m[(i, j)] } else { 0.0 })
}

impl<const N: usize> ArmDynamics<N> for NominalArm<N> {
    fn mass_matrix(&self, q: &SVector<f64, N>) -> SMatrix<f64, N, N> {
        match self {
            NominalArm::ThesisAppendix(a) => widen_m(a.mass_matrix(&narrow(q))),
            NominalArm::Planar2Link(a) => widen_m(a.mass_matrix(&narrow(q))),
            NominalArm::Rigid(a) => a.mass_matrix(q),
        }
    }

    fn bias(&self, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> SVector<f64, N> {
        match self {
            NominalArm::ThesisAppendix(a) => widen(a.bias(&narrow(q), &narrow(qd))),
            NominalArm::Planar2Link(a) => widen(a.bias(&narrow(q), &narrow(qd))),
            NominalArm::Rigid(a) => a.bias(q, qd),
        }
    }
}

/// Building Chapter 4's nominal model failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NominalError {
    /// `nominal_model = "urdf"` without `nominal_urdf`, and the plant is not a URDF arm.
    #[error("a URDF nominal model needs a URDF plant")]
    NoUrdfPlant,
    /// The URDF cannot be read as an arm of the scenario's joints.
    #[error("{reason}")]
    Urdf {
        /// The URDF file.
        path: PathBuf,
        /// Why (the URDF reader's message).
        reason: String,
    },
}

impl<const N: usize> NominalArm<N> {
    /// The nominal model `scenario` describes (`[ch4] nominal_*`, the plant's form by default).
    pub fn from_scenario(scenario: &Scenario) -> Result<Self, NominalError> {
        let c4 = &scenario.ch4;
        let rigid = |path: &Path| {
            tsm_model::urdf_arm::rigid_arm_for::<N>(path, &scenario.plant)
                .map_err(|e| NominalError::Urdf { path: path.to_path_buf(), reason: e.to_string() })
        };
        match c4.nominal_model.unwrap_or(scenario.plant.model) {
            PlantModelKind::ThesisAppendix => Ok(NominalArm::ThesisAppendix(ThesisAppendixArm::nominal(
                scenario.plant.params().with_masses(c4.nominal_masses),
            ))),
            PlantModelKind::Planar2Link => Ok(NominalArm::Planar2Link(Planar2LinkArm {
                params: scenario.plant.params().with_masses(c4.nominal_masses),
            })),
            PlantModelKind::Urdf => {
                let arm = match &c4.nominal_urdf {
                    Some(path) => rigid(path)?,
                    None => rigid(scenario.arm.urdf().ok_or(NominalError::NoUrdfPlant)?)?
                        .with_mass_scale(c4.nominal_mass_scale.unwrap_or(DEFAULT_NOMINAL_MASS_SCALE)),
                };
                Ok(NominalArm::Rigid(arm))
            }
        }
    }
}

/// The nominal model of a URDF arm when the scenario gives none: every mass and inertia × 0.8,
/// the thesis's 20 % mass error (0.4/0.5 and 1.2/1.5).
pub const DEFAULT_NOMINAL_MASS_SCALE: f64 = 0.8;

/// The torque of one tick and how it came about.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput<const N: usize> {
    /// Torque to apply over the tick (after saturation), N·m.
    pub u: SVector<f64, N>,
    /// The law that produced it.
    pub law: LawId,
    /// The active law's branch.
    pub branch: Branch,
    /// Sliding variable of the active law.
    pub s: SVector<f64, N>,
    /// Whether the torque limit clipped some joint.
    pub saturated: bool,
}

/// Adaptive estimates of both laws, for records.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Estimates {
    /// `k̂1..k̂7` of the Chapter 3 law.
    pub k_hat: [f64; 7],
    /// `b̂0..b̂2` of the Chapter 4 law.
    pub b_hat: [f64; 3],
}

/// Building the [`Controller`] of a scenario failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ControllerError {
    /// The scenario's arm has another number of joints than the controller is built for.
    #[error("the scenario's arm has {scenario} joints, the controller is built for {built}")]
    Dof {
        /// The scenario's joints.
        scenario: usize,
        /// The controller's `N`.
        built: usize,
    },
    /// Chapter 4's nominal model cannot be built.
    #[error(transparent)]
    Nominal(#[from] NominalError),
}

/// Both laws of a scenario and the active one.
///
/// Switch policy (`[controller] switch_policy`): `warm` steps the inactive law in the shadow
/// every tick on the same state, so that when it is switched in its estimates have adapted
/// along the run; `reset` steps only the active law and restarts the incoming one from its
/// initial estimates. A switch asked for before tick `k` is stepped takes effect at tick `k`.
#[derive(Debug, Clone)]
pub struct Controller<const N: usize> {
    ch3: Ch3Law<N>,
    ch4: Ch4Law<N, NominalArm<N>>,
    active: LawId,
    policy: SwitchPolicy,
    torque_max: Option<SVector<f64, N>>,
}

impl<const N: usize> Controller<N> {
    /// Both laws of `scenario` (an arm of `N` joints), with `scenario.law` active.
    ///
    /// # Panics
    /// When `N` is not the scenario's DOF, or a URDF nominal model cannot be read (use
    /// [`Controller::try_from_scenario`] to get that as an error).
    pub fn from_scenario(scenario: &Scenario) -> Self {
        Self::try_from_scenario(scenario).unwrap_or_else(|e| panic!("{e}"))
    }

    /// Both laws of `scenario`, or why they cannot be built.
    pub fn try_from_scenario(scenario: &Scenario) -> Result<Self, ControllerError> {
        if scenario.dof() != N {
            return Err(ControllerError::Dof { scenario: scenario.dof(), built: N });
        }
        let variant = scenario.law_variant();
        let j = scenario.joints::<N>();
        let sl = &scenario.sliding;
        let surface = SlidingSurface {
            p: f64::from(sl.p1) / f64::from(sl.p2),
            c1: j.c1,
            c2: j.c2,
            eps_dot_form: variant.eps_dot,
        };
        let reference = tsm_model::reference::ReferenceGenerator::new(j.reference, scenario.dt);
        let r = reference.params();
        let ch3 = Ch3Law::new(Ch3Params {
            surface,
            ar1: r.ar1,
            ar2: r.ar2,
            br1: r.br1,
            eta: scenario.ch3.eta.0,
            k_hat0: scenario.ch3.k_hat0.0,
            delta: scenario.ch3.delta,
            dt: scenario.dt,
            variant,
        });
        let c4 = &scenario.ch4;
        let ch4 = Ch4Law::new(
            Ch4Params {
                surface,
                k1: j.k1,
                k2: j.k2,
                kappa: c4.kappa.0,
                b_hat0: c4.b_hat0.0,
                delta: c4.delta,
                dt: scenario.dt,
                variant,
            },
            NominalArm::from_scenario(scenario)?,
        );
        Ok(Self { ch3, ch4, active: scenario.law, policy: scenario.controller.switch_policy, torque_max: j.torque_max })
    }

    /// The active law.
    pub fn active(&self) -> LawId {
        self.active
    }

    /// The switch policy.
    pub fn policy(&self) -> SwitchPolicy {
        self.policy
    }

    /// Makes `law` active from the next [`step`](Self::step) on. Returns whether it changed.
    pub fn switch_to(&mut self, law: LawId) -> bool {
        if law == self.active {
            return false;
        }
        if self.policy == SwitchPolicy::Reset {
            match law {
                LawId::Ch3 => self.ch3.reset(),
                LawId::Ch4 => self.ch4.reset(),
            }
        }
        self.active = law;
        true
    }

    /// Both laws' estimates.
    pub fn estimates(&self) -> Estimates {
        Estimates { k_hat: self.ch3.k_hat, b_hat: self.ch4.b_hat }
    }

    /// Restores estimates (for a controller that resumes from a snapshot).
    pub fn restore(&mut self, e: &Estimates) {
        self.ch3.k_hat = e.k_hat;
        self.ch4.b_hat = e.b_hat;
    }

    /// The Chapter 3 law.
    pub fn ch3(&self) -> &Ch3Law<N> {
        &self.ch3
    }

    /// The Chapter 4 law.
    pub fn ch4(&self) -> &Ch4Law<N, NominalArm<N>> {
        &self.ch4
    }

    /// One tick for plant state `q, q̇` and reference `reference`. Allocates nothing.
    #[inline]
    pub fn step(
        &mut self,
        tick: u64,
        q: &SVector<f64, N>,
        qd: &SVector<f64, N>,
        reference: &ReferencePoint<N>,
    ) -> ControlOutput<N> {
        let input = LawInput {
            tick,
            q: *q,
            qd: *qd,
            qr: reference.qr,
            qdr: reference.qdr,
            qddr: reference.qddr,
            r: reference.r,
        };
        let warm = self.policy == SwitchPolicy::Warm;
        let out: LawOutput<N> = match self.active {
            LawId::Ch3 => {
                if warm {
                    self.ch4.step(&input);
                }
                self.ch3.step(&input)
            }
            LawId::Ch4 => {
                if warm {
                    self.ch3.step(&input);
                }
                self.ch4.step(&input)
            }
        };
        let mut u = out.u;
        let mut saturated = false;
        if let Some(max) = &self.torque_max {
            for i in 0..N {
                if u[i].abs() > max[i] {
                    u[i] = max[i].copysign(u[i]);
                    saturated = true;
                }
            }
        }
        ControlOutput { u, law: self.active, branch: out.branch, s: out.s, saturated }
    }
}
