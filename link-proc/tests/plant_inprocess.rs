//! The plant host's link inside a process (`InProcessLink`, `LinkSide::Plant`) on one machine:
//! the supervisor's services and `link-wake` event made here as the supervisor makes them, a
//! plain Zenoh subscriber in the controller host's place. Outside the loop the link's sender
//! thread carries `controller-cmd` when `link-wake` is notified; while the loop has the
//! services it carries nothing (the loop's own `send_waiting` does); given back, it carries
//! again.
#![cfg(feature = "zenoh")]

use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use link_proc::config::LinkOptions;
use link_proc::inprocess::{InProcessLink, LinkSide};
use link_proc::services::key_expr;
use tsm_wire::ipc::{ControllerCommand, LawCode};
use tsm_wire::stack::{create_node, heartbeat_service, link_wake_event_notifier, StackServices};
use zenoh::Wait as _;

/// The request id of a `ControllerCommand`'s bytes (offset 16, docs/WIRE.md).
fn id_of(bytes: &[u8]) -> u64 {
    assert_eq!(bytes.len(), std::mem::size_of::<ControllerCommand>());
    u64::from_ne_bytes(bytes[16..24].try_into().unwrap())
}

#[test]
fn the_sender_thread_carries_controller_commands_only_while_the_loop_does_not_run() {
    let stack = format!("plant-inproc-{}", std::process::id());
    let port = 20_000 + std::process::id() % 20_000;
    let node = create_node(&stack, "supervisor").unwrap();
    let services = StackServices::<2>::create(&node, &stack).unwrap();
    let _heartbeat = heartbeat_service(&node, &stack, true).unwrap();
    let (_wake_service, wake) = link_wake_event_notifier(&node, &stack).unwrap();
    let commands = services.controller_cmd.publisher_builder().create().unwrap();
    let send = |id: u64| {
        commands.send_copy(ControllerCommand { law: LawCode::CH4, reserved: 0, at_tick: 7, id }).unwrap();
        wake.notify().unwrap();
    };
    let options = LinkOptions { listen: vec![format!("tcp/127.0.0.1:{port}")], peer: vec![], tls: None, users: None };
    let stop = AtomicBool::new(false);
    let link =
        InProcessLink::open(&stack, LinkSide::Plant, &options, Duration::from_secs(5), &stop).unwrap().expect("opened");

    // The controller's host: a plain Zenoh peer subscribed to the commands.
    let peer = LinkOptions { listen: vec![], peer: vec![format!("tcp/127.0.0.1:{port}")], tls: None, users: None };
    let session = zenoh::open(peer.zenoh().unwrap().0).wait().unwrap();
    let sub = session.declare_subscriber(key_expr(&stack, "controller-cmd")).wait().unwrap();
    let next = |within: Duration| sub.recv_timeout(within).unwrap().map(|s| id_of(&s.payload().to_bytes()));

    // Before the loop: a command and a notify cross by the sender thread (repeated until the
    // peer's subscription has reached the plant's side; each one is drained, none is left).
    let t = Instant::now();
    let mut id = 0;
    let first = loop {
        assert!(t.elapsed() < Duration::from_secs(20), "no command crossed before the loop");
        id += 1;
        send(id);
        if let Some(got) = next(Duration::from_millis(200)) {
            break got;
        }
    };
    assert!(first <= id);
    while next(Duration::from_millis(300)).is_some() {}

    // The loop has the services: a notify wakes the thread, which leaves the command.
    link.loop_begins();
    send(100);
    assert_eq!(next(Duration::from_millis(500)), None, "the sender thread drained while the loop had the services");
    // The loop's own send carries it.
    assert_eq!(link.send_waiting(), 0);
    assert_eq!(next(Duration::from_secs(5)), Some(100));

    // A command published while the loop runs, not sent by it: the thread takes it once the
    // loop gives the services back (`loop_ends` wakes it).
    commands.send_copy(ControllerCommand { law: LawCode::CH3, reserved: 0, at_tick: 9, id: 150 }).unwrap();
    link.loop_ends();
    assert_eq!(next(Duration::from_secs(5)), Some(150));
    // After the loop: the supervisor's commands cross again by the thread.
    send(200);
    assert_eq!(next(Duration::from_secs(5)), Some(200));
    assert!(link.carried("controller-cmd") >= 3);
    drop(link);
    let _ = session.close().wait();
}
