//! The fixed-size arm: Pinocchio's *model* (immutable, built once from a [`Chain`]).

use nalgebra::{SMatrix, SVector};

use super::spatial::{axis_rotation, Force, Motion, Pose, RigidInertia, M3, V3};
use super::urdf::{Chain, JointKind, UrdfError};
use crate::arm::ArmDynamics;

/// How a joint axis is special: a unit axis of the joint frame (either sign) or general.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AxisKind {
    /// `±x`.
    X,
    /// `±y`.
    Y,
    /// `±z`.
    Z,
    /// Any other unit axis.
    General,
}

/// One moving joint and its body, in the form the algorithms use.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    /// The joint frame in the parent body's frame at q = 0 (`R_T`, `p_T`).
    pub origin: Pose,
    /// The unit joint axis in the joint frame.
    pub axis: V3,
    /// Which axis it is, for the specialised joint rotation.
    pub axis_kind: AxisKind,
    /// `−1` for a negative unit axis, else `+1` (the angle's sign in the specialised rotation).
    pub axis_sign: f64,
    /// For a unit axis, its index (x 0, y 1, z 2).
    pub axis_index: usize,
    /// Prismatic (else revolute or continuous).
    pub prismatic: bool,
    /// The body's spatial inertia in its own frame.
    pub inertia: RigidInertia,
    /// Rotor inertia reflected through the joint.
    pub armature: f64,
}

impl Body {
    fn new(origin: Pose, axis: V3, prismatic: bool, inertia: RigidInertia, armature: f64) -> Self {
        let (axis_kind, axis_sign) = match axis.as_slice() {
            [x, 0.0, 0.0] if x.abs() == 1.0 => (AxisKind::X, *x),
            [0.0, y, 0.0] if y.abs() == 1.0 => (AxisKind::Y, *y),
            [0.0, 0.0, z] if z.abs() == 1.0 => (AxisKind::Z, *z),
            _ => (AxisKind::General, 1.0),
        };
        let axis_index = match axis_kind {
            AxisKind::X => 0,
            AxisKind::Y => 1,
            AxisKind::Z => 2,
            AxisKind::General => 0,
        };
        Self { origin, axis, axis_kind, axis_sign, axis_index, prismatic, inertia, armature }
    }

    /// The body frame in the parent body's frame at joint position `q`.
    #[inline(always)]
    pub fn local_pose(&self, q: f64) -> Pose {
        if self.prismatic {
            return Pose { r: self.origin.r, p: self.origin.p + self.origin.r * (self.axis * q) };
        }
        let (s, c) = q.sin_cos();
        let t = &self.origin.r;
        let s_signed = s * self.axis_sign;
        let r = match self.axis_kind {
            AxisKind::Z => rotate_columns(t, 0, 1, s_signed, c),
            AxisKind::X => rotate_columns(t, 1, 2, s_signed, c),
            AxisKind::Y => rotate_columns(t, 2, 0, s_signed, c),
            AxisKind::General => t * axis_rotation(&self.axis, s, c),
        };
        Pose { r, p: self.origin.p }
    }

    /// `S x`: the joint's motion subspace (in the body frame) times `x`.
    #[inline(always)]
    pub fn motion(&self, x: f64) -> Motion {
        if self.prismatic {
            Motion::new(V3::zeros(), self.axis * x)
        } else {
            Motion::new(self.axis * x, V3::zeros())
        }
    }

    /// `I S` for an inertia `i` in the body frame.
    #[inline(always)]
    pub fn inertia_times_subspace(&self, i: &RigidInertia) -> Force {
        if self.prismatic {
            Force { n: i.h.cross(&self.axis), f: self.axis * i.m }
        } else if self.axis_kind == AxisKind::General {
            Force { n: i.i * self.axis, f: self.axis.cross(&i.h) }
        } else {
            // A unit axis: a column of I, and eₖ × h.
            let (k, s, h) = (self.axis_index, self.axis_sign, &i.h);
            let n = V3::new(i.i[(0, k)], i.i[(1, k)], i.i[(2, k)]) * s;
            let f = match k {
                0 => V3::new(0.0, -h.z, h.y),
                1 => V3::new(h.z, 0.0, -h.x),
                _ => V3::new(-h.y, h.x, 0.0),
            } * s;
            Force { n, f }
        }
    }

    /// `m ×ₘ (S x)`, the velocity-product acceleration of the joint's own motion `S x`.
    #[inline(always)]
    pub fn cross_subspace(&self, m: &Motion, x: f64) -> Motion {
        let a = self.axis * x;
        if self.prismatic {
            Motion::new(V3::zeros(), m.w.cross(&a))
        } else {
            Motion::new(m.w.cross(&a), m.v.cross(&a))
        }
    }

