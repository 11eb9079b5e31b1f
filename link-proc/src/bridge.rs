//! The bridge: the crossing services of one stack ([`CROSSING`]) carried over Zenoh's
//! publisher and subscriber API, one key expression per service (`tsm-rt/NAME/state`, ...),
//! each sample as its payload's bytes.
//!
//! On each host, for the services that leave it, a sender thread waits in an iceoryx2 WaitSet
//! on the `link-wake` event (which the stack's processes notify after each publish that
//! should cross) and, when woken, takes every waiting sample from its subscriber on each such
//! service and puts it on the service's Zenoh publisher at once: express (never batched),
//! real-time priority, the congestion control of [`CROSSING`]. For the services that arrive,
//! a Zenoh subscriber's callback (on Zenoh's receiving thread) loans a sample from the link's
//! publisher on the service, copies the bytes in, sends it, and notifies the event service of
//! the same name, so that a process may wait for it in a WaitSet instead of polling. Nothing
//! runs on a period. A process that runs the bridge itself ([`crate::inprocess`]) calls
//! [`Bridge::send_waiting`] from its own thread after each publish; on the plant's host a
//! sender thread of its own ([`Bridge::send_while_idle`]) carries what is published while its
//! loop does not run.
//!
//! The plant's host has the services already (its supervisor creates them before it starts
//! `link-proc --plant`): the link opens them with the types and settings their static
//! configuration holds, and answers the controller's host's query of
//! [`description_key`](crate::services::description_key) with them. The controller's host
//! asks until it is answered, then creates the services with exactly those types and
//! settings, so that a controller there opens them as it would on the plant's host, and one
//! built for other sample types is refused by iceoryx2 (`IncompatibleTypes`).
//!
//! The link's own iceoryx2 ports are of the `ipc_threadsafe` flavour (the same services as
//! the processes' `ipc` ports): Zenoh calls the callbacks from its own threads.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::node::Node;
use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::{CallbackProgression, ServiceName, SignalHandlingMode, WaitSetBuilder};
use iceoryx2::service::ipc_threadsafe;
use iceoryx2::service::marker::{CustomHeaderMarker, CustomPayloadMarker};
use iceoryx2::service::messaging_pattern::MessagingPattern;
use iceoryx2::service::static_config::message_type_details::{TypeDetail, TypeVariant};
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern as StaticPattern;
use iceoryx2::service::Service as _;
use iceoryx2::waitset::WaitSetRunResult;
use tsm_wire::stack::{create_node_of, iox_config, StackError};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait;

use crate::inprocess::Handoff;
use crate::services::{
    description_key, key_expr, Congestion, Crossing, Description, DescriptionError, Direction, ServiceDescription,
    Settings, TypeInfo, CROSSING, DESCRIPTION_VERSION,
};

/// The iceoryx2 flavour of the link's ports.
pub type Flavour = ipc_threadsafe::Service;
type Payload = [CustomPayloadMarker];
type Header = CustomHeaderMarker;
type RawService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Flavour, Payload, Header>;
type RawPublisher = iceoryx2::port::publisher::Publisher<Flavour, Payload, Header>;
type RawSubscriber = iceoryx2::port::subscriber::Subscriber<Flavour, Payload, Header>;

/// The host a link runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The plant's: the services exist; the link opens them and describes them.
    Plant,
    /// The controller's: the link creates the services as the plant's host describes them.
    Controller,
}

impl Side {
    /// Whether the samples of a service going `d` leave this host.
    pub fn sends(self, d: Direction) -> bool {
        matches!((self, d), (Side::Plant, Direction::ToController) | (Side::Controller, Direction::ToPlant))
    }
}

