//! `trace.csv`: one header line, one row per tick.
//!
//! The first columns are fixed by the contract: `t, qr1..qrN, q1..qN, e1..eN, u1..uN, law`
//! (for two joints `t,qr1,qr2,q1,q2,e1,e2,u1,u2,law`). tsm-rt adds `qd1..qdN` (joint
//! velocities), `s1..sN` (sliding variable of the active law),
//! `k1..k7` and `b0..b2` (both laws' estimates after the tick's adaptation), `branch`
//! (`first-tick`, `otherwise`, `switching`, `boundary-layer`) and `saturated` (0/1).
//! Numbers are printed as Rust's `{}` prints an f64 (the fewest digits that round-trip, no
//! exponent), through zmij ([`write_f64`]; on an exact decimal tie the last digit may differ). `law`, `s`, the estimates,
//! `branch` and `saturated` come from the controller's diagnostics service; for a controller
//! that publishes none (a foreign one) they are empty. `supervisor run` adds
//! `fallback` (`none`, `hold`, `zero`, `damping`: what the plant applied when no valid torque
//! came in time), `miss` (`none`, `no-torque`, `non-finite`, or `skipped`: a tick the plant
//! skipped after a stall under `realtime.overrun = "skip"`, a miss with no torque), `stale`, `duplicate` (torques
//! discarded at the tick), `roundtrip_ns`, `lateness_ns`, `compute_ns`. A scenario with a
//! `[link]` adds `ua1..uaN` (the torque in effect at the tick's start; `u1..uN` stay the law's
//! output computed from the row's state), `age` (ticks since the state of the newest torque
//! applied over the tick; -1 before the first arrival), `lost` (0/1: this tick's torque was
//! lost) and `discarded` (torques discarded at the tick because a newer one arrives no later).
//! Last come the columns of [`robust`](super::robust): `d1..dN` with a `[[disturbance]]`,
//! `qm1..qmN`, `qdm1..qdmN` with a `[sensor]`.

use std::io::Write;
use std::path::Path;
use tsm_core::LawId;

use controller_proc::law::Branch;
use tsm_wire::ipc::{FallbackCode, MissCode};

use super::{io_err, OutputError};
use crate::simulate::{Trace, TraceRow};

/// The header line (without newline) of the columns written by [`write_row`] for an arm of
/// `n` joints: `t, qr1..qrN, q1..qN, e1..eN, u1..uN, law, qd1..qdN, s1..sN, k1..k7, b0..b2,
/// branch, saturated` (for `n = 2`, the ten columns of the contract first).
pub fn header(n: usize) -> String {
    let mut h = String::from("t");
    for prefix in ["qr", "q", "e", "u"] {
        for j in 1..=n {
            h.push_str(&format!(",{prefix}{j}"));
        }
    }
    h.push_str(",law");
    for prefix in ["qd", "s"] {
        for j in 1..=n {
            h.push_str(&format!(",{prefix}{j}"));
        }
    }
    h.push_str(",k1,k2,k3,k4,k5,k6,k7,b0,b1,b2,branch,saturated");
    h
}

/// The extra header columns of `supervisor run`.
pub const RUN_HEADER: &str = ",fallback,miss,stale,duplicate,roundtrip_ns,lateness_ns,compute_ns";

/// The extra header columns of a `[link]` for an arm of `n` joints.
pub fn link_header(n: usize) -> String {
    let mut h = String::new();
    for j in 1..=n {
        h.push_str(&format!(",ua{j}"));
    }
    h.push_str(",age,lost,discarded");
    h
}

/// The name of a branch in the `branch` column (`fallback` when no law output was applied).
pub fn branch_name(b: Option<Branch>) -> &'static str {
    match b {
        Some(Branch::FirstTick) => "first-tick",
        Some(Branch::Otherwise) => "otherwise",
        Some(Branch::Switching) => "switching",
        Some(Branch::BoundaryLayer) => "boundary-layer",
        None => "fallback",
    }
}

