//! The stability analysis of a whole study: ρ per sweep cell and controller, finer grids of
//! ρ for the ρ = 1 contour drawn on the heatmaps, and delay margins by scanning and
//! bisection over the true delay.
//!
//! A cell's loop uses the cell's swept values over the study's nominal values; randomized
//! parameters enter at their nominal value (the linear theory describes the nominal loop).

use super::{LoopSpec, Spectrum};
use crate::model::ControllerKind;
use crate::study::{P, Params, Study};
use rayon::prelude::*;

/// ρ of one cell and controller: the worse of the two joints.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CellStability {
    pub spectrum: Spectrum,
    /// The joint (0 or 1) whose loop has the larger ρ.
    pub joint: usize,
    /// Dimension of that joint's loop matrix.
    pub dim: usize,
}

impl Study {
    /// The nominal parameters with a cell's swept values set.
    pub fn cell_params(&self, cell: u64) -> Params {
        let mut p = self.nominal.clone();
        for (a, x) in self.sweep.iter().zip(self.cell_values(cell)) {
            p.set_def(a.def, a.joint, x);
        }
        p
    }
}

/// The loops of both joints (the second only where its settings differ).
pub fn loops(study: &Study, p: &Params, kind: ControllerKind) -> Vec<LoopSpec> {
    let spec = study.spec_from(p, 0, kind);
    let r = study.sim_config().r;
    let a = LoopSpec::of(&spec, r, 0);
    let b = LoopSpec::of(&spec, r, 1);
    if a == b { vec![a] } else { vec![a, b] }
}

/// ρ of the loop at parameters `p`.
pub fn stability(study: &Study, p: &Params, kind: ControllerKind) -> Result<CellStability, String> {
    let mut best: Option<CellStability> = None;
    for (j, l) in loops(study, p, kind).into_iter().enumerate() {
        let s = l.spectrum()?;
        if best.is_none_or(|b| s.rho > b.spectrum.rho) {
            best = Some(CellStability {
                spectrum: s,
                joint: j,
                dim: l.dim(),
            });
        }
    }
    Ok(best.expect("at least one joint"))
}

/// ρ at every cell, for every controller: `out[c][cell]`.
pub fn cells(study: &Study) -> Result<Vec<Vec<CellStability>>, String> {
    study
        .controllers
        .iter()
        .map(|&k| {
            (0..study.n_cells())
                .into_par_iter()
                .map(|c| stability(study, &study.cell_params(c), k))
                .collect()
        })
        .collect()
}

/// ρ over the plane of the first two sweep axes, refined `refine` times between
/// neighbouring axis values (linear in value between them, which is how the heatmaps lay
/// out cells); the remaining axes at their first value. `grid[j][i]`, with point
/// `(i, j)` at cell coordinates `(i / refine, j / refine)`.
pub fn plane(study: &Study, kind: ControllerKind, refine: usize) -> Result<Vec<Vec<f64>>, String> {
    let (ax, ay) = (&study.sweep[0], &study.sweep[1]);
    let along = |vals: &[f64], t: usize| -> f64 {
        let (i, f) = (t / refine, t % refine);
        if f == 0 {
            vals[i]
        } else {
            let w = f as f64 / refine as f64;
            vals[i] * (1.0 - w) + vals[i + 1] * w
        }
    };
    let nx = (ax.values.len() - 1) * refine + 1;
    let ny = (ay.values.len() - 1) * refine + 1;
    let base = study.cell_params(0);
    (0..ny)
        .into_par_iter()
        .map(|j| {
            (0..nx)
                .map(|i| {
                    let mut p = base.clone();
                    p.set_def(ax.def, ax.joint, along(&ax.values, i));
                    p.set_def(ay.def, ay.joint, along(&ay.values, j));
                    stability(study, &p, kind).map(|s| s.spectrum.rho)
                })
                .collect()
        })
        .collect()
}

/// The intervals of true delay `[lo, hi]` (plant steps, inclusive) over `0 ..= max_steps`
/// where the loop at `p` is stable, the assumed delay following the true one or fixed as
/// the study says. Scanned at one-sample steps, each change bisected to one plant step;
/// an unstable window narrower than a sample between two stable scan points can be missed.
pub fn delay_intervals(
    study: &Study,
    p: &Params,
    kind: ControllerKind,
    max_steps: usize,
) -> Result<Vec<(usize, usize)>, String> {
    let h = study.nominal.get(P::H);
    let r = study.sim_config().r;
    let follow = p.assumed_follows_true();
    let stable_at = |n: usize| -> Result<bool, String> {
        let mut q = p.clone();
        q.set(P::DELAY, n as f64 * h);
        if follow {
            q.set(P::ASSUMED_DELAY, f64::NAN);
        }
        Ok(stability(study, &q, kind)?.spectrum.stable())
    };
    let mut grid: Vec<usize> = (0..=max_steps).step_by(r).collect();
    if *grid.last().expect("0 is in the grid") != max_steps {
        grid.push(max_steps);
    }
    let flags: Vec<bool> = grid
        .par_iter()
        .map(|&n| stable_at(n))
        .collect::<Result<_, _>>()?;
    let mut out = Vec::new();
    let mut start = if flags[0] { Some(0) } else { None };
    for w in 1..grid.len() {
        if flags[w] == flags[w - 1] {
            continue;
        }
        // Bisect (a, b]: a has flags[w-1], b has flags[w].
        let (mut a, mut b) = (grid[w - 1], grid[w]);
        while b - a > 1 {
            let c = (a + b) / 2;
            if stable_at(c)? == flags[w - 1] {
                a = c;
            } else {
                b = c;
            }
        }
        if flags[w] {
            start = Some(b);
        } else {
            out.push((start.take().expect("open interval"), a));
        }
    }
    if let Some(s) = start {
        out.push((s, max_steps));
    }
    Ok(out)
}
