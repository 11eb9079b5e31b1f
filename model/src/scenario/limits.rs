//! The limits validation holds a scenario to, which its schema states as well.

/// The longest run, ticks.
pub const MAX_TICKS: u64 = 100_000_000;

/// The longest link delay and jitter scale, µs (60 s).
pub const MAX_LINK_US: f64 = 60e6;

/// The longest plant stall, ms (60 s).
pub const MAX_STALL_MS: f64 = 60_000.0;

/// The most law switches a scenario may schedule. Each `[[switch]]` entry is queued in
/// controller-proc's fixed array of pending switches (sized by this constant, so that the
/// controller allocates nothing per tick) when the run starts, and those still ahead again when
/// a controller is restarted. Validation refuses a scenario with more.
pub const MAX_LAW_SWITCHES: usize = 64;
