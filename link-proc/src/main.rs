//! `link-proc --name NAME [--plant] (--listen tcp|udp/ADDR:PORT | --peer tcp|udp/HOST:PORT)
//! [--tls DIR] [--users FILE]`: the bridge of one stack on one host (see the crate doc).
//!
//! Threads: the main thread waits for SIGINT or SIGTERM (blocked in every thread and taken
//! with `sigwait`, so that no thread is interrupted and none polls a flag); the bridge thread
//! opens the session and the services, then waits in its WaitSet for the stack's processes
//! and sends; Zenoh's threads run the receiving callbacks. On a signal the main thread sets
//! the stop and notifies the link-wake event, which wakes the sender to leave.

use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use link_proc::bridge::{self, Bridge, LinkError, Side, Wake};
use link_proc::config::LinkOptions;
use tsm_core::exit::Exit;
use zenoh::Wait as _;

/// Command line of `link-proc`.
#[derive(clap::Parser, Debug)]
#[command(
    name = "link-proc",
    version,
    about = "tsm-rt link: one stack's services across two hosts, bridged over Zenoh"
)]
struct Args {
    /// Stack name (the services `tsm-rt/NAME/*` that cross: state, torque, controller-cmd,
    /// diagnostics, lifecycle, heartbeat).
    #[arg(long)]
    name: String,
    /// This is the plant's host: the stack's supervisor has created its services here (it
    /// starts this link itself). Without: the controller's host, where the link creates the
    /// services as the plant's host describes them.
    #[arg(long)]
    plant: bool,
    #[command(flatten)]
    link: LinkOptions,
}

/// The signals the main thread takes: a stop (SIGINT, SIGTERM) or the bridge thread's end
/// (SIGUSR1, which it raises).
fn signal_set() -> libc::sigset_t {
    // SAFETY: sigemptyset/sigaddset on a local set.
    unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        for s in [libc::SIGINT, libc::SIGTERM, libc::SIGUSR1] {
            libc::sigaddset(&mut set, s);
        }
        set
    }
}

/// How long the bridge thread has to leave after a stop (it may be inside a Zenoh call).
const LEAVE_GRACE: Duration = Duration::from_secs(2);

fn main() -> ExitCode {
    // Before any thread exists, so that every thread (Zenoh's too) inherits the mask.
    let set = signal_set();
    // SAFETY: pthread_sigmask with a valid set, on the only thread.
    unsafe { libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut()) };
    tsm_runtime::child::init_logging();
    let args: Args = clap::Parser::parse();
    if let Err(e) = tsm_wire::ipc::validate_stack_name(&args.name) {
        eprintln!("link-proc: error: {e}");
        return ExitCode::from(Exit::Usage);
    }
    let (zenoh, security) = match args.link.zenoh() {
        Ok(z) => z,
        Err(e) => {
            eprintln!("link-proc: error: {e}");
            return ExitCode::from(Exit::Usage);
        }
    };
    let side = if args.plant { Side::Plant } else { Side::Controller };
    let name = args.name.clone();
    // The link-wake event first: the stack's processes wait for it to exist.
    let setup = bridge::node(&name).and_then(|node| Wake::create(&node, &name).map(|w| (node, Arc::new(w))));
    let (node, wake) = match setup {
        Ok(s) => s,
        Err(e) => {
            eprintln!("link-proc {name}: error: {e}");
            return ExitCode::from(Exit::Fault);
        }
    };
    tracing::info!("link-proc {name}: {side:?} side, {:?} {}", args.link.endpoints(), security.describe());
    let stop = Arc::new(AtomicBool::new(false));
    let (done_tx, done_rx) = std::sync::mpsc::sync_channel::<Result<(), LinkError>>(1);
    let thread = {
        let (stop, wake, name) = (stop.clone(), wake.clone(), name.clone());
        std::thread::Builder::new().name("bridge".into()).spawn(move || {
            let r = run(&node, zenoh, &name, side, &wake, &stop);
            let _ = done_tx.send(r);
            // SAFETY: kill(2) on this process: ends the main thread's sigwait.
            unsafe { libc::kill(libc::getpid(), libc::SIGUSR1) };
        })
    };
    let thread = match thread {
        Ok(t) => t,
        Err(e) => {
            eprintln!("link-proc {name}: error: cannot start the bridge thread: {e}");
            return ExitCode::from(Exit::Fault);
        }
    };
    let mut signal = 0;
    // SAFETY: sigwait with the set blocked above.
    while unsafe { libc::sigwait(&set, &mut signal) } != 0 {}
    let result = if signal == libc::SIGUSR1 {
        done_rx.recv().ok()
    } else {
        stop.store(true, Ordering::Relaxed);
        wake.notify();
        done_rx.recv_timeout(LEAVE_GRACE).ok()
    };
    match result {
        Some(Ok(())) => {
            let _ = thread.join();
            ExitCode::from(Exit::Success)
        }
        Some(Err(e)) => {
            eprintln!("link-proc {name}: error: {e}");
            ExitCode::from(match e {
                LinkError::Session(_) | LinkError::NoService(_) => Exit::Usage,
                _ => Exit::Fault,
            })
        }
        None => {
            tracing::warn!("link-proc {name}: the bridge did not leave within {LEAVE_GRACE:?} of the stop");
            ExitCode::from(Exit::Success)
        }
    }
}

/// The bridge thread: session, services, then the sender until the stop.
fn run(
    node: &iceoryx2::node::Node<bridge::Flavour>,
    zenoh: zenoh::Config,
    name: &str,
    side: Side,
    wake: &Wake,
    stop: &AtomicBool,
) -> Result<(), LinkError> {
    let session = bridge::session(zenoh)?;
    let Some(bridge) = Bridge::open(node, &session, name, side, stop)? else { return Ok(()) };
    tracing::info!(
        "link-proc {name}: bridging {}",
        bridge
            .description
            .services
            .iter()
            .map(|s| format!("{} ({})", s.leaf, s.payload.name))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let r = bridge.send_until(wake, stop);
    tracing::info!("link-proc {name}: stopping; samples carried: {}", bridge.counts.describe());
    drop(bridge);
    let _ = session.close().wait();
    r
}
