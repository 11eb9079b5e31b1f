//! `supervisor bench`: the deadline-miss benchmark (in progress).

use std::process::ExitCode;

/// Arguments of `supervisor bench`.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// Output directory for bench.json and the plots.
    #[arg(long)]
    pub out: std::path::PathBuf,
}

/// Arguments of the hidden `supervisor bench-peer`.
#[derive(clap::Args, Debug, Clone)]
pub struct PeerArgs {}

/// Runs `supervisor bench`.
pub fn run(_args: BenchArgs) -> ExitCode {
    eprintln!("error: supervisor bench is not built yet");
    ExitCode::from(2)
}

/// Runs the hidden ping-pong peer.
pub fn peer(_args: PeerArgs) -> ExitCode {
    ExitCode::from(2)
}
