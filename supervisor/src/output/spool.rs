//! trace.csv's rows kept in binary during the loop and written as text after it.
//!
//! In real time every microsecond of the supervisor's is taken from the loop: beside spinning
//! children from a child's core ([`crate::run::slicing`]). A trace row's text (the shortest
//! round-trip digits of some 25 numbers, then its write into the page cache) was more than
//! half of the supervisor's CPU while the loop ran at 5 kHz. So in real time the rows go to
//! `trace.spool` in the fixed binary form of [`encode`] (about half the bytes, no digits: a
//! copy of each field), in whole rows (beside spinning children through the windowed writes),
//! and become trace.csv's rows once the loop has ended ([`write_out`]), through the same
//! [`write_row`]: trace.csv's bytes are those the rows would have had written live (a test
//! asserts it). Nothing is held in memory beyond the write buffer, and every row is kept.
//! Lockstep writes trace.csv as it goes.
//!
//! A supervisor killed mid-run leaves trace.csv's header and `trace.spool` behind:
//! `supervisor summarize` writes the spooled rows out first (a row cut off at the end is
//! dropped and said so), then summarises as usual.
//!
//! The form, little-endian: the file starts with [`MAGIC`], [`VERSION`] (u32) and the arm's
//! joints N (u32). Each row is its length (u16, the bytes after it), a flags byte (bit 0
//! `saturated`, 1 `diagnostics`, 2 run columns, 3 link columns, 4 `d`, 5 the measured state,
//! 6 `skipped`, 7 a link `age`), the law (3 or 4), the branch (0 none, 1 first tick, 2
//! otherwise, 3 switching, 4 boundary layer), then tick (u64), t, qr, q, qd, e, u, s, k̂1..k̂7,
//! b̂0..b̂2 (f64, N each for the vectors), the run columns (fallback, miss, stale, duplicate:
//! u32; round trip, lateness, compute: u64), the link columns (N f64, then age, lost,
//! discarded: u32), d (N f64) and the measured q, q̇ (2N f64), each only when its flag is set.
//! Every f64 is its bits, so a row comes back exactly (NaN payloads and −0 included).

use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use controller_proc::controller::Estimates;
use controller_proc::law::Branch;
use nalgebra::SVector;
use tsm_core::LawId;
use tsm_model::arm::JointState;
use tsm_wire::ipc::{FallbackCode, MissCode};

use super::trace::{write_row, RowBuf};
use crate::simulate::{LinkColumns, RunColumns, TraceRow};

/// The spool's file name, beside trace.csv.
pub const SPOOL_FILE: &str = "trace.spool";

/// The first bytes of a spool.
pub const MAGIC: &[u8; 8] = b"TSMSPOOL";

/// The version of the form; a reader refuses another.
pub const VERSION: u32 = 1;

const SATURATED: u8 = 1;
const DIAGNOSTICS: u8 = 1 << 1;
const RUN: u8 = 1 << 2;
const LINK: u8 = 1 << 3;
const D: u8 = 1 << 4;
const MEASURED: u8 = 1 << 5;
const SKIPPED: u8 = 1 << 6;
const AGE: u8 = 1 << 7;

