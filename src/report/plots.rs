//! The charts of a report, drawn with plotters into PNG (for the report) and SVG (for
//! papers). Text uses DejaVu Sans embedded in the binary, so charts render on machines
//! with no system fonts and come out byte-identical everywhere.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::model::{ControllerKind, TraceRow};

static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

fn fonts() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The embedded file is a valid TrueType font; registering it cannot fail at run time.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// A controller's series colour (its registry entry's), grey for an unknown name.
pub fn controller_color(name: &str) -> RGBColor {
    ControllerKind::from_name(name).map_or(RGBColor(90, 90, 90), |k| {
        let (r, g, b) = k.def().colour;
        RGBColor(r, g, b)
    })
}

pub(super) type Res = Result<(), String>;

pub(super) fn e<E: std::fmt::Display>(x: E) -> String {
    x.to_string()
}

/// Why a chart could not be saved to `path`, in words (plotters' own text of an I/O error
/// is a debug string).
fn save_err<B: std::error::Error + Send + Sync>(
    path: &Path,
    x: plotters::drawing::DrawingAreaErrorKind<B>,
    io: impl Fn(&B) -> Option<String>,
) -> String {
    use plotters::drawing::DrawingAreaErrorKind as A;
    use plotters_backend::DrawingErrorKind as D;
    let why = match &x {
        A::BackendError(D::DrawingError(b)) => io(b).unwrap_or_else(|| x.to_string()),
        _ => x.to_string(),
    };
    let name = path
        .file_name()
        .map_or(String::new(), |n| n.to_string_lossy().to_string());
    format!("cannot save the chart {name}: {why}")
}

fn png_err(
    path: &Path,
) -> impl Fn(plotters::drawing::DrawingAreaErrorKind<plotters_bitmap::BitMapBackendError>) -> String + '_
{
    move |x| {
        save_err(path, x, |b| match b {
            plotters_bitmap::BitMapBackendError::IOError(io) => Some(io.to_string()),
            plotters_bitmap::BitMapBackendError::ImageError(img) => Some(img.to_string()),
            _ => None,
        })
    }
}

fn svg_err(
    path: &Path,
) -> impl Fn(plotters::drawing::DrawingAreaErrorKind<std::io::Error>) -> String + '_ {
    move |x| save_err(path, x, |io| Some(io.to_string()))
}

/// Draws `f` into `stem.png` and `stem.svg`; returns the PNG's path.
pub(super) fn both(
    stem: &Path,
    size: (u32, u32),
    f: impl Fn(&DrawingArea<BitMapBackend, Shift>) -> Res,
    g: impl Fn(&DrawingArea<SVGBackend, Shift>) -> Res,
) -> Result<PathBuf, String> {
    fonts();
    let png = stem.with_extension("png");
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        root.fill(&WHITE).map_err(png_err(&png))?;
        f(&root)?;
        root.present().map_err(png_err(&png))?;
    }
    let svg = stem.with_extension("svg");
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(svg_err(&svg))?;
        g(&root)?;
        root.present().map_err(svg_err(&svg))?;
    }
    Ok(png)
}

/// The series legend every line chart uses, at `pos`.
fn legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    pos: SeriesLabelPosition,
) -> Res {
    chart
        .configure_series_labels()
        .position(pos)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 12))
        .draw()
        .map_err(e)
}

/// The largest title size from 18 px down to 12 px at which `title` fits across `area`
/// (about 0.55 em a character), so a long title is smaller rather than cut at the edges.
pub(super) fn title_size<DB: DrawingBackend>(title: &str, area: &DrawingArea<DB, Shift>) -> u32 {
    let room = area.dim_in_pixel().0 as f64 - 24.0;
    let n = title.chars().count() as f64;
    (12..=18)
        .rev()
        .find(|&px| n * 0.55 * px as f64 <= room)
        .unwrap_or(12)
}

/// Calls the same drawing code for both backends.
macro_rules! chart {
    ($stem:expr, $size:expr, $draw:ident, $($arg:expr),*) => {
        both($stem, $size, |a| $draw(a, $($arg),*), |a| $draw(a, $($arg),*))
    };
}

pub(super) fn fmt_tick(x: f64) -> String {
    let s = format!("{x:.4}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// A log axis's tick: only at 1, 2 and 5 times a power of ten, so the labels of the nine
/// ticks per decade do not run together.
fn fmt_log(x: f64) -> String {
    if !(x > 0.0) {
        return String::new();
    }
    let m = x / 10f64.powf(x.log10().floor());
    if [1.0, 2.0, 5.0, 10.0]
        .iter()
        .any(|k| (m - k).abs() < 1e-6 * k)
    {
        fmt_val(x)
    } else {
        String::new()
    }
}

/// An axis tick or a label's number: four significant digits without trailing zeros in
/// 1e-4..1e4 (`0.1`, `0.25`, `100`, `0.0025`, `0.0002`), else scientific (`1e-5`,
/// `2.5e5`), so one axis does not mix `1.000`, `0.100` and `1.0e-3`.
pub(super) fn fmt_val(x: f64) -> String {
    // Rounding noise around zero (an axis tick at −2.2e-16) reads as 0.
    let a = x.abs();
    if a < 1e-12 {
        "0".into()
    } else if (1e-4..1e4).contains(&a) {
        let d = (3 - a.log10().floor() as i32).clamp(0, 7) as usize;
        trim_zeros(format!("{x:.d$}"))
    } else {
        trim_zeros(format!("{x:.2e}"))
    }
}

/// Most decades a logarithmic axis spans: values far below the largest are drawn at the
/// axis's left edge rather than stretching it over hundreds of decades (a subnormal next
/// to 1e308 made plotters' tick search run for ever).
pub const MAX_DECADES: f64 = 12.0;

/// A logarithmic axis range from `lo..hi` (both > 0): within the normal doubles (no
/// overflow to ∞ from a margin on 1e308) and at most [`MAX_DECADES`] wide, keeping `hi`.
pub fn log_span(lo: f64, hi: f64) -> (f64, f64) {
    let hi = if hi.is_finite() { hi } else { f64::MAX }.clamp(1e-290, 1e300);
    let lo = lo
        .clamp(1e-300, hi / 10.0)
        .max(hi / 10f64.powf(MAX_DECADES));
    (lo, hi)
}

/// One controller's distribution of one metric (`analysis::stream::Distribution`) and its
/// p95 where finite, for the distribution charts.
pub struct Dist<'a> {
    pub d: &'a crate::analysis::stream::Distribution,
    pub p95: Option<f64>,
}

impl Dist<'_> {
    fn controller(&self) -> &str {
        &self.d.controller
    }
    fn n(&self) -> usize {
        self.d.n as usize
    }
    /// The positive values, as `(x, weight)`: each value where the distribution holds them
    /// all, else each histogram bucket at its (geometric) middle.
    fn weighted(&self) -> Vec<(f64, u64)> {
        match &self.d.exact {
            Some(v) => v.iter().filter(|x| **x > 0.0).map(|&x| (x, 1)).collect(),
            None => self
                .d
                .buckets
                .iter()
                .map(|&(lo, hi, c)| ((lo * hi).sqrt(), c))
                .collect(),
        }
    }
}

/// The smallest and largest positive values of any of `ds`.
fn positive_range(ds: &[Dist]) -> Option<(f64, f64)> {
    ds.iter()
        .filter_map(|d| d.d.positive_range)
        .reduce(|(a, b), (c, d)| (a.min(c), b.max(d)))
}

