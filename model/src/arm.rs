//! The two-link arm of §3.4 (figure 3.7): its inertia matrix and the velocity and gravity
//! terms, in the two forms tsm-rt knows.
//!
//! * [`ThesisAppendixArm`]: the terms exactly as the thesis code computes them (appendices B
//!   and C), including its departures from a physical arm (reference notes 3–5).
//! * [`Planar2LinkArm`]: a physically standard planar arm with the same inertia matrix,
//!   Coriolis/centrifugal terms from the Christoffel symbols of that matrix, and gravity with
//!   `cos q1` and `cos(q1+q2)`.
//!
//! Both implement [`ArmDynamics`], the form `M(q) q̈ + h(q, q̇) = u` of eq. 4.3 that the
//! Chapter 4 law needs for its nominal model. The plant models that integrate these terms live
//! in `plant-proc`.

use nalgebra::{Matrix2, SMatrix, SVector, Vector2};
use serde::{Deserialize, Serialize};

/// Physical parameters of the two-link arm (§3.4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TwoLinkParams {
    /// Link masses `m1, m2`, kg.
    pub masses: [f64; 2],
    /// Link lengths ("radii") `r1, r2`, m.
    pub lengths: [f64; 2],
    /// Joint moments of inertia `J1, J2`, kg·m².
    pub inertias: [f64; 2],
    /// Acceleration due to gravity `G`, m/s².
    pub gravity: f64,
}

impl TwoLinkParams {
    /// The arm of §3.4: m = (0.5, 1.5) kg, r = (1, 0.8) m, J = (5, 5), G = 9.81.
    pub const THESIS: Self = Self { masses: [0.5, 1.5], lengths: [1.0, 0.8], inertias: [5.0, 5.0], gravity: 9.81 };

    /// The same arm with other masses (Chapter 4's nominal model uses (0.4, 1.2) kg).
    pub fn with_masses(self, masses: [f64; 2]) -> Self {
        Self { masses, ..self }
    }

    /// Inertia matrix `M(q)` of §3.4 (μ11, μ12 = μ21, μ22), written in the order of the thesis
    /// code so that it rounds as the code does.
    #[inline]
    pub fn mass_matrix(&self, q2: f64) -> Matrix2<f64> {
        let [m1, m2] = self.masses;
        let [r1, r2] = self.lengths;
        let [j1, j2] = self.inertias;
        let c2 = q2.cos();
        let m11 = (m1 + m2) * r1 * r1 + m2 * r2 * r2 + 2.0 * m2 * r1 * r2 * c2 + j1;
        let m12 = m2 * r2 * r2 + m2 * r1 * r2 * c2;
        let m22 = m2 * r2 * r2 + j2;
        Matrix2::new(m11, m12, m12, m22)
    }
}

impl Default for TwoLinkParams {
    fn default() -> Self {
        Self::THESIS
    }
}

/// Joint positions and velocities of an `N`-joint arm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointState<const N: usize> {
    /// Joint angles `q`, rad.
    pub q: SVector<f64, N>,
    /// Joint velocities `q̇`, rad/s.
    pub qd: SVector<f64, N>,
}

impl<const N: usize> Default for JointState<N> {
    fn default() -> Self {
        Self { q: SVector::zeros(), qd: SVector::zeros() }
    }
}

impl<const N: usize> JointState<N> {
    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.q.iter().chain(self.qd.iter()).all(|v| v.is_finite())
    }
}

