//! The claims of sections 3.4 and 4.4 about the thesis cases, as assertions on
//! `scenarios/thesis/` (which reproduce the thesis code).

use supervisor::output::summary::Summary;
use supervisor::simulate::{run, Trace};
use tsm_tests::{mean_abs_du, scenario};

fn case(name: &str) -> (Trace<2>, Summary) {
    let trace = run::<2>(&scenario(&format!("thesis/{name}")));
    assert!(trace.safety_stop.is_none(), "{name}: {:?}", trace.safety_stop);
    assert_eq!(trace.rows.len(), 800);
    let summary = Summary::of(&trace, name, "simulate");
    (trace, summary)
}

fn settle(s: &Summary) -> [f64; 2] {
    [s.settling_time_s[0].expect("settles"), s.settling_time_s[1].expect("settles")]
}

fn max_err(s: &Summary) -> f64 {
    let e = s.max_abs_error_after_2s.clone().expect("8 s run");
    e[0].max(e[1])
}

fn chatter(t: &Trace<2>) -> f64 {
    let u: Vec<(f64, [f64; 2])> = t.rows.iter().map(|r| (r.t, [r.u[0], r.u[1]])).collect();
    let d = mean_abs_du(&u, 2.0);
    d[0].max(d[1])
}

fn max_abs_u(s: &Summary) -> f64 {
    s.max_abs_torque[0].max(s.max_abs_torque[1])
}

fn p99_u(s: &Summary) -> f64 {
    let p = s.p99_abs_torque_after_2s.clone().expect("8 s run");
    p[0].max(p[1])
}

/// Fig. 3.8: poor k̂(0) = 0.5, on the reference: the estimates adapt quickly and the robot tracks.
#[test]
fn fig3_08_tracks_after_the_estimates_adapt() {
    let (t, s) = case("fig3_08");
    assert!(settle(&s).iter().all(|&x| x < 2.0), "{:?}", s.settling_time_s);
    assert!(max_err(&s) < 2e-3);
    // The estimates grew from 0.5.
    assert!(t.rows.last().unwrap().estimates.k_hat.iter().all(|k| *k > 0.5));
}

/// Fig. 3.11–3.13: k̂(0) = 5 on the reference: error "in the region of 0 ± 0.001" rad, with chattering.
#[test]
fn fig3_11_error_stays_near_a_milliradian_and_chatters() {
    let (t, s) = case("fig3_11");
    let whole = t.rows.iter().map(|r| r.e[0].abs().max(r.e[1].abs())).fold(0.0, f64::max);
    assert!(whole < 1.5e-3, "max |e| = {whole}");
    assert!(chatter(&t) > 1.0, "no chattering: {}", chatter(&t));
    assert!(max_abs_u(&s) < 50.0, "control input within the thesis's ±50 N·m axes");
}

/// Fig. 3.14: starting at q(0) = (0.4, 1.8), tracking converges in about 1 s.
#[test]
fn fig3_14_converges_in_about_a_second() {
    let (_, s) = case("fig3_14");
    assert!(settle(&s).iter().all(|&x| x <= 1.1), "{:?}", s.settling_time_s);
    assert!(max_err(&s) < 2e-3);
}

/// Fig. 3.17: the worst case (off the reference, k̂(0) = 0.5) takes about 2 s.
#[test]
fn fig3_17_worst_case_tracks_within_two_seconds() {
    let (_, s) = case("fig3_17");
    let st = settle(&s);
    assert!(st.iter().all(|&x| x <= 2.0), "{st:?}");
    assert!(st.iter().any(|&x| x > 1.5), "slower than fig3_14: {st:?}");
}

/// Fig. 3.20–3.22 against 3.14–3.16: η = 30 raises the control effort significantly.
#[test]
fn fig3_20_higher_eta_raises_the_control_effort() {
    let (_, s14) = case("fig3_14");
    let (_, s20) = case("fig3_20");
    assert!(max_abs_u(&s20) > 1.4 * max_abs_u(&s14), "{} vs {}", max_abs_u(&s20), max_abs_u(&s14));
    assert!(p99_u(&s20) > 1.5 * p99_u(&s14), "{} vs {}", p99_u(&s20), p99_u(&s14));
    assert!(settle(&s20).iter().all(|&x| x <= 1.1));
}

