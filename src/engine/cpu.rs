//! The CPU reference engine: every (instance, controller) job of a study integrated in
//! float64 on a rayon pool. Jobs are independent and deterministic, and results are
//! collected in job order, so the output is identical for any number of threads.

use std::sync::atomic::{AtomicU64, Ordering};

use rayon::prelude::*;

use super::EngineError;
use super::lanes::{self, LANES};
use crate::model::{Metrics, Real, RefTable, simulate};
use crate::study::Study;

/// Runs jobs `range` (job `j` = instance `j / C`, controller `j % C`) of the study on
/// `threads` threads (0: all cores). `progress(done)` is called as jobs finish.
pub fn run<T: Real>(
    study: &Study,
    range: std::ops::Range<u64>,
    threads: usize,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<Vec<Metrics>, EngineError> {
    let jobs: Vec<u64> = range.collect();
    run_jobs::<T>(study, &jobs, threads, progress)
}

/// As [`run`], for an explicit list of jobs (a shard's), results in the list's order.
pub fn run_jobs<T: Real>(
    study: &Study,
    jobs: &[u64],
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
    let spec = |j: u64| study.spec(j / nc, study.controllers[(j % nc) as usize]);
    Ok(pool.install(|| {
        if let Some(table64) = (&table as &dyn std::any::Any).downcast_ref::<RefTable<f64>>() {
            // float64: groups of LANES consecutive jobs in lockstep.
            let per_group: Vec<Vec<Metrics>> = jobs
                .par_chunks(LANES)
                .map(|g| {
                    let specs: Vec<_> = g.iter().map(|&j| spec(j)).collect();
                    let m = lanes::run(study.backlash, &specs, &sim, table64);
                    let k = g.len() as u64;
                    progress(done.fetch_add(k, Ordering::Relaxed) + k);
                    m
                })
                .collect();
            per_group.into_iter().flatten().collect()
        } else {
            jobs.par_iter()
                .map(|&j| {
                    let m = simulate::<T>(&spec(j), &sim, &table, None);
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1);
                    m
                })
                .collect()
        }
    }))
}
