//! `supervisor run --foxglove [ADDR]`: the running stack served to Foxglove over its WebSocket
//! protocol (the foxglove crate's server), on the supervisor's non-real-time side.
//!
//! The supervisor's drain hands every `k`-th row it takes (`k` from `--foxglove-rate`) to a
//! bounded queue ([`LiveFeed`]): a copy of the row, no allocation, no formatting, no lock
//! (std's bounded channel is a preallocated array). A full queue drops the row and counts it.
//! A thread of its own ([`LiveServer`]) takes the rows, encodes them as the recording does
//! (the same JSON messages and schemas: `/state`, `/torque`, `/diagnostics`, `/timing`,
//! `/events`) and draws the arm (`/scene`: a `foxglove.SceneUpdate` of the measured pose, solid,
//! and the reference pose `q_r`, translucent, from forward kinematics). The server runs on a
//! tokio runtime of one worker thread; it keeps a backlog per client and drops the oldest
//! frames of a client that does not keep up, so that no viewer slows the run.
//!
//! The foxglove crate (0.30.3) does not count what it drops for a slow client: its
//! `send_lossy` (src/websocket/connected_client/send_lossy.rs, lines 27-62) returns how many it
//! dropped, and the client's `Sink::log` (src/websocket/connected_client.rs, line 120) discards
//! that result; its `ServerListener` has no hook for it, and its only trace is an info event,
//! `outbox for client ... full`, throttled to one every 30 s per process (send_lossy.rs, lines
//! 10 and 43-53). So the supervisor counts, on its side, the frames it hands the server for its
//! clients ([`FoxgloveStats::client_frames`], from the subscriptions a [`ServerListener`] sees)
//! and the crate's reports of a full backlog ([`BacklogFullCounter`]). A client's dropped
//! frames are `client_frames` less the frames that client read.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;

use foxglove::messages::{
    Color, KeyValuePair, LinePrimitive, Point3, SceneEntity, SceneUpdate, SpherePrimitive, Vector3,
};
use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{ChannelBuilder, RawChannel, Schema};
use nalgebra::SVector;
use tsm_model::reference::ReferenceGenerator;
use tsm_model::scenario::{PlantModelKind, Scenario};
use tsm_model::urdf_arm::{rigid_arm_for, RigidArm};

use crate::record::writer::{row_messages, MessageSink};
use crate::record::{schemas, EventMsg};
use crate::simulate::TraceRow;

/// The default address of `--foxglove`.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// Rows the queue between the drain and the server holds.
pub const QUEUE: usize = 4096;

/// Frames the server keeps per client before it drops the oldest.
pub const CLIENT_BACKLOG: usize = 1024;

/// The scene's topic.
pub const TOPIC_SCENE: &str = "/scene";

/// The default of `--foxglove-rate`, Hz; also the rate of a recording's `/scene`.
pub const DEFAULT_RATE_HZ: f64 = 100.0;

/// Every how many ticks a row is served (or a recording's scene drawn) at `hz` for a scenario
/// of `rate_hz`: `rate_hz / hz` rounded, at least 1.
pub fn every_ticks(rate_hz: f64, hz: f64) -> u64 {
    ((rate_hz / hz).round() as u64).max(1)
}

/// The target of the foxglove crate's `outbox for client ... full` event
/// (src/websocket/connected_client/send_lossy.rs).
pub const SEND_LOSSY_TARGET: &str = "foxglove::websocket::connected_client::send_lossy";

/// How many times the foxglove crate reported a client's backlog full (it then drops that
/// client's oldest frames). The crate reports at most once every 30 s per process.
static BACKLOG_FULL_REPORTS: AtomicU64 = AtomicU64::new(0);

/// A tracing layer that counts the foxglove crate's reports of a full client backlog: the events
/// of [`SEND_LOSSY_TARGET`] (`supervisor`'s logging installs it, filtered to that target).
pub struct BacklogFullCounter;

