//! `zenoh-pingpong`: the paced Zenoh pair (see `link_proc::pingpong`), the floor that
//! `scripts/two-hosts-bench.sh` compares the stack across two hosts with. Its pings and pongs
//! have the sizes of a state and a torque of the two-joint arm and go as the bridge's state and
//! torque do: express, real-time priority, dropped rather than waited for.
//!
//! `zenoh-pingpong pong --listen tcp|udp/ADDR:PORT [--wait W]` answers every ping and, when
//! stopped, prints one JSON line with the number of pings that reached it;
//! `zenoh-pingpong ping --peer tcp|udp/HOST:PORT --rate HZ --ticks N [--wait W] [--accept A]
//! [--roundtrips FILE]` runs N ticks at HZ and prints one JSON line: its ticks, misses and
//! round-trip and lateness percentiles; FILE gets every round trip, ns, one a line (for
//! merging blocks).

use std::io::Write as _;
use std::process::ExitCode;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use link_proc::config::LinkOptions;
use link_proc::pingpong::{default_deadline_ns, naps_between_polls, percentiles, Accept, PairRecord};
use tsm_core::exit::Exit;
use tsm_core::WaitKind;
use tsm_runtime::child::core_for;
use tsm_runtime::rt::{now_ns, setup_realtime, sleep_until_ns, WaitStrategy};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait;

/// The side a process plays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Role {
    /// Sends the pings on the tick schedule and measures (the plant's place).
    Ping,
    /// Answers them (the controller's place).
    Pong,
}

/// Command line of `zenoh-pingpong`.
#[derive(clap::Parser, Debug)]
#[command(
    name = "zenoh-pingpong",
    version,
    about = "the paced Zenoh pair: the floor of a tsm-rt stack across two hosts"
)]
struct Args {
    /// ping (measures) or pong (answers).
    #[arg(value_enum)]
    role: Role,
    /// The link's endpoints and authentication, as for link-proc.
    #[command(flatten)]
    link: LinkOptions,
    /// The tick rate, Hz (the pong naps until shortly before the next tick at this rate).
    #[arg(long, default_value_t = 1000)]
    rate: u32,
    /// Ping: ticks measured.
    #[arg(long, default_value_t = 5000)]
    ticks: u64,
    /// The wait strategy, as `realtime.plant_wait` (ping) and `realtime.controller_wait`
    /// (pong; `hybrid` polls as `sleep` does, as controller-proc --remote's).
    #[arg(long, default_value = "hybrid")]
    wait: WaitKind,
    /// `hybrid`: how long before a tick to stop sleeping and spin, µs.
    #[arg(long, default_value_t = 200.0)]
    spin_margin_us: f64,
    /// Ping: which pong a tick takes, as `realtime.accept`.
    #[arg(long, value_enum, default_value_t = Accept::Newest)]
    accept: Accept,
    /// Ping: the deadline after each tick's start, µs (default: plant-proc's,
    /// max(period − 5 µs, period / 2)).
    #[arg(long)]
    deadline_us: Option<f64>,
    /// The core to pin the measuring (ping) or answering (pong) thread to; default: as the
    /// stack's children, 0 for ping and 1 for pong on machines with 2+ cores; -1: none.
    #[arg(long, allow_hyphen_values = true)]
    core: Option<i64>,
    /// SCHED_FIFO priority of that thread, as `realtime.fifo_priority`.
    #[arg(long)]
    fifo_priority: Option<i32>,
    /// Ping: write every round trip (ns, one a line) to this file.
    #[arg(long)]
    roundtrips: Option<std::path::PathBuf>,
    /// Ping: how long to wait for the pong side, s.
    #[arg(long, default_value_t = 20.0)]
    connect_timeout: f64,
    /// Ping payload, bytes (StateSample<2>).
    #[arg(long, default_value_t = 144)]
    ping_bytes: usize,
    /// Pong payload, bytes (TorqueSample<2>).
    #[arg(long, default_value_t = 64)]
    pong_bytes: usize,
}

const PING: &str = "tsm-rt-pair/ping";
const PONG: &str = "tsm-rt-pair/pong";

