//! Reads a tsm-rt MCAP recording back, whole or (an unfinished file, after a killed
//! supervisor) up to its last complete record.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::{
    DiagnosticsMsg, EventKind, EventMsg, StateMsg, TorqueMsg, METADATA_NAME, SCENARIO_ATTACHMENT, TOPIC_DIAGNOSTICS,
    TOPIC_EVENTS, TOPIC_STATE, TOPIC_TIMING, TOPIC_TORQUE,
};

/// Why a recording cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum RecordReadError {
    /// The file cannot be opened or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file does not start with the MCAP magic.
    #[error("{path}: not an MCAP file (it does not start with the MCAP magic bytes)")]
    NotMcap {
        /// The file.
        path: PathBuf,
    },
    /// The file ends before its footer (a writer that died); `recover` reads what is there.
    #[error("{path}: truncated MCAP file ({detail}); {messages} messages, ticks up to {last_tick}, are readable (`supervisor inspect` shows them, `replay --recover` replays them)")]
    Truncated {
        /// The file.
        path: PathBuf,
        /// What the reader found at the end.
        detail: String,
        /// Messages before the damage.
        messages: u64,
        /// The last state tick before the damage (`none` without one).
        last_tick: String,
    },
    /// A record or message cannot be decoded.
    #[error("{path}: damaged MCAP file: {detail}")]
    Damaged {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// An MCAP file, but not one tsm-rt wrote (no scenario, no state channel).
    #[error("{path}: not a tsm-rt recording: {reason}")]
    NotTsmRt {
        /// The file.
        path: PathBuf,
        /// What is missing.
        reason: String,
    },
}

/// One channel of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelInfo {
    /// Topic.
    pub topic: String,
    /// Schema name (empty without a schema).
    pub schema: String,
    /// Schema encoding.
    pub schema_encoding: String,
    /// Message encoding.
    pub encoding: String,
    /// Messages read.
    pub count: u64,
    /// Log time of the first and the last message, ns.
    pub span: Option<(u64, u64)>,
}

/// A recording read back.
#[derive(Debug, Clone)]
pub struct Recording {
    /// The file.
    pub path: PathBuf,
    /// Whether it ends with its footer and magic (a finished file with summary and index).
    pub complete: bool,
    /// `Some(what)` when the reading stopped at damage (an unfinished file, recovered).
    pub damage: Option<String>,
    /// The `tsm-rt` metadata record.
    pub metadata: BTreeMap<String, String>,
    /// The resolved scenario (TOML), from the `scenario.toml` attachment.
    pub scenario_text: Option<String>,
    /// Channels by id, in id order.
    pub channels: BTreeMap<u16, ChannelInfo>,
    /// `/state`, in file order.
    pub states: Vec<StateMsg<Vec<f64>>>,
    /// `/torque`.
    pub torques: Vec<TorqueMsg<Vec<f64>>>,
    /// `/diagnostics`.
    pub diagnostics: Vec<DiagnosticsMsg<Vec<f64>>>,
    /// `/events`.
    pub events: Vec<EventMsg>,
    /// Messages on `/timing`.
    pub timing_messages: u64,
}

impl Recording {
    /// The arm's joints, from the metadata or the first state.
    pub fn dof(&self) -> Option<usize> {
        self.metadata.get("dof").and_then(|d| d.parse().ok()).or_else(|| self.states.first().map(|s| s.q.len()))
    }

    /// Messages read, all channels.
    pub fn messages(&self) -> u64 {
        self.channels.values().map(|c| c.count).sum()
    }

    /// The law switches (`/events` of kind `law-switch`).
    pub fn switches(&self) -> impl Iterator<Item = &EventMsg> {
        self.events.iter().filter(|e| e.kind == EventKind::LawSwitch)
    }
}

struct Scan {
    rec: Recording,
    schemas: BTreeMap<u16, (String, String)>,
}

