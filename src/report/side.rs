//! The HTML page's heatmaps of the controllers side by side, one statistic on one colour
//! scale: inline SVG, each cell with its value written in it where it fits and all its
//! numbers in a `<title>` (shown on hover), the linear loop's ρ = 1 line and the dashed
//! outline of the cells shown not to fail as on the PNG heatmaps, the cells laid out in
//! proportion to the swept values ([`layout::CellAxis`]).

use std::fmt::Write as _;

use plotters::style::colors::colormaps::ViridisRGB;

use super::format::{axis_label, cell_title, coord, esc};
use super::heatmap::{Scale, cell_val, fraction_decimals, text_width};
use super::layout::{self, CellAxis};
use crate::analysis::aggregate::{CellSummary, find};
use crate::analysis::margins::no_fail_grid;
use crate::results::read::Results;

/// One statistic of the side-by-side heatmaps.
pub(super) struct Stat {
    pub title: &'static str,
    unit: &'static str,
    get: fn(&CellSummary) -> Option<f64>,
    fraction: bool,
}

pub(super) const STATS: [Stat; 3] = [
    Stat {
        title: "Failure probability (fraction of runs diverged)",
        unit: "",
        get: |c| Some(c.diverged_frac),
        fraction: true,
    },
    Stat {
        title: "Median of the ultimate bound ub",
        unit: " rad",
        get: |c| c.metric("ub").quantile("p50").map(|q| q.value),
        fraction: false,
    },
    Stat {
        title: "p95 of the ultimate bound ub",
        unit: " rad",
        get: |c| c.metric("ub").quantile("p95").map(|q| q.value),
        fraction: false,
    },
];

fn hex(v: f64) -> String {
    let c = ViridisRGB::get_color(v.clamp(0.0, 1.0));
    format!("#{:02x}{:02x}{:02x}", c.0, c.1, c.2)
}

/// Drawing units to pixels over one axis of the map (`flip`: the vertical one, growing up).
struct Px {
    lo: f64,
    hi: f64,
    at: f64,
    len: f64,
    flip: bool,
}

impl Px {
    fn of(a: &CellAxis, at: usize, len: usize, flip: bool) -> Px {
        let (lo, hi) = a.range();
        Px {
            lo,
            hi,
            at: at as f64,
            len: len as f64,
            flip,
        }
    }

    fn px(&self, t: f64) -> f64 {
        let f = (t - self.lo) / (self.hi - self.lo);
        self.at + self.len * if self.flip { 1.0 - f } else { f }
    }
}

/// The map's geometry: pixel size and the axes' layouts.
struct Frame {
    lx: CellAxis,
    ly: Option<CellAxis>,
    x: Px,
    y: Px,
    plot: (usize, usize),
}

const LEFT: usize = 84;
const TOP: usize = 28;
const BOTTOM: usize = 46;

impl Frame {
    /// A cell's rectangle: x, y, width, height in pixels.
    fn rect(&self, i: usize, j: usize) -> (f64, f64, f64, f64) {
        let (a, b) = self.lx.cell(i);
        let (x0, x1) = (self.x.px(a), self.x.px(b));
        let (y0, y1) = match &self.ly {
            Some(ly) => {
                let (c, d) = ly.cell(j);
                (self.y.px(d), self.y.px(c))
            }
            None => (TOP as f64, (TOP + self.plot.1) as f64),
        };
        (x0, y0, x1 - x0, y1 - y0)
    }
}

