//! `summary.json`: the figures of merit of one run.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::nan::lossy;
use super::{io_err, OutputError};
use crate::simulate::Trace;
use tsm_core::LawId;
use tsm_model::outcome::{Fault, Outcome};

pub use tsm_runtime::stats::{new_histogram, Percentiles};

/// A `[[payload]]` picked up or released, and the tracking error in the second after it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PayloadReport {
    /// The payload's index in `[[payload]]`.
    pub payload: usize,
    /// `attach` or `release`.
    pub event: String,
    /// The first tick it is held (attach) or no longer held (release).
    pub tick: u64,
    /// Its time, s.
    pub t: f64,
    /// max |e| per joint over the ticks `[tick, tick + 1 s)`, rad.
    #[serde(deserialize_with = "lossy")]
    pub max_abs_error_next_1s: Vec<f64>,
}

/// A law switch and its transient.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SwitchReport {
    /// First tick of the new law.
    pub tick: u64,
    /// Its time, s.
    pub t: f64,
    /// Law before.
    pub from: LawId,
    /// Law after.
    pub to: LawId,
    /// |u(k) − u(k−1)| at the switch tick, N·m.
    #[serde(deserialize_with = "lossy")]
    pub torque_jump: Vec<f64>,
    /// max |eᵢ| over the second after the switch, rad.
    #[serde(deserialize_with = "lossy")]
    pub max_abs_error_next_1s: Vec<f64>,
    /// max |eᵢ| over the second before the switch, rad (for comparison).
    #[serde(deserialize_with = "lossy")]
    pub max_abs_error_prev_1s: Vec<f64>,
}

/// A child's real-time set-up, from its typed ready message.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChildRt {
    /// Process id.
    pub pid: u32,
    /// Pinned core, if any.
    pub pinned_core: Option<u32>,
    /// SCHED_FIFO priority, if any.
    pub fifo_priority: Option<i32>,
    /// Whether mlockall took effect.
    pub mlocked: bool,
    /// The plant's torque deadline after the tick start, ns.
    pub deadline_ns: Option<u64>,
    /// Its scheduling policy (`other`, `fifo`, `idle`, ...), read back by the supervisor with
    /// sched_getscheduler once it said ready.
    pub policy: Option<String>,
    /// Its nice value, read back with getpriority.
    pub nice: Option<i32>,
}

impl ChildRt {
    /// The set-up a lifecycle message reports.
    pub fn of(l: &tsm_wire::ipc::Lifecycle) -> Self {
        Self {
            pid: l.pid,
            pinned_core: u32::try_from(l.pinned_core).ok(),
            fifo_priority: (l.fifo_priority > 0).then_some(l.fifo_priority),
            mlocked: l.mlocked != 0,
            deadline_ns: (l.deadline_ns > 0).then_some(l.deadline_ns),
            policy: None,
            nice: None,
        }
    }

    /// The same with the process's policy and nice value read back (`None` where it is gone).
    pub fn with_sched_read_back(mut self) -> Self {
        if let Some((policy, nice)) = i32::try_from(self.pid).ok().and_then(crate::run::sched::read_back) {
            self.policy = Some(crate::run::sched::policy_name(policy).into());
            self.nice = Some(nice);
        }
        self
    }
}

/// A figure a summary written before it existed lacks.
fn nan() -> f64 {
    f64::NAN
}

