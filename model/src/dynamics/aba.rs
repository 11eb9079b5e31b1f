//! The articulated-body algorithm (Featherstone, Table 7.1), in world coordinates: the
//! articulated inertias pass to the parent without a 6×6 transform.

use nalgebra::SVector;

use super::spatial::{ArticulatedInertia, Force, Motion, Pose, RigidInertia};
use super::RigidArm;

impl<const N: usize> RigidArm<N> {
    /// Forward dynamics: `q̈ = M(q)⁻¹ (τ − C(q, v) v − g(q))` (armature included).
    #[inline]
    pub fn aba(&self, q: &SVector<f64, N>, v: &SVector<f64, N>, tau: &SVector<f64, N>) -> SVector<f64, N> {
        let mut s = [Motion::ZERO; N];
        let mut c = [Motion::ZERO; N];
        let mut inertia = [RigidInertia::ZERO; N];
        let mut pa = [Force::ZERO; N];
        let mut w = Pose::IDENTITY;
        let mut vp = Motion::ZERO;
        for i in 0..N {
            let b = &self.bodies[i];
            let l = b.local_pose(q[i]);
            w = if i == 0 { l } else { w.compose(&l) };
            let si = b.world_subspace(&w);
            let vj = si.scale(v[i]);
            let vi = vp + vj;
            let ii = b.inertia.to_parent(&w);
            c[i] = vp.cross_motion(&vj);
            pa[i] = vi.cross_force(&ii.mul(&vi));
            s[i] = si;
            inertia[i] = ii;
            vp = vi;
        }
        let mut u = [Force::ZERO; N];
        let mut inv_d = [0.0; N];
        let mut uu = [0.0; N];
        let mut acc = ArticulatedInertia::default();
        let mut pacc = Force::ZERO;
        for i in (0..N).rev() {
            let mut ia = acc;
            ia.add_rigid(&inertia[i]);
            let p = pa[i] + pacc;
            let ui = ia.mul(&s[i]);
            let d = s[i].dot(&ui) + self.bodies[i].armature;
            let id = 1.0 / d;
            let u_i = tau[i] - s[i].dot(&p);
            u[i] = ui;
            inv_d[i] = id;
            uu[i] = u_i;
            if i > 0 {
                let iac = ia.mul(&c[i]);
                pacc = p + iac + ui.scale((u_i - ui.dot(&c[i])) * id);
                acc = ArticulatedInertia::default();
                acc.add_minus_rank1(&ia, &ui, id);
            }
        }
        let mut qdd = SVector::<f64, N>::zeros();
        let mut ap = self.base_acceleration();
        for i in 0..N {
            let a1 = ap + c[i];
            let qi = (uu[i] - u[i].dot(&a1)) * inv_d[i];
            qdd[i] = qi;
            ap = a1 + s[i].scale(qi);
        }
        qdd
    }
}
