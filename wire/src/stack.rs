//! The iceoryx2 services of one stack: created by the supervisor, opened (with retry) by the
//! children, always with the same settings.

use std::time::{Duration, Instant};

use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder, NodeState, NodeView};
use iceoryx2::prelude::{CallbackProgression, NodeName, ServiceName, SignalHandlingMode};
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError};
use iceoryx2::service::builder::publish_subscribe::{PublishSubscribeCreateError, PublishSubscribeOpenError};
use iceoryx2::service::builder::request_response::{RequestResponseCreateError, RequestResponseOpenError};
use iceoryx2::service::port_factory::{event, publish_subscribe, request_response, PortFactory as _};
use iceoryx2::service::Service as _;

use crate::ipc::{
    ControlRequest, ControlResponse, ControllerCommand, Diagnostics, Heartbeat, Lifecycle, PlantCommand, ServiceNames,
    StateSample, TickRecord, TorqueSample, RECORD_BUFFER,
};

/// The iceoryx2 service flavour of the stack (inter-process).
pub type Ipc = iceoryx2::service::ipc::Service;

/// A publish-subscribe port factory of the stack.
pub type PubSub<T> = publish_subscribe::PortFactory<Ipc, T, ()>;

/// An event port factory of the stack.
pub type Event = event::PortFactory<Ipc>;

/// How many ticks `plant-proc` lets pass between two notifications of the records event (and
/// after its last record): a quarter of the record buffer, so that a supervisor asleep for its
/// whole drain interval is woken before the buffer fills, at any rate. A notification is one
/// syscall; at most one per this many ticks keeps it off the hot path's cost.
pub const RECORDS_NOTIFY_EVERY: u64 = (RECORD_BUFFER / 4) as u64;

/// The control (request-response) port factory.
pub type ControlService = request_response::PortFactory<Ipc, ControlRequest, (), ControlResponse, ()>;

/// What can go wrong setting up a stack's IPC.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StackError {
    /// A stack of this name is already running.
    #[error("a stack named `{0}` is already running on this machine (see `supervisor list`)")]
    NameInUse(String),
    /// No stack of this name is running.
    #[error("no stack named `{0}` is running on this machine (see `supervisor list`)")]
    NoSuchStack(String),
    /// The peer was built with different sample types.
    #[error("service `{service}` carries `{theirs}` but this build sends `{ours}`: the processes were built from different versions of tsm-rt or another implementation uses other sample types")]
    IncompatibleTypes {
        /// The service.
        service: String,
        /// This build's type name.
        ours: String,
        /// The type name the existing service was created with.
        theirs: String,
    },
    /// Shared memory ran out (a full /dev/shm, say).
    #[error("not enough shared memory for {service}: {detail} (free some: `df -h /dev/shm`)")]
    OutOfMemory {
        /// The service.
        service: String,
        /// The iceoryx2 error.
        detail: String,
    },
    /// A port (publisher, subscriber, server) could not be made: a set-up error.
    #[error("cannot create the {port} of `{service}`: {detail}")]
    Port {
        /// Which port.
        port: &'static str,
        /// The service.
        service: String,
        /// The iceoryx2 error.
        detail: String,
    },
    /// Any other iceoryx2 failure.
    #[error("iceoryx2: {what}: {detail}")]
    Iox {
        /// What was being done.
        what: String,
        /// The iceoryx2 error.
        detail: String,
    },
}

/// The [`StackError::Port`] of a failed port creation on `service`.
pub fn port_error<'a, E: core::fmt::Debug>(port: &'static str, service: &'a str) -> impl FnOnce(E) -> StackError + 'a {
    move |e| StackError::Port { port, service: service.to_string(), detail: format!("{e:?}") }
}

fn iox(what: impl Into<String>) -> impl FnOnce(String) -> StackError {
    move |detail| StackError::Iox { what: what.into(), detail }
}

/// The iceoryx2 configuration every tsm-rt process uses: the built-in defaults, so that no
/// configuration file is looked up (and no warning printed) and all processes agree.
pub fn iox_config() -> Config {
    Config::default()
}

