//! Variance-based global sensitivity: the Saltelli design and the first-order (Saltelli
//! 2010) and total (Jansen 1999) Sobol' indices, with confidence intervals from independent
//! scramblings of the design, checked on the Ishigami function; and [`cell_indices`], the
//! indices of a `[sensitivity]` study's runs (its design: `study::saltelli`).
//!
//! For `k` inputs, matrices `A` and `B` of `N` rows each are the dimensions `0..k` and
//! `k..2k` of one Owen-scrambled Sobol' sequence; `A_B^i` is `A` with column `i` from `B`.
//! With `f_A`, `f_B`, `f_ABi` the outputs and `V` the variance of `f_A ∪ f_B`:
//! `S_i = mean((f_B − f̄) (f_ABi − f_A)) / V` and `ST_i = mean((f_A − f_ABi)²) / (2 V)`.
//! These are SALib's conventions (`SALib.analyze.sobol.analyze`, which centres every
//! output on the mean `f̄` of all `(k + 2) N` outputs of the design and divides by the
//! variance of `f_A ∪ f_B` with `ddof = 0`): centring makes the first-order estimator
//! shift-invariant (uncentred, adding a constant to the output changes it), and
//! `scripts/salib_check.py` checks every index of the shipped study against SALib itself.
//!
//! [`BOUNDED`]: a second view, what drives the bound among the runs that do not diverge.
//! Those runs are no longer a Saltelli design (which rows survive depends on the inputs),
//! so their indices come from a given-data estimator: the correlation ratio of ub's rank on
//! each key over the surviving rows of `A` and `B` (independent points of the input law),
//! see [`correlation_ratio`] and [`ranks`].

use crate::model::Metrics;
use crate::study::Study;
use crate::study::saltelli::{Matrix, Role, unit_point};
use crate::study::sobol::MAX_DIMS;

/// The design's points in the unit cube: `a[n]`, `b[n]` (each `k` coordinates).
pub struct Design {
    pub a: Vec<Vec<f64>>,
    pub b: Vec<Vec<f64>>,
}

impl Design {
    /// `n` rows (a power of two keeps the Sobol' balance) for `k` inputs, scrambled by
    /// `seed`; `k` at most half the tabulated dimensions.
    pub fn new(n: u32, k: usize, seed: u32) -> Result<Design, String> {
        if 2 * k > MAX_DIMS {
            return Err(format!(
                "a Saltelli design of {k} inputs needs {} Sobol' dimensions; {MAX_DIMS} are tabulated",
                2 * k
            ));
        }
        let rows = |m: Matrix| (0..n).map(|i| unit_point(seed, k, m, i)).collect();
        Ok(Design {
            a: rows(Matrix::A),
            b: rows(Matrix::B),
        })
    }
    /// `A_B^i`: the rows of `A` with coordinate `i` taken from `B`.
    pub fn ab(&self, i: usize) -> Vec<Vec<f64>> {
        self.a
            .iter()
            .zip(&self.b)
            .map(|(a, b)| {
                let mut r = a.clone();
                r[i] = b[i];
                r
            })
            .collect()
    }
}

/// First-order and total indices of each input.
#[derive(Clone, Debug, PartialEq)]
pub struct Indices {
    pub first: Vec<f64>,
    pub total: Vec<f64>,
}

/// The estimators on one design's outputs (`fab[i]` the outputs at `A_B^i`), with SALib's
/// conventions: centred on the mean of every output, the variance of `f_A ∪ f_B` with
/// `ddof = 0`.
pub fn indices(fa: &[f64], fb: &[f64], fab: &[Vec<f64>]) -> Indices {
    let n = fa.len() as f64;
    let every = fa.iter().chain(fb).chain(fab.iter().flatten());
    let centre = every.clone().sum::<f64>() / every.count() as f64;
    let all: Vec<f64> = fa.iter().chain(fb).copied().collect();
    let mean = all.iter().sum::<f64>() / all.len() as f64;
    let var = all.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / all.len() as f64;
    let first = fab
        .iter()
        .map(|f| {
            fb.iter()
                .zip(f)
                .zip(fa)
                .map(|((b, ab), a)| (b - centre) * (ab - a))
                .sum::<f64>()
                / n
                / var
        })
        .collect();
    let total = fab
        .iter()
        .map(|f| {
            fa.iter()
                .zip(f)
                .map(|(a, ab)| (a - ab).powi(2))
                .sum::<f64>()
                / n
                / (2.0 * var)
        })
        .collect();
    Indices { first, total }
}

