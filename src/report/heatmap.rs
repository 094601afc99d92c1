//! Heatmaps over the sweep's cells (PNG and SVG): a map of values on a viridis scale with
//! its colour bar, or a map of classes (the verdict map) with its legend; the cells laid
//! out by [`CellAxis`], the ρ = 1 line and the outline of the cells shown not to fail over
//! them, and under the bar a legend of what the lines and grey cells are.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::layout::CellAxis;
use super::plots::{Res, both, e, fmt_tick, fmt_val, title_size};

/// A heatmap over two sweep axes. `values[j][i]` is cell (x = i, y = j); `None` marks a
/// cell where every run diverged (drawn hatched grey with "div").
pub struct Heatmap<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub x_ticks: &'a [f64],
    pub y_ticks: &'a [f64],
    /// Names for the rows in place of `y_ticks`' numbers (the controllers of a verdict map
    /// over one axis); empty for numbers.
    pub y_names: &'a [String],
    pub values: &'a [Vec<Option<f64>>],
    pub scale_label: &'a str,
    /// Draw the value in each cell (small grids).
    pub annotate: bool,
    /// Force a linear colour scale from 0 to 1 (fractions).
    pub unit_range: bool,
    /// Line segments drawn over the cells (the ρ = 1 boundary), in cell units: cell
    /// `(i, j)` spans `[i, i+1] × [j, j+1]`.
    pub contour: &'a [[(f64, f64); 2]],
    /// The outline of the cells whose runs are shown not to fail, in edge units (edge `k`
    /// of an axis at `k`, [`layout::outline`]), drawn dashed.
    pub outline: &'a [Vec<(usize, usize)>],
    /// Annotate with four decimals (ρ, whose interesting digits sit near 1).
    pub precise: bool,
    /// A map of classes instead of values (the verdict map): `values` are indices into it,
    /// each cell in its class's colour and short label, a legend in place of the colour
    /// bar. Empty for a map of values.
    pub classes: &'a [Class<'a>],
    /// A value marked on the colour bar (the study's `ub_threshold` on a map of `ub`).
    pub mark: Option<(f64, &'a str)>,
}

/// One class of a map of classes: its legend entry, the label in its cells, its colour.
pub struct Class<'a> {
    pub label: &'a str,
    pub short: &'a str,
    pub colour: RGBColor,
}

/// A heatmap's colour scale: over its finite values (0 to 1 for a fraction, or where there
/// are none), logarithmic where they are positive and span more than two decades.
#[derive(Clone, Copy, Debug)]
pub struct Scale {
    pub lo: f64,
    pub hi: f64,
    pub log: bool,
}

impl Scale {
    pub fn of(values: impl IntoIterator<Item = f64>, unit_range: bool) -> Scale {
        let (mut lo, mut hi, mut any) = (f64::INFINITY, f64::NEG_INFINITY, false);
        for v in values.into_iter().filter(|v| v.is_finite()) {
            (lo, hi, any) = (lo.min(v), hi.max(v), true);
        }
        if unit_range || !any {
            (lo, hi) = (0.0, 1.0);
        }
        let log = !unit_range && lo > 0.0 && hi / lo > 100.0;
        if hi <= lo {
            hi = lo + if lo == 0.0 { 1.0 } else { lo.abs() * 0.1 };
        }
        Scale { lo, hi, log }
    }

    /// Where `v` lies on the scale, 0 at `lo` and 1 at `hi`.
    pub fn norm(&self, v: f64) -> f64 {
        let Scale { lo, hi, log } = *self;
        if log {
            (v.ln() - lo.ln()) / (hi.ln() - lo.ln())
        } else {
            (v - lo) / (hi - lo)
        }
    }
}