/// Where a recording stops making sense (its [`Recording::damage`]).
#[derive(Debug, thiserror::Error)]
enum Damage {
    /// The MCAP reader refused a record.
    #[error(transparent)]
    Record(#[from] mcap::McapError),
    /// A message names a channel never declared.
    #[error("message {sequence} on unknown channel {channel}")]
    UnknownChannel {
        /// The message's sequence number.
        sequence: u32,
        /// The channel id it names.
        channel: u16,
    },
    /// A message of a tsm-rt channel is not its JSON.
    #[error("{topic} message {sequence}: {source}")]
    Message {
        /// The channel's topic.
        topic: String,
        /// The message's sequence number.
        sequence: u32,
        /// The decoder's error.
        source: serde_json::Error,
    },
    /// A chunk cannot be opened.
    #[error("chunk: {0}")]
    Chunk(mcap::McapError),
    /// A record inside a chunk cannot be read.
    #[error("inside a chunk: {0}")]
    InChunk(mcap::McapError),
}

impl Scan {
    fn record(&mut self, r: mcap::records::Record<'_>) -> Result<(), Damage> {
        use mcap::records::Record;
        match r {
            Record::Schema { header, .. } => {
                self.schemas.insert(header.id, (header.name, header.encoding));
            }
            Record::Channel(c) => {
                let (schema, schema_encoding) = self.schemas.get(&c.schema_id).cloned().unwrap_or_default();
                self.rec.channels.entry(c.id).or_insert(ChannelInfo {
                    topic: c.topic,
                    schema,
                    schema_encoding,
                    encoding: c.message_encoding,
                    count: 0,
                    span: None,
                });
            }
            Record::Message { header, data } => {
                let ch = self
                    .rec
                    .channels
                    .get_mut(&header.channel_id)
                    .ok_or(Damage::UnknownChannel { sequence: header.sequence, channel: header.channel_id })?;
                ch.count += 1;
                ch.span = Some(ch.span.map_or((header.log_time, header.log_time), |(a, b)| {
                    (a.min(header.log_time), b.max(header.log_time))
                }));
                let topic = ch.topic.as_str();
                let bad = |source| Damage::Message { topic: topic.to_string(), sequence: header.sequence, source };
                match topic {
                    TOPIC_STATE => self.rec.states.push(serde_json::from_slice(&data).map_err(bad)?),
                    TOPIC_TORQUE => self.rec.torques.push(serde_json::from_slice(&data).map_err(bad)?),
                    TOPIC_DIAGNOSTICS => self.rec.diagnostics.push(serde_json::from_slice(&data).map_err(bad)?),
                    TOPIC_EVENTS => self.rec.events.push(serde_json::from_slice(&data).map_err(bad)?),
                    TOPIC_TIMING => self.rec.timing_messages += 1,
                    _ => {}
                }
            }
            Record::Chunk { header, data } => {
                for r in mcap::read::ChunkReader::new(header, &data).map_err(Damage::Chunk)? {
                    self.record(r.map_err(Damage::InChunk)?)?;
                }
            }
            Record::Metadata(m) if m.name == METADATA_NAME => self.rec.metadata = m.metadata,
            Record::Attachment { header, data, .. } if header.name == SCENARIO_ATTACHMENT => {
                self.rec.scenario_text = Some(String::from_utf8_lossy(&data).into_owned());
            }
            Record::Footer(_) => self.rec.complete = true,
            _ => {}
        }
        Ok(())
    }
}

/// Reads `path`. A file without its footer is an error ([`RecordReadError::Truncated`])
/// unless `recover`, which returns what precedes the damage (with [`Recording::damage`] set).
pub fn read(path: &Path, recover: bool) -> Result<Recording, RecordReadError> {
    let buf = std::fs::read(path).map_err(|source| RecordReadError::Io { path: path.to_path_buf(), source })?;
    if !buf.starts_with(mcap::MAGIC) {
        return Err(RecordReadError::NotMcap { path: path.to_path_buf() });
    }
    let mut scan = Scan {
        rec: Recording {
            path: path.to_path_buf(),
            complete: false,
            damage: None,
            metadata: BTreeMap::new(),
            scenario_text: None,
            channels: BTreeMap::new(),
            states: Vec::new(),
            torques: Vec::new(),
            diagnostics: Vec::new(),
            events: Vec::new(),
            timing_messages: 0,
        },
        schemas: BTreeMap::new(),
    };
    let ends_well = buf.len() >= 2 * mcap::MAGIC.len() && buf.ends_with(mcap::MAGIC);
    let reader = if ends_well {
        mcap::read::LinearReader::new(&buf)
    } else {
        mcap::read::LinearReader::new_with_options(&buf, mcap::read::Options::IgnoreEndMagic.into())
    }
    .map_err(|e| RecordReadError::Damaged { path: path.to_path_buf(), detail: e.to_string() })?;
    for r in reader {
        let step = r.map_err(Damage::from).and_then(|r| scan.record(r));
        if let Err(damage) = step {
            scan.rec.damage = Some(damage.to_string());
            break;
        }
    }
    let mut rec = scan.rec;
    if !rec.complete && rec.damage.is_none() {
        rec.damage = Some("the file ends before its footer".into());
    }
    if rec.complete && rec.damage.is_some() {
        return Err(RecordReadError::Damaged { path: path.to_path_buf(), detail: rec.damage.unwrap_or_default() });
    }
    if let Some(detail) = &rec.damage {
        if !recover {
            return Err(RecordReadError::Truncated {
                path: path.to_path_buf(),
                detail: detail.clone(),
                messages: rec.messages(),
                last_tick: rec.states.last().map_or("none".into(), |s| s.tick.to_string()),
            });
        }
    }
    if !rec.channels.values().any(|c| c.topic == TOPIC_STATE) && rec.scenario_text.is_none() {
        return Err(RecordReadError::NotTsmRt {
            path: path.to_path_buf(),
            reason: "it has neither a /state channel nor a scenario.toml attachment".into(),
        });
    }
    Ok(rec)
}