/// Bins of the correlation ratio for `n` points: `⌊√n / 2⌋`, from 2 to 64 (7 for the 240
/// or so bounded rows of a replicate of the shipped study, 34 points a bin).
pub fn ratio_bins(n: usize) -> usize {
    (((n as f64).sqrt() / 2.0) as usize).clamp(2, 64)
}

/// The given-data first-order index of `y` on `x` (paired points): the correlation ratio
/// `η² = Σ_m n_m (ȳ_m − ȳ)² / Σ (y − ȳ)²` over [`ratio_bins`] bins of equal count in the
/// order of `x` (ties of `x` kept in one bin), adjusted for its bias under no effect,
/// `1 − (1 − η²)(n − 1)/(n − M)` (so a key without effect scores about 0, either sign).
/// NaN where `y` does not vary or there are fewer than two points a bin.
pub fn correlation_ratio(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len();
    let bins = ratio_bins(n);
    if n < 2 * bins {
        return f64::NAN;
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
    let mean = y.iter().sum::<f64>() / n as f64;
    let total: f64 = y.iter().map(|v| (v - mean).powi(2)).sum();
    if !(total > 0.0) {
        return f64::NAN;
    }
    let (mut between, mut start, mut used) = (0.0, 0, 0);
    for m in 0..bins {
        let mut end = (n * (m + 1)) / bins;
        while end < n && end > 0 && x[order[end]] == x[order[end - 1]] {
            end += 1;
        }
        if end <= start {
            continue;
        }
        let ys = &order[start..end];
        let ym = ys.iter().map(|&i| y[i]).sum::<f64>() / ys.len() as f64;
        between += ys.len() as f64 * (ym - mean).powi(2);
        used += 1;
        start = end;
    }
    let eta2 = between / total;
    1.0 - (1.0 - eta2) * (n as f64 - 1.0) / (n - used) as f64
}

/// The ranks of `y` (1 for the smallest; ties get their mean rank).
pub fn ranks(y: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..y.len()).collect();
    order.sort_by(|&a, &b| y[a].total_cmp(&y[b]));
    let mut r = vec![0.0; y.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && y[order[j + 1]] == y[order[i]] {
            j += 1;
        }
        for &o in &order[i..=j] {
            r[o] = (i + j) as f64 / 2.0 + 1.0;
        }
        i = j + 1;
    }
    r
}

/// An estimate with its 95 % interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    pub value: f64,
    pub lo: f64,
    pub hi: f64,
}

/// Replicate estimates (one per independent scrambling) as their mean with a 95 %
/// Student-t interval, `mean ± t_{0.975, R−1} s/√R`.
pub fn t_interval(reps: &[f64]) -> Interval {
    let r = reps.len() as f64;
    let (mean, sd) = super::stats::mean_sd(reps);
    let h = super::stats::t975(r - 1.0) * sd / r.sqrt();
    Interval {
        value: mean,
        lo: mean - h,
        hi: mean + h,
    }
}

pub use crate::study::saltelli::DEFAULT_REPLICATES;

/// The outputs a `[sensitivity]` study apportions: the ultimate bound, the failure
/// indicator 1{diverged}, the per-joint ISE and the end-effector bound. No run is dropped
/// (the design stays balanced): a diverged run's output enters at [`failed_value`].
pub const OUTPUTS: [&str; 5] = ["ub", "diverged", "ise_1", "ise_2", "ee_ub"];

/// The second view's output: ub among the runs that did not diverge, first-order indices
/// only ([`correlation_ratio`] on the rows of `A` and `B`; no total index).
pub const BOUNDED: &str = "ub_bounded";

