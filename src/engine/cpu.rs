//! The CPU reference engine: every (instance, controller) job of a study integrated in
//! float64 on a rayon pool. Jobs are independent and deterministic, and results are
//! collected in job order, so the output is identical for any number of threads.

use std::sync::atomic::{AtomicU64, Ordering};

use rayon::prelude::*;

use super::EngineError;
use crate::model::{Metrics, Real, simulate};
use crate::study::Study;

/// Runs jobs `range` (job `j` = instance `j / C`, controller `j % C`) of the study on
/// `threads` threads (0: all cores). `progress(done)` is called as jobs finish.
pub fn run<T: Real>(
    study: &Study,
    range: std::ops::Range<u64>,
    threads: usize,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<Vec<Metrics>, EngineError> {
    let table = study.reference_table::<T>()?;
    let sim = study.sim_config();
    let nc = study.controllers.len() as u64;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| EngineError::Threads {
            threads,
            msg: e.to_string(),
        })?;
    let done = AtomicU64::new(0);
    Ok(pool.install(|| {
        range
            .into_par_iter()
            .map(|j| {
                let spec = study.spec(j / nc, study.controllers[(j % nc) as usize]);
                let m = simulate::<T>(&spec, &sim, &table, None);
                progress(done.fetch_add(1, Ordering::Relaxed) + 1);
                m
            })
            .collect()
    }))
}
