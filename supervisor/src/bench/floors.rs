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
//! The hot loops make no allocation, take no lock of ours and log nothing.

use std::fs::{File, OpenOptions};
use std::io::Read as _;
use std::os::fd::AsRawFd as _;
use std::os::unix::fs::OpenOptionsExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::ptr::NonNull;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use hdrhistogram::Histogram;
use iceoryx2::prelude::ServiceName;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use tsm_runtime::preloan::Preloaned;
use tsm_runtime::rt::{now_ns, setup_realtime, WaitKind, WaitStrategy};
use tsm_wire::ipc::{StateSample, TorqueSample, STATE_LAST};
use tsm_wire::stack::{create_node, Ipc};

use super::report::{new_histogram, Case, CaseKind, Percentiles, RtFacts};
use super::stalls::StallWatch;
use super::{Amount, PeerArgs, PeerKind};

/// How the floors run: cores, scheduler and wait parameters, mirroring the scenario's
/// `[realtime]` table so that the floors and the stack get the same treatment.
#[derive(Debug, Clone)]
pub struct FloorConfig {
    /// This executable (the peer is `<exe> bench-peer ...`).
    pub exe: PathBuf,
    /// Core of the measuring side (the plant's), if pinned.
    pub plant_core: Option<usize>,
    /// Core of the peer (the controller's), if pinned.
    pub controller_core: Option<usize>,
    /// SCHED_FIFO priority, if wanted.
    pub fifo_priority: Option<i32>,
    /// mlockall in the peer (the bench process locks itself once).
    pub mlockall: bool,
    /// `hybrid`: spin margin, ns.
    pub spin_margin_ns: u64,
    /// `sleep`: nap between polls, ns.
    pub poll_nap_ns: u64,
    /// Joints of the scenario's arm: the transport floor sends its samples.
    pub dof: usize,
}

impl FloorConfig {
    /// The wait strategy `kind` with this run's parameters (paced loops then take
    /// [`WaitStrategy::for_period`], as plant-proc and controller-proc do).
    pub fn strategy(&self, kind: WaitKind) -> WaitStrategy {
        WaitStrategy { kind, spin_margin_ns: self.spin_margin_ns, poll_nap_ns: self.poll_nap_ns }
    }
}

/// Round trips run before measuring (mapping segments, warming caches and branch predictors).
pub(super) const WARMUP_ROUND_TRIPS: u64 = 200;
/// How long the handshake with a starting peer may take.
pub(super) const HANDSHAKE_TIMEOUT_NS: u64 = 15_000_000_000;
/// A round trip that takes longer than this means the peer is gone.
pub(super) const ROUND_TRIP_TIMEOUT_NS: u64 = 2_000_000_000;
/// Polls between two clock reads of a loop's timeout check (a power of two).
const POLLS_PER_CHECK: u64 = 1024;
/// `polls & CHECK_MASK == 0` every [`POLLS_PER_CHECK`] polls.
pub(super) const CHECK_MASK: u64 = POLLS_PER_CHECK - 1;

static CHANNEL_COUNTER: AtomicU64 = AtomicU64::new(0);

/// A name unique on this machine for this process's next channel: `bench-<pid>-<n>`.
pub fn unique_name() -> String {
    format!("bench-{}-{}", std::process::id(), CHANNEL_COUNTER.fetch_add(1, Ordering::Relaxed))
}

/// Runs `f` on a new thread pinned (and scheduled) like the plant, returning its result and
/// what the scheduler granted.
pub(super) fn on_plant_thread<T: Send>(
    cfg: &FloorConfig,
    f: impl FnOnce() -> T + Send,
) -> Result<(T, RtFacts), String> {
    std::thread::scope(|s| {
        s.spawn(|| {
            let setup = setup_realtime(cfg.plant_core, cfg.fifo_priority, false);
            (f(), RtFacts::from(setup))
        })
        .join()
        .map_err(|_| "the measuring thread panicked".to_string())
    })
}

/// Ticks of a timer case at `rate_hz`.
pub fn ticks_at(amount: Amount, rate_hz: u32) -> u64 {
    match amount {
        Amount::Ticks(n) => n,
        Amount::Duration(s) => ((s * f64::from(rate_hz)).round() as u64).max(1),
    }
}

