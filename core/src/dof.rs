//! The joint count `N` as a type parameter: the one place where the run-time DOF of an arm
//! (read from its scenario or URDF at start-up) is dispatched to a const-generic code path.
//!
//! Everything per tick (plant, reference, laws, wire samples, trace rows) is generic over
//! `const N: usize` with nalgebra static types, so that it allocates nothing for any `N`.
//! [`with_dof!`](crate::with_dof) turns the run-time DOF into that `N` once.

/// The largest joint count tsm-rt is built for (the Panda has 7).
pub const MAX_DOF: usize = 7;

/// Runs `$body` with `const $n: usize` set to the run-time `$dof` (1..=[`MAX_DOF`]), or
/// evaluates `$otherwise` for any other value.
///
/// ```
/// fn zeros<const N: usize>() -> usize { nalgebra::SVector::<f64, N>::zeros().len() }
/// let dof = 6;
/// let n = tsm_core::with_dof!(dof, N => zeros::<N>(), else 0);
/// assert_eq!(n, 6);
/// assert_eq!(tsm_core::with_dof!(9usize, N => zeros::<N>(), else 0), 0);
/// ```
#[macro_export]
macro_rules! with_dof {
    ($dof:expr, $n:ident => $body:expr, else $otherwise:expr) => {
        match $dof {
            1 => {
                const $n: usize = 1;
                $body
            }
            2 => {
                const $n: usize = 2;
                $body
            }
            3 => {
                const $n: usize = 3;
                $body
            }
            4 => {
                const $n: usize = 4;
                $body
            }
            5 => {
                const $n: usize = 5;
                $body
            }
            6 => {
                const $n: usize = 6;
                $body
            }
            7 => {
                const $n: usize = 7;
                $body
            }
            _ => $otherwise,
        }
    };
}
