//! Monte Carlo filtering: which drawn parameters distinguish the runs that fail. For each
//! controller, sweep cell and `[random]` key, the draws of the runs that diverged against
//! those of the runs that did not, and the draws of the runs whose ultimate bound `ub` is
//! above the study's threshold (a diverged run counts as above) against the others: the
//! two-sample Kolmogorov–Smirnov distance `D` and its p-value. Any random study answers it;
//! no special design is needed. Within one cell every run is a different random plant, so
//! the two groups are independent samples, as the test assumes (across cells the same
//! plants recur, by common random numbers, so cells are not pooled). In a `[sensitivity]`
//! design only the rows of matrices `A` and `B` enter ([`independent_samples`]).

use super::stats::{ks_p_value, ks_statistic};
use crate::model::Metrics;
use crate::study::Study;

/// The two ways a cell's runs are split.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Split {
    /// Diverged against did not.
    Diverged,
    /// `ub` above `study.ub_threshold` (or diverged) against at most it.
    AboveThreshold,
}

impl Split {
    pub fn name(self) -> &'static str {
        match self {
            Split::Diverged => "diverged",
            Split::AboveThreshold => "ub_above_threshold",
        }
    }
}

/// One comparison.
#[derive(Clone, Debug, PartialEq)]
pub struct Filter {
    pub controller: String,
    pub cell: u64,
    pub split: Split,
    pub key: String,
    /// Runs in the group (diverged, or above the threshold) and outside it.
    pub n_in: usize,
    pub n_out: usize,
    /// `sup |F_in − F_out|` of the key's draws, and its p-value; `None` where a group has
    /// fewer than [`MIN_GROUP`] runs.
    pub d: Option<f64>,
    pub p: Option<f64>,
}

/// The fewest runs on each side for a comparison.
pub const MIN_GROUP: usize = 3;

/// The samples of a cell whose draws are distinct points: all of them, except in a
/// `[sensitivity]` design, whose `A_B^i` rows repeat all but one coordinate of a row of
/// `A` and so are left out (the rows of `A` and `B` remain).
pub fn independent_samples(study: &Study) -> Vec<u64> {
    use crate::study::saltelli::Matrix;
    (0..study.samples)
        .filter(|&s| {
            study
                .design_role(s)
                .is_none_or(|r| matches!(r.matrix, Matrix::A | Matrix::B))
        })
        .collect()
}

/// The comparisons of `cell`, per controller of the study: `block` holds the cell's runs
/// (instance-major), `samples` the cell's [`independent_samples`] and `draws` their draws.
pub fn cell_filters(
    study: &Study,
    cell: u64,
    block: &[Metrics],
    samples: &[u64],
    draws: &[Vec<f64>],
) -> Vec<Vec<Filter>> {
    let nc = study.controllers.len();
    if study.random.is_empty() {
        return vec![Vec::new(); nc];
    }
    let mut per = Vec::with_capacity(nc);
    for (ci, c) in study.controllers.iter().enumerate() {
        let mut out = Vec::new();
        let runs: Vec<(&Metrics, &Vec<f64>)> = samples
            .iter()
            .zip(draws)
            .map(|(&s, d)| (&block[s as usize * nc + ci], d))
            .collect();
        for split in [Split::Diverged, Split::AboveThreshold] {
            let inside = |m: &Metrics| match split {
                Split::Diverged => m.diverged,
                Split::AboveThreshold => m.ub.is_none_or(|u| u > study.ub_threshold),
            };
            for (k, r) in study.random.iter().enumerate() {
                let (mut a, mut b) = (Vec::new(), Vec::new());
                for (m, d) in &runs {
                    if inside(m) { &mut a } else { &mut b }.push(d[k]);
                }
                let (n_in, n_out) = (a.len(), b.len());
                let (d, p) = if n_in >= MIN_GROUP && n_out >= MIN_GROUP {
                    let d = ks_statistic(a, b);
                    (Some(d), Some(ks_p_value(d, n_in, n_out)))
                } else {
                    (None, None)
                };
                out.push(Filter {
                    controller: c.name().to_string(),
                    cell,
                    split,
                    key: r.key.clone(),
                    n_in,
                    n_out,
                    d,
                    p,
                });
            }
        }
        per.push(out);
    }
    per
}
