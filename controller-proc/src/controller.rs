//! The controller: both laws built from one scenario, the active one chosen per tick.

use nalgebra::{Matrix2, Vector2};
use shared_types::arm::{ArmDynamics, Planar2LinkArm, ThesisAppendixArm};
use shared_types::reference::ReferencePoint;
use shared_types::scenario::{PlantModelKind, Scenario, SwitchPolicy};
use shared_types::LawId;

use crate::ch3::{Ch3Law, Ch3Params};
use crate::ch4::{Ch4Law, Ch4Params};
use crate::law::{Branch, LawInput, LawOutput};
use crate::sliding::SlidingSurface;

/// Chapter 4's nominal model of the two-link arm, in the form the plant is written in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NominalArm {
    /// Appendix C's nominal model (its `f2` has the opposite sign of the plant's, note 5).
    ThesisAppendix(ThesisAppendixArm),
    /// The standard arm with nominal masses.
    Planar2Link(Planar2LinkArm),
}

impl ArmDynamics<2> for NominalArm {
    fn mass_matrix(&self, q: &Vector2<f64>) -> Matrix2<f64> {
        match self {
            NominalArm::ThesisAppendix(a) => a.mass_matrix(q),
            NominalArm::Planar2Link(a) => a.mass_matrix(q),
        }
    }

    fn bias(&self, q: &Vector2<f64>, qd: &Vector2<f64>) -> Vector2<f64> {
        match self {
            NominalArm::ThesisAppendix(a) => a.bias(q, qd),
            NominalArm::Planar2Link(a) => a.bias(q, qd),
        }
    }
}

/// The torque of one tick and how it came about.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// Torque to apply over the tick (after saturation), N·m.
    pub u: Vector2<f64>,
    /// The law that produced it.
    pub law: LawId,
    /// The active law's branch.
    pub branch: Branch,
    /// Sliding variable of the active law.
    pub s: Vector2<f64>,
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

/// Both laws of a scenario and the active one.
///
/// Switch policy (`[controller] switch_policy`): `warm` steps the inactive law in the shadow
/// every tick on the same state, so that when it is switched in its estimates have adapted
/// along the run; `reset` steps only the active law and restarts the incoming one from its
/// initial estimates. A switch asked for before tick `k` is stepped takes effect at tick `k`.
#[derive(Debug, Clone)]
pub struct Controller {
    ch3: Ch3Law<2>,
    ch4: Ch4Law<2, NominalArm>,
    active: LawId,
    policy: SwitchPolicy,
    torque_max: Option<[f64; 2]>,
}

fn mat2(m: &[[f64; 2]; 2]) -> Matrix2<f64> {
    Matrix2::new(m[0][0], m[0][1], m[1][0], m[1][1])
}

impl Controller {
    /// Both laws of `scenario`, with `scenario.law` active.
    pub fn from_scenario(scenario: &Scenario) -> Self {
        let variant = scenario.law_variant();
        let sl = &scenario.sliding;
        let surface = SlidingSurface {
            p: f64::from(sl.p1) / f64::from(sl.p2),
            c1: mat2(&sl.c1),
            c2: mat2(&sl.c2),
            eps_dot_form: variant.eps_dot,
        };
        let r = &scenario.reference;
        let ch3 = Ch3Law::new(Ch3Params {
            surface,
            ar1: mat2(&r.ar1),
            ar2: mat2(&r.ar2),
            br1: mat2(&r.br1),
            eta: scenario.ch3.eta.0,
            k_hat0: scenario.ch3.k_hat0.0,
            delta: scenario.ch3.delta,
            dt: scenario.dt,
            variant,
        });
        let c4 = &scenario.ch4;
        let k = &c4.k_gain;
        let nominal_params = scenario.plant.params().with_masses(c4.nominal_masses);
        let nominal = match c4.nominal_model.unwrap_or(scenario.plant.model) {
            PlantModelKind::ThesisAppendix => NominalArm::ThesisAppendix(ThesisAppendixArm::nominal(nominal_params)),
            PlantModelKind::Planar2Link => NominalArm::Planar2Link(Planar2LinkArm { params: nominal_params }),
        };
        let ch4 = Ch4Law::new(
            Ch4Params {
                surface,
                k1: Matrix2::new(k[0][0], k[0][1], k[1][0], k[1][1]),
                k2: Matrix2::new(k[0][2], k[0][3], k[1][2], k[1][3]),
                kappa: c4.kappa.0,
                b_hat0: c4.b_hat0.0,
                delta: c4.delta,
                dt: scenario.dt,
                variant,
            },
            nominal,
        );
        Self {
            ch3,
            ch4,
            active: scenario.law,
            policy: scenario.controller.switch_policy,
            torque_max: scenario.limits.torque_max.map(|t| t.0),
        }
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
    pub fn ch3(&self) -> &Ch3Law<2> {
        &self.ch3
    }

    /// The Chapter 4 law.
    pub fn ch4(&self) -> &Ch4Law<2, NominalArm> {
        &self.ch4
    }

    /// One tick for plant state `q, q̇` and reference `reference`. Allocates nothing.
    #[inline]
    pub fn step(
        &mut self,
        tick: u64,
        q: &Vector2<f64>,
        qd: &Vector2<f64>,
        reference: &ReferencePoint,
    ) -> ControlOutput {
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
        let out: LawOutput<2> = match self.active {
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
        if let Some(max) = self.torque_max {
            for i in 0..2 {
                if u[i].abs() > max[i] {
                    u[i] = max[i].copysign(u[i]);
                    saturated = true;
                }
            }
        }
        ControlOutput { u, law: self.active, branch: out.branch, s: out.s, saturated }
    }
}
