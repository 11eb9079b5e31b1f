//! The composite-rigid-body algorithm (Featherstone, Table 6.2), in body coordinates.
//!
//! (A world-coordinate form, with the composite inertias as suffix sums and one 6-vector product
//! per entry, measured slower: it rotates every body's inertia into the world, one more
//! transform than this form needs for the chain, and it composes the world poses.)

use nalgebra::{SMatrix, SVector};

use super::spatial::{Force, Pose, RigidInertia};
use super::RigidArm;

impl<const N: usize> RigidArm<N> {
    /// The joint-space inertia matrix `M(q)` (symmetric, armature on the diagonal).
    #[inline]
    pub fn crba(&self, q: &SVector<f64, N>) -> SMatrix<f64, N, N> {
        let mut m = SMatrix::<f64, N, N>::zeros();
        if N == 0 {
            return m;
        }
        let mut poses = [Pose::IDENTITY; N];
        let mut ic = [RigidInertia::ZERO; N];
        for i in 0..N {
            poses[i] = self.bodies[i].local_pose(q[i]);
            ic[i] = self.bodies[i].inertia;
        }
        // Composite inertias, tip to body 1, each in its own body frame (body 0's composite is
        // only needed for M[0][0], done below without it).
        for i in (2..N).rev() {
            let up = ic[i].to_parent(&poses[i]);
            ic[i - 1] += up;
        }
        // Fᵢ = Icᵢ Sᵢ, then carried down to each ancestor j and projected on Sⱼ. Level by level
        // (all Fᵢ through the same transform), so the Fᵢ are independent work.
        let mut f = [Force::ZERO; N];
        for i in 1..N {
            let b = &self.bodies[i];
            f[i] = b.inertia_times_subspace(&ic[i]);
            m[(i, i)] = b.project(&f[i]) + b.armature;
        }
        for j in (1..N.saturating_sub(1)).rev() {
            let x = &poses[j + 1];
            let bj = &self.bodies[j];
            for i in j + 1..N {
                f[i] = x.force_to_parent(&f[i]);
                let mji = bj.project(&f[i]);
                m[(j, i)] = mji;
                m[(i, j)] = mji;
            }
        }
        // The last level needs only projections: S₀ carried up into frame 1 once,
        // M[0][i] = (¹X₀ S₀) · Fᵢ, and M[0][0] = S₀ᵀ I₀ S₀ + (¹X₀ S₀)ᵀ Ic₁ (¹X₀ S₀).
        let b0 = &self.bodies[0];
        m[(0, 0)] = b0.project(&b0.inertia_times_subspace(&b0.inertia)) + b0.armature;
        if N > 1 {
            let s0 = poses[1].motion_to_child(&b0.motion(1.0));
            m[(0, 0)] += s0.dot(&ic[1].mul(&s0));
            for i in 1..N {
                let m0i = s0.dot(&f[i]);
                m[(0, i)] = m0i;
                m[(i, 0)] = m0i;
            }
        }
        m
    }
}
