//! `supervisor bench --foxglove`: a viewer of the stack case, so that the bench measures what
//! watching costs the loop. It connects to the stack's Foxglove server (`supervisor run
//! --foxglove ADDR`) with the protocol's WebSocket subprotocol `foxglove.sdk.v1`, subscribes to
//! every channel the server advertises, and reads every frame until the server closes the
//! connection at the end of the run, counting the Message Data frames and their bytes.
//!
//! It runs on a thread of the bench, beside the stack, as a viewer on the same machine would.

use std::io::ErrorKind;
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use tungstenite::client::IntoClientRequest;
use tungstenite::Message;

/// The subprotocol of Foxglove's WebSocket protocol.
pub const SUBPROTOCOL: &str = "foxglove.sdk.v1";

/// How long the viewer tries to connect before it gives up.
const CONNECT_WITHIN: Duration = Duration::from_secs(60);

/// What the viewer read, and what the stack's server said it did (summary.json's `foxglove`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ViewerStats {
    /// Channels the viewer subscribed to (every one advertised).
    pub channels: u64,
    /// Message Data frames read.
    pub frames: u64,
    /// Their bytes.
    pub bytes: u64,
    /// Rows the server served (summary.json's `foxglove.served`).
    pub served: u64,
    /// Rows the supervisor's queue to the server dropped (`foxglove.dropped`).
    pub dropped: u64,
    /// Frames the server was handed for its clients (`foxglove.client_frames`).
    pub client_frames: u64,
    /// The server's reports of a client's backlog full (`foxglove.backlog_full_reports`).
    pub backlog_full_reports: u64,
}

impl ViewerStats {
    /// Adds another block's figures.
    pub fn add(&mut self, o: &ViewerStats) {
        self.channels = self.channels.max(o.channels);
        self.frames += o.frames;
        self.bytes += o.bytes;
        self.served += o.served;
        self.dropped += o.dropped;
        self.client_frames += o.client_frames;
        self.backlog_full_reports += o.backlog_full_reports;
    }
}

/// Why the viewer could not watch.
#[derive(Debug, thiserror::Error)]
pub enum ViewerError {
    /// The server never accepted a connection.
    #[error("the viewer could not connect to the Foxglove server at {addr} within {secs} s")]
    NeverConnected {
        /// The server's address.
        addr: SocketAddr,
        /// The time it tried, s.
        secs: u64,
    },
    /// The WebSocket handshake failed.
    #[error("the viewer's WebSocket handshake with {addr} failed: {detail}")]
    Handshake {
        /// The server's address.
        addr: SocketAddr,
        /// The handshake's error.
        detail: String,
    },
    /// Reading or writing the connection failed.
    #[error("the viewer's connection to {addr}: {source}")]
    Connection {
        /// The server's address.
        addr: SocketAddr,
        /// The error.
        source: tungstenite::Error,
    },
    /// The server sent a text message that is not the protocol's JSON.
    #[error("the Foxglove server at {addr} sent a text message that is not JSON: {source}")]
    NotJson {
        /// The server's address.
        addr: SocketAddr,
        /// The parser's error.
        source: serde_json::Error,
    },
}

/// A viewer running beside one stack block.
pub struct Viewer {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<Result<ViewerStats, ViewerError>>,
}

impl Viewer {
    /// Starts watching `addr` (retrying until the server is bound).
    pub fn start(addr: SocketAddr) -> std::io::Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::Builder::new().name("bench-viewer".into()).spawn(move || watch(addr, &flag))?;
        Ok(Self { stop, thread })
    }

    /// After the run has ended: what the viewer read.
    pub fn finish(self) -> Result<ViewerStats, ViewerError> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().unwrap_or_else(|p| std::panic::resume_unwind(p))
    }
}

/// The messages of the protocol the viewer reads: `advertise` (the rest are ignored).
#[derive(Deserialize)]
struct ServerMessage {
    op: String,
    #[serde(default)]
    channels: Vec<AdvertisedChannel>,
}

#[derive(Deserialize)]
struct AdvertisedChannel {
    id: u64,
}

fn connect(addr: SocketAddr, stop: &AtomicBool) -> Result<TcpStream, ViewerError> {
    let start = Instant::now();
    loop {
        match TcpStream::connect_timeout(&addr, Duration::from_millis(200)) {
            Ok(s) => return Ok(s),
            Err(_) if !stop.load(Ordering::Relaxed) && start.elapsed() < CONNECT_WITHIN => {
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(_) => return Err(ViewerError::NeverConnected { addr, secs: CONNECT_WITHIN.as_secs() }),
        }
    }
}

/// Connects, subscribes to every advertised channel and reads until the server closes.
fn watch(addr: SocketAddr, stop: &AtomicBool) -> Result<ViewerStats, ViewerError> {
    let stream = connect(addr, stop)?;
    let handshake = |detail: String| ViewerError::Handshake { addr, detail };
    let mut request = format!("ws://{addr}/").into_client_request().map_err(|e| handshake(e.to_string()))?;
    request.headers_mut().insert("Sec-WebSocket-Protocol", tungstenite::http::HeaderValue::from_static(SUBPROTOCOL));
    let (mut ws, _) = tungstenite::client(request, stream).map_err(|e| handshake(e.to_string()))?;
    // Reads wake up now and then, so that a server that never closes cannot hold the bench.
    let _ = ws.get_mut().set_read_timeout(Some(Duration::from_millis(500)));
    let mut stats = ViewerStats::default();
    let mut next_id = 0_u64;
    loop {
        match ws.read() {
            Ok(Message::Text(text)) => {
                let m: ServerMessage =
                    serde_json::from_str(text.as_str()).map_err(|source| ViewerError::NotJson { addr, source })?;
                if m.op == "advertise" && !m.channels.is_empty() {
                    let subscriptions: Vec<serde_json::Value> = m
                        .channels
                        .iter()
                        .map(|c| {
                            next_id += 1;
                            serde_json::json!({ "id": next_id, "channelId": c.id })
                        })
                        .collect();
                    stats.channels += subscriptions.len() as u64;
                    let msg = serde_json::json!({ "op": "subscribe", "subscriptions": subscriptions });
                    ws.send(Message::text(msg.to_string()))
                        .map_err(|source| ViewerError::Connection { addr, source })?;
                }
            }
            Ok(Message::Binary(b)) => {
                stats.frames += 1;
                stats.bytes += b.len() as u64;
            }
            Ok(Message::Close(_)) => {}
            Ok(_) => {}
            Err(tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed) => return Ok(stats),
            Err(tungstenite::Error::Io(e)) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                if stop.load(Ordering::Relaxed) {
                    return Ok(stats);
                }
            }
            // The server ends the run by dropping the connection, with or without a close.
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    ErrorKind::ConnectionReset | ErrorKind::UnexpectedEof | ErrorKind::BrokenPipe
                ) =>
            {
                return Ok(stats)
            }
            Err(tungstenite::Error::Protocol(tungstenite::error::ProtocolError::ResetWithoutClosingHandshake)) => {
                return Ok(stats)
            }
            Err(source) => return Err(ViewerError::Connection { addr, source }),
        }
    }
}
