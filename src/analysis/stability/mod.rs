//! The exact sampled-data stability of the linear nominal loop, per joint and
//! controller, as mc-study runs it:
//!
//! - plant `ÿ = ka v(t − τ)`: the double integrator the controller's model assumes
//!   (`M̂ q̈ = u`, `u = M̂ v`), driven through the plant's delay line at resolution `h`;
//! - the true delay `τ = Nd h` split into `m` whole samples and a fraction `φ = f h`
//!   (`Nd = m R + f`, `R = Ts/h`): over `[kTs, (k+1)Ts)` the plant sees `v[k−m−1]` for
//!   the first `φ` seconds and `v[k−m]` for the rest, integrated exactly;
//! - the observer exactly as the engine runs it (the same ZOH matrices, the one-sample
//!   measurement lag of the sample order of docs/model.md §3, `v_applied = v[k−D]` over the interval);
//! - the predictor with its `D` buffered accelerations, and the PID's integrator.
//!
//! The loop is `x[k+1] = Φ x[k]` with
//! `x[k] = (y(kTs), ẏ(kTs), z[k], v[k], v[k−1], …, v[k−H+1], I[k])`, taken after the
//! controller has computed `v[k]`; the reference enters only as an input and drops out.
//! Its spectral radius ρ(Φ) decides stability (ρ < 1). The eigenvalues come from `faer`
//! (a maintained, pure-Rust dense eigensolver; `nalgebra`'s hangs on the shift matrices a
//! delay line makes: it hung for over 20 s on a 64 × 64 cyclic shift, where faer takes
//! about 2 ms).

pub mod cells;
pub mod continuous;
pub mod contour;
pub mod linear;

pub use linear::{
    ControllerStability, LINEAR_BUDGET_S, LinearStability, StudyStability, eig_seconds, linear_cost,
};

use crate::model::ControllerKind;
use crate::model::observer::DiscreteObserver;
use crate::model::sim::InstanceSpec;
use faer::Mat;
use faer::c64;

/// One joint's linear loop, in the engine's own discretization.
#[derive(Clone, Debug, PartialEq)]
pub struct LoopSpec {
    pub kind: ControllerKind,
    pub kp: f64,
    pub kd: f64,
    /// PID only.
    pub ki: f64,
    pub observer: DiscreteObserver,
    /// Prediction horizon in samples (0 for conventional ADRC).
    pub d: usize,
    pub ts: f64,
    /// Plant steps per sample.
    pub r: usize,
    /// True delay in plant steps.
    pub delay_steps: usize,
    /// Actuator gain of the joint.
    pub ka: f64,
}

impl LoopSpec {
    /// The loop of joint `j` of an engine job (its gains, horizon, observer, delay, `ka`).
    pub fn of(spec: &InstanceSpec, r: usize, j: usize) -> Self {
        let c = &spec.controller;
        LoopSpec {
            kind: c.kind,
            kp: c.kp[j],
            kd: c.kd[j],
            ki: c.ki[j],
            observer: c.observer.clone(),
            d: c.d,
            ts: c.ts,
            r,
            delay_steps: spec.delay_steps,
            ka: spec.arm.ka[j],
        }
    }

    fn law(&self) -> crate::model::controller::Law {
        self.kind.def().law
    }

    /// Length `H` of the `v` history in the state: the plant needs `v[k−m−1]` (when the
    /// delay has a fractional part) and the observer `v[k−D]`.
    pub fn history(&self) -> usize {
        let (m, f) = (self.delay_steps / self.r, self.delay_steps % self.r);
        (m + 1 + usize::from(f > 0)).max(self.d + 1)
    }

    /// State dimension: plant 2, observer 5 or 2, history `H`, integrator 1 (PID).
    pub fn dim(&self) -> usize {
        2 + self.observer.n + self.history() + usize::from(self.law().integrates())
    }

