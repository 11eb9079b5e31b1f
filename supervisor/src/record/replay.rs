//! `supervisor replay`: the recorded states, tick by tick, fed to a controller built from the
//! recorded scenario (or a changed one), in lockstep and in one process.
//!
//! Replay is open-loop: the recorded states do not react to the replayed torques. Where the
//! replayed torque differs from the recorded one, the states after it are still the recorded
//! run's, so the difference shows where and how much a change moves the law's answer to the
//! same situation, not the trajectory the change would produce (`simulate` with the same
//! `--set` gives that).

use std::io::Write;
use std::path::{Path, PathBuf};

use controller_proc::node::branch_of;
use controller_proc::{Answer, ControllerNode, Estimates};
use nalgebra::SVector;
use plant_proc::JointState;
use tsm_core::{Exit, LawId};
use tsm_model::scenario::{Scenario, ScenarioError};
use tsm_wire::ipc::{ControllerCommand, LawCode, StateSample};

use super::reader::{read, RecordReadError, Recording};
use crate::output::robust::RobustColumns;
use crate::output::stream::{StreamError, TraceSink};
pub use crate::output::summary::ReplayStats;
use crate::simulate::{LawSwitch, TraceRow};

/// Arguments of `supervisor replay`.
#[derive(clap::Args, Debug, Clone)]
#[command(
    long_about = "Feeds the states of a recorded run (FILE.mcap), tick by tick and in lockstep, to a controller \
built from the recorded scenario (or --scenario, with any --set), and writes trace.csv, summary.json and figures/ of the \
replayed torques, replay_diff.csv (tick, recorded u, replayed u, difference) and, in summary.json's `replay`, the max \
and RMS difference and the first tick that differs.\n\nReplay is OPEN-LOOP: the recorded states do not react to the \
replayed torques. It shows how a change moves the law's answer to the same states, not the trajectory the change would \
produce (use `simulate --set ...` for that). The recorded law switches are applied at their ticks."
)]
pub struct ReplayArgs {
    /// The recording (written by `--record`).
    pub file: PathBuf,
    /// A scenario to build the controller from instead of the recorded one (same DOF).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Override a key of the scenario, e.g. `--set ch3.eta=30` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Output directory (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Replay an unfinished recording (a killed supervisor's) up to its last complete chunk.
    #[arg(long)]
    pub recover: bool,
    /// Skip drawing figures/.
    #[arg(long)]
    pub no_figures: bool,
}

