//! Outputs written as the rows come: trace.csv (and the MCAP recording, when asked) are
//! appended row by row and flushed at least every [`FLUSH_EVERY`], the summary is computed
//! online ([`SummaryBuilder`]) and the figures from a bounded min/max decimation
//! ([`FigureData`]). Nothing here grows with the run's length, so a run of any length runs in
//! constant memory, and a supervisor killed mid-run leaves trace.csv complete up to the last
//! flush (rows are written whole, so the file never ends in a torn row; see
//! [`crate::summarize`] for the reader's side). In real time the rows are spooled in binary
//! during the loop and written as text after it ([`super::spool`]; a killed supervisor leaves
//! the spool, which `summarize` writes out).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use tsm_model::outcome::Outcome;

use super::figures::FigureData;
use super::robust::RobustColumns;
use super::spool::{SpoolError, SpoolWriter};
use super::summary::{Summary, SummaryBuilder, TraceSpooled};
use super::{io_err, trace, OutputError};
use crate::record::writer::{McapRecorder, RecordWriteError, Stamps};
use crate::record::{EventKind, EventMsg};
use crate::run::foxglove::LiveFeed;
use crate::simulate::{LawSwitch, TraceRow};

/// Longest time between two flushes of trace.csv and the recording.
pub const FLUSH_EVERY: Duration = Duration::from_millis(500);

/// trace.csv's write buffer: each write(2) hands the kernel this much.
pub const WRITE_CHUNK: usize = 1 << 16;

