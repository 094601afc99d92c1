//! The worst runs: each one's row, how to replay it, and its traces.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::context::cell_label;
use crate::analysis::worst::WORST_K;
use crate::report::format::g;
use crate::report::plots;
use crate::results::read::Results;
use crate::results::write::replay_command;

/// Per controller, its worst runs with their cell, draws and the command that replays
/// each; the trace of the worst, drawn from the saved `worst/<controller>.csv`.
pub(super) fn worst_section(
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
            let png = plots::trace(
                &stem,
                rows,
                &plots::TraceInfo::of(s, title, umax).diverged_at(w.diverged_at),
            )?;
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
