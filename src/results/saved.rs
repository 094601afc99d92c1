//! `aggregates.json`: what a folder without a per-run table (`--instances none`) keeps of
//! its runs instead: every aggregate the tables and the report are made of
//! ([`Aggregates`]), exactly (each number as its shortest round-trip decimal, `+∞` and
//! other non-finite values as the strings `"inf"`, `"-inf"`, `"nan"`), so that `mc-study
//! report` rebuilds the same report from it. The format is this module's private mirror
//! of the analysis types; `version` changes when it does.
//!
//! A mirror rather than a serde derive on the analysis types, on purpose: their
//! `Serialize` is `summary.json`'s published shape (metrics and quantiles as objects keyed
//! by name and label, sorted, for an analyst to index), while this file is the lossless
//! store a report is rebuilt from (lists in the tool's order, every field). Kept apart, a
//! change to how `summary.json` presents a number cannot change what an old folder reads
//! back, and what is read goes through the checks below (`check`, `check_summary`) either
//! way.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::error::LoadError;
use crate::analysis::aggregate::CellSummary;
use crate::analysis::filtering::{Filter, Split};
use crate::analysis::sensitivity::{BOUNDED, Interval, OUTPUTS, Row, Status};
use crate::analysis::stats::{MetricSummary, QUANTILES, Quantile};
use crate::analysis::stream::{Aggregates, Distribution};
use crate::analysis::worst::WorstRun;
use crate::model::Metrics;
use crate::model::metrics::METRICS;
use crate::study::Study;

/// The saved aggregates' file in a results folder.
pub const AGGREGATES: &str = "aggregates.json";

/// The version of the format below.
const VERSION: u32 = 1;

use crate::analysis::serde_num as num;

#[derive(Serialize, Deserialize)]
struct SQuantile {
    p: f64,
    #[serde(with = "num")]
    value: f64,
    #[serde(with = "num::opt")]
    lo: Option<f64>,
    #[serde(with = "num::opt")]
    hi: Option<f64>,
}

#[derive(Serialize, Deserialize)]
struct SMetric {
    #[serde(with = "num::opt")]
    max: Option<f64>,
    #[serde(with = "num::opt")]
    mean: Option<f64>,
    n: u64,
    n_finite: u64,
    quantiles: Vec<SQuantile>,
}

#[derive(Serialize, Deserialize)]
struct SCell {
    cell: u64,
    controller: String,
    coords: Vec<(String, f64)>,
    diverged: u64,
    diverged_ci95: (f64, f64),
    diverged_frac: f64,
    metrics: Vec<(String, SMetric)>,
    n: u64,
}

#[derive(Serialize, Deserialize)]
struct SFilter {
    controller: String,
    cell: u64,
    split: String,
    key: String,
    n_in: usize,
    n_out: usize,
    d: Option<f64>,
    p: Option<f64>,
}

#[derive(Serialize, Deserialize)]
struct SInterval {
    #[serde(with = "num")]
    value: f64,
    #[serde(with = "num")]
    lo: f64,
    #[serde(with = "num")]
    hi: f64,
}

#[derive(Serialize, Deserialize)]
struct SRow {
    controller: String,
    cell: u64,
    output: String,
    key: String,
    first: Option<SInterval>,
    total: Option<SInterval>,
    replicates: u32,
    /// `ok`, `constant`, or the number of runs whose output is missing.
    status: String,
    missing: u64,
    #[serde(with = "num::opt")]
    mean: Option<f64>,
}

#[derive(Serialize, Deserialize)]
struct SWorst {
    controller: String,
    rank: usize,
    instance: u64,
    cell: u64,
    sample: u64,
    diverged_at: Option<f64>,
    ub: Option<f64>,
    /// The run's metrics by name, as `instances.csv` has them (`null` where undefined).
    run: Vec<(String, Option<f64>)>,
}

#[derive(Serialize, Deserialize)]
struct SDist {
    metric: String,
    controller: String,
    n: u64,
    n_values: u64,
    positive_range: Option<(f64, f64)>,
    exact: Option<Vec<f64>>,
    buckets: Vec<(f64, f64, u64)>,
}

#[derive(Serialize, Deserialize)]
struct Saved {
    version: u32,
    study: String,
    cells: Vec<SCell>,
    controllers: Vec<SCell>,
    filtering: Vec<SFilter>,
    sensitivity: Vec<SRow>,
    worst: Vec<SWorst>,
    dists: Vec<SDist>,
}

