//! Everything the results folder and the report derive from a study's runs, read in
//! passes over runs too many to hold. Instance `i = cell · samples + sample`, so a cell's
//! runs come together: each cell is summarised (exact quantiles, the Monte Carlo
//! filtering, the sensitivity indices) as soon as its last run is read, and only its
//! summary is kept. What spans every cell (each controller's quantiles over the whole
//! study) is exact too, from [`select`](super::select) over further passes where there
//! are more values than it holds; each controller's worst runs are kept as they come, and
//! the distribution charts' data is every value up to [`EXACT_VALUES`] per controller, a
//! log-bucket histogram beyond. Memory is one cell's runs, the per-cell summaries and a
//! bounded amount per controller, whatever the number of runs.

use std::collections::BTreeMap;

use super::aggregate::{self, CellSummary};
use super::filtering::{Filter, cell_filters, independent_samples};
use super::select::Select;
use super::sensitivity::{Row, cell_indices};
use super::stats::{MetricSummary, quantile_ranks, summary_of};
use super::worst::{WORST_K, Worst, WorstRun};
use crate::model::Metrics;
use crate::model::metrics::{MetricDef, aggregated, metric};
use crate::study::Study;

/// Runs of a study that can be read more than once.
pub trait RunSource {
    type Error;
    /// Calls `f(instance, runs)` for each instance, `runs` holding its run with every
    /// controller of the study in the study's order. `first` marks the first pass: a
    /// source checks what it reads then, and may skip the checks in later passes.
    fn pass(&self, first: bool, f: &mut dyn FnMut(u64, &[Metrics])) -> Result<(), Self::Error>;
    /// The error of a later pass that gave other values than the first (the source changed
    /// while it was read).
    fn changed(&self) -> Self::Error;
}

/// Runs held in memory: every run of a study, in job order.
pub struct Held<'a> {
    pub study: &'a Study,
    pub metrics: &'a [Metrics],
}

impl RunSource for Held<'_> {
    type Error = std::convert::Infallible;
    fn pass(&self, _: bool, f: &mut dyn FnMut(u64, &[Metrics])) -> Result<(), Self::Error> {
        let nc = self.study.controllers.len().max(1);
        for (i, runs) in self.metrics.chunks(nc).enumerate() {
            f(i as u64, runs);
        }
        Ok(())
    }
    fn changed(&self) -> Self::Error {
        unreachable!("runs held in memory do not change between passes")
    }
}

/// The metrics whose distributions the report charts.
pub const DIST_METRICS: [&str; 2] = ["ub", "ee_ub"];

/// Values a [`Distribution`] keeps one by one; above this, only its histogram.
pub const EXACT_VALUES: u64 = 1 << 16;

/// Bits of a positive double kept in a histogram bucket's key: the exponent and the top
/// six bits of the mantissa, 64 buckets per binary order of magnitude (1.1 % wide).
const BUCKET_SHIFT: u32 = 46;

/// One controller's values of one metric, for the distribution charts.
#[derive(Clone, Debug, PartialEq)]
pub struct Distribution {
    pub metric: &'static str,
    pub controller: String,
    /// Runs.
    pub n: u64,
    /// Runs with a value (that did not diverge).
    pub n_values: u64,
    /// The smallest and largest positive values.
    pub positive_range: Option<(f64, f64)>,
    /// Every value, ascending, where there are at most [`EXACT_VALUES`].
    pub exact: Option<Vec<f64>>,
    /// The positive values in log-spaced buckets: `(lo, hi, count)`, ascending.
    pub buckets: Vec<(f64, f64, u64)>,
}

struct DistAcc {
    def: &'static MetricDef,
    n: u64,
    n_values: u64,
    range: Option<(f64, f64)>,
    exact: Option<Vec<f64>>,
    buckets: BTreeMap<u64, u64>,
}

impl DistAcc {
    fn add(&mut self, m: &Metrics) {
        self.n += 1;
        let Some(x) = self.def.get(m) else {
            return;
        };
        self.n_values += 1;
        if let Some(v) = &mut self.exact {
            v.push(x);
            if v.len() as u64 > EXACT_VALUES {
                self.exact = None;
            }
        }
        if x > 0.0 && x.is_finite() {
            self.range = Some(self.range.map_or((x, x), |(a, b)| (a.min(x), b.max(x))));
            *self.buckets.entry(x.to_bits() >> BUCKET_SHIFT).or_default() += 1;
        }
    }

    fn done(self, controller: &str) -> Distribution {
        let edge = |b: u64| f64::from_bits(b << BUCKET_SHIFT);
        Distribution {
            metric: self.def.name,
            controller: controller.to_string(),
            n: self.n,
            n_values: self.n_values,
            positive_range: self.range,
            exact: self.exact.map(|mut v| {
                v.sort_by(f64::total_cmp);
                v
            }),
            buckets: self
                .buckets
                .into_iter()
                .map(|(b, c)| (edge(b), edge(b + 1), c))
                .collect(),
        }
    }
}

