//! Writes a results folder: `instances.csv`, `cells.csv`, `summary.json`,
//! `manifest.json`, `linear_stability.json` and `study.toml`, or a shard's folder, each
//! filled in a temporary sibling and renamed into place.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::Serialize;

use super::columns::{value_cells, value_columns};
pub use super::folder::Kind;
use super::rows::{Copying, Format, RowWriter, Tables};
use super::saved::AGGREGATES;
use super::{LINEAR_STABILITY, LinearStability};
use crate::analysis::aggregate::CellSummary;
use crate::analysis::stats::QUANTILES;
use crate::analysis::stream::{Aggregates, RunSource, aggregate};
use crate::analysis::worst::WorstRun;
use crate::model::metrics::aggregated;
use crate::model::{Metrics, TraceRow};
use crate::study::Study;

fn opt(x: Option<f64>) -> String {
    x.map(|v| v.to_string()).unwrap_or_default()
}

/// What a finished run knows about itself, for the manifest.
#[derive(Clone, Debug, Serialize)]
pub struct RunInfo {
    pub tool: String,
    pub version: String,
    pub git_commit: String,
    pub backend: String,
    pub threads: usize,
    pub precision: String,
    pub started_unix_s: u64,
    pub wall_s: f64,
    /// Integrated runs' plant steps per second of wall time.
    pub instance_steps_per_s: f64,
    /// Runs copied from an equal run rather than integrated (`engine::repeats`).
    pub copied_runs: u64,
    /// The machines that integrated the runs (one; a merge's distinct shard machines).
    pub machines: Vec<Machine>,
    /// The form of the per-run table the folder keeps (`--instances`).
    pub table: Format,
}

/// The machine a run ran on, as far as the program can tell.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Machine {
    /// The CPU's model name (Linux: `/proc/cpuinfo`; `null` where unknown).
    pub cpu: Option<String>,
    /// Logical CPUs the process may use.
    pub logical_cpus: usize,
    pub os: String,
    pub arch: String,
    /// The GPU adapter, where the GPU engine ran.
    pub adapter: Option<String>,
}

impl Machine {
    /// This machine, with the GPU engine's `adapter` if it ran.
    pub fn here(adapter: Option<String>) -> Machine {
        let cpu = std::fs::read_to_string("/proc/cpuinfo").ok().and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        });
        Machine {
            cpu,
            logical_cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
            os: std::env::consts::OS.to_string(),
            arch: std::env::consts::ARCH.to_string(),
            adapter,
        }
    }
}

/// `unix_s` as an RFC 3339 UTC time, `2026-12-15T18:35:08Z`.
pub fn rfc3339(unix_s: u64) -> String {
    humantime::format_rfc3339_seconds(
        std::time::UNIX_EPOCH + std::time::Duration::from_secs(unix_s),
    )
    .to_string()
}

/// Writes the rows of `instances` (in order; `metrics` holds their runs, instance-major).
pub fn write_instances(
    study: &Study,
    instances: &[u64],
    metrics: &[Metrics],
    w: impl Write + Send,
) -> std::io::Result<()> {
    let mut w = RowWriter::new(study, Format::Csv, w)?;
    let nc = study.controllers.len();
    for (k, &i) in instances.iter().enumerate() {
        w.write(i, &metrics[k * nc..(k + 1) * nc])?;
    }
    w.finish().map(|_| ())
}

/// The leading columns of the per-controller, per-cell analysis tables (`filtering.csv`,
/// `sensitivity.csv`): `controller`, `cell`, then each swept key.
fn controller_cell_head(study: &Study) -> Vec<String> {
    ["controller", "cell"]
        .map(String::from)
        .into_iter()
        .chain(study.sweep.iter().map(|a| a.key.clone()))
        .collect()
}

/// Those columns' cells for `controller` in `cell`.
fn controller_cell_row(study: &Study, controller: &str, cell: u64) -> Vec<String> {
    [controller.to_string(), cell.to_string()]
        .into_iter()
        .chain(study.cell_values(cell).iter().map(|x| x.to_string()))
        .collect()
}

