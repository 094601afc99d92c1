//! The planar two-link arm of docs/model.md §1: mass matrix, Coriolis, gravity,
//! friction, and the two transmissions (dead-zone backlash spring, rigid), integrated by
//! classical RK4 with the torque held over the step.

use super::real::Real;

/// Physical parameters of one arm (true or nominal), in SI units (docs/model.md §1).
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
    /// `plant.kind = "double_integrator"`: the linear nominal plant `q̈ = ud` per joint
    /// (no inertia coupling, gravity, friction or transmission; link lengths kept for the
    /// reference and the end-effector metrics). Built as the rigid arm with unit decoupled
    /// inertia, so every engine runs it unchanged.
    pub double_integrator: bool,
}

impl Default for ArmParams {
    /// the defaults of docs/model.md §1.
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
            double_integrator: false,
        }
    }
}

/// The arm's coefficients, listed once: the callback `$then` gets the list (each name with
/// its doc lines). From it come [`Arm`] itself, the CPU lanes' transposed copy
/// (`engine::lanes`), the GPU's `GpuArm` in Rust and in WGSL, and its packer
/// (`engine::layout`). A new coefficient is a line here, its value in [`Arm::new`], and
/// its use in the equations (here, in `engine::step` and in `shaders/step.wgsl`).
macro_rules! arm_fields {
    ($then:ident) => {
        $then! {
            /// M11 = a1 + 2 a2 cos q2, M12 = a3 + a2 cos q2, M22 = a3; h = a2 sin q2.
            a1,
            a2,
            a3,
            /// g = (g1 cos q1 + g2 cos(q1+q2), g2 cos(q1+q2)).
            g1,
            g2,
            /// Viscous friction per joint.
            b1,
            b2,
            /// Coulomb friction per joint, smoothed as `tanh(q̇ / vs)`; `inv_vs = 1 / vs`.
            fc1,
            fc2,
            inv_vs,
            /// Motor inertia and its inverse, motor damping.
            jm,
            inv_jm,
            bm,
            /// Stiffness and damping of the backlash's dead-zone spring.
            ks,
            cs,
            /// Backlash half-gap per joint.
            alpha1,
            alpha2,
            /// Link lengths.
            l1,
            l2,
        }
    };
}
pub(crate) use arm_fields;

