//! The controller's host's bridge inside the controller's process: no `link-proc` on that
//! host, and no sender thread to wake. The process opens the Zenoh session and the
//! controller-side [`Bridge`](crate::bridge::Bridge) before its own ports (the bridge creates
//! the services the process then opens, as `link-proc` does), and after each publish that
//! crosses calls [`InProcessLink::send_waiting`] from its own thread, which puts the sample on
//! Zenoh at once. What arrives is published to iceoryx2 from Zenoh's receiving callbacks, as in
//! `link-proc`.
//!
//! The put allocates and may make a system call (Zenoh builds its message on the heap and
//! hands it to its transmission task): the exception to a loop that allocates nothing, for the
//! remote link only, where the put is the link's transport. Nothing changes on one host.
//!
//! Built without the cargo feature `zenoh`, [`InProcessLink::open`] says so
//! ([`InProcessError::NotBuilt`], bad usage).

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use crate::config::{ConfigError, LinkOptions};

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
}

impl InProcessError {
    /// Whether the error is the caller's (bad flags, a bad or busy endpoint, a build without
    /// the link, a plant's host that does not answer): exit 2. Otherwise a fault.
    pub fn is_usage(&self) -> bool {
        match self {
            InProcessError::NotBuilt | InProcessError::Config(_) => true,
            #[cfg(feature = "zenoh")]
            InProcessError::Link(e) => {
                use crate::bridge::LinkError;
                matches!(e, LinkError::Session(_) | LinkError::NoService(_) | LinkError::PlantHostSilent { .. })
            }
        }
    }
}

/// The controller's host's side of a link, run by the controller's process itself: the
/// Zenoh session, the bridge's node and the bridge. Dropping it undeclares the bridge and
/// closes the session (after the process's last message was put).
pub struct InProcessLink {
    #[cfg(feature = "zenoh")]
    inner: Inner,
    #[cfg(not(feature = "zenoh"))]
    never: std::convert::Infallible,
}

#[cfg(feature = "zenoh")]
struct Inner {
    // Declared first, dropped first: the bridge's declarations go before the session.
    bridge: Option<crate::bridge::Bridge>,
    session: zenoh::Session,
    _node: iceoryx2::node::Node<crate::bridge::Flavour>,
    stack: String,
}

impl InProcessLink {
    /// Opens the Zenoh session of `options` and the controller-side bridge of stack `stack`:
    /// asks the plant's host for the services' description until it answers (up to
    /// `start_timeout`), then creates the services as described. `Ok(None)`: `stop` came
    /// first. Call it before the real-time set-up of the calling thread: Zenoh's threads start
    /// here and take the thread's scheduling and affinity.
    pub fn open(
        stack: &str,
        options: &LinkOptions,
        start_timeout: Duration,
        stop: &AtomicBool,
    ) -> Result<Option<Self>, InProcessError> {
        #[cfg(feature = "zenoh")]
        {
            use crate::bridge::{self, Bridge, Side};
            use zenoh::Wait as _;
            let (config, security) = options.zenoh()?;
            let node = bridge::node(stack)?;
            tracing::info!(
                "controller-proc {stack}: the link in-process, {:?} {}",
                options.endpoints(),
                security.describe()
            );
            let session = bridge::session(config)?;
            let deadline = std::time::Instant::now() + start_timeout;
            match Bridge::open_until(&node, &session, stack, Side::Controller, stop, Some(deadline)) {
                Ok(Some(b)) => {
                    Ok(Some(Self { inner: Inner { bridge: Some(b), session, _node: node, stack: stack.to_string() } }))
                }
                Ok(None) => {
                    let _ = session.close().wait();
                    Ok(None)
                }
                Err(e) => {
                    let _ = session.close().wait();
                    Err(e.into())
                }
            }
        }
        #[cfg(not(feature = "zenoh"))]
        {
            let _ = (stack, options, start_timeout, stop);
            Err(InProcessError::NotBuilt)
        }
    }

    /// Puts every sample waiting on the services that leave this host on Zenoh, on the
    /// calling thread; returns how many could not be taken or put (see
    /// [`Bridge::send_waiting`](crate::bridge::Bridge::send_waiting) for what a put costs).
    #[inline]
    pub fn send_waiting(&self) -> u64 {
        #[cfg(feature = "zenoh")]
        {
            self.inner.bridge.as_ref().map_or(0, |b| b.send_waiting())
        }
        #[cfg(not(feature = "zenoh"))]
        {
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
impl Drop for InProcessLink {
    fn drop(&mut self) {
        use zenoh::Wait as _;
        let i = &mut self.inner;
        if let Some(b) = i.bridge.take() {
            tracing::info!("controller-proc {}: the link stops; samples carried: {}", i.stack, b.counts.describe());
        }
        let _ = i.session.close().wait();
    }
}
