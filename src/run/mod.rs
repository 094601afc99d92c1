//! The commands' work, as a library: `execute` runs a study (plan, chunks, progress,
//! Ctrl-C, checkpoints in `checkpoint`, shards from `plan`), `merge` assembles shards,
//! `verify` runs both engines on the same jobs, `sim` one traced run, `bench` the engines'
//! speed, `stability` the linear-loop analysis of a study, `search` the worst-case search
//! and the subset simulation of `mc-study search` and `mc-study rare`. `cli` is the command line's grammar;
//! `main.rs` only parses it and calls these.

pub mod bench;
pub mod checkpoint;
pub mod cli;
pub mod compare;
pub mod execute;
pub mod margin;
pub mod merge;
pub mod plan;
pub mod progress;
pub mod rounds;
pub mod search;
pub mod sim;
pub mod stability;
pub mod tune;
pub mod verify;

use crate::engine::{Batch, cpu, gpu};
use crate::model::Metrics;
use crate::results::write::RunInfo;

/// Which engine integrates the runs (also the CLI's `--backend`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// The float64 reference engine on a rayon thread pool.
    Cpu,
    /// The float32 WGSL engine on any wgpu adapter (a software one such as lavapipe too).
    Gpu,
    /// A hardware GPU adapter if there is one, else the CPU engine.
    Auto,
}

/// The engine a run uses, opened.
pub enum Engine {
    Cpu { threads: usize },
    Gpu(Box<gpu::Gpu>),
}

impl Engine {
    /// Integrates `batch` on this engine; `progress(done)` as runs finish.
    pub fn run(
        &self,
        batch: &Batch,
        progress: &(dyn Fn(u64) + Sync),
    ) -> anyhow::Result<Vec<Metrics>> {
        Ok(match self {
            Engine::Cpu { threads } => cpu::run(batch, *threads, progress)?,
            Engine::Gpu(g) => g.run(batch, progress)?,
        })
    }
    /// Jobs at most in one batch a run hands it: on the CPU engine 2^14 (some 30 MB of
    /// specifications), on the GPU engine four of its dispatch batches (`gpu::BATCH_MAX`),
    /// so it can prepare each next one while the GPU runs the current one.
    pub fn batch_jobs(&self) -> usize {
        match self {
            Engine::Cpu { .. } => 1 << 14,
            Engine::Gpu(_) => 4 * gpu::BATCH_MAX,
        }
    }
    /// How the manifest and the progress line name it.
    pub fn describe(&self) -> String {
        match self {
            Engine::Cpu { threads } => format!("the CPU engine ({threads} threads)"),
            Engine::Gpu(g) => format!("the GPU engine on {}", g.adapter),
        }
    }
    /// What a checkpoint records of the engine, since its precision is part of the results:
    /// `cpu float64`, or `gpu float32 <adapter>` (another adapter's float32 arithmetic may
    /// round differently).
    pub fn record(&self) -> String {
        match self {
            Engine::Cpu { .. } => "cpu float64".into(),
            Engine::Gpu(g) => format!("gpu float32 {}", g.adapter),
        }
    }
    /// A hardware GPU (not a software rasterizer).
    pub fn hardware_gpu(&self) -> bool {
        matches!(self, Engine::Gpu(g) if !g.software)
    }
    /// The manifest's description of a run on this engine.
    pub fn run_info(
        &self,
        started_unix_s: u64,
        wall_s: f64,
        rate: f64,
        copied: u64,
        table: crate::results::rows::Format,
    ) -> RunInfo {
        let (backend, threads, precision) = match self {
            Engine::Cpu { threads } => ("cpu".to_string(), *threads, "f64"),
            Engine::Gpu(g) => (format!("gpu: {}", g.adapter), 1, "f32"),
        };
        RunInfo {
            tool: "mc-study".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            git_commit: crate::GIT_COMMIT.into(),
            backend,
            threads,
            precision: precision.into(),
            started_unix_s,
            wall_s,
            instance_steps_per_s: rate,
            copied_runs: copied,
            table,
            machines: vec![crate::results::write::Machine::here(match self {
                Engine::Cpu { .. } => None,
                Engine::Gpu(g) => Some(g.adapter.clone()),
            })],
        }
    }
}

/// This process's peak resident memory so far, in MiB (Linux and other Unix: the
/// high-water mark `getrusage` keeps).
pub fn peak_memory_mib() -> Option<f64> {
    #[cfg(unix)]
    {
        // SAFETY: getrusage with a valid pointer to a zeroed local struct.
        let mut u: libc::rusage = unsafe { std::mem::zeroed() };
        if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } == 0 {
            // ru_maxrss is in KiB on Linux (bytes on macOS).
            let kib = if cfg!(target_os = "macos") {
                u.ru_maxrss as f64 / 1024.0
            } else {
                u.ru_maxrss as f64
            };
            return Some(kib / 1024.0);
        }
    }
    None
}

