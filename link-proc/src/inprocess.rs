//! A host's bridge inside one of the stack's processes: no `link-proc` on that host.
//!
//! On the controller's host (`controller-proc --remote --link-peer …`) the process opens the
//! Zenoh session and the controller-side [`Bridge`](crate::bridge::Bridge) before its own
//! ports (the bridge creates the services the process then opens, as `link-proc` does), and
//! after each publish that crosses calls [`InProcessLink::send_waiting`] from its own thread,
//! which puts the sample on Zenoh at once.
//!
//! On the plant's host (`plant-proc --link-listen …`, started so by `supervisor run
//! --remote-controller --link-inprocess`) the supervisor has created the services; the process
//! opens the plant-side bridge on them (which answers the controller's host's query of their
//! description), and its tick loop calls [`InProcessLink::send_waiting`] right after each
//! state: `controller-cmd` first, then the state ([`CROSSING`](crate::services::CROSSING)'s
//! order), so a law switch the supervisor published before a state crosses before it. Outside
//! the loop (before START, and after the loop's end: the plant's last state, the supervisor's
//! later commands) a sender thread of the link carries `controller-cmd`, woken by the
//! `link-wake` event as `link-proc`'s sender is. The two never drain at once ([`Handoff`]):
//! the loop takes the services before its first tick ([`InProcessLink::loop_begins`]) and
//! gives them back after its last ([`InProcessLink::loop_ends`]); nothing of the handoff runs
//! per tick.
//!
//! What arrives is published to iceoryx2 from Zenoh's receiving callbacks, as in `link-proc`.
//!
//! The put allocates and may make a system call (Zenoh builds its message on the heap and
//! hands it to its transmission task): the exception to a loop that allocates nothing, for the
//! remote link only, where the put is the link's transport. Nothing changes on one host.
//!
//! Built without the cargo feature `zenoh`, [`InProcessLink::open`] says so
//! ([`InProcessError::NotBuilt`], bad usage).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use crate::config::{ConfigError, LinkOptions};

/// The host whose side of the link a process runs (`link-proc --plant` or not).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkSide {
    /// The plant's host (plant-proc): the services exist; the link describes them.
    Plant,
    /// The controller's host (controller-proc): the link creates the services as described.
    Controller,
}

impl LinkSide {
    /// The process that runs this side, for the log.
    pub fn process(self) -> &'static str {
        match self {
            LinkSide::Plant => "plant-proc",
            LinkSide::Controller => "controller-proc",
        }
    }
}

/// Why the in-process link could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum InProcessError {
    /// This build has no Zenoh (exit 2).
    #[error("built without the link; cargo build --features link-proc/zenoh")]
    NotBuilt,
    /// The link's flags are wrong (exit 2).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The session or the bridge could not be opened.
    #[cfg(feature = "zenoh")]
    #[error(transparent)]
    Link(#[from] crate::bridge::LinkError),
    /// The plant host's sender thread could not be started.
    #[error("cannot start the link's sender thread: {0}")]
    Thread(std::io::Error),
}

impl InProcessError {
    /// Whether the error is the caller's (bad flags, a bad or busy endpoint, a build without
    /// the link, a plant's host that does not answer, services that do not exist): exit 2.
    /// Otherwise a fault.
    pub fn is_usage(&self) -> bool {
        match self {
            InProcessError::NotBuilt | InProcessError::Config(_) => true,
            InProcessError::Thread(_) => false,
            #[cfg(feature = "zenoh")]
            InProcessError::Link(e) => {
                use crate::bridge::LinkError;
                matches!(e, LinkError::Session(_) | LinkError::NoService(_) | LinkError::PlantHostSilent { .. })
            }
        }
    }
}

/// Who drains the services that leave the plant's host: the tick loop while it runs, the
/// link's sender thread otherwise. Two flags and sequentially consistent order, no lock: the
/// thread says it drains, then looks whether the loop runs; the loop says it runs, then waits
/// until the thread is not in a drain. Of two such stores each followed by a load of the
/// other's flag, at least one load sees the other's store (SeqCst), so either the thread sees
/// the loop and does not drain, or the loop sees the thread's drain and waits for its end.
#[derive(Debug, Default)]
pub struct Handoff {
    loop_active: AtomicBool,
    thread_draining: AtomicBool,
}