/// Declares [`Arm`] from the list of [`arm_fields`].
macro_rules! declare_arm {
    ($($(#[doc = $d:literal])* $f:ident,)*) => {
        /// The arm with its constants folded into the lumped coefficients the equations use.
        #[derive(Clone, Copy, Debug, Default)]
        pub struct Arm<T: Real> {
            $($(#[doc = $d])* pub $f: T,)*
        }
    };
}
arm_fields!(declare_arm);

/// Plant state `(q, q̇, θm, θ̇m)`; the rigid transmission keeps `θm ≡ q` and ignores the
/// motor half.
#[derive(Clone, Copy, Debug)]
pub struct State<T: Real> {
    pub q: T::V2,
    pub qd: T::V2,
    pub th: T::V2,
    pub thd: T::V2,
}

/// `sin` and `cos` of both joint angles at one point.
#[derive(Clone, Copy, Debug)]
pub struct Trig<T: Real> {
    pub s1: T,
    pub c1: T,
    pub s2: T,
    pub c2: T,
}

impl<T: Real> Trig<T> {
    /// Directly ([`Real::sin_cos_m`]).
    #[inline(always)]
    pub fn of(q: T::V2) -> Self {
        let (s1, c1) = T::x(q).sin_cos_m();
        let (s2, c2) = T::y(q).sin_cos_m();
        Trig { s1, c1, s2, c2 }
    }
    /// At `base + d` by angle addition, for `|d| ≤ fastmath::SHIFT_MAX` (unchecked;
    /// branch-free).
    #[inline(always)]
    pub fn shifted(&self, d: T::V2) -> Self {
        let (s1, c1) = T::sin_cos_shift(self.s1, self.c1, T::x(d));
        let (s2, c2) = T::sin_cos_shift(self.s2, self.c2, T::y(d));
        Trig { s1, c1, s2, c2 }
    }
    /// Whether a shift `d` is small enough for [`Trig::shifted`].
    #[inline(always)]
    pub fn shift_ok(d: T::V2) -> bool {
        let m = T::c(crate::model::fastmath::SHIFT_MAX);
        T::x(d).abs() <= m && T::y(d).abs() <= m
    }
    /// At `q`, from this (at `base`) by angle addition when `q` is close (exact to
    /// rounding: `q − base` is computed exactly, Sterbenz), else directly ([`Trig::of`]).
    #[inline(always)]
    pub fn at(&self, base: T::V2, q: T::V2) -> Self {
        let d = q - base;
        if Self::shift_ok(d) {
            self.shifted(d)
        } else {
            Self::of(q)
        }
    }
}

impl<T: Real> State<T> {
    /// `(q1, q2, q̇1, q̇2, θm1, θm2, θ̇m1, θ̇m2)`.
    #[inline(always)]
    pub fn to8(&self) -> [T; 8] {
        [
            T::x(self.q),
            T::y(self.q),
            T::x(self.qd),
            T::y(self.qd),
            T::x(self.th),
            T::y(self.th),
            T::x(self.thd),
            T::y(self.thd),
        ]
    }
    #[inline(always)]
    pub fn from8(a: [T; 8]) -> Self {
        State {
            q: T::v2(a[0], a[1]),
            qd: T::v2(a[2], a[3]),
            th: T::v2(a[4], a[5]),
            thd: T::v2(a[6], a[7]),
        }
    }
    /// `self + a·k`, the RK4 stage update.
    #[inline(always)]
    pub fn axpy(&self, k: &State<T>, a: T) -> State<T> {
        let (x, k) = (self.to8(), k.to8());
        State::from8(std::array::from_fn(|j| axpy(x[j], k[j], a)))
    }
}

impl<T: Real> Arm<T> {
    pub fn new(p: &ArmParams) -> Self {
        let c = T::c;
        if p.double_integrator {
            // (M + Jm I) q̈ + C q̇ + g + F + bm q̇ = ud with M = 0, Jm = 1 and no bias terms.
            let z = T::zero();
            return Arm {
                a1: z,
                a2: z,
                a3: z,
                g1: z,
                g2: z,
                b1: z,
                b2: z,
                fc1: z,
                fc2: z,
                inv_vs: c(1.0 / p.vs),
                jm: T::one(),
                inv_jm: T::one(),
                bm: z,
                ks: z,
                cs: z,
                alpha1: z,
                alpha2: z,
                l1: c(p.l1),
                l2: c(p.l2),
            };
        }
        Arm {
            a1: c(p.i1 + p.i2 + p.m1 * p.lc1 * p.lc1 + p.m2 * (p.l1 * p.l1 + p.lc2 * p.lc2)),
            a2: c(p.m2 * p.l1 * p.lc2),
            a3: c(p.i2 + p.m2 * p.lc2 * p.lc2),
            g1: c((p.m1 * p.lc1 + p.m2 * p.l1) * p.g0),
            g2: c(p.m2 * p.lc2 * p.g0),
            b1: c(p.b[0]),
            b2: c(p.b[1]),
            fc1: c(p.fc[0]),
            fc2: c(p.fc[1]),
            inv_vs: c(1.0 / p.vs),
            jm: c(p.jm),
            inv_jm: c(1.0 / p.jm),
            bm: c(p.bm),
            ks: c(p.ks),
            cs: c(p.cs),
            alpha1: c(p.alpha[0]),
            alpha2: c(p.alpha[1]),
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
        let c1 = T::x(q).sin_cos_m().1;
        let c12 = (T::x(q) + T::y(q)).sin_cos_m().1;
        T::v2(self.g1 * c1 + self.g2 * c12, self.g2 * c12)
    }

    /// End-effector position FK(q).
    #[inline(always)]
    pub fn fk(&self, q: T::V2) -> T::V2 {
        self.fk_t(&Trig::of(q))
    }

    /// FK from the joint angles' sines and cosines.
    #[inline(always)]
    pub fn fk_t(&self, t: &Trig<T>) -> T::V2 {
        let c12 = t.c1 * t.c2 - t.s1 * t.s2;
        let s12 = t.s1 * t.c2 + t.c1 * t.s2;
        T::v2(
            self.l1 * t.c1 + self.l2 * c12,
            self.l1 * t.s1 + self.l2 * s12,
        )
    }

    /// Transmission torque τs of the dead-zone spring (Nordin & Gutman), per joint:
    /// `ks dz(Δ, α) + cs Δ̇ [|Δ| > α]`, written branch-free (`dz = Δ − clamp(Δ, −α, α)`).
    #[inline(always)]
    pub fn spring(&self, delta: T, ddelta: T, alpha: T) -> T {
        // The clamp as two selects, each one `maxpd`/`minpd` (`f64::max`/`min` also test
        // for NaN): a NaN Δ clamps to −α here and is ignored by `max` there, so both give
        // dz = NaN, and every other Δ the same bits.
        let lo = if delta > -alpha { delta } else { -alpha };
        let dz = delta - if lo < alpha { lo } else { alpha };
        let damp = if delta.abs() > alpha {
            self.cs * ddelta
        } else {
            T::zero()
        };
        self.ks.mul_add(dz, damp)
    }

    /// State derivative under applied torque `ud`. `BACKLASH` picks the transmission at
    /// compile time so the step loop never branches on configuration.
    #[inline(always)]
    pub fn deriv<const BACKLASH: bool>(&self, x: &State<T>, ud: T::V2) -> State<T> {
        self.deriv_t::<BACKLASH>(x, &Trig::of(x.q), ud)
    }

    /// [`Arm::deriv`] with the trigonometry of `x.q` given.
    #[inline(always)]
    pub fn deriv_t<const BACKLASH: bool>(&self, x: &State<T>, t: &Trig<T>, ud: T::V2) -> State<T> {
        State::from8(self.deriv8::<BACKLASH>(
            &x.to8(),
            &[t.s1, t.c1, t.s2, t.c2],
            [T::x(ud), T::y(ud)],
        ))
    }

    /// The derivative on plain scalars, `x = (q1, q2, q̇1, q̇2, θm1, θm2, θ̇m1, θ̇m2)`,
    /// `t = (sin q1, cos q1, sin q2, cos q2)`: branch-free and call-free, so the engine's
    /// loop over lanes of instances vectorizes it, and every path runs these very
    /// operations (docs/model.md §1).
    #[inline(always)]
    pub fn deriv8<const BACKLASH: bool>(&self, x: &[T; 8], t: &[T; 4], ud: [T; 2]) -> [T; 8] {
        self.deriv8_f::<BACKLASH>(x, t, ud, self.friction_tanh(x[2], x[3]))
    }

    /// The friction's `tanh(q̇i / vs)` of both joints, the derivative's longest chain:
    /// [`Arm::deriv8_f`] takes it computed, so the engine can form it for a whole group of
    /// lanes first and overlap the chains.
    #[inline(always)]
    pub fn friction_tanh(&self, qd1: T, qd2: T) -> [T; 2] {
        [
            self.friction_arg(qd1).tanh_m(),
            self.friction_arg(qd2).tanh_m(),
        ]
    }

    /// The argument `q̇ / vs` of a joint's friction `tanh`.
    #[inline(always)]
    pub fn friction_arg(&self, qd: T) -> T {
        qd * self.inv_vs
    }

    /// [`Arm::deriv8`] with [`Arm::friction_tanh`] of `x` given.
    #[inline(always)]
    pub fn deriv8_f<const BACKLASH: bool>(
        &self,
        x: &[T; 8],
        t: &[T; 4],
        ud: [T; 2],
        tf: [T; 2],
    ) -> [T; 8] {
        let two = T::c(2.0);
        let [q1, q2, qd1, qd2, th1, th2, thd1, thd2] = *x;
        let [s1, c1, s2, c2] = *t;
        let c12 = c1.mul_add(c2, -(s1 * s2));
        // C q̇ = (−h q̇2 (2 q̇1 + q̇2), h q̇1²), h = m2 l1 lc2 sin q2.
        let h = self.a2 * s2;
        let cor1 = -h * qd2 * two.mul_add(qd1, qd2);
        let cor2 = h * qd1 * qd1;
        let g1 = self.g1.mul_add(c1, self.g2 * c12);
        let g2 = self.g2 * c12;
        let f1 = self.b1.mul_add(qd1, self.fc1 * tf[0]);
        let f2 = self.b2.mul_add(qd2, self.fc2 * tf[1]);
        let bias1 = cor1 + g1 + f1;
        let bias2 = cor2 + g2 + f2;
        // M (rigid: M + Jm I), solved by Cramer's rule (WGSL has no matrix inverse).
        let m11 = (two * self.a2).mul_add(c2, self.a1);
        let m12 = self.a2.mul_add(c2, self.a3);
        let (m11, m22) = if BACKLASH {
            (m11, self.a3)
        } else {
            (m11 + self.jm, self.a3 + self.jm)
        };
        let inv_det = T::one() / m11.mul_add(m22, -(m12 * m12));
        if BACKLASH {
            // Jm θ̈m + bm θ̇m = ud − τs ;  M q̈ + C q̇ + g + F = τs
            let ts1 = self.spring(th1 - q1, thd1 - qd1, self.alpha1);
            let ts2 = self.spring(th2 - q2, thd2 - qd2, self.alpha2);
            let r1 = ts1 - bias1;
            let r2 = ts2 - bias2;
            [
                qd1,
                qd2,
                m22.mul_add(r1, -(m12 * r2)) * inv_det,
                m11.mul_add(r2, -(m12 * r1)) * inv_det,
                thd1,
                thd2,
                (-thd1).mul_add(self.bm, ud[0] - ts1) * self.inv_jm,
                (-thd2).mul_add(self.bm, ud[1] - ts2) * self.inv_jm,
            ]
        } else {
            // (M + Jm I) q̈ + C q̇ + g + F + bm q̇ = ud
            let r1 = (-qd1).mul_add(self.bm, ud[0] - bias1);
            let r2 = (-qd2).mul_add(self.bm, ud[1] - bias2);
            let z = T::zero();
            [
                qd1,
                qd2,
                m22.mul_add(r1, -(m12 * r2)) * inv_det,
                m11.mul_add(r2, -(m12 * r1)) * inv_det,
                z,
                z,
                z,
                z,
            ]
        }
    }

    /// One classical RK4 step of length `h` with `ud` held.
    #[inline(always)]
    pub fn rk4<const BACKLASH: bool>(&self, x: &State<T>, ud: T::V2, h: T) -> State<T> {
        self.rk4_t::<BACKLASH>(x, &Trig::of(x.q), ud, h)
    }

    /// [`Arm::rk4`] with the trigonometry of `x.q` given; the stages' trigonometry comes
    /// from it by angle addition.
    #[inline(always)]
    pub fn rk4_t<const BACKLASH: bool>(
        &self,
        x: &State<T>,
        t: &Trig<T>,
        ud: T::V2,
        h: T,
    ) -> State<T> {
        let half = h * T::c(0.5);
        let k1 = self.deriv_t::<BACKLASH>(x, t, ud);
        let x2 = x.axpy(&k1, half);
        let k2 = self.deriv_t::<BACKLASH>(&x2, &t.at(x.q, x2.q), ud);
        let x3 = x.axpy(&k2, half);
        let k3 = self.deriv_t::<BACKLASH>(&x3, &t.at(x.q, x3.q), ud);
        let x4 = x.axpy(&k3, h);
        let k4 = self.deriv_t::<BACKLASH>(&x4, &t.at(x.q, x4.q), ud);
        rk4_sum(x, &k1, &k2, &k3, &k4, h)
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
        let s1 = dz(T::x(delta), self.alpha1);
        let s2 = dz(T::y(delta), self.alpha2);
        kin + half * self.jm * T::dot(x.thd, x.thd) + half * self.ks * (s1 * s1 + s2 * s2) + pot
    }
}

/// RK4's weighted sum `x + h/6 (k1 + 2 k2 + 2 k3 + k4)`.
#[inline(always)]
pub fn rk4_sum<T: Real>(
    x: &State<T>,
    k1: &State<T>,
    k2: &State<T>,
    k3: &State<T>,
    k4: &State<T>,
    h: T,
) -> State<T> {
    let sixth = h / T::c(6.0);
    let (x, k1, k2, k3, k4) = (x.to8(), k1.to8(), k2.to8(), k3.to8(), k4.to8());
    State::from8(std::array::from_fn(|j| {
        rk4_comb(x[j], k1[j], k2[j], k3[j], k4[j], sixth)
    }))
}

/// One component of an RK4 stage point, `x + a·k` (one fused multiply-add).
#[inline(always)]
pub fn axpy<T: Real>(x: T, k: T, a: T) -> T {
    k.mul_add(a, x)
}

/// One component of RK4's weighted sum, `x + (k1 + 2 k2 + 2 k3 + k4)·h/6`. `k1 + 2 (k2 +
/// k3)` is one fused multiply-add: the doubling is exact (short of overflow, far beyond a
/// diverged run's state), so it rounds as the product and the sum did.
#[inline(always)]
pub fn rk4_comb<T: Real>(x: T, k1: T, k2: T, k3: T, k4: T, sixth: T) -> T {
    ((k2 + k3).mul_add(T::c(2.0), k1) + k4).mul_add(sixth, x)
}
