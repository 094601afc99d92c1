//! What `mc-study stability` and a run's report show of a study's linear loops: ρ and the
//! dominant mode per cell, the delay margins and the continuous-time loop's rightmost
//! roots, and the cost of working them out.

use faer::c64;
use serde::{Deserialize, Serialize};

use super::cells;
use crate::study::Study;

/// Everything `mc-study stability` reports of a study: ρ and the dominant mode per cell,
/// the delay margins, the continuous-time loop's rightmost roots, and what a run's report
/// shows (`linear`).
pub struct StudyStability {
    /// `rho[controller][cell]`.
    pub rho: Vec<Vec<cells::CellStability>>,
    pub margins: Vec<Vec<Option<cells::DelayInterval>>>,
    pub continuous: Vec<Vec<Option<c64>>>,
    pub linear: LinearStability,
}

impl StudyStability {
    /// The whole analysis; the delay-margin scans go up to `max_delay` [s].
    pub fn of(study: &Study, max_delay: f64) -> Result<StudyStability, String> {
        let rho = cells::cells(study)?;
        let margins = cells::margins(study, max_delay)?;
        let continuous = cells::continuous_roots(study, &rho)?;
        let linear = LinearStability::from_cells(study, &rho)?;
        Ok(StudyStability {
            rho,
            margins,
            continuous,
            linear,
        })
    }
}

/// The linear nominal loop's stability as the report shows it: computed at run time and
/// saved in the results folder (`linear_stability.json`), so the report never solves an
/// eigenproblem.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LinearStability {
    /// Per controller of the study, in its order.
    pub controllers: Vec<ControllerStability>,
    /// Why it was not computed (its estimated cost was over [`LINEAR_BUDGET_S`]); then
    /// every `rho` and `boundary` is empty.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub skipped: Option<String>,
}

/// The most seconds a run spends on the linear loop's stability for its report; a study
/// whose estimate is over it (long delays: the cost grows with the cube of the delay in
/// samples) gets none, and says so. `mc-study stability` computes it regardless.
pub const LINEAR_BUDGET_S: f64 = 30.0;

/// Seconds one eigenproblem of a `dim`-state loop takes, fitted to measurements on the
/// 2-core development machine (60 states 1.5 ms, 110 states 3.6 ms, 310 states 73 ms).
pub fn eig_seconds(dim: f64) -> f64 {
    5e-4 + 2.5e-9 * dim.powi(3)
}

/// The estimated seconds of [`LinearStability::of`] on `threads` threads, and the largest
/// loop's state count, from each cell's delays alone (no loop is built): a loop has about
/// `8 + max(τ/Ts + 2, τ̂/Ts + 1)` states.
pub fn linear_cost(study: &Study, threads: usize) -> (f64, f64) {
    let ts = study.nominal.get(crate::study::P::TS);
    let mut total = 0.0;
    let mut largest: f64 = 0.0;
    for c in 0..study.n_cells() {
        let p = study.cell_params(c);
        let tau = p.get(crate::study::P::DELAY);
        let tau_hat = p.assumed_delay();
        let dim = 8.0 + (tau / ts + 2.0).max(tau_hat / ts + 1.0);
        largest = largest.max(dim);
        total += eig_seconds(dim);
    }
    // The ρ = 1 line evaluates a refined plane of about BOUNDARY_POINTS² points.
    if study.sweep.len() == 2 {
        let points = (cells::BOUNDARY_POINTS * cells::BOUNDARY_POINTS) as f64;
        total += points * total / study.n_cells().max(1) as f64;
    }
    (
        total * study.controllers.len() as f64 / threads.max(1) as f64,
        largest,
    )
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControllerStability {
    pub controller: String,
    /// Spectral radius of each cell's loop, in cell order.
    pub rho: Vec<f64>,
    /// Segments `[x0, y0, x1, y1]` of the ρ = 1 line over the first two sweep axes, in
    /// the heatmaps' cell units (see [`cells::boundary`]; empty unless two axes).
    pub boundary: Vec<[f64; 4]>,
}

impl ControllerStability {
    /// The boundary as the segment pairs the charts draw.
    pub fn segments(&self) -> Vec<[(f64, f64); 2]> {
        self.boundary
            .iter()
            .map(|s| [(s[0], s[1]), (s[2], s[3])])
            .collect()
    }
}

impl LinearStability {
    /// ρ of every cell and the ρ = 1 line (two sweep axes), per controller; none (and
    /// why) where its estimated cost is over [`LINEAR_BUDGET_S`].
    pub fn of(study: &Study) -> Result<LinearStability, String> {
        let (secs, dim) = linear_cost(study, rayon::current_num_threads());
        if secs > LINEAR_BUDGET_S {
            return Ok(LinearStability {
                controllers: study
                    .controllers
                    .iter()
                    .map(|c| ControllerStability {
                        controller: c.name().to_string(),
                        rho: Vec::new(),
                        boundary: Vec::new(),
                    })
                    .collect(),
                skipped: Some(format!(
                    "not computed: it would take about {secs:.0} s here ({} cells × {} controllers, loops of up to {dim:.0} states; the cost grows with the cube of the delay in samples), over the run's budget of {LINEAR_BUDGET_S:.0} s; `mc-study stability` computes it",
                    study.n_cells(),
                    study.controllers.len()
                )),
            });
        }
        Self::from_cells(study, &cells::cells(study)?)
    }
    /// As [`LinearStability::of`], from ρ already computed (`cells::cells`).
    pub fn from_cells(
        study: &Study,
        rho: &[Vec<cells::CellStability>],
    ) -> Result<LinearStability, String> {
        let controllers = study
            .controllers
            .iter()
            .zip(rho)
            .map(|(&c, r)| {
                let boundary = if study.sweep.len() == 2 {
                    cells::boundary(study, c)?
                        .into_iter()
                        .map(|[(a, b), (x, y)]| [a, b, x, y])
                        .collect()
                } else {
                    Vec::new()
                };
                Ok(ControllerStability {
                    controller: c.name().to_string(),
                    rho: r.iter().map(|x| x.spectrum.rho).collect(),
                    boundary,
                })
            })
            .collect::<Result<_, String>>()?;
        Ok(LinearStability {
            controllers,
            skipped: None,
        })
    }
}