fn draw_heatmap<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, h: &Heatmap) -> Res {
    let (nx, ny) = (h.x_ticks.len(), h.y_ticks.len());
    let (lx, ly) = (CellAxis::of(h.x_ticks), CellAxis::of(h.y_ticks));
    let scale = Scale::of(h.values.iter().flatten().flatten().copied(), h.unit_range);
    let norm = |v: f64| scale.norm(v);
    // The title across the whole width (chart and colour bar), smaller when long, so a
    // long controller name does not push it off the edge.
    let size = title_size(h.title, root);
    let root = root.titled(h.title, ("sans-serif", size)).map_err(e)?;
    let (w, _) = root.dim_in_pixel();
    let side = if h.classes.is_empty() { 130 } else { 170 };
    let (main, bar) = root.split_horizontally(w.saturating_sub(side));
    let ((x0, x1), (y0, y1)) = (lx.range(), ly.range());
    let xc: Vec<f64> = (0..nx).map(|i| lx.centre(i)).collect();
    let yc: Vec<f64> = (0..ny).map(|j| ly.centre(j)).collect();
    // Ticks at the cells' centres, labelled with the swept values.
    let mut chart = ChartBuilder::on(&main)
        .margin(10)
        .x_label_area_size(45)
        .y_label_area_size(
            h.y_names
                .iter()
                .map(|n| 20 + 7 * n.chars().count() as u32)
                .fold(65, u32::max),
        )
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(e)?;
    // The axes and their titles from plotters; the ticks by hand at the cells' centres,
    // labelled with the swept values (plotters places ticks at round numbers).
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(0)
        .y_labels(0)
        .x_desc(format!("{}{}", h.x_label, lx.note()))
        .y_desc(format!("{}{}", h.y_label, ly.note()))
        .axis_desc_style(("sans-serif", 12))
        .draw()
        .map_err(e)?;
    let tick = ("sans-serif", 12).into_font().color(&BLACK);
    // Backend pixels to `main`'s own (it starts below the title).
    let (bx, by) = main.get_base_pixel();
    let at = |p: (f64, f64)| {
        let (x, y) = chart.backend_coord(&p);
        (x - bx, y - by)
    };
    for (i, &c) in xc.iter().enumerate() {
        let (x, y) = at((c, y0));
        main.draw(&PathElement::new(
            vec![(x, y), (x, y + 5)],
            BLACK.stroke_width(1),
        ))
        .map_err(e)?;
        main.draw(&Text::new(
            fmt_tick(h.x_ticks[i]),
            (x, y + 8),
            tick.pos(Pos::new(HPos::Center, VPos::Top)),
        ))
        .map_err(e)?;
    }
    for (j, &c) in yc.iter().enumerate() {
        let (x, y) = at((x0, c));
        main.draw(&PathElement::new(
            vec![(x - 5, y), (x, y)],
            BLACK.stroke_width(1),
        ))
        .map_err(e)?;
        let label = h
            .y_names
            .get(j)
            .cloned()
            .unwrap_or_else(|| fmt_tick(h.y_ticks[j]));
        main.draw(&Text::new(
            label,
            (x - 8, y),
            tick.pos(Pos::new(HPos::Right, VPos::Center)),
        ))
        .map_err(e)?;
    }
    // Cells first, then the lines, then the values, so no line hides a value. The cells are
    // the SVG's first rectangles after the background, row by row: `report::html` gives each
    // its numbers in that order (`tests/it/browser_checks.rs` checks it).
    for j in 0..ny {
        for i in 0..nx {
            let v = h.values[j][i];
            let ((a, b), (c, d)) = (lx.cell(i), ly.cell(j));
            let col = cell_colour(h, v, &scale);
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(a, c), (b, d)],
                    col.filled(),
                )))
                .map_err(e)?;
        }
    }
    if !h.contour.is_empty() {
        for (width, col) in [(5, BLACK), (2, WHITE)] {
            for [a, b] in h.contour {
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![(lx.at(a.0), ly.at(a.1)), (lx.at(b.0), ly.at(b.1))],
                        col.stroke_width(width),
                    )))
                    .map_err(e)?;
            }
        }
    }
    // The outline of the cells shown not to fail, dashed along each whole polyline.
    for (width, col) in [(5, BLACK), (2, RGBColor(255, 80, 160))] {
        for line in h.outline {
            let pts: Vec<(f64, f64)> = line
                .iter()
                .map(|&(i, j)| (lx.edge(i), ly.edge(j)))
                .collect();
            chart
                .draw_series(std::iter::once(DashedPathElement::new(
                    pts,
                    9,
                    6,
                    col.stroke_width(width),
                )))
                .map_err(e)?;
        }
    }
    let decimals = h
        .unit_range
        .then(|| fraction_decimals(h.values.iter().flatten().flatten().copied()));
    for j in 0..ny {
        for i in 0..nx {
            let v = h.values[j][i];
            let center = (lx.centre(i), ly.centre(j));
            let centered = Pos::new(HPos::Center, VPos::Center);
            let style = ("sans-serif", 11).into_font();
            let (label, text_col) = match v {
                Some(k) if !h.classes.is_empty() => {
                    (h.classes[k as usize].short.to_string(), BLACK)
                }
                Some(v) if v.is_finite() => {
                    if !h.annotate {
                        continue;
                    }
                    let t = norm(v).clamp(0.0, 1.0);
                    let label = if h.precise {
                        format!("{v:.4}")
                    } else {
                        cell_val(v, decimals)
                    };
                    (label, if t > 0.6 { BLACK } else { WHITE })
                }
                _ => ("div".to_string(), RGBColor(90, 90, 90)),
            };
            // On a patch of the cell's own colour, so a line through the cell passes behind
            // its number rather than through it.
            let fill = cell_colour(h, v, &scale);
            let half = (text_width(&label) / 2.0).ceil() as i32 + 2;
            chart
                .draw_series(std::iter::once(
                    EmptyElement::at(center)
                        + Rectangle::new([(-half, -7), (half, 7)], fill.filled())
                        + Text::new(label, (0, 0), style.color(&text_col).pos(centered)),
                ))
                .map_err(e)?;
        }
    }
    if h.classes.is_empty() {
        let bottom = 25 + 30 * legend_rows(h, &scale).len() as u32;
        colour_bar(&root, &bar, h.scale_label, scale, h.mark, bottom)?;
    } else {
        class_legend(&bar, h)?;
    }
    line_legend(&bar, h, &scale)
}

