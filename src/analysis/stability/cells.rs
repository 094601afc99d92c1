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

/// The rightmost characteristic root of the continuous-time loop behind joint `joint`'s
/// sampled loop at `p` (see [`super::continuous`]), found by Newton's method from the
/// sampled loop's `ln λ / Ts`; `None` if no seed converged.
pub fn continuous_rightmost(
    study: &Study,
    p: &Params,
    kind: ControllerKind,
    joint: usize,
) -> Result<Option<faer::c64>, String> {
    // `joint` indexes `loops`, as in `CellStability::joint`.
    let l = loops(study, p, kind).swap_remove(joint);
    let obs = crate::study::expand::continuous_observer(p, kind);
    let seeds: Vec<faer::c64> = l
        .eigenvalues()?
        .iter()
        .filter(|z| z.norm() > 1e-3)
        .map(|z| faer::c64::new(z.norm().ln(), z.im.atan2(z.re)) / l.ts)
        .collect();
    let c = super::continuous::ContinuousLoop::of(&l, obs);
    Ok(c.roots_from(&seeds).first().copied())
}

/// Over one controller's cells' ρ: how many are stable, and the smallest and largest ρ.
pub fn rho_summary(rho: &[f64]) -> (usize, f64, f64) {
    let n_stable = rho.iter().filter(|&&x| super::stable(x)).count();
    let (lo, hi) = rho
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &x| (a.min(x), b.max(x)));
    (n_stable, lo, hi)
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

/// ρ over the plane of the first two sweep axes, refined `refine.0` and `refine.1` times
/// between neighbouring axis values (linear in value between them, which is how the
/// heatmaps lay out cells); the remaining axes at their first value. `grid[j][i]`, with
/// point `(i, j)` at cell coordinates `(i / refine.0, j / refine.1)`.
pub fn plane(
    study: &Study,
    kind: ControllerKind,
    refine: (usize, usize),
) -> Result<Vec<Vec<f64>>, String> {
    let (ax, ay) = (&study.sweep[0], &study.sweep[1]);
    let along = |vals: &[f64], t: usize, refine: usize| -> f64 {
        let (i, f) = (t / refine, t % refine);
        if f == 0 {
            vals[i]
        } else {
            let w = f as f64 / refine as f64;
            vals[i] * (1.0 - w) + vals[i + 1] * w
        }
    };
    let nx = (ax.values.len() - 1) * refine.0 + 1;
    let ny = (ay.values.len() - 1) * refine.1 + 1;
    let base = study.cell_params(0);
    (0..ny)
        .into_par_iter()
        .map(|j| {
            (0..nx)
                .map(|i| {
                    let mut p = base.clone();
                    p.set_def(ax.def, ax.joint, along(&ax.values, i, refine.0));
                    p.set_def(ay.def, ay.joint, along(&ay.values, j, refine.1));
                    stability(study, &p, kind).map(|s| s.spectrum.rho)
                })
                .collect()
        })
        .collect()
}

/// Points per axis of the refined plane behind the drawn boundary.
pub const BOUNDARY_POINTS: usize = 25;

/// The ρ = 1 line over the heatmap of the first two sweep axes, as segments in the
/// heatmaps' cell units (cell `(i, j)` spans `[i, i+1] × [j, j+1]`, its value at the
/// centre): marching squares on ρ computed on a grid refined to about
/// [`BOUNDARY_POINTS`] points per axis. Empty where ρ is on one side of 1 everywhere.
pub fn boundary(study: &Study, kind: ControllerKind) -> Result<Vec<[(f64, f64); 2]>, String> {
    let refine = |n: usize| (BOUNDARY_POINTS - 1).div_ceil(n.max(2) - 1);
    let (rx, ry) = (
        refine(study.sweep[0].values.len()),
        refine(study.sweep[1].values.len()),
    );
    let grid = plane(study, kind, (rx, ry))?;
    Ok(super::contour::segments(&grid, 1.0)
        .into_iter()
        .map(|seg| seg.map(|(x, y)| (x / rx as f64 + 0.5, y / ry as f64 + 0.5)))
        .collect())
}

/// Evaluates stability at true delays (plant steps) for one cell's other settings, the
/// assumed delay following the true one or fixed, as the study says; remembers what it saw
/// so cells that differ only in their delay share the work.
pub struct DelayScan<'a> {
    study: &'a Study,
    p: Params,
    kind: ControllerKind,
    memo: std::collections::HashMap<usize, bool>,
}

/// The stable interval of true delay around a cell's own, in plant steps (inclusive).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DelayInterval {
    pub lo: usize,
    pub hi: usize,
    /// `hi` is the scan limit: stable at least that far.
    pub hi_capped: bool,
}

impl<'a> DelayScan<'a> {
    pub fn new(study: &'a Study, p: &Params, kind: ControllerKind) -> Self {
        DelayScan {
            study,
            p: p.clone(),
            kind,
            memo: Default::default(),
        }
    }

    fn eval(&self, n: usize) -> Result<bool, String> {
        let mut q = self.p.clone();
        q.set(P::DELAY, n as f64 * self.study.nominal.get(P::H));
        Ok(stability(self.study, &q, self.kind)?.spectrum.stable())
    }

