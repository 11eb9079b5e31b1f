//! `supervisor model URDF [--armature J1,..] [--lock JOINT=VALUE].. [--gravity X,Y,Z]
//! [--eval IN.json --out OUT.json]`: the serial chain of a URDF, and its dynamics on given
//! states.
//!
//! Without `--eval` it prints the chain (joints in order, types, axes, limits, link masses,
//! total mass, DOF). With `--eval` it reads `{"records": [{"q", "v", "a", "tau"}, ..]}` and writes
//! the same records, each with `M` (row-major), `h`, `g`, `rnea`, `aba`, `kinetic`,
//! `potential` and `frames` (each joint frame's origin in the world at `q`, m), in the conventions of the golden records (`tests/data/robots/`). A bad URDF, bad
//! options or a bad input file: a message and exit 2.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use nalgebra::SVector;
use serde_json::{json, Map, Value};
use tsm_core::dof::MAX_DOF;
use tsm_core::Exit;
use tsm_model::dynamics::{Chain, ChainOptions, RigidArm, UrdfError, DEFAULT_GRAVITY};

/// Why `supervisor model` failed.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// `--gravity` without 3 values.
    #[error("--gravity takes 3 values, got {0}")]
    Gravity(usize),
    /// `--lock` without `=`.
    #[error("--lock `{0}`: expected JOINT=VALUE")]
    LockSyntax(String),
    /// `--lock` with a value that is not a number.
    #[error("--lock `{lock}`: `{value}` is not a number")]
    LockValue {
        /// The flag's argument.
        lock: String,
        /// Its value.
        value: String,
    },
    /// The URDF cannot be read or is not a serial chain.
    #[error(transparent)]
    Urdf(#[from] UrdfError),
    /// The `--eval` file cannot be taken.
    #[error("{}: {source}", path.display())]
    Input {
        /// The file.
        path: PathBuf,
        /// Why.
        source: InputError,
    },
    /// The `--out` file cannot be written.
    #[error("{}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The evaluated records do not serialise.
    #[error(transparent)]
    Json(serde_json::Error),
}

impl ModelError {
    /// The exit code: bad input (2), but for records that do not serialise (1).
    pub fn exit(&self) -> Exit {
        match self {
            ModelError::Json(_) => Exit::Fault,
            _ => Exit::Usage,
        }
    }
}

/// Why an `--eval` file cannot be taken.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// It cannot be read.
    #[error(transparent)]
    Read(std::io::Error),
    /// It is not JSON.
    #[error(transparent)]
    Json(serde_json::Error),
    /// It has no `records` array.
    #[error("expected {{\"records\": [..]}}")]
    NoRecords,
    /// A record cannot be evaluated.
    #[error(transparent)]
    Eval(#[from] EvalError),
}

/// Why records cannot be evaluated on a chain.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The chain has a joint count this build does not handle.
    #[error("the chain has {0} moving joints; `model --eval` handles 1 to {MAX_DOF}")]
    Dof(usize),
    /// The chain does not make an arm.
    #[error(transparent)]
    Arm(#[from] UrdfError),
    /// A record is not a JSON object.
    #[error("record {0}: not an object")]
    NotObject(usize),
    /// A record lacks a key it needs.
    #[error("record {record}: no `{key}`")]
    Missing {
        /// The record (from 0).
        record: usize,
        /// The key.
        key: &'static str,
    },
    /// A key is not an array of the chain's DOF numbers.
    #[error("record {record}: `{key}` must be {dof} numbers (the chain's DOF)")]
    Length {
        /// The record (from 0).
        record: usize,
        /// The key.
        key: &'static str,
        /// The chain's DOF.
        dof: usize,
    },
}

/// Arguments of `supervisor model`.
#[derive(clap::Args, Debug, Clone)]
pub struct ModelArgs {
    /// The URDF file.
    pub urdf: PathBuf,
    /// Rotor inertia per moving joint, base to tip, comma-separated [default: zeros].
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub armature: Option<Vec<f64>>,
    /// Lock a joint at a value (rad or m); it becomes fixed there (repeatable).
    #[arg(long = "lock", value_name = "JOINT=VALUE")]
    pub lock: Vec<String>,
    /// Gravity in the world frame, m/s² [default: 0,0,-9.81].
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, value_name = "X,Y,Z")]
    pub gravity: Option<Vec<f64>>,
    /// Evaluate the dynamics on the records of this JSON file.
    #[arg(long, requires = "out", value_name = "IN.json")]
    pub eval: Option<PathBuf>,
    /// Where `--eval` writes its records.
    #[arg(long, requires = "eval", value_name = "OUT.json")]
    pub out: Option<PathBuf>,
}

impl ModelArgs {
    /// The chain options these arguments give.
    pub fn options(&self) -> Result<ChainOptions, ModelError> {
        let gravity = match &self.gravity {
            None => DEFAULT_GRAVITY,
            Some(g) => <[f64; 3]>::try_from(g.as_slice()).map_err(|_| ModelError::Gravity(g.len()))?,
        };
        let mut lock = Vec::new();
        for l in &self.lock {
            let (name, value) = l.split_once('=').ok_or_else(|| ModelError::LockSyntax(l.clone()))?;
            let value: f64 = value
                .trim()
                .parse()
                .map_err(|_| ModelError::LockValue { lock: l.clone(), value: value.to_string() })?;
            lock.push((name.trim().to_string(), value));
        }
        Ok(ChainOptions { armature: self.armature.clone(), lock, gravity })
    }
}

