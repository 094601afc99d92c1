//! The written reading of the headline result, and the per-cell breakdown it summarises.

use std::fmt::Write as _;

use crate::analysis::aggregate::{CellSummary, find};
use crate::analysis::verdict::{
    Rule, Single, Verdict, holds, runs_to_bound_failures, single, verdict,
};
use crate::report::format::{coord, fail_text, g, metric, q, quantile_text};
use crate::report::heatmap::Class;
use crate::study::Study;
use plotters::style::RGBColor;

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
            (false, Verdict::NotShown { need }) => need,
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
            Verdict::NotShown { need: Some(need) } => {
                format!("not shown (needs ≥ {need} runs at its failure rate)")
            }
            Verdict::NotShown { need: None } => {
                "not shown (more runs of this cell would settle it)".into()
            }
        }
    }
}

/// The verdict map's classes for study `s`, in the order [`verdict_class`] numbers them:
/// robust, not shown, not robust for its ub, not robust for its failures (for one run per
/// cell: within the threshold, above it, diverged).
pub(super) fn verdict_classes(s: &Study) -> Vec<Class<'static>> {
    let (green, grey, orange, red) = (
        RGBColor(0, 158, 115),
        RGBColor(215, 215, 215),
        RGBColor(240, 190, 80),
        RGBColor(213, 94, 0),
    );
    let c = |label, short, colour| Class {
        label,
        short,
        colour,
    };
    if Judge::of(s).deterministic {
        vec![
            c("within (ub ≤ threshold)", "within", green),
            c("above (ub > threshold)", "above", orange),
            c("diverged", "div", red),
        ]
    } else {
        vec![
            c("robust", "robust", green),
            c("not shown (intervals straddle)", "?", grey),
            c("not robust (ub)", "ub", orange),
            c("not robust (fails)", "fails", red),
        ]
    }
}

/// The class of a cell on the verdict map (an index into [`verdict_classes`]).
pub(super) fn verdict_class(s: &Study, c: &CellSummary) -> usize {
    let judge = Judge::of(s);
    if judge.deterministic {
        return match single(c, judge.rule) {
            Single::Bounded { within: true } => 0,
            Single::Bounded { within: false } => 1,
            Single::Diverged => 2,
        };
    }
    match verdict(c, judge.rule) {
        Verdict::Robust => 0,
        Verdict::NotShown { .. } => 1,
        Verdict::NotRobust { fails: false, .. } => 2,
        Verdict::NotRobust { fails: true, .. } => 3,
    }
}

/// A share in per cent: one decimal below 10 % unless it is whole (1 of 80: `1.3`), else
/// whole.
fn pct(f: f64) -> String {
    let p = 100.0 * f;
    if p < 10.0 && (p - p.round()).abs() > 1e-9 {
        format!("{p:.1}")
    } else {
        format!("{p:.0}")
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
                    "- **{name}** {word} at every swept true delay up to {} s",
                    coord(mine[i1].0)
                )
            } else {
                format!(
                    "- **{name}** {word} for true delays of {}–{} s",
                    coord(mine[i0].0),
                    coord(mine[i1].0)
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
                    format!("{} s", coord(lo))
                } else {
                    format!("{}–{} s", coord(lo), coord(hi))
                };
                if judge.deterministic {
                    at
                } else if lo == hi {
                    format!("{at} ({} %)", pct(f))
                } else {
                    format!("{at} (up to {} %)", pct(f))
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
        let at: Vec<String> = unshown.iter().map(|(v, _)| coord(*v)).collect();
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
                coord(*v),
                cell_outcome(b)
            ));
        }
    }
    line.push_str(".\n");
    line
}

/// The most cells per controller the breakdown lists; beyond, the best and worst halves.
const BREAKDOWN_CELLS: usize = 60;

