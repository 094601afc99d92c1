//! Comparing two designs' runs (`mc-study compare`, and `tune`'s verification): the
//! difference of two failure probabilities with its interval and test, and of two
//! quantiles with a distribution-free interval.
//!
//! - Paired runs (the same plants: the same seed, draws and cells), a 2 × 2 table of
//!   per-plant outcomes: McNemar's exact (conditional binomial) test on the discordant
//!   plants, and Newcombe's square-and-add interval for paired proportions (his method 10,
//!   1998, with the continuity-corrected correlation φ as published).
//! - Independent runs: Newcombe's hybrid score interval (method 10 of his 1998 paper on
//!   independent proportions), both from Wilson's score intervals of each proportion.
//! - A quantile's difference: the two designs' distribution-free order-statistic
//!   intervals each at 97.5 %, combined (`[lo_B − hi_A, hi_B − lo_A]`): by Bonferroni, at
//!   least 95 % whatever the dependence between them, so for paired and independent runs
//!   alike (conservative).

use statrs::distribution::{Binomial, DiscreteCDF};

/// The 97.5 % point of the standard normal.
pub const Z95: f64 = 1.959_963_984_540_054;

/// Wilson's score interval for `x` of `n` at `z` (`(0, 1)` for `n = 0`).
pub fn wilson(x: u64, n: u64, z: f64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (n, p) = (n as f64, x as f64 / n as f64);
    let z2 = z * z;
    let mid = p + z2 / (2.0 * n);
    let half = z * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    let d = 1.0 + z2 / n;
    (((mid - half) / d).max(0.0), ((mid + half) / d).min(1.0))
}

/// McNemar's exact two-sided test of `b` plants failing only with the first design against
/// `c` failing only with the second: `min(1, 2 P(X ≤ min(b, c)))`, `X ~ Bin(b + c, 1/2)`.
pub fn mcnemar_exact(b: u64, c: u64) -> f64 {
    let n = b + c;
    if n == 0 {
        return 1.0;
    }
    let bin = Binomial::new(0.5, n).expect("p = 1/2");
    (2.0 * bin.cdf(b.min(c))).min(1.0)
}

/// Newcombe's interval at `z` for `p1 − p2` of independent `x1` of `n1` and `x2` of `n2`.
pub fn newcombe_unpaired(x1: u64, n1: u64, x2: u64, n2: u64, z: f64) -> (f64, f64) {
    let (p1, p2) = (x1 as f64 / n1.max(1) as f64, x2 as f64 / n2.max(1) as f64);
    let (l1, u1) = wilson(x1, n1, z);
    let (l2, u2) = wilson(x2, n2, z);
    let d = p1 - p2;
    (
        (d - ((p1 - l1).powi(2) + (u2 - p2).powi(2)).sqrt()).max(-1.0),
        (d + ((u1 - p1).powi(2) + (p2 - l2).powi(2)).sqrt()).min(1.0),
    )
}

/// A paired 2 × 2 table of plants: `both` fail with either design, `first` only with the
/// first, `second` only with the second, `neither`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Paired {
    pub both: u64,
    pub first: u64,
    pub second: u64,
    pub neither: u64,
}

