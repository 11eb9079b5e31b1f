//! The link's loop: discovery on an interval, propagation when woken (event) or on a period
//! (poll).

use std::time::Duration;

use iceoryx2::config::Config;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::{CallbackProgression, ServiceName, WaitSetBuilder};
use iceoryx2::waitset::WaitSetRunResult;
use iceoryx2_integrations_zenoh_link_carrier::ZenohCarrier;
use iceoryx2_link::Link;
use iceoryx2_link_tunnel::Tunnel;
use shared_types::rt::{now_ns, sleep_until_ns};
use shared_types::stack::{create_node, iox_config, Ipc};

/// How the link learns that there is something to propagate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Wake {
    /// An iceoryx2 event: the stack's processes notify `tsm-rt/NAME/link-wake` after each
    /// publish, and the carrier wakes the link when a frame arrives from the peer.
    Event,
    /// Every `--poll-us` µs, whatever happened.
    Poll,
}

/// The name of the event service that wakes the link (created by `link-proc`).
pub fn wake_service(stack: &str) -> String {
    shared_types::ipc::ServiceNames::of(stack).link_wake
}

/// What can stop a link.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The iceoryx2 side could not be set up.
    #[error("iceoryx2: {0}")]
    Stack(#[from] shared_types::stack::StackError),
    /// The Zenoh session could not be opened (a bad or busy endpoint, a bad certificate).
    #[error("zenoh: cannot open the session: {0:?}")]
    Carrier(iceoryx2_integrations_zenoh_link_carrier::CreationError),
    /// An iceoryx2 port or wait set of the link could not be made.
    #[error("iceoryx2: {what}: {detail}")]
    Port {
        /// What was being made.
        what: &'static str,
        /// The iceoryx2 error.
        detail: String,
    },
    /// Discovery failed (listing local services or announcing them).
    #[error("discovery: {0}")]
    Discovery(iceoryx2_link::DiscoveryError),
}

fn port(what: &'static str) -> impl FnOnce(String) -> LinkError {
    move |detail| LinkError::Port { what, detail }
}

/// A running link for one stack.
pub struct Pump {
    link: Link<Ipc, Tunnel<ZenohCarrier>>,
    stack: String,
    /// Propagation rounds that failed (a bridge refused a frame or a loan).
    pub failed_propagations: u64,
    /// Propagation rounds.
    pub rounds: u64,
}

/// The defaults the mirrors of the peer's services are created with on this side: room for
/// the stack's ports (the link's own, the local process's, a CLI's), and buffers as deep as
/// the stack's deepest relayed ones but the diagnostics.
pub fn mirror_config() -> Config {
    let mut c = iox_config();
    let ps = &mut c.defaults.publish_subscribe;
    ps.max_publishers = 4;
    ps.max_subscribers = 8;
    ps.max_nodes = 16;
    ps.subscriber_max_buffer_size = 64;
    ps.subscriber_max_borrowed_samples = 4;
    ps.enable_safe_overflow = true;
    c
}

impl Pump {
    /// Opens the Zenoh session and the tunnel for stack `stack` (only its crossing services).
    pub fn new(stack: &str, zenoh: zenoh::Config) -> Result<Self, LinkError> {
        let node = create_node(stack, "link")?;
        let carrier = ZenohCarrier::create(zenoh).map_err(LinkError::Carrier)?;
        let tunnel = Tunnel::new(carrier, &mirror_config());
        let s = stack.to_string();
        let link = Link::new(node, tunnel).with_filter(move |name: &ServiceName| crate::relayed(&s, name.as_str()));
        Ok(Self { link, stack: stack.to_string(), failed_propagations: 0, rounds: 0 })
    }

    /// One discovery round (local services and the peer's offers; bridges opened or closed).
    pub fn discover(&mut self) -> Result<(), LinkError> {
        self.link.discover().map_err(LinkError::Discovery)
    }

    /// Moves what is waiting, both ways.
    pub fn propagate(&mut self) {
        self.rounds += 1;
        if self.link.propagate().is_err() {
            self.failed_propagations += 1;
        }
    }

    /// Whether any service is bridged yet.
    pub fn bridged(&self) -> bool {
        !self.link.bridges().empty()
    }

    /// Runs until `stop()` says so: discovery every `discover_every`, propagation on the wake.
    pub fn run(
        &mut self,
        wake: Wake,
        poll: Duration,
        discover_every: Duration,
        stop: impl Fn() -> bool,
    ) -> Result<(), LinkError> {
        match wake {
            Wake::Poll => self.run_poll(poll, discover_every, stop),
            Wake::Event => self.run_event(discover_every, stop),
        }
    }