/// The tick period at `rate_hz`, ns (as `plant-proc` rounds it).
pub fn period_ns(rate_hz: u32) -> u64 {
    (1e9 / f64::from(rate_hz)).round() as u64
}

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
        Err(e) => case.error = Some(e),
    }
    case
}

/// The peer process of a ping-pong; killed if still running when dropped.
pub(super) struct Peer {
    child: Option<Child>,
}

impl Peer {
    pub(super) fn spawn(cfg: &FloorConfig, kind: PeerKind, channel: &str, wait: WaitKind) -> Result<Self, String> {
        Self::spawn_paced(cfg, kind, channel, wait, None)
    }

    /// A peer that, like `controller-proc`, naps between ticks of period `period_ns` with
    /// `hybrid` and `sleep`.
    pub(super) fn spawn_paced(
        cfg: &FloorConfig,
        kind: PeerKind,
        channel: &str,
        wait: WaitKind,
        period_ns: Option<u64>,
    ) -> Result<Self, String> {
        let mut cmd = Command::new(&cfg.exe);
        cmd.arg("bench-peer")
            .args(["--kind", kind.as_str(), "--channel", channel, "--wait", wait.as_str()])
            .args(["--spin-margin-ns", &cfg.spin_margin_ns.to_string()])
            .args(["--poll-nap-ns", &cfg.poll_nap_ns.to_string()])
            .args(["--dof", &cfg.dof.to_string()]);
        if let Some(h) = period_ns {
            cmd.args(["--period-ns", &h.to_string()]);
        }
        if let Some(c) = cfg.controller_core {
            cmd.args(["--core", &c.to_string()]);
        }
        if let Some(p) = cfg.fifo_priority {
            cmd.args(["--fifo-priority", &p.to_string()]);
        }
        if cfg.mlockall {
            cmd.arg("--mlockall");
        }
        cmd.stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped());
        let child =
            cmd.spawn().map_err(|e| format!("cannot start the peer `{} bench-peer`: {e}", cfg.exe.display()))?;
        Ok(Self { child: Some(child) })
    }

    /// `Some(description)` once the peer has exited.
    pub(super) fn exited(&mut self) -> Option<String> {
        let child = self.child.as_mut()?;
        match child.try_wait() {
            Ok(Some(status)) => Some(format!("the peer exited early ({status}){}", stderr_tail(child))),
            Ok(None) => None,
            Err(e) => Some(format!("cannot watch the peer: {e}")),
        }
    }

    /// Waits for the peer to exit (it was told to) and returns what it says about its
    /// scheduler setup.
    pub(super) fn finish(mut self) -> Result<RtFacts, String> {
        let Some(mut child) = self.child.take() else { return Err("no peer".into()) };
        let deadline = now_ns() + 5_000_000_000;
        let status = loop {
            match child.try_wait() {
                Ok(Some(s)) => break s,
                Ok(None) if now_ns() < deadline => std::thread::sleep(Duration::from_millis(2)),
                Ok(None) => {
                    let _ = child.kill();
                    let _ = child.wait();
                    return Err("the peer did not stop within 5 s of being told to (killed)".into());
                }
                Err(e) => return Err(format!("cannot wait for the peer: {e}")),
            }
        };
        let mut out = String::new();
        if let Some(mut s) = child.stdout.take() {
            let _ = s.read_to_string(&mut out);
        }
        if !status.success() {
            return Err(format!("the peer failed ({status}){}", stderr_tail(&mut child)));
        }
        let line = out.lines().rev().find(|l| l.trim_start().starts_with('{')).unwrap_or("");
        serde_json::from_str(line).map_err(|e| format!("the peer's report `{line}` is not understood: {e}"))
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn stderr_tail(child: &mut Child) -> String {
    let mut err = String::new();
    if let Some(mut s) = child.stderr.take() {
        let _ = s.read_to_string(&mut err);
    }
    let tail: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    let tail = tail[tail.len().saturating_sub(3)..].join(" | ");
    if tail.is_empty() {
        String::new()
    } else {
        format!(": {tail}")
    }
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

/// Collects the peer after a ping-pong: told to stop when the loop succeeded, killed at once
/// otherwise.
fn finish_peer<T>(peer: Peer, result: &Result<(Result<T, String>, RtFacts), String>) -> Result<RtFacts, String> {
    match result {
        Ok((Ok(_), _)) => peer.finish(),
        _ => {
            drop(peer);
            Err("the peer was stopped".into())
        }
    }
}

pub(super) fn failed(kind: CaseKind, wait: WaitKind, error: String) -> Case {
    let mut case = Case::new(kind, None, wait);
    case.error = Some(error);
    case
}

fn ping_pong_case(
    kind: CaseKind,
    wait: WaitKind,
    result: Result<(Result<PingPong, String>, RtFacts), String>,
    peer: Result<RtFacts, String>,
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
                    case.note = Some(e);
                }
            }
        }
        Ok((Err(e), _)) | Err(e) => case.error = Some(e),
    }
    case
}