/// The controllers' heatmaps of one statistic side by side, on one colour scale, over the
/// first swept axis (columns) and the second (rows; one row with one axis).
pub(super) fn side_by_side(res: &Results, st: &Stat) -> String {
    let (s, cells) = (&res.study, &res.agg.cells);
    let ax = &s.sweep[0];
    let ay = s.sweep.get(1);
    let (nx, ny) = (ax.values.len(), ay.map_or(1, |a| a.values.len()));
    let scale = Scale::of(cells.iter().filter_map(|c| (st.get)(c)), st.fraction);
    let cw = (360 / nx).clamp(14, 48);
    let ch = if ay.is_some() {
        (280 / ny).clamp(14, 40)
    } else {
        36
    };
    let plot = (nx * cw, ny * ch);
    let lx = CellAxis::of(&ax.values);
    let ly = ay.map(|a| CellAxis::of(&a.values));
    let f = Frame {
        x: Px::of(&lx, LEFT, plot.0, false),
        y: ly.as_ref().map_or(Px::of(&lx, TOP, plot.1, true), |l| {
            Px::of(l, TOP, plot.1, true)
        }),
        lx,
        ly,
        plot,
    };
    let decimals = st.fraction.then(|| {
        fraction_decimals(
            cells
                .iter()
                .filter_map(|c| (st.get)(c))
                .filter(|v| v.is_finite()),
        )
    });
    let mut out = String::from("<div class=\"side\">");
    for (ci, c) in s.controllers.iter().enumerate() {
        let (w, h) = (LEFT + plot.0 + 12, TOP + plot.1 + BOTTOM);
        let _ = write!(
            out,
            "<svg role=\"img\" aria-label=\"{}: {}\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" xmlns=\"http://www.w3.org/2000/svg\" font-family=\"sans-serif\" font-size=\"12\">",
            esc(c.name()),
            esc(st.title)
        );
        let _ = write!(
            out,
            "<text x=\"{}\" y=\"16\" text-anchor=\"middle\" font-size=\"14\">{}</text>",
            LEFT + plot.0 / 2,
            esc(c.name())
        );
        let mut labels = String::new();
        for j in 0..ny {
            for i in 0..nx {
                let Some(x) = find(cells, (i + j * nx) as u64, c.name()) else {
                    continue;
                };
                let v = (st.get)(x).filter(|v| v.is_finite());
                let fill = v.map_or("#9e9e9e".into(), |v| hex(scale.norm(v)));
                let (px, py, pw, ph) = f.rect(i, j);
                let _ = write!(
                    out,
                    "<rect x=\"{px:.1}\" y=\"{py:.1}\" width=\"{pw:.1}\" height=\"{ph:.1}\" fill=\"{fill}\" stroke=\"#fff\" stroke-width=\"0.5\"><title>{}\n{}: {}{}</title></rect>",
                    esc(&cell_title(x)),
                    esc(st.title),
                    v.map_or("∞".into(), |v| cell_val(v, decimals)),
                    st.unit
                );
                // The value in the cell where it fits (after every cell, so no cell hides it).
                let text = v.map_or("div".into(), |v| cell_val(v, decimals));
                let tw = text_width(&text);
                if pw >= tw + 3.0 && ph >= 14.0 {
                    let ink = match v {
                        None => "#333",
                        Some(v) if scale.norm(v) > 0.6 => "#000",
                        Some(_) => "#fff",
                    };
                    // On a patch of the cell's colour, so a line passes behind the number.
                    let (cx, cy) = (px + pw / 2.0, py + ph / 2.0);
                    let _ = write!(
                        labels,
                        "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"13\" fill=\"{fill}\" pointer-events=\"none\"/><text x=\"{cx:.1}\" y=\"{cy:.1}\" text-anchor=\"middle\" dominant-baseline=\"central\" font-size=\"11\" fill=\"{ink}\" pointer-events=\"none\">{text}</text>",
                        cx - tw / 2.0 - 1.5,
                        cy - 6.5,
                        tw + 3.0,
                    );
                }
            }
        }
        out.push_str(&lines(res, &f, ci, c.name()));
        out.push_str(&labels);
        out.push_str(&axes(res, &f));
        out.push_str("</svg>");
    }
    out.push_str(&colour_bar(scale, st.unit));
    out.push_str("</div>");
    out
}

/// The ρ = 1 line (two axes, where the linear loop has one) and the dashed outline of the
/// cells shown not to fail, as the PNG heatmaps draw them.
fn lines(res: &Results, f: &Frame, ci: usize, controller: &str) -> String {
    let mut out = String::new();
    let Some(ly) = &f.ly else {
        return out;
    };
    let path = |pts: &[(f64, f64)]| -> String {
        pts.iter()
            .enumerate()
            .map(|(k, (x, y))| format!("{}{x:.1} {y:.1}", if k == 0 { "M" } else { " L" }))
            .collect()
    };
    let rho = res
        .linear
        .controllers
        .get(ci)
        .map(|l| l.segments())
        .unwrap_or_default();
    if !rho.is_empty() {
        let d: String = rho
            .iter()
            .map(|[a, b]| {
                path(&[
                    (f.x.px(f.lx.at(a.0)), f.y.px(ly.at(a.1))),
                    (f.x.px(f.lx.at(b.0)), f.y.px(ly.at(b.1))),
                ])
            })
            .collect::<Vec<_>>()
            .join(" ");
        let _ = write!(
            out,
            "<path d=\"{d}\" fill=\"none\" stroke=\"#000\" stroke-width=\"4\" stroke-linecap=\"round\"/><path d=\"{d}\" fill=\"none\" stroke=\"#fff\" stroke-width=\"1.6\" stroke-linecap=\"round\"/>"
        );
    }
    for line in layout::outline(&no_fail_grid(&res.study, &res.agg.cells, controller)) {
        let pts: Vec<(f64, f64)> = line
            .iter()
            .map(|&(i, j)| (f.x.px(f.lx.edge(i)), f.y.px(ly.edge(j))))
            .collect();
        let d = path(&pts);
        let _ = write!(
            out,
            "<path d=\"{d}\" fill=\"none\" stroke=\"#000\" stroke-width=\"4\"/><path d=\"{d}\" fill=\"none\" stroke=\"#ff50a0\" stroke-width=\"1.6\" stroke-dasharray=\"6 4\"/>"
        );
    }
    out
}