    /// `Sᵀ f` (in the body frame).
    #[inline(always)]
    pub fn project(&self, f: &Force) -> f64 {
        let x = if self.prismatic { &f.f } else { &f.n };
        if self.axis_kind == AxisKind::General {
            self.axis.dot(x)
        } else {
            x[self.axis_index] * self.axis_sign
        }
    }

    /// The motion subspace in the world frame, for the body at world pose `w`.
    #[inline(always)]
    pub fn world_subspace(&self, w: &Pose) -> Motion {
        let a = w.r * self.axis;
        if self.prismatic {
            Motion::new(V3::zeros(), a)
        } else {
            Motion::new(a, w.p.cross(&a))
        }
    }
}

/// `T · R` for `R` a rotation in the plane of columns `i, j`:
/// `col_i ← c col_i + s col_j`, `col_j ← c col_j − s col_i`.
#[inline(always)]
fn rotate_columns(t: &M3, i: usize, j: usize, s: f64, c: f64) -> M3 {
    let mut r = *t;
    for k in 0..3 {
        let a = t[(k, i)];
        let b = t[(k, j)];
        r[(k, i)] = c * a + s * b;
        r[(k, j)] = c * b - s * a;
    }
    r
}

/// A serial rigid arm with `N` moving joints: fixed-size, immutable, allocation-free per call.
#[derive(Debug, Clone, PartialEq)]
pub struct RigidArm<const N: usize> {
    /// The bodies, base to tip.
    pub bodies: [Body; N],
    /// Gravity in the world frame, m/s².
    pub gravity: V3,
}

impl<const N: usize> RigidArm<N> {
    /// The arm of `chain`, which must have exactly `N` moving joints.
    pub fn from_chain(chain: &Chain) -> Result<Self, UrdfError> {
        if chain.dof() != N {
            return Err(UrdfError::DofMismatch { path: chain.source.clone(), dof: chain.dof(), expected: N });
        }
        let bodies = std::array::from_fn(|i| {
            let j = &chain.joints[i];
            Body::new(j.origin, V3::from(j.axis), j.kind == JointKind::Prismatic, j.inertia, j.armature)
        });
        Ok(Self { bodies, gravity: V3::from(chain.gravity) })
    }

    /// Loads a URDF file into an arm (see [`Chain::from_urdf_file`]).
    pub fn from_urdf_file(
        path: impl AsRef<std::path::Path>,
        opts: &super::urdf::ChainOptions,
    ) -> Result<Self, UrdfError> {
        Self::from_chain(&Chain::from_urdf_file(path, opts)?)
    }

    /// The nominal model of Chapter 4: every body's mass, first moment and rotational inertia
    /// scaled by `s` (`nominal_mass_scale`); armature and gravity unchanged.
    pub fn with_mass_scale(&self, s: f64) -> Self {
        let mut arm = self.clone();
        for b in &mut arm.bodies {
            b.inertia = b.inertia.scaled(s);
        }
        arm
    }

    /// The spatial acceleration that stands for gravity at the base: `(0, −gravity)`.
    #[inline(always)]
    pub(crate) fn base_acceleration(&self) -> Motion {
        Motion::new(V3::zeros(), -self.gravity)
    }

    /// Each body's world pose at `q`.
    #[inline]
    pub fn world_poses(&self, q: &SVector<f64, N>) -> [Pose; N] {
        let mut out = [Pose::IDENTITY; N];
        let mut w = Pose::IDENTITY;
        for i in 0..N {
            let l = self.bodies[i].local_pose(q[i]);
            w = if i == 0 { l } else { w.compose(&l) };
            out[i] = w;
        }
        out
    }
}

impl<const N: usize> ArmDynamics<N> for RigidArm<N> {
    /// The CRBA.
    fn mass_matrix(&self, q: &SVector<f64, N>) -> SMatrix<f64, N, N> {
        self.crba(q)
    }

    /// `h = C(q, q̇) q̇ + g(q)` (the RNEA at zero acceleration).
    fn bias(&self, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> SVector<f64, N> {
        RigidArm::bias(self, q, qd)
    }

    /// The ABA.
    fn acceleration(&self, q: &SVector<f64, N>, qd: &SVector<f64, N>, u: &SVector<f64, N>) -> SVector<f64, N> {
        self.aba(q, qd, u)
    }
}