/// Why the streamed outputs failed.
#[derive(Debug, thiserror::Error)]
pub enum StreamError {
    /// trace.csv, a figure or summary.json.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// The MCAP recording.
    #[error(transparent)]
    Record(#[from] RecordWriteError),
    /// trace.csv's spool.
    #[error(transparent)]
    Spool(#[from] SpoolError),
}

/// The outputs of one run, fed row by row.
pub struct TraceSink<const N: usize> {
    csv: BufWriter<File>,
    csv_path: PathBuf,
    line: trace::RowBuf,
    summary: SummaryBuilder<N>,
    figures: Option<FigureData<N>>,
    mcap: Option<McapRecorder<N>>,
    last_flush: Instant,
    last: Option<TraceRow<N>>,
    last_answered: Option<TraceRow<N>>,
    /// Whether `last` is itself answered (then `last_answered` is stale and `last` stands for it).
    last_is_answered: bool,
    switches: Vec<LawSwitch>,
    error: Option<StreamError>,
    robust: RobustColumns<N>,
    live: Option<LiveFeed<N>>,
    /// Where the rows go instead of trace.csv until the loop ends ([`Self::spool_rows`]).
    spool: Option<SpoolWriter>,
}

impl<const N: usize> TraceSink<N> {
    /// Creates `out/trace.csv` and writes its header (`run_columns`: the columns of `run`;
    /// `link`: those of a `[link]`; `robust`: those of `[[disturbance]]` and `[sensor]`, and
    /// what fills them in rows that lack them). `figures`: keep the points for figures/.
    /// `mcap`: a recording to write beside it.
    pub fn create(
        out: &Path,
        dt: f64,
        run_columns: bool,
        link: bool,
        robust: RobustColumns<N>,
        figures: bool,
        mcap: Option<McapRecorder<N>>,
    ) -> Result<Self, StreamError> {
        let csv_path = out.join("trace.csv");
        let file = File::create(&csv_path).map_err(io_err(&csv_path))?;
        let mut csv = BufWriter::with_capacity(WRITE_CHUNK, file);
        let link = if link { trace::link_header(N) } else { String::new() };
        let extra = robust.header();
        let mut summary = SummaryBuilder::new(dt);
        summary.payload_events(robust.payload_events());
        writeln!(csv, "{}{}{link}{extra}", trace::header(N), if run_columns { trace::RUN_HEADER } else { "" })
            .and_then(|()| csv.flush())
            .map_err(io_err(&csv_path))?;
        Ok(Self {
            csv,
            csv_path,
            line: trace::RowBuf::for_joints(N),
            summary,
            figures: figures.then(|| FigureData::new(dt)),
            mcap,
            last_flush: Instant::now(),
            last: None,
            last_answered: None,
            last_is_answered: false,
            switches: Vec::new(),
            error: None,
            robust,
            live: None,
            spool: None,
        })
    }

    /// Offers every row and event to `feed` too (`supervisor run --foxglove`).
    pub fn set_live(&mut self, feed: LiveFeed<N>) {
        self.live = Some(feed);
    }

    /// The live feed, taken away (the server ends once it has the rows left).
    pub fn take_live(&mut self) -> Option<LiveFeed<N>> {
        self.live.take()
    }

    fn keep(&mut self, r: Result<(), StreamError>) {
        if let Err(e) = r {
            if self.error.is_none() {
                tracing::error!("{e}");
                self.error = Some(e);
            }
        }
    }

    /// From now on (before the first row) the rows go to `trace.spool` beside trace.csv, in
    /// binary through a buffer of `bytes` (a write(2) goes out when a row does not fit, or on
    /// [`Self::write_csv`]), and become trace.csv's rows at [`Self::write_spooled`].
    pub fn spool_rows(&mut self, bytes: usize) -> Result<(), StreamError> {
        debug_assert_eq!(self.ticks(), 0, "spooling starts before the first row");
        let dir = self.csv_path.parent().unwrap_or(Path::new("."));
        self.spool = Some(SpoolWriter::create(dir, N, bytes)?);
        Ok(())
    }

    /// Writes the spooled rows (if [`Self::spool_rows`] was called) to trace.csv, then removes
    /// the spool: what it took. On an error the spool stays (for `supervisor summarize`) and
    /// the error comes back from [`Self::finish`].
    pub fn write_spooled(&mut self) -> Option<TraceSpooled> {
        let mut spool = self.spool.take()?;
        let started = Instant::now();
        let cpu = crate::run::stats::own_cpu_seconds();
        let res = spool.write_out_buffer().map_err(StreamError::from);
        self.keep(res);
        let (path, spooled) = (spool.path().to_path_buf(), spool.rows());
        drop(spool);
        let res = super::spool::write_out::<N>(&path, &mut self.csv).map_err(StreamError::from).and_then(|w| {
            self.csv.flush().map_err(io_err(&self.csv_path))?;
            Ok(w)
        });
        let written = match res {
            Ok(w) => {
                let _ = std::fs::remove_file(&path);
                w.rows
            }
            Err(e) => {
                self.keep(Err(e));
                0
            }
        };
        Some(TraceSpooled {
            rows: spooled,
            rows_written: written,
            written_after_s: started.elapsed().as_secs_f64(),
            cpu_after_s: match (cpu, crate::run::stats::own_cpu_seconds()) {
                (Some(a), Some(b)) => b - a,
                _ => f64::NAN,
            },
        })
    }

    /// Writes the run's facts into the recording, if there is one (once, at the start).
    pub fn record_facts(&mut self, facts: &crate::record::writer::RunFacts) {
        if let Some(m) = &mut self.mcap {
            let r = m.facts(facts).map_err(StreamError::from);
            self.keep(r);
        }
    }

    /// Notes a law switch that takes effect at the row that follows.
    pub fn switch(&mut self, sw: LawSwitch) {
        self.summary.switch(sw);
        self.switches.push(sw);
        let ev = EventMsg {
            from: Some(sw.from.to_string()),
            to: Some(sw.to.to_string()),
            ..EventMsg::new(sw.tick, EventKind::LawSwitch, format!("{} -> {}", sw.from, sw.to))
        };
        self.event(ev);
    }

    /// Writes an event to the recording (nothing without one); `t` is filled in from the tick.
    pub fn event(&mut self, mut ev: EventMsg) {
        ev.t = ev.tick as f64 * self.summary_dt();
        if let Some(l) = &mut self.live {
            l.event(&ev);
        }
        if let Some(m) = &mut self.mcap {
            let r = m.event(&ev).map_err(StreamError::from);
            self.keep(r);
        }
    }

    fn summary_dt(&self) -> f64 {
        self.summary.dt()
    }

    /// Appends one row (`stamps`: when `run` measured it).
    pub fn row(&mut self, r: &TraceRow<N>, stamps: Option<Stamps>) {
        // A copy only where the run's robustness columns are rebuilt here.
        let filled;
        let r = if self.robust.fills() {
            let mut f = *r;
            self.robust.fill(&mut f);
            filled = f;
            &filled
        } else {
            r
        };
        let res = if let Some(spool) = &mut self.spool {
            spool.row(r).map_err(StreamError::from)
        } else {
            self.line.clear();
            let _ = trace::write_row(&mut self.line, r);
            let _ = self.line.write_all(b"\n");
            // One write of a whole row: the buffer goes out in whole rows.
            self.csv.write_all(self.line.as_bytes()).map_err(io_err(&self.csv_path)).map_err(StreamError::from)
        };
        self.keep(res);
        if let Some(m) = &mut self.mcap {
            let res = m.row(r, stamps).map_err(StreamError::from);
            self.keep(res);
        }
        if let Some(l) = &mut self.live {
            l.row(r);
        }
        self.summary.row(r);
        if let Some(f) = &mut self.figures {
            f.row(r);
        }
        // The last answered row is the last row until a fallback row comes: copied then only.
        let answered = r.run.is_none_or(|x| x.fallback == tsm_wire::ipc::FallbackCode::NONE);
        if !answered && self.last_is_answered {
            self.last_answered = self.last;
        }
        self.last = Some(*r);
        self.last_is_answered = answered;
    }

    /// Bytes of trace.csv waiting in its buffer.
    pub fn csv_buffered(&self) -> usize {
        self.spool.as_ref().map_or_else(|| self.csv.buffer().len(), SpoolWriter::buffered)
    }

    /// Writes trace.csv's buffer (or the spool's) out (one write(2); the recording's chunk
    /// stays open).
    pub fn write_csv(&mut self) {
        let res = match &mut self.spool {
            Some(spool) => spool.write_out_buffer().map_err(StreamError::from),
            None => self.csv.flush().map_err(io_err(&self.csv_path)).map_err(StreamError::from),
        };
        self.keep(res);
    }

    /// Whether [`FLUSH_EVERY`] has passed since the last flush.
    pub fn flush_due(&self) -> bool {
        self.last_flush.elapsed() >= FLUSH_EVERY
    }

    /// Flushes when [`FLUSH_EVERY`] has passed since the last flush.
    pub fn maybe_flush(&mut self) {
        if self.last_flush.elapsed() >= FLUSH_EVERY {
            self.flush();
        }
    }

    /// Writes trace.csv's buffer out and ends the recording's chunk.
    pub fn flush(&mut self) {
        self.last_flush = Instant::now();
        self.write_csv();
        if let Some(m) = &mut self.mcap {
            let res = m.flush().map_err(StreamError::from);
            self.keep(res);
        }
    }

    /// The last row written.
    pub fn last(&self) -> Option<&TraceRow<N>> {
        self.last.as_ref()
    }

    /// The last row whose torque came from the law (not a fallback).
    pub fn last_answered(&self) -> Option<&TraceRow<N>> {
        if self.last_is_answered {
            self.last.as_ref()
        } else {
            self.last_answered.as_ref()
        }
    }

    /// Rows written.
    pub fn ticks(&self) -> u64 {
        self.summary.ticks()
    }

    /// The switches so far.
    pub fn switches(&self) -> &[LawSwitch] {
        &self.switches
    }

    /// The summary of the rows so far.
    pub fn summary(&self, scenario: &str, mode: &str, outcome: Outcome) -> Summary {
        self.summary.finish(scenario, mode, outcome)
    }

    /// Flushes trace.csv, finishes the recording (summary section and index) and draws the
    /// figures (`title` in their captions). The first error of the run, if any, comes back.
    pub fn finish(mut self, out: &Path, title: &str) -> Result<(), StreamError> {
        self.write_spooled();
        self.flush();
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        if let Some(m) = self.mcap.take() {
            m.finish()?;
        }
        if let Some(f) = &self.figures {
            super::figures::write_data(&out.join("figures"), f, title)?;
        }
        Ok(())
    }
}
