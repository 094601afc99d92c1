//! The distribution of per-instance margins (`mc-study margin`): each instance's
//! *tolerated value* of the pushed key, its quantiles with distribution-free intervals and
//! its empirical CDF with a Dvoretzky–Kiefer–Wolfowitz band.
//!
//! Pushed up, an instance tolerates the key up to `T`, the last value its bracket saw pass
//! below its first failure; pushed down, down to `T`. An instance that fails at its own
//! value tolerates no push (`T = −∞` up, `+∞` down: the worst end), and one that never
//! fails within the range tolerates more than the range shows (`T = +∞` up, `−∞` down).
//! Quantiles are order statistics, `q_p = T(⌈n p⌉)` of the sorted values (so at least
//! a fraction `1 − p` of the instances have `T ≥ q_p`, and at least `p` have `T ≤ q_p`:
//! pushed up, at least `1 − p` tolerate up to `q_p`; pushed down, at least `p` tolerate
//! down to `q_p`), with the interval
//! `[T(l), T(u)]` of [`stats::quantile_ci_ranks`]: at least 95 % whatever the
//! distribution. Pushed up, "90 % of the plants tolerate up to x" reads `q_0.1`; pushed
//! down, "down to x" reads `q_0.9`.

use super::bracket::Outcome;
use super::stats;
use crate::study::settings::Side;

/// The quantiles `margin.md` and `quantiles.csv` report.
pub const PROBS: [f64; 7] = [0.05, 0.1, 0.25, 0.5, 0.75, 0.9, 0.95];

/// The tolerated value of an instance whose bracket ended at `o`, pushed to `side`.
pub fn tolerated(o: Outcome, side: Side) -> f64 {
    let worst = match side {
        Side::Up => f64::NEG_INFINITY,
        Side::Down => f64::INFINITY,
    };
    match o {
        Outcome::FailsAtStart => worst,
        Outcome::Margin { pass, .. } => pass,
        Outcome::Beyond => -worst,
    }
}

/// A quantile of the tolerated values and its distribution-free 95 % interval (an end
/// the sample is too small to bound is infinite).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quantile {
    pub p: f64,
    pub value: f64,
    pub lo: f64,
    pub hi: f64,
    /// The 1-based ranks of the interval's ends; `None` where the sample is too small to
    /// bound that side (the end is then infinite, whatever the values).
    pub lo_rank: Option<u64>,
    pub hi_rank: Option<u64>,
}

/// The 1-based rank `⌈n p⌉` (at least 1) of quantile `p` of `n` values.
pub fn rank(n: usize, p: f64) -> usize {
    // A hair under n p keeps an exact product (n = 20, p = 0.1 → 2) from rounding up.
    ((n as f64 * p - 1e-9).ceil() as usize).clamp(1, n)
}

/// Quantile `p` of `sorted` (ascending, `±∞` allowed), `None` for no values.
pub fn quantile(sorted: &[f64], p: f64) -> Option<Quantile> {
    let n = sorted.len();
    if n == 0 {
        return None;
    }
    let (l, u) = stats::quantile_ci_ranks(n as u64, p, 0.95);
    Some(Quantile {
        p,
        value: sorted[rank(n, p) - 1],
        lo: l.map_or(f64::NEG_INFINITY, |k| sorted[k as usize - 1]),
        hi: u.map_or(f64::INFINITY, |k| sorted[k as usize - 1]),
        lo_rank: l,
        hi_rank: u,
    })
}

/// The half-width of the Dvoretzky–Kiefer–Wolfowitz band (Massart's constant) at
/// confidence `level` for `n` values: the whole empirical CDF lies within it of the true
/// one with probability at least `level`.
pub fn dkw_epsilon(n: usize, level: f64) -> f64 {
    ((2.0 / (1.0 - level)).ln() / (2.0 * n.max(1) as f64)).sqrt()
}

/// The tolerated values of one controller, cell and side, sorted, with their summary.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    pub sorted: Vec<f64>,
    pub fails_at_start: usize,
    pub beyond: usize,
    pub quantiles: Vec<Quantile>,
}

impl Summary {
    pub fn of(outcomes: &[Outcome], side: Side) -> Summary {
        let mut sorted: Vec<f64> = outcomes.iter().map(|&o| tolerated(o, side)).collect();
        sorted.sort_by(f64::total_cmp);
        Summary {
            fails_at_start: outcomes
                .iter()
                .filter(|o| matches!(o, Outcome::FailsAtStart))
                .count(),
            beyond: outcomes
                .iter()
                .filter(|o| matches!(o, Outcome::Beyond))
                .count(),
            quantiles: PROBS.iter().filter_map(|&p| quantile(&sorted, p)).collect(),
            sorted,
        }
    }
    /// The quantile the sentence of `side` reads: `q_0.1` up, `q_0.9` down (what 90 % of
    /// the instances tolerate).
    pub fn ninety(&self, side: Side) -> Option<Quantile> {
        let p = match side {
            Side::Up => 0.1,
            Side::Down => 0.9,
        };
        self.quantiles.iter().copied().find(|q| q.p == p)
    }
}