fn s_cell(c: &CellSummary) -> SCell {
    SCell {
        cell: c.cell,
        controller: c.controller.clone(),
        coords: c.coords.clone(),
        diverged: c.diverged,
        diverged_ci95: c.diverged_ci95,
        diverged_frac: c.diverged_frac,
        metrics: c
            .metrics
            .iter()
            .map(|(k, m)| {
                let quantiles = m
                    .quantiles
                    .iter()
                    .map(|q| SQuantile {
                        p: q.p,
                        value: q.value,
                        lo: q.lo,
                        hi: q.hi,
                    })
                    .collect();
                let m = SMetric {
                    max: m.max,
                    mean: m.mean,
                    n: m.n,
                    n_finite: m.n_finite,
                    quantiles,
                };
                (k.clone(), m)
            })
            .collect(),
        n: c.n,
    }
}

fn cell(c: SCell) -> CellSummary {
    CellSummary {
        cell: c.cell,
        controller: c.controller,
        coords: c.coords,
        diverged: c.diverged,
        diverged_ci95: c.diverged_ci95,
        diverged_frac: c.diverged_frac,
        metrics: c
            .metrics
            .into_iter()
            .map(|(k, m)| {
                let quantiles = m
                    .quantiles
                    .into_iter()
                    .map(|q| Quantile {
                        p: q.p,
                        value: q.value,
                        lo: q.lo,
                        hi: q.hi,
                    })
                    .collect();
                let m = MetricSummary {
                    max: m.max,
                    mean: m.mean,
                    n: m.n,
                    n_finite: m.n_finite,
                    quantiles,
                };
                (k, m)
            })
            .collect(),
        n: c.n,
    }
}

fn s_interval(i: &Interval) -> SInterval {
    SInterval {
        value: i.value,
        lo: i.lo,
        hi: i.hi,
    }
}

fn interval(i: SInterval) -> Interval {
    Interval {
        value: i.value,
        lo: i.lo,
        hi: i.hi,
    }
}

/// Writes `agg`, the aggregates of `study`'s runs, to `w`.
pub fn write(study: &Study, agg: &Aggregates, w: impl std::io::Write) -> serde_json::Result<()> {
    let saved = Saved {
        version: VERSION,
        study: study.name.clone(),
        cells: agg.cells.iter().map(s_cell).collect(),
        controllers: agg.controllers.iter().map(s_cell).collect(),
        filtering: agg
            .filtering
            .iter()
            .map(|f| SFilter {
                controller: f.controller.clone(),
                cell: f.cell,
                split: f.split.name().to_string(),
                key: f.key.clone(),
                n_in: f.n_in,
                n_out: f.n_out,
                d: f.d,
                p: f.p,
            })
            .collect(),
        sensitivity: agg
            .sensitivity
            .iter()
            .map(|r| SRow {
                controller: r.controller.clone(),
                cell: r.cell,
                output: r.output.to_string(),
                key: r.key.clone(),
                first: r.first.as_ref().map(s_interval),
                total: r.total.as_ref().map(s_interval),
                replicates: r.replicates,
                status: match r.status {
                    Status::Ok => "ok",
                    Status::Constant => "constant",
                    Status::Undefined(_) => "undefined",
                }
                .to_string(),
                missing: match r.status {
                    Status::Undefined(k) => k,
                    _ => 0,
                },
                mean: r.mean,
            })
            .collect(),
        worst: agg
            .worst
            .iter()
            .map(|w| SWorst {
                controller: w.controller.clone(),
                rank: w.rank,
                instance: w.instance,
                cell: w.cell,
                sample: w.sample,
                diverged_at: w.diverged_at,
                ub: w.ub,
                run: METRICS
                    .iter()
                    .map(|d| (d.name.to_string(), d.get(&w.run)))
                    .collect(),
            })
            .collect(),
        dists: agg
            .dists
            .iter()
            .map(|d| SDist {
                metric: d.metric.to_string(),
                controller: d.controller.clone(),
                n: d.n,
                n_values: d.n_values,
                positive_range: d.positive_range,
                exact: d.exact.clone(),
                buckets: d.buckets.clone(),
            })
            .collect(),
    };
    serde_json::to_writer(w, &saved)
}

