//! What the iceoryx2 paths of the per-tick loops allocate once connected.
//!
//! Receiving allocates nothing. Sending allocates exactly once per sample inside iceoryx2 0.10
//! (`SampleMutUninit::new` boxes an `Rc` for the chunk's shared state; 48 bytes, freed when the
//! sample is sent). tsm-rt's own per-tick code allocates nothing; the stack reports its
//! steady-state allocations next to its iceoryx2 sends so that the two can be told apart.

use tsm_wire::ipc::{StateSample, TorqueSample};
use tsm_wire::stack::{create_node, StackServices};

use tsm_tests::count_allocations as count;

#[test]
fn iceoryx2_allocates_once_per_send_and_nothing_else_does() {
    let name = format!("alloc-probe-{}", std::process::id());
    let node = create_node(&name, "supervisor").unwrap();
    let services = StackServices::<2>::create(&node, &name).unwrap();
    let state_pub = services.state.publisher_builder().create().unwrap();
    let state_sub = services.state.subscriber_builder().create().unwrap();
    let torque_pub = services.torque.publisher_builder().create().unwrap();
    let torque_sub = services.torque.subscriber_builder().create().unwrap();
    // Warm up: connections are made lazily on the first send.
    for _ in 0..3 {
        state_pub.send_copy(StateSample::default()).unwrap();
        torque_pub.send_copy(TorqueSample::default()).unwrap();
        while state_sub.receive().unwrap().is_some() {}
        while torque_sub.receive().unwrap().is_some() {}
    }
    let sends = count(|| {
        for k in 0..100 {
            state_pub.send_copy(StateSample { tick: k, ..Default::default() }).unwrap();
        }
    });
    let loans = count(|| {
        for k in 0..100 {
            let s = torque_pub.loan_uninit().unwrap();
            s.write_payload(TorqueSample { tick: k, ..Default::default() }).send().unwrap();
        }
    });
    let receives = count(|| {
        let mut n = 0;
        while let Some(s) = state_sub.receive().unwrap() {
            n += s.tick;
        }
        while torque_sub.receive().unwrap().is_some() {}
        std::hint::black_box(n);
    });
    let empty_polls = count(|| {
        for _ in 0..100 {
            std::hint::black_box(state_sub.receive().unwrap().is_none());
        }
    });
    eprintln!("allocations: send_copy {sends}, loan+send {loans}, receive {receives}, empty polls {empty_polls}");
    assert_eq!(sends, 100, "send_copy: one allocation per sample inside iceoryx2 0.10");
    assert_eq!(loans, 100, "loan_uninit + send: one allocation per sample inside iceoryx2 0.10");
    assert_eq!(receives, 0, "receive allocates");
    assert_eq!(empty_polls, 0, "an empty receive allocates");
}
