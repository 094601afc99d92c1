//! `report.md`: what was run, a summary table per controller, every chart, and a short
//! generated reading of the headline result. Built only from the saved results folder.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::plots::{self, Dist, Heatmap, Line};
use crate::analysis::aggregate::{CellSummary, cell_summaries, controller_summaries};
use crate::analysis::stability::cells::rho_summary;
use crate::analysis::stability::stable;
use crate::analysis::stats::MetricSummary;
use crate::model::Reference;
use crate::model::metrics::metric as metric_def;
use crate::results::LinearStability;
use crate::results::read::Results;
use crate::study::{Axis, Study};

fn metric<'a>(c: &'a CellSummary, name: &str) -> &'a MetricSummary {
    c.metric(name)
}

/// The value of quantile `label` (`"p95"`).
fn q(m: &MetricSummary, label: &str) -> Option<f64> {
    m.quantile(label).map(|q| q.value)
}

fn g(x: Option<f64>) -> String {
    match x {
        None => "–".into(),
        Some(0.0) => "0".into(),
        Some(v) if (1e-3..1e4).contains(&v.abs()) => format!("{v:.4}"),
        Some(v) => format!("{v:.3e}"),
    }
}

/// One heatmap statistic: file tag, what it shows, colour-bar label, how to read it from
/// a cell, and whether it is a fraction (fixed 0–1 scale).
type Stat<'a> = (
    &'a str,
    &'a str,
    &'a str,
    Box<dyn Fn(&CellSummary) -> Option<f64> + 'a>,
    bool,
);

/// One section per chart: its title, the PNG inline (linked relative to `dir`), the SVG.
pub(crate) fn chart_links(md: &mut String, dir: &Path, figs: &[(String, PathBuf)]) {
    for (title, png) in figs {
        let rel = png.strip_prefix(dir).unwrap_or(png).display().to_string();
        let svg = Path::new(&rel).with_extension("svg").display().to_string();
        writeln!(md, "### {title}\n\n![{title}]({rel})\n\n([SVG]({svg}))\n").ok();
    }
}

/// An axis title: key and unit.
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

pub(crate) fn axis_label(a: &Axis) -> String {
    format!("{} [{}]", a.key, a.def.unit)
}