// ---------------------------------------------------------------------------------------------
// Floor 2: iceoryx2 transport.

type StatePubSub<const N: usize> = PortFactory<Ipc, StateSample<N>, ()>;
type TorquePubSub<const N: usize> = PortFactory<Ipc, TorqueSample<N>, ()>;

fn service_name(s: &str) -> Result<ServiceName, String> {
    ServiceName::new(s).map_err(|e| format!("service name `{s}`: {e:?}"))
}

/// The two services of a transport ping-pong: `tsm-rt/<channel>/ping` and `.../pong`,
/// created with the stack's settings (see `tsm_wire::stack`).
pub(super) fn transport_services<const N: usize>(
    node: &iceoryx2::node::Node<Ipc>,
    channel: &str,
    create: bool,
) -> Result<(StatePubSub<N>, TorquePubSub<N>), String> {
    let ping = service_name(&format!("tsm-rt/{channel}/ping"))?;
    let pong = service_name(&format!("tsm-rt/{channel}/pong"))?;
    if create {
        let state = node
            .service_builder(&ping)
            .publish_subscribe::<StateSample<N>>()
            .max_publishers(2)
            .max_subscribers(4)
            .max_nodes(8)
            .history_size(0)
            .subscriber_max_buffer_size(4)
            .enable_safe_overflow(true)
            .create()
            .map_err(|e| format!("create service {ping}: {e:?}"))?;
        let torque = node
            .service_builder(&pong)
            .publish_subscribe::<TorqueSample<N>>()
            .max_publishers(2)
            .max_subscribers(4)
            .max_nodes(8)
            .history_size(0)
            .subscriber_max_buffer_size(4)
            .enable_safe_overflow(true)
            .create()
            .map_err(|e| format!("create service {pong}: {e:?}"))?;
        Ok((state, torque))
    } else {
        let state = node
            .service_builder(&ping)
            .publish_subscribe::<StateSample<N>>()
            .open()
            .map_err(|e| format!("open service {ping}: {e:?}"))?;
        let torque = node
            .service_builder(&pong)
            .publish_subscribe::<TorqueSample<N>>()
            .open()
            .map_err(|e| format!("open service {pong}: {e:?}"))?;
        Ok((state, torque))
    }
}

/// Floor 2: the iceoryx2 ping-pong with `wait`'s polling on both sides, with the samples of
/// the scenario's arm (`cfg.dof` joints).
pub fn transport(cfg: &FloorConfig, wait: WaitKind, amount: Amount) -> Case {
    tsm_core::with_dof!(cfg.dof, N => transport_n::<N>(cfg, wait, amount), else failed(
        CaseKind::Transport,
        wait,
        format!("{} joints: not built for this DOF", cfg.dof),
    ))
}