/// How long the loop naps while the sender thread finishes a drain (once, before the first
/// tick; a nap, not a spin, so that a loop of real-time priority does not hold the sender
/// thread off a shared core).
const HANDOFF_NAP: Duration = Duration::from_micros(100);

impl Handoff {
    /// The sender thread: runs `drain` unless the loop has the services; whether it ran.
    pub fn drain_if_idle(&self, drain: impl FnOnce()) -> bool {
        self.thread_draining.store(true, Ordering::SeqCst);
        let idle = !self.loop_active.load(Ordering::SeqCst);
        if idle {
            drain();
        }
        self.thread_draining.store(false, Ordering::SeqCst);
        idle
    }

    /// The loop takes the services: from the return on, the thread starts no drain, and none
    /// is under way.
    pub fn take(&self) {
        self.loop_active.store(true, Ordering::SeqCst);
        while self.thread_draining.load(Ordering::SeqCst) {
            std::thread::sleep(HANDOFF_NAP);
        }
    }

    /// The loop gives the services back (then wakes the thread to drain what came meanwhile).
    pub fn give_back(&self) {
        self.loop_active.store(false, Ordering::SeqCst);
    }

    /// Whether the loop has the services.
    pub fn loop_active(&self) -> bool {
        self.loop_active.load(Ordering::SeqCst)
    }
}

/// A host's side of a link, run by one of the stack's processes: the Zenoh session, the
/// bridge's node and the bridge, and on the plant's host the sender thread. Dropping it stops
/// the thread, undeclares the bridge and closes the session (after the process's last message
/// was put).
pub struct InProcessLink {
    #[cfg(feature = "zenoh")]
    inner: Inner,
    #[cfg(not(feature = "zenoh"))]
    never: std::convert::Infallible,
}

#[cfg(feature = "zenoh")]
struct Inner {
    // Declared first, dropped first: the sender goes, then the bridge's declarations, then
    // the session.
    sender: Option<Sender>,
    bridge: Option<std::sync::Arc<crate::bridge::Bridge>>,
    session: zenoh::Session,
    _node: iceoryx2::node::Node<crate::bridge::Flavour>,
    stack: String,
    side: LinkSide,
}

/// The plant host's sender thread and what it shares with the loop.
#[cfg(feature = "zenoh")]
struct Sender {
    wake: std::sync::Arc<crate::bridge::Wake>,
    handoff: std::sync::Arc<Handoff>,
    stop: std::sync::Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<Result<(), crate::bridge::LinkError>>>,
}

/// The plant host's side in a process waits for no batch of Zenoh's real-time queue before
/// it drops a state (`wait_before_drop`, µs; Zenoh's default is 1000): the put runs on the tick
/// loop, which must not lose up to a period per tick while the queue is full (a partition, a
/// congested network), and a full queue holds [`REAL_TIME_QUEUE`](crate::config::REAL_TIME_QUEUE)
/// older states already (only the newest is answered). A `controller-cmd` still waits for room (its congestion control blocks).
/// `TSM_LINK_ZENOH_SET` goes over it.
#[cfg(feature = "zenoh")]
pub const PLANT_WAIT_BEFORE_DROP: (&str, &str) =
    ("transport/link/tx/queue/congestion_control/drop/wait_before_drop", "0");

/// How often the plant's side looks again for the services its supervisor creates.
#[cfg(feature = "zenoh")]
const SERVICES_RETRY: Duration = Duration::from_millis(5);

