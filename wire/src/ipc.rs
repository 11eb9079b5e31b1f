//! What crosses the process boundary: the iceoryx2 sample types of the stack and the names of
//! its services.
//!
//! ```text
//!            state (StateSample)                 torque (TorqueSample)
//! plant-proc ───────────────────▶ controller-proc ──────────────────▶ plant-proc
//!     │ record (TickRecord, deep buffer)         ▲ controller-cmd (ControllerCommand)
//!     ▼                                          │
//! supervisor ─── plant-cmd (PlantCommand) ──▶ plant-proc
//!     ▲  control (ControlRequest → ControlResponse, request-response): supervisor CLI verbs
//!     ├─ lifecycle (Lifecycle): tsm-rt's children say ready / exiting (typed fields)
//!     └─ diagnostics (Diagnostics): controller-proc's law internals, optional
//! ```
//!
//! The wire a foreign controller speaks is only `state` (subscribe) and `torque` (publish); see
//! `docs/WIRE.md` (checked against these types by `supervisor wire --json`).
//!
//! Every type is `#[repr(C)]`, `ZeroCopySend`, fixed-size, and carries a stable
//! `#[type_name]` so that processes built separately agree on it. All services of one stack are
//! named `tsm-rt/<NAME>/<service>`, so stacks under different names never meet.

use iceoryx2::prelude::ZeroCopySend;

use tsm_core::LawId;

/// Version of the per-DOF sample layouts ([`StateSample`], [`TorqueSample`], [`Diagnostics`],
/// [`TickRecord`]); part of their type names (`tsm-rt/StateSample/v5/dof2`), so incompatible
/// builds refuse each other with a clear `IncompatibleTypes` instead of misreading bytes.
///
/// The version rule (docs/WIRE.md): any change of a field, its type, order or meaning in one of
/// these samples bumps this number and every one of their type names. Service names do not
/// carry it, so that a peer of another version meets the service and is refused by type name
/// rather than waiting on a service that never appears. The fixed-size internal messages
/// (commands, lifecycle, control) carry their own `/vK` and bump it when they change.
pub const LAYOUT_VERSION: u32 = 5;

/// Implements `ZeroCopySend` for a sample generic over the joint count `N`, with a type name
/// that carries the version and the DOF (`tsm-rt/StateSample/v5/dof6`), so that a 2-joint
/// controller and a 7-joint plant refuse each other with `IncompatibleTypes`.
macro_rules! zero_copy_send_per_dof {
    ($ty:ident, $base:literal) => {
        // SAFETY: `$ty<N>` is `#[repr(C)]`, `Copy`, and holds only numbers and arrays of
        // numbers; its name names its layout (base, version and N).
        unsafe impl<const N: usize> ZeroCopySend for $ty<N> {
            unsafe fn type_name() -> &'static str {
                const NAMES: [&str; tsm_core::dof::MAX_DOF + 1] = [
                    concat!($base, "/dof0"),
                    concat!($base, "/dof1"),
                    concat!($base, "/dof2"),
                    concat!($base, "/dof3"),
                    concat!($base, "/dof4"),
                    concat!($base, "/dof5"),
                    concat!($base, "/dof6"),
                    concat!($base, "/dof7"),
                ];
                NAMES[N]
            }
        }
    };
}

/// A wire code that is not one of its type's values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} code {code}")]
pub struct UnknownCode {
    /// Which code table.
    pub what: &'static str,
    /// The number received.
    pub code: u32,
}

