//! The page's first sections: what was run, and the summary per controller.

use std::fmt::Write as _;

use super::context::Page;
use crate::report::format::{coord, fail_text, g, inert_list, metric, quantile_text};

/// The title, the description and the table of what was run.
pub(super) fn what_was_run(p: &mut Page) -> Result<String, String> {
    let s = p.s;
    let mut md = String::new();
    writeln!(md, "# mc-study report: {}\n", s.name).ok();
    if !s.description.is_empty() {
        writeln!(md, "{}\n", crate::report::text::md_text(&s.description)).ok();
    }
    writeln!(md, "## What was run\n").ok();
    writeln!(md, "| item | value |\n|---|---|").ok();
    for (k, v) in run_rows(p) {
        writeln!(md, "| {k} | {v} |").ok();
    }
    inert_list(
        &mut md,
        s,
        "the study's cells repeat the same runs along them; the reading below leaves them out",
    );
    Ok(md)
}

/// The rows of the table of what was run.
fn run_rows(p: &Page) -> Vec<(&'static str, String)> {
    let s = p.s;
    let m = &p.res.manifest;
    // The manifest's words as text (a study file's name is the user's).
    let gm = |k: &str| {
        m.get(k)
            .map(|v| match v {
                serde_json::Value::String(t) => crate::report::text::md_line(t),
                v => crate::report::text::md_line(&v.to_string()),
            })
            .unwrap_or_else(|| "?".into())
    };
    Vec::from([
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
                            coord(a.values[0]),
                            a.values.last().map_or("–".into(), |v| coord(*v))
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
            } else if let Some(a) = s.sweep.iter().find(|a| a.key == "controller.assumed_delay") {
                format!(
                    "swept: {} values, {}–{} s",
                    a.values.len(),
                    a.values[0],
                    a.values[a.values.len() - 1]
                )
            } else if let Some(r) = s
                .random
                .iter()
                .find(|r| r.key == "controller.assumed_delay")
            {
                format!("drawn: {}", r.dist)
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
            // Three significant digits: a measured time, not a setting.
            m.get("wall_s")
                .and_then(|v| v.as_f64())
                .map_or("–".into(), |w| {
                    format!("{} s", coord(format!("{w:.2e}").parse().unwrap_or(w)))
                }),
        ),
        (
            "instance-steps/s",
            g(m.get("instance_steps_per_s").and_then(|v| v.as_f64())),
        ),
        ("seed, commit", format!("{}, {}", s.seed, gm("git_commit"))),
    ])
}

/// Per controller, pooled over every cell: runs, diverged fraction, ub quantiles, mean ISE.
pub(super) fn summary(p: &mut Page) -> Result<String, String> {
    let (s, per_ctrl) = (p.s, &p.res.agg.controllers);
    let mut md = String::new();
    writeln!(md, "\n## Summary per controller\n").ok();
    writeln!(md, "Pooled over every cell of the study (see the breakdown per cell below). Quantiles over all runs, a diverged run counting as ∞ (so a quantile is ∞ once that share of runs diverged), with 95 % distribution-free intervals; diverged fraction with its 95 % Clopper–Pearson interval; mean ISE over the runs that did not diverge.\n").ok();
    writeln!(md, "| controller | runs | diverged | ub p50 [rad] | ub p95 [rad] | ub p99 [rad] | mean ISE₁ (over the bounded runs, how many) | mean ISE₂ (the same) |\n|---|---|---|---|---|---|---|---|").ok();
    // A mean over the survivors only says something beside how many survived: a
    // controller whose few bounded runs are easy ones would otherwise look best.
    let mean = |m: &crate::analysis::stats::MetricSummary| match m.mean {
        Some(x) => format!("{} ({} of {})", g(Some(x)), m.n_finite, m.n),
        None => format!("none bounded (0 of {})", m.n),
    };
    let mut rows = String::new();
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
            rows,
            "| {} | {} | {div} | {} | {} | {} | {} | {} |",
            c.controller,
            c.n,
            qi("p50"),
            qi("p95"),
            qi("p99"),
            mean(metric(c, "ise_1")),
            mean(metric(c, "ise_2"))
        )
        .ok();
    }
    md.push_str(&rows);
    if det {
        writeln!(md, "\nOne run per cell: these pool the sweep's cells, so they describe the grid, not a distribution of outcomes; no intervals.").ok();
    } else if rows.contains('–') {
        writeln!(md, "\n– : too few runs to bound that side of the interval.").ok();
    }
    Ok(md)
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
            crate::report::text::md_line(&p)
        })
        .collect();
    if list.is_empty() {
        "not recorded".into()
    } else {
        list.join("; ")
    }
}
