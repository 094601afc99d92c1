//! Reference trajectories (docs/model.md §2): the paper's circle through the nominal
//! arm's inverse kinematics with analytic derivatives, and independent joint sines; and
//! the tables the engines read them from, precomputed once per study in float64.

use super::real::Real;

/// Which trajectory the arm follows.
#[derive(Clone, Debug, PartialEq)]
pub enum Reference {
    /// `x* = xc + r cos(ωr t)`, `y* = yc + r sin(ωr t)`.
    Circle {
        center: [f64; 2],
        radius: f64,
        omega: f64,
        /// Elbow down: `q2 = +acos(..)`; up: `q2 = -acos(..)`.
        elbow_up: bool,
    },
    /// `q*i = ai + bi sin(ωi t)`.
    JointSine {
        a: [f64; 2],
        b: [f64; 2],
        omega: [f64; 2],
    },
}

/// The reference at one time: joint angle, velocity, acceleration, task-space point.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RefPoint {
    pub q: [f64; 2],
    pub qd: [f64; 2],
    pub qdd: [f64; 2],
    pub p: [f64; 2],
}

/// Why a reference point cannot be tracked.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RefError {
    #[error(
        "the circle leaves the arm's reach at t = {t:.4} s: point ({x:.4}, {y:.4}) m is {dist:.4} m from the base, reachable is [{rmin:.4}, {rmax:.4}] m"
    )]
    OutOfReach {
        t: f64,
        x: f64,
        y: f64,
        dist: f64,
        rmin: f64,
        rmax: f64,
    },
    #[error(
        "the circle passes a singular pose at t = {t:.4} s: point ({x:.4}, {y:.4}) m needs |sin q2| = {s2:.2e} < 1e-3 (arm stretched or folded)"
    )]
    Singular { t: f64, x: f64, y: f64, s2: f64 },
}

/// Forward kinematics of a two-link arm with link lengths `l`.
pub fn fk(l: [f64; 2], q: [f64; 2]) -> [f64; 2] {
    let (q1, q12) = (q[0], q[0] + q[1]);
    [
        l[0] * q1.cos() + l[1] * q12.cos(),
        l[0] * q1.sin() + l[1] * q12.sin(),
    ]
}

impl Reference {
    /// Evaluates the reference at `t` for link lengths `l` (the nominal arm's).
    pub fn eval(&self, l: [f64; 2], t: f64) -> Result<RefPoint, RefError> {
        match *self {
            Reference::JointSine { a, b, omega } => {
                let mut r = RefPoint::default();
                for i in 0..2 {
                    let (s, c) = (omega[i] * t).sin_cos();
                    r.q[i] = a[i] + b[i] * s;
                    r.qd[i] = b[i] * omega[i] * c;
                    r.qdd[i] = -b[i] * omega[i] * omega[i] * s;
                }
                r.p = fk(l, r.q);
                Ok(r)
            }
            Reference::Circle {
                center,
                radius,
                omega,
                elbow_up,
            } => {
                let (s, c) = (omega * t).sin_cos();
                let p = [center[0] + radius * c, center[1] + radius * s];
                let pd = [-radius * omega * s, radius * omega * c];
                let pdd = [-radius * omega * omega * c, -radius * omega * omega * s];
                let (l1, l2) = (l[0], l[1]);
                let d2 = p[0] * p[0] + p[1] * p[1];
                let c2 = (d2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
                if !(-1.0..=1.0).contains(&c2) {
                    return Err(RefError::OutOfReach {
                        t,
                        x: p[0],
                        y: p[1],
                        dist: d2.sqrt(),
                        rmin: (l1 - l2).abs(),
                        rmax: l1 + l2,
                    });
                }
                let q2 = if elbow_up { -c2.acos() } else { c2.acos() };
                let s2 = q2.sin();
                if s2.abs() < 1e-3 {
                    return Err(RefError::Singular {
                        t,
                        x: p[0],
                        y: p[1],
                        s2: s2.abs(),
                    });
                }
                let q1 = p[1].atan2(p[0]) - (l2 * s2).atan2(l1 + l2 * c2);
                let q = [q1, q2];
                // J = dFK/dq; q̇ = J⁻¹ ẋ; q̈ = J⁻¹ (ẍ − J̇ q̇).
                let (s1, c1) = q1.sin_cos();
                let (s12, c12) = (q1 + q2).sin_cos();
                let j = [
                    [-l1 * s1 - l2 * s12, -l2 * s12],
                    [l1 * c1 + l2 * c12, l2 * c12],
                ];
                let solve = |r: [f64; 2]| {
                    let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
                    [
                        (j[1][1] * r[0] - j[0][1] * r[1]) / det,
                        (j[0][0] * r[1] - j[1][0] * r[0]) / det,
                    ]
                };
                let qd = solve(pd);
                let w12 = qd[0] + qd[1];
                let jd = [
                    [-l1 * c1 * qd[0] - l2 * c12 * w12, -l2 * c12 * w12],
                    [-l1 * s1 * qd[0] - l2 * s12 * w12, -l2 * s12 * w12],
                ];
                let jdqd = [
                    jd[0][0] * qd[0] + jd[0][1] * qd[1],
                    jd[1][0] * qd[0] + jd[1][1] * qd[1],
                ];
                let qdd = solve([pdd[0] - jdqd[0], pdd[1] - jdqd[1]]);
                Ok(RefPoint { q, qd, qdd, p })
            }
        }
    }
}

/// The reference sampled where the engines need it: `q*` and the task-space target on
/// the plant grid `n h` (metrics), and `(q*, q̇*, q̈*)` on the sample grid `k Ts`, extended
/// past `T` by the longest prediction horizon.
#[derive(Clone, Debug)]
pub struct RefTable<T: Real> {
    pub q: Vec<T::V2>,
    /// q̇* on the plant grid (the GPU engine integrates deviations from it).
    pub qd: Vec<T::V2>,
    pub p: Vec<T::V2>,
    pub samp: Vec<[T::V2; 3]>,
}

impl<T: Real> RefTable<T> {
    /// `n_steps` plant steps of `h`, `r` steps per sample, `extra` samples past the end.
    /// Every point is checked, so an unreachable or singular point is found here.
    pub fn build(
        reference: &Reference,
        l: [f64; 2],
        h: f64,
        n_steps: usize,
        r: usize,
        extra: usize,
    ) -> Result<Self, RefError> {
        let mut q = Vec::with_capacity(n_steps + 1);
        let mut p = Vec::with_capacity(n_steps + 1);
        let mut qd = Vec::with_capacity(n_steps + 1);
        for n in 0..=n_steps {
            let pt = reference.eval(l, n as f64 * h)?;
            q.push(T::from2(pt.q));
            qd.push(T::from2(pt.qd));
            p.push(T::from2(pt.p));
        }
        let ts = h * r as f64;
        let n_samp = n_steps / r + extra + 1;
        let mut samp = Vec::with_capacity(n_samp);
        for k in 0..n_samp {
            let pt = reference.eval(l, k as f64 * ts)?;
            samp.push([T::from2(pt.q), T::from2(pt.qd), T::from2(pt.qdd)]);
        }
        Ok(RefTable { q, qd, p, samp })
    }
}
