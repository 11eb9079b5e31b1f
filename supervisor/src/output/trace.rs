//! `trace.csv`: one header line, one row per tick.
//!
//! The first ten columns are fixed by the contract: `t,qr1,qr2,q1,q2,e1,e2,u1,u2,law`. tsm-rt
//! adds `qd1,qd2` (joint velocities), `s1,s2` (sliding variable of the active law),
//! `k1..k7` and `b0..b2` (both laws' estimates after the tick's adaptation), `branch`
//! (`first-tick`, `otherwise`, `switching`, `boundary-layer`) and `saturated` (0/1).
//! Numbers are printed with Rust's `{}` for f64, which round-trips.

use std::io::Write;
use std::path::Path;

use controller_proc::law::Branch;

use super::{io_err, OutputError};
use crate::simulate::{Trace, TraceRow};

/// The header line (without newline) of the columns written by [`write_row`].
pub const HEADER: &str = "t,qr1,qr2,q1,q2,e1,e2,u1,u2,law,qd1,qd2,s1,s2,k1,k2,k3,k4,k5,k6,k7,b0,b1,b2,branch,saturated";

/// The name of a branch in the `branch` column.
pub fn branch_name(b: Branch) -> &'static str {
    match b {
        Branch::FirstTick => "first-tick",
        Branch::Otherwise => "otherwise",
        Branch::Switching => "switching",
        Branch::BoundaryLayer => "boundary-layer",
    }
}

/// Writes one row (without newline).
pub fn write_row<W: Write>(w: &mut W, r: &TraceRow) -> std::io::Result<()> {
    write!(
        w,
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        r.t,
        r.qr[0],
        r.qr[1],
        r.x.q[0],
        r.x.q[1],
        r.e[0],
        r.e[1],
        r.u[0],
        r.u[1],
        r.law,
        r.x.qd[0],
        r.x.qd[1],
        r.s[0],
        r.s[1]
    )?;
    for k in &r.estimates.k_hat {
        write!(w, ",{k}")?;
    }
    for b in &r.estimates.b_hat {
        write!(w, ",{b}")?;
    }
    write!(w, ",{},{}", branch_name(r.branch), u8::from(r.saturated))
}

/// Writes `trace.csv` for a whole trace.
pub fn write(path: &Path, trace: &Trace) -> Result<(), OutputError> {
    let file = std::fs::File::create(path).map_err(io_err(path))?;
    let mut w = std::io::BufWriter::new(file);
    let mut body = || -> std::io::Result<()> {
        writeln!(w, "{HEADER}")?;
        for r in &trace.rows {
            write_row(&mut w, r)?;
            writeln!(w)?;
        }
        w.flush()
    };
    body().map_err(io_err(path))
}
