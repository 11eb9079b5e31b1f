//! The Chapter 4 law: known nominal model plus an adaptive sliding-mode compensator
//! (Theorem 4.1, §4.3).

use nalgebra::{SMatrix, SVector};
use tsm_model::arm::ArmDynamics;
use tsm_model::numerics::{induced_norm2, octave_norm_mat, octave_norm_vec, SpdSolver};
use tsm_model::scenario::{FirstTick, LawVariant, NormKind};

use crate::law::{Branch, LawInput, LawOutput};
use crate::sliding::SlidingSurface;

/// Parameters of the Chapter 4 law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ch4Params<const N: usize> {
    /// The sliding surface.
    pub surface: SlidingSurface<N>,
    /// Feedback gain `K = [K1 K2]`, position part `K1` (eq. 4.9).
    pub k1: SMatrix<f64, N, N>,
    /// Feedback gain, velocity part `K2`.
    pub k2: SMatrix<f64, N, N>,
    /// Adaptive constants `κ0..κ2` (eqs. 4.13–4.15).
    pub kappa: [f64; 3],
    /// Initial estimates `b̂0(0)..b̂2(0)`.
    pub b_hat0: [f64; 3],
    /// Boundary layer `δ` (eq. 4.26); 0 = none (eq. 4.17).
    pub delta: f64,
    /// Tick length `h`, s.
    pub dt: f64,
    /// Text-versus-code switches.
    pub variant: LawVariant,
}

/// The Chapter 4 law with its nominal model `A` and adaptive estimates `b̂0..b̂2`.
#[derive(Debug, Clone, PartialEq)]
pub struct Ch4Law<const N: usize, A> {
    params: Ch4Params<N>,
    nominal: A,
    /// Current estimates `b̂0..b̂2`.
    pub b_hat: [f64; 3],
}

impl<const N: usize, A: ArmDynamics<N>> Ch4Law<N, A> {
    /// A law at its initial estimates with the nominal model `M0, h0`.
    pub fn new(params: Ch4Params<N>, nominal: A) -> Self {
        Self { b_hat: params.b_hat0, params, nominal }
    }

    /// The parameters.
    pub fn params(&self) -> &Ch4Params<N> {
        &self.params
    }

    /// Back to the initial estimates.
    pub fn reset(&mut self) {
        self.b_hat = self.params.b_hat0;
    }

    /// The nominal input `u1 = M0 K e + h0 + M0 q̈_r` (eq. 4.9, in the code's order).
    #[inline]
    pub fn nominal_input(&self, x: &LawInput<N>, m0: &SMatrix<f64, N, N>) -> SVector<f64, N> {
        let p = &self.params;
        let (eps, eps_dot) = (x.q - x.qr, x.qd - x.qdr);
        let h0 = self.nominal.bias(&x.q, &x.qd);
        let (m0k1, m0k2) = (m0 * p.k1, m0 * p.k2);
        // (M0 K) e accumulated over the columns of M0 K in order, as a matrix-vector product.
        let mut m0ke = SVector::<f64, N>::zeros();
        for j in 0..N {
            m0ke += m0k1.column(j) * eps[j];
        }
        for j in 0..N {
            m0ke += m0k2.column(j) * eps_dot[j];
        }
        m0ke + h0 + m0 * x.qddr
    }

    /// `‖C B M0⁻¹‖ = ‖C2 M0⁻¹‖` in the configured norm (reference note 12).
    #[inline]
    fn norm_cbm0inv(&self, m0: &SpdSolver<N>) -> f64 {
        let c2t = self.params.surface.c2.transpose();
        // (M0 \ C2ᵀ)ᵀ = C2 M0⁻¹, column by column.
        let mut x = SMatrix::<f64, N, N>::zeros();
        for j in 0..N {
            let col = m0.solve(&c2t.column(j).into_owned()).unwrap_or(SVector::repeat(f64::NAN));
            x.set_column(j, &col);
        }
        let cbm0inv = x.transpose();
        match self.params.variant.norm {
            NormKind::Frobenius => octave_norm_mat(&cbm0inv),
            NormKind::Induced2 => induced_norm2(&cbm0inv),
        }
    }

    /// `−sᵀ C A_k e` with `A_k = A + BK = [0 I; K1 K2]` (eq. 4.10), `e = [ε; ε̇]`, evaluated as
    /// the code's `-spvar' * C * (A+B*K) * error`: the row `−sᵀC`, times `A_k`, times `e`,
    /// each product accumulated in index order.
    #[inline]
    fn minus_s_c_ak_e(
        c: &SlidingSurface<N>,
        k1: &SMatrix<f64, N, N>,
        k2: &SMatrix<f64, N, N>,
        s: &SVector<f64, N>,
        eps: &SVector<f64, N>,
        eps_dot: &SVector<f64, N>,
    ) -> f64 {
        // v = −sᵀ [C1 C2], split in halves.
        let mut v1 = SVector::<f64, N>::zeros();
        let mut v2 = SVector::<f64, N>::zeros();
        for i in 0..N {
            for m in 0..N {
                v1[i] += -s[m] * c.c1[(m, i)];
                v2[i] += -s[m] * c.c2[(m, i)];
            }
        }
        let mut total = 0.0;
        for j in 0..2 * N {
            // Column j of v A_k: rows 0..N of A_k are [0 I], rows N..2N are [K1 K2].
            let mut col = 0.0;
            for i in 0..N {
                col += v1[i] * if j == i + N { 1.0 } else { 0.0 };
            }
            for i in 0..N {
                col += v2[i] * if j < N { k1[(i, j)] } else { k2[(i, j - N)] };
            }
            total += col * if j < N { eps[j] } else { eps_dot[j - N] };
        }
        total
    }

