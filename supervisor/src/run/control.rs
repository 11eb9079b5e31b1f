//! The control server: the CLI verbs (`status`, `stats`, `stop`, `switch`) over the stack's
//! request-response service, answered from the supervisor's live view of the run.

use std::collections::VecDeque;
use std::path::Path;

use tsm_core::LawId;
use tsm_wire::ipc::NEXT_TICK;
use tsm_wire::ipc::{
    self, ControlResponse, Health, LawCode, PlantCmd, RequestKind, ResponseStatus, RunState, WatchEvent,
    WatchEventKind, WATCH_EVENTS,
};

use super::ports::{PendingRequest, Ports};
use super::stats::{self, RunHistograms};

/// The live state the control server reports.
#[derive(Debug, Clone)]
pub struct Live {
    /// The stack name.
    pub name: String,
    /// Its scenario's display name.
    pub scenario: String,
    /// Starting, running, stopping.
    pub state: RunState,
    /// The law of the last torque from the law.
    pub active_law: LawId,
    /// The last tick drained.
    pub tick: Option<u64>,
    /// Ticks of the run.
    pub ticks_total: u64,
    /// Deadline misses so far.
    pub misses: u64,
    /// Tick rate, Hz.
    pub rate_hz: f64,
    /// Real time (not lockstep).
    pub realtime: bool,
    /// The plant's health.
    pub plant: Health,
    /// The controller's health.
    pub controller: Health,
}

impl Live {
    /// The response of a STATUS or STATS request now.
    pub fn response(&self, hist: &RunHistograms) -> ControlResponse {
        let mut r = ControlResponse {
            status: ResponseStatus::OK,
            state: self.state,
            active_law: LawCode::of(self.active_law),
            plant_health: self.plant,
            controller_health: self.controller,
            realtime: u32::from(self.realtime),
            tick: self.tick.unwrap_or(0),
            ticks_total: self.ticks_total,
            switch_tick: 0,
            deadline_misses: self.misses,
            rate_hz: self.rate_hz,
            roundtrip: stats::wire(&hist.roundtrip),
            lateness: stats::wire(&hist.lateness),
            compute: stats::wire(&hist.compute),
            state_oneway: stats::wire(&hist.state_oneway),
            torque_oneway: stats::wire(&hist.torque_oneway),
            ..ControlResponse::default()
        };
        ipc::put_text(&mut r.message, &format!("{} ({})", self.name, self.scenario));
        r.dof = hist.recent.dof() as u32;
        r.abs_e = hist.recent.abs_e();
        r.abs_u = hist.recent.abs_u();
        r
    }
}

/// Serves the CLI's requests; holds `switch` requests until their switch shows in the records.
#[derive(Default)]
pub struct ControlServer {
    pending: Vec<(PendingRequest, LawId)>,
    stop_sent: bool,
    /// The newest events (law switches, faults), oldest first.
    events: VecDeque<WatchEvent>,
    events_total: u64,
    last_switch: WatchEvent,
    out_dir: String,
}

impl ControlServer {
    /// A server with nothing pending.
    pub fn new() -> Self {
        Self::default()
    }

    /// The same, naming the run's output directory `out` in its answers (absolute).
    pub fn with_out_dir(mut self, out: &Path) -> Self {
        let abs = std::path::absolute(out).unwrap_or_else(|_| out.to_path_buf());
        self.out_dir = abs.display().to_string();
        self
    }

    /// Notes an event of the run for `top` (the newest [`WATCH_EVENTS`] are kept).
    pub fn event(&mut self, tick: u64, kind: WatchEventKind, law: LawCode, text: &str) {
        let mut e = WatchEvent { tick, kind, law, ..WatchEvent::default() };
        ipc::put_text(&mut e.text, text);
        if self.events.len() == WATCH_EVENTS {
            self.events.pop_front();
        }
        if kind == WatchEventKind::LAW_SWITCH {
            self.last_switch = e;
        }
        self.events.push_back(e);
        self.events_total += 1;
    }

    /// `live`'s answer with this server's events and output directory.
    fn response(&self, live: &Live, hist: &RunHistograms) -> ControlResponse {
        let mut r = live.response(hist);
        r.events_total = self.events_total;
        r.last_switch = self.last_switch;
        for (slot, e) in r.events.iter_mut().zip(&self.events) {
            *slot = *e;
        }
        ipc::put_text(&mut r.out_dir, &self.out_dir);
        r
    }

