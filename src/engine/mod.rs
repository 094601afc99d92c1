//! Engines that integrate many runs: `cpu` (rayon over `lanes`, the float64 lockstep
//! kernel: the reference) and `gpu` (wgpu, float32 WGSL, structs in `layout`). Both take a
//! [`Batch`], the job list as a value. `step` is the exact float32 twin of the GPU's
//! shader; `repeats` integrates runs that repeat only once. `analysis::verify` compares
//! the two engines' results.

pub mod cpu;
pub mod gpu;
pub mod lanes;
pub mod layout;
pub mod pack;
pub mod repeats;
pub mod step;

use crate::model::{InstanceSpec, RefTable, SimConfig};
use crate::study::Study;

/// Errors an engine can report.
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    #[error("cannot start a pool of {threads} threads: {msg}")]
    Threads { threads: usize, msg: String },
    #[error(transparent)]
    Gpu(#[from] GpuError),
    #[error("the reference trajectory cannot be built: {0}")]
    Reference(#[from] crate::model::reference::RefError),
}

/// Why the GPU engine cannot run.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error("no GPU adapter found{}; run with --backend cpu", if .0.is_empty() { String::new() } else { format!(" matching `{}` (available: {})", .0, .1) })]
    NoAdapter(String, String),
    #[error("cannot open the GPU device `{0}`: {1}")]
    Device(String, String),
    #[error("the GPU engine does not model {0} yet; run with --backend cpu")]
    Unsupported(String),
    #[error("{0}; run with --backend cpu")]
    Limit(String),
    #[error("reading results back from the GPU failed: {0}")]
    Readback(String),
}

/// The runs to integrate, each fully specified, with what they share: the integration
/// grid, the transmission and the reference table. Results come back in `specs` order.
pub struct Batch {
    pub specs: Vec<InstanceSpec>,
    pub backlash: bool,
    pub sim: SimConfig,
    /// Shared with every other batch of the study (built once).
    pub table: std::sync::Arc<RefTable<f64>>,
}

impl Batch {
    /// The listed jobs of `study`, their specs built in parallel (rayon's pool).
    pub fn of(study: &Study, jobs: &[u64]) -> Result<Batch, EngineError> {
        use rayon::prelude::*;
        Ok(Batch {
            specs: jobs.par_iter().map(|&j| study.job_spec(j)).collect(),
            ..Self::empty(study)?
        })
    }
    /// Every job of `study`, in job order.
    pub fn all(study: &Study) -> Result<Batch, EngineError> {
        let jobs: Vec<u64> = (0..study.n_jobs()).collect();
        Self::of(study, &jobs)
    }
    /// Explicit specs on `study`'s grid and reference (one `sim` instance, a bench).
    pub fn with_specs(study: &Study, specs: Vec<InstanceSpec>) -> Result<Batch, EngineError> {
        Ok(Batch {
            specs,
            ..Self::empty(study)?
        })
    }
    fn empty(study: &Study) -> Result<Batch, EngineError> {
        Ok(Batch {
            specs: Vec::new(),
            backlash: study.backlash,
            sim: study.sim_config(),
            table: study.shared_reference_table()?,
        })
    }
}
