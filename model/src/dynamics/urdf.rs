//! URDF loading: a serial chain base → tip, with fixed joints merged and locked joints folded.
//!
//! Rules (what [`Chain::from_urdf_str`] accepts and refuses):
//!
//! * **Moving joints** are `revolute`, `continuous` and `prismatic`. `fixed` joints, and joints
//!   locked with [`ChainOptions::lock`], are merged: the child link's inertia is added,
//!   transformed, to its parent's body, and the joint's origin folds into the next moving joint's
//!   parent transform. `floating`, `planar` and `spherical` joints are refused
//!   ([`UrdfError::UnsupportedJoint`]), any other `type` is [`UrdfError::UnknownJointType`].
//! * **Serial**: from the root link (the one link that is no joint's child) the links must form
//!   a tree, and at every link at most one child subtree may contain a moving joint
//!   ([`UrdfError::BranchingTree`]). Subtrees with no moving joint (tool frames, locked fingers)
//!   are merged into the body they hang from.
//! * **Inertials**: a link that is the child of a moving joint (the first link of each moving
//!   body) must have an `<inertial>` ([`UrdfError::MissingInertial`]). The root link, links fixed
//!   to the world, and links attached by fixed or locked joints may omit it: they are massless
//!   frames. (Pinocchio treats every missing inertial as zero mass; tsm-rt refuses it where it
//!   would silently make a moving body massless.)
//! * **Bodies fixed to the world** (the root and everything merged into it) do not enter the
//!   dynamics or the energies; their mass is reported as [`Chain::world_mass`].
//! * A `<mimic>` is ignored (Pinocchio's convention), as are `<dynamics>` damping and friction.
//! * Continuous joints have limits `±∞`; a joint without a `<limit>` element has infinite
//!   velocity and effort limits.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use super::spatial::{axis_rotation, Pose, RigidInertia, M3, V3};

/// Standard gravity in the world frame, m/s².
pub const DEFAULT_GRAVITY: [f64; 3] = [0.0, 0.0, -9.81];

/// Why a URDF does not give a serial chain.
#[derive(Debug, thiserror::Error)]
pub enum UrdfError {
    /// The file cannot be read.
    #[error("{path}: cannot read the URDF: {source}")]
    Unreadable {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Not well-formed XML, or not URDF.
    #[error("{path}: not a valid URDF: {message}")]
    Parse {
        /// The file.
        path: String,
        /// The parser's message.
        message: String,
    },
    /// A `type` that URDF does not define.
    #[error("{path}: joint `{joint}` has unknown type `{kind}` (known: revolute, continuous, prismatic, fixed, floating, planar)")]
    UnknownJointType {
        /// The file.
        path: String,
        /// The joint.
        joint: String,
        /// Its type attribute.
        kind: String,
    },
    /// A joint type that a fixed-base serial chain cannot have.
    #[error(
        "{path}: joint `{joint}` of type `{kind}` is not supported (only revolute, continuous, prismatic and fixed)"
    )]
    UnsupportedJoint {
        /// The file.
        path: String,
        /// The joint.
        joint: String,
        /// Its type.
        kind: String,
    },
    /// A link with more than one child subtree that contains a moving joint.
    #[error("{path}: not a serial chain: link `{link}` has moving joints in more than one branch ({}); lock all but one branch's joints at a value", joints.join(", "))]
    BranchingTree {
        /// The file.
        path: String,
        /// The branching link.
        link: String,
        /// The child joints whose subtrees move.
        joints: Vec<String>,
    },
    /// The links and joints do not form one tree (no root, several roots, a cycle, a link with two
    /// parents, a joint naming a link that does not exist).
    #[error("{path}: not a tree: {detail}")]
    NotATree {
        /// The file.
        path: String,
        /// What is wrong.
        detail: String,
    },
    /// The child link of a moving joint has no `<inertial>`.
    #[error("{path}: link `{link}` (child of moving joint `{joint}`) has no <inertial>; a moving body needs its mass and inertia")]
    MissingInertial {
        /// The file.
        path: String,
        /// The link.
        link: String,
        /// The moving joint it hangs from.
        joint: String,
    },
    /// An inertial with a negative or non-finite mass or inertia.
    #[error("{path}: link `{link}` has an invalid <inertial>: {detail}")]
    BadInertial {
        /// The file.
        path: String,
        /// The link.
        link: String,
        /// What is wrong.
        detail: String,
    },
    /// A moving joint's axis is zero or not finite.
    #[error("{path}: joint `{joint}` has a zero or non-finite <axis>")]
    BadAxis {
        /// The file.
        path: String,
        /// The joint.
        joint: String,
    },
    /// `--lock` names a joint that is not in the URDF.
    #[error("{path}: cannot lock joint `{joint}`: no such joint (joints: {})", known.join(", "))]
    UnknownLockedJoint {
        /// The file.
        path: String,
        /// The name given.
        joint: String,
        /// The joints the URDF has.
        known: Vec<String>,
    },
    /// `--lock` names a joint that does not move.
    #[error("{path}: cannot lock joint `{joint}`: it is `{kind}`, not revolute, continuous or prismatic")]
    LockNotMoving {
        /// The file.
        path: String,
        /// The joint.
        joint: String,
        /// Its type.
        kind: String,
    },
    /// The armature does not have one value per moving joint.
    #[error("{path}: armature has {got} values, the chain has {dof} moving joints")]
    ArmatureLength {
        /// The file.
        path: String,
        /// Values given.
        got: usize,
        /// Degrees of freedom.
        dof: usize,
    },
    /// The chain's DOF is not the one a fixed-size arm was asked for.
    #[error("{path}: the chain has {dof} moving joints, expected {expected}")]
    DofMismatch {
        /// The file.
        path: String,
        /// Degrees of freedom of the chain.
        dof: usize,
        /// What was expected.
        expected: usize,
    },
    /// A non-finite gravity, armature or lock value.
    #[error("{path}: {what} must be finite")]
    NotFinite {
        /// The file.
        path: String,
        /// Which option.
        what: String,
    },
}