/// Why a spool could not be written or read back.
#[derive(Debug, thiserror::Error)]
pub enum SpoolError {
    /// The file could not be created, written or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file does not start as a spool does.
    #[error("{0}: not a trace spool (no TSMSPOOL header)")]
    NotSpool(PathBuf),
    /// A spool of another version of the form.
    #[error("{path}: spool version {found}, this build reads version {VERSION}")]
    Version {
        /// The file.
        path: PathBuf,
        /// Its version.
        found: u32,
    },
    /// A spool of another arm than the reader's.
    #[error("{path}: a spool of {found} joints, read as {expected}")]
    Dof {
        /// The file.
        path: PathBuf,
        /// Its joints.
        found: usize,
        /// The reader's.
        expected: usize,
    },
    /// A row whose bytes are not a row of the form.
    #[error("{path}: row {row}: {reason}")]
    BadRow {
        /// The file.
        path: PathBuf,
        /// The row's index (0 = the first).
        row: u64,
        /// What is wrong.
        reason: &'static str,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SpoolError + '_ {
    move |source| SpoolError::Io { path: path.to_path_buf(), source }
}

fn put_f64s(out: &mut Vec<u8>, v: &[f64]) {
    for x in v {
        out.extend_from_slice(&x.to_bits().to_le_bytes());
    }
}

fn branch_code(b: Option<Branch>) -> u8 {
    match b {
        None => 0,
        Some(Branch::FirstTick) => 1,
        Some(Branch::Otherwise) => 2,
        Some(Branch::Switching) => 3,
        Some(Branch::BoundaryLayer) => 4,
    }
}

/// Appends row `r` in the spool's form to `out` (which keeps its capacity: once it has held a
/// row, no allocation).
pub fn encode<const N: usize>(r: &TraceRow<N>, out: &mut Vec<u8>) {
    let start = out.len();
    out.extend_from_slice(&[0, 0]);
    let mut flags = 0;
    let bit = |on: bool, b: u8| if on { b } else { 0 };
    flags |= bit(r.saturated, SATURATED) | bit(r.diagnostics, DIAGNOSTICS);
    flags |= bit(r.run.is_some(), RUN) | bit(r.link.is_some(), LINK);
    flags |= bit(r.d.is_some(), D) | bit(r.measured.is_some(), MEASURED);
    flags |= bit(r.run.is_some_and(|x| x.skipped), SKIPPED);
    flags |= bit(r.link.is_some_and(|l| l.age.is_some()), AGE);
    out.extend_from_slice(&[flags, r.law as u8, branch_code(r.branch)]);
    out.extend_from_slice(&r.tick.to_le_bytes());
    put_f64s(out, &[r.t]);
    for v in [&r.qr, &r.x.q, &r.x.qd, &r.e, &r.u, &r.s] {
        put_f64s(out, v.as_slice());
    }
    put_f64s(out, &r.estimates.k_hat);
    put_f64s(out, &r.estimates.b_hat);
    if let Some(x) = &r.run {
        for c in [u32::from(x.fallback), u32::from(x.miss), x.stale, x.duplicate] {
            out.extend_from_slice(&c.to_le_bytes());
        }
        for c in [x.roundtrip_ns, x.lateness_ns, x.compute_ns] {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    if let Some(l) = &r.link {
        put_f64s(out, l.u_applied.as_slice());
        for c in [l.age.unwrap_or(0), l.lost, l.discarded] {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    if let Some(d) = &r.d {
        put_f64s(out, d.as_slice());
    }
    if let Some(m) = &r.measured {
        put_f64s(out, m.q.as_slice());
        put_f64s(out, m.qd.as_slice());
    }
    let len =
        u16::try_from(out.len() - start - 2).expect("a row of the form is under 64 KiB for any arm tsm-rt builds");
    out[start..start + 2].copy_from_slice(&len.to_le_bytes());
}

/// The fields of one row's bytes, in order.
struct Fields<'a> {
    bytes: &'a [u8],
}

impl Fields<'_> {
    fn take<const K: usize>(&mut self) -> Result<[u8; K], &'static str> {
        let (head, rest) = self.bytes.split_first_chunk::<K>().ok_or("shorter than its fields")?;
        self.bytes = rest;
        Ok(*head)
    }
    fn u8(&mut self) -> Result<u8, &'static str> {
        Ok(self.take::<1>()?[0])
    }
    fn u32(&mut self) -> Result<u32, &'static str> {
        Ok(u32::from_le_bytes(self.take()?))
    }
    fn u64(&mut self) -> Result<u64, &'static str> {
        Ok(u64::from_le_bytes(self.take()?))
    }
    fn f64(&mut self) -> Result<f64, &'static str> {
        Ok(f64::from_bits(self.u64()?))
    }
    fn vector<const N: usize>(&mut self) -> Result<SVector<f64, N>, &'static str> {
        let mut v = SVector::<f64, N>::zeros();
        for x in v.iter_mut() {
            *x = self.f64()?;
        }
        Ok(v)
    }
    fn f64s<const K: usize>(&mut self) -> Result<[f64; K], &'static str> {
        let mut v = [0.0; K];
        for x in &mut v {
            *x = self.f64()?;
        }
        Ok(v)
    }
}

