//! `mc-study sim`: one run (the nominal plant or one instance of the study) on either
//! engine, its metrics as JSON (named by the metric registry) and optionally its trace as
//! CSV and a chart.

use std::path::Path;

use anyhow::{Context, Result, bail};

use crate::engine::{Batch, gpu};
use crate::model::metrics::{Kind, METRICS};
use crate::model::{ControllerKind, InstanceSpec, Metrics, TraceRow, simulate};
use crate::study::{P, Study};

/// The spec `sim` runs: instance `instance` of the study, or its nominal plant.
pub fn spec(s: &Study, controller: Option<&str>, instance: Option<u64>) -> Result<InstanceSpec> {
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
        None => s.spec_from(&s.nominal, 0, kind),
    })
}

/// Runs `spec` on the CPU (or on the GPU at `adapter` with `gpu`), with its trace (one row
/// every `every` samples) when `traced`.
pub fn run(
    s: &Study,
    spec: InstanceSpec,
    traced: bool,
    every: u64,
    gpu_adapter: Option<Option<&str>>,
) -> Result<(Metrics, Vec<TraceRow>)> {
    let batch = Batch::with_specs(s, vec![spec])?;
    if let Some(adapter) = gpu_adapter {
        gpu::check_supported(s)?;
        let g = gpu::Gpu::open(adapter)?;
        eprintln!("on {}", g.adapter);
        let (mut m, mut tr) = g.run_traced(&batch, &|_| {}, usize::from(traced), every as usize)?;
        return Ok((m.remove(0), tr.pop().unwrap_or_default()));
    }
    let mut rows = Vec::new();
    let m = simulate::<f64>(
        &batch.specs[0],
        &batch.sim,
        &batch.table,
        traced.then_some(&mut rows),
    );
    let ts = s.nominal.get(P::TS);
    rows.retain(|r| ((r.t / ts).round() as u64).is_multiple_of(every));
    Ok((m, rows))
}

/// One run's metrics as JSON, keyed by the registry's names.
pub fn metrics_json(m: &Metrics, kind: ControllerKind) -> serde_json::Value {
    let mut o = serde_json::Map::new();
    o.insert("controller".into(), kind.name().into());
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
