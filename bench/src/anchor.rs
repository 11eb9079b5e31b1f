//! Floor 4, the anchor: iceoryx2's own publish-subscribe benchmark loop
//! (`benchmarks/publish-subscribe/src/main.rs` of the iceoryx2 repository), ported onto the
//! 0.10 crate so that it runs in the same bench as the other floors. As upstream:
//! * two threads of this process (upstream's default), pinned to the plant's and the
//!   controller's cores, with the stack's SCHED_FIFO setting;
//! * two services, `subscriber_max_buffer_size(1)`, safe overflow, history 0;
//! * the ping side sends, loans its next sample at once, then busy-polls for the pong; the
//!   pong side loans, busy-polls for the ping, then sends; no PAUSE, no clock read in the loop;
//! * time is taken once per batch: [`BATCH`] round trips between two clock reads.
//!
//! Differences, kept small on purpose: the payloads are the stack's `StateSample<N>` and
//! `TorqueSample<N>` (upstream sends `[u8]` slices of a chosen size), written in place with
//! their default value (upstream leaves them uninitialised), and the ping side checks one
//! flag of the last pong to know when to stop (upstream runs a fixed count).
//!
//! Reported as kind `anchor`: `roundtrip_ns` are the percentiles of the batch means (one
//! value per [`BATCH`] round trips), so they are comparable to the transport floor's p50 but
//! say nothing of single round trips' tails.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Barrier;

use tsm_runtime::rt::{now_ns, setup_realtime, WaitKind};
use tsm_runtime::stats::{new_histogram, Percentiles};
use tsm_wire::ipc::{StateSample, TorqueSample, STATE_LAST};
use tsm_wire::stack::create_node;

use crate::pingpong::{
    ipc, on_plant_thread, service_name, unique_name, FloorConfig, FloorError, PortsError, ServiceError,
    ROUND_TRIP_TIMEOUT_NS,
};
use crate::report::{Case, CaseKind, RtFacts};
use crate::timing::Amount;

/// Round trips per clock pair.
pub const BATCH: u64 = 1000;
/// Batches run before measuring.
const WARMUP_BATCHES: u64 = 20;

/// Floor 4: iceoryx2's benchmark loop with the arm's samples (`cfg.dof` joints).
pub fn anchor(cfg: &FloorConfig, amount: Amount) -> Case {
    tsm_core::with_dof!(cfg.dof, N => anchor_n::<N>(cfg, amount), else Case::failed(
        CaseKind::Anchor,
        WaitKind::Spin,
        &PortsError::Dof { dof: cfg.dof },
    ))
}

/// A service with upstream's settings: one publisher and subscriber, buffer 1, safe overflow,
/// no history.
fn upstream_service<T: core::fmt::Debug + iceoryx2::prelude::ZeroCopySend + 'static>(
    node: &iceoryx2::node::Node<tsm_wire::stack::Ipc>,
    name: &str,
) -> Result<tsm_wire::stack::PubSub<T>, PortsError> {
    let service = node
        .service_builder(&service_name(name)?)
        .publish_subscribe::<T>()
        .max_publishers(1)
        .max_subscribers(1)
        .history_size(0)
        .subscriber_max_buffer_size(1)
        .enable_safe_overflow(true)
        .create()
        .map_err(|e| ServiceError::Create { name: name.to_string(), detail: format!("{e:?}") })?;
    Ok(service)
}