/// How to build the chain from the URDF.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainOptions {
    /// Rotor inertia per moving joint (base to tip), kg·m² or kg; `None`: zeros.
    pub armature: Option<Vec<f64>>,
    /// Joints locked at a value (rad or m): they become fixed joints at that position.
    pub lock: Vec<(String, f64)>,
    /// Gravity in the world frame, m/s².
    pub gravity: [f64; 3],
}

impl Default for ChainOptions {
    fn default() -> Self {
        Self { armature: None, lock: Vec::new(), gravity: DEFAULT_GRAVITY }
    }
}

/// The kind of a moving joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis, within limits.
    Revolute,
    /// Rotation about the axis, unlimited.
    Continuous,
    /// Translation along the axis.
    Prismatic,
}

impl JointKind {
    /// The URDF name.
    pub fn as_str(self) -> &'static str {
        match self {
            JointKind::Revolute => "revolute",
            JointKind::Continuous => "continuous",
            JointKind::Prismatic => "prismatic",
        }
    }

    /// Whether it rotates.
    pub fn is_rotational(self) -> bool {
        !matches!(self, JointKind::Prismatic)
    }
}

/// A joint's limits (rad or m, rad/s or m/s, N·m or N).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    /// Lower position limit (−∞ when unlimited).
    pub lower: f64,
    /// Upper position limit (+∞ when unlimited).
    pub upper: f64,
    /// Velocity limit (+∞ when not given).
    pub velocity: f64,
    /// Effort limit (+∞ when not given).
    pub effort: f64,
}

/// One moving joint and the rigid body it carries (its child link and everything merged into it).
#[derive(Debug, Clone, PartialEq)]
pub struct ChainJoint {
    /// The URDF joint name.
    pub name: String,
    /// The kind.
    pub kind: JointKind,
    /// The unit axis in the joint frame.
    pub axis: [f64; 3],
    /// Limits.
    pub limits: JointLimits,
    /// The joint frame in the parent body's frame (at q = 0), fixed and locked joints folded in.
    pub origin: Pose,
    /// The body's spatial inertia in the joint (body) frame.
    pub inertia: RigidInertia,
    /// The rotor inertia reflected through the joint.
    pub armature: f64,
    /// The URDF links that make up the body, first the joint's child.
    pub links: Vec<String>,
}

/// A URDF link and its mass, for printing.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkInfo {
    /// The link name.
    pub name: String,
    /// Its mass (0 without an inertial).
    pub mass: f64,
    /// The moving body it belongs to, or `None` if fixed to the world.
    pub body: Option<usize>,
}

