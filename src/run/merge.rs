//! `mc-study merge`: shard folders assembled into one results folder whose tables are
//! byte-identical to an unsharded run's, after checking that the shards come from one
//! study and cover every instance exactly once. The manifest adds up the shards'.

use std::path::{Path, PathBuf};

use anyhow::Result;

use crate::results::read::{LoadError, Shard, load_shard};
use crate::results::rows::{Format, Tables};
use crate::results::write::{self, Machine, RunInfo};
use crate::study::Study;
use crate::study::jobs::Instances;

/// Merges `dirs` into `out`, its per-run table in `table` (default: the shards' form, CSV
/// where they differ), and draws its report.
pub fn merge(dirs: &[PathBuf], out: &Path, table: Option<Format>, force: bool) -> Result<()> {
    let out = &crate::results::folder::normalize_out(out)?;
    let (s, paths, manifests) = assemble(dirs)?;
    // One folder never mixes float32 and float64 runs.
    let precision = |m: &serde_json::Value| m["precision"].as_str().unwrap_or("?").to_string();
    if let Some(k) = manifests
        .iter()
        .position(|m| precision(m) != precision(&manifests[0]))
    {
        anyhow::bail!(
            "{} was integrated in {} ({}), but {} in {} ({}): one results folder never mixes the engines' precisions; run the shards of one precision again on the other engine (mc-study run … --shard K/N --backend …)",
            dirs[k].display(),
            precision(&manifests[k]),
            manifests[k]["backend"].as_str().unwrap_or("?"),
            dirs[0].display(),
            precision(&manifests[0]),
            manifests[0]["backend"].as_str().unwrap_or("?"),
        );
    }
    let table = table.unwrap_or_else(|| {
        let of = |p: &PathBuf| Format::of_path(p);
        if paths.iter().all(|p| of(p) == of(&paths[0])) {
            of(&paths[0])
        } else {
            Format::Csv
        }
    });
    // Instance i is row i div n of shard i mod n (`Study::shard_instances`): the shards
    // read interleaved give every instance in order, none held whole.
    let runs = Tables::interleaved(&s, Instances::all(s.n_instances()), paths);
    write::check_out(out, force, write::Kind::Results)?;
    let _lock = crate::results::folder::Lock::take(out)?;
    let info = merged_info(&s, &manifests, table);
    // The worst runs are traced again on the engine the shards ran on.
    let on_gpu = manifests
        .iter()
        .all(|m| m["backend"].as_str().is_some_and(|b| b.starts_with("gpu")));
    let backend = if on_gpu {
        super::Backend::Gpu
    } else {
        super::Backend::Cpu
    };
    let engine = super::plan::open_engine(&s, backend, None, 0)?;
    let derive = |agg: &crate::analysis::stream::Aggregates| super::derive(&s, &engine, &agg.worst);
    let agg = write::write_all(out, &s, &runs, derive, &info, force)?;
    let (n, _) = agg.runs();
    super::report_held(out, Some(agg))?;
    crate::note!(
        "merged {} shards: {n} runs{}",
        dirs.len(),
        super::peak_memory_note()
    );
    Ok(())
}

/// The merged run's manifest: wall times and copied runs summed, backends listed, the
/// earliest start, the rate over the integrated runs.
pub fn merged_info(s: &Study, manifests: &[serde_json::Value], table: Format) -> RunInfo {
    let get = |k: &str| {
        manifests
            .iter()
            .filter_map(|m| m[k].as_f64())
            .collect::<Vec<_>>()
    };
    let wall: f64 = get("wall_s").iter().sum();
    let copied = (get("copied_runs").iter().sum::<f64>() as u64).min(s.n_jobs());
    let mut backends: Vec<String> = manifests
        .iter()
        .filter_map(|m| m["backend"].as_str().map(str::to_string))
        .collect();
    backends.sort();
    backends.dedup();
    RunInfo {
        tool: "mc-study".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        git_commit: manifests[0]["git_commit"]
            .as_str()
            .unwrap_or("unknown")
            .to_string(),
        backend: backends.join(" + "),
        threads: manifests[0]["threads"].as_u64().unwrap_or(0) as usize,
        precision: manifests[0]["precision"]
            .as_str()
            .unwrap_or("f64")
            .to_string(),
        started_unix_s: manifests
            .iter()
            .filter_map(|m| m["started_unix_s"].as_u64())
            .min()
            .unwrap_or(0),
        wall_s: wall,
        instance_steps_per_s: ((s.n_jobs() - copied) * s.steps_per_job()) as f64 / wall.max(1e-9),
        copied_runs: copied,
        table,
        machines: {
            let mut all: Vec<Machine> = Vec::new();
            for m in manifests {
                for x in m["machines"].as_array().into_iter().flatten() {
                    if let Ok(x) = serde_json::from_value::<Machine>(x.clone())
                        && !all.contains(&x)
                    {
                        all.push(x);
                    }
                }
            }
            all
        },
    }
}

/// Checks that shard folders come from one study and cover every instance exactly once;
/// returns the study, each shard's per-run table by shard index, and the manifests.
/// Their rows are checked as the merge reads them.
pub fn assemble(
    dirs: &[PathBuf],
) -> Result<(Study, Vec<PathBuf>, Vec<serde_json::Value>), LoadError> {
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
    let paths = by_index
        .iter()
        .map(|s| s.expect("checked").table.clone())
        .collect();
    Ok((
        study,
        paths,
        shards.iter().map(|s| s.manifest.clone()).collect(),
    ))
}