/// What can stop a link.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The iceoryx2 side could not be set up.
    #[error("iceoryx2: {0}")]
    Stack(#[from] StackError),
    /// The Zenoh session could not be opened (a bad or busy endpoint, a bad certificate).
    #[error("zenoh: cannot open the session: {0}")]
    Session(String),
    /// A Zenoh publisher, subscriber or queryable could not be declared.
    #[error("zenoh: {what}: {detail}")]
    Zenoh {
        /// What was being declared.
        what: String,
        /// Zenoh's error.
        detail: String,
    },
    /// An iceoryx2 service, port or wait set of the link could not be made.
    #[error("iceoryx2: {what}: {detail}")]
    Port {
        /// What was being made.
        what: String,
        /// The iceoryx2 error.
        detail: String,
    },
    /// A crossing service is missing on the plant's host.
    #[error("service `{0}` does not exist on this host (link-proc --plant runs beside the stack's supervisor, which creates it)")]
    NoService(String),
    /// The peer's description of the services cannot be used.
    #[error(transparent)]
    Description(#[from] DescriptionError),
    /// The plant's host did not answer the query of the services' description in time.
    #[error("stack {stack}: the plant's host did not describe its services within {waited:.1?} (is its supervisor running with --remote-controller, and the endpoint right?)")]
    PlantHostSilent {
        /// The stack.
        stack: String,
        /// How long the query was repeated.
        waited: Duration,
    },
}

fn port<E: core::fmt::Debug>(what: impl Into<String>) -> impl FnOnce(E) -> LinkError {
    let what = what.into();
    move |e| LinkError::Port { what, detail: format!("{e:?}") }
}

fn zenoh_err(what: impl Into<String>) -> impl FnOnce(zenoh::Error) -> LinkError {
    let what = what.into();
    move |e| LinkError::Zenoh { what, detail: e.to_string() }
}

/// Samples one crossing service moved, both ways counted where they happen.
#[derive(Debug, Default)]
pub struct ServiceCounts {
    /// Samples carried.
    pub carried: AtomicU64,
    /// Samples that could not be put on Zenoh, or loaned, or sent locally.
    pub failed: AtomicU64,
    /// Samples from the peer of the wrong size (refused, never published).
    pub refused: AtomicU64,
}

/// What a link moved, per crossing service (in [`CROSSING`]'s order).
#[derive(Debug, Default)]
pub struct Counts {
    /// One entry per crossing service.
    pub services: [ServiceCounts; CROSSING.len()],
}

impl Counts {
    /// One line for the log.
    pub fn describe(&self) -> String {
        CROSSING
            .iter()
            .zip(&self.services)
            .map(|(c, n)| {
                let (carried, failed, refused) = (
                    n.carried.load(Ordering::Relaxed),
                    n.failed.load(Ordering::Relaxed),
                    n.refused.load(Ordering::Relaxed),
                );
                let mut s = format!("{} {carried}", c.leaf);
                if failed + refused > 0 {
                    s.push_str(&format!(" ({failed} failed, {refused} refused)"));
                }
                s
            })
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// The `link-wake` event of a stack on this host: created by the link or by the plant host's
/// supervisor, whichever comes first (the stack's processes open it, `--link-wake`), with the sender's listener and a notifier that wakes the sender to
/// stop.
pub struct Wake {
    _service: iceoryx2::service::port_factory::event::PortFactory<Flavour>,
    listener: Listener<Flavour>,
    notifier: Notifier<Flavour>,
}

impl Wake {
    /// Creates the event of stack `stack` (or opens the one a previous link left).
    pub fn create(node: &Node<Flavour>, stack: &str) -> Result<Self, LinkError> {
        let name = tsm_wire::ipc::ServiceNames::of(stack).link_wake;
        let sn = ServiceName::new(&name).map_err(port("link-wake service name"))?;
        let service = node
            .service_builder(&sn)
            .event()
            .max_notifiers(tsm_wire::stack::LINK_WAKE_MAX_NOTIFIERS)
            .max_listeners(tsm_wire::stack::LINK_WAKE_MAX_LISTENERS)
            .max_nodes(tsm_wire::stack::LINK_WAKE_MAX_NODES)
            .open_or_create()
            .map_err(port(format!("event service {name}")))?;
        let listener = service.listener_builder().create().map_err(port("link-wake listener"))?;
        let notifier = service.notifier_builder().create().map_err(port("link-wake notifier"))?;
        Ok(Self { _service: service, listener, notifier })
    }

    /// Wakes the sender (to see a stop).
    pub fn notify(&self) {
        let _ = self.notifier.notify();
    }
}

fn type_info(t: &TypeDetail) -> TypeInfo {
    TypeInfo {
        slice: t.variant() == TypeVariant::Dynamic,
        name: t.type_name().to_string(),
        size: t.size(),
        alignment: t.alignment(),
    }
}

fn type_detail(leaf: &str, t: &TypeInfo) -> Result<TypeDetail, LinkError> {
    let variant = if t.slice { TypeVariant::Dynamic } else { TypeVariant::FixedSize };
    TypeDetail::__internal_new_from_parts(variant, &t.name, t.size, t.alignment)
        .map_err(port(format!("type name `{}` of service {leaf}", t.name)))
}

/// The crossing service `leaf` of stack `stack` as this host has it (its static
/// configuration).
fn describe_local(stack: &str, leaf: &str) -> Result<ServiceDescription, LinkError> {
    let name = key_expr(stack, leaf);
    let sn = ServiceName::new(&name).map_err(port("service name"))?;
    let details = Flavour::details(&sn, &iox_config(), MessagingPattern::PublishSubscribe)
        .map_err(port(format!("static configuration of {name}")))?
        .ok_or_else(|| LinkError::NoService(name.clone()))?;
    let StaticPattern::PublishSubscribe(p) = details.static_details.messaging_pattern() else {
        return Err(LinkError::NoService(name));
    };
    let t = p.message_type_details();
    let d = ServiceDescription {
        leaf: leaf.to_string(),
        payload: type_info(&t.payload),
        user_header: type_info(&t.user_header),
        settings: Settings {
            max_publishers: p.max_publishers(),
            max_subscribers: p.max_subscribers(),
            max_nodes: p.max_nodes(),
            history_size: p.history_size(),
            subscriber_max_buffer_size: p.subscriber_max_buffer_size(),
            subscriber_max_borrowed_samples: p.subscriber_max_borrowed_samples(),
            safe_overflow: p.has_safe_overflow(),
        },
    };
    d.check()?;
    Ok(d)
}

/// The description of stack `stack`'s crossing services on this (the plant's) host.
pub fn describe(stack: &str) -> Result<Description, LinkError> {
    let services = CROSSING.iter().map(|c| describe_local(stack, c.leaf)).collect::<Result<_, _>>()?;
    Ok(Description { version: DESCRIPTION_VERSION, stack: stack.to_string(), services })
}

/// Opens (`create` false: it must exist) or opens-or-creates the service `d` of stack
/// `stack` with the byte markers standing for its payload and user header.
fn raw_service(
    node: &Node<Flavour>,
    stack: &str,
    d: &ServiceDescription,
    create: bool,
) -> Result<RawService, LinkError> {
    let name = key_expr(stack, &d.leaf);
    let sn = ServiceName::new(&name).map_err(port("service name"))?;
    let payload = type_detail(&d.leaf, &d.payload)?;
    let header = type_detail(&d.leaf, &d.user_header)?;
    // SAFETY: the type details are those of this very service on the plant's host (its static
    // configuration, or the peer's description of it), checked by
    // `ServiceDescription::check`: one sized value a sample and an empty user header. The
    // byte markers stand for the real types; the link only copies whole payloads of that size.
    let builder = unsafe {
        node.service_builder(&sn)
            .publish_subscribe::<Payload>()
            .user_header::<Header>()
            .__internal_set_user_header_type_details(&header)
            .__internal_set_payload_type_details(&payload)
    };
    let r = if create {
        let s = d.settings;
        builder
            .max_publishers(s.max_publishers)
            .max_subscribers(s.max_subscribers)
            .max_nodes(s.max_nodes)
            .history_size(s.history_size)
            .subscriber_max_buffer_size(s.subscriber_max_buffer_size)
            .subscriber_max_borrowed_samples(s.subscriber_max_borrowed_samples)
            .enable_safe_overflow(s.safe_overflow)
            .open_or_create()
            .map_err(port(format!("service {name}")))
    } else {
        builder.open().map_err(port(format!("service {name}")))
    };
    r
}

/// A service whose samples arrive from the peer: the link's publisher on it and the event
/// it notifies after each sample.
struct Incoming {
    publisher: RawPublisher,
    notifier: Notifier<Flavour>,
    size: usize,
    counts: usize,
    _event: iceoryx2::service::port_factory::event::PortFactory<Flavour>,
    _service: RawService,
}

impl Incoming {
    fn open(
        node: &Node<Flavour>,
        stack: &str,
        d: &ServiceDescription,
        create: bool,
        index: usize,
    ) -> Result<Self, LinkError> {
        let service = raw_service(node, stack, d, create)?;
        let name = key_expr(stack, &d.leaf);
        // Never wait for a slow reader here: this runs on Zenoh's receiving thread. The
        // services of the round trip drop their oldest sample instead (safe overflow).
        let publisher = service
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(port(format!("publisher of {name}")))?;
        let sn = ServiceName::new(&name).map_err(port("service name"))?;
        let event =
            node.service_builder(&sn).event().open_or_create().map_err(port(format!("event service {name}")))?;
        let notifier = event.notifier_builder().create().map_err(port(format!("notifier of {name}")))?;
        Ok(Self { publisher, notifier, size: d.payload.size, counts: index, _event: event, _service: service })
    }

    /// Publishes one sample's bytes from the peer and notifies.
    fn deliver(&self, bytes: &[u8], counts: &Counts) {
        let n = &counts.services[self.counts];
        if bytes.len() != self.size {
            n.refused.fetch_add(1, Ordering::Relaxed);
            return;
        }
        // SAFETY: one element of the service's fixed-size payload (`ServiceDescription::check`).
        let Ok(mut sample) = (unsafe { self.publisher.loan_custom_payload(1) }) else {
            n.failed.fetch_add(1, Ordering::Relaxed);
            return;
        };
        let payload = sample.payload_mut();
        debug_assert_eq!(payload.len(), bytes.len());
        // SAFETY: the loan holds `size` bytes (one element of `size` bytes, as byte markers),
        // and `bytes` is exactly that long.
        let sample = unsafe {
            core::ptr::copy_nonoverlapping(bytes.as_ptr(), payload.as_mut_ptr().cast::<u8>(), bytes.len());
            sample.assume_init()
        };
        if sample.send().is_ok() {
            n.carried.fetch_add(1, Ordering::Relaxed);
        } else {
            n.failed.fetch_add(1, Ordering::Relaxed);
        }
        let _ = self.notifier.notify();
    }
}

/// A service whose samples leave this host: the link's subscriber on it and its Zenoh
/// publisher.
struct Outgoing {
    subscriber: RawSubscriber,
    publisher: zenoh::pubsub::Publisher<'static>,
    counts: usize,
    _service: RawService,
}

impl Outgoing {
    fn open(
        node: &Node<Flavour>,
        session: &zenoh::Session,
        stack: &str,
        d: &ServiceDescription,
        create: bool,
        c: &Crossing,
        index: usize,
    ) -> Result<Self, LinkError> {
        let service = raw_service(node, stack, d, create)?;
        let key = key_expr(stack, &d.leaf);
        let subscriber = service.subscriber_builder().create().map_err(port(format!("subscriber of {key}")))?;
        let publisher = session
            .declare_publisher(key.clone())
            .express(true)
            .priority(Priority::RealTime)
            .congestion_control(match c.congestion {
                Congestion::Drop => CongestionControl::Drop,
                Congestion::Block => CongestionControl::Block,
            })
            .wait()
            .map_err(zenoh_err(format!("publisher {key}")))?;
        Ok(Self { subscriber, publisher, counts: index, _service: service })
    }

    /// Puts every waiting sample on Zenoh; returns how many could not be taken or put.
    fn drain(&self, counts: &Counts) -> u64 {
        let n = &counts.services[self.counts];
        let mut failed = 0;
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    let p = sample.payload();
                    // SAFETY: the byte markers are one byte each, without padding: the payload
                    // is `p.len()` bytes.
                    let bytes = unsafe { core::slice::from_raw_parts(p.as_ptr().cast::<u8>(), p.len()) };
                    if self.publisher.put(bytes).wait().is_ok() {
                        n.carried.fetch_add(1, Ordering::Relaxed);
                    } else {
                        n.failed.fetch_add(1, Ordering::Relaxed);
                        failed += 1;
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    n.failed.fetch_add(1, Ordering::Relaxed);
                    failed += 1;
                    break;
                }
            }
        }
        failed
    }
}

/// How long one query of the plant's host's description waits for its answer.
pub const DESCRIPTION_QUERY: Duration = Duration::from_millis(500);

/// Asks the plant's host for the description of stack `stack` until it answers (or `stop`,
/// or `deadline` passes: [`LinkError::PlantHostSilent`]).
fn fetch_description(
    session: &zenoh::Session,
    stack: &str,
    stop: &AtomicBool,
    deadline: Option<Instant>,
) -> Result<Option<Description>, LinkError> {
    let key = description_key(stack);
    let mut waiting_logged = false;
    let start = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        if deadline.is_some_and(|d| Instant::now() >= d) {
            return Err(LinkError::PlantHostSilent { stack: stack.to_string(), waited: start.elapsed() });
        }
        let replies =
            session.get(key.clone()).timeout(DESCRIPTION_QUERY).wait().map_err(zenoh_err(format!("query {key}")))?;
        let mut answered = false;
        while let Ok(reply) = replies.recv() {
            if let Ok(sample) = reply.result() {
                return Description::parse(&sample.payload().to_bytes(), stack).map(Some).map_err(LinkError::from);
            }
            answered = true;
        }
        if !answered && !waiting_logged {
            tracing::info!("link-proc {stack}: waiting for the plant's host");
            waiting_logged = true;
        }
        // An answer that came too fast to wait for anything else (an error reply): not again
        // at once.
        if answered {
            std::thread::sleep(DESCRIPTION_QUERY);
        }
    }
    Ok(None)
}