fn draw_ecdf<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    label: &str,
    ds: &[Dist],
    threshold: Option<f64>,
) -> Res {
    let range = positive_range(ds);
    let th = threshold.filter(|t| *t > 0.0 && t.is_finite());
    let lo = range
        .map_or(f64::INFINITY, |r| r.0)
        .min(1e-3)
        .min(th.unwrap_or(f64::INFINITY));
    let hi = range
        .map_or(0.0, |r| r.1)
        .max(lo * 10.0)
        .max(th.unwrap_or(0.0));
    let (lo, hi) = log_span(lo / 1.2, hi * 1.2);
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", title_size(title, root)))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d((lo..hi).log_scale(), 0.0..1.0)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(label)
        .y_desc("fraction of runs ≤ x")
        .x_label_formatter(&|v| fmt_log(*v))
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(e)?;
    for (di, d) in ds.iter().enumerate() {
        let col = controller_color(d.controller());
        let n = d.n().max(1) as f64;
        let mut pts = vec![(lo, 0.0)];
        let mut below = 0u64;
        match &d.d.exact {
            // A step at each value.
            Some(_) => {
                for (x, _) in d.weighted() {
                    pts.push((x, below as f64 / n));
                    below += 1;
                    pts.push((x, below as f64 / n));
                }
            }
            // Linear across each bucket (1.1 % wide), exact at its edges.
            None => {
                for &(a, b, c) in &d.d.buckets {
                    pts.push((a, below as f64 / n));
                    below += c;
                    pts.push((b, below as f64 / n));
                }
            }
        }
        pts.push((hi, below as f64 / n));
        let div = d.d.n - d.d.n_values;
        let name = format!("{} (n = {}, {} diverged)", d.controller(), d.d.n, div);
        chart
            .draw_series(LineSeries::new(pts, col.stroke_width(2)))
            .map_err(e)?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
        if let Some(p) = d.p95 {
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(p, 0.0), (p, 1.0)],
                    6,
                    4,
                    col.stroke_width(1),
                ))
                .map_err(e)?;
            // Right of the line, or left of it in the last fifth of the axis (not clipped).
            let frac = (p.ln() - lo.ln()) / (hi.ln() - lo.ln());
            let (anchor, label) = if frac > 0.8 {
                (HPos::Right, format!("p95 {} ", fmt_val(p)))
            } else {
                (HPos::Left, format!(" p95 {}", fmt_val(p)))
            };
            chart
                .draw_series(std::iter::once(Text::new(
                    label,
                    (p, 0.04 + 0.05 * di as f64),
                    ("sans-serif", 11)
                        .into_font()
                        .color(&col)
                        .pos(Pos::new(anchor, VPos::Bottom)),
                )))
                .map_err(e)?;
        }
    }
    threshold_line(&mut chart, th, 1.0)?;
    legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
    Ok(())
}

/// The study's `ub_threshold` as a solid black vertical line from 0 to `top`, in the legend.
fn threshold_line<'a, DB: DrawingBackend + 'a, X, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    th: Option<f64>,
    top: f64,
) -> Res
where
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    if let Some(t) = th {
        chart
            .draw_series(LineSeries::new(
                vec![(t, 0.0), (t, top)],
                BLACK.stroke_width(2),
            ))
            .map_err(e)?
            .label(format!("study.ub_threshold = {}", fmt_val(t)))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
    }
    Ok(())
}

pub fn ecdf(
    stem: &Path,
    title: &str,
    label: &str,
    ds: &[Dist],
    threshold: Option<f64>,
) -> Result<PathBuf, String> {
    chart!(stem, (760, 480), draw_ecdf, title, label, ds, threshold)
}

fn draw_hist<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    label: &str,
    ds: &[Dist],
    threshold: Option<f64>,
) -> Res {
    let th = threshold.filter(|t| *t > 0.0 && t.is_finite());
    let (lo, hi) = match positive_range(ds) {
        None => (1e-3, 1.0),
        Some((lo, hi)) => log_span(lo / 1.05, (hi * 1.05).max(lo * 1.5)),
    };
    let (lo, hi) = match th {
        Some(t) => (lo.min(t / 1.05), hi.max(t * 1.05)),
        None => (lo, hi),
    };
    let nb = 40;
    let edge = |k: usize| lo * (hi / lo).powf(k as f64 / nb as f64);
    let bins = |d: &Dist| {
        let mut c = vec![0u64; nb];
        for (x, w) in d.weighted() {
            let k = (((x / lo).ln() / (hi / lo).ln()) * nb as f64)
                .floor()
                .clamp(0.0, (nb - 1) as f64) as usize;
            c[k] += w;
        }
        c
    };
    let ymax = ds
        .iter()
        .map(|d| bins(d).into_iter().max().unwrap_or(0) as f64 / d.n().max(1) as f64)
        .fold(0.0, f64::max)
        .max(0.01)
        * 1.15;
    // The legend above the plot: the bars' peaks are where a legend inside would sit.
    let mut entries: Vec<(String, RGBColor, Sample)> = ds
        .iter()
        .map(|d| {
            // The diverged runs have no value to bin: their share is what the bars leave
            // out of 1.
            let div = d.d.n - d.d.n_values;
            let name = if div == 0 {
                format!("{} (n = {})", d.controller(), d.d.n)
            } else {
                format!(
                    "{} (n = {}, {} diverged: not drawn)",
                    d.controller(),
                    d.d.n,
                    div
                )
            };
            (name, controller_color(d.controller()), Sample::Line)
        })
        .collect();
    if let Some(t) = th {
        entries.push((
            format!("study.ub_threshold = {}", fmt_val(t)),
            BLACK,
            Sample::Line,
        ));
    }
    let body = legend_strip(root, title, title_size(title, root), &entries)?;
    let mut chart = ChartBuilder::on(&body)
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d((lo..hi).log_scale(), 0.0..ymax)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(label)
        .y_desc("fraction of runs per bin (log-spaced bins)")
        .x_label_formatter(&|v| fmt_log(*v))
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(e)?;
    // A controller whose every run diverged has no bar: its legend entry says so, and no
    // line is drawn along the axis for it.
    for d in ds.iter().filter(|d| d.d.n_values > 0) {
        let col = controller_color(d.controller());
        let c = bins(d);
        let n = d.n().max(1) as f64;
        let mut pts = vec![(edge(0), 0.0)];
        for (k, cnt) in c.iter().enumerate() {
            let f = *cnt as f64 / n;
            pts.push((edge(k), f));
            pts.push((edge(k + 1), f));
        }
        pts.push((edge(nb), 0.0));
        chart
            .draw_series(AreaSeries::new(pts.clone(), 0.0, col.mix(0.18)))
            .map_err(e)?;
        chart
            .draw_series(LineSeries::new(pts, col.stroke_width(2)))
            .map_err(e)?;
        if let Some(p) = d.p95 {
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(p, 0.0), (p, ymax)],
                    6,
                    4,
                    col.stroke_width(1),
                ))
                .map_err(e)?;
        }
    }
    threshold_line(&mut chart, th, ymax)?;
    Ok(())
}

pub fn histogram(
    stem: &Path,
    title: &str,
    label: &str,
    ds: &[Dist],
    threshold: Option<f64>,
) -> Result<PathBuf, String> {
    chart!(stem, (760, 480), draw_hist, title, label, ds, threshold)
}

/// One controller's line over a swept delay: `(delay, value)`, `None` where it diverged.
pub struct Line<'a> {
    pub controller: &'a str,
    pub points: Vec<(f64, Option<f64>)>,
}

fn draw_ise<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    x_label: &str,
    joints: &[(String, Vec<Line>)],
) -> Res {
    let panels = root.split_evenly((1, joints.len()));
    for (area, (title, lines)) in panels.iter().zip(joints) {
        let vals: Vec<f64> = lines
            .iter()
            .flat_map(|l| l.points.iter().filter_map(|p| p.1))
            .filter(|v| *v > 0.0)
            .collect();
        let (lo, hi) = vals
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
        let (lo, hi) = if vals.is_empty() {
            (1e-6, 1.0)
        } else {
            log_span(lo / 2.0, hi * 4.0)
        };
        let xs: Vec<f64> = lines
            .iter()
            .flat_map(|l| l.points.iter().map(|p| p.0))
            .collect();
        let (x0, x1) = xs
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        let pad = ((x1 - x0) * 0.05).max(1e-3);
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", title_size(title, root)))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d((x0 - pad)..(x1 + pad), (lo..hi).log_scale())
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc("ISE [rad² s]")
            .x_label_formatter(&|v| fmt_tick(*v))
            .y_label_formatter(&|v| fmt_val(*v))
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(e)?;
        for l in lines {
            let col = controller_color(l.controller);
            let ok: Vec<(f64, f64)> = l
                .points
                .iter()
                .filter_map(|(x, v)| v.map(|v| (*x, v)))
                .collect();
            chart
                .draw_series(LineSeries::new(ok.clone(), col.stroke_width(2)))
                .map_err(e)?
                .label(l.controller.to_string())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                });
            chart
                .draw_series(ok.iter().map(|p| Circle::new(*p, 3, col.filled())))
                .map_err(e)?;
            // Diverged: a cross at the top edge.
            chart
                .draw_series(
                    l.points
                        .iter()
                        .filter(|p| p.1.is_none())
                        .map(|p| Cross::new((p.0, hi / 1.6), 5, col.stroke_width(2))),
                )
                .map_err(e)?;
        }
        legend(&mut chart, SeriesLabelPosition::LowerRight)?;
    }
    Ok(())
}

