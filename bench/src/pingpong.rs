//! What the two-process measurements share: the hidden `bench-peer` verb's arguments, the
//! floors' configuration, the peer process, the measuring thread, the transport's services,
//! and the errors of either side.
//!
//! The measuring side runs on its own thread, pinned like `plant-proc` (`on_plant_thread`);
//! the peer (`Peer`, `<exe> bench-peer ...`) is pinned like `controller-proc`.

use std::io::Read as _;
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{ServiceName, ZeroCopySend};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use tsm_runtime::preloan::Preloaned;
use tsm_runtime::rt::{now_ns, setup_realtime, WaitKind, WaitStrategy};
use tsm_wire::ipc::{StateSample, TorqueSample, STATE_LAST};
use tsm_wire::stack::{create_node, Ipc, StackError};

use crate::report::RtFacts;

/// Which ping-pong a `bench-peer` answers.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerKind {
    /// iceoryx2 publish-subscribe.
    Transport,
    /// One shared-memory cache line.
    Hardware,
    /// The paced pair: iceoryx2 publish-subscribe on the tick schedule, napping between ticks
    /// like `controller-proc`.
    Pair,
}

impl PeerKind {
    /// The name on the command line.
    pub const fn as_str(self) -> &'static str {
        match self {
            PeerKind::Transport => "transport",
            PeerKind::Hardware => "hardware",
            PeerKind::Pair => "pair",
        }
    }
}

/// Arguments of the hidden `supervisor bench-peer` (the far side of a ping-pong).
#[derive(clap::Args, Debug, Clone)]
pub struct PeerArgs {
    /// Which ping-pong.
    #[arg(long, value_enum)]
    pub kind: PeerKind,
    /// transport: the channel name (services `tsm-rt/<channel>/ping|pong`); hardware: the
    /// shared file to map.
    #[arg(long)]
    pub channel: String,
    /// Polling strategy.
    #[arg(long, default_value = "spin")]
    pub wait: WaitKind,
    /// `hybrid` spin margin, ns.
    #[arg(long)]
    pub spin_margin_ns: Option<u64>,
    /// `sleep` nap between polls, ns.
    #[arg(long)]
    pub poll_nap_ns: Option<u64>,
    /// Core to pin to.
    #[arg(long)]
    pub core: Option<usize>,
    /// SCHED_FIFO priority.
    #[arg(long)]
    pub fifo_priority: Option<i32>,
    /// mlockall.
    #[arg(long)]
    pub mlockall: bool,
    /// transport: joints of the samples (the scenario arm's).
    #[arg(long, default_value_t = 2)]
    pub dof: usize,
    /// pair: the tick period, ns (`hybrid` and `sleep` nap until shortly before the next tick).
    #[arg(long)]
    pub period_ns: Option<u64>,
    /// Give up after this many seconds without a ping.
    #[arg(long, default_value_t = 20.0)]
    pub idle_timeout: f64,
}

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
pub(crate) const WARMUP_ROUND_TRIPS: u64 = 200;
/// How long the handshake with a starting peer may take.
pub(crate) const HANDSHAKE_TIMEOUT_NS: u64 = 15_000_000_000;
/// A round trip that takes longer than this means the peer is gone.
pub(crate) const ROUND_TRIP_TIMEOUT_NS: u64 = 2_000_000_000;
/// Polls between two clock reads of a loop's timeout check (a power of two).
const POLLS_PER_CHECK: u64 = 1024;
/// `polls & CHECK_MASK == 0` every [`POLLS_PER_CHECK`] polls.
pub(crate) const CHECK_MASK: u64 = POLLS_PER_CHECK - 1;

static CHANNEL_COUNTER: AtomicU64 = AtomicU64::new(0);

/// A name unique on this machine for this process's next channel: `bench-<pid>-<n>`.
pub fn unique_name() -> String {
    format!("bench-{}-{}", std::process::id(), CHANNEL_COUNTER.fetch_add(1, Ordering::Relaxed))
}

