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
    let path = dir.join("instances.csv");
    let bad =
        |line: usize, msg: String| LoadError::Bad(path.clone(), format!("line {line}: {msg}"));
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
        if rec.get(ci) != Some(&(j / nc).to_string()) || rec.get(cc) != Some(want_c) {
            return Err(bad(
                line,
                format!(
                    "expected instance {} with controller {want_c}: the table does not match study.toml",
                    j / nc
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
    if metrics.len() as u64 != study.n_jobs() {
        return Err(LoadError::Bad(
            path,
            format!(
                "{} runs, but study.toml has {}: the table is truncated or from another study",
                metrics.len(),
                study.n_jobs()
            ),
        ));
    }
    Ok(Results {
        dir: dir.to_path_buf(),
        study,
        metrics,
        manifest,
    })
}