impl BacklogFullCounter {
    /// The reports so far.
    pub fn reports() -> u64 {
        BACKLOG_FULL_REPORTS.load(Ordering::Relaxed)
    }
}

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for BacklogFullCounter {
    fn on_event(&self, event: &tracing::Event<'_>, _ctx: tracing_subscriber::layer::Context<'_, S>) {
        if event.metadata().target() == SEND_LOSSY_TARGET {
            BACKLOG_FULL_REPORTS.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// `supervisor run`'s Foxglove flags.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct FoxgloveArgs {
    /// Serve the running stack to Foxglove (WebSocket protocol) at ADDR (default
    /// 127.0.0.1:8765): /state, /torque, /diagnostics, /timing, /events and the arm in 3D
    /// (/scene). See docs/watching.md
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = DEFAULT_ADDR)]
    pub foxglove: Option<SocketAddr>,
    /// Allow a --foxglove address that is not loopback (every host that reaches it can watch
    /// the run)
    #[arg(long)]
    pub foxglove_public: bool,
    /// Rows per second served to Foxglove (every k-th tick, k = rate / HZ rounded, at least 1);
    /// also the rate of a recording's /scene
    #[arg(long, value_name = "HZ", default_value_t = DEFAULT_RATE_HZ)]
    pub foxglove_rate: f64,
}

/// Why `--foxglove` cannot serve.
#[derive(Debug, thiserror::Error)]
pub enum FoxgloveError {
    /// A non-loopback address without `--foxglove-public`.
    #[error(
        "--foxglove {0}: not a loopback address, so any host that reaches it could watch the run; \
         add --foxglove-public to serve it there"
    )]
    NotLoopback(SocketAddr),
    /// `--foxglove-rate` is not a positive number.
    #[error("--foxglove-rate: must be a positive number of Hz, got {0}")]
    Rate(f64),
    /// The address cannot be bound (in use, not this host's).
    #[error("--foxglove {addr}: cannot serve there: {detail}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// The server's error.
        detail: String,
    },
    /// The server's runtime or thread cannot be made.
    #[error("--foxglove {addr}: cannot start the server: {source}")]
    Thread {
        /// The address.
        addr: SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
    /// The URDF of the scene cannot be read.
    #[error("--foxglove: the arm's URDF for the scene: {0}")]
    Urdf(#[from] tsm_model::dynamics::UrdfError),
}

impl FoxgloveError {
    /// Every one is bad input (exit 2).
    pub fn exit(&self) -> tsm_core::Exit {
        tsm_core::Exit::Usage
    }
}

/// What goes from the drain to the server.
enum LiveMsg<const N: usize> {
    Row(TraceRow<N>),
    Event(Box<EventMsg>),
}

/// The drain's end of the queue.
pub struct LiveFeed<const N: usize> {
    tx: SyncSender<LiveMsg<N>>,
    every: u64,
    /// Rows offered.
    pub offered: u64,
    /// Rows dropped because the queue was full.
    pub dropped: u64,
}

impl<const N: usize> LiveFeed<N> {
    /// Offers the row of tick `r.tick` (every `k`-th is taken).
    #[inline]
    pub fn row(&mut self, r: &TraceRow<N>) {
        if !r.tick.is_multiple_of(self.every) {
            return;
        }
        self.offered += 1;
        if let Err(TrySendError::Full(_)) = self.tx.try_send(LiveMsg::Row(*r)) {
            self.dropped += 1;
        }
    }

    /// Offers an event (law switches, faults, the safety stop: rare).
    pub fn event(&mut self, e: &EventMsg) {
        if let Err(TrySendError::Full(_)) = self.tx.try_send(LiveMsg::Event(Box::new(e.clone()))) {
            self.dropped += 1;
        }
    }
}

/// What the server did, for summary.json.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct FoxgloveStats {
    /// The address served.
    pub addr: String,
    /// Every k-th tick was offered.
    pub every_ticks: u64,
    /// Rows offered to the queue.
    pub offered: u64,
    /// Rows dropped because the queue was full (the server fell behind the drain).
    pub dropped: u64,
    /// Rows served (each as its messages on the channels).
    pub served: u64,
    /// Frames handed to the server for its clients: every message, once for each client
    /// subscribed to its channel. What a client did not read of its frames the server dropped
    /// for it (or still held when the run ended).
    pub client_frames: u64,
    /// How many times the server reported a client's backlog full, dropping that client's
    /// oldest frames (the foxglove crate reports it at most once every 30 s and does not count
    /// the frames): 0 when no viewer fell behind.
    pub backlog_full_reports: u64,
    /// Clients connected at the end.
    pub clients_at_end: usize,
}

/// Subscribers per channel, in the order of [`schemas`] with the scene last, as the server's
/// listener sees clients subscribe and unsubscribe (a client that leaves unsubscribes all).
#[derive(Default)]
struct Subscribers {
    topics: Vec<&'static str>,
    counts: Vec<AtomicUsize>,
}

impl Subscribers {
    fn new(topics: Vec<&'static str>) -> Self {
        let counts = topics.iter().map(|_| AtomicUsize::new(0)).collect();
        Self { topics, counts }
    }

