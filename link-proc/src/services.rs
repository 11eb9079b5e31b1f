//! The services of a stack that cross between the two hosts, which way each goes, how its
//! Zenoh publisher treats a full queue and why, and the key expressions they travel under.
//!
//! Every sample crosses as the bytes of its payload, exactly as the wire contract lays them
//! out (docs/WIRE.md): the link never decodes a sample. What the far side needs to create the
//! services with the same types and settings travels once, as a [`Description`] that the
//! plant's host answers a query with.

use serde::{Deserialize, Serialize};

/// Which way a service's samples cross.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// From the plant's host to the controller's.
    ToController,
    /// From the controller's host to the plant's.
    ToPlant,
}

/// What a service's Zenoh publisher does when the link's queue for it is full (Zenoh's
/// `CongestionControl`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Congestion {
    /// Drop the sample (after Zenoh's `wait_before_drop`).
    Drop,
    /// Wait for room (up to Zenoh's `wait_before_close`, then the session closes).
    Block,
}

/// One service that crosses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Crossing {
    /// The name after `tsm-rt/NAME/`.
    pub leaf: &'static str,
    /// Which way it goes.
    pub direction: Direction,
    /// Its publisher's congestion control.
    pub congestion: Congestion,
    /// Why that congestion control.
    pub why: &'static str,
}

/// The services that cross, in the order a host's sender drains them when it wakes: on the
/// plant's host the commands before the state (both go at Zenoh's real-time priority, one
/// ordered stream, so a switch published before a state reaches the controller before that
/// state), on the controller's host the torque first (it is on the round trip), then what
/// only the supervisor reads. The plant's records, the supervisor's plant commands and the
/// request-response control service stay on the plant's host.
pub const CROSSING: [Crossing; 6] = [
    Crossing {
        leaf: "controller-cmd",
        direction: Direction::ToController,
        congestion: Congestion::Block,
        why: "a law switch must not be lost, and there are a handful a run: waiting for room costs nothing in steady state",
    },
    Crossing {
        leaf: "state",
        direction: Direction::ToController,
        congestion: Congestion::Drop,
        why: "only the newest state is answered; waiting for room would hold the newer states behind an old one, and a state that does not arrive is a counted miss with the plant's fallback",
    },
    Crossing {
        leaf: "torque",
        direction: Direction::ToPlant,
        congestion: Congestion::Drop,
        why: "a torque is worth its tick only; one held back is stale when it lands, and a missing one is the plant's fallback",
    },
    Crossing {
        leaf: "diagnostics",
        direction: Direction::ToPlant,
        congestion: Congestion::Block,
        why: "one a tick, and the record of the run needs every one (trace.csv's law internals; lockstep is byte-identical to simulate only with all of them); it waits only when the real-time queue is full, when the torques are late anyway",
    },
    Crossing {
        leaf: "heartbeat",
        direction: Direction::ToPlant,
        congestion: Congestion::Drop,
        why: "periodic: the next one replaces a lost one, and the supervisor's timeout is ten periods",
    },
    Crossing {
        leaf: "lifecycle",
        direction: Direction::ToPlant,
        congestion: Congestion::Block,
        why: "ready and exiting (with the loop's counts) must arrive, and there are two a run",
    },
];

/// The crossing service `leaf`, if it is one.
pub fn crossing(leaf: &str) -> Option<&'static Crossing> {
    CROSSING.iter().find(|c| c.leaf == leaf)
}

/// The Zenoh key expression of service `leaf` of stack `stack`: the iceoryx2 service name,
/// `tsm-rt/NAME/leaf`.
pub fn key_expr(stack: &str, leaf: &str) -> String {
    format!("{}{stack}/{leaf}", tsm_wire::ipc::SERVICE_PREFIX)
}

/// The key expression the plant's host answers with the stack's [`Description`].
pub fn description_key(stack: &str) -> String {
    format!("{}{stack}/link/services", tsm_wire::ipc::SERVICE_PREFIX)
}

/// The version of [`Description`]; a side refuses a description of another.
pub const DESCRIPTION_VERSION: u32 = 1;