/// The Monte Carlo filtering table (`analysis::filtering`): one row per controller, cell,
/// split and drawn key.
pub const FILTERING: &str = "filtering.csv";

fn write_filtering(
    study: &Study,
    rows: &[crate::analysis::filtering::Filter],
    w: impl Write,
) -> std::io::Result<()> {
    let mut w = csv::Writer::from_writer(w);
    let mut head = controller_cell_head(study);
    head.extend(["split", "key", "n_in", "n_out", "ks_d", "p_value"].map(String::from));
    w.write_record(&head)?;
    for r in rows {
        let mut row = controller_cell_row(study, &r.controller, r.cell);
        row.extend([
            r.split.name().to_string(),
            r.key.clone(),
            r.n_in.to_string(),
            r.n_out.to_string(),
            opt(r.d),
            opt(r.p),
        ]);
        w.write_record(&row)?;
    }
    w.flush()
}

/// The sensitivity table of a `[sensitivity]` study (`analysis::sensitivity`): one row
/// per controller, cell, output and drawn key.
pub const SENSITIVITY: &str = "sensitivity.csv";

fn write_sensitivity(
    study: &Study,
    rows: &[crate::analysis::sensitivity::Row],
    w: impl Write,
) -> std::io::Result<()> {
    let mut w = csv::Writer::from_writer(w);
    let mut head = controller_cell_head(study);
    head.extend(
        [
            "output",
            "key",
            "first",
            "first_lo",
            "first_hi",
            "total",
            "total_lo",
            "total_hi",
            "replicates",
            "base",
            "status",
            "output_mean",
        ]
        .map(String::from),
    );
    w.write_record(&head)?;
    let base = study.sensitivity.map_or(0, |d| d.base);
    for r in rows {
        let mut row = controller_cell_row(study, &r.controller, r.cell);
        row.extend([r.output.to_string(), r.key.clone()]);
        for x in [r.first, r.total] {
            row.push(opt(x.map(|x| x.value)));
            row.push(opt(x.map(|x| x.lo)));
            row.push(opt(x.map(|x| x.hi)));
        }
        row.extend([
            r.replicates.to_string(),
            base.to_string(),
            r.status.name().to_string(),
            opt(r.mean),
        ]);
        w.write_record(&row)?;
    }
    w.flush()
}

fn write_cells(study: &Study, cells: &[CellSummary], w: impl Write) -> std::io::Result<()> {
    let mut w = csv::Writer::from_writer(w);
    let mut head: Vec<String> = vec!["cell".into()];
    head.extend(study.sweep.iter().map(|a| a.key.clone()));
    for s in [
        "controller",
        "n",
        "diverged",
        "diverged_frac",
        "diverged_lo",
        "diverged_hi",
    ] {
        head.push(s.into());
    }
    for m in aggregated().iter().map(|d| d.name) {
        head.push(format!("{m}_n_finite"));
        head.push(format!("{m}_mean"));
        for (_, q) in QUANTILES {
            head.push(format!("{m}_{q}"));
            head.push(format!("{m}_{q}_lo"));
            head.push(format!("{m}_{q}_hi"));
        }
        head.push(format!("{m}_max"));
    }
    w.write_record(&head)?;
    for c in cells {
        let mut row = vec![c.cell.to_string()];
        row.extend(c.coords.iter().map(|(_, x)| x.to_string()));
        row.extend([
            c.controller.clone(),
            c.n.to_string(),
            c.diverged.to_string(),
            c.diverged_frac.to_string(),
            c.diverged_ci95.0.to_string(),
            c.diverged_ci95.1.to_string(),
        ]);
        for (_, s) in &c.metrics {
            row.push(s.n_finite.to_string());
            row.push(opt(s.mean));
            for i in 0..QUANTILES.len() {
                let q = s.quantiles.get(i);
                row.push(opt(q.map(|q| q.value)));
                row.push(opt(q.and_then(|q| q.lo)));
                row.push(opt(q.and_then(|q| q.hi)));
            }
            row.push(opt(s.max));
        }
        w.write_record(&row)?;
    }
    w.flush()
}