/// Fig. 3.23: ε1(0) = 0, ε2(0) ≠ 0, so ‖s‖ ≠ 0: the law deals with it.
#[test]
fn fig3_23_handles_a_zero_initial_error_on_one_joint() {
    let (t, s) = case("fig3_23");
    assert_eq!(t.rows[0].e[0], 0.0);
    assert!(t.rows[0].e[1] != 0.0);
    assert!(settle(&s)[1] < 1.0, "{:?}", s.settling_time_s);
    assert!(max_err(&s) < 2e-3);
}

/// Fig. 3.26–3.28: boundary layer δ = 0.06: errors small (< ±0.005) but not zero, no chattering.
#[test]
fn fig3_26_boundary_layer_removes_chattering_and_leaves_a_small_error() {
    let (t26, s26) = case("fig3_26");
    let (t11, s11) = case("fig3_11");
    let e = max_err(&s26);
    assert!(e < 5e-3, "{e}");
    assert!(e > max_err(&s11), "the boundary layer costs accuracy: {e} vs {}", max_err(&s11));
    assert!(chatter(&t26) < 0.05, "{}", chatter(&t26));
    assert!(chatter(&t11) > 20.0 * chatter(&t26));
}

/// Fig. 3.29–3.31: boundary layer, worst case: close to accurate after about 2 s, no chattering.
#[test]
fn fig3_29_boundary_layer_worst_case() {
    let (t, s) = case("fig3_29");
    assert!(settle(&s).iter().all(|&x| x <= 2.1), "{:?}", s.settling_time_s);
    assert!(chatter(&t) < 0.05);
    assert!(max_err(&s) < 0.015);
}

/// Fig. 4.32–4.34: b̂(0) = 0.5: robot and reference indistinguishable, errors converge to zero,
/// low control inputs, chattering visible.
#[test]
fn fig4_32_tracks_tightly_with_low_torque_and_chatters() {
    let (t, s) = case("fig4_32");
    assert!(max_err(&s) < 5e-4, "{}", max_err(&s));
    assert!(max_abs_u(&s) < 30.0);
    assert!(chatter(&t) > 1.0);
}

/// Fig. 4.35: poor b̂(0) = 0.05 takes longer, converging in about 2 s.
#[test]
fn fig4_35_poor_estimate_converges_in_about_two_seconds() {
    let (_, s35) = case("fig4_35");
    let (_, s32) = case("fig4_32");
    let st = settle(&s35);
    assert!(st.iter().all(|&x| x <= 2.2), "{st:?}");
    assert!(st.iter().all(|&x| x > 1.0), "takes longer than fig4_32: {st:?}");
    assert!(max_err(&s35) > max_err(&s32));
}

/// Fig. 4.38 and 4.41: off the reference (and with the poor estimate): tracking within 2 s.
#[test]
fn fig4_38_and_4_41_track_within_two_seconds() {
    for name in ["fig4_38", "fig4_41"] {
        let (_, s) = case(name);
        assert!(settle(&s).iter().all(|&x| x <= 2.0), "{name}: {:?}", s.settling_time_s);
        assert!(max_err(&s) < 1e-3, "{name}");
    }
}

/// Fig. 4.44–4.49: boundary layer δ = 0.015: chattering removed, errors kept in a band near
/// zero rather than converging, reached in about 2 s in the worst case.
#[test]
fn fig4_44_and_4_47_boundary_layer() {
    let (t32, s32) = case("fig4_32");
    for name in ["fig4_44", "fig4_47"] {
        let (t, s) = case(name);
        assert!(chatter(&t) < 0.05, "{name}: {}", chatter(&t));
        assert!(chatter(&t32) > 20.0 * chatter(&t));
        let e = max_err(&s);
        assert!(e < 0.02, "{name}: {e}");
        assert!(e > 10.0 * max_err(&s32), "{name}: the band is not zero: {e}");
    }
    let (_, s47) = case("fig4_47");
    assert!(settle(&s47).iter().all(|&x| x <= 2.5), "{:?}", s47.settling_time_s);
}