/// What output `o` of a diverged run enters as: the most that a run that did not diverge
/// can have, since such a run keeps `‖e(t)‖ ≤ e_fail` throughout. So `ub` enters as
/// `e_fail` (the bound it crossed), `ise_i` as `e_fail² T` (each `e_i² ≤ ‖e‖²`), and
/// `ee_ub` as `e_fail √((l1 + l2)² + l2²) + |l1 − l̂1| + |l2 − l̂2|` (the Frobenius norm of
/// the arm's Jacobian bounds how far the hand moves for a joint error, plus what the
/// instance's links differ from the nominal ones the reference is drawn for). `p` is the
/// instance's parameters, `study` gives the nominal ones.
pub fn failed_value(o: &str, study: &Study, p: &crate::study::Params) -> f64 {
    use crate::study::P;
    let e_fail = p.get(P::E_FAIL);
    match o {
        "ub" => e_fail,
        "diverged" => 1.0,
        "ise_1" | "ise_2" => e_fail * e_fail * p.get(P::DURATION),
        "ee_ub" => {
            let (l1, l2) = (p.get(P::L1), p.get(P::L2));
            let n = &study.nominal;
            e_fail * ((l1 + l2).powi(2) + l2 * l2).sqrt()
                + (l1 - n.get(P::L1)).abs()
                + (l2 - n.get(P::L2)).abs()
        }
        _ => unreachable!("one of OUTPUTS"),
    }
}

/// Output `o` of [`OUTPUTS`] of a run that did not diverge (`None`: missing).
fn output(o: &str, m: &Metrics) -> Option<f64> {
    match o {
        "ub" => m.ub,
        "diverged" => Some(0.0),
        "ise_1" => m.ise[0],
        "ise_2" => m.ise[1],
        "ee_ub" => m.ee_ub,
        _ => unreachable!("one of OUTPUTS"),
    }
}

/// Whether a cell's output could be apportioned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    Ok,
    /// The output took one value in every run of all but at most one replicate: there is
    /// no variance to apportion (e.g. 1{diverged} where no run diverged).
    Constant,
    /// The output is missing for this many runs that did not diverge (a table edited by
    /// hand): no index.
    Undefined(u64),
}

impl Status {
    /// As `sensitivity.csv` writes it.
    pub fn name(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Constant => "constant",
            Status::Undefined(_) => "undefined",
        }
    }
}

/// One controller's, cell's and output's indices of one drawn key.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    pub controller: String,
    pub cell: u64,
    pub output: &'static str,
    pub key: String,
    pub first: Option<Interval>,
    pub total: Option<Interval>,
    /// Replicates the intervals come from (those in which the output varies).
    pub replicates: u32,
    pub status: Status,
    /// The output's mean over the cell's runs, diverged ones at [`failed_value`] (`None`
    /// where missing for some).
    pub mean: Option<f64>,
}

/// The indices of `cell` of a `[sensitivity]` study, per controller of the study (none
/// for another study): `block` holds the cell's runs, instance-major. For each controller,
/// the rows of every output of [`OUTPUTS`], then those of [`BOUNDED`].
pub fn cell_indices(study: &Study, cell: u64, block: &[Metrics]) -> Vec<Vec<Row>> {
    let nc = study.controllers.len();
    let Some(design) = study.sensitivity else {
        return vec![Vec::new(); nc];
    };
    let mut per = Vec::with_capacity(nc);
    for (ci, c) in study.controllers.iter().enumerate() {
        let runs: Vec<&Metrics> = (0..study.samples)
            .map(|s| &block[s as usize * nc + ci])
            .collect();
        // Every output of every run of the cell, a diverged run's parameters looked up
        // once for all of them.
        let outputs: Vec<[Option<f64>; OUTPUTS.len()]> = runs
            .iter()
            .enumerate()
            .map(|(s, m)| {
                if m.diverged {
                    let p = study.instance_params(cell * study.samples + s as u64);
                    OUTPUTS.map(|o| Some(failed_value(o, study, &p)))
                } else {
                    OUTPUTS.map(|o| output(o, m))
                }
            })
            .collect();
        let mut out = Vec::new();
        let row = |output, status, reps: &[Indices], mean, i: usize, key: &str| {
            let ok = status == Status::Ok;
            let interval = |f: &dyn Fn(&Indices) -> f64| {
                ok.then(|| t_interval(&reps.iter().map(f).collect::<Vec<_>>()))
            };
            Row {
                controller: c.name().to_string(),
                cell,
                output,
                key: key.to_string(),
                first: interval(&|x: &Indices| x.first[i]),
                total: (output != BOUNDED)
                    .then(|| interval(&|x: &Indices| x.total[i]))
                    .flatten(),
                replicates: if ok { reps.len() as u32 } else { 0 },
                status,
                mean,
            }
        };
        for (oi, o) in OUTPUTS.into_iter().enumerate() {
            let values: Vec<Option<f64>> = outputs.iter().map(|v| v[oi]).collect();
            let (status, reps, mean) = saltelli_replicates(study, design, &values);
            for (i, r) in study.random.iter().enumerate() {
                out.push(row(o, status, &reps, mean, i, &r.key));
            }
        }
        let (status, reps, mean) = bounded_replicates(study, design, &runs);
        for (i, r) in study.random.iter().enumerate() {
            out.push(row(BOUNDED, status, &reps, mean, i, &r.key));
        }
        per.push(out);
    }
    per
}

