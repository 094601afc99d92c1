//! Reads a results folder back: the resolved study, the manifest, its per-run table
//! (`instances.csv` or `instances.parquet`, by column name; or, where it keeps none, the
//! saved aggregates) and the saved linear stability, so that `mc-study report` rebuilds the
//! report from saved results without simulating.

use std::path::{Path, PathBuf};

use super::rows::{Format, Tables};
use super::saved::AGGREGATES;
use super::{LINEAR_STABILITY, LinearStability};
use crate::analysis::stream::{Aggregates, aggregate};
use crate::model::TraceRow;
use crate::results::write::worst_trace_file;
use crate::study::jobs::Instances;
use crate::study::{self, Study};

pub use super::error::{LoadError, json_error};

/// What a finished run left behind.
pub struct Results {
    pub dir: PathBuf,
    pub study: Study,
    /// What the report draws from the runs (`analysis::stream`), made in passes over
    /// the per-run table (or read from `aggregates.json` where the folder keeps none).
    pub agg: Aggregates,
    /// The form of the folder's per-run table.
    pub table: Format,
    pub manifest: serde_json::Value,
    pub linear: LinearStability,
    /// Per controller, the trace of its worst run (`worst/<controller>.csv`).
    pub worst_traces: Vec<(String, Vec<TraceRow>)>,
}

fn read(dir: &Path, name: &'static str) -> Result<String, LoadError> {
    let p = dir.join(name);
    if !p.exists() {
        return Err(LoadError::NotResults(dir.to_path_buf(), name));
    }
    // At most what the tool writes there for the largest study it runs (a file of gigabytes
    // in its place would otherwise be read whole).
    let max = if name == LINEAR_STABILITY {
        1 << 29
    } else {
        1 << 26
    };
    crate::results::folder::read_regular(&p, max).map_err(|e| LoadError::Io(p, e))
}

/// What every results or shard folder holds beside its runs: the study as written,
/// parsed, and the manifest.
struct Folder {
    toml: String,
    study: Study,
    manifest: serde_json::Value,
    table: Format,
}

/// The file that holds a folder's runs in `form`: its table, or `aggregates.json` without.
fn kept_file(form: Format) -> &'static str {
    form.file().unwrap_or(AGGREGATES)
}

/// The form of `dir`'s per-run table: which one of `instances.csv`, `instances.parquet`
/// and (no table) `aggregates.json` it holds.
fn table_of(dir: &Path) -> Result<Format, LoadError> {
    let present: Vec<Format> = Format::ALL
        .into_iter()
        .filter(|f| dir.join(kept_file(*f)).is_file())
        .collect();
    match present[..] {
        [f] => Ok(f),
        [] => Err(LoadError::NotResults(
            dir.to_path_buf(),
            "its per-run table (instances.csv or instances.parquet) or, written with --instances none, aggregates.json",
        )),
        _ => Err(LoadError::Bad(
            dir.to_path_buf(),
            format!(
                "holds {}: a folder keeps one (the run wrote one; the others were copied in): remove the others",
                present
                    .iter()
                    .map(|f| kept_file(*f))
                    .collect::<Vec<_>>()
                    .join(" and ")
            ),
        )),
    }
}

fn folder(dir: &Path) -> Result<Folder, LoadError> {
    if !dir.is_dir() {
        return Err(LoadError::Bad(
            dir.to_path_buf(),
            "does not exist (or is not a folder): expected a results folder written by `mc-study run`".into(),
        ));
    }
    let toml = read(dir, "study.toml")?;
    let manifest_text = read(dir, "manifest.json")?;
    let table = table_of(dir)?;
    let study =
        study::validate::from_str(&dir.join("study.toml").display().to_string(), &toml, &[])?;
    let manifest: serde_json::Value = serde_json::from_str(&manifest_text)
        .map_err(|e| LoadError::Bad(dir.join("manifest.json"), json_error(&e)))?;
    check_manifest(dir, &manifest, &toml, &study)?;
    // Written since the table's form became a choice: it names the table the run wrote.
    if let Some(named) = manifest.get("instances_table")
        && named.as_str() != table.file()
    {
        return Err(LoadError::Bad(
            dir.join("manifest.json"),
            format!(
                "names the per-run table {named}, but the folder holds {}: the folder was edited",
                kept_file(table)
            ),
        ));
    }
    // The checksum of the file that keeps the runs (every folder written since it is
    // recorded: a flipped bit or an edited value would otherwise read back as other numbers).
    let (key, file) = crate::results::write::kept_checksum(table);
    let p = dir.join(file);
    let Some(want) = manifest.get(key).and_then(|v| v.as_u64()) else {
        return Err(LoadError::Bad(
            dir.join("manifest.json"),
            format!(
                "records no CRC-32 of {file} (`{key}`): it was edited, or written by an mc-study from before checksums; run the study again"
            ),
        ));
    };
    let got = crate::results::write::file_crc32(&p).map_err(|e| LoadError::Io(p.clone(), e))?;
    if want != u64::from(got) {
        return Err(LoadError::Bad(
            p,
            "its CRC-32 is not the one manifest.json records: the file was damaged or changed after mc-study wrote it; run the study (or this shard) again".into(),
        ));
    }
    Ok(Folder {
        toml,
        study,
        manifest,
        table,
    })
}