/// The row of `bytes` (one row's bytes after its length).
pub fn decode<const N: usize>(bytes: &[u8]) -> Result<TraceRow<N>, &'static str> {
    let mut f = Fields { bytes };
    let flags = f.u8()?;
    let law = match f.u8()? {
        3 => LawId::Ch3,
        4 => LawId::Ch4,
        _ => return Err("unknown law"),
    };
    let branch = match f.u8()? {
        0 => None,
        1 => Some(Branch::FirstTick),
        2 => Some(Branch::Otherwise),
        3 => Some(Branch::Switching),
        4 => Some(Branch::BoundaryLayer),
        _ => return Err("unknown branch"),
    };
    let tick = f.u64()?;
    let t = f.f64()?;
    let qr = f.vector()?;
    let x = JointState { q: f.vector()?, qd: f.vector()? };
    let (e, u, s) = (f.vector()?, f.vector()?, f.vector()?);
    let estimates = Estimates { k_hat: f.f64s()?, b_hat: f.f64s()? };
    let run = if flags & RUN != 0 {
        Some(RunColumns {
            fallback: FallbackCode::from_wire(f.u32()?),
            miss: MissCode::from_wire(f.u32()?),
            skipped: flags & SKIPPED != 0,
            stale: f.u32()?,
            duplicate: f.u32()?,
            roundtrip_ns: f.u64()?,
            lateness_ns: f.u64()?,
            compute_ns: f.u64()?,
        })
    } else {
        None
    };
    let link = if flags & LINK != 0 {
        let u_applied = f.vector()?;
        let age = f.u32()?;
        Some(LinkColumns { u_applied, age: (flags & AGE != 0).then_some(age), lost: f.u32()?, discarded: f.u32()? })
    } else {
        None
    };
    let d = if flags & D != 0 { Some(f.vector()?) } else { None };
    let measured = if flags & MEASURED != 0 { Some(JointState { q: f.vector()?, qd: f.vector()? }) } else { None };
    if !f.bytes.is_empty() {
        return Err("longer than its fields");
    }
    Ok(TraceRow {
        tick,
        t,
        qr,
        x,
        e,
        u,
        law,
        s,
        branch,
        saturated: flags & SATURATED != 0,
        estimates,
        diagnostics: flags & DIAGNOSTICS != 0,
        run,
        link,
        d,
        measured,
    })
}

/// A spool being written: `trace.spool` in `out`, whole rows through a buffer of a fixed size.
pub struct SpoolWriter {
    file: BufWriter<File>,
    path: PathBuf,
    scratch: Vec<u8>,
    rows: u64,
}

impl SpoolWriter {
    /// Creates `out/trace.spool` for an arm of `n` joints, with a write buffer of `buffer`
    /// bytes (a write(2) goes out when a row does not fit, or on [`Self::write_out_buffer`]).
    pub fn create(out: &Path, n: usize, buffer: usize) -> Result<Self, SpoolError> {
        let path = out.join(SPOOL_FILE);
        let f = File::create(&path).map_err(io(&path))?;
        let mut file = BufWriter::with_capacity(buffer, f);
        let head: Vec<u8> = [&MAGIC[..], &VERSION.to_le_bytes(), &(n as u32).to_le_bytes()].concat();
        file.write_all(&head).and_then(|()| file.flush()).map_err(io(&path))?;
        Ok(Self { file, path, scratch: Vec::with_capacity(1024), rows: 0 })
    }

    /// Appends one row.
    pub fn row<const N: usize>(&mut self, r: &TraceRow<N>) -> Result<(), SpoolError> {
        self.scratch.clear();
        encode(r, &mut self.scratch);
        self.rows += 1;
        self.file.write_all(&self.scratch).map_err(io(&self.path))
    }

    /// Bytes waiting in the buffer.
    pub fn buffered(&self) -> usize {
        self.file.buffer().len()
    }

    /// Writes the buffer out (one write(2)).
    pub fn write_out_buffer(&mut self) -> Result<(), SpoolError> {
        self.file.flush().map_err(io(&self.path))
    }

    /// Rows appended.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// The spool's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// The joints of the spool at `path` (from its header).
pub fn joints(path: &Path) -> Result<usize, SpoolError> {
    let mut head = [0u8; 16];
    File::open(path).and_then(|mut f| f.read_exact(&mut head)).map_err(|e| match e.kind() {
        std::io::ErrorKind::UnexpectedEof => SpoolError::NotSpool(path.to_path_buf()),
        _ => SpoolError::Io { path: path.to_path_buf(), source: e },
    })?;
    if &head[..8] != MAGIC {
        return Err(SpoolError::NotSpool(path.to_path_buf()));
    }
    let version = u32::from_le_bytes(head[8..12].try_into().expect("4 bytes"));
    if version != VERSION {
        return Err(SpoolError::Version { path: path.to_path_buf(), found: version });
    }
    Ok(u32::from_le_bytes(head[12..16].try_into().expect("4 bytes")) as usize)
}

/// What [`write_out`] wrote.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WrittenOut {
    /// Rows written to trace.csv.
    pub rows: u64,
    /// The spool ended in a row cut off (a supervisor killed mid-write): it was left out.
    pub torn: bool,
}

