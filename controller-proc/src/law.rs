//! What a tracking law sees and returns at one tick.

use nalgebra::SVector;

/// The controller's view of tick `k`: plant state and reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawInput<const N: usize> {
    /// Tick number `k` (t = k·h).
    pub tick: u64,
    /// Joint angles `q`, rad.
    pub q: SVector<f64, N>,
    /// Joint velocities `q̇`, rad/s.
    pub qd: SVector<f64, N>,
    /// Reference `q_r`, rad.
    pub qr: SVector<f64, N>,
    /// Reference `q̇_r`, rad/s.
    pub qdr: SVector<f64, N>,
    /// Reference `q̈_r`, rad/s².
    pub qddr: SVector<f64, N>,
    /// Reference input `r` (eq. 2.5).
    pub r: SVector<f64, N>,
}

/// Which branch of the law produced the torque.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Branch {
    /// Tick 0 of a run under [`FirstTick::Zero`](tsm_model::scenario::FirstTick): `u = 0`.
    FirstTick,
    /// The "otherwise" branch (`‖s‖ = 0` without a boundary layer, or some `εᵢ = 0`):
    /// the switching part is zero and the adaptation is frozen (reference note 13).
    Otherwise,
    /// `‖s‖ ≥ δ` (or no boundary layer): the switching law.
    Switching,
    /// Inside the boundary layer, `‖s‖ < δ`.
    BoundaryLayer,
}

/// A law's torque at one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawOutput<const N: usize> {
    /// Torque `u`, N·m, applied over `[t, t + h)`.
    pub u: SVector<f64, N>,
    /// Sliding variable `s` at this tick.
    pub s: SVector<f64, N>,
    /// Which branch acted.
    pub branch: Branch,
}