fn main() -> ExitCode {
    tsm_runtime::child::init_logging();
    let args: Args = clap::Parser::parse();
    tsm_runtime::signals::install();
    if args.rate == 0 || args.ping_bytes < 16 || args.pong_bytes < 8 {
        eprintln!("zenoh-pingpong: error: --rate must be > 0, --ping-bytes ≥ 16 and --pong-bytes ≥ 8");
        return ExitCode::from(Exit::Usage);
    }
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
            return ExitCode::from(Exit::Usage);
        }
    };
    let r = match args.role {
        Role::Pong => pong(&session, &args),
        Role::Ping => ping(&session, &args),
    };
    match r {
        Ok(()) => ExitCode::from(Exit::Success),
        Err(e) => {
            eprintln!("zenoh-pingpong: error: {e}");
            ExitCode::from(Exit::Fault)
        }
    }
}

/// What can end a run early.
#[derive(Debug, thiserror::Error)]
enum PairError {
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("no pong within {0} s")]
    NoPong(f64),
    #[error("{0}: {1}")]
    Io(String, std::io::Error),
}

fn z(e: zenoh::Error) -> PairError {
    PairError::Zenoh(e.to_string())
}

fn publisher(session: &zenoh::Session, key: &'static str) -> Result<zenoh::pubsub::Publisher<'static>, PairError> {
    session
        .declare_publisher(key)
        .express(true)
        .priority(Priority::RealTime)
        .congestion_control(CongestionControl::Drop)
        .wait()
        .map_err(z)
}

/// The newest message seen on a key: how many came (and how many of them were a tick's, not
/// a probe), and the first two words of the last.
#[derive(Default)]
struct Slot {
    arrivals: AtomicU64,
    ticks: AtomicU64,
    seq: AtomicU64,
    word: AtomicU64,
}

/// The top bit marks the handshake's probes, which are no tick's.
const PROBE: u64 = 1 << 63;

impl Slot {
    fn store(&self, bytes: &[u8]) {
        let word = |i: usize| bytes.get(i..i + 8).map_or(0, |b| u64::from_le_bytes(b.try_into().expect("8 bytes")));
        let seq = word(0);
        if seq & PROBE == 0 {
            self.ticks.fetch_add(1, Ordering::Relaxed);
        }
        self.seq.store(seq, Ordering::Relaxed);
        self.word.store(word(8), Ordering::Relaxed);
        self.arrivals.fetch_add(1, Ordering::Release);
    }

    /// The last message's sequence number and second word, if one came since `seen`
    /// arrivals (which it advances).
    fn newer(&self, seen: &mut u64) -> Option<(u64, u64)> {
        let a = self.arrivals.load(Ordering::Acquire);
        (a > *seen).then(|| {
            *seen = a;
            (self.seq.load(Ordering::Relaxed), self.word.load(Ordering::Relaxed))
        })
    }
}

fn subscribe(
    session: &zenoh::Session,
    key: &'static str,
    slot: Arc<Slot>,
) -> Result<zenoh::pubsub::Subscriber<()>, PairError> {
    session.declare_subscriber(key).callback(move |s| slot.store(&s.payload().to_bytes())).wait().map_err(z)
}

fn rt_setup(args: &Args, default_core: usize) {
    let setup = setup_realtime(core_for(args.core, default_core), args.fifo_priority, false);
    for w in &setup.warnings {
        tracing::warn!("zenoh-pingpong: {w}");
    }
}

fn pong(session: &zenoh::Session, args: &Args) -> Result<(), PairError> {
    let publisher = publisher(session, PONG)?;
    let slot = Arc::new(Slot::default());
    let _sub = subscribe(session, PING, slot.clone())?;
    let period_ns = 1_000_000_000 / u64::from(args.rate);
    // Across two hosts the controller polls as `sleep` does under `hybrid`.
    let kind = if args.wait == WaitKind::Hybrid { WaitKind::Sleep } else { args.wait };
    let wait = WaitStrategy::for_realtime(kind, args.spin_margin_us, period_ns);
    // Unpinned until the first ping: Zenoh's threads, started meanwhile, must not inherit the
    // pinning.
    while slot.arrivals.load(Ordering::Acquire) == 0 {
        if tsm_runtime::signals::stop_requested() {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    rt_setup(args, 1);
    let mut reply = vec![0u8; args.pong_bytes];
    let mut seen = 0u64;
    while !tsm_runtime::signals::stop_requested() {
        let Some((seq, t_ideal)) = slot.newer(&mut seen) else {
            wait.between_polls();
            continue;
        };
        reply[..8].copy_from_slice(&seq.to_le_bytes());
        let _ = publisher.put(reply.as_slice()).wait();
        if kind != WaitKind::Spin && seq & PROBE == 0 {
            let next = (t_ideal + period_ns).saturating_sub(wait.spin_margin_ns);
            if now_ns() < next {
                wait.wait_until(next);
            }
        }
    }
    // The pings that reached this side: against the ping side's ticks, the pings the link lost.
    println!("{}", serde_json::json!({ "kind": "zenoh-pair-pong", "pings": slot.ticks.load(Ordering::Relaxed) }));
    Ok(())
}

fn ping(session: &zenoh::Session, args: &Args) -> Result<(), PairError> {
    let publisher = publisher(session, PING)?;
    let slot = Arc::new(Slot::default());
    let _sub = subscribe(session, PONG, slot.clone())?;
    let mut payload = vec![0u8; args.ping_bytes];
    // The pong side is there when one probe is answered.
    let deadline = now_ns() + (args.connect_timeout * 1e9) as u64;
    let mut probe = PROBE;
    loop {
        payload[..8].copy_from_slice(&probe.to_le_bytes());
        let _ = publisher.put(payload.as_slice()).wait();
        let until = now_ns() + 100_000_000;
        while now_ns() < until && slot.arrivals.load(Ordering::Acquire) == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
        if slot.arrivals.load(Ordering::Acquire) != 0 {
            break;
        }
        if now_ns() > deadline || tsm_runtime::signals::stop_requested() {
            return Err(PairError::NoPong(args.connect_timeout));
        }
        probe += 1;
    }
    rt_setup(args, 0);
    let period_ns = 1_000_000_000 / u64::from(args.rate);
    let deadline_ns = args.deadline_us.map_or(default_deadline_ns(period_ns), |us| (us * 1e3).round() as u64);
    let wait = WaitStrategy::for_realtime(args.wait, args.spin_margin_us, period_ns);
    let naps = naps_between_polls(args.wait, args.accept);
    let mut record = PairRecord::new(args.accept, args.ticks as usize);
    // Tick 0 20 ms ahead, as the supervisor's START.
    let t0 = now_ns() + 20_000_000;
    let mut seen = slot.arrivals.load(Ordering::Acquire);
    for k in 0..args.ticks {
        if tsm_runtime::signals::stop_requested() {
            break;
        }
        let t_ideal = t0 + k * period_ns;
        let t_wake = wait.wait_until(t_ideal);
        payload[..8].copy_from_slice(&k.to_le_bytes());
        payload[8..16].copy_from_slice(&t_ideal.to_le_bytes());
        let t_sent = now_ns();
        record.sent(k, t_sent, t_wake.saturating_sub(t_ideal));
        let _ = publisher.put(payload.as_slice()).wait();
        let until = t_ideal + deadline_ns;
        loop {
            let newer = slot.newer(&mut seen);
            let now = now_ns();
            if let Some((seq, _)) = newer.filter(|(seq, _)| seq & PROBE == 0) {
                if record.offer(k, seq, now) {
                    break;
                }
            }
            if now >= until {
                break;
            }
            if naps {
                sleep_until_ns(now + wait.poll_nap_ns);
            } else {
                std::hint::spin_loop();
            }
        }
        record.close(k);
    }
    if let Some(f) = &args.roundtrips {
        let io = |e| PairError::Io(f.display().to_string(), e);
        let mut w = std::io::BufWriter::new(std::fs::File::create(f).map_err(io)?);
        for r in &record.roundtrips {
            writeln!(w, "{r}").map_err(io)?;
        }
        w.flush().map_err(io)?;
    }
    let json = serde_json::json!({
        "kind": "zenoh-pair",
        "rate_hz": args.rate,
        "wait": args.wait.as_str(),
        "accept": match args.accept { Accept::ThisTick => "this-tick", Accept::Newest => "newest" },
        "deadline_ns": deadline_ns,
        "ping_bytes": args.ping_bytes,
        "pong_bytes": args.pong_bytes,
        "ticks": record.ticks,
        "misses": record.misses,
        "roundtrip_ns": percentiles(&mut record.roundtrips.clone()),
        "lateness_ns": percentiles(&mut record.lateness.clone()),
    });
    println!("{json}");
    Ok(())
}