/// Sets iceoryx2's process-wide configuration to [`iox_config`] (iceoryx2 falls back to it while
/// cleaning up dead nodes; without this it searches for config files and warns on stderr).
fn init_global_config() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        use iceoryx2::prelude::{FilePath, SemanticString};
        let Ok(text) = toml::to_string(&iox_config()) else { return };
        let path = std::env::temp_dir().join(format!("tsm-rt-iceoryx2-{}.toml", std::process::id()));
        if std::fs::write(&path, text).is_ok() {
            if let Some(p) = path.to_str().and_then(|p| FilePath::new(p.as_bytes()).ok()) {
                let _ = Config::setup_global_config_from_file(&p);
            }
            let _ = std::fs::remove_file(&path);
        }
    });
}

/// Space that one stack needs in /dev/shm, bytes (dominated by the record and diagnostics
/// buffers, as deep as each other).
pub fn shm_bytes_needed<const N: usize>() -> u64 {
    let record = std::mem::size_of::<TickRecord<N>>() as u64 + 64;
    let diagnostics = std::mem::size_of::<crate::ipc::Diagnostics<N>>() as u64 + 64;
    (RECORD_BUFFER as u64 + 64) * (record + diagnostics) + 16 * 1024 * 1024
}

/// Checks that /dev/shm has room for a stack (a full /dev/shm would otherwise surface as a
/// SIGBUS on first touch of a segment).
pub fn check_shm_space<const N: usize>() -> Result<(), StackError> {
    let path = std::ffi::CString::new("/dev/shm").expect("no NUL");
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: valid C string and out-pointer.
    if unsafe { libc::statvfs(path.as_ptr(), &mut st) } != 0 {
        return Ok(()); // No /dev/shm to check: let iceoryx2 report what it finds.
    }
    let free = st.f_bavail as u64 * st.f_frsize as u64;
    let need = shm_bytes_needed::<N>();
    if free < need {
        return Err(StackError::OutOfMemory {
            service: "the stack".into(),
            detail: format!(
                "/dev/shm has {:.1} MiB free, a stack needs about {:.1} MiB",
                free as f64 / 1048576.0,
                need as f64 / 1048576.0
            ),
        });
    }
    Ok(())
}

/// Creates a node named `tsm-rt/<stack>/<role>` (dead nodes of crashed processes are cleaned
/// up on the way). Signal handling is left to the process.
pub fn create_node(stack: &str, role: &str) -> Result<Node<Ipc>, StackError> {
    create_node_of::<Ipc>(stack, role)
}

/// [`create_node`] of another iceoryx2 service flavour (`ipc_threadsafe`, whose ports may be
/// used from several threads; it meets [`Ipc`] processes on the same services).
pub fn create_node_of<S: iceoryx2::service::Service>(stack: &str, role: &str) -> Result<Node<S>, StackError> {
    init_global_config();
    let name = NodeName::new(&format!("tsm-rt/{stack}/{role}")).map_err(|e| iox("node name")(format!("{e:?}")))?;
    // Two processes that make the first nodes of a fresh iceoryx2 root at once (a host's
    // link-proc and controller-proc started together on an empty /tmp/iceoryx2) can race in
    // creating its directories; the loser sees `InternalError` (seen in the two-host stranger
    // test). Such a failure is retried a few times; every other failure is final.
    let mut attempts = 0;
    loop {
        match NodeBuilder::new()
            .name(&name)
            .config(&iox_config())
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<S>()
        {
            Ok(node) => return Ok(node),
            Err(iceoryx2::node::NodeCreationFailure::InternalError) if attempts < 5 => {
                attempts += 1;
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            Err(e) => return Err(iox("create node")(format!("{e:?}"))),
        }
    }
}

fn service_name(s: &str) -> Result<ServiceName, StackError> {
    ServiceName::new(s).map_err(|e| iox(format!("service name {s}"))(format!("{e:?}")))
}

/// How the supervisor creates a publish-subscribe service (the first creator fixes the
/// settings; the others open it as it is).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ServiceQos {
    /// `max_publishers`.
    pub max_publishers: usize,
    /// `max_subscribers`.
    pub max_subscribers: usize,
    /// `max_nodes`.
    pub max_nodes: usize,
    /// `history_size` (samples a late subscriber gets on connecting).
    pub history_size: usize,
    /// `subscriber_max_buffer_size` (samples a subscriber holds before overflow).
    pub subscriber_max_buffer_size: usize,
    /// `subscriber_max_borrowed_samples`: samples one subscriber may hold received and not yet
    /// released; one more `receive()` fails with `ExceedsMaxBorrows`.
    pub subscriber_max_borrowed_samples: usize,
    /// `enable_safe_overflow`: a full buffer drops its oldest sample (true) instead of applying
    /// the publisher's backpressure strategy (false).
    pub safe_overflow: bool,
}

