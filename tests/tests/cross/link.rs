//! `[link]`: the emulated torque link (docs/latency-margins.md), in `simulate`.
//!
//! - `delay_us = 0` is bit-identical to no link;
//! - thesis-appendix with `delay_us = m·dt` follows a delay line of the law outputs built here
//!   from the plant model, the controller and the reference directly;
//! - a sub-tick delay on planar-2link: the piecewise RK4 split against a fine-step
//!   integration of the same piecewise-constant torque;
//! - jitter is seeded; torques overtaken are discarded and counted; loss is counted;
//! - the state path (`path = "state" | "both"`, sensor delay): zero delay is bit-identical to
//!   no link, m ticks on thesis-appendix follow the same hand-built delay line (the law is
//!   stepped on the same states in the same order, only later), a sub-tick state delay on
//!   planar-2link equals the same torque delay bit for bit, `both` adds the two paths, and
//!   each row's `u` is the law's output for that row's own state (NaN when it never got one).

use nalgebra::{SVector, Vector2};
use plant_proc::{rk4, JointState, Plant, PlantModel};
use supervisor::simulate::{self, Trace};
use tsm_model::arm::Planar2LinkArm;
use tsm_model::reference::ReferenceGenerator;
use tsm_model::scenario::Scenario;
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
            assert!(l.lost == 0 && l.discarded == 0);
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
    let lost: Vec<u64> = t.rows.iter().filter(|r| r.link.unwrap().lost > 0).map(|r| r.tick).collect();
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
        l.lost == 1 && l.age.is_none() && l.u_applied == Vector2::zeros()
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

#[test]
fn state_path_zero_delay_is_bit_identical_to_no_link() {
    for rel in ["thesis/fig3_26", "thesis/fig4_44", "standard/fig3_08", "standard/fig4_47"] {
        let plain = run(&load(rel, &[]));
        for path in ["state", "both"] {
            let linked = run(&load(rel, &["link.delay_us=0", &format!("link.path={path}")]));
            assert_eq!(plain.rows.len(), linked.rows.len(), "{rel} {path}");
            for (a, b) in plain.rows.iter().zip(&linked.rows) {
                for (x, y, what) in [(&a.x.q, &b.x.q, "q"), (&a.x.qd, &b.x.qd, "qd"), (&a.u, &b.u, "u")] {
                    assert_eq!(bits(x), bits(y), "{rel} {path}: {what} at tick {}", a.tick);
                }
                assert_eq!((a.estimates, a.s, a.branch), (b.estimates, b.s, b.branch), "{rel} {path}: tick {}", a.tick);
                let l = b.link.expect("link columns");
                assert_eq!(bits(&l.u_applied), bits(&a.u), "{rel} {path}: ua at tick {}", a.tick);
                assert_eq!((l.age, l.lost, l.discarded), (Some(0), 0, 0), "{rel} {path}: tick {}", a.tick);
            }
        }
    }
}

#[test]
fn thesis_appendix_sensor_delay_of_m_ticks_follows_the_hand_built_delay_line() {
    // `state` with m ticks, and `both` with m ticks on each path (2m in all).
    for (rel, m, path) in [
        ("thesis/fig3_26", 1, "state"),
        ("thesis/fig3_26", 3, "state"),
        ("thesis/fig4_44", 2, "both"),
        ("thesis/fig4_32", 5, "state"),
    ] {
        let dt = load(rel, &[]).dt;
        let delay_us = m as f64 * dt * 1e6;
        let s = load(rel, &[&format!("link.delay_us={delay_us}"), &format!("link.path={path}")]);
        let total = if path == "both" { 2 * m } else { m };
        let (xs, us) = hand_delay_line(&s, total);
        let trace = run(&s);
        assert!(trace.safety_stop.is_none(), "{rel} m={m} {path}: {:?}", trace.safety_stop);
        assert_eq!(trace.rows.len(), xs.len());
        let n = xs.len();
        for (k, r) in trace.rows.iter().enumerate() {
            assert_eq!(bits(&r.x.q), bits(&xs[k].q), "{rel} m={m} {path}: q at tick {k}");
            assert_eq!(bits(&r.x.qd), bits(&xs[k].qd), "{rel} m={m} {path}: qd at tick {k}");
            // The row's u: the law's output for the row's own state, computed m ticks later;
            // the last m states were still on their way when the run ended.
            if k + m < n {
                assert_eq!(bits(&r.u), bits(&us[k]), "{rel} m={m} {path}: u at tick {k}");
                assert!(r.diagnostics && r.branch.is_some(), "{rel} m={m} {path}: tick {k}");
            } else {
                assert!(r.u.iter().all(|v| v.is_nan()), "{rel} m={m} {path}: u at tick {k}: {:?}", r.u);
                assert!(r.branch.is_none(), "{rel} m={m} {path}: no law output at tick {k}");
            }
            let l = r.link.unwrap();
            let expect = if k >= total { us[k - total] } else { Vector2::zeros() };
            assert_eq!(bits(&l.u_applied), bits(&expect), "{rel} m={m} {path}: ua at tick {k}");
            assert_eq!(l.age, (k >= total).then_some(total as u32), "{rel} m={m} {path}: age at tick {k}");
        }
    }
}

