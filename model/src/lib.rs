//! The model of a tsm-rt run, with no IPC in it: the scenario (its schema, loading and
//! validation), the arms' dynamics (the thesis's two-link arm and URDF chains), the reference
//! model, the numerical kernels that reproduce the thesis code's arithmetic, the emulated link
//! of `[link]`, the column layout of trace.csv ([`trace`]) and the typed outcome of a run
//! ([`outcome`]).

#![warn(missing_docs)]

pub mod arm;
pub mod dynamics;
pub mod link;
pub mod numerics;
pub mod outcome;
pub mod reference;
pub mod scenario;
pub mod trace;
pub mod urdf_arm;
