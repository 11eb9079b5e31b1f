//! Two hosts: `supervisor run --remote-controller --link-listen ADDR | --link-peer ADDR`.
//!
//! The plant and its supervisor run on this host, the controller on another, joined by a
//! `link-proc` on each host (the stack's services bridged over Zenoh), or by the same bridge
//! inside plant-proc here (`--link-inprocess`) and inside controller-proc there. The
//! supervisor starts the plant and this host's `link-proc --plant` (or the plant alone, with
//! the link's flags) and waits for a controller on the other host
//! (`controller-proc --remote --name NAME` beside a `link-proc --name NAME` there). It cannot
//! see that process, and the link carries no request-response: it watches the remote
//! controller through its lifecycle messages and its heartbeat (`tsm-rt/NAME/heartbeat`,
//! every [`ipc::HEARTBEAT_PERIOD_MS`] ms), and the plant watches the torque flow (deadline
//! misses, the N-miss policy). A silent heartbeat or a dead `link-proc` (with the link in
//! plant-proc there is none: a dead plant is the plant's death) is a
//! [`StackEvent::RemoteLost`](super::policy::StackEvent::RemoteLost). The CLI verbs work
//! from this host as for any stack.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use tsm_wire::ipc::{self, Heartbeat};
use tsm_wire::stack::{heartbeat_service, port_error, Ipc, PubSub, StackError};

/// The link flags of `supervisor run`.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct LinkArgs {
    /// The controller runs on another host: start the plant and this host's link-proc, and
    /// wait for `controller-proc --remote` there (see docs/two-hosts.md).
    #[arg(long)]
    pub remote_controller: bool,
    /// This host's link listens on this endpoint (tcp/ADDR:PORT or udp/ADDR:PORT); the other
    /// host connects.
    #[arg(long, value_name = "tcp|udp/ADDR:PORT", conflicts_with = "link_peer")]
    pub link_listen: Option<String>,
    /// This host's link connects to this endpoint (tcp/HOST:PORT or udp/HOST:PORT) of the
    /// other host's.
    #[arg(long, value_name = "tcp|udp/HOST:PORT")]
    pub link_peer: Option<String>,
    /// TLS with mutual authentication; DIR holds ca.pem, cert.pem, key.pem
    /// (scripts/link-certs.sh). Over TCP as tls/, over UDP as QUIC (quic/).
    #[arg(long, value_name = "DIR")]
    pub link_tls: Option<PathBuf>,
    /// User-password authentication against an allow-list (Zenoh's usrpwd): FILE has one
    /// `user:password` a line, the first this host's own (scripts/link-certs.sh makes
    /// DIR/{plant,controller}/users). Alone, or beside --link-tls.
    #[arg(long, value_name = "FILE")]
    pub link_users: Option<PathBuf>,
    /// This host's side of the link inside plant-proc, not in a link-proc: plant-proc opens
    /// the Zenoh session with the link flags above, and its tick loop puts each state (and the
    /// controller commands before it) on Zenoh itself (see docs/two-hosts.md). Needs
    /// --remote-controller and a build with `--features link-proc/zenoh`.
    #[arg(long)]
    pub link_inprocess: bool,
}

/// A combination of link flags `supervisor run` refuses (bad usage, exit 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum LinkFlagsError {
    /// A link flag without `--remote-controller`.
    #[error("--link-listen, --link-peer, --link-tls, --link-users and --link-inprocess need --remote-controller")]
    NeedsRemote,
    /// `--remote-controller` without a side of the link.
    #[error("--remote-controller needs --link-listen tcp/ADDR:PORT or --link-peer tcp/HOST:PORT")]
    NoSide,
}

impl LinkArgs {
    /// Checks the combination (exit 2 when bad).
    pub fn check(&self) -> Result<(), LinkFlagsError> {
        let side = self.link_listen.is_some() || self.link_peer.is_some();
        let others = self.link_tls.is_some() || self.link_users.is_some() || self.link_inprocess;
        match (self.remote_controller, side) {
            (false, _) if side || others => Err(LinkFlagsError::NeedsRemote),
            (true, false) => Err(LinkFlagsError::NoSide),
            _ => Ok(()),
        }
    }

    /// The arguments of plant-proc with this host's side of the link inside it
    /// (`--link-inprocess`): the link's endpoint and authentication, as plant-proc spells them.
    /// Without `--link-inprocess`, `--link-wake` (this host's link-proc carries the states).
    pub fn plant_args(&self) -> Vec<String> {
        if !self.link_inprocess {
            return vec!["--link-wake".to_string()];
        }
        let mut a = Vec::new();
        if let Some(l) = &self.link_listen {
            a.extend(["--link-listen".to_string(), l.clone()]);
        }
        if let Some(p) = &self.link_peer {
            a.extend(["--link-peer".to_string(), p.clone()]);
        }
        if let Some(d) = &self.link_tls {
            a.extend(["--link-tls".to_string(), d.display().to_string()]);
        }
        if let Some(f) = &self.link_users {
            a.extend(["--link-users".to_string(), f.display().to_string()]);
        }
        a
    }

