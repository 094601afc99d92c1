//! The planar two-link arm of model.md section 1: mass matrix, Coriolis, gravity,
//! friction, and the two transmissions (dead-zone backlash spring, rigid), integrated by
//! classical RK4 with the torque held over the step.

use super::real::Real;

/// Physical parameters of one arm (true or nominal), in SI units (model.md section 1).
#[derive(Clone, Debug, PartialEq)]
pub struct ArmParams {
    pub l1: f64,
    pub l2: f64,
    pub lc1: f64,
    pub lc2: f64,
    pub m1: f64,
    pub m2: f64,
    pub i1: f64,
    pub i2: f64,
    pub g0: f64,
    pub b: [f64; 2],
    pub fc: [f64; 2],
    pub vs: f64,
    pub jm: f64,
    pub bm: f64,
    pub ks: f64,
    pub cs: f64,
    pub alpha: [f64; 2],
    pub ka: [f64; 2],
    pub umax: [f64; 2],
}

impl Default for ArmParams {
    /// model.md's defaults.
    fn default() -> Self {
        ArmParams {
            l1: 0.2,
            l2: 0.2,
            lc1: 0.1,
            lc2: 0.1,
            m1: 1.0,
            m2: 0.6,
            i1: 0.0033,
            i2: 0.002,
            g0: 9.81,
            b: [0.05; 2],
            fc: [0.05; 2],
            vs: 0.01,
            jm: 0.005,
            bm: 0.01,
            ks: 300.0,
            cs: 0.5,
            alpha: [0.0; 2],
            ka: [1.0; 2],
            umax: [10.0; 2],
        }
    }
}

/// The arm with its constants folded into the lumped coefficients the equations use.
#[derive(Clone, Copy, Debug)]
pub struct Arm<T: Real> {
    /// M11 = a1 + 2 a2 cos q2, M12 = a3 + a2 cos q2, M22 = a3; h = a2 sin q2.
    pub a1: T,
    pub a2: T,
    pub a3: T,
    /// g = (g1 cos q1 + g2 cos(q1+q2), g2 cos(q1+q2)).
    pub g1: T,
    pub g2: T,
    pub b: T::V2,
    pub fc: T::V2,
    pub inv_vs: T,
    pub jm: T,
    pub inv_jm: T,
    pub bm: T,
    pub ks: T,
    pub cs: T,
    pub alpha: T::V2,
    pub l1: T,
    pub l2: T,
}

/// Plant state `(q, q̇, θm, θ̇m)`; the rigid transmission keeps `θm ≡ q` and ignores the
/// motor half.
#[derive(Clone, Copy, Debug)]
pub struct State<T: Real> {
    pub q: T::V2,
    pub qd: T::V2,
    pub th: T::V2,
    pub thd: T::V2,
}

impl<T: Real> State<T> {
    /// `self + a·k`, the RK4 stage update.
    #[inline(always)]
    pub fn axpy(&self, k: &State<T>, a: T) -> State<T> {
        State {
            q: self.q + k.q * a,
            qd: self.qd + k.qd * a,
            th: self.th + k.th * a,
            thd: self.thd + k.thd * a,
        }
    }
}

impl<T: Real> Arm<T> {
    pub fn new(p: &ArmParams) -> Self {
        let c = T::c;
        Arm {
            a1: c(p.i1 + p.i2 + p.m1 * p.lc1 * p.lc1 + p.m2 * (p.l1 * p.l1 + p.lc2 * p.lc2)),
            a2: c(p.m2 * p.l1 * p.lc2),
            a3: c(p.i2 + p.m2 * p.lc2 * p.lc2),
            g1: c((p.m1 * p.lc1 + p.m2 * p.l1) * p.g0),
            g2: c(p.m2 * p.lc2 * p.g0),
            b: T::from2(p.b),
            fc: T::from2(p.fc),
            inv_vs: c(1.0 / p.vs),
            jm: c(p.jm),
            inv_jm: c(1.0 / p.jm),
            bm: c(p.bm),
            ks: c(p.ks),
            cs: c(p.cs),
            alpha: T::from2(p.alpha),
            l1: c(p.l1),
            l2: c(p.l2),
        }
    }

    /// Link mass matrix M(q) from cos q2, plus `extra` on the diagonal (Jm for M̂).
    #[inline(always)]
    pub fn mass(&self, c2: T, extra: T) -> T::M2 {
        let two = T::c(2.0);
        let m11 = self.a1 + two * self.a2 * c2 + extra;
        let m12 = self.a3 + self.a2 * c2;
        let m22 = self.a3 + extra;
        T::m2(T::v2(m11, m12), T::v2(m12, m22))
    }

    /// Gravity torque g(q).
    #[inline(always)]
    pub fn gravity(&self, q: T::V2) -> T::V2 {
        let c1 = T::x(q).cos();
        let c12 = (T::x(q) + T::y(q)).cos();
        T::v2(self.g1 * c1 + self.g2 * c12, self.g2 * c12)
    }

    /// End-effector position FK(q).
    #[inline(always)]
    pub fn fk(&self, q: T::V2) -> T::V2 {
        let (s1, c1) = T::x(q).sin_cos();
        let (s12, c12) = (T::x(q) + T::y(q)).sin_cos();
        T::v2(self.l1 * c1 + self.l2 * c12, self.l1 * s1 + self.l2 * s12)
    }