/// The name of a fallback code.
pub fn fallback_name(code: FallbackCode) -> &'static str {
    match code {
        FallbackCode::NONE => "none",
        FallbackCode::HOLD => "hold",
        FallbackCode::ZERO => "zero",
        FallbackCode::DAMPING => "damping",
        _ => "unknown",
    }
}

/// The name of a miss code.
pub fn miss_name(code: MissCode) -> &'static str {
    match code {
        MissCode::NONE => "none",
        MissCode::NO_TORQUE => "no-torque",
        MissCode::NON_FINITE => "non-finite",
        _ => "unknown",
    }
}

/// The `miss` column of a row: the miss code's name, or `skipped` for a tick the plant skipped
/// after a stall.
pub fn miss_label(x: &crate::simulate::RunColumns) -> &'static str {
    if x.skipped {
        "skipped"
    } else {
        miss_name(x.miss)
    }
}

/// One row's bytes, written in place: a buffer allocated once, whose small writes (a number,
/// a label: at most [`RowBuf::SMALL`] bytes) are two fixed-size copies instead of a call to
/// memcpy. Through a `Vec<u8>`, memmove and memchr were a fifth of a row's cost (perf of
/// `cargo bench -p tsm-benches --bench ingest`).
#[derive(Debug, Clone)]
pub struct RowBuf {
    bytes: Vec<u8>,
    len: usize,
}

impl RowBuf {
    /// The longest write copied in fixed-size pieces.
    pub const SMALL: usize = 32;

    /// A buffer for the rows of an arm of `n` joints: room for every column of
    /// [`write_row`] at [`Self::SMALL`] bytes each, so that it never grows.
    pub fn for_joints(n: usize) -> Self {
        Self { bytes: vec![0; Self::SMALL * (16 * n + 48)], len: 0 }
    }

    /// Empties it (keeps its room).
    #[inline]
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// The bytes written since the last [`Self::clear`].
    #[inline]
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes[..self.len]
    }

    #[inline(always)]
    fn push(&mut self, s: &[u8]) {
        let (at, n) = (self.len, s.len());
        if n <= Self::SMALL && at + Self::SMALL <= self.bytes.len() {
            copy_small(&mut self.bytes[at..at + Self::SMALL], s);
        } else {
            if at + n > self.bytes.len() {
                self.bytes.resize((at + n + Self::SMALL).next_power_of_two(), 0);
            }
            self.bytes[at..at + n].copy_from_slice(s);
        }
        self.len = at + n;
    }
}