    /// One tick: nominal input plus the compensator of eq. 4.17 (or eq. 4.26 inside the
    /// boundary layer), after one Euler step of the adaptation (eqs. 4.13–4.15).
    /// Allocates nothing.
    pub fn step(&mut self, x: &LawInput<N>) -> LawOutput<N> {
        let p = self.params;
        let st = p.surface.evaluate(x.q - x.qr, x.qd - x.qdr);
        let zero = SVector::<f64, N>::zeros();
        if x.tick == 0 && p.variant.first_tick == FirstTick::Zero {
            return LawOutput { u: zero, s: st.s, branch: Branch::FirstTick };
        }
        let bounded = p.delta > 0.0;
        let norm_s = octave_norm_vec(&st.s);
        let m0 = self.nominal.mass_matrix(&x.q);
        let u1 = self.nominal_input(x, &m0);
        // (sᵀ C B M0⁻¹)ᵀ = M0⁻¹ C2ᵀ s, as the code's `spvar' * C * B / n_Mmatrix`.
        // M0 factored once for this and the N solves of ‖C B M0⁻¹‖ (bit for bit `solve_spd`).
        let m0_solver = SpdSolver::new(&m0);
        let interim = m0_solver.solve(&(p.surface.c2.transpose() * st.s)).unwrap_or(SVector::repeat(f64::NAN));
        let norm_interim = octave_norm_vec(&interim);
        // Eq. 4.17 "otherwise": only the compensator is zero, and the adaptation is frozen.
        if (norm_interim == 0.0 && !bounded) || (norm_interim != 0.0 && st.some_eps_zero()) {
            return LawOutput { u: u1, s: st.s, branch: Branch::Otherwise };
        }
        let nq = octave_norm_vec(&x.q);
        let nqd = octave_norm_vec(&x.qd);
        let b_value = norm_s * self.norm_cbm0inv(&m0_solver);
        let b_before = self.b_hat;
        let (h, kappa, b) = (p.dt, p.kappa, &mut self.b_hat);
        b[0] += h * kappa[0] * b_value; // eq. 4.13
        b[1] += h * kappa[1] * b_value * nq; // eq. 4.14
        b[2] += h * kappa[2] * b_value * nqd.powi(2); // eq. 4.15

        // w of eq. 4.18 with the signs the proof needs (reference note 11):
        // −sᵀ C A_k e − ‖s‖‖CBM0⁻¹‖(b̂0 + b̂1‖q‖ + b̂2‖q̇‖²) − sᵀ C1 ε̃̇ + sᵀ C1 ε̇,
        // where C A_k e = C1 ε̇ + C2 (K1 ε + K2 ε̇) for A_k = A + BK (eq. 4.10).
        let c = &p.surface;
        let fterm1 = Self::minus_s_c_ak_e(c, &p.k1, &p.k2, &st.s, &st.eps, &st.eps_dot);
        // `adapt_first`: the estimates after this tick's step (the code) or before it.
        let b = if p.variant.adapt_first { &*b } else { &b_before };
        let fterm2 = -b_value * (b[0] + b[1] * nq + b[2] * nqd.powi(2));
        let fterm3 = -st.s.dot(&(c.c1 * st.eps_tilde_dot));
        let fterm4 = st.s.dot(&(c.c1 * st.eps_dot));
        let w = fterm1 + fterm2 + fterm3 + fterm4;
        if !bounded || norm_interim >= p.delta {
            // Eq. 4.17: u0 = (sᵀCBM0⁻¹)ᵀ / ‖sᵀCBM0⁻¹‖² · w.
            let u0 = interim / norm_interim.powi(2) * w;
            LawOutput { u: u1 + u0, s: st.s, branch: Branch::Switching }
        } else {
            // Eq. 4.26 as the code has it: (sᵀCBM0⁻¹)ᵀ / δ² · w (reference note 10).
            let u0 = interim / p.delta.powi(2) * w;
            LawOutput { u: u1 + u0, s: st.s, branch: Branch::BoundaryLayer }
        }
    }

    /// The Lyapunov function of eq. 4.19, `V = ½ sᵀ s + ½ Σ κ⁻¹ (bᵢ − b̂ᵢ)²`, for true bounds `b`.
    pub fn lyapunov(&self, s: &SVector<f64, N>, b: &[f64; 3]) -> f64 {
        let adapt: f64 = (0..3).map(|i| (b[i] - self.b_hat[i]).powi(2) / self.params.kappa[i]).sum();
        0.5 * s.dot(s) + 0.5 * adapt
    }
}
