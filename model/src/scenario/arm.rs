//! The arm a scenario describes: its joint count and limits ([`ArmInfo`], resolved when the
//! scenario is loaded), and every per-joint value resolved for a const-generic `N`
//! ([`JointSetup`]).

use std::path::{Path, PathBuf};

use nalgebra::{SMatrix, SVector};

use super::{PlantConfig, PlantModelKind, ReferenceKind, Scenario};
use crate::reference::{LinearReference, ReferenceModel};

/// Where the arm comes from.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum ArmSource {
    /// One of the two-link arms of §3.4 (`thesis-appendix`, `planar-2link`).
    #[default]
    TwoLink,
    /// A serial chain read from this URDF file (absolute path).
    Urdf(PathBuf),
}

/// The arm's joint count, names and limits.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmInfo {
    /// Number of moving joints.
    pub dof: usize,
    /// Where the arm comes from.
    pub source: ArmSource,
    /// Joint names, base to tip.
    pub joint_names: Vec<String>,
    /// Lower position limits, rad or m (−∞ where none).
    pub q_lower: Vec<f64>,
    /// Upper position limits (+∞ where none).
    pub q_upper: Vec<f64>,
    /// Velocity limits (+∞ where none).
    pub velocity: Vec<f64>,
    /// Effort (torque or force) limits (+∞ where none).
    pub effort: Vec<f64>,
}

impl Default for ArmInfo {
    fn default() -> Self {
        Self::two_link()
    }
}

impl ArmInfo {
    /// The two-link arm of §3.4: two revolute joints without limits.
    pub fn two_link() -> Self {
        Self {
            dof: 2,
            source: ArmSource::TwoLink,
            joint_names: vec!["joint1".into(), "joint2".into()],
            q_lower: vec![f64::NEG_INFINITY; 2],
            q_upper: vec![f64::INFINITY; 2],
            velocity: vec![f64::INFINITY; 2],
            effort: vec![f64::INFINITY; 2],
        }
    }

    /// The arm of a URDF plant: the chain `plant` describes (armature, locks, gravity) read
    /// from `path`.
    pub fn from_urdf(path: &Path, plant: &PlantConfig) -> Result<Self, String> {
        let chain = crate::urdf_arm::load_chain(path, plant, false)?;
        let j = &chain.joints;
        Ok(Self {
            dof: j.len(),
            source: ArmSource::Urdf(path.to_path_buf()),
            joint_names: j.iter().map(|j| j.name.clone()).collect(),
            q_lower: j.iter().map(|j| j.limits.lower).collect(),
            q_upper: j.iter().map(|j| j.limits.upper).collect(),
            velocity: j.iter().map(|j| j.limits.velocity).collect(),
            effort: j.iter().map(|j| j.limits.effort).collect(),
        })
    }

    /// How error messages name the arm.
    pub fn describe(&self) -> String {
        match &self.source {
            ArmSource::TwoLink => "the two-link arm".to_string(),
            ArmSource::Urdf(p) => p.file_name().map_or_else(|| p.display().to_string(), |f| f.to_string_lossy().into()),
        }
    }

    /// The URDF file, for a URDF arm.
    pub fn urdf(&self) -> Option<&Path> {
        match &self.source {
            ArmSource::Urdf(p) => Some(p),
            ArmSource::TwoLink => None,
        }
    }
}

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
    /// The reference kind in force (`thesis` for the two-link models, `linear` for URDF arms,
    /// unless given).
    pub fn reference_kind(&self) -> ReferenceKind {
        self.reference.kind.unwrap_or(if self.plant.model == PlantModelKind::Urdf {
            ReferenceKind::Linear
        } else {
            ReferenceKind::Thesis
        })
    }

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
        let or_arm = |given: &Option<super::PerJoint>, arm_value: &[f64]| {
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

    /// The arm's joint count.
    pub fn dof(&self) -> usize {
        self.arm.dof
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