impl Write for RowBuf {
    #[inline]
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.push(buf);
        Ok(buf.len())
    }

    #[inline(always)]
    fn write_all(&mut self, buf: &[u8]) -> std::io::Result<()> {
        self.push(buf);
        Ok(())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Copies `s` (at most 32 bytes) to the start of `d` (32 bytes) in two fixed-size, possibly
/// overlapping, pieces.
#[inline(always)]
fn copy_small(d: &mut [u8], s: &[u8]) {
    fn two<const K: usize>(d: &mut [u8], s: &[u8]) {
        let n = s.len();
        let head: [u8; K] = s[..K].try_into().expect("K bytes");
        let tail: [u8; K] = s[n - K..].try_into().expect("K bytes");
        d[..K].copy_from_slice(&head);
        d[n - K..n].copy_from_slice(&tail);
    }
    match s.len() {
        16.. => two::<16>(d, s),
        8..=15 => two::<8>(d, s),
        4..=7 => two::<4>(d, s),
        2..=3 => two::<2>(d, s),
        1 => d[0] = s[0],
        _ => {}
    }
}

/// Writes `,` and `x` as Rust's `{}` prints an f64 (the fewest digits that round-trip, never an
/// exponent, integral values without a point, `NaN`, `inf`, `-0`), through [`write_f64`].
#[inline]
fn put_f64<W: Write>(w: &mut W, x: f64) -> std::io::Result<()> {
    put_number(w, true, x)
}

/// zmij writes decimal exponents −5..=15 without an exponent (`int.frac`), which is `{}`'s form
/// but for an integral value's `.0`, which `{}` leaves out. Returns that form, or `None` where
/// zmij wrote an exponent (the point must then be placed by [`write_f64_general`]). An
/// exponent ends zmij's form (`e±D` to `e±DDD`): only the last five bytes are looked at.
#[inline]
fn plain_form(z: &[u8]) -> Option<&[u8]> {
    if z.iter().rev().take(5).any(|&c| c == b'e') {
        return None;
    }
    Some(z.strip_suffix(b".0").unwrap_or(z))
}

/// `,` (with `comma`) and `x` in `{}`'s form, written as is where zmij's form is plain (every
/// value of a trace row between 1e-5 and 1e16 in magnitude): the writes, not the digits, were
/// most of a row's cost (perf at 10 kHz: 35 % of the supervisor in the point placement and 9 %
/// in memmove, against 16 % in zmij). Into a [`RowBuf`] both writes are fixed-size copies.
#[inline]
fn put_number<W: Write>(w: &mut W, comma: bool, x: f64) -> std::io::Result<()> {
    if x.is_finite() {
        let mut b = zmij::Buffer::new();
        if let Some(p) = plain_form(b.format_finite(x).as_bytes()) {
            if comma {
                w.write_all(b",")?;
            }
            return w.write_all(p);
        }
    }
    if comma {
        w.write_all(b",")?;
    }
    write_f64_general(w, x)
}

/// Zeros to pad with (an f64's `{}` form has at most 324 leading and 308 trailing zeros).
static ZEROS: [u8; 330] = [b'0'; 330];

/// Writes `x` as `format!("{x}")` does, from zmij's shortest digits: the same bytes but on an
/// exact tie between the two shortest candidates (such as 2^-25 = 2.98023223876953125e-8), where
/// zmij rounds the last digit to even and core::fmt up; both parse back to the same bits. A whole
/// trace row cost 1.79 µs through this (with `put_number`'s one-write plain form) against
/// 6.73 µs through core::fmt (`cargo bench -p tsm-benches --bench trace` on the development VM, 2 vCPUs; 2.65 µs
/// without the plain form), and core::fmt's float formatting was three
/// quarters of the supervisor's CPU time at 10 kHz.
/// Both give the shortest round-trip digits; the adapter only moves the decimal point (unit
/// test `write_f64_is_byte_for_byte_display`). Allocates nothing.
pub fn write_f64<W: Write>(w: &mut W, x: f64) -> std::io::Result<()> {
    put_number(w, false, x)
}

/// [`write_f64`] for every value: NaN and infinities, and zmij's exponent form with its point
/// placed as `{}` places it.
fn write_f64_general<W: Write>(w: &mut W, x: f64) -> std::io::Result<()> {
    if !x.is_finite() {
        return w.write_all(if x.is_nan() {
            b"NaN"
        } else if x > 0.0 {
            b"inf"
        } else {
            b"-inf"
        });
    }
    let mut b = zmij::Buffer::new();
    let z = b.format_finite(x).as_bytes();
    let (neg, z) = match z.split_first() {
        Some((b'-', rest)) => (true, rest),
        _ => (false, z),
    };
    // zmij writes `int[.frac][e±exp]`. Gather the digits of int ++ frac; the point sits after
    // `int.len() + exp` of them.
    let (mant, exp) = match z.iter().position(|&c| c == b'e') {
        Some(i) => (&z[..i], parse_exp(&z[i + 1..])),
        None => (z, 0),
    };
    let mut digits = [0u8; 40];
    let mut n = 0usize;
    let mut point: Option<usize> = None;
    for &c in mant {
        if c == b'.' {
            point = Some(n);
        } else if n < digits.len() {
            digits[n] = c;
            n += 1;
        } else {
            // Longer than zmij ever writes: let core::fmt do it.
            return write!(w, "{x}");
        }
    }
    let mut point = point.unwrap_or(n) as i32 + exp;
    // Drop leading zeros (moving the point) and trailing zeros.
    let lead = digits[..n].iter().take_while(|&&c| c == b'0').count();
    let trail = digits[lead..n].iter().rev().take_while(|&&c| c == b'0').count();
    let sig = &digits[lead..n - trail];
    point -= lead as i32;
    if neg {
        w.write_all(b"-")?;
    }
    if sig.is_empty() {
        return w.write_all(b"0");
    }
    let len = sig.len() as i32;
    if point <= 0 {
        w.write_all(b"0.")?;
        w.write_all(&ZEROS[..(-point) as usize])?;
        w.write_all(sig)
    } else if point >= len {
        w.write_all(sig)?;
        w.write_all(&ZEROS[..(point - len) as usize])
    } else {
        let (a, b) = sig.split_at(point as usize);
        w.write_all(a)?;
        w.write_all(b".")?;
        w.write_all(b)
    }
}

/// The exponent of zmij's `e±NN`.
fn parse_exp(e: &[u8]) -> i32 {
    let (sign, digits) = match e.split_first() {
        Some((b'-', d)) => (-1, d),
        Some((b'+', d)) => (1, d),
        _ => (1, e),
    };
    sign * digits.iter().fold(0i32, |v, &c| v * 10 + i32::from(c - b'0'))
}

/// Writes `,` and the integer `x`.
#[inline]
fn put_int<W: Write>(w: &mut W, x: impl itoa::Integer) -> std::io::Result<()> {
    let mut b = itoa::Buffer::new();
    w.write_all(b",")?;
    w.write_all(b.format(x).as_bytes())
}

/// Writes `,` and `text`.
#[inline]
fn put_str<W: Write>(w: &mut W, text: &str) -> std::io::Result<()> {
    w.write_all(b",")?;
    w.write_all(text.as_bytes())
}

/// Writes one row (without newline).
pub fn write_row<W: Write, const N: usize>(w: &mut W, r: &TraceRow<N>) -> std::io::Result<()> {
    write_f64(w, r.t)?;
    for v in [&r.qr, &r.x.q, &r.e, &r.u] {
        for &x in v.iter() {
            put_f64(w, x)?;
        }
    }
    put_str(w, if r.diagnostics { r.law.as_str() } else { "" })?;
    for &x in r.x.qd.iter() {
        put_f64(w, x)?;
    }
    if r.diagnostics {
        for &x in r.s.iter() {
            put_f64(w, x)?;
        }
        for &k in &r.estimates.k_hat {
            put_f64(w, k)?;
        }
        for &b in &r.estimates.b_hat {
            put_f64(w, b)?;
        }
        put_str(w, branch_name(r.branch))?;
        put_int(w, u8::from(r.saturated))?;
    } else {
        // A controller without diagnostics: law, s, estimates, branch and saturated unknown.
        for _ in 0..N + 7 + 3 + 2 {
            w.write_all(b",")?;
        }
    }
    if let Some(x) = &r.run {
        put_str(w, fallback_name(x.fallback))?;
        put_str(w, miss_label(x))?;
        put_int(w, x.stale)?;
        put_int(w, x.duplicate)?;
        put_int(w, x.roundtrip_ns)?;
        put_int(w, x.lateness_ns)?;
        put_int(w, x.compute_ns)?;
    }
    if let Some(l) = &r.link {
        for &x in l.u_applied.iter() {
            put_f64(w, x)?;
        }
        match l.age {
            Some(a) => put_int(w, a)?,
            None => w.write_all(b",-1")?,
        }
        put_int(w, l.lost)?;
        put_int(w, l.discarded)?;
    }
    if let Some(d) = &r.d {
        for &x in d.iter() {
            put_f64(w, x)?;
        }
    }
    if let Some(m) = &r.measured {
        for &x in m.q.iter().chain(m.qd.iter()) {
            put_f64(w, x)?;
        }
    }
    Ok(())
}

/// Writes `trace.csv` for a whole trace.
pub fn write<const N: usize>(path: &Path, trace: &Trace<N>) -> Result<(), OutputError> {
    let file = std::fs::File::create(path).map_err(io_err(path))?;
    let mut w = std::io::BufWriter::new(file);
    let mut body = || -> std::io::Result<()> {
        let first = trace.rows.first();
        let link = if first.is_some_and(|r| r.link.is_some()) { link_header(N) } else { String::new() };
        let extra =
            super::robust::header(N, first.is_some_and(|r| r.d.is_some()), first.is_some_and(|r| r.measured.is_some()));
        writeln!(w, "{}{}{link}{extra}", header(N), if trace.has_run_columns { RUN_HEADER } else { "" })?;
        for r in &trace.rows {
            write_row(&mut w, r)?;
            writeln!(w)?;
        }
        w.flush()
    };
    body().map_err(io_err(path))
}

/// The branch of a `branch` column value ([`branch_name`]'s inverse; `fallback` is `None`).
pub fn parse_branch(s: &str) -> Option<Option<Branch>> {
    Some(match s {
        "first-tick" => Some(Branch::FirstTick),
        "otherwise" => Some(Branch::Otherwise),
        "switching" => Some(Branch::Switching),
        "boundary-layer" => Some(Branch::BoundaryLayer),
        "fallback" => None,
        _ => return None,
    })
}

/// Why a line of trace.csv does not parse ([`parse_row`]); fields count from 1.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RowError {
    /// The line has the wrong number of fields.
    #[error("{got} fields, expected {want}")]
    FieldCount {
        /// Fields on the line.
        got: usize,
        /// Fields of the header.
        want: usize,
    },
    /// A field that should be a number is not one.
    #[error("field {field}: `{text}`: {reason}")]
    Number {
        /// The field.
        field: usize,
        /// Its text.
        text: String,
        /// The parser's error.
        reason: NumberError,
    },
    /// The law field is neither `ch3` nor `ch4`.
    #[error("field {field}: unknown law `{text}` (expected `ch3` or `ch4`)")]
    Law {
        /// The field.
        field: usize,
        /// Its text.
        text: String,
    },
    /// An unknown branch name.
    #[error("field {field}: unknown branch `{text}`")]
    Branch {
        /// The field.
        field: usize,
        /// Its text.
        text: String,
    },
    /// An unknown fallback name.
    #[error("field {field}: unknown fallback `{text}`")]
    Fallback {
        /// The field.
        field: usize,
        /// Its text.
        text: String,
    },
    /// An unknown miss name.
    #[error("field {field}: unknown miss `{text}`")]
    Miss {
        /// The field.
        field: usize,
        /// Its text.
        text: String,
    },
}

