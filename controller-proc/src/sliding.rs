//! The terminal sliding variable shared by both laws (§2.3, eqs. 2.36–2.45).

use nalgebra::{SMatrix, SVector};
use tsm_model::scenario::EpsDotForm;

/// `s = C ẽ = C1 ε̃ + C2 ε̇` with `ε̃ᵢ = εᵢ^(p1/p2)` (odd root, sign kept).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlidingSurface<const N: usize> {
    /// The power `p1/p2` (eq. 2.40).
    pub p: f64,
    /// `C1` (eq. 2.38).
    pub c1: SMatrix<f64, N, N>,
    /// `C2` (eq. 2.38).
    pub c2: SMatrix<f64, N, N>,
    /// How `ε̃̇` is computed (reference note 6).
    pub eps_dot_form: EpsDotForm,
}

/// The sliding quantities at one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlidingState<const N: usize> {
    /// Position error `ε = q − q_r` (eq. 2.36).
    pub eps: SVector<f64, N>,
    /// Velocity error `ε̇ = q̇ − q̇_r`.
    pub eps_dot: SVector<f64, N>,
    /// `ε̃ = sign(ε)|ε|^(p1/p2)` (eq. 2.40).
    pub eps_tilde: SVector<f64, N>,
    /// `ε̃̇` (eq. 2.45, in the configured form).
    pub eps_tilde_dot: SVector<f64, N>,
    /// The sliding variable `s` (eq. 2.37).
    pub s: SVector<f64, N>,
}

impl<const N: usize> SlidingState<N> {
    /// Whether some `εᵢ` is exactly zero (the "otherwise" branches of eqs. 3.9 and 4.17).
    pub fn some_eps_zero(&self) -> bool {
        self.eps.iter().any(|e| *e == 0.0)
    }
}

impl<const N: usize> SlidingSurface<N> {
    /// Evaluates ε, ε̃, ε̃̇ and s for the errors `eps = q − q_r`, `eps_dot = q̇ − q̇_r`.
    #[inline]
    pub fn evaluate(&self, eps: SVector<f64, N>, eps_dot: SVector<f64, N>) -> SlidingState<N> {
        let p = self.p;
        let eps_tilde = eps.map(|e| sign(e) * e.abs().powf(p));
        let eps_tilde_dot = SVector::<f64, N>::from_fn(|i, _| self.eps_tilde_dot(eps[i], eps_dot[i]));
        let s = self.c1 * eps_tilde + self.c2 * eps_dot;
        SlidingState { eps, eps_dot, eps_tilde, eps_tilde_dot, s }
    }

    /// One element of `ε̃̇` (eq. 2.45). Where `ε = 0` the formula is undefined
    /// (`|ε|^(p−1)` is infinite); the laws do not use it there, and 0 is returned.
    #[inline]
    pub fn eps_tilde_dot(&self, e: f64, ed: f64) -> f64 {
        if e == 0.0 {
            return 0.0;
        }
        let p = self.p;
        match self.eps_dot_form {
            // `pconstant * sign(e) * abs(e)^(pconstant-1) * e_dot`, as appendices B and C.
            EpsDotForm::AppendixSign => p * sign(e) * e.abs().powf(p - 1.0) * ed,
            // d/dt [sign(ε)|ε|^p] = p |ε|^(p−1) ε̇.
            EpsDotForm::True => p * e.abs().powf(p - 1.0) * ed,
        }
    }
}

/// MATLAB's `sign`: −1, 0 or 1.
#[inline]
pub fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};

    fn surface(form: EpsDotForm) -> SlidingSurface<2> {
        SlidingSurface { p: 3.0 / 5.0, c1: Matrix2::identity(), c2: Matrix2::identity(), eps_dot_form: form }
    }

    #[test]
    fn sliding_variable_by_hand() {
        // ε = (0.008, -0.032): ε̃ = (0.008^0.6, -(0.032^0.6)) = (0.0551785..., -0.12690...).
        let st = surface(EpsDotForm::True).evaluate(Vector2::new(0.008, -0.032), Vector2::new(0.1, 0.2));
        let et1 = 0.008_f64.powf(0.6);
        let et2 = -(0.032_f64.powf(0.6));
        assert!((st.eps_tilde[0] - et1).abs() < 1e-15);
        assert!((st.eps_tilde[0] - 0.055189186).abs() < 1e-8);
        assert!((st.s[0] - (et1 + 0.1)).abs() < 1e-15);
        assert!((st.s[1] - (et2 + 0.2)).abs() < 1e-15);
    }

    /// The true form is the derivative of ε̃ along ε(t) = ε0 + ε̇ t (central difference); the
    /// appendix form differs from it by sign(ε) (reference note 6).
    #[test]
    fn eps_tilde_dot_is_the_time_derivative_in_the_true_form() {
        for &(e, ed) in &[(0.02, 0.3), (-0.02, 0.3), (-0.5, -1.0)] {
            let h = 1e-7;
            let f = |t: f64| {
                let x: f64 = e + ed * t;
                sign(x) * x.abs().powf(0.6)
            };
            let numeric = (f(h) - f(-h)) / (2.0 * h);
            let exact = surface(EpsDotForm::True).eps_tilde_dot(e, ed);
            assert!((numeric - exact).abs() < 1e-6 * exact.abs().max(1.0), "{e}: {numeric} vs {exact}");
            let appendix = surface(EpsDotForm::AppendixSign).eps_tilde_dot(e, ed);
            assert_eq!(appendix, sign(e) * exact);
        }
    }
}
