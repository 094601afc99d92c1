//! What every section of report.md reads (the results folder, its study and cells) and
//! writes into (the charts folder and the list of figures).

use std::path::{Path, PathBuf};

use crate::analysis::aggregate::CellSummary;
use crate::report::format::coord;
use crate::results::read::Results;
use crate::study::Study;

/// A figure: its title and its PNG (an SVG beside it).
pub(super) type Fig = (String, PathBuf);

/// The page being built.
pub(super) struct Page<'a> {
    pub res: &'a Results,
    pub s: &'a Study,
    pub cells: &'a [CellSummary],
    /// The folder the page is written into.
    pub dir: &'a Path,
    /// `dir/charts`.
    pub charts: PathBuf,
    /// Every figure drawn so far, in the order the Charts section lists them.
    pub figs: Vec<Fig>,
}

/// A cell's swept values as `key = value, …` (empty without a sweep).
pub(super) fn cell_label(s: &Study, cell: u64) -> String {
    s.sweep
        .iter()
        .zip(s.cell_values(cell))
        .map(|(a, v)| format!("{} = {}", a.key, coord(v)))
        .collect::<Vec<_>>()
        .join(", ")
}
