//! The law's step as criterion times it (back to back, warm) beside the same step taken once
//! per tick after the controller's own wait (`spin`, `hybrid`), timed as controller-proc times
//! `compute`: a clock read before the step and one after it. Same process, same controller,
//! same state, one run: the ratios say what the wait between two ticks costs the step by
//! itself (caches, TLB, the core's state after spinning or sleeping), apart from the other
//! processes of a stack.
//!
//! `cargo bench -p tsm-benches --bench paced` (`-- --ticks N`, default 3000 per case; the
//! cases run at 1 kHz).

use std::hint::black_box;
use std::path::Path;

use controller_proc::Controller;
use hdrhistogram::Histogram;
use nalgebra::SVector;
use tsm_core::WaitKind;
use tsm_model::reference::ReferenceGenerator;
use tsm_model::scenario::Scenario;
use tsm_runtime::rt::{now_ns, WaitStrategy};

const PERIOD_NS: u64 = 1_000_000;

fn scenario(rel: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios").join(format!("{rel}.toml"));
    Scenario::load(&path, &[]).expect("scenario")
}

/// p50 and p99 of one case, ns.
#[derive(Clone, Copy)]
struct Figures {
    p50: u64,
    p99: u64,
}

/// `ticks` steps of `s`'s controller (both laws, as the stack runs them), each after waiting
/// for the next tick with `wait` (`None`: back to back).
fn case<const N: usize>(s: &Scenario, wait: Option<WaitKind>, ticks: u64) -> Figures {
    let mut ctl = Controller::<N>::from_scenario(s);
    let mut reference = ReferenceGenerator::<N>::new(s.reference_model(), s.dt);
    let r = reference.at(500);
    let q = r.qr + SVector::<f64, N>::repeat(1e-3);
    let qd = r.qdr + SVector::<f64, N>::repeat(-2e-3);
    let mut h = Histogram::<u64>::new_with_bounds(1, 1_000_000_000, 3).expect("bounds");
    let strategy = wait.map(|w| WaitStrategy::for_realtime(w, s.realtime.spin_margin_us, PERIOD_NS));
    // Warm up, then measure.
    for k in 0..200 {
        black_box(ctl.step(500 + k, &q, &qd, &r));
    }
    let mut due = now_ns() + PERIOD_NS;
    for k in 0..ticks {
        if let Some(w) = &strategy {
            w.wait_until(due);
            due += PERIOD_NS;
        }
        let t0 = now_ns();
        black_box(ctl.step(black_box(700 + k), black_box(&q), black_box(&qd), black_box(&r)));
        let t1 = now_ns();
        h.saturating_record(t1.saturating_sub(t0).max(1));
    }
    Figures { p50: h.value_at_quantile(0.5), p99: h.value_at_quantile(0.99) }
}

fn arm<const N: usize>(label: &str, s: &Scenario, ticks: u64) {
    let warm = case::<N>(s, None, ticks);
    println!(
        "{label:<28} {:<12} p50 {:>8.2} µs  p99 {:>8.2} µs",
        "back to back",
        warm.p50 as f64 / 1e3,
        warm.p99 as f64 / 1e3
    );
    for w in [WaitKind::Spin, WaitKind::Hybrid] {
        let f = case::<N>(s, Some(w), ticks);
        println!(
            "{label:<28} {:<12} p50 {:>8.2} µs  p99 {:>8.2} µs  ({:.2}× / {:.2}× back to back)",
            format!("after {}", w.as_str()),
            f.p50 as f64 / 1e3,
            f.p99 as f64 / 1e3,
            f.p50 as f64 / warm.p50.max(1) as f64,
            f.p99 as f64 / warm.p99.max(1) as f64,
        );
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let mut ticks = 3000;
    while let Some(a) = args.next() {
        if a == "--ticks" {
            ticks = args.next().and_then(|v| v.parse().ok()).expect("--ticks N");
        }
    }
    println!("law step (both laws, as the stack steps them), {ticks} steps a case, 1 kHz");
    arm::<2>("two-link (default.toml)", &scenario("default"), ticks);
    arm::<6>("UR5 (robots/ur5_ch3.toml)", &scenario("robots/ur5_ch3"), ticks);
}