/// Writes `report.md` and `charts/` into the results folder; returns the report's path.
pub fn generate(res: &Results) -> Result<PathBuf, String> {
    let s = &res.study;
    let dir = &res.dir;
    let charts = dir.join("charts");
    if charts.exists() {
        std::fs::remove_dir_all(&charts)
            .map_err(|e| format!("cannot replace {}: {e}", charts.display()))?;
    }
    std::fs::create_dir_all(&charts)
        .map_err(|e| format!("cannot create {}: {e}", charts.display()))?;
    let cells = cell_summaries(s, &res.metrics);
    let per_ctrl = controller_summaries(s, &res.metrics);
    let mut md = String::new();
    let mut figs: Vec<(String, PathBuf)> = Vec::new();

    // --- the linear nominal loop's spectral radius per cell, as saved by the run
    let linear: &LinearStability = &res.linear;

    // --- heatmaps over two axes
    if s.sweep.len() == 2 {
        let (ax, ay) = (&s.sweep[0], &s.sweep[1]);
        let (nx, ny) = (ax.values.len(), ay.values.len());
        for (ci, c) in s.controllers.iter().enumerate() {
            let contour = &linear.controllers[ci].segments();
            let line = if contour.is_empty() {
                ""
            } else {
                " (line: ρ = 1 of the linear loop)"
            };
            let grid = |f: &dyn Fn(&CellSummary) -> Option<f64>| -> Vec<Vec<Option<f64>>> {
                (0..ny)
                    .map(|j| {
                        (0..nx)
                            .map(|i| {
                                cells
                                    .iter()
                                    .find(|x| {
                                        x.cell == (i + j * nx) as u64 && x.controller == c.name()
                                    })
                                    .and_then(f)
                            })
                            .collect()
                    })
                    .collect()
            };
            let stats: [Stat; 4] = [
                (
                    "ub_p50",
                    "median of the ultimate bound ub",
                    "ub p50 [rad]",
                    Box::new(|x| q(metric(x, "ub"), "p50")),
                    false,
                ),
                (
                    "ub_p95",
                    "p95 of the ultimate bound ub",
                    "ub p95 [rad]",
                    Box::new(|x| q(metric(x, "ub"), "p95")),
                    false,
                ),
                (
                    "diverged",
                    "fraction of runs diverged",
                    "fraction",
                    Box::new(|x| Some(x.diverged_frac)),
                    true,
                ),
                (
                    "ise1_p50",
                    "median ISE of joint 1",
                    "ise_1 p50 [rad² s]",
                    Box::new(|x| q(metric(x, "ise_1"), "p50")),
                    false,
                ),
            ];
            for (tag, what, scale, f, unit) in stats {
                let values = grid(&*f);
                let title = format!("{}: {what}{line}", c.name());
                let stem = charts.join(format!("heat_{}_{tag}", c.name()));
                let png = plots::heatmap(
                    &stem,
                    &Heatmap {
                        title: &title,
                        x_label: &axis_label(ax),
                        y_label: &axis_label(ay),
                        x_ticks: &ax.values,
                        y_ticks: &ay.values,
                        values: &values,
                        scale_label: scale,
                        annotate: nx * ny <= 120,
                        unit_range: unit,
                        contour,
                        precise: false,
                    },
                )?;
                figs.push((title, png));
            }
        }
    }

    // --- distributions
    let dists = |name: &str| -> Vec<Dist> {
        let nc = s.controllers.len();
        s.controllers
            .iter()
            .enumerate()
            .map(|(ci, c)| {
                let runs: Vec<_> = res.metrics.iter().skip(ci).step_by(nc).collect();
                let values: Vec<f64> = runs
                    .iter()
                    .filter_map(|m| metric_def(name).and_then(|d| d.get(m)))
                    .collect();
                let summ = metric(
                    per_ctrl
                        .iter()
                        .find(|x| x.controller == c.name())
                        .expect("controller"),
                    name,
                );
                Dist {
                    controller: c.name(),
                    n: runs.len(),
                    values,
                    p95: q(summ, "p95"),
                }
            })
            .collect()
    };
    let mut dist_metrics = vec![("ub", "ultimate bound ub [rad]", "ub")];
    if matches!(s.reference, Reference::Circle { .. }) {
        dist_metrics.push(("ee_ub", "end-effector ultimate bound ee_ub [m]", "ee"));
    }
    for (name, label, tag) in dist_metrics {
        let ds = dists(name);
        let t = format!("{name} over all runs: empirical CDF (dashed: p95)");
        figs.push((
            t.clone(),
            plots::ecdf(&charts.join(format!("{tag}_ecdf")), &t, label, &ds)?,
        ));
        let t = format!("{name} over all runs: histogram (dashed: p95)");
        figs.push((
            t.clone(),
            plots::histogram(&charts.join(format!("{tag}_hist")), &t, label, &ds)?,
        ));
    }

    // --- the paper's comparison: ISE per joint against a swept delay
    if s.sweep.len() == 1 && s.sweep[0].key == "plant.delay" {
        let ax = &s.sweep[0];
        let joints: Vec<(String, Vec<Line>)> = ["ise_1", "ise_2"]
            .iter()
            .enumerate()
            .map(|(k, name)| {
                let lines = s
                    .controllers
                    .iter()
                    .map(|c| Line {
                        controller: c.name(),
                        points: cells
                            .iter()
                            .filter(|x| x.controller == c.name())
                            .map(|x| {
                                (
                                    ax.values[x.cell as usize],
                                    if x.diverged == x.n {
                                        None
                                    } else {
                                        q(metric(x, name), "p50")
                                    },
                                )
                            })
                            .collect(),
                    })
                    .collect();
                (format!("joint {}: median ISE (× diverged)", k + 1), lines)
            })
            .collect();
        let t = "ISE per joint against the true delay (cf. the paper's Figs. 7–9)".to_string();
        figs.push((
            t,
            plots::ise_vs_delay(&charts.join("ise_vs_delay"), &axis_label(ax), &joints)?,
        ));
    }

    // --- ρ of the linear nominal loop: heatmaps (two axes) or a line (one axis)
    figs.extend(super::stability::rho_charts(s, linear, &charts)?);

    // --- the page
    let m = &res.manifest;
    let gm = |k: &str| {
        m.get(k)
            .map(|v| v.to_string().trim_matches('"').to_string())
            .unwrap_or_else(|| "?".into())
    };
    writeln!(md, "# mc-study report: {}\n", s.name).ok();
    if !s.description.is_empty() {
        writeln!(md, "{}\n", s.description).ok();
    }
    writeln!(md, "## What was run\n").ok();
    writeln!(md, "| | |\n|---|---|").ok();
    for (k, v) in [
        ("study file", gm("study_file")),
        (
            "cells × samples",
            format!(
                "{} × {} = {} instances",
                s.n_cells(),
                s.samples,
                s.n_instances()
            ),
        ),
        (
            "controllers",
            s.controllers
                .iter()
                .map(|c| c.name())
                .collect::<Vec<_>>()
                .join(", "),
        ),
        (
            "runs",
            match m
                .get("copied_runs")
                .and_then(|v| v.as_u64())
                .filter(|&c| c > 0)
            {
                None => format!("{} of {} plant steps each", s.n_jobs(), s.steps_per_job()),
                Some(c) => format!(
                    "{} of {} plant steps each ({c} of them copied from an equal run: a swept parameter that does not act, below)",
                    s.n_jobs(),
                    s.steps_per_job()
                ),
            },
        ),
        (
            "sweep",
            if s.sweep.is_empty() {
                "none".into()
            } else {
                s.sweep
                    .iter()
                    .map(|a| {
                        format!(
                            "{} ({} values, {}–{})",
                            a.key,
                            a.values.len(),
                            g(Some(a.values[0])),
                            g(a.values.last().copied())
                        )
                    })
                    .collect::<Vec<_>>()
                    .join("; ")
            },
        ),
        (
            "random",
            if s.random.is_empty() {
                "none".into()
            } else {
                s.random
                    .iter()
                    .map(|r| r.key.clone())
                    .collect::<Vec<_>>()
                    .join(", ")
            },
        ),
        (
            "assumed delay",
            if s.nominal.assumed_follows_true() {
                "follows each instance's true delay".into()
            } else {
                format!("{} s", s.nominal.get(crate::study::P::ASSUMED_DELAY))
            },
        ),
        (
            "backend",
            format!(
                "{} ({}, {} threads)",
                gm("backend"),
                gm("precision"),
                gm("threads")
            ),
        ),
        (
            "wall time",
            format!("{} s", g(m.get("wall_s").and_then(|v| v.as_f64()))),
        ),
        (
            "instance-steps/s",
            g(m.get("instance_steps_per_s").and_then(|v| v.as_f64())),
        ),
        ("seed, commit", format!("{}, {}", s.seed, gm("git_commit"))),
    ] {
        writeln!(md, "| {k} | {v} |").ok();
    }
    inert_list(
        &mut md,
        s,
        "the study's cells repeat the same runs along them; the reading below leaves them out",
    );
    writeln!(md, "\n## Summary per controller\n").ok();
    writeln!(md, "Over all runs of the study; quantiles over the runs that did not diverge, with 95 % distribution-free intervals; diverged fraction with its 95 % Clopper–Pearson interval.\n").ok();
    writeln!(md, "| controller | runs | diverged | ub p50 [rad] | ub p95 [rad] | ub p99 [rad] | mean ISE₁ | mean ISE₂ |\n|---|---|---|---|---|---|---|---|").ok();
    for c in &per_ctrl {
        let ub = metric(c, "ub");
        let qi = |label: &str| {
            ub.quantile(label).map_or("–".into(), |x| {
                format!("{} [{}, {}]", g(Some(x.value)), g(x.lo), g(x.hi))
            })
        };
        writeln!(
            md,
            "| {} | {} | {:.1} % [{:.1}, {:.1}] | {} | {} | {} | {} | {} |",
            c.controller,
            c.n,
            100.0 * c.diverged_frac,
            100.0 * c.diverged_ci95.0,
            100.0 * c.diverged_ci95.1,
            qi("p50"),
            qi("p95"),
            qi("p99"),
            g(metric(c, "ise_1").mean),
            g(metric(c, "ise_2").mean)
        )
        .ok();
    }
    writeln!(md, "\n## Reading\n").ok();
    md.push_str(&reading(s, &cells));
    writeln!(md, "\n## Linear stability of the nominal loop\n").ok();
    md.push_str(&stability_summary(s, linear, &cells));
    writeln!(md, "\n## Charts\n").ok();
    chart_links(&mut md, dir, &figs);
    writeln!(md, "Per-instance results: [instances.csv](instances.csv); per cell: [cells.csv](cells.csv); machine-readable: [summary.json](summary.json), [manifest.json](manifest.json); the study as run: [study.toml](study.toml).").ok();
    let path = dir.join("report.md");
    std::fs::write(&path, md).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    Ok(path)
}

