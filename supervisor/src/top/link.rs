//! top's line to one stack: a control client kept open across polls (one node for the whole
//! session, where `supervisor status` makes one per call), and what it learns when the stack
//! is not there.

use std::time::{Duration, Instant};

use iceoryx2::port::client::Client;
use tsm_wire::ipc::{self, ControlRequest, ControlResponse, LawCode, RequestKind};
use tsm_wire::stack::{create_node, list_stacks, node_alive, open_control, Ipc, StackError};

/// Why top cannot watch a stack.
#[derive(Debug, thiserror::Error)]
pub enum TopError {
    /// The NAME is not valid.
    #[error("{0}")]
    Name(#[from] ipc::InvalidStackName),
    /// No stack of that name on this machine.
    #[error("no stack named `{0}` is running on this machine (see `supervisor list`)")]
    NoSuchStack(String),
    /// Its files belong to another user.
    #[error("stack `{name}` belongs to another user (uid {uid}): top watches the stacks of its own user; run it as that user")]
    OtherUser {
        /// Stack.
        name: String,
        /// The owner's uid.
        uid: u32,
    },
    /// Any other iceoryx2 failure.
    #[error("{0}")]
    Stack(StackError),
    /// The request could not be sent.
    #[error("cannot send a request to `{name}`: {detail}")]
    Send {
        /// Stack.
        name: String,
        /// The iceoryx2 error.
        detail: String,
    },
    /// No answer in time (the supervisor is busy writing its outputs, or has died).
    #[error("stack `{0}` does not answer")]
    NoAnswer(String),
    /// The terminal could not be set up.
    #[error("cannot set up the terminal: {0} (top needs one; `--once` prints a frame without)")]
    Terminal(std::io::Error),
}

/// What became of a stack that stopped answering.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Gone {
    /// Its services are gone: the run ended and its supervisor left.
    Ended,
    /// Its supervisor died and left its services behind.
    Died,
    /// It is still there, only slow (writing its outputs).
    Busy,
}

/// An open control client of stack `name`.
pub struct Link {
    name: String,
    // The client and the service live as long as the node they come from.
    client: Client<Ipc, ControlRequest, (), ControlResponse, ()>,
    _service: tsm_wire::stack::ControlService,
    _node: iceoryx2::node::Node<Ipc>,
}

impl Link {
    /// Opens stack `name`'s control service.
    pub fn open(name: &str) -> Result<Self, TopError> {
        ipc::validate_stack_name(name)?;
        let other = |e| owner_of(name).map_or(TopError::Stack(e), |uid| TopError::OtherUser { name: name.into(), uid });
        let node = create_node(name, &format!("top-{}", std::process::id())).map_err(other)?;
        let service = match open_control(&node, name) {
            Ok(s) => s,
            Err(StackError::NoSuchStack(_)) => return Err(absent(name)),
            Err(e) => return Err(other(e)),
        };
        let client = service
            .client_builder()
            .create()
            .map_err(|e| TopError::Send { name: name.into(), detail: format!("{e:?}") })?;
        Ok(Self { name: name.to_string(), client, _service: service, _node: node })
    }

    /// The stack's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Sends `kind` and waits up to `timeout` for the answer; a WATCH, STATUS or STOP is sent
    /// again every 250 ms meanwhile (in case the first met the server before it took this
    /// client's connection).
    pub fn ask(&self, kind: RequestKind, law: LawCode, timeout: Duration) -> Result<ControlResponse, TopError> {
        const RESEND: Duration = Duration::from_millis(250);
        let req = ControlRequest { kind, law };
        let repeatable = kind != RequestKind::SWITCH;
        let send = || {
            self.client.send_copy(req).map_err(|e| TopError::Send { name: self.name.clone(), detail: format!("{e:?}") })
        };
        let mut pending = send()?;
        let start = Instant::now();
        let mut sent_at = start;
        while start.elapsed() < timeout {
            if let Ok(Some(resp)) = pending.receive() {
                return Ok(*resp);
            }
            if repeatable && sent_at.elapsed() >= RESEND {
                pending = send()?;
                sent_at = Instant::now();
            }
            std::thread::sleep(Duration::from_micros(500));
        }
        Err(TopError::NoAnswer(self.name.clone()))
    }

    /// After a request went unanswered: whether the stack ended, died or is only slow.
    pub fn gone(&self) -> Gone {
        gone(&self.name)
    }
}

/// Whether stack `name` ended, died or is still there.
pub fn gone(name: &str) -> Gone {
    let listed = list_stacks().map(|s| s.iter().any(|n| n == name)).unwrap_or(true);
    if !listed {
        return Gone::Ended;
    }
    match node_alive(name, "supervisor") {
        Some(false) => Gone::Died,
        None => Gone::Ended,
        Some(true) => Gone::Busy,
    }
}

/// The error for a NAME with no control service: another user's stacks, or none.
fn absent(name: &str) -> TopError {
    match owner_of(name) {
        Some(uid) => TopError::OtherUser { name: name.into(), uid },
        None => TopError::NoSuchStack(name.into()),
    }
}

/// The uid that owns iceoryx2's root directory when it is another user's and closed to this
/// one: every stack's services live there, so a stack there is that user's.
pub fn owner_of(_name: &str) -> Option<u32> {
    use std::os::unix::fs::MetadataExt;
    // SAFETY: geteuid has no preconditions.
    let ours = unsafe { libc::geteuid() };
    let root = iceoryx_root();
    let meta = std::fs::metadata(&root).ok()?;
    let services = std::ffi::CString::new(root.join("services").into_os_string().into_encoded_bytes()).ok()?;
    // SAFETY: a valid C string.
    let open = unsafe { libc::access(services.as_ptr(), libc::R_OK | libc::X_OK) } == 0;
    (meta.uid() != ours && !open).then_some(meta.uid())
}

/// iceoryx2's root directory under the configuration every tsm-rt process uses.
fn iceoryx_root() -> std::path::PathBuf {
    let c = tsm_wire::stack::iox_config();
    std::path::PathBuf::from(c.global.root_path().to_string())
}