const fn qos(subscriber_max_buffer_size: usize, safe_overflow: bool) -> ServiceQos {
    ServiceQos {
        max_publishers: 2,
        max_subscribers: 4,
        max_nodes: 8,
        history_size: 0,
        subscriber_max_buffer_size,
        subscriber_max_borrowed_samples: 2,
        safe_overflow,
    }
}

/// Every publish-subscribe service of a stack: (name after `tsm-rt/NAME/`, who publishes →
/// who subscribes, settings). The builder below and `supervisor wire` both read this table.
pub const SERVICE_QOS: [(&str, &str, ServiceQos); 7] = [
    ("state", "plant-proc → controller", qos(4, true)),
    ("torque", "controller → plant-proc", qos(4, true)),
    ("diagnostics", "controller-proc → supervisor (optional)", qos(RECORD_BUFFER, true)),
    ("record", "plant-proc → supervisor", qos(RECORD_BUFFER, false)),
    ("plant-cmd", "supervisor → plant-proc", qos(16, false)),
    ("controller-cmd", "supervisor → controller-proc", qos(64, false)),
    ("lifecycle", "plant-proc, controller-proc → supervisor", qos(16, false)),
];

fn qos_of(service: &str) -> ServiceQos {
    SERVICE_QOS.iter().find(|(s, _, _)| *s == service).map(|(_, _, q)| *q).expect("every service is in SERVICE_QOS")
}

/// What the torque and state services show of the controller: its ports, and whether a node
/// holding its torque publisher has died (kill -9 leaves the port registered until clean-up).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ControllerPeer {
    /// Subscribers of the state service (the controller's).
    pub state_subscribers: usize,
    /// Publishers of the torque service (the controller's).
    pub torque_publishers: usize,
    /// A node that holds a torque publisher is dead.
    pub dead: bool,
}

impl ControllerPeer {
    /// Whether a controller is there: it subscribes to the state and publishes torques.
    pub fn ready(&self) -> bool {
        self.state_subscribers > 0 && self.torque_publishers > 0 && !self.dead
    }
}

/// All the services of one stack of an `N`-joint arm.
pub struct StackServices<const N: usize> {
    /// Names.
    pub names: ServiceNames,
    /// Plant → controller.
    pub state: PubSub<StateSample<N>>,
    /// Controller → plant.
    pub torque: PubSub<TorqueSample<N>>,
    /// Plant → supervisor.
    pub record: PubSub<TickRecord<N>>,
    /// Supervisor → plant.
    pub plant_cmd: PubSub<PlantCommand>,
    /// Supervisor → controller.
    pub controller_cmd: PubSub<ControllerCommand>,
    /// Children → supervisor.
    pub lifecycle: PubSub<Lifecycle>,
    /// controller-proc → supervisor (optional for other controllers).
    pub diagnostics: PubSub<Diagnostics<N>>,
    /// CLI → supervisor (supervisor and CLI only).
    pub control: Option<ControlService>,
    /// plant-proc → supervisor: "records are waiting" (the event service beside `record`, of
    /// the same name), notified every [`RECORDS_NOTIFY_EVERY`] ticks and after the last record.
    pub records_event: Event,
}

