//! URDF arms in the terms the scenario, the plant and Chapter 4's nominal model use: the one
//! seam between [`crate::dynamics`] (the rigid-body algorithms) and the rest of tsm-rt.

use std::path::Path;

use nalgebra::{SMatrix, SVector};

use crate::arm::ArmDynamics;
use crate::scenario::PlantConfig;

/// A URDF arm of `N` joints (placeholder until the dynamics module lands).
#[derive(Debug, Clone, PartialEq)]
pub struct RigidArm<const N: usize> {
    _never: (),
}

impl<const N: usize> RigidArm<N> {
    /// The same arm with every mass and inertia scaled by `factor`.
    pub fn scaled(self, _factor: f64) -> Self {
        self
    }
}

impl<const N: usize> ArmDynamics<N> for RigidArm<N> {
    fn mass_matrix(&self, _q: &SVector<f64, N>) -> SMatrix<f64, N, N> {
        SMatrix::identity()
    }
    fn bias(&self, _q: &SVector<f64, N>, _qd: &SVector<f64, N>) -> SVector<f64, N> {
        SVector::zeros()
    }
}

/// The arm `plant` describes (armature, locks, gravity), read from `path`.
pub fn rigid_arm_for<const N: usize>(path: &Path, _plant: &PlantConfig) -> Result<RigidArm<N>, String> {
    Err(format!("{}: URDF plants are not built in yet", path.display()))
}
