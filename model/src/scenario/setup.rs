//! Every per-joint value of a scenario resolved for the arm's const-generic `N`
//! ([`JointSetup`]): what the plant, the laws and the envelope read.

use nalgebra::{SMatrix, SVector};

use super::joints::PerJoint;
use super::schema::{ReferenceKind, Scenario};
use crate::reference::{LinearReference, ReferenceModel};

/// Every per-joint value of a scenario resolved for an arm of `N` joints, URDF defaults
/// (joint, velocity and effort limits) applied.
#[derive(Debug, Clone, PartialEq)]
pub struct JointSetup<const N: usize> {
    /// `q(0)`.
    pub q0: SVector<f64, N>,
    /// `q̇(0)`.
    pub qd0: SVector<f64, N>,
    /// The reference model.
    pub reference: ReferenceModel<N>,
    /// `C1` of the sliding variable.
    pub c1: SMatrix<f64, N, N>,
    /// `C2`.
    pub c2: SMatrix<f64, N, N>,
    /// `K1` of Chapter 4's gain `K = [K1 K2]`.
    pub k1: SMatrix<f64, N, N>,
    /// `K2`.
    pub k2: SMatrix<f64, N, N>,
    /// `D` of the damping fallback.
    pub damping: SVector<f64, N>,
    /// Torque saturation, if any.
    pub torque_max: Option<SVector<f64, N>>,
    /// Envelope: lower joint limits (−∞: none).
    pub q_min: SVector<f64, N>,
    /// Envelope: upper joint limits (+∞: none).
    pub q_max: SVector<f64, N>,
    /// Envelope: velocity limits (+∞: none).
    pub qd_max: SVector<f64, N>,
}

impl Scenario {
    /// Every per-joint value for `N` joints. `N` must be the arm's DOF ([`Scenario::dof`]).
    pub fn joints<const N: usize>(&self) -> JointSetup<N> {
        assert_eq!(N, self.arm.dof, "joints::<{N}> of a {}-joint arm", self.arm.dof);
        let arm = &self.arm;
        let from_arm = |v: &[f64]| SVector::<f64, N>::from_fn(|i, _| v[i]);
        let (lower, upper) = (from_arm(&arm.q_lower), from_arm(&arm.q_upper));
        let q0 = match &self.plant.q0 {
            Some(q) => q.to_vector(),
            None if self.plant.is_two_link() => SVector::from_fn(|i, _| [0.2, 2.0][i]),
            None => SVector::from_fn(|i, _| 0.0_f64.clamp(lower[i].min(upper[i]), upper[i].max(lower[i]))),
        };
        let qd0 = self.plant.qd0.as_ref().map_or_else(SVector::zeros, |v| v.to_vector());
        let rc = &self.reference;
        let reference = match self.reference_kind() {
            ReferenceKind::Thesis => ReferenceModel::ThesisClosedForm,
            ReferenceKind::Linear => {
                let (ar1, ar2, br1) = (rc.ar1.to_matrix::<N>(), rc.ar2.to_matrix::<N>(), rc.br1.to_matrix::<N>());
                let qr0 = match &rc.qr0 {
                    Some(v) => v.to_vector(),
                    None if self.plant.is_two_link() => SVector::from_fn(|i, _| [0.2, 2.0][i]),
                    None => q0,
                };
                let r = match (&rc.r, &rc.target) {
                    (Some(r), _) => r.to_vector(),
                    (None, Some(target)) => target_input(&ar1, &br1, &target.to_vector()),
                    (None, None) if self.plant.is_two_link() => SVector::repeat(5.0),
                    // No target: the reference rests where it starts.
                    (None, None) => target_input(&ar1, &br1, &qr0),
                };
                ReferenceModel::Linear(LinearReference { ar1, ar2, br1, r, qr0, qdr0: rc.qdr0.to_vector() })
            }
        };
        let (k1, k2) = self.ch4.k_gain.to_matrices::<N>();
        let l = &self.limits;
        let or_arm = |given: &Option<PerJoint>, arm_value: &[f64]| {
            given.as_ref().map_or_else(|| from_arm(arm_value), |v| v.to_vector())
        };
        let effort = from_arm(&arm.effort);
        let torque_max = match &l.torque_max {
            Some(t) => Some(t.to_vector()),
            None if effort.iter().all(|e| e.is_finite()) => Some(effort),
            None => None,
        };
        JointSetup {
            q0,
            qd0,
            reference,
            c1: self.sliding.c1.to_matrix(),
            c2: self.sliding.c2.to_matrix(),
            k1,
            k2,
            damping: self.realtime.damping.to_vector(),
            torque_max,
            q_min: or_arm(&l.q_min, &arm.q_lower),
            q_max: or_arm(&l.q_max, &arm.q_upper),
            qd_max: or_arm(&l.qd_max, &arm.velocity),
        }
    }

    /// The reference model of `[reference]` for the arm's `N` joints.
    pub fn reference_model<const N: usize>(&self) -> ReferenceModel<N> {
        self.joints::<N>().reference
    }
}

/// `r` that makes `target` the rest point of `q̈_r = Ar1 q_r + Ar2 q̇_r + Br1 r`:
/// `Br1 r = −Ar1 target` (NaN when `Br1` is singular; validation refuses that).
fn target_input<const N: usize>(
    ar1: &SMatrix<f64, N, N>,
    br1: &SMatrix<f64, N, N>,
    target: &SVector<f64, N>,
) -> SVector<f64, N> {
    crate::numerics::lu_solve(br1, &(-ar1 * target)).unwrap_or_else(|| SVector::repeat(f64::NAN))
}
