//! `supervisor summarize DIR`: rebuilds summary.json (and figures/) from what a run left on
//! disk, e.g. after the supervisor was killed: trace.csv is read row by row in bounded memory;
//! a last row that was cut off (no newline, or the wrong number of fields) is dropped and said
//! so. The run's timing percentiles are rebuilt from trace.csv's `roundtrip_ns`,
//! `lateness_ns` and `compute_ns`; what only the supervisor knew (one-way latencies, the
//! children's reports, faults, how the run ended: `outcome.end` is `unknown`) is missing.
//! A run whose rows were still in `trace.spool` ([`crate::output::spool`]: a supervisor killed
//! beside spinning children) has them written to trace.csv first.

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use tsm_core::Exit;
use tsm_model::outcome::Outcome;
use tsm_model::scenario::Scenario;
use tsm_wire::ipc::{FallbackCode, MissCode};

use crate::output::figures::FigureData;
use crate::output::summary::{new_histogram, Percentiles, RunStats, Summary, SummaryBuilder};
use crate::output::trace::{header, link_header, parse_row, RowError, RUN_HEADER};
use crate::simulate::LawSwitch;

/// Arguments of `supervisor summarize`.
#[derive(clap::Args, Debug, Clone)]
pub struct SummarizeArgs {
    /// An output directory of `run` or `simulate` (trace.csv, and scenario.toml when there is one).
    pub dir: PathBuf,
    /// Skip drawing figures/.
    #[arg(long)]
    pub no_figures: bool,
}