    fn of(&self, ch: usize) -> u64 {
        self.counts[ch].load(Ordering::Relaxed) as u64
    }

    fn index(&self, topic: &str) -> Option<usize> {
        self.topics.iter().position(|t| *t == topic)
    }
}

impl ServerListener for Subscribers {
    fn on_subscribe(&self, _client: Client, channel: ChannelView) {
        if let Some(i) = self.index(channel.topic()) {
            self.counts[i].fetch_add(1, Ordering::Relaxed);
        }
    }

    fn on_unsubscribe(&self, _client: Client, channel: ChannelView) {
        if let Some(i) = self.index(channel.topic()) {
            let _ = self.counts[i].fetch_update(Ordering::Relaxed, Ordering::Relaxed, |n| n.checked_sub(1));
        }
    }
}

/// The server's thread.
pub struct LiveServer {
    addr: SocketAddr,
    every: u64,
    thread: JoinHandle<(u64, u64, usize)>,
    reports_at_start: u64,
}

impl LiveServer {
    /// Waits for the server's thread (after the feed is dropped) and stops the server.
    pub fn finish<const N: usize>(self, feed: Option<LiveFeed<N>>) -> FoxgloveStats {
        let (offered, dropped) = feed.map_or((0, 0), |f| (f.offered, f.dropped));
        let (served, client_frames, clients_at_end) = self.thread.join().unwrap_or((0, 0, 0));
        FoxgloveStats {
            addr: self.addr.to_string(),
            every_ticks: self.every,
            offered,
            dropped,
            served,
            client_frames,
            backlog_full_reports: BacklogFullCounter::reports() - self.reports_at_start,
            clients_at_end,
        }
    }
}

/// `--foxglove-rate` is a positive number of Hz (it also sets the rate of a recording's scene,
/// with `--foxglove` or without).
pub fn check_rate(args: &FoxgloveArgs) -> Result<(), FoxgloveError> {
    if args.foxglove_rate.is_finite() && args.foxglove_rate > 0.0 {
        Ok(())
    } else {
        Err(FoxgloveError::Rate(args.foxglove_rate))
    }
}

/// Checks the flags, binds the server and starts its thread; `None` without `--foxglove`.
pub fn start<const N: usize>(
    args: &FoxgloveArgs,
    scenario: &Scenario,
) -> Result<Option<(LiveFeed<N>, LiveServer)>, FoxgloveError> {
    check_rate(args)?;
    let Some(addr) = args.foxglove else { return Ok(None) };
    if !addr.ip().is_loopback() {
        if !args.foxglove_public {
            return Err(FoxgloveError::NotLoopback(addr));
        }
        eprintln!("warning: --foxglove {addr} is not loopback: every host that reaches it can watch this run");
    }
    let arm = Arm::<N>::of(scenario)?;
    let every = every_ticks(scenario.rate_hz(), args.foxglove_rate);
    let topics: Vec<&'static str> = schemas(N).iter().map(|(t, _, _)| *t).chain([TOPIC_SCENE]).collect();
    let subscribers = Arc::new(Subscribers::new(topics));
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name("foxglove")
        .enable_all()
        .build()
        .map_err(|source| FoxgloveError::Thread { addr, source })?;
    let server = foxglove::WebSocketServer::new()
        .name(format!("tsm-rt {}", scenario.display_name()))
        .bind(addr.ip().to_string(), addr.port())
        .message_backlog_size(CLIENT_BACKLOG)
        .listener(subscribers.clone())
        .tokio_runtime(runtime.handle())
        .start_blocking()
        .map_err(|e| FoxgloveError::Bind { addr, detail: e.to_string() })?;
    let mut channels = Vec::new();
    for (topic, name, schema) in schemas(N) {
        let ch = ChannelBuilder::new(topic)
            .message_encoding("json")
            .schema(Schema::new(name, "jsonschema", schema))
            .build_raw()
            .map_err(|e| FoxgloveError::Bind { addr, detail: e.to_string() })?;
        channels.push(ch);
    }
    let scene = ChannelBuilder::new(TOPIC_SCENE).build::<SceneUpdate>();
    let (tx, rx) = sync_channel(QUEUE);
    let reference = ReferenceGenerator::new(scenario.joints::<N>().reference, scenario.dt);
    let dt = scenario.dt;
    let reports_at_start = BacklogFullCounter::reports();
    let thread = std::thread::Builder::new()
        .name("foxglove-feed".into())
        .spawn(move || {
            let mut out = LiveChannels { channels, buf: Vec::with_capacity(1024), subscribers, client_frames: 0 };
            let mut draw = SceneDraw::new(arm);
            let served = serve(rx, &mut out, reference, dt, &mut draw, &scene);
            let clients = server.client_count();
            server.stop().wait_blocking();
            drop(runtime);
            (served, out.client_frames, clients)
        })
        .map_err(|source| FoxgloveError::Thread { addr, source })?;
    let feed = LiveFeed { tx, every, offered: 0, dropped: 0 };
    Ok(Some((feed, LiveServer { addr, every, thread, reports_at_start })))
}