/// The manifest has the shape the tool writes, and records the very `study.toml` beside it
/// (the resolved study's text: an edited `study.toml` would relabel the data).
fn check_manifest(
    dir: &Path,
    m: &serde_json::Value,
    toml: &str,
    study: &Study,
) -> Result<(), LoadError> {
    let mpath = dir.join("manifest.json");
    let bad = |msg: String| LoadError::Bad(mpath.clone(), msg);
    let Some(o) = m.as_object() else {
        return Err(bad("expected a JSON object, as mc-study writes it".into()));
    };
    for k in [
        "tool",
        "version",
        "git_commit",
        "backend",
        "precision",
        "study_resolved",
    ] {
        if !o.get(k).is_some_and(|v| v.is_string()) {
            return Err(bad(format!("`{k}` is missing or not a string")));
        }
    }
    for k in [
        "threads",
        "seed",
        "cells",
        "instances",
        "jobs",
        "steps_per_job",
        "copied_runs",
        "started_unix_s",
    ] {
        if !o.get(k).is_some_and(|v| v.is_u64()) {
            return Err(bad(format!("`{k}` is missing or not a whole number")));
        }
    }
    for k in ["wall_s", "instance_steps_per_s"] {
        if !o
            .get(k)
            .and_then(|v| v.as_f64())
            .is_some_and(|x| x.is_finite() && x >= 0.0)
        {
            return Err(bad(format!("`{k}` is missing or not a number ≥ 0")));
        }
    }
    if o["study_resolved"].as_str() != Some(toml) {
        return Err(LoadError::Bad(
            dir.join("study.toml"),
            "differs from the study this folder's runs were made with (manifest.json's study_resolved): it was edited or copied in; restore it".into(),
        ));
    }
    if o["jobs"].as_u64() != Some(study.n_jobs()) || o["seed"].as_u64() != Some(study.seed) {
        return Err(bad("its counts do not match study.toml".into()));
    }
    Ok(())
}

/// Loads `dir`, checking that its per-run table holds exactly the study's runs, in order,
/// and aggregating them in passes over it (never holding them all); or, where the folder
/// keeps no table, reading the aggregates it saved.
pub fn load(dir: &Path) -> Result<Results, LoadError> {
    load_with(dir, None)
}

/// [`load`], with the aggregates of its runs where the caller has just made them from the
/// same runs (a run or a merge, which wrote the folder): no pass over its table.
pub fn load_with(dir: &Path, agg: Option<Aggregates>) -> Result<Results, LoadError> {
    let Folder {
        study,
        manifest,
        table,
        ..
    } = folder(dir)?;
    let lpath = dir.join(LINEAR_STABILITY);
    let linear: LinearStability = serde_json::from_str(&read(dir, LINEAR_STABILITY)?)
        .map_err(|e| LoadError::Bad(lpath.clone(), json_error(&e)))?;
    let names: Vec<&str> = study.controllers.iter().map(|c| c.name()).collect();
    // Each controller's ρ of every cell, or none where the run skipped the analysis.
    let rho_len = if linear.skipped.is_some() {
        0
    } else {
        study.n_cells()
    };
    let got: Vec<&str> = linear
        .controllers
        .iter()
        .map(|c| c.controller.as_str())
        .collect();
    if got != names
        || linear
            .controllers
            .iter()
            .any(|c| c.rho.len() as u64 != rho_len)
    {
        return Err(LoadError::Bad(
            lpath,
            format!(
                "does not match study.toml: expected ρ of {} cells for each of {names:?}",
                study.n_cells()
            ),
        ));
    }
    let agg = match (agg, table.file()) {
        (Some(a), _) => a,
        (None, Some(name)) => {
            let src = Tables::one(&study, dir.join(name), Instances::all(study.n_instances()));
            aggregate(&study, &src, |_, _| {})?
        }
        (None, None) => super::saved::read(&dir.join(AGGREGATES), &study)?,
    };
    let mut worst_traces = Vec::new();
    for c in &study.controllers {
        let p = dir.join(worst_trace_file(c.name()));
        if !p.is_file() {
            return Err(LoadError::NotResults(
                dir.to_path_buf(),
                "a worst run's trace in worst/",
            ));
        }
        let rows = crate::results::trace::read(&p).map_err(|e| LoadError::Bad(p.clone(), e))?;
        worst_traces.push((c.name().to_string(), rows));
    }
    Ok(Results {
        dir: dir.to_path_buf(),
        study,
        agg,
        table,
        manifest,
        linear,
        worst_traces,
    })
}

/// A shard folder written by `mc-study run --shard K/N`.
pub struct Shard {
    pub dir: PathBuf,
    /// Its per-run table.
    pub table: PathBuf,
    pub toml: String,
    pub study: Study,
    pub manifest: serde_json::Value,
    pub index: u64,
    pub count: u64,
}

/// Opens a shard folder: its study and manifest, checked; its rows are read (and checked
/// to be exactly its share of the study) as the merge streams them.
pub fn load_shard(dir: &Path) -> Result<Shard, LoadError> {
    let Folder {
        toml,
        study,
        manifest,
        table,
    } = folder(dir)?;
    let mpath = dir.join("manifest.json");
    let Some(table) = table.file() else {
        return Err(LoadError::Bad(
            dir.to_path_buf(),
            "keeps no per-run table (aggregates.json only): it is a results folder, not a shard, and cannot be merged".into(),
        ));
    };
    let field = |k: &str| {
        manifest["shard"][k].as_u64().ok_or_else(|| {
            LoadError::Bad(
                mpath.clone(),
                format!("not a shard: no shard.{k} (was it run with --shard K/N?)"),
            )
        })
    };
    let (index, count) = (field("index")?, field("count")?);
    if count == 0 || index >= count || count > study.n_instances() {
        return Err(LoadError::Bad(
            mpath,
            format!(
                "shard {index} of {count} is not a valid shard of a study with {} instances",
                study.n_instances()
            ),
        ));
    }
    Ok(Shard {
        dir: dir.to_path_buf(),
        table: dir.join(table),
        toml,
        study,
        manifest,
        index,
        count,
    })
}