/// A cell's colour: its class's, its value's on the scale, or grey where it has none.
fn cell_colour(h: &Heatmap, v: Option<f64>, scale: &Scale) -> RGBColor {
    match v {
        Some(k) if !h.classes.is_empty() => h.classes[k as usize].colour,
        Some(v) if v.is_finite() => ViridisRGB::get_color(scale.norm(v).clamp(0.0, 1.0)),
        _ => RGBColor(200, 200, 200),
    }
}

/// About how wide `t` is at 11–12 px sans-serif [px]: digits 6.4, points and commas 3.2,
/// anything else 7.
pub(crate) fn text_width(t: &str) -> f64 {
    t.chars()
        .map(|c| match c {
            '0'..='9' => 6.4,
            '.' | ',' => 3.2,
            _ => 7.0,
        })
        .sum()
}

/// Under the colour bar or the classes: what the lines and the grey cells are, for those
/// the map has.
/// The rows of [`line_legend`]: a sample kind (0 the ρ line, 1 the outline, 2 a grey
/// cell, 3 the colour bar's mark) and two lines of text.
fn legend_rows(h: &Heatmap, scale: &Scale) -> Vec<(u8, String, String)> {
    let grey = h.classes.is_empty()
        && h.values
            .iter()
            .flatten()
            .any(|v| !v.is_some_and(f64::is_finite));
    let mut rows: Vec<(u8, String, String)> = Vec::new();
    if !h.contour.is_empty() {
        rows.push((0, "ρ = 1 of the".into(), "linear loop".into()));
    }
    if !h.outline.is_empty() {
        rows.push((1, "around the cells".into(), "shown not to fail".into()));
    }
    if grey {
        rows.push((2, "div: ∞ (too many".into(), "runs diverged)".into()));
    }
    if let Some((m, name)) = h.mark.filter(|_| h.classes.is_empty()) {
        let on = if m < scale.lo {
            "every cell above"
        } else if m > scale.hi {
            "every cell below"
        } else {
            "on the bar"
        };
        rows.push((3, format!("{name} {}", fmt_val(m)), on.into()));
    }
    rows
}

