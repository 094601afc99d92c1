//! `report.md`: what was run, a summary table per controller, every chart, and a short
//! generated reading of the headline result. Built only from the saved results folder.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::plots::{self, Dist, Heatmap, Line};
use crate::analysis::aggregate::{CellSummary, find};
use crate::analysis::margins::{DelayMargin, delay_margins, no_fail_grid};
use crate::analysis::stability::cells::rho_summary;
use crate::analysis::stability::contour::segments;
use crate::analysis::stability::stable;
use crate::analysis::stats::MetricSummary;
use crate::analysis::verdict::{
    Rule, Single, Verdict, holds, runs_to_bound_failures, single, verdict,
};
use crate::analysis::worst::WORST_K;
use crate::model::Reference;
use crate::results::LinearStability;
use crate::results::read::Results;
use crate::results::write::replay_command;
use crate::study::{Axis, Study};

fn metric<'a>(c: &'a CellSummary, name: &str) -> &'a MetricSummary {
    c.metric(name)
}

/// The value of quantile `label` (`"p95"`).
fn q(m: &MetricSummary, label: &str) -> Option<f64> {
    m.quantile(label).map(|q| q.value)
}

/// A number as the report prints it: four decimals in 1e-3..1e4, else three digits in
/// scientific notation; `∞`, `0` and `–` (none) as such.
pub(crate) fn g(x: Option<f64>) -> String {
    match x {
        None => "–".into(),
        Some(0.0) => "0".into(),
        Some(v) if v.is_infinite() => "∞".into(),
        Some(v) if (1e-3..1e4).contains(&v.abs()) => format!("{v:.4}"),
        Some(v) => format!("{v:.3e}"),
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
    crate::results::write::replace_report(&res.dir, |into| generate_into(res, into))
        .map_err(|e| format!("{e:#}"))
}

/// Writes `report.md` and `charts/` of `res` into the folder `into`.
fn generate_into(res: &Results, into: &Path) -> Result<(), String> {
    let s = &res.study;
    let dir = into;
    let charts = dir.join("charts");
    std::fs::create_dir_all(&charts)
        .map_err(|e| format!("cannot create {}: {e}", charts.display()))?;
    let cells: &[CellSummary] = &res.agg.cells;
    let per_ctrl = &res.agg.controllers;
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
            // Where runs stop failing (the measured boundary), from the cells' verdicts.
            let measured: Vec<[(f64, f64); 2]> = segments(&no_fail_grid(s, cells, c.name()), 0.5)
                .into_iter()
                .map(|seg| seg.map(|(x, y)| (x + 0.5, y + 0.5)))
                .collect();
            let line = match (contour.is_empty(), measured.is_empty()) {
                (true, true) => "",
                (false, true) => " (line: ρ = 1 of the linear loop)",
                (true, false) => " (dashed: runs stop failing)",
                (false, false) => " (line: ρ = 1; dashed: runs stop failing)",
            };
            let grid = |f: &dyn Fn(&CellSummary) -> Option<f64>| -> Vec<Vec<Option<f64>>> {
                (0..ny)
                    .map(|j| {
                        (0..nx)
                            .map(|i| {
                                find(cells, (i + j * nx) as u64, c.name())
                                    .and_then(f)
                                    // +∞ (a quantile reaching diverged runs): "div", grey.
                                    .filter(|v| v.is_finite())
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
                        measured: &measured,
                        precise: false,
                    },
                )?;
                figs.push((title, png));
            }
        }
    }

    // --- distributions
    let dists = |name: &str| -> Vec<Dist> {
        res.agg
            .dists
            .iter()
            .filter(|d| d.metric == name)
            .map(|d| {
                let summ = metric(
                    per_ctrl
                        .iter()
                        .find(|x| x.controller == d.controller)
                        .expect("controller"),
                    name,
                );
                Dist {
                    d,
                    p95: q(summ, "p95").filter(|v| v.is_finite()),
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
        let t = format!("{name} over all runs: empirical CDF (dashed: p95, where finite)");
        figs.push((
            t.clone(),
            plots::ecdf(&charts.join(format!("{tag}_ecdf")), &t, label, &ds)?,
        ));
        let t = format!("{name} over all runs: histogram (dashed: p95, where finite)");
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
                                    q(metric(x, name), "p50").filter(|v| v.is_finite()),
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

    // --- one axis: ub and the failure probability against it, with their intervals
    if s.sweep.len() == 1 && s.samples > 1 {
        let ax = &s.sweep[0];
        let mut ub_bands = Vec::new();
        let mut fail_bands = Vec::new();
        for c in &s.controllers {
            let mine: Vec<&CellSummary> =
                cells.iter().filter(|x| x.controller == c.name()).collect();
            for (label, dashed) in [("p50", false), ("p95", true)] {
                ub_bands.push(plots::Band {
                    controller: c.name().to_string(),
                    label: format!("{} ub {label}", c.name()),
                    dashed,
                    points: mine
                        .iter()
                        .map(|x| {
                            let qv = metric(x, "ub").quantile(label);
                            let v = qv.filter(|q| q.value.is_finite()).map(|q| {
                                let hi = q.hi.filter(|h| h.is_finite()).unwrap_or(q.value);
                                (q.lo.unwrap_or(q.value), q.value, hi)
                            });
                            (ax.values[x.cell as usize], v)
                        })
                        .collect(),
                });
            }
            fail_bands.push(plots::Band {
                controller: c.name().to_string(),
                label: c.name().to_string(),
                dashed: false,
                points: mine
                    .iter()
                    .map(|x| {
                        (
                            ax.values[x.cell as usize],
                            Some((x.diverged_ci95.0, x.diverged_frac, x.diverged_ci95.1)),
                        )
                    })
                    .collect(),
            });
        }
        let t = format!(
            "ultimate bound ub against {}: p50 (solid), p95 (dashed), 95 % intervals shaded (× : ∞)",
            ax.key
        );
        figs.push((
            t.clone(),
            plots::bands(
                &charts.join("ub_vs_axis"),
                &t,
                &axis_label(ax),
                "ub [rad]",
                &ub_bands,
                false,
            )?,
        ));
        let t = format!(
            "failure probability against {}, 95 % Clopper–Pearson intervals shaded",
            ax.key
        );
        figs.push((
            t.clone(),
            plots::bands(
                &charts.join("pfail_vs_axis"),
                &t,
                &axis_label(ax),
                "fraction of runs diverged",
                &fail_bands,
                true,
            )?,
        ));
    }

    // --- ρ of the linear nominal loop: heatmaps (two axes) or a line (one axis)
    figs.extend(super::stability::rho_charts(s, linear, &charts)?);

    // --- the page
    let m = &res.manifest;
    // The manifest's words as text (a study file's name is the user's).
    let gm = |k: &str| {
        m.get(k)
            .map(|v| match v {
                serde_json::Value::String(t) => super::text::md_line(t),
                v => super::text::md_line(&v.to_string()),
            })
            .unwrap_or_else(|| "?".into())
    };
    writeln!(md, "# mc-study report: {}\n", s.name).ok();
    if !s.description.is_empty() {
        writeln!(md, "{}\n", super::text::md_text(&s.description)).ok();
    }
    writeln!(md, "## What was run\n").ok();
    writeln!(md, "| item | value |\n|---|---|").ok();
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
            "sampling",
            match s.sampling {
                crate::study::Sampling::Random => "random (independent draws)".to_string(),
                crate::study::Sampling::Sobol => "sobol (Owen-scrambled Sobol' points)".to_string(),
            },
        ),
        ("machine", machines(m)),
        ("started", gm("started")),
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
    writeln!(md, "Pooled over every cell of the study (see the breakdown per cell below). Quantiles over all runs, a diverged run counting as ∞ (so a quantile is ∞ once that share of runs diverged), with 95 % distribution-free intervals; diverged fraction with its 95 % Clopper–Pearson interval; mean ISE over the runs that did not diverge.\n").ok();
    writeln!(md, "| controller | runs | diverged | ub p50 [rad] | ub p95 [rad] | ub p99 [rad] | mean ISE₁ (bounded runs) | mean ISE₂ (bounded runs) |\n|---|---|---|---|---|---|---|---|").ok();
    let det = s.samples == 1;
    for c in per_ctrl {
        let ub = metric(c, "ub");
        // One run per cell: the pooled runs are a sweep, not a sample; no intervals.
        let qi = |label: &str| {
            if det {
                ub.quantile(label).map_or("–".into(), |x| g(Some(x.value)))
            } else {
                quantile_text(ub, label)
            }
        };
        let div = if det {
            format!("{} of {}", c.diverged, c.n)
        } else {
            fail_text(c)
        };
        writeln!(
            md,
            "| {} | {} | {div} | {} | {} | {} | {} | {} |",
            c.controller,
            c.n,
            qi("p50"),
            qi("p95"),
            qi("p99"),
            g(metric(c, "ise_1").mean),
            g(metric(c, "ise_2").mean)
        )
        .ok();
    }
    if det {
        writeln!(md, "\nOne run per cell: these pool the sweep's cells, so they describe the grid, not a distribution of outcomes; no intervals.").ok();
    } else {
        writeln!(md, "\n– : too few runs to bound that side of the interval.").ok();
    }
    writeln!(md, "\n## Reading\n").ok();
    md.push_str(&reading(s, cells));
    if s.n_cells() > 1 {
        writeln!(md, "\n## Per cell\n").ok();
        md.push_str(&breakdown(s, cells));
    }
    let margins = delay_margins(s, cells, &rho_of(s, linear));
    if !margins.is_empty() {
        writeln!(md, "\n## Delay margins, measured and predicted\n").ok();
        md.push_str(&margins_section(s, &margins));
        if linear.skipped.is_some() {
            md.push_str("\n(The linear loop's column is empty: its stability was not computed for this study; see below.)\n");
        }
    }
    if s.sensitivity.is_some() {
        writeln!(md, "\n## Which drawn parameters matter\n").ok();
        md.push_str(&sensitivity_section(s, res, cells, &charts, &mut figs)?);
    }
    if !s.random.is_empty() {
        writeln!(md, "\n## What distinguishes the failing runs\n").ok();
        md.push_str(&filtering_section(s, &res.agg.filtering));
    }
    writeln!(md, "\n## Worst runs\n").ok();
    md.push_str(&worst_section(res, &charts, &mut figs)?);
    writeln!(md, "\n## Linear stability of the nominal loop\n").ok();
    md.push_str(&stability_summary(s, linear, cells));
    writeln!(md, "\n## Charts\n").ok();
    chart_links(&mut md, dir, &figs);
    writeln!(md, "Per-instance results: {}; per cell: [cells.csv](cells.csv); the worst runs: [worst_runs.csv](worst_runs.csv); machine-readable: [summary.json](summary.json), [manifest.json](manifest.json); the study as run: [study.toml](study.toml).", match res.table.file() {
        Some(f) => format!("[{f}]({f})"),
        None => "not kept (the run was written with `--instances none`), their aggregates in [aggregates.json](aggregates.json)".to_string(),
    }).ok();
    let path = dir.join("report.md");
    std::fs::write(&path, &md).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    super::html::write(res, &md, dir)?;
    Ok(())
}

/// Per controller: in how many cells the linear nominal loop is stable, the range of ρ, and
/// how often the Monte Carlo runs diverged on either side of ρ = 1.
fn stability_summary(s: &Study, linear: &LinearStability, cells: &[CellSummary]) -> String {
    if let Some(why) = &linear.skipped {
        return format!("The linear nominal loop's stability is {why}.\n");
    }
    let mut out = String::from(
        "The exact sampled-data model of each cell's loop with the plant replaced by the nominal double integrator `ÿ = ka v(t − τ)` (randomized parameters at their nominal values); ρ < 1 means its error dynamics are exponentially stable. It is the paper's condition on the linear dominant part, not a guarantee for the arm with friction, backlash and saturation (mc-study docs/stability.md). Delay margins: `mc-study stability`.\n\n| controller | cells with ρ < 1 | ρ min | ρ max | runs diverged where ρ < 1 | where ρ ≥ 1 |\n|---|---|---|---|---|---|\n",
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

/// How the reading judges a cell: by the verdict on its intervals, or, with one sample
/// per cell, by its one run.
struct Judge {
    rule: Rule,
    deterministic: bool,
}

impl Judge {
    fn of(s: &Study) -> Judge {
        Judge {
            rule: Rule::of(s),
            deterministic: s.samples == 1,
        }
    }
    fn ok(&self, c: &CellSummary) -> bool {
        holds(c, self.rule)
    }
    /// Runs per cell that could show what this cell does not, if it is "not shown".
    fn need(&self, c: &CellSummary) -> Option<u64> {
        match (self.deterministic, verdict(c, self.rule)) {
            (false, Verdict::NotShown { need }) => Some(need),
            _ => None,
        }
    }
    /// "is robust" or, for a deterministic sweep, "stays within the threshold".
    fn word(&self) -> &'static str {
        if self.deterministic {
            "stays bounded within the threshold"
        } else {
            "is robust"
        }
    }
    /// The verdict as a table cell.
    fn label(&self, c: &CellSummary) -> String {
        if self.deterministic {
            return match single(c, self.rule) {
                Single::Diverged => "diverged".into(),
                Single::Bounded { within: true } => "bounded, within".into(),
                Single::Bounded { within: false } => "bounded, above threshold".into(),
            };
        }
        match verdict(c, self.rule) {
            Verdict::Robust => "robust".into(),
            Verdict::NotRobust { fails: true, .. } => "not robust (fails)".into(),
            Verdict::NotRobust { .. } => "not robust (ub)".into(),
            Verdict::NotShown { need } => format!("not shown (needs ≥ {need} runs)"),
        }
    }
}

/// The reading of one controller's cells along the delay axis: (true delay, cell), in
/// the axis's order.
fn delay_reading(name: &str, mine: &[(f64, &CellSummary)], judge: &Judge) -> String {
    let robust: Vec<usize> = (0..mine.len()).filter(|&i| judge.ok(mine[i].1)).collect();
    let word = judge.word();
    let mut line = match (robust.first(), robust.last()) {
        (Some(&i0), Some(&i1)) => {
            let mut l = if i0 == 0 {
                format!(
                    "- **{name}** {word} up to a true delay of {} s",
                    g(Some(mine[i1].0))
                )
            } else {
                format!(
                    "- **{name}** {word} for true delays of {}–{} s",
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
        _ if judge.deterministic => {
            format!("- **{name}** stays within the threshold at no swept delay")
        }
        _ => format!("- **{name}** is shown robust at no swept delay"),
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
                let at = if lo == hi {
                    format!("{} s", g(Some(lo)))
                } else {
                    format!("{}–{} s", g(Some(lo)), g(Some(hi)))
                };
                if judge.deterministic {
                    at
                } else if lo == hi {
                    format!("{at} ({:.0} %)", 100.0 * f)
                } else {
                    format!("{at} (up to {:.0} %)", 100.0 * f)
                }
            })
            .collect();
        line.push_str(&format!("; runs diverge at {}", parts.join(" and ")));
    }
    let unshown: Vec<(f64, u64)> = mine
        .iter()
        .filter_map(|(v, x)| judge.need(x).map(|n| (*v, n)))
        .collect();
    if let Some(need) = unshown.iter().map(|x| x.1).max() {
        let at: Vec<String> = unshown.iter().map(|(v, _)| g(Some(*v))).collect();
        line.push_str(&format!(
            "; at {} s the sample cannot tell (not shown: that would need at least {need} runs per cell)",
            at.join(", ")
        ));
    }
    if robust.is_empty() {
        if mine.iter().all(|(_, x)| x.diverged == x.n) {
            line.push_str("; every run diverged at every delay");
        } else if let Some((v, b)) = mine.iter().min_by(|a, b| least_bad(a.1, b.1)) {
            line.push_str(&format!(
                ". Its best delay is {} s: {}",
                g(Some(*v)),
                cell_outcome(b)
            ));
        }
    }
    line.push_str(".\n");
    line
}

/// ρ per controller and cell; NaN (not stable, not unstable) where it was not computed.
fn rho_of(s: &Study, linear: &LinearStability) -> Vec<Vec<f64>> {
    linear
        .controllers
        .iter()
        .map(|c| {
            if linear.skipped.is_some() {
                vec![f64::NAN; s.n_cells() as usize]
            } else {
                c.rho.clone()
            }
        })
        .collect()
}

/// The measured delay ranges (does not fail, robust) beside the linear loop's ρ < 1, per
/// controller and value of the other axis, and where the two disagree.
fn margins_section(s: &Study, margins: &[DelayMargin]) -> String {
    let range = |r: Option<(f64, f64)>| {
        r.map_or("–".into(), |(a, b)| {
            if a == b {
                format!("{} s", g(Some(a)))
            } else {
                format!("{}–{} s", g(Some(a)), g(Some(b)))
            }
        })
    };
    let follows = s.nominal.assumed_follows_true();
    let mut out = format!(
        "Along `plant.delay`, the contiguous range of true delay around {} over which the runs do not fail (the upper bound of the failure probability at most {}{}), over which they are robust (the reading's rule), and over which the linear loop is stable (ρ < 1, the line on the heatmaps; on them the dashed line is where the runs stop failing). – : not even at that delay.\n\n",
        if follows {
            "the smallest swept delay (the assumed delay follows the true one)".to_string()
        } else {
            format!("the assumed delay ({} s)", g(Some(margins[0].anchor)))
        },
        s.p_fail_max,
        if s.samples == 1 {
            "; with one run per cell: its run did not diverge"
        } else {
            ""
        }
    );
    let other = margins[0].other.as_ref().map(|(k, _)| k.clone());
    writeln!(
        out,
        "| controller |{} does not fail | robust | ρ < 1 | disagreement |\n|---|{}---|---|---|---|",
        other
            .as_ref()
            .map_or(String::new(), |k| format!(" `{k}` |")),
        if other.is_some() { "---|" } else { "" }
    )
    .ok();
    let mut seen_inert: Vec<&str> = Vec::new();
    for m in margins {
        // Along an axis that does not act on the controller its rows repeat: one, as "any".
        let inert = s.sweep.iter().any(|a| {
            m.other.as_ref().is_some_and(|(k, _)| *k == a.key)
                && crate::model::ControllerKind::from_name(&m.controller)
                    .is_some_and(|c| s.inert(a.def, c).is_some())
        });
        if inert {
            if seen_inert.contains(&m.controller.as_str()) {
                continue;
            }
            seen_inert.push(&m.controller);
        }
        let (fail_in, quiet_out): (Vec<f64>, Vec<f64>) = (
            m.disagree.iter().filter(|d| d.1).map(|d| d.0).collect(),
            m.disagree.iter().filter(|d| !d.1).map(|d| d.0).collect(),
        );
        let list = |v: &[f64]| v.iter().map(|x| g(Some(*x))).collect::<Vec<_>>().join(", ");
        let mut dis = Vec::new();
        if !fail_in.is_empty() {
            dis.push(format!("runs diverge though ρ < 1 at {} s", list(&fail_in)));
        }
        if !quiet_out.is_empty() {
            dis.push(format!(
                "no run diverges though ρ ≥ 1 at {} s",
                list(&quiet_out)
            ));
        }
        writeln!(
            out,
            "| {} |{} {} | {} | {} | {} |",
            m.controller,
            m.other.as_ref().map_or(String::new(), |(_, v)| {
                if inert {
                    " any (does not act) |".to_string()
                } else {
                    format!(" {} |", g(Some(*v)))
                }
            }),
            range(m.no_fail),
            range(m.robust),
            range(m.linear),
            if dis.is_empty() {
                "none".into()
            } else {
                dis.join("; ")
            }
        )
        .ok();
    }
    out
}

/// A cell's swept values as `key = value, …` (empty without a sweep).
fn cell_label(s: &Study, cell: u64) -> String {
    s.sweep
        .iter()
        .zip(s.cell_values(cell))
        .map(|(a, v)| format!("{} = {}", a.key, g(Some(v))))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Per controller, its worst runs with their cell, draws and the command that replays
/// each; the trace of the worst, drawn from the saved `worst/<controller>.csv`.
fn worst_section(
    res: &Results,
    charts: &Path,
    figs: &mut Vec<(String, PathBuf)>,
) -> Result<String, String> {
    let s = &res.study;
    let backend = res.manifest["backend"].as_str().unwrap_or("cpu");
    let replays = match res.table.file() {
        Some(f) => format!("that very row of `{f}`"),
        None => "that very run".to_string(),
    };
    let mut out = format!(
        "Per controller, its {WORST_K} worst runs: the earliest divergences first, then the largest ub. Each command, run in this results folder, replays {replays} (its metrics as JSON, its trace as CSV and a chart); all in [worst_runs.csv](worst_runs.csv).\n\n"
    );
    let worst = &res.agg.worst;
    let circle = matches!(s.reference, Reference::Circle { .. });
    for c in &s.controllers {
        writeln!(out, "**{}**\n", c.name()).ok();
        writeln!(
            out,
            "| rank | instance | cell | outcome | replay |\n|---|---|---|---|---|"
        )
        .ok();
        for w in worst.iter().filter(|w| w.controller == c.name()) {
            let at = cell_label(s, w.cell);
            let outcome = match (w.diverged_at, w.ub) {
                (Some(t), _) => format!("diverged at {} s", g(Some(t))),
                (None, Some(ub)) => format!("ub = {} rad", g(Some(ub))),
                _ => "–".into(),
            };
            writeln!(
                out,
                "| {} | {} | {} | {outcome} | `{}` |",
                w.rank,
                w.instance,
                if at.is_empty() { "–" } else { &at },
                replay_command(w.instance, c.name(), backend)
            )
            .ok();
        }
        out.push('\n');
        if let (Some(w), Some((_, rows))) = (
            worst.iter().find(|w| w.controller == c.name()),
            res.worst_traces.iter().find(|(n, _)| n == c.name()),
        ) {
            let stem = charts.join(format!("worst_{}", c.name()));
            let at = cell_label(s, w.cell);
            let every = rows
                .get(1)
                .map_or(1.0, |r| (r.t / s.nominal.get(crate::study::P::TS)).round());
            let thinned = if every > 1.0 {
                format!(" (every {every} samples; replay for all)")
            } else {
                String::new()
            };
            let title = format!(
                "{}: worst run, instance {}{}{}{thinned}",
                c.name(),
                w.instance,
                if at.is_empty() { "" } else { ", " },
                at
            );
            let umax = s.instance_params(w.instance).joint(crate::study::P::UMAX1);
            let png = plots::trace(&stem, rows, circle, &title, umax)?;
            figs.push((
                format!(
                    "{}: its worst run, instance {} (trace)",
                    c.name(),
                    w.instance
                ),
                png,
            ));
        }
    }
    Ok(out)
}

/// The most cells per controller the breakdown lists; beyond, the best and worst halves.
const BREAKDOWN_CELLS: usize = 60;

/// Per controller, a table over the cells: failure probability and p50/p95 of ub with
/// their intervals, and the verdict.
fn breakdown(s: &Study, cells: &[CellSummary]) -> String {
    let judge = Judge::of(s);
    let mut out = String::new();
    let keys: Vec<&str> = s.sweep.iter().map(|a| a.key.as_str()).collect();
    for c in &s.controllers {
        let mut mine: Vec<&CellSummary> =
            cells.iter().filter(|x| x.controller == c.name()).collect();
        let total = mine.len();
        let note = if total > BREAKDOWN_CELLS {
            mine.sort_by(|a, b| least_bad(a, b));
            let k = BREAKDOWN_CELLS / 2;
            let worst = mine.split_off(total - k);
            mine.truncate(k);
            mine.extend(worst);
            format!(
                " (the {k} best and {k} worst of {total} cells, by diverged fraction then p95 of ub; all in [cells.csv](cells.csv))"
            )
        } else {
            String::new()
        };
        writeln!(out, "**{}**{note}\n", c.name()).ok();
        let head: Vec<String> = keys.iter().map(|k| format!("`{k}`")).collect();
        if judge.deterministic {
            writeln!(
                out,
                "| {} | ub [rad] | outcome |\n|{}---|---|",
                head.join(" | "),
                "---|".repeat(keys.len())
            )
            .ok();
        } else {
            writeln!(
                out,
                "| {} | runs | diverged | ub p50 [rad] | ub p95 [rad] | verdict |\n|{}---|---|---|---|---|",
                head.join(" | "),
                "---|".repeat(keys.len())
            )
            .ok();
        }
        for x in mine {
            let ub = metric(x, "ub");
            let qi = |label: &str| quantile_text(ub, label);
            let coords: Vec<String> = x.coords.iter().map(|(_, v)| g(Some(*v))).collect();
            if judge.deterministic {
                writeln!(
                    out,
                    "| {} | {} | {} |",
                    coords.join(" | "),
                    g(q(ub, "p50")),
                    judge.label(x)
                )
                .ok();
                continue;
            }
            let div = fail_text(x);
            writeln!(
                out,
                "| {} | {} | {div} | {} | {} | {} |",
                coords.join(" | "),
                x.n,
                qi("p50"),
                qi("p95"),
                judge.label(x)
            )
            .ok();
        }
        out.push('\n');
    }
    out
}

/// A cell in words: how many runs diverged, and ub's median and p95 where they exist.
fn cell_outcome(b: &CellSummary) -> String {
    if b.n == 1 {
        return match q(metric(b, "ub"), "p50").filter(|x| x.is_finite()) {
            Some(ub) => format!("its run stayed bounded, ub = {} rad", g(Some(ub))),
            None => "its run diverged".into(),
        };
    }
    let mut o = format!(
        "{} of {} runs diverged ({:.1} % [{:.1}, {:.1}])",
        b.diverged,
        b.n,
        100.0 * b.diverged_frac,
        100.0 * b.diverged_ci95.0,
        100.0 * b.diverged_ci95.1
    );
    let ub = metric(b, "ub");
    for label in ["p50", "p95"] {
        if let Some(x) = ub.quantile(label) {
            if x.value.is_finite() {
                o.push_str(&format!(
                    ", ub {label} {} rad [{}, {}]",
                    g(Some(x.value)),
                    g(x.lo),
                    g(x.hi)
                ));
            } else {
                o.push_str(&format!(", ub {label} ∞ (too many runs diverged)"));
                break;
            }
        }
    }
    o
}

/// The plain-language reading: where each controller is robust by the verdict on its
/// intervals (`analysis::verdict`), or, with one sample per cell, where its run stays
/// within the threshold.
fn reading(s: &Study, cells: &[CellSummary]) -> String {
    let judge = Judge::of(s);
    let x = s.ub_threshold;
    let mut out = if judge.deterministic {
        format!(
            "One sample per cell: this is a deterministic sweep, each cell one run, so it says what happened to that run, not how probable anything is. A run *stays within the threshold* when it did not diverge and its ultimate bound `ub` is at most {x} rad (`study.ub_threshold`).\n\n"
        )
    } else {
        format!(
            "Robust here means, at 95 % confidence: the failure probability is at most {} (the upper Clopper–Pearson bound of the diverged fraction, `study.p_fail_max`) and p95 of the ultimate bound `ub`, over all runs with a diverged one counting as ∞, is at most {x} rad (its upper distribution-free bound, `study.ub_threshold`). Where the intervals straddle either, the cell is *not shown* either way; with no failure, {} runs per cell are the fewest that can show a failure probability of at most {}.\n\n",
            s.p_fail_max,
            runs_to_bound_failures(s.p_fail_max),
            s.p_fail_max
        )
    };
    let ok = |c: &CellSummary| judge.ok(c);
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
                out.push_str(&delay_reading(c.name(), &mine, &judge));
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
                            find(cells, cell as u64, c.name()).map(|x| (*v, x))
                        })
                        .collect();
                    let line = delay_reading(c.name(), &mine, &judge);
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
                            find(cells, cell as u64, c.name()).is_some_and(ok)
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
                        "- **{}**: widest delay band where it {} at {} = {} ({} of {} swept delays, {}–{} s). By {}: {}.",
                        c.name(), if judge.deterministic { "stays within the threshold" } else { "is robust" }, oa.key, g(Some(ov)), n, da.values.len(), g(Some(lo)), g(Some(hi)), oa.key, lines.join("; ")
                    )),
                    None => out.push_str(&format!("- **{}** {} nowhere on this grid.", c.name(), if judge.deterministic { "stays within the threshold" } else { "is shown robust" })),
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
                        " Its best cell is {}: {}.\n",
                        at.join(", "),
                        cell_outcome(b)
                    ));
                } else {
                    out.push('\n');
                }
            }
        }
        _ => {
            for c in cells.iter().filter(|c| c.cell == 0) {
                out.push_str(&format!(
                    "- **{}**: {}: {}.\n",
                    c.controller,
                    cell_outcome(c),
                    judge.label(c)
                ));
            }
            if s.n_cells() > 1 {
                out.push_str("\n(The reading covers the first cell; sweep `plant.delay` to get delay margins.)\n");
            }
        }
    }
    out
}

