//! The paced Zenoh pair of `scripts/two-hosts-bench.sh` (`zenoh-pingpong`): the floor the
//! stack across two hosts is compared with. Two processes with the stack's pinning, wait
//! strategy, rate, deadline and torque gate, joined by plain Zenoh (the link's own
//! configuration and QoS), and nothing else: no iceoryx2, no law, no plant step, no records.
//!
//! The ping side (in the plant's place) wakes on the absolute schedule `t0 + k·h` as
//! plant-proc does, puts a state-sized ping and polls for the pong answering it until the
//! deadline `t0 + k·h + deadline`; the pong side (in the controller's place) polls for pings
//! and answers each at once, then, but with `spin`, naps until shortly before the next tick as
//! controller-proc does. This module holds the ping side's bookkeeping ([`PairRecord`]),
//! which follows plant-proc's torque gates, so that a miss means the same in both.

use tsm_core::WaitKind;

/// Which pong a tick takes, as plant-proc's `realtime.accept`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Accept {
    /// Only the pong of this tick's ping, by the deadline.
    ThisTick,
    /// The newest pong that arrived by the deadline, whatever tick it answers; a tick misses
    /// only when nothing newer than the pong in effect arrived.
    Newest,
}

/// How many ticks back a ping's send time is kept (`newest` takes an older tick's pong).
pub const SENT_RING: usize = 4096;

/// The deadline after a tick's start at `period_ns`, as plant-proc's default with its 5 µs
/// floor for its own work: `max(period − 5 µs, period / 2)`.
pub fn default_deadline_ns(period_ns: u64) -> u64 {
    period_ns.saturating_sub(5_000).max(period_ns / 2)
}

/// The wait between two polls for a pong: as plant-proc's under each gate (`newest` naps
/// under `sleep` and `hybrid`, since it holds out until the deadline; `this-tick` naps under
/// `sleep` only).
pub fn naps_between_polls(wait: WaitKind, accept: Accept) -> bool {
    match accept {
        Accept::Newest => wait != WaitKind::Spin,
        Accept::ThisTick => wait == WaitKind::Sleep,
    }
}

/// The ping side's record of a run: per tick, the pong it took, its round trip, and the
/// misses. Allocates only in [`PairRecord::new`].
pub struct PairRecord {
    accept: Accept,
    sent: Vec<u64>,
    /// The newest pong taken so far (the one in effect).
    in_effect: Option<u64>,
    /// The pong taken this tick, and when it was seen.
    taken: Option<(u64, u64)>,
    /// Ticks closed.
    pub ticks: u64,
    /// Ticks that took no pong.
    pub misses: u64,
    /// Round trip of each pong taken (ping sent → pong seen), ns, in tick order.
    pub roundtrips: Vec<u64>,
    /// Wake-up − ideal tick time, ns, every tick.
    pub lateness: Vec<u64>,
}

impl PairRecord {
    /// An empty record of up to `ticks` ticks.
    pub fn new(accept: Accept, ticks: usize) -> Self {
        Self {
            accept,
            sent: vec![0; SENT_RING],
            in_effect: None,
            taken: None,
            ticks: 0,
            misses: 0,
            roundtrips: Vec::with_capacity(ticks),
            lateness: Vec::with_capacity(ticks),
        }
    }

    /// Tick `k` woke `lateness_ns` after its ideal time and sent its ping at `t_sent`.
    pub fn sent(&mut self, k: u64, t_sent: u64, lateness_ns: u64) {
        self.sent[(k % SENT_RING as u64) as usize] = t_sent;
        self.lateness.push(lateness_ns);
        self.taken = None;
    }

    /// During tick `k`, the newest pong seen answers ping `seq` and was seen at `t`: whether
    /// the tick is settled (its own pong came).
    pub fn offer(&mut self, k: u64, seq: u64, t: u64) -> bool {
        if seq > k || k - seq >= SENT_RING as u64 {
            return false;
        }
        match self.accept {
            Accept::ThisTick if seq != k => false,
            Accept::ThisTick => {
                self.taken = Some((seq, t));
                true
            }
            Accept::Newest => {
                let newer = self.taken.map(|(s, _)| s).or(self.in_effect).is_none_or(|n| seq > n);
                if newer {
                    self.taken = Some((seq, t));
                }
                seq == k
            }
        }
    }

