//! Spatial algebra in Featherstone's form (*Rigid Body Dynamics Algorithms*, ch. 2), on 3-vectors
//! and 3×3 blocks only: no 6×6 matrices.
//!
//! * [`Motion`] `(ω, v)`: angular velocity and the linear velocity of the body point at the frame
//!   origin. [`Force`] `(n, f)`: moment about the frame origin and force.
//! * [`Pose`] `(R, p)`: frame B seen from frame A, `x_A = R x_B + p`. It is the Plücker transform
//!   `ᴮX_A` in the `(E, r)` form with `E = Rᵀ`, `r = p`.
//! * [`RigidInertia`] `(m, h = m c, I_O)`: a rigid body's spatial inertia about the frame origin.
//! * [`ArticulatedInertia`]: a general symmetric 6×6 inertia `[A B; Bᵀ C]`, for the ABA.

use nalgebra::{Matrix3, Vector3};

/// A 3-vector of `f64`.
pub type V3 = Vector3<f64>;
/// A 3×3 matrix of `f64`.
pub type M3 = Matrix3<f64>;

/// The skew matrix `[a]×`, with `[a]× b = a × b`.
#[inline(always)]
pub fn skew(a: &V3) -> M3 {
    M3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// A spatial motion vector `(ω, v)`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Motion {
    /// Angular part.
    pub w: V3,
    /// Linear part (velocity of the body point at the frame origin).
    pub v: V3,
}

/// A spatial force vector `(n, f)`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Force {
    /// Moment about the frame origin.
    pub n: V3,
    /// Force.
    pub f: V3,
}

impl Motion {
    /// The zero motion.
    pub const ZERO: Self = Self { w: V3::new(0.0, 0.0, 0.0), v: V3::new(0.0, 0.0, 0.0) };

    /// `(w, v)`.
    #[inline(always)]
    pub fn new(w: V3, v: V3) -> Self {
        Self { w, v }
    }

    /// `self ×ₘ m` (the motion cross product, `crm`).
    #[inline(always)]
    pub fn cross_motion(&self, m: &Motion) -> Motion {
        Motion { w: self.w.cross(&m.w), v: self.w.cross(&m.v) + self.v.cross(&m.w) }
    }

    /// `self ×* f` (the force cross product, `crf`).
    #[inline(always)]
    pub fn cross_force(&self, f: &Force) -> Force {
        Force { n: self.w.cross(&f.n) + self.v.cross(&f.f), f: self.w.cross(&f.f) }
    }

    /// The scalar product `mᵀ f` (power).
    #[inline(always)]
    pub fn dot(&self, f: &Force) -> f64 {
        self.w.dot(&f.n) + self.v.dot(&f.f)
    }

    /// `self · s`.
    #[inline(always)]
    pub fn scale(&self, s: f64) -> Motion {
        Motion { w: self.w * s, v: self.v * s }
    }
}

impl std::ops::Add for Motion {
    type Output = Motion;
    #[inline(always)]
    fn add(self, o: Motion) -> Motion {
        Motion { w: self.w + o.w, v: self.v + o.v }
    }
}

impl std::ops::AddAssign for Motion {
    #[inline(always)]
    fn add_assign(&mut self, o: Motion) {
        self.w += o.w;
        self.v += o.v;
    }
}

impl Force {
    /// The zero force.
    pub const ZERO: Self = Self { n: V3::new(0.0, 0.0, 0.0), f: V3::new(0.0, 0.0, 0.0) };

    /// `self · s`.
    #[inline(always)]
    pub fn scale(&self, s: f64) -> Force {
        Force { n: self.n * s, f: self.f * s }
    }

    /// The scalar product `mᵀ f`.
    #[inline(always)]
    pub fn dot(&self, m: &Motion) -> f64 {
        m.dot(self)
    }
}

impl std::ops::Add for Force {
    type Output = Force;
    #[inline(always)]
    fn add(self, o: Force) -> Force {
        Force { n: self.n + o.n, f: self.f + o.f }
    }
}

