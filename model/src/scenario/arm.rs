//! The arm a scenario describes: its joint count, names and limits ([`ArmInfo`]), resolved
//! when the scenario is loaded (a URDF arm from its [`Chain`]).

use std::fmt;
use std::path::{Path, PathBuf};

use crate::dynamics::Chain;

/// Where the arm comes from.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum ArmSource {
    /// One of the two-link arms of §3.4 (`thesis-appendix`, `planar-2link`).
    #[default]
    TwoLink,
    /// A serial chain read from this URDF file (absolute path).
    Urdf(PathBuf),
}

/// How error messages name the arm: `the two-link arm`, or the URDF's file name.
impl fmt::Display for ArmSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ArmSource::TwoLink => f.write_str("the two-link arm"),
            ArmSource::Urdf(p) => match p.file_name() {
                Some(name) => write!(f, "{}", name.to_string_lossy()),
                None => write!(f, "{}", p.display()),
            },
        }
    }
}

/// The arm's joint count, names and limits.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmInfo {
    /// Number of moving joints.
    pub dof: usize,
    /// Where the arm comes from.
    pub source: ArmSource,
    /// Joint names, base to tip.
    pub joint_names: Vec<String>,
    /// Lower position limits, rad or m (−∞ where none).
    pub q_lower: Vec<f64>,
    /// Upper position limits (+∞ where none).
    pub q_upper: Vec<f64>,
    /// Velocity limits (+∞ where none).
    pub velocity: Vec<f64>,
    /// Effort (torque or force) limits (+∞ where none).
    pub effort: Vec<f64>,
}

impl Default for ArmInfo {
    fn default() -> Self {
        Self::two_link()
    }
}

impl ArmInfo {
    /// The two-link arm of §3.4: two revolute joints without limits.
    pub fn two_link() -> Self {
        Self {
            dof: 2,
            source: ArmSource::TwoLink,
            joint_names: vec!["joint1".into(), "joint2".into()],
            q_lower: vec![f64::NEG_INFINITY; 2],
            q_upper: vec![f64::INFINITY; 2],
            velocity: vec![f64::INFINITY; 2],
            effort: vec![f64::INFINITY; 2],
        }
    }

    /// The arm of `chain`, read from the URDF at `path`.
    pub fn of_chain(path: &Path, chain: &Chain) -> Self {
        let j = &chain.joints;
        Self {
            dof: j.len(),
            source: ArmSource::Urdf(path.to_path_buf()),
            joint_names: j.iter().map(|j| j.name.clone()).collect(),
            q_lower: j.iter().map(|j| j.limits.lower).collect(),
            q_upper: j.iter().map(|j| j.limits.upper).collect(),
            velocity: j.iter().map(|j| j.limits.velocity).collect(),
            effort: j.iter().map(|j| j.limits.effort).collect(),
        }
    }

    /// How error messages name the arm (see [`ArmSource`]'s `Display`).
    pub fn describe(&self) -> String {
        self.source.to_string()
    }

    /// The URDF file, for a URDF arm.
    pub fn urdf(&self) -> Option<&Path> {
        match &self.source {
            ArmSource::Urdf(p) => Some(p),
            ArmSource::TwoLink => None,
        }
    }
}