/// The manifest's machines, one phrase each: "Intel Xeon, 2 logical CPUs, linux x86_64".
fn machines(m: &serde_json::Value) -> String {
    let list: Vec<String> = m["machines"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|x| {
            let mut p = format!(
                "{}, {} logical CPUs, {} {}",
                x["cpu"].as_str().unwrap_or("unknown CPU"),
                x["logical_cpus"],
                x["os"].as_str().unwrap_or("?"),
                x["arch"].as_str().unwrap_or("?")
            );
            if let Some(a) = x["adapter"].as_str() {
                p.push_str(&format!(", GPU {a}"));
            }
            super::text::md_line(&p)
        })
        .collect();
    if list.is_empty() {
        "not recorded".into()
    } else {
        list.join("; ")
    }
}

/// Monte Carlo filtering, per controller: for each drawn key, the largest KS distance
/// between the draws of the runs that diverged (or whose `ub` is above the threshold) and
/// the others over the cells where both groups have runs, and its p-value with a
/// Bonferroni correction over those cells; then which keys distinguish the failures.
fn filtering_section(s: &Study, rows: &[crate::analysis::filtering::Filter]) -> String {
    use crate::analysis::filtering::{MIN_GROUP, Split};
    let mut out = format!(
        "Within each cell, the draws of each `[random]` key in the runs that diverged are compared with those of the runs that did not (and likewise `ub` above {} rad, a diverged run counting as above, against at most it): the two-sample Kolmogorov–Smirnov distance D, over the cells where both groups have at least {MIN_GROUP} runs, the largest with its p-value multiplied by the number of such cells (Bonferroni). A small p says the key's values differ between failing and other runs; a large one, that these runs cannot tell. Every comparison: [filtering.csv](filtering.csv).\n\n",
        g(Some(s.ub_threshold))
    );
    for c in &s.controllers {
        let mut lines = String::new();
        // Per split: whether any cell could be compared, and the keys that differ.
        let mut matters: [(bool, Vec<String>); 2] = Default::default();
        let mut tested_any = false;
        for split in [Split::Diverged, Split::AboveThreshold] {
            for r in &s.random {
                let mine: Vec<_> = rows
                    .iter()
                    .filter(|x| x.controller == c.name() && x.split == split && x.key == r.key)
                    .filter(|x| x.d.is_some())
                    .collect();
                if mine.is_empty() {
                    continue;
                }
                tested_any = true;
                let side = &mut matters[usize::from(split == Split::AboveThreshold)];
                side.0 = true;
                let best = mine
                    .iter()
                    .max_by(|a, b| a.d.unwrap().total_cmp(&b.d.unwrap()))
                    .expect("non-empty");
                let p_min = mine.iter().filter_map(|x| x.p).fold(1.0, f64::min);
                let p_adj = (p_min * mine.len() as f64).min(1.0);
                if p_adj < 0.05 {
                    side.1.push(format!("`{}`", r.key));
                }
                writeln!(
                    lines,
                    "| {} | `{}` | {} | {:.3} | {} | {} |",
                    split.name(),
                    r.key,
                    mine.len(),
                    best.d.unwrap(),
                    if s.sweep.is_empty() {
                        "the study".to_string()
                    } else {
                        cell_label(s, best.cell)
                    },
                    if p_adj < 1e-4 {
                        format!("{p_adj:.1e}")
                    } else {
                        format!("{p_adj:.4}")
                    }
                )
                .ok();
            }
        }
        if !tested_any {
            writeln!(
                out,
                "- **{}**: no cell has at least {MIN_GROUP} failing and {MIN_GROUP} other runs; nothing to compare.\n",
                c.name()
            )
            .ok();
            continue;
        }
        let say = |(tested, keys): &(bool, Vec<String>), who: &str| -> String {
            match (tested, keys.is_empty()) {
                (false, _) => format!(
                    "the runs {who} cannot be compared with the others (fewer than {MIN_GROUP} on one side in every cell)"
                ),
                (true, true) => format!("no drawn parameter distinguishes the runs {who}"),
                (true, false) => format!(
                    "the runs {who} differ in {} (p < 0.05 after correction)",
                    keys.join(", ")
                ),
            }
        };
        let sentence = format!(
            "{}; {}",
            say(&matters[0], "that diverge"),
            say(&matters[1], "with `ub` above the threshold")
        );
        writeln!(
            out,
            "- **{}**: {sentence}.\n\n| split | key | cells compared | largest D | at | p (Bonferroni) |\n|---|---|---|---|---|---|\n{lines}",
            c.name()
        )
        .ok();
    }
    out
}

