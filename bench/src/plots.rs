//! The bench's PNG plots: percentile curves of the stack against its floors (one figure per
//! wait strategy for the round trip and one for the tick lateness), and misses against rate.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;
use tsm_core::WaitKind;

use tsm_runtime::stats::Percentiles;

use crate::knee::MaxRateReport;
use crate::report::{BenchReport, Case, CaseKind, MISS_MARGIN_PCT, PERCENTILE_LABELS};

/// Why a figure could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The figures' directory could not be created.
    #[error("cannot create {}: {source}", dir.display())]
    CreateDir {
        /// The directory.
        dir: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// plotters failed to draw or write a figure.
    #[error("{}: {detail}", path.display())]
    Draw {
        /// The figure.
        path: PathBuf,
        /// plotters' error.
        detail: String,
    },
}

fn create_dir(dir: &Path) -> Result<(), PlotError> {
    std::fs::create_dir_all(dir).map_err(|source| PlotError::CreateDir { dir: dir.to_path_buf(), source })
}

static FONT: Once = Once::new();

/// Registers the embedded DejaVu Sans (no system fonts needed).
fn register_font() {
    FONT.call_once(|| {
        // Registration fails only for a malformed font, which the embedded one is not.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    });
}

/// Distinct colours for the rates, in order.
const RATE_COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

fn rate_color(i: usize) -> RGBColor {
    RATE_COLORS[i % RATE_COLORS.len()]
}

/// One curve: a label, points, a colour and whether it is a floor (dashed).
struct Curve {
    label: String,
    points: Vec<(f64, f64)>,
    color: RGBColor,
    dashed: bool,
}

fn percentile_points(p: &Percentiles) -> Vec<(f64, f64)> {
    // µs, floored at 1 ns for the log axis.
    p.values().iter().enumerate().map(|(i, &v)| (i as f64, (v.max(1) as f64) / 1000.0)).collect()
}

/// A µs axis label: as few digits as the magnitude needs.
fn fmt_us(v: f64) -> String {
    if v >= 10.0 {
        format!("{v:.0}")
    } else if v >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// The figure being drawn, for its errors.
struct Figure<'a>(&'a Path);

impl Figure<'_> {
    fn err(&self, e: impl std::fmt::Display) -> PlotError {
        PlotError::Draw { path: self.0.to_path_buf(), detail: e.to_string() }
    }
}

fn draw_series<'a, DB: DrawingBackend + 'a, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
    curves: &[Curve],
    fig: &Figure<'_>,
) -> Result<(), PlotError>
where
    CT: CoordTranslate<From = (f64, f64)>,
{
    for c in curves {
        let style = ShapeStyle { color: c.color.to_rgba(), filled: false, stroke_width: 2 };
        let marker = ShapeStyle { color: c.color.to_rgba(), filled: true, stroke_width: 1 };
        if c.dashed {
            chart
                .draw_series(DashedLineSeries::new(c.points.iter().copied(), 6, 4, style))
                .map_err(|e| fig.err(e))?
                .label(c.label.as_str())
                .legend(move |(x, y)| {
                    EmptyElement::at((x, y))
                        + PathElement::new(vec![(0, 0), (6, 0)], style)
                        + PathElement::new(vec![(10, 0), (16, 0)], style)
                });
        } else {
            chart
                .draw_series(LineSeries::new(c.points.iter().copied(), style))
                .map_err(|e| fig.err(e))?
                .label(c.label.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
        }
        chart.draw_series(c.points.iter().map(|&p| Circle::new(p, 3, marker))).map_err(|e| fig.err(e))?;
    }
    Ok(())
}

/// A white 1000 × 650 canvas at `path`.
fn canvas<'p>(path: &'p Path, fig: &Figure<'_>) -> Result<DrawingArea<BitMapBackend<'p>, Shift>, PlotError> {
    let root = BitMapBackend::new(path, (1000, 650)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fig.err(e))?;
    Ok(root)
}

/// Every figure's chart on `root`: its caption, margin and label areas.
fn chart_on<'a, 'b, 'p>(
    root: &'a DrawingArea<BitMapBackend<'p>, Shift>,
    caption: &str,
) -> ChartBuilder<'a, 'b, BitMapBackend<'p>> {
    let mut builder = ChartBuilder::on(root);
    builder.caption(caption, ("sans-serif", 22)).margin(15).x_label_area_size(45).y_label_area_size(80);
    builder
}