/// A payload or user-header type as iceoryx2 records it in a service's static configuration.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TypeInfo {
    /// `true`: a slice of the type (iceoryx2's `Dynamic`); `false`: one value (`FixedSize`).
    pub slice: bool,
    /// The iceoryx2 type name (`tsm-rt/StateSample/v5/dof2`).
    pub name: String,
    /// Bytes.
    pub size: usize,
    /// Alignment, bytes.
    pub alignment: usize,
}

/// The settings a publish-subscribe service was created with: wire's [`ServiceQos`], the
/// settings the supervisor creates every service of a stack with, under the same names.
///
/// [`ServiceQos`]: tsm_wire::stack::ServiceQos
pub use tsm_wire::stack::ServiceQos as Settings;

/// One crossing service as the plant's host has it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ServiceDescription {
    /// The name after `tsm-rt/NAME/`.
    pub leaf: String,
    /// Its payload type.
    pub payload: TypeInfo,
    /// Its user header type (`()` for every tsm-rt service).
    pub user_header: TypeInfo,
    /// Its settings.
    pub settings: Settings,
}

/// The crossing services of one stack on the plant's host: what the controller's host
/// creates its side of them with, so that a process there opens them as it would on the
/// plant's host, and one built for other sample types is refused by iceoryx2 there.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Description {
    /// [`DESCRIPTION_VERSION`].
    pub version: u32,
    /// The stack.
    pub stack: String,
    /// Every service of [`CROSSING`], in its order.
    pub services: Vec<ServiceDescription>,
}

/// What is wrong with a description the peer sent.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DescriptionError {
    /// Not the JSON of a description.
    #[error("the peer's description of the services is not readable: {0}")]
    Unreadable(String),
    /// Another version of the description.
    #[error("the peer's link describes its services in version {theirs}, this one in {ours}: run the same tsm-rt on both hosts")]
    Version {
        /// The peer's.
        theirs: u32,
        /// This build's.
        ours: u32,
    },
    /// Another stack's.
    #[error("the peer's link carries stack `{theirs}`, not `{ours}`")]
    Stack {
        /// The peer's.
        theirs: String,
        /// This side's.
        ours: String,
    },
    /// Not exactly the crossing services.
    #[error("the peer's link describes the services {theirs:?}, not {ours:?}")]
    Services {
        /// The peer's.
        theirs: Vec<String>,
        /// [`CROSSING`]'s.
        ours: Vec<&'static str>,
    },
    /// A service whose samples the link cannot carry as one payload of bytes.
    #[error("service `{leaf}`: {what}")]
    Unsupported {
        /// The service.
        leaf: String,
        /// What is wrong.
        what: &'static str,
    },
}

impl Description {
    /// Reads and checks the description the peer sent for stack `stack`.
    pub fn parse(bytes: &[u8], stack: &str) -> Result<Self, DescriptionError> {
        let d: Self = serde_json::from_slice(bytes).map_err(|e| DescriptionError::Unreadable(e.to_string()))?;
        if d.version != DESCRIPTION_VERSION {
            return Err(DescriptionError::Version { theirs: d.version, ours: DESCRIPTION_VERSION });
        }
        if d.stack != stack {
            return Err(DescriptionError::Stack { theirs: d.stack, ours: stack.to_string() });
        }
        let theirs: Vec<String> = d.services.iter().map(|s| s.leaf.clone()).collect();
        let ours: Vec<&'static str> = CROSSING.iter().map(|c| c.leaf).collect();
        if theirs != ours {
            return Err(DescriptionError::Services { theirs, ours });
        }
        for s in &d.services {
            s.check()?;
        }
        Ok(d)
    }

    /// The JSON the plant's host answers with.
    pub fn to_json(&self) -> Vec<u8> {
        serde_json::to_vec(self).expect("a description is plain data")
    }

    /// The description of service `leaf`.
    pub fn service(&self, leaf: &str) -> Option<&ServiceDescription> {
        self.services.iter().find(|s| s.leaf == leaf)
    }
}