/// A serial chain from a URDF: dynamic-size description, from which [`super::RigidArm`] is built.
#[derive(Debug, Clone, PartialEq)]
pub struct Chain {
    /// Where it came from (a file path, or `<string>`).
    pub source: String,
    /// The robot's name.
    pub robot: String,
    /// The moving joints, base to tip.
    pub joints: Vec<ChainJoint>,
    /// The links in chain order (those reached from the root).
    pub links: Vec<LinkInfo>,
    /// Joints locked at a value.
    pub locked: Vec<(String, f64)>,
    /// Gravity in the world frame, m/s².
    pub gravity: [f64; 3],
    /// Mass fixed to the world (not in the dynamics), kg.
    pub world_mass: f64,
}

impl Chain {
    /// Loads `path` with `opts`.
    pub fn from_urdf_file(path: impl AsRef<Path>, opts: &ChainOptions) -> Result<Chain, UrdfError> {
        let path = path.as_ref();
        let name = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|source| UrdfError::Unreadable { path: name.clone(), source })?;
        Self::from_urdf_str_named(&text, &name, opts)
    }

    /// Loads URDF text with `opts` (messages name it `<string>`).
    pub fn from_urdf_str(text: &str, opts: &ChainOptions) -> Result<Chain, UrdfError> {
        Self::from_urdf_str_named(text, "<string>", opts)
    }

    /// Loads URDF text whose messages name it `source`.
    pub fn from_urdf_str_named(text: &str, source: &str, opts: &ChainOptions) -> Result<Chain, UrdfError> {
        build(text, source, opts)
    }

    /// Degrees of freedom (moving joints).
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// The joint names, base to tip.
    pub fn joint_names(&self) -> Vec<&str> {
        self.joints.iter().map(|j| j.name.as_str()).collect()
    }

    /// Mass of the moving bodies, kg.
    pub fn moving_mass(&self) -> f64 {
        self.joints.iter().map(|j| j.inertia.m).sum()
    }

    /// Mass of all links reached from the root (moving and fixed to the world), kg.
    pub fn total_mass(&self) -> f64 {
        self.moving_mass() + self.world_mass
    }

    /// The armature, base to tip.
    pub fn armature(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.armature).collect()
    }

    /// The same chain with every body's mass, first moment and rotational inertia scaled by `s`
    /// (the armature is a rotor property, not a link's, and stays).
    pub fn with_mass_scale(&self, s: f64) -> Chain {
        let mut c = self.clone();
        for j in &mut c.joints {
            j.inertia = j.inertia.scaled(s);
        }
        for l in &mut c.links {
            l.mass *= s;
        }
        c.world_mass *= s;
        c
    }

    /// A human-readable listing: joints in order with type, axis and limits, the links with their
    /// masses, total mass and DOF.
    pub fn describe(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(s, "robot {} ({})", self.robot, self.source);
        let _ = writeln!(s, "dof {}", self.dof());
        let g = self.gravity;
        let _ = writeln!(s, "gravity [{}, {}, {}] m/s^2", g[0], g[1], g[2]);
        let _ = writeln!(
            s,
            "{:<3} {:<28} {:<10} {:<24} {:>10} {:>10} {:>9} {:>9} {:>9} {:>9}",
            "#", "joint", "type", "axis", "lower", "upper", "velocity", "effort", "armature", "body kg"
        );
        for (i, j) in self.joints.iter().enumerate() {
            let a = j.axis;
            let _ = writeln!(
                s,
                "{:<3} {:<28} {:<10} {:<24} {:>10.4} {:>10.4} {:>9.4} {:>9.3} {:>9.4} {:>9.4}",
                i + 1,
                j.name,
                j.kind.as_str(),
                format!("[{}, {}, {}]", a[0], a[1], a[2]),
                j.limits.lower,
                j.limits.upper,
                j.limits.velocity,
                j.limits.effort,
                j.armature,
                j.inertia.m
            );
        }
        for (name, v) in &self.locked {
            let _ = writeln!(s, "locked {name} = {v}");
        }
        let _ = writeln!(s, "links:");
        for l in &self.links {
            let body = match l.body {
                Some(b) => format!("body {} ({})", b + 1, self.joints[b].name),
                None => "fixed to the world".to_string(),
            };
            let _ = writeln!(s, "  {:<28} {:>9.4} kg  {}", l.name, l.mass, body);
        }
        let _ = writeln!(s, "moving mass {:.6} kg", self.moving_mass());
        let _ = writeln!(s, "mass fixed to the world {:.6} kg", self.world_mass);
        let _ = writeln!(s, "total mass {:.6} kg", self.total_mass());
        s
    }
}

/// What the raw XML says that urdf-rs does not keep: which links have an `<inertial>`, each
/// joint's `type` string, which joints have a `<limit>`.
struct Scan {
    has_inertial: HashSet<String>,
    has_limit: HashSet<String>,
}

