//! Reads a results folder back: the resolved study, the manifest and `instances.csv`, so
//! that `mc-study report` rebuilds the report from saved results without simulating.

use std::path::{Path, PathBuf};

use crate::model::Metrics;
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
}

fn read(dir: &Path, name: &'static str) -> Result<String, LoadError> {
    let p = dir.join(name);
    if !p.exists() {
        return Err(LoadError::NotResults(dir.to_path_buf(), name));
    }
    std::fs::read_to_string(&p).map_err(|e| LoadError::Io(p, e))
}

/// Loads `dir`, checking that `instances.csv` holds exactly the study's runs, in order.
pub fn load(dir: &Path) -> Result<Results, LoadError> {
    let toml = read(dir, "study.toml")?;
    let manifest_text = read(dir, "manifest.json")?;
    let csv_text = read(dir, "instances.csv")?;
    let study =
        study::validate::from_str(&dir.join("study.toml").display().to_string(), &toml, &[])?;
    let manifest: serde_json::Value = serde_json::from_str(&manifest_text)
        .map_err(|e| LoadError::Bad(dir.join("manifest.json"), e.to_string()))?;
    let all: Vec<u64> = (0..study.n_instances()).collect();
    let metrics = parse_instances(&dir.join("instances.csv"), &csv_text, &study, &all)?;
    Ok(Results {
        dir: dir.to_path_buf(),
        study,
        metrics,
        manifest,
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
    let toml = read(dir, "study.toml")?;
    let manifest_text = read(dir, "manifest.json")?;
    let csv_text = read(dir, "instances.csv")?;
    let study =
        study::validate::from_str(&dir.join("study.toml").display().to_string(), &toml, &[])?;
    let mpath = dir.join("manifest.json");
    let manifest: serde_json::Value = serde_json::from_str(&manifest_text)
        .map_err(|e| LoadError::Bad(mpath.clone(), e.to_string()))?;
    let field = |k: &str| {
        manifest["shard"][k].as_u64().ok_or_else(|| {
            LoadError::Bad(
                mpath.clone(),
                format!("not a shard: no shard.{k} (was it run with --shard K/N?)"),
            )
        })
    };
    let (index, count) = (field("index")?, field("count")?);
    if count == 0 || index >= count {
        return Err(LoadError::Bad(
            mpath,
            format!("shard {index} of {count} is not a valid shard"),
        ));
    }
    let inst = crate::report::tables::shard_instances(&study, index, count);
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
    let names = crate::report::tables::METRIC_COLUMNS;
    let idx: Vec<usize> = names.iter().map(|n| col(n)).collect::<Result<_, _>>()?;
    let (ci, cc) = (col("instance")?, col("controller")?);
    let nc = study.controllers.len() as u64;
    let mut metrics = Vec::new();
    for (r, rec) in rd.records().enumerate() {
        let line = r + 2;
        let rec = rec.map_err(|e| bad(line, e.to_string()))?;
        let j = metrics.len() as u64;
        let want_c = study.controllers[(j % nc) as usize].name();
        let Some(&want_i) = instances.get((j / nc) as usize) else {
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
        let num = |k: usize| -> Result<Option<f64>, LoadError> {
            let s = rec.get(idx[k]).unwrap_or("");
            if s.is_empty() {
                return Ok(None);
            }
            s.parse::<f64>().map(Some).map_err(|_| {
                bad(
                    line,
                    format!("`{}` is not a number in column {}", s, names[k]),
                )
            })
        };
        let diverged = match rec.get(idx[9]) {
            Some("true") => true,
            Some("false") => false,
            other => {
                return Err(bad(
                    line,
                    format!("diverged must be true or false, found {other:?}"),
                ));
            }
        };
        let req = |k: usize| num(k)?.ok_or_else(|| bad(line, format!("empty {}", names[k])));
        metrics.push(Metrics {
            ise: [num(0)?, num(1)?],
            ub_j: [num(2)?, num(3)?],
            ub: num(4)?,
            ee_ub: num(5)?,
            u_peak: [req(6)?, req(7)?],
            sat_frac: req(8)?,
            diverged,
            diverged_at: num(10)?,
        });
    }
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

/// Assembles shard folders into the whole study's runs, in job order, after checking that
/// they come from one study and cover every instance exactly once.
pub fn merge(dirs: &[PathBuf]) -> Result<(Study, Vec<Metrics>, Vec<serde_json::Value>), LoadError> {
    let shards: Vec<Shard> = dirs
        .iter()
        .map(|d| load_shard(d))
        .collect::<Result<_, _>>()?;
    let Some(first) = shards.first() else {
        return Err(LoadError::Bad(
            PathBuf::from("."),
            "no shard folders given".into(),
        ));
    };
    let n = first.count;
    let mut by_index: Vec<Option<&Shard>> = vec![None; n as usize];
    for s in &shards {
        if s.toml != first.toml {
            return Err(LoadError::Bad(
                s.dir.clone(),
                format!(
                    "comes from another study: its study.toml differs from {}'s",
                    first.dir.display()
                ),
            ));
        }
        if s.count != n {
            return Err(LoadError::Bad(
                s.dir.clone(),
                format!(
                    "is shard {} of {}, but {} is one of {n}",
                    s.index,
                    s.count,
                    first.dir.display()
                ),
            ));
        }
        if let Some(other) = by_index[s.index as usize] {
            return Err(LoadError::Bad(
                s.dir.clone(),
                format!(
                    "shard {} of {n} appears twice: here and in {}",
                    s.index,
                    other.dir.display()
                ),
            ));
        }
        by_index[s.index as usize] = Some(s);
    }
    if let Some(k) = by_index.iter().position(|s| s.is_none()) {
        return Err(LoadError::Bad(
            first.dir.clone(),
            format!("shard {k} of {n} is missing: every instance must be covered exactly once"),
        ));
    }
    let study = first.study.clone();
    let nc = study.controllers.len();
    let mut metrics = Vec::with_capacity(study.n_jobs() as usize);
    for i in 0..study.n_instances() {
        let s = by_index[(i % n) as usize].expect("checked");
        let p = ((i / n) as usize) * nc;
        metrics.extend_from_slice(&s.metrics[p..p + nc]);
    }
    Ok((
        study,
        metrics,
        shards.iter().map(|s| s.manifest.clone()).collect(),
    ))
}
