//! Reads a results folder back: the resolved study, the manifest, `instances.csv` (by
//! column name) and the saved linear stability, so that `mc-study report` rebuilds the
//! report from saved results without simulating.

use std::path::{Path, PathBuf};

use super::{LINEAR_STABILITY, LinearStability};
use crate::model::metrics::{Kind, METRICS};
use crate::model::{Metrics, TraceRow};
use crate::results::write::worst_trace_file;
use crate::study::{self, Study};

/// A results folder that cannot be read back.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("{0} is not an mc-study results folder: {1} is missing")]
    NotResults(PathBuf, &'static str),
    #[error("cannot read {0}: {1}")]
    Io(PathBuf, std::io::Error),
    #[error("{0}: {1}")]
    Bad(PathBuf, String),
    #[error(transparent)]
    Study(#[from] study::StudyError),
}

/// What a finished run left behind.
pub struct Results {
    pub dir: PathBuf,
    pub study: Study,
    pub metrics: Vec<Metrics>,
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
    std::fs::read_to_string(&p).map_err(|e| LoadError::Io(p, e))
}

/// What every results or shard folder holds: the study as written, parsed, the manifest,
/// and the text of `instances.csv`.
struct Folder {
    toml: String,
    study: Study,
    manifest: serde_json::Value,
    csv_text: String,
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
    let csv_text = read(dir, "instances.csv")?;
    let study =
        study::validate::from_str(&dir.join("study.toml").display().to_string(), &toml, &[])?;
    let manifest: serde_json::Value = serde_json::from_str(&manifest_text)
        .map_err(|e| LoadError::Bad(dir.join("manifest.json"), e.to_string()))?;
    check_manifest(dir, &manifest, &toml, &study)?;
    Ok(Folder {
        toml,
        study,
        manifest,
        csv_text,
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

/// Loads `dir`, checking that `instances.csv` holds exactly the study's runs, in order.
pub fn load(dir: &Path) -> Result<Results, LoadError> {
    let Folder {
        study,
        manifest,
        csv_text,
        ..
    } = folder(dir)?;
    let lpath = dir.join(LINEAR_STABILITY);
    let linear: LinearStability = serde_json::from_str(&read(dir, LINEAR_STABILITY)?)
        .map_err(|e| LoadError::Bad(lpath.clone(), e.to_string()))?;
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
    let all: Vec<u64> = (0..study.n_instances()).collect();
    let metrics = parse_instances(&dir.join("instances.csv"), &csv_text, &study, &all)?;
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
        metrics,
        manifest,
        linear,
        worst_traces,
    })
}

/// A shard folder written by `mc-study run --shard K/N`.
pub struct Shard {
    pub dir: PathBuf,
    pub toml: String,
    pub study: Study,
    pub manifest: serde_json::Value,
    pub index: u64,
    pub count: u64,
    pub metrics: Vec<Metrics>,
}

/// Loads a shard folder, checking its rows are exactly its share of the study.
pub fn load_shard(dir: &Path) -> Result<Shard, LoadError> {
    let Folder {
        toml,
        study,
        manifest,
        csv_text,
    } = folder(dir)?;
    let mpath = dir.join("manifest.json");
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
    let inst = study.shard_instances(index, count);
    let metrics = parse_instances(&dir.join("instances.csv"), &csv_text, &study, &inst)?;
    Ok(Shard {
        dir: dir.to_path_buf(),
        toml,
        study,
        manifest,
        index,
        count,
        metrics,
    })
}

/// Parses `instances.csv` text that must hold exactly the runs of `instances`, in order,
/// each with every controller of the study.
pub fn parse_instances(
    path: &Path,
    csv_text: &str,
    study: &Study,
    instances: &[u64],
) -> Result<Vec<Metrics>, LoadError> {
    let bad = |line: usize, msg: String| {
        LoadError::Bad(path.to_path_buf(), format!("line {line}: {msg}"))
    };
    let mut rd = csv::Reader::from_reader(csv_text.as_bytes());
    let head = rd.headers().map_err(|e| bad(1, e.to_string()))?.clone();
    let col = |name: &str| {
        head.iter()
            .position(|h| h == name)
            .ok_or_else(|| bad(1, format!("no column `{name}`")))
    };
    let idx: Vec<usize> = METRICS
        .iter()
        .map(|d| col(d.name))
        .collect::<Result<_, _>>()?;
    let (ci, cc) = (col("instance")?, col("controller")?);
    let (ccell, csample) = (col("cell")?, col("sample")?);
    let value_cols: Vec<usize> = super::write::value_columns(study)
        .iter()
        .map(|k| col(k))
        .collect::<Result<_, _>>()?;
    let duration = study.nominal.get(crate::study::P::DURATION);
    let mut current: Option<(u64, Vec<String>)> = None;
    let mut metrics = Vec::new();
    for (r, rec) in rd.records().enumerate() {
        let line = r + 2;
        let rec = rec.map_err(|e| bad(line, e.to_string()))?;
        let job = study.job(metrics.len() as u64);
        let want_c = study.controllers[job.controller].name();
        let Some(&want_i) = instances.get(job.instance as usize) else {
            return Err(bad(line, "more rows than this folder's share of the study: the table does not match study.toml".into()));
        };
        if rec.get(ci) != Some(&want_i.to_string()) || rec.get(cc) != Some(want_c) {
            return Err(bad(
                line,
                format!(
                    "expected instance {want_i} with controller {want_c}: the table does not match study.toml"
                ),
            ));
        }
        // The instance's own cell, sample, swept values and draws, as the study makes them.
        if current.as_ref().is_none_or(|(i, _)| *i != want_i) {
            let (cell, sample) = (study.cell_of(want_i), study.sample_of(want_i));
            let mut v = vec![cell.to_string(), sample.to_string()];
            v.extend(super::write::value_cells(study, cell, sample));
            current = Some((want_i, v));
        }
        let expect = &current.as_ref().expect("set above").1;
        for (&c, want) in [ccell, csample].iter().chain(&value_cols).zip(expect) {
            if rec.get(c) != Some(want.as_str()) {
                return Err(bad(
                    line,
                    format!(
                        "column {}: `{}`, but the study makes {want} for instance {want_i}: the table was edited or is from another study",
                        head.get(c).unwrap_or("?"),
                        rec.get(c).unwrap_or(""),
                    ),
                ));
            }
        }
        let mut m = Metrics::default();
        for (d, &k) in METRICS.iter().zip(&idx) {
            let s = rec.get(k).unwrap_or("");
            let x = match d.kind {
                Kind::Flag => match s {
                    "true" => Some(1.0),
                    "false" => Some(0.0),
                    other => {
                        return Err(bad(
                            line,
                            format!("{} must be true or false, found {other:?}", d.name),
                        ));
                    }
                },
                _ if s.is_empty() => {
                    if d.kind == Kind::Always {
                        return Err(bad(line, format!("empty {}", d.name)));
                    }
                    None
                }
                _ => {
                    let x = s.parse::<f64>().map_err(|_| {
                        bad(line, format!("`{s}` is not a number in column {}", d.name))
                    })?;
                    let hi = match d.name {
                        "sat_frac" => 1.0,
                        "diverged_at" => duration,
                        _ => f64::MAX,
                    };
                    if !(x >= 0.0 && x <= hi) {
                        let range = if hi == f64::MAX {
                            "a finite number ≥ 0".to_string()
                        } else {
                            format!("a number in [0, {}]", crate::study::params::num_text(hi))
                        };
                        return Err(bad(
                            line,
                            format!(
                                "column {}: `{s}` is not a valid value (expected {range})",
                                d.name
                            ),
                        ));
                    }
                    Some(x)
                }
            };
            d.set(&mut m, x);
        }
        // A run's metrics are complete, or those of a diverged run.
        for (d, &k) in METRICS.iter().zip(&idx) {
            let empty = rec.get(k).unwrap_or("").is_empty();
            let ok = match d.kind {
                Kind::Bound => empty == m.diverged,
                Kind::WhenDiverged => empty != m.diverged,
                _ => true,
            };
            if !ok {
                return Err(bad(
                    line,
                    format!(
                        "column {}: {} for a run that {}",
                        d.name,
                        if empty { "empty" } else { "a value" },
                        if m.diverged {
                            "diverged"
                        } else {
                            "did not diverge"
                        }
                    ),
                ));
            }
        }
        metrics.push(m);
    }
    let nc = study.controllers.len() as u64;
    let want = instances.len() as u64 * nc;
    if metrics.len() as u64 != want {
        return Err(LoadError::Bad(
            path.to_path_buf(),
            format!(
                "{} runs, but study.toml has {want} here: the table is truncated or from another study",
                metrics.len()
            ),
        ));
    }
    Ok(metrics)
}
