//! `supervisor model URDF [--armature J1,..] [--lock JOINT=VALUE].. [--gravity X,Y,Z]
//! [--eval IN.json --out OUT.json]`: the serial chain of a URDF, and its dynamics on given
//! states.
//!
//! Without `--eval` it prints the chain (joints in order, types, axes, limits, link masses,
//! total mass, DOF). With `--eval` it reads `{"records": [{"q", "v", "a", "tau"}, ..]}` and writes
//! the same records, each with `M` (row-major), `h`, `g`, `rnea`, `aba`, `kinetic` and
//! `potential`, in the conventions of the golden records (`tests/data/robots/`). A bad URDF, bad
//! options or a bad input file: a message and exit 2.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use nalgebra::SVector;
use serde_json::{json, Map, Value};
use tsm_core::dof::MAX_DOF;
use tsm_core::Exit;
use tsm_model::dynamics::{Chain, ChainOptions, RigidArm, DEFAULT_GRAVITY};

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
    pub fn options(&self) -> Result<ChainOptions, String> {
        let gravity = match &self.gravity {
            None => DEFAULT_GRAVITY,
            Some(g) => {
                <[f64; 3]>::try_from(g.as_slice()).map_err(|_| format!("--gravity takes 3 values, got {}", g.len()))?
            }
        };
        let mut lock = Vec::new();
        for l in &self.lock {
            let (name, value) = l.split_once('=').ok_or_else(|| format!("--lock `{l}`: expected JOINT=VALUE"))?;
            let value: f64 = value.trim().parse().map_err(|_| format!("--lock `{l}`: `{value}` is not a number"))?;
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
            ExitCode::from(Exit::Usage)
        }
    }
}

fn run_inner(args: &ModelArgs) -> Result<(), String> {
    let opts = args.options()?;
    let chain = Chain::from_urdf_file(&args.urdf, &opts).map_err(|e| e.to_string())?;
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
pub fn eval_file(chain: &Chain, input: &Path, out: &Path) -> Result<usize, String> {
    let text = std::fs::read_to_string(input).map_err(|e| format!("{}: {e}", input.display()))?;
    let doc: Value = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", input.display()))?;
    let records = doc
        .get("records")
        .and_then(Value::as_array)
        .ok_or_else(|| format!("{}: expected {{\"records\": [..]}}", input.display()))?;
    let evaluated = eval_records(chain, records).map_err(|e| format!("{}: {e}", input.display()))?;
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
    let body = serde_json::to_string_pretty(&result).map_err(|e| e.to_string())?;
    std::fs::write(out, body + "\n").map_err(|e| format!("{}: {e}", out.display()))?;
    Ok(n)
}

/// Each record with `M`, `h`, `g`, `rnea`, `aba`, `kinetic` and `potential` added, the runtime
/// DOF dispatched once to the fixed-size arm.
pub fn eval_records(chain: &Chain, records: &[Value]) -> Result<Vec<Value>, String> {
    let dof = chain.dof();
    tsm_core::with_dof!(dof, N => eval_n::<N>(chain, records),
        else Err(format!("the chain has {dof} moving joints; `model --eval` handles 1 to {MAX_DOF}")))
}

fn eval_n<const N: usize>(chain: &Chain, records: &[Value]) -> Result<Vec<Value>, String> {
    let arm = RigidArm::<N>::from_chain(chain).map_err(|e| e.to_string())?;
    let field = |r: &Map<String, Value>, k: usize, key: &str, required: bool| -> Result<SVector<f64, N>, String> {
        let Some(v) = r.get(key) else {
            return if required { Err(format!("record {k}: no `{key}`")) } else { Ok(SVector::zeros()) };
        };
        let xs: Option<Vec<f64>> = v.as_array().map(|a| a.iter().filter_map(Value::as_f64).collect());
        match xs {
            Some(xs) if xs.len() == N && v.as_array().is_some_and(|a| a.len() == N) => {
                Ok(SVector::from_column_slice(&xs))
            }
            _ => Err(format!("record {k}: `{key}` must be {N} numbers (the chain's DOF)")),
        }
    };
    let vec = |x: &SVector<f64, N>| Value::from(x.iter().copied().collect::<Vec<f64>>());
    records
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let r = r.as_object().ok_or_else(|| format!("record {k}: not an object"))?;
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
            Ok(Value::Object(out))
        })
        .collect()
}