/// Defines a `#[repr(transparent)]` wire code over `u32`, its named values, and its
/// `TryFrom<u32>` / `From<_> for u32` conversions.
macro_rules! wire_code {
    ($(#[$meta:meta])* $name:ident, $what:literal { $($(#[$vmeta:meta])* $value:ident = $n:expr),+ $(,)? }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
        #[repr(transparent)]
        pub struct $name(u32);

        // SAFETY: `#[repr(transparent)]` over a `u32`: plain bytes, no pointers.
        unsafe impl ZeroCopySend for $name {}

        impl $name {
            $($(#[$vmeta])* pub const $value: Self = Self($n);)+

            /// The code as a sample carries it, known or not (a name of an unknown code reads
            /// `unknown` where it is printed): for reading back what was stored from a sample.
            pub const fn from_wire(code: u32) -> Self {
                Self(code)
            }
        }

        impl TryFrom<u32> for $name {
            type Error = UnknownCode;
            fn try_from(code: u32) -> Result<Self, UnknownCode> {
                match code {
                    $($n => Ok(Self::$value),)+
                    _ => Err(UnknownCode { what: $what, code }),
                }
            }
        }

        impl From<$name> for u32 {
            fn from(c: $name) -> u32 {
                c.0
            }
        }
    };
}

/// Flag of [`StateSample::flags`]: this is the last tick of the run.
pub const STATE_LAST: u32 = 1;

/// Plant state at tick `k` of an `N`-joint arm, sent by `plant-proc` to `controller-proc`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct StateSample<const N: usize> {
    /// Tick `k`.
    pub tick: u64,
    /// Sequence number of the sample (counts every state sent, also repeats).
    pub seq: u64,
    /// Ideal (scheduled) time of the tick, CLOCK_MONOTONIC ns (lockstep: when it was sent).
    pub t_ideal_ns: u64,
    /// When the plant sent this sample, CLOCK_MONOTONIC ns.
    pub t_sent_ns: u64,
    /// Plant (simulated) time `t = k·h`, s.
    pub plant_time: f64,
    /// Joint angles `q`, rad.
    pub q: [f64; N],
    /// Joint velocities `q̇`, rad/s.
    pub qd: [f64; N],
    /// Reference `q_r`, rad.
    pub qr: [f64; N],
    /// Reference `q̇_r`, rad/s.
    pub qdr: [f64; N],
    /// Reference `q̈_r`, rad/s².
    pub qddr: [f64; N],
    /// Reference input `r`.
    pub r: [f64; N],
    /// [`STATE_LAST`] and future flags.
    pub flags: u32,
    /// Padding.
    pub reserved: u32,
}

zero_copy_send_per_dof!(StateSample, "tsm-rt/StateSample/v5");

impl<const N: usize> Default for StateSample<N> {
    fn default() -> Self {
        Self {
            tick: 0,
            seq: 0,
            t_ideal_ns: 0,
            t_sent_ns: 0,
            plant_time: 0.0,
            q: [0.0; N],
            qd: [0.0; N],
            qr: [0.0; N],
            qdr: [0.0; N],
            qddr: [0.0; N],
            r: [0.0; N],
            flags: 0,
            reserved: 0,
        }
    }
}

wire_code! {
    /// A law on the wire.
    LawCode, "law" {
        /// Chapter 3.
        CH3 = 3,
        /// Chapter 4.
        CH4 = 4,
    }
}

impl LawCode {
    /// The wire code of a law.
    pub const fn of(law: LawId) -> Self {
        match law {
            LawId::Ch3 => Self::CH3,
            LawId::Ch4 => Self::CH4,
        }
    }

    /// The law of this code (`None` for a code that names no law).
    pub const fn law(self) -> Option<LawId> {
        match self.0 {
            3 => Some(LawId::Ch3),
            4 => Some(LawId::Ch4),
            _ => None,
        }
    }
}

impl From<LawId> for LawCode {
    fn from(law: LawId) -> Self {
        Self::of(law)
    }
}

wire_code! {
    /// The branch of the law that produced a torque (Chapter 3/4 switching logic), or none.
    BranchCode, "branch" {
        /// The first tick (no previous state).
        FIRST_TICK = 0,
        /// The law's ordinary branch.
        OTHERWISE = 1,
        /// The switching branch.
        SWITCHING = 2,
        /// Inside the boundary layer.
        BOUNDARY_LAYER = 3,
        /// No law output (the plant applied a fallback).
        NONE = 255,
    }
}

/// Torque answering the state of tick `tick`, sent by the controller (`controller-proc` or a
/// foreign one) to `plant-proc`: only what every controller knows.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct TorqueSample<const N: usize> {
    /// The tick whose state this answers ([`StateSample::tick`]).
    pub tick: u64,
    /// Sequence number of the answered state sample ([`StateSample::seq`]).
    pub state_seq: u64,
    /// Torque `u`, N·m.
    pub u: [f64; N],
    /// When the controller received the state, CLOCK_MONOTONIC ns (0: not measured).
    pub t_state_received_ns: u64,
    /// When the controller sent this torque, CLOCK_MONOTONIC ns (0: not measured).
    pub t_torque_sent_ns: u64,
    /// Time the controller spent computing `u`, ns (0: not measured).
    pub compute_ns: u64,
    /// No flags are defined yet: send 0; receivers ignore bits they do not know.
    pub flags: u32,
    /// Padding, 0.
    pub reserved: u32,
}

zero_copy_send_per_dof!(TorqueSample, "tsm-rt/TorqueSample/v5");

impl<const N: usize> Default for TorqueSample<N> {
    fn default() -> Self {
        Self {
            tick: 0,
            state_seq: 0,
            u: [0.0; N],
            t_state_received_ns: 0,
            t_torque_sent_ns: 0,
            compute_ns: 0,
            flags: 0,
            reserved: 0,
        }
    }
}

/// The internals of the law behind one torque, published by `controller-proc` on the optional
/// diagnostics service right after the torque; the supervisor merges them into trace.csv by
/// tick. A foreign controller need not publish them (the columns stay empty).
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct Diagnostics<const N: usize> {
    /// The tick of the torque these describe.
    pub tick: u64,
    /// The state sequence number that torque answered.
    pub state_seq: u64,
    /// Sliding variable `s` of the active law.
    pub s: [f64; N],
    /// `k̂1..k̂7` after this tick's adaptation.
    pub k_hat: [f64; 7],
    /// `b̂0..b̂2` after this tick's adaptation.
    pub b_hat: [f64; 3],
    /// The law that produced `u`.
    pub law: LawCode,
    /// The law's branch.
    pub branch: BranchCode,
    /// 1 when the torque limit clipped `u`.
    pub saturated: u32,
    /// Real time with a `[link]`: 1 when the emulated link lost this torque (`controller-proc`
    /// holds torques for the link's delay) or, through a state link, this tick's state (then
    /// `branch` is [`BranchCode::NONE`]: the state never reached the law, `s` and `u` are
    /// NaN); 0 otherwise.
    pub link_lost: u32,
    /// Real time with a `[link]`: older samples in flight (torques; states through a state
    /// link) discarded because this one arrives no later; 0 otherwise.
    pub link_discarded: u32,
    /// Padding, 0.
    pub reserved: u32,
    /// The law's output `u` for the state of `tick` (what the torque carries, before the link).
    pub u: [f64; N],
}

zero_copy_send_per_dof!(Diagnostics, "tsm-rt/Diagnostics/v5");

impl<const N: usize> Default for Diagnostics<N> {
    fn default() -> Self {
        Self {
            tick: 0,
            state_seq: 0,
            s: [0.0; N],
            k_hat: [0.0; 7],
            b_hat: [0.0; 3],
            law: LawCode::default(),
            branch: BranchCode::default(),
            saturated: 0,
            link_lost: 0,
            link_discarded: 0,
            reserved: 0,
            u: [0.0; N],
        }
    }
}

wire_code! {
    /// What the plant applied when no valid torque arrived in time.
    FallbackCode, "fallback" {
        /// A valid torque for this tick arrived in time: none.
        NONE = 0,
        /// Held the last applied torque.
        HOLD = 1,
        /// Applied zero torque.
        ZERO = 2,
        /// Applied a damping torque `−D q̇`.
        DAMPING = 3,
    }
}

wire_code! {
    /// Why a tick missed its deadline.
    MissCode, "miss" {
        /// No miss.
        NONE = 0,
        /// No torque for this tick arrived before the deadline.
        NO_TORQUE = 1,
        /// The torque for this tick was not finite.
        NON_FINITE = 2,
    }
}

/// Flag of [`TickRecord::flags`]: the last record of the run.
pub const RECORD_LAST: u32 = 1;
/// Flag of [`TickRecord::flags`]: the plant is bringing the arm to rest (safe stop).
pub const RECORD_SAFE_STOP: u32 = 2;
/// Flag of [`TickRecord::flags`]: the state left the joint-angle or velocity envelope.
pub const RECORD_ENVELOPE: u32 = 4;
/// Flag of [`TickRecord::flags`]: the plant heard nothing from the supervisor in time.
pub const RECORD_SUPERVISOR_LOST: u32 = 8;
/// Flag of [`TickRecord::flags`]: lockstep: the torque did not come within the timeout.
pub const RECORD_LOCKSTEP_TIMEOUT: u32 = 16;
/// Flag of [`TickRecord::flags`]: real time, `overrun = "skip"`: the plant woke more than one
/// period behind its schedule and advanced the arm over this tick with the fallback torque,
/// without offering its state to the controller (the record's `miss` is `NO_TORQUE`).
pub const RECORD_SKIPPED: u32 = 32;
/// Flag of [`TickRecord::flags`]: the plant emulates a `[link]` (the `u_applied`, `age`,
/// `link_lost` and `link_discarded` fields are meaningful).
pub const RECORD_LINK: u32 = 64;
/// Flag of [`TickRecord::flags`]: the `[link]` carries the states (`path = "state"` or
/// `"both"`): the law's output for this tick's state is computed when the state reaches the
/// controller, later, so the record's `u` is NaN and the supervisor takes it from the tick's
/// [`Diagnostics`] (none: the state never reached the law).
pub const RECORD_LINK_STATE: u32 = 128;
/// [`TickRecord::age`] when no torque has arrived yet (the link's fallback acted).
pub const AGE_NONE: u32 = u32::MAX;

/// One tick as the plant saw it, sent to the supervisor for trace.csv and the statistics.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct TickRecord<const N: usize> {
    /// Tick `k`.
    pub tick: u64,
    /// Plant time `t = k·h`, s.
    pub t: f64,
    /// Reference `q_r`.
    pub qr: [f64; N],
    /// Joint angles at `t`.
    pub q: [f64; N],
    /// Joint velocities at `t`.
    pub qd: [f64; N],
    /// Torque applied over `[t, t+h)`; with [`RECORD_LINK`], the law's output computed from
    /// this tick's state (what acted on the plant is `u_applied`).
    pub u: [f64; N],
    /// Sequence number of the state the applied torque answered (0 under a fallback).
    pub state_seq: u64,
    /// [`RECORD_LINK`]: the torque in effect at `t` (the newest arrived by then).
    pub u_applied: [f64; N],
    /// Ideal tick time, ns.
    pub t_ideal_ns: u64,
    /// When the plant woke for the tick, ns.
    pub t_wake_ns: u64,
    /// When the state was sent, ns.
    pub t_state_sent_ns: u64,
    /// When the controller received it, ns (0 without a torque).
    pub t_state_received_ns: u64,
    /// When the controller sent the torque, ns (0 without a torque).
    pub t_torque_sent_ns: u64,
    /// When the plant received the torque, ns (0 without a torque).
    pub t_torque_received_ns: u64,
    /// Law step time, ns.
    pub compute_ns: u64,
    /// Torques discarded at this tick because they answered another tick (stale/late).
    pub stale: u32,
    /// Torques discarded because they repeated one already taken.
    pub duplicate: u32,
    /// What the plant applied instead of a torque, if anything.
    pub fallback: FallbackCode,
    /// Why the tick missed its deadline, if it did.
    pub miss: MissCode,
    /// [`RECORD_LAST`].
    pub flags: u32,
    /// [`RECORD_LINK`]: age in ticks of the newest torque applied over the tick (`k − j` for
    /// the torque of tick `j`), [`AGE_NONE`] before the first arrival.
    pub age: u32,
    /// [`RECORD_LINK`]: 1 when this tick's torque (or, through a state link, this tick's
    /// state or the torque answering it) was lost on the link.
    pub link_lost: u32,
    /// [`RECORD_LINK`]: samples (torques, and states through a state link) discarded at this
    /// tick because a newer one arrives no later.
    pub link_discarded: u32,
}

