//! `tunnel-pingpong`: the round trip of upstream's tunnel alone. The ping and the pong run in
//! the processes that own the tunnel on each host, so no sample crosses between processes: the
//! ping side publishes a `StateSample<2>` on `tsm-rt/NAME/state` and propagates at once; the
//! pong side waits on the carrier's own wake, propagates, answers with a `TorqueSample<2>` on
//! `tsm-rt/NAME/torque` and propagates at once; the ping side waits on its carrier's wake in
//! the same way. Discovery runs as in `link-proc` (by default every 20 ms until bridged and for
//! 2 s after, then every 250 ms; the same flags).
//!
//! This is what "embed the tunnel and propagate right after each publish" would give the
//! stack at best (`scripts/two-hosts-bench.sh`, the case `tunnel-inline`): the stack itself
//! keeps the tunnel out of plant-proc and controller-proc, whose ticks allocate nothing, take
//! no lock and make no syscall but the wait, which a Zenoh publish does all of.
//!
//! `tunnel-pingpong pong --name NAME --listen tcp|udp/ADDR:PORT`;
//! `tunnel-pingpong ping --name NAME --peer tcp|udp/HOST:PORT --count N --period-us P` prints
//! the round trip percentiles as one JSON line.

use std::process::ExitCode;
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{ServiceName, ZeroCopySend};
use iceoryx2_link_backend::WakeService;
use link_proc::config::LinkOptions;
use link_proc::pingpong::{PingArgs, Role, RoundTrips};
use link_proc::pump::{DiscoveryArgs, DiscoveryClock, LinkError, Pump};
use tsm_core::exit::Exit;
use tsm_runtime::rt::now_ns;
use tsm_wire::ipc::{ServiceNames, StateSample, TorqueSample};
use tsm_wire::stack::{create_node, Ipc};

/// Command line of `tunnel-pingpong`.
#[derive(clap::Parser, Debug)]
#[command(
    name = "tunnel-pingpong",
    version,
    about = "ping-pong of a tsm-rt round trip's samples through upstream's tunnel, in the tunnel's own processes"
)]
struct Args {
    /// ping (measures) or pong (answers).
    #[arg(value_enum)]
    role: Role,
    /// The stack name of the services (`tsm-rt/NAME/state`, `tsm-rt/NAME/torque`).
    #[arg(long)]
    name: String,
    /// The link's endpoints and authentication, as for link-proc.
    #[command(flatten)]
    link: LinkOptions,
    #[command(flatten)]
    ping: PingArgs,
    #[command(flatten)]
    discovery: DiscoveryArgs,
}

type State = StateSample<2>;
type Torque = TorqueSample<2>;

/// What can end a run early.
#[derive(Debug, thiserror::Error)]
enum PingPongError {
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error(transparent)]
    Stack(#[from] tsm_wire::stack::StackError),
    /// An iceoryx2 port of the ping-pong could not be made.
    #[error("iceoryx2: {what}: {detail}")]
    Port {
        /// What was being made.
        what: &'static str,
        /// The iceoryx2 error.
        detail: String,
    },
    #[error("the peer's `{0}` did not appear within {1} s")]
    NoPeer(String, f64),
}

fn iox<E: std::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> PingPongError {
    move |e| PingPongError::Port { what, detail: format!("{e:?}") }
}

fn main() -> ExitCode {
    tsm_runtime::child::init_logging();
    let args: Args = clap::Parser::parse();
    tsm_runtime::signals::install();
    if let Err(e) = tsm_wire::ipc::validate_stack_name(&args.name) {
        eprintln!("tunnel-pingpong: error: {e}");
        return ExitCode::from(Exit::Usage);
    }
    let zenoh = match args.link.zenoh() {
        Ok((c, _)) => c,
        Err(e) => {
            eprintln!("tunnel-pingpong: error: {e}");
            return ExitCode::from(Exit::Usage);
        }
    };
    let r = Pump::new(&args.name, zenoh).map_err(PingPongError::from).and_then(|pump| match args.role {
        Role::Ping => ping(pump, &args),
        Role::Pong => pong(pump, &args),
    });
    match r {
        Ok(()) => ExitCode::from(Exit::Success),
        Err(e) => {
            eprintln!("tunnel-pingpong: error: {e}");
            ExitCode::from(match e {
                PingPongError::Link(LinkError::Carrier(_)) => Exit::Usage,
                _ => Exit::Fault,
            })
        }
    }
}

