//! Runs that repeat: where a swept axis does not act on a controller (`study::inert`),
//! its cells hold the same runs (common random numbers), so each is integrated once and
//! copied. A job is copied only from a job whose [`InstanceSpec`] is equal to its own,
//! and both engines are deterministic functions of the spec, so the copy is the run bit
//! for bit (`tests/it/engine_checks.rs` checks the table against integrating every job).
//!
//! [`InstanceSpec`]: crate::model::InstanceSpec

use std::collections::HashMap;

use crate::model::Metrics;
use crate::study::Study;
use crate::study::jobs::Instances;

/// The job that `job` repeats: the same instance with the coordinate of every swept axis
/// that does not act on its controller set to the axis's first value. `job` itself where
/// no axis is inert for its controller.
pub fn canonical_job(s: &Study, job: u64) -> u64 {
    let jb = s.job(job);
    let c = s.controllers[jb.controller];
    let (cell, sample) = (s.cell_of(jb.instance), s.sample_of(jb.instance));
    let mut coords = s.cell_coords(cell);
    for (a, x) in s.sweep.iter().zip(coords.iter_mut()) {
        if s.inert(a.def, c).is_some() {
            *x = 0;
        }
    }
    s.job_id(s.cell_at(&coords) * s.samples + sample, jb.controller)
}

/// The share of a whole study's runs that are integrated rather than copied: per
/// controller, one cell in the product of the sizes of the swept axes that do not act on
/// it (exact where the specs along such an axis are equal, as they are except for keys a
/// double integrator ignores but its spec still holds). For the progress line's ETA.
pub fn integrated_share(s: &Study) -> f64 {
    let per: f64 = s
        .controllers
        .iter()
        .map(|&c| {
            let idle: usize = s
                .sweep
                .iter()
                .filter(|a| s.inert(a.def, c).is_some())
                .map(|a| a.values.len())
                .product();
            1.0 / idle.max(1) as f64
        })
        .sum();
    per / s.controllers.len().max(1) as f64
}

/// Runs kept at most for later chunks to copy (about 200 bytes each): beyond, a job whose
/// run is not kept is integrated again (the same run: only the time differs).
pub const KEEP_MAX: usize = 1 << 17;

/// The runs integrated so far that later jobs may repeat, across the chunks of one run.
pub struct Repeats {
    /// Per controller of the study: whether a swept axis is inert for it.
    idle_axis: Vec<bool>,
    /// Each kept run, under its canonical job, with the last chunk that may copy it.
    kept: HashMap<u64, (Metrics, usize)>,
    /// The run's instances and how many chunks they are dealt to (`run::checkpoint::deal`),
    /// to tell when no later chunk can copy a kept run.
    dealt: Option<(Instances, u64)>,
    /// Jobs copied rather than integrated, so far.
    pub copied: u64,
}

impl Repeats {
    pub fn new(s: &Study) -> Self {
        let idle_axis = s
            .controllers
            .iter()
            .map(|&c| s.sweep.iter().any(|a| s.inert(a.def, c).is_some()))
            .collect();
        Repeats {
            idle_axis,
            kept: HashMap::new(),
            dealt: None,
            copied: 0,
        }
    }

    /// For a run of `instances` dealt round-robin to `chunks` chunks, run in order: a
    /// kept run is let go once the last chunk that may copy it is done ([`Self::chunk_done`]).
    pub fn dealt(s: &Study, instances: Instances, chunks: u64) -> Self {
        Repeats {
            dealt: Some((instances, chunks)),
            ..Repeats::new(s)
        }
    }

    /// The last chunk holding a job that repeats canonical job `k` (the last chunk where
    /// the layout is unknown).
    fn last_chunk(&self, s: &Study, k: u64) -> usize {
        let Some((inst, n)) = self.dealt else {
            return usize::MAX;
        };
        let jb = s.job(k);
        let c = s.controllers[jb.controller];
        let (cell, sample) = (s.cell_of(jb.instance), s.sample_of(jb.instance));
        let mut coords = s.cell_coords(cell);
        // Every cell that differs from the canonical one only along axes inert for `c`.
        let idle: Vec<usize> = (0..s.sweep.len())
            .filter(|&a| s.inert(s.sweep[a].def, c).is_some())
            .collect();
        let mut last = 0u64;
        let sizes: Vec<usize> = idle.iter().map(|&a| s.sweep[a].values.len()).collect();
        let total: usize = sizes.iter().product();
        for mut m in 0..total {
            for (&a, &len) in idle.iter().zip(&sizes) {
                coords[a] = m % len;
                m /= len;
            }
            if let Some(q) = inst.position(s.cell_at(&coords) * s.samples + sample) {
                last = last.max(q % n);
            }
        }
        last as usize
    }

    /// Runs kept for later chunks now.
    pub fn kept(&self) -> usize {
        self.kept.len()
    }

    /// Chunk `c` is done: the runs no later chunk can copy are let go.
    pub fn chunk_done(&mut self, c: usize) {
        self.kept.retain(|_, (_, last)| *last > c);
    }

    /// The metrics of `jobs`, in order: `integrate` runs the jobs it is given (in order)
    /// and the others are copied from equal runs, earlier or in this call.
    pub fn run<E>(
        &mut self,
        s: &Study,
        jobs: &[u64],
        integrate: impl FnOnce(&[u64]) -> Result<Vec<Metrics>, E>,
    ) -> Result<Vec<Metrics>, E> {
        if !self.idle_axis.contains(&true) {
            return integrate(jobs);
        }
        let spec = |j: u64| s.job_spec(j);
        enum Src {
            Run(usize),
            Kept(u64),
        }
        let mut todo: Vec<u64> = Vec::new();
        // Canonical job → its index in `todo`, for the runs to keep after this call.
        let mut keep: HashMap<u64, usize> = HashMap::new();
        let mut src = Vec::with_capacity(jobs.len());
        for &j in jobs {
            if !self.idle_axis[s.job(j).controller] {
                src.push(Src::Run(todo.len()));
                todo.push(j);
                continue;
            }
            // `j` is its own canonical job (kept for the jobs that repeat it), or repeats
            // `k` if their specs are equal (they may not be: a double-integrator key that
            // does not act still changes the spec).
            // What is kept under `k` is a run whose spec equals spec(k), so `k` itself may
            // copy it too (it comes after a job that repeats it where chunks are dealt).
            let k = canonical_job(s, j);
            let repeats = k == j || spec(k) == spec(j);
            if repeats && let Some(&t) = keep.get(&k) {
                src.push(Src::Run(t));
            } else if repeats && self.kept.contains_key(&k) {
                src.push(Src::Kept(k));
            } else {
                // Integrated here; kept under `k` if `j` is `k` or repeats it (where `k`
                // itself is not in this run: another shard's, or resumed).
                if repeats {
                    keep.insert(k, todo.len());
                }
                src.push(Src::Run(todo.len()));
                todo.push(j);
            }
        }
        let got = integrate(&todo)?;
        for (k, t) in keep {
            if self.kept.len() < KEEP_MAX && !self.kept.contains_key(&k) {
                let last = self.last_chunk(s, k);
                self.kept.insert(k, (got[t].clone(), last));
            }
        }
        self.copied += (jobs.len() - todo.len()) as u64;
        Ok(src
            .into_iter()
            .map(|x| match x {
                Src::Run(t) => got[t].clone(),
                Src::Kept(k) => self.kept[&k].0.clone(),
            })
            .collect())
    }
}
