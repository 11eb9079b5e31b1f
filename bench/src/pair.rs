//! The miss floor, **the paced pair**: two processes with the stack's pinning, scheduling,
//! wait strategy, rate and deadline, and nothing else.
//!
//! The measuring side (a thread of the bench, pinned and scheduled like `plant-proc`) waits
//! for the absolute schedule `t0 + k·h` as the plant does, sends the scenario arm's
//! `StateSample<N>` and polls for the `TorqueSample<N>` answering it until the stack's deadline
//! `t0 + k·h + deadline`; a torque that has not arrived by then is a miss. The peer (a
//! `bench-peer --kind pair` process, pinned like `controller-proc`) answers every state at
//! once and, with `hybrid` and `sleep`, naps until shortly before the next tick as
//! `controller-proc` does. No law, no plant step, no records, no supervisor: what is left is
//! what this machine does to two processes on this schedule.
//!
//! The hot loop allocates nothing (histograms and the stall list are made before it), takes
//! no lock of ours and logs nothing.

use std::time::Duration;

use hdrhistogram::Histogram;
use tsm_runtime::rt::{now_ns, WaitKind, WaitStrategy};
use tsm_runtime::stats::new_histogram;
use tsm_wire::ipc::{StateSample, TorqueSample, STATE_LAST};

use crate::pingpong::{
    answer, answering_ports, ipc, measuring_ports, on_plant_thread, send_stop, send_unpaced, unique_name, AnswerError,
    FloorConfig, FloorError, IdleWatch, Peer, PeerArgs, PeerKind, Ports, PortsError, HANDSHAKE_TIMEOUT_NS,
    WARMUP_ROUND_TRIPS,
};
use crate::stalls::{StallEvent, StallWatch};
use crate::timing::period_ns;

/// What one block of the pair measured.
pub struct PairBlock {
    /// State sent → torque received, ns, for every tick answered in time.
    pub roundtrip: Histogram<u64>,
    /// Wake-up − due time, ns, every tick.
    pub lateness: Histogram<u64>,
    /// Ticks run.
    pub ticks: u64,
    /// Ticks whose torque had not arrived by the deadline.
    pub misses: u64,
    /// Stalls found.
    pub stalls: Vec<StallEvent>,
    /// Stalls not kept.
    pub stalls_dropped: u64,
    /// Scheduler facts of both sides: `{"ping": .., "pong": ..}`.
    pub rt: serde_json::Value,
    /// Bytes of the state and torque samples.
    pub sample_bytes: [usize; 2],
}

/// One block of the pair: where it runs and for how long.
#[derive(Debug, Clone, Copy)]
pub struct BlockAt {
    /// Tick rate, Hz.
    pub rate_hz: u32,
    /// Wait strategy of both sides.
    pub wait: WaitKind,
    /// Ticks to run.
    pub ticks: u64,
    /// A torque not received this long after its tick was due is a miss, ns.
    pub deadline_ns: u64,
    /// The block's place among the blocks of its rate and wait.
    pub index: u32,
}

/// Runs one block of the pair.
pub fn block(cfg: &FloorConfig, at: BlockAt) -> Result<PairBlock, FloorError> {
    tsm_core::with_dof!(cfg.dof, N => block_n::<N>(cfg, at), else Err(PortsError::Dof { dof: cfg.dof }.into()))
}

/// The measuring loop's result before the peer is collected.
struct Measured {
    roundtrip: Histogram<u64>,
    lateness: Histogram<u64>,
    misses: u64,
    stalls: (Vec<StallEvent>, u64),
}