    /// Tick `k` is over (settled or past its deadline): counts it, its miss or its pong's
    /// round trip.
    pub fn close(&mut self, _k: u64) {
        self.ticks += 1;
        match self.taken.take() {
            Some((seq, t)) => {
                let sent = self.sent[(seq % SENT_RING as u64) as usize];
                self.roundtrips.push(t.saturating_sub(sent));
                self.in_effect = Some(seq);
            }
            None => self.misses += 1,
        }
    }
}

/// `q`-quantile of `sorted` (nearest rank), 0 when empty.
pub fn quantile(sorted: &[u64], q: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    let rank = (q * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

/// The percentiles object of `values` (sorted in place): `p50`, `p90`, `p99`, `p999`, `max`.
pub fn percentiles(values: &mut [u64]) -> serde_json::Value {
    values.sort_unstable();
    serde_json::json!({
        "p50": quantile(values, 0.5),
        "p90": quantile(values, 0.9),
        "p99": quantile(values, 0.99),
        "p999": quantile(values, 0.999),
        "max": values.last().copied().unwrap_or(0),
        "count": values.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_tick_takes_only_its_own_pong() {
        let mut r = PairRecord::new(Accept::ThisTick, 8);
        r.sent(0, 100, 3);
        assert!(r.offer(0, 0, 400));
        r.close(0);
        r.sent(1, 1100, 0);
        assert!(!r.offer(1, 0, 1200), "tick 0's pong again: stale");
        r.close(1);
        r.sent(2, 2100, 0);
        assert!(!r.offer(2, 3, 2200), "a pong from the future is nobody's");
        r.close(2);
        assert_eq!(
            (r.ticks, r.misses, r.roundtrips.as_slice(), r.lateness.as_slice()),
            (3, 2, &[300][..], &[3, 0, 0][..])
        );
    }

    #[test]
    fn newest_takes_an_older_pong_newer_than_the_one_in_effect() {
        let mut r = PairRecord::new(Accept::Newest, 8);
        r.sent(0, 0, 0);
        r.close(0); // nothing came: a miss
        r.sent(1, 1000, 0);
        assert!(!r.offer(1, 0, 1500), "tick 0's pong, late: taken, but the tick waits on for its own");
        r.close(1);
        r.sent(2, 2000, 0);
        assert!(!r.offer(2, 0, 2100), "tick 0's again: not newer than the one in effect");
        r.close(2);
        r.sent(3, 3000, 0);
        assert!(!r.offer(3, 2, 3600));
        assert!(r.offer(3, 3, 3700), "its own settles the tick");
        r.close(3);
        assert_eq!((r.ticks, r.misses), (4, 2));
        assert_eq!(r.roundtrips, [1500, 700]);
    }

    #[test]
    fn the_pair_waits_as_the_plant_does() {
        assert!(naps_between_polls(WaitKind::Hybrid, Accept::Newest));
        assert!(!naps_between_polls(WaitKind::Hybrid, Accept::ThisTick));
        assert!(!naps_between_polls(WaitKind::Spin, Accept::Newest));
        assert!(naps_between_polls(WaitKind::Sleep, Accept::ThisTick));
        assert_eq!(default_deadline_ns(1_000_000), 995_000);
        assert_eq!(default_deadline_ns(5_000), 2_500);
    }

    #[test]
    fn percentiles_are_nearest_rank() {
        let mut v: Vec<u64> = (1..=1000).rev().collect();
        let p = percentiles(&mut v);
        assert_eq!((p["p50"].as_u64(), p["p99"].as_u64(), p["p999"].as_u64()), (Some(500), Some(990), Some(999)));
        assert_eq!(p["max"], 1000);
        assert_eq!(quantile(&[], 0.5), 0);
    }
}