/// Neumaier's compensated sum: the mean of millions of runs to the last bits, and the same
/// whatever machine reads them (it depends only on the order, instance order here).
#[derive(Default)]
struct Sum {
    s: f64,
    c: f64,
}

impl Sum {
    fn add(&mut self, x: f64) {
        let t = self.s + x;
        self.c += if self.s.abs() >= x.abs() {
            (self.s - t) + x
        } else {
            (x - t) + self.s
        };
        self.s = t;
    }
    fn value(&self) -> f64 {
        self.s + self.c
    }
}

/// One aggregated metric of one controller over the whole study.
#[derive(Default)]
struct MetricAcc {
    n_finite: u64,
    sum: Sum,
    select: Select,
}

/// One controller over the whole study.
struct ControllerAcc {
    n: u64,
    diverged: u64,
    metrics: Vec<MetricAcc>,
}

impl ControllerAcc {
    fn new() -> Self {
        ControllerAcc {
            n: 0,
            diverged: 0,
            metrics: aggregated().iter().map(|_| MetricAcc::default()).collect(),
        }
    }

    fn add(&mut self, m: &Metrics) {
        self.n += 1;
        self.diverged += u64::from(m.diverged);
        for (d, a) in aggregated().iter().zip(&mut self.metrics) {
            // A diverged run is the worst outcome: +∞ in every quantile (as per cell).
            match d.get(m).filter(|_| !m.diverged) {
                Some(x) => {
                    a.n_finite += 1;
                    a.sum.add(x);
                    a.select.push(x);
                }
                None => a.select.push(f64::INFINITY),
            }
        }
    }

    fn end_first(&mut self) {
        for a in &mut self.metrics {
            let n = a.select.n();
            if n > 0 {
                a.select.want(&quantile_ranks(n));
            }
        }
    }

    fn needs_pass(&self) -> bool {
        self.metrics.iter().any(|a| a.select.needs_pass())
    }

    fn offer(&mut self, m: &Metrics) {
        for (d, a) in aggregated().iter().zip(&mut self.metrics) {
            if a.select.needs_pass() {
                a.select
                    .offer(d.get(m).filter(|_| !m.diverged).unwrap_or(f64::INFINITY));
            }
        }
    }

    /// Ends a later pass; `false` where it read other values than the first.
    fn end_pass(&mut self) -> bool {
        let mut same = true;
        for a in &mut self.metrics {
            if a.select.needs_pass() {
                same &= a.select.end_pass().is_ok();
            }
        }
        same
    }

    fn summary(&self, controller: &str) -> CellSummary {
        let n = self.n;
        let metrics = aggregated()
            .iter()
            .zip(&self.metrics)
            .map(|(d, a)| {
                let mean = (a.n_finite > 0).then(|| a.sum.value() / a.n_finite as f64);
                let s: MetricSummary = summary_of(n, a.n_finite, mean, |r| a.select.get(r));
                (d.name.to_string(), s)
            })
            .collect();
        CellSummary::new(0, Vec::new(), controller, n, self.diverged, metrics)
    }
}

/// Everything the results folder and the report derive from the runs of a study.
pub struct Aggregates {
    /// Per cell and controller, in cell order then the study's controller order.
    pub cells: Vec<CellSummary>,
    /// Per controller over the study.
    pub controllers: Vec<CellSummary>,
    /// Per controller, cell, split and drawn key.
    pub filtering: Vec<Filter>,
    /// Per controller, cell, output and drawn key (a `[sensitivity]` study only).
    pub sensitivity: Vec<Row>,
    /// Each controller's [`WORST_K`] worst runs.
    pub worst: Vec<WorstRun>,
    /// Per [`DIST_METRICS`] metric, per controller.
    pub dists: Vec<Distribution>,
}

impl Aggregates {
    /// Runs, and those that diverged.
    pub fn runs(&self) -> (u64, u64) {
        self.controllers
            .iter()
            .fold((0, 0), |(n, k), c| (n + c.n, k + c.diverged))
    }
}