/// The legend, in the upper left corner, its labels in `font_size`.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    font_size: u32,
    fig: &Figure<'_>,
) -> Result<(), PlotError> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", font_size))
        .draw()
        .map_err(|e| fig.err(e))
}

/// The rates of `curves` (their x), widened by 1.3 each way for a log axis; `otherwise`
/// where there are none.
fn rate_span(curves: &[Curve], otherwise: (f64, f64)) -> (f64, f64) {
    let xs = curves.iter().flat_map(|c| c.points.iter().map(|p| p.0));
    let (lo, hi) = xs.fold((f64::INFINITY, 0.0f64), |(lo, hi), x| (lo.min(x), hi.max(x)));
    if lo.is_finite() {
        (lo / 1.3, hi * 1.3)
    } else {
        otherwise
    }
}

fn draw_percentiles(path: &Path, caption: &str, y_desc: &str, curves: &[Curve]) -> Result<(), PlotError> {
    let fig = Figure(path);
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for c in curves {
        for &(_, y) in &c.points {
            lo = lo.min(y);
            hi = hi.max(y);
        }
    }
    if !lo.is_finite() {
        (lo, hi) = (0.01, 10.0);
    }
    let (lo, hi) = (lo / 1.5, (hi * 1.5).max(lo * 10.0));
    let root = canvas(path, &fig)?;
    let mut chart =
        chart_on(&root, caption).build_cartesian_2d(-0.15f64..5.15f64, (lo..hi).log_scale()).map_err(|e| fig.err(e))?;
    chart
        .configure_mesh()
        .x_labels(PERCENTILE_LABELS.len())
        .x_label_formatter(&|x| {
            let i = x.round();
            if (x - i).abs() < 1e-6 && (0.0..6.0).contains(&i) {
                PERCENTILE_LABELS[i as usize].to_string()
            } else {
                String::new()
            }
        })
        .y_label_formatter(&|y| fmt_us(*y))
        .x_desc("percentile")
        .y_desc(y_desc)
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(|e| fig.err(e))?;
    draw_series(&mut chart, curves, &fig)?;
    draw_legend(&mut chart, 14, &fig)?;
    root.present().map_err(|e| fig.err(e))
}

fn ok_cases(r: &BenchReport, kind: CaseKind, wait: WaitKind) -> impl Iterator<Item = &Case> {
    r.cases.iter().filter(move |c| c.kind == kind && c.wait == wait && c.error.is_none())
}

/// Round trip of the stack at every rate against the transport and hardware floors.
fn roundtrip_figure(r: &BenchReport, wait: WaitKind, rates: &[u32], path: &Path) -> Result<(), PlotError> {
    let mut curves = Vec::new();
    for c in ok_cases(r, CaseKind::Stack, wait) {
        let (Some(p), Some(rate)) = (c.roundtrip_ns, c.rate_hz) else { continue };
        let i = rates.iter().position(|&x| x == rate).unwrap_or(0);
        curves.push(Curve {
            label: format!("stack {rate} Hz"),
            points: percentile_points(&p),
            color: rate_color(i),
            dashed: false,
        });
    }
    for c in ok_cases(r, CaseKind::Pair, wait) {
        let (Some(p), Some(rate)) = (c.roundtrip_ns, c.rate_hz) else { continue };
        let i = rates.iter().position(|&x| x == rate).unwrap_or(0);
        curves.push(Curve {
            label: format!("floor: paced pair {rate} Hz"),
            points: percentile_points(&p),
            color: rate_color(i),
            dashed: true,
        });
    }
    for (kind, color) in [(CaseKind::Transport, BLACK), (CaseKind::Hardware, RGBColor(128, 128, 128))] {
        for c in ok_cases(r, kind, wait) {
            let Some(p) = c.roundtrip_ns else { continue };
            curves.push(Curve {
                label: format!("floor: {} ping-pong", kind.as_str()),
                points: percentile_points(&p),
                color,
                dashed: true,
            });
        }
    }
    draw_percentiles(
        path,
        &format!("Round trip, wait = {wait}: stack vs paced pair and ping-pongs"),
        "round trip (µs, log)",
        &curves,
    )
}

