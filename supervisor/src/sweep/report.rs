//! A sweep's outputs: `sweep.csv`, `sweep.json`, `figures/*.png` and the terminal table.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use plotters::prelude::*;
use serde::{Deserialize, Serialize};

use super::grid::Axis;
use super::margins::Margin;
use super::metrics::{CaseMetrics, Outcome};
use crate::output::{io_err, OutputError};

/// `sweep.json`; it reads back with serde as well.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepReport {
    /// The scenario file as given.
    pub scenario: String,
    /// `simulate`, `lockstep` or `realtime`.
    pub mode: String,
    /// The varied keys, in `--vary` order.
    pub keys: Vec<String>,
    /// Every case, in grid order (the last key varying fastest).
    pub cases: Vec<CaseReport>,
    /// The margin key, if there is a numeric one.
    pub margin_key: Option<String>,
    /// One margin per combination of the other keys.
    pub margins: Vec<Margin>,
}

/// One case of `sweep.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseReport {
    /// Its index (the directory under `cases/` with `--keep-traces`).
    pub index: usize,
    /// (key, value) for every varied key.
    pub values: Vec<(String, String)>,
    /// Its metrics.
    pub metrics: CaseMetrics,
}

fn opt(v: Option<f64>) -> String {
    v.map_or(String::new(), |x| format!("{x}"))
}

/// sweep.csv: one row per case, the varied keys then the metrics.
pub fn csv(report: &SweepReport, dof: usize, realtime: bool) -> String {
    let mut s = report.keys.join(",");
    for j in 1..=dof {
        let _ = write!(s, ",max_abs_e{j}_after_2s");
    }
    s.push_str(",max_e_norm_after_2s,rms_e,p99_abs_u,chatter,settling_time_s,deadline_misses,ticks,outcome");
    if realtime {
        s.push_str(",roundtrip_p50_ns,roundtrip_p99_ns,roundtrip_max_ns");
    }
    s.push('\n');
    for c in &report.cases {
        let m = &c.metrics;
        let vals: Vec<&str> = c.values.iter().map(|(_, v)| v.as_str()).collect();
        // A value with a comma (an array) is quoted.
        let vals: Vec<String> = vals
            .iter()
            .map(|v| if v.contains(',') { format!("\"{}\"", v.replace('"', "\"\"")) } else { v.to_string() })
            .collect();
        s.push_str(&vals.join(","));
        for j in 0..dof {
            let _ = write!(s, ",{}", opt(m.max_abs_e_after_2s.as_ref().map(|v| v[j])));
        }
        let _ = write!(
            s,
            ",{},{},{},{},{},{},{},{}",
            opt(m.max_e_norm_after_2s),
            m.rms_e,
            opt(m.p99_abs_u),
            opt(m.chatter),
            opt(m.settling_time_s),
            m.deadline_misses,
            m.ticks,
            m.outcome.as_str()
        );
        if realtime {
            match m.roundtrip_ns {
                Some(r) => {
                    let _ = write!(s, ",{},{},{}", r.p50, r.p99, r.max);
                }
                None => s.push_str(",,,"),
            }
        }
        s.push('\n');
    }
    s
}

/// The terminal table of the margins.
pub fn table(report: &SweepReport) -> String {
    let Some(key) = &report.margin_key else {
        return "no numeric key: no margins\n".into();
    };
    let mut s = format!("margins over {key}:\n");
    let rows: Vec<[String; 5]> = report
        .margins
        .iter()
        .map(|m| {
            let others = if m.others.is_empty() {
                "(all)".to_string()
            } else {
                m.others.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join(" ")
            };
            let basis = match m.tolerance_basis {
                super::margins::ToleranceBasis::Absolute => "abs",
                super::margins::ToleranceBasis::TenTimesZero => "10x@0",
                super::margins::ToleranceBasis::TenTimesSmallest => "10x@min",
                super::margins::ToleranceBasis::Undefined => "-",
            };
            [
                others,
                m.reference_error_rad.map_or("-".into(), |e| format!("{e:.3e}")),
                m.tolerance_rad.map_or("-".into(), |t| format!("{t:.3e} ({basis})")),
                m.largest_within_tolerance.map_or("none".into(), |v| format!("{v}")),
                m.smallest_diverged.map_or("none".into(), |v| format!("{v}")),
            ]
        })
        .collect();
    let head = ["case", "error at ref (rad)", "tolerance (rad)", "largest within", "smallest diverged"];
    let mut w = head.map(str::len);
    for r in &rows {
        for (w, c) in w.iter_mut().zip(r) {
            *w = (*w).max(c.chars().count());
        }
    }
    let line = |cells: [&str; 5]| {
        let mut l = String::from(" ");
        for (c, w) in cells.iter().zip(w) {
            let _ = write!(l, " {c:<w$} ");
        }
        l.trim_end().to_string() + "\n"
    };
    s.push_str(&line(head));
    for r in &rows {
        s.push_str(&line([&r[0], &r[1], &r[2], &r[3], &r[4]]));
    }
    s
}