    fn run_poll(&mut self, poll: Duration, discover_every: Duration, stop: impl Fn() -> bool) -> Result<(), LinkError> {
        let poll_ns = poll.as_nanos().max(1) as u64;
        let discover_ns = discover_every.as_nanos() as u64;
        let mut next_discover = 0;
        let mut next = now_ns();
        while !stop() {
            let now = now_ns();
            if now >= next_discover {
                self.discover()?;
                next_discover = now + discover_ns;
            }
            self.propagate();
            next += poll_ns;
            if next < now {
                next = now; // behind: do not run a backlog of rounds
            }
            sleep_until_ns(next);
        }
        Ok(())
    }

    fn run_event(&mut self, discover_every: Duration, stop: impl Fn() -> bool) -> Result<(), LinkError> {
        // The stack's processes wake us through this event after each publish.
        let node = create_node(&self.stack, "link-wake")?;
        let name =
            ServiceName::new(&wake_service(&self.stack)).map_err(|e| port("wake service name")(format!("{e:?}")))?;
        let wake_service = node
            .service_builder(&name)
            .event()
            .max_notifiers(8)
            .max_listeners(2)
            .max_nodes(16)
            .open_or_create()
            .map_err(|e| port("link-wake event service")(format!("{e:?}")))?;
        let local: Listener<Ipc> =
            wake_service.listener_builder().create().map_err(|e| port("link-wake listener")(format!("{e:?}")))?;
        // The carrier wakes the tunnel's own listener when a frame or an offer arrives from the
        // peer. That listener is of a process-local service, which an inter-process WaitSet
        // does not see (measured: attached, it never fired, and each hop waited for the next
        // discovery round); a thread waits on it and passes each wake on to the link-wake
        // event, so one WaitSet hears both.
        let remote = self.link.listener().map_err(|e| port("the tunnel's wake listener")(format!("{e:?}")))?;
        let stop_relay = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let relay_thread = {
            let stop_relay = stop_relay.clone();
            let stack = self.stack.clone();
            std::thread::Builder::new()
                .name("carrier-wake".into())
                .spawn(move || {
                    // iceoryx2's inter-process ports stay on the thread that made them.
                    let relay = match create_node(&stack, "link-relay").map(|n| {
                        let r = ServiceName::new(&self::wake_service(&stack))
                            .ok()
                            .and_then(|sn| n.service_builder(&sn).event().open().ok())
                            .and_then(|s| s.notifier_builder().create().ok());
                        (n, r)
                    }) {
                        Ok((n, Some(r))) => (n, r),
                        _ => {
                            tracing::error!("link-proc {stack}: cannot pass the carrier's wake on; frames from the peer wait for the next local wake or discovery round");
                            return;
                        }
                    };
                    while !stop_relay.load(std::sync::atomic::Ordering::Relaxed) {
                        let mut woke = false;
                        let _ = remote.timed_wait(|_| woke = true, Duration::from_millis(50));
                        if woke {
                            let _ = relay.1.notify();
                        }
                    }
                })
                .map_err(|e| port("carrier wake thread")(e.to_string()))?
        };
        let waitset = WaitSetBuilder::new().create::<Ipc>().map_err(|e| port("wait set")(format!("{e:?}")))?;
        let _g1 = waitset.attach_notification(&local).map_err(|e| port("wait set attach")(format!("{e:?}")))?;
        // Discovery on its interval; the interval also bounds how late a stop is seen.
        let _g3 = waitset.attach_interval(discover_every).map_err(|e| port("wait set interval")(format!("{e:?}")))?;
        self.discover()?;
        let discover_ns = discover_every.as_nanos() as u64;
        let mut next_discover = now_ns() + discover_ns;
        while !stop() {
            let r = waitset.wait_and_process_once(|_| CallbackProgression::Continue);
            // Drain both wakes, then move what is there (one round covers every wake-up).
            let _ = local.try_wait(|_| {});
            self.propagate();
            let now = now_ns();
            if now >= next_discover {
                self.discover()?;
                next_discover = now + discover_ns;
                // Offers that arrived during discovery may carry frames: move them now.
                self.propagate();
            }
            match r {
                Ok(WaitSetRunResult::TerminationRequest) | Ok(WaitSetRunResult::StopRequest) => break,
                Ok(_) => {}
                Err(e) => {
                    stop_relay.store(true, std::sync::atomic::Ordering::Relaxed);
                    let _ = relay_thread.join();
                    return Err(port("wait set wait")(format!("{e:?}")));
                }
            }
        }
        stop_relay.store(true, std::sync::atomic::Ordering::Relaxed);
        let _ = relay_thread.join();
        Ok(())
    }
}