/// Per controller: in how many cells the linear nominal loop is stable, the range of ρ, and
/// how often the Monte Carlo runs diverged on either side of ρ = 1.
fn stability_summary(s: &Study, linear: &LinearStability, cells: &[CellSummary]) -> String {
    let mut out = String::from(
        "The exact sampled-data model of each cell's loop with the plant replaced by the nominal double integrator `ÿ = ka v(t − τ)` (randomized parameters at their nominal values); ρ < 1 means its error dynamics are exponentially stable. It is the paper's condition on the linear dominant part, not a guarantee for the arm with friction, backlash and saturation (README, *Stability charts*). Delay margins: `mc-study stability`.\n\n| controller | cells with ρ < 1 | ρ min | ρ max | runs diverged where ρ < 1 | where ρ ≥ 1 |\n|---|---|---|---|---|---|\n",
    );
    for (c, r) in s
        .controllers
        .iter()
        .zip(linear.controllers.iter().map(|c| &c.rho))
    {
        let (n_stable, lo, hi) = rho_summary(r);
        // (diverged, runs) over the cells on each side.
        let mut side = [(0u64, 0u64); 2];
        for x in cells.iter().filter(|x| x.controller == c.name()) {
            let k = usize::from(!stable(r[x.cell as usize]));
            side[k].0 += x.diverged;
            side[k].1 += x.n;
        }
        let frac = |(d, n): (u64, u64)| {
            if n == 0 {
                "–".to_string()
            } else {
                format!("{d} of {n} ({:.1} %)", 100.0 * d as f64 / n as f64)
            }
        };
        writeln!(
            out,
            "| {} | {n_stable} of {} | {lo:.5} | {hi:.5} | {} | {} |",
            c.name(),
            r.len(),
            frac(side[0]),
            frac(side[1])
        )
        .ok();
    }
    out
}