fn line_legend<DB: DrawingBackend>(
    bar: &DrawingArea<DB, Shift>,
    h: &Heatmap,
    scale: &Scale,
) -> Res {
    let (_, bh) = bar.dim_in_pixel();
    let font = ("sans-serif", 11).into_font().color(&BLACK);
    let left = Pos::new(HPos::Left, VPos::Center);
    let rows = legend_rows(h, scale);
    let mut y = bh as i32 - 12 - 30 * rows.len() as i32 + 15;
    for (kind, a, b) in rows {
        match kind {
            0 => {
                bar.draw(&PathElement::new(
                    vec![(4, y), (22, y)],
                    BLACK.stroke_width(5),
                ))
                .map_err(e)?;
                bar.draw(&PathElement::new(
                    vec![(4, y), (22, y)],
                    WHITE.stroke_width(2),
                ))
                .map_err(e)?;
            }
            1 => {
                bar.draw(&PathElement::new(
                    vec![(4, y), (22, y)],
                    BLACK.stroke_width(5),
                ))
                .map_err(e)?;
                bar.draw(&DashedPathElement::new(
                    vec![(4, y), (22, y)],
                    5,
                    3,
                    RGBColor(255, 80, 160).stroke_width(2),
                ))
                .map_err(e)?;
            }
            2 => {
                bar.draw(&Rectangle::new(
                    [(6, y - 6), (20, y + 6)],
                    RGBColor(200, 200, 200).filled(),
                ))
                .map_err(e)?;
            }
            _ => {
                bar.draw(&PathElement::new(
                    vec![(4, y), (22, y)],
                    BLACK.stroke_width(3),
                ))
                .map_err(e)?;
            }
        }
        bar.draw(&Text::new(a, (27, y - 6), font.pos(left)))
            .map_err(e)?;
        bar.draw(&Text::new(b, (27, y + 7), font.pos(left)))
            .map_err(e)?;
        y += 30;
    }
    Ok(())
}

/// The legend of a map of classes: each class's colour, label and how many cells it has.
fn class_legend<DB: DrawingBackend>(bar: &DrawingArea<DB, Shift>, h: &Heatmap) -> Res {
    let font = ("sans-serif", 11).into_font();
    let count = |k: usize| {
        h.values
            .iter()
            .flatten()
            .filter(|v| v.is_some_and(|v| v as usize == k))
            .count()
    };
    bar.draw(&Text::new(
        h.scale_label.to_string(),
        (4, 30),
        font.color(&BLACK).pos(Pos::new(HPos::Left, VPos::Center)),
    ))
    .map_err(e)?;
    for (k, c) in h.classes.iter().enumerate() {
        let y = 60 + 56 * k as i32;
        bar.draw(&Rectangle::new(
            [(4, y - 8), (20, y + 8)],
            c.colour.filled(),
        ))
        .map_err(e)?;
        bar.draw(&Rectangle::new(
            [(4, y - 8), (20, y + 8)],
            BLACK.stroke_width(1),
        ))
        .map_err(e)?;
        // The label's name, its parenthesis, and the count, a line each.
        let (a, b) = c
            .label
            .split_once(" (")
            .map_or((c.label.to_string(), String::new()), |(a, b)| {
                (a.to_string(), format!("({b}"))
            });
        let n = count(k);
        let cells = format!("{n} cell{}", if n == 1 { "" } else { "s" });
        let lines = if b.is_empty() {
            vec![(a, -7), (cells, 8)]
        } else {
            vec![(a, -7), (b, 8), (cells, 23)]
        };
        for (line, dy) in lines {
            bar.draw(&Text::new(
                line,
                (25, y + dy),
                font.color(&BLACK).pos(Pos::new(HPos::Left, VPos::Center)),
            ))
            .map_err(e)?;
        }
    }
    Ok(())
}

/// Decimals for a heatmap of fractions: the fewest (at most three) that write every value
/// exactly, so 100 runs per cell read `0.99` and `0.05`, not `0.990` and `0.050`, and a
/// map of single runs reads `0` and `1`.
pub(crate) fn fraction_decimals(values: impl Iterator<Item = f64>) -> usize {
    let vs: Vec<f64> = values.collect();
    (0..3)
        .find(|&d| {
            let k = 10f64.powi(d as i32);
            vs.iter().all(|v| ((v * k).round() - v * k).abs() < 1e-9)
        })
        .unwrap_or(3)
}

/// One cell's value: a fraction with `decimals` (`0.00` too), else three significant
/// digits in 0.001–1000 (`0.00525`, `0.0230`, `0.129`, `12.3`) and scientific notation
/// outside.
pub(crate) fn cell_val(v: f64, fraction: Option<usize>) -> String {
    let a = v.abs();
    match fraction {
        Some(d) => format!("{v:.d$}"),
        _ if v == 0.0 => "0".into(),
        None if (0.001..1000.0).contains(&a) => {
            let d = (2 - a.log10().floor() as i32).max(0) as usize;
            format!("{v:.d$}")
        }
        None => format!("{v:.2e}"),
    }
}

