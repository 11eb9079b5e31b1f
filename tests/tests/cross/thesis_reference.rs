//! `scenarios/thesis/` against the traces of the thesis code itself (tests/data, made by
//! appendices B and C run in Octave; see tests/data/REFERENCE.md).
//!
//! `*_is_bit_identical_to_the_reference` asserts docs/thesis.md's claim, every bit of every row;
//! the tolerance tests below are the portable fallback for platforms where it is not run.

use tsm_tests::{mean_abs_du, quantile, reference_trace, scenario, settling_time, RefRow};

struct Deviation {
    max_dq: f64,
    max_du: f64,
    identical_rows: usize,
}

fn compare(name: &str, until: f64) -> (Vec<RefRow>, supervisor::simulate::Trace<2>, Deviation) {
    let reference = reference_trace(name);
    let trace = supervisor::simulate::run::<2>(&scenario(&format!("thesis/{name}")));
    assert_eq!(trace.rows.len(), reference.len(), "{name}: row count");
    let mut d = Deviation { max_dq: 0.0, max_du: 0.0, identical_rows: 0 };
    for (r, o) in reference.iter().zip(&trace.rows) {
        assert_eq!(r.t, o.t, "{name}: time column");
        if r.q == [o.x.q[0], o.x.q[1]] && r.u == [o.u[0], o.u[1]] {
            d.identical_rows += 1;
        }
        if r.t <= until + 1e-9 {
            for j in 0..2 {
                d.max_dq = d.max_dq.max((r.q[j] - o.x.q[j]).abs());
                d.max_du = d.max_du.max((r.u[j] - o.u[j]).abs());
            }
        }
    }
    eprintln!(
        "{name}: max |Δq| = {:e}, max |Δu| = {:e} for t ≤ {until} s; {}/{} rows bit-identical",
        d.max_dq,
        d.max_du,
        d.identical_rows,
        reference.len()
    );
    (reference, trace, d)
}

/// Every one of the reference's rows of q, u, e and the estimates equals ours to the last bit
/// (`f64::to_bits`), and the time column too. Panics at the first row that differs, with both
/// values, their bits and their distance in ulps.
fn assert_bit_identical(name: &str) {
    let reference = reference_trace(name);
    let trace = supervisor::simulate::run::<2>(&scenario(&format!("thesis/{name}")));
    assert_eq!(trace.rows.len(), 800, "{name}: row count of ours");
    assert_eq!(reference.len(), 800, "{name}: row count of the reference");
    for (n, (r, o)) in reference.iter().zip(&trace.rows).enumerate() {
        // The columns k1..k7 (Chapter 3) or b0..b2 (Chapter 4).
        let (estimates, letter, base): (&[f64], char, usize) = match r.estimates.len() {
            7 => (&o.estimates.k_hat, 'k', 1),
            3 => (&o.estimates.b_hat, 'b', 0),
            k => panic!("{name}: {k} estimate columns"),
        };
        let fixed = [("t", r.t, o.t), ("q1", r.q[0], o.x.q[0]), ("q2", r.q[1], o.x.q[1]), ("u1", r.u[0], o.u[0])]
            .into_iter()
            .chain([("u2", r.u[1], o.u[1]), ("e1", r.e[0], o.e[0]), ("e2", r.e[1], o.e[1])])
            .map(|(c, a, b)| (c.to_string(), a, b));
        let adaptive =
            r.estimates.iter().zip(estimates).enumerate().map(|(i, (a, b))| (format!("{letter}{}", i + base), *a, *b));
        for (col, want, got) in fixed.chain(adaptive) {
            assert!(
                want.to_bits() == got.to_bits(),
                "{name}: row {n} (t = {}), column {col}: reference {want:e} ({:#018x}), ours {got:e} ({:#018x}), {} ulp apart",
                r.t,
                want.to_bits(),
                got.to_bits(),
                (want.to_bits() as i64).wrapping_sub(got.to_bits() as i64).unsigned_abs()
            );
        }
    }
}