/// Why a replay cannot run.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The recording cannot be read.
    #[error(transparent)]
    Read(#[from] RecordReadError),
    /// The scenario (recorded or given) does not load.
    #[error("{0}")]
    Scenario(#[from] ScenarioError),
    /// The recording has no scenario and none was given.
    #[error("{path}: the recording holds no scenario.toml attachment; give one with --scenario")]
    NoScenario {
        /// The recording.
        path: PathBuf,
    },
    /// The scenario's arm is not the recorded one.
    #[error("{scenario}: the scenario's arm has {scenario_dof} joints but the recording {path} has {recorded}")]
    DofMismatch {
        /// The recording.
        path: PathBuf,
        /// Its joints.
        recorded: usize,
        /// The scenario.
        scenario: String,
        /// Its joints.
        scenario_dof: usize,
    },
    /// A message does not fit the arm.
    #[error("{path}: {detail}")]
    Malformed {
        /// The recording.
        path: PathBuf,
        /// What.
        detail: String,
    },
    /// The controller cannot be built.
    #[error("{0}")]
    Setup(String),
    /// An output cannot be written.
    #[error(transparent)]
    Output(#[from] StreamError),
    /// replay_diff.csv cannot be written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
}

impl ReplayError {
    /// The exit code: 2 for bad input, 1 for an output that cannot be written.
    pub fn exit(&self) -> Exit {
        match self {
            ReplayError::Output(_) | ReplayError::Io { .. } => Exit::Fault,
            _ => Exit::Usage,
        }
    }
}

/// Runs `supervisor replay`.
pub fn run(args: ReplayArgs) -> std::process::ExitCode {
    match replay(&args) {
        Ok(stats) => {
            println!(
                "replayed {} ticks of {} (open-loop): max |Δu| {:?} N·m, RMS {:?} N·m, first differing tick {}",
                stats.ticks,
                stats.recording,
                stats.max_abs_diff,
                stats.rms_diff,
                stats.first_differing_tick.map_or("none".into(), |k| k.to_string())
            );
            println!("wrote {}", args.out.display());
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::from(e.exit())
        }
    }
}

/// The scenario a replay builds its controller from.
pub fn replay_scenario(args: &ReplayArgs, rec: &Recording) -> Result<Scenario, ReplayError> {
    let s = match &args.scenario {
        Some(p) => Scenario::load(p, &args.set)?,
        None => {
            let text = rec.scenario_text.as_deref().ok_or(ReplayError::NoScenario { path: rec.path.clone() })?;
            let name = PathBuf::from(format!("{}:scenario.toml", rec.path.display()));
            Scenario::parse(text, &name, &args.set)?
        }
    };
    let recorded = rec.dof().unwrap_or(s.dof());
    if s.dof() != recorded {
        return Err(ReplayError::DofMismatch {
            path: rec.path.clone(),
            recorded,
            scenario: args
                .scenario
                .as_ref()
                .map_or_else(|| format!("{}:scenario.toml", rec.path.display()), |p| p.display().to_string()),
            scenario_dof: s.dof(),
        });
    }
    Ok(s)
}

/// Reads the recording, replays it and writes the outputs.
pub fn replay(args: &ReplayArgs) -> Result<ReplayStats, ReplayError> {
    let rec = read(&args.file, args.recover)?;
    if rec.states.is_empty() {
        return Err(ReplayError::Malformed { path: rec.path.clone(), detail: "no /state messages to replay".into() });
    }
    let scenario = replay_scenario(args, &rec)?;
    crate::output::create_dir(&args.out).map_err(StreamError::from)?;
    let resolved = args.out.join("scenario.toml");
    std::fs::write(&resolved, toml::to_string(&scenario).unwrap_or_default())
        .map_err(|source| ReplayError::Io { path: resolved.clone(), source })?;
    tsm_core::with_dof!(scenario.dof(), N => replay_n::<N>(&rec, &scenario, &args.out, !args.no_figures),
        else Err(ReplayError::Setup(format!("{} joints: tsm-rt is built for 1 to {}", scenario.dof(), tsm_core::dof::MAX_DOF))))
}

fn arr<const N: usize>(rec: &Recording, v: &[f64], what: &str, tick: u64) -> Result<[f64; N], ReplayError> {
    v.try_into().map_err(|_| ReplayError::Malformed {
        path: rec.path.clone(),
        detail: format!("tick {tick}: `{what}` has {} values, the arm {N} joints", v.len()),
    })
}

fn replay_n<const N: usize>(
    rec: &Recording,
    scenario: &Scenario,
    out: &Path,
    figures: bool,
) -> Result<ReplayStats, ReplayError> {
    let mut ctl = ControllerNode::<N>::new(scenario, false, None).map_err(|e| ReplayError::Setup(e.to_string()))?;
    for sw in rec.switches() {
        if let Some(law) = sw.to.as_deref().and_then(|l| l.parse::<LawId>().ok()) {
            ctl.command(&ControllerCommand { law: LawCode::of(law), reserved: 0, at_tick: sw.tick, id: 0 });
        }
    }
    let mut sink = TraceSink::<N>::create(out, scenario.dt, false, false, RobustColumns::none(), figures, None)?;
    let diff_path = out.join("replay_diff.csv");
    let io = |source| ReplayError::Io { path: diff_path.clone(), source };
    let mut diff = std::io::BufWriter::new(std::fs::File::create(&diff_path).map_err(io)?);
    let mut head = String::from("tick,t");
    for p in ["u_recorded", "u_replayed", "du"] {
        for j in 1..=N {
            head.push_str(&format!(",{p}{j}"));
        }
    }
    head.push_str(",recorded_fallback");
    writeln!(diff, "{head}").map_err(io)?;
    let mut max = [0.0_f64; N];
    let mut sq = [0.0_f64; N];
    let (mut compared, mut fallbacks) = (0_u64, 0_u64);
    let mut first: Option<(u64, f64)> = None;
    let mut prev_law = scenario.law;
    let torques: std::collections::HashMap<u64, &super::TorqueMsg<Vec<f64>>> =
        rec.torques.iter().map(|t| (t.tick, t)).collect();
    for (i, st) in rec.states.iter().enumerate() {
        let k = st.tick;
        let q = SVector::from(arr::<N>(rec, &st.q, "q", k)?);
        let qd = SVector::from(arr::<N>(rec, &st.qd, "qd", k)?);
        let qr = SVector::from(arr::<N>(rec, &st.qr, "qr", k)?);
        let state = StateSample {
            tick: k,
            seq: i as u64 + 1,
            t_ideal_ns: 0,
            t_sent_ns: 0,
            plant_time: st.t,
            q: q.into(),
            qd: qd.into(),
            qr: qr.into(),
            qdr: arr::<N>(rec, &st.qdr, "qdr", k)?,
            qddr: arr::<N>(rec, &st.qddr, "qddr", k)?,
            r: arr::<N>(rec, &st.r, "r", k)?,
            flags: 0,
            reserved: 0,
        };
        let Answer::Send { torque, diagnostics, .. } = ctl.answer(&state, 0, || 0) else {
            return Err(ReplayError::Setup(format!("tick {k}: the controller sent no torque")));
        };
        let u = SVector::from(torque.u);
        let law = diagnostics.law.law().unwrap_or(prev_law);
        if law != prev_law {
            sink.switch(LawSwitch { tick: k, from: prev_law, to: law });
            prev_law = law;
        }
        let row = TraceRow {
            tick: k,
            t: st.t,
            qr,
            x: JointState { q, qd },
            e: q - qr,
            u,
            law,
            s: SVector::from(diagnostics.s),
            branch: branch_of(diagnostics.branch),
            saturated: diagnostics.saturated != 0,
            estimates: Estimates { k_hat: diagnostics.k_hat, b_hat: diagnostics.b_hat },
            run: None,
            diagnostics: true,
            link: None,
            d: None,
            measured: None,
        };
        sink.row(&row, None);
        let Some(recorded) = torques.get(&k) else { continue };
        let ur = arr::<N>(rec, &recorded.u, "u", k)?;
        let fallback = recorded.u_law.is_none();
        let mut line = format!("{k},{}", st.t);
        for x in ur.iter().chain(u.iter()) {
            line.push_str(&format!(",{x}"));
        }
        for j in 0..N {
            line.push_str(&format!(",{}", u[j] - ur[j]));
        }
        line.push_str(if fallback { ",1" } else { ",0" });
        writeln!(diff, "{line}").map_err(io)?;
        if fallback {
            fallbacks += 1;
            continue;
        }
        compared += 1;
        let mut differs = false;
        for j in 0..N {
            let d = u[j] - ur[j];
            differs |= u[j].to_bits() != ur[j].to_bits();
            max[j] = max[j].max(d.abs());
            sq[j] += d * d;
        }
        if differs && first.is_none() {
            first = Some((k, st.t));
        }
    }
    diff.flush().map_err(io)?;
    let stats = ReplayStats {
        recording: rec.path.display().to_string(),
        open_loop: true,
        ticks: rec.states.len() as u64,
        compared_ticks: compared,
        fallback_ticks: fallbacks,
        max_abs_diff: max.to_vec(),
        rms_diff: sq.iter().map(|s| if compared > 0 { (s / compared as f64).sqrt() } else { 0.0 }).collect(),
        first_differing_tick: first.map(|f| f.0),
        first_differing_t: first.map(|f| f.1),
    };
    let mut summary = sink.summary(scenario.display_name(), "replay", tsm_model::outcome::Outcome::of(None, None));
    summary.replay = Some(stats.clone());
    sink.finish(out, &format!("{} (replay)", scenario.display_name()))?;
    summary.write(&out.join("summary.json")).map_err(StreamError::from)?;
    Ok(stats)
}