    /// The arguments of this host's `link-proc` for stack `name` (the plant's side). The
    /// stack's processes here are started with `--link-wake`: the link's sender waits for
    /// their notifications.
    pub fn link_proc_args(&self, name: &str) -> Vec<String> {
        let mut a = vec!["--name".to_string(), name.to_string(), "--plant".to_string()];
        if let Some(l) = &self.link_listen {
            a.extend(["--listen".to_string(), l.clone()]);
        }
        if let Some(p) = &self.link_peer {
            a.extend(["--peer".to_string(), p.clone()]);
        }
        if let Some(d) = &self.link_tls {
            a.extend(["--tls".to_string(), d.display().to_string()]);
        }
        if let Some(f) = &self.link_users {
            a.extend(["--users".to_string(), f.display().to_string()]);
        }
        a
    }
}

/// The remote controller as the supervisor sees it: its heartbeats.
pub struct RemoteWatch {
    sub: iceoryx2::port::subscriber::Subscriber<Ipc, Heartbeat, ()>,
    /// Kept for the subscriber's lifetime.
    _service: PubSub<Heartbeat>,
    last_seen: Option<Instant>,
    /// Heartbeats received.
    pub heartbeats: u64,
    /// The newest heartbeat.
    pub newest: Option<Heartbeat>,
    timeout: Duration,
    /// A loss was reported (once per run).
    pub lost_reported: bool,
}

impl RemoteWatch {
    /// Creates the heartbeat service of stack `stack` and subscribes to it; silence longer
    /// than `timeout` after a first heartbeat is a loss.
    pub fn create(node: &iceoryx2::node::Node<Ipc>, stack: &str, timeout: Duration) -> Result<Self, StackError> {
        let service = heartbeat_service(node, stack, true)?;
        let sub = service
            .subscriber_builder()
            .create()
            .map_err(port_error("subscriber", &ipc::ServiceNames::of(stack).heartbeat))?;
        Ok(Self { sub, _service: service, last_seen: None, heartbeats: 0, newest: None, timeout, lost_reported: false })
    }

    /// Takes the heartbeats that arrived; whether any did. Counts failed receives.
    pub fn poll(&mut self, receive_failed: impl Fn()) -> bool {
        let mut any = false;
        loop {
            match self.sub.receive() {
                Ok(Some(h)) => {
                    self.newest = Some(*h);
                    self.heartbeats += 1;
                    any = true;
                }
                Ok(None) => break,
                Err(_) => {
                    receive_failed();
                    break;
                }
            }
        }
        if any {
            self.last_seen = Some(Instant::now());
        }
        any
    }

    /// Whether a heartbeat came.
    pub fn seen(&self) -> bool {
        self.last_seen.is_some()
    }

    /// How long the heartbeat has been silent, when longer than the timeout.
    pub fn silent_for(&self) -> Option<Duration> {
        let since = self.last_seen?.elapsed();
        (since > self.timeout).then_some(since)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(l: Option<&str>, p: Option<&str>) -> LinkArgs {
        LinkArgs {
            remote_controller: true,
            link_listen: l.map(String::from),
            link_peer: p.map(String::from),
            ..LinkArgs::default()
        }
    }

    #[test]
    fn link_flags_need_remote_and_a_side() {
        assert_eq!(LinkArgs::default().check(), Ok(()));
        let mut a = args(None, None);
        assert_eq!(a.check(), Err(LinkFlagsError::NoSide));
        a.remote_controller = false;
        a.link_listen = Some("tcp/1.2.3.4:7447".into());
        assert_eq!(a.check(), Err(LinkFlagsError::NeedsRemote));
        let lone_users = LinkArgs { link_users: Some("/u".into()), ..LinkArgs::default() };
        assert_eq!(lone_users.check(), Err(LinkFlagsError::NeedsRemote));
        let lone_inprocess = LinkArgs { link_inprocess: true, ..LinkArgs::default() };
        assert_eq!(lone_inprocess.check(), Err(LinkFlagsError::NeedsRemote));
        let no_side = LinkArgs { link_inprocess: true, ..args(None, None) };
        assert_eq!(no_side.check(), Err(LinkFlagsError::NoSide));
        assert_eq!(args(Some("tcp/1.2.3.4:7447"), None).check(), Ok(()));
    }

    #[test]
    fn plant_proc_gets_the_links_flags_with_the_link_inprocess() {
        let a = args(None, Some("tcp/10.0.0.2:7447"));
        assert_eq!(a.plant_args(), ["--link-wake"]);
        let mut a = args(Some("tcp/0.0.0.0:7447"), None);
        a.link_inprocess = true;
        a.link_tls = Some("/c".into());
        a.link_users = Some("/c/users".into());
        assert_eq!(
            a.plant_args(),
            ["--link-listen", "tcp/0.0.0.0:7447", "--link-tls", "/c", "--link-users", "/c/users"]
        );
        let a = LinkArgs { link_inprocess: true, ..args(None, Some("udp/10.0.0.2:7447")) };
        assert_eq!(a.plant_args(), ["--link-peer", "udp/10.0.0.2:7447"]);
    }

    #[test]
    fn link_proc_gets_the_plants_side_and_its_endpoint() {
        let a = args(None, Some("tcp/10.0.0.2:7447"));
        assert_eq!(a.link_proc_args("s"), ["--name", "s", "--plant", "--peer", "tcp/10.0.0.2:7447"]);
        let mut a = args(Some("tcp/0.0.0.0:7447"), None);
        a.link_tls = Some("/c".into());
        a.link_users = Some("/c/users".into());
        assert_eq!(
            a.link_proc_args("s"),
            ["--name", "s", "--plant", "--listen", "tcp/0.0.0.0:7447", "--tls", "/c", "--users", "/c/users"]
        );
    }
}