/// What only `supervisor run` measures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct RunStats {
    /// `lockstep` or `realtime`.
    pub run_mode: String,
    /// Stack name.
    pub name: String,
    /// Tick rate, Hz.
    #[serde(deserialize_with = "lossy")]
    pub rate_hz: f64,
    /// Deadline used by the plant, ns after the tick start (real-time).
    pub deadline_ns: Option<u64>,
    /// Round trip state published → torque received by the plant.
    pub latency_ns: Percentiles,
    /// Tick lateness against the ideal schedule (real-time only; empty in lockstep).
    pub tick_jitter_ns: Percentiles,
    /// Controller compute time (law step).
    pub compute_ns: Percentiles,
    /// State one-way latency (plant send → controller receive).
    pub state_oneway_ns: Percentiles,
    /// Torque one-way latency (controller send → plant receive).
    pub torque_oneway_ns: Percentiles,
    /// `--foxglove`: what the live server was offered, dropped and served (absent without).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub foxglove: Option<crate::run::foxglove::FoxgloveStats>,
    /// Misses by kind.
    pub misses_no_torque: u64,
    /// Misses by kind.
    pub misses_non_finite: u64,
    /// Ticks on which a fallback torque was applied.
    pub fallback_ticks: u64,
    /// Torques discarded because they answered another tick.
    pub stale_torques: u64,
    /// Torques discarded as repeats.
    pub duplicate_torques: u64,
    /// Ticks the supervisor never received a record of (counted, never silently dropped).
    pub records_lost: u64,
    /// Rows whose diagnostics never reached the supervisor although the controller publishes
    /// them and its torque acted: their law columns carry the last known values.
    #[serde(default)]
    pub diagnostics_missing: u64,
    /// What the children reported of their set-up (pinning, FIFO, mlock, deadline).
    pub rt: std::collections::BTreeMap<String, ChildRt>,
    /// Heap allocations in the steady-state loops (tick 1 on), as the children counted them.
    pub steady_state_allocations: std::collections::BTreeMap<String, u64>,
    /// Samples the children sent over the same span: iceoryx2 0.10 allocates once per send,
    /// so `steady_state_allocations − iceoryx2_sends` is what tsm-rt's own code allocated.
    pub iceoryx2_sends: std::collections::BTreeMap<String, u64>,
    /// Sends iceoryx2 refused, per process (`plant`, `controller`, `supervisor`); a child
    /// missing here did not report (a foreign controller, or one that died).
    pub send_failures: std::collections::BTreeMap<String, u64>,
    /// Receives iceoryx2 refused, per process.
    pub receive_failures: std::collections::BTreeMap<String, u64>,
    /// Why the run ended: `completed`, `stop command`, `signal` or `fault` (the text of
    /// [`Summary::outcome`]'s `end`); a summary rebuilt by `supervisor summarize` says so.
    pub ended_by: String,
    /// CPU time of the supervisor process itself (user + system, its children excluded, from
    /// getrusage(RUSAGE_SELF), to the µs), s.
    #[serde(deserialize_with = "lossy")]
    pub supervisor_cpu_s: f64,
    /// The part of [`Self::supervisor_cpu_s`] spent while the loop ran: from START to the
    /// plant's last record taken (the start-up before it and the outputs after it overlap no
    /// tick), s.
    #[serde(default = "nan", deserialize_with = "lossy")]
    pub supervisor_cpu_running_s: f64,
    /// [`Self::supervisor_cpu_running_s`] per second of plant time: the share of one core the
    /// supervisor took from the loop.
    #[serde(deserialize_with = "lossy")]
    pub supervisor_cpu_per_s: f64,
    /// How often the supervisor woke to drain records, ms (it sleeps between).
    #[serde(deserialize_with = "lossy")]
    pub drain_interval_ms: f64,
    /// The supervisor's own scheduling (`realtime.supervisor_priority`), read back.
    pub supervisor_sched: Option<crate::run::sched::SupervisorSched>,
    /// trace.csv's rows, spooled in binary during a real-time loop and written as text after
    /// it (None in lockstep: written as they came).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trace_spooled: Option<TraceSpooled>,
    /// The watch loop's slices where it can preempt a child, and its stretches of work.
    pub supervisor_slicing: Option<SlicingReport>,
    /// `realtime.overrun`: `skip` or `catch-up`.
    pub overrun: String,
    /// The plant's stalls (it woke more than a period late): the ticks skipped under
    /// `overrun = "skip"` or caught up under `catch-up`; the first
    /// [`STALLS_KEPT`](crate::run::stalls::STALLS_KEPT), one event per stall.
    pub stalls: Vec<crate::run::stalls::StallEvent>,
    /// All stall events.
    pub stall_count: u64,
    /// All ticks skipped (each also a deadline miss).
    pub ticks_skipped: u64,
    /// All ticks run more than a period behind their due time while catching up after a stall
    /// (`catch-up`).
    pub ticks_caught_up: u64,
}

/// Final adaptive estimates of both laws.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FinalEstimates {
    /// `k̂1..k̂7`.
    #[serde(deserialize_with = "lossy")]
    pub k_hat: [f64; 7],
    /// `b̂0..b̂2`.
    #[serde(deserialize_with = "lossy")]
    pub b_hat: [f64; 3],
}

