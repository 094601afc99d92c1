//! Draws and writes what `mc-study stability` computed (`stability.csv`, `stability.md`,
//! the ρ charts, the resolved study), and the ρ charts that a run's report shows too.
//! Everything here formats numbers from `analysis::stability`; nothing is solved here.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::format::{axis_label, chart_links, inert_list};
use super::heatmap::{self, Heatmap};
use super::plots;
use crate::analysis::stability::StudyStability;
use crate::analysis::stability::cells::{DelayInterval, rho_summary};
use crate::results::LinearStability;
use crate::results::write::{Kind, atomic_dir, io};
use crate::study::{P, Study};

/// The ρ charts into `charts`: a heatmap per controller with the ρ = 1 line (two sweep
/// axes) or one line chart of ρ against the axis (one axis). Returns (title, PNG) pairs.
pub fn rho_charts(
    study: &Study,
    linear: &LinearStability,
    charts: &Path,
) -> Result<Vec<(String, PathBuf)>, String> {
    let mut figs = Vec::new();
    if linear.skipped.is_some() {
        return Ok(figs);
    }
    let rho: Vec<&[f64]> = linear.controllers.iter().map(|c| &c.rho[..]).collect();
    let contours: Vec<Vec<[(f64, f64); 2]>> =
        linear.controllers.iter().map(|c| c.segments()).collect();
    match study.sweep.len() {
        2 => {
            let (ax, ay) = (&study.sweep[0], &study.sweep[1]);
            let (nx, ny) = (ax.values.len(), ay.values.len());
            for (ci, c) in study.controllers.iter().enumerate() {
                let values: Vec<Vec<Option<f64>>> = (0..ny)
                    .map(|j| (0..nx).map(|i| Some(rho[ci][i + j * nx])).collect())
                    .collect();
                let title = format!(
                    "{}: spectral radius ρ of the linear nominal loop{}",
                    c.name(),
                    if contours[ci].is_empty() {
                        ""
                    } else {
                        " (line: ρ = 1)"
                    }
                );
                let png = heatmap::heatmap(
                    &charts.join(format!("heat_{}_rho", c.name())),
                    &Heatmap {
                        title: &title,
                        x_label: &axis_label(ax),
                        y_label: &axis_label(ay),
                        x_ticks: &ax.values,
                        y_ticks: &ay.values,
                        y_names: &[],
                        values: &values,
                        scale_label: "ρ",
                        annotate: nx * ny <= 120,
                        unit_range: false,
                        contour: &contours[ci],
                        outline: &[],
                        precise: true,
                        classes: &[],
                        mark: None,
                    },
                )?;
                figs.push((title, png));
            }
        }
        1 => {
            let ax = &study.sweep[0];
            let lines: Vec<(String, Vec<(f64, f64)>)> = study
                .controllers
                .iter()
                .enumerate()
                .map(|(ci, c)| {
                    let pts = ax
                        .values
                        .iter()
                        .zip(rho[ci])
                        .map(|(x, r)| (*x, *r))
                        .collect();
                    (c.name().to_string(), pts)
                })
                .collect();
            let t = "spectral radius ρ of the linear nominal loop (stable below the dashed line)"
                .to_string();
            let png = plots::rho_line(&charts.join("rho"), &t, &axis_label(ax), &lines)?;
            figs.push((t, png));
        }
        _ => {}
    }
    Ok(figs)
}

/// A delay that is a whole number of plant steps, without the binary noise of `n · h`.
fn secs(x: f64) -> String {
    format!("{}", (x * 1e12).round() / 1e12)
}

fn opt(x: Option<f64>) -> String {
    x.map_or(String::new(), secs)
}

/// `stability.csv`: one row per cell and controller.
pub fn csv(study: &Study, a: &StudyStability) -> Result<Vec<u8>, String> {
    let (rho, margins, cont) = (&a.rho, &a.margins, &a.continuous);
    let h = study.nominal.get(P::H);
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut head: Vec<String> = vec!["cell".into()];
    head.extend(study.sweep.iter().map(|a| a.key.clone()));
    head.extend(
        [
            "controller",
            "rho",
            "stable",
            "sigma_per_s",
            "lambda_re",
            "lambda_im",
            "osc_hz",
            "joint",
            "dim",
            "delay_s",
            "assumed_delay_s",
            "delay_lo_s",
            "delay_hi_s",
            "delay_hi_capped",
            "delay_margin_s",
            "cont_sigma_per_s",
            "cont_osc_hz",
        ]
        .map(String::from),
    );
    w.write_record(&head).map_err(|e| e.to_string())?;
    for cell in 0..study.n_cells() {
        let p = study.cell_params(cell);
        for (ci, c) in study.controllers.iter().enumerate() {
            let r = &rho[ci][cell as usize];
            let sp = &r.spectrum;
            let iv = margins.get(ci).and_then(|m| m[cell as usize]);
            let tau = p.delay_steps() as f64 * h;
            let mut row: Vec<String> = vec![cell.to_string()];
            row.extend(study.cell_values(cell).iter().map(|v| format!("{v}")));
            row.extend([
                c.name().to_string(),
                format!("{}", sp.rho),
                sp.stable().to_string(),
                format!("{}", sp.s.re),
                format!("{}", sp.dominant.re),
                format!("{}", sp.dominant.im),
                format!("{}", sp.s.im / std::f64::consts::TAU),
                (r.joint + 1).to_string(),
                r.dim.to_string(),
                secs(tau),
                if p.assumed_follows_true() {
                    "true".into()
                } else {
                    format!("{}", p.get(P::ASSUMED_DELAY))
                },
                opt(iv.map(|i| i.lo as f64 * h)),
                opt(iv.map(|i| i.hi as f64 * h)),
                iv.map_or(String::new(), |i| i.hi_capped.to_string()),
                opt(iv.map(|i| i.hi as f64 * h - tau)),
                cont[ci][cell as usize].map_or(String::new(), |z| format!("{}", z.re)),
                cont[ci][cell as usize].map_or(String::new(), |z| {
                    format!("{}", z.im.abs() / std::f64::consts::TAU)
                }),
            ]);
            w.write_record(&row).map_err(|e| e.to_string())?;
        }
    }
    w.into_inner().map_err(|e| e.to_string())
}