impl Paired {
    /// The table of per-plant outcomes `(fails with the first, fails with the second)`.
    pub fn of(outcomes: impl IntoIterator<Item = (bool, bool)>) -> Self {
        let mut t = Paired::default();
        for o in outcomes {
            match o {
                (true, true) => t.both += 1,
                (true, false) => t.first += 1,
                (false, true) => t.second += 1,
                (false, false) => t.neither += 1,
            }
        }
        t
    }
    pub fn n(&self) -> u64 {
        self.both + self.first + self.second + self.neither
    }
    /// The first design's failure probability, and the second's.
    pub fn p(&self) -> (f64, f64) {
        let n = self.n().max(1) as f64;
        (
            (self.both + self.first) as f64 / n,
            (self.both + self.second) as f64 / n,
        )
    }
    /// McNemar's exact p-value on the discordant plants.
    pub fn mcnemar(&self) -> f64 {
        mcnemar_exact(self.first, self.second)
    }
    /// Newcombe's square-and-add interval at `z` for `p1 − p2`.
    pub fn newcombe(&self, z: f64) -> (f64, f64) {
        let n = self.n();
        let (x1, x2) = (self.both + self.first, self.both + self.second);
        let (p1, p2) = self.p();
        let (l1, u1) = wilson(x1, n, z);
        let (l2, u2) = wilson(x2, n, z);
        // The correlation of the two estimates, continuity-corrected towards 0.
        let margins = [x1, n - x1, x2, n - x2];
        let phi = if margins.contains(&0) {
            0.0
        } else {
            let prod: f64 = margins.iter().map(|&m| m as f64).product();
            let a = self.both as f64 * self.neither as f64 - self.first as f64 * self.second as f64;
            let half = n as f64 / 2.0;
            let a = if a > half {
                a - half
            } else if a >= 0.0 {
                0.0
            } else {
                a
            };
            a / prod.sqrt()
        };
        let d = p1 - p2;
        let (dl1, du2, dl2, du1) = (p1 - l1, u2 - p2, p2 - l2, u1 - p1);
        (
            d - (dl1 * dl1 + du2 * du2 - 2.0 * phi * dl1 * du2)
                .max(0.0)
                .sqrt(),
            d + (dl2 * dl2 + du1 * du1 - 2.0 * phi * dl2 * du1)
                .max(0.0)
                .sqrt(),
        )
    }
}

/// Quantile `p` of `sorted` (ascending, `+∞` for a diverged run) as the run's report reads
/// it: linear between the two order statistics around `p (n − 1)`, infinite where either
/// is.
pub fn quantile(sorted: &[f64], p: f64) -> Option<f64> {
    let n = sorted.len();
    if n == 0 {
        return None;
    }
    let pos = p * (n - 1) as f64;
    let i = pos.floor() as usize;
    let f = pos - i as f64;
    let (a, b) = (sorted[i], sorted[(i + 1).min(n - 1)]);
    Some(if f == 0.0 {
        a
    } else if a.is_infinite() || b.is_infinite() {
        f64::INFINITY
    } else {
        a + f * (b - a)
    })
}

/// The distribution-free interval of quantile `p` of `sorted` at `level`: the order
/// statistics of [`super::stats::quantile_ci_ranks`], an end it cannot bound infinite.
pub fn quantile_interval(sorted: &[f64], p: f64, level: f64) -> (f64, f64) {
    let (l, u) = super::stats::quantile_ci_ranks(sorted.len() as u64, p, level);
    (
        l.map_or(f64::NEG_INFINITY, |k| sorted[k as usize - 1]),
        u.map_or(f64::INFINITY, |k| sorted[k as usize - 1]),
    )
}

/// The difference `q_B − q_A` of quantile `p` of two designs' sorted values, with its
/// interval of at least 95 % (each design's at 97.5 %): `None` where the difference is not
/// a number (both infinite).
pub fn quantile_difference(a: &[f64], b: &[f64], p: f64) -> Option<(f64, f64, f64)> {
    let (qa, qb) = (quantile(a, p)?, quantile(b, p)?);
    if qa.is_infinite() && qb.is_infinite() {
        return None;
    }
    let (la, ha) = quantile_interval(a, p, 0.975);
    let (lb, hb) = quantile_interval(b, p, 0.975);
    let sub = |x: f64, y: f64| {
        if x.is_infinite() && y.is_infinite() && x.signum() == y.signum() {
            // ∞ − ∞ at an interval's end: unbounded on that side.
            f64::NAN
        } else {
            x - y
        }
    };
    let lo = sub(lb, ha);
    let hi = sub(hb, la);
    Some((
        qb - qa,
        if lo.is_nan() { f64::NEG_INFINITY } else { lo },
        if hi.is_nan() { f64::INFINITY } else { hi },
    ))
}
