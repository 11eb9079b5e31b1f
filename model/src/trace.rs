//! `trace.csv`'s row schema: where each group of columns sits in a row for an arm of `dof`
//! joints, with or without the columns `supervisor run` adds and those of a `[link]`, and a
//! reader of the timing columns of a `supervisor run` row.
//!
//! A row is `t, qr1..qrN, q1..qN, e1..eN, u1..uN, law, qd1..qdN, s1..sN, k1..k7, b0..b2,
//! branch, saturated`; `supervisor run` adds `fallback, miss, stale, duplicate, roundtrip_ns,
//! lateness_ns, compute_ns`; a `[link]` adds `ua1..uaN, age, lost, discarded`. The
//! supervisor writes and parses whole rows; [`Columns`] is where both agree on the offsets.

use std::num::{ParseFloatError, ParseIntError};

/// Columns of the adaptive laws' estimates: `k1..k7`, `b0..b2`.
pub const ESTIMATE_COLUMNS: usize = 7 + 3;
/// Columns `supervisor run` adds: `fallback, miss, stale, duplicate, roundtrip_ns,
/// lateness_ns, compute_ns`.
pub const RUN_COLUMNS: usize = 7;
/// Columns a `[link]` adds besides `ua1..uaN`: `age, lost, discarded`.
pub const LINK_EXTRA_COLUMNS: usize = 3;

/// The column layout of one trace.csv: 0-based indices of each group's first column.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Columns {
    /// Joints of the arm.
    pub dof: usize,
    /// With the columns of `supervisor run`.
    pub run: bool,
    /// With the columns of a `[link]`.
    pub link: bool,
}

impl Columns {
    /// `law`, after `t` and `qr`, `q`, `e`, `u`.
    pub const fn law(&self) -> usize {
        1 + 4 * self.dof
    }

    /// `qd1`, right after `law`.
    pub const fn qd(&self) -> usize {
        self.law() + 1
    }

    /// `s1`, after `qd`.
    pub const fn s(&self) -> usize {
        self.qd() + self.dof
    }

    /// `k1`, the first of the [`ESTIMATE_COLUMNS`].
    pub const fn estimates(&self) -> usize {
        self.s() + self.dof
    }

    /// `branch`, followed by `saturated`.
    pub const fn branch(&self) -> usize {
        self.estimates() + ESTIMATE_COLUMNS
    }

    /// `fallback`, the first of the [`RUN_COLUMNS`] (where they are present).
    pub const fn run(&self) -> usize {
        self.branch() + 2
    }

    /// `ua1`, the first column of a `[link]` (where they are present).
    pub const fn link(&self) -> usize {
        self.run() + if self.run { RUN_COLUMNS } else { 0 }
    }

    /// Columns in a row.
    pub const fn count(&self) -> usize {
        self.link() + if self.link { self.dof + LINK_EXTRA_COLUMNS } else { 0 }
    }
}

/// The timing of one tick of a `supervisor run` row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunTiming {
    /// The tick, `round(t / dt)`.
    pub tick: u64,
    /// State published → torque received, ns (0: no torque this tick).
    pub roundtrip_ns: u64,
    /// Wake-up − due time, ns.
    pub lateness_ns: u64,
    /// The law's step, ns.
    pub compute_ns: u64,
}

/// Why a row could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RowError {
    /// The row has the wrong number of fields for its layout.
    #[error("{got} fields, expected {want}")]
    Fields {
        /// Fields in the row.
        got: usize,
        /// Fields of the layout.
        want: usize,
    },
    /// The layout has no `supervisor run` columns to read.
    #[error("no run columns")]
    NoRunColumns,
    /// A field is not a number.
    #[error("field {field}: `{text}`: {source}")]
    Number {
        /// 1-based field number.
        field: usize,
        /// Its text.
        text: String,
        /// The parse error.
        source: ParseFloatError,
    },
    /// A field is not a non-negative integer.
    #[error("field {field}: `{text}`: {source}")]
    Integer {
        /// 1-based field number.
        field: usize,
        /// Its text.
        text: String,
        /// The parse error.
        source: ParseIntError,
    },
}

/// Reads `t` and the `roundtrip_ns`, `lateness_ns` and `compute_ns` columns of `line`, a row
/// of layout `cols` (which must have the run columns), written at step `dt`.
pub fn run_timing(line: &str, cols: Columns, dt: f64) -> Result<RunTiming, RowError> {
    if !cols.run {
        return Err(RowError::NoRunColumns);
    }
    let f: Vec<&str> = line.split(',').collect();
    let want = cols.count();
    if f.len() != want {
        return Err(RowError::Fields { got: f.len(), want });
    }
    let int = |i: usize| {
        f[i].parse::<u64>().map_err(|source| RowError::Integer { field: i + 1, text: f[i].to_string(), source })
    };
    let t = f[0].parse::<f64>().map_err(|source| RowError::Number { field: 1, text: f[0].to_string(), source })?;
    let at = cols.run();
    Ok(RunTiming {
        tick: (t / dt).round() as u64,
        roundtrip_ns: int(at + 4)?,
        lateness_ns: int(at + 5)?,
        compute_ns: int(at + 6)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The header `supervisor run` writes for two joints (with a `[link]`), split into names.
    const HEADER_2: &str =
        "t,qr1,qr2,q1,q2,e1,e2,u1,u2,law,qd1,qd2,s1,s2,k1,k2,k3,k4,k5,k6,k7,b0,b1,b2,branch,saturated,\
fallback,miss,stale,duplicate,roundtrip_ns,lateness_ns,compute_ns,ua1,ua2,age,lost,discarded";

    #[test]
    fn the_offsets_name_the_columns_of_the_header() {
        let names: Vec<&str> = HEADER_2.split(',').collect();
        let c = Columns { dof: 2, run: true, link: true };
        assert_eq!(c.count(), names.len());
        for (at, name) in [
            (c.law(), "law"),
            (c.qd(), "qd1"),
            (c.s(), "s1"),
            (c.estimates(), "k1"),
            (c.branch(), "branch"),
            (c.run(), "fallback"),
            (c.run() + 5, "lateness_ns"),
            (c.link(), "ua1"),
        ] {
            assert_eq!(names[at], name);
        }
        // Without the run and link columns: the contract's ten, then tsm-rt's own.
        assert_eq!(Columns { dof: 2, run: false, link: false }.count(), 26);
        assert_eq!(Columns { dof: 7, run: true, link: false }.count(), 1 + 6 * 7 + 1 + 10 + 2 + 7);
    }

    #[test]
    fn a_run_row_gives_its_timing() {
        let c = Columns { dof: 1, run: true, link: false };
        let row = "0.003,0,0,0,0,pd,0,0,1,2,3,4,5,6,7,8,9,10,otherwise,0,none,none,0,0,41000,1200,900";
        assert_eq!(
            run_timing(row, c, 0.001),
            Ok(RunTiming { tick: 3, roundtrip_ns: 41_000, lateness_ns: 1200, compute_ns: 900 })
        );
        assert_eq!(run_timing("0.001,1", c, 0.001), Err(RowError::Fields { got: 2, want: 27 }));
        let bad = row.replace(",1200,", ",-1,");
        assert!(matches!(run_timing(&bad, c, 0.001), Err(RowError::Integer { field: 26, .. })), "{bad}");
        assert_eq!(run_timing(row, Columns { run: false, ..c }, 0.001), Err(RowError::NoRunColumns));
    }
}
