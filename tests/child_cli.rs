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

/// controller-proc's link in-process (`--link-peer`): it needs `--remote`, its authentication
/// needs an endpoint, and with no plant's host to answer (or in a build without the link) it
/// gives up with exit 2 and says why.
#[test]
fn the_link_in_controller_proc_refuses_bad_usage_with_exit_2() {
    if env!("CARGO_PKG_NAME") != "controller-proc" {
        return;
    }
    let scenario = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/default.toml");
    let name = format!("nolink-{}", std::process::id());
    let run = |extra: &[&str]| {
        let o =
            child().args(["--name", &name, "--start-timeout", "0.5", "--scenario"]).arg(&scenario).args(extra).output();
        let o = o.unwrap();
        (o.status.code(), String::from_utf8_lossy(&o.stderr).to_string())
    };
    let (code, err) = run(&["--link-peer", "tcp/127.0.0.1:9"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--remote"), "{err}");
    let (code, err) = run(&["--remote", "--link-peer", "tcp/127.0.0.1:9", "--link-wake"]);
    assert_eq!(code, Some(2), "{err}");
    let (code, err) = run(&["--remote", "--link-users", "/nonexistent"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--link-tls and --link-users need --link-peer or --link-listen"), "{err}");
    let t = std::time::Instant::now();
    let (code, err) = run(&["--remote", "--link-peer", "tcp/127.0.0.1:9"]);
    assert_eq!(code, Some(2), "{err}");
    // With the link built the plant's host is silent; without, the build says so.
    assert!(
        err.contains("the plant's host did not describe its services")
            || err.contains("built without the link; cargo build --features link-proc/zenoh"),
        "{err}"
    );
    assert!(t.elapsed() < std::time::Duration::from_secs(10), "gave up after {:?}", t.elapsed());
    let (code, err) = run(&["--remote", "--link-peer", "ws/127.0.0.1:9"]);
    assert_eq!(code, Some(2), "{err}");
}

/// plant-proc's link in-process (`--link-listen`/`--link-peer`): it excludes `--link-wake`
/// and a second side, its authentication needs an endpoint, a bad endpoint is refused, and
/// with no supervisor's services (or in a build without the link) it gives up with exit 2 and
/// says why.
#[test]
fn the_link_in_plant_proc_refuses_bad_usage_with_exit_2() {
    if env!("CARGO_PKG_NAME") != "plant-proc" {
        return;
    }
    let scenario = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/default.toml");
    let name = format!("nolink-plant-{}", std::process::id());
    let run = |extra: &[&str]| {
        let o =
            child().args(["--name", &name, "--start-timeout", "0.5", "--scenario"]).arg(&scenario).args(extra).output();
        let o = o.unwrap();
        (o.status.code(), String::from_utf8_lossy(&o.stderr).to_string())
    };
    let (code, err) = run(&["--link-listen", "tcp/127.0.0.1:9", "--link-wake"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--link-wake"), "{err}");
    let (code, err) = run(&["--link-listen", "tcp/127.0.0.1:9", "--link-peer", "tcp/127.0.0.1:10"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--link-peer"), "{err}");
    let (code, err) = run(&["--link-tls", "/nonexistent"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--link-tls and --link-users need --link-listen or --link-peer"), "{err}");
    let t = std::time::Instant::now();
    let (code, err) = run(&["--link-listen", "tcp/127.0.0.1:9"]);
    assert_eq!(code, Some(2), "{err}");
    // The supervisor's services are waited for before the link is opened.
    assert!(err.contains(&format!("no stack named `{name}` is running")), "{err}");
    assert!(t.elapsed() < std::time::Duration::from_secs(10), "gave up after {:?}", t.elapsed());
    let (code, err) = run(&["--link-listen", "ws/127.0.0.1:9"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("endpoint `ws/127.0.0.1:9`: expected tcp/HOST:PORT"), "{err}");
    let (code, err) = run(&["--link-peer", "tcp/127.0.0.1:9", "--link-tls", "/nonexistent"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--tls /nonexistent: missing ca.pem"), "{err}");
}
