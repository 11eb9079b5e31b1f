//! Reference models: the trajectory `q_r(t)` that the arm is to track (§3.4, eq. 2.5).
//!
//! * [`ReferenceModel::ThesisClosedForm`]: the closed form of §3.4 (as appendices B and C
//!   evaluate it), the solution of the linear model below for `Ar1 = −4I`, `Ar2 = −5I`,
//!   `Br1 = I`, `r = (5, 5)` from `q_r(0) = (0.2, 2.0)`, `q̇_r(0) = 0`.
//! * [`ReferenceModel::Linear`]: the general linear reference model
//!   `ẋ_r = A_r x_r + B_r r` with `x_r = [q_r; q̇_r]`, `A_r = [0 I; Ar1 Ar2]`, `B_r = [0; Br1]`
//!   and constant `r`, discretized exactly (zero-order hold on `r`, matrix exponential).

use nalgebra::{Matrix2, SMatrix, Vector2};

/// The reference at one tick, with what the laws need of it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReferencePoint {
    /// `q_r`, rad.
    pub qr: Vector2<f64>,
    /// `q̇_r`, rad/s.
    pub qdr: Vector2<f64>,
    /// `q̈_r`, rad/s² (Chapter 4's nominal input, eq. 4.9).
    pub qddr: Vector2<f64>,
    /// The reference input `r` (eq. 2.5).
    pub r: Vector2<f64>,
}

/// Parameters of the linear reference model `q̈_r = Ar1 q_r + Ar2 q̇_r + Br1 r` (eq. 2.5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearReference {
    /// `Ar1`.
    pub ar1: Matrix2<f64>,
    /// `Ar2`.
    pub ar2: Matrix2<f64>,
    /// `Br1`.
    pub br1: Matrix2<f64>,
    /// Constant reference input `r`.
    pub r: Vector2<f64>,
    /// `q_r(0)`.
    pub qr0: Vector2<f64>,
    /// `q̇_r(0)`.
    pub qdr0: Vector2<f64>,
}

impl LinearReference {
    /// The model of §3.4 (Man, Paplinski and Wu 1994).
    pub fn thesis() -> Self {
        Self {
            ar1: Matrix2::from_diagonal_element(-4.0),
            ar2: Matrix2::from_diagonal_element(-5.0),
            br1: Matrix2::identity(),
            r: Vector2::new(5.0, 5.0),
            qr0: Vector2::new(0.2, 2.0),
            qdr0: Vector2::zeros(),
        }
    }

    fn acceleration(&self, qr: &Vector2<f64>, qdr: &Vector2<f64>) -> Vector2<f64> {
        self.ar1 * qr + self.ar2 * qdr + self.br1 * self.r
    }
}

/// Which reference trajectory a scenario tracks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReferenceModel {
    /// The closed form of §3.4 (appendices B and C).
    ThesisClosedForm,
    /// The general linear model, discretized exactly.
    Linear(LinearReference),
}

/// Generates the reference tick by tick; allocation-free and cheap enough for the hot path.
#[derive(Debug, Clone)]
pub struct ReferenceGenerator {
    model: ReferenceModel,
    params: LinearReference,
    dt: f64,
    /// Exact one-tick transition `x_{k+1} = Φ x_k + Γ r` (linear model only).
    phi: SMatrix<f64, 4, 4>,
    gamma: SMatrix<f64, 4, 2>,
    tick: u64,
    x: SMatrix<f64, 4, 1>,
}

impl ReferenceGenerator {
    /// A generator for `model` at tick length `dt` (s). For the closed form, `params` must be
    /// [`LinearReference::thesis`] (the laws read `Ar1`, `Ar2`, `Br1` and `r` from it).
    pub fn new(model: ReferenceModel, dt: f64) -> Self {
        let params = match model {
            ReferenceModel::ThesisClosedForm => LinearReference::thesis(),
            ReferenceModel::Linear(p) => p,
        };
        // Augmented matrix [[A_r, B_r r], [0, 0]] (5×5): its exponential gives Φ and Γ r.
        let mut aug = SMatrix::<f64, 6, 6>::zeros();
        for i in 0..2 {
            aug[(i, i + 2)] = 1.0;
            for j in 0..2 {
                aug[(i + 2, j)] = params.ar1[(i, j)];
                aug[(i + 2, j + 2)] = params.ar2[(i, j)];
                aug[(i + 2, j + 4)] = params.br1[(i, j)];
            }
        }
        let e = (aug * dt).exp();
        let phi = e.fixed_view::<4, 4>(0, 0).into_owned();
        let gamma = e.fixed_view::<4, 2>(0, 4).into_owned();
        let x = SMatrix::<f64, 4, 1>::new(params.qr0[0], params.qr0[1], params.qdr0[0], params.qdr0[1]);
        Self { model, params, dt, phi, gamma, tick: 0, x }
    }