zero_copy_send_per_dof!(TickRecord, "tsm-rt/TickRecord/v5");

impl<const N: usize> Default for TickRecord<N> {
    fn default() -> Self {
        Self {
            tick: 0,
            t: 0.0,
            qr: [0.0; N],
            q: [0.0; N],
            qd: [0.0; N],
            u: [0.0; N],
            state_seq: 0,
            u_applied: [0.0; N],
            t_ideal_ns: 0,
            t_wake_ns: 0,
            t_state_sent_ns: 0,
            t_state_received_ns: 0,
            t_torque_sent_ns: 0,
            t_torque_received_ns: 0,
            compute_ns: 0,
            stale: 0,
            duplicate: 0,
            fallback: FallbackCode::NONE,
            miss: MissCode::NONE,
            flags: 0,
            age: 0,
            link_lost: 0,
            link_discarded: 0,
        }
    }
}

wire_code! {
    /// A command from the supervisor to the plant.
    PlantCmd, "plant command" {
        /// Start ticking (sent once both children are ready).
        START = 1,
        /// Stop after the current tick.
        STOP = 2,
        /// The supervisor is alive (sent every 100 ms).
        HEARTBEAT = 3,
        /// Bring the arm to rest, then end the run.
        SAFE_STOP = 4,
    }
}

