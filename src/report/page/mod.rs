//! `report.md`: what was run, a summary table per controller, every chart, and a short
//! generated reading of the headline result. Built only from the saved results folder.
//!
//! The page is [`charts::ALL`] (the charts that stand for the whole study), then
//! [`SECTIONS`] in order, each a function that writes its part of the page (or nothing,
//! where the study has nothing to show there). A new chart is a function in `charts.rs`;
//! a new table or section, a function here or in a file beside it, added to the list.

mod cells;
mod charts;
mod context;
mod header;
mod reading;
mod sensitivity;
mod worst;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use self::context::Page;
use crate::analysis::margins::delay_margins;
use crate::report::format::chart_links;
use crate::results::read::Results;

/// A section of the page: its markdown, heading included ("" to leave it out).
type Section = fn(&mut Page) -> Result<String, String>;

/// The page's sections, in order.
const SECTIONS: [Section; 10] = [
    header::what_was_run,
    header::summary,
    reading,
    per_cell,
    margins,
    which_parameters_matter,
    failing_runs,
    worst_runs,
    linear_stability,
    chart_list,
];

/// Writes `report.md` and `charts/` into the results folder; returns the report's path.
pub fn generate(res: &Results) -> Result<PathBuf, String> {
    crate::results::write::replace_report(&res.dir, |into| generate_into(res, into))
        .map_err(|e| format!("{e:#}"))
}

/// Writes `report.md` and `charts/` of `res` into the folder `into`.
fn generate_into(res: &Results, into: &Path) -> Result<(), String> {
    let charts = into.join("charts");
    std::fs::create_dir_all(&charts)
        .map_err(|e| format!("cannot create {}: {e}", charts.display()))?;
    let mut page = Page {
        res,
        s: &res.study,
        cells: &res.agg.cells,
        dir: into,
        charts,
        figs: Vec::new(),
    };
    for chart in charts::ALL {
        let figs = chart(&page)?;
        page.figs.extend(figs);
    }
    let mut md = String::new();
    for section in SECTIONS {
        md.push_str(&section(&mut page)?);
    }
    let path = into.join("report.md");
    std::fs::write(&path, &md).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    crate::report::html::write(res, &md, into)?;
    Ok(())
}

fn reading(p: &mut Page) -> Result<String, String> {
    Ok(format!(
        "\n## Reading\n\n{}",
        reading::reading(p.s, p.cells)
    ))
}

fn per_cell(p: &mut Page) -> Result<String, String> {
    if p.s.n_cells() <= 1 {
        return Ok(String::new());
    }
    Ok(format!(
        "\n## Per cell\n\n{}",
        reading::breakdown(p.s, p.cells)
    ))
}

fn margins(p: &mut Page) -> Result<String, String> {
    let (s, linear) = (p.s, &p.res.linear);
    let margins = delay_margins(s, p.cells, &cells::rho_of(s, linear));
    let mut md = String::new();
    if !margins.is_empty() {
        writeln!(md, "\n## Delay margins, measured and predicted\n").ok();
        md.push_str(&cells::margins_section(s, &margins));
        if linear.skipped.is_some() {
            md.push_str("\n(The linear loop's column is empty: its stability was not computed for this study; see below.)\n");
        }
    }
    Ok(md)
}

fn which_parameters_matter(p: &mut Page) -> Result<String, String> {
    if p.s.sensitivity.is_none() {
        return Ok(String::new());
    }
    let body = sensitivity::sensitivity_section(p.s, p.res, p.cells, &p.charts, &mut p.figs)?;
    Ok(format!("\n## Which drawn parameters matter\n\n{body}"))
}

fn failing_runs(p: &mut Page) -> Result<String, String> {
    if p.s.random.is_empty() {
        return Ok(String::new());
    }
    let body = sensitivity::filtering_section(p.s, &p.res.agg.filtering);
    Ok(format!(
        "\n## What distinguishes the failing runs\n\n{body}"
    ))
}

fn worst_runs(p: &mut Page) -> Result<String, String> {
    let body = worst::worst_section(p.res, &p.charts, &mut p.figs)?;
    Ok(format!("\n## Worst runs\n\n{body}"))
}

fn linear_stability(p: &mut Page) -> Result<String, String> {
    let body = cells::stability_summary(p.s, &p.res.linear, p.cells);
    Ok(format!(
        "\n## Linear stability of the nominal loop\n\n{body}"
    ))
}

/// Every figure drawn above, then the folder's other files.
fn chart_list(p: &mut Page) -> Result<String, String> {
    let mut md = String::from("\n## Charts\n\n");
    chart_links(&mut md, p.dir, &p.figs);
    writeln!(md, "Per-instance results: {}; per cell: [cells.csv](cells.csv); the worst runs: [worst_runs.csv](worst_runs.csv); machine-readable: [summary.json](summary.json), [manifest.json](manifest.json); the study as run: [study.toml](study.toml).", match p.res.table.file() {
        Some(f) => format!("[{f}]({f})"),
        None => "not kept (the run was written with `--instances none`), their aggregates in [aggregates.json](aggregates.json)".to_string(),
    }).ok();
    Ok(md)
}