/// Error writing results.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    #[error(transparent)]
    Folder(#[from] super::folder::FolderError),
    /// Reading the runs back (a checkpoint's chunks, the shards).
    #[error(transparent)]
    Load(#[from] super::error::LoadError),
    /// Tracing the worst runs again.
    #[error(transparent)]
    Derive(anyhow::Error),
    #[error("cannot write results to {path}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

pub(crate) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> WriteError + '_ {
    move |source| WriteError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Refuses to write `out` as a folder of `kind` where it exists, unless `force` and it is
/// such a folder the tool wrote (checked before simulating; `folder::check_replace`).
pub fn check_out(out: &Path, force: bool, kind: Kind) -> Result<(), WriteError> {
    Ok(super::folder::check_replace(out, force, &[kind])?)
}

/// Fills a temporary sibling folder with `fill`, then renames it into place, so a failure
/// leaves either the old folder or the complete new one, never a half-written one.
pub fn atomic_dir<T>(
    out: &Path,
    force: bool,
    kind: Kind,
    fill: impl FnOnce(&Path) -> Result<T, WriteError>,
) -> Result<T, WriteError> {
    check_out(out, force, kind)?;
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(io(parent))?;
    let base = out
        .file_name()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| "results".into());
    let tmp = parent.join(format!(".{base}.tmp-{}", std::process::id()));
    // What a killed writer of this output left (the caller holds its lock): its staging
    // folder, and the folder it was replacing once the output is in place again.
    let mut stale = vec![format!(".{base}.tmp-")];
    if out.exists() {
        stale.push(format!(".{base}.old-"));
    }
    super::folder::remove_stale(parent, &stale);
    let result = (|| {
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
        }
        std::fs::create_dir(&tmp).map_err(io(&tmp))?;
        super::folder::mark(&tmp, kind).map_err(io(&tmp))?;
        fill(&tmp)
    })();
    let value = match result {
        Ok(v) => v,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(e);
        }
    };
    if out.exists() {
        let old = parent.join(format!(".{base}.old-{}", std::process::id()));
        std::fs::rename(out, &old).map_err(io(out))?;
        if let Err(e) = std::fs::rename(&tmp, out) {
            let _ = std::fs::rename(&old, out);
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(io(out)(e));
        }
        let _ = std::fs::remove_dir_all(&old);
    } else if let Err(e) = std::fs::rename(&tmp, out) {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(io(out)(e));
    }
    Ok(value)
}

/// Replaces the report of the results folder `dir` (`report.md`, `report.html` and
/// `charts/`): `fill`
/// writes them into a temporary folder inside `dir`, and only then are they moved into
/// place, so a report that fails leaves the old one whole. Only a folder the tool wrote
/// is touched (the caller holds its lock). Returns the path of `report.md`.
pub fn replace_report(
    dir: &Path,
    fill: impl FnOnce(&Path) -> Result<(), String>,
) -> anyhow::Result<PathBuf> {
    use super::folder::{FolderError, kind_of};
    if kind_of(dir) != Some(Kind::Results) {
        return Err(FolderError::NotOurs(dir.to_path_buf()).into());
    }
    let tmp = dir.join(format!(".report.tmp-{}", std::process::id()));
    let old = dir.join(format!(".charts.old-{}", std::process::id()));
    let mut stale = vec![".report.tmp-".to_string()];
    if dir.join("charts").is_dir() {
        stale.push(".charts.old-".into());
    }
    super::folder::remove_stale(dir, &stale);
    let ctx = |p: &Path| format!("cannot write the report in {}", p.display());
    let staged = (|| -> anyhow::Result<()> {
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).with_context(|| ctx(&tmp))?;
        }
        std::fs::create_dir(&tmp).with_context(|| ctx(&tmp))?;
        // Marked, so that the next report removes it if this process is killed.
        super::folder::mark(&tmp, Kind::Results).with_context(|| ctx(&tmp))?;
        fill(&tmp).map_err(anyhow::Error::msg)
    })();
    if let Err(e) = staged {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    let charts = dir.join("charts");
    let swap = (|| -> anyhow::Result<()> {
        if charts.exists() {
            std::fs::rename(&charts, &old).with_context(|| ctx(&charts))?;
        }
        std::fs::rename(tmp.join("charts"), &charts).with_context(|| ctx(&charts))?;
        std::fs::rename(tmp.join("report.html"), dir.join("report.html"))
            .with_context(|| ctx(dir))?;
        std::fs::rename(tmp.join("report.md"), dir.join("report.md")).with_context(|| ctx(dir))
    })();
    if swap.is_err() && !charts.exists() && old.exists() {
        let _ = std::fs::rename(&old, &charts);
    }
    let _ = std::fs::remove_dir_all(&old);
    let _ = std::fs::remove_dir_all(&tmp);
    swap?;
    Ok(dir.join("report.md"))
}