impl InProcessLink {
    /// Opens the Zenoh session of `options` and the `side` bridge of stack `stack`. The
    /// controller's side asks the plant's host for the services' description until it answers
    /// (up to `start_timeout`), then creates the services as described; the plant's side
    /// waits for its supervisor's services (up to `start_timeout`), answers the query, and
    /// starts its sender thread. `Ok(None)`: `stop` came first. Call it before the real-time
    /// set-up of the calling thread: Zenoh's threads (and the sender) start here and take the
    /// thread's scheduling and affinity.
    pub fn open(
        stack: &str,
        side: LinkSide,
        options: &LinkOptions,
        start_timeout: Duration,
        stop: &AtomicBool,
    ) -> Result<Option<Self>, InProcessError> {
        #[cfg(feature = "zenoh")]
        {
            use crate::bridge::{self, Bridge, LinkError, Side};
            use zenoh::Wait as _;
            let (config, security) = match side {
                LinkSide::Plant => options.zenoh_with(&[PLANT_WAIT_BEFORE_DROP])?,
                LinkSide::Controller => options.zenoh()?,
            };
            let node = bridge::node(stack)?;
            let process = side.process();
            tracing::info!("{process} {stack}: the link in-process, {:?} {}", options.endpoints(), security.describe());
            // The plant's side: the link-wake event first (the supervisor notifies it after a
            // controller command; it may have created it already).
            let wake = match side {
                LinkSide::Plant => Some(std::sync::Arc::new(bridge::Wake::create(&node, stack)?)),
                LinkSide::Controller => None,
            };
            let session = bridge::session(config)?;
            let deadline = std::time::Instant::now() + start_timeout;
            let opened = match side {
                LinkSide::Controller => {
                    Bridge::open_until(&node, &session, stack, Side::Controller, stop, Some(deadline))
                }
                LinkSide::Plant => loop {
                    match Bridge::open(&node, &session, stack, Side::Plant, stop) {
                        Err(LinkError::NoService(_)) if std::time::Instant::now() < deadline => {
                            if stop.load(Ordering::Relaxed) {
                                break Ok(None);
                            }
                            std::thread::sleep(SERVICES_RETRY);
                        }
                        other => break other,
                    }
                },
            };
            let bridge = match opened {
                Ok(Some(b)) => std::sync::Arc::new(b),
                Ok(None) => {
                    let _ = session.close().wait();
                    return Ok(None);
                }
                Err(e) => {
                    let _ = session.close().wait();
                    return Err(e.into());
                }
            };
            let sender = match wake {
                Some(wake) => match Sender::start(stack, &bridge, wake) {
                    Ok(s) => Some(s),
                    Err(e) => {
                        drop(bridge);
                        let _ = session.close().wait();
                        return Err(InProcessError::Thread(e));
                    }
                },
                None => None,
            };
            Ok(Some(Self {
                inner: Inner { sender, bridge: Some(bridge), session, _node: node, stack: stack.to_string(), side },
            }))
        }
        #[cfg(not(feature = "zenoh"))]
        {
            let _ = (stack, side, options, start_timeout, stop);
            Err(InProcessError::NotBuilt)
        }
    }

    /// Puts every sample waiting on the services that leave this host on Zenoh, on the
    /// calling thread; returns how many could not be taken or put (see
    /// [`Bridge::send_waiting`](crate::bridge::Bridge::send_waiting) for what a put costs).
    /// On the plant's host only between [`loop_begins`](Self::loop_begins) and
    /// [`loop_ends`](Self::loop_ends).
    #[inline]
    pub fn send_waiting(&self) -> u64 {
        #[cfg(feature = "zenoh")]
        {
            debug_assert!(self.inner.sender.as_ref().is_none_or(|s| s.handoff.loop_active()));
            self.inner.bridge.as_ref().map_or(0, |b| b.send_waiting())
        }
        #[cfg(not(feature = "zenoh"))]
        {
            match self.never {}
        }
    }

    /// The loop takes the services that leave this host from the sender thread (the plant's
    /// host; once, before its first tick): returns when the thread is in no drain, and it
    /// starts none until [`loop_ends`](Self::loop_ends). Nothing on the controller's host.
    pub fn loop_begins(&self) {
        #[cfg(feature = "zenoh")]
        if let Some(s) = &self.inner.sender {
            s.handoff.take();
        }
        #[cfg(not(feature = "zenoh"))]
        match self.never {}
    }

    /// The loop gives the services back to the sender thread and wakes it, so that it carries
    /// what was published meanwhile and what comes later (the supervisor's commands to the
    /// controller after the plant's end).
    pub fn loop_ends(&self) {
        #[cfg(feature = "zenoh")]
        if let Some(s) = &self.inner.sender {
            s.handoff.give_back();
            s.wake.notify();
        }
        #[cfg(not(feature = "zenoh"))]
        match self.never {}
    }

