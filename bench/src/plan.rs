//! `supervisor bench`'s arguments and the plan they resolve to: rates, waits, the amount of
//! each case, the scenario and the floors' configuration taken from its `[realtime]` table.

use std::path::{Path, PathBuf};

use tsm_model::scenario::{Scenario, ScenarioError};
use tsm_runtime::rt::{core_count, WaitKind, WaitStrategy};

use crate::pingpong::FloorConfig;
use crate::stack::StackPlan;
use crate::timing::Amount;

/// Rates of a full run, Hz.
pub const DEFAULT_RATES: [u32; 5] = [1000, 2000, 5000, 10_000, 20_000];
/// Rates of `--quick`, Hz.
pub const QUICK_RATES: [u32; 2] = [1000, 5000];
/// Seconds per case of a full run.
pub const DEFAULT_SECONDS: f64 = 5.0;
/// Seconds per case of `--quick`.
pub const QUICK_SECONDS: f64 = 1.0;
/// Interleaved pair/stack blocks per rate and wait of a full run.
pub const DEFAULT_BLOCKS: u32 = 5;
/// Interleaved pair/stack blocks per rate and wait of `--quick`.
pub const QUICK_BLOCKS: u32 = 2;

/// Arguments of `supervisor bench`.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// Tick rates, Hz, comma-separated [default: 1000,2000,5000,10000,20000; --quick: 1000,5000].
    #[arg(long, value_delimiter = ',', value_parser = clap::value_parser!(u32).range(1..=200_000))]
    pub rates: Option<Vec<u32>>,
    /// Ticks per case (round trips for the ping-pongs), instead of --duration.
    #[arg(long, conflicts_with = "duration", value_parser = clap::value_parser!(u64).range(1..))]
    pub ticks: Option<u64>,
    /// Seconds per case [default: 5; --quick: 1].
    #[arg(long, value_parser = parse_seconds)]
    pub duration: Option<f64>,
    /// Wait strategies, comma-separated: spin, hybrid, sleep [default: all three; --quick: spin,hybrid].
    #[arg(long, value_delimiter = ',')]
    pub wait: Option<Vec<WaitKind>>,
    /// A short run (under a minute): rates 1000,5000, waits spin,hybrid, 1 s per case.
    #[arg(long)]
    pub quick: bool,
    /// Scenario the stack runs; its `[realtime]` cores, SCHED_FIFO, mlockall, spin margin and
    /// deadline also apply to the floors [default: scenarios/default.toml in the current
    /// directory, else in the workspace of this executable].
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Measure the floors only (the pair included).
    #[arg(long)]
    pub no_stack: bool,
    /// Blocks per rate and wait: the pair and the stack alternate (pair, stack, pair, …),
    /// each block running 1/blocks of the case's duration [default: 5; --quick and
    /// --find-max-rate: 2].
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub blocks: Option<u32>,
    /// Find the knee instead: per wait strategy, raise the rate until the stack misses more
    /// than the paced pair + 0.01 % of ticks; writes max_rate.json and figures/max_rate.png.
    #[arg(long)]
    pub find_max_rate: bool,
    /// `--find-max-rate`: seconds of each kind (pair, stack) per rate tried, split into
    /// --blocks blocks [default: max(2 s, 10 000 ticks), so that one miss is within 0.01 %].
    #[arg(long, value_parser = parse_seconds, requires = "find_max_rate")]
    pub rate_duration: Option<f64>,
    /// Run the stack cases with this controller in place of controller-proc (`supervisor run
    /// --external controller`): a shell command in which `{name}` is replaced by the stack
    /// NAME, `{dof}` by the arm's joints and `{wait}` by the case's wait strategy, e.g.
    /// `python3 clients/python/pd_controller.py --name {name} --wait {wait}`.
    #[arg(long, value_name = "CMD")]
    pub controller_cmd: Option<String>,
    /// Run each stack case watched: `supervisor run --foxglove` on a free loopback port, with a
    /// viewer connected for the whole case (subscribed to every channel, reading every frame).
    /// Compare with the same bench without it to see what watching costs the loop.
    #[arg(long)]
    pub foxglove: bool,
    /// Skip the PNG plots.
    #[arg(long)]
    pub no_figures: bool,
    /// Output directory (created): bench.json, stack/, figures/.
    #[arg(long)]
    pub out: PathBuf,
}

/// Why a number of seconds on the command line is refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SecondsError {
    /// Not a number.
    #[error("`{0}` is not a number of seconds")]
    NotANumber(String),
    /// Not in (0, 3600].
    #[error("the duration must be > 0 and ≤ 3600 s, got {0}")]
    OutOfRange(String),
}

fn parse_seconds(s: &str) -> Result<f64, SecondsError> {
    let v: f64 = s.parse().map_err(|_| SecondsError::NotANumber(s.to_string()))?;
    if v.is_finite() && v > 0.0 && v <= 3600.0 {
        Ok(v)
    } else {
        Err(SecondsError::OutOfRange(s.to_string()))
    }
}

/// What stops the bench before it measures anything: bad input.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// No scenario file was found.
    #[error("no scenario: scenarios/default.toml is neither in the current directory nor beside this executable's workspace; pass --scenario FILE")]
    NoScenario,
    /// The scenario is invalid.
    #[error("{0}")]
    Scenario(#[from] ScenarioError),
    /// The path of this executable is unknown.
    #[error("current executable: {0}")]
    CurrentExe(std::io::Error),
    /// The scenario file could not be read.
    #[error("{}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The scenario file is not TOML.
    #[error("{}: {}", path.display(), source.message())]
    Toml {
        /// The file.
        path: PathBuf,
        /// The parser's error.
        source: toml::de::Error,
    },
}

