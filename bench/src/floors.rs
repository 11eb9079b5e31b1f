//! The three floors measured beside the stack:
//!
//! * **timer**: a bare loop waiting for the absolute tick schedule `t0 + k·h` with the stack's
//!   wait strategy, recording how late it woke (what cyclictest measures) and the misses it
//!   would have had under the stack's deadline;
//! * **transport**: a raw iceoryx2 ping-pong between this process and a `bench-peer` process,
//!   the scenario arm's `StateSample<N>` one way and `TorqueSample<N>` back (the samples the
//!   stack exchanges, so a 7-joint arm's floor carries 7-joint samples), with the stack's polling;
//! * **hardware**: a raw ping-pong over one cache line of a `MAP_SHARED` mapping of a file in
//!   /dev/shm (atomics only, no iceoryx2).
//!
//! The measuring side runs on its own thread, pinned like `plant-proc` (the bench's main
//! thread and the stack it spawns stay unpinned); the peer is pinned like `controller-proc`.
//! Both sides of the two ping-pongs are here: the measuring one ([`transport`], [`hardware`])
//! and the answering one (`transport_peer`, `hardware_peer`). The hot loops make no
//! allocation, take no lock of ours and log nothing.

use std::fs::{File, OpenOptions};
use std::os::fd::AsRawFd as _;
use std::os::unix::fs::OpenOptionsExt as _;
use std::path::{Path, PathBuf};
use std::ptr::NonNull;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use hdrhistogram::Histogram;
use tsm_runtime::rt::{now_ns, WaitKind, WaitStrategy};
use tsm_runtime::stats::{new_histogram, Percentiles};
use tsm_wire::ipc::{StateSample, TorqueSample, STATE_LAST};

use crate::pingpong::{
    answer, answering_ports, ipc, measuring_ports, on_plant_thread, send_stop, send_unpaced, unique_name, AnswerError,
    FloorConfig, FloorError, IdleWatch, Peer, PeerArgs, PeerError, PeerKind, Ports, PortsError, CHECK_MASK,
    HANDSHAKE_TIMEOUT_NS, ROUND_TRIP_TIMEOUT_NS, WARMUP_ROUND_TRIPS,
};
use crate::report::{Case, CaseKind, RtFacts};
use crate::stalls::StallWatch;
use crate::timing::{period_ns, ticks_at, Amount};

/// Floor 1: waits for `t0 + k·h` with `wait` for every tick; lateness = woke − target, a miss
/// when the lateness alone exceeds `deadline_ns`.
pub fn timer(cfg: &FloorConfig, rate_hz: u32, wait: WaitKind, amount: Amount, deadline_ns: u64) -> Case {
    let mut case = Case::new(CaseKind::Timer, Some(rate_hz), wait);
    case.deadline_ns = Some(deadline_ns);
    let n = ticks_at(amount, rate_hz);
    let period = period_ns(rate_hz);
    let strategy = cfg.strategy(wait).for_period(period);
    let result = on_plant_thread(cfg, || {
        let mut h = new_histogram();
        let mut misses = 0u64;
        let mut stalls = StallWatch::new(period, 0);
        // Start 2 ms ahead, so that the first wait is a real one.
        let t0 = now_ns() + 2_000_000;
        for k in 0..n {
            let target = t0 + k * period;
            let woke = strategy.wait_until(target);
            let late = woke.saturating_sub(target);
            h.saturating_record(late);
            stalls.observe(k, late);
            misses += u64::from(late > deadline_ns);
        }
        (Percentiles::of(&h), misses, stalls.finish())
    });
    match result {
        Ok(((p, misses, (stalls, dropped)), facts)) => {
            case.ticks = n;
            case.lateness_ns = Some(p);
            case.set_misses(misses);
            case.stalls = Some(stalls);
            case.stalls_dropped = dropped;
            case.rt = Some(serde_json::json!({ "timer": facts }));
        }
        Err(e) => case.error = Some(e.to_string()),
    }
    case
}

/// How long a ping-pong runs: a number of round trips or until a point in time.
#[derive(Clone, Copy)]
enum Budget {
    Count(u64),
    Until(u64),
}

impl Budget {
    fn start(amount: Amount) -> Self {
        match amount {
            Amount::Ticks(n) => Budget::Count(n),
            Amount::Duration(s) => Budget::Until(now_ns() + (s * 1e9) as u64),
        }
    }

    #[inline]
    fn more(&self, done: u64, now: u64) -> bool {
        match *self {
            Budget::Count(n) => done < n,
            Budget::Until(t) => now < t,
        }
    }
}

/// The result of one ping-pong loop.
struct PingPong {
    roundtrip: Percentiles,
    count: u64,
}

