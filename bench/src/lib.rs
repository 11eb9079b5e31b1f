//! `supervisor bench`: the deadline-miss benchmark with this machine's floors measured in the
//! same run (docs/performance.md).
//!
//! For each wait strategy, in this order, side by side:
//! 1. floor 3, **hardware**: a ping-pong over one shared cache line between two processes;
//! 2. floor 2, **transport**: a raw iceoryx2 ping-pong with the stack's sample types;
//! 3. for each rate: floor 1, **timer** (a bare loop on the absolute tick schedule), then the
//!    miss floor, the **pair** (two processes on the stack's schedule, [`pair`]), and the
//!    **stack** itself (`supervisor run --mode realtime` as a subprocess), interleaved in
//!    blocks: pair, stack, pair, stack, … (`--blocks`), so that a rare stall of the machine
//!    has the same chance to hit either.
//!
//! `--find-max-rate` instead searches, per wait strategy, for the highest rate the stack and
//! the pair sustain ([`knee`], [`search`]).
//!
//! It writes `DIR/bench.json` ([`report::BenchReport`]), `DIR/stack/` (for each stack case the
//! derived scenario it ran and its own summary.json), `DIR/figures/*.png`, and prints a table
//! to stdout. Exit codes: 0 every case measured, 1 some case failed (its `error` says why),
//! 2 bad usage or bad input.
//!
//! The modules, each importing only those listed before it: [`stalls`], [`timing`] and
//! [`report`] (bench.json's types, the ratios and targets, the table); [`knee`] (max_rate.json
//! and its verdicts); [`plots`]; [`pingpong`] (what the two-process measurements share); the
//! runners [`floors`], [`pair`], [`anchor`] and [`stack`]; [`plan`] (the arguments resolved);
//! [`interleave`] (the pair and the stack in alternating blocks); [`measure`] (the default run)
//! and [`search`] (`--find-max-rate`); this module, the two verbs, on top.

#![warn(missing_docs)]

pub mod anchor;
pub mod floors;
pub mod interleave;
pub mod knee;
pub mod measure;
pub mod pair;
pub mod pingpong;
pub mod plan;
pub mod plots;
pub mod report;
pub mod search;
pub mod stack;
pub mod stalls;
pub mod timing;
pub mod viewer;

use std::process::ExitCode;

use tsm_core::Exit;
use tsm_runtime::rt::{setup_realtime, WaitStrategy};

pub use pingpong::{PeerArgs, PeerKind};
pub use plan::BenchArgs;

use crate::plan::Plan;
use crate::report::RtFacts;

/// Runs `supervisor bench`.
pub fn run(args: BenchArgs) -> ExitCode {
    let plan = match Plan::new(args) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(Exit::Usage);
        }
    };
    if plan.find_max_rate {
        return find_max_rate(&plan);
    }
    let (report, failed) = match measure::execute(&plan) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(e.exit());
        }
    };
    let mut failed = failed;
    if !plan.no_figures {
        if let Err(e) = plots::write_all(&plan.out.join("figures"), &report) {
            eprintln!("error: figures: {e}");
            failed = true;
        }
    }
    print!("{}", report::table(&report));
    println!("wrote {}", plan.out.join("bench.json").display());
    if failed {
        eprintln!("bench: some cases failed; see their `error` in bench.json");
        ExitCode::from(Exit::Fault)
    } else {
        ExitCode::SUCCESS
    }
}

/// Runs `supervisor bench --find-max-rate`: the search, its figure and its table.
fn find_max_rate(plan: &Plan) -> ExitCode {
    let (report, json) = match search::run(plan) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(e.exit());
        }
    };
    let mut failed = report.waits.iter().flat_map(|w| &w.steps).any(|s| s.error.is_some());
    if !plan.no_figures {
        if let Err(e) = plots::max_rate(&plan.out.join("figures").join("max_rate.png"), &report) {
            eprintln!("error: figures: {e}");
            failed = true;
        }
    }
    print!("{}", knee::table(&report));
    println!("wrote {}", json.display());
    if failed {
        eprintln!("bench: some rates could not be measured; see their `error` in max_rate.json");
        ExitCode::from(Exit::Fault)
    } else {
        ExitCode::SUCCESS
    }
}

/// `supervisor bench-peer`: the far side of a ping-pong. Prints its scheduler facts as one
/// JSON line on stdout when it stops.
pub fn peer(args: PeerArgs) -> ExitCode {
    let setup = setup_realtime(args.core, args.fifo_priority, args.mlockall);
    let mut strategy = WaitStrategy::new(args.wait);
    if let Some(m) = args.spin_margin_ns {
        strategy.spin_margin_ns = m;
    }
    if let Some(n) = args.poll_nap_ns {
        strategy.poll_nap_ns = n;
    }
    let result = match args.kind {
        PeerKind::Transport => floors::transport_peer(&args, strategy),
        PeerKind::Hardware => floors::hardware_peer(&args, strategy),
        PeerKind::Pair => pair::peer(&args, strategy),
    };
    match result {
        Ok(()) => {
            let facts = RtFacts::from(setup);
            println!("{}", serde_json::to_string(&facts).unwrap_or_default());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("bench-peer {}: error: {e}", args.kind.as_str());
            ExitCode::from(Exit::Fault)
        }
    }
}
