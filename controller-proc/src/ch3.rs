//! The Chapter 3 law: model-free adaptive terminal sliding mode (Theorem 3.1, §3.3).

use nalgebra::{SMatrix, SVector};
use tsm_model::numerics::octave_norm_vec;
use tsm_model::scenario::{FirstTick, LawVariant};

use crate::law::{Branch, LawInput, LawOutput};
use crate::sliding::SlidingSurface;

/// Parameters of the Chapter 3 law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ch3Params<const N: usize> {
    /// The sliding surface.
    pub surface: SlidingSurface<N>,
    /// Reference model `Ar1` (eq. 2.5).
    pub ar1: SMatrix<f64, N, N>,
    /// Reference model `Ar2`.
    pub ar2: SMatrix<f64, N, N>,
    /// Reference model `Br1`.
    pub br1: SMatrix<f64, N, N>,
    /// Adaptive constants `η1..η7` (eqs. 3.2–3.8).
    pub eta: [f64; 7],
    /// Initial estimates `k̂1(0)..k̂7(0)`.
    pub k_hat0: [f64; 7],
    /// Boundary layer `δ` (eq. 3.20); 0 = none (eq. 3.9).
    pub delta: f64,
    /// Tick length `h`, s (Euler step of the adaptation).
    pub dt: f64,
    /// Text-versus-code switches.
    pub variant: LawVariant,
}

/// The Chapter 3 law with its adaptive estimates `k̂1..k̂7`.
#[derive(Debug, Clone, PartialEq)]
pub struct Ch3Law<const N: usize> {
    params: Ch3Params<N>,
    /// Current estimates `k̂1..k̂7`.
    pub k_hat: [f64; 7],
}

impl<const N: usize> Ch3Law<N> {
    /// A law at its initial estimates.
    pub fn new(params: Ch3Params<N>) -> Self {
        Self { k_hat: params.k_hat0, params }
    }

    /// The parameters.
    pub fn params(&self) -> &Ch3Params<N> {
        &self.params
    }

    /// Back to the initial estimates.
    pub fn reset(&mut self) {
        self.k_hat = self.params.k_hat0;
    }

    /// `−Ar1 q_r − Ar2 q̇_r + C1 ε̃̇ − Br1 r`, the vector whose norm scales `k̂1` (eqs. 3.2, 3.10
    /// as the proof needs them, reference note 7).
    #[inline]
    pub fn k1_regressor(&self, x: &LawInput<N>, eps_tilde_dot: &SVector<f64, N>) -> SVector<f64, N> {
        let p = &self.params;
        -p.ar1 * x.qr - p.ar2 * x.qdr + p.surface.c1 * eps_tilde_dot - p.br1 * x.r
    }

    /// `w` of eq. 3.10 for the given estimates and norms.
    #[inline]
    pub fn w(k: &[f64; 7], norm_regressor: f64, norm_s: f64, norm_q: f64, norm_qd: f64) -> f64 {
        k[0] * norm_regressor
            + 0.5 * norm_s * (k[1] + k[2] * norm_q + k[3] * norm_qd)
            + k[4]
            + k[5] * norm_q
            + k[6] * norm_qd * norm_qd
    }

    /// One tick: adapt `k̂` by one Euler step (eqs. 3.2–3.8), and the torque of eq. 3.9, or
    /// eq. 3.20 inside the boundary layer, with the new estimates (`variant.adapt_first`, the
    /// code's order, reference note 8) or the ones before the step.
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
        // Eq. 3.9 "otherwise": the code's exact floating-point tests (reference note 13).
        if (norm_s == 0.0 && !bounded) || (norm_s != 0.0 && st.some_eps_zero()) {
            return LawOutput { u: zero, s: st.s, branch: Branch::Otherwise };
        }
        let regressor = self.k1_regressor(x, &st.eps_tilde_dot);
        let nt = octave_norm_vec(&regressor);
        let nq = octave_norm_vec(&x.q);
        let nqd = octave_norm_vec(&x.qd);
        let k_before = self.k_hat;
        let (h, eta, k) = (p.dt, p.eta, &mut self.k_hat);
        k[0] += h * eta[0] * norm_s * nt; // eq. 3.2
        k[1] += 0.5 * h * eta[1] * norm_s.powi(2); // eq. 3.3
        k[2] += 0.5 * h * eta[2] * norm_s.powi(2) * nq; // eq. 3.4
        k[3] += 0.5 * h * eta[3] * norm_s.powi(2) * nqd; // eq. 3.5
        k[4] += h * eta[4] * norm_s; // eq. 3.6
        k[5] += h * eta[5] * norm_s * nq; // eq. 3.7
        k[6] += h * eta[6] * norm_s * nqd.powi(2); // eq. 3.8

        // `adapt_first`: u(n) from k̂(n+1), the code's order (reference note 8); otherwise from
        // k̂(n), the zero-order hold of the continuous law.
        let k_used = if p.variant.adapt_first { &*k } else { &k_before };
        let w = Self::w(k_used, nt, norm_s, nq, nqd);
        if !bounded || norm_s >= p.delta {
            // Eq. 3.9: u = −(s/‖s‖) w.
            LawOutput { u: -(st.s / norm_s) * w, s: st.s, branch: Branch::Switching }
        } else {
            // Eq. 3.20 as the code (and eq. 2.81) have it: u = −(s/δ) w (reference note 9).
            LawOutput { u: -(st.s / p.delta) * w, s: st.s, branch: Branch::BoundaryLayer }
        }
    }

    /// The Lyapunov function of eq. 3.11, `V = ½ sᵀ M s + ½ Σ η⁻¹ (kᵢ − k̂ᵢ)²`, for a plant
    /// inertia `m` and true bounds `k`.
    pub fn lyapunov(&self, s: &SVector<f64, N>, m: &SMatrix<f64, N, N>, k: &[f64; 7]) -> f64 {
        let adapt: f64 = (0..7).map(|i| (k[i] - self.k_hat[i]).powi(2) / self.params.eta[i]).sum();
        0.5 * s.dot(&(m * s)) + 0.5 * adapt
    }
}
