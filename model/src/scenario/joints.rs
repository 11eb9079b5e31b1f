//! Scenario values with one entry per joint, and the square matrices of the laws and the
//! reference model, for an arm of any joint count.
//!
//! A scenario is read before the arm's DOF is known (a URDF plant tells it), so these types
//! keep what the file said; their `check_len` and `check_shape` give the [`ShapeError`] that
//! [`Scenario::validate`](super::Scenario::validate) reports, and the per-tick code reads them
//! resolved to nalgebra static types for its `N`.

use std::fmt;

use nalgebra::{SMatrix, SVector};
use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::ser::SerializeSeq;
use serde::{Deserialize, Serialize, Serializer};

/// A per-joint value or matrix whose shape does not fit the arm's `dof` joints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ShapeError {
    /// A [`PerJoint`] array of the wrong length.
    #[error("expected {dof} values (one per joint), got {got}")]
    Values {
        /// The arm's joint count.
        dof: usize,
        /// The entries given.
        got: usize,
    },
    /// A [`JointMatrix`] diagonal of the wrong length.
    #[error("expected a diagonal of {dof} values (one per joint), got {got}")]
    Diagonal {
        /// The arm's joint count.
        dof: usize,
        /// The entries given.
        got: usize,
    },
    /// [`JointMatrix`] rows that are not `dof × dof`.
    #[error("expected {dof} rows of {dof} values, got {rows} rows")]
    Rows {
        /// The arm's joint count.
        dof: usize,
        /// The rows given.
        rows: usize,
    },
    /// [`GainMatrix`] rows that are not `dof × 2·dof`.
    #[error("expected [k1, k2] or {dof} rows of {cols} values ([K1 K2])", cols = 2 * .dof)]
    Gain {
        /// The arm's joint count.
        dof: usize,
    },
}

/// A number (the same for every joint) or an array with one number per joint.
#[derive(Debug, Clone, PartialEq)]
pub enum PerJoint {
    /// `damping = 5.0`: every joint.
    Same(f64),
    /// `q0 = [0.2, 2.0]`: joint by joint.
    Each(Vec<f64>),
}

impl PerJoint {
    /// The values for an arm of `N` joints (a length checked by validation; missing entries
    /// read as NaN, surplus ones are ignored).
    pub fn to_vector<const N: usize>(&self) -> SVector<f64, N> {
        match self {
            PerJoint::Same(v) => SVector::repeat(*v),
            PerJoint::Each(v) => SVector::from_fn(|i, _| v.get(i).copied().unwrap_or(f64::NAN)),
        }
    }

    /// The values for `n` joints.
    pub fn to_vec(&self, n: usize) -> Vec<f64> {
        match self {
            PerJoint::Same(v) => vec![*v; n],
            PerJoint::Each(v) => (0..n).map(|i| v.get(i).copied().unwrap_or(f64::NAN)).collect(),
        }
    }

    /// The numbers as written.
    pub fn written(&self) -> &[f64] {
        match self {
            PerJoint::Same(v) => std::slice::from_ref(v),
            PerJoint::Each(v) => v,
        }
    }

    /// Whether an array has `dof` entries (a number fits any arm).
    pub fn check_len(&self, dof: usize) -> Result<(), ShapeError> {
        match self {
            PerJoint::Each(v) if v.len() != dof => Err(ShapeError::Values { dof, got: v.len() }),
            _ => Ok(()),
        }
    }
}

impl From<&[f64]> for PerJoint {
    fn from(v: &[f64]) -> Self {
        PerJoint::Each(v.to_vec())
    }
}

impl<const N: usize> From<[f64; N]> for PerJoint {
    fn from(v: [f64; N]) -> Self {
        PerJoint::Each(v.to_vec())
    }
}

