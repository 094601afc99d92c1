//! The report's charts that stand for the whole study, in the order the page lists them:
//! each draws its figures into `charts/` (or none, where the study has nothing to show).
//! A new chart is a function here, added to [`ALL`].

use super::context::{Fig, Page};
use super::reading;
use crate::analysis::aggregate::{CellSummary, find};
use crate::analysis::margins::no_fail_grid;
use crate::model::Reference;
use crate::report::format::{axis_label, metric, q};
use crate::report::heatmap::{self, Heatmap};
use crate::report::layout;
use crate::report::plots::{self, Dist, Line};

/// A chart: its figures (title, PNG path) for the page.
type Chart = fn(&Page) -> Result<Vec<Fig>, String>;

/// Every chart, in the page's order.
pub(super) const ALL: [Chart; 6] = [
    verdict_map,
    heatmaps,
    distributions,
    ise_vs_delay,
    along_the_axis,
    rho,
];

/// The verdict on every cell as a map: over one axis, one row per controller; over two,
/// one map per controller with the ρ = 1 line and the outline of the cells shown not to
/// fail (none for three or more axes: the reading's statements per axis stand for it).
fn verdict_map(p: &Page) -> Result<Vec<Fig>, String> {
    let (s, cells) = (p.s, p.cells);
    let classes = reading::verdict_classes(s);
    let class = |cell: usize, c: &str| {
        find(cells, cell as u64, c).map(|x| reading::verdict_class(s, x) as f64)
    };
    let what = if s.samples == 1 {
        "each cell's run"
    } else {
        "verdict per cell"
    };
    let mut figs = Vec::new();
    match s.sweep.as_slice() {
        [ax] => {
            // Row 0 is drawn at the bottom: the study's first controller on top.
            let values: Vec<Vec<Option<f64>>> = s
                .controllers
                .iter()
                .rev()
                .map(|c| (0..ax.values.len()).map(|i| class(i, c.name())).collect())
                .collect();
            let names: Vec<String> = s
                .controllers
                .iter()
                .rev()
                .map(|c| c.name().to_string())
                .collect();
            let rows: Vec<f64> = (0..names.len()).map(|k| k as f64).collect();
            let title = format!("{what}, per controller");
            let png = heatmap::heatmap(
                &p.charts.join("heat_verdict"),
                &Heatmap {
                    title: &title,
                    x_label: &axis_label(ax),
                    y_label: "controller",
                    x_ticks: &ax.values,
                    y_ticks: &rows,
                    y_names: &names,
                    values: &values,
                    scale_label: "cells",
                    annotate: ax.values.len() <= 40,
                    unit_range: false,
                    contour: &[],
                    outline: &[],
                    precise: false,
                    classes: &classes,
                    mark: None,
                },
            )?;
            figs.push((title, png));
        }
        [ax, ay] => {
            let (nx, ny) = (ax.values.len(), ay.values.len());
            for (ci, c) in s.controllers.iter().enumerate() {
                let values: Vec<Vec<Option<f64>>> = (0..ny)
                    .map(|j| (0..nx).map(|i| class(i + j * nx, c.name())).collect())
                    .collect();
                let (contour, outline, line) = lines(p, ci);
                let title = format!("{}: {what}{line}", c.name());
                let png = heatmap::heatmap(
                    &p.charts.join(format!("heat_{}_verdict", c.name())),
                    &Heatmap {
                        title: &title,
                        x_label: &axis_label(ax),
                        y_label: &axis_label(ay),
                        x_ticks: &ax.values,
                        y_ticks: &ay.values,
                        y_names: &[],
                        values: &values,
                        scale_label: "cells",
                        annotate: nx * ny <= 120,
                        unit_range: false,
                        contour: &contour,
                        outline: &outline,
                        precise: false,
                        classes: &classes,
                        mark: None,
                    },
                )?;
                figs.push((title, png));
            }
        }
        _ => {}
    }
    Ok(figs)
}