    /// Samples of the crossing service `leaf` carried so far (both ways count where they
    /// happen: arrivals on this host, puts from it).
    pub fn carried(&self, leaf: &str) -> u64 {
        #[cfg(feature = "zenoh")]
        {
            let Some(i) = crate::services::CROSSING.iter().position(|c| c.leaf == leaf) else { return 0 };
            self.inner.bridge.as_ref().map_or(0, |b| b.counts.services[i].carried.load(Ordering::Relaxed))
        }
        #[cfg(not(feature = "zenoh"))]
        {
            let _ = leaf;
            match self.never {}
        }
    }

    /// The services it carries and what it moved, in words, for the log.
    pub fn describe(&self) -> String {
        #[cfg(feature = "zenoh")]
        {
            self.inner.bridge.as_ref().map_or_else(String::new, |b| {
                b.description
                    .services
                    .iter()
                    .map(|s| format!("{} ({})", s.leaf, s.payload.name))
                    .collect::<Vec<_>>()
                    .join(", ")
            })
        }
        #[cfg(not(feature = "zenoh"))]
        {
            match self.never {}
        }
    }
}

#[cfg(feature = "zenoh")]
impl Sender {
    /// Starts the thread (default scheduling, every core: the caller has not set up its real
    /// time yet).
    fn start(
        stack: &str,
        bridge: &std::sync::Arc<crate::bridge::Bridge>,
        wake: std::sync::Arc<crate::bridge::Wake>,
    ) -> std::io::Result<Self> {
        let handoff = std::sync::Arc::new(Handoff::default());
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let thread = {
            let (bridge, wake, handoff, stop) = (bridge.clone(), wake.clone(), handoff.clone(), stop.clone());
            let stack = stack.to_string();
            std::thread::Builder::new().name("link-sender".into()).spawn(move || {
                let r = bridge.send_while_idle(&wake, &stop, &handoff);
                if let Err(e) = &r {
                    tracing::warn!("plant-proc {stack}: the link's sender stopped: {e}");
                }
                r
            })?
        };
        Ok(Self { wake, handoff, stop, thread: Some(thread) })
    }
}

#[cfg(feature = "zenoh")]
impl Drop for Sender {
    fn drop(&mut self) {
        // The thread carries what the loop left (its last drain), then leaves.
        self.handoff.give_back();
        self.stop.store(true, Ordering::SeqCst);
        self.wake.notify();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(feature = "zenoh")]
impl Drop for InProcessLink {
    fn drop(&mut self) {
        use zenoh::Wait as _;
        let i = &mut self.inner;
        drop(i.sender.take());
        if let Some(b) = i.bridge.take() {
            tracing::info!(
                "{} {}: the link stops; samples carried: {}",
                i.side.process(),
                i.stack,
                b.counts.describe()
            );
        }
        let _ = i.session.close().wait();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicU64;
    use std::sync::Arc;

    /// While the loop has the services no drain of the thread runs, none is under way when
    /// `take` returns, and the thread drains again once they are given back.
    #[test]
    fn the_thread_never_drains_while_the_loop_has_the_services() {
        let handoff = Arc::new(Handoff::default());
        let in_drain = Arc::new(AtomicBool::new(false));
        let drains = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (handoff, in_drain, drains, stop) = (handoff.clone(), in_drain.clone(), drains.clone(), stop.clone());
            std::thread::spawn(move || {
                while !stop.load(Ordering::SeqCst) {
                    handoff.drain_if_idle(|| {
                        in_drain.store(true, Ordering::SeqCst);
                        std::thread::sleep(Duration::from_micros(50));
                        drains.fetch_add(1, Ordering::SeqCst);
                        in_drain.store(false, Ordering::SeqCst);
                    });
                    std::thread::yield_now();
                }
            })
        };
        for _ in 0..200 {
            while drains.load(Ordering::SeqCst) == 0 {
                std::thread::yield_now();
            }
            handoff.take();
            assert!(handoff.loop_active());
            let before = drains.load(Ordering::SeqCst);
            for _ in 0..20 {
                assert!(!in_drain.load(Ordering::SeqCst), "the thread drains while the loop has the services");
                std::thread::yield_now();
            }
            assert_eq!(drains.load(Ordering::SeqCst), before, "a drain ran while the loop had the services");
            handoff.give_back();
            let given = drains.load(Ordering::SeqCst);
            while drains.load(Ordering::SeqCst) == given {
                std::thread::yield_now();
            }
            drains.store(0, Ordering::SeqCst);
        }
        stop.store(true, Ordering::SeqCst);
        thread.join().unwrap();
    }
}