fn draw_rho<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    x_label: &str,
    lines: &[(String, Vec<(f64, f64)>)],
) -> Res {
    let pts = lines.iter().flat_map(|l| l.1.iter());
    let (mut x0, mut x1, mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY, 1.0f64, 1.0f64);
    for &(x, r) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        lo = lo.min(r);
        hi = hi.max(r);
    }
    if !x0.is_finite() {
        (x0, x1) = (0.0, 1.0);
    }
    let pad = ((x1 - x0) * 0.05).max(1e-3);
    let ypad = ((hi - lo) * 0.08).max(1e-4);
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", title_size(title, root)))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d((x0 - pad)..(x1 + pad), (lo - ypad)..(hi + ypad))
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc("spectral radius ρ")
        .x_label_formatter(&|v| fmt_tick(*v))
        .y_label_formatter(&|v| format!("{v:.4}"))
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(e)?;
    chart
        .draw_series(DashedLineSeries::new(
            vec![(x0 - pad, 1.0), (x1 + pad, 1.0)],
            6,
            4,
            BLACK.stroke_width(1),
        ))
        .map_err(e)?
        .label("ρ = 1")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(1)));
    for (name, p) in lines {
        let col = controller_color(name);
        chart
            .draw_series(LineSeries::new(p.clone(), col.stroke_width(2)))
            .map_err(e)?
            .label(name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
        chart
            .draw_series(p.iter().map(|q| Circle::new(*q, 3, col.filled())))
            .map_err(e)?;
    }
    legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
    Ok(())
}

/// ρ of the linear nominal loop against one sweep axis, a line per controller.
pub fn rho_line(
    stem: &Path,
    title: &str,
    x_label: &str,
    lines: &[(String, Vec<(f64, f64)>)],
) -> Result<PathBuf, String> {
    chart!(stem, (900, 520), draw_rho, title, x_label, lines)
}

/// ISE per joint against the swept delay (the paper's Figs. 7–9); × marks divergence.
pub fn ise_vs_delay(
    stem: &Path,
    x_label: &str,
    joints: &[(String, Vec<Line>)],
) -> Result<PathBuf, String> {
    chart!(stem, (1100, 460), draw_ise, x_label, joints)
}

fn draw_trace<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    rows: &[TraceRow],
    info: &TraceInfo,
) -> Res {
    let umax = info.umax;
    // ±umax of either joint (one pair of lines where they are equal).
    let mut limits = vec![umax[0], -umax[0]];
    if umax[1] != umax[0] {
        limits.extend([umax[1], -umax[1]]);
    }
    let title = trace_title(rows, info);
    // Smaller where long, so a run's full description stays on the chart.
    let size = title_size(&title, root);
    let root = root.titled(&title, ("sans-serif", size)).map_err(e)?;
    let panels = root.split_evenly((2, 2));
    // Finite and within 1e100 (a trace read back may hold anything; plotters' ticks loop
    // without end over a range whose width overflows).
    let drawable = |x: &f64| x.is_finite() && x.abs() <= 1e100;
    let t1 = rows
        .iter()
        .rev()
        .map(|r| r.t)
        .find(drawable)
        .map_or(1.0, |t| t.max(1e-3));
    let range = |v: &mut dyn Iterator<Item = f64>| {
        let (a, b) = v
            .filter(drawable)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                (a.min(x), b.max(x))
            });
        if !a.is_finite() {
            (-1.0, 1.0)
        } else {
            let p = ((b - a) * 0.08).max(1e-6);
            (a - p, b + p)
        }
    };
    type Ser<'a> = (&'a str, RGBColor, Box<dyn Fn(&TraceRow) -> f64 + 'a>);
    // `limits`: horizontal dashed lines (the torque limit ±umax); `scaled`: the series the
    // vertical axis is scaled to (all where empty; the others are cut at its edges, and
    // the title says how far they go).
    let panel = |area: &DrawingArea<DB, Shift>,
                 title: &str,
                 ylab: &str,
                 series: Vec<Ser>,
                 limits: &[f64],
                 scaled: &[usize]|
     -> Res {
        let of = |k: usize| scaled.is_empty() || scaled.contains(&k);
        let (y0, y1) = range(
            &mut rows
                .iter()
                .flat_map(|r| {
                    series
                        .iter()
                        .enumerate()
                        .filter(|(k, _)| of(*k))
                        .map(move |(_, s)| (s.2)(r))
                })
                .chain(limits.iter().copied()),
        );
        let peak = rows
            .iter()
            .flat_map(|r| {
                series
                    .iter()
                    .enumerate()
                    .filter(|(k, _)| !of(*k))
                    .map(move |(_, s)| (s.2)(r))
            })
            .filter(drawable)
            .fold(0.0f64, |m, v| m.max(v.abs()));
        let title = if peak > y1.abs().max(y0.abs()) {
            format!(
                "{title} (u cut at the axis; it reaches ±{} {ylab})",
                fmt_val(peak)
            )
        } else {
            title.to_string()
        };
        let entries: Vec<(String, RGBColor, Sample)> = series
            .iter()
            .map(|(n, c, _)| {
                let sample = if n.ends_with('*') {
                    Sample::Dashed
                } else {
                    Sample::Line
                };
                (n.to_string(), *c, sample)
            })
            .collect();
        let mut entries = entries;
        if !limits.is_empty() {
            entries.push((
                "±umax (the command's limit; applied: ka × that)".into(),
                RGBColor(120, 120, 120),
                Sample::Dashed,
            ));
        }
        let body = legend_strip(area, &title, 15, &entries)?;
        let mut chart = ChartBuilder::on(&body)
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(65)
            .build_cartesian_2d(0.0..t1, y0..y1)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("t [s]")
            .x_label_formatter(&|v| fmt_tick(*v))
            .y_desc(ylab)
            .y_label_formatter(&|v| fmt_val(*v))
            .label_style(("sans-serif", 11))
            .draw()
            .map_err(e)?;
        for &l in limits {
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(0.0, l), (t1, l)],
                    6,
                    4,
                    RGBColor(120, 120, 120).stroke_width(1),
                ))
                .map_err(e)?;
        }
        for (name, col, f) in &series {
            let col = *col;
            // References (q*) dashed, so the measured curve shows where they coincide.
            // Points the axes can hold (a trace read back may hold anything).
            let pts = rows
                .iter()
                .map(|r| (r.t, f(r)))
                .filter(|(t, y)| drawable(t) && drawable(y))
                .map(|(t, y)| (t, y.clamp(y0, y1)));
            if name.ends_with('*') {
                chart
                    .draw_series(DashedLineSeries::new(pts, 8, 5, col.stroke_width(2)))
                    .map_err(e)?;
            } else {
                chart
                    .draw_series(LineSeries::new(pts, col.stroke_width(2)))
                    .map_err(e)?;
            }
        }
        Ok(())
    };
    // Okabe–Ito: blue, orange, bluish green, vermillion (apart for colour-blind readers).
    let (b, o, g, r) = (
        RGBColor(0, 114, 178),
        RGBColor(230, 159, 0),
        RGBColor(0, 158, 115),
        RGBColor(213, 94, 0),
    );
    panel(
        &panels[0],
        "joint angles",
        "rad",
        vec![
            ("q1", b, Box::new(|r| r.q[0])),
            ("q1*", o, Box::new(|r| r.q_ref[0])),
            ("q2", g, Box::new(|r| r.q[1])),
            ("q2*", r, Box::new(|r| r.q_ref[1])),
        ],
        &[],
        &[],
    )?;
    panel(
        &panels[1],
        "tracking error q − q*",
        "rad",
        vec![
            ("e1", b, Box::new(|r| r.q[0] - r.q_ref[0])),
            ("e2", g, Box::new(|r| r.q[1] - r.q_ref[1])),
        ],
        &[],
        &[],
    )?;
    panel(
        &panels[2],
        "torque: commanded u, applied ud",
        "N m",
        vec![
            ("u1", b, Box::new(|r| r.u[0])),
            ("ud1", o, Box::new(|r| r.ud[0])),
            ("u2", g, Box::new(|r| r.u[1])),
            ("ud2", r, Box::new(|r| r.ud[1])),
        ],
        &limits,
        // Scaled to the applied torques and the limits, so saturation shows.
        &[1, 3],
    )?;
    if info.circle {
        let (x0, x1) = range(&mut rows.iter().flat_map(|r| [r.p[0], r.p_ref[0]]));
        let (y0, y1) = range(&mut rows.iter().flat_map(|r| [r.p[1], r.p_ref[1]]));
        // Equal scales on both axes, so the circle looks round.
        let half = ((x1 - x0).max(y1 - y0)) / 2.0;
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        // Widen the x range by the plot area's aspect ratio (caption, margins and label
        // areas subtracted), so metres are the same length on both axes.
        let area = legend_strip(
            &panels[3],
            "end-effector path",
            15,
            &[
                ("reference".into(), o, Sample::Line),
                ("arm".into(), b, Sample::Line),
            ],
        )?;
        let (pw, ph) = area.dim_in_pixel();
        let aspect = (pw as f64 - 85.0).max(1.0) / (ph as f64 - 60.0).max(1.0);
        let hx = half * aspect.max(1.0);
        let hy = half * (1.0 / aspect).max(1.0);
        let mut chart = ChartBuilder::on(&area)
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(65)
            .build_cartesian_2d((cx - hx)..(cx + hx), (cy - hy)..(cy + hy))
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("x [m]")
            .y_desc("y [m]")
            .x_label_formatter(&|v| fmt_val(*v))
            .y_label_formatter(&|v| fmt_val(*v))
            .label_style(("sans-serif", 11))
            .draw()
            .map_err(e)?;
        chart
            .draw_series(LineSeries::new(
                rows.iter()
                    .map(|r| (r.p_ref[0], r.p_ref[1]))
                    .filter(|(x, y)| drawable(x) && drawable(y)),
                o.stroke_width(2),
            ))
            .map_err(e)?;
        chart
            .draw_series(LineSeries::new(
                rows.iter()
                    .map(|r| (r.p[0], r.p[1]))
                    .filter(|(x, y)| drawable(x) && drawable(y)),
                b.stroke_width(1),
            ))
            .map_err(e)?;
    } else {
        panel(
            &panels[3],
            "disturbance estimate ρ̂0",
            "rad/s²",
            vec![
                ("ρ̂0,1", b, Box::new(|r| r.rho0[0])),
                ("ρ̂0,2", g, Box::new(|r| r.rho0[1])),
            ],
            &[],
            &[],
        )?;
    }
    Ok(())
}

