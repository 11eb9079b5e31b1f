//! `supervisor sweep`: the grid, its margins, determinism and input validation.

use crate::common;

use common::{check, refused_like, root, supervisor, tmp};

/// Equal up to the last bit serde_json's default float parser may lose (it is not correctly
/// rounded without its `float_roundtrip` feature); sweep.csv itself round-trips.
fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 4.0 * f64::EPSILON * a.abs().max(b.abs())
}

fn sweep(out: &std::path::Path, extra: &[&str]) -> std::process::Output {
    let mut c = supervisor();
    c.args(["sweep", "--quiet", "--scenario"]).arg(root().join("scenarios/sweeps/thesis_bl.toml"));
    c.arg("--out").arg(out).args(extra);
    c.output().unwrap()
}

/// The rows of sweep.csv as (header, rows of fields).
fn csv(dir: &std::path::Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(dir.join("sweep.csv")).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(str::to_string).collect();
    (header, lines.map(|l| l.split(',').map(str::to_string).collect()).collect())
}

#[test]
fn two_laws_by_five_delays_give_ten_rows_the_margins_they_imply_and_the_same_files_twice() {
    let _g = common::shared();
    let dir = tmp("sweep-grid");
    let vary = ["--vary", "link.delay_us=0:80000:20000", "--vary", "law=ch3,ch4"];
    let (a, b) = (dir.join("a"), dir.join("b"));
    let o = sweep(&a, &[&vary[..], &["--jobs", "2"]].concat());
    check(&o, "sweep a");
    let o = sweep(&b, &[&vary[..], &["--jobs", "1"]].concat());
    check(&o, "sweep b");
    for f in ["sweep.csv", "sweep.json"] {
        assert_eq!(std::fs::read(a.join(f)).unwrap(), std::fs::read(b.join(f)).unwrap(), "{f} differs");
    }
    for f in ["max_e_norm_after_2s.png", "rms_e.png", "p99_abs_u.png", "chatter.png"] {
        assert!(a.join("figures").join(f).is_file(), "{f}");
    }

    let (header, rows) = csv(&a);
    assert_eq!(rows.len(), 10);
    assert_eq!(&header[..2], ["link.delay_us", "law"]);
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let (err, outcome) = (col("max_e_norm_after_2s"), col("outcome"));
    let report = common::sweep_report(&a);
    assert_eq!(report.margin_key.as_deref(), Some("link.delay_us"));
    assert_eq!(report.margins.len(), 2);
    for (m, law) in report.margins.iter().zip(["ch3", "ch4"]) {
        assert_eq!(m.others[0], ("law".to_string(), law.to_string()));
        // The margins the rows imply: tolerance 10x the zero-delay error; the largest delay up
        // to which every row is ok and within it; the smallest delay that diverged.
        let mine: Vec<&Vec<String>> = rows.iter().filter(|r| r[1] == law).collect();
        assert_eq!(mine.len(), 5);
        let zero: f64 = mine[0][err].parse().unwrap();
        assert_eq!(mine[0][0], "0");
        let tol = 10.0 * zero;
        assert!(close(m.tolerance_rad.unwrap(), tol), "{law}: {:?} vs {tol}", m.tolerance_rad);
        let mut largest = None;
        for r in &mine {
            let e: f64 = r[err].parse().unwrap_or(f64::INFINITY);
            if r[outcome] != "ok" || e > tol {
                break;
            }
            largest = Some(r[0].parse::<f64>().unwrap());
        }
        let diverged = mine.iter().find(|r| r[outcome] == "diverged").map(|r| r[0].parse::<f64>().unwrap());
        assert_eq!(m.largest_within_tolerance, largest, "{law}");
        assert_eq!(m.smallest_diverged, diverged, "{law}");
        eprintln!("{law}: tolerance {tol:e} rad, within up to {largest:?} µs, diverges from {diverged:?} µs");
    }
    // An absolute tolerance is used as given.
    let c = dir.join("c");
    check(&sweep(&c, &[&vary[..], &["--tolerance-rad", "0.05", "--no-figures"]].concat()), "sweep c");
    let report = common::sweep_report(&c);
    assert_eq!(report.margins[0].tolerance_rad, Some(0.05));
    assert_eq!(report.margins[0].tolerance_basis, supervisor::sweep::margins::ToleranceBasis::Absolute);
}