    /// The parameters `Ar1, Ar2, Br1, r` the laws use.
    pub fn params(&self) -> &LinearReference {
        &self.params
    }

    /// The tick length, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The reference at tick `k` (t = k·dt). Ticks are meant to be asked for in order; asking
    /// for an earlier tick of the linear model restarts it from tick 0.
    pub fn at(&mut self, k: u64) -> ReferencePoint {
        match self.model {
            ReferenceModel::ThesisClosedForm => thesis_closed_form(self.dt, k),
            ReferenceModel::Linear(p) => {
                if k < self.tick {
                    self.tick = 0;
                    self.x = SMatrix::<f64, 4, 1>::new(p.qr0[0], p.qr0[1], p.qdr0[0], p.qdr0[1]);
                }
                while self.tick < k {
                    self.x = self.phi * self.x + self.gamma * p.r;
                    self.tick += 1;
                }
                let qr = Vector2::new(self.x[0], self.x[1]);
                let qdr = Vector2::new(self.x[2], self.x[3]);
                ReferencePoint { qr, qdr, qddr: p.acceleration(&qr, &qdr), r: p.r }
            }
        }
    }
}

/// The closed-form reference of §3.4 at tick `k`, evaluated as appendices B and C do
/// (`exp(-interval * count)`, the same constants in the same order). Tick 0 returns the initial
/// values the code starts from, `q_r = (0.2, 2.0)`, `q̇_r = 0`.
pub fn thesis_closed_form(dt: f64, k: u64) -> ReferencePoint {
    let r = Vector2::new(5.0, 5.0);
    if k == 0 {
        return ReferencePoint {
            qr: Vector2::new(0.2, 2.0),
            qdr: Vector2::zeros(),
            qddr: Vector2::new(-4.0 * 0.2 + 5.0, -4.0 * 2.0 + 5.0),
            r,
        };
    }
    let count = k as f64;
    let e1 = (-dt * count).exp();
    let e4 = (-4.0 * dt * count).exp();
    let qr1 = 1.25 - (5.0 / 3.0) * e1 + (5.0 / 12.0) * e4 + (8.0 / 30.0) * e1 - (2.0 / 30.0) * e4;
    let qr2 = 1.25 + (8.0 / 3.0) * e1 - (2.0 / 3.0) * e4 - (5.0 / 3.0) * e1 + (5.0 / 12.0) * e4;
    let qdr1 = (5.0 / 3.0) * e1 - (5.0 / 3.0) * e4 - (8.0 / 30.0) * e1 + (8.0 / 30.0) * e4;
    let qdr2 = -(8.0 / 3.0) * e1 + (8.0 / 3.0) * e4 + (5.0 / 3.0) * e1 - (5.0 / 3.0) * e4;
    let qddr1 = -(5.0 / 3.0) * e1 + (20.0 / 3.0) * e4 + (0.8 / 3.0) * e1 - (3.2 / 3.0) * e4;
    let qddr2 = (8.0 / 3.0) * e1 - (32.0 / 3.0) * e4 - (5.0 / 3.0) * e1 + (20.0 / 3.0) * e4;
    ReferencePoint { qr: Vector2::new(qr1, qr2), qdr: Vector2::new(qdr1, qdr2), qddr: Vector2::new(qddr1, qddr2), r }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed form of §3.4 is the solution of the linear model it is said to come from.
    #[test]
    fn closed_form_agrees_with_the_discretized_linear_model() {
        let dt = 0.01;
        let mut lin = ReferenceGenerator::new(ReferenceModel::Linear(LinearReference::thesis()), dt);
        for k in [1_u64, 2, 10, 100, 799] {
            let a = thesis_closed_form(dt, k);
            let b = lin.at(k);
            assert!((a.qr - b.qr).norm() < 1e-12, "k={k}");
            assert!((a.qdr - b.qdr).norm() < 1e-12, "k={k}");
            assert!((a.qddr - b.qddr).norm() < 1e-11, "k={k}");
        }
    }

    #[test]
    fn closed_form_starts_at_the_stated_initial_values() {
        let a = thesis_closed_form(0.01, 0);
        assert_eq!(a.qr, Vector2::new(0.2, 2.0));
        let b = thesis_closed_form(1e-9, 1);
        assert!((a.qr - b.qr).norm() < 1e-8);
        assert!((a.qddr - b.qddr).norm() < 1e-7);
    }
}
