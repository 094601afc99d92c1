//! mc-study: Monte Carlo robustness studies of a delayed two-link arm under the
//! predictor-based ADRC of Castañeda, Luviano-Juárez et al. (CEP 78, 2018) and its two
//! baselines.
//!
//! Data flows one way, and each module imports only those before it:
//!
//! - [`model`]: one instance (arm, delay line, references, controllers, metrics), f64/f32;
//! - [`study`]: study file (raw TOML → validated `Study`) → cells, instances, jobs, shards;
//! - [`engine`]: a job list ([`engine::Batch`]) integrated on the CPU (rayon, float64) or
//!   the GPU (wgpu, float32), and the comparison of the two;
//! - [`analysis`]: what the runs mean: aggregates, statistics, the linear loop's
//!   stability, and the search and subset-simulation algorithms; computes, never draws;
//! - [`results`]: the results folder written and read back (tables, manifest, the saved
//!   stability);
//! - [`report`]: `report.md`, charts and the stability folder, drawn from saved data;
//! - [`run`]: the commands' work: planning and executing a run (progress, Ctrl-C,
//!   checkpoints, shards), merging, verifying, one traced run, benchmarks, worst-case
//!   search and failure probabilities.
//!
//! [`rng`] (Philox4x32-10) is shared by `model` and `study`. `tests/it/layering.rs`
//! checks this order.

// `!(x <= limit)` is deliberate throughout: it is also true for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

/// `eprintln!` that never panics: a message that cannot be written (standard error closed,
/// or a full disk behind `2> file`) is dropped rather than ending the command.
#[macro_export]
macro_rules! note {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($t)*);
    }};
}

pub mod analysis;
pub mod engine;
pub mod model;
pub mod report;
pub mod results;
pub mod rng;
pub mod run;
pub mod study;

/// The commit this binary was built from.
pub const GIT_COMMIT: &str = env!("MC_STUDY_GIT_COMMIT");