impl Serialize for PerJoint {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            PerJoint::Same(v) => s.serialize_f64(*v),
            PerJoint::Each(v) => v.serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for PerJoint {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = PerJoint;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number or an array of numbers, one per joint")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Self::Value, E> {
                Ok(PerJoint::Same(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Self::Value, E> {
                Ok(PerJoint::Same(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Self::Value, E> {
                Ok(PerJoint::Same(v as f64))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
                let mut out = Vec::new();
                while let Some(v) = seq.next_element::<f64>()? {
                    out.push(v);
                }
                Ok(PerJoint::Each(out))
            }
        }
        d.deserialize_any(V)
    }
}

/// One element of an array that may hold numbers or rows of numbers.
#[derive(Debug, Clone, PartialEq)]
enum Cell {
    Number(f64),
    Row(Vec<f64>),
}

impl<'de> Deserialize<'de> for Cell {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Cell;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number or an array of numbers")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Self::Value, E> {
                Ok(Cell::Number(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Self::Value, E> {
                Ok(Cell::Number(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Self::Value, E> {
                Ok(Cell::Number(v as f64))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
                let mut out = Vec::new();
                while let Some(v) = seq.next_element::<f64>()? {
                    out.push(v);
                }
                Ok(Cell::Row(out))
            }
        }
        d.deserialize_any(V)
    }
}

/// An array as written: numbers, or rows of numbers.
enum Cells {
    Numbers(Vec<f64>),
    Rows(Vec<Vec<f64>>),
}

/// A number, an array of numbers, or an array of rows, as written.
fn read_cells<'de, A: SeqAccess<'de>>(mut seq: A) -> Result<Cells, A::Error> {
    let mut numbers = Vec::new();
    let mut rows = Vec::new();
    while let Some(c) = seq.next_element::<Cell>()? {
        match c {
            Cell::Number(v) => numbers.push(v),
            Cell::Row(r) => rows.push(r),
        }
    }
    match (numbers.is_empty(), rows.is_empty()) {
        (_, true) => Ok(Cells::Numbers(numbers)),
        (true, false) => Ok(Cells::Rows(rows)),
        (false, false) => Err(de::Error::custom("mixes numbers and rows; give a number, a diagonal or rows")),
    }
}

fn serialize_rows<S: Serializer>(rows: &[Vec<f64>], s: S) -> Result<S::Ok, S::Error> {
    let mut seq = s.serialize_seq(Some(rows.len()))?;
    for r in rows {
        seq.serialize_element(r)?;
    }
    seq.end()
}

/// A square `N×N` matrix: a number `a` (meaning `a·I`), an array of `N` numbers (the
/// diagonal) or `N` rows of `N` numbers (row-major).
#[derive(Debug, Clone, PartialEq)]
pub enum JointMatrix {
    /// `a·I`.
    Scaled(f64),
    /// `diag(d)`.
    Diagonal(Vec<f64>),
    /// Rows.
    Rows(Vec<Vec<f64>>),
}

impl JointMatrix {
    /// The matrix for `N` joints (shape checked by validation).
    pub fn to_matrix<const N: usize>(&self) -> SMatrix<f64, N, N> {
        match self {
            JointMatrix::Scaled(a) => SMatrix::from_diagonal_element(*a),
            JointMatrix::Diagonal(d) => {
                SMatrix::from_fn(|i, j| if i == j { d.get(i).copied().unwrap_or(f64::NAN) } else { 0.0 })
            }
            JointMatrix::Rows(r) => {
                SMatrix::from_fn(|i, j| r.get(i).and_then(|row| row.get(j)).copied().unwrap_or(f64::NAN))
            }
        }
    }

    /// Every number written.
    pub fn written(&self) -> Vec<f64> {
        match self {
            JointMatrix::Scaled(a) => vec![*a],
            JointMatrix::Diagonal(d) => d.clone(),
            JointMatrix::Rows(r) => r.iter().flatten().copied().collect(),
        }
    }

    /// Whether the shape fits `dof` joints.
    pub fn check_shape(&self, dof: usize) -> Result<(), ShapeError> {
        match self {
            JointMatrix::Scaled(_) => Ok(()),
            JointMatrix::Diagonal(d) if d.len() != dof => Err(ShapeError::Diagonal { dof, got: d.len() }),
            JointMatrix::Rows(r) if r.len() != dof || r.iter().any(|row| row.len() != dof) => {
                Err(ShapeError::Rows { dof, rows: r.len() })
            }
            _ => Ok(()),
        }
    }

    /// The 2×2 matrix `[[a, b], [c, d]]`.
    pub fn rows2(m: [[f64; 2]; 2]) -> Self {
        JointMatrix::Rows(m.iter().map(|r| r.to_vec()).collect())
    }
}

impl Serialize for JointMatrix {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            JointMatrix::Scaled(a) => s.serialize_f64(*a),
            JointMatrix::Diagonal(d) => d.serialize(s),
            JointMatrix::Rows(r) => serialize_rows(r, s),
        }
    }
}

impl<'de> Deserialize<'de> for JointMatrix {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = JointMatrix;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number (times I), an array (the diagonal) or an array of rows")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Self::Value, E> {
                Ok(JointMatrix::Scaled(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Self::Value, E> {
                Ok(JointMatrix::Scaled(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Self::Value, E> {
                Ok(JointMatrix::Scaled(v as f64))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> Result<Self::Value, A::Error> {
                Ok(match read_cells(seq)? {
                    Cells::Numbers(d) => JointMatrix::Diagonal(d),
                    Cells::Rows(r) => JointMatrix::Rows(r),
                })
            }
        }
        d.deserialize_any(V)
    }
}

/// The feedback gain `K = [K1 K2]` of eq. 4.9 (`N × 2N`): `[k1, k2]` (meaning `[k1·I k2·I]`)
/// or `N` rows of `2N` numbers.
#[derive(Debug, Clone, PartialEq)]
pub enum GainMatrix {
    /// `[k1·I  k2·I]`.
    Scaled(f64, f64),
    /// Rows of `[K1 K2]`.
    Rows(Vec<Vec<f64>>),
}

impl GainMatrix {
    /// `(K1, K2)` for `N` joints (shape checked by validation).
    pub fn to_matrices<const N: usize>(&self) -> (SMatrix<f64, N, N>, SMatrix<f64, N, N>) {
        match self {
            GainMatrix::Scaled(a, b) => (SMatrix::from_diagonal_element(*a), SMatrix::from_diagonal_element(*b)),
            GainMatrix::Rows(r) => {
                let at = |i: usize, j: usize| r.get(i).and_then(|row| row.get(j)).copied().unwrap_or(f64::NAN);
                (SMatrix::from_fn(at), SMatrix::from_fn(|i, j| at(i, j + N)))
            }
        }
    }

    /// Every number written.
    pub fn written(&self) -> Vec<f64> {
        match self {
            GainMatrix::Scaled(a, b) => vec![*a, *b],
            GainMatrix::Rows(r) => r.iter().flatten().copied().collect(),
        }
    }

    /// Whether the shape fits `dof` joints.
    pub fn check_shape(&self, dof: usize) -> Result<(), ShapeError> {
        match self {
            GainMatrix::Rows(r) if r.len() != dof || r.iter().any(|row| row.len() != 2 * dof) => {
                Err(ShapeError::Gain { dof })
            }
            _ => Ok(()),
        }
    }
}

impl Serialize for GainMatrix {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            GainMatrix::Scaled(a, b) => [*a, *b].serialize(s),
            GainMatrix::Rows(r) => serialize_rows(r, s),
        }
    }
}

impl<'de> Deserialize<'de> for GainMatrix {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = GainMatrix;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("[k1, k2] (for [k1·I k2·I]) or the rows of [K1 K2]")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> Result<Self::Value, A::Error> {
                match read_cells(seq)? {
                    Cells::Numbers(v) if v.len() == 2 => Ok(GainMatrix::Scaled(v[0], v[1])),
                    Cells::Numbers(v) => Err(de::Error::custom(format!("[k1, k2] takes 2 numbers, got {}", v.len()))),
                    Cells::Rows(r) => Ok(GainMatrix::Rows(r)),
                }
            }
        }
        d.deserialize_any(V)
    }
}

/// Gravity: a magnitude `G` (m/s², acting along −z of the world for a URDF arm, and in the
/// plane of the two-link arms) or, for a URDF arm, a vector in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Gravity {
    /// `gravity = 9.81`.
    Magnitude(f64),
    /// `gravity = [0, 0, -9.81]` (URDF arms only).
    Vector([f64; 3]),
}

impl Gravity {
    /// The world-frame vector (a magnitude `G` is `(0, 0, −G)`).
    pub fn vector(&self) -> [f64; 3] {
        match self {
            Gravity::Magnitude(g) => [0.0, 0.0, -g],
            Gravity::Vector(v) => *v,
        }
    }

    /// The numbers written.
    pub fn written(&self) -> Vec<f64> {
        match self {
            Gravity::Magnitude(g) => vec![*g],
            Gravity::Vector(v) => v.to_vec(),
        }
    }
}

impl Serialize for Gravity {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Gravity::Magnitude(g) => s.serialize_f64(*g),
            Gravity::Vector(v) => v.serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for Gravity {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        match PerJoint::deserialize(d)? {
            PerJoint::Same(g) => Ok(Gravity::Magnitude(g)),
            PerJoint::Each(v) if v.len() == 3 => Ok(Gravity::Vector([v[0], v[1], v[2]])),
            PerJoint::Each(v) => {
                Err(de::Error::custom(format!("gravity is a number G or a vector [x, y, z], got {} numbers", v.len())))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Deserialize, Serialize, PartialEq)]
    struct T {
        m: JointMatrix,
        k: GainMatrix,
        p: PerJoint,
    }

    #[test]
    fn every_written_form_reads_and_round_trips() {
        for text in [
            "m = -4\nk = [-4, -5]\np = 1\n",
            "m = [1, 2, 3]\nk = [[1, 0, 2, 0], [0, 1, 0, 2]]\np = [1, 2]\n",
            "m = [[1, 2], [3, 4]]\nk = [-4.5, -5]\np = [0.5]\n",
        ] {
            let t: T = toml::from_str(text).unwrap();
            let back: T = toml::from_str(&toml::to_string(&t).unwrap()).unwrap();
            assert_eq!(t, back, "{text}");
        }
        let t: T = toml::from_str("m = [[1, 2], [3, 4]]\nk = [[1, 0, 2, 0], [0, 1, 0, 2]]\np = 3\n").unwrap();
        assert_eq!(t.m.to_matrix::<2>()[(1, 0)], 3.0);
        let (k1, k2) = t.k.to_matrices::<2>();
        assert_eq!((k1[(0, 0)], k2[(1, 1)], k2[(0, 1)]), (1.0, 2.0, 0.0));
        assert_eq!(t.p.to_vector::<3>(), SVector::<f64, 3>::repeat(3.0));
        assert_eq!(t.m.check_shape(3), Err(ShapeError::Rows { dof: 3, rows: 2 }));
        assert_eq!(t.k.check_shape(3), Err(ShapeError::Gain { dof: 3 }));
        assert_eq!(t.k.check_shape(2), Ok(()));
        assert_eq!(PerJoint::Each(vec![1.0; 6]).check_len(7), Err(ShapeError::Values { dof: 7, got: 6 }));
        assert_eq!(PerJoint::Same(1.0).check_len(7), Ok(()));
        assert!(toml::from_str::<T>("m = [1, [2]]\nk = [1, 2]\np = 1\n").is_err());
    }
}
