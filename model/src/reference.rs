//! Reference models: the trajectory `q_r(t)` that the arm is to track (§3.4, eq. 2.5).
//!
//! * [`ReferenceModel::ThesisClosedForm`]: the closed form of §3.4 (as appendices B and C
//!   evaluate it), the solution of the linear model below for `Ar1 = −4I`, `Ar2 = −5I`,
//!   `Br1 = I`, `r = (5, 5)` from `q_r(0) = (0.2, 2.0)`, `q̇_r(0) = 0`.
//! * [`ReferenceModel::Linear`]: the general linear reference model
//!   `ẋ_r = A_r x_r + B_r r` with `x_r = [q_r; q̇_r]`, `A_r = [0 I; Ar1 Ar2]`, `B_r = [0; Br1]`
//!   and constant `r`, discretized exactly (zero-order hold on `r`, matrix exponential).

use nalgebra::{DMatrix, Matrix2, SMatrix, SVector, Vector2};

/// The reference at one tick, with what the laws need of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferencePoint<const N: usize> {
    /// `q_r`, rad.
    pub qr: SVector<f64, N>,
    /// `q̇_r`, rad/s.
    pub qdr: SVector<f64, N>,
    /// `q̈_r`, rad/s² (Chapter 4's nominal input, eq. 4.9).
    pub qddr: SVector<f64, N>,
    /// The reference input `r` (eq. 2.5).
    pub r: SVector<f64, N>,
}

impl<const N: usize> Default for ReferencePoint<N> {
    fn default() -> Self {
        Self { qr: SVector::zeros(), qdr: SVector::zeros(), qddr: SVector::zeros(), r: SVector::zeros() }
    }
}

/// Parameters of the linear reference model `q̈_r = Ar1 q_r + Ar2 q̇_r + Br1 r` (eq. 2.5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearReference<const N: usize> {
    /// `Ar1`.
    pub ar1: SMatrix<f64, N, N>,
    /// `Ar2`.
    pub ar2: SMatrix<f64, N, N>,
    /// `Br1`.
    pub br1: SMatrix<f64, N, N>,
    /// Constant reference input `r`.
    pub r: SVector<f64, N>,
    /// `q_r(0)`.
    pub qr0: SVector<f64, N>,
    /// `q̇_r(0)`.
    pub qdr0: SVector<f64, N>,
}

impl LinearReference<2> {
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
}

impl<const N: usize> LinearReference<N> {
    fn acceleration(&self, qr: &SVector<f64, N>, qdr: &SVector<f64, N>) -> SVector<f64, N> {
        self.ar1 * qr + self.ar2 * qdr + self.br1 * self.r
    }
}

/// Which reference trajectory a scenario tracks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReferenceModel<const N: usize> {
    /// The closed form of §3.4 (appendices B and C; two joints only).
    ThesisClosedForm,
    /// The general linear model, discretized exactly.
    Linear(LinearReference<N>),
}

/// Copies the first `N` entries of a two-vector (the closed form of §3.4 is for `N = 2`).
fn widen<const N: usize>(v: &Vector2<f64>) -> SVector<f64, N> {
    SVector::from_fn(|i, _| if i < 2 { v[i] } else { 0.0 })
}

/// Generates the reference tick by tick; allocation-free and cheap enough for the hot path.
///
/// The linear model advances by the exact one-tick transition `x_{k+1} = Φ x_k + Γ r` of
/// `x = [q_r; q̇_r]`, with `Φ` and `Γ` kept as `N×N` blocks.
#[derive(Debug, Clone)]
pub struct ReferenceGenerator<const N: usize> {
    model: ReferenceModel<N>,
    params: LinearReference<N>,
    dt: f64,
    /// `Φ = [[p11, p12], [p21, p22]]`.
    phi: [[SMatrix<f64, N, N>; 2]; 2],
    /// `Γ = [g1; g2]`.
    gamma: [SMatrix<f64, N, N>; 2],
    tick: u64,
    qr: SVector<f64, N>,
    qdr: SVector<f64, N>,
}

