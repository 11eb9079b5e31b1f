//! What crosses the process boundary of a tsm-rt stack: the sample types (generic over the
//! joint count `N`), their type names, the services with their QoS, the lifecycle and the
//! heartbeat, and the wire layout as data.
//!
//! Data flow of the stack: `plant-proc` (the arm) → state → `controller-proc` (the laws) →
//! torque → `plant-proc`, with the `supervisor` watching. A foreign client's authors read this
//! crate and `docs/WIRE.md`, nothing else: it depends on iceoryx2 and `tsm-core` only.

#![warn(missing_docs)]

pub mod ipc;
pub mod layout;
pub mod stack;
