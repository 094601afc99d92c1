//! Order statistics and intervals: quantiles (linear interpolation between order
//! statistics, numpy's default), distribution-free confidence intervals for quantiles
//! from the binomial distribution of ranks, and Clopper–Pearson intervals for a fraction.

use serde::Serialize;
use statrs::distribution::{Beta, Binomial, ContinuousCDF, DiscreteCDF};

/// The quantiles reported for every metric.
pub const QUANTILES: [(f64, &str); 4] = [(0.5, "p50"), (0.9, "p90"), (0.95, "p95"), (0.99, "p99")];

/// Quantile `p` of sorted data by linear interpolation (Hyndman & Fan type 7). Data may
/// end in `+∞` (diverged runs): a quantile that interpolates towards one is `+∞`, and one
/// that falls exactly on a finite order statistic is that statistic.
pub fn quantile_sorted(xs: &[f64], p: f64) -> f64 {
    assert!(!xs.is_empty(), "quantile of no data");
    quantile_of(xs.len() as u64, p, |r| xs[r as usize])
}

/// [`quantile_sorted`] of `n` values given by rank (0-based, ascending): it reads the
/// ranks that [`quantile_ranks`] names.
pub fn quantile_of(n: u64, p: f64, x: impl Fn(u64) -> f64) -> f64 {
    let (i, f) = quantile_pos(n, p);
    if i + 1 >= n || f == 0.0 {
        x(i.min(n - 1))
    } else if x(i + 1).is_infinite() {
        f64::INFINITY
    } else {
        x(i) + f * (x(i + 1) - x(i))
    }
}

fn quantile_pos(n: u64, p: f64) -> (u64, f64) {
    let pos = p * (n - 1) as f64;
    let i = pos.floor();
    (i as u64, pos - i)
}

/// The 0-based ranks a summary of `n` values (`n > 0`) reads: for each of [`QUANTILES`],
/// the two order statistics it interpolates between and those bounding its interval; and
/// the largest.
pub fn quantile_ranks(n: u64) -> Vec<u64> {
    let mut r = vec![n - 1];
    for &(p, _) in &QUANTILES {
        let (i, _) = quantile_pos(n, p);
        r.extend([i.min(n - 1), (i + 1).min(n - 1)]);
        let (l, u) = quantile_ci_ranks(n, p, 0.95);
        r.extend(l.into_iter().chain(u).map(|k| k - 1));
    }
    r
}

/// 1-based ranks `(l, u)` of the order statistics that bracket quantile `p` with at least
/// `level` confidence, whatever the distribution: `P(X(l) ≤ ξp ≤ X(u)) = P(l ≤ B < u)`
/// with `B ~ Bin(n, p)`. `None` on a side the sample is too small to bound.
pub fn quantile_ci_ranks(n: u64, p: f64, level: f64) -> (Option<u64>, Option<u64>) {
    if n == 0 {
        return (None, None);
    }
    let a = (1.0 - level) / 2.0;
    let b = Binomial::new(p, n).expect("0 <= p <= 1");
    // P(B < l) = F(l − 1) ≤ a: l = the largest such rank.
    let mut l = cdf_at_least(&b, n, a);
    if b.cdf(l) <= a {
        l += 1;
    }
    // P(B ≥ u) = 1 − F(u − 1) ≤ a.
    let u = cdf_at_least(&b, n, 1.0 - a) + 1;
    let lo = if l >= 1 && b.cdf(l - 1) <= a {
        Some(l)
    } else {
        None
    };
    let hi = if u <= n { Some(u) } else { None };
    (lo, hi)
}

/// The smallest `k` with `F(k) ≥ x` for `B ~ Bin(n, p)`, by bisection on the CDF (statrs's
/// own `inverse_cdf` took minutes at n = 1e7: it inverts the incomplete beta function at
/// every step).
fn cdf_at_least(b: &Binomial, n: u64, x: f64) -> u64 {
    let (mut lo, mut hi) = (0u64, n);
    while lo < hi {
        let m = lo + (hi - lo) / 2;
        if b.cdf(m) >= x {
            hi = m;
        } else {
            lo = m + 1;
        }
    }
    lo
}

/// The mean and the sample standard deviation (divided by `n − 1`) of `xs` (at least 2).
pub fn mean_sd(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    (mean, sd)
}

