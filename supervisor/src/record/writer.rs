//! The MCAP writer: the supervisor hands it every row it drains (never the children's per-tick
//! loops), in chunks of zstd-compressed messages with message and chunk indexes, so that a
//! viewer opens a file at once; [`McapRecorder::flush`] ends the chunk and writes it out, so an
//! unfinished file (a killed supervisor) reads up to the last flush.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use tsm_model::reference::ReferenceGenerator;
use tsm_model::scenario::Scenario;

use crate::run::foxglove::{every_ticks, Arm, SceneDraw, DEFAULT_RATE_HZ, TOPIC_SCENE};
use foxglove::Encode;

use super::{
    log_time, schemas, DiagnosticsMsg, EventKind, EventMsg, StateMsg, TimingMsg, TorqueMsg, METADATA_NAME,
    SCENARIO_ATTACHMENT,
};
use crate::output::trace::{branch_name, fallback_name, miss_label};
use crate::simulate::TraceRow;

/// Why a recording could not be written.
#[derive(Debug, thiserror::Error)]
pub enum RecordWriteError {
    /// The file could not be created.
    #[error("{path}: cannot create the recording: {source}")]
    Create {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The MCAP writer failed (a write error underneath, usually).
    #[error("{path}: cannot write the recording: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The writer's error.
        source: mcap::McapError,
    },
    /// The arm's URDF, for the scene, cannot be read.
    #[error("{path}: the arm's URDF for the scene: {source}")]
    Scene {
        /// The recording.
        path: PathBuf,
        /// Why.
        source: tsm_model::dynamics::UrdfError,
    },
}

/// When the values of a tick were measured, ns on the log-time base (`run` only; `simulate`
/// publishes at the log time).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Stamps {
    /// The plant sent the state.
    pub state_ns: u64,
    /// The plant received the torque (the state's time when none came).
    pub torque_ns: u64,
}

/// What the recording says about the run, beside the scenario.
#[derive(Debug, Clone, Default)]
pub struct RunFacts {
    /// `simulate` or `run` (with its mode).
    pub mode: String,
    /// Wall-clock time of tick 0, ns since the Unix epoch.
    pub t0_unix_ns: u64,
    /// More facts (stack name, rate, …).
    pub extra: BTreeMap<String, String>,
}

/// An MCAP file being written, for an arm of `N` joints.
pub struct McapRecorder<const N: usize> {
    meta: BTreeMap<String, String>,
    out: McapChannels,
    dt: f64,
    reference: ReferenceGenerator<N>,
    scene: SceneChannel<N>,
}

/// The recording's `/scene`: the arm drawn as the live server draws it (a protobuf
/// `foxglove.SceneUpdate`), every `every`-th tick.
struct SceneChannel<const N: usize> {
    id: u16,
    every: u64,
    rate_hz: f64,
    draw: SceneDraw<N>,
    buf: Vec<u8>,
}

/// The recording's file and its channels, in the order of [`schemas`].
struct McapChannels {
    w: mcap::Writer<BufWriter<File>>,
    path: PathBuf,
    channels: [u16; 5],
    seq: u32,
    buf: Vec<u8>,
}

/// Where the messages of a row go: the recording, or the live Foxglove server. `ch` indexes
/// [`schemas`]; `log` and `publish` are ns on the log-time base.
pub trait MessageSink {
    /// Why a message could not be put.
    type Error;
    /// Puts one message on channel `ch`.
    fn put<T: serde::Serialize>(&mut self, ch: usize, log: u64, publish: u64, msg: &T) -> Result<(), Self::Error>;
}

impl MessageSink for McapChannels {
    type Error = RecordWriteError;
    fn put<T: serde::Serialize>(&mut self, ch: usize, log: u64, publish: u64, msg: &T) -> Result<(), RecordWriteError> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, msg).expect("the messages serialise");
        self.seq = self.seq.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: self.channels[ch],
            sequence: self.seq,
            log_time: log,
            publish_time: publish,
        };
        let res = self.w.write_to_known_channel(&header, &self.buf);
        res.map_err(|source| RecordWriteError::Mcap { path: self.path.clone(), source })
    }
}