/// What an iceoryx2 service create or open error means for a stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Failure {
    /// The service exists already (create).
    AlreadyExists,
    /// The service does not exist (open).
    DoesNotExist,
    /// The service exists with other payload types (open).
    IncompatibleTypes,
    /// Anything else.
    Other,
}

/// The iceoryx2 service-builder errors, sorted into [`Failure`]s by variant.
trait ServiceError: core::fmt::Debug {
    /// What the error means for a stack.
    fn failure(&self) -> Failure;
}

impl ServiceError for PublishSubscribeCreateError {
    fn failure(&self) -> Failure {
        match self {
            PublishSubscribeCreateError::AlreadyExists => Failure::AlreadyExists,
            _ => Failure::Other,
        }
    }
}

impl ServiceError for PublishSubscribeOpenError {
    fn failure(&self) -> Failure {
        match self {
            PublishSubscribeOpenError::DoesNotExist => Failure::DoesNotExist,
            PublishSubscribeOpenError::IncompatibleTypes => Failure::IncompatibleTypes,
            _ => Failure::Other,
        }
    }
}

impl ServiceError for EventCreateError {
    fn failure(&self) -> Failure {
        match self {
            EventCreateError::AlreadyExists => Failure::AlreadyExists,
            _ => Failure::Other,
        }
    }
}

impl ServiceError for EventOpenError {
    fn failure(&self) -> Failure {
        match self {
            EventOpenError::DoesNotExist => Failure::DoesNotExist,
            _ => Failure::Other,
        }
    }
}

impl ServiceError for RequestResponseCreateError {
    fn failure(&self) -> Failure {
        match self {
            RequestResponseCreateError::AlreadyExists => Failure::AlreadyExists,
            _ => Failure::Other,
        }
    }
}

impl ServiceError for RequestResponseOpenError {
    fn failure(&self) -> Failure {
        match self {
            RequestResponseOpenError::DoesNotExist => Failure::DoesNotExist,
            RequestResponseOpenError::IncompatibleRequestOrResponseType => Failure::IncompatibleTypes,
            _ => Failure::Other,
        }
    }
}

/// How an open or create of `service` failed, in the words of [`StackError`].
fn classify(stack: &str, service: &str, ours: &str, e: &impl ServiceError) -> StackError {
    match e.failure() {
        Failure::AlreadyExists => StackError::NameInUse(stack.to_string()),
        Failure::IncompatibleTypes => {
            let theirs = existing_payload_type(service).unwrap_or_else(|| "another type".into());
            StackError::IncompatibleTypes { service: service.to_string(), ours: ours.to_string(), theirs }
        }
        Failure::DoesNotExist => StackError::NoSuchStack(stack.to_string()),
        Failure::Other => StackError::Iox { what: format!("service {service}"), detail: format!("{e:?}") },
    }
}

/// Creates (`create`) or opens the publish-subscribe service `name` of stack `stack` with
/// payload `T` and the settings `q` (a create only; an open takes the creator's).
fn pubsub<T>(node: &Node<Ipc>, stack: &str, name: &str, q: ServiceQos, create: bool) -> Result<PubSub<T>, StackError>
where
    T: core::fmt::Debug + iceoryx2::prelude::ZeroCopySend + 'static,
{
    let sn = service_name(name)?;
    let builder = node.service_builder(&sn).publish_subscribe::<T>();
    // SAFETY: `type_name` is only unsafe to implement; calling it is fine.
    let ours = unsafe { <T as iceoryx2::prelude::ZeroCopySend>::type_name() };
    if create {
        builder
            .max_publishers(q.max_publishers)
            .max_subscribers(q.max_subscribers)
            .max_nodes(q.max_nodes)
            .history_size(q.history_size)
            .subscriber_max_buffer_size(q.subscriber_max_buffer_size)
            .subscriber_max_borrowed_samples(q.subscriber_max_borrowed_samples)
            .enable_safe_overflow(q.safe_overflow)
            .create()
            .map_err(|e| classify(stack, name, ours, &e))
    } else {
        builder.open().map_err(|e| classify(stack, name, ours, &e))
    }
}