/// An index with its interval, `0.62 [0.58, 0.66]`.
fn index_text(x: &crate::analysis::sensitivity::Interval) -> String {
    format!("{:.2} [{:.2}, {:.2}]", x.value, x.lo, x.hi)
}

/// What an output is called in the sensitivity section.
fn output_label(o: &str) -> &'static str {
    match o {
        "ub" => "the bound ub",
        "diverged" => "failure 1{diverged}",
        "ise_1" => "ISE of joint 1",
        "ise_2" => "ISE of joint 2",
        "ee_ub" => "the end-effector bound",
        _ => "?",
    }
}

/// A total index from which the report says a key matters "mostly" (a tenth of the
/// output's variance involves it); below, with an interval above 0, "slightly".
const MATTERS: f64 = 0.1;

/// A `[sensitivity]` study's indices: the design, then per controller (in the cell where
/// it fails most) a sentence naming the keys that matter and those that do not, a table
/// of total indices and the chart of every output's indices.
fn sensitivity_section(
    s: &Study,
    res: &Results,
    cells: &[CellSummary],
    charts: &Path,
    figs: &mut Vec<(String, PathBuf)>,
) -> Result<String, String> {
    use crate::analysis::sensitivity::{OUTPUTS, Row, Status};
    let d = s.sensitivity.expect("a [sensitivity] study");
    let k = s.random.len();
    let rows = &res.agg.sensitivity;
    let mut out = String::new();
    writeln!(
        out,
        "A Saltelli design over the {k} drawn keys: matrices A and B of N = {} rows and, for each key, A with that key's column from B, so {} × (k + 2) = {} runs per replicate, in {} independently scrambled replicates ({} runs per controller and cell). The first-order index S_i (Saltelli 2010) is the share of the output's variance that key i causes alone; the total index S_T,i (Jansen 1999) adds its interactions, so S_T,i ≈ 0 means the key can be fixed anywhere in its range without changing the output. Each is the mean over the replicates with a 95 % Student-t interval. No run is left out: a diverged run's output enters as the most a run that did not diverge can have (ub as e_fail = {} rad, the bound it crossed; each ISE as e_fail² T; the end-effector bound as e_fail √((l1 + l2)² + l2²)), so where runs diverge these indices mostly apportion the failures. Every index: [sensitivity.csv](sensitivity.csv); every run's role in the design (replicate, matrix, swapped key, row): the `design_*` columns of {}, enough to recompute them with SALib.\n",
        d.base,
        d.base,
        d.base as u64 * (k as u64 + 2),
        d.replicates,
        s.samples,
        s.sim_config().e_fail,
        match res.table.file() {
            Some(f) => format!("[{f}]({f})"),
            None => "the per-run table (not kept here: the run was written with `--instances none`)".to_string(),
        },
    )
    .ok();
    writeln!(out, "The statistics above pool every run of the design: each is drawn from the study's distributions, so the estimates are unbiased, but a row of A_B^i shares all but one parameter with the same row of A, so their intervals are narrower than the runs justify; the filtering section uses only the rows of A and B.\n").ok();
    for c in &s.controllers {
        // The cell where it fails most; where it fails nowhere, where its p95 of ub is
        // largest (ties: the first cell).
        let p95 = |x: &CellSummary| q(metric(x, "ub"), "p95").unwrap_or(f64::INFINITY);
        let worst = cells
            .iter()
            .filter(|x| x.controller == c.name())
            .max_by(|a, b| {
                a.diverged_frac
                    .total_cmp(&b.diverged_frac)
                    .then(p95(a).total_cmp(&p95(b)))
                    .then(b.cell.cmp(&a.cell))
            });
        let cell = worst.map_or(0, |x| x.cell);
        let mine: Vec<&Row> = rows
            .iter()
            .filter(|r| r.controller == c.name() && r.cell == cell)
            .collect();
        let of =
            |o: &str| -> Vec<&Row> { mine.iter().copied().filter(|r| r.output == o).collect() };
        let at = if s.sweep.is_empty() {
            String::new()
        } else {
            format!(
                " (in cell {cell}, {}, {})",
                cell_label(s, cell),
                if worst.is_some_and(|x| x.diverged > 0) {
                    "where it fails most"
                } else {
                    "where its p95 of ub is largest; no run of it diverged"
                }
            )
        };
        // The keys that matter for ub and for failure, ranked; those that matter for none.
        let mut said = Vec::new();
        for o in ["ub", "diverged"] {
            let mut m: Vec<&Row> = of(o)
                .into_iter()
                .filter(|r| r.total.is_some_and(|t| t.lo > 0.0))
                .collect();
            m.sort_by(|a, b| b.total.unwrap().value.total_cmp(&a.total.unwrap().value));
            let st = of(o).first().map(|r| r.status);
            said.push(match st {
                Some(Status::Ok) if m.is_empty() => {
                    format!("no key's total index on {} is clearly above 0", output_label(o))
                }
                Some(Status::Ok) => {
                    // Those that explain a tenth of the variance or more, then the others.
                    let (big, small): (Vec<&Row>, Vec<&Row>) =
                        m.iter().partition(|r| r.total.unwrap().value >= MATTERS);
                    let big = big
                        .iter()
                        .map(|r| format!("`{}` (S_T {})", r.key, index_text(&r.total.unwrap())))
                        .collect::<Vec<_>>()
                        .join(", ");
                    let small = small
                        .iter()
                        .map(|r| format!("`{}`", r.key))
                        .collect::<Vec<_>>()
                        .join(", ");
                    match (big.is_empty(), small.is_empty()) {
                        (false, true) => format!("{} depends on {big}", output_label(o)),
                        (false, false) => format!(
                            "{} depends mostly on {big}, and slightly (S_T < {MATTERS}, interval above 0) on {small}",
                            output_label(o)
                        ),
                        _ => format!(
                            "{} depends only slightly (S_T < {MATTERS}, interval above 0) on {small}",
                            output_label(o)
                        ),
                    }
                }
                Some(Status::Constant) => format!("{} does not vary", output_label(o)),
                _ => format!("{} has no indices", output_label(o)),
            });
        }
        let ok: Vec<&&Row> = mine.iter().filter(|r| r.status == Status::Ok).collect();
        let inert: Vec<String> = s
            .random
            .iter()
            .filter(|r| {
                ok.iter()
                    .filter(|x| x.key == r.key)
                    .all(|x| x.total.is_some_and(|t| t.lo <= 0.0 && t.hi >= 0.0))
            })
            .map(|r| format!("`{}`", r.key))
            .collect();
        let none = if ok.is_empty() {
            String::new()
        } else if inert.is_empty() {
            "; every key matters for some output (a total index whose interval excludes 0)".into()
        } else {
            format!(
                "; {} {} not matter for any output (every total index's interval contains 0)",
                inert.join(", "),
                if inert.len() == 1 { "does" } else { "do" }
            )
        };
        writeln!(out, "- **{}**{at}: {}{none}.\n", c.name(), said.join("; ")).ok();
        // Total indices, keys ranked by their total index on ub.
        let mut keys: Vec<&str> = s.random.iter().map(|r| r.key.as_str()).collect();
        let st = |o: &str, key: &str| {
            of(o)
                .into_iter()
                .find(|r| r.key == key)
                .and_then(|r| r.total)
        };
        keys.sort_by(|a, b| {
            let v = |k: &str| st("ub", k).map_or(f64::NEG_INFINITY, |t| t.value);
            v(b).total_cmp(&v(a))
        });
        writeln!(
            out,
            "| key | {} |\n|---|{}",
            OUTPUTS.map(|o| format!("S_T {o}")).join(" | "),
            "---|".repeat(OUTPUTS.len())
        )
        .ok();
        for key in &keys {
            let cols: Vec<String> = OUTPUTS
                .iter()
                .map(|o| st(o, key).map_or("–".into(), |t| index_text(&t)))
                .collect();
            writeln!(out, "| `{key}` | {} |", cols.join(" | ")).ok();
        }
        let why: Vec<String> = OUTPUTS
            .iter()
            .filter_map(|o| match of(o).first().map(|r| r.status) {
                Some(Status::Constant) => Some(format!("{o} takes one value in (almost) every replicate, so there is no variance to apportion")),
                Some(Status::Undefined(n)) => Some(format!("{o} is missing for {n} runs")),
                _ => None,
            })
            .collect();
        if !why.is_empty() {
            writeln!(out, "\n–: {}.", why.join("; ")).ok();
        }
        out.push('\n');
        // The chart: a panel per output.
        let panels: Vec<plots::IndexPanel> = OUTPUTS
            .iter()
            .map(|o| {
                let mut r = of(o);
                r.sort_by(|a, b| {
                    let v = |x: &Row| x.total.map_or(f64::NEG_INFINITY, |t| t.value);
                    v(b).total_cmp(&v(a))
                });
                let status = r.first().map(|x| x.status);
                plots::IndexPanel {
                    title: output_label(o).to_string(),
                    keys: r
                        .iter()
                        .filter_map(|x| {
                            let (f, t) = (x.first?, x.total?);
                            Some((x.key.clone(), [f.value, f.lo, f.hi], [t.value, t.lo, t.hi]))
                        })
                        .collect(),
                    empty: match status {
                        Some(Status::Ok) => None,
                        Some(Status::Constant) => Some("does not vary: no indices".into()),
                        _ => Some("missing for some runs: no indices".into()),
                    },
                }
            })
            .collect();
        let title = format!(
            "{}: Sobol' indices{} (95 % intervals over {} replicates)",
            c.name(),
            if s.sweep.is_empty() {
                String::new()
            } else {
                format!(", {}", cell_label(s, cell))
            },
            d.replicates
        );
        let png = plots::sensitivity_bars(
            &charts.join(format!("sensitivity_{}", c.name())),
            &title,
            c.name(),
            &panels,
        )?;
        figs.push((
            format!("{}: which drawn keys matter (Sobol' indices)", c.name()),
            png,
        ));
    }
    Ok(out)
}
