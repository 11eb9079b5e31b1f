//! Small numerical kernels that reproduce the thesis code's arithmetic.
//!
//! The thesis figures were computed by MATLAB code (appendices B and C), re-run in GNU Octave
//! to make the reference traces. Two of Octave's primitives differ in the last bit from the
//! naive formulas, and a port that wants to match those traces uses these instead:
//!
//! * [`octave_norm`]: Octave's `norm(x, 'fro')` (a scaled sum of squares, `liboctave`'s
//!   `norm_accumulator_2`), not `sqrt(Σ xᵢ²)`;
//! * [`solve_spd`]: Octave's `M \ b` for a symmetric matrix with a positive diagonal, which
//!   Octave solves by a Cholesky factorisation (LAPACK `dpotrf`/`dpotrs`), not by LU.
//!
//! [`induced_norm2`] is the induced 2-norm of §1.1 that the derivations use.

use nalgebra::{SMatrix, SVector};

/// Octave's Frobenius/2-norm of a sequence of numbers: `scl · sqrt(sum)` accumulated with
/// rescaling, in the order given (column-major for a matrix).
///
/// ```
/// use shared_types::numerics::octave_norm;
/// assert_eq!(octave_norm([3.0, 4.0]), 5.0);
/// assert_eq!(octave_norm([0.0, 0.0]), 0.0);
/// ```
#[inline]
pub fn octave_norm<I: IntoIterator<Item = f64>>(values: I) -> f64 {
    let mut scl = 0.0_f64;
    let mut sum = 1.0_f64;
    for v in values {
        let t = v.abs();
        if scl == t {
            sum += 1.0;
        } else if scl < t {
            let r = scl / t;
            sum *= r * r;
            sum += 1.0;
            scl = t;
        } else if t != 0.0 {
            let r = t / scl;
            sum += r * r;
        }
    }
    scl * sum.sqrt()
}

/// Octave's norm of a vector (see [`octave_norm`]).
#[inline]
pub fn octave_norm_vec<const N: usize>(v: &SVector<f64, N>) -> f64 {
    octave_norm(v.iter().copied())
}

/// Octave's Frobenius norm of a matrix, elements taken in column-major order.
#[inline]
pub fn octave_norm_mat<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> f64 {
    octave_norm(m.iter().copied())
}