/// The contents of `summary.json`. It reads back with serde as well (a number that was not
/// finite, written as `null`, reads as NaN).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Scenario name.
    pub scenario: String,
    /// `simulate` or `run`.
    pub mode: String,
    /// Tick length, s.
    pub dt: f64,
    /// Rows in trace.csv.
    pub ticks: u64,
    /// Law switches that took effect, with their transients.
    pub law_switches: Vec<SwitchReport>,
    /// Joints of the arm (the length of every per-joint array).
    pub dof: usize,
    /// max |eᵢ| over t ≥ 2 s, rad, per joint (null when the run is shorter).
    #[serde(deserialize_with = "lossy")]
    pub max_abs_error_after_2s: Option<Vec<f64>>,
    /// max |uᵢ| over the run, N·m, per joint.
    #[serde(deserialize_with = "lossy")]
    pub max_abs_torque: Vec<f64>,
    /// 99th percentile of |uᵢ| over t ≥ 2 s, N·m (robust against the single-tick spikes of
    /// the terminal-sliding singularity).
    #[serde(deserialize_with = "lossy")]
    pub p99_abs_torque_after_2s: Option<Vec<f64>>,
    /// First time after which |eᵢ| < 0.01 rad for the rest of the run, s, per joint.
    pub settling_time_s: Vec<Option<f64>>,
    /// Ticks whose torque the limit clipped.
    pub saturation_ticks: u64,
    /// Deadline misses (always 0 in lockstep).
    pub deadline_misses: u64,
    /// Adaptive estimates after the last tick.
    pub final_estimates: FinalEstimates,
    /// Null, or why the run stopped early: the text of `outcome.fault`.
    pub safety_stop: Option<String>,
    /// How the run ended, typed: what ended it and the fault that stopped it early.
    pub outcome: Outcome,
    /// Every fault of the run: tick, kind, detail, reaction, detection time.
    pub faults: Vec<crate::run::faults::FaultReport>,
    /// `supervisor run` only.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub run: Option<RunStats>,
    /// `supervisor replay` only: the replayed torques against the recorded ones.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replay: Option<ReplayStats>,
    /// Scenarios with a `[link]` only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub link: Option<LinkSummary>,
    /// Scenarios with `[[payload]]` only: each pick-up and release, in tick order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub payload_events: Vec<PayloadReport>,
}

/// What the emulated `[link]` did over the run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LinkSummary {
    /// Torques lost.
    pub lost: u64,
    /// Torques discarded because a newer one arrived no later.
    pub discarded: u64,
    /// Ticks before the first arrival (the link's zero fallback acted).
    pub ticks_without_torque: u64,
    /// Largest age of a torque applied, ticks.
    pub max_age: Option<u32>,
}

impl LinkSummary {
    /// Adds one row's link figures.
    pub fn add<const N: usize>(&mut self, l: &crate::simulate::LinkColumns<N>) {
        self.lost += u64::from(l.lost);
        self.discarded += u64::from(l.discarded);
        self.ticks_without_torque += u64::from(l.age.is_none());
        self.max_age = self.max_age.max(l.age);
    }
}

/// Error band used for `settling_time_s`, rad.
pub const SETTLING_BAND: f64 = 0.01;

/// The p-quantile (nearest rank) of `v`, which it sorts.
pub fn quantile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let rank = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len());
    v[rank - 1]
}

impl Summary {
    /// The summary of a trace (the same figures as [`SummaryBuilder`] fed row by row).
    pub fn of<const N: usize>(trace: &Trace<N>, scenario: &str, mode: &str) -> Self {
        let mut b = SummaryBuilder::<N>::new(trace.dt);
        let mut switches = trace.switches.iter().peekable();
        for r in &trace.rows {
            while let Some(sw) = switches.next_if(|sw| sw.tick <= r.tick) {
                b.switch(*sw);
            }
            b.row(r);
        }
        for sw in switches {
            b.switch(*sw);
        }
        b.finish(scenario, mode, Outcome::of(None, trace.safety_stop.as_ref().map(|s| s.fault.clone())))
    }

    /// Writes `summary.json` (pretty-printed).
    pub fn write(&self, path: &Path) -> Result<(), OutputError> {
        let text = serde_json::to_string_pretty(self)
            .map_err(|source| OutputError::Json { path: path.to_path_buf(), source })?;
        std::fs::write(path, text + "\n").map_err(io_err(path))
    }
}

/// Torques are binned at 1 µN·m for `p99_abs_torque_after_2s` (3 significant digits).
const TORQUE_UNIT: f64 = 1e-6;

/// A switch whose second after is still being watched.
#[derive(Debug, Clone)]
struct OpenSwitch {
    report: SwitchReport,
    until: u64,
}