/// Puts the messages of one row into `out`: state, torque, diagnostics and (`run`) timing, and
/// a miss's event (`reference`: the scenario's, stepped to the row's tick; `dt`: the tick).
pub fn row_messages<const N: usize, S: MessageSink>(
    out: &mut S,
    reference: &mut ReferenceGenerator<N>,
    dt: f64,
    r: &TraceRow<N>,
    stamps: Option<Stamps>,
) -> Result<(), S::Error> {
    let log = log_time(r.tick, dt);
    let (p_state, p_torque) = stamps.map_or((log, log), |s| (s.state_ns, s.torque_ns));
    let refp = reference.at(r.tick);
    let state = StateMsg {
        tick: r.tick,
        t: r.t,
        q: r.x.q.as_slice(),
        qd: r.x.qd.as_slice(),
        qr: r.qr.as_slice(),
        qdr: refp.qdr.as_slice(),
        qddr: refp.qddr.as_slice(),
        r: refp.r.as_slice(),
        e: r.e.as_slice(),
    };
    out.put(0, log, p_state, &state)?;
    let fallback = r.run.map_or(tsm_wire::ipc::FallbackCode::NONE, |x| x.fallback);
    let law = r.law.to_string();
    // Behind a state link a row whose state never reached the law has no law output (NaN
    // in trace.csv): `u` is then what acted and `u_law` null, as under a fallback.
    let law_output = r.u.iter().all(|v| v.is_finite());
    let u = if law_output { r.u } else { r.link.map_or(r.u, |l| l.u_applied) };
    let torque = TorqueMsg {
        tick: r.tick,
        law: law.clone(),
        u: u.as_slice(),
        u_law: (fallback == tsm_wire::ipc::FallbackCode::NONE && law_output).then_some(r.u.as_slice()),
        fallback: fallback_name(fallback).to_string(),
        saturated: r.saturated,
    };
    out.put(1, log, p_torque, &torque)?;
    let diag = DiagnosticsMsg {
        tick: r.tick,
        law,
        s: r.s.as_slice(),
        k_hat: &r.estimates.k_hat[..],
        b_hat: &r.estimates.b_hat[..],
        branch: branch_name(r.branch).to_string(),
    };
    out.put(2, log, p_torque, &diag)?;
    if let Some(x) = &r.run {
        let timing = TimingMsg {
            tick: r.tick,
            roundtrip_ns: x.roundtrip_ns,
            compute_ns: x.compute_ns,
            lateness_ns: x.lateness_ns,
            miss: miss_label(x).to_string(),
            stale: x.stale,
            duplicate: x.duplicate,
        };
        out.put(3, log, p_torque, &timing)?;
        if x.miss != tsm_wire::ipc::MissCode::NONE {
            let detail = format!("{} (fallback {})", miss_label(x), fallback_name(x.fallback));
            let e = EventMsg { t: r.t, ..EventMsg::new(r.tick, EventKind::Miss, detail) };
            out.put(4, log, log, &e)?;
        }
    }
    Ok(())
}

/// The facts of this machine, for the metadata record.
pub fn machine_facts() -> BTreeMap<String, String> {
    use tsm_runtime::machine;
    let mut m = BTreeMap::new();
    m.insert("machine.kernel".into(), machine::kernel());
    m.insert("machine.cpu".into(), machine::cpu_model());
    m.insert("machine.virtualization".into(), machine::virtualization());
    m.insert("machine.clocksource".into(), machine::clocksource());
    m.insert(
        "machine.cpus".into(),
        std::thread::available_parallelism().map_or("unknown".into(), |n| n.get().to_string()),
    );
    m.insert(
        "machine.hostname".into(),
        std::fs::read_to_string("/proc/sys/kernel/hostname").map_or("unknown".into(), |s| s.trim().to_string()),
    );
    m
}

/// Now, ns since the Unix epoch.
pub fn unix_now_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

