//! `zenoh-pingpong`: plain Zenoh ping-pong between two hosts with the payload sizes of a
//! tsm-rt round trip (a state out, a torque back), on the link's own Zenoh configuration: the
//! floor that the stack across the link is compared with (`scripts/two-hosts-bench.sh`).
//!
//! `zenoh-pingpong pong --listen tcp|udp/ADDR:PORT` answers every ping; `zenoh-pingpong ping --peer
//! tcp|udp/HOST:PORT --count N --period-us P` sends one ping every P µs (the stack's tick), waits
//! for its pong and prints the round trip percentiles as one JSON line.

use std::process::ExitCode;
use std::time::Duration;

use link_proc::config::LinkOptions;
use link_proc::pingpong::{PingArgs, Role, RoundTrips};
use tsm_core::exit::Exit;
use tsm_runtime::rt::now_ns;
use zenoh::Wait;

/// Command line of `zenoh-pingpong`.
#[derive(clap::Parser, Debug)]
#[command(
    name = "zenoh-pingpong",
    version,
    about = "plain Zenoh ping-pong of a tsm-rt round trip's payloads (the link's floor)"
)]
struct Args {
    /// ping (measures) or pong (answers).
    #[arg(value_enum)]
    role: Role,
    /// The link's endpoints and authentication, as for link-proc.
    #[command(flatten)]
    link: LinkOptions,
    #[command(flatten)]
    ping: PingArgs,
    /// Ping payload, bytes (StateSample<2>).
    #[arg(long, default_value_t = 144)]
    ping_bytes: usize,
    /// Pong payload, bytes (TorqueSample<2>).
    #[arg(long, default_value_t = 64)]
    pong_bytes: usize,
}

const PING: &str = "tsm-rt-pingpong/ping";
const PONG: &str = "tsm-rt-pingpong/pong";

fn main() -> ExitCode {
    let args: Args = clap::Parser::parse();
    tsm_runtime::signals::install();
    let config = match args.link.zenoh() {
        Ok((c, _)) => c,
        Err(e) => {
            eprintln!("zenoh-pingpong: error: {e}");
            return ExitCode::from(Exit::Usage);
        }
    };
    let session = match zenoh::open(config).wait() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("zenoh-pingpong: error: cannot open the session: {e}");
            return ExitCode::from(Exit::Fault);
        }
    };
    match args.role {
        Role::Pong => pong(&session, &args),
        Role::Ping => ping(&session, &args),
    }
}

fn pong(session: &zenoh::Session, args: &Args) -> ExitCode {
    let publisher = session.declare_publisher(PONG).wait().expect("declare the pong publisher");
    let reply = vec![0u8; args.pong_bytes];
    let _sub = session
        .declare_subscriber(PING)
        .callback(move |sample| {
            // Echo the ping's first 8 bytes (its sequence number) in a pong of the pong size.
            let mut r = reply.clone();
            let bytes = sample.payload().to_bytes();
            let n = bytes.len().min(8).min(r.len());
            r[..n].copy_from_slice(&bytes[..n]);
            let _ = publisher.put(r).wait();
        })
        .wait()
        .expect("declare the ping subscriber");
    while !tsm_runtime::signals::stop_requested() {
        std::thread::sleep(Duration::from_millis(20));
    }
    ExitCode::from(Exit::Success)
}

fn ping(session: &zenoh::Session, args: &Args) -> ExitCode {
    let publisher = session.declare_publisher(PING).wait().expect("declare the ping publisher");
    let sub = session.declare_subscriber(PONG).wait().expect("declare the pong subscriber");
    let mut payload = vec![0u8; args.ping_bytes.max(8)];
    // Wait for the pong side: ping until one answer comes.
    let deadline = now_ns() + (args.ping.connect_timeout * 1e9) as u64;
    loop {
        let _ = publisher.put(payload.clone()).wait();
        if sub.recv_timeout(Duration::from_millis(100)).ok().flatten().is_some() {
            break;
        }
        if now_ns() > deadline || tsm_runtime::signals::stop_requested() {
            eprintln!("zenoh-pingpong: error: no pong within {} s", args.ping.connect_timeout);
            return ExitCode::from(Exit::Fault);
        }
    }
    while let Ok(Some(_)) = sub.try_recv() {}
    let mut trips = RoundTrips::new(&args.ping);
    for seq in 0..args.ping.warmup + args.ping.count {
        if tsm_runtime::signals::stop_requested() {
            break;
        }
        payload[..8].copy_from_slice(&seq.to_le_bytes());
        let t0 = now_ns();
        let _ = publisher.put(payload.clone()).wait();
        // The pong of this ping (older ones that come late are skipped).
        let got = loop {
            match sub.recv_timeout(Duration::from_millis(500)) {
                Ok(Some(s)) => {
                    let b = s.payload().to_bytes();
                    if b.len() >= 8 && u64::from_le_bytes(b[..8].try_into().expect("8 bytes")) == seq {
                        break true;
                    }
                }
                _ => break false,
            }
        };
        trips.record(seq, got.then(|| now_ns() - t0));
        trips.pace();
    }
    println!("{}", trips.json("zenoh-pingpong", args.ping_bytes, args.pong_bytes));
    ExitCode::from(Exit::Success)
}