/// Tick lateness of the stack at every rate against the timer floor at the same rate.
fn lateness_figure(r: &BenchReport, wait: WaitKind, rates: &[u32], path: &Path) -> Result<(), PlotError> {
    let mut curves = Vec::new();
    for (kind, dashed, what) in [
        (CaseKind::Stack, false, "stack"),
        (CaseKind::Pair, true, "paced pair"),
        (CaseKind::Timer, true, "timer floor"),
    ] {
        for c in ok_cases(r, kind, wait) {
            let (Some(p), Some(rate)) = (c.lateness_ns, c.rate_hz) else { continue };
            let i = rates.iter().position(|&x| x == rate).unwrap_or(0);
            curves.push(Curve {
                label: format!("{what} {rate} Hz"),
                points: percentile_points(&p),
                // The timer lighter, so that it stands apart from the pair (both dashed).
                color: if kind == CaseKind::Timer { lighter(rate_color(i)) } else { rate_color(i) },
                dashed,
            });
        }
    }
    draw_percentiles(
        path,
        &format!("Tick lateness, wait = {wait}: stack vs paced pair and timer"),
        "lateness (µs, log)",
        &curves,
    )
}

/// Deadline misses (% of ticks) against rate: the stack solid, the pair and timer dashed.
fn misses_figure(r: &BenchReport, waits: &[WaitKind], path: &Path) -> Result<(), PlotError> {
    let fig = Figure(path);
    let mut curves = Vec::new();
    for (i, &wait) in waits.iter().enumerate() {
        for (kind, dashed, what) in [
            (CaseKind::Stack, false, "stack"),
            (CaseKind::Pair, true, "paced pair"),
            (CaseKind::Timer, true, "timer floor"),
        ] {
            let mut points: Vec<(f64, f64)> =
                ok_cases(r, kind, wait).filter_map(|c| Some((f64::from(c.rate_hz?), 100.0 * c.miss_rate?))).collect();
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
            if !points.is_empty() {
                let color = if kind == CaseKind::Timer { lighter(rate_color(i)) } else { rate_color(i) };
                curves.push(Curve { label: format!("{what}, {wait}"), points, color, dashed });
            }
        }
    }
    let (x_lo, x_hi) = rate_span(&curves, (100.0, 100_000.0));
    let y_hi = curves.iter().flat_map(|c| c.points.iter().map(|p| p.1)).fold(0.0f64, f64::max);
    let y_hi = if y_hi > 0.0 { y_hi * 1.15 } else { 1.0 };
    let root = canvas(path, &fig)?;
    let mut chart = chart_on(&root, "Deadline misses against rate: stack vs paced pair and timer")
        .build_cartesian_2d((x_lo..x_hi).log_scale(), 0.0..y_hi)
        .map_err(|e| fig.err(e))?;
    chart
        .configure_mesh()
        .x_desc("tick rate (Hz, log)")
        .y_desc("deadline misses (% of ticks)")
        .x_label_formatter(&|x| format!("{x:.0}"))
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(|e| fig.err(e))?;
    draw_series(&mut chart, &curves, &fig)?;
    if !curves.is_empty() {
        draw_legend(&mut chart, 14, &fig)?;
    }
    root.present().map_err(|e| fig.err(e))
}

/// Draws every plot into `dir`: `roundtrip_<wait>.png`, `lateness_<wait>.png` per wait
/// strategy and `misses.png`; returns their paths.
pub fn write_all(dir: &Path, report: &BenchReport) -> Result<Vec<PathBuf>, PlotError> {
    register_font();
    create_dir(dir)?;
    let rates = &report.settings.rates_hz;
    let mut written = Vec::new();
    for &wait in &report.settings.waits {
        let p = dir.join(format!("roundtrip_{wait}.png"));
        roundtrip_figure(report, wait, rates, &p)?;
        written.push(p);
        let p = dir.join(format!("lateness_{wait}.png"));
        lateness_figure(report, wait, rates, &p)?;
        written.push(p);
    }
    let p = dir.join("misses.png");
    misses_figure(report, &report.settings.waits, &p)?;
    written.push(p);
    Ok(written)
}