/// Orders cells from the least bad: fewest runs diverged, then the smallest p95 of ub.
fn least_bad(a: &CellSummary, b: &CellSummary) -> std::cmp::Ordering {
    let p95 = |c: &CellSummary| q(metric(c, "ub"), "p95").unwrap_or(f64::INFINITY);
    a.diverged_frac
        .total_cmp(&b.diverged_frac)
        .then(p95(a).total_cmp(&p95(b)))
}

/// The reading of one controller's cells along the delay axis: (true delay, cell), in
/// the axis's order.
fn delay_reading(
    name: &str,
    mine: &[(f64, &CellSummary)],
    ok: &dyn Fn(&CellSummary) -> bool,
) -> String {
    let robust: Vec<usize> = (0..mine.len()).filter(|&i| ok(mine[i].1)).collect();
    let mut line = match (robust.first(), robust.last()) {
        (Some(&i0), Some(&i1)) => {
            let mut l = if i0 == 0 {
                format!(
                    "- **{name}** is robust up to a true delay of {} s",
                    g(Some(mine[i1].0))
                )
            } else {
                format!(
                    "- **{name}** is robust for true delays of {}–{} s",
                    g(Some(mine[i0].0)),
                    g(Some(mine[i1].0))
                )
            };
            if i1 - i0 + 1 > robust.len() {
                l.push_str(&format!(
                    " (at {} of the {} delays in that range)",
                    robust.len(),
                    i1 - i0 + 1
                ));
            }
            l
        }
        _ => format!("- **{name}** is not robust at any swept delay"),
    };
    // Where runs diverge, as runs of neighbouring delays: a mismatched predictor fails
    // on both sides of its assumed delay, so "from d on" would not do.
    let mut spans: Vec<(f64, f64, f64)> = Vec::new();
    let mut prev_div = false;
    for (v, x) in mine {
        let div = x.diverged > 0;
        match spans.last_mut() {
            Some(sp) if div && prev_div => {
                sp.1 = *v;
                sp.2 = sp.2.max(x.diverged_frac);
            }
            _ if div => spans.push((*v, *v, x.diverged_frac)),
            _ => {}
        }
        prev_div = div;
    }
    if !spans.is_empty() {
        let parts: Vec<String> = spans
            .iter()
            .map(|&(lo, hi, f)| {
                if lo == hi {
                    format!("{} s ({:.0} %)", g(Some(lo)), 100.0 * f)
                } else {
                    format!(
                        "{}–{} s (up to {:.0} %)",
                        g(Some(lo)),
                        g(Some(hi)),
                        100.0 * f
                    )
                }
            })
            .collect();
        line.push_str(&format!("; runs diverge at {}", parts.join(" and ")));
    }
    if robust.is_empty()
        && let Some((v, b)) = mine.iter().min_by(|a, b| least_bad(a.1, b.1))
    {
        line.push_str(&format!(
            ". Its best delay is {} s: {:.1} % of runs diverged, ub median {} rad, p95 {} rad",
            g(Some(*v)),
            100.0 * b.diverged_frac,
            g(q(metric(b, "ub"), "p50")),
            g(q(metric(b, "ub"), "p95"))
        ));
    }
    line.push_str(".\n");
    line
}