/// What stopped a floor's measuring side (timer, transport, hardware, the pair, the anchor).
#[derive(Debug, thiserror::Error)]
pub enum FloorError {
    /// The thread that measures panicked.
    #[error("the measuring thread panicked")]
    ThreadPanicked,
    /// The peer did not answer the handshake in time.
    #[error("{who} did not answer within 15 s")]
    NoAnswer {
        /// Which peer.
        who: &'static str,
    },
    /// The peer stopped answering in the middle of the measurement.
    #[error("{who} stopped answering at ping {ping}")]
    StoppedAnswering {
        /// Which peer.
        who: &'static str,
        /// The unanswered ping.
        ping: u64,
    },
    /// The peer process failed.
    #[error(transparent)]
    Peer(#[from] PeerError),
    /// The pair's peer exited while the block ran.
    #[error("the pair's peer died during the block: {0}")]
    PeerDied(PeerError),
    /// The arm, the node, a service or a port failed.
    #[error(transparent)]
    Ports(#[from] PortsError),
    /// The hardware floor's shared file could not be made.
    #[error("cannot create {}: {source}", path.display())]
    SharedFile {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The anchor's pong thread stopped answering.
    #[error("the anchor's pong thread stopped answering")]
    PongStopped,
    /// The anchor's pong thread panicked.
    #[error("the anchor's pong thread panicked")]
    PongPanicked,
}

/// What either side of a two-process measurement can meet in its iceoryx2 ports.
#[derive(Debug, thiserror::Error)]
pub enum PortsError {
    /// The arm's joint count has no code path.
    #[error("{dof} joints: not built for this DOF")]
    Dof {
        /// The joints asked for.
        dof: usize,
    },
    /// The iceoryx2 node could not be made.
    #[error(transparent)]
    Stack(#[from] StackError),
    /// A service could not be named, created or opened.
    #[error(transparent)]
    Service(#[from] ServiceError),
    /// An iceoryx2 port, loan, send or receive failed.
    #[error("{what}: {detail}")]
    Ipc {
        /// What was being done.
        what: &'static str,
        /// The iceoryx2 error.
        detail: String,
    },
}

/// An iceoryx2 failure of either side: `what` and the error's debug form.
pub(crate) fn ipc<E: std::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> PortsError {
    move |e| PortsError::Ipc { what, detail: format!("{e:?}") }
}

/// What stopped a `bench-peer` answering.
#[derive(Debug, thiserror::Error)]
pub enum AnswerError {
    /// The arm, the node, a service or a port failed.
    #[error(transparent)]
    Ports(#[from] PortsError),
    /// Nothing came for `--idle-timeout` seconds: the measuring side is gone.
    #[error("no {what} for {secs} s; giving up")]
    Idle {
        /// What did not come (`ping`, `state`).
        what: &'static str,
        /// The timeout, s.
        secs: f64,
    },
    /// The hardware floor's shared file could not be mapped.
    #[error("cannot map {}: {source}", path.display())]
    Map {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
}

/// Runs `f` on a new thread pinned (and scheduled) like the plant, returning its result and
/// what the scheduler granted.
pub(crate) fn on_plant_thread<T: Send>(
    cfg: &FloorConfig,
    f: impl FnOnce() -> T + Send,
) -> Result<(T, RtFacts), FloorError> {
    std::thread::scope(|s| {
        s.spawn(|| {
            let setup = setup_realtime(cfg.plant_core, cfg.fifo_priority, false);
            (f(), RtFacts::from(setup))
        })
        .join()
        .map_err(|_| FloorError::ThreadPanicked)
    })
}

/// What went wrong with a `bench-peer` process.
#[derive(Debug, thiserror::Error)]
pub enum PeerError {
    /// It could not be started.
    #[error("cannot start the peer `{} bench-peer`: {source}", exe.display())]
    Spawn {
        /// This executable.
        exe: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// It exited before it was told to.
    #[error("the peer exited early ({status}){tail}")]
    ExitedEarly {
        /// How it exited.
        status: ExitStatus,
        /// `: ` and the last lines of its stderr (empty without any).
        tail: String,
    },
    /// Its state could not be read.
    #[error("cannot watch the peer: {0}")]
    Watch(std::io::Error),
    /// It did not stop when told to, and was killed.
    #[error("the peer did not stop within 5 s of being told to (killed)")]
    DidNotStop,
    /// Waiting for it failed.
    #[error("cannot wait for the peer: {0}")]
    Wait(std::io::Error),
    /// It stopped with a failure.
    #[error("the peer failed ({status}){tail}")]
    Failed {
        /// How it exited.
        status: ExitStatus,
        /// `: ` and the last lines of its stderr (empty without any).
        tail: String,
    },
    /// Its report of its scheduler facts could not be read.
    #[error("the peer's report `{line}` is not understood: {source}")]
    Report {
        /// The line it printed.
        line: String,
        /// The parser's error.
        source: serde_json::Error,
    },
    /// It was stopped because the measuring side failed.
    #[error("the peer was stopped")]
    Stopped,
}

/// The peer process of a ping-pong; killed if still running when dropped.
pub(crate) struct Peer {
    child: Child,
}

impl Peer {
    pub(crate) fn spawn(cfg: &FloorConfig, kind: PeerKind, channel: &str, wait: WaitKind) -> Result<Self, PeerError> {
        Self::spawn_paced(cfg, kind, channel, wait, None)
    }

    /// A peer that, like `controller-proc`, naps between ticks of period `period_ns` with
    /// `hybrid` and `sleep`.
    pub(crate) fn spawn_paced(
        cfg: &FloorConfig,
        kind: PeerKind,
        channel: &str,
        wait: WaitKind,
        period_ns: Option<u64>,
    ) -> Result<Self, PeerError> {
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
        let child = cmd.spawn().map_err(|source| PeerError::Spawn { exe: cfg.exe.clone(), source })?;
        Ok(Self { child })
    }

    /// `Some(why)` once the peer has exited.
    pub(crate) fn exited(&mut self) -> Option<PeerError> {
        match self.child.try_wait() {
            Ok(Some(status)) => Some(PeerError::ExitedEarly { status, tail: stderr_tail(&mut self.child) }),
            Ok(None) => None,
            Err(e) => Some(PeerError::Watch(e)),
        }
    }

    /// Waits for the peer to exit (it was told to) and returns what it says about its
    /// scheduler setup.
    pub(crate) fn finish(mut self) -> Result<RtFacts, PeerError> {
        let child = &mut self.child;
        let deadline = now_ns() + 5_000_000_000;
        let status = loop {
            match child.try_wait() {
                Ok(Some(s)) => break s,
                Ok(None) if now_ns() < deadline => std::thread::sleep(Duration::from_millis(2)),
                Ok(None) => {
                    let _ = child.kill();
                    let _ = child.wait();
                    return Err(PeerError::DidNotStop);
                }
                Err(e) => return Err(PeerError::Wait(e)),
            }
        };
        let mut out = String::new();
        if let Some(mut s) = child.stdout.take() {
            let _ = s.read_to_string(&mut out);
        }
        if !status.success() {
            return Err(PeerError::Failed { status, tail: stderr_tail(child) });
        }
        let line = out.lines().rev().find(|l| l.trim_start().starts_with('{')).unwrap_or("");
        serde_json::from_str(line).map_err(|source| PeerError::Report { line: line.to_string(), source })
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        // Neither signals nor waits again for a peer already reaped (std keeps its status).
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `: ` and the last three non-empty lines of the child's stderr joined by ` | ` (empty
/// without any).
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

/// Why a ping-pong's service could not be had.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// The name is not a valid service name.
    #[error("service name `{name}`: {detail}")]
    Name {
        /// The name.
        name: String,
        /// The iceoryx2 error.
        detail: String,
    },
    /// The service could not be created.
    #[error("create service {name}: {detail}")]
    Create {
        /// The service.
        name: String,
        /// The iceoryx2 error.
        detail: String,
    },
    /// The service could not be opened.
    #[error("open service {name}: {detail}")]
    Open {
        /// The service.
        name: String,
        /// The iceoryx2 error.
        detail: String,
    },
}

pub(crate) fn service_name(s: &str) -> Result<ServiceName, ServiceError> {
    ServiceName::new(s).map_err(|e| ServiceError::Name { name: s.to_string(), detail: format!("{e:?}") })
}

fn created<E: std::fmt::Debug>(name: &ServiceName) -> impl FnOnce(E) -> ServiceError {
    let name = name.to_string();
    move |e| ServiceError::Create { name, detail: format!("{e:?}") }
}

fn opened<E: std::fmt::Debug>(name: &ServiceName) -> impl FnOnce(E) -> ServiceError {
    let name = name.to_string();
    move |e| ServiceError::Open { name, detail: format!("{e:?}") }
}

pub(crate) type StatePubSub<const N: usize> = PortFactory<Ipc, StateSample<N>, ()>;
pub(crate) type TorquePubSub<const N: usize> = PortFactory<Ipc, TorqueSample<N>, ()>;

/// A ping-pong's service named `name`, created with the stack's settings.
fn create_service<T: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    name: &ServiceName,
) -> Result<PortFactory<Ipc, T, ()>, ServiceError> {
    node.service_builder(name)
        .publish_subscribe::<T>()
        .max_publishers(2)
        .max_subscribers(4)
        .max_nodes(8)
        .history_size(0)
        .subscriber_max_buffer_size(4)
        .enable_safe_overflow(true)
        .create()
        .map_err(created(name))
}

/// The two services of a transport ping-pong: `tsm-rt/<channel>/ping` and `.../pong`,
/// created with the stack's settings (see `tsm_wire::stack`).
pub(crate) fn transport_services<const N: usize>(
    node: &Node<Ipc>,
    channel: &str,
    create: bool,
) -> Result<(StatePubSub<N>, TorquePubSub<N>), ServiceError> {
    let ping = service_name(&format!("tsm-rt/{channel}/ping"))?;
    let pong = service_name(&format!("tsm-rt/{channel}/pong"))?;
    if create {
        Ok((create_service(node, &ping)?, create_service(node, &pong)?))
    } else {
        let state = node.service_builder(&ping).publish_subscribe::<StateSample<N>>().open().map_err(opened(&ping))?;
        let torque =
            node.service_builder(&pong).publish_subscribe::<TorqueSample<N>>().open().map_err(opened(&pong))?;
        Ok((state, torque))
    }
}

/// One side's ports of a transport ping-pong, with what they were made from (kept alive as
/// long as they are): the `Out` samples it sends, the next one loaned ahead as the stack's
/// processes do (`tsm_runtime::preloan`), and the `In` samples it receives.
pub(crate) struct Ports<Out: std::fmt::Debug + ZeroCopySend + 'static, In: std::fmt::Debug + ZeroCopySend + 'static> {
    pub(crate) publisher: Preloaned<Out>,
    pub(crate) subscriber: Subscriber<Ipc, In, ()>,
    _services: (PortFactory<Ipc, Out, ()>, PortFactory<Ipc, In, ()>),
    _node: Node<Ipc>,
}

/// The measuring side's ports on `channel` (the plant's part): it creates the services.
pub(crate) fn measuring_ports<const N: usize>(
    channel: &str,
) -> Result<Ports<StateSample<N>, TorqueSample<N>>, PortsError> {
    let node = create_node(channel, "ping")?;
    let (state, torque) = transport_services::<N>(&node, channel, true)?;
    let publisher = Preloaned::new(state.publisher_builder().create().map_err(ipc("state publisher"))?);
    let subscriber = torque.subscriber_builder().create().map_err(ipc("torque subscriber"))?;
    Ok(Ports { publisher, subscriber, _services: (state, torque), _node: node })
}

/// The answering side's ports on `channel` (the controller's part), opened as soon as the
/// measuring side has created the services (it retries for [`HANDSHAKE_TIMEOUT_NS`]).
pub(crate) fn answering_ports<const N: usize>(
    channel: &str,
) -> Result<Ports<TorqueSample<N>, StateSample<N>>, PortsError> {
    let node = create_node(channel, "pong")?;
    let start = now_ns();
    let (state, torque) = loop {
        match transport_services::<N>(&node, channel, false) {
            Ok(s) => break s,
            Err(e) if now_ns() - start > HANDSHAKE_TIMEOUT_NS => return Err(e.into()),
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
    };
    let subscriber = state.subscriber_builder().create().map_err(ipc("state subscriber"))?;
    let publisher = Preloaned::new(torque.publisher_builder().create().map_err(ipc("torque publisher"))?);
    Ok(Ports { publisher, subscriber, _services: (torque, state), _node: node })
}

/// The measuring side's state sample `seq` outside the schedule (`t_ideal_ns = 0`: a paced
/// peer does not nap after it), for the handshake and the warm-up; sent by copy, the loan
/// ahead kept for the first tick.
pub(crate) fn send_unpaced<const N: usize>(publisher: &Preloaned<StateSample<N>>, seq: u64) -> Result<(), PortsError> {
    let sample = StateSample { seq, t_sent_ns: now_ns(), ..StateSample::<N>::default() };
    publisher.publisher().send_copy(sample).map_err(ipc("send state"))?;
    Ok(())
}

/// The measuring side's last sample: it tells the peer to stop.
pub(crate) fn send_stop<const N: usize>(publisher: &Preloaned<StateSample<N>>) -> Result<(), PortsError> {
    let sample = StateSample { flags: STATE_LAST, ..StateSample::<N>::default() };
    publisher.publisher().send_copy(sample).map_err(ipc("send stop"))?;
    Ok(())
}

/// The answering side's reply to `state`, received at `t_received`: the torque sample loaned
/// ahead, sent with the state's tick and sequence number and the time it leaves (two clock
/// reads per answer, as controller-proc's), and the next one loaned.
#[inline]
pub(crate) fn answer<const N: usize>(
    publisher: &mut Preloaned<TorqueSample<N>>,
    state: &StateSample<N>,
    t_received: u64,
) -> Result<(), PortsError> {
    publisher
        .send_and_reload(TorqueSample {
            tick: state.tick,
            state_seq: state.seq,
            t_state_received_ns: t_received,
            t_torque_sent_ns: now_ns(),
            ..TorqueSample::<N>::default()
        })
        .map_err(ipc("send torque"))?;
    Ok(())
}

/// Detects a vanished parent without reading the clock on the fast path: the clock is read
/// only every [`POLLS_PER_CHECK`] idle polls.
pub(crate) struct IdleWatch {
    polls: u64,
    since: u64,
}

impl IdleWatch {
    pub(crate) fn new() -> Self {
        Self { polls: 0, since: now_ns() }
    }

    #[inline]
    pub(crate) fn reset(&mut self) {
        self.polls = 0;
    }

    #[inline]
    pub(crate) fn idle_too_long(&mut self, limit_ns: u64) -> bool {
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
