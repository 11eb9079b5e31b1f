//! The laws' formulas at fixed states, their Lyapunov functions, and the boundary layer.

use controller_proc::ch3::{Ch3Law, Ch3Params};
use controller_proc::ch4::{Ch4Law, Ch4Params};
use controller_proc::law::{Branch, LawInput};
use controller_proc::sliding::SlidingSurface;
use controller_proc::{Controller, NominalArm};
use nalgebra::{Matrix2, Vector2};
use plant_proc::{JointState, Planar2LinkPlant, PlantModel};
use tsm_core::LawId;
use tsm_model::arm::{ArmDynamics, Planar2LinkArm, ThesisAppendixArm, TwoLinkParams};
use tsm_model::scenario::{EpsDotForm, FirstTick, LawVariant, NormKind, Scenario};

fn surface(form: EpsDotForm) -> SlidingSurface<2> {
    SlidingSurface { p: 3.0 / 5.0, c1: Matrix2::identity(), c2: Matrix2::identity(), eps_dot_form: form }
}

fn ch3(variant: LawVariant, delta: f64, dt: f64) -> Ch3Law<2> {
    Ch3Law::new(Ch3Params {
        surface: surface(variant.eps_dot),
        ar1: Matrix2::from_diagonal_element(-4.0),
        ar2: Matrix2::from_diagonal_element(-5.0),
        br1: Matrix2::identity(),
        eta: [10.0; 7],
        k_hat0: [5.0; 7],
        delta,
        dt,
        variant,
    })
}

fn ch4(variant: LawVariant, delta: f64, dt: f64, nominal: NominalArm<2>) -> Ch4Law<2, NominalArm<2>> {
    Ch4Law::new(
        Ch4Params {
            surface: surface(variant.eps_dot),
            k1: Matrix2::from_diagonal_element(-4.0),
            k2: Matrix2::from_diagonal_element(-5.0),
            kappa: [10.0; 3],
            b_hat0: [0.5; 3],
            delta,
            dt,
            variant,
        },
        nominal,
    )
}

fn nominal_params() -> TwoLinkParams {
    TwoLinkParams::THESIS.with_masses([0.4, 1.2])
}

/// The fixed state of the hand computations: ε = (0.01, −0.03), ε̇ = (0.05, −0.05).
fn fixed_input() -> LawInput<2> {
    LawInput {
        tick: 5,
        q: Vector2::new(0.31, 1.87),
        qd: Vector2::new(0.4, -0.25),
        qr: Vector2::new(0.3, 1.9),
        qdr: Vector2::new(0.35, -0.2),
        qddr: Vector2::new(1.2, -0.8),
        r: Vector2::new(5.0, 5.0),
    }
}

fn close(a: f64, b: f64, what: &str) {
    assert!((a - b).abs() <= 1e-12 * b.abs().max(1.0), "{what}: {a} vs {b}");
}

// Expected values below were computed independently, with scalar formulas written out by hand
// (2×2 inverse by cofactors, norms by hypot), not with this crate's code.

#[test]
fn ch3_step_by_hand() {
    let x = fixed_input();
    for (variant, k1, u) in [
        (LawVariant::APPENDIX, 5.052183035198293, [-16.609036400271414, 25.25601901327953]),
        (LawVariant::DERIVED, 5.0489115522506856, [-16.163550026885154, 24.57860389748049]),
    ] {
        let mut law = ch3(variant, 0.0, 0.01);
        let out = law.step(&x);
        assert_eq!(out.branch, Branch::Switching);
        close(out.s[0], 0.1130957344480194, "s1");
        close(out.s[1], -0.17197554094669298, "s2");
        close(law.k_hat[0], k1, "k1 (eq. 3.2)");
        for (i, k) in [
            5.002118311591712,
            5.0040153041840565,
            5.000999205579402,
            5.020583059013238,
            5.039015621356124,
            5.004579730630446,
        ]
        .iter()
        .enumerate()
        {
            close(law.k_hat[i + 1], *k, &format!("k{} (eqs. 3.3-3.8)", i + 2));
        }
        close(out.u[0], u[0], "u1 (eq. 3.9)");
        close(out.u[1], u[1], "u2 (eq. 3.9)");
    }
}