/// `scenarios/default.toml` in the current directory, else in the workspace this executable
/// was built in (`<ws>/target/<profile>/supervisor`).
fn default_scenario(exe: &Path) -> Option<PathBuf> {
    let rel = Path::new("scenarios").join("default.toml");
    if rel.is_file() {
        return Some(rel);
    }
    exe.ancestors().skip(1).map(|d| d.join(&rel)).find(|p| p.is_file())
}

/// The core of a role: `-1` none, a number that core, unset: `default` on machines with 2+
/// cores (as `plant-proc` and `controller-proc` choose).
fn role_core(configured: Option<i64>, default: usize) -> Option<usize> {
    match configured {
        Some(c) if c < 0 => None,
        Some(c) => Some(c as usize),
        None if core_count() >= 2 => Some(default),
        None => None,
    }
}

/// The resolved plan of one bench.
pub struct Plan {
    pub(crate) blocks: u32,
    pub(crate) find_max_rate: bool,
    pub(crate) rate_duration_given: Option<f64>,
    pub(crate) rates_given: bool,
    pub(crate) waits_given: bool,
    pub(crate) rates: Vec<u32>,
    pub(crate) waits: Vec<WaitKind>,
    pub(crate) amount: Amount,
    pub(crate) scenario_path: PathBuf,
    pub(crate) scenario: Scenario,
    pub(crate) floors: FloorConfig,
    pub(crate) quick: bool,
    pub(crate) no_stack: bool,
    pub(crate) no_figures: bool,
    pub(crate) controller_cmd: Option<String>,
    pub(crate) foxglove: bool,
    pub(crate) out: PathBuf,
}

fn dedup<T: PartialEq + Copy>(v: Vec<T>) -> Vec<T> {
    let mut out = Vec::new();
    for x in v {
        if !out.contains(&x) {
            out.push(x);
        }
    }
    out
}

impl Plan {
    /// Resolves `args`: defaults, the scenario, the floors' configuration from its
    /// `[realtime]` table.
    pub fn new(args: BenchArgs) -> Result<Self, PlanError> {
        let exe = std::env::current_exe().map_err(PlanError::CurrentExe)?;
        let rates_given = args.rates.is_some();
        let waits_given = args.wait.is_some();
        let rates =
            dedup(args.rates.unwrap_or_else(|| if args.quick { QUICK_RATES.to_vec() } else { DEFAULT_RATES.to_vec() }));
        let waits = dedup(args.wait.unwrap_or_else(|| {
            if args.quick {
                vec![WaitKind::Spin, WaitKind::Hybrid]
            } else {
                vec![WaitKind::Spin, WaitKind::Hybrid, WaitKind::Sleep]
            }
        }));
        let amount = match (args.ticks, args.duration) {
            (Some(n), _) => Amount::Ticks(n),
            (None, Some(s)) => Amount::Duration(s),
            (None, None) => Amount::Duration(if args.quick { QUICK_SECONDS } else { DEFAULT_SECONDS }),
        };
        let scenario_path = match args.scenario {
            Some(p) => p,
            None => default_scenario(&exe).ok_or(PlanError::NoScenario)?,
        };
        let scenario = Scenario::load(&scenario_path, &[])?;
        let rt = &scenario.realtime;
        let floors = FloorConfig {
            exe,
            plant_core: role_core(rt.plant_core, 0),
            controller_core: role_core(rt.controller_core, 1),
            fifo_priority: rt.fifo_priority,
            mlockall: rt.mlockall,
            spin_margin_ns: (rt.spin_margin_us * 1e3).round() as u64,
            poll_nap_ns: WaitStrategy::new(WaitKind::Sleep).poll_nap_ns,
            dof: scenario.dof(),
        };
        Ok(Self {
            blocks: args.blocks.unwrap_or(if args.quick || args.find_max_rate { QUICK_BLOCKS } else { DEFAULT_BLOCKS }),
            find_max_rate: args.find_max_rate,
            rate_duration_given: args.rate_duration,
            rates_given,
            waits_given,
            rates,
            waits,
            amount,
            scenario_path,
            scenario,
            floors,
            quick: args.quick,
            no_stack: args.no_stack,
            no_figures: args.no_figures,
            controller_cmd: args.controller_cmd,
            foxglove: args.foxglove,
            out: args.out,
        })
    }

    /// How the stack cases run: the scenario's table, where their files are kept.
    pub fn stack_plan(&self) -> Result<StackPlan, PlanError> {
        let text = std::fs::read_to_string(&self.scenario_path)
            .map_err(|source| PlanError::Read { path: self.scenario_path.clone(), source })?;
        let table: toml::Table =
            text.parse().map_err(|source| PlanError::Toml { path: self.scenario_path.clone(), source })?;
        Ok(StackPlan {
            exe: self.floors.exe.clone(),
            scenario: self.scenario_path.clone(),
            table,
            keep_dir: self.out.join("stack"),
            controller_cmd: self.controller_cmd.clone(),
            foxglove: self.foxglove,
            dof: self.scenario.dof(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_are_positive_and_at_most_an_hour() {
        assert_eq!(parse_seconds("2.5"), Ok(2.5));
        assert_eq!(parse_seconds("3600"), Ok(3600.0));
        assert_eq!(parse_seconds("two"), Err(SecondsError::NotANumber("two".into())));
        for bad in ["0", "-1", "3600.5", "inf", "NaN"] {
            assert_eq!(parse_seconds(bad), Err(SecondsError::OutOfRange(bad.into())), "{bad}");
        }
    }
}
