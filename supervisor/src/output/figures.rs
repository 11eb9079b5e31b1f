//! `figures/*.png`: plots in the thesis's manner (figures 3.8–4.49), one figure per quantity
//! and joint: output tracking (reference solid, robot dotted), position error, control input.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::prelude::*;
use plotters::style::FontStyle;

use super::OutputError;
use crate::simulate::Trace;

static FONT: Once = Once::new();

/// Registers the embedded DejaVu Sans as the plots' font (no system fonts needed).
pub(crate) fn register_font() {
    FONT.call_once(|| {
        // Registration fails only for a malformed font, which the embedded one is not.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    });
}

/// One curve of a figure.
struct Curve<'a> {
    label: &'a str,
    points: Vec<(f64, f64)>,
    dotted: bool,
    color: RGBColor,
}

/// The y-range of the curves, widened to `min_span` around their middle and padded by 5 %.
fn y_range(curves: &[Curve], min_span: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for c in curves {
        for &(_, y) in &c.points {
            if y.is_finite() {
                lo = lo.min(y);
                hi = hi.max(y);
            }
        }
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    if hi - lo < min_span {
        let mid = 0.5 * (hi + lo);
        lo = mid - 0.5 * min_span;
        hi = mid + 0.5 * min_span;
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

fn draw(
    path: &Path,
    caption: &str,
    y_label: &str,
    curves: &[Curve],
    t_end: f64,
    min_span: f64,
) -> Result<(), OutputError> {
    let err = |e: &dyn std::fmt::Display| OutputError::Figure { path: path.to_path_buf(), reason: e.to_string() };
    let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (lo, hi) = y_range(curves, min_span);
    let mut chart = ChartBuilder::on(&root)
        .caption(caption, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .build_cartesian_2d(0.0..t_end.max(1e-9), lo..hi)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("Time t (s)")
        .y_desc(y_label)
        .label_style(("sans-serif", 15))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(|e| err(&e))?;
    for c in curves {
        let style = ShapeStyle { color: c.color.to_rgba(), filled: false, stroke_width: 2 };
        if c.dotted {
            chart
                .draw_series(DashedLineSeries::new(c.points.iter().copied(), 2, 5, style))
                .map_err(|e| err(&e))?
                .label(c.label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 6, y), (x + 14, y)], style));
        } else {
            chart
                .draw_series(LineSeries::new(c.points.iter().copied(), style))
                .map_err(|e| err(&e))?
                .label(c.label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
        }
    }
    if curves.len() > 1 {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))
}

/// Draws three figures per joint into `dir` and returns their paths:
/// `tracking_joint{j}.png`, `error_joint{j}.png`, `torque_joint{j}.png` for j = 1..N.
pub fn write_all<const N: usize>(dir: &Path, trace: &Trace<N>, title: &str) -> Result<Vec<PathBuf>, OutputError> {
    register_font();
    super::create_dir(dir)?;
    let t_end = trace.rows.last().map_or(1.0, |r| r.t + trace.dt);
    let series = |f: &dyn Fn(&crate::simulate::TraceRow<N>) -> f64| -> Vec<(f64, f64)> {
        trace.rows.iter().map(|r| (r.t, f(r))).collect()
    };
    let mut written = Vec::new();
    for j in 0..N {
        let n = j + 1;
        let path = dir.join(format!("tracking_joint{n}.png"));
        let qr_label = format!("qr{n} (reference)");
        let q_label = format!("q{n} (robot)");
        draw(
            &path,
            &format!("{title}: output tracking of joint {n}"),
            &format!("The output tracking of joint {n} (rad)"),
            &[
                Curve { label: &qr_label, points: series(&|r| r.qr[j]), dotted: false, color: BLUE },
                Curve { label: &q_label, points: series(&|r| r.x.q[j]), dotted: true, color: RED },
            ],
            t_end,
            0.1,
        )?;
        written.push(path);

        let path = dir.join(format!("error_joint{n}.png"));
        draw(
            &path,
            &format!("{title}: position error of joint {n}"),
            &format!("The output tracking error of joint {n} (rad)"),
            &[Curve { label: "e", points: series(&|r| r.e[j]), dotted: false, color: BLUE }],
            t_end,
            0.002,
        )?;
        written.push(path);

        let path = dir.join(format!("torque_joint{n}.png"));
        draw(
            &path,
            &format!("{title}: control input of joint {n}"),
            &format!("The control input of joint {n} (Nm)"),
            &[Curve { label: "u", points: series(&|r| r.u[j]), dotted: false, color: BLUE }],
            t_end,
            1.0,
        )?;
        written.push(path);
    }
    Ok(written)
}