fn block_n<const N: usize>(cfg: &FloorConfig, at: BlockAt) -> Result<PairBlock, FloorError> {
    let BlockAt { rate_hz, wait, ticks, deadline_ns, index } = at;
    let channel = unique_name();
    let period = period_ns(rate_hz);
    let strategy = cfg.strategy(wait).for_period(period);
    // Started from this (unpinned) thread: a child inherits the affinity of its parent thread.
    let mut peer = Peer::spawn_paced(cfg, PeerKind::Pair, &channel, wait, Some(period))?;
    let result = on_plant_thread(cfg, || -> Result<Measured, FloorError> {
        // As the plant: the next state sample loaned ahead.
        let mut ports = measuring_ports::<N>(&channel)?;
        let Ports { publisher, subscriber, .. } = &mut ports;
        let peer = &mut peer;

        // Handshake, then warm-up round trips unpaced (`t_ideal_ns = 0`: the peer does not
        // nap after them), so that the first tick does not map segments.
        let mut seq = 0u64;
        let start = now_ns();
        let mut warm = 0u64;
        while warm < WARMUP_ROUND_TRIPS {
            seq += 1;
            send_unpaced(publisher, seq)?;
            let sent = now_ns();
            let answered = loop {
                match subscriber.receive().map_err(ipc("receive torque"))? {
                    Some(s) if s.state_seq == seq => break true,
                    Some(_) => {}
                    None if now_ns() - sent > 1_000_000 => break false,
                    None => std::hint::spin_loop(),
                }
            };
            if answered {
                warm += 1;
                continue;
            }
            if let Some(e) = peer.exited() {
                return Err(e.into());
            }
            if now_ns() - start > HANDSHAKE_TIMEOUT_NS {
                return Err(FloorError::NoAnswer { who: "the pair's peer" });
            }
            std::thread::sleep(Duration::from_millis(1));
        }

        let mut roundtrip = new_histogram();
        let mut lateness = new_histogram();
        let mut stalls = StallWatch::new(period, index);
        let mut misses = 0u64;
        // Start 2 ms ahead, so that the first wait is a real one (as the timer floor does).
        let t0 = now_ns() + 2_000_000;
        for k in 0..ticks {
            let due = t0 + k * period;
            let woke = strategy.wait_until(due);
            let late = woke.saturating_sub(due);
            lateness.saturating_record(late);
            stalls.observe(k, late);
            seq += 1;
            let t_sent = now_ns();
            publisher
                .send(StateSample { tick: k, seq, t_ideal_ns: due, t_sent_ns: t_sent, ..StateSample::<N>::default() })
                .map_err(ipc("send state"))?;
            let deadline = due + deadline_ns;
            let mut answered = None;
            loop {
                match subscriber.receive() {
                    Ok(Some(s)) => {
                        if s.state_seq == seq {
                            answered = Some(now_ns());
                            break;
                        }
                    }
                    Ok(None) => {
                        if now_ns() >= deadline {
                            break;
                        }
                        strategy.between_polls();
                    }
                    Err(e) => return Err(ipc("receive torque")(e).into()),
                }
            }
            match answered {
                Some(t) => {
                    roundtrip.saturating_record(t - t_sent);
                }
                None => misses += 1,
            }
            publisher.reload();
        }
        send_stop(publisher)?;
        if let Some(e) = peer.exited() {
            return Err(FloorError::PeerDied(e));
        }
        Ok(Measured { roundtrip, lateness, misses, stalls: stalls.finish() })
    });
    let (measured, ping) = match result {
        Ok((Ok(m), facts)) => (m, facts),
        Ok((Err(e), _)) | Err(e) => return Err(e),
    };
    let pong = peer.finish()?;
    Ok(PairBlock {
        roundtrip: measured.roundtrip,
        lateness: measured.lateness,
        ticks,
        misses: measured.misses,
        stalls: measured.stalls.0,
        stalls_dropped: measured.stalls.1,
        rt: serde_json::json!({ "ping": ping, "pong": pong }),
        sample_bytes: [size_of::<StateSample<N>>(), size_of::<TorqueSample<N>>()],
    })
}

/// The pair's peer: answers the newest state at once; with `hybrid` and `sleep` then naps
/// until `spin margin` before the next tick is due, as `controller-proc` does.
pub(crate) fn peer(args: &PeerArgs, strategy: WaitStrategy) -> Result<(), AnswerError> {
    tsm_core::with_dof!(args.dof, N => peer_n::<N>(args, strategy),
        else Err(PortsError::Dof { dof: args.dof }.into()))
}

fn peer_n<const N: usize>(args: &PeerArgs, strategy: WaitStrategy) -> Result<(), AnswerError> {
    // As controller-proc: the next torque sample loaned ahead, two clock reads per answer.
    let mut ports = answering_ports::<N>(&args.channel)?;
    let Ports { publisher, subscriber, .. } = &mut ports;
    let period = args.period_ns.unwrap_or(0);
    let strategy = strategy.for_period(period);
    let naps = strategy.kind != WaitKind::Spin && period > 0;
    let idle_limit_ns = (args.idle_timeout * 1e9) as u64;
    let mut idle = IdleWatch::new();
    let mut next_due: Option<u64> = None;
    loop {
        if let Some(t) = next_due.take() {
            if now_ns() < t {
                strategy.wait_until(t);
            }
        }
        let mut newest: Option<StateSample<N>> = None;
        loop {
            match subscriber.receive() {
                Ok(Some(sample)) => newest = Some(*sample),
                Ok(None) => break,
                Err(e) => return Err(ipc("receive state")(e).into()),
            }
        }
        let Some(state) = newest else {
            if idle.idle_too_long(idle_limit_ns) {
                return Err(AnswerError::Idle { what: "state", secs: args.idle_timeout });
            }
            strategy.between_polls();
            continue;
        };
        let t_received = now_ns();
        if state.flags & STATE_LAST != 0 {
            return Ok(());
        }
        idle.reset();
        answer(publisher, &state, t_received)?;
        if naps && state.t_ideal_ns != 0 {
            next_due = Some((state.t_ideal_ns + period).saturating_sub(strategy.spin_margin_ns));
        }
    }
}