/// The colour bar beside a heatmap: the scale's colours from `lo` to `hi`, labelled.
fn colour_bar<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    bar: &DrawingArea<DB, Shift>,
    label: &str,
    scale: Scale,
    mark: Option<(f64, &str)>,
    bottom: u32,
) -> Res {
    let Scale { lo, hi, log } = scale;
    let mut cb = ChartBuilder::on(bar);
    cb.margin_top(22)
        .margin_bottom(bottom)
        .margin_right(10)
        .y_label_area_size(60)
        .caption(label, ("sans-serif", 12));
    if log {
        // Linear in log10 units, labelled by hand at 1, 2 and 5 times each power of ten
        // (plotters labels a log axis at its decades only: two labels on a short bar).
        let (la, lb) = (lo.log10(), hi.log10());
        let mut c = cb.build_cartesian_2d(0.0..1.0, la..lb).map_err(e)?;
        c.configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_labels(0)
            .y_label_formatter(&|_| String::new())
            .draw()
            .map_err(e)?;
        let n = 100;
        c.draw_series((0..n).map(|k| {
            let (a, b) = (
                la + (lb - la) * k as f64 / n as f64,
                la + (lb - la) * (k + 1) as f64 / n as f64,
            );
            Rectangle::new(
                [(0.0, a), (1.0, b)],
                ViridisRGB::get_color(k as f64 / n as f64).filled(),
            )
        }))
        .map_err(e)?;
        let style = ("sans-serif", 11)
            .into_font()
            .color(&BLACK)
            .pos(Pos::new(HPos::Right, VPos::Center));
        for d in (la.floor() as i32)..=(lb.ceil() as i32) {
            for m in [1.0, 2.0, 5.0] {
                let v = m * 10f64.powi(d);
                let lv = v.log10();
                if lv < la - 1e-9 || lv > lb + 1e-9 {
                    continue;
                }
                // Backend pixels to the area's own (it starts below the title).
                let (x, y) = c.backend_coord(&(0.0, lv));
                let (bx, by) = root.get_base_pixel();
                let (x, y) = (x - bx, y - by);
                root.draw(&Text::new(fmt_val(v), (x - 6, y), style.clone()))
                    .map_err(e)?;
                root.draw(&PathElement::new(
                    vec![(x - 4, y), (x, y)],
                    BLACK.stroke_width(1),
                ))
                .map_err(e)?;
            }
        }
        if let Some((m, _)) = mark.filter(|m| m.0 > 0.0 && (la..=lb).contains(&m.0.log10())) {
            c.draw_series(LineSeries::new(
                [(0.0, m.log10()), (1.0, m.log10())],
                BLACK.stroke_width(3),
            ))
            .map_err(e)?;
        }
    } else {
        let mut c = cb.build_cartesian_2d(0.0..1.0, lo..hi).map_err(e)?;
        c.configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_label_formatter(&|v| fmt_val(*v))
            .label_style(("sans-serif", 11))
            .draw()
            .map_err(e)?;
        let n = 100;
        c.draw_series((0..n).map(|k| {
            let (a, b) = (
                lo + (hi - lo) * k as f64 / n as f64,
                lo + (hi - lo) * (k + 1) as f64 / n as f64,
            );
            Rectangle::new(
                [(0.0, a), (1.0, b)],
                ViridisRGB::get_color(k as f64 / n as f64).filled(),
            )
        }))
        .map_err(e)?;
        if let Some((m, _)) = mark.filter(|m| (lo..=hi).contains(&m.0)) {
            c.draw_series(LineSeries::new([(0.0, m), (1.0, m)], BLACK.stroke_width(3)))
                .map_err(e)?;
        }
    }
    Ok(())
}

pub fn heatmap(stem: &Path, h: &Heatmap) -> Result<PathBuf, String> {
    // Wide enough for a four-digit label in every column.
    let w = (230 + 44 * h.x_ticks.len() as u32).clamp(760, 1600);
    both(
        stem,
        (w, 520),
        |a| draw_heatmap(a, h),
        |a| draw_heatmap(a, h),
    )
}
