//! The controller side of tsm-rt: the two adaptive terminal-sliding-mode tracking laws of
//! Ritter (1995) and the [`Controller`] that runs them.
//!
//! * [`ch3::Ch3Law`]: Chapter 3, model-free, adaptive bounds `k̂1..k̂7` (Theorem 3.1), with
//!   the boundary layer of §3.3.
//! * [`ch4::Ch4Law`]: Chapter 4, nominal model plus adaptive compensator, bounds `b̂0..b̂2`
//!   (Theorem 4.1), with the boundary layer of §4.3.
//!
//! Each law is a value that holds its estimates; `step` allocates nothing. Where the thesis
//! text and its code differ, [`LawVariant`](tsm_model::scenario::LawVariant) selects,
//! switch by switch, what the code computes (`appendix`) or what the proofs need (`derived`).
//!
//! ```
//! use controller_proc::Controller;
//! use nalgebra::Vector2;
//! use tsm_model::reference::thesis_closed_form;
//! use tsm_model::scenario::Scenario;
//!
//! let scenario = Scenario::default(); // the thesis case, Chapter 3 law
//! let r = thesis_closed_form(scenario.dt, 1);
//! let mut controller = Controller::<2>::from_scenario(&scenario);
//! let out = controller.step(1, &Vector2::new(0.2002, 2.0001), &Vector2::new(0.02, 0.01), &r);
//! assert!(out.u.iter().all(|u| u.is_finite()));
//! ```

#![warn(missing_docs)]

pub mod ch3;
pub mod ch4;
pub mod controller;
pub mod law;
pub mod link_queues;
pub mod node;
pub mod process;
pub mod resume;
pub mod run_loop;
pub mod sliding;

pub use controller::{ControlOutput, Controller, ControllerError, Estimates, NominalArm, NominalError};
pub use node::{Answer, ControllerNode};
pub use resume::ResumeState;