fn scan(text: &str, path: &str) -> Result<Scan, UrdfError> {
    let root: xml::Element =
        text.parse().map_err(|e: xml::BuilderError| UrdfError::Parse { path: path.into(), message: e.to_string() })?;
    if root.name != "robot" {
        return Err(UrdfError::Parse {
            path: path.into(),
            message: format!("root element is <{}>, not <robot>", root.name),
        });
    }
    let mut has_inertial = HashSet::new();
    let mut has_limit = HashSet::new();
    for link in root.get_children("link", None) {
        if let Some(name) = link.get_attribute("name", None) {
            if link.get_child("inertial", None).is_some() {
                has_inertial.insert(name.to_string());
            }
        }
    }
    for joint in root.get_children("joint", None) {
        let name = joint.get_attribute("name", None).unwrap_or("").to_string();
        let kind = joint.get_attribute("type", None).unwrap_or("");
        if !matches!(kind, "revolute" | "continuous" | "prismatic" | "fixed" | "floating" | "planar" | "spherical") {
            return Err(UrdfError::UnknownJointType { path: path.into(), joint: name, kind: kind.into() });
        }
        if joint.get_child("limit", None).is_some() {
            has_limit.insert(name);
        }
    }
    Ok(Scan { has_inertial, has_limit })
}

/// A joint as the chain builder sees it: moving, or fixed at a pose (fixed and locked joints).
#[derive(Clone, Copy)]
enum Role {
    Moving(JointKind),
    Fixed,
}

fn link_inertia(link: &urdf_rs::Link, path: &str) -> Result<RigidInertia, UrdfError> {
    let ine = &link.inertial;
    let m = ine.mass.value;
    let t = &ine.inertia;
    let bad = |detail: String| UrdfError::BadInertial { path: path.into(), link: link.name.clone(), detail };
    let all = [m, t.ixx, t.ixy, t.ixz, t.iyy, t.iyz, t.izz];
    if all.iter().any(|v| !v.is_finite()) {
        return Err(bad("a value is not finite".into()));
    }
    if m < 0.0 {
        return Err(bad(format!("negative mass {m}")));
    }
    let i_frame = M3::new(t.ixx, t.ixy, t.ixz, t.ixy, t.iyy, t.iyz, t.ixz, t.iyz, t.izz);
    let frame = Pose::from_xyz_rpy(ine.origin.xyz.0, ine.origin.rpy.0);
    let i_com = frame.r * i_frame * frame.r.transpose();
    Ok(RigidInertia::from_com(m, frame.p, i_com))
}

/// Where merged inertia goes while walking the tree.
#[derive(Clone, Copy)]
enum Target {
    World,
    Body(usize),
}

struct Builder<'a> {
    path: &'a str,
    links: HashMap<&'a str, &'a urdf_rs::Link>,
    children: HashMap<&'a str, Vec<&'a urdf_rs::Joint>>,
    roles: HashMap<&'a str, Role>,
    lock_at: HashMap<&'a str, f64>,
    has_limit: &'a HashSet<String>,
    has_inertial: &'a HashSet<String>,
    moves: HashMap<&'a str, bool>,
    joints: Vec<ChainJoint>,
    infos: Vec<LinkInfo>,
    world_mass: f64,
}

impl<'a> Builder<'a> {
    /// Whether the subtree below `link` contains a moving joint (memoised).
    fn subtree_moves(&mut self, link: &'a str) -> bool {
        if let Some(&m) = self.moves.get(link) {
            return m;
        }
        let kids = self.children.get(link).cloned().unwrap_or_default();
        let mut any = false;
        for j in kids {
            let here = matches!(self.roles[j.name.as_str()], Role::Moving(_));
            let below = self.subtree_moves(j.child.link.as_str());
            any |= here || below;
        }
        self.moves.insert(link, any);
        any
    }

    /// The pose of a fixed or locked joint's child in its parent.
    fn fixed_pose(&self, j: &urdf_rs::Joint) -> Result<Pose, UrdfError> {
        let origin = Pose::from_xyz_rpy(j.origin.xyz.0, j.origin.rpy.0);
        let Some(&value) = self.lock_at.get(j.name.as_str()) else { return Ok(origin) };
        let axis = unit_axis(j, self.path)?;
        Ok(match j.joint_type {
            urdf_rs::JointType::Prismatic => origin.compose(&Pose::translation(axis * value)),
            _ => {
                let (s, c) = value.sin_cos();
                origin.compose(&Pose::new(axis_rotation(&axis, s, c), V3::zeros()))
            }
        })
    }