    /// The closed-loop transition matrix Φ, row-major.
    pub fn matrix(&self) -> Vec<Vec<f64>> {
        let n = self.dim();
        let no = self.observer.n;
        let hl = self.history();
        let (iz, ih, ii) = (2, 2 + no, 2 + no + hl);
        let unit = |i: usize| {
            let mut r = vec![0.0; n];
            r[i] = 1.0;
            r
        };
        let axpy = |acc: &mut Vec<f64>, a: f64, x: &[f64]| {
            for (o, xi) in acc.iter_mut().zip(x) {
                *o += a * xi;
            }
        };
        let hist = |i: usize| ih + i; // v[k − i]
        let mut phi = vec![vec![0.0; n]; n];

        // Plant over one sample: v[k−m−1] for φ = f h, then v[k−m] for Ts − φ.
        let (m, f) = (self.delay_steps / self.r, self.delay_steps % self.r);
        let ts = self.ts;
        let fr = ts * f as f64 / self.r as f64;
        let rest = ts - fr;
        phi[0][0] = 1.0;
        phi[0][1] = ts;
        phi[1][1] = 1.0;
        if f > 0 {
            phi[0][hist(m + 1)] += self.ka * (fr * fr / 2.0 + fr * rest);
            phi[1][hist(m + 1)] += self.ka * fr;
        }
        phi[0][hist(m)] += self.ka * rest * rest / 2.0;
        phi[1][hist(m)] += self.ka * rest;

        // Observer: z[k+1] = Φo z[k] + Γy y(kTs) + Γv v[k−D].
        let ob = &self.observer;
        let mut znew = vec![vec![0.0; n]; no];
        for (i, row) in znew.iter_mut().enumerate() {
            row[iz..iz + no].copy_from_slice(&ob.phi[i][..no]);
            row[0] += ob.gy[i];
            row[hist(self.d)] += ob.gv[i];
        }

        // Control law at k+1 from z[k+1] and the window v[k+1−D+j] = old v[k − (D−1−j)].
        let d = self.d as f64;
        let y0 = &znew[0];
        let y1 = &znew[1];
        let zero = vec![0.0; n];
        let rho = if self.law().cancels_disturbance() {
            &znew[2]
        } else {
            &zero
        };
        let mut s1 = rho.iter().map(|x| x * d).collect::<Vec<_>>();
        let mut sw = rho.iter().map(|x| x * d * d * 0.5).collect::<Vec<_>>();
        for j in 0..self.d {
            let u = unit(hist(self.d - 1 - j));
            axpy(&mut s1, 1.0, &u);
            axpy(&mut sw, d - j as f64 - 0.5, &u);
        }
        let mut ep0 = y0.clone();
        axpy(&mut ep0, ts * d, y1);
        axpy(&mut ep0, ts * ts, &sw);
        let mut ep1 = y1.clone();
        axpy(&mut ep1, ts, &s1);
        let mut v = vec![0.0; n];
        axpy(&mut v, -self.kp, &ep0);
        axpy(&mut v, -self.kd, &ep1);
        if self.law().integrates() {
            // I[k+1] = I[k] + Ts ε_p,0 ; v −= ki I[k+1].
            let mut integ = unit(ii);
            axpy(&mut integ, ts, &ep0);
            axpy(&mut v, -self.ki, &integ);
            phi[ii] = integ;
        }
        if self.law().cancels_disturbance() {
            axpy(&mut v, -1.0, rho);
        }
        for (i, row) in znew.into_iter().enumerate() {
            phi[iz + i] = row;
        }
        // History: v[k+1] on top, the rest shifted down.
        phi[hist(0)] = v;
        for i in 1..hl {
            phi[hist(i)] = unit(hist(i - 1));
        }
        phi
    }

    /// Eigenvalues of Φ.
    pub fn eigenvalues(&self) -> Result<Vec<c64>, String> {
        eigenvalues(&self.matrix())
    }

