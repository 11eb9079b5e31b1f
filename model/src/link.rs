//! The emulated link of `[link]`: torques (or any sample) sent at a time arrive after a
//! constant delay plus a seeded jitter draw, or are lost; the receiver holds the newest that
//! has arrived (zero-order hold).
//!
//! A sample that would arrive no earlier than a newer one is discarded when the newer one is
//! sent (it could never act) and counted. The samples in flight therefore arrive in the order
//! they were sent, in a queue preallocated for the longest delay the configuration allows:
//! [`Link::send`] and [`Link::deliver`] allocate nothing. Times are integer nanoseconds.

use std::collections::VecDeque;

use crate::scenario::{us_to_ns, JitterKind, LinkConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Exp, Normal};

/// The most samples in flight a link holds; one more is counted as lost.
pub const MAX_IN_FLIGHT: usize = 1 << 17;

/// What became of a sample sent on the link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sent {
    /// Lost (the `loss` draw, or a full queue).
    Lost,
    /// In flight until `arrive_ns`; `discarded` older samples in flight can now never act.
    Queued {
        /// Arrival time, ns.
        arrive_ns: u64,
        /// Older samples discarded because this one arrives no later.
        discarded: u32,
    },
}

#[derive(Debug, Clone, Copy)]
struct InFlight<T> {
    arrive_ns: u64,
    index: u64,
    item: T,
}

/// The jitter generator of a link.
#[derive(Debug, Clone)]
enum Jitter {
    None,
    Uniform(f64),
    Normal(Normal<f64>),
    Exponential(Exp<f64>),
}

/// A one-way link carrying samples of type `T`, each labelled with an index (the tick whose
/// state it answers) that orders them by freshness.
#[derive(Debug, Clone)]
pub struct Link<T: Copy> {
    delay_ns: u64,
    jitter: Jitter,
    loss: f64,
    jitter_rng: ChaCha8Rng,
    loss_rng: ChaCha8Rng,
    capacity: usize,
    queue: VecDeque<InFlight<T>>,
    current: Option<(u64, T)>,
    lost: u64,
    discarded: u64,
}