/// A command from the supervisor to `plant-proc`.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("tsm-rt/PlantCommand/v1")]
#[repr(C)]
pub struct PlantCommand {
    /// What to do.
    pub kind: PlantCmd,
    /// Padding.
    pub reserved: u32,
    /// CLOCK_MONOTONIC ns at which tick 0 is scheduled (START; 0 = as soon as received).
    pub t0_ns: u64,
}

/// `at_tick` of a [`ControllerCommand`] meaning "at the next tick boundary".
pub const NEXT_TICK: u64 = u64::MAX;

/// A law switch from the supervisor to `controller-proc`.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("tsm-rt/ControllerCommand/v1")]
#[repr(C)]
pub struct ControllerCommand {
    /// Law to switch to.
    pub law: LawCode,
    /// Padding.
    pub reserved: u32,
    /// First tick of the new law, or [`NEXT_TICK`].
    pub at_tick: u64,
    /// Request id, echoed in the torque stream's switch.
    pub id: u64,
}

wire_code! {
    /// The role of a process of a stack.
    Role, "role" {
        /// `plant-proc`.
        PLANT = 1,
        /// `controller-proc`.
        CONTROLLER = 2,
    }
}

wire_code! {
    /// A lifecycle event of a child process.
    LifecycleEvent, "lifecycle event" {
        /// Ports open; waiting for START (plant) or state samples (controller).
        READY = 1,
        /// Leaving normally.
        EXITING = 2,
        /// Leaving because of an error; `detail` says why.
        FAILED = 3,
    }
}