fn create(dir: &Path, name: &str) -> Result<std::io::BufWriter<std::fs::File>, WriteError> {
    let p = dir.join(name);
    std::fs::File::create(&p)
        .map(std::io::BufWriter::new)
        .map_err(io(&p))
}

/// Writes `v` as pretty JSON, streamed (no intermediate `serde_json::Value`).
fn write_json(dir: &Path, name: &str, v: &impl Serialize) -> Result<(), WriteError> {
    let mut f = create(dir, name)?;
    serde_json::to_writer_pretty(&mut f, v).map_err(|e| io(dir)(e.into()))?;
    f.flush().map_err(io(dir))
}

/// The manifest `m` of a folder staged in `tmp` with the CRC-32 of the file that keeps its
/// runs ([`kept_checksum`]): its per-run table, or `aggregates.json` without one. A value
/// edited or a bit flipped in it is then found when the folder is read (the Parquet writer
/// stores no page checksums, and a plausible number in a CSV row passes every check).
fn with_checksum(
    mut m: serde_json::Value,
    tmp: &Path,
    run: &RunInfo,
) -> Result<serde_json::Value, WriteError> {
    let (key, file) = kept_checksum(run.table);
    let p = tmp.join(file);
    m[key] = file_crc32(&p).map_err(io(&p))?.into();
    Ok(m)
}

/// The manifest's key for the CRC-32 of the file that keeps a folder's runs in `form`, and
/// that file: `instances_crc32` of its table, or `aggregates_crc32` of `aggregates.json`.
pub fn kept_checksum(form: Format) -> (&'static str, &'static str) {
    match form.file() {
        Some(f) => ("instances_crc32", f),
        None => ("aggregates_crc32", AGGREGATES),
    }
}

/// The CRC-32 of the file at `path`, read in pieces.
pub fn file_crc32(path: &Path) -> std::io::Result<u32> {
    use std::io::Read;
    let mut f = super::folder::open_regular(path)?;
    let mut h = crc32fast::Hasher::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            return Ok(h.finalize());
        }
        h.update(&buf[..n]);
    }
}

fn manifest(study: &Study, run: &RunInfo) -> serde_json::Value {
    serde_json::json!({
            "tool": run.tool,
            "version": run.version,
            "git_commit": run.git_commit,
            "backend": run.backend,
            "precision": run.precision,
            "threads": run.threads,
            "seed": study.seed,
            "cells": study.n_cells(),
            "samples_per_cell": study.samples,
            "instances": study.n_instances(),
            "controllers": study.controllers.iter().map(|c| c.name()).collect::<Vec<_>>(),
            "jobs": study.n_jobs(),
            "steps_per_job": study.steps_per_job(),
            "started": rfc3339(run.started_unix_s),
            "started_unix_s": run.started_unix_s,
            "wall_s": run.wall_s,
            "instance_steps_per_s": run.instance_steps_per_s,
            "copied_runs": run.copied_runs,
            "machines": run.machines,
            "instances_table": run.table.file(),
            "study_file": study.path,
            "study_resolved": study.resolved,
    })
}