    /// Adds `link` (at `pose` in the target's frame) and everything below it.
    fn walk(&mut self, link: &'a str, pose: Pose, target: Target) -> Result<(), UrdfError> {
        let l = self.links[link];
        let inertia = link_inertia(l, self.path)?.to_parent(&pose);
        self.infos.push(LinkInfo {
            name: link.to_string(),
            mass: inertia.m,
            body: match target {
                Target::World => None,
                Target::Body(b) => Some(b),
            },
        });
        match target {
            Target::World => self.world_mass += inertia.m,
            Target::Body(b) => self.joints[b].inertia += inertia,
        }
        let kids = self.children.get(link).cloned().unwrap_or_default();
        let moving: Vec<&urdf_rs::Joint> = kids
            .iter()
            .copied()
            .filter(|j| {
                matches!(self.roles[j.name.as_str()], Role::Moving(_)) || self.subtree_moves(j.child.link.as_str())
            })
            .collect();
        if moving.len() > 1 {
            return Err(UrdfError::BranchingTree {
                path: self.path.into(),
                link: link.into(),
                joints: moving.iter().map(|j| j.name.clone()).collect(),
            });
        }
        // Fixed-only subtrees first (merged here), then the one that moves.
        for j in kids.iter().copied().filter(|j| !moving.iter().any(|m| m.name == j.name)) {
            let p = pose.compose(&self.fixed_pose(j)?);
            self.walk(j.child.link.as_str(), p, target)?;
        }
        if let Some(j) = moving.first().copied() {
            match self.roles[j.name.as_str()] {
                Role::Fixed => {
                    let p = pose.compose(&self.fixed_pose(j)?);
                    self.walk(j.child.link.as_str(), p, target)?;
                }
                Role::Moving(kind) => {
                    let child = j.child.link.as_str();
                    if !self.has_inertial.contains(child) {
                        return Err(UrdfError::MissingInertial {
                            path: self.path.into(),
                            link: child.into(),
                            joint: j.name.clone(),
                        });
                    }
                    let axis = unit_axis(j, self.path)?;
                    let origin = pose.compose(&Pose::from_xyz_rpy(j.origin.xyz.0, j.origin.rpy.0));
                    let lim = &j.limit;
                    let given = self.has_limit.contains(&j.name);
                    let limits = JointLimits {
                        lower: if kind == JointKind::Continuous || !given { f64::NEG_INFINITY } else { lim.lower },
                        upper: if kind == JointKind::Continuous || !given { f64::INFINITY } else { lim.upper },
                        velocity: if given { lim.velocity } else { f64::INFINITY },
                        effort: if given { lim.effort } else { f64::INFINITY },
                    };
                    self.joints.push(ChainJoint {
                        name: j.name.clone(),
                        kind,
                        axis: [axis.x, axis.y, axis.z],
                        limits,
                        origin,
                        inertia: RigidInertia::ZERO,
                        armature: 0.0,
                        links: Vec::new(),
                    });
                    let b = self.joints.len() - 1;
                    self.walk(child, Pose::IDENTITY, Target::Body(b))?;
                }
            }
        }
        Ok(())
    }
}

fn unit_axis(j: &urdf_rs::Joint, path: &str) -> Result<V3, UrdfError> {
    let a = V3::from(j.axis.xyz.0);
    let n = a.norm();
    if !n.is_finite() || n == 0.0 {
        return Err(UrdfError::BadAxis { path: path.into(), joint: j.name.clone() });
    }
    Ok(if n == 1.0 { a } else { a / n })
}