/// The aggregates of every run of `study` in `src`, which must give every instance once,
/// in order; `each` sees each instance's runs in the first pass (to write them out).
pub fn aggregate<S: RunSource>(
    study: &Study,
    src: &S,
    mut each: impl FnMut(u64, &[Metrics]),
) -> Result<Aggregates, S::Error> {
    let nc = study.controllers.len();
    let per_cell = study.samples as usize * nc;
    let samples = independent_samples(study);
    let draws: Vec<Vec<f64>> = samples.iter().map(|&s| study.draws(s)).collect();
    let mut ctrl: Vec<ControllerAcc> = (0..nc).map(|_| ControllerAcc::new()).collect();
    let mut dists: Vec<DistAcc> = DIST_METRICS
        .iter()
        .flat_map(|name| {
            (0..nc).map(|_| DistAcc {
                def: metric(name).expect("a metric"),
                n: 0,
                n_values: 0,
                range: None,
                exact: Some(Vec::new()),
                buckets: BTreeMap::new(),
            })
        })
        .collect();
    let mut worst = Worst::new(study, WORST_K);
    let mut cells = Vec::new();
    let mut filtering: Vec<Vec<Filter>> = vec![Vec::new(); nc];
    let mut sensitivity: Vec<Vec<Row>> = vec![Vec::new(); nc];
    let mut block: Vec<Metrics> = Vec::with_capacity(per_cell);
    let mut next = 0u64;
    src.pass(true, &mut |i, runs| {
        assert_eq!(i, next, "a run source gives every instance once, in order");
        assert_eq!(runs.len(), nc, "a run per controller");
        next += 1;
        each(i, runs);
        for (ci, m) in runs.iter().enumerate() {
            ctrl[ci].add(m);
            worst.offer(ci, i, m);
            for d in 0..DIST_METRICS.len() {
                dists[d * nc + ci].add(m);
            }
        }
        block.extend_from_slice(runs);
        if block.len() == per_cell {
            let cell = study.cell_of(i);
            let coords: Vec<(String, f64)> = study
                .sweep
                .iter()
                .map(|a| a.key.clone())
                .zip(study.cell_values(cell))
                .collect();
            for (ci, c) in study.controllers.iter().enumerate() {
                cells.push(aggregate::aggregate(
                    cell,
                    coords.clone(),
                    c.name(),
                    block.iter().skip(ci).step_by(nc),
                ));
            }
            let f = cell_filters(study, cell, &block, &samples, &draws);
            let s = cell_indices(study, cell, &block);
            for (ci, (f, s)) in f.into_iter().zip(s).enumerate() {
                filtering[ci].extend(f);
                sensitivity[ci].extend(s);
            }
            block.clear();
        }
    })?;
    assert_eq!(
        next,
        study.n_instances(),
        "a run source gives every instance"
    );
    let controllers = over_study(study, src, ctrl)?;
    let names: Vec<&str> = study.controllers.iter().map(|c| c.name()).collect();
    Ok(Aggregates {
        cells,
        controllers,
        filtering: filtering.concat(),
        sensitivity: sensitivity.concat(),
        worst: worst.runs(study),
        dists: dists
            .into_iter()
            .enumerate()
            .map(|(k, d)| d.done(names[k % nc]))
            .collect(),
    })
}

/// Ends the first pass of the per-controller accumulators and makes the passes their
/// quantiles still need.
fn over_study<S: RunSource>(
    study: &Study,
    src: &S,
    mut ctrl: Vec<ControllerAcc>,
) -> Result<Vec<CellSummary>, S::Error> {
    ctrl.iter_mut().for_each(ControllerAcc::end_first);
    while ctrl.iter().any(ControllerAcc::needs_pass) {
        src.pass(false, &mut |_, runs| {
            for (a, m) in ctrl.iter_mut().zip(runs) {
                a.offer(m);
            }
        })?;
        let mut same = true;
        for a in &mut ctrl {
            same &= a.end_pass();
        }
        if !same {
            return Err(src.changed());
        }
    }
    Ok(study
        .controllers
        .iter()
        .zip(&ctrl)
        .map(|(c, a)| a.summary(c.name()))
        .collect())
}

/// Per controller, the summary over the runs in `src`: any instances, in any order (the
/// finished chunks of an interrupted run).
pub fn controller_summaries<S: RunSource>(
    study: &Study,
    src: &S,
) -> Result<Vec<CellSummary>, S::Error> {
    let mut ctrl: Vec<ControllerAcc> = study
        .controllers
        .iter()
        .map(|_| ControllerAcc::new())
        .collect();
    src.pass(true, &mut |_, runs| {
        for (a, m) in ctrl.iter_mut().zip(runs) {
            a.add(m);
        }
    })?;
    over_study(study, src, ctrl)
}

/// The aggregates of every run of `study`, held in memory in job order.
pub fn in_memory(study: &Study, metrics: &[Metrics]) -> Aggregates {
    match aggregate(study, &Held { study, metrics }, |_, _| {}) {
        Ok(a) => a,
        Err(e) => match e {},
    }
}

/// Per controller over the given runs (whole instances, in job order), held in memory.
pub fn held_controller_summaries(study: &Study, metrics: &[Metrics]) -> Vec<CellSummary> {
    match controller_summaries(study, &Held { study, metrics }) {
        Ok(a) => a,
        Err(e) => match e {},
    }
}
