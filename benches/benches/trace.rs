//! One trace.csv row of `supervisor run` (two joints, the run's columns): the writer the
//! supervisor uses (`supervisor::output::trace::write_row`, zmij and itoa) beside the same
//! numbers written through `core::fmt` with `{}` (the writer before, kept here as the
//! baseline of the same run).
//!
//! `cargo bench -p tsm-benches --bench trace`

use std::hint::black_box;
use std::io::Write;

use criterion::{criterion_group, criterion_main, Criterion};
use supervisor::output::trace::write_row;
use supervisor::simulate::TraceRow;
use tsm_core::LawId;
use tsm_wire::ipc::TickRecord;

/// A row with typical values: a few digits short of 17 in most fields.
fn row() -> TraceRow<2> {
    let r = TickRecord::<2> {
        tick: 4242,
        q: [0.312_345_678_901_234_5, 1.876_543_210_987_654_3],
        qd: [0.401_234_567_890_123, -0.251_234_567_890_12],
        qr: [0.301_234_567_890_123_4, 1.901_234_567_890_123],
        u: [12.345_678_901_234_56, -3.456_789_012_345_678],
        t_ideal_ns: 4_242_000_000,
        t_wake_ns: 4_242_003_417,
        t_state_sent_ns: 4_242_004_001,
        t_torque_received_ns: 4_242_007_950,
        compute_ns: 1_234,
        ..TickRecord::default()
    };
    let mut row = TraceRow::of_record(&r, 0.001, LawId::Ch3, true, true);
    row.diagnostics = true;
    row.s = nalgebra::Vector2::new(-0.012_345_678_901_234, 0.023_456_789_012_345);
    row.estimates.k_hat =
        [1.234_567_89, 2.345_678_9, 0.345_678_901, 4.567_890_12, 5.678_901_23, 0.006_789_01, 7.890_123_4];
    row.estimates.b_hat = [0.123_456_789_012, 1.234_567_890_123, 2.345_678_901_234];
    row
}

/// The same fields through `{}` (the writer before).
fn write_row_fmt<W: Write>(w: &mut W, r: &TraceRow<2>) -> std::io::Result<()> {
    write!(w, "{}", r.t)?;
    for v in [&r.qr, &r.x.q, &r.e, &r.u] {
        for x in v.iter() {
            write!(w, ",{x}")?;
        }
    }
    write!(w, ",{}", r.law)?;
    for x in r.x.qd.iter().chain(r.s.iter()) {
        write!(w, ",{x}")?;
    }
    for k in r.estimates.k_hat.iter().chain(&r.estimates.b_hat) {
        write!(w, ",{k}")?;
    }
    write!(w, ",otherwise,0")?;
    let x = r.run.as_ref().unwrap();
    write!(w, ",none,none,{},{},{},{},{}", x.stale, x.duplicate, x.roundtrip_ns, x.lateness_ns, x.compute_ns)
}

fn bench(c: &mut Criterion) {
    let r = row();
    let mut buf = Vec::with_capacity(1024);
    let mut g = c.benchmark_group("trace_row");
    g.bench_function("zmij_itoa", |b| {
        b.iter(|| {
            buf.clear();
            write_row(&mut buf, black_box(&r)).unwrap();
            black_box(buf.len())
        })
    });
    g.bench_function("core_fmt_baseline", |b| {
        b.iter(|| {
            buf.clear();
            write_row_fmt(&mut buf, black_box(&r)).unwrap();
            black_box(buf.len())
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