/// What a trace chart says about its run beyond the rows: which run (`title`), the torque
/// limits ±`umax`, the reference, and the run's length and failure threshold (a run that
/// ends before `duration` diverged: `|e|` reached `e_fail`).
pub struct TraceInfo {
    pub title: String,
    pub circle: bool,
    pub umax: [f64; 2],
    pub duration: f64,
    pub e_fail: f64,
    /// When the run diverged, where its metrics say (the trace's rows may be thinned, so
    /// its last row can come a little earlier).
    pub diverged_at: Option<f64>,
}

impl TraceInfo {
    /// A run of study `s` (its reference, length and threshold) with its title and limits.
    pub fn of(s: &crate::study::Study, title: String, umax: [f64; 2]) -> TraceInfo {
        use crate::study::P;
        TraceInfo {
            title,
            circle: matches!(s.reference, crate::model::Reference::Circle { .. }),
            umax,
            duration: s.nominal.get(P::DURATION),
            e_fail: s.nominal.get(P::E_FAIL),
            diverged_at: None,
        }
    }

    /// The same, with the run's divergence time from its metrics.
    pub fn diverged_at(self, t: Option<f64>) -> TraceInfo {
        TraceInfo {
            diverged_at: t,
            ..self
        }
    }
}

/// The chart's title: the run, and when it diverged where it did (from its metrics, else
/// from where its rows stop before the run's end).
fn trace_title(rows: &[TraceRow], info: &TraceInfo) -> String {
    let step = rows.get(1).map_or(0.0, |r| r.t - rows[0].t);
    let stopped = rows
        .last()
        .filter(|l| l.t.is_finite() && l.t + 1.5 * step < info.duration - 1e-9)
        .map(|l| l.t);
    match info.diverged_at.or(stopped) {
        Some(t) => format!(
            "{}: diverged at t = {} s (‖e‖ reached e_fail = {} rad)",
            info.title,
            fmt_val(t),
            fmt_val(info.e_fail)
        ),
        None => info.title.clone(),
    }
}

/// How a legend entry of [`legend_strip`] shows its series.
#[derive(Clone, Copy, PartialEq)]
enum Sample {
    Line,
    Dashed,
    /// Only × marks (a statistic that is infinite everywhere).
    Cross,
}

/// A chart's title (`size` px) and, under it, its legend (line samples, dashed or × where
/// the series is), in as many centred rows as the width needs, above the plot so it never
/// covers the data; returns the area left for the plot.
fn legend_strip<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    size: u32,
    entries: &[(String, RGBColor, Sample)],
) -> Result<DrawingArea<DB, Shift>, String> {
    let (w, _) = area.dim_in_pixel();
    let w = w as i32;
    let widths: Vec<i32> = entries
        .iter()
        .map(|(n, _, _)| 28 + 7 * n.chars().count() as i32 + 14)
        .collect();
    // Entries into rows no wider than the area.
    let mut rows: Vec<Vec<usize>> = vec![Vec::new()];
    let mut used = 0;
    for (k, wd) in widths.iter().enumerate() {
        let last = rows.last_mut().expect("a row");
        if !last.is_empty() && used + wd > w - 20 {
            rows.push(vec![k]);
            used = *wd;
        } else {
            last.push(k);
            used += wd;
        }
    }
    let top = size as i32 + 12;
    let (strip, body) = area.split_vertically(top + 16 * rows.len() as i32 + 6);
    strip
        .draw(&Text::new(
            title.to_string(),
            (w / 2, top / 2),
            ("sans-serif", size)
                .into_font()
                .color(&BLACK)
                .pos(Pos::new(HPos::Center, VPos::Center)),
        ))
        .map_err(e)?;
    let font = ("sans-serif", 11).into_font();
    for (r, row) in rows.iter().enumerate() {
        let mut x = (w - row.iter().map(|&k| widths[k]).sum::<i32>()) / 2;
        let y = top + 8 + 16 * r as i32;
        for &k in row {
            let (name, col, sample) = &entries[k];
            let line = vec![(x, y), (x + 22, y)];
            match sample {
                Sample::Dashed => strip
                    .draw(&DashedPathElement::new(line, 6, 4, col.stroke_width(2)))
                    .map_err(e)?,
                Sample::Line => strip
                    .draw(&PathElement::new(line, col.stroke_width(2)))
                    .map_err(e)?,
                Sample::Cross => strip
                    .draw(&Cross::new((x + 11, y), 5, col.stroke_width(2)))
                    .map_err(e)?,
            }
            strip
                .draw(&Text::new(
                    name.clone(),
                    (x + 28, y),
                    font.color(&BLACK).pos(Pos::new(HPos::Left, VPos::Center)),
                ))
                .map_err(e)?;
            x += widths[k];
        }
    }
    Ok(body)
}

/// The four panels of `mc-study sim --trace` under the run's title (saying when it
/// diverged); the torque panel shows the limits ±`umax` dashed and is scaled to the applied
/// torques.
pub fn trace(stem: &Path, rows: &[TraceRow], info: &TraceInfo) -> Result<PathBuf, String> {
    chart!(stem, (1200, 900), draw_trace, rows, info)
}

/// An estimate with its interval: `(lo, value, hi)`.
pub type Estimate = (f64, f64, f64);

/// One controller's statistic against a sweep axis: at each axis value the estimate and
/// its interval (`None` where the estimate is infinite: too many runs diverged).
pub struct Band {
    pub controller: String,
    /// `(x, (lo, value, hi))`; a missing side of the interval is given as the value, an
    /// unbounded upper end as ∞ (the band runs to the chart's top).
    pub points: Vec<(f64, Option<Estimate>)>,
    /// Dashed (a second statistic of the same controller).
    pub dashed: bool,
    pub label: String,
}

