//! The worst runs of each controller: the earliest divergences first, then the largest
//! ultimate bounds, each named by its job so that `mc-study sim --instance` replays it.

use crate::model::Metrics;
use crate::study::Study;

/// How many worst runs per controller the results keep.
pub const WORST_K: usize = 5;

/// One of a controller's worst runs.
#[derive(Clone, Debug, PartialEq)]
pub struct WorstRun {
    pub controller: String,
    /// 1 for the worst.
    pub rank: usize,
    pub instance: u64,
    pub cell: u64,
    pub sample: u64,
    pub diverged_at: Option<f64>,
    pub ub: Option<f64>,
}

/// Worse first: a diverged run before any bounded one, an earlier divergence before a
/// later one, then the larger `ub`; ties go to the lower instance.
fn worse(a: (u64, &Metrics), b: (u64, &Metrics)) -> std::cmp::Ordering {
    let key = |m: &Metrics| (m.diverged_at.unwrap_or(f64::INFINITY), -m.ub.unwrap_or(0.0));
    let (ka, kb) = (key(a.1), key(b.1));
    ka.0.total_cmp(&kb.0)
        .then(ka.1.total_cmp(&kb.1))
        .then(a.0.cmp(&b.0))
}

/// The `k` worst runs of each controller among `metrics` (every run of the study, in job
/// order), per controller in the study's order.
pub fn worst_runs(study: &Study, metrics: &[Metrics], k: usize) -> Vec<WorstRun> {
    let nc = study.controllers.len();
    let mut out = Vec::new();
    for (ci, c) in study.controllers.iter().enumerate() {
        let mut runs: Vec<(u64, &Metrics)> = metrics
            .iter()
            .enumerate()
            .skip(ci)
            .step_by(nc)
            .map(|(j, m)| (study.job(j as u64).instance, m))
            .collect();
        runs.sort_by(|a, b| worse(*a, *b));
        for (rank, (i, m)) in runs.into_iter().take(k).enumerate() {
            out.push(WorstRun {
                controller: c.name().to_string(),
                rank: rank + 1,
                instance: i,
                cell: study.cell_of(i),
                sample: study.sample_of(i),
                diverged_at: m.diverged_at,
                ub: m.ub,
            });
        }
    }
    out
}
