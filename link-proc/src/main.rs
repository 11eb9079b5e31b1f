//! `link-proc --name NAME (--listen tcp|udp/ADDR:PORT | --peer tcp|udp/HOST:PORT) [--tls DIR]
//! [--users FILE] [--wake event|poll] [--poll-us N]`: the tunnel of one stack on one host
//! (see the crate doc).

use std::process::ExitCode;
use std::time::Duration;

use link_proc::config::LinkOptions;
use link_proc::pump::{DiscoveryArgs, LinkError, Pump, Wake};
use tsm_core::exit::Exit;

/// Command line of `link-proc`.
#[derive(clap::Parser, Debug)]
#[command(
    name = "link-proc",
    version,
    about = "tsm-rt link: one stack's services across two hosts over Zenoh (upstream's iceoryx2 tunnel and carrier)"
)]
struct Args {
    /// Stack name (the services `tsm-rt/NAME/*` that cross: state, torque, controller-cmd,
    /// diagnostics, lifecycle, heartbeat).
    #[arg(long)]
    name: String,
    #[command(flatten)]
    link: LinkOptions,
    /// How the link learns of new samples.
    #[arg(long, value_enum, default_value_t = Wake::Event)]
    wake: Wake,
    /// The period of `--wake poll`, µs.
    #[arg(long, default_value_t = 50)]
    poll_us: u64,
    #[command(flatten)]
    discovery: DiscoveryArgs,
}

fn main() -> ExitCode {
    tsm_runtime::child::init_logging();
    let args: Args = clap::Parser::parse();
    tsm_runtime::signals::install();
    if let Err(e) = tsm_wire::ipc::validate_stack_name(&args.name) {
        eprintln!("link-proc: error: {e}");
        return ExitCode::from(Exit::Usage);
    }
    if args.wake == Wake::Poll && args.poll_us == 0 {
        eprintln!("link-proc: error: --poll-us must be > 0");
        return ExitCode::from(Exit::Usage);
    }
    let (zenoh, security) = match args.link.zenoh() {
        Ok(z) => z,
        Err(e) => {
            eprintln!("link-proc: error: {e}");
            return ExitCode::from(Exit::Usage);
        }
    };
    let mut pump = match Pump::new(&args.name, zenoh) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("link-proc {}: error: {e}", args.name);
            return ExitCode::from(match e {
                LinkError::Carrier(_) => Exit::Usage,
                _ => Exit::Fault,
            });
        }
    };
    tracing::info!(
        "link-proc {}: {:?} {}, wake {:?}{}",
        args.name,
        args.link.endpoints(),
        security.describe(),
        args.wake,
        if args.wake == Wake::Poll { format!(" every {} µs", args.poll_us) } else { String::new() }
    );
    let r = pump.run(
        args.wake,
        Duration::from_micros(args.poll_us),
        args.discovery.clock(),
        tsm_runtime::signals::stop_requested,
    );
    tracing::info!(
        "link-proc {}: stopping after {} propagation rounds ({} failed)",
        args.name,
        pump.rounds,
        pump.failed_propagations
    );
    match r {
        Ok(()) => ExitCode::from(Exit::Success),
        Err(e) => {
            eprintln!("link-proc {}: error: {e}", args.name);
            ExitCode::from(Exit::Fault)
        }
    }
}
