//! `link-proc`: one tsm-rt stack's services across two hosts, bridged over Zenoh.
//!
//! A `link-proc` runs on each host: on the plant's (`--plant`, started by `supervisor run
//! --remote-controller`) and on the controller's (beside `controller-proc --remote`). Between
//! them the services of [`services::CROSSING`] cross as the bytes of their samples, each on a
//! Zenoh key expression of its own (`tsm-rt/NAME/state`, ...), woken by events on both sides
//! ([`bridge`]). The plant's records, the supervisor's plant commands and the request-response
//! control service stay on the plant's host.
//!
//! The Zenoh session uses the given endpoints only (no multicast scouting, no gossip), and with
//! `--tls DIR` TLS with mutual authentication: a peer without a certificate signed by DIR's CA
//! is refused during the handshake, before any sample is exchanged; with `--users FILE`
//! Zenoh's user-password authentication against an allow-list.
//!
//! On the controller's host the bridge can run inside `controller-proc` instead
//! (`controller-proc --remote --link-peer ENDPOINT`, [`inprocess`]): no `link-proc` there, and
//! the controller's loop thread puts its own samples on Zenoh.
//!
//! The link needs the cargo feature `zenoh` (`cargo build --release --features link-proc/zenoh`);
//! without it only the configuration's checks and the services' table are built, no binary,
//! and [`inprocess::InProcessLink::open`] refuses with a message that says so.

#[cfg(feature = "zenoh")]
pub mod bridge;
pub mod config;
pub mod inprocess;
pub mod pingpong;
pub mod services;