/// Runs the whole analysis and writes `out` atomically: `stability.csv`, `stability.md`,
/// `charts/`, `study.toml`. Returns the path of `stability.md`.
pub fn write(
    study: &Study,
    a: &StudyStability,
    out: &Path,
    force: bool,
    max_delay: f64,
) -> Result<PathBuf, String> {
    let table = csv(study, a)?;
    let md = markdown(study, a, max_delay);
    atomic_dir(out, force, Kind::Stability, |tmp| {
        let put = |name: &str, bytes: &[u8]| {
            let p = tmp.join(name);
            std::fs::write(&p, bytes).map_err(io(&p))
        };
        put("stability.csv", &table)?;
        put("study.toml", study.resolved.as_bytes())?;
        let charts = tmp.join("charts");
        std::fs::create_dir(&charts).map_err(io(&charts))?;
        // A chart that cannot be drawn fails the whole write: nothing half-done is left.
        let figs = rho_charts(study, &a.linear, &charts)
            .map_err(|e| io(&charts)(std::io::Error::other(e)))?;
        let mut md = md.clone();
        chart_links(&mut md, tmp, &figs);
        put("stability.md", md.as_bytes())
    })
    .map_err(|e| format!("{:#}", anyhow::Error::new(e)))?;
    Ok(out.join("stability.md"))
}

fn markdown(study: &Study, a: &StudyStability, max_delay: f64) -> String {
    let margins: &[Vec<Option<DelayInterval>>] = &a.margins;
    let mut md = String::new();
    let h = study.nominal.get(P::H);
    writeln!(md, "# mc-study stability: {}\n", study.name).ok();
    writeln!(md, "Exact sampled-data stability of each cell's linear nominal loop: the double integrator `ÿ = ka v(t − τ)` per joint, the true delay at resolution h = {h} s (whole samples plus an exactly discretized fraction), the observer as the engine discretizes it, the predictor's D buffered accelerations and the PID's integrator. ρ is the spectral radius of the loop's transition matrix over one sample (stable: ρ < 1); σ = ln ρ / ts is the dominant mode's rate in 1/s. Randomized parameters enter at their nominal values. This is the linear dominant part of the paper's condition, not a guarantee for the arm with friction, backlash and saturation (mc-study docs/stability.md).\n").ok();
    writeln!(
        md,
        "Delay margin: the stable interval of true delay around each cell's own, {}, scanned at one-sample steps up to {max_delay} s and bisected to one plant step; `delay_hi_capped = true` means stable up to the scan limit (`--max-delay`).\n",
        if study.nominal.assumed_follows_true() {
            "with the assumed delay following the true one (the study's `assumed_delay = \"true\"`)"
        } else {
            "with the assumed delay fixed at the cell's value"
        }
    )
    .ok();
    writeln!(md, "| controller | cells with ρ < 1 | ρ min | ρ max | smallest delay margin [s] |\n|---|---|---|---|---|").ok();
    for (ci, c) in study.controllers.iter().enumerate() {
        let r = &a.linear.controllers[ci].rho;
        let (n_stable, lo, hi) = rho_summary(r);
        let min_margin = (0..study.n_cells())
            .filter_map(|cell| {
                let iv = margins[ci][cell as usize]?;
                let tau = study.cell_params(cell).delay_steps() as f64;
                Some(((iv.hi as f64 - tau) * h, iv.hi_capped))
            })
            .fold(None, |m: Option<(f64, bool)>, x| {
                Some(m.map_or(x, |m| if x.0 < m.0 { x } else { m }))
            });
        writeln!(
            md,
            "| {} | {n_stable} of {} | {lo:.5} | {hi:.5} | {} |",
            c.name(),
            r.len(),
            min_margin.map_or("– (no stable cell)".into(), |(m, capped)| format!(
                "{}{m:.4}",
                if capped { "≥ " } else { "" }
            ))
        )
        .ok();
    }
    inert_list(
        &mut md,
        study,
        "the cells along them have the same linear loop, so the same ρ and margin",
    );
    writeln!(md, "\nPer cell: [stability.csv](stability.csv); the study as analysed: [study.toml](study.toml).\n\n## Charts\n").ok();
    md
}
