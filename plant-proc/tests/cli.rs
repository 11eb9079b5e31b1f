//! `plant-proc` started by hand: help, bad input, no stack.

use std::process::Command;

fn plant() -> Command {
    Command::new(env!("CARGO_BIN_EXE_plant-proc"))
}

#[test]
fn help_and_bad_input() {
    let o = plant().arg("--help").output().unwrap();
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stdout).contains("--name"));
    let o = plant().args(["--name", "bad/name", "--scenario", "x.toml"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("invalid stack name"));
    let o = plant().args(["--name", "ok", "--scenario", "/nonexistent.toml"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent.toml: cannot read"));
}

#[test]
fn without_a_supervisor_it_gives_up_with_a_message() {
    let scenario = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/default.toml");
    let name = format!("nostack-plant-{}", std::process::id());
    let o = plant().args(["--name", &name, "--start-timeout", "0.2", "--scenario"]).arg(&scenario).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains(&format!("no stack named `{name}` is running")));
}
