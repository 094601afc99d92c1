//! The CPU reference engine: a [`Batch`] integrated in float64 on a rayon pool, in groups
//! of [`lanes::LANES`] runs of one controller kind in lockstep. Runs are independent and
//! deterministic, and results are collected in batch order, so the output is identical for
//! any number of threads.

use std::sync::atomic::{AtomicU64, Ordering};

use rayon::prelude::*;

use super::lanes;
use super::{Batch, EngineError};
use crate::model::InstanceSpec;
use crate::model::Metrics;

/// Runs every job of `batch` on `threads` threads (0: all cores). `progress(done)` is
/// called as groups finish.
pub fn run(
    batch: &Batch,
    threads: usize,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<Vec<Metrics>, EngineError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| EngineError::Threads {
            threads,
            msg: e.to_string(),
        })?;
    let done = AtomicU64::new(0);
    Ok(pool.install(|| {
        let groups = lanes::groups(&batch.specs);
        let per_group: Vec<Vec<Metrics>> = groups
            .par_iter()
            .map(|g| {
                let specs: Vec<&InstanceSpec> = g.iter().map(|&i| &batch.specs[i]).collect();
                let m = lanes::run_group(batch.backlash, &specs, &batch.sim, &batch.table);
                let k = g.len() as u64;
                progress(done.fetch_add(k, Ordering::Relaxed) + k);
                m
            })
            .collect();
        lanes::in_order(batch.specs.len(), &groups, per_group)
    }))
}
