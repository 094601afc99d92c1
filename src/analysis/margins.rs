//! Delay margins measured by the Monte Carlo, beside the ones the linear loop predicts:
//! along the `plant.delay` axis, per value of the other axis (if any), the contiguous range
//! of true delay around the assumed one (around the smallest delay where the assumed delay
//! follows the true one) over which a controller
//!
//! - *does not fail*: the upper bound of its failure probability is at most
//!   `study.p_fail_max` (with one sample per cell: its run did not diverge); this is what
//!   the linear loop's ρ < 1 predicts, so the two are compared;
//! - *is robust*: by the whole rule of `verdict` (also p95 of `ub` within its threshold).

use super::aggregate::{CellSummary, find};
use super::stability::stable;
use super::verdict::{Rule, holds};
use crate::study::{P, Study};

/// A range of swept delays `[lo, hi]` [s].
pub type Range = Option<(f64, f64)>;

/// One controller's margins along the delay axis at one value of the other axis.
#[derive(Clone, Debug, PartialEq)]
pub struct DelayMargin {
    pub controller: String,
    /// The other axis and its value, where the study has two.
    pub other: Option<(String, f64)>,
    /// The delay the ranges are taken around.
    pub anchor: f64,
    pub no_fail: Range,
    pub robust: Range,
    /// Where the linear loop is stable (ρ < 1), around the same anchor.
    pub linear: Range,
    /// Swept delays where the runs and the linear loop disagree: `(delay, true)` where
    /// runs diverged although ρ < 1, `(delay, false)` where none did although ρ ≥ 1.
    pub disagree: Vec<(f64, bool)>,
}

/// Whether a cell does not fail: its failure probability shown at most `p_fail_max`, or,
/// with one run, its run did not diverge.
pub fn no_fail(c: &CellSummary, rule: Rule) -> bool {
    if c.n == 1 {
        c.diverged == 0
    } else {
        c.diverged_ci95.1 <= rule.p_fail_max
    }
}

/// The contiguous run of `ok` around index `at`.
fn around(delays: &[f64], ok: &[bool], at: usize) -> Range {
    if !ok[at] {
        return None;
    }
    let (mut a, mut b) = (at, at);
    while a > 0 && ok[a - 1] {
        a -= 1;
    }
    while b + 1 < ok.len() && ok[b + 1] {
        b += 1;
    }
    Some((delays[a], delays[b]))
}

/// The margins of every controller, per value of the other axis; empty unless a sweep
/// axis is `plant.delay`. `rho[controller][cell]` is the linear loop's spectral radius.
pub fn delay_margins(study: &Study, cells: &[CellSummary], rho: &[Vec<f64>]) -> Vec<DelayMargin> {
    let Some(di) = study.sweep.iter().position(|a| a.def.slot == P::DELAY) else {
        return Vec::new();
    };
    let rule = Rule::of(study);
    let delays = &study.sweep[di].values;
    let anchor = if study.nominal.assumed_follows_true() {
        0
    } else {
        let tau_hat = study.nominal.get(P::ASSUMED_DELAY);
        (0..delays.len())
            .min_by(|&a, &b| {
                (delays[a] - tau_hat)
                    .abs()
                    .total_cmp(&(delays[b] - tau_hat).abs())
            })
            .unwrap_or(0)
    };
    let other = (study.sweep.len() == 2).then(|| &study.sweep[1 - di]);
    let n_other = other.map_or(1, |o| o.values.len());
    let nx = study.sweep[0].values.len();
    let cell = |dj: usize, oj: usize| -> u64 {
        match (di, other.is_some()) {
            (_, false) => dj as u64,
            (0, true) => (dj + oj * nx) as u64,
            _ => (oj + dj * nx) as u64,
        }
    };
    let mut out = Vec::new();
    for (ci, c) in study.controllers.iter().enumerate() {
        for oj in 0..n_other {
            let mine: Vec<&CellSummary> = (0..delays.len())
                .map(|dj| find(cells, cell(dj, oj), c.name()).expect("every cell is summarized"))
                .collect();
            let nf: Vec<bool> = mine.iter().map(|x| no_fail(x, rule)).collect();
            let rb: Vec<bool> = mine.iter().map(|x| holds(x, rule)).collect();
            let lin: Vec<bool> = (0..delays.len())
                .map(|dj| stable(rho[ci][cell(dj, oj) as usize]))
                .collect();
            let disagree = (0..delays.len())
                .filter(|&dj| (mine[dj].diverged > 0) == lin[dj])
                .map(|dj| (delays[dj], lin[dj]))
                .collect();
            out.push(DelayMargin {
                controller: c.name().to_string(),
                other: other.map(|o| (o.key.clone(), o.values[oj])),
                anchor: delays[anchor],
                no_fail: around(delays, &nf, anchor),
                robust: around(delays, &rb, anchor),
                linear: around(delays, &lin, anchor),
                disagree,
            });
        }
    }
    out
}

/// The cells that do not fail as a grid over the two sweep axes (`grid[j][i]`), for the
/// outline of them drawn on the heatmaps.
pub fn no_fail_grid(study: &Study, cells: &[CellSummary], controller: &str) -> Vec<Vec<bool>> {
    let rule = Rule::of(study);
    let nx = study.sweep[0].values.len();
    let ny = study.sweep.get(1).map_or(1, |a| a.values.len());
    (0..ny)
        .map(|j| {
            (0..nx)
                .map(|i| {
                    find(cells, (i + j * nx) as u64, controller).is_some_and(|x| no_fail(x, rule))
                })
                .collect()
        })
        .collect()
}