fn draw_bands<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    x_label: &str,
    y_label: &str,
    bands: &[Band],
    unit: bool,
    rule: Option<(f64, &str)>,
) -> Res {
    let mut xs = bands.iter().flat_map(|b| b.points.iter().map(|p| p.0));
    let (mut x0, mut x1) = xs
        .clone()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
    if xs.next().is_none() {
        (x0, x1) = (0.0, 1.0);
    }
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (_, p) in bands.iter().flat_map(|b| b.points.iter()) {
        if let Some((a, v, c)) = p {
            lo = lo.min(*a);
            // An interval unbounded above reaches the top, wherever that is.
            hi = hi.max(if c.is_finite() { *c } else { *v });
        }
    }
    if let Some((r, _)) = rule.filter(|r| r.0.is_finite() && lo.is_finite()) {
        (lo, hi) = (lo.min(r), hi.max(r));
    }
    let (lo, hi) = if unit || !lo.is_finite() {
        (0.0, 1.0)
    } else {
        let pad = ((hi - lo) * 0.08).max(1e-9);
        ((lo - pad).max(0.0), hi + pad)
    };
    let pad = ((x1 - x0) * 0.05).max(1e-3);
    // The legend above the plot, so it hides no band and no × at the top; a statistic
    // that is infinite at every value is listed with its ×.
    let mut entries: Vec<(String, RGBColor, Sample)> = bands
        .iter()
        .map(|b| {
            let col = controller_color(&b.controller);
            if b.points.iter().all(|p| p.1.is_none()) {
                (format!("{}: ∞ everywhere", b.label), col, Sample::Cross)
            } else if b.dashed {
                (b.label.clone(), col, Sample::Dashed)
            } else {
                (b.label.clone(), col, Sample::Line)
            }
        })
        .collect();
    if let Some((r, name)) = rule.filter(|r| r.0.is_finite()) {
        entries.push((format!("{name} = {}", fmt_val(r)), BLACK, Sample::Line));
    }
    let body = legend_strip(root, title, title_size(title, root), &entries)?;
    let mut chart = ChartBuilder::on(&body)
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d((x0 - pad)..(x1 + pad), lo..hi)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .x_label_formatter(&|v| fmt_tick(*v))
        .y_label_formatter(&|v| fmt_val(*v))
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(e)?;
    for b in bands {
        let col = controller_color(&b.controller);
        // The interval as a shaded band over each run of finite points.
        let mut runs: Vec<Vec<(f64, Estimate)>> = vec![Vec::new()];
        for (x, p) in &b.points {
            match p {
                Some(v) => runs.last_mut().expect("a run").push((*x, *v)),
                None => runs.push(Vec::new()),
            }
        }
        for r in runs.iter().filter(|r| !r.is_empty()) {
            let mut poly: Vec<(f64, f64)> = r.iter().map(|(x, v)| (*x, v.2.min(hi))).collect();
            poly.extend(r.iter().rev().map(|(x, v)| (*x, v.0)));
            chart
                .draw_series(std::iter::once(Polygon::new(poly, col.mix(0.18).filled())))
                .map_err(e)?;
        }
        let style = col.stroke_width(2);
        for r in runs.iter().filter(|r| !r.is_empty()) {
            let pts: Vec<(f64, f64)> = r.iter().map(|(x, v)| (*x, v.1)).collect();
            if b.dashed {
                chart
                    .draw_series(DashedLineSeries::new(pts.clone(), 7, 4, style))
                    .map_err(e)?;
            } else {
                chart
                    .draw_series(LineSeries::new(pts.clone(), style))
                    .map_err(e)?;
            }
            chart
                .draw_series(pts.iter().map(|q| Circle::new(*q, 3, col.filled())))
                .map_err(e)?;
        }
        // × at the top where the estimate is infinite (too many runs diverged).
        let top = hi - (hi - lo) * 0.03;
        chart
            .draw_series(
                b.points
                    .iter()
                    .filter(|p| p.1.is_none())
                    .map(|p| Cross::new((p.0, top), 5, col.stroke_width(2))),
            )
            .map_err(e)?;
    }
    // The rule's limit, solid black across the chart.
    if let Some((r, _)) = rule.filter(|r| r.0.is_finite()) {
        chart
            .draw_series(LineSeries::new(
                vec![(x0 - pad, r), (x1 + pad, r)],
                BLACK.stroke_width(2),
            ))
            .map_err(e)?;
    }
    Ok(())
}

/// Statistics with their intervals against one sweep axis, every controller on one chart
/// (`unit`: a probability, on 0–1); × at the top marks an infinite estimate; `rule`: the
/// study's limit for it (name and value), a black line.
pub fn bands(
    stem: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    bands: &[Band],
    unit: bool,
    rule: Option<(f64, &str)>,
) -> Result<PathBuf, String> {
    chart!(
        stem,
        (900, 520),
        draw_bands,
        title,
        x_label,
        y_label,
        bands,
        unit,
        rule
    )
}

/// One output's panel of a sensitivity chart: per drawn key, its first-order and total
/// index as (value, lo, hi), ranked by the caller; or why there are none.
pub struct IndexPanel {
    pub title: String,
    pub keys: Vec<(String, [f64; 3], [f64; 3])>,
    pub empty: Option<String>,
}

fn draw_indices<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    controller: &str,
    panels: &[IndexPanel],
) -> Res {
    let root = root
        .titled(title, ("sans-serif", title_size(title, root)))
        .map_err(e)?;
    let cols = panels.len().min(3);
    let rows = panels.len().div_ceil(cols.max(1));
    let areas = root.split_evenly((rows, cols.max(1)));
    let dark = controller_color(controller);
    let light = dark.mix(0.35);
    for (area, p) in areas.iter().zip(panels) {
        let n = p.keys.len().max(1);
        let ext = p
            .keys
            .iter()
            .flat_map(|(_, f, t)| [f[1], f[2], t[1], t[2]])
            .filter(|x| x.is_finite());
        let (lo, hi) = ext.fold((0.0f64, 1.0f64), |(a, b), x| (a.min(x), b.max(x)));
        let (lo, hi) = (lo.max(-1.0) - 0.02, hi.min(2.0) + 0.02);
        let mut chart = ChartBuilder::on(area)
            .caption(&p.title, ("sans-serif", 15))
            .margin(10)
            .x_label_area_size(38)
            .y_label_area_size(8)
            .build_cartesian_2d(lo..hi, 0.0..n as f64)
            .map_err(e)?;
        chart
            .configure_mesh()
            .disable_y_mesh()
            .light_line_style(WHITE)
            .y_labels(0)
            .x_desc("Sobol' index")
            .x_label_formatter(&|v| fmt_tick(*v))
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(e)?;
        if let Some(why) = &p.empty {
            chart
                .draw_series(std::iter::once(Text::new(
                    why.clone(),
                    ((lo + hi) / 2.0, n as f64 / 2.0),
                    ("sans-serif", 13)
                        .into_font()
                        .color(&BLACK)
                        .pos(Pos::new(HPos::Center, VPos::Center)),
                )))
                .map_err(e)?;
            continue;
        }
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(0.0, 0.0), (0.0, n as f64)],
                BLACK.stroke_width(1),
            )))
            .map_err(e)?;
        // Ranked top-down: the first key on the top row.
        for (rank, (key, f, t)) in p.keys.iter().enumerate() {
            let y = (n - 1 - rank) as f64;
            chart
                .draw_series(std::iter::once(Text::new(
                    key.clone(),
                    (lo + 0.01 * (hi - lo), y + 0.83),
                    ("sans-serif", 12)
                        .into_font()
                        .color(&BLACK)
                        .pos(Pos::new(HPos::Left, VPos::Center)),
                )))
                .map_err(e)?;
            for (v, y0, y1, style) in [
                (t, y + 0.36, y + 0.62, dark.filled()),
                (f, y + 0.06, y + 0.32, light.filled()),
            ] {
                let c = v[0].clamp(lo, hi);
                chart
                    .draw_series(std::iter::once(Rectangle::new([(0.0, y0), (c, y1)], style)))
                    .map_err(e)?;
                let ym = (y0 + y1) / 2.0;
                let (a, b) = (v[1].clamp(lo, hi), v[2].clamp(lo, hi));
                chart
                    .draw_series([
                        PathElement::new(vec![(a, ym), (b, ym)], BLACK.stroke_width(1)),
                        PathElement::new(
                            vec![(a, y0 + 0.04), (a, y1 - 0.04)],
                            BLACK.stroke_width(1),
                        ),
                        PathElement::new(
                            vec![(b, y0 + 0.04), (b, y1 - 0.04)],
                            BLACK.stroke_width(1),
                        ),
                    ])
                    .map_err(e)?;
            }
        }
    }
    index_legend(&root, areas.get(panels.len()), dark, light)
}

/// The legend of the index chart, in the grid's first free panel (`spare`; below the
/// chart where there is none).
fn index_legend<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    spare: Option<&DrawingArea<DB, Shift>>,
    dark: RGBColor,
    light: RGBAColor,
) -> Res {
    let area = spare.unwrap_or(root);
    let (w, h) = area.dim_in_pixel();
    let (x0, y0) = if spare.is_some() {
        (w as i32 / 4, h as i32 / 3)
    } else {
        (w as i32 - 170, h as i32 - 60)
    };
    let font = ("sans-serif", 13).into_font().color(&BLACK);
    for (i, (name, style)) in [
        ("total index S_T", dark.filled()),
        ("first-order index S_i", light.filled()),
    ]
    .into_iter()
    .enumerate()
    {
        let y = y0 + 24 * i as i32;
        area.draw(&Rectangle::new([(x0, y - 6), (x0 + 22, y + 6)], style))
            .map_err(e)?;
        area.draw(&Text::new(
            name,
            (x0 + 30, y),
            font.clone().pos(Pos::new(HPos::Left, VPos::Center)),
        ))
        .map_err(e)?;
    }
    let y = y0 + 48;
    area.draw(&PathElement::new(
        vec![(x0, y), (x0 + 22, y)],
        BLACK.stroke_width(1),
    ))
    .map_err(e)?;
    area.draw(&Text::new(
        "95 % interval",
        (x0 + 30, y),
        font.pos(Pos::new(HPos::Left, VPos::Center)),
    ))
    .map_err(e)?;
    Ok(())
}

/// A controller's Sobol' indices, one panel per output, keys ranked by total index, with
/// their 95 % intervals as whiskers.
pub fn sensitivity_bars(
    stem: &Path,
    title: &str,
    controller: &str,
    panels: &[IndexPanel],
) -> Result<PathBuf, String> {
    let rows = panels.len().div_ceil(3).max(1) as u32;
    let per_row = 60 + 40 * panels.iter().map(|p| p.keys.len()).max().unwrap_or(1) as u32;
    chart!(
        stem,
        (1200, 40 + rows * per_row.max(260)),
        draw_indices,
        title,
        controller,
        panels
    )
}