/// What a run computes beyond its runs' metrics and saves for the report: the linear
/// loop's stability, and the traces of each controller's worst run.
pub struct Derived {
    pub linear: LinearStability,
    /// Per controller (by name), the trace of its worst run (`analysis::worst`).
    pub worst_traces: Vec<(String, Vec<TraceRow>)>,
}

/// The folder of the worst runs' traces, and a controller's file in it.
pub const WORST_DIR: &str = "worst";
pub fn worst_trace_file(controller: &str) -> String {
    format!("{WORST_DIR}/{controller}.csv")
}

/// The command that replays instance `i` with `controller` of a run on `backend` (as the
/// manifest names it), run in the results folder (its `study.toml` is the study as run),
/// so the same wherever the folder is.
pub fn replay_command(instance: u64, controller: &str, backend: &str) -> String {
    let flags = if backend.starts_with("gpu") {
        " --backend gpu"
    } else {
        ""
    };
    format!(
        "mc-study sim study.toml --instance {instance} --controller {controller}{flags} --trace {controller}_{instance}.csv"
    )
}

/// `worst_runs.csv`: each controller's worst runs with their cell, draws and replay command.
fn write_worst(
    study: &Study,
    worst: &[WorstRun],
    backend: &str,
    w: impl Write,
) -> std::io::Result<()> {
    let mut w = csv::Writer::from_writer(w);
    let mut head: Vec<String> = ["controller", "rank", "instance", "cell", "sample"]
        .map(String::from)
        .to_vec();
    head.extend(value_columns(study));
    head.extend(["diverged_at", "ub", "replay"].map(String::from));
    w.write_record(&head)?;
    for r in worst {
        let mut row = vec![
            r.controller.clone(),
            r.rank.to_string(),
            r.instance.to_string(),
            r.cell.to_string(),
            r.sample.to_string(),
        ];
        row.extend(value_cells(study, r.cell, r.sample));
        row.push(opt(r.diverged_at));
        row.push(opt(r.ub));
        row.push(replay_command(r.instance, &r.controller, backend));
        w.write_record(&row)?;
    }
    w.flush()
}

/// Writes `src`'s rows to `dir`'s per-run table in `format` (none for
/// [`Format::None`]) as a pass reads them, copied as read (the same writer made them:
/// checkpoint chunks, shards), with `pass` doing the reading (and whatever else it does
/// with the runs) through the [`Copying`] source it is given.
fn write_rows<T>(
    study: &Study,
    dir: &Path,
    format: Format,
    src: &Tables,
    pass: impl FnOnce(&Copying) -> Result<T, WriteError>,
) -> Result<T, WriteError> {
    let Some(name) = format.file() else {
        let mut sink = |_: &[csv::StringRecord]| {};
        return pass(&Copying {
            tables: src,
            rows: std::cell::RefCell::new(&mut sink),
        });
    };
    let p = dir.join(name);
    let mut w = RowWriter::new(study, format, create(dir, name)?).map_err(io(&p))?;
    let mut failed = None;
    let mut sink = |rows: &[csv::StringRecord]| {
        if failed.is_none()
            && let Err(e) = w.copy(rows)
        {
            failed = Some(e);
        }
    };
    let copying = Copying {
        tables: src,
        rows: std::cell::RefCell::new(&mut sink),
    };
    let value = pass(&copying)?;
    if let Some(e) = failed {
        return Err(io(&p)(e));
    }
    w.finish().map_err(io(&p))?.flush().map_err(io(&p))?;
    Ok(value)
}