impl std::ops::AddAssign for Force {
    #[inline(always)]
    fn add_assign(&mut self, o: Force) {
        self.n += o.n;
        self.f += o.f;
    }
}

impl std::ops::Sub for Force {
    type Output = Force;
    #[inline(always)]
    fn sub(self, o: Force) -> Force {
        Force { n: self.n - o.n, f: self.f - o.f }
    }
}

/// A rigid transform: frame B in frame A, `x_A = R x_B + p`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Rotation, B axes in A coordinates.
    pub r: M3,
    /// B's origin in A coordinates.
    pub p: V3,
}

impl Default for Pose {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Pose {
    /// The identity.
    pub const IDENTITY: Self =
        Self { r: M3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), p: V3::new(0.0, 0.0, 0.0) };

    /// `(R, p)`.
    #[inline(always)]
    pub fn new(r: M3, p: V3) -> Self {
        Self { r, p }
    }

    /// A pure translation.
    pub fn translation(p: V3) -> Self {
        Self { r: M3::identity(), p }
    }

    /// URDF's `<origin xyz rpy>`: `R = Rz(yaw) Ry(pitch) Rx(roll)`.
    pub fn from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Self {
        Self { r: rpy_matrix(rpy), p: V3::from(xyz) }
    }

    /// `self ∘ other`: frame C in A, for `other` = C in B.
    #[inline(always)]
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose { r: self.r * other.r, p: self.p + self.r * other.p }
    }

    /// A point of B in A coordinates.
    #[inline(always)]
    pub fn point(&self, x: &V3) -> V3 {
        self.r * x + self.p
    }

    /// A motion in A coordinates expressed in B (`ᴮX_A m`).
    #[inline(always)]
    pub fn motion_to_child(&self, m: &Motion) -> Motion {
        Motion { w: self.r.tr_mul(&m.w), v: self.r.tr_mul(&(m.v - self.p.cross(&m.w))) }
    }

    /// A force in B coordinates expressed in A (`ᴮX_Aᵀ f`).
    #[inline(always)]
    pub fn force_to_parent(&self, f: &Force) -> Force {
        let ff = self.r * f.f;
        Force { n: self.r * f.n + self.p.cross(&ff), f: ff }
    }

    /// A motion in B coordinates expressed in A (`ᴮX_A⁻¹ m`).
    #[inline(always)]
    pub fn motion_to_parent(&self, m: &Motion) -> Motion {
        let w = self.r * m.w;
        Motion { w, v: self.r * m.v + self.p.cross(&w) }
    }
}

/// `Rz(yaw) Ry(pitch) Rx(roll)`, URDF's fixed-axis roll-pitch-yaw.
pub fn rpy_matrix([roll, pitch, yaw]: [f64; 3]) -> M3 {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    M3::new(
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    )
}

/// The rotation by `angle` about the unit axis `a` (Rodrigues), given `(sin, cos)` of the angle.
#[inline(always)]
pub fn axis_rotation(a: &V3, s: f64, c: f64) -> M3 {
    let t = 1.0 - c;
    let (x, y, z) = (a.x, a.y, a.z);
    M3::new(
        c + t * x * x,
        t * x * y - s * z,
        t * x * z + s * y,
        t * x * y + s * z,
        c + t * y * y,
        t * y * z - s * x,
        t * x * z - s * y,
        t * y * z + s * x,
        c + t * z * z,
    )
}

/// A rigid body's spatial inertia about the frame origin: mass `m`, first moment `h = m c`, and
/// rotational inertia `I_O = I_c − m [c]×²` about the origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidInertia {
    /// Mass, kg.
    pub m: f64,
    /// First mass moment `m c`, kg·m.
    pub h: V3,
    /// Rotational inertia about the frame origin, kg·m² (symmetric).
    pub i: M3,
}

impl Default for RigidInertia {
    fn default() -> Self {
        Self::ZERO
    }
}