/// Runs `supervisor model`.
pub fn run(args: ModelArgs) -> ExitCode {
    match run_inner(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit())
        }
    }
}

fn run_inner(args: &ModelArgs) -> Result<(), ModelError> {
    let opts = args.options()?;
    let chain = Chain::from_urdf_file(&args.urdf, &opts)?;
    match (&args.eval, &args.out) {
        (Some(input), Some(out)) => {
            let n = eval_file(&chain, input, out)?;
            println!("{}: {n} records, dof {}; wrote {}", chain.source, chain.dof(), out.display());
            Ok(())
        }
        _ => {
            print!("{}", chain.describe());
            Ok(())
        }
    }
}

/// Evaluates the records of `input` on `chain` and writes them to `out`; returns their count.
pub fn eval_file(chain: &Chain, input: &Path, out: &Path) -> Result<usize, ModelError> {
    let bad = |source: InputError| ModelError::Input { path: input.to_path_buf(), source };
    let text = std::fs::read_to_string(input).map_err(|e| bad(InputError::Read(e)))?;
    let doc: Value = serde_json::from_str(&text).map_err(|e| bad(InputError::Json(e)))?;
    let records = doc.get("records").and_then(Value::as_array).ok_or_else(|| bad(InputError::NoRecords))?;
    let evaluated = eval_records(chain, records).map_err(|e| bad(e.into()))?;
    let n = evaluated.len();
    let result = json!({
        "robot": chain.robot,
        "urdf": chain.source,
        "nv": chain.dof(),
        "joint_names": chain.joint_names(),
        "locked_joints": chain.locked.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>(),
        "locked_positions": chain.locked.iter().map(|(_, v)| *v).collect::<Vec<_>>(),
        "gravity": chain.gravity,
        "armature": chain.armature(),
        "records": evaluated,
    });
    let body = serde_json::to_string_pretty(&result).map_err(ModelError::Json)?;
    std::fs::write(out, body + "\n").map_err(|source| ModelError::Write { path: out.to_path_buf(), source })?;
    Ok(n)
}

/// Each record with `M`, `h`, `g`, `rnea`, `aba`, `kinetic`, `potential` and `frames` (the
/// origins of the joint frames at `q`, [`RigidArm::world_poses`]) added, the runtime
/// DOF dispatched once to the fixed-size arm.
pub fn eval_records(chain: &Chain, records: &[Value]) -> Result<Vec<Value>, EvalError> {
    let dof = chain.dof();
    tsm_core::with_dof!(dof, N => eval_n::<N>(chain, records), else Err(EvalError::Dof(dof)))
}

fn eval_n<const N: usize>(chain: &Chain, records: &[Value]) -> Result<Vec<Value>, EvalError> {
    let arm = RigidArm::<N>::from_chain(chain)?;
    let field = |r: &Map<String, Value>, k: usize, key: &'static str, required: bool| {
        let Some(v) = r.get(key) else {
            return if required { Err(EvalError::Missing { record: k, key }) } else { Ok(SVector::<f64, N>::zeros()) };
        };
        let xs: Option<Vec<f64>> = v.as_array().map(|a| a.iter().filter_map(Value::as_f64).collect());
        match xs {
            Some(xs) if xs.len() == N && v.as_array().is_some_and(|a| a.len() == N) => {
                Ok(SVector::from_column_slice(&xs))
            }
            _ => Err(EvalError::Length { record: k, key, dof: N }),
        }
    };
    let vec = |x: &SVector<f64, N>| Value::from(x.iter().copied().collect::<Vec<f64>>());
    records
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let r = r.as_object().ok_or(EvalError::NotObject(k))?;
            let q = field(r, k, "q", true)?;
            let v = field(r, k, "v", false)?;
            let a = field(r, k, "a", false)?;
            let tau = field(r, k, "tau", false)?;
            let m = arm.crba(&q);
            let rows: Vec<Value> =
                (0..N).map(|i| Value::from((0..N).map(|j| m[(i, j)]).collect::<Vec<f64>>())).collect();
            // The input's own keys stay; results of an earlier evaluation are replaced.
            let mut out = r.clone();
            out.remove("kinetic_bodies");
            out.insert("M".into(), Value::from(rows));
            out.insert("h".into(), vec(&arm.bias(&q, &v)));
            out.insert("g".into(), vec(&arm.gravity(&q)));
            out.insert("rnea".into(), vec(&arm.rnea(&q, &v, &a)));
            out.insert("aba".into(), vec(&arm.aba(&q, &v, &tau)));
            out.insert("kinetic".into(), Value::from(arm.kinetic_energy(&q, &v)));
            out.insert("potential".into(), Value::from(arm.potential_energy(&q)));
            let frames: Vec<Value> =
                arm.world_poses(&q).iter().map(|p| Value::from(vec![p.p.x, p.p.y, p.p.z])).collect();
            out.insert("frames".into(), Value::from(frames));
            Ok(Value::Object(out))
        })
        .collect()
}