    /// Spectral radius and dominant eigenvalue.
    pub fn spectrum(&self) -> Result<Spectrum, String> {
        let ev = self.eigenvalues()?;
        Ok(Spectrum::of(&ev, self.ts))
    }
}

/// The eigenvalues of a dense row-major matrix (sequential faer: callers parallelize over
/// cells, and a fixed order of operations keeps reports byte-identical).
pub fn eigenvalues(rows: &[Vec<f64>]) -> Result<Vec<c64>, String> {
    let n = rows.len();
    if rows.iter().flatten().any(|x| !x.is_finite()) {
        return Err("the loop matrix has a non-finite entry".into());
    }
    let d = balance(rows);
    let a = Mat::<f64>::from_fn(n, n, |i, j| rows[i][j] * d[j] / d[i]);
    faer::set_global_parallelism(faer::Par::Seq);
    a.eigenvalues()
        .map_err(|e| format!("the eigenvalue iteration did not converge ({e:?})"))
}

/// Parlett–Reinsch balancing: powers of two `d` such that `D⁻¹ A D` has rows and columns
/// of comparable norms. The loop's states span many orders of magnitude (an angle beside
/// ρ̂2 in rad/s⁴, observer gains up to ψ0 ts ≈ 7.5e3), and eigenvalues of the observer's
/// fourfold cluster move with the fourth root of rounding errors, so balancing (what
/// LAPACK's `dgeev` does first) is what keeps them accurate. A similarity: the eigenvalues
/// are unchanged, and powers of two scale without rounding.
pub fn balance(rows: &[Vec<f64>]) -> Vec<f64> {
    let n = rows.len();
    let mut d = vec![1.0f64; n];
    loop {
        let mut done = true;
        for i in 0..n {
            let (mut c, mut r) = (0.0, 0.0);
            for j in 0..n {
                if j != i {
                    c += (rows[j][i] * d[i] / d[j]).abs();
                    r += (rows[i][j] * d[j] / d[i]).abs();
                }
            }
            if c == 0.0 || r == 0.0 {
                continue;
            }
            let s = c + r;
            let mut f = 1.0;
            let (mut c2, mut r2) = (c, r);
            while c2 < r2 / 2.0 {
                c2 *= 2.0;
                r2 /= 2.0;
                f *= 2.0;
            }
            while c2 >= r2 * 2.0 {
                c2 /= 2.0;
                r2 *= 2.0;
                f /= 2.0;
            }
            if c2 + r2 < 0.95 * s {
                d[i] *= f;
                done = false;
            }
        }
        if done {
            return d;
        }
    }
}

/// ρ(Φ) and the eigenvalue that attains it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spectrum {
    pub rho: f64,
    /// The dominant eigenvalue, the one with `im ≥ 0` of a complex pair.
    pub dominant: c64,
    /// Its continuous-time equivalent `ln(λ)/Ts` [1/s].
    pub s: c64,
}

impl Spectrum {
    pub fn of(ev: &[c64], ts: f64) -> Self {
        let mut best = c64::new(0.0, 0.0);
        let mut rho = 0.0;
        for &l in ev {
            let a = l.norm();
            // Prefer the upper member of a pair: ties within rounding go to im ≥ 0.
            if a > rho * (1.0 + 1e-12) || (a >= rho * (1.0 - 1e-12) && l.im > best.im) {
                rho = rho.max(a);
                best = l;
            }
        }
        let s = if rho > 0.0 {
            c64::new(rho.ln() / ts, best.im.atan2(best.re) / ts)
        } else {
            c64::new(f64::NEG_INFINITY, 0.0)
        };
        Spectrum {
            rho,
            dominant: best,
            s,
        }
    }

    pub fn stable(&self) -> bool {
        stable(self.rho)
    }
}

/// Whether a loop of spectral radius `rho` is exponentially stable.
pub fn stable(rho: f64) -> bool {
    rho < 1.0
}
