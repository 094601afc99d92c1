//! GPU (float32) against CPU (float64) on the same instances. Without backlash: per
//! metric, the largest absolute and relative difference over the runs both engines kept
//! bounded, and the runs whose verdict (diverged or not) differs. With backlash active,
//! single trajectories depend on rounding (docs/model.md §4a), so the two samples of each metric
//! are compared as distributions instead (two-sample Kolmogorov–Smirnov).

use std::fmt;

use super::stats::{ks_critical, ks_statistic};
use crate::model::Metrics;
use crate::model::metrics::{compared, metric};

/// Relative tolerance per instance on ub, ise_* and ee_ub: float32 against float64. The
/// largest difference measured on well-conditioned runs (α = 0) is 6.8e-4, on a per-joint
/// bound of a randomized study (docs/engines.md, GPU engine); this is three times that, and below
/// the 2.1e-3 of a plain float32 port and the 3.0e-3 of the float32 build of the CPU
/// model, so an engine that lost the shader's care for precision fails it.
pub const RTOL: f64 = 2e-3;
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
    /// Runs left out of the run-by-run comparison as ill-conditioned.
    pub ill_conditioned: usize,
    /// Why the runs were compared by distribution only, if they were.
    pub by_distribution: Option<&'static str>,
    /// `(got, want)` run counts where they differ: the lists are not of the same jobs,
    /// and the comparison fails.
    pub length_mismatch: Option<(usize, usize)>,
    pub pass: bool,
}

fn mismatch(got: &[Metrics], want: &[Metrics]) -> Option<(usize, usize)> {
    (got.len() != want.len()).then_some((got.len(), want.len()))
}

/// Compares the distributions of each metric between `got` and `want`.
pub fn compare_distributions(got: &[Metrics], want: &[Metrics]) -> Report {
    let sample = |ms: &[Metrics], name: &str| -> Vec<f64> {
        ms.iter()
            .map(|m| get(m, name).unwrap_or(f64::INFINITY))
            .collect()
    };
    let crit = ks_critical(got.len(), want.len());
    let ks: Vec<_> = names()
        .into_iter()
        .map(|n| (n, ks_statistic(sample(got, n), sample(want, n)), crit))
        .collect();
    let length_mismatch = mismatch(got, want);
    let pass = length_mismatch.is_none() && ks.iter().all(|(_, d, c)| d <= c);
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
        ill_conditioned: 0,
        by_distribution: Some("single runs depend on rounding"),
        length_mismatch,
        pass,
    }
}

fn get(m: &Metrics, name: &str) -> Option<f64> {
    metric(name).and_then(|d| d.get(m))
}

/// The compared metrics' names (the registry's `compared`, in its order).
fn names() -> Vec<&'static str> {
    compared().iter().map(|d| d.name).collect()
}

/// The persistent perturbation that probes a run's conditioning: encoder noise of this
/// standard deviation [rad], a hundred times below float32's rounding of an angle.
pub const PROBE_SIGMA: f64 = 1e-9;

/// Whether any instance of `s` has a backlash gap (the transmission is `"backlash"` and
/// some `alpha > 0`; a drawn alpha may still be 0 everywhere): then single trajectories
/// depend on rounding and `verify` compares distributions.
pub fn backlash_active(s: &crate::study::Study) -> bool {
    use crate::study::P;
    s.backlash
        && (0..s.n_instances()).any(|i| {
            s.instance_params(i)
                .joint(P::ALPHA1)
                .iter()
                .any(|a| *a > 0.0)
        })
}

/// Whether any instance of `s` quantizes its measurement (`plant.counts > 0`). Below one
/// count the controller sees no change at all, so a perturbation smaller than a count
/// (float32's rounding, or the conditioning probe, which acts before the quantizer) is
/// hidden until it grows past one: single runs part by ~1e-2 over 8 s (measured on
/// `paper_delay_sweep` with 16 384 counts) while the probe sees nothing. `verify` then
/// compares distributions.
pub fn quantization_active(s: &crate::study::Study) -> bool {
    use crate::study::P;
    (0..s.n_instances()).any(|i| s.instance_params(i).get(P::COUNTS) > 0.0)
}