const COLORS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// One figure per metric against the first varied key, one curve per combination of the
/// others, log y axis (diverged cases, and points ≤ 0 or not finite, are left out: the table
/// and sweep.csv give where the runs diverge). Returns the files written, relative to the
/// sweep's output directory (`figures/NAME.png`).
pub fn figures(
    dir: &Path,
    axes: &[Axis],
    cases: &[Vec<usize>],
    report: &SweepReport,
    realtime: bool,
) -> Result<Vec<PathBuf>, OutputError> {
    crate::output::figures::register_font();
    crate::output::create_dir(dir)?;
    type Pick = fn(&CaseMetrics) -> Option<f64>;
    let mut metrics: Vec<(&str, &str, Pick)> = vec![
        ("max_e_norm_after_2s", "max ‖e‖ after 2 s (rad)", |m| m.max_e_norm_after_2s),
        ("rms_e", "RMS ‖e‖ (rad)", |m| Some(m.rms_e)),
        ("p99_abs_u", "p99 ‖u‖∞ after 2 s (N·m)", |m| m.p99_abs_u),
        ("chatter", "mean ‖Δu‖∞ after 2 s (N·m/tick)", |m| m.chatter),
        ("settling_time_s", "settling time (s)", |m| m.settling_time_s),
    ];
    if realtime {
        metrics.push(("deadline_misses", "deadline misses", |m| Some(m.deadline_misses as f64)));
        metrics.push(("roundtrip_p99_ns", "round trip p99 (ns)", |m| m.roundtrip_ns.map(|r| r.p99 as f64)));
    }
    let x_axis = &axes[0];
    let x_of = |c: &[usize]| x_axis.numbers[c[0]].unwrap_or(c[0] as f64);
    // Curves: the combinations of the other keys, in order of first appearance.
    let mut curves: Vec<(Vec<usize>, String)> = Vec::new();
    for c in cases {
        let others = c[1..].to_vec();
        if !curves.iter().any(|(o, _)| *o == others) {
            let label = axes[1..]
                .iter()
                .zip(&others)
                .map(|(a, &i)| format!("{}={}", a.key, a.values[i]))
                .collect::<Vec<_>>()
                .join(" ");
            curves.push((others, if label.is_empty() { "cases".into() } else { label }));
        }
    }
    let mut written = Vec::new();
    for (name, y_desc, pick) in metrics {
        let series: Vec<(String, Vec<(f64, f64)>)> = curves
            .iter()
            .map(|(others, label)| {
                let mut pts: Vec<(f64, f64)> = cases
                    .iter()
                    .zip(&report.cases)
                    .filter(|(c, r)| c[1..] == others[..] && r.metrics.outcome != Outcome::Diverged)
                    .filter_map(|(c, r)| pick(&r.metrics).filter(|y| y.is_finite() && *y > 0.0).map(|y| (x_of(c), y)))
                    .collect();
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                (label.clone(), pts)
            })
            .collect();
        let all: Vec<(f64, f64)> = series.iter().flat_map(|(_, p)| p.iter().copied()).collect();
        if all.is_empty() {
            continue;
        }
        let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for &(x, y) in &all {
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
        }
        if x1 <= x0 {
            (x0, x1) = (x0 - 1.0, x1 + 1.0);
        }
        if y1 <= y0 * 1.01 {
            (y0, y1) = (y0 / 2.0, y1 * 2.0);
        }
        let path = dir.join(format!("{name}.png"));
        let err = |e: &dyn std::fmt::Display| OutputError::Figure { path: path.clone(), reason: e.to_string() };
        {
            let root = BitMapBackend::new(&path, (900, 600)).into_drawing_area();
            root.fill(&WHITE).map_err(|e| err(&e))?;
            let mut chart = ChartBuilder::on(&root)
                .caption(format!("{}: {y_desc} against {}", report.scenario_name(), x_axis.key), ("sans-serif", 20))
                .margin(15)
                .x_label_area_size(45)
                .y_label_area_size(90)
                .build_cartesian_2d(x0..x1, (y0 / 1.2..y1 * 1.2).log_scale())
                .map_err(|e| err(&e))?;
            chart
                .configure_mesh()
                .x_desc(x_axis.key.as_str())
                .y_desc(y_desc)
                .label_style(("sans-serif", 15))
                .y_label_formatter(&|y| format!("{y:.1e}"))
                .draw()
                .map_err(|e| err(&e))?;
            for (i, (label, pts)) in series.iter().enumerate() {
                let color = COLORS[i % COLORS.len()];
                let style = ShapeStyle { color: color.to_rgba(), filled: true, stroke_width: 2 };
                chart
                    .draw_series(LineSeries::new(pts.iter().copied(), style))
                    .map_err(|e| err(&e))?
                    .label(label.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
                chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, style))).map_err(|e| err(&e))?;
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 14))
                .draw()
                .map_err(|e| err(&e))?;
            root.present().map_err(|e| err(&e))?;
        }
        written.push(Path::new("figures").join(format!("{name}.png")));
    }
    Ok(written)
}

impl SweepReport {
    /// The scenario's file stem, for captions.
    pub fn scenario_name(&self) -> String {
        Path::new(&self.scenario).file_stem().map_or(self.scenario.clone(), |s| s.to_string_lossy().into_owned())
    }

    /// Writes `sweep.csv` and `sweep.json` into `out`.
    pub fn write(&self, out: &Path, dof: usize, realtime: bool) -> Result<(), OutputError> {
        let p = out.join("sweep.csv");
        std::fs::write(&p, csv(self, dof, realtime)).map_err(io_err(&p))?;
        let p = out.join("sweep.json");
        let text =
            serde_json::to_string_pretty(self).map_err(|source| OutputError::Json { path: p.clone(), source })?;
        std::fs::write(&p, text + "\n").map_err(io_err(&p))
    }
}
