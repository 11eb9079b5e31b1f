//! Any arm: the URDF plant and both laws for N joints, through the per-tick nodes that
//! `simulate`, lockstep and real time share.

use controller_proc::{Answer, ControllerNode};
use nalgebra::{SVector, Vector2};
use plant_proc::{JointState, Planar2LinkPlant, PlantModel, PlantNode, UrdfPlant};
use supervisor::output::summary::Summary;
use tsm_model::arm::{ArmDynamics, Planar2LinkArm, TwoLinkParams};
use tsm_model::scenario::{Scenario, ScenarioError};
use tsm_model::urdf_arm::rigid_arm_for;
use tsm_tests::{root, scenario};

fn summary<const N: usize>(s: &Scenario, name: &str) -> Summary {
    let trace = supervisor::simulate::run::<N>(s);
    Summary::of(&trace, name, "simulate")
}

/// The shipped boundary-layer scenarios track to < 0.01 rad after 2 s on every joint with no
/// safety stop; the switching variants are reported.
#[test]
fn both_laws_track_ur5_and_panda() {
    for name in ["ur5_ch3", "ur5_ch4", "panda_ch3", "panda_ch4"] {
        for variant in ["_bl", ""] {
            let file = format!("robots/{name}{variant}");
            let s = scenario(&file);
            let sum = match s.dof() {
                6 => summary::<6>(&s, &file),
                7 => summary::<7>(&s, &file),
                d => panic!("{file}: {d} joints"),
            };
            let e = sum.max_abs_error_after_2s.clone().expect("8 s run");
            eprintln!(
                "{file}: max|e| after 2 s {:?} rad, max|u| {:?} N·m, saturated ticks {}, safety stop {:?}",
                e, sum.max_abs_torque, sum.saturation_ticks, sum.safety_stop
            );
            if variant == "_bl" {
                assert!(sum.safety_stop.is_none(), "{file}: {:?}", sum.safety_stop);
                assert_eq!(e.len(), s.dof());
                assert!(e.iter().all(|v| *v < 0.01), "{file}: max|e| after 2 s {e:?}");
            }
        }
    }
}

/// With armature 5, 5 the URDF two-link is the standard arm: M and h to rounding, and a 1 s RK4
/// trajectory under the same torque through the two plant models.
#[test]
fn urdf_two_link_is_planar_2link() {
    let mut s = Scenario::default();
    s.plant.armature = Some(tsm_model::scenario::PerJoint::Each(vec![5.0, 5.0]));
    let urdf = root().join("robots/twolink/twolink.urdf");
    let arm = rigid_arm_for::<2>(&urdf, &s.plant).unwrap();
    let planar = Planar2LinkArm { params: TwoLinkParams::THESIS };
    for (q, qd) in [([0.3, 1.1], [-0.7, 1.9]), ([-2.0, 0.4], [3.0, -1.0]), ([0.2, 2.0], [0.0, 0.0])] {
        let (q, qd) = (Vector2::from(q), Vector2::from(qd));
        let dm = (arm.mass_matrix(&q) - planar.mass_matrix(&q)).abs().max();
        let dh = (arm.bias(&q, &qd) - planar.bias(&q, &qd)).abs().max();
        assert!(dm < 1e-12 && dh < 1e-12, "M {dm:e}, h {dh:e}");
    }
    let dt = 1e-3;
    let mut a = UrdfPlant::new(arm, dt, 1);
    let mut b = Planar2LinkPlant::new(TwoLinkParams::THESIS, dt, 1);
    let mut xa = JointState { q: Vector2::new(0.2, 2.0), qd: Vector2::zeros() };
    let mut xb = xa;
    let mut worst = 0.0_f64;
    for k in 0..1000 {
        let u = Vector2::new(3.0 * (k as f64 * 0.01).sin(), -2.0);
        xa = a.step(&xa, &u);
        xb = b.step(&xb, &u);
        worst = worst.max((xa.q - xb.q).abs().max()).max((xa.qd - xb.qd).abs().max());
    }
    eprintln!("URDF two-link vs planar-2link over 1 s of RK4: max difference {worst:e}");
    assert!(worst < 1e-12, "{worst:e}");
}

/// One tick of the nodes (the plant's state, the controller's answer, the plant's record and
/// step): zero heap allocations for N = 6 and 7.
#[test]
fn node_ticks_allocate_nothing_for_six_and_seven_joints() {
    fn ticks<const N: usize>(s: &Scenario, n: u64) -> usize {
        let mut plant = PlantNode::<N>::new(s).unwrap();
        let mut controller = ControllerNode::<N>::new(s, true, None).unwrap();
        for k in 0..2 {
            let state = plant.begin(k, 0, 0, false);
            if let Answer::Send { torque, .. } = controller.answer(&state, 0, || 0) {
                plant.offer(&torque, 0);
            }
            plant.finish(false);
        }
        tsm_tests::count_allocations(|| {
            for k in 2..n {
                let state = plant.begin(k, k, k, false);
                if let Answer::Send { torque, .. } = controller.answer(&state, k, || k) {
                    plant.offer(&torque, k);
                }
                std::hint::black_box(plant.finish(false));
            }
        })
    }
    let (ur5, panda) = (scenario("robots/ur5_ch4_bl"), scenario("robots/panda_ch3_bl"));
    assert_eq!(ticks::<6>(&ur5, 2000), 0);
    assert_eq!(ticks::<7>(&panda, 2000), 0);
    assert_eq!(ticks::<6>(&scenario("robots/ur5_ch3"), 500), 0);
    assert_eq!(ticks::<7>(&scenario("robots/panda_ch4"), 500), 0);
}