/// The rows until the feed is dropped; how many were served.
fn serve<const N: usize>(
    rx: Receiver<LiveMsg<N>>,
    out: &mut LiveChannels,
    mut reference: ReferenceGenerator<N>,
    dt: f64,
    draw: &mut SceneDraw<N>,
    scene: &foxglove::Channel<SceneUpdate>,
) -> u64 {
    let mut served = 0;
    let scene_ch = out.subscribers.topics.len() - 1;
    while let Ok(m) = rx.recv() {
        match m {
            LiveMsg::Row(r) => {
                let _ = row_messages(out, &mut reference, dt, &r, None);
                if scene.has_sinks() {
                    scene.log(draw.at(r.tick, &r.x.q, &r.qr));
                    out.client_frames += out.subscribers.of(scene_ch);
                }
                served += 1;
            }
            LiveMsg::Event(e) => {
                let log = crate::record::log_time(e.tick, dt);
                let _ = out.put(4, log, log, &*e);
            }
        }
    }
    served
}

/// The JSON channels, in the order of [`schemas`].
struct LiveChannels {
    channels: Vec<Arc<RawChannel>>,
    buf: Vec<u8>,
    subscribers: Arc<Subscribers>,
    client_frames: u64,
}

impl MessageSink for LiveChannels {
    type Error = std::convert::Infallible;
    fn put<T: serde::Serialize>(&mut self, ch: usize, _log: u64, _publish: u64, msg: &T) -> Result<(), Self::Error> {
        let channel = &self.channels[ch];
        if channel.has_sinks() {
            self.buf.clear();
            serde_json::to_writer(&mut self.buf, msg).expect("the messages serialise");
            channel.log(&self.buf);
            self.client_frames += self.subscribers.of(ch);
        }
        Ok(())
    }
}

/// The arm's geometry for the scene: the points its links join, from forward kinematics.
pub enum Arm<const N: usize> {
    /// A planar two-link arm of link lengths `r1`, `r2` (the thesis's and `planar-2link`):
    /// joint 1 at the origin, angles from the horizontal x axis, `q2` relative to link 1.
    Planar([f64; 2]),
    /// A URDF arm: the origins of its joint frames.
    Urdf(Box<RigidArm<N>>),
}

impl<const N: usize> Arm<N> {
    /// The geometry of the scenario's arm.
    pub fn of(s: &Scenario) -> Result<Self, tsm_model::dynamics::UrdfError> {
        match (s.plant.model, &s.plant.urdf) {
            (PlantModelKind::Urdf, Some(path)) => Ok(Arm::Urdf(Box::new(rigid_arm_for::<N>(path, &s.plant)?))),
            _ => Ok(Arm::Planar(s.plant.lengths)),
        }
    }

    /// How many points [`Self::points_into`] writes: the base and each joint frame (the
    /// planar arm: base, elbow, tip).
    pub fn point_count(&self) -> usize {
        match self {
            Arm::Planar(_) => 3,
            Arm::Urdf(_) => N + 1,
        }
    }

    /// The points the links join at `q`, base first, m (the planar arm in the x–z plane, z up),
    /// written into `out` (of [`Self::point_count`] points).
    pub fn points_into(&self, q: &SVector<f64, N>, out: &mut [Point3]) {
        out[0] = Point3 { x: 0.0, y: 0.0, z: 0.0 };
        match self {
            Arm::Planar([r1, r2]) => {
                let (q1, q2) = (q[0], if N > 1 { q[1] } else { 0.0 });
                let p1 = Point3 { x: r1 * q1.cos(), y: 0.0, z: r1 * q1.sin() };
                out[2] = Point3 { x: p1.x + r2 * (q1 + q2).cos(), y: 0.0, z: p1.z + r2 * (q1 + q2).sin() };
                out[1] = p1;
            }
            Arm::Urdf(a) => {
                for (o, p) in out[1..].iter_mut().zip(a.world_poses(q).iter()) {
                    *o = Point3 { x: p.p.x, y: p.p.y, z: p.p.z };
                }
            }
        }
    }