impl<const N: usize> ReferenceGenerator<N> {
    /// A generator for `model` at tick length `dt` (s). The closed form needs `N = 2`.
    pub fn new(model: ReferenceModel<N>, dt: f64) -> Self {
        let params = match model {
            ReferenceModel::ThesisClosedForm => {
                assert_eq!(N, 2, "the thesis closed form is a two-joint reference");
                let t = LinearReference::thesis();
                let m = |a: &Matrix2<f64>| SMatrix::<f64, N, N>::from_fn(|i, j| a[(i, j)]);
                LinearReference {
                    ar1: m(&t.ar1),
                    ar2: m(&t.ar2),
                    br1: m(&t.br1),
                    r: widen(&t.r),
                    qr0: widen(&t.qr0),
                    qdr0: widen(&t.qdr0),
                }
            }
            ReferenceModel::Linear(p) => p,
        };
        // Augmented matrix [[A_r, B_r], [0, 0]] (3N×3N, built once): its exponential gives Φ and Γ.
        let mut aug = DMatrix::<f64>::zeros(3 * N, 3 * N);
        for i in 0..N {
            aug[(i, i + N)] = 1.0;
            for j in 0..N {
                aug[(i + N, j)] = params.ar1[(i, j)];
                aug[(i + N, j + N)] = params.ar2[(i, j)];
                aug[(i + N, j + 2 * N)] = params.br1[(i, j)];
            }
        }
        let e = (aug * dt).exp();
        let block = |r: usize, c: usize| SMatrix::<f64, N, N>::from_fn(|i, j| e[(r * N + i, c * N + j)]);
        let phi = [[block(0, 0), block(0, 1)], [block(1, 0), block(1, 1)]];
        let gamma = [block(0, 2), block(1, 2)];
        Self { model, params, dt, phi, gamma, tick: 0, qr: params.qr0, qdr: params.qdr0 }
    }

    /// The parameters `Ar1, Ar2, Br1, r` the laws use.
    pub fn params(&self) -> &LinearReference<N> {
        &self.params
    }

    /// The tick length, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The reference at tick `k` (t = k·dt). Ticks are meant to be asked for in order; asking
    /// for an earlier tick of the linear model restarts it from tick 0.
    pub fn at(&mut self, k: u64) -> ReferencePoint<N> {
        match self.model {
            ReferenceModel::ThesisClosedForm => {
                let p = thesis_closed_form(self.dt, k);
                ReferencePoint { qr: widen(&p.qr), qdr: widen(&p.qdr), qddr: widen(&p.qddr), r: widen(&p.r) }
            }
            ReferenceModel::Linear(p) => {
                if k < self.tick {
                    self.tick = 0;
                    self.qr = p.qr0;
                    self.qdr = p.qdr0;
                }
                while self.tick < k {
                    let [[p11, p12], [p21, p22]] = &self.phi;
                    let [g1, g2] = &self.gamma;
                    let qr = p11 * self.qr + p12 * self.qdr + g1 * p.r;
                    let qdr = p21 * self.qr + p22 * self.qdr + g2 * p.r;
                    self.qr = qr;
                    self.qdr = qdr;
                    self.tick += 1;
                }
                ReferencePoint { qr: self.qr, qdr: self.qdr, qddr: p.acceleration(&self.qr, &self.qdr), r: p.r }
            }
        }
    }
}

/// The closed-form reference of §3.4 at tick `k`, evaluated as appendices B and C do
/// (`exp(-interval * count)`, the same constants in the same order). Tick 0 returns the initial
/// values the code starts from, `q_r = (0.2, 2.0)`, `q̇_r = 0`.
pub fn thesis_closed_form(dt: f64, k: u64) -> ReferencePoint<2> {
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
