//! `plant-proc` and `controller-proc` started by hand: help, bad input, no stack.
//!
//! One file, compiled as the `cli` test of both crates (`[[test]] path` in their Cargo.toml),
//! each time against that crate's own binary. It stays a test of each crate on purpose: an
//! integration test is what makes `cargo test --workspace` build the crate's binary, which the
//! supervisor's stack tests then start.

use std::process::Command;

/// The binary of the crate this file is compiled in (`plant-proc` or `controller-proc`).
fn child() -> Command {
    Command::new(env!(concat!("CARGO_BIN_EXE_", env!("CARGO_PKG_NAME"))))
}

#[test]
fn help_and_bad_input() {
    let o = child().arg("--help").output().unwrap();
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stdout).contains("--name"));
    let o = child().args(["--name", "bad/name", "--scenario", "x.toml"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("invalid stack name"));
    let o = child().args(["--name", "ok", "--scenario", "/nonexistent.toml"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent.toml: cannot read"));
}

#[test]
fn without_a_supervisor_it_gives_up_with_a_message() {
    let scenario = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/default.toml");
    let name = format!("nostack-{}-{}", env!("CARGO_PKG_NAME"), std::process::id());
    let o = child().args(["--name", &name, "--start-timeout", "0.2", "--scenario"]).arg(&scenario).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains(&format!("no stack named `{name}` is running")));
}