/// The peer's service `name` of payload `T`, once the tunnel has mirrored it here (discovery
/// and propagation run meanwhile).
fn peer_service<T: std::fmt::Debug + ZeroCopySend>(
    pump: &mut Pump,
    node: &iceoryx2::node::Node<Ipc>,
    name: &str,
    clock: &mut DiscoveryClock,
    timeout_s: f64,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>, PingPongError> {
    let sn = ServiceName::new(name).map_err(iox("service name"))?;
    let deadline = now_ns().saturating_add((timeout_s * 1e9) as u64);
    loop {
        pump.discover_if_due(clock)?;
        pump.propagate();
        match node.service_builder(&sn).publish_subscribe::<T>().open() {
            Ok(s) => return Ok(s),
            Err(e) => tracing::debug!("{name}: not yet ({e:?}); bridged: {}", pump.bridged()),
        }
        if now_ns() > deadline || tsm_runtime::signals::stop_requested() {
            return Err(PingPongError::NoPeer(name.to_string(), timeout_s));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// This side's service `name` of payload `T`.
fn own_service<T: std::fmt::Debug + ZeroCopySend>(
    node: &iceoryx2::node::Node<Ipc>,
    name: &str,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>, PingPongError> {
    let sn = ServiceName::new(name).map_err(iox("service name"))?;
    node.service_builder(&sn).publish_subscribe::<T>().open_or_create().map_err(iox("own service"))
}

/// Waits on the carrier's wake for at most `timeout` and moves what came.
fn wait_and_propagate(pump: &mut Pump, wake: &Listener<WakeService>, timeout: Duration) {
    let _ = wake.timed_wait(|_| {}, timeout);
    pump.propagate();
}

/// One side's ports: it publishes `O` on its own service and receives `I` from the peer's
/// (mirrored here by the tunnel).
struct Side<O: std::fmt::Debug + ZeroCopySend + 'static, I: std::fmt::Debug + ZeroCopySend + 'static> {
    _node: iceoryx2::node::Node<Ipc>,
    wake: Listener<WakeService>,
    clock: DiscoveryClock,
    publisher: Publisher<Ipc, O, ()>,
    sub: Subscriber<Ipc, I, ()>,
}

impl<O: std::fmt::Debug + ZeroCopySend + 'static, I: std::fmt::Debug + ZeroCopySend + 'static> Side<O, I> {
    /// Opens this side's service `own` and waits (at most `timeout_s`) for the peer's `peer`.
    fn open(
        pump: &mut Pump,
        args: &Args,
        role: &str,
        own: &str,
        peer: &str,
        timeout_s: f64,
    ) -> Result<Self, PingPongError> {
        let node = create_node(&args.name, role)?;
        let wake = pump.carrier_listener()?;
        let mut clock = args.discovery.clock();
        let publisher = own_service::<O>(&node, own)?.publisher_builder().create().map_err(iox("publisher"))?;
        let sub = peer_service::<I>(pump, &node, peer, &mut clock, timeout_s)?
            .subscriber_builder()
            .create()
            .map_err(iox("subscriber"))?;
        Ok(Self { _node: node, wake, clock, publisher, sub })
    }
}

fn ping(mut pump: Pump, args: &Args) -> Result<(), PingPongError> {
    let names = ServiceNames::of(&args.name);
    let Side { _node, wake, mut clock, publisher, sub } = Side::<State, Torque>::open(
        &mut pump,
        args,
        "tunnel-ping",
        &names.state,
        &names.torque,
        args.ping.connect_timeout,
    )?;
    // Waits for the torque answering `seq`, at most `timeout` (older ones are skipped).
    let answer = |pump: &mut Pump, seq: u64, timeout: Duration| {
        let until = now_ns() + timeout.as_nanos() as u64;
        loop {
            while let Ok(Some(t)) = sub.receive() {
                if t.payload().state_seq == seq {
                    return true;
                }
            }
            let now = now_ns();
            if now >= until {
                return false;
            }
            wait_and_propagate(pump, &wake, Duration::from_nanos(until - now));
        }
    };
    let send = |pump: &mut Pump, seq: u64| {
        let s = State { tick: seq, seq, t_sent_ns: now_ns(), ..State::default() };
        let _ = publisher.send_copy(s);
        pump.propagate();
    };
    // The pong side is there when one ping is answered.
    let deadline = now_ns() + (args.ping.connect_timeout * 1e9) as u64;
    let mut seq = 0u64;
    loop {
        send(&mut pump, seq);
        if answer(&mut pump, seq, Duration::from_millis(100)) {
            break;
        }
        pump.discover_if_due(&mut clock)?;
        if now_ns() > deadline || tsm_runtime::signals::stop_requested() {
            return Err(PingPongError::NoPeer("answer".into(), args.ping.connect_timeout));
        }
        seq += 1;
    }
    let mut trips = RoundTrips::new(&args.ping);
    for k in 0..args.ping.warmup + args.ping.count {
        if tsm_runtime::signals::stop_requested() {
            break;
        }
        seq += 1;
        let t0 = now_ns();
        send(&mut pump, seq);
        let got = answer(&mut pump, seq, Duration::from_millis(500));
        trips.record(k, got.then(|| now_ns() - t0));
        pump.discover_if_due(&mut clock)?;
        trips.pace();
    }
    let json = trips.json("tunnel-pingpong", std::mem::size_of::<State>(), std::mem::size_of::<Torque>());
    println!("{json}");
    Ok(())
}

fn pong(mut pump: Pump, args: &Args) -> Result<(), PingPongError> {
    let names = ServiceNames::of(&args.name);
    // The pong side waits as long as it is let: the ping side may start later.
    let Side { _node, wake, mut clock, publisher, sub } =
        Side::<Torque, State>::open(&mut pump, args, "tunnel-pong", &names.torque, &names.state, f64::INFINITY)?;
    while !tsm_runtime::signals::stop_requested() {
        wait_and_propagate(&mut pump, &wake, Duration::from_millis(20));
        let mut answered = false;
        while let Ok(Some(s)) = sub.receive() {
            let s = *s.payload();
            let _ = publisher.send_copy(Torque { tick: s.tick, state_seq: s.seq, ..Torque::default() });
            answered = true;
        }
        if answered {
            pump.propagate();
        }
        pump.discover_if_due(&mut clock)?;
    }
    Ok(())
}
