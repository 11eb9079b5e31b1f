//! The URDF rigid-body dynamics against Pinocchio 4.1.0's golden records
//! (`tests/data/robots/*.json`, conventions in `robots/README.md` and the records' headers), the
//! thesis's two-link arm, energy conservation, and the URDF errors.

use nalgebra::{SMatrix, SVector, Vector2};
use serde_json::Value;
use tsm_model::arm::{ArmDynamics, Planar2LinkArm, TwoLinkParams};
use tsm_model::dynamics::{Chain, ChainOptions, JointKind, RigidArm, UrdfError};
use tsm_tests::root;

fn golden(name: &str) -> Value {
    let path = root().join("tests/data/robots").join(format!("{name}.json"));
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn vector<const N: usize>(v: &Value) -> SVector<f64, N> {
    SVector::from_column_slice(&floats(v))
}

/// The options a golden file was made with: its armature and locked joints.
fn options(doc: &Value) -> ChainOptions {
    let names = doc["locked_joints"].as_array().unwrap();
    let values = floats(&doc["locked_positions"]);
    ChainOptions {
        armature: Some(floats(&doc["armature"])),
        lock: names.iter().map(|n| n.as_str().unwrap().to_string()).zip(values).collect(),
        gravity: floats(&doc["gravity"]).try_into().unwrap(),
    }
}

fn check(what: &str, k: usize, got: f64, want: f64, tol: f64) {
    assert!(
        (got - want).abs() <= tol * (1.0 + want.abs()),
        "record {k}: {what}: {got:e} vs {want:e} (diff {:e})",
        (got - want).abs()
    );
}

/// Every record: M, h, g, rnea and the energies within 1e-12·(1+|ref|), aba within
/// 1e-10·(1+|ref|). Returns the largest relative error seen for M/h/g/rnea/energies and aba.
fn matches_golden<const N: usize>(name: &str, urdf: &str) -> (f64, f64) {
    let doc = golden(name);
    let chain = Chain::from_urdf_file(root().join(urdf), &options(&doc)).unwrap();
    let names: Vec<&str> = doc["joint_names"].as_array().unwrap().iter().map(|n| n.as_str().unwrap()).collect();
    assert_eq!(chain.joint_names(), names);
    let arm = RigidArm::<N>::from_chain(&chain).unwrap();
    let records = doc["records"].as_array().unwrap();
    assert_eq!(records.len(), 64);
    let (mut worst, mut worst_aba) = (0.0_f64, 0.0_f64);
    let rel = |g: f64, w: f64| (g - w).abs() / (1.0 + w.abs());
    for (k, r) in records.iter().enumerate() {
        let (q, v, a, tau) = (vector::<N>(&r["q"]), vector::<N>(&r["v"]), vector::<N>(&r["a"]), vector::<N>(&r["tau"]));
        let m: SMatrix<f64, N, N> = arm.crba(&q);
        for (i, row) in r["M"].as_array().unwrap().iter().enumerate() {
            for (j, want) in floats(row).into_iter().enumerate() {
                check(&format!("M[{i}][{j}]"), k, m[(i, j)], want, 1e-12);
                worst = worst.max(rel(m[(i, j)], want));
            }
        }
        for (key, got) in [("h", arm.bias(&q, &v)), ("g", arm.gravity(&q)), ("rnea", arm.rnea(&q, &v, &a))] {
            for (i, want) in floats(&r[key]).into_iter().enumerate() {
                check(&format!("{key}[{i}]"), k, got[i], want, 1e-12);
                worst = worst.max(rel(got[i], want));
            }
        }
        let qdd = arm.aba(&q, &v, &tau);
        for (i, want) in floats(&r["aba"]).into_iter().enumerate() {
            check(&format!("aba[{i}]"), k, qdd[i], want, 1e-10);
            worst_aba = worst_aba.max(rel(qdd[i], want));
        }
        for (key, got) in [("kinetic", arm.kinetic_energy(&q, &v)), ("potential", arm.potential_energy(&q))] {
            let want = r[key].as_f64().unwrap();
            check(key, k, got, want, 1e-12);
            worst = worst.max(rel(got, want));
        }
    }
    eprintln!("{name}: worst relative error {worst:.2e} (M, h, g, rnea, energies), {worst_aba:.2e} (aba)");
    (worst, worst_aba)
}

#[test]
fn ur5_matches_pinocchio_records() {
    matches_golden::<6>("ur5", "robots/ur5/ur5_robot.urdf");
}

#[test]
fn panda_matches_pinocchio_records() {
    matches_golden::<7>("panda", "robots/panda/panda.urdf");
}

#[test]
fn twolink_with_armature_matches_pinocchio_records() {
    matches_golden::<2>("twolink", "robots/twolink/twolink.urdf");
}

fn twolink_urdf() -> RigidArm<2> {
    let opts = ChainOptions { armature: Some(vec![5.0, 5.0]), ..ChainOptions::default() };
    RigidArm::from_urdf_file(root().join("robots/twolink/twolink.urdf"), &opts).unwrap()
}

fn rk4<A: ArmDynamics<2>>(arm: &A, q: &mut Vector2<f64>, qd: &mut Vector2<f64>, u: &Vector2<f64>, h: f64) {
    let f = |q: &Vector2<f64>, qd: &Vector2<f64>| (*qd, arm.acceleration(q, qd, u));
    let (k1q, k1v) = f(q, qd);
    let (k2q, k2v) = f(&(*q + k1q * (h / 2.0)), &(*qd + k1v * (h / 2.0)));
    let (k3q, k3v) = f(&(*q + k2q * (h / 2.0)), &(*qd + k2v * (h / 2.0)));
    let (k4q, k4v) = f(&(*q + k3q * h), &(*qd + k3v * h));
    *q += (k1q + k2q * 2.0 + k3q * 2.0 + k4q) * (h / 6.0);
    *qd += (k1v + k2v * 2.0 + k3v * 2.0 + k4v) * (h / 6.0);
}

/// With armature 5, 5 the URDF two-link is the thesis's planar two-link arm: M and h to
/// rounding, and a 1 s RK4 trajectory under the same torque.
#[test]
fn twolink_urdf_equals_planar_2link() {
    let urdf = twolink_urdf();
    let planar = Planar2LinkArm { params: TwoLinkParams::THESIS };
    let mut worst = 0.0_f64;
    for k in 0..200 {
        let t = k as f64 * 0.37;
        let q = Vector2::new(3.0 * t.sin(), 2.5 * (1.3 * t).cos());
        let qd = Vector2::new(4.0 * (0.7 * t).cos(), -3.0 * (0.4 * t).sin());
        let (m1, m2) = (urdf.mass_matrix(&q), planar.mass_matrix(&q));
        let (h1, h2) = (ArmDynamics::bias(&urdf, &q, &qd), planar.bias(&q, &qd));
        for i in 0..2 {
            for j in 0..2 {
                let e = (m1[(i, j)] - m2[(i, j)]).abs() / (1.0 + m2[(i, j)].abs());
                assert!(e < 1e-12, "M[{i}][{j}] at {q:?}: {} vs {}", m1[(i, j)], m2[(i, j)]);
                worst = worst.max(e);
            }
            let e = (h1[i] - h2[i]).abs() / (1.0 + h2[i].abs());
            assert!(e < 1e-12, "h[{i}] at {q:?}, {qd:?}: {} vs {}", h1[i], h2[i]);
            worst = worst.max(e);
        }
        let e = (urdf.energy(&q, &qd) - planar.energy(&q, &qd)).abs();
        assert!(e < 1e-12 * (1.0 + planar.energy(&q, &qd).abs()), "energy at {q:?}");
    }
    eprintln!("two-link: worst relative M/h difference {worst:.2e}");

    // 1 s of RK4 at 1 ms under the same torque.
    let (mut qa, mut va) = (Vector2::new(0.4, 1.8), Vector2::zeros());
    let (mut qb, mut vb) = (qa, va);
    let mut dev = 0.0_f64;
    for k in 0..1000 {
        let t = k as f64 * 1e-3;
        let u = Vector2::new(20.0 * (3.0 * t).sin(), -15.0 * (2.0 * t).cos());
        rk4(&urdf, &mut qa, &mut va, &u, 1e-3);
        rk4(&planar, &mut qb, &mut vb, &u, 1e-3);
        dev = dev.max((qa - qb).amax()).max((va - vb).amax());
    }
    eprintln!("two-link: 1 s RK4, max |Δq|, |Δq̇| = {dev:.2e}");
    assert!(dev < 1e-12, "trajectories differ by {dev:e}");
}

/// Total energy of the unforced arm (u = 0, no damping) under classic RK4.
fn energy_drift<const N: usize>(arm: &RigidArm<N>, q0: SVector<f64, N>, dt: f64, seconds: f64) -> f64 {
    let (mut q, mut v) = (q0, SVector::<f64, N>::zeros());
    let u = SVector::<f64, N>::zeros();
    let e0 = arm.energy(&q, &v);
    let scale = e0.abs().max(1.0);
    let f = |q: &SVector<f64, N>, v: &SVector<f64, N>| (*v, arm.aba(q, v, &u));
    let mut worst = 0.0_f64;
    let steps = (seconds / dt).round() as usize;
    for _ in 0..steps {
        let (k1q, k1v) = f(&q, &v);
        let (k2q, k2v) = f(&(q + k1q * (dt / 2.0)), &(v + k1v * (dt / 2.0)));
        let (k3q, k3v) = f(&(q + k2q * (dt / 2.0)), &(v + k2v * (dt / 2.0)));
        let (k4q, k4v) = f(&(q + k3q * dt), &(v + k3v * dt));
        q += (k1q + k2q * 2.0 + k3q * 2.0 + k4q) * (dt / 6.0);
        v += (k1v + k2v * 2.0 + k3v * 2.0 + k4v) * (dt / 6.0);
        worst = worst.max((arm.energy(&q, &v) - e0).abs() / scale);
    }
    worst
}

/// The unforced UR5 and Panda (u = 0, no damping) conserve energy under classic RK4 at 1 ms:
/// the relative drift over 2 s is below 1e-6 with the substep count printed here (the smallest
/// of 1, 2, 4, 8 that passes; the relative drift is |E(t) − E(0)| / max(|E(0)|, 1 J)).
#[test]
fn unforced_ur5_and_panda_conserve_energy_under_rk4() {
    fn case<const N: usize>(name: &str, urdf: &str, lock: &[(&str, f64)], q0: SVector<f64, N>) -> usize {
        let opts = ChainOptions { lock: lock.iter().map(|(n, v)| (n.to_string(), *v)).collect(), ..Default::default() };
        let arm = RigidArm::<N>::from_urdf_file(root().join(urdf), &opts).unwrap();
        for substeps in [1, 2, 4, 8] {
            let drift = energy_drift(&arm, q0, 1e-3 / substeps as f64, 2.0);
            eprintln!("{name}: 1 ms tick, {substeps} RK4 substep(s): relative energy drift over 2 s {drift:.3e}");
            if drift < 1e-6 {
                return substeps;
            }
        }
        panic!("{name}: energy drift ≥ 1e-6 even with 8 substeps");
    }
    let ur5 = case::<6>("ur5", "robots/ur5/ur5_robot.urdf", &[], SVector::from([0.3, -1.0, 1.2, -0.7, 1.1, 0.4]));
    let panda = case::<7>(
        "panda",
        "robots/panda/panda.urdf",
        &[("panda_finger_joint1", 0.0), ("panda_finger_joint2", 0.0)],
        SVector::from([0.2, -0.5, 0.3, -2.0, 0.4, 1.6, 0.7]),
    );
    eprintln!("substeps needed: ur5 {ur5}, panda {panda}");
}

const BASE: &str = r#"<link name="base"/>"#;

fn link(name: &str) -> String {
    format!(
        r#"<link name="{name}"><inertial><origin xyz="0.1 0 0"/><mass value="1"/>
        <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>"#
    )
}

fn joint(name: &str, kind: &str, parent: &str, child: &str) -> String {
    format!(
        r#"<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>
        <origin xyz="0.2 0 0"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="5" velocity="2"/></joint>"#
    )
}

fn robot(parts: &[String]) -> String {
    format!(r#"<?xml version="1.0"?><robot name="t">{BASE}{}</robot>"#, parts.concat())
}

fn load(text: &str) -> Result<Chain, UrdfError> {
    Chain::from_urdf_str(text, &ChainOptions::default())
}

#[test]
fn a_branching_tree_is_refused() {
    let text =
        robot(&[link("a"), link("b"), joint("ja", "revolute", "base", "a"), joint("jb", "revolute", "base", "b")]);
    match load(&text) {
        Err(UrdfError::BranchingTree { link, joints, .. }) => {
            assert_eq!(link, "base");
            assert_eq!(joints, ["ja", "jb"]);
        }
        other => panic!("{other:?}"),
    }
    // A branch that only has fixed joints is merged, not refused.
    let text = robot(&[link("a"), link("b"), joint("ja", "revolute", "base", "a"), joint("jb", "fixed", "base", "b")]);
    let chain = load(&text).unwrap();
    assert_eq!(chain.dof(), 1);
    assert_eq!(chain.world_mass, 1.0);
}

#[test]
fn an_unknown_joint_type_is_refused() {
    let text = robot(&[link("a"), joint("ja", "hinge", "base", "a")]);
    match load(&text) {
        Err(UrdfError::UnknownJointType { joint, kind, .. }) => {
            assert_eq!((joint.as_str(), kind.as_str()), ("ja", "hinge"))
        }
        other => panic!("{other:?}"),
    }
    let text = robot(&[link("a"), joint("ja", "floating", "base", "a")]);
    assert!(matches!(load(&text), Err(UrdfError::UnsupportedJoint { .. })), "floating");
}

#[test]
fn a_missing_inertial_is_refused_on_a_moving_link() {
    let text = robot(&[r#"<link name="a"/>"#.to_string(), joint("ja", "revolute", "base", "a")]);
    match load(&text) {
        Err(UrdfError::MissingInertial { link, joint, .. }) => assert_eq!((link.as_str(), joint.as_str()), ("a", "ja")),
        other => panic!("{other:?}"),
    }
    // A massless frame on a fixed joint is fine.
    let text = robot(&[
        link("a"),
        r#"<link name="tool"/>"#.to_string(),
        joint("ja", "revolute", "base", "a"),
        joint("jt", "fixed", "a", "tool"),
    ]);
    assert_eq!(load(&text).unwrap().links.len(), 3);
}

#[test]
fn locking_a_joint_that_does_not_exist_is_refused() {
    let text = robot(&[link("a"), joint("ja", "revolute", "base", "a")]);
    let opts = ChainOptions { lock: vec![("nope".into(), 0.0)], ..Default::default() };
    match Chain::from_urdf_str(&text, &opts) {
        Err(UrdfError::UnknownLockedJoint { joint, known, .. }) => {
            assert_eq!(joint, "nope");
            assert_eq!(known, ["ja"]);
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn other_errors_are_their_own_variants() {
    let text = robot(&[link("a"), joint("ja", "revolute", "base", "a")]);
    let opts = ChainOptions { armature: Some(vec![1.0, 2.0]), ..Default::default() };
    assert!(matches!(Chain::from_urdf_str(&text, &opts), Err(UrdfError::ArmatureLength { got: 2, dof: 1, .. })));
    assert!(matches!(load("<robot"), Err(UrdfError::Parse { .. })));
    assert!(matches!(
        Chain::from_urdf_file("/nonexistent/x.urdf", &ChainOptions::default()),
        Err(UrdfError::Unreadable { .. })
    ));
    let chain = load(&text).unwrap();
    assert!(matches!(RigidArm::<2>::from_chain(&chain), Err(UrdfError::DofMismatch { dof: 1, expected: 2, .. })));
    let e = Chain::from_urdf_file(root().join("robots/ur5/ur5_robot.urdf"), &opts).unwrap_err();
    assert!(e.to_string().contains("ur5_robot.urdf"), "{e}");
}

#[test]
fn the_chain_describes_the_panda() {
    let opts = ChainOptions {
        lock: vec![("panda_finger_joint1".into(), 0.0), ("panda_finger_joint2".into(), 0.0)],
        ..Default::default()
    };
    let chain = Chain::from_urdf_file(root().join("robots/panda/panda.urdf"), &opts).unwrap();
    assert_eq!(chain.dof(), 7);
    assert!(chain.joints.iter().all(|j| j.kind == JointKind::Revolute));
    assert_eq!(chain.joints[3].limits.lower, -3.0718);
    assert_eq!(chain.joints[6].limits.effort, 12.0);
    // Hand and fingers fold into body 7.
    let last = &chain.joints[6].links;
    assert!(last.iter().any(|l| l == "panda_leftfinger") && last.iter().any(|l| l == "panda_hand"), "{last:?}");
    let text = chain.describe();
    assert!(text.contains("panda_joint7") && text.contains("total mass"), "{text}");
    // Without locking, the fingers make it branch.
    let e = Chain::from_urdf_file(root().join("robots/panda/panda.urdf"), &ChainOptions::default()).unwrap_err();
    assert!(matches!(e, UrdfError::BranchingTree { ref link, .. } if link == "panda_hand"), "{e}");
}