#[test]
fn a_sub_tick_sensor_delay_on_planar_2link_is_the_same_torque_delay() {
    // The same arrival times t_k + 2.5 ms, the law stepped on the same states: bit for bit the
    // torque path's trajectory (which the fine-step test above checks against RK4 pieces).
    for rel in ["standard/fig3_26", "standard/fig4_44"] {
        let torque = run(&load(rel, &["link.delay_us=2500"]));
        let state = run(&load(rel, &["link.delay_us=2500", "link.path=state"]));
        let both = run(&load(rel, &["link.delay_us=1250", "link.path=both"]));
        for (name, t) in [("state", &state), ("both", &both)] {
            assert_eq!(torque.rows.len(), t.rows.len());
            for (a, b) in torque.rows.iter().zip(&t.rows) {
                assert_eq!(bits(&a.x.q), bits(&b.x.q), "{rel} {name}: q at tick {}", a.tick);
                assert_eq!(bits(&a.x.qd), bits(&b.x.qd), "{rel} {name}: qd at tick {}", a.tick);
                let (la, lb) = (a.link.unwrap(), b.link.unwrap());
                assert_eq!(
                    (bits(&la.u_applied), la.age),
                    (bits(&lb.u_applied), lb.age),
                    "{rel} {name}: tick {}",
                    a.tick
                );
                if b.u.iter().all(|v| v.is_finite()) {
                    assert_eq!(bits(&a.u), bits(&b.u), "{rel} {name}: u at tick {}", a.tick);
                }
            }
            // The states that reach the controller after the last tick: `state` (2.5 ms) those
            // of the last 2 ticks, `both` (1.25 ms each way) that of the last one.
            let nan = t.rows.iter().filter(|r| r.u.iter().any(|v| v.is_nan())).count();
            assert_eq!(nan, if name == "state" { 2 } else { 1 }, "{rel} {name}");
        }
    }
}

#[test]
fn state_path_jitter_and_loss_are_seeded_counted_and_never_act() {
    for path in ["state", "both"] {
        let p = format!("link.path={path}");
        let (a, b, c) = (
            jitter(1, &["link.jitter=uniform", "link.loss=0.2", &p]),
            jitter(1, &["link.jitter=uniform", "link.loss=0.2", &p]),
            jitter(2, &["link.jitter=uniform", "link.loss=0.2", &p]),
        );
        assert!(same(&a, &b), "{path}: the same seed gives the same trace");
        assert!(!same(&a, &c), "{path}: another seed gives another");
        let lost: Vec<u64> = a.rows.iter().filter(|r| r.link.unwrap().lost > 0).map(|r| r.tick).collect();
        let lost_samples: u32 = a.rows.iter().map(|r| r.link.unwrap().lost).sum();
        let discarded: u32 = a.rows.iter().map(|r| r.link.unwrap().discarded).sum();
        // Over the n rows (`both` diverges before the end under 10–40 ms each way): `state`
        // loses Binomial(n, 0.2) states, n·0.2 ± 5σ; `both` those and 0.2 of the torques of the
        // states delivered, so between the states' share and 0.36·n (± 5σ).
        let n = a.rows.len() as f64;
        let sigma = (n * 0.2 * 0.8).sqrt();
        let (lo, hi) = if path == "state" { (0.2 * n, 0.2 * n) } else { (0.2 * n, 0.36 * n) };
        let l = f64::from(lost_samples);
        assert!(l >= lo - 5.0 * sigma && l <= hi + 5.0 * sigma, "{path}: {lost_samples} lost over {n} rows");
        if path == "state" {
            assert_eq!(lost_samples as usize, lost.len(), "one state per row");
        }
        assert!(discarded > 0, "{path}: 30 ms of jitter on a 10 ms tick reorders samples");
        let summary = supervisor::output::summary::Summary::of(&a, "loss", "simulate");
        let ls = summary.link.unwrap();
        assert_eq!((ls.lost, ls.discarded), (u64::from(lost_samples), u64::from(discarded)), "{path}");
        // A row whose state was lost has no law output; a lost torque or state never acts.
        let mut newest = None;
        for r in &a.rows {
            let l = r.link.unwrap();
            if path == "state" && l.lost > 0 {
                assert!(r.u.iter().all(|v| v.is_nan()), "{path}: tick {}: a lost state got a law output", r.tick);
            }
            if let Some(age) = l.age {
                let j = r.tick - u64::from(age);
                if path == "state" {
                    assert!(!lost.contains(&j), "{path}: tick {}: the torque of lost state {j} acted", r.tick);
                }
                assert!(newest.is_none_or(|n| j >= n), "{path}: tick {}: torque {j} after {newest:?}", r.tick);
                newest = Some(j);
            }
        }
        eprintln!("{path}: {lost_samples} lost, {discarded} discarded of {} ticks", a.rows.len());
    }
}

#[test]
fn a_bad_link_path_is_refused_with_its_key() {
    let path = root().join("scenarios/thesis/fig3_26.toml");
    let e = Scenario::load(&path, &["link.path=sensor".to_string()]).expect_err("sensor");
    assert_eq!(e.key(), "link.path", "{e}");
}