/// Length of the fixed text fields.
pub const TEXT_LEN: usize = 160;

/// The remote side's sign of life across a link (`tsm-rt/NAME/heartbeat`): a controller on
/// another host (`controller-proc --remote`) publishes one every
/// [`HEARTBEAT_PERIOD_MS`] ms, from its start until it leaves; the plant's supervisor, which
/// cannot see the remote process, watches it (with the torque flow). The tunnel carries no
/// request-response, hence a publish-subscribe service.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("tsm-rt/Heartbeat/v1")]
#[repr(C)]
pub struct Heartbeat {
    /// Counts from 0 at the sender's start.
    pub seq: u64,
    /// The sender's CLOCK_MONOTONIC at sending, ns (its own host's clock: for people only).
    pub t_sent_ns: u64,
    /// The last state tick the sender answered, or `u64::MAX` before the first.
    pub last_tick: u64,
    /// States answered so far.
    pub answered: u64,
    /// The sender's process id (on its host).
    pub pid: u32,
    /// Who sends it ([`Role::CONTROLLER`]).
    pub role: Role,
}

/// How often a remote controller sends its [`Heartbeat`], ms.
pub const HEARTBEAT_PERIOD_MS: u64 = 100;

/// A child's ready / exiting message to the supervisor: typed fields, and a text for people
/// only (never parsed).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("tsm-rt/Lifecycle/v2")]
#[repr(C)]
pub struct Lifecycle {
    /// Who sends it.
    pub role: Role,
    /// What happened.
    pub event: LifecycleEvent,
    /// The child's process id.
    pub pid: u32,
    /// The core the child is pinned to, or −1 for none.
    pub pinned_core: i32,
    /// The SCHED_FIFO priority in effect, 0 for none.
    pub fifo_priority: i32,
    /// 1 when mlockall took effect.
    pub mlocked: u32,
    /// The plant's torque deadline after the tick start, ns (0: not the plant's message).
    pub deadline_ns: u64,
    /// EXITING / FAILED: ticks handled.
    pub ticks: u64,
    /// EXITING / FAILED: iceoryx2 sends of the steady state (tick 1 on).
    pub iceoryx2_sends: u64,
    /// EXITING / FAILED: heap allocations of the steady state (tick 1 on).
    pub steady_state_allocations: u64,
    /// EXITING / FAILED: sends that iceoryx2 refused.
    pub send_failures: u64,
    /// EXITING / FAILED: receives that iceoryx2 refused.
    pub receive_failures: u64,
    /// UTF-8 explanation for people (FAILED: why), NUL-padded; never parsed.
    pub detail: [u8; TEXT_LEN],
}

impl Default for Lifecycle {
    fn default() -> Self {
        Self {
            role: Role::default(),
            event: LifecycleEvent::default(),
            pid: 0,
            pinned_core: -1,
            fifo_priority: 0,
            mlocked: 0,
            deadline_ns: 0,
            ticks: 0,
            iceoryx2_sends: 0,
            steady_state_allocations: 0,
            send_failures: 0,
            receive_failures: 0,
            detail: [0; TEXT_LEN],
        }
    }
}

