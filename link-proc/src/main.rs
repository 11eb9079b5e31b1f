//! `link-proc --name NAME (--listen tcp/ADDR:PORT | --peer tcp/HOST:PORT) [--tls DIR]
//! [--wake event|poll] [--poll-us N]`: the tunnel of one stack on one host (see the crate doc).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use link_proc::config::{zenoh_config, Endpoints, TlsFiles};
use link_proc::pump::{DiscoveryClock, LinkError, Pump, Wake};
use shared_types::exit::Exit;

/// Command line of `link-proc`.
#[derive(clap::Parser, Debug)]
#[command(
    name = "link-proc",
    version,
    about = "tsm-rt link: one stack's services across two hosts over Zenoh (upstream's iceoryx2 tunnel and carrier)"
)]
#[command(group(clap::ArgGroup::new("side").required(true).args(["listen", "peer"])))]
struct Args {
    /// Stack name (the services `tsm-rt/NAME/*` that cross: state, torque, controller-cmd,
    /// diagnostics, lifecycle, heartbeat).
    #[arg(long)]
    name: String,
    /// Listen on this endpoint (repeatable): the side the other connects to.
    #[arg(long, value_name = "tcp/ADDR:PORT")]
    listen: Vec<String>,
    /// Connect to this endpoint (repeatable); retried until the other side is there.
    #[arg(long, value_name = "tcp/HOST:PORT")]
    peer: Vec<String>,
    /// TLS with mutual authentication: DIR holds ca.pem, cert.pem and key.pem
    /// (scripts/link-certs.sh makes them); a peer whose certificate the CA did not sign is
    /// refused.
    #[arg(long, value_name = "DIR")]
    tls: Option<PathBuf>,
    /// How the link learns of new samples.
    #[arg(long, value_enum, default_value_t = Wake::Event)]
    wake: Wake,
    /// The period of `--wake poll`, µs.
    #[arg(long, default_value_t = 50)]
    poll_us: u64,
    /// How often the link looks for new or gone services and peers while nothing is bridged
    /// and for 2 s after the first bridge, ms.
    #[arg(long, default_value_t = 20)]
    discover_ms: u64,
    /// How often it looks once bridged and settled, ms (a discovery round costs several ms
    /// of CPU: it reads every node's files).
    #[arg(long, default_value_t = 250)]
    discover_idle_ms: u64,
}

fn main() -> ExitCode {
    shared_types::child::init_logging();
    let args: Args = clap::Parser::parse();
    shared_types::signals::install();
    if let Err(e) = shared_types::ipc::validate_stack_name(&args.name) {
        eprintln!("link-proc: error: {e}");
        return ExitCode::from(Exit::Usage);
    }
    if args.wake == Wake::Poll && args.poll_us == 0 {
        eprintln!("link-proc: error: --poll-us must be > 0");
        return ExitCode::from(Exit::Usage);
    }
    let tls = match args.tls.as_deref().map(TlsFiles::in_dir).transpose() {
        Ok(t) => t,
        Err(e) => {
            eprintln!("link-proc: error: {e}");
            return ExitCode::from(Exit::Usage);
        }
    };
    let endpoints = if args.listen.is_empty() {
        Endpoints::Peer(args.peer.clone())
    } else {
        Endpoints::Listen(args.listen.clone())
    };
    let zenoh = match zenoh_config(&endpoints, tls.as_ref()) {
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
        endpoints,
        if tls.is_some() { "TLS (mutual)" } else { "plain TCP" },
        args.wake,
        if args.wake == Wake::Poll { format!(" every {} µs", args.poll_us) } else { String::new() }
    );
    let r = pump.run(
        args.wake,
        Duration::from_micros(args.poll_us),
        DiscoveryClock::new(
            Duration::from_millis(args.discover_ms.max(1)),
            Duration::from_millis(args.discover_idle_ms),
        ),
        shared_types::signals::stop_requested,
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