/// A running bridge of one stack (the Zenoh declarations and the link's ports). Dropping it
/// undeclares everything.
pub struct Bridge {
    outgoing: Vec<Outgoing>,
    _incoming: Vec<zenoh::pubsub::Subscriber<()>>,
    _queryable: Option<zenoh::query::Queryable<()>>,
    /// What it moved.
    pub counts: Arc<Counts>,
    /// The description of the services it carries.
    pub description: Description,
}

impl Bridge {
    /// Sets up the bridge of stack `stack` on side `side` over `session`. On the controller's
    /// host this waits for the plant's host's description first; `Ok(None)`: `stop` came
    /// before it.
    pub fn open(
        node: &Node<Flavour>,
        session: &zenoh::Session,
        stack: &str,
        side: Side,
        stop: &AtomicBool,
    ) -> Result<Option<Self>, LinkError> {
        Self::open_until(node, session, stack, side, stop, None)
    }

    /// [`open`](Self::open), waiting for the plant's host's description only until
    /// `deadline` ([`LinkError::PlantHostSilent`] after it).
    pub fn open_until(
        node: &Node<Flavour>,
        session: &zenoh::Session,
        stack: &str,
        side: Side,
        stop: &AtomicBool,
        deadline: Option<Instant>,
    ) -> Result<Option<Self>, LinkError> {
        let description = match side {
            Side::Plant => describe(stack)?,
            Side::Controller => match fetch_description(session, stack, stop, deadline)? {
                Some(d) => d,
                None => return Ok(None),
            },
        };
        let create = side == Side::Controller;
        let counts = Arc::new(Counts::default());
        // The services that leave first, with their subscribers; then those that arrive. On
        // the controller's host a controller opens all of them and starts publishing only
        // once the last exists, so every subscriber of the link is there before its first
        // sample.
        let mut outgoing = Vec::new();
        for (i, c) in CROSSING.iter().enumerate().filter(|(_, c)| side.sends(c.direction)) {
            let d = description.service(c.leaf).expect("a checked description has every crossing service");
            outgoing.push(Outgoing::open(node, session, stack, d, create, c, i)?);
        }
        let mut incoming = Vec::new();
        for (i, c) in CROSSING.iter().enumerate().filter(|(_, c)| !side.sends(c.direction)) {
            let d = description.service(c.leaf).expect("a checked description has every crossing service");
            let port = Incoming::open(node, stack, d, create, i)?;
            let key = key_expr(stack, c.leaf);
            let counts = counts.clone();
            let sub = session
                .declare_subscriber(key.clone())
                .callback(move |sample| port.deliver(&sample.payload().to_bytes(), &counts))
                .wait()
                .map_err(zenoh_err(format!("subscriber {key}")))?;
            incoming.push(sub);
        }
        let queryable = match side {
            Side::Plant => {
                let key = description_key(stack);
                let json = description.to_json();
                let reply_key = key.clone();
                Some(
                    session
                        .declare_queryable(key.clone())
                        .callback(move |query| {
                            let _ = query.reply(reply_key.clone(), json.clone()).wait();
                        })
                        .wait()
                        .map_err(zenoh_err(format!("queryable {key}")))?,
                )
            }
            Side::Controller => None,
        };
        Ok(Some(Self { outgoing, _incoming: incoming, _queryable: queryable, counts, description }))
    }