#[test]
fn ch4_step_by_hand() {
    let x = fixed_input();
    let cases = [
        (
            LawVariant::APPENDIX,
            NominalArm::ThesisAppendix(ThesisAppendixArm::nominal(nominal_params())),
            [-3.997423681497313, -7.370415422227145],
            [0.5047208886916487, 0.5089485438262267, 0.5010503977338918],
            [-3.697086248019104, -7.870322147312436],
        ),
        (
            LawVariant::DERIVED,
            NominalArm::Planar2Link(Planar2LinkArm { params: nominal_params() }),
            [15.666388330051289, -7.2809739282497095],
            [0.5036912969146059, 0.5069969309537841, 0.5008213135634998],
            [15.60824502771593, -7.184195356496274],
        ),
    ];
    for (variant, nominal, u1, b, u) in cases {
        let mut law = ch4(variant, 0.0, 0.01, nominal.clone());
        let m0 = nominal.mass_matrix(&x.q);
        let nom = law.nominal_input(&x, &m0);
        close(nom[0], u1[0], "u1 nominal (eq. 4.9)");
        close(nom[1], u1[1], "u1 nominal (eq. 4.9)");
        let out = law.step(&x);
        assert_eq!(out.branch, Branch::Switching);
        for (i, (got, want)) in law.b_hat.iter().zip(b).enumerate() {
            close(*got, want, &format!("b{i} (eqs. 4.13-4.15)"));
        }
        close(out.u[0], u[0], "u (eqs. 4.17, 4.18)");
        close(out.u[1], u[1], "u (eqs. 4.17, 4.18)");
    }
}

/// Each text-versus-code switch changes exactly what it names.
#[test]
fn variant_switches_act_one_at_a_time() {
    let x = fixed_input();
    // eps_dot: only the joint with ε < 0 differs, by its sign.
    let a = surface(EpsDotForm::AppendixSign).evaluate(x.q - x.qr, x.qd - x.qdr);
    let t = surface(EpsDotForm::True).evaluate(x.q - x.qr, x.qd - x.qdr);
    assert_eq!(a.eps_tilde_dot[0], t.eps_tilde_dot[0]);
    assert_eq!(a.eps_tilde_dot[1], -t.eps_tilde_dot[1]);
    assert_eq!(a.s, t.s);
    // norm: Frobenius ≥ induced, and only b̂ differs when nothing else changes.
    let nominal = NominalArm::ThesisAppendix(ThesisAppendixArm::nominal(nominal_params()));
    let frob = LawVariant { norm: NormKind::Frobenius, ..LawVariant::APPENDIX };
    let ind = LawVariant { norm: NormKind::Induced2, ..LawVariant::APPENDIX };
    let (mut lf, mut li) = (ch4(frob, 0.0, 0.01, nominal.clone()), ch4(ind, 0.0, 0.01, nominal.clone()));
    lf.step(&x);
    li.step(&x);
    assert!(lf.b_hat[0] > li.b_hat[0]);
    // first tick: zero torque and no adaptation at tick 0 only.
    let x0 = LawInput { tick: 0, ..x };
    let mut zero = ch3(LawVariant::APPENDIX, 0.0, 0.01);
    let out = zero.step(&x0);
    assert_eq!((out.u, out.branch), (Vector2::zeros(), Branch::FirstTick));
    assert_eq!(zero.k_hat, [5.0; 7]);
    let mut law = ch3(LawVariant { first_tick: FirstTick::Law, ..LawVariant::APPENDIX }, 0.0, 0.01);
    assert_eq!(law.step(&x0).branch, Branch::Switching);
}

