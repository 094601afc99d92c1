//! Engines that integrate many instances: `cpu` (rayon, float64, the reference).

pub mod cpu;
pub mod gpu;
pub mod lanes;
pub mod layout;
pub mod repeats;
pub mod verify;

/// Errors an engine can report.
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    #[error("cannot start a pool of {threads} threads: {msg}")]
    Threads { threads: usize, msg: String },
    #[error(transparent)]
    Gpu(#[from] gpu::GpuError),
    #[error("the reference trajectory cannot be built: {0}")]
    Reference(#[from] crate::model::reference::RefError),
}