/// What the measuring thread of a ping-pong returns: its loop's result and the scheduler's
/// grant, or why the thread itself failed.
type Measured<T> = Result<(Result<T, FloorError>, RtFacts), FloorError>;

/// Collects the peer after a ping-pong: told to stop when the loop succeeded, killed at once
/// otherwise.
fn finish_peer<T>(peer: Peer, result: &Measured<T>) -> Result<RtFacts, PeerError> {
    match result {
        Ok((Ok(_), _)) => peer.finish(),
        _ => {
            drop(peer);
            Err(PeerError::Stopped)
        }
    }
}

fn ping_pong_case(
    kind: CaseKind,
    wait: WaitKind,
    result: Measured<PingPong>,
    peer: Result<RtFacts, PeerError>,
) -> Case {
    let mut case = Case::new(kind, None, wait);
    match result {
        Ok((Ok(pp), ping_facts)) => {
            case.ticks = pp.count;
            case.roundtrip_ns = Some(pp.roundtrip);
            match peer {
                Ok(pong_facts) => case.rt = Some(serde_json::json!({ "ping": ping_facts, "pong": pong_facts })),
                Err(e) => {
                    case.rt = Some(serde_json::json!({ "ping": ping_facts }));
                    case.note = Some(e.to_string());
                }
            }
        }
        Ok((Err(e), _)) | Err(e) => case.error = Some(e.to_string()),
    }
    case
}

// ---------------------------------------------------------------------------------------------
// Floor 2: iceoryx2 transport.

/// Floor 2: the iceoryx2 ping-pong with `wait`'s polling on both sides, with the samples of
/// the scenario's arm (`cfg.dof` joints).
pub fn transport(cfg: &FloorConfig, wait: WaitKind, amount: Amount) -> Case {
    tsm_core::with_dof!(cfg.dof, N => transport_n::<N>(cfg, wait, amount), else Case::failed(
        CaseKind::Transport,
        wait,
        &PortsError::Dof { dof: cfg.dof },
    ))
}

fn transport_n<const N: usize>(cfg: &FloorConfig, wait: WaitKind, amount: Amount) -> Case {
    let channel = unique_name();
    let strategy = cfg.strategy(wait);
    // The peer is started from this (unpinned) thread: a child inherits the affinity of the
    // thread that starts it. It retries opening the services until they exist.
    let mut peer = match Peer::spawn(cfg, PeerKind::Transport, &channel, wait) {
        Ok(p) => p,
        Err(e) => return Case::failed(CaseKind::Transport, wait, &e),
    };
    let result = on_plant_thread(cfg, || -> Result<PingPong, FloorError> {
        // As the plant: the next ping loaned ahead.
        let mut ports = measuring_ports::<N>(&channel)?;
        let Ports { publisher, subscriber, .. } = &mut ports;
        let peer = &mut peer;

        // Handshake: samples sent before the peer's subscriber exists are lost, so ping until
        // a pong comes back.
        let mut seq = 0u64;
        let start = now_ns();
        'handshake: loop {
            seq += 1;
            send_unpaced(publisher, seq)?;
            std::thread::sleep(Duration::from_millis(1));
            while let Some(s) = subscriber.receive().map_err(ipc("receive pong"))? {
                if s.state_seq == seq {
                    break 'handshake;
                }
            }
            if let Some(e) = peer.exited() {
                return Err(e.into());
            }
            if now_ns() - start > HANDSHAKE_TIMEOUT_NS {
                return Err(FloorError::NoAnswer { who: "the transport peer" });
            }
        }

        let mut round_trip = |seq: u64| -> Result<(u64, u64), FloorError> {
            let t_sent = now_ns();
            publisher
                .send(StateSample {
                    tick: seq,
                    seq,
                    t_ideal_ns: t_sent,
                    t_sent_ns: t_sent,
                    ..StateSample::<N>::default()
                })
                .map_err(ipc("send ping"))?;
            // The next ping's loan, while the peer answers (iceoryx2's benchmark loans before
            // it waits).
            publisher.reload();
            let mut polls = 0u64;
            loop {
                match subscriber.receive() {
                    Ok(Some(s)) => {
                        if s.state_seq == seq {
                            return Ok((t_sent, now_ns()));
                        }
                    }
                    Ok(None) => {
                        polls += 1;
                        if polls & CHECK_MASK == 0 && now_ns() - t_sent > ROUND_TRIP_TIMEOUT_NS {
                            return Err(FloorError::StoppedAnswering { who: "the transport peer", ping: seq });
                        }
                        strategy.between_polls();
                    }
                    Err(e) => return Err(ipc("receive pong")(e).into()),
                }
            }
        };
        for _ in 0..WARMUP_ROUND_TRIPS {
            seq += 1;
            round_trip(seq)?;
        }
        let mut h: Histogram<u64> = new_histogram();
        let mut measured = 0u64;
        let budget = Budget::start(amount);
        let mut now = now_ns();
        while budget.more(measured, now) {
            seq += 1;
            let (t_sent, t_received) = round_trip(seq)?;
            h.saturating_record(t_received - t_sent);
            measured += 1;
            now = t_received;
        }
        send_stop(publisher)?;
        Ok(PingPong { roundtrip: Percentiles::of(&h), count: measured })
    });
    let peer = finish_peer(peer, &result);
    let mut case = ping_pong_case(CaseKind::Transport, wait, result, peer);
    case.sample_bytes = Some([size_of::<StateSample<N>>(), size_of::<TorqueSample<N>>()]);
    case
}

