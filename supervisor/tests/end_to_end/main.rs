//! The supervisor's end-to-end tests: the built `supervisor`, `plant-proc` and `controller-proc`
//! binaries (and foreign controllers in Python) run as a user runs them.
//!
//! One test binary with a module per subject, so that a release build links one thin-LTO
//! binary here instead of one per subject.
//!
//! Run one test (or one subject, `faults::`) with the test command's own flags and
//! `--test end_to_end NAME`:
//! `cargo test --workspace --release --locked --features link-proc/zenoh --test end_to_end faults::`.
//! Not with `-p supervisor`: cargo then resolves the features for that package alone, which
//! differ from the workspace's, and rebuilds the dependencies.
//!
//! Every test first takes `common::serial()` (runs alone) or `common::shared()` (runs beside
//! other shared tests), see `common`.

mod common;

mod bench;
mod cli_docs;
mod cli_model;
mod cli_simulate;
mod fault_semantics;
mod faults;
mod foxglove;
mod python_controller;
mod record;
mod record_python;
mod robustness;
mod stack_lockstep;
mod stack_realtime;
mod stack_robots;
mod sweep;
mod top;
mod two_hosts;
mod wire_doc;
mod wire_ports;