impl ServiceDescription {
    /// Whether the link can carry the service's samples: one value of a sized payload type
    /// each, and no user header (every tsm-rt service).
    pub fn check(&self) -> Result<(), DescriptionError> {
        let bad = |what| Err(DescriptionError::Unsupported { leaf: self.leaf.clone(), what });
        if self.payload.slice {
            return bad("its payload is a slice; the link carries one value a sample");
        }
        if self.payload.size == 0 || self.payload.alignment == 0 || !self.payload.alignment.is_power_of_two() {
            return bad("its payload type has no size or no valid alignment");
        }
        if self.user_header.size != 0 {
            return bad("it has a user header; the link carries payloads only");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_crossing_service_is_a_stack_service_and_each_direction_has_some() {
        let known: Vec<&str> = tsm_wire::stack::SERVICE_QOS.iter().map(|(s, _, _)| *s).chain(["heartbeat"]).collect();
        for c in &CROSSING {
            assert!(known.contains(&c.leaf), "{}", c.leaf);
            assert!(!c.why.is_empty());
        }
        for leaf in ["record", "plant-cmd", "control", "link-wake"] {
            assert!(crossing(leaf).is_none(), "{leaf} stays on the plant's host");
        }
        assert_eq!(crossing("state").unwrap().direction, Direction::ToController);
        assert_eq!(crossing("torque").unwrap().direction, Direction::ToPlant);
        // The round trip's samples drop rather than wait; the rare must-arrive ones wait.
        for (leaf, c) in [
            ("state", Congestion::Drop),
            ("torque", Congestion::Drop),
            ("diagnostics", Congestion::Block),
            ("lifecycle", Congestion::Block),
        ] {
            assert_eq!(crossing(leaf).unwrap().congestion, c, "{leaf}");
        }
        // Commands go out before the state of the same wake.
        let pos = |leaf| CROSSING.iter().position(|c| c.leaf == leaf).unwrap();
        assert!(pos("controller-cmd") < pos("state"));
        assert!(CROSSING.iter().filter(|c| c.direction == Direction::ToPlant).all(|c| pos(c.leaf) >= pos("torque")));
    }

    #[test]
    fn key_expressions_are_the_service_names() {
        assert_eq!(key_expr("a-1.b", "state"), "tsm-rt/a-1.b/state");
        assert_eq!(description_key("a"), "tsm-rt/a/link/services");
        assert_eq!(key_expr("a", "state"), tsm_wire::ipc::ServiceNames::of("a").state);
    }

    fn description() -> Description {
        let t = |name: &str, size| TypeInfo { slice: false, name: name.into(), size, alignment: 8 };
        let settings = |leaf: &str| {
            tsm_wire::stack::SERVICE_QOS
                .iter()
                .find(|(s, _, _)| *s == leaf)
                .map_or(tsm_wire::stack::HEARTBEAT_QOS, |(_, _, q)| *q)
        };
        Description {
            version: DESCRIPTION_VERSION,
            stack: "s".into(),
            services: CROSSING
                .iter()
                .map(|c| ServiceDescription {
                    leaf: c.leaf.into(),
                    payload: t(&format!("tsm-rt/{}/v1", c.leaf), 64),
                    user_header: TypeInfo { slice: false, name: "()".into(), size: 0, alignment: 1 },
                    settings: settings(c.leaf),
                })
                .collect(),
        }
    }

    #[test]
    fn a_description_round_trips_and_a_wrong_one_is_refused() {
        let d = description();
        assert_eq!(Description::parse(&d.to_json(), "s").unwrap(), d);
        assert_eq!(d.service("torque").unwrap().payload.name, "tsm-rt/torque/v1");
        assert!(matches!(Description::parse(b"{", "s"), Err(DescriptionError::Unreadable(_))));
        assert!(matches!(Description::parse(&d.to_json(), "t"), Err(DescriptionError::Stack { .. })));
        let mut v = d.clone();
        v.version += 1;
        assert!(matches!(Description::parse(&v.to_json(), "s"), Err(DescriptionError::Version { .. })));
        let mut fewer = d.clone();
        fewer.services.pop();
        assert!(matches!(Description::parse(&fewer.to_json(), "s"), Err(DescriptionError::Services { .. })));
        let mut header = d.clone();
        header.services[1].user_header.size = 8;
        assert!(matches!(
            Description::parse(&header.to_json(), "s"),
            Err(DescriptionError::Unsupported { leaf, .. }) if leaf == "state"
        ));
        let mut slice = d;
        slice.services[0].payload.slice = true;
        assert!(matches!(Description::parse(&slice.to_json(), "s"), Err(DescriptionError::Unsupported { .. })));
    }
}