/// Why single runs cannot be compared between the engines, if they cannot: the study's
/// backlash gap or its encoder quantization.
pub fn rounding_sensitive(s: &crate::study::Study) -> Option<&'static str> {
    if backlash_active(s) {
        Some("backlash active")
    } else if quantization_active(s) {
        Some("encoder quantization")
    } else {
        None
    }
}

/// The study under the probe perturbation: encoder noise of [`PROBE_SIGMA`].
pub fn probe_study(s: &crate::study::Study) -> crate::study::Study {
    let mut sp = s.clone();
    sp.nominal.set(crate::study::P::SIGMA_MEAS, PROBE_SIGMA);
    sp
}

/// Whether a run is ill-conditioned: the float64 run under the probe perturbation
/// ([`PROBE_SIGMA`]) moves by more than 1 % of the tolerance, or changes verdict. float32
/// perturbs a run by the equivalent of ~1e-7 rad (an angle's rounding), a hundred times the
/// probe, so by linear response such a run can leave the tolerance in float32 without any
/// fault of the engine: its float32 result cannot be expected to agree run by run.
pub fn ill_conditioned(want: &Metrics, probe: &Metrics) -> bool {
    if want.diverged != probe.diverged {
        return true;
    }
    names()
        .into_iter()
        .any(|n| match (get(want, n), get(probe, n)) {
            (Some(a), Some(b)) => (a - b).abs() > 0.01 * (RTOL * a.abs() + ATOL),
            _ => false,
        })
}

/// Compares `got` (GPU) with `want` (CPU) job by job. With `probe` (the CPU run under
/// [`PROBE_SIGMA`]), ill-conditioned runs are left out of the run-by-run comparison and,
/// if there are any, the whole sample is compared by distribution as well.
pub fn compare(got: &[Metrics], want: &[Metrics], probe: Option<&[Metrics]>) -> Report {
    let mut metrics: Vec<MetricDiff> = names()
        .into_iter()
        .map(|name| MetricDiff {
            name,
            max_abs: 0.0,
            max_rel: 0.0,
            worst: 0,
            fails: 0,
        })
        .collect();
    let mut verdict_differs = 0;
    let mut excluded = 0;
    for (j, (g, w)) in got.iter().zip(want).enumerate() {
        if probe.is_some_and(|p| p.get(j).is_none_or(|p| ill_conditioned(w, p))) {
            excluded += 1;
            continue;
        }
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
    let length_mismatch = mismatch(got, want).or(probe.and_then(|p| mismatch(p, want)));
    let mut pass =
        length_mismatch.is_none() && verdict_differs == 0 && metrics.iter().all(|d| d.fails == 0);
    let mut ks = Vec::new();
    if excluded > 0 {
        let dist = compare_distributions(got, want);
        pass &= dist.pass;
        ks = dist.ks;
    }
    Report {
        n: got.len(),
        verdict_differs,
        ill_conditioned: excluded,
        by_distribution: None,
        metrics,
        ks,
        length_mismatch,
        pass,
    }
}

impl Report {
    fn ks_table(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "metric    KS statistic   critical value")?;
        for (n, d, c) in &self.ks {
            writeln!(
                f,
                "{n:<8}  {d:>12.4}   {c:>14.4}{}",
                if d > c { "  DIFFERENT" } else { "" }
            )?;
        }
        Ok(())
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some((g, w)) = self.length_mismatch {
            writeln!(
                f,
                "the engines returned different numbers of runs ({g} against {w}): not the same jobs"
            )?;
        }
        if let Some(why) = self.by_distribution {
            writeln!(
                f,
                "{} runs with {why}: distributions compared (two-sample Kolmogorov–Smirnov, 5 %)",
                self.n
            )?;
            writeln!(
                f,
                "(verdicts differ in {} runs; single trajectories depend on rounding here)",
                self.verdict_differs
            )?;
            self.ks_table(f)?;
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
        if self.ill_conditioned > 0 {
            writeln!(
                f,
                "{} ill-conditioned runs left out above (a {PROBE_SIGMA:e} rad persistent perturbation moves their float64 result by more than 1 % of the tolerance); all {} runs by distribution (two-sample Kolmogorov–Smirnov, 5 %):",
                self.ill_conditioned, self.n
            )?;
            self.ks_table(f)?;
        }
        writeln!(f, "{}", if self.pass { "PASS" } else { "FAIL" })
    }
}
