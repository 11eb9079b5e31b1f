//! The physically standard arm (`planar-2link`) and the `derived` laws on it.

use nalgebra::{Matrix2, Vector2};
use plant_proc::{JointState, Planar2LinkPlant, PlantModel, ThesisAppendixPlant};
use supervisor::output::summary::Summary;
use supervisor::simulate::run;
use tsm_model::arm::{Planar2LinkArm, TwoLinkParams};
use tsm_tests::scenario;

fn simulate_free(substeps: u32, dt: f64, seconds: f64, x0: JointState<2>) -> JointState<2> {
    let mut plant = Planar2LinkPlant::new(TwoLinkParams::THESIS, dt, substeps);
    let mut x = x0;
    let n = (seconds / dt).round() as usize;
    for _ in 0..n {
        x = plant.step(&x, &Vector2::zeros());
    }
    x
}

fn x0() -> JointState<2> {
    JointState { q: Vector2::new(0.4, 1.8), qd: Vector2::new(0.5, -0.3) }
}

/// With u = 0 the standard arm conserves energy (to RK4's error).
#[test]
fn free_motion_conserves_energy() {
    let arm = Planar2LinkArm { params: TwoLinkParams::THESIS };
    for (dt, substeps) in [(0.01, 10), (0.001, 1)] {
        let mut plant = Planar2LinkPlant::new(TwoLinkParams::THESIS, dt, substeps);
        let mut x = x0();
        let e0 = arm.energy(&x.q, &x.qd);
        let mut worst: f64 = 0.0;
        for _ in 0..(5.0 / dt).round() as usize {
            x = plant.step(&x, &Vector2::zeros());
            worst = worst.max(((arm.energy(&x.q, &x.qd) - e0) / e0).abs());
        }
        eprintln!("dt = {dt}, {substeps} substeps: max relative energy drift over 5 s = {worst:e}");
        assert!(worst < 1e-6, "dt = {dt}, substeps = {substeps}: drift {worst}");
    }
}

/// The thesis code's plant does not conserve energy (reference note 4): the standard one is needed.
#[test]
fn the_appendix_plant_does_not_conserve_energy() {
    let arm = Planar2LinkArm { params: TwoLinkParams::THESIS };
    let mut plant = ThesisAppendixPlant::new(TwoLinkParams::THESIS, 0.001);
    let mut x = x0();
    let e0 = arm.energy(&x.q, &x.qd);
    for _ in 0..5000 {
        x = plant.step(&x, &Vector2::zeros());
    }
    assert!(((arm.energy(&x.q, &x.qd) - e0) / e0).abs() > 1e-3);
}

/// Classic RK4 is fourth order: halving the step cuts the error about 16 times.
#[test]
fn rk4_error_falls_sixteenfold_when_the_step_halves() {
    let t = 1.0;
    let truth = simulate_free(1, 1e-4, t, x0());
    let err = |dt: f64| {
        let x = simulate_free(1, dt, t, x0());
        ((x.q - truth.q).norm_squared() + (x.qd - truth.qd).norm_squared()).sqrt()
    };
    let (e1, e2, e3) = (err(0.04), err(0.02), err(0.01));
    let (r1, r2) = (e1 / e2, e2 / e3);
    eprintln!("RK4 errors {e1:e}, {e2:e}, {e3:e}: ratios {r1:.2}, {r2:.2}");
    assert!((12.0..=20.0).contains(&r1), "ratio {r1}");
    assert!((12.0..=20.0).contains(&r2), "ratio {r2}");
    // Substeps are the same thing: 4 substeps of 0.01 s equal one tick of 0.04 s in 4 steps.
    let a = simulate_free(4, 0.04, t, x0());
    let b = simulate_free(1, 0.01, t, x0());
    assert!((a.q - b.q).norm() < 1e-12);
}

/// M(q) is symmetric positive definite over a grid of joint angles.
#[test]
fn inertia_matrix_is_symmetric_positive_definite() {
    let p = TwoLinkParams::THESIS;
    for i in 0..=36 {
        for j in 0..=36 {
            let q = Vector2::new(-std::f64::consts::PI + i as f64 * 0.1745, -std::f64::consts::PI + j as f64 * 0.1745);
            let m: Matrix2<f64> = p.mass_matrix(q[1]);
            assert_eq!(m[(0, 1)], m[(1, 0)]);
            let eig = m.symmetric_eigenvalues();
            assert!(eig.min() > 0.0, "q = {q:?}: eigenvalues {eig:?}");
        }
    }
}

/// Both laws, `derived` variant, on the standard cases that start on the reference:
/// |e| < 1e-3 rad after 2 s.
#[test]
fn derived_laws_track_the_standard_arm() {
    for name in ["fig3_08", "fig3_11", "fig3_26", "fig4_32", "fig4_44"] {
        let s = scenario(&format!("standard/{name}"));
        let trace = run::<2>(&s);
        assert!(trace.safety_stop.is_none());
        let e = Summary::of(&trace, name, "simulate").max_abs_error_after_2s.unwrap();
        eprintln!("standard/{name}: max |e| after 2 s = {:.3e}, {:.3e} rad", e[0], e[1]);
        assert!(e[0] < 1e-3 && e[1] < 1e-3, "standard/{name}: {e:?}");
    }
}

/// The poor initial estimate b̂(0) = 0.05 on the standard arm adapts more slowly than on the
/// thesis plant: it tracks to 1e-3 rad from 4 s on (docs/thesis.md, "The standard scenarios").
#[test]
fn standard_fig4_35_tracks_after_four_seconds() {
    let trace = run::<2>(&scenario("standard/fig4_35"));
    let late = trace.rows.iter().filter(|r| r.t >= 4.0).map(|r| r.e[0].abs().max(r.e[1].abs())).fold(0.0, f64::max);
    assert!(late < 1e-3, "{late}");
}

/// Every standard case and the default run to the end with finite torques.
#[test]
fn every_standard_case_runs() {
    let dir = tsm_tests::root().join("scenarios/standard");
    let mut n = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let s = tsm_model::scenario::Scenario::load(&path, &[]).unwrap();
        let trace = run::<2>(&s);
        assert!(trace.safety_stop.is_none(), "{}", path.display());
        assert_eq!(trace.rows.len() as u64, s.tick_count());
        n += 1;
    }
    assert_eq!(n, 14);
    let d = run::<2>(&scenario("default"));
    assert_eq!(d.switches.len(), 1);
    assert_eq!(d.switches[0].tick, 4000);
}
