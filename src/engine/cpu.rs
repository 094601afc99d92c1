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
            let groups = (range.end - range.start).div_ceil(LANES as u64);
            let per_group: Vec<Vec<Metrics>> = (0..groups)
                .into_par_iter()
                .map(|g| {
                    let a = range.start + g * LANES as u64;
                    let b = (a + LANES as u64).min(range.end);
                    let specs: Vec<_> = (a..b).map(spec).collect();
                    let m = lanes::run(study.backlash, &specs, &sim, table64);
                    progress(done.fetch_add(b - a, Ordering::Relaxed) + (b - a));
                    m
                })
                .collect();
            per_group.into_iter().flatten().collect()
        } else {
            range
                .into_par_iter()
                .map(|j| {
                    let m = simulate::<T>(&spec(j), &sim, &table, None);
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1);
                    m
                })
                .collect()
        }
    }))
}
