//! The continuous-time closed loop behind the sampled one:
//! the controller of docs/model.md §3 with the sampling removed, per joint, on `ÿ = ka v(t − τ)`:
//! the observer driven by `y` and `v(t − τ̂)`, the predictor's sums as integrals over the
//! horizon, `v = −kp ε_p,0 − kd ε_p,1 − ρ̂0` (or `− ki ∫ε_p,0` for the PID). In the Laplace
//! domain every signal is a multiple of `V(s)`, and the loop's characteristic function is
//!
//! `Δ(s) = 1 + kp (Ŵ0 + τ̂ Ŵ1 + A2 + τ̂²/2 Ŵρ) + kd (Ŵ1 + A1 + τ̂ Ŵρ) + Ŵρ` (ADRC), with
//! `Ŵ = (sI − F)⁻¹ (Gv e^{−sτ̂} + Gy ka e^{−sτ}/s²)` the observer's response,
//! `A1 = (1 − e^{−sτ̂})/s` and `A2 = (1 − e^{−sτ̂}(1 + sτ̂))/s²` the horizon integrals of
//! the buffered `v`; for the PID `ρ̂0 ≡ 0` and `+ ki (Ŵ0 + τ̂ Ŵ1 + A2)/s`.
//!
//! Its zeros are the loop's characteristic roots: infinitely many (a delay system), so the
//! rightmost ones are found by Newton's method from the sampled loop's eigenvalues
//! `ln(λ)/Ts`, which approximate them (the sampled loop adds the hold and the one-sample
//! measurement lag). The paper's Fig. 4 plots such rightmost roots for its equation (12);
//! that equation is not in this project, so this is the loop of docs/model.md §3, not a transcription.

use super::LoopSpec;
use crate::model::ControllerKind;
use crate::model::observer::ContinuousObserver;
use faer::c64;
use faer::prelude::Solve;

/// One joint's continuous-time loop.
#[derive(Clone, Debug)]
pub struct ContinuousLoop {
    pub kind: ControllerKind,
    pub kp: f64,
    pub kd: f64,
    pub ki: f64,
    pub observer: ContinuousObserver,
    /// True and assumed delay [s].
    pub tau: f64,
    pub tau_hat: f64,
    pub ka: f64,
}

impl ContinuousLoop {
    /// The continuous loop behind a sampled one: the same gains and delays, the observer
    /// before discretization.
    pub fn of(l: &LoopSpec, observer: ContinuousObserver) -> Self {
        let h = l.ts / l.r as f64;
        ContinuousLoop {
            kind: l.kind,
            kp: l.kp,
            kd: l.kd,
            ki: l.ki,
            observer,
            tau: l.delay_steps as f64 * h,
            tau_hat: l.d as f64 * l.ts,
            ka: l.ka,
        }
    }

    fn law(&self) -> crate::model::controller::Law {
        self.kind.def().law
    }

    /// `Δ(s)`; its zeros are the characteristic roots.
    pub fn delta(&self, s: c64) -> c64 {
        let n = self.observer.n;
        let one = c64::new(1.0, 0.0);
        let eh = (-s * self.tau_hat).exp();
        let et = (-s * self.tau).exp();
        let y_per_v = et * self.ka / (s * s);
        let m = faer::Mat::<c64>::from_fn(n, n, |i, j| {
            let d = if i == j { s } else { c64::new(0.0, 0.0) };
            d - c64::new(self.observer.f[(i, j)], 0.0)
        });
        let b = faer::Mat::<c64>::from_fn(n, 1, |i, _| {
            eh * self.observer.gv[i] + y_per_v * self.observer.gy[i]
        });
        let w = m.partial_piv_lu().solve(&b);
        let th = self.tau_hat;
        let a1 = (one - eh) / s;
        let a2 = (one - eh * (one + s * th)) / (s * s);
        let (w0, w1) = (w[(0, 0)], w[(1, 0)]);
        let wr = if self.law().cancels_disturbance() {
            w[(2, 0)]
        } else {
            c64::new(0.0, 0.0)
        };
        let e0 = w0 + w1 * th + a2 + wr * (th * th / 2.0);
        let e1 = w1 + a1 + wr * th;
        let mut d = one + e0 * self.kp + e1 * self.kd;
        if self.law().integrates() {
            d += e0 * self.ki / s;
        }
        if self.law().cancels_disturbance() {
            d += wr;
        }
        d
    }

    /// The characteristic quasi-polynomial `χ(s) = Δ(s) · det(sI − F) · s² (· s for the PID)`:
    /// `Δ` has poles where the observer and the plant's double integrator do, and the
    /// observer's modes are roots of `χ` though not of `Δ` (at `τ = τ̂` they separate, as in
    /// the sampled loop). `det(sI − F) = sⁿ + Σ l_i s^{n−1−i}` for this observer form.
    pub fn chi(&self, s: c64) -> c64 {
        let n = self.observer.n;
        let mut det = c64::new(1.0, 0.0);
        for i in 0..n {
            det = det * s + self.observer.gy[i];
        }
        let mut x = self.delta(s) * det * s * s;
        if self.law().integrates() {
            x *= s;
        }
        x
    }

    /// Newton's method on `χ` from `s0` (derivative by central differences); `None` if it
    /// does not converge (a step below 1e-8 relative, after which a simple root is exact
    /// to rounding by quadratic convergence) within 200 steps. Multiple roots (the designs'
    /// `(s + λ)³`, `(s + ωn)⁴`) converge only linearly, hence the many steps, and only to
    /// about 1e-8 relative: near them χ is rounding noise below the m-th power of that.
    pub fn newton(&self, s0: c64) -> Option<c64> {
        let f0 = self.chi(s0).norm();
        let mut s = s0;
        // The best iterate: where a multiple root's χ sinks into rounding noise before the
        // step criterion is met, it is accepted if |χ| fell by eight orders from the seed.
        let mut best = (f0, s0);
        for _ in 0..200 {
            let f = self.chi(s);
            if f.norm() < best.0 {
                best = (f.norm(), s);
            }
            let hs = 1e-6 * (1.0 + s.norm());
            let df = (self.chi(s + hs) - self.chi(s - hs)) / (2.0 * hs);
            if !df.is_finite() || df.norm() == 0.0 {
                break;
            }
            let step = f / df;
            s -= step;
            if !s.is_finite() {
                break;
            }
            if step.norm() < 1e-8 * (1.0 + s.norm()) {
                return Some(s);
            }
        }
        (best.0 < 1e-8 * f0).then_some(best.1)
    }

    /// The rightmost characteristic roots reached from the seeds (e.g. a sampled loop's
    /// `ln λ / Ts`), distinct to 1e-5, sorted by real part, rightmost first. Roots at the
    /// removable points `s = 0` are dropped.
    pub fn roots_from(&self, seeds: &[c64]) -> Vec<c64> {
        let mut out: Vec<c64> = Vec::new();
        for &z in seeds {
            if let Some(r) = self.newton(z) {
                if r.norm() < 1e-6 {
                    continue;
                }
                if !out
                    .iter()
                    .any(|q| (*q - r).norm() < 1e-5 * (1.0 + r.norm()))
                {
                    out.push(r);
                }
            }
        }
        out.sort_by(|a, b| b.re.total_cmp(&a.re));
        out
    }
}