/// Why a directory cannot be summarised.
#[derive(Debug, thiserror::Error)]
pub enum SummarizeError {
    /// A file cannot be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// trace.csv is not one tsm-rt wrote.
    #[error("{path}:{line}: {reason}")]
    BadTrace {
        /// The file.
        path: PathBuf,
        /// Line number (1-based).
        line: usize,
        /// Why.
        reason: TraceError,
    },
    /// scenario.toml does not load.
    #[error("{0}")]
    Scenario(#[from] tsm_model::scenario::ScenarioError),
    /// The outputs cannot be written.
    #[error(transparent)]
    Output(#[from] crate::output::OutputError),
    /// trace.spool cannot be written out.
    #[error(transparent)]
    Spool(#[from] crate::output::spool::SpoolError),
}

/// Why a line of trace.csv cannot be taken.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    /// The header is not one tsm-rt writes.
    #[error("not a tsm-rt trace.csv header")]
    Header,
    /// The header names more joints than this build handles.
    #[error("{0} joints: tsm-rt is built for 1 to {max}", max = tsm_core::dof::MAX_DOF)]
    Dof(usize),
    /// The line cannot be read.
    #[error(transparent)]
    Read(#[from] std::io::Error),
    /// The row does not parse.
    #[error(transparent)]
    Row(#[from] RowError),
}

/// What summarize did.
#[derive(Debug, Clone)]
pub struct Summarized {
    /// The summary written.
    pub summary: Summary,
    /// Whether a cut-off last row was dropped.
    pub dropped_torn_row: bool,
    /// Rows written to trace.csv from a spool the run left (None: there was none).
    pub from_spool: Option<crate::output::spool::WrittenOut>,
}

/// Runs `supervisor summarize`.
pub fn run(args: SummarizeArgs) -> ExitCode {
    match summarize(&args.dir, !args.no_figures) {
        Ok(s) => {
            if let Some(w) = s.from_spool {
                eprintln!("note: {} rows written to trace.csv from trace.spool", w.rows);
                if w.torn {
                    eprintln!("note: the last row of trace.spool was cut off; it is left out");
                }
            }
            if s.dropped_torn_row {
                eprintln!("note: the last row of trace.csv was cut off; it is left out");
            }
            println!("{}", crate::output::summary::one_line(&s.summary));
            println!("wrote {}", args.dir.join("summary.json").display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(Exit::Usage)
        }
    }
}

/// Rebuilds `dir/summary.json` (and, when `figures`, `dir/figures/`) from `dir/trace.csv`.
pub fn summarize(dir: &Path, figures: bool) -> Result<Summarized, SummarizeError> {
    let path = dir.join("trace.csv");
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| SummarizeError::Io { path: p, source }
    };
    let open = || std::fs::File::open(&path).map(|f| std::io::BufReader::with_capacity(1 << 16, f)).map_err(io(&path));
    let from_spool = write_out_spool(dir, &path)?;
    let scenario_path = dir.join("scenario.toml");
    let scenario = if scenario_path.is_file() { Some(Scenario::load(&scenario_path, &[])?) } else { None };
    // The header and the first two times (for dt when there is no scenario.toml).
    let mut first = open()?;
    let mut head = String::new();
    first.read_line(&mut head).map_err(io(&path))?;
    let head = head.trim_end().to_string();
    let bad = |line: usize, reason: TraceError| SummarizeError::BadTrace { path: path.clone(), line, reason };
    let n = head.split(',').filter(|c| c.starts_with("qr")).count();
    // The columns of `[[disturbance]]` and `[sensor]` come last (`d`, then `qm`, `qdm`).
    let robust = [(true, true), (true, false), (false, true)]
        .into_iter()
        .map(|(d, m)| crate::output::robust::header(n, d, m))
        .find(|h| n > 0 && head.ends_with(h.as_str()))
        .unwrap_or_default();
    let extra = robust.matches(',').count();
    let head = head[..head.len() - robust.len()].to_string();
    let link = n > 0 && head.ends_with(&link_header(n));
    let bare = if link { &head[..head.len() - link_header(n).len()] } else { &head[..] };
    let run_columns = bare.ends_with(RUN_HEADER);
    if n == 0 || bare != format!("{}{}", header(n), if run_columns { RUN_HEADER } else { "" }) {
        return Err(bad(1, TraceError::Header));
    }
    let dt = match &scenario {
        Some(s) => s.dt,
        None => {
            let mut t = [0.0_f64; 2];
            for v in &mut t {
                let mut l = String::new();
                first.read_line(&mut l).map_err(io(&path))?;
                *v = l.split(',').next().and_then(|x| x.parse().ok()).unwrap_or(0.0);
            }
            if t[1] > t[0] {
                t[1] - t[0]
            } else {
                0.01
            }
        }
    };
    drop(first);
    let name = scenario.as_ref().map_or_else(
        || dir.file_name().map_or("scenario".into(), |f| f.to_string_lossy().into_owned()),
        |s| s.display_name().to_string(),
    );
    let mut reader = open()?;
    let mut skip = String::new();
    reader.read_line(&mut skip).map_err(io(&path))?;
    let result = tsm_core::with_dof!(n, N => {
        let payloads = scenario
            .as_ref()
            .map(|s| crate::output::robust::RobustColumns::<N>::of_scenario(s).payload_events().to_vec())
            .unwrap_or_default();
        rebuild::<N>(reader, dt, (run_columns, link, extra), &payloads, &name, figures)
            .map_err(|(line, reason)| bad(line, reason))
    }, else Err(bad(1, TraceError::Dof(n))));
    let (mut summary, dropped, data) = result?;
    if let Some(s) = &scenario {
        if let Some(run) = &mut summary.run {
            run.rate_hz = s.rate_hz();
            run.run_mode = match s.realtime.mode {
                tsm_model::scenario::RunMode::Lockstep => "lockstep".into(),
                tsm_model::scenario::RunMode::Realtime => "realtime".into(),
            };
        }
    }
    summary.write(&dir.join("summary.json"))?;
    if let Some(draw) = data {
        draw(&dir.join("figures"), &name)?;
    }
    Ok(Summarized { summary, dropped_torn_row: dropped, from_spool })
}

/// Appends the rows of `dir/trace.spool`, if the run left one, to trace.csv at `csv` (which
/// then holds its header only), and removes the spool.
fn write_out_spool(dir: &Path, csv: &Path) -> Result<Option<crate::output::spool::WrittenOut>, SummarizeError> {
    use crate::output::spool::{joints, write_out, SPOOL_FILE};
    let spool = dir.join(SPOOL_FILE);
    if !spool.is_file() {
        return Ok(None);
    }
    let n = joints(&spool)?;
    let unbuilt = || SummarizeError::BadTrace { path: spool.clone(), line: 1, reason: TraceError::Dof(n) };
    if !(1..=tsm_core::dof::MAX_DOF).contains(&n) {
        return Err(unbuilt());
    }
    let io = |source| SummarizeError::Io { path: csv.to_path_buf(), source };
    let file = std::fs::OpenOptions::new().append(true).open(csv).map_err(io)?;
    let mut w = std::io::BufWriter::with_capacity(1 << 16, file);
    let written = tsm_core::with_dof!(n, N => write_out::<N>(&spool, &mut w).map_err(SummarizeError::from),
        else Err(unbuilt()))?;
    std::io::Write::flush(&mut w).map_err(io)?;
    std::fs::remove_file(&spool).map_err(|source| SummarizeError::Io { path: spool.clone(), source })?;
    Ok(Some(written))
}

type Draw = Box<dyn FnOnce(&Path, &str) -> Result<(), crate::output::OutputError>>;

#[allow(clippy::type_complexity)]
fn rebuild<const N: usize>(
    mut reader: impl BufRead,
    dt: f64,
    (run_columns, link, extra): (bool, bool, usize),
    payloads: &[(usize, bool, u64)],
    name: &str,
    figures: bool,
) -> Result<(Summary, bool, Option<Draw>), (usize, TraceError)> {
    let mut b = SummaryBuilder::<N>::new(dt);
    b.payload_events(payloads);
    let mut fig = figures.then(|| FigureData::<N>::new(dt));
    let (mut rt, mut late, mut comp) = (new_histogram(), new_histogram(), new_histogram());
    let mut run = RunStats::default();
    let mut stalls = crate::run::stalls::StallLog::new(dt);
    let mut prev: Option<tsm_core::LawId> = None;
    let mut dropped = false;
    let mut line = Vec::with_capacity(1024);
    let mut i = 1;
    loop {
        line.clear();
        let got = reader.read_until(b'\n', &mut line).map_err(|e| (i + 1, e.into()))?;
        i += 1;
        if got == 0 {
            break;
        }
        let complete = line.last() == Some(&b'\n');
        let text = String::from_utf8_lossy(&line);
        let text = text.trim_end_matches('\n');
        if text.is_empty() {
            continue;
        }
        if !complete {
            // The file ends without a newline there: the supervisor died writing it.
            dropped = true;
            break;
        }
        // The disturbance's and the sensor's columns (the last `extra`) are not the summary's.
        let text = match extra {
            0 => text,
            _ => text.rsplitn(extra + 1, ',').last().unwrap_or(""),
        };
        let row = parse_row::<N>(text, dt, run_columns, link).map_err(|e| (i, e.into()))?;
        let answered = row.run.is_none_or(|x| x.fallback == FallbackCode::NONE);
        match prev {
            Some(p) if p != row.law && answered => b.switch(LawSwitch { tick: row.tick, from: p, to: row.law }),
            _ => {}
        }
        if answered || prev.is_none() {
            prev = Some(row.law);
        }
        if let Some(x) = &row.run {
            if x.roundtrip_ns > 0 {
                rt.saturating_record(x.roundtrip_ns);
                comp.saturating_record(x.compute_ns.max(1));
            }
            if x.lateness_ns > 0 {
                late.saturating_record(x.lateness_ns);
            }
            run.fallback_ticks += u64::from(x.fallback != FallbackCode::NONE);
            run.misses_no_torque += u64::from(x.miss == MissCode::NO_TORQUE);
            run.misses_non_finite += u64::from(x.miss == MissCode::NON_FINITE);
            run.stale_torques += u64::from(x.stale);
            run.duplicate_torques += u64::from(x.duplicate);
            stalls.row(row.tick, x.skipped, x.lateness_ns);
        }
        b.row(&row);
        if let Some(f) = &mut fig {
            f.row(&row);
        }
    }
    let mut s = b.finish(name, if run_columns { "run" } else { "simulate" }, Outcome::unknown());
    if run_columns {
        run.latency_ns = Percentiles::of(&rt);
        run.tick_jitter_ns = Percentiles::of(&late);
        run.compute_ns = Percentiles::of(&comp);
        run.ended_by = "unknown: summary rebuilt by `supervisor summarize` from trace.csv".into();
        run.stall_count = stalls.count;
        run.ticks_skipped = stalls.ticks_skipped;
        run.ticks_caught_up = stalls.ticks_caught_up;
        run.stalls = stalls.events;
        s.run = Some(run);
    }
    let draw: Option<Draw> = fig.map(|f| -> Draw {
        Box::new(move |dir: &Path, title: &str| crate::output::figures::write_data(dir, &f, title).map(|_| ()))
    });
    Ok((s, dropped, draw))
}