/// The plain-language reading: where each controller keeps p95(ub) under the study's
/// threshold with no run diverging.
fn reading(s: &Study, cells: &[CellSummary]) -> String {
    let x = s.ub_threshold;
    let ok = |c: &CellSummary| c.diverged == 0 && q(metric(c, "ub"), "p95").is_some_and(|p| p < x);
    let mut out = format!(
        "Robust here means: no run diverged and p95 of the ultimate bound `ub` stays below {x} rad (`study.ub_threshold`).\n\n"
    );
    let delay_axis = s.sweep.iter().position(|a| a.key == "plant.delay");
    match (delay_axis, s.sweep.len()) {
        (Some(0), 1) => {
            let vals = &s.sweep[0].values;
            for c in &s.controllers {
                let mine: Vec<(f64, &CellSummary)> = cells
                    .iter()
                    .filter(|x| x.controller == c.name())
                    .map(|x| (vals[x.cell as usize], x))
                    .collect();
                out.push_str(&delay_reading(c.name(), &mine, &ok));
            }
        }
        (Some(di), 2) => {
            let (da, oa) = (&s.sweep[di], &s.sweep[1 - di]);
            let nx = s.sweep[0].values.len();
            for c in &s.controllers {
                if s.inert(oa.def, *c).is_some() {
                    // The rows along the other axis repeat the same runs: read the delay
                    // axis alone, on the first row.
                    let mine: Vec<(f64, &CellSummary)> = da
                        .values
                        .iter()
                        .enumerate()
                        .filter_map(|(dj, v)| {
                            let cell = if di == 0 { dj } else { dj * nx };
                            cells
                                .iter()
                                .find(|x| x.cell == cell as u64 && x.controller == c.name())
                                .map(|x| (*v, x))
                        })
                        .collect();
                    let line = delay_reading(c.name(), &mine, &ok);
                    out.push_str(&format!(
                        "{} {} does not act on it, so this reads {} alone.\n",
                        line.trim_end(),
                        oa.key,
                        da.key
                    ));
                    continue;
                }
                let mut best: Option<(f64, usize, f64, f64)> = None;
                let mut lines = Vec::new();
                for (oj, ov) in oa.values.iter().enumerate() {
                    let passing: Vec<f64> = da
                        .values
                        .iter()
                        .enumerate()
                        .filter(|(dj, _)| {
                            let cell = if di == 0 { dj + oj * nx } else { oj + dj * nx };
                            cells
                                .iter()
                                .any(|x| x.cell == cell as u64 && x.controller == c.name() && ok(x))
                        })
                        .map(|(_, v)| *v)
                        .collect();
                    if let (Some(lo), Some(hi)) = (passing.first(), passing.last()) {
                        lines.push(format!(
                            "{} = {}: {} of {} delays, {}–{} s",
                            oa.key,
                            g(Some(*ov)),
                            passing.len(),
                            da.values.len(),
                            g(Some(*lo)),
                            g(Some(*hi))
                        ));
                        if best.is_none_or(|b| passing.len() > b.1) {
                            best = Some((*ov, passing.len(), *lo, *hi));
                        }
                    }
                }
                match best {
                    Some((ov, n, lo, hi)) => out.push_str(&format!(
                        "- **{}**: widest robust delay band at {} = {} ({} of {} swept delays, {}–{} s). By {}: {}.",
                        c.name(), oa.key, g(Some(ov)), n, da.values.len(), g(Some(lo)), g(Some(hi)), oa.key, lines.join("; ")
                    )),
                    None => out.push_str(&format!("- **{}** is not robust anywhere on this grid.", c.name())),
                }
                // The best cell by diverged fraction, then p95: what the grid does offer.
                let best_cell = cells
                    .iter()
                    .filter(|x| x.controller == c.name())
                    .min_by(|a, b| least_bad(a, b));
                if let Some(b) = best_cell {
                    let at: Vec<String> = b
                        .coords
                        .iter()
                        .map(|(k, v)| format!("{k} = {}", g(Some(*v))))
                        .collect();
                    out.push_str(&format!(
                        " Its best cell is {}: {:.1} % of runs diverged, ub median {} rad, p95 {} rad.\n",
                        at.join(", "),
                        100.0 * b.diverged_frac,
                        g(q(metric(b, "ub"), "p50")),
                        g(q(metric(b, "ub"), "p95"))
                    ));
                } else {
                    out.push('\n');
                }
            }
        }
        _ => {
            for c in cells.iter().filter(|c| c.cell == 0) {
                let p = q(metric(c, "ub"), "p95");
                out.push_str(&format!(
                    "- **{}**: p95 of ub = {} rad, {:.1} % diverged: {}.\n",
                    c.controller,
                    g(p),
                    100.0 * c.diverged_frac,
                    if ok(c) { "robust" } else { "not robust" }
                ));
            }
            if s.n_cells() > 1 {
                out.push_str("\n(The reading covers the first cell; sweep `plant.delay` to get delay margins.)\n");
            }
        }
    }
    out
}