// Bit identity needs the same libm as the reference's port was checked with: the laws and the
// plant call sin, cos, powf and exp, whose last bit IEEE 754 leaves to the platform's libm
// (here glibc on x86_64). Elsewhere the tolerance tests below are the check.
#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
#[test]
fn fig3_11_is_bit_identical_to_the_reference() {
    assert_bit_identical("fig3_11");
}

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
#[test]
fn fig3_26_is_bit_identical_to_the_reference() {
    assert_bit_identical("fig3_26");
}

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
#[test]
fn fig4_32_is_bit_identical_to_the_reference() {
    assert_bit_identical("fig4_32");
}

/// The boundary-layer run is numerically stable: the whole trace matches.
#[test]
fn fig3_26_matches_the_whole_trace() {
    let (reference, trace, d) = compare("fig3_26", 8.0);
    assert!(d.max_dq <= 1e-9, "max |Δq| = {}", d.max_dq);
    assert!(d.max_du <= 1e-6, "max |Δu| = {}", d.max_du);
    // The estimates too.
    for (r, o) in reference.iter().zip(&trace.rows) {
        for (i, k) in r.estimates.iter().enumerate() {
            assert!(
                (k - o.estimates.k_hat[i]).abs() <= 1e-9,
                "t = {}: k{} {} vs {}",
                r.t,
                i + 1,
                k,
                o.estimates.k_hat[i]
            );
        }
    }
}

/// Runs without a boundary layer are chaotic at the last bit: pointwise to 1 s, then by statistics.
fn chaotic_case(name: &str) {
    let (reference, trace, d) = compare(name, 1.0);
    assert!(d.max_dq <= 1e-8, "{name}: max |Δq| = {} for t ≤ 1 s", d.max_dq);
    assert!(d.max_du <= 1e-4, "{name}: max |Δu| = {} for t ≤ 1 s", d.max_du);

    let ours: Vec<(f64, [f64; 2])> = trace.rows.iter().map(|r| (r.t, [r.e[0], r.e[1]])).collect();
    let theirs: Vec<(f64, [f64; 2])> = reference.iter().map(|r| (r.t, r.e)).collect();
    let (so, st) = (settling_time(&ours, 0.01), settling_time(&theirs, 0.01));
    for j in 0..2 {
        let (a, b) = (so[j].expect("ours settles"), st[j].expect("reference settles"));
        assert!((a - b).abs() <= 0.05 + 1e-9, "{name}: settling time joint {}: {a} vs {b}", j + 1);
    }
    let window = |rows: &[(f64, [f64; 2])], j: usize| -> Vec<f64> {
        rows.iter().filter(|(t, _)| (2.0 - 1e-9..=8.0).contains(t)).map(|(_, v)| v[j].abs()).collect()
    };
    let ours_u: Vec<(f64, [f64; 2])> = trace.rows.iter().map(|r| (r.t, [r.u[0], r.u[1]])).collect();
    let theirs_u: Vec<(f64, [f64; 2])> = reference.iter().map(|r| (r.t, r.u)).collect();
    for j in 0..2 {
        let eo = window(&ours, j).into_iter().fold(0.0, f64::max);
        let et = window(&theirs, j).into_iter().fold(0.0, f64::max);
        assert!(eo <= 3.0 * et && et <= 3.0 * eo, "{name}: max|e{}| on [2, 8] s: {eo} vs {et}", j + 1);
        let uo = quantile(window(&ours_u, j), 0.99);
        let ut = quantile(window(&theirs_u, j), 0.99);
        assert!((uo - ut).abs() <= 0.3 * ut, "{name}: p99 |u{}| on [2, 8] s: {uo} vs {ut}", j + 1);
    }
    // Chattering is there in both.
    assert!(mean_abs_du(&theirs_u, 2.0)[0] > 1.0 && mean_abs_du(&ours_u, 2.0)[0] > 1.0);
}

#[test]
fn fig3_11_matches_pointwise_then_statistically() {
    chaotic_case("fig3_11");
}

#[test]
fn fig4_32_matches_pointwise_then_statistically() {
    chaotic_case("fig4_32");
}