/// Per controller, a table over the cells: failure probability and p50/p95 of ub with
/// their intervals, and the verdict.
pub(super) fn breakdown(s: &Study, cells: &[CellSummary]) -> String {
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
            let coords: Vec<String> = x.coords.iter().map(|(_, v)| coord(*v)).collect();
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
pub(super) fn reading(s: &Study, cells: &[CellSummary]) -> String {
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
            for c in &s.controllers {
                out.push_str(&two_axis_reading(s, cells, *c, di, &judge));
            }
        }
        (_, 0) => {
            for c in cells.iter().filter(|c| c.cell == 0) {
                out.push_str(&format!(
                    "- **{}**: {}: {}.\n",
                    c.controller,
                    cell_outcome(c),
                    judge.label(c)
                ));
            }
        }
        _ => {
            for c in &s.controllers {
                out.push_str(&grid_reading(s, cells, *c, &judge));
            }
        }
    }
    out
}

/// Which of `values` a mask holds, in the axis's own terms: runs of consecutive values as
/// `a–b`, the rest listed (`10–20, 35`); `None` for none.
fn spans(values: &[f64], mask: &[bool]) -> Option<String> {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < values.len() {
        if !mask[i] {
            i += 1;
            continue;
        }
        let j = (i..values.len())
            .take_while(|&k| mask[k])
            .last()
            .unwrap_or(i);
        parts.push(if j > i {
            format!("{}–{}", coord(values[i]), coord(values[j]))
        } else {
            coord(values[i])
        });
        i = j + 1;
    }
    (!parts.is_empty()).then(|| parts.join(", "))
}

/// One controller on any sweep without a true-delay reading: the region of the grid where
/// no run failed and the region where it is robust (stays within the threshold), in the
/// axes' own terms (one axis: its values; two: per value of the second axis, the values of
/// the first; three or more: per axis and value, the share of cells), and its best cell.
fn grid_reading(
    s: &Study,
    cells: &[CellSummary],
    c: crate::model::ControllerKind,
    judge: &Judge,
) -> String {
    let mine: Vec<&CellSummary> = (0..s.n_cells())
        .filter_map(|k| find(cells, k, c.name()))
        .collect();
    if mine.len() as u64 != s.n_cells() {
        return String::new();
    }
    let free: Vec<bool> = mine.iter().map(|x| x.diverged == 0).collect();
    let held: Vec<bool> = mine.iter().map(|x| judge.ok(x)).collect();
    let word = if judge.deterministic {
        "stays within the threshold"
    } else {
        "is robust"
    };
    let region = |mask: &[bool]| -> Option<String> {
        let count = mask.iter().filter(|&&b| b).count();
        if count == 0 {
            return None;
        }
        if count == mask.len() {
            return Some("in every cell".into());
        }
        let axes = &s.sweep;
        match axes.len() {
            1 => spans(&axes[0].values, mask).map(|v| format!("at {} = {v}", axes[0].key)),
            2 => {
                let nx = axes[0].values.len();
                let rows: Vec<String> = axes[1]
                    .values
                    .iter()
                    .enumerate()
                    .filter_map(|(j, y)| {
                        spans(&axes[0].values, &mask[j * nx..(j + 1) * nx]).map(|v| {
                            format!("{} = {}: {} = {v}", axes[1].key, coord(*y), axes[0].key)
                        })
                    })
                    .collect();
                Some(format!(
                    "in {count} of {} cells ({})",
                    mask.len(),
                    rows.join("; ")
                ))
            }
            _ => {
                // Marginal statements: per axis, the share of its cells at each value.
                let per_axis: Vec<String> = axes
                    .iter()
                    .enumerate()
                    .map(|(ai, a)| {
                        let shares: Vec<String> = a
                            .values
                            .iter()
                            .enumerate()
                            .map(|(vi, v)| {
                                let at: Vec<usize> = (0..mask.len())
                                    .filter(|&k| s.cell_coords(k as u64)[ai] == vi)
                                    .collect();
                                let n = at.iter().filter(|&&k| mask[k]).count();
                                format!("{} of {} at {}", n, at.len(), coord(*v))
                            })
                            .collect();
                        format!("by {}: {}", a.key, shares.join(", "))
                    })
                    .collect();
                Some(format!(
                    "in {count} of {} cells ({})",
                    mask.len(),
                    per_axis.join("; ")
                ))
            }
        }
    };
    let mut out = format!("- **{}**: ", c.name());
    match region(&free) {
        _ if free.iter().all(|&b| b) => out.push_str("no run failed in any cell"),
        Some(r) => out.push_str(&format!("no run failed {r}")),
        None => out.push_str("runs failed in every cell"),
    }
    match region(&held) {
        Some(r) => out.push_str(&format!("; it {word} {r}.")),
        None => out.push_str(&format!(
            "; it {} nowhere on this grid.",
            if judge.deterministic {
                "stays within the threshold"
            } else {
                "is shown robust"
            }
        )),
    }
    if let Some(b) = mine.iter().copied().min_by(|a, b| least_bad(a, b)) {
        let at: Vec<String> = b
            .coords
            .iter()
            .map(|(k, v)| format!("{k} = {}", coord(*v)))
            .collect();
        out.push_str(&format!(
            " Its best cell is {}: {}; {}.",
            at.join(", "),
            cell_outcome(b),
            judge.label(b)
        ));
    }
    out.push('\n');
    out
}