/// Writes every row of the spool at `path` to `csv` as trace.csv's rows ([`write_row`], one
/// line each), in bounded memory. A last row cut off is left out ([`WrittenOut::torn`]).
pub fn write_out<const N: usize>(path: &Path, csv: &mut impl Write) -> Result<WrittenOut, SpoolError> {
    let found = joints(path)?;
    if found != N {
        return Err(SpoolError::Dof { path: path.to_path_buf(), found, expected: N });
    }
    let mut r = BufReader::with_capacity(1 << 16, File::open(path).map_err(io(path))?);
    r.read_exact(&mut [0u8; 16]).map_err(io(path))?;
    let mut line = RowBuf::for_joints(N);
    let mut bytes = vec![0u8; 1024];
    let mut rows = 0;
    loop {
        let mut len = [0u8; 2];
        match read_full(&mut r, &mut len).map_err(io(path))? {
            0 => return Ok(WrittenOut { rows, torn: false }),
            2 => {}
            _ => return Ok(WrittenOut { rows, torn: true }),
        }
        let len = usize::from(u16::from_le_bytes(len));
        bytes.resize(len, 0);
        if read_full(&mut r, &mut bytes).map_err(io(path))? < len {
            return Ok(WrittenOut { rows, torn: true });
        }
        let row =
            decode::<N>(&bytes).map_err(|reason| SpoolError::BadRow { path: path.to_path_buf(), row: rows, reason })?;
        line.clear();
        let _ = write_row(&mut line, &row);
        let _ = line.write_all(b"\n");
        csv.write_all(line.as_bytes()).map_err(io(path))?;
        rows += 1;
    }
}

