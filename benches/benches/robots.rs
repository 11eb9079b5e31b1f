//! One law step of each law and one plant tick for the shipped URDF arms (UR5, N = 6; Panda,
//! N = 7), and one whole node tick (plant begin, controller answer, plant finish) as the stack
//! runs it.
//!
//! `cargo bench -p tsm-benches --bench robots`.

use std::hint::black_box;
use std::path::Path;

use controller_proc::{Answer, Controller, ControllerNode};
use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::SVector;
use plant_proc::{JointState, Plant, PlantModel, PlantNode};
use tsm_core::LawId;
use tsm_model::reference::ReferenceGenerator;
use tsm_model::scenario::Scenario;

fn scenario(name: &str, overrides: &[&str]) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/robots").join(format!("{name}.toml"));
    let overrides: Vec<String> = overrides.iter().map(|o| o.to_string()).collect();
    Scenario::load(&path, &overrides).expect("scenario")
}

fn robot<const N: usize>(c: &mut Criterion, name: &str, file: &str) {
    robot_with::<N>(c, name, file, &[]);
}

fn robot_with<const N: usize>(c: &mut Criterion, name: &str, file: &str, overrides: &[&str]) {
    let s = scenario(file, overrides);
    let mut g = c.benchmark_group(format!("robots/{name}"));
    // A state near the reference, 0.5 s into the run (the laws off their first tick).
    let mut reference = ReferenceGenerator::<N>::new(s.reference_model(), s.dt);
    let r = reference.at(500);
    let q = r.qr + SVector::<f64, N>::repeat(1e-3);
    let qd = r.qdr + SVector::<f64, N>::repeat(-2e-3);
    for law in [LawId::Ch3, LawId::Ch4] {
        let mut ctl = Controller::<N>::from_scenario(&s);
        ctl.switch_to(law);
        // Only the active law: the reset policy steps one law per tick.
        let mut one = s.clone();
        one.controller.switch_policy = tsm_model::scenario::SwitchPolicy::Reset;
        let mut single = Controller::<N>::from_scenario(&one);
        single.switch_to(law);
        let mut k = 500;
        g.bench_function(format!("{law}_step"), |b| {
            b.iter(|| {
                k += 1;
                black_box(single.step(black_box(k), black_box(&q), black_box(&qd), black_box(&r)))
            })
        });
        g.bench_function(format!("both_laws_{law}_active"), |b| {
            b.iter(|| {
                k += 1;
                black_box(ctl.step(black_box(k), black_box(&q), black_box(&qd), black_box(&r)))
            })
        });
    }
    let mut plant = Plant::<N>::from_scenario(&s);
    let x = JointState { q, qd };
    let u = SVector::<f64, N>::repeat(1.0);
    g.bench_function("plant_step", |b| b.iter(|| black_box(plant.step(black_box(&x), black_box(&u)))));
    let mut pnode = PlantNode::<N>::new(&s).expect("plant");
    let mut cnode = ControllerNode::<N>::new(&s, false, None).expect("controller");
    let mut k = 0;
    g.bench_function("node_tick", |b| {
        b.iter(|| {
            if k + 1 >= pnode.ticks() {
                pnode = PlantNode::<N>::new(&s).expect("plant");
                cnode = ControllerNode::<N>::new(&s, false, None).expect("controller");
                k = 0;
            }
            let state = pnode.begin(k, 0, 0, false);
            if let Answer::Send { torque, .. } = cnode.answer(&state, 0, || 0) {
                pnode.offer(&torque, 0);
            }
            k += 1;
            black_box(pnode.finish(false))
        })
    });
    g.finish();
}

fn robots(c: &mut Criterion) {
    robot::<6>(c, "ur5", "ur5_ch4_bl");
    robot::<7>(c, "panda", "panda_ch4_bl");
    // The same arm with the code's Frobenius norm for ‖C B M0⁻¹‖ in place of the induced
    // 2-norm (an eigenvalue per tick): what that eigenvalue costs the Chapter 4 step.
    robot_with::<7>(c, "panda_frobenius", "panda_ch4_bl", &["variant.norm=frobenius"]);
}

criterion_group!(benches, robots);
criterion_main!(benches);
