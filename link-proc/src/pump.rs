//! The link's loop: discovery on an interval, propagation when woken (event) or on a period
//! (poll).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use iceoryx2::config::Config;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::{CallbackProgression, ServiceName, WaitSetBuilder};
use iceoryx2::waitset::WaitSetRunResult;
use iceoryx2_integrations_zenoh_link_carrier::ZenohCarrier;
use iceoryx2_link::Link;
use iceoryx2_link_backend::WakeService;
use iceoryx2_link_tunnel::Tunnel;
use tsm_runtime::rt::{now_ns, sleep_until_ns};
use tsm_wire::stack::{create_node, iox_config, Ipc};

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
    tsm_wire::ipc::ServiceNames::of(stack).link_wake
}

/// What can stop a link.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The iceoryx2 side could not be set up.
    #[error("iceoryx2: {0}")]
    Stack(#[from] tsm_wire::stack::StackError),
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

/// When the next discovery round is due. Discovery lists every local service with its nodes'
/// details (upstream's `Service::list`: a file and a TOML parse per node), which cost this link
/// about 9 ms a round, i.e. 45 % of a core at one round every 20 ms (measured with `perf` on
/// the plant's side at 1 kHz). So it runs every `fast` while nothing is bridged and for
/// [`DiscoveryClock::SETTLE_NS`] after the first bridge (start-up, a peer that comes back), and
/// every `idle` after that. Samples do not wait for discovery: they move on every wake.
#[derive(Debug, Clone, Copy)]
pub struct DiscoveryClock {
    fast_ns: u64,
    idle_ns: u64,
    /// Since when something is bridged (`None`: nothing is).
    bridged_since: Option<u64>,
    next: u64,
}

impl DiscoveryClock {
    /// How long discovery stays fast after the first bridge, ns.
    pub const SETTLE_NS: u64 = 2_000_000_000;

    /// A clock whose first round is due at once.
    pub fn new(fast: Duration, idle: Duration) -> Self {
        let fast_ns = fast.as_nanos().max(1) as u64;
        Self { fast_ns, idle_ns: (idle.as_nanos() as u64).max(fast_ns), bridged_since: None, next: 0 }
    }

    /// Whether a round is due at `now`.
    pub fn due(&self, now: u64) -> bool {
        now >= self.next
    }

    /// A round ran at `now`, after which something is bridged or not: sets the next one.
    pub fn ran(&mut self, now: u64, bridged: bool) {
        self.bridged_since = if bridged { Some(self.bridged_since.unwrap_or(now)) } else { None };
        let settled = self.bridged_since.is_some_and(|t| now - t >= Self::SETTLE_NS);
        self.next = now + if settled { self.idle_ns } else { self.fast_ns };
    }
}

/// The discovery flags of `link-proc` and `tunnel-pingpong`.
#[derive(clap::Args, Debug, Clone)]
pub struct DiscoveryArgs {
    /// How often the link looks for new or gone services and peers while nothing is bridged
    /// and for 2 s after the first bridge, ms.
    #[arg(long, default_value_t = 20)]
    pub discover_ms: u64,
    /// How often it looks once bridged and settled, ms (a discovery round costs several ms
    /// of CPU: it reads every node's files).
    #[arg(long, default_value_t = 250)]
    pub discover_idle_ms: u64,
}

impl DiscoveryArgs {
    /// The clock these flags set.
    pub fn clock(&self) -> DiscoveryClock {
        DiscoveryClock::new(
            Duration::from_millis(self.discover_ms.max(1)),
            Duration::from_millis(self.discover_idle_ms),
        )
    }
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

    /// A listener that the carrier wakes when a frame or an offer arrives from the peer (a
    /// process-local event: a thread of this process waits on it).
    pub fn carrier_listener(&mut self) -> Result<Listener<WakeService>, LinkError> {
        self.link.listener().map_err(|e| port("the tunnel's wake listener")(format!("{e:?}")))
    }

    /// Whether any service is bridged yet.
    pub fn bridged(&self) -> bool {
        !self.link.bridges().empty()
    }

    /// One discovery round if `clock` says one is due.
    pub fn discover_if_due(&mut self, clock: &mut DiscoveryClock) -> Result<bool, LinkError> {
        let now = now_ns();
        if !clock.due(now) {
            return Ok(false);
        }
        self.discover()?;
        clock.ran(now_ns(), self.bridged());
        Ok(true)
    }

    /// Runs until `stop()` says so: discovery as `clock` says, propagation on the wake.
    pub fn run(
        &mut self,
        wake: Wake,
        poll: Duration,
        clock: DiscoveryClock,
        stop: impl Fn() -> bool,
    ) -> Result<(), LinkError> {
        match wake {
            Wake::Poll => self.run_poll(poll, clock, stop),
            Wake::Event => self.run_event(clock, stop),
        }
    }

    fn run_poll(
        &mut self,
        poll: Duration,
        mut clock: DiscoveryClock,
        stop: impl Fn() -> bool,
    ) -> Result<(), LinkError> {
        let poll_ns = poll.as_nanos().max(1) as u64;
        let mut next = now_ns();
        while !stop() {
            self.discover_if_due(&mut clock)?;
            let now = now_ns();
            self.propagate();
            next += poll_ns;
            if next < now {
                next = now; // behind: do not run a backlog of rounds
            }
            sleep_until_ns(next);
        }
        Ok(())
    }

    fn run_event(&mut self, mut clock: DiscoveryClock, stop: impl Fn() -> bool) -> Result<(), LinkError> {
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
        let remote = self.carrier_listener()?;
        let _relay = CarrierWakeRelay::start(&self.stack, remote)?;
        let waitset = WaitSetBuilder::new().create::<Ipc>().map_err(|e| port("wait set")(format!("{e:?}")))?;
        let _g1 = waitset.attach_notification(&local).map_err(|e| port("wait set attach")(format!("{e:?}")))?;
        // Wakes for discovery's fast interval; it also bounds how late a stop is seen.
        let _g3 = waitset
            .attach_interval(Duration::from_nanos(clock.fast_ns))
            .map_err(|e| port("wait set interval")(format!("{e:?}")))?;
        self.discover_if_due(&mut clock)?;
        while !stop() {
            let r = waitset.wait_and_process_once(|_| CallbackProgression::Continue);
            // Drain both wakes, then move what is there (one round covers every wake-up).
            let _ = local.try_wait(|_| {});
            self.propagate();
            if self.discover_if_due(&mut clock)? {
                // Offers that arrived during discovery may carry frames: move them now.
                self.propagate();
            }
            match r {
                Ok(WaitSetRunResult::TerminationRequest) | Ok(WaitSetRunResult::StopRequest) => break,
                Ok(_) => {}
                Err(e) => return Err(port("wait set wait")(format!("{e:?}"))),
            }
        }
        Ok(())
    }
}

/// The thread that passes each wake of the carrier's listener (`remote`) on to the link-wake
/// event (see [`Pump::run_event`]); stopped and joined on drop.
struct CarrierWakeRelay {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl CarrierWakeRelay {
    /// Starts the thread and waits until its notifier is open (or returns why it is not).
    fn start(stack: &str, remote: Listener<WakeService>) -> Result<Self, LinkError> {
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel::<Result<(), LinkError>>(1);
        let thread = {
            let (stop, stack) = (stop.clone(), stack.to_string());
            std::thread::Builder::new()
                .name("carrier-wake".into())
                .spawn(move || {
                    // iceoryx2's inter-process ports stay on the thread that made them.
                    let (_node, notifier) = match relay_notifier(&stack) {
                        Ok(r) => {
                            let _ = ready_tx.send(Ok(()));
                            r
                        }
                        Err(e) => {
                            let _ = ready_tx.send(Err(e));
                            return;
                        }
                    };
                    while !stop.load(Ordering::Relaxed) {
                        let mut woke = false;
                        let _ = remote.timed_wait(|_| woke = true, Duration::from_millis(50));
                        if woke {
                            let _ = notifier.notify();
                        }
                    }
                })
                .map_err(|e| port("carrier wake thread")(e.to_string()))?
        };
        let relay = Self { stop, thread: Some(thread) };
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(relay),
            Ok(Err(e)) => Err(e),
            Err(_) => Err(port("carrier wake thread")("it ended before its notifier was open".into())),
        }
    }
}

impl Drop for CarrierWakeRelay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A node and a notifier of the link-wake event of stack `stack`, on the calling thread.
fn relay_notifier(stack: &str) -> Result<(iceoryx2::node::Node<Ipc>, Notifier<Ipc>), LinkError> {
    let node = create_node(stack, "link-relay")?;
    let name = ServiceName::new(&wake_service(stack)).map_err(|e| port("wake service name")(format!("{e:?}")))?;
    let service =
        node.service_builder(&name).event().open().map_err(|e| port("link-wake event service")(format!("{e:?}")))?;
    let notifier = service.notifier_builder().create().map_err(|e| port("link-wake notifier")(format!("{e:?}")))?;
    Ok((node, notifier))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discovery_is_fast_until_bridged_and_settled_then_idle() {
        let ms = |n: u64| n * 1_000_000;
        let mut c = DiscoveryClock::new(Duration::from_millis(20), Duration::from_millis(250));
        assert!(c.due(0));
        c.ran(ms(10), false);
        assert!(!c.due(ms(29)) && c.due(ms(30)), "nothing bridged: fast");
        c.ran(ms(30), true);
        assert!(c.due(ms(50)), "just bridged: fast");
        c.ran(ms(30) + DiscoveryClock::SETTLE_NS - 1, true);
        assert!(c.due(ms(30) + DiscoveryClock::SETTLE_NS - 1 + ms(20)), "settling: fast");
        let t = ms(30) + DiscoveryClock::SETTLE_NS;
        c.ran(t, true);
        assert!(!c.due(t + ms(249)) && c.due(t + ms(250)), "settled: idle");
        c.ran(t + ms(250), false);
        assert!(c.due(t + ms(270)), "the bridges gone (a peer lost): fast again");
        c.ran(t + ms(270), true);
        assert!(c.due(t + ms(290)), "bridged anew: it settles again");
    }
}
