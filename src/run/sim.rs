//! `mc-study sim`: one run (the nominal plant or one instance of the study) on either
//! engine, its metrics as JSON (named by the metric registry) and optionally its trace as
//! CSV and a chart.

use std::path::Path;

use anyhow::{Context, Result, bail};

use super::cli::SimArgs;
use super::{Backend, Engine};
use crate::model::metrics::{Kind, METRICS};
use crate::model::{ControllerKind, InstanceSpec, Metrics, TraceRow};
use crate::study::{P, Study};

/// The spec `sim` runs: instance `instance` of the study, or its nominal plant with the
/// swept and drawn keys of `at` (`KEY=VALUE`) set.
pub fn spec(
    s: &Study,
    controller: Option<&str>,
    instance: Option<u64>,
    at: &[String],
) -> Result<InstanceSpec> {
    let kind = match controller {
        Some(c) => ControllerKind::from_name(c).with_context(|| {
            format!(
                "unknown controller `{c}`; expected one of {}",
                ControllerKind::ALL.map(|k| k.name()).join(", ")
            )
        })?,
        None => s.controllers[0],
    };
    Ok(match instance {
        Some(i) if i >= s.n_instances() => bail!(
            "--instance {i} is out of range: the study has {} instances (0..{})",
            s.n_instances(),
            s.n_instances()
        ),
        Some(i) => s.spec(i, kind),
        None => s.spec_from(&at_params(s, at)?, 0, kind),
    })
}

/// The nominal parameters with `--at KEY=VALUE` set: each key one of the study's `[sweep]`
/// or `[random]` keys as written there, each value a number in its valid range.
pub fn at_params(s: &Study, at: &[String]) -> Result<crate::study::Params> {
    let mut p = s.nominal.clone();
    let keys: Vec<(&str, &'static crate::study::ParamDef, Option<usize>)> = s
        .sweep
        .iter()
        .map(|a| (a.key.as_str(), a.def, a.joint))
        .chain(s.random.iter().map(|r| (r.key.as_str(), r.def, r.joint)))
        .collect();
    let mut seen = Vec::new();
    for a in at {
        let Some((k, v)) = a.split_once('=') else {
            bail!("--at {a}: expected KEY=VALUE, for example --at plant.delay=0.07");
        };
        let Some(&(_, def, joint)) = keys.iter().find(|x| x.0 == k) else {
            let valid: Vec<&str> = keys.iter().map(|x| x.0).collect();
            bail!(
                "--at {a}: `{k}` is not swept or drawn by this study (--at sets those; --set any other key); expected one of: {}",
                if valid.is_empty() {
                    "none (the study sweeps and draws nothing)".to_string()
                } else {
                    valid.join(", ")
                }
            );
        };
        let x: f64 = v
            .trim()
            .parse()
            .map_err(|_| anyhow::anyhow!("--at {a}: `{v}` is not a number"))?;
        def.check(x).map_err(|m| anyhow::anyhow!("--at {a}: {m}"))?;
        if seen.contains(&k) {
            bail!("--at {a}: `{k}` is given twice");
        }
        seen.push(k);
        p.set_def(def, joint, x);
    }
    Ok(p)
}

/// Runs `spec` on the CPU engine, or on the GPU engine (at `adapter`) with
/// `Backend::Gpu`, with its trace (one row every `every` samples) when `traced`.
pub fn run(
    s: &Study,
    spec: InstanceSpec,
    traced: bool,
    every: u64,
    backend: Backend,
    adapter: Option<&str>,
) -> Result<(Metrics, Vec<TraceRow>)> {
    let backend = if backend == Backend::Gpu {
        Backend::Gpu
    } else {
        Backend::Cpu
    };
    let engine = super::plan::open_engine(s, backend, adapter, 0)?;
    if let Engine::Gpu(g) = &engine {
        crate::note!("on {}", g.adapter);
    }
    engine.run_one(s, spec, traced, every)
}

/// Checks, before anything runs, that `--trace path` may be written for the study file
/// `study`: a `.csv` file (its charts go beside it as `.png` and `.svg`), not the study file,
/// and, where it exists, a trace this tool wrote (its header is the trace's header).
pub fn check_trace_path(study: &Path, path: &Path) -> Result<()> {
    if !path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
    {
        bail!(
            "--trace {}: the trace is a CSV file and its name must end in .csv (its charts are written beside it, as .png and .svg)",
            path.display()
        );
    }
    let same = |a: &Path, b: &Path| match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    };
    if same(study, path) {
        bail!(
            "--trace {}: that is the study file; choose another name",
            path.display()
        );
    }
    // The charts beside it: written only where nothing is, or beside a trace of ours (the
    // three were written together), and never through a link.
    let ours = std::fs::symlink_metadata(path).is_ok();
    for ext in ["png", "svg"] {
        let chart = path.with_extension(ext);
        if let Ok(meta) = std::fs::symlink_metadata(&chart)
            && (!meta.is_file() || !ours)
        {
            bail!(
                "--trace {}: {} exists and is not a chart of a trace mc-study wrote there (the trace's charts are written beside it); refusing to overwrite it (choose another name, or remove it)",
                path.display(),
                chart.display()
            );
        }
    }
    if let Ok(meta) = std::fs::symlink_metadata(path) {
        let header = crate::results::trace::TRACE_COLUMNS.join(",");
        let first = meta
            .is_file()
            .then(|| crate::results::folder::read_regular(path, 1 << 30).ok())
            .flatten()
            .map(|b| b.lines().next().unwrap_or("").to_string());
        if first.as_deref() != Some(header.as_str()) {
            bail!(
                "--trace {}: the file exists and is not a trace mc-study wrote; refusing to overwrite it (choose another name, or remove it)",
                path.display()
            );
        }
    }
    Ok(())
}