/// Reads the aggregates saved at `path` for `study`, checked to be its own.
pub fn read(path: &Path, study: &Study) -> Result<Aggregates, LoadError> {
    let bad = |msg: String| LoadError::Bad(path.to_path_buf(), msg);
    let f = super::folder::open_regular(path).map_err(|e| LoadError::Io(path.to_path_buf(), e))?;
    let s: Saved = serde_json::from_reader(std::io::BufReader::new(f)).map_err(|e| {
        bad(format!(
            "not aggregates mc-study wrote: {}",
            super::error::json_error(&e)
        ))
    })?;
    if s.version != VERSION {
        return Err(bad(format!(
            "saved in format version {}, but this mc-study reads version {VERSION}: rerun the study with this version",
            s.version
        )));
    }
    let names: Vec<&str> = study.controllers.iter().map(|c| c.name()).collect();
    let nc = names.len() as u64;
    if s.study != study.name
        || s.cells.len() as u64 != study.n_cells() * nc
        || s.controllers
            .iter()
            .map(|c| c.controller.as_str())
            .ne(names.iter().copied())
        || s.controllers
            .iter()
            .any(|c| c.n != study.samples * study.n_cells())
    {
        return Err(bad(format!(
            "does not match study.toml: expected the aggregates of study `{}` ({} cells, controllers {names:?})",
            study.name,
            study.n_cells()
        )));
    }
    let name_of = |list: &[&'static str], x: &str, what: &str| {
        list.iter()
            .copied()
            .find(|n| *n == x)
            .ok_or_else(|| bad(format!("`{x}` is not {what} (expected one of {list:?})")))
    };
    let outputs: Vec<&'static str> = OUTPUTS.iter().copied().chain([BOUNDED]).collect();
    let metrics: Vec<&'static str> = METRICS.iter().map(|d| d.name).collect();
    let mut agg = Aggregates {
        cells: s.cells.into_iter().map(cell).collect(),
        controllers: s.controllers.into_iter().map(cell).collect(),
        filtering: Vec::new(),
        sensitivity: Vec::new(),
        worst: Vec::new(),
        dists: Vec::new(),
    };
    for f in s.filtering {
        let split = match f.split.as_str() {
            x if x == Split::Diverged.name() => Split::Diverged,
            x if x == Split::AboveThreshold.name() => Split::AboveThreshold,
            x => return Err(bad(format!("`{x}` is not a filtering split"))),
        };
        agg.filtering.push(Filter {
            controller: f.controller,
            cell: f.cell,
            split,
            key: f.key,
            n_in: f.n_in,
            n_out: f.n_out,
            d: f.d,
            p: f.p,
        });
    }
    for r in s.sensitivity {
        let status = match r.status.as_str() {
            "ok" => Status::Ok,
            "constant" => Status::Constant,
            "undefined" => Status::Undefined(r.missing),
            x => return Err(bad(format!("`{x}` is not a sensitivity status"))),
        };
        agg.sensitivity.push(Row {
            controller: r.controller,
            cell: r.cell,
            output: name_of(&outputs, &r.output, "a sensitivity output")?,
            key: r.key,
            first: r.first.map(interval),
            total: r.total.map(interval),
            replicates: r.replicates,
            status,
            mean: r.mean,
        });
    }
    for w in s.worst {
        let mut run = Metrics::default();
        for (k, x) in &w.run {
            let d = METRICS
                .iter()
                .find(|d| d.name == k)
                .ok_or_else(|| bad(format!("`{k}` is not a metric")))?;
            d.set(&mut run, *x);
        }
        agg.worst.push(WorstRun {
            controller: w.controller,
            rank: w.rank,
            instance: w.instance,
            cell: w.cell,
            sample: w.sample,
            diverged_at: w.diverged_at,
            ub: w.ub,
            run,
        });
    }
    for d in s.dists {
        agg.dists.push(Distribution {
            metric: name_of(&metrics, &d.metric, "a metric")?,
            controller: d.controller,
            n: d.n,
            n_values: d.n_values,
            positive_range: d.positive_range,
            exact: d.exact,
            buckets: d.buckets,
        });
    }
    check(&agg, study).map_err(bad)?;
    Ok(agg)
}