impl<const N: usize> StackServices<N> {
    fn build(node: &Node<Ipc>, stack: &str, create: bool, with_control: bool) -> Result<Self, StackError> {
        let names = ServiceNames::of(stack);
        // The control service is created first: it is what `list` and the CLI look for, and
        // its AlreadyExists is the clearest "name in use".
        let control = if with_control {
            let sn = service_name(&names.control)?;
            let b = node.service_builder(&sn).request_response::<ControlRequest, ControlResponse>();
            let ours = core::any::type_name::<ControlRequest>();
            Some(if create {
                b.max_clients(16)
                    .max_servers(1)
                    .max_nodes(24)
                    .create()
                    .map_err(|e| classify(stack, &names.control, ours, &e))?
            } else {
                b.open().map_err(|e| classify(stack, &names.control, ours, &e))?
            })
        } else {
            None
        };
        let state = pubsub::<StateSample<N>>(node, stack, &names.state, qos_of("state"), create)?;
        let torque = pubsub::<TorqueSample<N>>(node, stack, &names.torque, qos_of("torque"), create)?;
        let diagnostics = pubsub::<Diagnostics<N>>(node, stack, &names.diagnostics, qos_of("diagnostics"), create)?;
        let record = pubsub::<TickRecord<N>>(node, stack, &names.record, qos_of("record"), create)?;
        let plant_cmd = pubsub::<PlantCommand>(node, stack, &names.plant_cmd, qos_of("plant-cmd"), create)?;
        let controller_cmd =
            pubsub::<ControllerCommand>(node, stack, &names.controller_cmd, qos_of("controller-cmd"), create)?;
        let lifecycle = pubsub::<Lifecycle>(node, stack, &names.lifecycle, qos_of("lifecycle"), create)?;
        let records_event = {
            let sn = service_name(&names.record)?;
            let b = node.service_builder(&sn).event();
            if create {
                b.max_notifiers(2)
                    .max_listeners(2)
                    .max_nodes(8)
                    .create()
                    .map_err(|e| classify(stack, &names.record, "event", &e))?
            } else {
                b.open().map_err(|e| classify(stack, &names.record, "event", &e))?
            }
        };
        Ok(Self {
            names,
            state,
            torque,
            record,
            plant_cmd,
            controller_cmd,
            lifecycle,
            diagnostics,
            control,
            records_event,
        })
    }

    /// What the services show of the controller (ports and a dead node), from iceoryx2's
    /// dynamic configuration: no message of tsm-rt's own is needed.
    pub fn controller_peer(&self) -> ControllerPeer {
        let torque = self.torque.dynamic_config();
        let mut publisher_nodes = [None; 8];
        let mut n = 0;
        torque.list_publishers(|p| {
            if n < publisher_nodes.len() {
                publisher_nodes[n] = Some(p.node_id);
                n += 1;
            }
            CallbackProgression::Continue
        });
        let mut dead = false;
        let _ = self.torque.nodes(|state| {
            if let NodeState::Dead(v) = &state {
                if publisher_nodes.iter().flatten().any(|id| id == v.id()) {
                    dead = true;
                }
            }
            CallbackProgression::Continue
        });
        ControllerPeer {
            state_subscribers: self.state.dynamic_config().number_of_subscribers(),
            torque_publishers: torque.number_of_publishers(),
            dead,
        }
    }

    /// Whether a controller publishes diagnostics.
    pub fn diagnostics_published(&self) -> bool {
        self.diagnostics.dynamic_config().number_of_publishers() > 0
    }

    /// Creates every service of stack `stack` (the supervisor's job), after checking that
    /// /dev/shm has room for them.
    pub fn create(node: &Node<Ipc>, stack: &str) -> Result<Self, StackError> {
        check_shm_space::<N>()?;
        Self::build(node, stack, true, true)
    }

