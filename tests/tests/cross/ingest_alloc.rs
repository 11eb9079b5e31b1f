//! What the supervisor's per-record path allocates while a run goes on: nothing. A record and
//! its diagnostics into the join, the one ingest path (counts, histograms, stalls, the fault
//! policy, the trace.csv row into its buffered file, the summary's running figures and the
//! figures' bounded decimation), in
//! batches as the watch loop drains them.

use supervisor::output::robust::RobustColumns;
use supervisor::output::stream::TraceSink;
use supervisor::run::ingest::RecordIngest;
use supervisor::run::policy::FaultPolicy;
use tsm_model::scenario::Scenario;
use tsm_wire::ipc::{Diagnostics, LawCode, TickRecord};

use tsm_tests::count_allocations as count;

fn record(k: u64) -> TickRecord<2> {
    let x = k as f64 * 1e-3;
    let t_ideal_ns = 1_000_000_000 + k * 1_000_000;
    TickRecord::<2> {
        tick: k,
        q: [0.3 + x.sin() * 0.1, 1.9 - x.cos() * 0.1],
        qd: [0.4 * x.cos(), -0.25 * x.sin()],
        qr: [0.31 + x.sin() * 0.1, 1.91 - x.cos() * 0.1],
        u: [12.3 + x, -3.4 - x],
        t_ideal_ns,
        t_wake_ns: t_ideal_ns + 3_417,
        t_state_sent_ns: t_ideal_ns + 4_001,
        t_state_received_ns: t_ideal_ns + 5_201,
        t_torque_sent_ns: t_ideal_ns + 7_101,
        t_torque_received_ns: t_ideal_ns + 7_950 + k % 977,
        compute_ns: 1_234,
        ..TickRecord::default()
    }
}

#[test]
fn taking_records_allocates_nothing() {
    let dir = std::env::temp_dir().join(format!("tsm-ingest-alloc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let s = Scenario::default();
    let mut sink = TraceSink::<2>::create(&dir, s.dt, true, false, RobustColumns::none(), true, None).unwrap();
    let mut ingest = RecordIngest::<2>::new(s.dt, s.law, true);
    let mut policy = FaultPolicy::new(&s, false);
    let mut batch = |from: u64, ingest: &mut RecordIngest<2>, sink: &mut TraceSink<2>| {
        for k in from..from + 256 {
            ingest.join_mut().record(record(k), 0);
            ingest.join_mut().diagnostics(Diagnostics { tick: k, law: LawCode::CH3, ..Diagnostics::default() });
        }
        let mut taken = 0;
        while ingest.take_next(0, true, false, sink, &mut policy).is_some() {
            taken += 1;
        }
        sink.maybe_flush();
        taken
    };
    // Warm up: the first rows, the first write of the file.
    assert_eq!(batch(0, &mut ingest, &mut sink), 256);
    let mut taken = 0;
    let allocations = count(|| {
        for b in 1..40 {
            taken += batch(b * 256, &mut ingest, &mut sink);
        }
    });
    assert_eq!(taken, 39 * 256, "every record released");
    assert_eq!(allocations, 0, "allocations while taking {taken} records");
    sink.flush();
    let rows = std::fs::read_to_string(dir.join("trace.csv")).unwrap().lines().count();
    assert_eq!(rows, 1 + 40 * 256, "a header and every row");
    std::fs::remove_dir_all(&dir).ok();
}