/// One search's progress: per generation, the runs so far and the worst so far of the
/// search and of plain sampling at the same runs (`None`: a diverged run).
pub struct Progress {
    /// Which cell (its swept values), for the legend where a panel has several.
    pub label: String,
    pub runs: Vec<f64>,
    pub search: Vec<Option<f64>>,
    pub plain: Vec<Option<f64>>,
}

fn draw_progress<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    y_label: &str,
    panels: &[(String, Vec<Progress>)],
) -> Res {
    let (top, body) = root.split_vertically(36);
    top.draw(&Text::new(
        title.to_string(),
        (12, 8),
        ("sans-serif", 18).into_font(),
    ))
    .map_err(e)?;
    let areas = body.split_evenly((1, panels.len().max(1)));
    for (area, (name, series)) in areas.iter().zip(panels) {
        let vals = series
            .iter()
            .flat_map(|p| p.search.iter().chain(&p.plain).flatten().copied());
        let hi = vals.fold(0.0f64, f64::max);
        // With no bounded value at all (every worst diverged) the axis has nothing to show.
        let hi = if hi > 0.0 { hi } else { 1.0 };
        let any_div = series
            .iter()
            .any(|p| p.search.iter().chain(&p.plain).any(|v| v.is_none()));
        // Diverged runs are drawn on a band above the axis's bounded values.
        let band = hi * 1.12;
        let y1 = if any_div { hi * 1.2 } else { hi * 1.08 };
        let x1 = series
            .iter()
            .flat_map(|p| p.runs.iter().copied())
            .fold(1.0f64, f64::max);
        let mut chart = ChartBuilder::on(area)
            .caption(name, ("sans-serif", 16))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..x1 * 1.02, 0.0..y1)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("runs per search")
            .y_desc(y_label)
            .x_label_formatter(&|v| fmt_tick(*v))
            .y_label_formatter(&|v| {
                if any_div && *v > hi * 1.001 {
                    String::new()
                } else {
                    fmt_val(*v)
                }
            })
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(e)?;
        if any_div {
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(0.0, band), (x1 * 1.02, band)],
                    4,
                    4,
                    BLACK.mix(0.5).stroke_width(1),
                ))
                .map_err(e)?;
            chart
                .draw_series(std::iter::empty::<Cross<(f64, f64), i32>>())
                .map_err(e)?
                .label("diverged (on the dashed band)")
                .legend(|(x, y)| Cross::new((x + 10, y), 5, BLACK.stroke_width(2)));
        }
        let col = controller_color(name);
        let grey = RGBColor(120, 120, 120);
        let several = series.len() > 1;
        for (i, p) in series.iter().enumerate() {
            let pts = |v: &[Option<f64>]| -> Vec<(f64, f64)> {
                p.runs
                    .iter()
                    .zip(v)
                    .map(|(&x, y)| (x, y.unwrap_or(band)))
                    .collect()
            };
            let plain = chart
                .draw_series(DashedLineSeries::new(
                    pts(&p.plain),
                    6,
                    4,
                    grey.stroke_width(2),
                ))
                .map_err(e)?;
            if i == 0 {
                plain.label("plain sampling").legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], grey.stroke_width(2))
                });
            }
            let s = chart
                .draw_series(LineSeries::new(pts(&p.search), col.stroke_width(2)))
                .map_err(e)?;
            if i == 0 {
                s.label("search (CMA-ES)").legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                });
            }
            chart
                .draw_series(
                    p.runs
                        .iter()
                        .zip(&p.search)
                        .filter(|(_, v)| v.is_none())
                        .map(|(&x, _)| Cross::new((x, band), 5, col.stroke_width(2))),
                )
                .map_err(e)?;
            // Several cells: each its own marker on both its lines, named in the legend.
            if several {
                markers(&mut chart, i, &pts(&p.plain), grey, None)?;
                markers(&mut chart, i, &pts(&p.search), col, Some(p.label.clone()))?;
            }
        }
        legend(&mut chart, SeriesLabelPosition::LowerRight)?;
    }
    Ok(())
}

/// The worst found so far against the runs spent, a panel per controller: the search
/// (solid) and plain sampling (dashed grey), one line each per cell.
pub fn search_progress(
    stem: &Path,
    title: &str,
    y_label: &str,
    panels: &[(String, Vec<Progress>)],
) -> Result<PathBuf, String> {
    let w = (420 * panels.len().max(1) as u32).max(760);
    chart!(stem, (w, 480), draw_progress, title, y_label, panels)
}

fn draw_exceedance<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    x_label: &str,
    lines: &[Level],
) -> Res {
    let pts: Vec<(f64, f64)> = lines
        .iter()
        .flat_map(|l| l.points.iter().copied())
        .filter(|p| p.0.is_finite() && p.1 > 0.0)
        .collect();
    let (mut x0, mut x1, mut lo) = (f64::INFINITY, f64::NEG_INFINITY, 1.0f64);
    for &(x, p) in &pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        lo = lo.min(p);
    }
    if !x0.is_finite() {
        (x0, x1) = (0.0, 1.0);
    }
    let pad = ((x1 - x0) * 0.05).max(1e-3);
    let (lo, hi) = log_span(lo / 3.0, 1.0);
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", title_size(title, root)))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d((x0 - pad)..(x1 + pad), (lo..hi).log_scale())
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc("P(G ≥ level)")
        .x_label_formatter(&|v| fmt_tick(*v))
        .y_label_formatter(&|v| fmt_log(*v))
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(e)?;
    chart
        .draw_series(DashedLineSeries::new(
            vec![(1.0, lo), (1.0, hi)],
            6,
            4,
            BLACK.stroke_width(1),
        ))
        .map_err(e)?
        .label("failure, G = 1")
        .legend(|(x, y)| {
            DashedPathElement::new(vec![(x, y), (x + 20, y)], 6, 4, BLACK.stroke_width(1))
        });
    // Colour by controller, marker by cell (numbered per controller, in order of first
    // appearance); each controller and cell named once however many repetitions it has.
    let mut named = std::collections::BTreeSet::new();
    let mut cells: Vec<(&str, &str)> = Vec::new();
    for l in lines {
        if !cells.contains(&(l.controller.as_str(), l.cell.as_str())) {
            cells.push((&l.controller, &l.cell));
        }
    }
    for l in lines {
        let col = controller_color(&l.controller);
        let mine: Vec<&(&str, &str)> = cells.iter().filter(|c| c.0 == l.controller).collect();
        let k = mine.iter().position(|c| c.1 == l.cell).unwrap_or(0);
        let ok: Vec<(f64, f64)> = l
            .points
            .iter()
            .copied()
            .filter(|q| q.0.is_finite() && q.1 > 0.0)
            .collect();
        let s = chart
            .draw_series(LineSeries::new(ok.clone(), col.stroke_width(2)))
            .map_err(e)?;
        let first = named.insert((l.controller.clone(), l.cell.clone()));
        if mine.len() > 1 {
            let label = first.then(|| format!("{}, {}", l.controller, l.cell));
            markers(&mut chart, k, &ok, col, label)?;
        } else {
            if first {
                s.label(l.controller.clone()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                });
            }
            chart
                .draw_series(ok.iter().map(|q| Circle::new(*q, 3, col.filled())))
                .map_err(e)?;
        }
    }
    legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    Ok(())
}

/// One repetition of subset simulation on one controller and cell: `(level, P(G ≥ level))`.
pub struct Level {
    pub controller: String,
    /// The cell's swept values, for the legend where a controller has several cells.
    pub cell: String,
    pub points: Vec<(f64, f64)>,
}

/// Marker `k` of a series of cells (filled circle, triangle, square, then the same
/// hollow) at each point, in the legend as `label` where one is given.
fn markers<'a, DB: DrawingBackend + 'a, X, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    k: usize,
    pts: &[(f64, f64)],
    col: RGBColor,
    label: Option<String>,
) -> Res
where
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    let style = if k % 6 < 3 {
        col.filled()
    } else {
        col.stroke_width(2)
    };
    let shape = k % 3;
    macro_rules! series {
        ($make:expr) => {{
            let s = chart
                .draw_series(pts.iter().map(|&p| $make(p)))
                .map_err(e)?;
            if let Some(l) = label {
                s.label(l).legend(move |(x, y)| $make((x + 10, y)));
            }
        }};
    }
    match shape {
        0 => series!(|p| Circle::new(p, 4, style)),
        1 => series!(|p| TriangleMarker::new(p, 5, style)),
        _ => series!(|p| EmptyElement::at(p) + Rectangle::new([(-4, -4), (4, 4)], style)),
    }
    Ok(())
}