    /// Opens the services of stack `stack`, retrying while they do not exist yet, up to
    /// `timeout` (children start while the supervisor may still be creating them).
    pub fn open(node: &Node<Ipc>, stack: &str, timeout: Duration) -> Result<Self, StackError> {
        check_shm_space::<N>()?;
        let start = Instant::now();
        loop {
            match Self::build(node, stack, false, false) {
                Err(StackError::NoSuchStack(_)) if start.elapsed() < timeout => {
                    std::thread::sleep(Duration::from_millis(5));
                }
                other => return other,
            }
        }
    }
}

/// The payload type name an existing publish-subscribe service was created with.
fn existing_payload_type(service: &str) -> Option<String> {
    use iceoryx2::service::static_config::messaging_pattern::MessagingPattern;
    let mut found = None;
    let _ = Ipc::list(&iox_config(), |details| {
        // An event service may have the same name (a link's notification beside its samples).
        if details.static_details.name().as_str() == service {
            if let MessagingPattern::PublishSubscribe(p) = details.static_details.messaging_pattern() {
                found = Some(p.message_type_details().payload.type_name().to_string());
                return CallbackProgression::Stop;
            }
        }
        CallbackProgression::Continue
    });
    found
}

/// The settings the supervisor creates the heartbeat service with (two hosts only; not one of
/// the [`SERVICE_QOS`] of every stack).
pub const HEARTBEAT_QOS: ServiceQos = qos(16, true);

/// Creates (the supervisor, `create`) or opens the heartbeat service of stack `stack`.
pub fn heartbeat_service(node: &Node<Ipc>, stack: &str, create: bool) -> Result<PubSub<Heartbeat>, StackError> {
    pubsub::<Heartbeat>(node, stack, &ServiceNames::of(stack).heartbeat, HEARTBEAT_QOS, create)
}

/// The services a controller uses, opened on its own host: there all of the stack's, or, on
/// a host joined to the plant's by a link (`controller-proc --remote`), only those the link
/// mirrors (state, torque, controller-cmd, diagnostics, lifecycle, heartbeat).
pub struct ControllerServices<const N: usize> {
    /// Names.
    pub names: ServiceNames,
    /// Plant → controller.
    pub state: PubSub<StateSample<N>>,
    /// Controller → plant.
    pub torque: PubSub<TorqueSample<N>>,
    /// Supervisor → controller.
    pub controller_cmd: PubSub<ControllerCommand>,
    /// Children → supervisor.
    pub lifecycle: PubSub<Lifecycle>,
    /// controller-proc → supervisor.
    pub diagnostics: PubSub<Diagnostics<N>>,
    /// Remote controller → supervisor (remote only).
    pub heartbeat: Option<PubSub<Heartbeat>>,
}

impl<const N: usize> From<StackServices<N>> for ControllerServices<N> {
    fn from(s: StackServices<N>) -> Self {
        Self {
            names: s.names,
            state: s.state,
            torque: s.torque,
            controller_cmd: s.controller_cmd,
            lifecycle: s.lifecycle,
            diagnostics: s.diagnostics,
            heartbeat: None,
        }
    }
}

impl<const N: usize> ControllerServices<N> {
    fn build_remote(node: &Node<Ipc>, stack: &str) -> Result<Self, StackError> {
        let names = ServiceNames::of(stack);
        let state = pubsub::<StateSample<N>>(node, stack, &names.state, qos_of("state"), false)?;
        let torque = pubsub::<TorqueSample<N>>(node, stack, &names.torque, qos_of("torque"), false)?;
        let diagnostics = pubsub::<Diagnostics<N>>(node, stack, &names.diagnostics, qos_of("diagnostics"), false)?;
        let controller_cmd =
            pubsub::<ControllerCommand>(node, stack, &names.controller_cmd, qos_of("controller-cmd"), false)?;
        let lifecycle = pubsub::<Lifecycle>(node, stack, &names.lifecycle, qos_of("lifecycle"), false)?;
        let heartbeat = Some(heartbeat_service(node, stack, false)?);
        Ok(Self { names, state, torque, controller_cmd, lifecycle, diagnostics, heartbeat })
    }