/// Student's t quantile 0.975 with `df` degrees of freedom (a two-sided 95 % interval).
pub fn t975(df: f64) -> f64 {
    use statrs::distribution::{ContinuousCDF, StudentsT};
    StudentsT::new(0.0, 1.0, df)
        .expect("df > 0")
        .inverse_cdf(0.975)
}

/// Clopper–Pearson interval for `k` successes in `n` trials: quantiles of the beta
/// distribution, in closed form at `k = 0` and `k = n`.
pub fn clopper_pearson(k: u64, n: u64, level: f64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let a = (1.0 - level) / 2.0;
    let (kf, nf) = (k as f64, n as f64);
    let lo = if k == 0 {
        0.0
    } else if k == n {
        (a.ln() / nf).exp()
    } else {
        beta_quantile(kf, nf - kf + 1.0, a)
    };
    let hi = if k == n {
        1.0
    } else if k == 0 {
        -(a.ln() / nf).exp_m1()
    } else {
        beta_quantile(kf + 1.0, nf - kf, 1.0 - a)
    };
    (lo, hi)
}

/// The `q`-quantile of Beta(a, b), by bisection on its CDF to the last bit (statrs's own
/// inverse never returns for quantiles below about 1e-7: Clopper–Pearson with a few
/// failures in ten million runs).
fn beta_quantile(a: f64, b: f64, q: f64) -> f64 {
    let d = Beta::new(a, b).expect("shape > 0");
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    loop {
        let m = 0.5 * (lo + hi);
        if m <= lo || m >= hi {
            return hi;
        }
        if d.cdf(m) >= q {
            hi = m;
        } else {
            lo = m;
        }
    }
}

/// A list of `(name, value)` pairs as a JSON object keyed by name, in alphabetical order (what an
/// analyst indexes: `metrics.ub`, `coords["plant.delay"]`).
pub fn ser_named<T: Serialize, S: serde::Serializer>(
    v: &[(String, T)],
    s: S,
) -> Result<S::Ok, S::Error> {
    let mut sorted: Vec<&(String, T)> = v.iter().collect();
    sorted.sort_by(|a, b| a.0.cmp(&b.0));
    s.collect_map(sorted.into_iter().map(|(k, x)| (k, x)))
}

/// Quantiles as an object keyed by their [`QUANTILES`] label (`quantiles.p95.value`).
fn ser_quantiles<S: serde::Serializer>(v: &[Quantile], s: S) -> Result<S::Ok, S::Error> {
    s.collect_map(v.iter().map(|q| {
        let label = QUANTILES
            .iter()
            .find(|(p, _)| *p == q.p)
            .map_or_else(|| format!("p{}", q.p * 100.0), |(_, l)| l.to_string());
        (label, q)
    }))
}

/// A quantile with its 95 % distribution-free interval; `+∞` where it reaches diverged
/// runs (in JSON the string `"inf"`, by `serde_num` as every file the tool writes).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Quantile {
    #[serde(serialize_with = "super::serde_num::opt::serialize")]
    pub hi: Option<f64>,
    #[serde(serialize_with = "super::serde_num::opt::serialize")]
    pub lo: Option<f64>,
    pub p: f64,
    #[serde(serialize_with = "super::serde_num::serialize")]
    pub value: f64,
}

/// Summary of one metric over a group of runs (docs/model.md §6): quantiles and the
/// maximum over all `n` runs, a diverged run counting as `+∞`; the mean over the
/// `n_finite` runs that did not diverge.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct MetricSummary {
    #[serde(serialize_with = "super::serde_num::opt::serialize")]
    pub max: Option<f64>,
    pub mean: Option<f64>,
    pub n: u64,
    /// Runs that did not diverge: what the mean is over.
    pub n_finite: u64,
    #[serde(serialize_with = "ser_quantiles")]
    pub quantiles: Vec<Quantile>,
}

impl MetricSummary {
    /// The quantile labelled `label` in [`QUANTILES`] (`"p95"`), if the sample had any.
    pub fn quantile(&self, label: &str) -> Option<&Quantile> {
        let i = QUANTILES.iter().position(|(_, l)| *l == label)?;
        self.quantiles.get(i)
    }
}

/// Quantiles (with intervals) and maximum of a group of runs, `None` marking a diverged
/// run (counted as `+∞`), and the mean of the others.
pub fn summarize_runs(values: impl IntoIterator<Item = Option<f64>>) -> MetricSummary {
    let mut xs: Vec<f64> = values
        .into_iter()
        .map(|x| x.unwrap_or(f64::INFINITY))
        .collect();
    xs.sort_by(f64::total_cmp);
    let finite: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    let n_finite = finite.len() as u64;
    let mean = (n_finite > 0).then(|| finite.iter().sum::<f64>() / n_finite as f64);
    summary_of(xs.len() as u64, n_finite, mean, |r| xs[r as usize])
}

