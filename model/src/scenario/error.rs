//! Why a scenario cannot be used: [`ScenarioError`] (the file, the key, the line and column
//! where known, the reason), and the typed [`ValidationError`] of the checks that the types
//! alone do not make (a [`KeyPath`] and a [`Reason`]).

use std::fmt;
use std::path::{Path, PathBuf};

use super::arm::ArmSource;
use super::joints::ShapeError;
use super::kinds::{DisturbanceKind, FaultKind, PlantModelKind};
use crate::dynamics::UrdfError;

/// A scenario that cannot be used, with where and why.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The file.
        file: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A `--set KEY=VALUE` override is malformed.
    #[error("--set {arg}: {reason}")]
    Override {
        /// The override as given (all of them when the patched table cannot be rendered).
        arg: String,
        /// What is wrong with it.
        reason: OverrideError,
    },
    /// The file is not valid TOML, or a key is unknown or of the wrong type or value (the
    /// parser's message).
    #[error("{}", Located { file, key, line_col: *line_col, reason })]
    Invalid {
        /// The file.
        file: PathBuf,
        /// The dotted key (`ch3.eta`), empty for the whole file.
        key: String,
        /// 1-based line and column, where known.
        line_col: Option<(usize, usize)>,
        /// Why.
        reason: String,
    },
    /// A value of the right type that validation refuses, or an arm that cannot be read.
    #[error("{}", Located { file, key: &error.key, line_col: *line_col, reason: &error.reason })]
    Refused {
        /// The file.
        file: PathBuf,
        /// 1-based line and column of the key's value, where known (not for a key that an
        /// override set, nor for one the file does not give).
        line_col: Option<(usize, usize)>,
        /// The key and why.
        error: Box<ValidationError>,
    },
}

impl ScenarioError {
    /// The dotted key the error is about (empty when it is about the whole file).
    pub fn key(&self) -> String {
        match self {
            ScenarioError::Invalid { key, .. } => key.clone(),
            ScenarioError::Refused { error, .. } => error.key.to_string(),
            ScenarioError::Io { .. } | ScenarioError::Override { .. } => String::new(),
        }
    }
}

/// `FILE[:LINE:COL]: key `KEY`: REASON`, or `FILE[:LINE:COL]: REASON` without a key.
struct Located<'a, K: fmt::Display, R: fmt::Display> {
    file: &'a Path,
    key: K,
    line_col: Option<(usize, usize)>,
    reason: R,
}

impl<K: fmt::Display, R: fmt::Display> fmt::Display for Located<'_, K, R> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some((l, c)) = self.line_col {
            write!(f, ":{l}:{c}")?;
        }
        let key = self.key.to_string();
        if key.is_empty() {
            write!(f, ": {}", self.reason)
        } else {
            write!(f, ": key `{key}`: {}", self.reason)
        }
    }
}

/// What is wrong with a `--set KEY=VALUE` override.
#[derive(Debug, thiserror::Error)]
pub enum OverrideError {
    /// No `=`.
    #[error("expected KEY=VALUE")]
    NoValue,
    /// The key, or a part of it between dots, is empty.
    #[error("empty key")]
    EmptyKey,
    /// A part of the key names a value that is not a table.
    #[error("`{0}` is not a table")]
    NotATable(String),
    /// The patched table cannot be written back as TOML.
    #[error(transparent)]
    Render(#[from] toml::ser::Error),
}

/// One step of a [`KeyPath`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeySegment {
    /// A table's key.
    Key(&'static str),
    /// An array's element.
    Index(usize),
}

/// A key in a scenario file, as its steps: `ch3.eta[3]` is `[Key("ch3"), Key("eta"),
/// Index(3)]`, `fault[0].ms` is `[Key("fault"), Index(0), Key("ms")]`. It displays dotted.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeyPath(Vec<KeySegment>);

impl KeyPath {
    /// A top-level key.
    pub fn new(key: &'static str) -> Self {
        Self(vec![KeySegment::Key(key)])
    }

