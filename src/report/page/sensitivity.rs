//! What distinguishes the failing runs (filtering), and which drawn parameters matter
//! (Sobol' indices of a `[sensitivity]` study).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::context::cell_label;
use crate::analysis::aggregate::CellSummary;
use crate::analysis::sensitivity::{BOUNDED, OUTPUTS, Row, Status};
use crate::report::format::{coord, metric, q};
use crate::report::plots;
use crate::results::read::Results;
use crate::study::Study;

/// Monte Carlo filtering, per controller: for each drawn key, the largest KS distance
/// between the draws of the runs that diverged (or whose `ub` is above the threshold) and
/// the others over the cells where both groups have runs, and its p-value with a
/// Bonferroni correction over those cells; then which keys distinguish the failures.
pub(super) fn filtering_section(s: &Study, rows: &[crate::analysis::filtering::Filter]) -> String {
    use crate::analysis::filtering::{MIN_GROUP, Split};
    let mut out = format!(
        "Within each cell, the draws of each `[random]` key in the runs that diverged are compared with those of the runs that did not (and likewise `ub` above {} rad, a diverged run counting as above, against at most it): the two-sample Kolmogorov–Smirnov distance D, over the cells where both groups have at least {MIN_GROUP} runs, the largest with its p-value multiplied by the number of such cells (Bonferroni). A small p says the key's values differ between failing and other runs; a large one, that these runs cannot tell. Every comparison: [filtering.csv](filtering.csv).\n\n",
        coord(s.ub_threshold)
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
                    // A whole p (a Bonferroni bound capped at 1) without decimals.
                    if p_adj < 1e-4 {
                        format!("{p_adj:.1e}")
                    } else if p_adj.fract() == 0.0 {
                        format!("{p_adj:.0}")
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
        BOUNDED => "ub among the runs that stay bounded",
        _ => "?",
    }
}

/// A total index from which the report says a key matters "mostly" (a tenth of the
/// output's variance involves it); below, with an interval above 0, "slightly".
const MATTERS: f64 = 0.1;

/// A `[sensitivity]` study's indices: the design, then per controller (in the cell where
/// it fails most) a sentence naming the keys that matter and those that do not, a table
/// of total indices and the chart of every output's indices.
pub(super) fn sensitivity_section(
    s: &Study,
    res: &Results,
    cells: &[CellSummary],
    charts: &Path,
    figs: &mut Vec<(String, PathBuf)>,
) -> Result<String, String> {
    let mut out = design_text(s, res);
    for c in &s.controllers {
        let (cell, failing) = worst_cell(cells, c.name());
        let mine: Vec<&Row> = res
            .agg
            .sensitivity
            .iter()
            .filter(|r| r.controller == c.name() && r.cell == cell)
            .collect();
        let at = if s.sweep.is_empty() {
            String::new()
        } else {
            format!(
                " (in cell {cell}, {}, {})",
                cell_label(s, cell),
                if failing {
                    "where it fails most"
                } else {
                    "where its p95 of ub is largest; no run of it diverged"
                }
            )
        };
        // The keys that matter for ub and for failure, ranked; those that matter for none.
        let said: Vec<String> = ["ub", "diverged", BOUNDED]
            .map(|o| what_matters(&of(&mine, o), o))
            .into();
        let none = inert_text(s, &mine);
        writeln!(out, "- **{}**{at}: {}{none}.\n", c.name(), said.join("; ")).ok();
        out.push_str(&indices_table(s, &mine));
        figs.push(index_chart(s, c.name(), cell, &mine, charts)?);
    }
    Ok(out)
}

/// The rows of one output.
fn of<'a>(mine: &[&'a Row], o: &str) -> Vec<&'a Row> {
    mine.iter().copied().filter(|r| r.output == o).collect()
}