/// Rigid-arm dynamics in the form `M(q) q̈ + h(q, q̇) = u` (eq. 4.3).
pub trait ArmDynamics<const N: usize> {
    /// The inertia matrix `M(q)`.
    fn mass_matrix(&self, q: &SVector<f64, N>) -> SMatrix<f64, N, N>;
    /// The velocity and gravity terms `h(q, q̇)`.
    fn bias(&self, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> SVector<f64, N>;
    /// `q̈` for a torque `u`: `M(q)⁻¹ (u − h(q, q̇))`.
    fn acceleration(&self, q: &SVector<f64, N>, qd: &SVector<f64, N>, u: &SVector<f64, N>) -> SVector<f64, N> {
        let m = self.mass_matrix(q);
        let rhs = u - self.bias(q, qd);
        crate::numerics::solve_spd(&m, &rhs).unwrap_or_else(|| SVector::repeat(f64::NAN))
    }
}

/// Which sign the code's nominal model gives the second Coriolis row (reference note 5).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AppendixCoriolisRow2 {
    /// `f2 = + m2 r1 r2 sin q2 · q̇2²`: the plant of appendices B and C.
    Plant,
    /// `f2 = − m2 r1 r2 sin q2 · q̇2²`: the nominal model of appendix C (and the text of §3.4).
    Nominal,
}

/// The two-link arm as the thesis code computes it (appendices B, C).
///
/// The code integrates `q̈ = M\f + M\g + M\u`, so its `f` and `g` enter with a plus sign;
/// `h = −(f + g)` in the form of eq. 4.3. Its gravity uses `cos q2` in `g1` and its Coriolis
/// vector is `m2 r1 r2 sin q2 · [q̇1² + 2 q̇1 q̇2; ±q̇2²]` (reference notes 3–5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThesisAppendixArm {
    /// Physical parameters.
    pub params: TwoLinkParams,
    /// Sign of the second Coriolis row.
    pub row2: AppendixCoriolisRow2,
}

impl ThesisAppendixArm {
    /// The plant of the appendix code.
    pub fn plant(params: TwoLinkParams) -> Self {
        Self { params, row2: AppendixCoriolisRow2::Plant }
    }

    /// Chapter 4's nominal model as appendix C computes it.
    pub fn nominal(params: TwoLinkParams) -> Self {
        Self { params, row2: AppendixCoriolisRow2::Nominal }
    }

    /// The code's Coriolis and centrifugal vector `f` (`fvector`, `n_fvector`).
    #[inline]
    pub fn coriolis(&self, q: &Vector2<f64>, qd: &Vector2<f64>) -> Vector2<f64> {
        let p = &self.params;
        let temp = p.masses[1] * p.lengths[0] * p.lengths[1] * q[1].sin();
        let f1 = temp * (qd[0] * qd[0] + 2.0 * qd[0] * qd[1]);
        let f2 = match self.row2 {
            AppendixCoriolisRow2::Plant => temp * qd[1] * qd[1],
            AppendixCoriolisRow2::Nominal => -temp * qd[1] * qd[1],
        };
        Vector2::new(f1, f2)
    }

    /// The code's gravity vector `g` (`gvector`), with `cos q2` in `g1` (reference note 3).
    #[inline]
    pub fn gravity(&self, q: &Vector2<f64>) -> Vector2<f64> {
        let p = &self.params;
        let [m1, m2] = p.masses;
        let [r1, r2] = p.lengths;
        let c12 = (q[0] + q[1]).cos();
        let g1 = -((m1 + m2) * r1 * q[1].cos() + m2 * r2 * c12) * p.gravity;
        let g2 = -m2 * r2 * c12 * p.gravity;
        Vector2::new(g1, g2)
    }
}

impl ArmDynamics<2> for ThesisAppendixArm {
    fn mass_matrix(&self, q: &Vector2<f64>) -> Matrix2<f64> {
        self.params.mass_matrix(q[1])
    }

    /// `h = −(f + g)`, computed as `−n_hvector` of appendix C.
    fn bias(&self, q: &Vector2<f64>, qd: &Vector2<f64>) -> Vector2<f64> {
        -(self.coriolis(q, qd) + self.gravity(q))
    }
}