/// Per-joint keys are checked against the arm's DOF: the error names the key, the length
/// expected and the URDF. URDF-only keys are refused on a two-link model.
#[test]
fn per_joint_keys_are_checked_against_the_urdf() {
    let file = root().join("scenarios/robots/ur5_ch3.toml");
    let err = |set: &str| -> ScenarioError { Scenario::load(&file, &[set.to_string()]).unwrap_err() };
    for (set, key) in [
        ("plant.q0=[0.1, 0.2]", "plant.q0"),
        ("reference.target=[1, 2, 3]", "reference.target"),
        ("limits.torque_max=[1, 2, 3, 4, 5, 6, 7]", "limits.torque_max"),
        ("realtime.damping=[1, 2]", "realtime.damping"),
        ("plant.armature=[1, 1]", "plant.armature"),
        ("sliding.c1=[1, 1]", "sliding.c1"),
        ("ch4.k_gain=[[1, 2]]", "ch4.k_gain"),
    ] {
        let e = err(set);
        assert_eq!(e.key(), key, "{set}: {e}");
        let msg = e.to_string();
        assert!(msg.contains("ur5_robot.urdf") && msg.contains("expected"), "{set}: {msg}");
    }
    assert!(Scenario::load(&file, &["plant.q0=[0, 0, 0, 0, 0, 0]".into()]).is_ok());
    let e = err("plant.q0=[0, 0, 4, 0, 0, 0]");
    assert_eq!(e.key(), "plant.q0", "outside the elbow's ±π: {e}");
    let e = err("reference.kind=thesis");
    assert_eq!(e.key(), "reference.kind", "{e}");
    let e = Scenario::parse("[plant]\nmodel = \"urdf\"\n", std::path::Path::new("s.toml"), &[]).unwrap_err();
    assert_eq!(e.key(), "plant.urdf", "{e}");
    let e = Scenario::parse("[plant]\narmature = 1.0\n", std::path::Path::new("s.toml"), &[]).unwrap_err();
    assert_eq!(e.key(), "plant.armature", "{e}");
    let e = Scenario::load(&file, &["plant.urdf=/nonexistent.urdf".into()]).unwrap_err();
    assert_eq!(e.key(), "plant.urdf", "{e}");
    // The URDF's limits are the default envelope and torque limit.
    let s = scenario("robots/ur5_ch3");
    let j = s.joints::<6>();
    assert_eq!(j.torque_max, Some(SVector::<f64, 6>::from([150.0, 150.0, 150.0, 28.0, 28.0, 28.0])));
    assert_eq!(j.qd_max[3], 3.2);
    assert_eq!(j.q_max[2].to_string(), "3.14159265359", "the URDF elbow limit");
}

/// Chapter 4's nominal model from a second URDF: the plant's own URDF as `nominal_urdf` is the
/// same model as `nominal_mass_scale = 1`, to the last bit; the default scale 0.8 differs.
#[test]
fn a_second_urdf_as_the_nominal_model() {
    let file = root().join("scenarios/robots/ur5_ch4_bl.toml");
    let load = |set: &[&str]| {
        let mut v: Vec<String> = set.iter().map(|s| s.to_string()).collect();
        v.push("duration=1.0".into());
        supervisor::simulate::run::<6>(&Scenario::load(&file, &v).unwrap())
    };
    let same = load(&["ch4.nominal_urdf=\"../../robots/ur5/ur5_robot.urdf\""]);
    let scale1 = load(&["ch4.nominal_mass_scale=1.0"]);
    let default = load(&[]);
    let u = |t: &supervisor::simulate::Trace<6>| t.rows.iter().map(|r| r.u).collect::<Vec<_>>();
    assert_eq!(u(&same), u(&scale1));
    assert_ne!(u(&same), u(&default));
    let e = Scenario::load(&file, &["ch4.nominal_urdf=\"../../robots/panda/panda.urdf\"".into()]).unwrap_err();
    assert_eq!(e.key(), "ch4.nominal_urdf", "a 7-joint nominal URDF for a 6-joint plant: {e}");
}

/// `variant.adapt_first`: on a boundary-layer case the two orders differ by O(h), and they
/// agree as h → 0 (the difference halves with the tick).
#[test]
fn adapt_first_orders_differ_by_order_h() {
    let diff = |dt: f64| -> f64 {
        let mut a = scenario("standard/fig3_26");
        a.dt = dt;
        a.ticks = Some((1.0 / dt).round() as u64);
        let mut b = a.clone();
        a.variant.adapt_first = Some(true);
        b.variant.adapt_first = Some(false);
        let (ta, tb) = (supervisor::simulate::run::<2>(&a), supervisor::simulate::run::<2>(&b));
        ta.rows.iter().zip(&tb.rows).map(|(x, y)| (x.x.q - y.x.q).abs().max()).fold(0.0, f64::max)
    };
    let d: Vec<f64> = [2e-3, 1e-3, 5e-4].iter().map(|dt| diff(*dt)).collect();
    eprintln!("adapt_first true vs false, max |Δq| over 1 s at h = 2, 1, 0.5 ms: {d:?}");
    assert!(d.iter().all(|v| *v > 0.0), "the orders must differ: {d:?}");
    for w in d.windows(2) {
        let ratio = w[0] / w[1];
        assert!((1.6..2.5).contains(&ratio), "halving h should halve the difference: {d:?}");
    }
    // The appendix preset keeps the code's order.
    assert!(Scenario::default().law_variant().adapt_first);
}
