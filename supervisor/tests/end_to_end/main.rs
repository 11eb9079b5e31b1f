//! The supervisor's end-to-end tests: the built `supervisor`, `plant-proc` and `controller-proc`
//! binaries (and foreign controllers in Python) run as a user runs them.
//!
//! One test binary with a module per subject, so that `cargo test --release` links one
//! thin-LTO binary here instead of thirteen (the link, not the tests, was most of `.ci/run`).
//! Run one subject with `cargo test --release -p supervisor --test end_to_end faults::`.
//! Every test first takes `common::serial()` (runs alone) or `common::shared()` (runs beside
//! other shared tests), see `common`.

mod common;

mod bench;
mod cli_docs;
mod cli_model;
mod cli_simulate;
mod fault_semantics;
mod faults;
mod python_controller;
mod record;
mod record_python;
mod stack_lockstep;
mod stack_realtime;
mod stack_robots;
mod sweep;
mod two_hosts;
mod wire_doc;
mod wire_ports;