/// [`Summary`] computed online, row by row, in memory that does not grow with the run: running
/// maxima, settling tracked as "inside the band since", an hdrhistogram per joint for the
/// torque percentile (3 significant digits), and a ring of the last second's errors for the
/// switch transients. `supervisor run` feeds it as it drains; `simulate` and
/// [`Summary::of`] use it too, so both report the same figures.
pub struct SummaryBuilder<const N: usize> {
    dt: f64,
    second: usize,
    ticks: u64,
    max_err: Option<[f64; N]>,
    max_u: [f64; N],
    late_u: Vec<hdrhistogram::Histogram<u64>>,
    settled_since: [Option<f64>; N],
    saturation_ticks: u64,
    deadline_misses: u64,
    last: Option<(u64, [f64; N], controller_proc::Estimates)>,
    /// |e| of the last `second` rows, oldest first once full.
    ring: std::collections::VecDeque<[f64; N]>,
    open: Vec<OpenSwitch>,
    pending: Vec<crate::simulate::LawSwitch>,
    done: Vec<SwitchReport>,
    link: Option<LinkSummary>,
    payloads: Vec<PayloadReport>,
}

impl<const N: usize> SummaryBuilder<N> {
    /// A builder for a run of tick length `dt`.
    pub fn new(dt: f64) -> Self {
        let second = ((1.0 / dt).round() as usize).max(1);
        Self {
            dt,
            second,
            ticks: 0,
            max_err: None,
            max_u: [0.0; N],
            late_u: (0..N)
                .map(|_| hdrhistogram::Histogram::new_with_bounds(1, 1_000_000_000_000_000, 3).expect("valid bounds"))
                .collect(),
            settled_since: [None; N],
            saturation_ticks: 0,
            deadline_misses: 0,
            last: None,
            ring: std::collections::VecDeque::with_capacity(second + 1),
            open: Vec::new(),
            pending: Vec::new(),
            done: Vec::new(),
            link: None,
            payloads: Vec::new(),
        }
    }

    /// The payload events of the run, as (payload index, attach, tick): the error after each
    /// is tracked for a second.
    pub fn payload_events(&mut self, events: &[(usize, bool, u64)]) {
        self.payloads = events
            .iter()
            .map(|&(payload, attach, tick)| PayloadReport {
                payload,
                event: if attach { "attach" } else { "release" }.into(),
                tick,
                t: tick as f64 * self.dt,
                max_abs_error_next_1s: vec![0.0; N],
            })
            .collect();
    }

    /// Notes a law switch; its row follows (or has just been given).
    pub fn switch(&mut self, sw: crate::simulate::LawSwitch) {
        self.pending.push(sw);
    }

    /// Adds one row.
    pub fn row(&mut self, r: &crate::simulate::TraceRow<N>) {
        let after = r.t >= 2.0 - 1e-9;
        for sw in std::mem::take(&mut self.pending) {
            let jump = match self.last {
                Some((tick, u, _)) if tick + 1 == sw.tick => (0..N).map(|j| (r.u[j] - u[j]).abs()).collect(),
                _ => vec![0.0; N],
            };
            let mut prev = vec![0.0_f64; N];
            for e in &self.ring {
                for j in 0..N {
                    prev[j] = prev[j].max(e[j]);
                }
            }
            self.open.push(OpenSwitch {
                report: SwitchReport {
                    tick: sw.tick,
                    t: sw.tick as f64 * self.dt,
                    from: sw.from,
                    to: sw.to,
                    torque_jump: jump,
                    max_abs_error_next_1s: vec![0.0; N],
                    max_abs_error_prev_1s: prev,
                },
                until: sw.tick + self.second as u64,
            });
        }
        let mut abs_e = [0.0; N];
        for j in 0..N {
            abs_e[j] = r.e[j].abs();
            self.max_u[j] = self.max_u[j].max(r.u[j].abs());
            if after {
                let m = self.max_err.get_or_insert([0.0; N]);
                m[j] = m[j].max(abs_e[j]);
                let v = (r.u[j].abs() / TORQUE_UNIT).round();
                if v.is_finite() {
                    self.late_u[j].saturating_record((v as u64).max(1));
                }
            }
            if abs_e[j] < SETTLING_BAND {
                self.settled_since[j].get_or_insert(r.t);
            } else {
                self.settled_since[j] = None;
            }
        }
        for p in &mut self.payloads {
            if r.tick >= p.tick && r.tick < p.tick + self.second as u64 {
                for (m, e) in p.max_abs_error_next_1s.iter_mut().zip(abs_e) {
                    *m = m.max(e);
                }
            }
        }
        for o in &mut self.open {
            if r.tick < o.until {
                for (m, e) in o.report.max_abs_error_next_1s.iter_mut().zip(abs_e) {
                    *m = m.max(e);
                }
            }
        }
        let mut i = 0;
        while i < self.open.len() {
            if r.tick + 1 >= self.open[i].until {
                let o = self.open.remove(i);
                self.done.push(o.report);
            } else {
                i += 1;
            }
        }
        if self.ring.len() == self.second {
            self.ring.pop_front();
        }
        self.ring.push_back(abs_e);
        self.saturation_ticks += u64::from(r.saturated);
        if r.run.is_some_and(|x| x.miss != tsm_wire::ipc::MissCode::NONE) {
            self.deadline_misses += 1;
        }
        if let Some(l) = &r.link {
            self.link
                .get_or_insert(LinkSummary { lost: 0, discarded: 0, ticks_without_torque: 0, max_age: None })
                .add(l);
        }
        self.ticks += 1;
        self.last = Some((r.tick, r.u.into(), r.estimates));
    }