    pub fn stable_at(&mut self, n: usize) -> Result<bool, String> {
        if let Some(&b) = self.memo.get(&n) {
            return Ok(b);
        }
        let b = self.eval(n)?;
        self.memo.insert(n, b);
        Ok(b)
    }

    /// Evaluates the scan points `first, first ± r, …` (as many as there are threads,
    /// twice over, within `0 ..= max`) in parallel ahead of the walk that will ask for them.
    fn prefetch(&mut self, first: usize, r: usize, up: bool, max: usize) -> Result<(), String> {
        let k = 2 * rayon::current_num_threads();
        let pts: Vec<usize> = (0..k)
            .filter_map(|i| {
                if up {
                    Some((first + i * r).min(max))
                } else {
                    first.checked_sub(i * r)
                }
            })
            .filter(|n| !self.memo.contains_key(n))
            .collect();
        let flags: Vec<bool> = pts
            .par_iter()
            .map(|&n| self.eval(n))
            .collect::<Result<_, _>>()?;
        self.memo.extend(pts.into_iter().zip(flags));
        Ok(())
    }

    /// The largest interval `[lo, hi] ∋ n0` of stable delays within `0 ..= max_steps`,
    /// or `None` where `n0` itself is unstable. Scanned outward from `n0` at one-sample
    /// steps, each end bisected to one plant step: an unstable window narrower than a
    /// sample between two stable scan points can be missed.
    pub fn interval_around(
        &mut self,
        n0: usize,
        max_steps: usize,
    ) -> Result<Option<DelayInterval>, String> {
        if !self.stable_at(n0)? {
            return Ok(None);
        }
        let r = self.study.sim_config().r;
        let (hi, hi_capped) = self.walk(n0, r, true, max_steps)?;
        let (lo, _) = self.walk(n0, r, false, max_steps)?;
        Ok(Some(DelayInterval { lo, hi, hi_capped }))
    }

    /// From the stable `n0`, steps of `r` up (to `max`) or down (to 0) until the first
    /// unstable point, then bisects to the last stable one. Returns it, and whether the
    /// walk reached its end stable.
    fn walk(&mut self, n0: usize, r: usize, up: bool, max: usize) -> Result<(usize, bool), String> {
        let mut a = n0;
        loop {
            let end = if up { a >= max } else { a == 0 };
            if end {
                return Ok((a, true));
            }
            let b = if up {
                (a + r).min(max)
            } else {
                a.saturating_sub(r)
            };
            if !self.memo.contains_key(&b) {
                self.prefetch(b, r, up, max)?;
            }
            if self.stable_at(b)? {
                a = b;
                continue;
            }
            // a stable, b unstable: bisect to neighbours.
            let (mut s, mut u) = (a, b);
            while s.abs_diff(u) > 1 {
                let c = (s + u) / 2;
                if self.stable_at(c)? {
                    s = c;
                } else {
                    u = c;
                }
            }
            return Ok((s, false));
        }
    }
}

/// The stable delay interval around each cell's true delay, per controller and cell.
/// Cells that differ only in their delay share one scan.
pub fn margins(study: &Study, max_delay: f64) -> Result<Vec<Vec<Option<DelayInterval>>>, String> {
    let h = study.nominal.get(P::H);
    let max_steps = (max_delay / h).round() as usize;
    study
        .controllers
        .par_iter()
        .map(|&kind| {
            // Group cells by their settings other than the true delay.
            let mut groups: Vec<(Vec<u64>, Vec<u64>)> = Vec::new();
            for cell in 0..study.n_cells() {
                let mut p = study.cell_params(cell);
                p.set(P::DELAY, 0.0);
                let key: Vec<u64> = p.v.iter().map(|x| x.to_bits()).collect();
                match groups.iter_mut().find(|g| g.0 == key) {
                    Some(g) => g.1.push(cell),
                    None => groups.push((key, vec![cell])),
                }
            }
            let found: Vec<Vec<(u64, Option<DelayInterval>)>> = groups
                .par_iter()
                .map(|(_, cells)| {
                    let p = study.cell_params(cells[0]);
                    let mut scan = DelayScan::new(study, &p, kind);
                    cells
                        .iter()
                        .map(|&c| {
                            let n0 = study.cell_params(c).delay_steps();
                            scan.interval_around(n0, max_steps.max(n0))
                                .map(|iv| (c, iv))
                        })
                        .collect::<Result<Vec<_>, String>>()
                })
                .collect::<Result<_, _>>()?;
            let mut out = vec![None; study.n_cells() as usize];
            for (c, iv) in found.into_iter().flatten() {
                out[c as usize] = iv;
            }
            Ok(out)
        })
        .collect()
}

/// The continuous-time loop's rightmost root per controller and cell, behind the joint
/// whose sampled loop is the less stable.
pub fn continuous_roots(
    study: &Study,
    rho: &[Vec<CellStability>],
) -> Result<Vec<Vec<Option<faer::c64>>>, String> {
    study
        .controllers
        .iter()
        .enumerate()
        .map(|(ci, &k)| {
            (0..study.n_cells())
                .into_par_iter()
                .map(|c| {
                    continuous_rightmost(study, &study.cell_params(c), k, rho[ci][c as usize].joint)
                })
                .collect::<Result<Vec<_>, String>>()
        })
        .collect::<Result<_, _>>()
}
