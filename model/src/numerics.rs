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
/// use tsm_model::numerics::octave_norm;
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

/// [`solve_spd`] for several right-hand sides with one factorisation: the same arithmetic, so
/// `SpdSolver::new(m).solve(b) == solve_spd(m, b)` bit for bit.
#[derive(Clone, Copy, Debug)]
pub enum SpdSolver<const N: usize> {
    /// The Cholesky factor L of M (M = L Lᵀ).
    Cholesky(SMatrix<f64, N, N>),
    /// M itself, not positive definite: each solve is an LU solve.
    Lu(SMatrix<f64, N, N>),
}

impl<const N: usize> SpdSolver<N> {
    /// Factor M once.
    #[inline]
    pub fn new(m: &SMatrix<f64, N, N>) -> Self {
        match cholesky_lower(m) {
            Some(l) => Self::Cholesky(l),
            None => Self::Lu(*m),
        }
    }

    /// `M \ b`; `None` only when M is singular.
    #[inline]
    pub fn solve(&self, b: &SVector<f64, N>) -> Option<SVector<f64, N>> {
        match self {
            Self::Cholesky(l) => Some(cholesky_solve(l, b)),
            Self::Lu(m) => lu_solve(m, b),
        }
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
///
/// `‖A‖² = λ_max(AᵀA)`. For N = 2 in closed form; otherwise AᵀA is reduced to tridiagonal form
/// by Householder reflections and its largest eigenvalue found by Sturm-sequence bisection to
/// rounding (no starting vector, so no dependence on an eigen-gap: a power iteration on the
/// nearly equal top eigenvalues of a heavily geared arm's `M0⁻¹` does not converge in hundreds of
/// steps). Allocation-free; about 60 bisection steps of N pivots each.
#[inline]
pub fn induced_norm2<const N: usize>(a: &SMatrix<f64, N, N>) -> f64 {
    if N == 2 {
        // Closed form for 2×2: σ_max² is the largest eigenvalue of AᵀA.
        let ata = a.transpose() * a;
        let (p, q, r) = (ata[(0, 0)], ata[(0, 1)], ata[(1, 1)]);
        let mean = 0.5 * (p + r);
        let rad = (0.25 * (p - r) * (p - r) + q * q).sqrt();
        nan_or_sqrt(mean + rad)
    } else {
        nan_or_sqrt(largest_symmetric_eigenvalue(&(a.transpose() * a)))
    }
}

/// `√max(x, 0)`, keeping a NaN a NaN (`f64::max` would turn it into 0).
#[inline]
fn nan_or_sqrt(x: f64) -> f64 {
    if x.is_nan() {
        x
    } else {
        x.max(0.0).sqrt()
    }
}

/// The largest eigenvalue of a symmetric matrix: Householder tridiagonalisation, then bisection
/// on the Sturm count of the tridiagonal (the number of negative pivots of `T − x I` is the number
/// of eigenvalues below x). NaN in, NaN out.
pub fn largest_symmetric_eigenvalue<const N: usize>(m: &SMatrix<f64, N, N>) -> f64 {
    if N == 0 {
        return 0.0;
    }
    if m.iter().any(|x| !x.is_finite()) {
        return f64::NAN;
    }
    let mut a = *m;
    let mut d = [0.0_f64; N];
    let mut e = [0.0_f64; N]; // e[k] couples k and k + 1; e[N - 1] unused
    let mut v = [0.0_f64; N];
    let mut w = [0.0_f64; N];
    for k in 0..N.saturating_sub(2) {
        // Reflect rows/columns k+1.. so that column k has a single sub-diagonal entry alpha.
        let mut xnorm2 = 0.0;
        for i in k + 1..N {
            xnorm2 += a[(i, k)] * a[(i, k)];
        }
        let xnorm = xnorm2.sqrt();
        let x0 = a[(k + 1, k)];
        let alpha = if x0 >= 0.0 { -xnorm } else { xnorm };
        for i in 0..N {
            v[i] = if i > k { a[(i, k)] } else { 0.0 };
        }
        v[k + 1] -= alpha;
        let mut vnorm2 = 0.0;
        for vi in v.iter().skip(k + 1) {
            vnorm2 += vi * vi;
        }
        d[k] = a[(k, k)];
        if vnorm2 == 0.0 {
            e[k] = x0;
            continue;
        }
        e[k] = alpha;
        let vn = vnorm2.sqrt();
        for vi in v.iter_mut().skip(k + 1) {
            *vi /= vn;
        }
        // A22 ← H A22 H with H = I − 2vvᵀ: p = A22 v, K = vᵀp, w = 2(p − K v),
        // A22 −= v wᵀ + w vᵀ.
        let mut kk = 0.0;
        for i in k + 1..N {
            let mut p = 0.0;
            for j in k + 1..N {
                p += a[(i, j)] * v[j];
            }
            w[i] = p;
            kk += v[i] * p;
        }
        for i in k + 1..N {
            w[i] = 2.0 * (w[i] - kk * v[i]);
        }
        for i in k + 1..N {
            for j in k + 1..N {
                a[(i, j)] -= v[i] * w[j] + w[i] * v[j];
            }
        }
    }
    if N >= 2 {
        d[N - 2] = a[(N - 2, N - 2)];
        e[N - 2] = a[(N - 1, N - 2)];
    }
    d[N - 1] = a[(N - 1, N - 1)];
    // The largest eigenvalue lies in [max dᵢ, Gershgorin bound].
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
    for i in 0..N {
        let left = if i > 0 { e[i - 1].abs() } else { 0.0 };
        let right = if i + 1 < N { e[i].abs() } else { 0.0 };
        lo = lo.max(d[i]);
        hi = hi.max(d[i] + left + right);
    }
    let tiny = f64::MIN_POSITIVE / f64::EPSILON;
    let all_below = |x: f64| -> bool {
        let mut q = d[0] - x;
        if q >= 0.0 {
            return false;
        }
        for i in 1..N {
            let prev = if q.abs() < tiny { -tiny } else { q };
            q = d[i] - x - e[i - 1] * e[i - 1] / prev;
            if q >= 0.0 {
                return false;
            }
        }
        true
    };
    while hi - lo > 2.0 * f64::EPSILON * hi.abs().max(lo.abs()) {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if all_below(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    0.5 * (lo + hi)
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
    fn one_factorisation_solves_bit_for_bit_as_solve_spd() {
        let m = nalgebra::Matrix3::new(9.0, 2.5, 0.3, 2.5, 6.0, -1.1, 0.3, -1.1, 4.0);
        let b = nalgebra::Vector3::new(0.3, -1.7, 2.9);
        assert!(matches!(SpdSolver::new(&m), SpdSolver::Cholesky(_)));
        assert_eq!(SpdSolver::new(&m).solve(&b).unwrap(), solve_spd(&m, &b).unwrap());
        let indefinite = nalgebra::Matrix3::new(1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 3.0);
        assert!(matches!(SpdSolver::new(&indefinite), SpdSolver::Lu(_)));
        assert_eq!(SpdSolver::new(&indefinite).solve(&b).unwrap(), solve_spd(&indefinite, &b).unwrap());
        assert!(SpdSolver::new(&nalgebra::Matrix3::repeat(1.0)).solve(&b).is_none());
    }

    #[test]
    fn induced_norm_is_the_largest_singular_value() {
        let a = Matrix2::new(1.0, 2.0, -0.5, 3.0);
        let svd = a.svd(false, false);
        let expected = svd.singular_values.max();
        assert!((induced_norm2(&a) - expected).abs() < 1e-12);
        assert!((induced_norm2(&Matrix2::identity()) - 1.0).abs() < 1e-15);
    }

    /// N > 2 against nalgebra's SVD: random, ill-conditioned, nearly equal top singular values
    /// (where a power iteration stalls), repeated ones, rank-deficient and zero matrices.
    #[test]
    fn induced_norm_above_two_by_two_matches_the_svd() {
        use nalgebra::SMatrix;
        macro_rules! check {
            ($a:expr, $what:expr) => {{
                let a = $a;
                let expected = a.svd(false, false).singular_values.max();
                let got = induced_norm2(&a);
                assert!((got - expected).abs() <= 1e-13 * expected.max(1e-300), "{}: {got} vs {expected}", $what);
            }};
        }
        let mut seed = 0x2545_f491_4f6c_dd1d_u64;
        let mut rnd = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for trial in 0..200 {
            check!(SMatrix::<f64, 7, 7>::from_fn(|_, _| rnd()), format!("random 7x7 #{trial}"));
            check!(SMatrix::<f64, 6, 6>::from_fn(|_, _| rnd()), format!("random 6x6 #{trial}"));
            check!(SMatrix::<f64, 3, 3>::from_fn(|_, _| rnd()), format!("random 3x3 #{trial}"));
        }
        let q = SMatrix::<f64, 7, 7>::from_fn(|_, _| rnd()).qr().q();
        for (gap, what) in [(1e-3, "top gap 1e-3"), (1e-9, "top gap 1e-9"), (0.0, "equal")] {
            let d = nalgebra::SVector::<f64, 7>::from_fn(|i, _| 2.0 - gap * i as f64);
            check!(q * SMatrix::from_diagonal(&d) * q.transpose(), what);
        }
        let m = SMatrix::<f64, 6, 6>::from_fn(|i, j| {
            1.0 / (1.0 + i as f64 + j as f64) + if i == j { 0.01 * (i + 1) as f64 } else { 0.0 }
        });
        check!(m.try_inverse().unwrap(), "inverse of an ill-conditioned 6x6");
        check!(SMatrix::<f64, 7, 7>::from_fn(|i, _| i as f64), "rank one");
        assert_eq!(induced_norm2(&SMatrix::<f64, 7, 7>::zeros()), 0.0);
        assert!(induced_norm2(&SMatrix::<f64, 7, 7>::repeat(f64::NAN)).is_nan());
        assert!(induced_norm2(&SMatrix::<f64, 2, 2>::repeat(f64::NAN)).is_nan());
    }
}
