//! Verdicts on intervals (docs/model.md §6): a group of runs (a cell of one controller) is
//! *robust* when the upper 95 % bound of its failure probability is at most
//! `study.p_fail_max` and the upper 95 % bound of its p95 of `ub` (over all runs, a
//! diverged one counting as ∞) is at most `study.ub_threshold`. It is *not robust* when the
//! lower bounds already exceed either, and *not shown* when the sample is too small to
//! tell; then we say how many runs per cell would do. A study with one sample per cell is
//! a deterministic sweep: each cell is one run, bounded or not, and no probability.

use super::aggregate::CellSummary;
use super::stats::{clopper_pearson, quantile_ci_ranks};

/// The quantile of `ub` that verdicts rest on.
pub const UB_QUANTILE: (f64, &str) = (0.95, "p95");
/// The confidence of every interval a verdict uses.
pub const LEVEL: f64 = 0.95;

/// The rule: thresholds on the failure probability and on p95 of `ub`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rule {
    pub p_fail_max: f64,
    pub ub_threshold: f64,
}

impl Rule {
    /// The study's rule: `study.p_fail_max` and `study.ub_threshold`.
    pub fn of(study: &crate::study::Study) -> Rule {
        Rule {
            p_fail_max: study.p_fail_max,
            ub_threshold: study.ub_threshold,
        }
    }
}

/// What the runs of one group show.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Verdict {
    /// Both upper bounds are within the rule.
    Robust,
    /// A lower bound is beyond the rule: the failure probability (`fails`) or p95 of `ub`.
    NotRobust { fails: bool, bound: bool },
    /// The intervals straddle the rule; `need` runs per group (with none diverging and the
    /// bound where it is now) would be the fewest that could show robustness.
    NotShown { need: u64 },
}

impl Verdict {
    pub fn robust(self) -> bool {
        self == Verdict::Robust
    }
}

/// The fewest runs with no failure whose Clopper–Pearson upper bound is at most `p`:
/// `1 − (α/2)^{1/n} ≤ p`, i.e. `n ≥ ln(α/2) / ln(1 − p)`.
pub fn runs_to_bound_failures(p: f64) -> u64 {
    let a = (1.0 - LEVEL) / 2.0;
    let mut n = (a.ln() / (1.0 - p).ln()).ceil() as u64;
    // Guard the rounding of the logarithms with the interval itself.
    while n > 1 && clopper_pearson(0, n - 1, LEVEL).1 <= p {
        n -= 1;
    }
    while clopper_pearson(0, n, LEVEL).1 > p {
        n += 1;
    }
    n
}

/// The fewest runs for which p95 has an upper 95 % bound at all (an order statistic
/// above it).
pub fn runs_to_bound_quantile(p: f64) -> u64 {
    (1..100_000)
        .find(|&n| quantile_ci_ranks(n, p, LEVEL).1.is_some())
        .unwrap_or(100_000)
}

/// The verdict on one cell summary.
pub fn verdict(c: &CellSummary, rule: Rule) -> Verdict {
    let (lo, hi) = c.diverged_ci95;
    let q = c.metric("ub").quantile(UB_QUANTILE.1);
    let (q_lo, q_hi) = (q.and_then(|q| q.lo), q.and_then(|q| q.hi));
    let fails = lo > rule.p_fail_max;
    let bound = q_lo.is_some_and(|b| b > rule.ub_threshold);
    if fails || bound {
        return Verdict::NotRobust { fails, bound };
    }
    if hi <= rule.p_fail_max && q_hi.is_some_and(|b| b <= rule.ub_threshold) {
        return Verdict::Robust;
    }
    let need = runs_to_bound_failures(rule.p_fail_max)
        .max(runs_to_bound_quantile(UB_QUANTILE.0))
        .max(c.n + 1);
    Verdict::NotShown { need }
}

/// One run's outcome where a cell has one sample (a deterministic sweep).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Single {
    Diverged,
    /// Bounded, and whether its `ub` is within the threshold.
    Bounded {
        within: bool,
    },
}

/// The outcome of a one-run cell.
pub fn single(c: &CellSummary, rule: Rule) -> Single {
    match c.metric("ub").max {
        Some(ub) if c.diverged == 0 && ub.is_finite() => Single::Bounded {
            within: ub <= rule.ub_threshold,
        },
        _ => Single::Diverged,
    }
}

/// Whether a cell holds up by the rule: robust by [`verdict`], or, a one-run cell (a
/// deterministic sweep), its run bounded within the threshold.
pub fn holds(c: &CellSummary, rule: Rule) -> bool {
    if c.n == 1 {
        single(c, rule) == Single::Bounded { within: true }
    } else {
        verdict(c, rule).robust()
    }
}