/// Subset simulation's levels: the estimated probability of reaching each level of the
/// limit state, a line per controller and cell, failure at `G = 1`.
pub fn exceedance(
    stem: &Path,
    title: &str,
    x_label: &str,
    lines: &[Level],
) -> Result<PathBuf, String> {
    chart!(stem, (900, 520), draw_exceedance, title, x_label, lines)
}

/// One controller's tolerated values on a margin chart: sorted (`±∞` at the ends), the
/// DKW band's half-width, and the nominal linear loop's margin where it has one.
pub struct MarginSeries<'a> {
    pub controller: &'a str,
    pub sorted: &'a [f64],
    pub epsilon: f64,
    pub linear: Option<f64>,
    /// Pushed up (else down).
    pub up: bool,
    /// The key's unit, after a space (empty for a ratio).
    pub unit: &'a str,
}

impl MarginSeries<'_> {
    /// How many fail at their own value and how many pass the whole range (the infinite
    /// values: `−∞` and `+∞` pushed up, the other way round pushed down).
    fn ends(&self) -> (usize, usize) {
        let neg = self
            .sorted
            .iter()
            .filter(|x| **x == f64::NEG_INFINITY)
            .count();
        let pos = self.sorted.iter().filter(|x| **x == f64::INFINITY).count();
        if self.up { (neg, pos) } else { (pos, neg) }
    }
}

/// The empirical CDF of each controller's tolerated values over `x_range`, with its 95 %
/// DKW band shaded, the nominal linear margin dashed, and the key's nominal value `own`
/// dotted grey.
fn draw_margin_ecdf<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    label: &str,
    (x_range, own): ((f64, f64), f64),
    ds: &[MarginSeries],
) -> Res {
    // The legend below the axes, a line per controller: inside, it would hide some
    // controller's curve whatever corner it took.
    let (area, below) = root.split_vertically(480);
    let root = &area;
    let (lo, hi) = x_range;
    let pad = (hi - lo).abs() * 0.02;
    let (lo, hi) = (lo.min(hi) - pad, lo.max(hi) + pad);
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", title_size(title, root)))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d(lo..hi, 0.0..1.0)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(label)
        .y_desc("fraction of instances, tolerated ≤ x")
        .x_label_formatter(&|v| fmt_tick(*v))
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(e)?;
    let grey = RGBColor(120, 120, 120);
    chart
        .draw_series(DashedLineSeries::new(
            vec![(own, 0.0), (own, 1.0)],
            2,
            3,
            grey.stroke_width(1),
        ))
        .map_err(e)?;
    for d in ds {
        let col = controller_color(d.controller);
        let n = d.sorted.len().max(1) as f64;
        let below = d.sorted.iter().filter(|x| **x < lo).count();
        let mut pts = vec![(lo, below as f64 / n)];
        let mut k = below;
        for &x in d.sorted.iter().filter(|x| (lo..=hi).contains(*x)) {
            pts.push((x, k as f64 / n));
            k += 1;
            pts.push((x, k as f64 / n));
        }
        pts.push((hi, k as f64 / n));
        let band: Vec<(f64, f64)> = pts
            .iter()
            .map(|&(x, y)| (x, (y + d.epsilon).min(1.0)))
            .chain(
                pts.iter()
                    .rev()
                    .map(|&(x, y)| (x, (y - d.epsilon).max(0.0))),
            )
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(band, col.mix(0.15).filled())))
            .map_err(e)?;
        chart
            .draw_series(LineSeries::new(pts, col.stroke_width(2)))
            .map_err(e)?;
        if let Some(x) = d.linear.filter(|x| x.is_finite()) {
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(x, 0.0), (x, 1.0)],
                    6,
                    4,
                    col.stroke_width(2),
                ))
                .map_err(e)?;
        }
    }
    for (i, d) in ds.iter().enumerate() {
        let col = controller_color(d.controller);
        let y = 14 + 20 * i as i32;
        below
            .draw(&PathElement::new(
                vec![(70, y), (95, y)],
                col.stroke_width(2),
            ))
            .map_err(e)?;
        let (fail, beyond) = d.ends();
        let lin = match d.linear {
            Some(x) if x.is_finite() => {
                format!("; dashed: nominal linear loop, {}{}", fmt_tick(x), d.unit)
            }
            _ => String::new(),
        };
        below
            .draw(&Text::new(
                format!(
                    "{}: n = {}, {fail} fail at their own value, {beyond} beyond the range{lin}",
                    d.controller,
                    d.sorted.len()
                ),
                (102, y),
                ("sans-serif", 12)
                    .into_font()
                    .color(&BLACK)
                    .pos(Pos::new(HPos::Left, VPos::Center)),
            ))
            .map_err(e)?;
    }
    Ok(())
}

/// [`draw_margin_ecdf`] into `stem.png` and `stem.svg`.
pub fn margin_ecdf(
    stem: &Path,
    title: &str,
    label: &str,
    x_range: (f64, f64),
    own: f64,
    ds: &[MarginSeries],
) -> Result<PathBuf, String> {
    let h = 480 + 12 + 20 * ds.len() as u32;
    chart!(
        stem,
        (760, h),
        draw_margin_ecdf,
        title,
        label,
        (x_range, own),
        ds
    )
}

/// What a candidate of a trade-off chart is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    Chosen,
    RunnerUp,
    /// The study's own design.
    Own,
    Other,
}

/// One candidate design of a trade-off chart: its ISE on the nominal plant, its objective
/// in the race (either may be infinite: drawn on the chart's edge), whether the race
/// found it feasible, and what it is.
pub struct TradeoffPoint {
    pub ise: f64,
    pub objective: f64,
    pub feasible: bool,
    pub role: Role,
}

/// A trade-off chart: every candidate's nominal performance against its robustness.
pub struct Tradeoff<'a> {
    pub title: &'a str,
    pub y_label: &'a str,
    /// A logarithmic objective axis (`ub`), else linear (a tolerated value).
    pub log_y: bool,
    pub controller: &'a str,
    pub points: &'a [TradeoffPoint],
    /// The chosen design is the study's own.
    pub own_chosen: bool,
    /// A linear objective axis starts at 0 (a bound, `ub`), not at the smallest value.
    pub from_zero: bool,
}

/// An axis range over the finite values of `v` (padded; a decade either side on a log
/// axis where all are equal), `(1, 10)` or `(0, 1)` where none is finite.
fn span(v: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in v.filter(|x| x.is_finite() && (!log || *x > 0.0)) {
        (lo, hi) = (lo.min(x), hi.max(x));
    }
    if !lo.is_finite() {
        return if log { (1.0, 10.0) } else { (0.0, 1.0) };
    }
    if log {
        let (lo, hi) = (lo / 1.3, hi * 1.3);
        if hi / lo < 10.0 {
            let m = (lo * hi).sqrt();
            (m / 10f64.sqrt(), m * 10f64.sqrt())
        } else {
            (lo, hi)
        }
    } else {
        let pad = ((hi - lo) * 0.08).max(hi.abs().max(1e-12) * 0.01);
        (lo - pad, hi + pad)
    }
}

/// Where a trade-off chart puts its points: the finite values' spans, and a row (an
/// objective of `+∞` above, `−∞` below) or a column (a diverged nominal run, right) of its
/// own past a dashed line for the infinite ones.
struct TradeoffAxes {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    log_y: bool,
    inf_hi: bool,
    inf_lo: bool,
    inf_x: bool,
}

impl TradeoffAxes {
    fn of(t: &Tradeoff) -> Self {
        let (x0, x1) = span(t.points.iter().map(|p| p.ise), true);
        let (y0, y1) = span(t.points.iter().map(|p| p.objective), t.log_y);
        let (y0, y1) = if t.from_zero && !t.log_y {
            (0.0, y1.max(1e-12) * 1.05)
        } else {
            (y0, y1)
        };
        let finite = |y: f64| y.is_finite() && (!t.log_y || y > 0.0);
        let any = |f: &dyn Fn(f64) -> bool| {
            t.points
                .iter()
                .any(|p| !finite(p.objective) && f(p.objective))
        };
        TradeoffAxes {
            x0,
            x1,
            y0,
            y1,
            log_y: t.log_y,
            inf_hi: any(&|y| y > 0.0),
            inf_lo: any(&|y| y <= 0.0),
            inf_x: t.points.iter().any(|p| !p.ise.is_finite()),
        }
    }
    fn finite(&self, y: f64) -> bool {
        y.is_finite() && (!self.log_y || y > 0.0)
    }
    /// `k` steps of the infinite row's spacing beyond `y`, up or down.
    fn beyond(&self, y: f64, k: f64, up: bool) -> f64 {
        match (self.log_y, up) {
            (true, true) => y * 1.25f64.powf(k),
            (true, false) => y / 1.25f64.powf(k),
            (false, true) => y + 0.06 * k * (self.y1 - self.y0),
            (false, false) => y - 0.06 * k * (self.y1 - self.y0),
        }
    }
    fn top(&self) -> f64 {
        if self.inf_hi {
            self.beyond(self.y1, 3.0, true)
        } else {
            self.y1
        }
    }
    fn bottom(&self) -> f64 {
        if self.inf_lo {
            self.beyond(self.y0, 3.0, false)
        } else {
            self.y0
        }
    }
    fn right(&self) -> f64 {
        if self.inf_x {
            self.x1 * 1.25f64.powi(3)
        } else {
            self.x1
        }
    }
    /// Where point `p` is drawn.
    fn at(&self, p: &TradeoffPoint) -> (f64, f64) {
        let x = if p.ise.is_finite() {
            p.ise
        } else {
            self.x1 * 1.25f64.powi(2)
        };
        let y = match p.objective {
            y if self.finite(y) => y,
            y if y > 0.0 => self.beyond(self.y1, 2.0, true),
            _ => self.beyond(self.y0, 2.0, false),
        };
        (x, y)
    }
}

