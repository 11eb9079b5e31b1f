//! URDF arms in the terms the plant and Chapter 4's nominal model use: the const-generic
//! [`RigidArm`] of the chain that a scenario's `[plant]` keys (`urdf`, `armature`, `lock`,
//! `gravity`) describe ([`PlantConfig::urdf_chain`]).

use std::path::Path;

use crate::dynamics::UrdfError;
use crate::scenario::PlantConfig;

pub use crate::dynamics::RigidArm;

/// The const-generic arm of the URDF at `path` as `plant` describes it (armature, locks,
/// gravity); an error when the URDF cannot be read or has not `N` moving joints.
pub fn rigid_arm_for<const N: usize>(path: &Path, plant: &PlantConfig) -> Result<RigidArm<N>, UrdfError> {
    RigidArm::from_chain(&plant.urdf_chain(path, true)?)
}