/// Copies `text` into a fixed NUL-padded field (truncating at a char boundary).
pub fn put_text<const L: usize>(field: &mut [u8; L], text: &str) {
    *field = [0; L];
    let mut end = text.len().min(L);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    field[..end].copy_from_slice(&text.as_bytes()[..end]);
}

/// The text of a fixed NUL-padded field.
pub fn get_text<const L: usize>(field: &[u8; L]) -> String {
    let end = field.iter().position(|b| *b == 0).unwrap_or(L);
    String::from_utf8_lossy(&field[..end]).into_owned()
}

wire_code! {
    /// The request of a CLI verb.
    RequestKind, "request" {
        /// `status`.
        STATUS = 1,
        /// `stats`.
        STATS = 2,
        /// `switch`.
        SWITCH = 3,
        /// `stop`.
        STOP = 4,
        /// `top`: STATUS and STATS with the last second's figures ([`ControlResponse`]'s
        /// `recent_*`).
        WATCH = 5,
    }
}

/// A CLI verb's request to a running supervisor.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("tsm-rt/ControlRequest/v1")]
#[repr(C)]
pub struct ControlRequest {
    /// Which verb.
    pub kind: RequestKind,
    /// Law for SWITCH.
    pub law: LawCode,
}

/// Percentiles p50, p90, p99, p99.9, p99.99, max, in ns, and the sample count.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("tsm-rt/Percentiles/v1")]
pub struct WirePercentiles {
    /// [p50, p90, p99, p99.9, p99.99, max].
    pub values: [u64; 6],
    /// Number of samples.
    pub count: u64,
}

wire_code! {
    /// The health of a child process.
    Health, "health" {
        /// Not started yet.
        STARTING = 0,
        /// Running.
        ALIVE = 1,
        /// Exited normally.
        EXITED = 2,
        /// Died or failed.
        DEAD = 3,
    }
}

wire_code! {
    /// The state of a run.
    RunState, "run state" {
        /// Children starting.
        STARTING = 0,
        /// Ticking.
        RUNNING = 1,
        /// Finished or stopping.
        STOPPING = 2,
    }
}

wire_code! {
    /// How the supervisor answered a [`ControlRequest`].
    ResponseStatus, "response status" {
        /// Carried out.
        OK = 1,
        /// `switch`: the law asked for is already active (nothing to do; a success).
        ALREADY_ACTIVE = 2,
        /// The request kind is not one the supervisor knows.
        UNKNOWN_REQUEST = 3,
        /// `switch`: the stack is not running (starting or stopping).
        NOT_RUNNING = 4,
        /// `switch`: the law code names no law.
        BAD_LAW = 5,
        /// `switch`: the run ended before the switch took effect.
        RUN_ENDED = 6,
    }
}

impl ResponseStatus {
    /// Whether the request succeeded ([`Self::OK`] or [`Self::ALREADY_ACTIVE`]).
    pub fn is_success(self) -> bool {
        self == Self::OK || self == Self::ALREADY_ACTIVE
    }
}

/// Length of a [`WatchEvent`]'s text.
pub const EVENT_TEXT_LEN: usize = 120;

/// Events a [`ControlResponse`] carries (the newest).
pub const WATCH_EVENTS: usize = 8;

/// Length of [`ControlResponse::out_dir`].
pub const PATH_LEN: usize = 512;

wire_code! {
    /// What a [`WatchEvent`] reports.
    WatchEventKind, "watch event" {
        /// No event (an empty slot).
        NONE = 0,
        /// A law switch took effect.
        LAW_SWITCH = 1,
        /// The fault policy saw a fault (its reaction in the text).
        FAULT = 2,
    }
}

/// Something that happened in a run, for `top`: a law switch or a fault.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("tsm-rt/WatchEvent/v1")]
#[repr(C)]
pub struct WatchEvent {
    /// The tick it happened at.
    pub tick: u64,
    /// What it is.
    pub kind: WatchEventKind,
    /// LAW_SWITCH: the law switched to (else NONE).
    pub law: LawCode,
    /// UTF-8 description for people, NUL-padded; never parsed.
    pub text: [u8; EVENT_TEXT_LEN],
}

impl Default for WatchEvent {
    fn default() -> Self {
        Self { tick: 0, kind: WatchEventKind::NONE, law: LawCode::default(), text: [0; EVENT_TEXT_LEN] }
    }
}