/// What the design is and how to read its indices.
fn design_text(s: &Study, res: &Results) -> String {
    let d = s.sensitivity.expect("a [sensitivity] study");
    let k = s.random.len();
    let mut out = String::new();
    writeln!(
        out,
        "A Saltelli design over the {k} drawn keys: matrices A and B of N = {} rows and, for each key, A with that key's column from B, so {} × (k + 2) = {} runs per replicate, in {} independently scrambled replicates ({} runs per controller and cell). The first-order index S_i (Saltelli 2010) is the share of the output's variance that key i causes alone; the total index S_T,i (Jansen 1999) adds its interactions, so S_T,i ≈ 0 means the key can be fixed anywhere in its range without changing the output. Both follow SALib's conventions (outputs centred on their mean, variance with ddof = 0), so SALib's `sobol.analyze` gives the same numbers on each replicate. Each is the mean over the replicates with a 95 % Student-t interval. No run is left out: a diverged run's output enters as the most a run that did not diverge can have (ub as e_fail = {} rad, the bound it crossed; each ISE as e_fail² T; the end-effector bound as e_fail √((l1 + l2)² + l2²)), so where runs diverge these indices mostly apportion the failures. What drives the bound of the runs that do not fail is the last column, *S ub, bounded runs*: the runs that stay bounded are no longer a Saltelli design, so it is a given-data first-order index, the correlation ratio of ub's rank on each key (the share of the variance of ub's rank among those runs that the key's value explains: on ranks, because the few runs near instability would otherwise hold most of the variance; keys binned into √n / 2 equal-count bins, corrected for its bias so that a key without effect scores about 0) over the bounded rows of A and B, per replicate. Every index: [sensitivity.csv](sensitivity.csv); every run's role in the design (replicate, matrix, swapped key, row): the `design_*` columns of {}, enough to recompute them with SALib.\n",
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
    out
}

/// The cell where `controller` fails most; where it fails nowhere, where its p95 of ub is
/// largest (ties: the first cell). Whether any of its runs there diverged.
fn worst_cell(cells: &[CellSummary], controller: &str) -> (u64, bool) {
    let p95 = |x: &CellSummary| q(metric(x, "ub"), "p95").unwrap_or(f64::INFINITY);
    let worst = cells
        .iter()
        .filter(|x| x.controller == controller)
        .max_by(|a, b| {
            a.diverged_frac
                .total_cmp(&b.diverged_frac)
                .then(p95(a).total_cmp(&p95(b)))
                .then(b.cell.cmp(&a.cell))
        });
    (
        worst.map_or(0, |x| x.cell),
        worst.is_some_and(|x| x.diverged > 0),
    )
}

/// The index the report ranks output `o`'s keys by: the total index, or for [`BOUNDED`]
/// (which has none) the first-order one; and its name.
fn ranking(
    o: &str,
) -> (
    fn(&Row) -> Option<crate::analysis::sensitivity::Interval>,
    &'static str,
) {
    if o == BOUNDED {
        (|r| r.first, "S")
    } else {
        (|r| r.total, "S_T")
    }
}

/// The keys whose total index on output `o` (first-order for [`BOUNDED`]) is clearly above
/// 0, the larger first.
fn what_matters(rows: &[&Row], o: &str) -> String {
    let (ix, name) = ranking(o);
    let mut m: Vec<&Row> = rows
        .iter()
        .copied()
        .filter(|r| ix(r).is_some_and(|t| t.lo > 0.0))
        .collect();
    m.sort_by(|a, b| ix(b).unwrap().value.total_cmp(&ix(a).unwrap().value));
    let st = rows.first().map(|r| r.status);
    match st {
        Some(Status::Ok) if m.is_empty() => {
            format!(
                "no key's {} on {} is clearly above 0",
                if o == BOUNDED {
                    "first-order index"
                } else {
                    "total index"
                },
                output_label(o)
            )
        }
        Some(Status::Ok) => {
            // Those that explain a tenth of the variance or more, then the others.
            let (big, small): (Vec<&Row>, Vec<&Row>) =
                m.iter().partition(|r| ix(r).unwrap().value >= MATTERS);
            let big = big
                .iter()
                .map(|r| format!("`{}` ({name} {})", r.key, index_text(&ix(r).unwrap())))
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
                    "{} depends mostly on {big}, and slightly ({name} < {MATTERS}, interval above 0) on {small}",
                    output_label(o)
                ),
                _ => format!(
                    "{} depends only slightly ({name} < {MATTERS}, interval above 0) on {small}",
                    output_label(o)
                ),
            }
        }
        Some(Status::Constant) if o == BOUNDED => {
            "too few runs stay bounded for indices of their ub".to_string()
        }
        Some(Status::Constant) => format!("{} does not vary", output_label(o)),
        _ => format!("{} has no indices", output_label(o)),
    }
}

