//! `[link]`: the emulated torque link of the HIL latency-testing issue, in `simulate`.
//!
//! - `delay_us = 0` is bit-identical to no link;
//! - thesis-appendix with `delay_us = m·dt` follows a delay line of the law outputs built here
//!   from the plant model, the controller and the reference directly;
//! - a sub-tick delay on planar-2link: the piecewise RK4 split against a fine-step
//!   integration of the same piecewise-constant torque;
//! - jitter is seeded; torques overtaken are discarded and counted; loss is counted.

use nalgebra::{SVector, Vector2};
use plant_proc::{rk4, JointState, Plant, PlantModel};
use shared_types::arm::Planar2LinkArm;
use shared_types::reference::ReferenceGenerator;
use shared_types::scenario::Scenario;
use supervisor::simulate::{self, Trace};
use tsm_tests::root;

fn load(rel: &str, set: &[&str]) -> Scenario {
    let path = root().join("scenarios").join(format!("{rel}.toml"));
    let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
    Scenario::load(&path, &set).unwrap_or_else(|e| panic!("{e}"))
}

fn run(s: &Scenario) -> Trace<2> {
    simulate::run::<2>(s)
}

fn bits(v: &SVector<f64, 2>) -> [u64; 2] {
    [v[0].to_bits(), v[1].to_bits()]
}

#[test]
fn zero_delay_is_bit_identical_to_no_link() {
    for rel in ["thesis/fig3_26", "thesis/fig4_44", "thesis/fig3_14", "standard/fig3_08", "standard/fig4_47"] {
        let plain = run(&load(rel, &[]));
        let linked = run(&load(rel, &["link.delay_us=0"]));
        assert!(plain.rows[0].link.is_none());
        assert_eq!(plain.rows.len(), linked.rows.len(), "{rel}");
        for (a, b) in plain.rows.iter().zip(&linked.rows) {
            assert_eq!(a.t.to_bits(), b.t.to_bits());
            for (x, y, what) in [(&a.x.q, &b.x.q, "q"), (&a.x.qd, &b.x.qd, "qd"), (&a.u, &b.u, "u"), (&a.e, &b.e, "e")]
            {
                assert_eq!(bits(x), bits(y), "{rel}: {what} at tick {}", a.tick);
            }
            assert_eq!(a.estimates, b.estimates, "{rel}: estimates at tick {}", a.tick);
            let l = b.link.expect("link columns");
            assert_eq!(bits(&l.u_applied), bits(&a.u), "{rel}: ua at tick {}", a.tick);
            assert_eq!(l.age, Some(0));
            assert!(!l.lost && l.discarded == 0);
        }
    }
}

/// The delay line built by hand: the plant model, the controller and the reference stepped
/// directly (no node, no link), the law output of tick n − m applied at tick n, zero before.
fn hand_delay_line(s: &Scenario, m: usize) -> (Vec<JointState<2>>, Vec<Vector2<f64>>) {
    let mut plant = Plant::<2>::from_scenario(s);
    let mut controller = controller_proc::Controller::<2>::from_scenario(s);
    let mut reference = ReferenceGenerator::new(s.joints::<2>().reference, s.dt);
    let mut x = plant.initial_state();
    let (mut xs, mut us) = (Vec::new(), Vec::new());
    for k in 0..s.tick_count() {
        let r = reference.at(k);
        let out = controller.step(k, &x.q, &x.qd, &r);
        xs.push(x);
        us.push(out.u);
        let k = k as usize;
        let applied = if k >= m { us[k - m] } else { Vector2::zeros() };
        x = plant.step(&x, &applied);
    }
    (xs, us)
}

#[test]
fn thesis_appendix_delay_of_m_ticks_follows_a_hand_built_delay_line() {
    for (rel, m) in [("thesis/fig3_26", 1), ("thesis/fig3_26", 3), ("thesis/fig4_44", 2), ("thesis/fig4_32", 5)] {
        let mut s = load(rel, &[]);
        let delay_us = m as f64 * s.dt * 1e6; // 10 000·m µs: integer ns land exactly on a tick
        s = load(rel, &[&format!("link.delay_us={delay_us}")]);
        let (xs, us) = hand_delay_line(&s, m);
        let trace = run(&s);
        assert!(trace.safety_stop.is_none(), "{rel} m={m}: {:?}", trace.safety_stop);
        assert_eq!(trace.rows.len(), xs.len());
        for (k, r) in trace.rows.iter().enumerate() {
            assert_eq!(bits(&r.x.q), bits(&xs[k].q), "{rel} m={m}: q at tick {k}");
            assert_eq!(bits(&r.x.qd), bits(&xs[k].qd), "{rel} m={m}: qd at tick {k}");
            assert_eq!(bits(&r.u), bits(&us[k]), "{rel} m={m}: u (the law's output) at tick {k}");
            let l = r.link.unwrap();
            let expect = if k >= m { us[k - m] } else { Vector2::zeros() };
            assert_eq!(bits(&l.u_applied), bits(&expect), "{rel} m={m}: ua at tick {k}");
            assert_eq!(l.age, (k >= m).then_some(m as u32), "{rel} m={m}: age at tick {k}");
        }
        // And it is not the undelayed run.
        let plain = run(&load(rel, &[]));
        assert!(plain.rows.iter().zip(&trace.rows).any(|(a, b)| a.x.q != b.x.q));
    }
}

