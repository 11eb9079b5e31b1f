//! The counting allocator shows that the URDF arm's algorithms allocate nothing per call, for
//! N = 6 (UR5) and N = 7 (Panda), and for the `ArmDynamics` seam the laws and plants use.

use nalgebra::SVector;
use tsm_model::arm::ArmDynamics;
use tsm_model::dynamics::{ChainOptions, RigidArm};
use tsm_tests::{count_allocations as count, root};

fn calls_allocate_nothing<const N: usize>(urdf: &str, lock: &[&str]) {
    let opts = ChainOptions { lock: lock.iter().map(|n| (n.to_string(), 0.0)).collect(), ..Default::default() };
    let arm = RigidArm::<N>::from_urdf_file(root().join(urdf), &opts).unwrap();
    let nominal = arm.with_mass_scale(0.8);
    let q = SVector::<f64, N>::from_fn(|i, _| 0.1 * i as f64 - 0.3);
    let v = SVector::<f64, N>::from_fn(|i, _| 0.2 - 0.05 * i as f64);
    let a = SVector::<f64, N>::from_fn(|i, _| 1.0 + i as f64);
    let n = count(|| {
        for k in 0..100 {
            let s = k as f64 * 1e-3;
            let qk = q.add_scalar(s);
            std::hint::black_box(arm.rnea(&qk, &v, &a));
            std::hint::black_box(arm.crba(&qk));
            std::hint::black_box(arm.aba(&qk, &v, &a));
            std::hint::black_box(arm.bias(&qk, &v));
            std::hint::black_box(arm.gravity(&qk));
            std::hint::black_box(arm.kinetic_energy(&qk, &v) + arm.potential_energy(&qk));
            std::hint::black_box(nominal.mass_matrix(&qk));
            std::hint::black_box(ArmDynamics::bias(&nominal, &qk, &v));
            std::hint::black_box(nominal.acceleration(&qk, &v, &a));
        }
    });
    assert_eq!(n, 0, "{urdf}: {n} allocations");
}

#[test]
fn ur5_dynamics_allocate_nothing() {
    // The counter sees allocations.
    assert_eq!(
        count(|| {
            std::hint::black_box(vec![1_u8]);
        }),
        1
    );
    calls_allocate_nothing::<6>("robots/ur5/ur5_robot.urdf", &[]);
}

#[test]
fn panda_dynamics_allocate_nothing() {
    calls_allocate_nothing::<7>("robots/panda/panda.urdf", &["panda_finger_joint1", "panda_finger_joint2"]);
}