fn build(text: &str, path: &str, opts: &ChainOptions) -> Result<Chain, UrdfError> {
    let sc = scan(text, path)?;
    let robot =
        urdf_rs::read_from_string(text).map_err(|e| UrdfError::Parse { path: path.into(), message: e.to_string() })?;
    if opts.gravity.iter().any(|g| !g.is_finite()) {
        return Err(UrdfError::NotFinite { path: path.into(), what: "gravity".into() });
    }

    let mut links = HashMap::new();
    for l in &robot.links {
        if links.insert(l.name.as_str(), l).is_some() {
            return Err(UrdfError::NotATree {
                path: path.into(),
                detail: format!("link `{}` is defined twice", l.name),
            });
        }
    }
    let mut roles = HashMap::new();
    let mut children: HashMap<&str, Vec<&urdf_rs::Joint>> = HashMap::new();
    let mut parent_of: HashMap<&str, &str> = HashMap::new();
    let lock_at: HashMap<&str, f64> = opts.lock.iter().map(|(n, v)| (n.as_str(), *v)).collect();
    for (name, v) in &opts.lock {
        if !v.is_finite() {
            return Err(UrdfError::NotFinite { path: path.into(), what: format!("the lock value of `{name}`") });
        }
        let Some(j) = robot.joints.iter().find(|j| &j.name == name) else {
            return Err(UrdfError::UnknownLockedJoint {
                path: path.into(),
                joint: name.clone(),
                known: robot.joints.iter().map(|j| j.name.clone()).collect(),
            });
        };
        if !matches!(
            j.joint_type,
            urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous | urdf_rs::JointType::Prismatic
        ) {
            return Err(UrdfError::LockNotMoving {
                path: path.into(),
                joint: name.clone(),
                kind: format!("{:?}", j.joint_type).to_lowercase(),
            });
        }
    }
    for j in &robot.joints {
        let role = match j.joint_type {
            _ if lock_at.contains_key(j.name.as_str()) => Role::Fixed,
            urdf_rs::JointType::Revolute => Role::Moving(JointKind::Revolute),
            urdf_rs::JointType::Continuous => Role::Moving(JointKind::Continuous),
            urdf_rs::JointType::Prismatic => Role::Moving(JointKind::Prismatic),
            urdf_rs::JointType::Fixed => Role::Fixed,
            ref other => {
                return Err(UrdfError::UnsupportedJoint {
                    path: path.into(),
                    joint: j.name.clone(),
                    kind: format!("{other:?}").to_lowercase(),
                })
            }
        };
        if roles.insert(j.name.as_str(), role).is_some() {
            return Err(UrdfError::NotATree {
                path: path.into(),
                detail: format!("joint `{}` is defined twice", j.name),
            });
        }
        for l in [&j.parent.link, &j.child.link] {
            if !links.contains_key(l.as_str()) {
                return Err(UrdfError::NotATree {
                    path: path.into(),
                    detail: format!("joint `{}` names link `{l}`, which is not defined", j.name),
                });
            }
        }
        if let Some(other) = parent_of.insert(j.child.link.as_str(), j.name.as_str()) {
            return Err(UrdfError::NotATree {
                path: path.into(),
                detail: format!("link `{}` is the child of both `{other}` and `{}`", j.child.link, j.name),
            });
        }
        children.entry(j.parent.link.as_str()).or_default().push(j);
    }
    let roots: Vec<&str> = robot.links.iter().map(|l| l.name.as_str()).filter(|l| !parent_of.contains_key(l)).collect();
    if roots.len() != 1 {
        return Err(UrdfError::NotATree {
            path: path.into(),
            detail: if roots.is_empty() {
                "no root link (a cycle)".into()
            } else {
                format!("{} root links ({})", roots.len(), roots.join(", "))
            },
        });
    }

    let mut b = Builder {
        path,
        links,
        children,
        roles,
        lock_at,
        has_limit: &sc.has_limit,
        has_inertial: &sc.has_inertial,
        moves: HashMap::new(),
        joints: Vec::new(),
        infos: Vec::new(),
        world_mass: 0.0,
    };
    b.walk(roots[0], Pose::IDENTITY, Target::World)?;
    if b.infos.len() != robot.links.len() {
        return Err(UrdfError::NotATree {
            path: path.into(),
            detail: "some links are not reachable from the root (a cycle)".into(),
        });
    }
    let mut joints = b.joints;
    for l in &b.infos {
        if let Some(i) = l.body {
            joints[i].links.push(l.name.clone());
        }
    }
    if let Some(arm) = &opts.armature {
        if arm.len() != joints.len() {
            return Err(UrdfError::ArmatureLength { path: path.into(), got: arm.len(), dof: joints.len() });
        }
        if arm.iter().any(|a| !a.is_finite()) {
            return Err(UrdfError::NotFinite { path: path.into(), what: "armature".into() });
        }
        for (j, a) in joints.iter_mut().zip(arm) {
            j.armature = *a;
        }
    }
    Ok(Chain {
        source: path.to_string(),
        robot: robot.name.clone(),
        joints,
        links: b.infos,
        locked: opts.lock.clone(),
        gravity: opts.gravity,
        world_mass: b.world_mass,
    })
}