/// The supervisor's answer to a [`ControlRequest`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("tsm-rt/ControlResponse/v3")]
#[repr(C)]
pub struct ControlResponse {
    /// How the request was answered.
    pub status: ResponseStatus,
    /// State of the run.
    pub state: RunState,
    /// Active law.
    pub active_law: LawCode,
    /// `plant-proc`'s health.
    pub plant_health: Health,
    /// `controller-proc`'s health.
    pub controller_health: Health,
    /// 1 for real-time mode, 0 for lockstep.
    pub realtime: u32,
    /// Last tick recorded.
    pub tick: u64,
    /// Ticks in the run.
    pub ticks_total: u64,
    /// For SWITCH: the tick at which the new law took effect.
    pub switch_tick: u64,
    /// Deadline misses so far.
    pub deadline_misses: u64,
    /// Tick rate, Hz.
    pub rate_hz: f64,
    /// Round trip state sent → torque received.
    pub roundtrip: WirePercentiles,
    /// Tick lateness against the ideal schedule.
    pub lateness: WirePercentiles,
    /// Controller compute time.
    pub compute: WirePercentiles,
    /// State one-way latency.
    pub state_oneway: WirePercentiles,
    /// Torque one-way latency.
    pub torque_oneway: WirePercentiles,
    /// UTF-8 message, NUL-padded (errors, scenario name).
    pub message: [u8; TEXT_LEN],
    /// WATCH: round trip over the last second of ticks drained (at most one second's worth).
    pub recent_roundtrip: WirePercentiles,
    /// WATCH: tick lateness over the same ticks.
    pub recent_lateness: WirePercentiles,
    /// WATCH: controller compute time over the same ticks.
    pub recent_compute: WirePercentiles,
    /// WATCH: ticks in that window.
    pub recent_ticks: u64,
    /// WATCH: deadline misses among them.
    pub recent_misses: u64,
    /// Joints of the arm (the entries of `abs_e` and `abs_u` that count).
    pub dof: u32,
    /// Padding.
    pub reserved: u32,
    /// `|e| = |q − q_r|` per joint at the last tick drained, rad.
    pub abs_e: [f64; tsm_core::dof::MAX_DOF],
    /// `|u|` per joint at the last tick drained (the torque that acted), N·m.
    pub abs_u: [f64; tsm_core::dof::MAX_DOF],
    /// Events of the run so far (law switches, faults).
    pub events_total: u64,
    /// The newest of them, oldest first: `min(events_total, WATCH_EVENTS)` entries.
    pub events: [WatchEvent; WATCH_EVENTS],
    /// The last law switch of the run (kind NONE before the first), kept apart from `events`
    /// so that a flood of faults does not hide it.
    pub last_switch: WatchEvent,
    /// The run's output directory (absolute, UTF-8, NUL-padded): summary.json says how the run
    /// ended once the stack is gone.
    pub out_dir: [u8; PATH_LEN],
}

impl Default for ControlResponse {
    fn default() -> Self {
        Self {
            status: ResponseStatus::default(),
            state: RunState::default(),
            active_law: LawCode::default(),
            plant_health: Health::default(),
            controller_health: Health::default(),
            realtime: 0,
            tick: 0,
            ticks_total: 0,
            switch_tick: 0,
            deadline_misses: 0,
            rate_hz: 0.0,
            roundtrip: WirePercentiles::default(),
            lateness: WirePercentiles::default(),
            compute: WirePercentiles::default(),
            state_oneway: WirePercentiles::default(),
            torque_oneway: WirePercentiles::default(),
            message: [0; TEXT_LEN],
            recent_roundtrip: WirePercentiles::default(),
            recent_lateness: WirePercentiles::default(),
            recent_compute: WirePercentiles::default(),
            recent_ticks: 0,
            recent_misses: 0,
            dof: 0,
            reserved: 0,
            abs_e: [0.0; tsm_core::dof::MAX_DOF],
            abs_u: [0.0; tsm_core::dof::MAX_DOF],
            events_total: 0,
            events: [WatchEvent::default(); WATCH_EVENTS],
            last_switch: WatchEvent::default(),
            out_dir: [0; PATH_LEN],
        }
    }
}

/// A stack name that can be used in service names.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid stack name `{0}`: use 1 to 48 characters from A-Z a-z 0-9 _ - .")]
pub struct InvalidStackName(pub String);

/// Checks a stack NAME.
pub fn validate_stack_name(name: &str) -> Result<(), InvalidStackName> {
    let ok = !name.is_empty()
        && name.len() <= 48
        && name.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'));
    if ok {
        Ok(())
    } else {
        Err(InvalidStackName(name.to_string()))
    }
}

