//! How the report pages print numbers, intervals, chart links and axis titles (report.md,
//! report.html, the stability and search pages alike).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::analysis::aggregate::CellSummary;
use crate::analysis::stats::MetricSummary;
use crate::study::{Axis, Study};

pub(crate) fn metric<'a>(c: &'a CellSummary, name: &str) -> &'a MetricSummary {
    c.metric(name)
}

/// The value of quantile `label` (`"p95"`).
pub(crate) fn q(m: &MetricSummary, label: &str) -> Option<f64> {
    m.quantile(label).map(|q| q.value)
}

/// A number as the report prints it: four decimals in 1e-3..1e4, else three digits in
/// scientific notation; a whole number without decimals (a probability of `1`, not
/// `1.0000`); `∞`, `0` and `–` (none) as such.
pub(crate) fn g(x: Option<f64>) -> String {
    match x {
        None => "–".into(),
        Some(0.0) => "0".into(),
        Some(v) if v.is_infinite() => "∞".into(),
        Some(v) if v.fract() == 0.0 && v.abs() < 1e4 => format!("{v:.0}"),
        Some(v) if (1e-3..1e4).contains(&v.abs()) => format!("{v:.4}"),
        Some(v) => format!("{v:.3e}"),
    }
}

/// A number as [`g`] writes it, without trailing zeros (`10`, not `10.0000`).
pub(crate) fn g_short(x: f64) -> String {
    let t = g(Some(x));
    if t.contains('.') && !t.contains('e') {
        t.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        t
    }
}

/// A parameter's value (a swept value, a setting) as one would type it: six significant
/// digits without trailing zeros (`0.05`, `20`, `0.03125`, `2.5e-5`), where [`g`] pads a
/// coordinate to `0.0500` and `20.0000`.
pub(crate) fn coord(v: f64) -> String {
    let trim = |t: String| {
        if t.contains('.') {
            t.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            t
        }
    };
    let a = v.abs();
    if v == 0.0 || !v.is_finite() {
        g(Some(v))
    } else if (1e-4..1e6).contains(&a) {
        let d = (5 - a.log10().floor() as i32).clamp(0, 10) as usize;
        trim(format!("{v:.d$}"))
    } else {
        let t = format!("{v:.5e}");
        let (m, x) = t.split_once('e').unwrap_or((&t, "0"));
        format!("{}e{x}", trim(m.to_string()))
    }
}

/// A quantile of `m` with its interval, `0.0230 [0.0211, 0.0263]`; `–` where there is none.
pub(crate) fn quantile_text(m: &MetricSummary, label: &str) -> String {
    m.quantile(label).map_or("–".into(), |x| {
        format!("{} [{}, {}]", g(Some(x.value)), g(x.lo), g(x.hi))
    })
}

/// The diverged fraction of `c` in per cent with its 95 % interval, `2.0 % [0.2, 7.0]`.
pub(crate) fn fail_text(c: &CellSummary) -> String {
    format!(
        "{:.1} % [{:.1}, {:.1}]",
        100.0 * c.diverged_frac,
        100.0 * c.diverged_ci95.0,
        100.0 * c.diverged_ci95.1
    )
}

/// One section per chart: its title, the PNG inline (linked relative to `dir`), the SVG.
pub(crate) fn chart_links(md: &mut String, dir: &Path, figs: &[(String, PathBuf)]) {
    for (title, png) in figs {
        let rel = png.strip_prefix(dir).unwrap_or(png).display().to_string();
        let svg = Path::new(&rel).with_extension("svg").display().to_string();
        writeln!(md, "### {title}\n\n![{title}]({rel})\n\n([SVG]({svg}))\n").ok();
    }
}

/// The study's parameters that do not act on some controller (`study::inert`), as a
/// list after a lead sentence saying what that means for the page.
pub(crate) fn inert_list(md: &mut String, s: &Study, meaning: &str) {
    let notes = s.inert_notes();
    if !notes.is_empty() {
        writeln!(md, "\nParameters that do not act ({meaning}):\n").ok();
        for n in notes {
            writeln!(md, "- {n}.").ok();
        }
    }
}

/// An axis title: key and unit.
pub(crate) fn axis_label(a: &Axis) -> String {
    format!("{} [{}]", a.key, a.def.unit)
}

/// Text for HTML: `&`, `<`, `>` and `"` as entities, so what a user wrote is never markup.
pub(crate) fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            _ => o.push(ch),
        }
    }
    o
}

fn coords_text(c: &CellSummary) -> String {
    c.coords
        .iter()
        .map(|(k, v)| format!("{k} = {}", coord(*v)))
        .collect::<Vec<_>>()
        .join(", ")
}

/// What a heatmap cell says on hover.
pub(crate) fn cell_title(c: &CellSummary) -> String {
    format!(
        "{}\n{}\nruns: {}\nfailure probability: {}\nub p50 [rad]: {}\nub p95 [rad]: {}",
        c.controller,
        coords_text(c),
        c.n,
        fail_text(c),
        quantile_text(c.metric("ub"), "p50"),
        quantile_text(c.metric("ub"), "p95")
    )
}