    /// The points the links join at `q`, base first (see [`Self::points_into`]).
    pub fn points(&self, q: &SVector<f64, N>) -> Vec<[f64; 3]> {
        let mut pts = vec![Point3::default(); self.point_count()];
        self.points_into(q, &mut pts);
        pts.iter().map(|p| [p.x, p.y, p.z]).collect()
    }
}

/// The arm's scene, made once and redrawn in place for each tick: entity `arm`, the measured
/// pose, solid; entity `reference`, the pose `q_r`, translucent. Each is a line strip through
/// the points of [`Arm::points_into`] with a sphere at each, carrying its tick as the metadata
/// `tick` (the message's log time says when it was drawn). Redrawing allocates nothing.
pub struct SceneDraw<const N: usize> {
    arm: Arm<N>,
    msg: SceneUpdate,
    tick: itoa::Buffer,
}

/// The measured pose's colour: solid blue.
pub const MEASURED_COLOR: Color = Color { r: 0.2, g: 0.4, b: 0.9, a: 1.0 };
/// The reference pose's colour: translucent orange.
pub const REFERENCE_COLOR: Color = Color { r: 0.9, g: 0.5, b: 0.1, a: 0.35 };

impl<const N: usize> SceneDraw<N> {
    /// The scene of `arm`, its points at the origin until [`Self::at`].
    pub fn new(arm: Arm<N>) -> Self {
        let n = arm.point_count();
        let entity = |id: &str, color: Color| SceneEntity {
            frame_id: "world".into(),
            id: id.into(),
            metadata: vec![KeyValuePair { key: "tick".into(), value: String::with_capacity(24) }],
            lines: vec![LinePrimitive {
                r#type: foxglove::messages::line_primitive::Type::LineStrip as i32,
                thickness: 0.03,
                points: vec![Point3::default(); n],
                color: Some(color),
                ..LinePrimitive::default()
            }],
            spheres: (0..n)
                .map(|_| SpherePrimitive {
                    pose: Some(foxglove::messages::Pose { position: Some(Vector3::default()), orientation: None }),
                    size: Some(Vector3 { x: 0.06, y: 0.06, z: 0.06 }),
                    color: Some(color),
                })
                .collect(),
            ..SceneEntity::default()
        };
        let msg = SceneUpdate {
            deletions: Vec::new(),
            entities: vec![entity("arm", MEASURED_COLOR), entity("reference", REFERENCE_COLOR)],
        };
        Self { arm, msg, tick: itoa::Buffer::new() }
    }

    /// The scene of tick `tick` at measured `q` and reference `qr`.
    pub fn at(&mut self, tick: u64, q: &SVector<f64, N>, qr: &SVector<f64, N>) -> &SceneUpdate {
        let text = self.tick.format(tick);
        for (e, pose) in self.msg.entities.iter_mut().zip([q, qr]) {
            let v = &mut e.metadata[0].value;
            v.clear();
            v.push_str(text);
            let line = &mut e.lines[0];
            self.arm.points_into(pose, &mut line.points);
            for (s, p) in e.spheres.iter_mut().zip(&line.points) {
                if let Some(foxglove::messages::Pose { position: Some(v), .. }) = &mut s.pose {
                    *v = Vector3 { x: p.x, y: p.y, z: p.z };
                }
            }
        }
        &self.msg
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_planar_arm_is_drawn_from_its_forward_kinematics() {
        let arm = Arm::<2>::Planar([1.0, 0.8]);
        let p = arm.points(&SVector::from([0.0, std::f64::consts::FRAC_PI_2]));
        assert_eq!(p[0], [0.0; 3]);
        assert_eq!(p[1], [1.0, 0.0, 0.0]);
        assert!((p[2][0] - 1.0).abs() < 1e-12 && (p[2][2] - 0.8).abs() < 1e-12, "{p:?}");
        let mut draw = SceneDraw::new(arm);
        let s = draw.at(7, &SVector::from([0.2, 1.8]), &SVector::from([0.2, 2.0]));
        assert_eq!(s.entities.len(), 2);
        assert_eq!(s.entities[0].lines[0].points.len(), 3);
        assert_eq!(s.entities[0].metadata[0].value, "7");
        assert_eq!(s.entities[1].metadata[0].value, "7");
        let tip = &s.entities[1].lines[0].points[2];
        assert!((tip.x - (0.2f64.cos() + 0.8 * 2.2f64.cos())).abs() < 1e-12, "the reference's tip: {tip:?}");
        assert!(s.entities[1].lines[0].color.as_ref().unwrap().a < 1.0, "the reference is a ghost");
    }
}