/// The summary of `n` values given by rank (0-based, ascending; `+∞` for a diverged run),
/// `n_finite` of them finite with mean `mean`: `x` is asked only for the ranks that
/// [`quantile_ranks`] names and the last.
pub fn summary_of(
    n: u64,
    n_finite: u64,
    mean: Option<f64>,
    x: impl Fn(u64) -> f64,
) -> MetricSummary {
    if n == 0 {
        return MetricSummary {
            n,
            n_finite,
            mean: None,
            quantiles: Vec::new(),
            max: None,
        };
    }
    let quantiles = QUANTILES
        .iter()
        .map(|&(p, _)| {
            let (l, u) = quantile_ci_ranks(n, p, 0.95);
            Quantile {
                p,
                value: quantile_of(n, p, &x),
                lo: l.map(|r| x(r - 1)),
                hi: u.map(|r| x(r - 1)),
            }
        })
        .collect();
    MetricSummary {
        n,
        n_finite,
        mean,
        quantiles,
        max: Some(x(n - 1)),
    }
}

/// As [`summarize_runs`] for runs that all ended (no diverged one).
pub fn summarize(xs: Vec<f64>) -> MetricSummary {
    summarize_runs(xs.into_iter().map(Some))
}

// The two-sample Kolmogorov–Smirnov test: `analysis::verify` compares the engines with it,
// `analysis::filtering` the failing runs' draws with the others'.

/// Two-sample Kolmogorov–Smirnov statistic `sup |F1 − F2|` (a diverged run counts as +∞,
/// so divergence rates are compared too).
pub fn ks_statistic(mut a: Vec<f64>, mut b: Vec<f64>) -> f64 {
    a.sort_by(f64::total_cmp);
    b.sort_by(f64::total_cmp);
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let (mut i, mut j, mut d) = (0, 0, 0.0f64);
    while i < a.len() && j < b.len() {
        let x = a[i].min(b[j]);
        while i < a.len() && a[i] <= x {
            i += 1;
        }
        while j < b.len() && b[j] <= x {
            j += 1;
        }
        d = d.max((i as f64 / na - j as f64 / nb).abs());
    }
    d
}

/// The 5 % critical value of the KS statistic for samples of `n` and `m`:
/// `1.358 sqrt((n + m)/(n m))` (asymptotic). A difference of twice this is detected with
/// power above 95 %; that is what `verify` can promise in distribution mode.
pub fn ks_critical(n: usize, m: usize) -> f64 {
    1.358 * ((n + m) as f64 / (n as f64 * m as f64)).sqrt()
}

/// The p-value of a two-sample KS distance `d` between samples of `n` and `m`: the
/// Kolmogorov distribution's tail `Q(λ) = 2 Σ_{j≥1} (−1)^{j−1} e^{−2 j² λ²}` at
/// `λ = (√nₑ + 0.12 + 0.11/√nₑ) d`, `nₑ = n m / (n + m)` (Stephens' small-sample
/// correction, as in Numerical Recipes' `kstwo`). Accurate to a few per cent of p for
/// `nₑ ≥ 4`; continuous draws, so no ties.
pub fn ks_p_value(d: f64, n: usize, m: usize) -> f64 {
    let ne = (n * m) as f64 / (n + m) as f64;
    let lambda = (ne.sqrt() + 0.12 + 0.11 / ne.sqrt()) * d;
    kolmogorov_q(lambda)
}

/// `Q(λ) = 2 Σ_{j≥1} (−1)^{j−1} e^{−2 j² λ²}`, the probability that the Kolmogorov
/// statistic exceeds `λ` (1 for small `λ`, where the series does not converge fast).
pub fn kolmogorov_q(lambda: f64) -> f64 {
    if lambda < 0.2 {
        return 1.0;
    }
    let mut sum = 0.0;
    let mut sign = 1.0;
    for j in 1..=100 {
        let term = (-2.0 * (j * j) as f64 * lambda * lambda).exp();
        sum += sign * term;
        if term < 1e-16 * sum.abs() {
            break;
        }
        sign = -sign;
    }
    (2.0 * sum).clamp(0.0, 1.0)
}
