//! Executing a planned run: chunk by chunk through `engine::repeats` and the chosen
//! engine, each finished chunk checkpointed; on a stop request (Ctrl-C) after the running
//! chunk, the aggregates of what finished are saved and the resume command returned; at
//! the end the results folder (or a shard's) is written atomically and the report drawn.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use anyhow::Result;

use super::checkpoint::Partial;
use super::cli::RunArgs;
use super::plan::{Plan, plan, resume_command};
use super::progress::Progress;
use crate::analysis::stream::controller_summaries;
use crate::engine::Batch;
use crate::engine::repeats::Repeats;
use crate::results::write;
use crate::study::jobs::Instances;

/// How a run ended.
#[derive(Debug)]
pub enum Outcome {
    /// The results (or shard) folder is complete.
    Done { out: PathBuf },
    /// Stopped on request after a chunk; `resume` continues it.
    Interrupted { resume: String },
}

/// Plans and runs `args`. `stop` is polled after each chunk.
pub fn execute(args: &RunArgs, stop: &AtomicBool) -> Result<Outcome> {
    let p = plan(args, &|k| std::env::var(k).ok())?;
    run_plan(args, p, stop)
}

fn now_unix_s() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

/// Where the runs are after every chunk is saved, for the error of a failed final write.
const ALL_SAVED: &str = "every run is saved in the checkpoint";