fn transport_n<const N: usize>(cfg: &FloorConfig, wait: WaitKind, amount: Amount) -> Case {
    let channel = unique_name();
    let strategy = cfg.strategy(wait);
    // The peer is started from this (unpinned) thread: a child inherits the affinity of the
    // thread that starts it. It retries opening the services until they exist.
    let mut peer = match Peer::spawn(cfg, PeerKind::Transport, &channel, wait) {
        Ok(p) => p,
        Err(e) => return failed(CaseKind::Transport, wait, e),
    };
    let result = on_plant_thread(cfg, || -> Result<PingPong, String> {
        let node = create_node(&channel, "ping").map_err(|e| e.to_string())?;
        let (state, torque) = transport_services::<N>(&node, &channel, true)?;
        // As the plant: the next ping loaned ahead (tsm_runtime::preloan).
        let mut publisher =
            Preloaned::new(state.publisher_builder().create().map_err(|e| format!("ping publisher: {e:?}"))?);
        let subscriber = torque.subscriber_builder().create().map_err(|e| format!("pong subscriber: {e:?}"))?;
        let peer = &mut peer;

        // Handshake: samples sent before the peer's subscriber exists are lost, so ping until
        // a pong comes back.
        let mut seq = 0u64;
        let start = now_ns();
        'handshake: loop {
            seq += 1;
            publisher
                .publisher()
                .send_copy(StateSample { seq, t_sent_ns: now_ns(), ..StateSample::<N>::default() })
                .map_err(|e| format!("send ping: {e:?}"))?;
            std::thread::sleep(Duration::from_millis(1));
            while let Some(s) = subscriber.receive().map_err(|e| format!("receive pong: {e:?}"))? {
                if s.state_seq == seq {
                    break 'handshake;
                }
            }
            if let Some(e) = peer.exited() {
                return Err(e);
            }
            if now_ns() - start > HANDSHAKE_TIMEOUT_NS {
                return Err("the transport peer did not answer within 15 s".into());
            }
        }

        let mut round_trip = |seq: u64| -> Result<(u64, u64), String> {
            let t_sent = now_ns();
            publisher
                .send(StateSample {
                    tick: seq,
                    seq,
                    t_ideal_ns: t_sent,
                    t_sent_ns: t_sent,
                    ..StateSample::<N>::default()
                })
                .map_err(|e| format!("send ping: {e:?}"))?;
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
                            return Err(format!("the transport peer stopped answering at ping {seq}"));
                        }
                        strategy.between_polls();
                    }
                    Err(e) => return Err(format!("receive pong: {e:?}")),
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
        publisher
            .publisher()
            .send_copy(StateSample { flags: STATE_LAST, ..StateSample::<N>::default() })
            .map_err(|e| format!("send stop: {e:?}"))?;
        Ok(PingPong { roundtrip: Percentiles::of(&h), count: measured })
    });
    let peer = finish_peer(peer, &result);
    let mut case = ping_pong_case(CaseKind::Transport, wait, result, peer);
    case.sample_bytes = Some([size_of::<StateSample<N>>(), size_of::<TorqueSample<N>>()]);
    case
}

/// The transport peer: answers every ping with a pong until told to stop.
fn transport_peer(args: &PeerArgs, strategy: WaitStrategy) -> Result<(), String> {
    tsm_core::with_dof!(args.dof, N => transport_peer_n::<N>(args, strategy), else Err(format!("{} joints: not built for this DOF", args.dof)))
}

fn transport_peer_n<const N: usize>(args: &PeerArgs, strategy: WaitStrategy) -> Result<(), String> {
    let node = create_node(&args.channel, "pong").map_err(|e| e.to_string())?;
    let start = now_ns();
    let (state, torque) = loop {
        match transport_services::<N>(&node, &args.channel, false) {
            Ok(s) => break s,
            Err(e) if now_ns() - start > HANDSHAKE_TIMEOUT_NS => return Err(e),
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
    };
    let subscriber = state.subscriber_builder().create().map_err(|e| format!("ping subscriber: {e:?}"))?;
    // As controller-proc: the next pong loaned ahead, two clock reads per answer.
    let mut publisher =
        Preloaned::new(torque.publisher_builder().create().map_err(|e| format!("pong publisher: {e:?}"))?);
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
                publisher
                    .send_and_reload(TorqueSample {
                        tick: ping.tick,
                        state_seq: ping.seq,
                        t_state_received_ns: t_received,
                        t_torque_sent_ns: now_ns(),
                        ..TorqueSample::<N>::default()
                    })
                    .map_err(|e| format!("send pong: {e:?}"))?;
            }
            Ok(None) => {
                if idle.idle_too_long(idle_limit_ns) {
                    return Err(format!("no ping for {} s; giving up", args.idle_timeout));
                }
                strategy.between_polls();
            }
            Err(e) => return Err(format!("receive ping: {e:?}")),
        }
    }
}