#[test]
fn sub_tick_delay_on_planar_2link_matches_a_fine_step_integration() {
    // 1 kHz; 2.5 ms: the torque of tick k − 3 is in effect at t_k, that of k − 2 arrives at
    // t_k + 0.5 ms.
    for rel in ["standard/fig3_26", "standard/fig4_44"] {
        let s = load(rel, &["link.delay_us=2500"]);
        let trace = run(&s);
        assert!(trace.safety_stop.is_none());
        let arm = Planar2LinkArm { params: s.plant.params() };
        let u_of = |j: isize| if j >= 0 { trace.rows[j as usize].u } else { Vector2::zeros() };
        let half = s.dt / 2.0;
        let (mut worst, mut split_matters) = (0.0_f64, 0.0_f64);
        for k in 0..trace.rows.len() - 1 {
            let r = &trace.rows[k];
            let l = r.link.unwrap();
            let ki = k as isize;
            assert_eq!(bits(&l.u_applied), bits(&u_of(ki - 3)), "{rel}: ua at tick {k}");
            assert_eq!(l.age, (k >= 2).then_some(2), "{rel}: age at tick {k}");
            // Fine steps: 500 RK4 steps on each piece (1 µs).
            let mid = rk4(&arm, &r.x, &u_of(ki - 3), half, 500);
            let fine = rk4(&arm, &mid, &u_of(ki - 2), half, 500);
            let next = &trace.rows[k + 1].x;
            let d = (fine.q - next.q).abs().max().max((fine.qd - next.qd).abs().max());
            worst = worst.max(d);
            // The same tick without the split (the old torque over the whole tick).
            let unsplit = rk4(&arm, &r.x, &u_of(ki - 3), s.dt, 1);
            split_matters = split_matters.max((unsplit.qd - next.qd).abs().max());
        }
        eprintln!("{rel}: piecewise RK4 vs fine steps: max per-tick |Δ| = {worst:e}; unsplit differs by up to {split_matters:e}");
        assert!(worst < 1e-11, "{rel}: {worst:e}");
        assert!(split_matters > 1e3 * worst.max(1e-15), "{rel}: the split must matter: {split_matters:e}");
    }
}

fn jitter(seed: u64, extra: &[&str]) -> Trace<2> {
    let mut set = vec!["link.delay_us=10000".to_string(), "link.jitter_us=30000".into(), format!("link.seed={seed}")];
    set.extend(extra.iter().map(|s| s.to_string()));
    let set: Vec<&str> = set.iter().map(String::as_str).collect();
    run(&load("thesis/fig3_26", &set))
}

fn same(a: &Trace<2>, b: &Trace<2>) -> bool {
    a.rows.len() == b.rows.len()
        && a.rows.iter().zip(&b.rows).all(|(x, y)| bits(&x.x.q) == bits(&y.x.q) && x.link == y.link)
}

#[test]
fn jitter_is_seeded_and_overtaken_torques_are_discarded_and_counted() {
    for kind in ["uniform", "normal", "exponential"] {
        let k = format!("link.jitter={kind}");
        let (a, b, c) = (jitter(1, &[&k]), jitter(1, &[&k]), jitter(2, &[&k]));
        assert!(same(&a, &b), "{kind}: the same seed gives the same trace");
        assert!(!same(&a, &c), "{kind}: another seed gives another");
        let discarded: u32 = a.rows.iter().map(|r| r.link.unwrap().discarded).sum();
        assert!(discarded > 0, "{kind}: 30 ms of jitter on a 10 ms tick reorders torques");
        let summary = supervisor::output::summary::Summary::of(&a, "jitter", "simulate");
        assert_eq!(summary.link.unwrap().discarded, u64::from(discarded));
        // The torque applied is never older than one applied before: the index k − age
        // never decreases, and ages are at least the constant delay (1 tick).
        let mut newest = None;
        for r in &a.rows {
            let l = r.link.unwrap();
            if let Some(age) = l.age {
                let j = r.tick - u64::from(age);
                assert!(newest.is_none_or(|n| j >= n), "{kind}: tick {}: torque {j} after {newest:?}", r.tick);
                newest = Some(j);
                assert!(age >= 1, "{kind}: tick {}: age {age}", r.tick);
            }
        }
        eprintln!("{kind}: {discarded} of {} torques discarded", a.rows.len());
    }
}

#[test]
fn loss_is_counted_and_a_lost_torque_never_acts() {
    let t = jitter(5, &["link.jitter=uniform", "link.loss=0.2"]);
    let lost: Vec<u64> = t.rows.iter().filter(|r| r.link.unwrap().lost).map(|r| r.tick).collect();
    // Binomial(800, 0.2): 160 ± 11.3.
    assert!((110..210).contains(&lost.len()), "{}", lost.len());
    for r in &t.rows {
        if let Some(age) = r.link.unwrap().age {
            assert!(!lost.contains(&(r.tick - u64::from(age))), "tick {}: a lost torque acted", r.tick);
        }
    }
    let summary = supervisor::output::summary::Summary::of(&t, "loss", "simulate");
    assert_eq!(summary.link.unwrap().lost, lost.len() as u64);
    // Everything lost: the plant applies zero throughout.
    let all = run(&load("thesis/fig3_26", &["link.loss=1"]));
    assert!(all.rows.iter().all(|r| {
        let l = r.link.unwrap();
        l.lost && l.age.is_none() && l.u_applied == Vector2::zeros()
    }));
}

#[test]
fn bad_link_values_are_refused_with_their_key() {
    for (set, key) in [
        ("link.delay_us=-1", "link.delay_us"),
        ("link.loss=1.5", "link.loss"),
        ("link.jitter_us=100", "link.jitter"),
        ("link.jitter=gaussian", "link.jitter"),
        ("link.dely_us=5", "link.dely_us"),
    ] {
        let path = root().join("scenarios/thesis/fig3_26.toml");
        let e = Scenario::load(&path, &[set.to_string()]).expect_err(set);
        assert_eq!(e.key(), key, "{set}: {e}");
    }
}
