//! `link-proc` and `zenoh-pingpong` refuse bad input with exit 2 and a message that says what
//! to fix (before any session is opened, but for a plant's side with no stack to bridge). (This test binary also makes `cargo test
//! --features link-proc/zenoh` build the two binaries, which the supervisor's two-host tests
//! start.)

use std::process::{Command, Output};

fn link_proc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_link-proc")).args(args).output().unwrap()
}

fn pingpong(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_zenoh-pingpong")).args(args).output().unwrap()
}

fn refused(o: &Output, needle: &str) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "expected exit 2, got {:?}; stderr:\n{err}", o.status);
    assert!(err.contains(needle), "stderr lacks `{needle}`:\n{err}");
}

#[test]
fn a_link_without_a_side_is_a_usage_error() {
    refused(&link_proc(&["--name", "a"]), "--listen");
}

#[test]
fn a_bad_stack_name_is_refused() {
    refused(&link_proc(&["--name", "no spaces", "--listen", "tcp/127.0.0.1:7447"]), "link-proc: error:");
}

#[test]
fn an_endpoint_of_another_protocol_is_refused() {
    let expected = "expected tcp/HOST:PORT or udp/HOST:PORT";
    refused(&link_proc(&["--name", "a", "--listen", "ws/127.0.0.1:7447"]), expected);
    refused(&link_proc(&["--name", "a", "--peer", "127.0.0.1:7447"]), expected);
    refused(&link_proc(&["--name", "a", "--peer", "udp/127.0.0.1"]), expected);
}

#[test]
fn tls_without_its_certificates_is_refused() {
    refused(&link_proc(&["--name", "a", "--listen", "tls/127.0.0.1:7447"]), "no --tls DIR");
    refused(&link_proc(&["--name", "a", "--listen", "quic/127.0.0.1:7447"]), "no --tls DIR");
    let dir = std::env::temp_dir().join(format!("link-proc-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let d = dir.to_str().unwrap();
    refused(&link_proc(&["--name", "a", "--listen", "tcp/127.0.0.1:7447", "--tls", d]), "missing ca.pem");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_plant_side_without_the_stacks_services_is_refused() {
    // No supervisor made `tsm-rt/<name>/*` here: the plant's side has nothing to bridge.
    let name = format!("link-cli-absent-{}", std::process::id());
    refused(&link_proc(&["--name", &name, "--plant", "--listen", "tcp/127.0.0.1:0"]), "does not exist on this host");
}

#[test]
fn the_paced_pair_refuses_a_bad_endpoint_or_rate() {
    refused(&pingpong(&["pong", "--listen", "ws/127.0.0.1:7447"]), "expected tcp/HOST:PORT or udp/HOST:PORT");
    refused(&pingpong(&["pong", "--listen", "quic/127.0.0.1:7447"]), "no --tls DIR");
    refused(&pingpong(&["ping", "--peer", "tcp/127.0.0.1:7447", "--rate", "0"]), "--rate must be > 0");
}

#[test]
fn a_bad_users_file_is_refused_with_its_line() {
    let dir = std::env::temp_dir().join(format!("link-proc-cli-users-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("users");
    std::fs::write(&f, "plant:p1\ncontroller\n").unwrap();
    let fs = f.to_str().unwrap();
    refused(&link_proc(&["--name", "a", "--listen", "tcp/127.0.0.1:7447", "--users", fs]), "users:2: no ':'");
    refused(&pingpong(&["pong", "--listen", "tcp/127.0.0.1:7447", "--users", fs]), "users:2: no ':'");
    let absent = dir.join("absent");
    refused(
        &link_proc(&["--name", "a", "--peer", "tcp/127.0.0.1:7447", "--users", absent.to_str().unwrap()]),
        "--users",
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