/// Why `agg`, read back, cannot be the aggregates of `study`'s runs, if it cannot: every
/// cell and controller once, in order, with the study's coordinates; counts within the
/// runs; fractions and their intervals in [0, 1]; every aggregated metric, its quantiles
/// non-negative, ordered and inside their intervals; the worst runs, distributions,
/// filtering and sensitivity rows naming a controller and cell of the study.
/// Why `c`, one summary of `n` runs read back, is not possible, if it is not.
fn check_summary(c: &CellSummary, n: u64, what: &str) -> Result<(), String> {
    let unit = |x: f64| (0.0..=1.0).contains(&x);
    let at = || format!("{what} ({} on cell {})", c.controller, c.cell);
    if c.n != n || c.diverged > c.n {
        return Err(format!(
            "{}: {} runs, {} diverged, where the study has {n} runs",
            at(),
            c.n,
            c.diverged
        ));
    }
    let frac = if n > 0 {
        c.diverged as f64 / n as f64
    } else {
        0.0
    };
    let (lo, hi) = c.diverged_ci95;
    if (c.diverged_frac - frac).abs() > 1e-12 || !(unit(lo) && unit(hi) && lo <= frac && frac <= hi)
    {
        return Err(format!(
            "{}: a failure fraction {} [{lo}, {hi}] that is not {} of {n} runs",
            at(),
            c.diverged_frac,
            c.diverged
        ));
    }
    let want = crate::model::metrics::aggregated();
    if c.metrics.len() != want.len() || c.metrics.iter().zip(&want).any(|((k, _), d)| k != d.name) {
        return Err(format!(
            "{}: not the aggregated metrics of this version",
            at()
        ));
    }
    for (k, m) in &c.metrics {
        let bad = |why: &str| format!("{}: metric {k}: {why}", at());
        let nonneg = |x: Option<f64>| x.is_none_or(|x| x >= 0.0);
        // The mean of the bounded runs is at most their maximum.
        let mean_le_max = match (m.mean, m.max) {
            (Some(mean), Some(max)) => mean <= max * (1.0 + 1e-12),
            _ => true,
        };
        if m.n != c.n || m.n_finite > m.n || !nonneg(m.max) || !nonneg(m.mean) || !mean_le_max {
            return Err(bad("counts or values that are not possible"));
        }
        if m.quantiles.len() > QUANTILES.len() {
            return Err(bad("more quantiles than this version computes"));
        }
        let mut last = 0.0;
        for (q, (p, _)) in m.quantiles.iter().zip(QUANTILES) {
            let inside = q.lo.is_none_or(|lo| lo >= 0.0 && lo <= q.value)
                && q.hi.is_none_or(|hi| hi >= q.value);
            if q.p != p || !(q.value >= last) || !inside {
                return Err(bad(
                    "quantiles that are negative, out of order or outside their intervals",
                ));
            }
            last = q.value;
        }
    }
    Ok(())
}

fn check(agg: &Aggregates, study: &Study) -> Result<(), String> {
    let names: Vec<&str> = study.controllers.iter().map(|c| c.name()).collect();
    let per_cell = study.samples;
    let unit = |x: f64| (0.0..=1.0).contains(&x);
    let summary = check_summary;

    let nc = names.len();
    for (i, c) in agg.cells.iter().enumerate() {
        let (cell, k) = ((i / nc) as u64, i % nc);
        if c.cell != cell || c.controller != names[k] {
            return Err(format!(
                "cell entry {i} is {} on cell {}, where cell {cell} of {} comes with {}",
                c.controller,
                c.cell,
                names[k],
                study.n_cells()
            ));
        }
        let coords = study.cell_values(cell);
        if c.coords.len() != study.sweep.len()
            || c.coords
                .iter()
                .zip(study.sweep.iter().zip(&coords))
                .any(|((k, v), (a, x))| *k != a.key || v != x)
        {
            return Err(format!("cell {cell}: its coordinates are not the study's"));
        }
        summary(c, per_cell, "cell")?;
    }
    for c in &agg.controllers {
        summary(c, per_cell * study.n_cells(), "controller summary")?;
    }
    let known = |controller: &str, cell: u64, what: &str| {
        if names.contains(&controller) && cell < study.n_cells() {
            Ok(())
        } else {
            Err(format!(
                "{what} of `{controller}` on cell {cell}: not a controller and cell of this study"
            ))
        }
    };
    for w in &agg.worst {
        known(&w.controller, w.cell, "a worst run")?;
        let ok = w.sample < study.samples
            && w.instance < study.n_instances()
            && w.diverged_at
                .is_none_or(|t| (0.0..=study.nominal.get(crate::study::P::DURATION)).contains(&t))
            && w.ub.is_none_or(|u| u >= 0.0);
        if !ok {
            return Err(format!(
                "worst run {} of {}: values that are not possible",
                w.rank, w.controller
            ));
        }
    }
    for d in &agg.dists {
        if !names.contains(&d.controller.as_str()) || d.n_values > d.n {
            return Err(format!(
                "the distribution of {} for `{}`: not possible",
                d.metric, d.controller
            ));
        }
    }
    for f in &agg.filtering {
        known(&f.controller, f.cell, "a filtering row")?;
        if f.d.is_some_and(|x| !unit(x)) || f.p.is_some_and(|x| !unit(x)) {
            return Err(format!(
                "a filtering row of `{}`: a statistic outside [0, 1]",
                f.controller
            ));
        }
    }
    for r in &agg.sensitivity {
        known(&r.controller, r.cell, "a sensitivity row")?;
    }
    Ok(())
}