fn run_plan(args: &RunArgs, p: Plan, stop: &AtomicBool) -> Result<Outcome> {
    let s = &p.study;
    let nc = s.controllers.len() as u64;
    let partial = Partial::open(
        &p.out,
        s,
        args.common.resume,
        args.common.force,
        args.chunk,
        p.default_chunk,
        &p.engine.record(),
        &|rec| super::plan::resume_command_on(args, rec),
    )?;
    let chunks = super::checkpoint::deal(p.instances, partial.chunk);
    announce(&p);
    // Which chunks the checkpoint holds, looked up once (this process holds the lock).
    let saved: Vec<bool> = (0..chunks.len()).map(|c| partial.done(c)).collect();
    let saved_instances: u64 = chunks
        .iter()
        .zip(&saved)
        .filter(|(_, d)| **d)
        .map(|(inst, _)| inst.len)
        .sum();
    let left = p.instances.len - saved_instances;
    if args.common.resume {
        check_saved(&p, &partial, &chunks, &saved, saved_instances)?;
    }
    let started = now_unix_s();
    let progress = Progress::new(
        p.instances.len * nc,
        s.steps_per_job(),
        (left * nc) as f64 * crate::engine::repeats::integrated_share(s),
    );
    let t0 = Instant::now();
    let mut done_jobs = 0u64;
    // Integrated by this process (the rest were resumed or copied by engine::repeats).
    let mut ran_jobs = 0u64;
    let mut repeats = Repeats::dealt(s, p.instances, chunks.len() as u64);
    for (c, inst) in chunks.iter().enumerate() {
        if !saved[c] {
            let list: Vec<u64> = inst.iter().collect();
            match run_chunk(
                args,
                &p,
                &partial,
                &mut repeats,
                c,
                &list,
                done_jobs,
                &progress,
            ) {
                Ok(n) => ran_jobs += n,
                Err(e) => {
                    // Nothing half-written: a checkpoint with no finished chunk goes too.
                    if !partial.any_saved() {
                        partial.remove();
                    }
                    return Err(e);
                }
            }
            repeats.chunk_done(c);
        }
        done_jobs += inst.len * nc;
        progress
            .skipped
            .store(done_jobs - ran_jobs, Ordering::Relaxed);
        progress.tick(done_jobs);
        if !saved[c] && stop.load(Ordering::SeqCst) && c + 1 < chunks.len() {
            progress.finish();
            let resume = interrupted(args, &p, &partial, &chunks, c)?;
            return Ok(Outcome::Interrupted { resume });
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    progress.finish();
    let rate = (ran_jobs.max(1) * s.steps_per_job()) as f64 / wall.max(1e-9);
    let info = p
        .engine
        .run_info(started, wall, rate, repeats.copied, args.instances);
    finish(args, &p, partial, chunks.len(), info, wall, rate)?;
    Ok(Outcome::Done { out: p.out })
}

/// What the run is, on the console.
fn announce(p: &Plan) {
    let s = &p.study;
    crate::note!(
        "running {}: {} instances × {} controllers = {} runs of {} steps on {}",
        s.name,
        s.n_instances(),
        s.controllers.len(),
        s.n_jobs(),
        s.steps_per_job(),
        p.engine.describe()
    );
    if let Some(n) = s.sampling_note() {
        crate::note!("note: {n}");
    }
    for n in s.inert_notes() {
        crate::note!("note: {n}");
    }
}

/// `--resume`: every saved chunk (those `saved` marks, `saved_instances` in all) is read
/// and checked now, before the rest is integrated, so an edited chunk or chunk size is
/// found before hours of work, not after.
fn check_saved(
    p: &Plan,
    partial: &Partial,
    chunks: &[crate::study::jobs::Instances],
    saved: &[bool],
    saved_instances: u64,
) -> Result<()> {
    use crate::analysis::stream::RunSource;
    let s = &p.study;
    let nc = s.controllers.len() as u64;
    partial.check_sums(saved)?;
    partial
        .saved_runs(s, chunks)
        .pass(true, &mut |_, _| {})
        .map_err(|e| {
            anyhow::anyhow!(
                "--resume: the checkpoint's saved runs are not this run's ({e}); pass --force to start over"
            )
        })?;
    let n_saved = saved.iter().filter(|d| **d).count();
    crate::note!(
        "resuming from {}: {n_saved} of {} chunks ({} of {} runs) are saved; integrating the other {}",
        partial.dir.display(),
        chunks.len(),
        saved_instances * nc,
        p.instances.len * nc,
        chunks.len() - n_saved
    );
    Ok(())
}

/// What an error after some chunks are saved adds: where they are and how to go on.
fn resume_hint(
    args: &RunArgs,
    partial: &Partial,
    e: anyhow::Error,
    kept: &str,
    verb: &str,
) -> anyhow::Error {
    anyhow::anyhow!(
        "{e:#}\n{kept} {}; once the cause is fixed, {verb} with\n  {}",
        partial.dir.display(),
        resume_command(args)
    )
}

/// Integrates chunk `c` (its instances `list`; `base` runs done before it) and saves it
/// in the checkpoint; returns the runs integrated (not copied by `engine::repeats`).
#[allow(clippy::too_many_arguments)]
fn run_chunk(
    args: &RunArgs,
    p: &Plan,
    partial: &Partial,
    repeats: &mut Repeats,
    c: usize,
    list: &[u64],
    base: u64,
    progress: &Progress,
) -> Result<u64> {
    let s = &p.study;
    let mut ran_jobs = 0;
    let cj = s.jobs_of(list);
    let m: Result<Vec<crate::model::Metrics>> = repeats.run(s, &cj, |todo| {
        ran_jobs += todo.len() as u64;
        // In batches of a bounded size, so a chunk's memory is its runs' metrics
        // and one batch's specifications, whatever the chunk's size.
        let mut got = Vec::with_capacity(todo.len());
        for part in todo.chunks(p.engine.batch_jobs()) {
            let batch = Batch::of(s, part)?;
            let at = base + got.len() as u64;
            got.extend(p.engine.run(&batch, &|d| progress.tick(at + d))?);
        }
        Ok(got)
    });
    let m = m?;
    if let Err(e) = partial.write(c, s, list, &m) {
        if !partial.any_saved() {
            return Err(e.into());
        }
        return Err(resume_hint(
            args,
            partial,
            e.into(),
            "the chunks finished before are saved in",
            "continue",
        ));
    }
    Ok(ran_jobs)
}

/// Writes the results folder (or the shard's) from the checkpoint's chunks, and the
/// report; the checkpoint goes once they are written.
fn finish(
    args: &RunArgs,
    p: &Plan,
    partial: Partial,
    n_chunks: usize,
    info: write::RunInfo,
    wall: f64,
    rate: f64,
) -> Result<()> {
    let s = &p.study;
    let nc = s.controllers.len() as u64;
    // The chunks, read back in instance order as the folder is written (never held whole).
    let runs = partial.runs(s, p.instances, n_chunks);
    if let Some((k, n)) = p.shard {
        write::write_shard(&p.out, s, (k, n), &runs, &info, args.common.force)
            .map_err(|e| resume_hint(args, &partial, e.into(), ALL_SAVED, "finish"))?;
        partial.remove();
        crate::note!(
            "shard {k} of {n}: {} runs in {wall:.2} s ({rate:.3e} instance-steps/s){}; merge the shards with `mc-study merge DIR... --out DIR`",
            p.instances.len * nc,
            super::peak_memory_note()
        );
        return Ok(());
    }
    // Every run is integrated and checkpointed: a failure to write the folder (a full disk)
    // loses nothing, and says how to finish.
    let derive =
        |agg: &crate::analysis::stream::Aggregates| super::derive(s, &p.engine, &agg.worst);
    let agg = write::write_all(&p.out, s, &runs, derive, &info, args.common.force)
        .map_err(|e| resume_hint(args, &partial, e.into(), ALL_SAVED, "finish"))?;
    partial.remove();
    let (n_runs, div) = agg.runs();
    // The report is built from the saved folder and these aggregates of its runs, exactly
    // as `mc-study report` rebuilds it.
    let report = super::report_held(&p.out, Some(agg)).map_err(|e| {
        anyhow::anyhow!(
            "the results are saved in {}, but the report failed: {e:#}",
            p.out.display()
        )
    })?;
    crate::note!("report: {}", report.display());
    crate::note!(
        "done in {wall:.2} s ({rate:.3e} instance-steps/s); {div} of {n_runs} runs diverged{}",
        super::peak_memory_note()
    );
    Ok(())
}

/// After chunk `c`: saves and prints the per-controller aggregates of the finished chunks
/// and returns the command that resumes.
fn interrupted(
    args: &RunArgs,
    p: &Plan,
    partial: &Partial,
    chunks: &[Instances],
    c: usize,
) -> Result<String> {
    let s = &p.study;
    let saved = partial.saved_runs(s, chunks);
    let finished: u64 = saved.parts.iter().map(|(_, i)| i.len).sum();
    let summ = controller_summaries(s, &saved)?;
    partial.write_summary(&serde_json::json!({
        "study": s.name,
        "finished_instances": finished,
        "of_instances": p.instances.len,
        "controllers": summ,
    }))?;
    for c in &summ {
        let p95 = c
            .metric("ub")
            .quantile("p95")
            .map_or_else(|| "–".into(), |q| format!("{:.4}", q.value));
        crate::note!(
            "  so far, {}: {} runs, {:.1} % diverged, ub p95 {p95} rad",
            c.controller,
            c.n,
            100.0 * c.diverged_frac
        );
    }
    let again = resume_command(args);
    crate::note!(
        "interrupted: {} of {} chunks are saved in {}; continue with\n  {again}",
        c + 1,
        chunks.len(),
        partial.dir.display()
    );
    Ok(again)
}