impl<T: Copy> Link<T> {
    /// The link of `cfg` for a sender that sends at most once every `period_ns`.
    pub fn new(cfg: &LinkConfig, period_ns: u64) -> Self {
        let j = cfg.jitter_us;
        let (jitter, tail_us) = match cfg.jitter {
            _ if j <= 0.0 => (Jitter::None, 0.0),
            JitterKind::None => (Jitter::None, 0.0),
            JitterKind::Uniform => (Jitter::Uniform(j), j),
            JitterKind::Normal => (Jitter::Normal(Normal::new(0.0, j).expect("validated σ")), 12.0 * j),
            JitterKind::Exponential => (Jitter::Exponential(Exp::new(1.0 / j).expect("validated mean")), 40.0 * j),
        };
        let longest = cfg.delay_ns() + us_to_ns(tail_us);
        let capacity = ((longest / period_ns.max(1)) as usize + 4).min(MAX_IN_FLIGHT);
        Self {
            delay_ns: cfg.delay_ns(),
            jitter,
            loss: cfg.loss,
            jitter_rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            loss_rng: ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x9e37_79b9_7f4a_7c15),
            capacity,
            queue: VecDeque::with_capacity(capacity),
            current: None,
            lost: 0,
            discarded: 0,
        }
    }

    /// The delay of the next sample: the constant delay plus a jitter draw, ns. Each call
    /// draws from the jitter stream (independent of the loss stream).
    pub fn draw_delay_ns(&mut self) -> u64 {
        let extra_us = match &self.jitter {
            Jitter::None => 0.0,
            Jitter::Uniform(j) => self.jitter_rng.random_range(0.0..=*j),
            Jitter::Normal(n) => n.sample(&mut self.jitter_rng).abs(),
            Jitter::Exponential(e) => e.sample(&mut self.jitter_rng),
        };
        self.delay_ns + us_to_ns(extra_us)
    }

    /// Sends `item` (labelled `index`) at `t_send_ns`: a loss draw, then a delay draw.
    pub fn send(&mut self, index: u64, t_send_ns: u64, item: T) -> Sent {
        let lost = self.loss > 0.0 && self.loss_rng.random::<f64>() < self.loss;
        let delay = self.draw_delay_ns();
        if lost {
            self.lost += 1;
            return Sent::Lost;
        }
        self.send_at(index, t_send_ns + delay, item)
    }

    /// Puts `item` in flight to arrive at `arrive_ns` (no draws): the deterministic core of
    /// [`send`](Self::send).
    pub fn send_at(&mut self, index: u64, arrive_ns: u64, item: T) -> Sent {
        if self.current.is_some_and(|(i, _)| i >= index) {
            self.discarded += 1;
            return Sent::Queued { arrive_ns, discarded: 1 };
        }
        let mut discarded = 0;
        while self.queue.back().is_some_and(|b| b.arrive_ns >= arrive_ns || b.index >= index) {
            self.queue.pop_back();
            discarded += 1;
        }
        self.discarded += u64::from(discarded);
        if self.queue.len() == self.capacity {
            self.lost += 1;
            return Sent::Lost;
        }
        self.queue.push_back(InFlight { arrive_ns, index, item });
        Sent::Queued { arrive_ns, discarded }
    }

    /// Takes every sample that has arrived by `t_ns`; returns whether the newest changed.
    pub fn deliver(&mut self, t_ns: u64) -> bool {
        let mut changed = false;
        while let Some(f) = self.queue.front().copied() {
            if f.arrive_ns > t_ns {
                break;
            }
            self.queue.pop_front();
            self.current = Some((f.index, f.item));
            changed = true;
        }
        changed
    }

    /// Takes the next sample if it arrives before `t_end_ns`: (index, arrival time, sample).
    /// It becomes the newest arrived. For a receiver that handles every arrival in turn (the
    /// controller behind a state link), where [`deliver`](Self::deliver) keeps only the newest.
    pub fn pop_arrival_before(&mut self, t_end_ns: u64) -> Option<(u64, u64, T)> {
        let f = *self.queue.front().filter(|f| f.arrive_ns < t_end_ns)?;
        self.queue.pop_front();
        self.current = Some((f.index, f.item));
        Some((f.index, f.arrive_ns, f.item))
    }

    /// The index of the oldest sample in flight (every older one has arrived, was lost or was
    /// discarded).
    pub fn oldest_in_flight(&self) -> Option<u64> {
        self.queue.front().map(|f| f.index)
    }

    /// The next arrival, if it falls before `t_end_ns`.
    pub fn next_arrival_before(&self, t_end_ns: u64) -> Option<u64> {
        self.queue.front().map(|f| f.arrive_ns).filter(|a| *a < t_end_ns)
    }

    /// The newest sample arrived so far, with its index.
    pub fn current(&self) -> Option<&(u64, T)> {
        self.current.as_ref()
    }

    /// Samples lost so far.
    pub fn lost(&self) -> u64 {
        self.lost
    }

    /// Samples discarded so far because a newer one arrived no later.
    pub fn discarded(&self) -> u64 {
        self.discarded
    }

    /// Samples in flight.
    pub fn in_flight(&self) -> usize {
        self.queue.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn link(cfg: LinkConfig) -> Link<u64> {
        Link::new(&cfg, 1_000_000)
    }

    #[test]
    fn a_sample_that_arrives_after_a_newer_one_is_discarded_and_counted() {
        let mut l = link(LinkConfig::default());
        l.send_at(0, 5_000, 100);
        l.send_at(1, 3_000, 101); // overtakes 0
        l.send_at(2, 4_000, 102);
        assert_eq!(l.discarded(), 1);
        assert!(!l.deliver(2_999));
        assert!(l.deliver(3_000));
        assert_eq!(l.current(), Some(&(1, 101)));
        assert_eq!(l.next_arrival_before(10_000), Some(4_000));
        assert!(l.deliver(10_000));
        assert_eq!(l.current(), Some(&(2, 102)));
        // A sample older than the one in effect never acts.
        assert_eq!(l.send_at(1, 20_000, 0), Sent::Queued { arrive_ns: 20_000, discarded: 1 });
        assert_eq!(l.discarded(), 2);
        assert_eq!(l.in_flight(), 0);
    }

    #[test]
    fn arrivals_are_popped_one_by_one_in_order() {
        let mut l = link(LinkConfig::default());
        l.send_at(0, 1_000, 10);
        l.send_at(1, 1_500, 11);
        l.send_at(2, 2_500, 12);
        assert_eq!(l.oldest_in_flight(), Some(0));
        assert_eq!(l.pop_arrival_before(2_000), Some((0, 1_000, 10)));
        assert_eq!(l.pop_arrival_before(2_000), Some((1, 1_500, 11)));
        assert_eq!(l.pop_arrival_before(2_000), None, "2 arrives at 2 500");
        assert_eq!(l.current(), Some(&(1, 11)));
        assert_eq!(l.oldest_in_flight(), Some(2));
        assert_eq!(l.pop_arrival_before(2_501), Some((2, 2_500, 12)));
        assert_eq!(l.oldest_in_flight(), None);
    }

    #[test]
    fn delay_is_integer_ns_and_jitter_is_seeded_and_non_negative() {
        let mut l = link(LinkConfig { delay_us: 20_000.0, ..LinkConfig::default() });
        assert_eq!(l.draw_delay_ns(), 20_000_000);
        for kind in [JitterKind::Uniform, JitterKind::Normal, JitterKind::Exponential] {
            let cfg = LinkConfig { delay_us: 1000.0, jitter_us: 500.0, jitter: kind, seed: 7, ..LinkConfig::default() };
            let (mut a, mut b) = (link(cfg.clone()), link(cfg.clone()));
            let mut c = link(LinkConfig { seed: 8, ..cfg });
            let da: Vec<u64> = (0..100).map(|_| a.draw_delay_ns()).collect();
            let db: Vec<u64> = (0..100).map(|_| b.draw_delay_ns()).collect();
            let dc: Vec<u64> = (0..100).map(|_| c.draw_delay_ns()).collect();
            assert_eq!(da, db);
            assert_ne!(da, dc);
            assert!(da.iter().all(|d| *d >= 1_000_000), "{kind:?}");
        }
    }

    #[test]
    fn loss_is_drawn_and_counted() {
        let mut l = link(LinkConfig { loss: 0.25, seed: 3, ..LinkConfig::default() });
        let n = 10_000;
        let mut lost = 0;
        for k in 0..n {
            lost += u64::from(l.send(k, k * 1_000_000, 0) == Sent::Lost);
            l.deliver(k * 1_000_000);
        }
        assert_eq!(lost, l.lost());
        // Binomial(10 000, 0.25): σ ≈ 43.
        assert!((2_300..2_700).contains(&lost), "{lost}");
        let mut all = link(LinkConfig { loss: 1.0, ..LinkConfig::default() });
        assert!((0..100).all(|k| all.send(k, k, 0) == Sent::Lost));
    }
}
