//! Helpers shared by the cross-crate tests: loading scenarios and the reference traces.

use std::path::{Path, PathBuf};

use tsm_model::scenario::Scenario;

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root").to_path_buf()
}

/// Loads `scenarios/<rel>.toml`.
pub fn scenario(rel: &str) -> Scenario {
    let path = root().join("scenarios").join(format!("{rel}.toml"));
    Scenario::load(&path, &[]).unwrap_or_else(|e| panic!("{e}"))
}

/// One row of a reference trace (`tests/data/*.csv`, made by the thesis code in Octave).
#[derive(Debug, Clone)]
pub struct RefRow {
    /// t, s.
    pub t: f64,
    /// q1, q2.
    pub q: [f64; 2],
    /// u1, u2.
    pub u: [f64; 2],
    /// e1, e2.
    pub e: [f64; 2],
    /// Estimates (k1..k7 or b0..b2).
    pub estimates: Vec<f64>,
}

/// Loads `tests/data/<name>.csv`.
pub fn reference_trace(name: &str) -> Vec<RefRow> {
    let path = root().join("tests/data").join(format!("{name}.csv"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap_or_else(|| panic!("no column {n}"));
    let (t, q1, q2, u1, u2, e1, e2) = (col("t"), col("q1"), col("q2"), col("u1"), col("u2"), col("e1"), col("e2"));
    let est: Vec<usize> = header
        .iter()
        .enumerate()
        .filter(|(_, h)| (h.starts_with('k') || h.starts_with('b')) && h.len() == 2)
        .map(|(i, _)| i)
        .collect();
    lines
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().expect("number")).collect();
            RefRow {
                t: v[t],
                q: [v[q1], v[q2]],
                u: [v[u1], v[u2]],
                e: [v[e1], v[e2]],
                estimates: est.iter().map(|&i| v[i]).collect(),
            }
        })
        .collect()
}

/// The first time after which |e| stays below `band` (per joint) in a series of (t, e).
pub fn settling_time(rows: &[(f64, [f64; 2])], band: f64) -> [Option<f64>; 2] {
    let mut since = [None, None];
    for (t, e) in rows {
        for j in 0..2 {
            if e[j].abs() < band {
                since[j].get_or_insert(*t);
            } else {
                since[j] = None;
            }
        }
    }
    since
}

/// Nearest-rank quantile.
pub fn quantile(mut v: Vec<f64>, p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    let rank = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len());
    v[rank - 1]
}

/// Mean |u(k+1) − u(k)| per joint over t ≥ `from` s: a chattering measure.
pub fn mean_abs_du(rows: &[(f64, [f64; 2])], from: f64) -> [f64; 2] {
    let late: Vec<&(f64, [f64; 2])> = rows.iter().filter(|(t, _)| *t >= from - 1e-9).collect();
    std::array::from_fn(|j| {
        let sum: f64 = late.windows(2).map(|w| (w[1].1[j] - w[0].1[j]).abs()).sum();
        sum / (late.len() - 1) as f64
    })
}

/// A global allocator that counts, per thread, the allocations and reallocations made (other
/// test threads do not disturb the count). Install it in a test binary with
/// `#[global_allocator] static A: tsm_tests::ThreadCountingAllocator = tsm_tests::ThreadCountingAllocator;`
/// and measure with [`count_allocations`].
pub struct ThreadCountingAllocator;

thread_local! {
    static ALLOCATIONS: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

fn bump() {
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: forwards to the system allocator unchanged.
unsafe impl std::alloc::GlobalAlloc for ThreadCountingAllocator {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        bump();
        // SAFETY: same contract as the caller's.
        unsafe { std::alloc::System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { std::alloc::System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: std::alloc::Layout, new_size: usize) -> *mut u8 {
        bump();
        // SAFETY: same contract as the caller's.
        unsafe { std::alloc::System.realloc(ptr, layout, new_size) }
    }
}

/// Allocations made by `f` on this thread (needs [`ThreadCountingAllocator`] installed).
pub fn count_allocations<F: FnOnce()>(f: F) -> usize {
    let before = ALLOCATIONS.with(std::cell::Cell::get);
    f();
    ALLOCATIONS.with(std::cell::Cell::get) - before
}