/// Prefix of every tsm-rt service name.
pub const SERVICE_PREFIX: &str = "tsm-rt/";

/// The service names of the stack `name`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    /// Plant → controller states.
    pub state: String,
    /// Controller → plant torques.
    pub torque: String,
    /// Plant → supervisor records.
    pub record: String,
    /// Supervisor → plant commands.
    pub plant_cmd: String,
    /// Supervisor → controller commands.
    pub controller_cmd: String,
    /// Children → supervisor lifecycle.
    pub lifecycle: String,
    /// Controller → supervisor law internals (optional).
    pub diagnostics: String,
    /// CLI → supervisor requests.
    pub control: String,
    /// Remote controller → supervisor heartbeats (two hosts only).
    pub heartbeat: String,
    /// The event that wakes a host's `link-proc` after a publish (two hosts only; created by
    /// `link-proc`, never relayed).
    pub link_wake: String,
}

impl ServiceNames {
    /// The names for stack `name` (not validated here).
    pub fn of(name: &str) -> Self {
        let n = |s: &str| format!("{SERVICE_PREFIX}{name}/{s}");
        Self {
            state: n("state"),
            torque: n("torque"),
            record: n("record"),
            plant_cmd: n("plant-cmd"),
            controller_cmd: n("controller-cmd"),
            lifecycle: n("lifecycle"),
            diagnostics: n("diagnostics"),
            control: n("control"),
            heartbeat: n("heartbeat"),
            link_wake: n("link-wake"),
        }
    }

    /// The stack name of a control service name, if it is one.
    pub fn stack_of_control(service: &str) -> Option<&str> {
        service.strip_prefix(SERVICE_PREFIX)?.strip_suffix("/control")
    }
}

/// Depth of the record service's subscriber buffer (ticks the supervisor may lag behind).
pub const RECORD_BUFFER: usize = 65_536;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        let n = ServiceNames::of("bench-1");
        assert_eq!(n.control, "tsm-rt/bench-1/control");
        assert_eq!(ServiceNames::stack_of_control(&n.control), Some("bench-1"));
        assert_eq!(ServiceNames::stack_of_control(&n.state), None);
        assert!(validate_stack_name("a.b_c-1").is_ok());
        assert!(validate_stack_name("a/b").is_err());
        assert!(validate_stack_name("").is_err());
    }

    #[test]
    fn text_fields_truncate_at_char_boundaries() {
        let mut f = [0u8; TEXT_LEN];
        put_text(&mut f, "δ".repeat(100).as_str());
        assert!(get_text(&f).chars().all(|c| c == 'δ'));
        put_text(&mut f, "ok");
        assert_eq!(get_text(&f), "ok");
    }

    #[test]
    fn wire_codes_round_trip() {
        assert_eq!(LawCode::try_from(4), Ok(LawCode::CH4));
        assert_eq!(u32::from(LawCode::of(LawId::Ch3)), 3);
        assert_eq!(LawCode::CH4.law(), Some(LawId::Ch4));
        assert_eq!(LawCode::default().law(), None);
        assert_eq!(u32::from(BranchCode::NONE), 255);
        assert_eq!(PlantCmd::try_from(4), Ok(PlantCmd::SAFE_STOP));
        assert_eq!(Health::try_from(9), Err(UnknownCode { what: "health", code: 9 }));
        assert_eq!(std::mem::size_of::<Health>(), 4);
    }

    #[test]
    fn sample_sizes_are_stable() {
        assert_eq!(std::mem::size_of::<StateSample<2>>(), 144);
        assert_eq!(std::mem::size_of::<TorqueSample<2>>(), 64);
        assert_eq!(std::mem::size_of::<StateSample<7>>(), 384);
        // SAFETY: reading a type name.
        let (a, b) = unsafe { (StateSample::<2>::type_name(), StateSample::<7>::type_name()) };
        assert_eq!((a, b), ("tsm-rt/StateSample/v5/dof2", "tsm-rt/StateSample/v5/dof7"));
        let v = format!("/v{LAYOUT_VERSION}/");
        // SAFETY: reading type names.
        let names = unsafe {
            [
                StateSample::<2>::type_name(),
                TorqueSample::<2>::type_name(),
                Diagnostics::<2>::type_name(),
                TickRecord::<2>::type_name(),
            ]
        };
        assert!(names.iter().all(|n| n.contains(&v)), "{names:?} must carry {v}");
    }
}
