//! The composite-rigid-body algorithm (Featherstone, Table 6.2), in world coordinates: the
//! composite inertias are suffix sums and each `M[j][i]` is one 6-vector product.

use nalgebra::{SMatrix, SVector};

use super::spatial::{Motion, Pose, RigidInertia};
use super::RigidArm;

impl<const N: usize> RigidArm<N> {
    /// The joint-space inertia matrix `M(q)` (symmetric, armature on the diagonal).
    #[inline]
    pub fn crba(&self, q: &SVector<f64, N>) -> SMatrix<f64, N, N> {
        let mut s = [Motion::ZERO; N];
        let mut ic = [RigidInertia::ZERO; N];
        let mut w = Pose::IDENTITY;
        for i in 0..N {
            let b = &self.bodies[i];
            w = w.compose(&b.local_pose(q[i]));
            s[i] = b.world_subspace(&w);
            ic[i] = b.inertia.to_parent(&w);
        }
        for i in (0..N.saturating_sub(1)).rev() {
            let next = ic[i + 1];
            ic[i] += next;
        }
        let mut m = SMatrix::<f64, N, N>::zeros();
        for i in 0..N {
            let f = ic[i].mul(&s[i]);
            m[(i, i)] = s[i].dot(&f) + self.bodies[i].armature;
            for j in 0..i {
                let mji = s[j].dot(&f);
                m[(j, i)] = mji;
                m[(i, j)] = mji;
            }
        }
        m
    }
}
