//! The results folder, the one format between a run and everything after it: `write`
//! fills one (or a shard's) atomically, `read` loads one back and checks it against its
//! `study.toml`; `folder` marks and locks the folders the tool writes. Columns are named by the metric registry (`model::metrics::METRICS`) and
//! read by name.

pub mod columnar;
pub mod columns;
pub mod compare;
pub mod error;
pub mod folder;
pub mod margin;
pub mod read;
pub mod rows;
pub mod saved;
pub mod search;
pub mod trace;
pub mod tune;
pub mod write;

pub use crate::analysis::stability::{ControllerStability, LinearStability};

/// The file that holds the run's [`LinearStability`].
pub const LINEAR_STABILITY: &str = "linear_stability.json";