/// The "otherwise" branches: some εᵢ = 0 gives zero switching torque and frozen estimates;
/// Chapter 4 keeps its nominal part.
#[test]
fn otherwise_branches() {
    let mut x = fixed_input();
    x.q[0] = x.qr[0];
    let mut l3 = ch3(LawVariant::APPENDIX, 0.0, 0.01);
    let o = l3.step(&x);
    assert_eq!((o.branch, o.u), (Branch::Otherwise, Vector2::zeros()));
    assert_eq!(l3.k_hat, [5.0; 7]);
    let nominal = NominalArm::ThesisAppendix(ThesisAppendixArm::nominal(nominal_params()));
    let mut l4 = ch4(LawVariant::APPENDIX, 0.0, 0.01, nominal.clone());
    let m0 = nominal.mass_matrix(&x.q);
    let nom = l4.nominal_input(&x, &m0);
    let o = l4.step(&x);
    assert_eq!((o.branch, o.u), (Branch::Otherwise, nom));
    assert_eq!(l4.b_hat, [0.5; 3]);
}

/// A state whose sliding variable is exactly `s` (C1 = C2 = I): ε fixed, ε̇ = s − ε̃.
fn input_with_s(s: Vector2<f64>) -> LawInput<2> {
    let base = fixed_input();
    let eps = base.q - base.qr;
    let eps_tilde = eps.map(|e| e.signum() * e.abs().powf(0.6));
    LawInput { qd: base.qdr + (s - eps_tilde), ..base }
}

/// The boundary-layer torque is continuous across ‖s‖ = δ (eq. 3.20 and eq. 4.26).
#[test]
fn boundary_layer_torque_is_continuous() {
    let dir = Vector2::new(0.6, -0.8); // unit vector
    let delta = 0.06;
    let law = ch3(LawVariant::APPENDIX, delta, 0.01);
    let torque = |scale: f64| {
        let mut l = law.clone();
        let o = l.step(&input_with_s(dir * scale));
        (o.u, o.branch)
    };
    let (inside, b_in) = torque(delta * (1.0 - 1e-9));
    let (outside, b_out) = torque(delta * (1.0 + 1e-9));
    assert_eq!((b_in, b_out), (Branch::BoundaryLayer, Branch::Switching));
    assert!((inside - outside).norm() < 1e-6 * outside.norm(), "{inside} vs {outside}");
    // Deep inside, the torque shrinks with ‖s‖ (no switching).
    let (small, _) = torque(delta * 0.01);
    assert!(small.norm() < 0.05 * outside.norm());

    // Chapter 4: the test is on ‖sᵀ C B M0⁻¹‖ against δ.
    let nominal = NominalArm::ThesisAppendix(ThesisAppendixArm::nominal(nominal_params()));
    let delta4 = 0.015;
    let law4 = ch4(LawVariant::APPENDIX, delta4, 0.01, nominal.clone());
    let probe = input_with_s(dir);
    let m0 = nominal.mass_matrix(&probe.q);
    let unit_interim = tsm_model::numerics::solve_spd(&m0, &dir).unwrap().norm();
    let torque4 = |norm_interim: f64| {
        let mut l = law4.clone();
        let o = l.step(&input_with_s(dir * (norm_interim / unit_interim)));
        (o.u, o.branch)
    };
    let (inside, b_in) = torque4(delta4 * (1.0 - 1e-9));
    let (outside, b_out) = torque4(delta4 * (1.0 + 1e-9));
    assert_eq!((b_in, b_out), (Branch::BoundaryLayer, Branch::Switching));
    assert!((inside - outside).norm() < 1e-6 * outside.norm(), "{inside} vs {outside}");
}

