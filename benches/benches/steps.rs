//! One law step and one plant step for each law and model, and a whole 800-tick thesis run.
//!
//! `cargo bench -p tsm-benches` (add `-- --quick` for a short run).

use std::hint::black_box;
use std::path::Path;

use controller_proc::Controller;
use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector2;
use plant_proc::{Plant, PlantModel};
use tsm_model::reference::ReferencePoint;
use tsm_model::scenario::Scenario;

fn scenario(rel: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios").join(format!("{rel}.toml"));
    Scenario::load(&path, &[]).expect("scenario")
}

/// A state a little off the reference, where the switching branch acts.
fn state() -> (Vector2<f64>, Vector2<f64>, ReferencePoint<2>) {
    let r = ReferencePoint {
        qr: Vector2::new(0.3, 1.9),
        qdr: Vector2::new(0.35, -0.2),
        qddr: Vector2::new(1.2, -0.8),
        r: Vector2::new(5.0, 5.0),
    };
    (Vector2::new(0.31, 1.87), Vector2::new(0.4, -0.25), r)
}

fn law_steps(c: &mut Criterion) {
    let mut g = c.benchmark_group("law_step");
    for (label, rel) in [
        ("ch3_appendix", "thesis/fig3_11"),
        ("ch3_appendix_boundary_layer", "thesis/fig3_26"),
        ("ch3_derived", "standard/fig3_11"),
        ("ch4_appendix", "thesis/fig4_32"),
        ("ch4_appendix_boundary_layer", "thesis/fig4_44"),
        ("ch4_derived", "standard/fig4_32"),
    ] {
        let mut s = scenario(rel);
        // Only the active law steps (no shadow law), to time one law.
        s.controller.switch_policy = tsm_model::scenario::SwitchPolicy::Reset;
        let mut controller = Controller::<2>::from_scenario(&s);
        let (q, qd, r) = state();
        g.bench_function(label, |b| {
            b.iter(|| black_box(controller.step(black_box(5), black_box(&q), black_box(&qd), &r)))
        });
    }
    let s = scenario("default");
    let mut both = Controller::<2>::from_scenario(&s);
    let (q, qd, r) = state();
    g.bench_function("both_laws_warm", |b| {
        b.iter(|| black_box(both.step(black_box(5), black_box(&q), black_box(&qd), &r)))
    });
    g.finish();
}

fn plant_steps(c: &mut Criterion) {
    let mut g = c.benchmark_group("plant_step");
    for (label, rel, substeps) in [
        ("thesis_appendix", "thesis/fig3_11", 1),
        ("planar_2link_rk4", "standard/fig3_11", 1),
        ("planar_2link_rk4_x10", "standard/fig3_11", 10),
    ] {
        let mut s = scenario(rel);
        s.plant.substeps = substeps;
        let mut plant = Plant::<2>::from_scenario(&s);
        let x = plant.initial_state();
        let u = Vector2::new(3.0, -2.0);
        g.bench_function(label, |b| b.iter(|| black_box(plant.step(black_box(&x), black_box(&u)))));
    }
    g.finish();
}

/// One plant tick through the node (state out, a zero torque in, the arm stepped) on the
/// standard arm, bare and with every robustness key: two disturbance terms (a seeded noise and
/// a sine), viscous and Coulomb friction, and an encoder with noise and a filtered velocity.
fn plant_ticks(c: &mut Criterion) {
    let mut g = c.benchmark_group("plant_tick");
    let extra = "[plant.friction]\nviscous = 0.2\ncoulomb = 0.3\nvelocity_scale = 0.05\n\
        [[disturbance]]\nkind = \"noise\"\namplitude = 1.0\nbandwidth_hz = 20.0\nseed = 1\n\
        [[disturbance]]\nkind = \"sine\"\namplitude = 2.0\nfrequency_hz = 1.0\n\
        [sensor]\ncounts_per_rev = 4096\nnoise_rms = 0.0005\nvelocity = \"filtered\"\ncutoff_hz = 40.0\n";
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/standard/fig3_11.toml");
    let text = std::fs::read_to_string(&path).expect("scenario").replace("ticks = 8000", "ticks = 100000000");
    for (label, body) in [("bare", text.clone()), ("disturbance_friction_sensor", format!("{text}\n{extra}"))] {
        let s = Scenario::parse(&body, &path, &[]).expect("scenario");
        let mut node = plant_proc::PlantNode::<2>::new(&s).expect("node");
        let mut k = 0u64;
        g.bench_function(label, |b| {
            b.iter(|| {
                let st = node.begin(k, 0, 0, false);
                let u = tsm_wire::ipc::TorqueSample { tick: k, state_seq: st.seq, ..Default::default() };
                node.offer(&u, 0);
                k += 1;
                black_box(node.finish(false).0)
            })
        });
    }
    g.finish();
}

fn whole_runs(c: &mut Criterion) {
    let mut g = c.benchmark_group("thesis_run_800_ticks");
    for name in ["fig3_11", "fig3_26", "fig4_32", "fig4_44"] {
        let s = scenario(&format!("thesis/{name}"));
        g.bench_function(name, |b| b.iter(|| black_box(supervisor::simulate::run::<2>(black_box(&s)))));
    }
    g.finish();
}

criterion_group!(benches, law_steps, plant_steps, plant_ticks, whole_runs);
criterion_main!(benches);
