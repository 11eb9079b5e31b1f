//! URDF arms in the terms the scenario, the plant and Chapter 4's nominal model use: the one
//! seam between [`crate::dynamics`] (URDF chains and the rigid-body algorithms) and the
//! scenario's `[plant]` keys (`urdf`, `armature`, `lock`, `gravity`).

use std::path::Path;

use crate::dynamics::{Chain, ChainOptions};
use crate::scenario::{PerJoint, PlantConfig};

pub use crate::dynamics::RigidArm;

/// The chain of the URDF at `path` with `plant`'s locks and gravity; `armature` is applied
/// when `with_armature` (its length is checked by the scenario's validation, which first reads
/// the chain without it to learn the DOF).
pub fn load_chain(path: &Path, plant: &PlantConfig, with_armature: bool) -> Result<Chain, String> {
    let mut opts = ChainOptions {
        armature: None,
        lock: plant.lock.iter().map(|(k, v)| (k.clone(), *v)).collect(),
        gravity: plant.gravity.vector(),
    };
    let chain = Chain::from_urdf_file(path, &opts).map_err(|e| e.to_string())?;
    match (&plant.armature, with_armature) {
        (Some(a), true) => {
            opts.armature = Some(match a {
                PerJoint::Same(v) => vec![*v; chain.dof()],
                PerJoint::Each(v) => v.clone(),
            });
            Chain::from_urdf_file(path, &opts).map_err(|e| e.to_string())
        }
        _ => Ok(chain),
    }
}

/// The const-generic arm of the URDF at `path` as `plant` describes it (armature, locks,
/// gravity).
pub fn rigid_arm_for<const N: usize>(path: &Path, plant: &PlantConfig) -> Result<RigidArm<N>, String> {
    RigidArm::from_chain(&load_chain(path, plant, true)?).map_err(|e| e.to_string())
}