/// `; peak memory N MiB` for the closing line of a run, where it is known.
pub fn peak_memory_note() -> String {
    peak_memory_mib().map_or_else(String::new, |m| format!("; peak memory {m:.0} MiB"))
}

/// Worker threads at most per logical CPU: beyond it a thread only waits its turn (the
/// CPU engine is compute-bound), and rayon would start every one asked for.
pub const THREADS_PER_CPU: usize = 4;

/// Cores to use for `threads` (0: all), at most [`THREADS_PER_CPU`] per logical CPU (with a
/// note where `--threads` asked for more).
pub fn threads(threads: usize) -> usize {
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    let cap = THREADS_PER_CPU * cpus;
    if threads == 0 {
        cpus
    } else if threads > cap {
        crate::note!(
            "note: --threads {threads} is more than {THREADS_PER_CPU} per logical CPU ({cpus} here): using {cap}"
        );
        cap
    } else {
        threads
    }
}

/// `mc-study report DIR`: loads the saved results folder and draws `report.md` and
/// `charts/` from it; returns the report's path.
pub fn report(dir: &std::path::Path) -> anyhow::Result<std::path::PathBuf> {
    if !dir.is_dir() {
        // Says what is wrong with it, before a lock file is made beside it.
        crate::results::read::load(dir)?;
    }
    let _lock = crate::results::folder::Lock::take(dir)?;
    report_held(dir, None)
}

/// [`report`] by a process that already holds `dir`'s lock (a run, a merge), with the
/// aggregates of its runs where it has just made them (else they are made in passes over
/// its `instances.csv`).
pub fn report_held(
    dir: &std::path::Path,
    agg: Option<crate::analysis::stream::Aggregates>,
) -> anyhow::Result<std::path::PathBuf> {
    let res = crate::results::read::load_with(dir, agg)?;
    crate::report::page::generate(&res).map_err(anyhow::Error::msg)
}

/// Rows at most in each saved trace of a worst run (one every so many samples).
pub const WORST_TRACE_ROWS: usize = 400;

impl Engine {
    /// One run on this engine, with its trace (one row every `every` samples) if `traced`.
    pub fn run_one(
        &self,
        s: &crate::study::Study,
        spec: crate::model::InstanceSpec,
        traced: bool,
        every: u64,
    ) -> anyhow::Result<(Metrics, Vec<crate::model::TraceRow>)> {
        let batch = Batch::with_specs(s, vec![spec])?;
        match self {
            Engine::Cpu { .. } => {
                let mut rows = Vec::new();
                let m = crate::model::simulate::<f64>(
                    &batch.specs[0],
                    &batch.sim,
                    &batch.table,
                    traced.then_some(&mut rows),
                );
                let ts = s.nominal.get(crate::study::P::TS);
                rows.retain(|r| ((r.t / ts).round() as u64).is_multiple_of(every));
                Ok((m, rows))
            }
            Engine::Gpu(g) => {
                let (mut m, mut tr) =
                    g.run_traced(&batch, &|_| {}, usize::from(traced), every as usize)?;
                Ok((m.remove(0), tr.pop().unwrap_or_default()))
            }
        }
    }
}

/// What a finished run saves beside its metrics: the linear loop's stability, and the
/// trace of each controller's worst run (of `worst`, each controller's worst first),
/// integrated again on `engine` (it must give the very row of `instances.csv`; a difference
/// is reported).
pub fn derive(
    s: &crate::study::Study,
    engine: &Engine,
    worst: &[crate::analysis::worst::WorstRun],
) -> anyhow::Result<crate::results::write::Derived> {
    let linear = crate::analysis::stability::LinearStability::of(s).map_err(anyhow::Error::msg)?;
    let mut worst_traces = Vec::new();
    for w in worst.iter().filter(|w| w.rank == 1) {
        let kind = crate::model::ControllerKind::from_name(&w.controller)
            .expect("a controller of the study");
        // Every sample, then one every so many, so a run that diverged early keeps detail.
        let (m, mut rows) = engine.run_one(s, s.spec(w.instance, kind), true, 1)?;
        let every = rows.len().div_ceil(WORST_TRACE_ROWS).max(1);
        let ts = s.nominal.get(crate::study::P::TS);
        rows.retain(|r| ((r.t / ts).round() as usize).is_multiple_of(every));
        if m != w.run {
            crate::note!(
                "warning: the replay of instance {} with {} differs from its row",
                w.instance,
                w.controller
            );
        }
        worst_traces.push((w.controller.clone(), rows));
    }
    Ok(crate::results::write::Derived {
        linear,
        worst_traces,
    })
}