/// Writes every table of a finished study atomically (see [`atomic_dir`]): its runs from
/// `src` (every instance, in order), read in passes and never held whole, and what
/// `derive` makes from their aggregates. Returns the aggregates, for the report.
pub fn write_all(
    out: &Path,
    study: &Study,
    src: &Tables,
    derive: impl FnOnce(&Aggregates) -> anyhow::Result<Derived>,
    run: &RunInfo,
    force: bool,
) -> Result<Aggregates, WriteError> {
    atomic_dir(out, force, Kind::Results, |tmp| {
        let agg = write_rows(study, tmp, run.table, src, |c| {
            Ok(aggregate(study, c, |_, _| {})?)
        })?;
        if run.table == Format::None {
            let p = tmp.join(AGGREGATES);
            let mut f = create(tmp, AGGREGATES)?;
            crate::results::saved::write(study, &agg, &mut f).map_err(|e| io(&p)(e.into()))?;
            f.flush().map_err(io(&p))?;
        }
        let derived = derive(&agg).map_err(WriteError::Derive)?;
        write_worst(
            study,
            &agg.worst,
            &run.backend,
            create(tmp, "worst_runs.csv")?,
        )
        .map_err(io(&tmp.join("worst_runs.csv")))?;
        let wd = tmp.join(WORST_DIR);
        std::fs::create_dir(&wd).map_err(io(&wd))?;
        for (c, rows) in &derived.worst_traces {
            let p = tmp.join(worst_trace_file(c));
            crate::results::trace::write(&p, rows).map_err(io(&p))?;
        }
        write_json(
            tmp,
            LINEAR_STABILITY,
            &serde_json::to_value(&derived.linear).map_err(|e| io(tmp)(e.into()))?,
        )?;
        write_cells(study, &agg.cells, create(tmp, "cells.csv")?)
            .map_err(io(&tmp.join("cells.csv")))?;
        // Streamed from the summaries (a serde_json::Value of 100 000 cells took 2 GB).
        #[derive(Serialize)]
        struct Summary<'a> {
            cells: &'a [CellSummary],
            controllers: &'a [CellSummary],
            study: &'a str,
        }
        write_json(
            tmp,
            "summary.json",
            &Summary {
                cells: &agg.cells,
                controllers: &agg.controllers,
                study: &study.name,
            },
        )?;
        write_filtering(study, &agg.filtering, create(tmp, FILTERING)?)
            .map_err(io(&tmp.join(FILTERING)))?;
        if study.sensitivity.is_some() {
            write_sensitivity(study, &agg.sensitivity, create(tmp, SENSITIVITY)?)
                .map_err(io(&tmp.join(SENSITIVITY)))?;
        }
        write_json(
            tmp,
            "manifest.json",
            &with_checksum(manifest(study, run), tmp, run)?,
        )?;
        let mut f = create(tmp, "study.toml")?;
        f.write_all(study.resolved.as_bytes()).map_err(io(tmp))?;
        f.flush().map_err(io(tmp))?;
        Ok(agg)
    })
}

/// Writes one shard's folder: its rows of `instances.csv` from `src` (the shard's
/// instances, in order), the manifest (with the shard) and the resolved study; `mc-study
/// merge` assembles the shards.
pub fn write_shard(
    out: &Path,
    study: &Study,
    shard: (u64, u64),
    src: &Tables,
    run: &RunInfo,
    force: bool,
) -> Result<(), WriteError> {
    atomic_dir(out, force, Kind::Shard, |tmp| {
        write_rows(study, tmp, run.table, src, |c| {
            Ok(c.pass(true, &mut |_, _| {})?)
        })?;
        let inst = study.shard_instances(shard.0, shard.1);
        let mut m = manifest(study, run);
        m["shard"] =
            serde_json::json!({ "index": shard.0, "count": shard.1, "instances": inst.len });
        write_json(tmp, "manifest.json", &with_checksum(m, tmp, run)?)?;
        let mut f = create(tmp, "study.toml")?;
        f.write_all(study.resolved.as_bytes()).map_err(io(tmp))?;
        f.flush().map_err(io(tmp))
    })
}