    /// The sender: until `stop`, waits for the link-wake event and puts what waits on the
    /// services that leave this host. `wake`'s notifier (another thread's) wakes it to see
    /// `stop`.
    pub fn send_until(&self, wake: &Wake, stop: &AtomicBool) -> Result<(), LinkError> {
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Flavour>()
            .map_err(port("wait set"))?;
        let _guard = waitset.attach_notification(&wake.listener).map_err(port("wait set attach"))?;
        // What was published before the wait began.
        self.drain();
        while !stop.load(Ordering::Relaxed) {
            let r = waitset.wait_and_process_once(|_| CallbackProgression::Continue);
            // One round covers every notification that came meanwhile.
            let _ = wake.listener.try_wait(|_| {});
            if stop.load(Ordering::Relaxed) {
                break;
            }
            self.drain();
            match r {
                Ok(WaitSetRunResult::TerminationRequest | WaitSetRunResult::StopRequest) => break,
                Ok(_) => {}
                Err(e) => return Err(port("wait set wait")(e)),
            }
        }
        // What the processes published last (a controller's exiting lifecycle message).
        self.drain();
        Ok(())
    }

    /// The sender of a process whose own loop puts what leaves this host while it runs
    /// (plant-proc with the link in-process): as [`send_until`](Self::send_until), but each
    /// drain only while the loop does not have the services ([`Handoff`]); a wake-up while it
    /// has them leaves the samples to its next [`send_waiting`](Self::send_waiting).
    pub fn send_while_idle(&self, wake: &Wake, stop: &AtomicBool, handoff: &Handoff) -> Result<(), LinkError> {
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Flavour>()
            .map_err(port("wait set"))?;
        let _guard = waitset.attach_notification(&wake.listener).map_err(port("wait set attach"))?;
        handoff.drain_if_idle(|| {
            self.drain();
        });
        while !stop.load(Ordering::SeqCst) {
            let r = waitset.wait_and_process_once(|_| CallbackProgression::Continue);
            let _ = wake.listener.try_wait(|_| {});
            handoff.drain_if_idle(|| {
                self.drain();
            });
            match r {
                Ok(WaitSetRunResult::TerminationRequest | WaitSetRunResult::StopRequest) => break,
                Ok(_) => {}
                Err(e) => return Err(port("wait set wait")(e)),
            }
        }
        // What was published last (the process gave the services back before the stop).
        handoff.drain_if_idle(|| {
            self.drain();
        });
        Ok(())
    }

    fn drain(&self) -> u64 {
        self.outgoing.iter().map(|o| o.drain(&self.counts)).sum()
    }

    /// Puts every sample waiting on the services that leave this host on Zenoh, from the
    /// calling thread (the sender of [`send_until`](Self::send_until) without its thread: a
    /// process that runs the bridge itself calls this after each publish that should cross);
    /// returns how many could not be taken or put.
    ///
    /// Not free of allocation: Zenoh's `put` builds its message on the heap and hands it to
    /// Zenoh's transmission task (with `transport/unicast/lowlatency` it writes to the
    /// socket itself). That is the link's transport, the exception to a loop that allocates
    /// nothing, taken only by a process whose link runs inside it.
    pub fn send_waiting(&self) -> u64 {
        self.drain()
    }
}

/// The node of the link on this host.
pub fn node(stack: &str) -> Result<Node<Flavour>, LinkError> {
    Ok(create_node_of::<Flavour>(stack, "link")?)
}

/// Opens the Zenoh session of `config`.
pub fn session(config: zenoh::Config) -> Result<zenoh::Session, LinkError> {
    zenoh::open(config).wait().map_err(|e| LinkError::Session(e.to_string()))
}
