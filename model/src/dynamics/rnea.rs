//! The recursive Newton–Euler algorithm (Featherstone, Table 5.1), in body coordinates.

use nalgebra::SVector;

use super::spatial::{Force, Motion, Pose};
use super::RigidArm;

impl<const N: usize> RigidArm<N> {
    /// Inverse dynamics: `τ = M(q) a + C(q, v) v + g(q)` (armature included).
    #[inline]
    pub fn rnea(&self, q: &SVector<f64, N>, v: &SVector<f64, N>, a: &SVector<f64, N>) -> SVector<f64, N> {
        let mut poses = [Pose::IDENTITY; N];
        let mut f = [Force::ZERO; N];
        let mut vp = Motion::ZERO;
        let mut ap = self.base_acceleration();
        for i in 0..N {
            let b = &self.bodies[i];
            let x = b.local_pose(q[i]);
            let vj = b.motion(v[i]);
            let vi = x.motion_to_child(&vp) + vj;
            let ai = x.motion_to_child(&ap) + b.motion(a[i]) + b.cross_subspace(&vi, v[i]);
            let iv = b.inertia.mul(&vi);
            f[i] = b.inertia.mul(&ai) + vi.cross_force(&iv);
            poses[i] = x;
            vp = vi;
            ap = ai;
        }
        let mut tau = SVector::<f64, N>::zeros();
        for i in (0..N).rev() {
            let b = &self.bodies[i];
            tau[i] = b.project(&f[i]) + b.armature * a[i];
            if i > 0 {
                let fp = poses[i].force_to_parent(&f[i]);
                f[i - 1] += fp;
            }
        }
        tau
    }

    /// `h(q, v) = C(q, v) v + g(q)`: the RNEA at zero acceleration.
    #[inline]
    pub fn bias(&self, q: &SVector<f64, N>, v: &SVector<f64, N>) -> SVector<f64, N> {
        let mut poses = [Pose::IDENTITY; N];
        let mut f = [Force::ZERO; N];
        let mut vp = Motion::ZERO;
        let mut ap = self.base_acceleration();
        for i in 0..N {
            let b = &self.bodies[i];
            let x = b.local_pose(q[i]);
            let vj = b.motion(v[i]);
            let vi = x.motion_to_child(&vp) + vj;
            let ai = x.motion_to_child(&ap) + b.cross_subspace(&vi, v[i]);
            let iv = b.inertia.mul(&vi);
            f[i] = b.inertia.mul(&ai) + vi.cross_force(&iv);
            poses[i] = x;
            vp = vi;
            ap = ai;
        }
        let mut tau = SVector::<f64, N>::zeros();
        for i in (0..N).rev() {
            tau[i] = self.bodies[i].project(&f[i]);
            if i > 0 {
                let fp = poses[i].force_to_parent(&f[i]);
                f[i - 1] += fp;
            }
        }
        tau
    }

    /// The gravity torque `g(q) = rnea(q, 0, 0)`: the torque that holds the arm still.
    #[inline]
    pub fn gravity(&self, q: &SVector<f64, N>) -> SVector<f64, N> {
        let mut poses = [Pose::IDENTITY; N];
        let mut f = [Force::ZERO; N];
        let mut ap = self.base_acceleration();
        for i in 0..N {
            let b = &self.bodies[i];
            let x = b.local_pose(q[i]);
            let ai = x.motion_to_child(&ap);
            f[i] = b.inertia.mul(&ai);
            poses[i] = x;
            ap = ai;
        }
        let mut tau = SVector::<f64, N>::zeros();
        for i in (0..N).rev() {
            tau[i] = self.bodies[i].project(&f[i]);
            if i > 0 {
                let fp = poses[i].force_to_parent(&f[i]);
                f[i - 1] += fp;
            }
        }
        tau
    }
}
