//! GPU (float32) against CPU (float64) on the same instances. Without backlash: per
//! metric, the largest absolute and relative difference over the runs both engines kept
//! bounded, and the runs whose verdict (diverged or not) differs. With backlash active,
//! single trajectories depend on rounding (model.md 4a), so the two samples of each metric
//! are compared as distributions instead (two-sample Kolmogorov–Smirnov).

use std::fmt;

use crate::model::Metrics;

/// Relative tolerance per instance on ub, ise_* and ee_ub: float32 against float64, where
/// the largest difference measured on the shipped studies (α = 0) is 1.9e-3 (README, GPU
/// engine); 2.6 times that.
pub const RTOL: f64 = 5e-3;
/// Absolute floor: errors of a few µrad (ub) or tiny ISE are rounding-dominated.
pub const ATOL: f64 = 1e-6;

/// One metric's comparison.
#[derive(Debug, Clone)]
pub struct MetricDiff {
    pub name: &'static str,
    pub max_abs: f64,
    pub max_rel: f64,
    pub worst: usize,
    pub fails: usize,
}

/// The comparison of two runs of the same jobs.
#[derive(Debug, Clone)]
pub struct Report {
    pub n: usize,
    pub verdict_differs: usize,
    pub metrics: Vec<MetricDiff>,
    /// Distribution mode (backlash active): per metric, the KS statistic and its 5 %
    /// critical value.
    pub ks: Vec<(&'static str, f64, f64)>,
    pub pass: bool,
}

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

/// Compares the distributions of each metric between `got` and `want`.
pub fn compare_distributions(got: &[Metrics], want: &[Metrics]) -> Report {
    let names = ["ub", "ub_1", "ub_2", "ise_1", "ise_2", "ee_ub"];
    let sample = |ms: &[Metrics], name: &str| -> Vec<f64> {
        ms.iter()
            .map(|m| get(m, name).unwrap_or(f64::INFINITY))
            .collect()
    };
    let crit = ks_critical(got.len(), want.len());
    let ks: Vec<_> = names
        .iter()
        .map(|&n| (n, ks_statistic(sample(got, n), sample(want, n)), crit))
        .collect();
    let pass = ks.iter().all(|(_, d, c)| d <= c);
    let verdict_differs = got
        .iter()
        .zip(want)
        .filter(|(g, w)| g.diverged != w.diverged)
        .count();
    Report {
        n: got.len(),
        verdict_differs,
        metrics: Vec::new(),
        ks,
        pass,
    }
}

fn get(m: &Metrics, name: &str) -> Option<f64> {
    match name {
        "ub" => m.ub,
        "ub_1" => m.ub_j[0],
        "ub_2" => m.ub_j[1],
        "ise_1" => m.ise[0],
        "ise_2" => m.ise[1],
        "ee_ub" => m.ee_ub,
        _ => None,
    }
}

/// Compares `got` (GPU) with `want` (CPU) job by job. A differing verdict fails unless the
/// CPU's run came close to the threshold (not tracked here: every differing verdict counts).
pub fn compare(got: &[Metrics], want: &[Metrics]) -> Report {
    let names = ["ub", "ub_1", "ub_2", "ise_1", "ise_2", "ee_ub"];
    let mut metrics: Vec<MetricDiff> = names
        .iter()
        .map(|&name| MetricDiff {
            name,
            max_abs: 0.0,
            max_rel: 0.0,
            worst: 0,
            fails: 0,
        })
        .collect();
    let mut verdict_differs = 0;
    for (j, (g, w)) in got.iter().zip(want).enumerate() {
        if g.diverged != w.diverged {
            verdict_differs += 1;
            continue;
        }
        for d in metrics.iter_mut() {
            if let (Some(a), Some(b)) = (get(g, d.name), get(w, d.name)) {
                let abs = (a - b).abs();
                let rel = abs / b.abs().max(f64::MIN_POSITIVE);
                if abs > RTOL * b.abs() + ATOL {
                    d.fails += 1;
                }
                if rel > d.max_rel {
                    d.max_rel = rel;
                    d.worst = j;
                }
                d.max_abs = d.max_abs.max(abs);
            }
        }
    }
    let pass = verdict_differs == 0 && metrics.iter().all(|d| d.fails == 0);
    Report {
        n: got.len(),
        verdict_differs,
        metrics,
        ks: Vec::new(),
        pass,
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if !self.ks.is_empty() {
            writeln!(
                f,
                "{} runs with backlash active: distributions compared (two-sample Kolmogorov–Smirnov, 5 %)",
                self.n
            )?;
            writeln!(
                f,
                "(verdicts differ in {} runs; single trajectories depend on rounding here)",
                self.verdict_differs
            )?;
            writeln!(f, "metric    KS statistic   critical value")?;
            for (n, d, c) in &self.ks {
                writeln!(
                    f,
                    "{n:<8}  {d:>12.4}   {c:>14.4}{}",
                    if d > c { "  DIFFERENT" } else { "" }
                )?;
            }
            return writeln!(f, "{}", if self.pass { "PASS" } else { "FAIL" });
        }
        writeln!(
            f,
            "{} runs; verdict (diverged or not) differs in {}",
            self.n, self.verdict_differs
        )?;
        writeln!(
            f,
            "metric    max |abs diff|   max rel diff  (run)   beyond rtol {RTOL:e} + atol {ATOL:e}"
        )?;
        for d in &self.metrics {
            writeln!(
                f,
                "{:<8}  {:>14.3e}  {:>13.3e}  ({:>5})   {}",
                d.name, d.max_abs, d.max_rel, d.worst, d.fails
            )?;
        }
        writeln!(f, "{}", if self.pass { "PASS" } else { "FAIL" })
    }
}
