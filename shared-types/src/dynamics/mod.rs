//! Rigid-body dynamics of serial chains from URDF, in Featherstone's spatial-vector form
//! (*Rigid Body Dynamics Algorithms*, 2008).
//!
//! * [`Chain`] loads a URDF ([`Chain::from_urdf_file`], [`Chain::from_urdf_str`]) into a
//!   dynamic-size description: the moving joints base → tip, with fixed joints merged and locked
//!   joints folded in, their limits, the bodies' inertias, armature and gravity. Errors are one
//!   enum, [`UrdfError`]; the rules are in [`urdf`].
//! * [`RigidArm<N>`] is built once from a `Chain` with exactly `N` moving joints. It is
//!   immutable (Pinocchio's *model*); every algorithm keeps its scratch on the stack (the *data*)
//!   and allocates nothing:
//!   [`RigidArm::rnea`] (inverse dynamics), [`RigidArm::crba`] (`M(q)`), [`RigidArm::aba`]
//!   (forward dynamics), [`RigidArm::bias`] (`h = C(q, v) v + g(q)`), [`RigidArm::gravity`]
//!   (`g(q)`), [`RigidArm::kinetic_energy`], [`RigidArm::potential_energy`].
//! * It implements [`crate::arm::ArmDynamics`]: `mass_matrix` is the CRBA, `bias` is `h`, and
//!   `acceleration` is the ABA.
//!
//! Conventions (those of Pinocchio and of the golden records in `tests/data/robots/`):
//! `q, v, a, τ` base to tip; the armature `J` adds `diag(J)` to `M`, `J a` to the RNEA, `J` to
//! the ABA's `Dᵢ` and `½ Σ J v²` to the kinetic energy; the potential energy is
//! `−Σ mᵢ gravity·cᵢ(q)` over the moving bodies, zero at the world origin.
//!
//! ```
//! use shared_types::dynamics::{Chain, ChainOptions, RigidArm};
//! use nalgebra::SVector;
//! let urdf = r#"<robot name="pendulum">
//!   <link name="base"/>
//!   <joint name="j" type="revolute"><parent link="base"/><child link="bob"/>
//!     <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="10" velocity="5"/></joint>
//!   <link name="bob"><inertial><origin xyz="0 0 -1"/><mass value="2"/>
//!     <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
//! </robot>"#;
//! let chain = Chain::from_urdf_str(urdf, &ChainOptions::default()).unwrap();
//! let arm = RigidArm::<1>::from_chain(&chain).unwrap();
//! let m = arm.crba(&SVector::from([0.3]));
//! assert!((m[(0, 0)] - 2.0).abs() < 1e-12); // m l²
//! ```

mod aba;
mod arm;
mod crba;
mod energy;
mod rnea;
pub mod spatial;
pub mod urdf;

pub use arm::{AxisKind, Body, RigidArm};
pub use urdf::{Chain, ChainJoint, ChainOptions, JointKind, JointLimits, LinkInfo, UrdfError, DEFAULT_GRAVITY};

/// The largest DOF that [`with_dof!`](crate::with_dof) dispatches.
pub const MAX_DOF: usize = 7;

/// Runs `$body` with the const `$n` set to the runtime DOF `$dof` (1..=7), else `$fallback`.
///
/// ```
/// fn zeros<const N: usize>() -> usize { nalgebra::SVector::<f64, N>::zeros().len() }
/// let dof = 6;
/// let len = shared_types::with_dof!(dof, N => zeros::<N>(), else 0);
/// assert_eq!(len, 6);
/// ```
#[macro_export]
macro_rules! with_dof {
    ($dof:expr, $n:ident => $body:expr, else $fallback:expr) => {
        match $dof {
            1 => {
                const $n: usize = 1;
                $body
            }
            2 => {
                const $n: usize = 2;
                $body
            }
            3 => {
                const $n: usize = 3;
                $body
            }
            4 => {
                const $n: usize = 4;
                $body
            }
            5 => {
                const $n: usize = 5;
                $body
            }
            6 => {
                const $n: usize = 6;
                $body
            }
            7 => {
                const $n: usize = 7;
                $body
            }
            _ => $fallback,
        }
    };
}