    /// Whether the plant was told to stop (by `stop` or by [`ControlServer::stop`]).
    pub fn stop_sent(&self) -> bool {
        self.stop_sent
    }

    /// Tells the plant to stop, once.
    pub fn stop<const N: usize>(&mut self, ports: &Ports<N>) {
        if !self.stop_sent {
            ports.plant(PlantCmd::STOP);
            self.stop_sent = true;
        }
    }

    /// Answers every request waiting.
    pub fn serve<const N: usize>(&mut self, ports: &Ports<N>, live: &Live, hist: &mut RunHistograms) {
        loop {
            let req = match ports.server.receive() {
                Ok(Some(req)) => req,
                Ok(None) => break,
                Err(_) => {
                    ports.receive_failed();
                    break;
                }
            };
            let kind = req.kind;
            let law = req.law.law();
            let mut resp = self.response(live, hist);
            match kind {
                RequestKind::STATUS | RequestKind::STATS => ports.count(req.send_copy(resp)),
                RequestKind::WATCH => {
                    let f = hist.recent.figures();
                    resp.recent_roundtrip = f.roundtrip;
                    resp.recent_lateness = f.lateness;
                    resp.recent_compute = f.compute;
                    resp.recent_ticks = f.ticks;
                    resp.recent_misses = f.misses;
                    ports.count(req.send_copy(resp));
                }
                RequestKind::STOP => {
                    self.stop(ports);
                    ports.count(req.send_copy(resp));
                }
                RequestKind::SWITCH => match law {
                    Some(l) if live.state != RunState::RUNNING => {
                        resp.status = ResponseStatus::NOT_RUNNING;
                        ipc::put_text(&mut resp.message, &format!("the stack is not running; cannot switch to {l}"));
                        ports.count(req.send_copy(resp));
                    }
                    Some(l) if l == live.active_law && self.pending.is_empty() => {
                        resp.status = ResponseStatus::ALREADY_ACTIVE;
                        resp.switch_tick = live.tick.unwrap_or(0);
                        ipc::put_text(&mut resp.message, &format!("{l} is already active"));
                        ports.count(req.send_copy(resp));
                    }
                    Some(l) => {
                        ports.switch_law(l, NEXT_TICK);
                        self.pending.push((req, l));
                    }
                    None => {
                        resp.status = ResponseStatus::BAD_LAW;
                        ipc::put_text(&mut resp.message, "unknown law");
                        ports.count(req.send_copy(resp));
                    }
                },
                _ => {
                    resp.status = ResponseStatus::UNKNOWN_REQUEST;
                    ipc::put_text(&mut resp.message, "unknown request");
                    ports.count(req.send_copy(resp));
                }
            }
        }
    }

    /// The records show a switch to `law` at `tick`: answers the `switch` requests it satisfies.
    pub fn switched<const N: usize>(
        &mut self,
        ports: &Ports<N>,
        law: LawId,
        tick: u64,
        live: &Live,
        hist: &RunHistograms,
    ) {
        self.event(tick, WatchEventKind::LAW_SWITCH, LawCode::of(law), &format!("switched to {law}"));
        let mut i = 0;
        while i < self.pending.len() {
            if self.pending[i].1 == law {
                let (req, _) = self.pending.swap_remove(i);
                let mut resp = self.response(live, hist);
                resp.status = ResponseStatus::OK;
                resp.switch_tick = tick;
                ports.count(req.send_copy(resp));
            } else {
                i += 1;
            }
        }
    }

    /// The run ended: the `switch` requests still held get RUN_ENDED.
    pub fn finish<const N: usize>(&mut self, ports: &Ports<N>, live: &Live, hist: &RunHistograms) {
        let pending = std::mem::take(&mut self.pending);
        for (req, _) in pending {
            let mut resp = self.response(live, hist);
            resp.status = ResponseStatus::RUN_ENDED;
            ipc::put_text(&mut resp.message, "the run ended before the switch took effect");
            ports.count(req.send_copy(resp));
        }
    }
}