/// Detects a vanished parent without reading the clock on the fast path: the clock is read
/// only every [`POLLS_PER_CHECK`] idle polls.
pub(super) struct IdleWatch {
    polls: u64,
    since: u64,
}

impl IdleWatch {
    pub(super) fn new() -> Self {
        Self { polls: 0, since: now_ns() }
    }

    #[inline]
    pub(super) fn reset(&mut self) {
        self.polls = 0;
    }

    #[inline]
    pub(super) fn idle_too_long(&mut self, limit_ns: u64) -> bool {
        self.polls += 1;
        if self.polls & CHECK_MASK != 0 {
            return false;
        }
        let now = now_ns();
        if self.polls == POLLS_PER_CHECK {
            self.since = now;
            return false;
        }
        now - self.since > limit_ns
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
        Err(e) => return failed(CaseKind::Hardware, wait, format!("cannot create {}: {e}", path.display())),
    };
    // Started from this (unpinned) thread: a child inherits the affinity of its parent thread.
    let mut peer = match Peer::spawn(cfg, PeerKind::Hardware, &path.to_string_lossy(), wait) {
        Ok(p) => p,
        Err(e) => return failed(CaseKind::Hardware, wait, e),
    };
    let result = on_plant_thread(cfg, || -> Result<PingPong, String> {
        let peer = &mut peer;
        let word = line.word();
        word.store(1, Ordering::Release);
        let start = now_ns();
        while word.load(Ordering::Acquire) != 2 {
            if let Some(e) = peer.exited() {
                return Err(e);
            }
            if now_ns() - start > HANDSHAKE_TIMEOUT_NS {
                return Err("the hardware peer did not answer within 15 s".into());
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        // Both sides have it mapped: the file can go now, so that nothing is left behind.
        line.unlink();
        let word = line.word();

        let mut k = 1u64;
        let mut round_trip = || -> Result<(u64, u64), String> {
            let ping = 2 * k + 1;
            k += 1;
            let t_sent = now_ns();
            word.store(ping, Ordering::Release);
            let mut polls = 0u64;
            while word.load(Ordering::Acquire) != ping + 1 {
                polls += 1;
                if polls & CHECK_MASK == 0 && now_ns() - t_sent > ROUND_TRIP_TIMEOUT_NS {
                    return Err(format!("the hardware peer stopped answering at ping {}", k - 1));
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
fn hardware_peer(args: &PeerArgs, strategy: WaitStrategy) -> Result<(), String> {
    let path = Path::new(&args.channel);
    let line = SharedLine::open(path).map_err(|e| format!("cannot map {}: {e}", path.display()))?;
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
                return Err(format!("no ping for {} s; giving up", args.idle_timeout));
            }
            strategy.between_polls();
        }
    }
}

/// `supervisor bench-peer`: the far side of a ping-pong. Prints its scheduler facts as one
/// JSON line on stdout when it stops.
pub fn peer(args: PeerArgs) -> ExitCode {
    let setup = setup_realtime(args.core, args.fifo_priority, args.mlockall);
    let mut strategy = WaitStrategy::new(args.wait);
    if let Some(m) = args.spin_margin_ns {
        strategy.spin_margin_ns = m;
    }
    if let Some(n) = args.poll_nap_ns {
        strategy.poll_nap_ns = n;
    }
    let result = match args.kind {
        PeerKind::Transport => transport_peer(&args, strategy),
        PeerKind::Hardware => hardware_peer(&args, strategy),
        PeerKind::Pair => super::pair::peer(&args, strategy),
    };
    match result {
        Ok(()) => {
            let facts = RtFacts::from(setup);
            println!("{}", serde_json::to_string(&facts).unwrap_or_default());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("bench-peer {}: error: {e}", args.kind.as_str());
            ExitCode::from(tsm_core::Exit::Fault)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_and_periods() {
        assert_eq!(ticks_at(Amount::Duration(0.5), 1000), 500);
        assert_eq!(ticks_at(Amount::Ticks(7), 1000), 7);
        assert_eq!(period_ns(3000), 333_333);
    }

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