impl RigidInertia {
    /// No mass.
    pub const ZERO: Self =
        Self { m: 0.0, h: V3::new(0.0, 0.0, 0.0), i: M3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0) };

    /// Mass `m` at `com` with rotational inertia `i_com` about the centre of mass (all in the
    /// frame's coordinates).
    pub fn from_com(m: f64, com: V3, i_com: M3) -> Self {
        let i = i_com + (M3::identity() * com.norm_squared() - com * com.transpose()) * m;
        Self { m, h: com * m, i }
    }

    /// The centre of mass (the origin if massless).
    pub fn com(&self) -> V3 {
        if self.m != 0.0 {
            self.h / self.m
        } else {
            V3::zeros()
        }
    }

    /// Rotational inertia about the centre of mass.
    pub fn i_com(&self) -> M3 {
        let c = self.com();
        self.i - (M3::identity() * c.norm_squared() - c * c.transpose()) * self.m
    }

    /// `I m`.
    #[inline(always)]
    pub fn mul(&self, m: &Motion) -> Force {
        Force { n: self.i * m.w + self.h.cross(&m.v), f: m.v * self.m - self.h.cross(&m.w) }
    }

    /// The inertia of a body given in frame B, expressed in frame A, for `pose` = B in A
    /// (`Xᵀ I X` with `X = ᴮX_A`).
    #[inline(always)]
    pub fn to_parent(&self, pose: &Pose) -> RigidInertia {
        let r = &pose.r;
        let p = &pose.p;
        let hr = r * self.h;
        let hp = hr + p * self.m;
        // R I Rᵀ (symmetric: six entries), then −[p]×[hr]× − [hp]×[p]×, with
        // [a]×[b]× = b aᵀ − (a·b) 1.
        let a = r * self.i;
        let d = p.dot(&hr) + hp.dot(p);
        let e = |j: usize, k: usize| {
            a[(j, 0)] * r[(k, 0)] + a[(j, 1)] * r[(k, 1)] + a[(j, 2)] * r[(k, 2)] - hr[j] * p[k] - p[j] * hp[k]
        };
        let (i00, i11, i22) = (e(0, 0) + d, e(1, 1) + d, e(2, 2) + d);
        let (i01, i02, i12) = (e(0, 1), e(0, 2), e(1, 2));
        RigidInertia { m: self.m, h: hp, i: M3::new(i00, i01, i02, i01, i11, i12, i02, i12, i22) }
    }

    /// All of it scaled by `s` (mass, first moment and rotational inertia).
    pub fn scaled(&self, s: f64) -> RigidInertia {
        RigidInertia { m: self.m * s, h: self.h * s, i: self.i * s }
    }
}

impl std::ops::Add for RigidInertia {
    type Output = RigidInertia;
    #[inline(always)]
    fn add(self, o: RigidInertia) -> RigidInertia {
        RigidInertia { m: self.m + o.m, h: self.h + o.h, i: self.i + o.i }
    }
}

impl std::ops::AddAssign for RigidInertia {
    #[inline(always)]
    fn add_assign(&mut self, o: RigidInertia) {
        self.m += o.m;
        self.h += o.h;
        self.i += o.i;
    }
}

/// A symmetric 6×6 inertia `[A B; Bᵀ C]` acting as `(n, f) = (A ω + B v, Bᵀ ω + C v)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArticulatedInertia {
    /// Angular-angular block (symmetric).
    pub a: M3,
    /// Angular-linear block.
    pub b: M3,
    /// Linear-linear block (symmetric).
    pub c: M3,
}

impl Default for ArticulatedInertia {
    fn default() -> Self {
        Self { a: M3::zeros(), b: M3::zeros(), c: M3::zeros() }
    }
}

impl From<&RigidInertia> for ArticulatedInertia {
    #[inline(always)]
    fn from(r: &RigidInertia) -> Self {
        ArticulatedInertia { a: r.i, b: skew(&r.h), c: M3::from_diagonal_element(r.m) }
    }
}

impl ArticulatedInertia {
    /// `I m`.
    #[inline(always)]
    pub fn mul(&self, m: &Motion) -> Force {
        Force { n: self.a * m.w + self.b * m.v, f: self.b.tr_mul(&m.w) + self.c * m.v }
    }

