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
    /// The run's metrics (its replay must give them again).
    pub run: Metrics,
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
    let mut w = Worst::new(study, k);
    for (j, m) in metrics.iter().enumerate() {
        let jb = study.job(j as u64);
        w.offer(jb.controller, jb.instance, m);
    }
    w.runs(study)
}

/// The `k` worst runs of each controller so far, offered one by one in any order.
pub struct Worst {
    k: usize,
    /// Per controller, worst first.
    kept: Vec<Vec<(u64, Metrics)>>,
}

impl Worst {
    pub fn new(study: &Study, k: usize) -> Self {
        Worst {
            k,
            kept: vec![Vec::new(); study.controllers.len()],
        }
    }

    /// The run of `instance` with controller index `ci`.
    pub fn offer(&mut self, ci: usize, instance: u64, m: &Metrics) {
        let kept = &mut self.kept[ci];
        let at = kept.partition_point(|(i, x)| worse((*i, x), (instance, m)).is_lt());
        if at < self.k {
            kept.insert(at, (instance, m.clone()));
            kept.truncate(self.k);
        }
    }

    /// The worst runs, per controller in the study's order, worst first.
    pub fn runs(&self, study: &Study) -> Vec<WorstRun> {
        let mut out = Vec::new();
        for (ci, c) in study.controllers.iter().enumerate() {
            for (rank, (i, m)) in self.kept[ci].iter().enumerate() {
                out.push(WorstRun {
                    controller: c.name().to_string(),
                    rank: rank + 1,
                    instance: *i,
                    cell: study.cell_of(*i),
                    sample: study.sample_of(*i),
                    diverged_at: m.diverged_at,
                    ub: m.ub,
                    run: m.clone(),
                });
            }
        }
        out
    }
}