/// A physically standard planar two-link arm with the inertia matrix of §3.4.
///
/// `h(q, q̇) = C(q, q̇) q̇ + G(q)` with, for `h₀ = m2 r1 r2 sin q2`,
/// `C q̇ = [−h₀(2 q̇1 q̇2 + q̇2²); h₀ q̇1²]` (Christoffel symbols of `M`) and
/// `G = [((m1+m2) r1 cos q1 + m2 r2 cos(q1+q2)) G; m2 r2 cos(q1+q2) G]`: joint angles are
/// measured from the horizontal, so `V = (m1+m2) G r1 sin q1 + m2 G r2 sin(q1+q2)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Planar2LinkArm {
    /// Physical parameters.
    pub params: TwoLinkParams,
}

impl Planar2LinkArm {
    /// Coriolis and centrifugal torque `C(q, q̇) q̇`.
    #[inline]
    pub fn coriolis(&self, q: &Vector2<f64>, qd: &Vector2<f64>) -> Vector2<f64> {
        let p = &self.params;
        let h = p.masses[1] * p.lengths[0] * p.lengths[1] * q[1].sin();
        Vector2::new(-h * (2.0 * qd[0] * qd[1] + qd[1] * qd[1]), h * qd[0] * qd[0])
    }

    /// Gravity torque `G(q) = ∂V/∂q`.
    #[inline]
    pub fn gravity(&self, q: &Vector2<f64>) -> Vector2<f64> {
        let p = &self.params;
        let [m1, m2] = p.masses;
        let [r1, r2] = p.lengths;
        let c12 = (q[0] + q[1]).cos();
        Vector2::new(((m1 + m2) * r1 * q[0].cos() + m2 * r2 * c12) * p.gravity, m2 * r2 * c12 * p.gravity)
    }

    /// Total mechanical energy `½ q̇ᵀ M q̇ + V(q)`, J.
    pub fn energy(&self, q: &Vector2<f64>, qd: &Vector2<f64>) -> f64 {
        let p = &self.params;
        let [m1, m2] = p.masses;
        let [r1, r2] = p.lengths;
        let kinetic = 0.5 * qd.dot(&(p.mass_matrix(q[1]) * qd));
        let potential = (m1 + m2) * p.gravity * r1 * q[0].sin() + m2 * p.gravity * r2 * (q[0] + q[1]).sin();
        kinetic + potential
    }
}

impl ArmDynamics<2> for Planar2LinkArm {
    fn mass_matrix(&self, q: &Vector2<f64>) -> Matrix2<f64> {
        self.params.mass_matrix(q[1])
    }

    fn bias(&self, q: &Vector2<f64>, qd: &Vector2<f64>) -> Vector2<f64> {
        self.coriolis(q, qd) + self.gravity(q)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Christoffel-symbol form of `C q̇` equals `Ṁ q̇ − ½ ∂(q̇ᵀ M q̇)/∂q`, checked by finite
    /// differences of `M`.
    #[test]
    fn coriolis_is_derived_from_the_inertia_matrix() {
        let arm = Planar2LinkArm { params: TwoLinkParams::THESIS };
        let q = Vector2::new(0.3, 1.1);
        let qd = Vector2::new(-0.7, 1.9);
        let hstep = 1e-6;
        let dm_dq2 = (arm.params.mass_matrix(q[1] + hstep) - arm.params.mass_matrix(q[1] - hstep)) / (2.0 * hstep);
        let mdot = dm_dq2 * qd[1];
        let grad = Vector2::new(0.0, 0.5 * qd.dot(&(dm_dq2 * qd)));
        let expected = mdot * qd - grad;
        assert!((arm.coriolis(&q, &qd) - expected).norm() < 1e-8);
    }

    #[test]
    fn appendix_nominal_differs_only_in_the_sign_of_f2() {
        let p = TwoLinkParams::THESIS;
        let q = Vector2::new(0.3, 1.1);
        let qd = Vector2::new(-0.7, 1.9);
        let a = ThesisAppendixArm::plant(p).coriolis(&q, &qd);
        let b = ThesisAppendixArm::nominal(p).coriolis(&q, &qd);
        assert_eq!(a[0], b[0]);
        assert_eq!(a[1], -b[1]);
    }
}
