//! `figures/*.png`: plots in the thesis's manner (figures 3.8–4.49), one figure per quantity
//! and joint: output tracking (reference solid, robot dotted), position error, control input;
//! and one overview per quantity with a panel per joint (`tracking.png`, `error.png`,
//! `torque.png`).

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

/// One chart (caption, y label, curves) on a drawing area.
struct Panel<'a> {
    caption: String,
    y_label: String,
    curves: Vec<Curve<'a>>,
    min_span: f64,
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
    draw_on(&root, path, caption, y_label, curves, t_end, min_span, 22)?;
    root.present().map_err(|e| err(&e))
}

/// One overview figure: the panels stacked, one per joint.
fn draw_panels(path: &Path, panels: &[Panel], t_end: f64) -> Result<(), OutputError> {
    let err = |e: &dyn std::fmt::Display| OutputError::Figure { path: path.to_path_buf(), reason: e.to_string() };
    let height = (260 * panels.len() as u32).max(600);
    let root = BitMapBackend::new(path, (900, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    for (area, p) in root.split_evenly((panels.len().max(1), 1)).iter().zip(panels) {
        draw_on(area, path, &p.caption, &p.y_label, &p.curves, t_end, p.min_span, 18)?;
    }
    root.present().map_err(|e| err(&e))
}

#[allow(clippy::too_many_arguments)]
fn draw_on(
    root: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
    path: &Path,
    caption: &str,
    y_label: &str,
    curves: &[Curve],
    t_end: f64,
    min_span: f64,
    caption_size: u32,
) -> Result<(), OutputError> {
    let err = |e: &dyn std::fmt::Display| OutputError::Figure { path: path.to_path_buf(), reason: e.to_string() };
    let (lo, hi) = y_range(curves, min_span);
    let mut chart = ChartBuilder::on(root)
        .caption(caption, ("sans-serif", caption_size))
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
    Ok(())
}

/// The points the figures are drawn from, in bounded memory: every row while the run has
/// fewer than 2 × [`FIGURE_BUCKETS`] ticks; beyond that, a min/max envelope of
/// [`FIGURE_BUCKETS`] to 2 × [`FIGURE_BUCKETS`] buckets of 2, 4, 8 … rows (each bucket is drawn
/// as its minimum and its maximum, so chattering and spikes stay visible).
#[derive(Debug, Clone)]
pub struct FigureData<const N: usize> {
    dt: f64,
    stride: u64,
    buckets: Vec<Bucket<N>>,
    t_end: f64,
}

/// Most buckets kept; at twice as many, neighbours merge and the stride doubles.
pub const FIGURE_BUCKETS: usize = 16_384;

/// Quantities per joint: reference, angle, error, torque.
const QUANTITIES: usize = 4;

#[derive(Debug, Clone, Copy)]
struct Bucket<const N: usize> {
    t0: f64,
    t1: f64,
    rows: u64,
    min: [[f64; N]; QUANTITIES],
    max: [[f64; N]; QUANTITIES],
}

impl<const N: usize> Bucket<N> {
    fn merge(&mut self, o: &Self) {
        self.t1 = o.t1;
        self.rows += o.rows;
        for q in 0..QUANTITIES {
            for j in 0..N {
                self.min[q][j] = self.min[q][j].min(o.min[q][j]);
                self.max[q][j] = self.max[q][j].max(o.max[q][j]);
            }
        }
    }
}

impl<const N: usize> FigureData<N> {
    /// Empty, for tick length `dt`.
    pub fn new(dt: f64) -> Self {
        Self { dt, stride: 1, buckets: Vec::with_capacity(2 * FIGURE_BUCKETS), t_end: 1.0 }
    }

    /// Adds one row.
    pub fn row(&mut self, r: &crate::simulate::TraceRow<N>) {
        let v = [r.qr.into(), r.x.q.into(), r.e.into(), r.u.into()];
        let b = Bucket { t0: r.t, t1: r.t, rows: 1, min: v, max: v };
        self.t_end = r.t + self.dt;
        match self.buckets.last_mut() {
            Some(last) if last.rows < self.stride => last.merge(&b),
            _ => self.buckets.push(b),
        }
        if self.buckets.len() >= 2 * FIGURE_BUCKETS {
            let old = std::mem::take(&mut self.buckets);
            for pair in old.chunks(2) {
                let mut m = pair[0];
                if let Some(o) = pair.get(1) {
                    m.merge(o);
                }
                self.buckets.push(m);
            }
            self.stride *= 2;
        }
    }

    /// Rows per bucket (1: every row is drawn).
    pub fn stride(&self) -> u64 {
        self.stride
    }

    fn series(&self, q: usize, j: usize) -> Vec<(f64, f64)> {
        let mut v = Vec::with_capacity(2 * self.buckets.len());
        for b in &self.buckets {
            if b.rows == 1 {
                v.push((b.t0, b.min[q][j]));
            } else {
                v.push((b.t0, b.min[q][j]));
                v.push((b.t1, b.max[q][j]));
            }
        }
        v
    }

    /// The data of a whole trace.
    pub fn of(trace: &Trace<N>) -> Self {
        let mut d = Self::new(trace.dt);
        for r in &trace.rows {
            d.row(r);
        }
        d
    }
}

/// Draws three figures per joint into `dir` and returns their paths:
/// `tracking_joint{j}.png`, `error_joint{j}.png`, `torque_joint{j}.png` for j = 1..N, then the
/// three overviews `tracking.png`, `error.png`, `torque.png` with one panel per joint.
pub fn write_all<const N: usize>(dir: &Path, trace: &Trace<N>, title: &str) -> Result<Vec<PathBuf>, OutputError> {
    write_data(dir, &FigureData::of(trace), title)
}

/// [`write_all`] from [`FigureData`].
pub fn write_data<const N: usize>(dir: &Path, data: &FigureData<N>, title: &str) -> Result<Vec<PathBuf>, OutputError> {
    register_font();
    super::create_dir(dir)?;
    let t_end = if data.buckets.is_empty() { 1.0 } else { data.t_end };
    let series = |q: usize, j: usize| data.series(q, j);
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
                Curve { label: &qr_label, points: series(0, j), dotted: false, color: BLUE },
                Curve { label: &q_label, points: series(1, j), dotted: true, color: RED },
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
            &[Curve { label: "e", points: series(2, j), dotted: false, color: BLUE }],
            t_end,
            0.002,
        )?;
        written.push(path);

        let path = dir.join(format!("torque_joint{n}.png"));
        draw(
            &path,
            &format!("{title}: control input of joint {n}"),
            &format!("The control input of joint {n} (Nm)"),
            &[Curve { label: "u", points: series(3, j), dotted: false, color: BLUE }],
            t_end,
            1.0,
        )?;
        written.push(path);
    }
    let labels: Vec<(String, String)> =
        (1..=N).map(|n| (format!("qr{n} (reference)"), format!("q{n} (robot)"))).collect();
    let overviews: [(&str, Vec<Panel>); 3] = [
        (
            "tracking.png",
            (0..N)
                .map(|j| Panel {
                    caption: format!("{title}: joint {}", j + 1),
                    y_label: format!("q{} (rad)", j + 1),
                    curves: vec![
                        Curve { label: &labels[j].0, points: series(0, j), dotted: false, color: BLUE },
                        Curve { label: &labels[j].1, points: series(1, j), dotted: true, color: RED },
                    ],
                    min_span: 0.1,
                })
                .collect(),
        ),
        (
            "error.png",
            (0..N)
                .map(|j| Panel {
                    caption: format!("{title}: error of joint {}", j + 1),
                    y_label: format!("e{} (rad)", j + 1),
                    curves: vec![Curve { label: "e", points: series(2, j), dotted: false, color: BLUE }],
                    min_span: 0.002,
                })
                .collect(),
        ),
        (
            "torque.png",
            (0..N)
                .map(|j| Panel {
                    caption: format!("{title}: input of joint {}", j + 1),
                    y_label: format!("u{} (Nm)", j + 1),
                    curves: vec![Curve { label: "u", points: series(3, j), dotted: false, color: BLUE }],
                    min_span: 1.0,
                })
                .collect(),
        ),
    ];
    for (file, panels) in &overviews {
        let path = dir.join(file);
        draw_panels(&path, panels, t_end)?;
        written.push(path);
    }
    Ok(written)
}