    /// `self += r` for a rigid inertia.
    #[inline(always)]
    pub fn add_rigid(&mut self, r: &RigidInertia) {
        self.a += r.i;
        let h = &r.h;
        self.b[(0, 1)] -= h.z;
        self.b[(0, 2)] += h.y;
        self.b[(1, 0)] += h.z;
        self.b[(1, 2)] -= h.x;
        self.b[(2, 0)] -= h.y;
        self.b[(2, 1)] += h.x;
        self.c[(0, 0)] += r.m;
        self.c[(1, 1)] += r.m;
        self.c[(2, 2)] += r.m;
    }

    /// `self += other − u uᵀ / d` for a force `u`.
    #[inline(always)]
    pub fn add_minus_rank1(&mut self, other: &ArticulatedInertia, u: &Force, inv_d: f64) {
        let un = u.n * inv_d;
        let uf = u.f * inv_d;
        self.a += other.a - un * u.n.transpose();
        self.b += other.b - un * u.f.transpose();
        self.c += other.c - uf * u.f.transpose();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &M3, b: &M3) -> bool {
        (a - b).abs().max() < 1e-12
    }

    #[test]
    fn rpy_and_rodrigues_agree() {
        let r = rpy_matrix([0.3, -0.4, 1.2]);
        let rx = axis_rotation(&V3::x(), 0.3_f64.sin(), 0.3_f64.cos());
        let ry = axis_rotation(&V3::y(), (-0.4_f64).sin(), (-0.4_f64).cos());
        let rz = axis_rotation(&V3::z(), 1.2_f64.sin(), 1.2_f64.cos());
        assert!(close(&r, &(rz * ry * rx)));
        assert!(close(&(r * r.transpose()), &M3::identity()));
    }

    /// The rigid inertia transform equals the kinetic-energy invariant: ½ vᵀ I v is the same in
    /// both frames.
    #[test]
    fn inertia_transform_preserves_kinetic_energy() {
        let body = RigidInertia::from_com(
            2.5,
            V3::new(0.1, -0.2, 0.3),
            M3::new(0.3, 0.01, -0.02, 0.01, 0.2, 0.03, -0.02, 0.03, 0.1),
        );
        let pose = Pose::from_xyz_rpy([0.4, -0.1, 0.7], [0.2, 0.5, -0.9]);
        let parent = body.to_parent(&pose);
        let v_a = Motion::new(V3::new(0.3, -1.1, 0.4), V3::new(-0.2, 0.5, 0.9));
        let v_b = pose.motion_to_child(&v_a);
        let ea = v_a.dot(&parent.mul(&v_a));
        let eb = v_b.dot(&body.mul(&v_b));
        assert!((ea - eb).abs() < 1e-12, "{ea} vs {eb}");
        // And a force maps back consistently: (X f) · m = f · (X⁻¹ m).
        let f_b = body.mul(&v_b);
        let f_a = pose.force_to_parent(&f_b);
        assert!((f_a.dot(&v_a) - f_b.dot(&v_b)).abs() < 1e-12);
        assert!((pose.motion_to_parent(&v_b).w - v_a.w).norm() < 1e-12);
        assert!((pose.motion_to_parent(&v_b).v - v_a.v).norm() < 1e-12);
        // The articulated form acts the same.
        let art = ArticulatedInertia::from(&parent);
        let (x, y) = (art.mul(&v_a), parent.mul(&v_a));
        assert!((x.n - y.n).norm() < 1e-12 && (x.f - y.f).norm() < 1e-12);
        let mut z = ArticulatedInertia::default();
        z.add_rigid(&parent);
        assert!(close(&z.a, &art.a) && close(&z.b, &art.b) && close(&z.c, &art.c));
        assert!((parent.com() - pose.point(&body.com())).norm() < 1e-12);
        assert!(close(&body.i_com(), &M3::new(0.3, 0.01, -0.02, 0.01, 0.2, 0.03, -0.02, 0.03, 0.1)));
    }
}