    /// `C(q,q̇)q̇ + g(q) + F(q̇)` and the mass matrix (plus `extra` on its diagonal).
    #[inline(always)]
    fn link_bias(&self, q: T::V2, qd: T::V2, extra: T) -> (T::M2, T::V2) {
        let (s1, c1) = T::x(q).sin_cos();
        let (s2, c2) = T::y(q).sin_cos();
        let c12 = c1 * c2 - s1 * s2;
        let (qd1, qd2) = (T::x(qd), T::y(qd));
        let h = self.a2 * s2;
        let two = T::c(2.0);
        let coriolis = T::v2(-h * qd2 * (two * qd1 + qd2), h * qd1 * qd1);
        let grav = T::v2(self.g1 * c1 + self.g2 * c12, self.g2 * c12);
        let fric = T::cmul(self.b, qd)
            + T::cmul(
                self.fc,
                T::v2((qd1 * self.inv_vs).tanh(), (qd2 * self.inv_vs).tanh()),
            );
        (self.mass(c2, extra), coriolis + grav + fric)
    }

    /// Transmission torque τs of the dead-zone spring (Nordin & Gutman), per joint.
    #[inline(always)]
    pub fn spring(&self, delta: T, ddelta: T, alpha: T) -> T {
        let zero = T::zero();
        if delta > alpha {
            self.ks * (delta - alpha) + self.cs * ddelta
        } else if delta < -alpha {
            self.ks * (delta + alpha) + self.cs * ddelta
        } else {
            zero
        }
    }

    /// State derivative under applied torque `ud`. `BACKLASH` picks the transmission at
    /// compile time so the step loop never branches on configuration.
    #[inline(always)]
    pub fn deriv<const BACKLASH: bool>(&self, x: &State<T>, ud: T::V2) -> State<T> {
        if BACKLASH {
            let (m, bias) = self.link_bias(x.q, x.qd, T::zero());
            let delta = x.th - x.q;
            let ddelta = x.thd - x.qd;
            let ts = T::v2(
                self.spring(T::x(delta), T::x(ddelta), T::x(self.alpha)),
                self.spring(T::y(delta), T::y(ddelta), T::y(self.alpha)),
            );
            let qdd = T::inverse(m) * (ts - bias);
            let thdd = (ud - ts - x.thd * self.bm) * self.inv_jm;
            State {
                q: x.qd,
                qd: qdd,
                th: x.thd,
                thd: thdd,
            }
        } else {
            // (M + Jm I) q̈ + C q̇ + g + F + bm q̇ = ud
            let (m, bias) = self.link_bias(x.q, x.qd, self.jm);
            let qdd = T::inverse(m) * (ud - bias - x.qd * self.bm);
            let z = T::splat(T::zero());
            State {
                q: x.qd,
                qd: qdd,
                th: z,
                thd: z,
            }
        }
    }

    /// One classical RK4 step of length `h` with `ud` held.
    #[inline(always)]
    pub fn rk4<const BACKLASH: bool>(&self, x: &State<T>, ud: T::V2, h: T) -> State<T> {
        let half = h * T::c(0.5);
        let k1 = self.deriv::<BACKLASH>(x, ud);
        let k2 = self.deriv::<BACKLASH>(&x.axpy(&k1, half), ud);
        let k3 = self.deriv::<BACKLASH>(&x.axpy(&k2, half), ud);
        let k4 = self.deriv::<BACKLASH>(&x.axpy(&k3, h), ud);
        let sixth = h / T::c(6.0);
        let two = T::c(2.0);
        State {
            q: x.q + (k1.q + (k2.q + k3.q) * two + k4.q) * sixth,
            qd: x.qd + (k1.qd + (k2.qd + k3.qd) * two + k4.qd) * sixth,
            th: x.th + (k1.th + (k2.th + k3.th) * two + k4.th) * sixth,
            thd: x.thd + (k1.thd + (k2.thd + k3.thd) * two + k4.thd) * sixth,
        }
    }

    /// Total mechanical energy (kinetic + gravity + spring); conserved without friction,
    /// damping and input. The rigid transmission's motor inertia moves with the link.
    pub fn energy<const BACKLASH: bool>(&self, x: &State<T>) -> T {
        let half = T::c(0.5);
        let c2 = T::y(x.q).cos();
        let extra = if BACKLASH { T::zero() } else { self.jm };
        let m = self.mass(c2, extra);
        let kin = half * T::dot(x.qd, m * x.qd);
        let pot = self.g1 * T::x(x.q).sin() + self.g2 * (T::x(x.q) + T::y(x.q)).sin();
        if !BACKLASH {
            return kin + pot;
        }
        let dz = |d: T, a: T| {
            if d > a {
                d - a
            } else if d < -a {
                d + a
            } else {
                T::zero()
            }
        };
        let delta = x.th - x.q;
        let s1 = dz(T::x(delta), T::x(self.alpha));
        let s2 = dz(T::y(delta), T::y(self.alpha));
        kin + half * self.jm * T::dot(x.thd, x.thd) + half * self.ks * (s1 * s1 + s2 * s2) + pot
    }
}