/// The axes' ticks (every value where the labels fit, else the first, middle and last)
/// and titles.
fn axes(res: &Results, f: &Frame) -> String {
    let s = &res.study;
    let mut out = String::new();
    let ax = &s.sweep[0];
    let (nx, bottom) = (ax.values.len(), TOP + f.plot.1);
    let fits = |n: usize, room: f64, widest: f64| room / n as f64 >= widest + 6.0;
    let picks = |n: usize, all: bool| -> Vec<usize> {
        let mut t = if all {
            (0..n).collect()
        } else {
            vec![0, n / 2, n - 1]
        };
        t.dedup();
        t
    };
    let widest = |v: &[f64]| v.iter().map(|x| text_width(&coord(*x))).fold(0.0, f64::max);
    for i in picks(nx, fits(nx, f.plot.0 as f64, widest(&ax.values))) {
        let _ = write!(
            out,
            "<text x=\"{:.1}\" y=\"{}\" text-anchor=\"middle\">{}</text>",
            f.x.px(f.lx.centre(i)),
            bottom + 16,
            coord(ax.values[i])
        );
    }
    let _ = write!(
        out,
        "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}{}</text>",
        LEFT + f.plot.0 / 2,
        bottom + 36,
        esc(&axis_label(ax)),
        f.lx.note()
    );
    if let (Some(ay), Some(ly)) = (s.sweep.get(1), &f.ly) {
        let ny = ay.values.len();
        let _ = write!(
            out,
            "<text x=\"14\" y=\"{y}\" text-anchor=\"middle\" transform=\"rotate(270, 14, {y})\">{}{}</text>",
            esc(&axis_label(ay)),
            ly.note(),
            y = TOP + f.plot.1 / 2
        );
        for j in picks(ny, f.plot.1 as f64 / ny as f64 >= 14.0) {
            let _ = write!(
                out,
                "<text x=\"{}\" y=\"{:.1}\" text-anchor=\"end\" dominant-baseline=\"middle\">{}</text>",
                LEFT - 4,
                f.y.px(ly.centre(j)),
                coord(ay.values[j])
            );
        }
    }
    out
}

/// Tick values for a colour bar from `lo` to `hi`: on a linear scale 3 to 6 at a step of
/// 1, 2 or 5 times a power of ten; on a log scale 1, 2 and 5 times each power of ten
/// (each power alone where that gives more than 7).
pub(super) fn bar_ticks(scale: Scale) -> Vec<f64> {
    let Scale { lo, hi, log } = scale;
    if log {
        let (a, b) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
        let within = |v: f64| v >= lo * (1.0 - 1e-9) && v <= hi * (1.0 + 1e-9);
        let all: Vec<f64> = (a..=b)
            .flat_map(|d| [1.0, 2.0, 5.0].map(|m| m * 10f64.powi(d)))
            .filter(|v| within(*v))
            .collect();
        if all.len() <= 7 {
            return all;
        }
        return (a..=b)
            .map(|d| 10f64.powi(d))
            .filter(|v| within(*v))
            .collect();
    }
    let span = hi - lo;
    let raw = span / 4.0;
    let p = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * p)
        .find(|st| span / st <= 5.0)
        .unwrap_or(10.0 * p);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step + 1e-9).floor() as i64;
    (first..=last).map(|k| k as f64 * step).collect()
}

/// The colour bar the side-by-side heatmaps share, with its ticks labelled.
fn colour_bar(scale: Scale, unit: &str) -> String {
    let mut out = String::new();
    let (bw, bh) = (300usize, 14usize);
    let _ = write!(
        out,
        "<svg role=\"img\" aria-label=\"colour scale\" width=\"{}\" height=\"70\" viewBox=\"0 0 {} 70\" xmlns=\"http://www.w3.org/2000/svg\" font-family=\"sans-serif\" font-size=\"12\">",
        bw + 100,
        bw + 100
    );
    let steps = 60;
    for k in 0..steps {
        let _ = write!(
            out,
            "<rect x=\"{}\" y=\"10\" width=\"{}\" height=\"{bh}\" fill=\"{}\"/>",
            10 + k * bw / steps,
            bw / steps + 1,
            hex(k as f64 / (steps - 1) as f64)
        );
    }
    for v in bar_ticks(scale) {
        let x = 10.0 + bw as f64 * scale.norm(v).clamp(0.0, 1.0);
        let _ = write!(
            out,
            "<line x1=\"{x:.1}\" y1=\"{}\" x2=\"{x:.1}\" y2=\"{}\" stroke=\"#000\"/><text x=\"{x:.1}\" y=\"40\" text-anchor=\"middle\">{}</text>",
            10 + bh,
            14 + bh,
            coord(v)
        );
    }
    let _ = write!(
        out,
        "<rect x=\"{}\" y=\"10\" width=\"{bh}\" height=\"{bh}\" fill=\"#9e9e9e\"/><text x=\"{}\" y=\"22\">∞/none</text><text x=\"10\" y=\"62\">{}{}</text></svg>",
        bw + 24,
        bw + 42,
        if scale.log {
            "log scale"
        } else {
            "linear scale"
        },
        if unit.is_empty() {
            String::new()
        } else {
            format!(",{unit}")
        }
    );
    out
}
