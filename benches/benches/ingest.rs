//! The supervisor's work per record while a two-link stack runs in real time: the plant's
//! record and the controller's diagnostics into the join, then the one ingest path
//! (`supervisor::run::ingest::RecordIngest::take_next`): counts, histograms, stalls, the fault
//! policy, the trace.csv row into its buffered file and the summary's running figures. Batches
//! of 256 records, as the watch loop drains them; the figure is per record.
//!
//! `cargo bench -p tsm-benches --bench ingest`

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use supervisor::output::robust::RobustColumns;
use supervisor::output::stream::TraceSink;
use supervisor::run::ingest::RecordIngest;
use supervisor::run::policy::FaultPolicy;
use tsm_model::scenario::Scenario;
use tsm_wire::ipc::{BranchCode, Diagnostics, LawCode, TickRecord};

const BATCH: u64 = 256;

/// Tick `k`'s record of a 1 kHz run that met its deadline, with typical values.
fn record(k: u64) -> TickRecord<2> {
    let x = k as f64 * 1e-3;
    let t_ideal_ns = 1_000_000_000 + k * 1_000_000;
    TickRecord::<2> {
        tick: k,
        q: [0.312_345_678_901_234_5 + x.sin() * 0.1, 1.876_543_210_987_654_3 - x.cos() * 0.1],
        qd: [0.401_234_567_890_123 * x.cos(), -0.251_234_567_890_12 * x.sin()],
        qr: [0.301_234_567_890_123_4 + x.sin() * 0.1, 1.901_234_567_890_123 - x.cos() * 0.1],
        u: [12.345_678_901_234_56 + x, -3.456_789_012_345_678 - x],
        t_ideal_ns,
        t_wake_ns: t_ideal_ns + 3_417 + k % 977,
        t_state_sent_ns: t_ideal_ns + 4_001 + k % 977,
        t_state_received_ns: t_ideal_ns + 5_201 + k % 977,
        t_torque_sent_ns: t_ideal_ns + 7_101 + k % 977,
        t_torque_received_ns: t_ideal_ns + 7_950 + k % 977,
        compute_ns: 1_234 + k % 131,
        ..TickRecord::default()
    }
}

/// Tick `k`'s diagnostics from ch3.
fn diagnostics(k: u64) -> Diagnostics<2> {
    let x = k as f64 * 1e-3;
    Diagnostics {
        tick: k,
        state_seq: k,
        s: [-0.012_345_678_901_234 * x.cos(), 0.023_456_789_012_345 * x.sin()],
        k_hat: [1.234_567_89 + x, 2.345_678_9, 0.345_678_901, 4.567_890_12, 5.678_901_23, 0.006_789_01, 7.890_123_4],
        b_hat: [0.123_456_789_012, 1.234_567_890_123, 2.345_678_901_234],
        law: LawCode::CH3,
        branch: BranchCode::default(),
        u: [12.345_678_901_234_56 + x, -3.456_789_012_345_678 - x],
        ..Diagnostics::default()
    }
}

fn bench(c: &mut Criterion) {
    let dir = std::env::temp_dir().join(format!("tsm-bench-ingest-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let s = Scenario::default();
    let mut sink = TraceSink::<2>::create(&dir, s.dt, true, false, RobustColumns::none(), false, None).unwrap();
    let mut ingest = RecordIngest::<2>::new(s.dt, s.law, true);
    let mut policy = FaultPolicy::new(&s, false);
    let mut next = 0_u64;
    let mut g = c.benchmark_group("ingest");
    g.throughput(Throughput::Elements(BATCH));
    g.bench_function("record_with_diagnostics", |b| {
        b.iter_custom(|iters| {
            let mut spent = Duration::ZERO;
            for _ in 0..iters {
                let started = Instant::now();
                let now = started.elapsed().as_nanos() as u64;
                for k in next..next + BATCH {
                    ingest.join_mut().record(record(k), now);
                    ingest.join_mut().diagnostics(diagnostics(k));
                }
                let mut taken = 0;
                while let Some(t) = ingest.take_next(now, true, false, &mut sink, &mut policy) {
                    black_box(t);
                    taken += 1;
                }
                spent += started.elapsed();
                assert_eq!(taken, BATCH, "every record is released");
                next += BATCH;
                sink.maybe_flush();
            }
            spent
        })
    });
    g.finish();
    drop(sink);
    std::fs::remove_dir_all(&dir).ok();
}

criterion_group!(benches, bench);
criterion_main!(benches);