    /// Tick length, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Rows so far.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// The summary of the rows so far, of a run that ended as `outcome` says.
    pub fn finish(&self, scenario: &str, mode: &str, outcome: Outcome) -> Summary {
        let mut switches = self.done.clone();
        switches.extend(self.open.iter().map(|o| o.report.clone()));
        // Switches after the last row (none in practice) still count.
        switches.extend(self.pending.iter().map(|sw| SwitchReport {
            tick: sw.tick,
            t: sw.tick as f64 * self.dt,
            from: sw.from,
            to: sw.to,
            torque_jump: vec![0.0; N],
            max_abs_error_next_1s: vec![0.0; N],
            max_abs_error_prev_1s: vec![0.0; N],
        }));
        switches.sort_by_key(|s| s.tick);
        let p99 = self
            .max_err
            .is_some()
            .then(|| self.late_u.iter().map(|h| h.value_at_quantile(0.99) as f64 * TORQUE_UNIT).collect());
        let est = self.last.map(|l| l.2).unwrap_or_default();
        Summary {
            scenario: scenario.to_string(),
            mode: mode.to_string(),
            dt: self.dt,
            ticks: self.ticks,
            dof: N,
            law_switches: switches,
            max_abs_error_after_2s: self.max_err.map(|m| m.to_vec()),
            max_abs_torque: self.max_u.to_vec(),
            p99_abs_torque_after_2s: p99,
            settling_time_s: self.settled_since.to_vec(),
            saturation_ticks: self.saturation_ticks,
            deadline_misses: self.deadline_misses,
            final_estimates: FinalEstimates { k_hat: est.k_hat, b_hat: est.b_hat },
            safety_stop: outcome.fault.as_ref().map(Fault::to_string),
            outcome,
            faults: Vec::new(),
            run: None,
            replay: None,
            link: self.link,
            payload_events: self.payloads.clone(),
        }
    }
}

/// A one-line digest of a summary for the terminal.
pub fn one_line(s: &Summary) -> String {
    let list = |v: &[f64], prec: usize, exp: bool| {
        let items: Vec<String> =
            v.iter().map(|x| if exp { format!("{x:.prec$e}") } else { format!("{x:.prec$}") }).collect();
        format!("({})", items.join(", "))
    };
    let err = s.max_abs_error_after_2s.as_deref().map_or("n/a".to_string(), |e| format!("{} rad", list(e, 3, true)));
    format!(
        "{}: {} ticks, max|e| after 2 s {}, max|u| {} N·m, {} law switch(es)",
        s.scenario,
        s.ticks,
        err,
        list(&s.max_abs_torque, 2, false),
        s.law_switches.len()
    )
}

/// What summary.json says of the slicing (`run.supervisor_slicing`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct SlicingReport {
    /// Slicing was on (real time, a supervisor that can preempt a child).
    pub on: bool,
    /// When a window opens and closes after its tick is due, µs (0 when off).
    pub window_us: [f64; 2],
    /// The watch loop's timer slack, read back after setting it to 1 ns (None when off or
    /// refused).
    pub timer_slack_ns: Option<u64>,
    /// Sleeps to a window's start: after a window closed with records waiting, or a wake-up
    /// outside the windows.
    pub naps: u64,
    /// Stretches of work that went on past their window's close, by more than a tenth of a
    /// period (a VM stall, or a record that took that long).
    pub overruns: u64,
    /// Times the loop drained in one go because the last record taken was made more than half
    /// the record buffer's ticks ago (records waiting, or a plant that stopped making them).
    pub unsliced_drains: u64,
    /// How long the loop worked between two sleeps (waits and naps), ns: every stretch of the
    /// run, in windows or not. Its tail includes time the VM took from it.
    pub work_ns: Percentiles,
}

