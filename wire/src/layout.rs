//! The wire layouts as data, computed from the sample types themselves (`offset_of!`,
//! `size_of`, `align_of`, the iceoryx2 type names): what `supervisor wire --json` prints and
//! what `docs/WIRE.md` is checked against.

use core::mem::{align_of, offset_of, size_of};

use iceoryx2::prelude::ZeroCopySend;
use serde::Serialize;

use crate::ipc::{Diagnostics, StateSample, TickRecord, TorqueSample, LAYOUT_VERSION};
use crate::stack::{ServiceQos, SERVICE_QOS};

/// One field of a sample.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FieldLayout {
    /// Field name.
    pub name: &'static str,
    /// Byte offset from the start of the sample.
    pub offset: usize,
    /// Size in bytes.
    pub size: usize,
    /// Element type and count: `u64`, `u32`, `f64[2]`.
    #[serde(rename = "type")]
    pub ty: String,
    /// Unit or meaning (`ns`, `rad`, `N·m`, `code`, …).
    pub unit: &'static str,
}

/// One sample type.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct TypeLayout {
    /// The Rust name (`TorqueSample`).
    pub name: &'static str,
    /// The iceoryx2 type name peers must use (`tsm-rt/TorqueSample/v5/dof2`).
    pub type_name: &'static str,
    /// `size_of`.
    pub size: usize,
    /// `align_of`.
    pub align: usize,
    /// Fields in order.
    pub fields: Vec<FieldLayout>,
}

/// A service and the settings the supervisor creates it with.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ServiceLayout {
    /// `tsm-rt/{NAME}/state` and so on.
    pub name: String,
    /// The payload's Rust name.
    pub payload: &'static str,
    /// Who publishes, who subscribes.
    pub direction: &'static str,
    /// The settings.
    #[serde(flatten)]
    pub qos: ServiceQos,
}

/// Everything a foreign process writes against, for an arm of `dof` joints.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct WireLayout {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// Joints.
    pub dof: usize,
    /// The services of a stack (NAME left as `{NAME}`).
    pub services: Vec<ServiceLayout>,
    /// The per-DOF samples.
    pub types: Vec<TypeLayout>,
}

fn ty(size: usize, elem: &str, elem_size: usize) -> String {
    if size == elem_size {
        elem.to_string()
    } else {
        format!("{elem}[{}]", size / elem_size)
    }
}

macro_rules! fields {
    ($t:ty; $($f:ident : $elem:ident, $unit:literal);+ $(;)?) => {{
        let probe = <$t>::default();
        vec![$({
            let size = core::mem::size_of_val(&probe.$f);
            let (elem, elem_size) = elem_of!($elem);
            FieldLayout { name: stringify!($f), offset: offset_of!($t, $f), size, ty: ty(size, elem, elem_size), unit: $unit }
        }),+]
    }};
}

macro_rules! elem_of {
    (u64) => {
        ("u64", 8)
    };
    (u32) => {
        ("u32", 4)
    };
    (i32) => {
        ("i32", 4)
    };
    (f64) => {
        ("f64", 8)
    };
}

fn type_layout<T: ZeroCopySend>(name: &'static str, fields: Vec<FieldLayout>) -> TypeLayout {
    // SAFETY: reading a type name.
    let type_name = unsafe { <T as ZeroCopySend>::type_name() };
    TypeLayout { name, type_name, size: size_of::<T>(), align: align_of::<T>(), fields }
}

/// The layouts for an arm of `N` joints.
pub fn wire_layout<const N: usize>() -> WireLayout {
    let state = type_layout::<StateSample<N>>(
        "StateSample",
        fields!(StateSample<N>;
            tick: u64, "tick k";
            seq: u64, "count";
            t_ideal_ns: u64, "ns";
            t_sent_ns: u64, "ns";
            plant_time: f64, "s";
            q: f64, "rad";
            qd: f64, "rad/s";
            qr: f64, "rad";
            qdr: f64, "rad/s";
            qddr: f64, "rad/s²";
            r: f64, "-";
            flags: u32, "bits";
            reserved: u32, "0";
        ),
    );
    let torque = type_layout::<TorqueSample<N>>(
        "TorqueSample",
        fields!(TorqueSample<N>;
            tick: u64, "tick k";
            state_seq: u64, "count";
            u: f64, "N·m";
            t_state_received_ns: u64, "ns";
            t_torque_sent_ns: u64, "ns";
            compute_ns: u64, "ns";
            flags: u32, "bits";
            reserved: u32, "0";
        ),
    );
    let diagnostics = type_layout::<Diagnostics<N>>(
        "Diagnostics",
        fields!(Diagnostics<N>;
            tick: u64, "tick k";
            state_seq: u64, "count";
            s: f64, "-";
            k_hat: f64, "-";
            b_hat: f64, "-";
            law: u32, "code";
            branch: u32, "code";
            saturated: u32, "0/1";
            link_lost: u32, "0/1";
            link_discarded: u32, "count";
            reserved: u32, "0";
            u: f64, "N·m";
        ),
    );
    let record = type_layout::<TickRecord<N>>(
        "TickRecord",
        fields!(TickRecord<N>;
            tick: u64, "tick k";
            t: f64, "s";
            qr: f64, "rad";
            q: f64, "rad";
            qd: f64, "rad/s";
            u: f64, "N·m";
            state_seq: u64, "count";
            u_applied: f64, "N·m";
            t_ideal_ns: u64, "ns";
            t_wake_ns: u64, "ns";
            t_state_sent_ns: u64, "ns";
            t_state_received_ns: u64, "ns";
            t_torque_sent_ns: u64, "ns";
            t_torque_received_ns: u64, "ns";
            compute_ns: u64, "ns";
            stale: u32, "count";
            duplicate: u32, "count";
            fallback: u32, "code";
            miss: u32, "code";
            flags: u32, "bits";
            age: u32, "ticks";
            link_lost: u32, "count";
            link_discarded: u32, "count";
        ),
    );
    let payload_of = |service: &str| match service {
        "state" => "StateSample",
        "torque" => "TorqueSample",
        "diagnostics" => "Diagnostics",
        "record" => "TickRecord",
        "plant-cmd" => "PlantCommand",
        "controller-cmd" => "ControllerCommand",
        "lifecycle" => "Lifecycle",
        _ => "?",
    };
    let services = SERVICE_QOS
        .iter()
        .map(|(service, direction, qos)| ServiceLayout {
            name: format!("tsm-rt/{{NAME}}/{service}"),
            payload: payload_of(service),
            direction,
            qos: *qos,
        })
        .collect();
    WireLayout { layout_version: LAYOUT_VERSION, dof: N, services, types: vec![state, torque, diagnostics, record] }
}

/// [`wire_layout`] for a run-time joint count (1 to [`tsm_core::dof::MAX_DOF`]).
pub fn wire_layout_for(dof: usize) -> Option<WireLayout> {
    tsm_core::with_dof!(dof, N => Some(wire_layout::<N>()), else None)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_cover_every_byte() {
        for dof in 1..=tsm_core::dof::MAX_DOF {
            let w = wire_layout_for(dof).unwrap();
            for t in &w.types {
                let mut end = 0;
                for f in &t.fields {
                    assert_eq!(f.offset, end, "{} {}: a gap before it", t.type_name, f.name);
                    end = f.offset + f.size;
                }
                assert_eq!(end, t.size, "{}: padding at the end", t.type_name);
            }
        }
        let w = wire_layout::<2>();
        assert_eq!(w.types[1].size, 64);
        assert_eq!(w.types[1].type_name, "tsm-rt/TorqueSample/v5/dof2");
    }
}