impl<const N: usize> McapRecorder<N> {
    /// Creates `path` and writes its header, schemas, channels and the resolved scenario as
    /// the `scenario.toml` attachment; [`Self::facts`] adds the `tsm-rt` metadata. `/scene` is
    /// drawn at 100 Hz (`--foxglove-rate`'s default) unless [`Self::scene_rate`] says otherwise.
    pub fn create(path: &Path, scenario: &Scenario) -> Result<Self, RecordWriteError> {
        let mcap_err = |source| RecordWriteError::Mcap { path: path.to_path_buf(), source };
        let file =
            File::create(path).map_err(|source| RecordWriteError::Create { path: path.to_path_buf(), source })?;
        let opts = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            // zstd's fastest level: the writer shares the machine with a real-time stack.
            .compression_level(1)
            .profile("")
            .library(format!("tsm-rt/{} mcap-rust/{}", env!("CARGO_PKG_VERSION"), mcap::VERSION));
        let mut w = opts.create(BufWriter::with_capacity(1 << 16, file)).map_err(mcap_err)?;
        let mut channels = [0_u16; 5];
        for (i, (topic, name, schema)) in schemas(N).into_iter().enumerate() {
            let sid = w.add_schema(name, "jsonschema", &schema).map_err(mcap_err)?;
            channels[i] = w.add_channel(sid, topic, "json", &BTreeMap::new()).map_err(mcap_err)?;
        }
        let arm =
            Arm::<N>::of(scenario).map_err(|source| RecordWriteError::Scene { path: path.to_path_buf(), source })?;
        let schema = foxglove::messages::SceneUpdate::get_schema().expect("SceneUpdate has a schema");
        let sid = w.add_schema(&schema.name, &schema.encoding, &schema.data).map_err(mcap_err)?;
        let encoding = foxglove::messages::SceneUpdate::get_message_encoding();
        let scene_id = w.add_channel(sid, TOPIC_SCENE, &encoding, &BTreeMap::new()).map_err(mcap_err)?;
        let scene = SceneChannel {
            id: scene_id,
            every: every_ticks(scenario.rate_hz(), DEFAULT_RATE_HZ),
            rate_hz: scenario.rate_hz(),
            draw: SceneDraw::new(arm),
            buf: Vec::with_capacity(4096),
        };
        let text = toml::to_string(scenario).unwrap_or_default();
        w.attach(&mcap::Attachment {
            log_time: 0,
            create_time: unix_now_ns(),
            name: SCENARIO_ATTACHMENT.into(),
            media_type: "application/toml".into(),
            data: std::borrow::Cow::Owned(text.into_bytes()),
        })
        .map_err(mcap_err)?;
        let mut meta = machine_facts();
        meta.insert("scenario".into(), scenario.display_name().to_string());
        meta.insert("dof".into(), N.to_string());
        meta.insert("dt".into(), format!("{:?}", scenario.dt));
        meta.insert("ticks".into(), scenario.tick_count().to_string());
        meta.insert("law".into(), scenario.law.to_string());
        meta.insert("tsm_rt_version".into(), env!("CARGO_PKG_VERSION").to_string());
        Ok(Self {
            meta,
            out: McapChannels { w, path: path.to_path_buf(), channels, seq: 0, buf: Vec::with_capacity(1024) },
            dt: scenario.dt,
            reference: ReferenceGenerator::new(scenario.joints::<N>().reference, scenario.dt),
            scene,
        })
    }

    /// Draws `/scene` at `hz` (every k-th tick, as `--foxglove-rate` serves it live).
    pub fn scene_rate(mut self, hz: f64) -> Self {
        self.scene.every = every_ticks(self.scene.rate_hz, hz);
        self
    }

    /// Every how many ticks `/scene` is drawn.
    pub fn scene_every(&self) -> u64 {
        self.scene.every
    }

    /// Writes the `tsm-rt` metadata record: the scenario's and the machine's facts with
    /// `facts` (call it once, when tick 0 is about to start).
    pub fn facts(&mut self, facts: &RunFacts) -> Result<(), RecordWriteError> {
        let mut meta = std::mem::take(&mut self.meta);
        meta.insert("mode".into(), facts.mode.clone());
        meta.insert("t0_unix_ns".into(), facts.t0_unix_ns.to_string());
        meta.extend(facts.extra.clone());
        let res = self.out.w.write_metadata(&mcap::records::Metadata { name: METADATA_NAME.into(), metadata: meta });
        res.map_err(self.err())
    }

    fn err(&self) -> impl Fn(mcap::McapError) -> RecordWriteError + '_ {
        move |source| RecordWriteError::Mcap { path: self.out.path.clone(), source }
    }

    /// Writes the messages of one row: state, torque, diagnostics and (`run`) timing.
    /// Every k-th row also draws the arm on `/scene` (in place, into a reused buffer).
    pub fn row(&mut self, r: &TraceRow<N>, stamps: Option<Stamps>) -> Result<(), RecordWriteError> {
        row_messages(&mut self.out, &mut self.reference, self.dt, r, stamps)?;
        if r.tick.is_multiple_of(self.scene.every) {
            let sc = &mut self.scene;
            sc.buf.clear();
            sc.draw.at(r.tick, &r.x.q, &r.qr).encode(&mut sc.buf).expect("a Vec takes any message");
            let log = log_time(r.tick, self.dt);
            let o = &mut self.out;
            o.seq = o.seq.wrapping_add(1);
            let header =
                mcap::records::MessageHeader { channel_id: sc.id, sequence: o.seq, log_time: log, publish_time: log };
            let res = o.w.write_to_known_channel(&header, &sc.buf);
            res.map_err(|source| RecordWriteError::Mcap { path: o.path.clone(), source })?;
        }
        Ok(())
    }

    /// Writes an event at its tick's log time.
    pub fn event(&mut self, e: &EventMsg) -> Result<(), RecordWriteError> {
        let log = log_time(e.tick, self.dt);
        self.out.put(4, log, log, e)
    }

    /// Ends the current chunk and writes it out (an unfinished file reads up to here).
    pub fn flush(&mut self) -> Result<(), RecordWriteError> {
        let res = self.out.w.flush();
        res.map_err(self.err())
    }

    /// Writes the summary section (statistics, indexes) and the footer.
    pub fn finish(mut self) -> Result<(), RecordWriteError> {
        let res = self.out.w.finish();
        res.map_err(self.err())?;
        Ok(())
    }
}
