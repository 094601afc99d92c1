//! Aggregates of runs: per sweep cell and controller, and per controller over the study.
//! The aggregated metrics are the registry's (`model::metrics::aggregated`).

use serde::Serialize;

use super::stats::{self, MetricSummary};
use crate::model::Metrics;
use crate::model::metrics::aggregated;

/// Aggregates of one cell × controller.
#[derive(Clone, Debug, Serialize)]
/// Fields in alphabetical order: as JSON, every object's keys are (docs/outputs.md).
pub struct CellSummary {
    pub cell: u64,
    pub controller: String,
    #[serde(serialize_with = "stats::ser_named")]
    pub coords: Vec<(String, f64)>,
    pub diverged: u64,
    pub diverged_ci95: (f64, f64),
    pub diverged_frac: f64,
    #[serde(serialize_with = "stats::ser_named")]
    pub metrics: Vec<(String, MetricSummary)>,
    pub n: u64,
}

impl CellSummary {
    /// The summary of `controller` in `cell` at `coords`: `n` runs, `diverged` of them
    /// diverged (their fraction with its 95 % Clopper–Pearson interval), and the metrics'.
    pub fn new(
        cell: u64,
        coords: Vec<(String, f64)>,
        controller: &str,
        n: u64,
        diverged: u64,
        metrics: Vec<(String, MetricSummary)>,
    ) -> Self {
        CellSummary {
            cell,
            coords,
            controller: controller.to_string(),
            n,
            diverged,
            diverged_frac: if n > 0 {
                diverged as f64 / n as f64
            } else {
                0.0
            },
            diverged_ci95: stats::clopper_pearson(diverged, n, 0.95),
            metrics,
        }
    }

    /// The summary of metric `name` (one of the aggregated metrics).
    pub fn metric(&self, name: &str) -> &MetricSummary {
        &self
            .metrics
            .iter()
            .find(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("{name} is not an aggregated metric"))
            .1
    }
}

/// The summary of `cell` for `controller` among `cells`: a binary search where `cells`
/// are in cell order, as `analysis::stream` makes them (a linear search made the report of
/// a 100 000-cell study quadratic: minutes), and a plain search otherwise.
pub fn find<'a>(cells: &'a [CellSummary], cell: u64, controller: &str) -> Option<&'a CellSummary> {
    let at = cells.partition_point(|x| x.cell < cell);
    cells[at..]
        .iter()
        .take_while(|x| x.cell == cell)
        .find(|x| x.controller == controller)
        .or_else(|| {
            cells
                .iter()
                .find(|x| x.cell == cell && x.controller == controller)
        })
}

pub(crate) fn aggregate<'a>(
    cell: u64,
    coords: Vec<(String, f64)>,
    controller: &str,
    ms: impl Iterator<Item = &'a Metrics>,
) -> CellSummary {
    let ms: Vec<&Metrics> = ms.collect();
    let n = ms.len() as u64;
    let k = ms.iter().filter(|m| m.diverged).count() as u64;
    let metrics = aggregated()
        .into_iter()
        .map(|d| {
            // A diverged run is the worst outcome: +∞ in every quantile (docs/model.md §6).
            let xs = ms.iter().map(|m| if m.diverged { None } else { d.get(m) });
            (d.name.to_string(), stats::summarize_runs(xs))
        })
        .collect();
    CellSummary::new(cell, coords, controller, n, k, metrics)
}