/// "; `k` does not matter for any output", or that every key matters for some.
fn inert_text(s: &Study, mine: &[&Row]) -> String {
    let ok: Vec<&&Row> = mine
        .iter()
        .filter(|r| r.status == Status::Ok && r.output != BOUNDED)
        .collect();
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
    if ok.is_empty() {
        String::new()
    } else if inert.is_empty() {
        "; every key matters for some output (a total index whose interval excludes 0)".into()
    } else {
        format!(
            "; {} {} not matter for any output (every total index's interval contains 0)",
            inert.join(", "),
            if inert.len() == 1 { "does" } else { "do" }
        )
    }
}

/// The total indices, keys ranked by their total index on ub.
fn indices_table(s: &Study, mine: &[&Row]) -> String {
    let mut out = String::new();
    // Total indices, keys ranked by their total index on ub.
    let mut keys: Vec<&str> = s.random.iter().map(|r| r.key.as_str()).collect();
    let st = |o: &str, key: &str| {
        of(mine, o)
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
        "| key | {} | S ub, bounded runs |\n|---|{}---|",
        OUTPUTS.map(|o| format!("S_T {o}")).join(" | "),
        "---|".repeat(OUTPUTS.len())
    )
    .ok();
    for key in &keys {
        let bounded = of(mine, BOUNDED)
            .into_iter()
            .find(|r| r.key == *key)
            .and_then(|r| r.first);
        let cols: Vec<String> = OUTPUTS
            .iter()
            .map(|o| st(o, key))
            .chain([bounded])
            .map(|t| t.map_or("–".into(), |t| index_text(&t)))
            .collect();
        writeln!(out, "| `{key}` | {} |", cols.join(" | ")).ok();
    }
    let why: Vec<String> = OUTPUTS
            .iter()
            .filter_map(|o| match of(mine, o).first().map(|r| r.status) {
                Some(Status::Constant) => Some(format!("{o} takes one value in (almost) every replicate, so there is no variance to apportion")),
                Some(Status::Undefined(n)) => Some(format!("{o} is missing for {n} runs")),
                _ => None,
            })
            .collect();
    if !why.is_empty() {
        writeln!(out, "\n–: {}.", why.join("; ")).ok();
    }
    out.push('\n');
    out
}

/// The chart of one controller's indices: a panel per output.
fn index_chart(
    s: &Study,
    controller: &str,
    cell: u64,
    mine: &[&Row],
    charts: &Path,
) -> Result<(String, PathBuf), String> {
    let d = s.sensitivity.expect("a [sensitivity] study");
    // The chart: a panel per output.
    let panels: Vec<plots::IndexPanel> = OUTPUTS
        .iter()
        .map(|o| {
            let mut r = of(mine, o);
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
        controller,
        if s.sweep.is_empty() {
            String::new()
        } else {
            format!(", {}", cell_label(s, cell))
        },
        d.replicates
    );
    let png = plots::sensitivity_bars(
        &charts.join(format!("sensitivity_{}", controller)),
        &title,
        controller,
        &panels,
    )?;
    Ok((
        format!("{}: which drawn keys matter (Sobol' indices)", controller),
        png,
    ))
}