/// The ρ = 1 line's segments, the outline's polylines, and the title's words for them.
type Lines = (Vec<[(f64, f64); 2]>, Vec<Vec<(usize, usize)>>, &'static str);

/// The lines over controller `ci`'s maps of two axes: the linear loop's ρ = 1 line, the
/// outline of the cells shown not to fail, and what the title says of them.
fn lines(p: &Page, ci: usize) -> Lines {
    let c = p.s.controllers[ci];
    let contour = p.res.linear.controllers[ci].segments();
    // Around the cells whose runs are shown not to fail (the measured boundary).
    let outline = layout::outline(&no_fail_grid(p.s, p.cells, c.name()));
    let line = match (contour.is_empty(), outline.is_empty()) {
        (true, true) => "",
        (false, true) => " (line: ρ = 1 of the linear loop)",
        (true, false) => " (dashed: around the cells shown not to fail)",
        (false, false) => " (line: ρ = 1; dashed: around the cells shown not to fail)",
    };
    (contour, outline, line)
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

/// Over two axes: per controller, ub p50 and p95, the diverged fraction and ISE₁ p50,
/// with the linear loop's ρ = 1 line and the outline of the cells shown not to fail.
fn heatmaps(p: &Page) -> Result<Vec<Fig>, String> {
    let (s, cells, charts) = (p.s, p.cells, &p.charts);
    let mut figs: Vec<Fig> = Vec::new();
    // --- heatmaps over two axes
    if s.sweep.len() == 2 {
        let (ax, ay) = (&s.sweep[0], &s.sweep[1]);
        let (nx, ny) = (ax.values.len(), ay.values.len());
        for (ci, c) in s.controllers.iter().enumerate() {
            let (contour, outline, line) = lines(p, ci);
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
                let png = heatmap::heatmap(
                    &stem,
                    &Heatmap {
                        title: &title,
                        x_label: &axis_label(ax),
                        y_label: &axis_label(ay),
                        x_ticks: &ax.values,
                        y_ticks: &ay.values,
                        y_names: &[],
                        values: &values,
                        scale_label: scale,
                        annotate: nx * ny <= 120,
                        unit_range: unit,
                        contour: &contour,
                        outline: &outline,
                        precise: false,
                        classes: &[],
                        // The rule's threshold on the maps of ub.
                        mark: tag
                            .starts_with("ub_")
                            .then_some((s.ub_threshold, "ub_threshold")),
                    },
                )?;
                figs.push((title, png));
            }
        }
    }

    Ok(figs)
}

/// The ECDF and histogram of ub (and ee_ub on a circle) over all runs, per controller.
fn distributions(p: &Page) -> Result<Vec<Fig>, String> {
    let (s, charts) = (p.s, &p.charts);
    let mut figs: Vec<Fig> = Vec::new();
    let (res, per_ctrl) = (p.res, &p.res.agg.controllers);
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
    // ub with the study's threshold on it (the rule's p95 is judged against it).
    let mut dist_metrics = vec![("ub", "ultimate bound ub [rad]", "ub", Some(s.ub_threshold))];
    if matches!(s.reference, Reference::Circle { .. }) {
        dist_metrics.push(("ee_ub", "end-effector ultimate bound ee_ub [m]", "ee", None));
    }
    for (name, label, tag, threshold) in dist_metrics {
        let ds = dists(name);
        let mark = if threshold.is_some() {
            "; black: study.ub_threshold"
        } else {
            ""
        };
        let t = format!("{name} over all runs: empirical CDF (dashed: p95, where finite{mark})");
        figs.push((
            t.clone(),
            plots::ecdf(
                &charts.join(format!("{tag}_ecdf")),
                &t,
                label,
                &ds,
                threshold,
            )?,
        ));
        let t = format!(
            "{name}: histogram, as fractions of all runs; diverged runs have no bar (dashed: p95, where finite{mark})"
        );
        figs.push((
            t.clone(),
            plots::histogram(
                &charts.join(format!("{tag}_hist")),
                &t,
                label,
                &ds,
                threshold,
            )?,
        ));
    }

    Ok(figs)
}

/// The paper's comparison: ISE per joint against a swept true delay.
fn ise_vs_delay(p: &Page) -> Result<Vec<Fig>, String> {
    let (s, cells, charts) = (p.s, p.cells, &p.charts);
    let mut figs: Vec<Fig> = Vec::new();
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

    Ok(figs)
}

/// One axis: ub and the failure probability against it, with their intervals.
fn along_the_axis(p: &Page) -> Result<Vec<Fig>, String> {
    let (s, cells, charts) = (p.s, p.cells, &p.charts);
    let mut figs: Vec<Fig> = Vec::new();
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
                                // An unbounded upper end stays ∞: the band runs to the top.
                                let hi = q.hi.unwrap_or(q.value);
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
            "ultimate bound ub against {}: p50 (solid), p95 (dashed), 95 % intervals shaded (× : ∞; black: study.ub_threshold)",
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
                Some((s.ub_threshold, "study.ub_threshold")),
            )?,
        ));
        let t = format!(
            "failure probability against {}, 95 % Clopper–Pearson intervals shaded (black: study.p_fail_max)",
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
                Some((s.p_fail_max, "study.p_fail_max")),
            )?,
        ));
    }

    Ok(figs)
}

/// ρ of the linear nominal loop: heatmaps (two axes) or a line (one axis).
fn rho(p: &Page) -> Result<Vec<Fig>, String> {
    crate::report::stability::rho_charts(p.s, &p.res.linear, &p.charts)
}
