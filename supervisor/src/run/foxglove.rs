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

use std::net::SocketAddr;
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;

use foxglove::messages::{Color, LinePrimitive, Point3, SceneEntity, SceneUpdate, SpherePrimitive, Vector3};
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
    /// Rows per second served to Foxglove (every k-th tick, k = rate / HZ rounded, at least 1)
    #[arg(long, value_name = "HZ", default_value_t = 100.0)]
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
    /// Clients connected at the end.
    pub clients_at_end: usize,
}

/// The server's thread.
pub struct LiveServer {
    addr: SocketAddr,
    every: u64,
    thread: JoinHandle<(u64, usize)>,
}

impl LiveServer {
    /// Waits for the server's thread (after the feed is dropped) and stops the server.
    pub fn finish<const N: usize>(self, feed: Option<LiveFeed<N>>) -> FoxgloveStats {
        let (offered, dropped) = feed.map_or((0, 0), |f| (f.offered, f.dropped));
        let (served, clients_at_end) = self.thread.join().unwrap_or((0, 0));
        FoxgloveStats { addr: self.addr.to_string(), every_ticks: self.every, offered, dropped, served, clients_at_end }
    }
}

/// Checks the flags, binds the server and starts its thread; `None` without `--foxglove`.
pub fn start<const N: usize>(
    args: &FoxgloveArgs,
    scenario: &Scenario,
) -> Result<Option<(LiveFeed<N>, LiveServer)>, FoxgloveError> {
    let Some(addr) = args.foxglove else { return Ok(None) };
    if !(args.foxglove_rate.is_finite() && args.foxglove_rate > 0.0) {
        return Err(FoxgloveError::Rate(args.foxglove_rate));
    }
    if !addr.ip().is_loopback() {
        if !args.foxglove_public {
            return Err(FoxgloveError::NotLoopback(addr));
        }
        eprintln!("warning: --foxglove {addr} is not loopback: every host that reaches it can watch this run");
    }
    let arm = Arm::<N>::of(scenario)?;
    let every = ((scenario.rate_hz() / args.foxglove_rate).round() as u64).max(1);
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
    let thread = std::thread::Builder::new()
        .name("foxglove-feed".into())
        .spawn(move || {
            let mut out = LiveChannels { channels, buf: Vec::with_capacity(1024) };
            let served = serve(rx, &mut out, reference, dt, &arm, &scene);
            let clients = server.client_count();
            server.stop().wait_blocking();
            drop(runtime);
            (served, clients)
        })
        .map_err(|source| FoxgloveError::Thread { addr, source })?;
    let feed = LiveFeed { tx, every, offered: 0, dropped: 0 };
    Ok(Some((feed, LiveServer { addr, every, thread })))
}

/// The rows until the feed is dropped; how many were served.
fn serve<const N: usize>(
    rx: Receiver<LiveMsg<N>>,
    out: &mut LiveChannels,
    mut reference: ReferenceGenerator<N>,
    dt: f64,
    arm: &Arm<N>,
    scene: &foxglove::Channel<SceneUpdate>,
) -> u64 {
    let mut served = 0;
    while let Ok(m) = rx.recv() {
        match m {
            LiveMsg::Row(r) => {
                let _ = row_messages(out, &mut reference, dt, &r, None);
                if scene.has_sinks() {
                    scene.log(&arm.scene(&r.x.q, &r.qr));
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
}

impl MessageSink for LiveChannels {
    type Error = std::convert::Infallible;
    fn put<T: serde::Serialize>(&mut self, ch: usize, _log: u64, _publish: u64, msg: &T) -> Result<(), Self::Error> {
        let channel = &self.channels[ch];
        if channel.has_sinks() {
            self.buf.clear();
            serde_json::to_writer(&mut self.buf, msg).expect("the messages serialise");
            channel.log(&self.buf);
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

    /// The points the links join at `q`, base first, m (the planar arm in the x–z plane, z up).
    pub fn points(&self, q: &SVector<f64, N>) -> Vec<[f64; 3]> {
        match self {
            Arm::Planar([r1, r2]) => {
                let (q1, q2) = (q[0], if N > 1 { q[1] } else { 0.0 });
                let p1 = [r1 * q1.cos(), 0.0, r1 * q1.sin()];
                let p2 = [p1[0] + r2 * (q1 + q2).cos(), 0.0, p1[2] + r2 * (q1 + q2).sin()];
                vec![[0.0; 3], p1, p2]
            }
            Arm::Urdf(a) => {
                let mut pts = vec![[0.0; 3]];
                pts.extend(a.world_poses(q).iter().map(|p| [p.p.x, p.p.y, p.p.z]));
                pts
            }
        }
    }

    /// The scene at measured `q` and reference `qr`: `arm` solid, `reference` translucent.
    pub fn scene(&self, q: &SVector<f64, N>, qr: &SVector<f64, N>) -> SceneUpdate {
        let entity = |id: &str, pts: Vec<[f64; 3]>, color: Color| {
            let points: Vec<Point3> = pts.iter().map(|p| Point3 { x: p[0], y: p[1], z: p[2] }).collect();
            let spheres = points
                .iter()
                .map(|p| SpherePrimitive {
                    pose: Some(foxglove::messages::Pose {
                        position: Some(Vector3 { x: p.x, y: p.y, z: p.z }),
                        orientation: None,
                    }),
                    size: Some(Vector3 { x: 0.06, y: 0.06, z: 0.06 }),
                    color: Some(color),
                })
                .collect();
            SceneEntity {
                frame_id: "world".into(),
                id: id.into(),
                lines: vec![LinePrimitive {
                    r#type: foxglove::messages::line_primitive::Type::LineStrip as i32,
                    thickness: 0.03,
                    points,
                    color: Some(color),
                    ..LinePrimitive::default()
                }],
                spheres,
                ..SceneEntity::default()
            }
        };
        SceneUpdate {
            deletions: Vec::new(),
            entities: vec![
                entity("arm", self.points(q), Color { r: 0.2, g: 0.4, b: 0.9, a: 1.0 }),
                entity("reference", self.points(qr), Color { r: 0.9, g: 0.5, b: 0.1, a: 0.35 }),
            ],
        }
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
        let s = arm.scene(&SVector::from([0.2, 1.8]), &SVector::from([0.2, 2.0]));
        assert_eq!(s.entities.len(), 2);
        assert_eq!(s.entities[0].lines[0].points.len(), 3);
        assert!(s.entities[1].lines[0].color.as_ref().unwrap().a < 1.0, "the reference is a ghost");
    }
}