fn draw_tradeoff<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, t: &Tradeoff) -> Res {
    let (area, below) = root.split_vertically(470);
    let ax = TradeoffAxes::of(t);
    let TradeoffAxes {
        x0,
        x1,
        y0,
        y1,
        inf_hi,
        inf_lo,
        inf_x,
        ..
    } = ax;
    let (top, bottom, right) = (ax.top(), ax.bottom(), ax.right());
    let beyond = |y: f64, k: f64, up: bool| ax.beyond(y, k, up);
    let at = |p: &TradeoffPoint| ax.at(p);
    let col = controller_color(t.controller);
    macro_rules! body {
        ($chart:expr) => {{
            let mut chart = $chart;
            chart
                .configure_mesh()
                .x_desc("ISE on the nominal plant, both joints (rad² s)")
                .y_desc(t.y_label)
                .y_label_formatter(&|v| {
                    if *v > y1 * (1.0 + 1e-9) || *v < y0 * (1.0 - 1e-9) {
                        String::new()
                    } else if t.log_y {
                        trim_zeros(fmt_log(*v))
                    } else {
                        fmt_tick(*v)
                    }
                })
                .x_label_formatter(&|v| {
                    if *v > x1 * (1.0 + 1e-9) {
                        String::new()
                    } else {
                        trim_zeros(fmt_log(*v))
                    }
                })
                .label_style(("sans-serif", 12))
                .draw()
                .map_err(e)?;
            let grey = RGBColor(150, 150, 150);
            for (on, edge, up, mark) in [(inf_hi, y1, true, "∞"), (inf_lo, y0, false, "−∞")] {
                if !on {
                    continue;
                }
                let line = beyond(edge, 1.0, up);
                chart
                    .draw_series(DashedLineSeries::new(
                        vec![(x0, line), (x1, line)],
                        4,
                        4,
                        grey.stroke_width(1),
                    ))
                    .map_err(e)?;
                chart
                    .draw_series(std::iter::once(Text::new(
                        mark.to_string(),
                        (x0 * (x1 / x0).powf(0.01), beyond(edge, 2.0, up)),
                        ("sans-serif", 14)
                            .into_font()
                            .color(&BLACK)
                            .pos(Pos::new(HPos::Left, VPos::Center)),
                    )))
                    .map_err(e)?;
            }
            if inf_x {
                let line = x1 * 1.25;
                chart
                    .draw_series(DashedLineSeries::new(
                        vec![(line, bottom), (line, top)],
                        4,
                        4,
                        grey.stroke_width(1),
                    ))
                    .map_err(e)?;
            }
            for p in t.points.iter().filter(|p| p.role == Role::Other) {
                let xy = at(p);
                if p.feasible {
                    chart
                        .draw_series(std::iter::once(Circle::new(xy, 4, col.mix(0.8).filled())))
                        .map_err(e)?;
                } else {
                    chart
                        .draw_series(std::iter::once(Cross::new(xy, 4, grey.stroke_width(2))))
                        .map_err(e)?;
                }
            }
            let mut marked: Vec<&TradeoffPoint> =
                t.points.iter().filter(|p| p.role != Role::Other).collect();
            // The study's own design last, so that no other mark hides it.
            marked.sort_by_key(|p| p.role == Role::Own);
            for p in marked {
                let xy = at(p);
                let (style, size) = match p.role {
                    Role::Chosen => (BLACK.filled(), 9),
                    Role::RunnerUp => (BLACK.stroke_width(2), 7),
                    _ => (RGBColor(200, 40, 40).stroke_width(2), 7),
                };
                if p.role == Role::Own {
                    chart
                        .draw_series(std::iter::once(TriangleMarker::new(xy, size, style)))
                        .map_err(e)?;
                } else {
                    chart
                        .draw_series(std::iter::once(Circle::new(xy, size, style)))
                        .map_err(e)?;
                }
            }
        }};
    }
    let mut b = ChartBuilder::on(&area);
    b.caption(t.title, ("sans-serif", 17))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70);
    let x = (x0..right).log_scale();
    if t.log_y {
        body!(
            b.build_cartesian_2d(x, (bottom..top).log_scale())
                .map_err(e)?
        );
    } else {
        body!(b.build_cartesian_2d(x, bottom..top).map_err(e)?);
    }
    tradeoff_legend(&below, t, (inf_hi, inf_lo, inf_x))
}

/// The trade-off chart's legend under its axes: a line per kind of mark drawn, then what
/// the dashed lines set apart (`inf`: an objective of `+∞`, of `−∞`, a diverged nominal
/// run, where any is drawn).
fn tradeoff_legend<DB: DrawingBackend>(
    below: &DrawingArea<DB, Shift>,
    t: &Tradeoff,
    (inf_hi, inf_lo, inf_x): (bool, bool, bool),
) -> Res {
    let col = controller_color(t.controller);
    let grey = RGBColor(150, 150, 150);
    let has = |f: &dyn Fn(&TradeoffPoint) -> bool| t.points.iter().any(f);
    let mut lines: Vec<(&str, RGBColor, String)> = Vec::new();
    if has(&|p| p.role == Role::Other && p.feasible) {
        lines.push((
            "●",
            col,
            "a candidate the race found feasible (its objective on the plants it ran)".into(),
        ));
    }
    if has(&|p| p.role == Role::Other && !p.feasible) {
        lines.push(("×", grey, "a candidate the race found infeasible".into()));
    }
    lines.push((
        "●",
        BLACK,
        if has(&|p| p.role == Role::RunnerUp) {
            "large filled: the chosen design; large ring: the runner-up"
        } else {
            "large filled: the chosen design"
        }
        .to_string()
            + if t.own_chosen {
                " (the study's own design)"
            } else {
                ""
            },
    ));
    if has(&|p| p.role == Role::Own) {
        lines.push(("▲", RGBColor(200, 40, 40), "the study's own design".into()));
    }
    for (i, (mark, c, text)) in lines.iter().enumerate() {
        let y = 12 + 18 * i as i32;
        let pos = Pos::new(HPos::Left, VPos::Center);
        let font = ("sans-serif", 12).into_font();
        below
            .draw(&Text::new(
                mark.to_string(),
                (70, y),
                font.clone().color(c).pos(pos),
            ))
            .map_err(e)?;
        below
            .draw(&Text::new(
                text.to_string(),
                (90, y),
                font.color(&BLACK).pos(pos),
            ))
            .map_err(e)?;
    }
    let mut edges = Vec::new();
    if inf_hi || inf_lo {
        edges.push(if inf_hi {
            "above the dashed line: an objective that is ∞ (its quantile falls on failed runs)"
        } else {
            "below the dashed line: an objective that is −∞ (its quantile falls on plants failing at their own value)"
        });
    }
    if inf_x {
        edges.push("right of the dashed line: a design whose nominal run diverged");
    }
    for (i, edge) in edges.iter().enumerate() {
        below
            .draw(&Text::new(
                edge.to_string(),
                (70, 12 + 18 * (lines.len() + i) as i32),
                ("sans-serif", 12)
                    .into_font()
                    .color(&BLACK)
                    .pos(Pos::new(HPos::Left, VPos::Center)),
            ))
            .map_err(e)?;
    }
    Ok(())
}

/// `2.000` as `2`, `0.500` as `0.5`.
fn trim_zeros(t: String) -> String {
    let (m, x) = t
        .split_once('e')
        .map_or((t.as_str(), None), |(m, x)| (m, Some(x)));
    let m = if m.contains('.') {
        m.trim_end_matches('0').trim_end_matches('.')
    } else {
        m
    };
    match x {
        Some(x) => format!("{m}e{x}"),
        None => m.to_string(),
    }
}

/// [`draw_tradeoff`] into `stem.png` and `stem.svg`.
pub fn tradeoff(stem: &Path, t: &Tradeoff) -> Result<PathBuf, String> {
    chart!(stem, (760, 470 + 100), draw_tradeoff, t)
}
