//! The composite-rigid-body algorithm (Featherstone, Table 6.2), in body coordinates.
//!
//! (A world-coordinate form, with the composite inertias as suffix sums and one 6-vector product
//! per entry, measured slower: it rotates every body's inertia into the world, one more
//! transform than this form needs for the chain, and it composes the world poses.)

use nalgebra::{SMatrix, SVector};

use super::spatial::{Pose, RigidInertia};
use super::RigidArm;

impl<const N: usize> RigidArm<N> {
    /// The joint-space inertia matrix `M(q)` (symmetric, armature on the diagonal).
    #[inline]
    pub fn crba(&self, q: &SVector<f64, N>) -> SMatrix<f64, N, N> {
        let mut poses = [Pose::IDENTITY; N];
        let mut ic = [RigidInertia::ZERO; N];
        for i in 0..N {
            poses[i] = self.bodies[i].local_pose(q[i]);
            ic[i] = self.bodies[i].inertia;
        }
        // Composite inertias, tip to base, each in its own body frame.
        for i in (1..N).rev() {
            let up = ic[i].to_parent(&poses[i]);
            ic[i - 1] += up;
        }
        let mut m = SMatrix::<f64, N, N>::zeros();
        for i in 0..N {
            let b = &self.bodies[i];
            // F = Icᵢ Sᵢ, then carried to each ancestor j and projected on Sⱼ.
            let mut f = b.inertia_times_subspace(&ic[i]);
            m[(i, i)] = b.project(&f) + b.armature;
            for j in (0..i).rev() {
                f = poses[j + 1].force_to_parent(&f);
                let mji = self.bodies[j].project(&f);
                m[(j, i)] = mji;
                m[(i, j)] = mji;
            }
        }
        m
    }
}
