//! RNEA, CRBA and ABA per call for the two-link (armature 5, 5), the UR5 and the Panda
//! (fingers locked at 0), as Pinocchio's speed anchor times them
//! (`../shared/anchors/pinocchio/run.sh`): each call on the next of 1024 precomputed random
//! states (q uniform in the joint limits, v in ± the velocity limits, a in ±10, τ in ± the effort
//! limits).
//!
//! `cargo bench -p tsm-benches --bench dynamics` (add `-- --quick` for a short run).

use std::hint::black_box;
use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::SVector;
use tsm_model::dynamics::{Chain, ChainOptions, RigidArm};

const STATES: usize = 1024;

struct States<const N: usize> {
    q: Vec<SVector<f64, N>>,
    v: Vec<SVector<f64, N>>,
    a: Vec<SVector<f64, N>>,
    tau: Vec<SVector<f64, N>>,
}

fn states<const N: usize>(chain: &Chain) -> States<N> {
    let mut seed = 0x9E37_79B9_7F4A_7C15_u64;
    let mut u = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let mut s = States { q: vec![], v: vec![], a: vec![], tau: vec![] };
    for _ in 0..STATES {
        let (mut q, mut v, mut a, mut tau) = (SVector::zeros(), SVector::zeros(), SVector::zeros(), SVector::zeros());
        for (i, j) in chain.joints.iter().enumerate() {
            let (lo, hi) = (j.limits.lower.max(-std::f64::consts::TAU), j.limits.upper.min(std::f64::consts::TAU));
            q[i] = 0.5 * (lo + hi) + 0.5 * (hi - lo) * u();
            v[i] = j.limits.velocity.min(10.0) * u();
            a[i] = 10.0 * u();
            tau[i] = j.limits.effort.min(1000.0) * u();
        }
        s.q.push(q);
        s.v.push(v);
        s.a.push(a);
        s.tau.push(tau);
    }
    s
}

fn robot<const N: usize>(c: &mut Criterion, name: &str, urdf: &str, opts: ChainOptions) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../robots").join(urdf);
    let chain = Chain::from_urdf_file(&path, &opts).expect("urdf");
    let arm = RigidArm::<N>::from_chain(&chain).expect("dof");
    let s = states::<N>(&chain);
    let mut g = c.benchmark_group(format!("dynamics/{name}"));
    let mut k = 0;
    g.bench_function("rnea", |b| {
        b.iter(|| {
            k = (k + 1) % STATES;
            black_box(arm.rnea(black_box(&s.q[k]), black_box(&s.v[k]), black_box(&s.a[k])))
        })
    });
    g.bench_function("crba", |b| {
        b.iter(|| {
            k = (k + 1) % STATES;
            black_box(arm.crba(black_box(&s.q[k])))
        })
    });
    g.bench_function("aba", |b| {
        b.iter(|| {
            k = (k + 1) % STATES;
            black_box(arm.aba(black_box(&s.q[k]), black_box(&s.v[k]), black_box(&s.tau[k])))
        })
    });
    g.finish();
}

fn dynamics(c: &mut Criterion) {
    robot::<2>(
        c,
        "twolink",
        "twolink/twolink.urdf",
        ChainOptions { armature: Some(vec![5.0, 5.0]), ..ChainOptions::default() },
    );
    robot::<6>(c, "ur5", "ur5/ur5_robot.urdf", ChainOptions::default());
    robot::<7>(
        c,
        "panda",
        "panda/panda.urdf",
        ChainOptions {
            lock: vec![("panda_finger_joint1".into(), 0.0), ("panda_finger_joint2".into(), 0.0)],
            ..ChainOptions::default()
        },
    );
}

criterion_group!(benches, dynamics);
criterion_main!(benches);
