//! The plant's `[[disturbance]]`, `[plant.friction]` and `[sensor]` against closed forms, on a
//! one-joint arm without gravity driven by a zero torque (the node's gate takes a zero torque
//! every tick, as a law with all gains zero would send).

use nalgebra::SVector;
use tsm_model::scenario::Scenario;
use tsm_wire::ipc::{TickRecord, TorqueSample};

use crate::PlantNode;

/// A one-joint arm about z, its link's centre of mass on the axis: `I = izz = 0.25` kg·m².
const ONE_JOINT: &str = r#"<?xml version="1.0"?>
<robot name="one">
  <link name="base"/>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1000" upper="1000" effort="100" velocity="1000"/>
  </joint>
  <link name="l1">
    <inertial><origin xyz="0 0 0"/><mass value="2.0"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.25"/></inertial>
  </link>
</robot>
"#;

/// Its inertia about the axis, kg·m².
const I: f64 = 0.25;

/// The scenario `body` for the one-joint arm (gravity off, at rest at 0, 1 kHz, 1000 ticks).
fn one_joint(body: &str) -> Scenario {
    // One directory per call: the tests run in parallel.
    static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("tsm-rt-robust-{}-{n}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("one.urdf"), ONE_JOINT).unwrap();
    let text = format!(
        "dt = 0.001\nticks = 1000\n[plant]\nmodel = \"urdf\"\nurdf = \"one.urdf\"\ngravity = [0, 0, 0]\nq0 = 0\n{body}"
    );
    Scenario::parse(&text, &dir.join("one.toml"), &[]).unwrap_or_else(|e| panic!("{e}"))
}

/// The records of a run under `u = 0` every tick, and the states the controller was sent.
fn run(s: &Scenario) -> Vec<(TickRecord<1>, [f64; 2])> {
    let mut node = PlantNode::<1>::new(s).unwrap();
    (0..s.tick_count())
        .map(|k| {
            let st = node.begin(k, 0, 0, false);
            node.offer(&TorqueSample { tick: k, state_seq: st.seq, u: [0.0], ..TorqueSample::default() }, 0);
            (node.finish(false).0, [st.q[0], st.qd[0]])
        })
        .collect()
}

/// A constant `d` from rest: `q(t) = d/I · (t − t0)²/2`. The acceleration is constant, so RK4
/// integrates it exactly: the tolerance is rounding only.
#[test]
fn a_constant_disturbance_accelerates_the_joint_as_d_over_i() {
    let d = 0.7;
    let s = one_joint(&format!("[[disturbance]]\nkind = \"constant\"\nt = 0.1\namplitude = [{d}]\n"));
    let recs = run(&s);
    for (r, _) in &recs {
        let t = (r.t - 0.1).max(0.0);
        let want = d / I * t * t / 2.0;
        assert!((r.q[0] - want).abs() <= 1e-12 * (1.0 + want), "t = {}: q = {} against {want}", r.t, r.q[0]);
        assert!((r.qd[0] - d / I * t).abs() <= 1e-12 * (1.0 + want), "t = {}", r.t);
    }
    assert!(recs.last().unwrap().0.q[0] > 1.0, "the joint moved");
}

/// A zero disturbance is bit-identical to none, on the thesis-appendix plant as on RK4.
#[test]
fn a_zero_disturbance_is_bit_identical_to_none() {
    for model in ["thesis-appendix", "planar-2link"] {
        let base = format!("ticks = 300\n[plant]\nmodel = \"{model}\"\n");
        let none = Scenario::parse(&base, std::path::Path::new("a.toml"), &[]).unwrap();
        let zero = Scenario::parse(
            &format!("{base}[[disturbance]]\nkind = \"sine\"\nfrequency_hz = 2\namplitude = 0\n"),
            std::path::Path::new("a.toml"),
            &[],
        )
        .unwrap();
        let step = |s: &Scenario| {
            let mut node = PlantNode::<2>::new(s).unwrap();
            (0..300)
                .map(|k| {
                    let st = node.begin(k, 0, 0, false);
                    let u = [(k as f64 * 0.1).sin(), -0.3];
                    node.offer(&TorqueSample { tick: k, state_seq: st.seq, u, ..TorqueSample::default() }, 0);
                    let r = node.finish(false).0;
                    (r.q.map(f64::to_bits), r.qd.map(f64::to_bits))
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(step(&none), step(&zero), "{model}");
    }
}

/// Viscous friction only, from `q̇(0) = ω0`: `q̇ = ω0·e^{−bt/I}`, `q = ω0·I/b·(1 − e^{−bt/I})`.
/// RK4's global error at `λh = b·h/I = 2e-3` is of order `(λh)⁴` per unit time: 1e-10 is ample.
#[test]
fn viscous_friction_damps_the_free_joint_as_its_closed_form() {
    let (b, w0) = (0.5, 3.0);
    let s = one_joint(&format!("qd0 = [{w0}]\n[plant.friction]\nviscous = [{b}]\n"));
    for (r, _) in run(&s) {
        let e = (-b * r.t / I).exp();
        assert!((r.qd[0] - w0 * e).abs() < 1e-10, "t = {}: {} against {}", r.t, r.qd[0], w0 * e);
        assert!((r.q[0] - w0 * I / b * (1.0 - e)).abs() < 1e-10, "t = {}", r.t);
    }
}

/// Below the breakaway torque the joint stays at rest, to the smooth model's scale: under a
/// constant `d < c` the joint creeps no faster than `v_s·atanh(d/c)`, where the smooth
/// Coulomb term balances `d`; above it, it accelerates away. (`v_s` keeps the friction's
/// velocity pole `c/(I·v_s)` = 800 /s inside RK4's stability region at h = 1 ms: `λh` = 0.8.)
#[test]
fn coulomb_friction_holds_the_joint_below_breakaway() {
    let (c, vs) = (2.0_f64, 1e-2);
    let below = 0.5 * c;
    let creep = vs * (below / c).atanh();
    let s = one_joint(&format!(
        "[plant.friction]\ncoulomb = [{c}]\nvelocity_scale = {vs}\n[[disturbance]]\nkind = \"constant\"\namplitude = [{below}]\n"
    ));
    for (r, _) in run(&s) {
        assert!(r.qd[0] >= 0.0 && r.qd[0] <= creep * (1.0 + 1e-6), "t = {}: q̇ = {} > {creep}", r.t, r.qd[0]);
        assert!(r.q[0] <= creep * r.t + 1e-12, "t = {}", r.t);
    }
    let s = one_joint(&format!(
        "[plant.friction]\ncoulomb = [{c}]\nvelocity_scale = {vs}\n[[disturbance]]\nkind = \"constant\"\namplitude = [{}]\n",
        1.5 * c
    ));
    let last = run(&s).last().unwrap().0;
    // Past breakaway: q̈ → (1.5c − c)/I.
    assert!((last.qd[0] - 0.5 * c / I * last.t).abs() < 0.01, "{}", last.qd[0]);
}

/// The controller is sent the sensor's measurement: quantised positions (multiples of
/// 2π/counts), while the record keeps the true state.
#[test]
fn the_controller_sees_the_quantised_state() {
    let s = one_joint("qd0 = [0.37]\n[sensor]\ncounts_per_rev = 1024\nvelocity = \"filtered\"\ncutoff_hz = 50\n");
    let delta = 2.0 * std::f64::consts::PI / 1024.0;
    let recs = run(&s);
    let mut distinct = 0;
    for (r, [qm, _]) in &recs {
        let m = qm / delta;
        assert!((m - m.round()).abs() < 1e-9, "{qm}");
        assert!((qm - r.q[0]).abs() <= delta / 2.0 + 1e-15);
        distinct += usize::from(*qm != r.q[0]);
    }
    assert!(distinct > recs.len() / 2, "the law saw other values than the true q");
    // The filtered difference of the counts averages to the true velocity.
    let mean = recs[500..].iter().map(|(_, [_, qdm])| qdm).sum::<f64>() / (recs.len() - 500) as f64;
    assert!((mean - 0.37).abs() < 0.02, "{mean}");
}

/// A `[sensor]` with quantisation and noise off and the true velocity is bit-identical to none.
#[test]
fn a_neutral_sensor_changes_nothing() {
    let a = run(&one_joint("qd0 = [0.37]\n[[disturbance]]\nkind = \"sine\"\nfrequency_hz = 3\namplitude = 1\n"));
    let b = run(&one_joint(
        "qd0 = [0.37]\n[[disturbance]]\nkind = \"sine\"\nfrequency_hz = 3\namplitude = 1\n[sensor]\nnoise_rms = 0\n",
    ));
    let bits = |v: &[(TickRecord<1>, [f64; 2])]| {
        v.iter().map(|(r, s)| (r.q[0].to_bits(), r.qd[0].to_bits(), s.map(f64::to_bits))).collect::<Vec<_>>()
    };
    assert_eq!(bits(&a), bits(&b));
    let _ = SVector::<f64, 1>::zeros();
}

/// A payload on the UR5: the plant's M(q), h(q, q̇) equal those of the dynamics module for the
/// URDF with the payload added as a fixed child link of the last link (merged by the URDF
/// reader, an independent path), on a handful of states; after its release they are the bare
/// arm's again, bit for bit.
#[test]
fn a_payload_changes_the_urdf_arms_dynamics_as_an_added_link() {
    use tsm_model::arm::ArmDynamics;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let urdf = std::fs::read_to_string(root.join("robots/ur5/ur5_robot.urdf")).unwrap();
    let (m, xyz) = (2.5, [0.05, -0.02, 0.1]);
    let extra = format!(
        r#"<joint name="payload_joint" type="fixed"><parent link="wrist_3_link"/><child link="payload"/>
<origin xyz="{} {} {}" rpy="0 0 0"/></joint>
<link name="payload"><inertial><origin xyz="0 0 0"/><mass value="{m}"/>
<inertia ixx="0.01" ixy="0.001" ixz="0" iyy="0.02" iyz="0" izz="0.03"/></inertial></link>
</robot>"#,
        xyz[0], xyz[1], xyz[2]
    );
    let dir = std::env::temp_dir().join(format!("tsm-rt-payload-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // Meshes are not read; the inertials are.
    std::fs::write(dir.join("ur5.urdf"), &urdf).unwrap();
    std::fs::write(dir.join("ur5_payload.urdf"), urdf.replace("</robot>", &extra)).unwrap();
    let scenario = |file: &str, payload: &str| {
        let text = format!("dt = 0.001\nticks = 100\n[plant]\nmodel = \"urdf\"\nurdf = \"{file}\"\n{payload}");
        Scenario::parse(&text, &dir.join("s.toml"), &[]).unwrap_or_else(|e| panic!("{e}"))
    };
    let payload = format!(
        "[[payload]]\nmass = {m}\nxyz = [{}, {}, {}]\ninertia = [0.01, 0.001, 0.0, 0.02, 0.0, 0.03]\nt = 0.01\nuntil = 0.02\n",
        xyz[0], xyz[1], xyz[2]
    );
    let mut node = PlantNode::<6>::new(&scenario("ur5.urdf", &payload)).unwrap();
    let bare = PlantNode::<6>::new(&scenario("ur5.urdf", "")).unwrap();
    let with = PlantNode::<6>::new(&scenario("ur5_payload.urdf", "")).unwrap();
    let arm = |n: &mut PlantNode<6>| match &n.plant_mut().model {
        crate::PlantKind::Urdf(p) => p.arm().clone(),
        _ => unreachable!(),
    };
    let (bare, with) = (arm(&mut bare.clone()), arm(&mut with.clone()));
    let states = [
        ([0.0, -1.2, 1.2, -1.57, -1.57, 0.0], [0.0; 6]),
        ([0.3, -0.9, 0.9, -1.27, -1.27, 0.3], [0.5, -0.2, 0.1, 0.4, -0.3, 0.2]),
        ([-1.0, 0.4, 2.0, 0.7, 1.1, -2.5], [1.0, 1.0, -1.0, 0.5, 0.5, -0.5]),
    ];
    let step = |node: &mut PlantNode<6>, k: u64| {
        let st = node.begin(k, 0, 0, false);
        node.offer(&TorqueSample { tick: k, state_seq: st.seq, u: [0.0; 6], ..TorqueSample::default() }, 0);
        node.finish(false);
    };
    for k in 0..10 {
        step(&mut node, k);
    }
    let before = arm(&mut node);
    step(&mut node, 10);
    let held = arm(&mut node);
    for k in 11..21 {
        step(&mut node, k);
    }
    let after = arm(&mut node);
    for (q, qd) in states {
        let (q, qd) = (SVector::<f64, 6>::from(q), SVector::<f64, 6>::from(qd));
        let (mh, mw) = (held.mass_matrix(&q), with.mass_matrix(&q));
        assert!((mh - mw).abs().max() < 1e-12 * mw.abs().max(), "M(q) held {mh} against the URDF's {mw}");
        let (hh, hw) = (held.bias(&q, &qd), with.bias(&q, &qd));
        assert!((hh - hw).abs().max() < 1e-12 * (1.0 + hw.abs().max()), "h {hh} against {hw}");
        assert_ne!(held.mass_matrix(&q), bare.mass_matrix(&q), "the payload changes M");
        assert_eq!(before.mass_matrix(&q), bare.mass_matrix(&q), "not yet picked up at tick 9");
        assert_eq!(after.mass_matrix(&q), bare.mass_matrix(&q), "released at tick 20");
        assert_eq!(after.bias(&q, &qd), bare.bias(&q, &qd));
    }
}

/// A two-link plant carries a payload as link 2's tip mass `m2 + m` over its window.
#[test]
fn a_two_link_payload_is_link_twos_mass() {
    let s = |body: &str| Scenario::parse(&format!("ticks = 60\n{body}"), std::path::Path::new("a.toml"), &[]).unwrap();
    let run = |s: &Scenario| {
        let mut node = PlantNode::<2>::new(s).unwrap();
        (0..60)
            .map(|k| {
                let st = node.begin(k, 0, 0, false);
                node.offer(&TorqueSample { tick: k, state_seq: st.seq, u: [1.0, 0.5], ..TorqueSample::default() }, 0);
                node.finish(false).0.q
            })
            .collect::<Vec<_>>()
    };
    let held = run(&s("[[payload]]\nmass = 0.7\nt = 0.2\nuntil = 0.4\n"));
    let bare = run(&s(""));
    assert_eq!(held[..21], bare[..21], "no change up to tick 20's state");
    assert_ne!(held[21], bare[21], "the step from tick 20 carries it");
    assert_ne!(held[59], bare[59]);
    // Held from the start and never released, it is the arm with m2 = 1.5 + 0.7.
    let always = run(&s("[[payload]]\nmass = 0.7\n"));
    let heavy = run(&s("[plant]\nmasses = [0.5, 2.2]\n"));
    assert_eq!(always, heavy);
}