    /// `self.key`.
    pub fn key(mut self, key: &'static str) -> Self {
        self.0.push(KeySegment::Key(key));
        self
    }

    /// `self[index]`.
    pub fn index(mut self, index: usize) -> Self {
        self.0.push(KeySegment::Index(index));
        self
    }

    /// The steps, from the top.
    pub fn segments(&self) -> &[KeySegment] {
        &self.0
    }
}

impl fmt::Display for KeyPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, s) in self.0.iter().enumerate() {
            match s {
                KeySegment::Key(k) if i == 0 => f.write_str(k)?,
                KeySegment::Key(k) => write!(f, ".{k}")?,
                KeySegment::Index(n) => write!(f, "[{n}]")?,
            }
        }
        Ok(())
    }
}

/// A value that validation refuses: the key and why.
#[derive(Debug, thiserror::Error)]
#[error("key `{key}`: {reason}")]
pub struct ValidationError {
    /// The key.
    pub key: KeyPath,
    /// Why.
    pub reason: Reason,
}

impl ValidationError {
    /// `key` is refused for `reason`.
    pub fn new(key: KeyPath, reason: Reason) -> Self {
        Self { key, reason }
    }
}

/// Which scheduled entry a time is missing from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScheduledEntry {
    /// A `[[fault]]`.
    Fault,
    /// A `[[switch]]`.
    Switch,
}

impl fmt::Display for ScheduledEntry {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ScheduledEntry::Fault => "fault",
            ScheduledEntry::Switch => "switch",
        })
    }
}

