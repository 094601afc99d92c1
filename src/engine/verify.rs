//! GPU (float32) against CPU (float64) on the same instances: per metric, the largest
//! absolute and relative difference over the runs both engines kept bounded, and the
//! runs whose verdict (diverged or not) differs.

use std::fmt;

use crate::model::Metrics;

/// Relative tolerance per instance on ub, ise_* and ee_ub (float32 against float64; see
/// the README's GPU section for where it comes from).
pub const RTOL: f64 = 1e-2;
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
    pub pass: bool,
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
        pass,
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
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