    /// Opens the mirrors of stack `stack`'s services on a controller's host, retrying while
    /// they do not exist yet (the link mirrors them once it has met the plant's side), up to
    /// `timeout`. A mirror of other sample types (a plant built for another arm or another
    /// version) is [`StackError::IncompatibleTypes`].
    pub fn open_remote(node: &Node<Ipc>, stack: &str, timeout: Duration) -> Result<Self, StackError> {
        let start = Instant::now();
        loop {
            match Self::build_remote(node, stack) {
                Err(StackError::NoSuchStack(_)) if start.elapsed() < timeout => {
                    std::thread::sleep(Duration::from_millis(5));
                }
                other => return other,
            }
        }
    }
}

/// The notifier of the event that wakes this host's `link-proc` (`tsm-rt/NAME/link-wake`,
/// created by it), opened with retry up to `timeout`: a process notifies it after each
/// publish that should cross (`--link-wake`).
pub fn link_wake_notifier(
    node: &Node<Ipc>,
    stack: &str,
    timeout: Duration,
) -> Result<iceoryx2::port::notifier::Notifier<Ipc>, StackError> {
    let names = ServiceNames::of(stack);
    let sn = service_name(&names.link_wake)?;
    let start = Instant::now();
    let service = loop {
        match node.service_builder(&sn).event().open() {
            Ok(s) => break s,
            Err(EventOpenError::DoesNotExist) if start.elapsed() < timeout => {
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(EventOpenError::DoesNotExist) => {
                return Err(StackError::Iox {
                    what: format!("service {}", names.link_wake),
                    detail: "no link-proc of this stack runs on this host (start it first, or drop --link-wake)".into(),
                })
            }
            Err(e) => return Err(classify(stack, &names.link_wake, "event", &e)),
        }
    };
    service.notifier_builder().create().map_err(port_error("notifier", &names.link_wake))
}

/// Notifiers of a stack's `link-wake` event at most (the plant's, the controller's, the
/// supervisor's, the link's own, and restarts).
pub const LINK_WAKE_MAX_NOTIFIERS: usize = 8;
/// Listeners of a stack's `link-wake` event at most (the link's sender).
pub const LINK_WAKE_MAX_LISTENERS: usize = 2;
/// Nodes on a stack's `link-wake` event at most.
pub const LINK_WAKE_MAX_NODES: usize = 16;

/// The notifier of stack `stack`'s `link-wake` event, which it creates when it does not exist
/// yet (with the link's own settings, so that whichever of the two comes first makes it): the
/// plant host's supervisor notifies it after each controller command, so that this host's link
/// carries the command at once (`link-proc --plant`'s sender, or plant-proc's own while its
/// loop does not run).
pub fn link_wake_event_notifier(
    node: &Node<Ipc>,
    stack: &str,
) -> Result<
    (iceoryx2::service::port_factory::event::PortFactory<Ipc>, iceoryx2::port::notifier::Notifier<Ipc>),
    StackError,
> {
    let names = ServiceNames::of(stack);
    let sn = service_name(&names.link_wake)?;
    let service = node
        .service_builder(&sn)
        .event()
        .max_notifiers(LINK_WAKE_MAX_NOTIFIERS)
        .max_listeners(LINK_WAKE_MAX_LISTENERS)
        .max_nodes(LINK_WAKE_MAX_NODES)
        .open_or_create()
        .map_err(|e| iox(format!("event service {}", names.link_wake))(format!("{e:?}")))?;
    let notifier = service.notifier_builder().create().map_err(port_error("notifier", &names.link_wake))?;
    Ok((service, notifier))
}

/// The link's sending in the process itself: a bridge that runs inside the process (see
/// `controller-proc --link-peer`) puts every sample waiting on the services that cross on the
/// network, from the calling thread, and returns how many it could not put. `tsm-wire` knows
/// nothing of the transport; the process hands its bridge in as this.
pub type SendWaiting = Box<dyn Fn() -> u64>;

/// How a process hands what it published to the link.
// One a process, made once: the notifier stays inline (no pointer to follow on each publish).
#[allow(clippy::large_enum_variant)]
enum Wake {
    /// No link on this host (one host, or a foreign link that polls).
    None,
    /// This host's `link-proc`: its `link-wake` event, one syscall a publish.
    Event(iceoryx2::port::notifier::Notifier<Ipc>),
    /// The link inside this process: its send, on this thread.
    InProcess(SendWaiting),
}

/// The wake-up of this host's link as a child process holds it: the notifier of
/// `link-proc`'s event when the process was started with `--link-wake`, the in-process
/// bridge's send when the link runs inside the process ([`LinkWake::in_process`]), nothing
/// otherwise. Called after a publish that should cross; a notify or a put that fails (a
/// link-proc gone, a Zenoh queue full) is counted, not lost.
pub struct LinkWake {
    wake: Wake,
    failed: core::cell::Cell<u64>,
}

impl LinkWake {
    /// With `enabled`, the notifier of stack `stack`'s link-wake event (see
    /// [`link_wake_notifier`]); without, a wake that does nothing.
    pub fn open(node: &Node<Ipc>, stack: &str, enabled: bool, timeout: Duration) -> Result<Self, StackError> {
        let wake = if enabled { Wake::Event(link_wake_notifier(node, stack, timeout)?) } else { Wake::None };
        Ok(Self { wake, failed: core::cell::Cell::new(0) })
    }

    /// The link inside this process: each [`notify`](Self::notify) calls `send` on the
    /// caller's thread, which puts what waits on the network (no other thread is woken).
    pub fn in_process(send: SendWaiting) -> Self {
        Self { wake: Wake::InProcess(send), failed: core::cell::Cell::new(0) }
    }

    /// Wakes the link, if there is one; with the link in this process, sends what waits.
    #[inline]
    pub fn notify(&self) {
        match &self.wake {
            Wake::None => {}
            Wake::Event(n) => {
                if n.notify().is_err() {
                    self.failed.set(self.failed.get() + 1);
                }
            }
            Wake::InProcess(send) => {
                let failed = send();
                if failed > 0 {
                    self.failed.set(self.failed.get() + failed);
                }
            }
        }
    }

    /// Notifies that iceoryx2 refused, or samples the in-process link could not put.
    pub fn failed(&self) -> u64 {
        self.failed.get()
    }

    /// Whether the link runs inside this process.
    pub fn is_in_process(&self) -> bool {
        matches!(self.wake, Wake::InProcess(_))
    }
}

/// Opens the control service of stack `stack` for a CLI verb.
pub fn open_control(node: &Node<Ipc>, stack: &str) -> Result<ControlService, StackError> {
    let names = ServiceNames::of(stack);
    let sn = service_name(&names.control)?;
    node.service_builder(&sn)
        .request_response::<ControlRequest, ControlResponse>()
        .open()
        .map_err(|e| classify(stack, &names.control, core::any::type_name::<ControlRequest>(), &e))
}

/// Liveness of the node `tsm-rt/<stack>/<role>`: `Some(true)` alive, `Some(false)` dead (its
/// process died without cleaning up), `None` not found.
pub fn node_alive(stack: &str, role: &str) -> Option<bool> {
    let wanted = format!("tsm-rt/{stack}/{role}");
    let mut found = None;
    let _ = Node::<Ipc>::list(&iox_config(), |state| {
        let (alive, details) = match &state {
            NodeState::Alive(v) => (true, v.details().clone()),
            NodeState::Dead(v) => (false, v.details().clone()),
            _ => return CallbackProgression::Continue,
        };
        if details.is_some_and(|d| d.name().as_str() == wanted) {
            found = Some(found.unwrap_or(false) || alive);
        }
        CallbackProgression::Continue
    });
    found
}

/// Names of the stacks whose control service exists on this machine.
pub fn list_stacks() -> Result<Vec<String>, StackError> {
    let mut out = Vec::new();
    Ipc::list(&iox_config(), |details| {
        let name = details.static_details.name().to_string();
        if let Some(stack) = ServiceNames::stack_of_control(&name) {
            out.push(stack.to_string());
        }
        CallbackProgression::Continue
    })
    .map_err(|e| iox("list services")(format!("{e:?}")))?;
    out.sort();
    out.dedup();
    Ok(out)
}
