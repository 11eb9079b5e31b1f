//! Types shared by every tsm-rt process: scenarios, the two-link arm's dynamic terms, the
//! reference model, and the numerical kernels that reproduce the thesis code's arithmetic.
//!
//! Data flow of the stack: `plant-proc` (the arm) → state → `controller-proc` (the laws) →
//! torque → `plant-proc`, with the `supervisor` watching. The sample types that cross the
//! process boundary live here too, so that every process agrees on their layout.

#![warn(missing_docs)]

pub mod alloc_count;
pub mod arm;
pub mod child;
pub mod dof;
pub mod dynamics;
pub mod exit;
pub mod ipc;
pub mod law_id;
pub mod link;
pub mod numerics;
pub mod preloan;
pub mod reference;
pub mod rt;
pub mod scenario;
pub mod signals;
pub mod stack;
pub mod urdf_arm;
pub mod wire_layout;

pub use exit::Exit;
pub use law_id::LawId;
