//! The columns of every per-run table (`instances.csv`, `instances.parquet`, a
//! checkpoint's chunks, `worst_runs.csv`), named by the study and the metric registry.

use crate::model::metrics::METRICS;
use crate::study::Study;

/// The columns of a per-run table.
pub fn header(study: &Study) -> Vec<String> {
    let mut head: Vec<String> = ["instance", "cell", "sample", "controller"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    head.extend(value_columns(study));
    head.extend(METRICS.iter().map(|d| d.name.to_string()));
    head
}

/// The value columns of every per-instance table (`instances.csv`, a checkpoint's chunks,
/// `worst_runs.csv`): each swept key, then each drawn key, by its dotted name; in a
/// `[sensitivity]` study then the run's role in the design ([`DESIGN_COLUMNS`]).
pub(crate) fn value_columns(study: &Study) -> Vec<String> {
    let design = study.sensitivity.map_or(&[][..], |_| &DESIGN_COLUMNS[..]);
    study
        .sweep
        .iter()
        .map(|a| a.key.clone())
        .chain(study.random.iter().map(|r| r.key.clone()))
        .chain(design.iter().map(|c| c.to_string()))
        .collect()
}

/// A `[sensitivity]` run's role: its replicate (0-based), matrix (`A`, `B`, `AB`), the
/// drawn key an `AB` row takes from `B` (empty otherwise), and its row in the matrix.
pub const DESIGN_COLUMNS: [&str; 4] = [
    "design_replicate",
    "design_matrix",
    "design_swapped",
    "design_row",
];

/// Those columns' cells for `cell` and `sample`, as the tables write them (the shortest
/// form that reads back to the same double); `read` checks a table against them.
pub(crate) fn value_cells(study: &Study, cell: u64, sample: u64) -> Vec<String> {
    let mut v: Vec<String> = study
        .cell_values(cell)
        .iter()
        .chain(study.draws(sample).iter())
        .map(|x| x.to_string())
        .collect();
    if let Some(r) = study.design_role(sample) {
        let swapped = match r.matrix {
            crate::study::saltelli::Matrix::AB(i) => study.random[i].key.clone(),
            _ => String::new(),
        };
        v.extend([
            r.replicate.to_string(),
            r.matrix.name().to_string(),
            swapped,
            r.row.to_string(),
        ]);
    }
    v
}