/// Reads until `buf` is full or the file ends; how many bytes were read.
fn read_full(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A directory of its own for test `name`, removed when dropped.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(name: &str) -> Self {
            let d = std::env::temp_dir().join(format!("tsm-spool-{name}-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&d);
            std::fs::create_dir_all(&d).unwrap();
            Self(d)
        }
        fn path(&self) -> &Path {
            &self.0
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn row(
        k: u64,
        run: bool,
        link: Option<Option<u32>>,
        d: bool,
        measured: bool,
        branch: Option<Branch>,
    ) -> TraceRow<2> {
        let v = |a: f64| SVector::<f64, 2>::new(a, -a / 3.0);
        TraceRow {
            tick: k,
            t: k as f64 * 1e-3,
            qr: v(0.2 + k as f64),
            x: JointState { q: v(0.4), qd: v(f64::NAN) },
            e: v(-0.0),
            u: v(f64::INFINITY),
            law: if k.is_multiple_of(2) { LawId::Ch3 } else { LawId::Ch4 },
            s: v(1e-300),
            branch,
            saturated: k.is_multiple_of(3),
            estimates: Estimates { k_hat: [5.5, 1e21, 3.0, 4.0, 5.0, 6.0, 7.0], b_hat: [0.5, 1.0 / 3.0, 2e-9] },
            diagnostics: !k.is_multiple_of(5),
            run: run.then_some(RunColumns {
                fallback: FallbackCode::HOLD,
                miss: MissCode::NO_TORQUE,
                skipped: k.is_multiple_of(4),
                stale: 1,
                duplicate: 2,
                roundtrip_ns: 12_345,
                lateness_ns: u64::MAX,
                compute_ns: 7,
            }),
            link: link.map(|age| LinkColumns { u_applied: v(9.0), age, lost: 1, discarded: 3 }),
            d: d.then(|| v(0.25)),
            measured: measured.then(|| JointState { q: v(0.1), qd: v(0.2) }),
        }
    }

    fn rows() -> Vec<TraceRow<2>> {
        let branches = [
            None,
            Some(Branch::FirstTick),
            Some(Branch::Otherwise),
            Some(Branch::Switching),
            Some(Branch::BoundaryLayer),
        ];
        let mut out = Vec::new();
        let mut k = 0;
        for run in [false, true] {
            for link in [None, Some(None), Some(Some(4))] {
                for d in [false, true] {
                    for measured in [false, true] {
                        for b in branches {
                            out.push(row(k, run, link, d, measured, b));
                            k += 1;
                        }
                    }
                }
            }
        }
        out
    }

    fn same_bits(a: &TraceRow<2>, b: &TraceRow<2>) -> bool {
        let mut ea = Vec::new();
        let mut eb = Vec::new();
        encode(a, &mut ea);
        encode(b, &mut eb);
        ea == eb && format!("{a:?}") == format!("{b:?}")
    }

    #[test]
    fn every_row_comes_back_exactly() {
        for r in rows() {
            let mut b = Vec::new();
            encode(&r, &mut b);
            let len = usize::from(u16::from_le_bytes([b[0], b[1]]));
            assert_eq!(len, b.len() - 2);
            let back = decode::<2>(&b[2..]).unwrap();
            assert!(same_bits(&r, &back), "{r:?}\n{back:?}");
            assert!(back.x.qd[0].is_nan() && back.e[0].to_bits() == (-0.0f64).to_bits());
        }
    }

    #[test]
    fn trace_csv_from_the_spool_has_the_bytes_written_live() {
        let dir = TempDir::new("bytes");
        let rows = rows();
        let mut live = Vec::new();
        let mut line = RowBuf::for_joints(2);
        for r in &rows {
            line.clear();
            write_row(&mut line, r).unwrap();
            line.write_all(b"\n").unwrap();
            live.extend_from_slice(line.as_bytes());
        }
        // A buffer smaller than a row: every row crosses writes.
        let mut w = SpoolWriter::create(dir.path(), 2, 100).unwrap();
        for r in &rows {
            w.row(r).unwrap();
        }
        w.write_out_buffer().unwrap();
        assert_eq!(w.rows(), rows.len() as u64);
        let mut csv = Vec::new();
        let out = write_out::<2>(w.path(), &mut csv).unwrap();
        assert_eq!(out, WrittenOut { rows: rows.len() as u64, torn: false });
        assert_eq!(String::from_utf8(csv).unwrap(), String::from_utf8(live).unwrap());
    }

    #[test]
    fn a_spool_cut_off_mid_row_gives_its_whole_rows_and_says_so() {
        let dir = TempDir::new("cut");
        let mut w = SpoolWriter::create(dir.path(), 2, 1 << 16).unwrap();
        let rows = rows();
        for r in &rows[..3] {
            w.row(r).unwrap();
        }
        w.write_out_buffer().unwrap();
        let path = w.path().to_path_buf();
        drop(w);
        let full = std::fs::read(&path).unwrap();
        for cut in [full.len() - 1, full.len() - 30, 16 + 1] {
            std::fs::write(&path, &full[..cut]).unwrap();
            let mut csv = Vec::new();
            let out = write_out::<2>(&path, &mut csv).unwrap();
            assert!(out.torn, "cut at {cut}");
            assert_eq!(out.rows as usize, csv.iter().filter(|&&b| b == b'\n').count());
            assert!(out.rows < 3);
        }
    }

    #[test]
    fn another_arm_another_version_or_another_file_is_refused_by_kind() {
        let dir = TempDir::new("refused");
        let w = SpoolWriter::create(dir.path(), 2, 1024).unwrap();
        let path = w.path().to_path_buf();
        drop(w);
        assert!(matches!(write_out::<6>(&path, &mut Vec::new()), Err(SpoolError::Dof { found: 2, expected: 6, .. })));
        let mut bytes = std::fs::read(&path).unwrap();
        bytes[8] = 9;
        std::fs::write(&path, &bytes).unwrap();
        assert!(matches!(joints(&path), Err(SpoolError::Version { found: 9, .. })));
        std::fs::write(&path, b"t,qr1,qr2\n0,1,2\n").unwrap();
        assert!(matches!(joints(&path), Err(SpoolError::NotSpool(_))));
        let mut b = Vec::new();
        encode(&rows()[0], &mut b);
        b[3] = 7; // the law
        assert_eq!(decode::<2>(&b[2..]).unwrap_err(), "unknown law");
        b[3] = LawId::Ch4 as u8;
        assert!(decode::<2>(&b[2..]).is_ok());
        assert_eq!(decode::<2>(&b[2..b.len() - 1]).unwrap_err(), "shorter than its fields");
        b.push(0);
        assert_eq!(decode::<2>(&b[2..]).unwrap_err(), "longer than its fields");
    }
}