/// One controller on a delay axis and another: the widest delay band where it is robust
/// (stays within the threshold), per value of the other axis, and its best cell.
fn two_axis_reading(
    s: &Study,
    cells: &[CellSummary],
    c: crate::model::ControllerKind,
    di: usize,
    judge: &Judge,
) -> String {
    let (da, oa) = (&s.sweep[di], &s.sweep[1 - di]);
    let nx = s.sweep[0].values.len();
    let ok = |c: &CellSummary| judge.ok(c);
    let mut out = String::new();
    if s.inert(oa.def, c).is_some() {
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
        let line = delay_reading(c.name(), &mine, judge);
        out.push_str(&format!(
            "{} {} does not act on it, so this reads {} alone.\n",
            line.trim_end(),
            oa.key,
            da.key
        ));
        return out;
    }
    // Per value of the other axis, the delays where it holds, as spans of the swept values
    // (a band with a gap reads as two spans, not as one range).
    let mut best: Option<(f64, usize, String)> = None;
    let mut lines = Vec::new();
    for (oj, ov) in oa.values.iter().enumerate() {
        let mask: Vec<bool> = (0..da.values.len())
            .map(|dj| {
                let cell = if di == 0 { dj + oj * nx } else { oj + dj * nx };
                find(cells, cell as u64, c.name()).is_some_and(ok)
            })
            .collect();
        let n = mask.iter().filter(|m| **m).count();
        if let Some(at) = spans(&da.values, &mask) {
            lines.push(format!(
                "{} = {}: {} of {} delays, {} s",
                oa.key,
                coord(*ov),
                n,
                da.values.len(),
                at
            ));
            if best.as_ref().is_none_or(|b| n > b.1) {
                best = Some((*ov, n, at));
            }
        }
    }
    match best {
        Some((ov, n, at)) => out.push_str(&format!(
            "- **{}**: most delays where it {} at {} = {} ({} of {} swept delays: {} s). By {}: {}.",
            c.name(), if judge.deterministic { "stays within the threshold" } else { "is robust" }, oa.key, coord(ov), n, da.values.len(), at, oa.key, lines.join("; ")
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
            .map(|(k, v)| format!("{k} = {}", coord(*v)))
            .collect();
        out.push_str(&format!(
            " Its best cell is {}: {}.\n",
            at.join(", "),
            cell_outcome(b)
        ));
    } else {
        out.push('\n');
    }
    out
}