/// Why a field is not the number it should be.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NumberError {
    /// Not a float.
    #[error(transparent)]
    Float(#[from] std::num::ParseFloatError),
    /// Not an integer.
    #[error(transparent)]
    Int(#[from] std::num::ParseIntError),
}

/// Field `i` (from 0) of `f` as a number.
fn number<T: std::str::FromStr>(f: &[&str], i: usize) -> Result<T, RowError>
where
    NumberError: From<T::Err>,
{
    f[i].parse::<T>().map_err(|e| RowError::Number { field: i + 1, text: f[i].to_string(), reason: e.into() })
}

/// Parses one line written by [`write_row`] (`run_columns`: with the columns of `run`;
/// `link`: with those of a `[link]`).
pub fn parse_row<const N: usize>(line: &str, dt: f64, run_columns: bool, link: bool) -> Result<TraceRow<N>, RowError> {
    use nalgebra::SVector;
    let f: Vec<&str> = line.split(',').collect();
    let cols = tsm_model::trace::Columns { dof: N, run: run_columns, link };
    let base = cols.link();
    let want = cols.count();
    if f.len() != want {
        return Err(RowError::FieldCount { got: f.len(), want });
    }
    let num = |i: usize| number::<f64>(&f, i);
    let int = |i: usize| number::<u64>(&f, i);
    let vec = |from: usize| -> Result<SVector<f64, N>, RowError> {
        let mut v = SVector::zeros();
        for j in 0..N {
            v[j] = num(from + j)?;
        }
        Ok(v)
    };
    let t = num(0)?;
    let law_at = cols.law();
    // A controller without diagnostics leaves the law's columns empty (docs/WIRE.md).
    let diagnostics = !f[law_at].is_empty();
    let law = if diagnostics {
        f[law_at].parse().map_err(|_| RowError::Law { field: law_at + 1, text: f[law_at].to_string() })?
    } else {
        LawId::default()
    };
    let est_at = cols.estimates();
    let mut k_hat = [0.0; 7];
    let mut b_hat = [0.0; 3];
    let br_at = cols.branch();
    let mut branch = None;
    if diagnostics {
        for (i, k) in k_hat.iter_mut().enumerate() {
            *k = num(est_at + i)?;
        }
        for (i, b) in b_hat.iter_mut().enumerate() {
            *b = num(est_at + 7 + i)?;
        }
        branch =
            parse_branch(f[br_at]).ok_or_else(|| RowError::Branch { field: br_at + 1, text: f[br_at].to_string() })?;
    }
    let run = if run_columns {
        let at = cols.run();
        let fallback = match f[at] {
            "none" => FallbackCode::NONE,
            "hold" => FallbackCode::HOLD,
            "zero" => FallbackCode::ZERO,
            "damping" => FallbackCode::DAMPING,
            o => return Err(RowError::Fallback { field: at + 1, text: o.to_string() }),
        };
        let (miss, skipped) = match f[at + 1] {
            "none" => (MissCode::NONE, false),
            "no-torque" => (MissCode::NO_TORQUE, false),
            "non-finite" => (MissCode::NON_FINITE, false),
            "skipped" => (MissCode::NO_TORQUE, true),
            o => return Err(RowError::Miss { field: at + 2, text: o.to_string() }),
        };
        Some(crate::simulate::RunColumns {
            fallback,
            miss,
            skipped,
            stale: int(at + 2)? as u32,
            duplicate: int(at + 3)? as u32,
            roundtrip_ns: int(at + 4)?,
            lateness_ns: int(at + 5)?,
            compute_ns: int(at + 6)?,
        })
    } else {
        None
    };
    let link = if link {
        let age = number::<i64>(&f, base + N)?;
        Some(crate::simulate::LinkColumns {
            u_applied: vec(base)?,
            age: u32::try_from(age).ok(),
            lost: int(base + N + 1)? as u32,
            discarded: int(base + N + 2)? as u32,
        })
    } else {
        None
    };
    Ok(TraceRow {
        tick: (t / dt).round() as u64,
        t,
        qr: vec(1)?,
        x: plant_proc::JointState { q: vec(1 + N)?, qd: vec(law_at + 1)? },
        e: vec(1 + 2 * N)?,
        u: vec(1 + 3 * N)?,
        law,
        s: if diagnostics { vec(law_at + 1 + N)? } else { SVector::zeros() },
        branch,
        saturated: f[br_at + 1] == "1",
        estimates: controller_proc::Estimates { k_hat, b_hat },
        run,
        diagnostics,
        link,
        d: None,
        measured: None,
    })
}

#[cfg(test)]
mod tests {
    /// A RowBuf holds exactly what a Vec gets from the same writes, for every length the
    /// fixed-size copies treat apart, and grows past its room.
    #[test]
    fn a_row_buffer_writes_what_a_vec_writes() {
        use std::io::Write as _;
        let mut row = super::RowBuf::for_joints(1);
        let mut vec = Vec::new();
        let text: Vec<u8> = (0..200u8).map(|k| b'a' + k % 26).collect();
        for n in (0..=40).chain([100, 200]) {
            row.write_all(&text[..n]).unwrap();
            vec.write_all(&text[..n]).unwrap();
            assert_eq!(row.as_bytes(), vec.as_slice(), "after a write of {n}");
        }
        for _ in 0..100 {
            row.write_all(&text[..31]).unwrap();
            vec.write_all(&text[..31]).unwrap();
        }
        assert_eq!(row.as_bytes(), vec.as_slice(), "past the first room");
        row.clear();
        assert!(row.as_bytes().is_empty());
    }

    use super::{put_f64, write_f64, write_f64_general};

    fn ours(x: f64) -> String {
        let mut v = Vec::new();
        write_f64(&mut v, x).unwrap();
        String::from_utf8(v).unwrap()
    }

    /// `write_f64` writes what `format!("{}")` writes, byte for byte, but for the last digit of
    /// an exact tie between the two shortest candidates: the edge cases, every power of ten and of
    /// two an f64 has, and a million values from a fixed-seed generator over all bit patterns
    /// (NaN payloads aside) and over the ranges a trace holds.
    #[test]
    fn write_f64_is_byte_for_byte_display() {
        let mut cases = vec![
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.1 + 0.2,
            1e-7,
            1.5e16,
            1e15,
            9.999e14,
            123456.789,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MAX,
            f64::MIN,
            f64::MIN_POSITIVE,
            f64::EPSILON,
            5e-324,
            -5e-324,
            f64::from_bits(0x000F_FFFF_FFFF_FFFF),
            0.001,
            0.01,
            100.0,
            1e21,
            1e22,
            1e23,
            0.000123,
            1.0 / 3.0,
        ];
        for e in -330..=310 {
            cases.push(10f64.powi(e));
            cases.push(-(10f64.powi(e)) * 1.5);
        }
        for e in -1074..=1023 {
            cases.push(2f64.powi(e));
        }
        let mut state = 0x9E37_79B9_7F4A_7C15_u64;
        let mut next = || {
            // splitmix64
            state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        };
        for _ in 0..500_000 {
            let x = f64::from_bits(next());
            if !x.is_nan() {
                cases.push(x);
            }
            // Trace-like magnitudes: angles, errors, torques, estimates, times.
            let u = (next() >> 11) as f64 / (1u64 << 53) as f64;
            let scale = 10f64.powi((next() % 12) as i32 - 8);
            cases.push((u - 0.5) * scale);
        }
        for k in 0..100_000u64 {
            cases.push(k as f64 * 0.001);
            cases.push(k as f64 * 1e-4);
        }
        let (mut ties, n, mut plain) = (0usize, cases.len(), 0usize);
        for x in cases {
            let (a, b) = (ours(x), format!("{x}"));
            // The one-write plain path and the general path agree everywhere (so the general
            // path is checked on the plain values too), and so does the `,`-led put_f64.
            let mut general = Vec::new();
            write_f64_general(&mut general, x).unwrap();
            assert_eq!(a.as_bytes(), &general[..], "{x:e}: the plain path against the general");
            let mut led = Vec::new();
            put_f64(&mut led, x).unwrap();
            assert_eq!(&led[1..], a.as_bytes(), "{x:e}");
            assert_eq!(led[0], b',');
            plain += usize::from(x.is_finite() && !zmij::Buffer::new().format_finite(x).contains('e'));
            if a == b {
                continue;
            }
            // Allowed only on an exact tie between two shortest candidates (e.g. 2^-25 =
            // 2.98023223876953125e-8, or 928283893830342.25): zmij rounds it to even, core::fmt
            // up. Both parse back to the same bits.
            let exact = format!("{:.40e}", x.abs());
            let (mant, _) = exact.split_once('e').unwrap();
            let digits: Vec<u8> = mant.bytes().filter(u8::is_ascii_digit).collect();
            // The candidates' significant digits: k of them; the exact value has one more, a 5.
            let sig: Vec<u8> = b.bytes().filter(u8::is_ascii_digit).skip_while(|&d| d == b'0').collect();
            let k = sig.len() - sig.iter().rev().take_while(|&&d| d == b'0').count();
            let tie = digits[k] == b'5' && digits[k + 1..].iter().all(|&d| d == b'0');
            assert!(tie, "{a} against {b} (bits {:#018x}) and not a tie: {exact}", x.to_bits());
            assert_eq!(a.parse::<f64>().unwrap().to_bits(), x.to_bits(), "{a}");
            assert_eq!(a.len(), b.len(), "{a} against {b}");
            ties += 1;
        }
        // 138 of about 2.3 million here, most of them powers of two.
        assert!(ties * 1000 < n, "{ties} ties of {n}");
        // Both paths were taken, many times each.
        assert!(plain > n / 4 && n - plain > n / 4, "{plain} plain of {n}");
    }
}
