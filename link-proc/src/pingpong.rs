//! What the two ping-pong floors of `scripts/two-hosts-bench.sh` share: the pacing and
//! counting of the pings, and the JSON line they print.
//!
//! - `zenoh-pingpong`: plain Zenoh between the hosts, no iceoryx2 (the floor the issue names);
//! - `tunnel-pingpong`: upstream's tunnel with the ping and the pong in the processes that
//!   own the tunnel (no hop between processes on either host).

use tsm_runtime::rt::{now_ns, sleep_until_ns};

/// The side a ping-pong process plays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Role {
    /// Sends the pings and measures.
    Ping,
    /// Answers them.
    Pong,
}

/// The ping side's flags.
#[derive(clap::Args, Debug, Clone)]
pub struct PingArgs {
    /// Pings measured (after the warm-up).
    #[arg(long, default_value_t = 3000)]
    pub count: u64,
    /// Pings sent first and not measured.
    #[arg(long, default_value_t = 200)]
    pub warmup: u64,
    /// One ping every this many µs.
    #[arg(long, default_value_t = 1000)]
    pub period_us: u64,
    /// Ping: how long to wait for the pong side, s.
    #[arg(long, default_value_t = 20.0)]
    pub connect_timeout: f64,
}

/// The round trips of a ping run, paced at the stack's tick.
pub struct RoundTrips {
    hist: hdrhistogram::Histogram<u64>,
    lost: u64,
    warmup: u64,
    period_ns: u64,
    next: u64,
}

impl RoundTrips {
    /// An empty record for `args`; the first ping is due now.
    pub fn new(args: &PingArgs) -> Self {
        Self {
            hist: hdrhistogram::Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("bounds"),
            lost: 0,
            warmup: args.warmup,
            period_ns: args.period_us * 1000,
            next: now_ns(),
        }
    }

    /// Ping `seq` came back after `rtt_ns` (`None`: it did not). Warm-up pings are not kept.
    pub fn record(&mut self, seq: u64, rtt_ns: Option<u64>) {
        match rtt_ns {
            None => self.lost += 1,
            Some(rtt) if seq >= self.warmup => {
                let _ = self.hist.record(rtt.max(1));
            }
            Some(_) => {}
        }
    }

    /// Sleeps until the next ping is due (at once when behind, without a backlog).
    pub fn pace(&mut self) {
        self.next += self.period_ns;
        if now_ns() < self.next {
            sleep_until_ns(self.next);
        } else {
            self.next = now_ns();
        }
    }

    /// The JSON line of the run (`kind`, the payload sizes, the percentiles in ns).
    pub fn json(&self, kind: &str, ping_bytes: usize, pong_bytes: usize) -> serde_json::Value {
        let p = |q: f64| self.hist.value_at_quantile(q);
        serde_json::json!({
            "kind": kind,
            "ping_bytes": ping_bytes,
            "pong_bytes": pong_bytes,
            "period_us": self.period_ns / 1000,
            "count": self.hist.len(),
            "lost": self.lost,
            "roundtrip_ns": {"p50": p(0.5), "p90": p(0.9), "p99": p(0.99), "p999": p(0.999), "max": self.hist.max()},
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warm_up_pings_are_not_kept_and_lost_ones_are_counted() {
        let args = PingArgs { count: 3, warmup: 2, period_us: 1000, connect_timeout: 1.0 };
        let mut r = RoundTrips::new(&args);
        r.record(0, Some(5_000_000));
        r.record(1, None);
        r.record(2, Some(200_000));
        r.record(3, Some(400_000));
        let j = r.json("k", 144, 64);
        assert_eq!(j["count"], 2);
        assert_eq!(j["lost"], 1);
        assert_eq!(j["period_us"], 1000);
        let max = j["roundtrip_ns"]["max"].as_u64().unwrap();
        assert!((399_000..=401_000).contains(&max), "{max}: the warm-up's 5 ms is not kept");
    }
}
