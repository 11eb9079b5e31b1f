//! Kinetic and potential energy.

use nalgebra::SVector;

use super::spatial::{Motion, Pose, V3};
use super::RigidArm;

impl<const N: usize> RigidArm<N> {
    /// `½ vᵀ M(q) v`, armature included (`½ Σ Jᵢ vᵢ²`), J.
    #[inline]
    pub fn kinetic_energy(&self, q: &SVector<f64, N>, v: &SVector<f64, N>) -> f64 {
        let mut vp = Motion::ZERO;
        let mut e = 0.0;
        for i in 0..N {
            let b = &self.bodies[i];
            let x = b.local_pose(q[i]);
            let vi = x.motion_to_child(&vp) + b.motion(v[i]);
            e += vi.dot(&b.inertia.mul(&vi)) + b.armature * v[i] * v[i];
            vp = vi;
        }
        0.5 * e
    }

    /// `−Σ mᵢ gravity·cᵢ(q)` over the moving bodies, zero at the world origin, J.
    #[inline]
    pub fn potential_energy(&self, q: &SVector<f64, N>) -> f64 {
        let mut w = Pose::IDENTITY;
        let mut moment = V3::zeros();
        for i in 0..N {
            let b = &self.bodies[i];
            let l = b.local_pose(q[i]);
            w = if i == 0 { l } else { w.compose(&l) };
            moment += w.p * b.inertia.m + w.r * b.inertia.h;
        }
        -self.gravity.dot(&moment)
    }

    /// Total mechanical energy, kinetic plus potential, J.
    pub fn energy(&self, q: &SVector<f64, N>, v: &SVector<f64, N>) -> f64 {
        self.kinetic_energy(q, v) + self.potential_energy(q)
    }
}