/// Why validation refuses a value.
#[derive(Debug, thiserror::Error)]
pub enum Reason {
    /// NaN or infinite.
    #[error("must be a finite number")]
    NotFinite,
    /// Zero or negative where only a positive value makes sense.
    #[error("{what} must be > 0, got {got}")]
    NotPositive {
        /// What the value is (`a mass`, `the tick length dt`).
        what: &'static str,
        /// The first offending value.
        got: f64,
    },
    /// Negative where zero is allowed.
    #[error("{what} must be ≥ 0")]
    Negative {
        /// What the values are (`inertias`).
        what: &'static str,
    },
    /// A per-joint value or matrix whose shape does not fit the arm.
    #[error("{shape} for {arm}")]
    Shape {
        /// What the shape should be.
        shape: ShapeError,
        /// The arm.
        arm: ArmSource,
    },
    /// Two keys of which at most one may be given.
    #[error("give `{given}` or `{other}`, not both")]
    NotBoth {
        /// The key given first in the message.
        given: &'static str,
        /// The other.
        other: &'static str,
    },
    /// Zero where at least one is needed (`ticks`, `substeps`).
    #[error("must be at least 1")]
    Zero,
    /// A run of more than 10⁸ ticks.
    #[error("more than 10^8 ticks")]
    TooManyTicks,
    /// A gravity vector for a two-link arm.
    #[error("a two-link arm takes the magnitude G, not a vector")]
    GravityVector,
    /// A key that applies to a URDF plant only.
    #[error("applies to `model = \"urdf\"` only, not {}", .model.as_str())]
    UrdfOnly {
        /// The plant's model.
        model: PlantModelKind,
    },
    /// RK4 substeps for the thesis-appendix model.
    #[error("the thesis-appendix model does one Euler step per tick; substeps apply to planar-2link and urdf")]
    EulerSubsteps,
    /// The thesis's closed-form reference on an arm that has not two joints.
    #[error("the thesis closed form is for two joints; {arm} has {dof}: set reference.kind = \"linear\"")]
    ThesisJoints {
        /// The arm.
        arm: ArmSource,
        /// Its joint count.
        dof: usize,
    },
    /// The thesis's closed-form reference with other values than its own.
    #[error("the thesis closed form holds only for Ar1 = -4I, Ar2 = -5I, Br1 = I, r = (5, 5), qr0 = (0.2, 2.0), qdr0 = 0; set reference.kind = \"linear\" to change it")]
    ThesisValues,
    /// An even power `p1` or `p2` of the sliding variable.
    #[error("must be a positive odd integer (eq. 2.41), got {got}")]
    EvenPower {
        /// The value.
        got: u32,
    },
    /// `p1 ≥ p2`.
    #[error("p1 must be less than p2 (eq. 2.41), got p1 = {p1}, p2 = {p2}")]
    PowerOrder {
        /// `p1`.
        p1: u32,
        /// `p2`.
        p2: u32,
    },
    /// A negative boundary layer `δ`.
    #[error("the boundary layer δ must be ≥ 0 (0 = none), got {got}")]
    NegativeBoundaryLayer {
        /// The value.
        got: f64,
    },
    /// A URDF nominal model for a two-link plant.
    #[error("a URDF nominal model needs a URDF plant")]
    UrdfNominalModel,
    /// A two-link nominal model for a URDF plant.
    #[error("a URDF plant's nominal model is a URDF (scaled, or `nominal_urdf`)")]
    TwoLinkNominalModel,
    /// A `q_max` not above its `q_min`.
    #[error("each q_max must be greater than its q_min")]
    EmptyJointRange,
    /// `q(0)` outside `[q_min, q_max]`.
    #[error("the initial state is outside the joint-angle limits")]
    InitialStateOutside,
    /// A singular `Br1` with a `target` to reach.
    #[error("Br1 must be invertible to reach `target`")]
    SingularBr1,
    /// An arm with more joints than tsm-rt is built for.
    #[error("{arm} has {dof} moving joints; tsm-rt runs arms of 1 to {max} joints", max = tsm_core::dof::MAX_DOF)]
    Dof {
        /// The arm.
        arm: ArmSource,
        /// Its joint count.
        dof: usize,
    },
    /// A fault or switch with neither `t` nor `tick`.
    #[error("a {entry} needs `t` (s) or `tick`")]
    NoTime {
        /// Which.
        entry: ScheduledEntry,
    },
    /// A negative or non-finite time.
    #[error("must be a finite time ≥ 0")]
    BadTime,
    /// A fault kind without the key it needs.
    #[error("{} needs `{key}`", .kind.as_str())]
    FaultNeeds {
        /// The fault kind.
        kind: FaultKind,
        /// The key.
        key: &'static str,
    },
    /// A key that only another fault kind takes.
    #[error("only {} takes `{key}`", .kind.as_str())]
    FaultOnly {
        /// The fault kind that takes it.
        kind: FaultKind,
        /// The key.
        key: &'static str,
    },
    /// A zero, negative or non-finite injected delay.
    #[error("must be > 0")]
    BadDelay,
    /// A plant stall outside (0, 60000] ms.
    #[error("must be > 0 and at most 60000 (ms)")]
    BadStall,
    /// A torque deadline past the end of the tick.
    #[error("the deadline ({deadline_us} µs) is longer than the tick ({tick_us} µs)")]
    DeadlinePastTick {
        /// The deadline, µs.
        deadline_us: f64,
        /// The tick, µs.
        tick_us: f64,
    },
    /// A negative or non-finite margin.
    #[error("must be a finite number ≥ 0")]
    NotFiniteOrNegative,
    /// A SCHED_FIFO priority outside 1–99.
    #[error("SCHED_FIFO priorities are 1 to 99, got {got}")]
    FifoPriority {
        /// The value.
        got: i32,
    },
    /// A negative or non-finite link delay.
    #[error("must be a finite delay ≥ 0 µs, got {got}")]
    BadLinkDelay {
        /// The value, µs.
        got: f64,
    },
    /// A negative or non-finite jitter scale.
    #[error("must be a finite scale ≥ 0 µs, got {got}")]
    BadJitterScale {
        /// The value, µs.
        got: f64,
    },
    /// A link delay or jitter scale over 60 s.
    #[error("more than 60 s, got {got} µs")]
    OverMinute {
        /// The value, µs.
        got: f64,
    },
    /// A jitter scale without a distribution.
    #[error("`jitter_us` > 0 needs a distribution: `jitter = \"uniform\" | \"normal\" | \"exponential\"`")]
    NoJitterDistribution,
    /// A loss probability outside [0, 1].
    #[error("must be a probability in [0, 1], got {got}")]
    NotProbability {
        /// The value.
        got: f64,
    },
    /// A law switch at or after the run's last tick.
    #[error("tick {tick} is past the end of the run ({ticks} ticks)")]
    PastEnd {
        /// The switch's tick.
        tick: u64,
        /// The run's tick count.
        ticks: u64,
    },
    /// More scheduled law switches than the controller holds.
    #[error("{count} law switches scheduled; the controller holds at most {max}")]
    TooManySwitches {
        /// The switches scheduled.
        count: usize,
        /// [`MAX_LAW_SWITCHES`](super::MAX_LAW_SWITCHES).
        max: usize,
    },
    /// A URDF plant without its file.
    #[error("`model = \"urdf\"` needs `urdf = PATH` (relative to the scenario file)")]
    NoUrdf,
    /// The URDF cannot be read as a serial chain.
    #[error(transparent)]
    Urdf(#[from] UrdfError),
    /// A nominal URDF whose joint count differs from the plant's.
    #[error("{nominal} has {nominal_dof} moving joints, the plant's {plant} has {plant_dof}")]
    NominalJoints {
        /// The nominal model's arm.
        nominal: ArmSource,
        /// Its joint count.
        nominal_dof: usize,
        /// The plant's arm.
        plant: ArmSource,
        /// Its joint count.
        plant_dof: usize,
    },
    /// A `[[disturbance]]`, `[plant.friction]`, `[sensor]` or `[[payload]]` value.
    #[error(transparent)]
    Robustness(Box<RobustnessReason>),
}

/// Why validation refuses a key of these sections.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RobustnessReason {
    /// An `until` not after its `t`.
    #[error("`until` ({until} s) must be after `t` ({t} s)")]
    UntilBeforeStart {
        /// The start, s.
        t: f64,
        /// The end, s.
        until: f64,
    },
    /// A key a disturbance kind needs.
    #[error("a {} disturbance needs `{key}`", .kind.as_str())]
    Needs {
        /// The kind.
        kind: DisturbanceKind,
        /// The key.
        key: &'static str,
    },
    /// A key the disturbance kind does not take.
    #[error("a {} disturbance does not take `{key}`", .kind.as_str())]
    NotTaken {
        /// The kind.
        kind: DisturbanceKind,
        /// The key.
        key: &'static str,
    },
    /// A negative noise RMS.
    #[error("an RMS must be ≥ 0, got {got}")]
    NegativeRms {
        /// The value.
        got: f64,
    },
    /// A noise bandwidth at or above the Nyquist frequency.
    #[error("{got} Hz is not below the tick's Nyquist frequency {nyquist} Hz")]
    AboveNyquist {
        /// The value, Hz.
        got: f64,
        /// `1/(2·dt)`, Hz.
        nyquist: f64,
    },
    /// A count per revolution that is not a whole number ≥ 1.
    #[error("counts per revolution must be a whole number ≥ 1, got {got}")]
    Counts {
        /// The value.
        got: f64,
    },
    /// `cutoff_hz` without a filtered velocity, or a filtered velocity without it.
    #[error("`velocity = \"filtered\"` needs `cutoff_hz` (Hz), and only it takes one")]
    Cutoff,
    /// A payload inertia that is not positive definite.
    #[error("the inertia [ixx, ixy, ixz, iyy, iyz, izz] must be positive definite")]
    NotPositiveDefinite,
    /// A payload off the tip of a two-link arm, or with a rotational inertia there.
    #[error("a two-link plant ({}) takes a point payload at link 2's tip: no `xyz` offset, no `inertia`", .model.as_str())]
    TwoLinkPayload {
        /// The plant's model.
        model: PlantModelKind,
    },
}