/// Writes the trace of `spec` (instance `instance`, or the nominal plant) to `path` as
/// CSV and draws it beside (`.png`, `.svg`); returns the PNG's path.
pub fn save_trace(
    s: &Study,
    spec: &InstanceSpec,
    instance: Option<u64>,
    path: &Path,
    rows: &[TraceRow],
    diverged_at: Option<f64>,
) -> Result<std::path::PathBuf> {
    write_trace(path, rows)
        .with_context(|| format!("cannot write the trace to {}", path.display()))?;
    let title = format!(
        "{}: {}, true delay {} ms",
        spec.controller.kind.name(),
        instance.map_or("the nominal plant".into(), |i| format!("instance {i}")),
        crate::report::format::coord(1e3 * spec.delay_steps as f64 * s.nominal.get(P::H))
    );
    let info =
        crate::report::plots::TraceInfo::of(s, title, spec.arm.umax).diverged_at(diverged_at);
    // Drawn beside the trace under a temporary name, then renamed into place (an existing
    // chart is replaced, never written through).
    let stem = path.with_extension("");
    let tmp = stem.with_file_name(format!(
        ".{}.tmp-{}",
        stem.file_name()
            .map_or("trace".into(), |n| n.to_string_lossy()),
        std::process::id()
    ));
    let drawn = crate::report::plots::trace(&tmp, rows, &info)
        .map_err(anyhow::Error::msg)
        .and_then(|_| {
            for ext in ["png", "svg"] {
                std::fs::rename(tmp.with_extension(ext), stem.with_extension(ext)).with_context(
                    || format!("cannot write {}", stem.with_extension(ext).display()),
                )?;
            }
            Ok(stem.with_extension("png"))
        });
    if drawn.is_err() {
        for ext in ["png", "svg"] {
            let _ = std::fs::remove_file(tmp.with_extension(ext));
        }
    }
    drawn
}

/// One run as JSON: which run it is (`instance`, `cell`, `sample`, and the values of the
/// swept `coords` and `drawn` keys of that instance: `null` and `{}` for the nominal
/// plant), then its metrics keyed by the registry's names.
pub fn metrics_json(
    s: &Study,
    instance: Option<u64>,
    m: &Metrics,
    kind: ControllerKind,
) -> serde_json::Value {
    let mut o = serde_json::Map::new();
    o.insert("controller".into(), kind.name().into());
    o.insert("instance".into(), instance.into());
    let (mut coords, mut drawn) = (serde_json::Map::new(), serde_json::Map::new());
    if let Some(i) = instance {
        let (cell, sample) = (s.cell_of(i), s.sample_of(i));
        o.insert("cell".into(), cell.into());
        o.insert("sample".into(), sample.into());
        for (a, x) in s.sweep.iter().zip(s.cell_values(cell)) {
            coords.insert(a.key.clone(), x.into());
        }
        for (r, x) in s.random.iter().zip(s.draws(sample)) {
            drawn.insert(r.key.clone(), x.into());
        }
    } else {
        o.insert("cell".into(), serde_json::Value::Null);
        o.insert("sample".into(), serde_json::Value::Null);
    }
    o.insert("coords".into(), coords.into());
    o.insert("drawn".into(), drawn.into());
    for d in &METRICS {
        let v = match (d.kind, d.get(m)) {
            (Kind::Flag, x) => serde_json::Value::Bool(x == Some(1.0)),
            (_, Some(x)) => x.into(),
            (_, None) => serde_json::Value::Null,
        };
        o.insert(d.name.into(), v);
    }
    serde_json::Value::Object(o)
}

/// Writes the trace as CSV (`results::trace`).
pub fn write_trace(path: &Path, rows: &[TraceRow]) -> Result<()> {
    Ok(crate::results::trace::write(path, rows)?)
}

/// `mc-study sim`: the run, its trace written where asked; returns the metrics as JSON.
pub fn command(a: &SimArgs) -> Result<String> {
    let s = a.file.load()?;
    if let Some(t) = &a.trace {
        check_trace_path(&a.file.study, t)?;
    }
    let spec = spec(&s, a.controller.as_deref(), a.instance, &a.at)?;
    let kind = spec.controller.kind;
    let (m, rows) = run(
        &s,
        spec.clone(),
        a.trace.is_some(),
        a.trace_every,
        a.backend,
        a.adapter.as_deref(),
    )?;
    if let Some(t) = &a.trace {
        let png = save_trace(&s, &spec, a.instance, t, &rows, m.diverged_at)?;
        crate::note!("trace: {} and {} (+ .svg)", t.display(), png.display());
    }
    let json = metrics_json(&s, a.instance, &m, kind);
    Ok(serde_json::to_string_pretty(&json)? + "\n")
}
