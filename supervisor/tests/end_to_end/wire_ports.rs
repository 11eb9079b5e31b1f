//! A port that cannot be made is a set-up error (exit 2, the port and service named),
//! not a fault of the run.

use crate::common;
use common::*;

use std::path::PathBuf;

#[test]
fn a_port_that_cannot_be_made_exits_2() {
    let _g = common::shared();
    let name = stack_name("ports");
    let node = tsm_wire::stack::create_node(&name, "supervisor").unwrap();
    let services = tsm_wire::stack::StackServices::<2>::create(&node, &name).unwrap();
    // The torque service takes two publishers: take both, so controller-proc's cannot be made.
    let _a = services.torque.publisher_builder().create().unwrap();
    let _b = services.torque.publisher_builder().create().unwrap();
    let controller = PathBuf::from(env!("CARGO_BIN_EXE_supervisor")).with_file_name("controller-proc");
    let o = std::process::Command::new(controller)
        .args(["--name", &name, "--start-timeout", "2", "--scenario"])
        .arg(root().join("scenarios/default.toml"))
        .output()
        .unwrap();
    refused_with(
        &o,
        &format!(
            "controller-proc: error: cannot create the publisher of `tsm-rt/{name}/torque`: ExceedsMaxSupportedPublishers"
        ),
    );
}