/// `c` halfway to white.
fn lighter(c: RGBColor) -> RGBColor {
    let half = |v: u8| ((u16::from(v) + 255) / 2) as u8;
    RGBColor(half(c.0), half(c.1), half(c.2))
}

/// Misses floored at this share of ticks, %, on the knee's log axis (0 has no place there).
const MISS_PCT_FLOOR: f64 = 1e-4;

/// `--find-max-rate`: misses (% of ticks, log) against rate (log) per wait strategy, the stack
/// solid and the pair dashed, the threshold of the criterion (pair + 0.01 %) dotted, and each
/// side's highest sustainable rate marked by a vertical line.
pub fn max_rate(path: &Path, r: &MaxRateReport) -> Result<(), PlotError> {
    register_font();
    if let Some(dir) = path.parent() {
        create_dir(dir)?;
    }
    let fig = Figure(path);
    let mut curves = Vec::new();
    let mut marks: Vec<(String, f64, RGBColor, bool)> = Vec::new();
    for (i, w) in r.waits.iter().enumerate() {
        let color = rate_color(i);
        let pair: Vec<(f64, f64)> =
            w.steps.iter().map(|s| (f64::from(s.rate_hz), s.pair_miss_pct.max(MISS_PCT_FLOOR))).collect();
        let stack: Vec<(f64, f64)> = w
            .steps
            .iter()
            .filter_map(|s| Some((f64::from(s.rate_hz), s.stack_miss_pct?.max(MISS_PCT_FLOOR))))
            .collect();
        let limit: Vec<(f64, f64)> = w
            .steps
            .iter()
            .map(|s| (f64::from(s.rate_hz), (s.pair_miss_pct + MISS_MARGIN_PCT).max(MISS_PCT_FLOOR)))
            .collect();
        if !stack.is_empty() {
            curves.push(Curve { label: format!("stack, {}", w.wait), points: stack, color, dashed: false });
        }
        curves.push(Curve { label: format!("paced pair, {}", w.wait), points: pair, color, dashed: true });
        curves.push(Curve {
            label: format!("pair + {} %, {}", MISS_MARGIN_PCT, w.wait),
            points: limit,
            color: lighter(color),
            dashed: true,
        });
        if let Some(m) = w.stack_max_rate_hz {
            marks.push((format!("stack max {m} Hz, {}", w.wait), f64::from(m), color, false));
        }
        if let Some(m) = w.pair_max_rate_hz {
            marks.push((format!("pair max {m} Hz, {}", w.wait), f64::from(m), color, true));
        }
    }
    let (x_lo, x_hi) = rate_span(&curves, (500.0, 200_000.0));
    let y_hi = curves.iter().flat_map(|c| c.points.iter().map(|p| p.1)).fold(0.1f64, f64::max) * 2.0;
    let y_lo = MISS_PCT_FLOOR / 2.0;
    let root = canvas(path, &fig)?;
    let mut chart = chart_on(&root, "The knee: deadline misses against rate, stack vs paced pair")
        .build_cartesian_2d((x_lo..x_hi).log_scale(), (y_lo..y_hi).log_scale())
        .map_err(|e| fig.err(e))?;
    chart
        .configure_mesh()
        .x_desc("tick rate (Hz, log)")
        .y_desc("deadline misses (% of ticks, log; 0 drawn at 0.0001)")
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_label_formatter(&|y| format!("{y}"))
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(|e| fig.err(e))?;
    draw_series(&mut chart, &curves, &fig)?;
    for (label, x, color, dashed) in marks {
        let style = ShapeStyle { color: color.to_rgba(), filled: false, stroke_width: if dashed { 1 } else { 3 } };
        chart
            .draw_series(LineSeries::new([(x, y_lo), (x, y_hi)], style))
            .map_err(|e| fig.err(e))?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x + 10, y - 6), (x + 10, y + 6)], style));
    }
    draw_legend(&mut chart, 13, &fig)?;
    root.present().map_err(|e| fig.err(e))
}