fn anchor_n<const N: usize>(cfg: &FloorConfig, amount: Amount) -> Case {
    let channel = unique_name();
    let mut case = Case::new(CaseKind::Anchor, None, WaitKind::Spin);
    case.sample_bytes = Some([size_of::<StateSample<N>>(), size_of::<TorqueSample<N>>()]);
    let run = || -> Result<(Percentiles, u64, RtFacts, RtFacts), FloorError> {
        let node = create_node(&channel, "anchor").map_err(PortsError::from)?;
        let a2b = upstream_service::<StateSample<N>>(&node, &format!("tsm-rt/{channel}/a2b"))?;
        let b2a = upstream_service::<TorqueSample<N>>(&node, &format!("tsm-rt/{channel}/b2a"))?;
        // Each thread makes its own ports (iceoryx2's ipc ports stay on their thread); both
        // sides' ports exist before either sends (upstream's start-up barrier).
        let gone = AtomicBool::new(false);
        let ready = Barrier::new(2);
        std::thread::scope(|s| {
            let pong = s.spawn(|| -> Result<RtFacts, FloorError> {
                let setup = setup_realtime(cfg.controller_core, cfg.fifo_priority, false);
                let facts = RtFacts::from(setup);
                let ports = b2a
                    .publisher_builder()
                    .create()
                    .map_err(ipc("b2a publisher"))
                    .and_then(|p| Ok((p, a2b.subscriber_builder().create().map_err(ipc("a2b subscriber"))?)));
                ready.wait();
                let (pong_pub, pong_sub) = ports?;
                loop {
                    let next = pong_pub.loan_uninit().map_err(ipc("loan pong"))?;
                    let ping = loop {
                        if let Some(s) = pong_sub.receive().map_err(ipc("receive ping"))? {
                            break s;
                        }
                        if gone.load(Ordering::Relaxed) {
                            return Ok(facts);
                        }
                    };
                    let last = ping.flags & STATE_LAST != 0;
                    drop(ping);
                    next.write_payload(TorqueSample::<N>::default()).send().map_err(ipc("send pong"))?;
                    if last {
                        return Ok(facts);
                    }
                }
            });
            let measured = on_plant_thread(cfg, || -> Result<(Percentiles, u64), FloorError> {
                let ports = a2b
                    .publisher_builder()
                    .create()
                    .map_err(ipc("a2b publisher"))
                    .and_then(|p| Ok((p, b2a.subscriber_builder().create().map_err(ipc("b2a subscriber"))?)));
                ready.wait();
                let (ping_pub, ping_sub) = ports?;
                let mut h = new_histogram();
                let mut next = Some(ping_pub.loan_uninit().map_err(ipc("loan ping"))?);
                let deadline_of = |start: u64| start + ROUND_TRIP_TIMEOUT_NS;
                let mut batch = |last: bool| -> Result<u64, FloorError> {
                    let t0 = now_ns();
                    for i in 0..BATCH {
                        let flags = if last && i + 1 == BATCH { STATE_LAST } else { 0 };
                        let sample = next.take().expect("a ping is loaned ahead");
                        sample
                            .write_payload(StateSample::<N> { flags, ..StateSample::default() })
                            .send()
                            .map_err(ipc("send ping"))?;
                        next = Some(ping_pub.loan_uninit().map_err(ipc("loan ping"))?);
                        let mut polls = 0u64;
                        while ping_sub.receive().map_err(ipc("receive pong"))?.is_none() {
                            polls += 1;
                            // The clock only every 2^20 empty polls: off the measured path.
                            if polls & 0xF_FFFF == 0 && now_ns() > deadline_of(t0) {
                                return Err(FloorError::PongStopped);
                            }
                        }
                    }
                    Ok((now_ns() - t0) / BATCH)
                };
                for _ in 0..WARMUP_BATCHES {
                    batch(false)?;
                }
                let (mut batches, start) = (0u64, now_ns());
                let more = |n: u64, now: u64| match amount {
                    Amount::Ticks(t) => n * BATCH < t,
                    Amount::Duration(d) => now < start + (d * 1e9) as u64,
                };
                while more(batches + 1, now_ns()) {
                    h.saturating_record(batch(false)?);
                    batches += 1;
                }
                h.saturating_record(batch(true)?);
                batches += 1;
                Ok((Percentiles::of(&h), batches * BATCH))
            });
            if !matches!(measured, Ok((Ok(_), _))) {
                gone.store(true, Ordering::Relaxed);
            }
            let pong_facts = pong.join().map_err(|_| FloorError::PongPanicked)?;
            let ((p, n), ping_facts) = match measured {
                Ok((Ok(v), f)) => (v, f),
                Ok((Err(e), _)) | Err(e) => return Err(e),
            };
            Ok((p, n, ping_facts, pong_facts?))
        })
    };
    match run() {
        Ok((p, n, ping, pong)) => {
            case.roundtrip_ns = Some(p);
            case.ticks = n;
            case.rt = Some(serde_json::json!({ "ping": ping, "pong": pong }));
            case.note = Some(format!(
                "iceoryx2's publish-subscribe benchmark loop, two threads; roundtrip_ns = percentiles of the means of batches of {BATCH} round trips"
            ));
        }
        Err(e) => case.error = Some(e.to_string()),
    }
    case
}