#[test]
fn the_zero_delay_case_of_a_sweep_is_the_thesis_case() {
    let _g = common::shared();
    // Row `link.delay_us = 0, law = ch3` is fig3_26: its metrics equal simulate's summary.
    let dir = tmp("sweep-zero");
    check(&sweep(&dir.join("s"), &["--vary", "link.delay_us=0", "--vary", "law=ch3", "--keep-traces"]), "sweep");
    common::simulate(&root().join("scenarios/thesis/fig3_26.toml"), &dir.join("sim"), &[]);
    let a = common::summary(&dir.join("s/cases/0000"));
    let b = common::summary(&dir.join("sim"));
    assert_eq!(a["max_abs_error_after_2s"], b["max_abs_error_after_2s"]);
    let (header, rows) = csv(&dir.join("s"));
    for j in 0..2 {
        let e = header.iter().position(|h| *h == format!("max_abs_e{}_after_2s", j + 1)).unwrap();
        let (mine, theirs) = (rows[0][e].parse::<f64>().unwrap(), b["max_abs_error_after_2s"][j].as_f64().unwrap());
        assert!(close(mine, theirs), "{mine} vs {theirs}");
    }
}

#[test]
fn bad_input_exits_2_with_a_clear_message_before_any_case_runs() {
    let _g = common::shared();
    let dir = tmp("sweep-bad");
    // The message, exactly (`…` ends one whose rest is serde's list of the section's fields).
    let file = root().join("scenarios/sweeps/thesis_bl.toml");
    let file = file.display();
    let unknown_field =
        format!("error: case law=ch3 link.dely_us=0: {file}: key `link.dely_us`: unknown field `dely_us`, …");
    let not_a_float =
        format!("error: case law=ch3 link.delay_us=abc: {file}: key `link.delay_us`: invalid type: string \"abc\", expected f64");
    let unknown_law = format!("error: case law=ch5: {file}: key `law`: unknown variant `ch5`, expected `ch3` or `ch4`");
    for (i, (varies, message)) in [
        (&["law=ch3,ch4", "link.dely_us=0,10"][..], unknown_field.as_str()),
        (&["law=ch3,ch4", "link.delay_us=10:0:1"], "error: --vary link.delay_us=10:0:1: empty range: 10 to 0 by 1"),
        (&["law=ch3,ch4", "link.delay_us=0:10:0"], "error: --vary link.delay_us=0:10:0: the range's step is 0"),
        (&["law=ch3,ch4", "link.delay_us=0,abc"], not_a_float.as_str()),
        (&["law=ch3,ch4", "ch3.delta=0:x:1"], "error: --vary ch3.delta=0:x:1: the range's stop `x` is not a number"),
        (
            &["law=ch3,ch4", "realtime.rate=fast"],
            "error: --vary realtime.rate=fast: the rate `fast` is not a number > 0 (Hz)",
        ),
        (&["law=ch3,ch4", "law=ch3,ch5"], "error: --vary law=ch3,ch5: `law` is varied twice"),
        (&["law=ch3,ch5"], unknown_law.as_str()),
    ]
    .into_iter()
    .enumerate()
    {
        let out = dir.join(format!("o{i}"));
        let args: Vec<&str> = varies.iter().flat_map(|v| ["--vary", v]).collect();
        let o = sweep(&out, &args);
        refused_like(&o, message);
        assert!(!out.join("sweep.csv").exists(), "{varies:?}: a case ran");
    }
    let o = sweep(&dir.join("j"), &["--vary", "law=ch3", "--jobs", "0"]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(String::from_utf8_lossy(&o.stderr).trim_end(), "error: --jobs: must be at least 1");
}