/// What writing trace.csv's spooled rows after the loop took (summary.json's `trace_spooled`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct TraceSpooled {
    /// Rows spooled during the loop.
    pub rows: u64,
    /// Rows written to trace.csv after it (as many, unless an error is reported).
    pub rows_written: u64,
    /// Wall-clock seconds the writing took, after the loop (not in `supervisor_cpu_per_s`,
    /// which counts the loop's CPU; in `supervisor_cpu_s`, the whole process's).
    pub written_after_s: f64,
    /// The supervisor's CPU seconds in it.
    #[serde(deserialize_with = "lossy")]
    pub cpu_after_s: f64,
}

/// The comparison of replayed and recorded torques (summary.json's `replay`).
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct ReplayStats {
    /// The recording replayed.
    pub recording: String,
    /// Always true: the recorded states do not react to the replayed torques.
    pub open_loop: bool,
    /// Ticks replayed.
    pub ticks: u64,
    /// Ticks compared (those whose recorded torque came from the law).
    pub compared_ticks: u64,
    /// Ticks on which the recorded run applied a fallback (not compared).
    pub fallback_ticks: u64,
    /// max |u_replayed − u_recorded| per joint, N·m.
    #[serde(deserialize_with = "super::nan::lossy")]
    pub max_abs_diff: Vec<f64>,
    /// RMS of the difference per joint, N·m.
    #[serde(deserialize_with = "super::nan::lossy")]
    pub rms_diff: Vec<f64>,
    /// The first tick whose torque differs in any bit (null: none).
    pub first_differing_tick: Option<u64>,
    /// Its time, s.
    pub first_differing_t: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::faults::FaultReport;
    use tsm_model::outcome::{EpisodeKind, RunEnd};

    /// A run's summary.json reads back into the struct that wrote it, its run figures (with
    /// the numbers that were not finite) and its typed outcome included.
    #[test]
    fn a_run_summary_reads_back() {
        let mut b = SummaryBuilder::<2>::new(0.01);
        for k in 0..300 {
            let rec = tsm_wire::ipc::TickRecord::<2> { tick: k, q: [0.1, f64::NAN], ..Default::default() };
            b.row(&crate::simulate::TraceRow::of_record(&rec, 0.01, LawId::Ch3, true, false));
        }
        let fault = Fault::ConsecutiveMisses { max: 5, from_tick: 120 };
        let mut s = b.finish("fig", "run", Outcome::of(Some(RunEnd::StopCommand), Some(fault.clone())));
        s.run = Some(RunStats {
            run_mode: "lockstep".into(),
            ended_by: RunEnd::StopCommand.to_string(),
            supervisor_cpu_s: f64::NAN,
            supervisor_cpu_per_s: f64::INFINITY,
            ..RunStats::default()
        });
        s.faults.push(FaultReport {
            tick: 120,
            t: 1.2,
            kind: EpisodeKind::ConsecutiveMisses,
            detail: "5 consecutive deadline misses (limit 5)".into(),
            reaction: "safety stop: arm brought to rest, run ended".into(),
            detection_ms: Some(50.0),
            ticks: 5,
            end_tick: 124,
        });
        let text = serde_json::to_string_pretty(&s).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["safety_stop"], "5 consecutive deadline misses from tick 120");
        assert_eq!(v["ended_by"], "stop command");
        assert_eq!(v["outcome"]["end"], "stop-command");
        assert_eq!(v["outcome"]["fault"]["kind"], "consecutive-misses");
        assert_eq!(v["faults"][0]["kind"], "consecutive-misses");
        let back: Summary = serde_json::from_str(&text).unwrap();
        let run = back.run.as_ref().expect("the run's figures read back");
        assert!(run.supervisor_cpu_s.is_nan() && run.supervisor_cpu_per_s.is_nan());
        assert_eq!((back.outcome.fault.as_ref(), back.faults[0].kind), (Some(&fault), EpisodeKind::ConsecutiveMisses));
        assert_eq!(serde_json::to_string_pretty(&back).unwrap(), text);
    }
}