/// Runs a law on the standard arm from q(0) = (0.5, 1.7) (off the sliding surface) with a
/// small tick, returning the Lyapunov function along the trajectory.
fn lyapunov_series(law: LawId, ticks: usize) -> Vec<f64> {
    let dt = 1e-4;
    let params = TwoLinkParams::THESIS;
    let arm = Planar2LinkArm { params };
    let mut scenario = Scenario { dt, law, ..Scenario::default() };
    scenario.plant.model = tsm_model::scenario::PlantModelKind::Planar2Link;
    scenario.variant.preset = tsm_model::scenario::VariantPreset::Derived;
    let mut controller = Controller::<2>::from_scenario(&scenario);
    let mut reference = tsm_model::reference::ReferenceGenerator::<2>::new(scenario.reference_model(), scenario.dt);
    let mut plant = Planar2LinkPlant::new(params, dt, 1);
    let mut x = JointState { q: Vector2::new(0.5, 1.7), qd: Vector2::zeros() };
    // Bounds that hold for this arm near the trajectory (Assumptions 3.1–3.3; 4.11).
    let k = [20.0, 2.0, 1.0, 10.0, 40.0, 2.0, 10.0];
    let b = [20.0, 5.0, 5.0];
    let mut v = Vec::with_capacity(ticks);
    for tick in 0..ticks as u64 {
        let r = reference.at(tick);
        let out = controller.step(tick, &x.q, &x.qd, &r);
        v.push(match law {
            LawId::Ch3 => controller.ch3().lyapunov(&out.s, &arm.mass_matrix(&x.q), &k),
            LawId::Ch4 => controller.ch4().lyapunov(&out.s, &b),
        });
        x = plant.step(&x, &out.u);
    }
    v
}

/// V of eq. 3.11 and eq. 4.19 decreases along a short trajectory off the sliding surface.
#[test]
fn lyapunov_functions_decrease_off_the_sliding_surface() {
    for law in [LawId::Ch3, LawId::Ch4] {
        let v = lyapunov_series(law, 500);
        for (i, w) in v.windows(2).enumerate().skip(1) {
            assert!(w[1] < w[0], "{law}: V rose at tick {}: {} -> {}", i + 1, w[0], w[1]);
        }
        assert!(v.last().unwrap() < &v[1]);
        eprintln!("{law}: V {:.6} -> {:.6} over 0.05 s", v[1], v.last().unwrap());
    }
}

/// Switching: `warm` keeps the inactive law adapting, `reset` restarts it.
#[test]
fn switch_policies() {
    let mut scenario = Scenario::default();
    let x = fixed_input();
    let r = tsm_model::reference::ReferencePoint { qr: x.qr, qdr: x.qdr, qddr: x.qddr, r: x.r };
    let mut warm = Controller::<2>::from_scenario(&scenario);
    warm.step(1, &x.q, &x.qd, &r);
    assert!(warm.estimates().b_hat[0] > 0.5, "the shadow law adapted");
    assert!(warm.switch_to(LawId::Ch4));
    assert!(!warm.switch_to(LawId::Ch4));
    assert_eq!(warm.step(2, &x.q, &x.qd, &r).law, LawId::Ch4);

    scenario.controller.switch_policy = tsm_model::scenario::SwitchPolicy::Reset;
    let mut reset = Controller::<2>::from_scenario(&scenario);
    reset.step(1, &x.q, &x.qd, &r);
    assert_eq!(reset.estimates().b_hat, [0.5; 3], "the inactive law is not stepped");
    reset.switch_to(LawId::Ch4);
    reset.step(2, &x.q, &x.qd, &r);
    reset.switch_to(LawId::Ch3);
    assert_eq!(reset.estimates().k_hat, [5.0; 7], "switched-in law restarts");
}

/// Torque saturation clips and reports.
#[test]
fn torque_saturation_is_reported() {
    let mut scenario = Scenario::default();
    scenario.limits.torque_max = Some(tsm_model::scenario::PerJoint::Each(vec![5.0, 100.0]));
    let x = fixed_input();
    let r = tsm_model::reference::ReferencePoint { qr: x.qr, qdr: x.qdr, qddr: x.qddr, r: x.r };
    let mut c = Controller::<2>::from_scenario(&scenario);
    let out = c.step(5, &x.q, &x.qd, &r);
    assert!(out.saturated);
    assert_eq!(out.u[0], -5.0);
    assert!((out.u[1] - 25.25601901327953).abs() < 1e-9);
}
