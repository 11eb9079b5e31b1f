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
//! * The run-time DOF is dispatched to `N` with [`with_dof!`](tsm_core::with_dof) ([`tsm_core::dof`]).
//! * It implements [`crate::arm::ArmDynamics`]: `mass_matrix` is the CRBA, `bias` is `h`, and
//!   `acceleration` is the ABA.
//!
//! Conventions (those of Pinocchio and of the golden records in `tests/data/robots/`):
//! `q, v, a, τ` base to tip; the armature `J` adds `diag(J)` to `M`, `J a` to the RNEA, `J` to
//! the ABA's `Dᵢ` and `½ Σ J v²` to the kinetic energy; the potential energy is
//! `−Σ mᵢ gravity·cᵢ(q)` over the moving bodies, zero at the world origin.
//!
//! ```
//! use tsm_model::dynamics::{Chain, ChainOptions, RigidArm};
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

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{SMatrix, SVector};

    /// A 4-DOF chain with what the golden robots lack: general and negative axes, a prismatic
    /// joint, rotated origins and inertial frames, off-diagonal inertias, a massive fixed link
    /// in the middle and a locked joint.
    const URDF: &str = r#"<robot name="test4">
      <link name="world"/>
      <joint name="fix0" type="fixed"><parent link="world"/><child link="base"/><origin xyz="0.1 0.2 0.3" rpy="0.1 0.2 0.3"/></joint>
      <link name="base"><inertial><mass value="7"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
      <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.4" rpy="0.3 -0.2 0.5"/>
        <axis xyz="0.3 -0.5 0.8"/><limit lower="-2" upper="2" effort="50" velocity="3"/></joint>
      <link name="l1"><inertial><origin xyz="0.05 0.1 0.2" rpy="0.4 0.1 -0.3"/><mass value="2.5"/>
        <inertia ixx="0.04" ixy="0.002" ixz="-0.003" iyy="0.05" iyz="0.001" izz="0.03"/></inertial></link>
      <joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/><origin xyz="0.1 0 0.3" rpy="0 0.7 0"/>
        <axis xyz="1 0 0"/><limit lower="-0.5" upper="0.5" effort="100" velocity="1"/></joint>
      <link name="l2"><inertial><origin xyz="0.2 -0.05 0.0"/><mass value="1.5"/>
        <inertia ixx="0.02" ixy="0.001" ixz="0" iyy="0.03" iyz="-0.002" izz="0.025"/></inertial></link>
      <joint name="f2" type="fixed"><parent link="l2"/><child link="lump"/><origin xyz="0.3 0.1 0" rpy="1.0 0 0.2"/></joint>
      <link name="lump"><inertial><origin xyz="0 0 0.05"/><mass value="0.8"/>
        <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
      <joint name="jl" type="revolute"><parent link="lump"/><child link="l3"/><origin xyz="0 0.2 0"/>
        <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="5" velocity="3"/></joint>
      <link name="l3"><inertial><origin xyz="0.1 0 0"/><mass value="0.6"/>
        <inertia ixx="0.003" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.005"/></inertial></link>
      <joint name="j3" type="continuous"><parent link="l3"/><child link="l4"/><origin xyz="0.25 0 0" rpy="0 0 0.4"/>
        <axis xyz="0 0 -1"/></joint>
      <link name="l4"><inertial><origin xyz="0.1 0.02 0"/><mass value="0.9"/>
        <inertia ixx="0.006" ixy="0.0005" ixz="0" iyy="0.007" iyz="0" izz="0.004"/></inertial></link>
      <joint name="j4" type="revolute"><parent link="l4"/><child link="l5"/><origin xyz="0.2 0 0" rpy="-0.5 0 0"/>
        <axis xyz="-1 0 0"/><limit lower="-2" upper="2" effort="5" velocity="3"/></joint>
      <link name="l5"><inertial><origin xyz="0.05 0.05 0.05"/><mass value="0.4"/>
        <inertia ixx="0.002" ixy="0" ixz="0.0002" iyy="0.002" iyz="0" izz="0.001"/></inertial></link>
      <joint name="tool" type="fixed"><parent link="l5"/><child link="tcp"/><origin xyz="0 0 0.1"/></joint>
      <link name="tcp"/>
    </robot>"#;

    fn opts(lock: &[(&str, f64)]) -> ChainOptions {
        ChainOptions {
            armature: None,
            lock: lock.iter().map(|(n, v)| (n.to_string(), *v)).collect(),
            gravity: [0.3, -0.2, -9.81],
        }
    }

    fn arm5() -> RigidArm<5> {
        let mut chain = Chain::from_urdf_str(URDF, &opts(&[])).unwrap();
        for (j, a) in chain.joints.iter_mut().zip([0.1, 0.0, 0.2, 0.05, 0.3]) {
            j.armature = a;
        }
        RigidArm::from_chain(&chain).unwrap()
    }

    fn state() -> (SVector<f64, 5>, SVector<f64, 5>, SVector<f64, 5>) {
        (
            SVector::from([0.4, -0.2, 1.1, -0.7, 0.9]),
            SVector::from([0.8, -0.5, 1.3, 0.6, -1.1]),
            SVector::from([2.0, -1.0, 0.5, 3.0, -2.5]),
        )
    }

    #[test]
    fn the_chain_has_the_expected_shape() {
        let chain = Chain::from_urdf_str(URDF, &opts(&[])).unwrap();
        assert_eq!(chain.joint_names(), ["j1", "j2", "jl", "j3", "j4"]);
        assert_eq!(chain.joints[1].kind, JointKind::Prismatic);
        assert_eq!(chain.joints[3].kind, JointKind::Continuous);
        assert_eq!(chain.joints[3].limits.lower, f64::NEG_INFINITY);
        assert_eq!(chain.joints[3].limits.effort, f64::INFINITY);
        assert_eq!(chain.world_mass, 7.0);
        assert!((chain.joints[1].inertia.m - 2.3).abs() < 1e-15, "lump merged into l2");
        assert_eq!(chain.joints[1].links, ["l2", "lump"]);
        let arm = arm5();
        assert_eq!(arm.bodies[0].axis_kind, AxisKind::General);
        assert_eq!((arm.bodies[3].axis_kind, arm.bodies[3].axis_sign), (AxisKind::Z, -1.0));
        assert_eq!((arm.bodies[4].axis_kind, arm.bodies[4].axis_sign), (AxisKind::X, -1.0));
    }

    /// RNEA, CRBA, ABA, h, g and the energies agree with each other.
    #[test]
    fn the_algorithms_are_consistent() {
        let arm = arm5();
        let (q, v, tau) = state();
        let m = arm.crba(&q);
        let h = arm.bias(&q, &v);
        let g = arm.gravity(&q);
        assert!((m - m.transpose()).amax() == 0.0);
        // Columns of M from the RNEA.
        for j in 0..5 {
            let col = arm.rnea(&q, &SVector::zeros(), &SVector::from_fn(|i, _| (i == j) as u8 as f64)) - g;
            assert!((col - m.column(j)).amax() < 1e-12, "column {j}");
        }
        assert!((arm.rnea(&q, &v, &SVector::zeros()) - h).amax() < 1e-12);
        assert!((arm.rnea(&q, &SVector::zeros(), &SVector::zeros()) - g).amax() < 1e-12);
        let qdd = arm.aba(&q, &v, &tau);
        assert!((arm.rnea(&q, &v, &qdd) - tau).amax() < 1e-11);
        assert!((m * qdd + h - tau).amax() < 1e-11);
        assert!((arm.kinetic_energy(&q, &v) - 0.5 * v.dot(&(m * v))).abs() < 1e-12);
    }

    /// g = ∂V/∂q, and C(q, v) v = Ṁ v − ½ ∂(vᵀ M v)/∂q (finite differences).
    #[test]
    fn gravity_and_coriolis_come_from_the_energies() {
        let arm = arm5();
        let (q, v, _) = state();
        let eps = 1e-6;
        let g = arm.gravity(&q);
        let c = arm.bias(&q, &v) - g;
        let mut mdot = SMatrix::<f64, 5, 5>::zeros();
        let mut grad_t = SVector::<f64, 5>::zeros();
        for i in 0..5 {
            let mut dq = SVector::<f64, 5>::zeros();
            dq[i] = eps;
            let dv = (arm.potential_energy(&(q + dq)) - arm.potential_energy(&(q - dq))) / (2.0 * eps);
            assert!((dv - g[i]).abs() < 1e-7, "g[{i}]: {} vs {dv}", g[i]);
            let dm = (arm.crba(&(q + dq)) - arm.crba(&(q - dq))) / (2.0 * eps);
            mdot += dm * v[i];
            grad_t[i] = 0.5 * v.dot(&(dm * v));
        }
        let want = mdot * v - grad_t;
        assert!((c - want).amax() < 1e-7, "{c} vs {want}");
    }

    /// The specialised rotations of unit axes equal the general Rodrigues form.
    #[test]
    fn unit_axes_equal_the_general_form() {
        let arm = arm5();
        let mut general = arm.clone();
        for b in &mut general.bodies {
            b.axis_kind = AxisKind::General;
            b.axis_sign = 1.0;
        }
        let (q, v, tau) = state();
        assert!((arm.crba(&q) - general.crba(&q)).amax() < 1e-13);
        assert!((arm.rnea(&q, &v, &tau) - general.rnea(&q, &v, &tau)).amax() < 1e-12);
        assert!((arm.aba(&q, &v, &tau) - general.aba(&q, &v, &tau)).amax() < 1e-11);
        for kind in [AxisKind::X, AxisKind::Y, AxisKind::Z] {
            let mut a = arm.clone();
            a.bodies[2].axis = match kind {
                AxisKind::X => spatial::V3::x(),
                AxisKind::Y => spatial::V3::y(),
                _ => spatial::V3::z(),
            };
            a.bodies[2].axis_kind = kind;
            a.bodies[2].axis_sign = 1.0;
            a.bodies[2].axis_index = kind as usize;
            let mut b = a.clone();
            b.bodies[2].axis_kind = AxisKind::General;
            assert!((a.crba(&q) - b.crba(&q)).amax() < 1e-13, "{kind:?}");
            assert!((a.rnea(&q, &v, &tau) - b.rnea(&q, &v, &tau)).amax() < 1e-12, "{kind:?}");
            assert!((a.aba(&q, &v, &tau) - b.aba(&q, &v, &tau)).amax() < 1e-11, "{kind:?}");
        }
    }

    /// A joint locked at a value is the full arm held at that value.
    #[test]
    fn a_locked_joint_is_the_arm_held_there() {
        let full = RigidArm::<5>::from_chain(&Chain::from_urdf_str(URDF, &opts(&[])).unwrap()).unwrap();
        let locked = RigidArm::<4>::from_chain(&Chain::from_urdf_str(URDF, &opts(&[("jl", 0.7)])).unwrap()).unwrap();
        let q4 = SVector::from([0.4, -0.2, -0.7, 0.9]);
        let q5 = SVector::from([0.4, -0.2, 0.7, -0.7, 0.9]);
        let keep = [0, 1, 3, 4];
        let (m4, m5) = (locked.crba(&q4), full.crba(&q5));
        let (g4, g5) = (locked.gravity(&q4), full.gravity(&q5));
        for (a, &i) in keep.iter().enumerate() {
            assert!((g4[a] - g5[i]).abs() < 1e-12);
            for (b, &j) in keep.iter().enumerate() {
                assert!((m4[(a, b)] - m5[(i, j)]).abs() < 1e-12);
            }
        }
        assert!((locked.potential_energy(&q4) - full.potential_energy(&q5)).abs() < 1e-12);
        // A locked prismatic joint too.
        let lp = RigidArm::<4>::from_chain(&Chain::from_urdf_str(URDF, &opts(&[("j2", 0.2)])).unwrap()).unwrap();
        let q5 = SVector::from([0.4, 0.2, 0.7, -0.7, 0.9]);
        let q4 = SVector::from([0.4, 0.7, -0.7, 0.9]);
        assert!((lp.potential_energy(&q4) - full.potential_energy(&q5)).abs() < 1e-12);
    }

    #[test]
    fn the_nominal_model_scales_masses_not_armature() {
        let arm = arm5();
        let nominal = arm.with_mass_scale(0.8);
        let (q, v, _) = state();
        let arm_j = SMatrix::<f64, 5, 5>::from_diagonal(&SVector::from([0.1, 0.0, 0.2, 0.05, 0.3]));
        assert!(((nominal.crba(&q) - arm_j) - (arm.crba(&q) - arm_j) * 0.8).amax() < 1e-13);
        assert!((nominal.bias(&q, &v) - arm.bias(&q, &v) * 0.8).amax() < 1e-12);
        let chain = Chain::from_urdf_str(URDF, &opts(&[])).unwrap();
        assert!((chain.with_mass_scale(0.8).moving_mass() - 0.8 * chain.moving_mass()).abs() < 1e-12);
    }

    #[test]
    fn with_dof_dispatches_1_to_7() {
        fn n<const N: usize>() -> usize {
            N
        }
        for dof in 0..=8 {
            let got = tsm_core::with_dof!(dof, K => n::<K>(), else 0);
            assert_eq!(got, if (1..=tsm_core::dof::MAX_DOF).contains(&dof) { dof } else { 0 });
        }
    }
}
