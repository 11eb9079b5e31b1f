//! `link-proc`: one tsm-rt stack's services across two hosts.
//!
//! It embeds upstream's tunnel (`iceoryx2-link` + `iceoryx2-link-tunnel`) over upstream's Zenoh
//! carrier (`iceoryx2-integrations-zenoh-link-carrier`): the services of stack NAME that
//! cross (see [`RELAYED`]) are exported to the peer, and the peer's are mirrored here, so that a
//! process on either host opens them as if the other side were local. The request-response
//! control service never crosses (the tunnel relays publish-subscribe and events only).
//!
//! The Zenoh session uses the given endpoints only (no multicast scouting, no gossip), and with
//! `--tls DIR` TLS with mutual authentication: a peer without a certificate signed by DIR's CA
//! is refused during the handshake, before any offer or sample is exchanged.
//!
//! The link needs the cargo feature `zenoh` (`cargo build --release --features link-proc/zenoh`);
//! without it only the configuration's checks are built, and no binary.

pub mod config;
pub mod pingpong;
#[cfg(feature = "zenoh")]
pub mod pump;

/// The services of a stack that cross the link (after `tsm-rt/NAME/`). The plant's records,
/// the supervisor's plant commands and the control service stay on the plant's host.
pub const RELAYED: [&str; 6] = ["state", "torque", "controller-cmd", "diagnostics", "lifecycle", "heartbeat"];

/// Whether the service `service` belongs to stack `stack` and crosses the link.
pub fn relayed(stack: &str, service: &str) -> bool {
    let Some(rest) = service.strip_prefix(tsm_wire::ipc::SERVICE_PREFIX) else { return false };
    let Some(rest) = rest.strip_prefix(stack) else { return false };
    let Some(leaf) = rest.strip_prefix('/') else { return false };
    RELAYED.contains(&leaf)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_stacks_crossing_services_are_relayed() {
        assert!(relayed("a", "tsm-rt/a/state"));
        assert!(relayed("a", "tsm-rt/a/torque"));
        assert!(relayed("a", "tsm-rt/a/heartbeat"));
        assert!(!relayed("a", "tsm-rt/a/record"));
        assert!(!relayed("a", "tsm-rt/a/control"));
        assert!(!relayed("a", "tsm-rt/a/plant-cmd"));
        assert!(!relayed("a", "tsm-rt/a/link-wake"));
        assert!(!relayed("a", "tsm-rt/ab/state"));
        assert!(!relayed("a", "tsm-rt/b/state"));
        assert!(!relayed("a", "other/a/state"));
        assert!(!relayed("a", "tsm-rt/a/state/x"));
    }
}
