//! The last second of a run as `supervisor top` shows it: the timings and misses of the ticks
//! drained in the last second, and the tracking error and torque of the last tick. Fed with
//! every record the supervisor takes (off the children's loops) into a ring allocated once at
//! the start, so taking a record allocates and formats nothing; the percentiles are computed
//! only when a WATCH request asks for them.

use tsm_core::dof::MAX_DOF;
use tsm_wire::ipc::{self, MissCode, TickRecord, WirePercentiles};

/// The window's length, ns.
pub const WINDOW_NS: u64 = 1_000_000_000;

/// Ticks the window holds at most: a second above this rate (lockstep on a fast machine)
/// keeps its newest ticks.
pub const MAX_TICKS: usize = 1 << 16;

/// One tick's timings, ns (0: not measured at this tick; saturated at `u32::MAX`, 4.3 s).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
struct Entry {
    at_ns: u64,
    roundtrip: u32,
    lateness: u32,
    compute: u32,
    miss: bool,
}

fn ns32(ns: u64) -> u32 {
    u32::try_from(ns).unwrap_or(u32::MAX)
}

/// The last second of ticks and the last tick's |e| and |u|.
#[derive(Debug, Clone)]
pub struct RecentWindow {
    /// A ring of [`MAX_TICKS`] entries; the window is the `len` entries ending before `next`.
    ring: Box<[Entry]>,
    next: usize,
    len: usize,
    /// Reused by [`RecentWindow::figures`].
    scratch: Vec<u64>,
    dof: usize,
    abs_e: [f64; MAX_DOF],
    abs_u: [f64; MAX_DOF],
}

impl Default for RecentWindow {
    fn default() -> Self {
        Self {
            ring: vec![Entry::default(); MAX_TICKS].into_boxed_slice(),
            next: 0,
            len: 0,
            scratch: Vec::with_capacity(MAX_TICKS),
            dof: 0,
            abs_e: [0.0; MAX_DOF],
            abs_u: [0.0; MAX_DOF],
        }
    }
}

/// The window's figures, for the wire.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RecentFigures {
    /// Round trip state sent → torque received.
    pub roundtrip: WirePercentiles,
    /// Tick lateness (real time only).
    pub lateness: WirePercentiles,
    /// Controller compute time.
    pub compute: WirePercentiles,
    /// Ticks in the window.
    pub ticks: u64,
    /// Deadline misses among them.
    pub misses: u64,
}

impl RecentWindow {
    /// The oldest entry of the window.
    fn oldest(&self) -> Option<&Entry> {
        (self.len > 0).then(|| &self.ring[(self.next + MAX_TICKS - self.len) % MAX_TICKS])
    }

    /// The window's entries, oldest first.
    fn entries(&self) -> impl Iterator<Item = &Entry> + '_ {
        let start = (self.next + MAX_TICKS - self.len) % MAX_TICKS;
        (0..self.len).map(move |i| &self.ring[(start + i) % MAX_TICKS])
    }

    /// Adds one tick (`realtime`: whether lateness applies), dropping the ticks more than
    /// [`WINDOW_NS`] older than it.
    pub fn push<const N: usize>(&mut self, r: &TickRecord<N>, realtime: bool) {
        let at_ns = r.t_state_sent_ns.max(r.t_wake_ns);
        let answered = r.t_torque_received_ns != 0;
        let e = Entry {
            at_ns,
            roundtrip: if answered { ns32(r.t_torque_received_ns.saturating_sub(r.t_state_sent_ns).max(1)) } else { 0 },
            lateness: if realtime { ns32(r.t_wake_ns.saturating_sub(r.t_ideal_ns).max(1)) } else { 0 },
            compute: if answered { ns32(r.compute_ns.max(1)) } else { 0 },
            miss: r.miss != MissCode::NONE,
        };
        while self.oldest().is_some_and(|f| f.at_ns + WINDOW_NS <= at_ns) {
            self.len -= 1;
        }
        self.ring[self.next] = e;
        self.next = (self.next + 1) % MAX_TICKS;
        self.len = (self.len + 1).min(MAX_TICKS);
        // Through a `[link]` the torque that acted is `u_applied`.
        let u = if r.flags & ipc::RECORD_LINK != 0 { &r.u_applied } else { &r.u };
        self.dof = N.min(MAX_DOF);
        let joints = r.q.iter().zip(&r.qr).zip(u);
        for ((abs_e, abs_u), ((q, qr), u)) in self.abs_e.iter_mut().zip(&mut self.abs_u).zip(joints) {
            *abs_e = (q - qr).abs();
            *abs_u = u.abs();
        }
    }

    /// Joints of the last tick.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// `|q − q_r|` per joint at the last tick (the first [`Self::dof`] entries count).
    pub fn abs_e(&self) -> [f64; MAX_DOF] {
        self.abs_e
    }

    /// `|u|` per joint at the last tick.
    pub fn abs_u(&self) -> [f64; MAX_DOF] {
        self.abs_u
    }

    /// The window's percentiles and misses.
    pub fn figures(&mut self) -> RecentFigures {
        let ticks = self.len as u64;
        let misses = self.entries().filter(|e| e.miss).count() as u64;
        let mut scratch = std::mem::take(&mut self.scratch);
        let mut percentiles = |field: fn(&Entry) -> u32| {
            scratch.clear();
            scratch.extend(self.entries().map(field).filter(|v| *v > 0).map(u64::from));
            percentiles_of(&mut scratch)
        };
        let roundtrip = percentiles(|e| e.roundtrip);
        let lateness = percentiles(|e| e.lateness);
        let compute = percentiles(|e| e.compute);
        self.scratch = scratch;
        RecentFigures { roundtrip, lateness, compute, ticks, misses }
    }
}