/// The lower Cholesky factor `L` of a symmetric positive definite `M = L Lᵀ`, computed in the
/// order of LAPACK's unblocked `dpotrf2`/`dpotf2` (the off-diagonal column is scaled by the
/// reciprocal of the pivot). Returns `None` when `M` is not positive definite.
#[inline]
pub fn cholesky_lower<const N: usize>(m: &SMatrix<f64, N, N>) -> Option<SMatrix<f64, N, N>> {
    let mut l = SMatrix::<f64, N, N>::zeros();
    for j in 0..N {
        let mut ajj = m[(j, j)];
        for k in 0..j {
            ajj -= l[(j, k)] * l[(j, k)];
        }
        if ajj <= 0.0 || ajj.is_nan() {
            return None;
        }
        let ljj = ajj.sqrt();
        l[(j, j)] = ljj;
        let inv = 1.0 / ljj;
        for i in (j + 1)..N {
            let mut aij = m[(i, j)];
            for k in 0..j {
                aij -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = aij * inv;
        }
    }
    Some(l)
}

/// Solves `L Lᵀ x = b` for a lower Cholesky factor `L` (LAPACK `dpotrs` with `'L'`).
#[inline]
pub fn cholesky_solve<const N: usize>(l: &SMatrix<f64, N, N>, b: &SVector<f64, N>) -> SVector<f64, N> {
    let mut y = *b;
    // Forward substitution L y = b.
    for k in 0..N {
        if y[k] != 0.0 {
            y[k] /= l[(k, k)];
            for i in (k + 1)..N {
                y[i] -= y[k] * l[(i, k)];
            }
        }
    }
    // Back substitution Lᵀ x = y.
    for k in (0..N).rev() {
        let mut t = y[k];
        for i in (k + 1)..N {
            t -= l[(i, k)] * y[i];
        }
        y[k] = t / l[(k, k)];
    }
    y
}

/// `M \ b` for a symmetric positive definite `M`, as Octave computes it (Cholesky), falling
/// back to LU with partial pivoting when the factorisation fails, as Octave does.
/// Returns `None` only when `M` is singular.
#[inline]
pub fn solve_spd<const N: usize>(m: &SMatrix<f64, N, N>, b: &SVector<f64, N>) -> Option<SVector<f64, N>> {
    match cholesky_lower(m) {
        Some(l) => Some(cholesky_solve(&l, b)),
        None => lu_solve(m, b),
    }
}

/// `M \ b` by Gaussian elimination with partial pivoting; `None` when `M` is singular.
#[inline]
pub fn lu_solve<const N: usize>(m: &SMatrix<f64, N, N>, b: &SVector<f64, N>) -> Option<SVector<f64, N>> {
    let mut a = *m;
    let mut x = *b;
    for col in 0..N {
        let mut piv = col;
        for row in (col + 1)..N {
            if a[(row, col)].abs() > a[(piv, col)].abs() {
                piv = row;
            }
        }
        if a[(piv, col)] == 0.0 || !a[(piv, col)].is_finite() {
            return None;
        }
        if piv != col {
            a.swap_rows(piv, col);
            x.swap_rows(piv, col);
        }
        for row in (col + 1)..N {
            let f = a[(row, col)] / a[(col, col)];
            for k in col..N {
                a[(row, k)] -= f * a[(col, k)];
            }
            x[row] -= f * x[col];
        }
    }
    for row in (0..N).rev() {
        let mut t = x[row];
        for k in (row + 1)..N {
            t -= a[(row, k)] * x[k];
        }
        x[row] = t / a[(row, row)];
    }
    Some(x)
}

/// The induced 2-norm (largest singular value) of a square matrix, as §1.1 defines `‖A‖`.
#[inline]
pub fn induced_norm2<const N: usize>(a: &SMatrix<f64, N, N>) -> f64 {
    if N == 2 {
        // Closed form for 2×2: σ_max² is the largest eigenvalue of AᵀA.
        let ata = a.transpose() * a;
        let (p, q, r) = (ata[(0, 0)], ata[(0, 1)], ata[(1, 1)]);
        let mean = 0.5 * (p + r);
        let rad = (0.25 * (p - r) * (p - r) + q * q).sqrt();
        (mean + rad).max(0.0).sqrt()
    } else {
        // Power iteration on AᵀA (symmetric positive semi-definite), allocation-free.
        let ata = a.transpose() * a;
        let mut v = SVector::<f64, N>::repeat(1.0);
        let mut lambda = 0.0;
        for _ in 0..200 {
            let w = ata * v;
            let n = w.norm();
            if n == 0.0 {
                return 0.0;
            }
            lambda = v.dot(&w) / v.dot(&v);
            v = w / n;
        }
        lambda.max(0.0).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};

    #[test]
    fn octave_norm_matches_hypot_to_an_ulp() {
        for &(a, b) in &[(3.0, 4.0), (1e-300, 1e-300), (0.1, 0.7), (-2.5, 1e-9)] {
            let n = octave_norm([a, b]);
            let h = f64::hypot(a, b);
            assert!((n - h).abs() <= 2.0 * f64::EPSILON * h, "{a} {b}: {n} vs {h}");
        }
        assert_eq!(octave_norm([f64::INFINITY, 1.0]), f64::INFINITY);
    }

    #[test]
    fn spd_solve_recovers_the_right_hand_side() {
        let m = Matrix2::new(9.0, 2.5, 2.5, 6.0);
        let x = Vector2::new(0.3, -1.7);
        let b = m * x;
        let y = solve_spd(&m, &b).unwrap();
        assert!((y - x).norm() < 1e-14);
        // Not positive definite: falls back to LU.
        let m = Matrix2::new(1.0, 2.0, 2.0, 1.0);
        let b = m * x;
        assert!((solve_spd(&m, &b).unwrap() - x).norm() < 1e-14);
        assert!(solve_spd(&Matrix2::new(1.0, 1.0, 1.0, 1.0), &b).is_none());
    }

    #[test]
    fn induced_norm_is_the_largest_singular_value() {
        let a = Matrix2::new(1.0, 2.0, -0.5, 3.0);
        let svd = a.svd(false, false);
        let expected = svd.singular_values.max();
        assert!((induced_norm2(&a) - expected).abs() < 1e-12);
        assert!((induced_norm2(&Matrix2::identity()) - 1.0).abs() < 1e-15);
        // The power iteration (N > 2) against the SVD, on an ill-conditioned 6×6.
        let m = nalgebra::SMatrix::<f64, 6, 6>::from_fn(|i, j| {
            1.0 / (1.0 + i as f64 + j as f64) + if i == j { 0.01 * (i + 1) as f64 } else { 0.0 }
        });
        let inv = m.try_inverse().unwrap();
        let expected = inv.svd(false, false).singular_values.max();
        assert!((induced_norm2(&inv) - expected).abs() <= 1e-12 * expected, "{} vs {expected}", induced_norm2(&inv));
    }
}