/// The transport peer: answers every ping with a pong until told to stop.
pub(crate) fn transport_peer(args: &PeerArgs, strategy: WaitStrategy) -> Result<(), AnswerError> {
    tsm_core::with_dof!(args.dof, N => transport_peer_n::<N>(args, strategy),
        else Err(PortsError::Dof { dof: args.dof }.into()))
}

fn transport_peer_n<const N: usize>(args: &PeerArgs, strategy: WaitStrategy) -> Result<(), AnswerError> {
    // As controller-proc: the next pong loaned ahead, two clock reads per answer.
    let mut ports = answering_ports::<N>(&args.channel)?;
    let Ports { publisher, subscriber, .. } = &mut ports;
    let idle_limit_ns = (args.idle_timeout * 1e9) as u64;
    let mut idle = IdleWatch::new();
    loop {
        match subscriber.receive() {
            Ok(Some(sample)) => {
                let t_received = now_ns();
                let ping = *sample;
                drop(sample);
                if ping.flags & STATE_LAST != 0 {
                    return Ok(());
                }
                idle.reset();
                answer(publisher, &ping, t_received)?;
            }
            Ok(None) => {
                if idle.idle_too_long(idle_limit_ns) {
                    return Err(AnswerError::Idle { what: "ping", secs: args.idle_timeout });
                }
                strategy.between_polls();
            }
            Err(e) => return Err(ipc("receive ping")(e).into()),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Floor 3: one shared cache line.

/// Size of the mapping (one page; only its first cache line is used).
const MAP_LEN: usize = 4096;
/// The value the pinging side writes to stop the peer.
const STOP: u64 = u64::MAX;

/// A `MAP_SHARED` mapping of a small file, whose first 8 bytes are the ping-pong word.
struct SharedLine {
    ptr: NonNull<u8>,
    path: PathBuf,
    owner: bool,
}

// SAFETY: the mapping is process memory like any other; it is only read and written through
// `AtomicU64`, so moving the owner to another thread is sound.
unsafe impl Send for SharedLine {}

impl SharedLine {
    /// Creates the file (exclusively, mode 0600), sized and zeroed, and maps it.
    fn create(path: &Path) -> std::io::Result<Self> {
        let f = OpenOptions::new().read(true).write(true).create_new(true).mode(0o600).open(path)?;
        f.set_len(MAP_LEN as u64)?;
        Self::map(&f, path, true)
    }

    /// Maps an existing file.
    fn open(path: &Path) -> std::io::Result<Self> {
        let f = OpenOptions::new().read(true).write(true).open(path)?;
        Self::map(&f, path, false)
    }

    fn map(f: &File, path: &Path, owner: bool) -> std::io::Result<Self> {
        // SAFETY: a fresh shared mapping of a file descriptor we hold open; the length is the
        // file's size; the result is checked.
        let p = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                MAP_LEN,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                f.as_raw_fd(),
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(std::io::Error::last_os_error());
        }
        let ptr = NonNull::new(p.cast::<u8>()).ok_or_else(|| std::io::Error::other("mmap returned null"))?;
        Ok(Self { ptr, path: path.to_path_buf(), owner })
    }

    /// The ping-pong word, at the start of the page (so cache-line aligned).
    #[inline]
    fn word(&self) -> &AtomicU64 {
        // SAFETY: the mapping is page-aligned, at least 8 bytes long, lives as long as `self`,
        // and is only ever accessed atomically by both processes.
        unsafe { &*self.ptr.as_ptr().cast::<AtomicU64>() }
    }

    /// Removes the file (both sides keep their mapping).
    fn unlink(&mut self) {
        if self.owner {
            let _ = std::fs::remove_file(&self.path);
            self.owner = false;
        }
    }
}

impl Drop for SharedLine {
    fn drop(&mut self) {
        // SAFETY: unmaps exactly the mapping made in `map`; no reference outlives `self`.
        unsafe { libc::munmap(self.ptr.as_ptr().cast(), MAP_LEN) };
        self.unlink();
    }
}

fn shm_dir() -> PathBuf {
    let shm = Path::new("/dev/shm");
    if shm.is_dir() {
        shm.to_path_buf()
    } else {
        std::env::temp_dir()
    }
}

/// Floor 3: the cache-line ping-pong. The pinging side writes an odd value `2k+1`, the peer
/// answers `2k+2`; both poll with `wait`'s polling.
pub fn hardware(cfg: &FloorConfig, wait: WaitKind, amount: Amount) -> Case {
    let path = shm_dir().join(format!("tsm-rt-{}", unique_name()));
    let strategy = cfg.strategy(wait);
    let mut line = match SharedLine::create(&path) {
        Ok(l) => l,
        Err(source) => return Case::failed(CaseKind::Hardware, wait, &FloorError::SharedFile { path, source }),
    };
    // Started from this (unpinned) thread: a child inherits the affinity of its parent thread.
    let mut peer = match Peer::spawn(cfg, PeerKind::Hardware, &path.to_string_lossy(), wait) {
        Ok(p) => p,
        Err(e) => return Case::failed(CaseKind::Hardware, wait, &e),
    };
    let result = on_plant_thread(cfg, || -> Result<PingPong, FloorError> {
        let peer = &mut peer;
        let word = line.word();
        word.store(1, Ordering::Release);
        let start = now_ns();
        while word.load(Ordering::Acquire) != 2 {
            if let Some(e) = peer.exited() {
                return Err(e.into());
            }
            if now_ns() - start > HANDSHAKE_TIMEOUT_NS {
                return Err(FloorError::NoAnswer { who: "the hardware peer" });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        // Both sides have it mapped: the file can go now, so that nothing is left behind.
        line.unlink();
        let word = line.word();

        let mut k = 1u64;
        let mut round_trip = || -> Result<(u64, u64), FloorError> {
            let ping = 2 * k + 1;
            k += 1;
            let t_sent = now_ns();
            word.store(ping, Ordering::Release);
            let mut polls = 0u64;
            while word.load(Ordering::Acquire) != ping + 1 {
                polls += 1;
                if polls & CHECK_MASK == 0 && now_ns() - t_sent > ROUND_TRIP_TIMEOUT_NS {
                    return Err(FloorError::StoppedAnswering { who: "the hardware peer", ping: k - 1 });
                }
                strategy.between_polls();
            }
            Ok((t_sent, now_ns()))
        };
        for _ in 0..WARMUP_ROUND_TRIPS {
            round_trip()?;
        }
        let mut h: Histogram<u64> = new_histogram();
        let mut measured = 0u64;
        let budget = Budget::start(amount);
        let mut now = now_ns();
        while budget.more(measured, now) {
            let (t_sent, t_received) = round_trip()?;
            h.saturating_record(t_received - t_sent);
            measured += 1;
            now = t_received;
        }
        word.store(STOP, Ordering::Release);
        Ok(PingPong { roundtrip: Percentiles::of(&h), count: measured })
    });
    drop(line);
    let peer = finish_peer(peer, &result);
    ping_pong_case(CaseKind::Hardware, wait, result, peer)
}

/// The hardware peer: answers every odd value with the next even one until [`STOP`].
pub(crate) fn hardware_peer(args: &PeerArgs, strategy: WaitStrategy) -> Result<(), AnswerError> {
    let path = Path::new(&args.channel);
    let line = SharedLine::open(path).map_err(|source| AnswerError::Map { path: path.to_path_buf(), source })?;
    let word = line.word();
    let idle_limit_ns = (args.idle_timeout * 1e9) as u64;
    let mut idle = IdleWatch::new();
    let mut last = 0u64;
    loop {
        let v = word.load(Ordering::Acquire);
        if v != last && v & 1 == 1 {
            if v == STOP {
                return Ok(());
            }
            word.store(v + 1, Ordering::Release);
            last = v + 1;
            idle.reset();
        } else {
            if idle.idle_too_long(idle_limit_ns) {
                return Err(AnswerError::Idle { what: "ping", secs: args.idle_timeout });
            }
            strategy.between_polls();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_shared_line_is_shared_between_two_mappings() {
        let path = shm_dir().join(format!("tsm-rt-test-{}", unique_name()));
        let mut a = SharedLine::create(&path).unwrap();
        let b = SharedLine::open(&path).unwrap();
        a.word().store(41, Ordering::Release);
        assert_eq!(b.word().load(Ordering::Acquire), 41);
        a.unlink();
        assert!(!path.exists());
        b.word().store(42, Ordering::Release);
        assert_eq!(a.word().load(Ordering::Acquire), 42);
        assert!(SharedLine::create(Path::new("/nonexistent-dir/x")).is_err());
    }
}