/// What an output's replicates came to: its status, the indices of each replicate in
/// which it varies, and its mean over the runs (`None` where missing for some).
type Replicates = (Status, Vec<Indices>, Option<f64>);

fn status_of(undefined: u64, reps: usize) -> Status {
    if undefined > 0 {
        Status::Undefined(undefined)
    } else if reps < 2 {
        Status::Constant
    } else {
        Status::Ok
    }
}

/// The Saltelli and Jansen estimators of every replicate of one output (`values[s]` of
/// the cell's sample `s`).
fn saltelli_replicates(
    study: &Study,
    design: crate::study::saltelli::Saltelli,
    values: &[Option<f64>],
) -> Replicates {
    let (k, n) = (study.random.len(), design.base);
    let undefined = values.iter().filter(|v| v.is_none()).count() as u64;
    let mut reps: Vec<Indices> = Vec::new();
    if undefined == 0 {
        for r in 0..design.replicates {
            let col = |matrix: Matrix| -> Vec<f64> {
                (0..n)
                    .map(|row| {
                        let role = Role {
                            replicate: r,
                            matrix,
                            row,
                        };
                        values[design.sample(role, k) as usize].expect("defined")
                    })
                    .collect()
            };
            let (fa, fb) = (col(Matrix::A), col(Matrix::B));
            let fab: Vec<Vec<f64>> = (0..k).map(|i| col(Matrix::AB(i))).collect();
            let ix = indices(&fa, &fb, &fab);
            // A replicate in which the output is constant has nothing to apportion.
            if ix.first.iter().chain(&ix.total).all(|x| x.is_finite()) {
                reps.push(ix);
            }
        }
    }
    let mean = (undefined == 0)
        .then(|| values.iter().map(|v| v.expect("defined")).sum::<f64>() / values.len() as f64);
    (status_of(undefined, reps.len()), reps, mean)
}

/// [`BOUNDED`]'s indices of every replicate: the correlation ratio of the rank of ub on
/// each key over the rows of `A` and `B` whose run did not diverge (`total` left empty).
/// On ranks, because the bounded runs' ub is heavy-tailed: in the shipped study the tenth
/// of them nearest instability hold 91 % of its variance, so on values the index would say
/// what brings a run near instability, not what sets the bound of a typical run.
fn bounded_replicates(
    study: &Study,
    design: crate::study::saltelli::Saltelli,
    runs: &[&Metrics],
) -> Replicates {
    let (k, n) = (study.random.len(), design.base);
    let bounded = runs.iter().filter(|m| !m.diverged);
    let undefined = bounded.clone().filter(|m| m.ub.is_none()).count() as u64;
    let mut reps: Vec<Indices> = Vec::new();
    if undefined == 0 {
        for r in 0..design.replicates {
            let (mut xs, mut ys) = (Vec::new(), Vec::new());
            for matrix in [Matrix::A, Matrix::B] {
                for row in 0..n {
                    let role = Role {
                        replicate: r,
                        matrix,
                        row,
                    };
                    let s = design.sample(role, k);
                    if let Some(u) = runs[s as usize].ub.filter(|_| !runs[s as usize].diverged) {
                        xs.push(study.draws(s));
                        ys.push(u);
                    }
                }
            }
            let ys = ranks(&ys);
            let first: Vec<f64> = (0..k)
                .map(|i| {
                    let x: Vec<f64> = xs.iter().map(|d| d[i]).collect();
                    correlation_ratio(&x, &ys)
                })
                .collect();
            if first.iter().all(|x| x.is_finite()) {
                reps.push(Indices {
                    total: vec![f64::NAN; k],
                    first,
                });
            }
        }
    }
    let count = bounded.clone().count();
    let mean = (undefined == 0 && count > 0)
        .then(|| bounded.filter_map(|m| m.ub).sum::<f64>() / count as f64);
    (status_of(undefined, reps.len()), reps, mean)
}