/// p50, p90, p99, p99.9, p99.99 and max of `values` (reordered), nearest rank.
fn percentiles_of(values: &mut [u64]) -> WirePercentiles {
    let n = values.len();
    if n == 0 {
        return WirePercentiles::default();
    }
    values.sort_unstable();
    let at = |q: f64| values[((q * n as f64).ceil() as usize).clamp(1, n) - 1];
    WirePercentiles { values: [at(0.5), at(0.9), at(0.99), at(0.999), at(0.9999), values[n - 1]], count: n as u64 }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(tick: u64, at_ms: u64, roundtrip_us: u64, miss: bool) -> TickRecord<2> {
        let sent = at_ms * 1_000_000;
        TickRecord {
            tick,
            t_ideal_ns: sent,
            t_wake_ns: sent + 1_000,
            t_state_sent_ns: sent,
            t_torque_received_ns: if miss { 0 } else { sent + roundtrip_us * 1_000 },
            compute_ns: 500,
            miss: if miss { MissCode::NO_TORQUE } else { MissCode::NONE },
            q: [1.0, -2.0],
            qr: [0.5, -1.0],
            u: [-3.0, 4.0],
            ..TickRecord::default()
        }
    }

    #[test]
    fn the_window_keeps_the_last_second() {
        let mut w = RecentWindow::default();
        // 2 s at 1 kHz: the round trip is 10 µs in the first second, 20 µs in the second.
        for k in 0..2000 {
            w.push(&rec(k, 1 + k, if k < 1000 { 10 } else { 20 }, k == 1500 || k == 10), true);
        }
        let f = w.figures();
        assert_eq!(f.ticks, 1000);
        assert_eq!(f.misses, 1);
        assert_eq!(f.roundtrip.count, 999);
        assert_eq!(f.roundtrip.values, [20_000; 6]);
        assert_eq!(f.lateness.values[5], 1_000);
        assert_eq!(f.compute.values[0], 500);
        assert_eq!(w.dof(), 2);
        assert_eq!(&w.abs_e()[..2], &[0.5, 1.0]);
        assert_eq!(&w.abs_u()[..2], &[3.0, 4.0]);
    }

    #[test]
    fn above_its_capacity_the_window_keeps_the_newest_ticks() {
        let mut w = RecentWindow::default();
        // 100 kHz for 0.8 s: more ticks than the ring holds, all within the second.
        let n = MAX_TICKS as u64 + 14_464;
        for k in 0..n {
            let mut r = rec(k, 1, 10, false);
            r.t_state_sent_ns += k * 10_000;
            r.t_wake_ns = r.t_state_sent_ns;
            r.t_torque_received_ns = r.t_state_sent_ns + if k + MAX_TICKS as u64 >= n { 30_000 } else { 10_000 };
            w.push(&r, false);
        }
        let f = w.figures();
        assert_eq!(f.ticks, MAX_TICKS as u64);
        assert_eq!(f.roundtrip.values, [30_000; 6], "only the newest ticks are in the window");
        assert_eq!(f.lateness.count, 0, "no lateness in lockstep");
    }

    #[test]
    fn percentiles_use_the_nearest_rank() {
        let mut v: Vec<u64> = (1..=100).rev().collect();
        let p = percentiles_of(&mut v);
        assert_eq!(p.values, [50, 90, 99, 100, 100, 100]);
        assert_eq!(p.count, 100);
        assert_eq!(percentiles_of(&mut []), WirePercentiles::default());
    }
}
