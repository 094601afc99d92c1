//! The three controllers of docs/model.md §3, one code path: the predictor-based ADRC
//! (3.2), conventional ADRC (3.3, the same law with D = 0) and the predictor-based PID
//! (3.4, velocity observer, ρ̂0 ≡ 0, integral action). All compute a virtual
//! acceleration `v` and command `u = M̂(ŷ0) v`.

use super::arm::Arm;
use super::observer::DiscreteObserver;
use super::real::Real;
use super::reference::RefTable;

/// Which controller: one entry of [`CONTROLLERS`], where everything else about it is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ControllerKind {
    AdrcPredictor,
    Adrc,
    PidPredictor,
}

/// The control law a controller runs (each engine implements both; the shader gets the
/// discriminant as `GpuInstance::law`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum Law {
    /// `v = q̈*(t+τ̂) − kp ep0 − kd ep1 − ρ̂0`: the GPI observer's disturbance estimate
    /// cancels the lumped disturbance (gains `controller.kp`, `.kd`).
    Adrc,
    /// `v = q̈*(t+τ̂) − kp ep0 − kd ep1 − ki ∫ep0`, `ρ̂0 ≡ 0` (gains `controller.pid.*`).
    Pid,
}

impl Law {
    pub const ALL: [Law; 2] = [Law::Adrc, Law::Pid];
    /// The study keys of its gains (the other laws' gains do not act on it).
    pub fn gain_keys(self) -> &'static [&'static str] {
        match self {
            Law::Adrc => &["controller.kp", "controller.kd"],
            Law::Pid => &[
                "controller.pid.kp",
                "controller.pid.kd",
                "controller.pid.ki",
            ],
        }
    }
    /// How the docs and notes name its gains.
    pub fn gains(self) -> &'static str {
        match self {
            Law::Adrc => "controller.kp, .kd and the observer's",
            Law::Pid => "controller.pid.kp, .kd and .ki",
        }
    }
    /// Its name as a WGSL constant (`LAW_ADRC`).
    pub fn wgsl_name(self) -> &'static str {
        match self {
            Law::Adrc => "LAW_ADRC",
            Law::Pid => "LAW_PID",
        }
    }
}

/// The observer a controller runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObserverKind {
    /// The GPI extended state observer `(ŷ0, ŷ1, ρ̂0, ρ̂1, ρ̂2)` (`controller.observer.*`).
    Gpi,
    /// A second-order velocity observer `(ŷ0, ŷ1)` of bandwidth `controller.pid.omega_f`.
    Velocity,
}

impl ObserverKind {
    pub const ALL: [ObserverKind; 2] = [ObserverKind::Gpi, ObserverKind::Velocity];
    /// Its name, short (`GPI observer`) and as a controller's own (with what sets it).
    pub fn short(self) -> &'static str {
        match self {
            ObserverKind::Gpi => "GPI observer",
            ObserverKind::Velocity => "velocity observer",
        }
    }
    pub fn long(self) -> &'static str {
        match self {
            ObserverKind::Gpi => "the GPI observer",
            ObserverKind::Velocity => "a velocity observer of bandwidth controller.pid.omega_f",
        }
    }
    /// The study keys that set it (the other observers' keys do not act on it).
    pub fn keys(self) -> &'static [&'static str] {
        match self {
            ObserverKind::Gpi => &[
                "controller.observer.p",
                "controller.observer.zeta",
                "controller.observer.omega_n",
            ],
            ObserverKind::Velocity => &["controller.pid.omega_f"],
        }
    }
}

/// One controller: its name in study files and tables, its colour in charts, its law,
/// its observer, and whether it predicts over the assumed delay.
#[derive(Debug)]
pub struct ControllerDef {
    pub kind: ControllerKind,
    pub name: &'static str,
    /// What it is, for the docs and `mc-study keys`.
    pub meaning: &'static str,
    /// Series colour in every chart (sRGB): the Okabe–Ito palette, whose colours stay
    /// apart for readers with the common colour-vision deficiencies.
    pub colour: (u8, u8, u8),
    pub law: Law,
    pub observer: ObserverKind,
    /// Predicts over `τ̂ = D Ts`, `D = round(τ̂/Ts)`; without, `D = 0`.
    pub predictor: bool,
}

/// Every controller, in the default order of a study's `controllers`.
pub const CONTROLLERS: [ControllerDef; 3] = [
    ControllerDef {
        kind: ControllerKind::AdrcPredictor,
        name: "adrc_predictor",
        meaning: "predictor-based ADRC with a GPI extended state observer (the paper's)",
        colour: (0, 114, 178),
        law: Law::Adrc,
        observer: ObserverKind::Gpi,
        predictor: true,
    },
    ControllerDef {
        kind: ControllerKind::Adrc,
        name: "adrc",
        meaning: "conventional ADRC: the same law and observer without the predictor",
        colour: (213, 94, 0),
        law: Law::Adrc,
        observer: ObserverKind::Gpi,
        predictor: false,
    },
    ControllerDef {
        kind: ControllerKind::PidPredictor,
        name: "pid_predictor",
        meaning: "predictor-based PID with a velocity observer",
        colour: (0, 158, 115),
        law: Law::Pid,
        observer: ObserverKind::Velocity,
        predictor: true,
    },
];

impl ControllerKind {
    pub const ALL: [ControllerKind; 3] = [
        CONTROLLERS[0].kind,
        CONTROLLERS[1].kind,
        CONTROLLERS[2].kind,
    ];
    /// Its entry in [`CONTROLLERS`].
    pub fn def(self) -> &'static ControllerDef {
        CONTROLLERS
            .iter()
            .find(|d| d.kind == self)
            .expect("every kind has an entry")
    }
    pub fn name(self) -> &'static str {
        self.def().name
    }
    pub fn from_name(s: &str) -> Option<Self> {
        CONTROLLERS.iter().find(|d| d.name == s).map(|d| d.kind)
    }
    /// Whether it runs the PID law (integral action, no disturbance estimate).
    pub fn is_pid(self) -> bool {
        self.def().law == Law::Pid
    }
}

/// How the command maps `v` to torque: `M̂(ŷ0)` or the constant diagonal of docs/model.md §3.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum InputGain {
    Model,
    /// `diag(M̂11(q*(0)), M̂22)`.
    Constant([f64; 2]),
}

/// Everything one controller instance needs, in float64 (cast once per instance).
#[derive(Clone, Debug, PartialEq)]
pub struct ControllerConfig {
    pub kind: ControllerKind,
    pub kp: [f64; 2],
    pub kd: [f64; 2],
    /// Only the PID uses it.
    pub ki: [f64; 2],
    /// Prediction horizon in samples, `D = round(τ̂/Ts)`; 0 for conventional ADRC.
    pub d: usize,
    pub ts: f64,
    pub observer: DiscreteObserver,
    pub input_gain: InputGain,
}

/// A controller's starting estimates on the held arm (docs/model.md §3), in float64 for
/// every engine: `ρ̂0 = −v_hold` where it estimates a disturbance (ADRC), and the PID's
/// integrator bumpless at `I[0] = −v_hold / ki` (so `v[0] = v_hold`); zero otherwise.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Held {
    pub rho0: [f64; 2],
    pub integ: [f64; 2],
}

impl Held {
    pub fn of(cfg: &ControllerConfig, v_hold: [f64; 2]) -> Held {
        match cfg.kind.def().law {
            Law::Adrc => Held {
                rho0: [-v_hold[0], -v_hold[1]],
                integ: [0.0; 2],
            },
            Law::Pid => Held {
                rho0: [0.0; 2],
                integ: [-v_hold[0] / cfg.ki[0], -v_hold[1] / cfg.ki[1]],
            },
        }
    }
}

/// Samples between re-formings of the predictor's running window sums from the history
/// (the GPU engine's interval too).
pub const RESUM_SAMPLES: usize = 250;

/// Running state of one controller.
pub struct Controller<T: Real> {
    kind: ControllerKind,
    kp: T::V2,
    kd: T::V2,
    ki: T::V2,
    d: usize,
    ts: T,
    tau_hat: T,
    /// Weights `D − j − 1/2` of the predictor's position sum.
    wpos: Vec<T>,
    n_obs: usize,
    phi: [[T; 5]; 5],
    gv: [T; 5],
    gy: [T; 5],
    /// Observer state per joint: `(ŷ0, ŷ1, ρ̂0, ρ̂1, ρ̂2)` or `(ŷ0, ŷ1)`.
    pub z: [[T; 5]; 2],
    /// `v` history, mirrored (each value stored at `i` and `i + L`) so the last
    /// `L = D + 1` values `v[k−1−D] … v[k−1]` are one contiguous slice.
    vbuf: Vec<T::V2>,
    pos: usize,
    /// The predictor's window sums over `v[k−D] … v[k−1]`, as deviations from `v_hold`:
    /// `(Σ a_j, Σ w_j a_j)` with `a_j = v_j − v_hold`, and their Kahan compensations.
    /// Slid by one value per sample (O(1)), re-formed from the history every
    /// [`RESUM_SAMPLES`] samples.
    win: [T::V2; 4],
    v_hold: T::V2,
    integ: T::V2,
    input_gain: InputGain,
    nominal: Arm<T>,
}

impl<T: Real> Controller<T> {
    /// Starts held at `q0` (docs/model.md §3): `ŷ0 = y0`, `ρ̂0 = −v_hold`, every past `v` is
    /// `v_hold`, and the PID integrator starts bumpless at `−v_hold/ki`.
    pub fn new(cfg: &ControllerConfig, nominal: Arm<T>, y0: T::V2, v_hold: T::V2) -> Self {
        let c = T::c;
        let l = cfg.d + 1;
        let d = cfg.d as f64;
        let mut phi = [[T::zero(); 5]; 5];
        let (mut gv, mut gy) = ([T::zero(); 5], [T::zero(); 5]);
        for i in 0..5 {
            phi[i] = cfg.observer.phi[i].map(c);
            gv[i] = c(cfg.observer.gv[i]);
            gy[i] = c(cfg.observer.gy[i]);
        }
        let mut z = [[T::zero(); 5]; 2];
        z[0][0] = T::x(y0);
        z[1][0] = T::y(y0);
        let held = Held::of(cfg, T::to2(v_hold));
        z[0][2] = c(held.rho0[0]);
        z[1][2] = c(held.rho0[1]);
        let ki = T::from2(cfg.ki);
        let integ = T::from2(held.integ);
        Controller {
            kind: cfg.kind,
            kp: T::from2(cfg.kp),
            kd: T::from2(cfg.kd),
            ki,
            d: cfg.d,
            ts: c(cfg.ts),
            tau_hat: c(cfg.ts * d),
            wpos: (0..cfg.d).map(|j| c(d - j as f64 - 0.5)).collect(),
            n_obs: cfg.observer.n,
            phi,
            gv,
            gy,
            z,
            vbuf: vec![v_hold; 2 * l],
            pos: l - 1,
            win: [T::splat(T::zero()); 4],
            v_hold,
            integ,
            input_gain: cfg.input_gain,
            nominal,
        }
    }

    /// `v[k−1−D] … v[k−1]`.
    #[inline(always)]
    fn window(&self) -> &[T::V2] {
        let l = self.d + 1;
        &self.vbuf[self.pos + 1..self.pos + 1 + l]
    }

    /// The predictor's window sums `(Σ a_j, Σ w_j a_j)` as carried (slid sample by sample)
    /// and as formed directly from the history, for the tests.
    pub fn predictor_sums(&self) -> ([T::V2; 2], [T::V2; 2]) {
        let f = self.window_sums();
        ([self.win[0], self.win[1]], [f[0], f[1]])
    }

    /// The predictor's window sums formed directly from `v[k−D] … v[k−1]`, compensations 0.
    fn window_sums(&self) -> [T::V2; 4] {
        let zero = T::splat(T::zero());
        let (mut s1, mut sw) = (zero, zero);
        for (vj, wj) in self.window()[1..].iter().zip(self.wpos.iter()) {
            let a = *vj - self.v_hold;
            s1 = s1 + a;
            sw = sw + a * *wj;
        }
        [s1, sw, zero, zero]
    }

    /// Slides the window sums by one sample: `vout = v[k−D]` leaves, `v = v[k]` enters, and
    /// every other value's weight grows by 1: `Σw ← Σw + Σ1 − (D + 1/2) a_out + a_in/2`,
    /// `Σ1 ← Σ1 − a_out + a_in`, each with its Kahan compensation.
    #[inline(always)]
    fn slide(&mut self, vout: T::V2, v: T::V2) {
        let d = T::c(self.d as f64);
        let half = T::c(0.5);
        let (xo, xi) = (vout - self.v_hold, v - self.v_hold);
        let [s1, sw, c1, cw] = self.win;
        let yw = ((s1 - xo * (d + half)) + xi * half) - cw;
        let tw = sw + yw;
        let ys = (xi - xo) - c1;
        let ts1 = s1 + ys;
        self.win = [ts1, tw, (ts1 - s1) - ys, (tw - sw) - yw];
    }

    /// Advances both joints' observers over `[t_{k−1}, t_k]` with inputs held: the GPI
    /// observer (n = 5) and the PID's state observer (n = 2) as fixed-size loops, which the
    /// compiler unrolls.
    #[inline(always)]
    fn observe(&mut self, y: T::V2, va: T::V2) {
        // The order as a constant in each arm, so each gets its own unrolled copy.
        match self.n_obs {
            5 => self.observe_n(5, y, va),
            2 => self.observe_n(2, y, va),
            n => self.observe_n(n, y, va),
        }
    }

    /// Each joint: `z ← Φ z + Γv va + Γy y`, as `Γv va + Γy y` and then `Σ_m Φ_im z_m` added
    /// term by term in fused multiply-adds.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // i, j and m index several arrays at once
    fn observe_n(&mut self, n: usize, y: T::V2, va: T::V2) {
        let (y, va) = ([T::x(y), T::y(y)], [T::x(va), T::y(va)]);
        let z = self.z;
        let mut out = [[T::zero(); 5]; 2];
        for i in 0..n {
            for j in 0..2 {
                let mut acc = self.gv[i].mul_add(va[j], self.gy[i] * y[j]);
                for m in 0..n {
                    acc = self.phi[i][m].mul_add(z[j][m], acc);
                }
                out[j][i] = acc;
            }
        }
        self.z = out;
    }

    /// Sample `k` at `t = k Ts`: advance the observer with `y[k−1]` (k ≥ 1) and the
    /// `v` it believes was applied, then compute `v[k]`. Returns `(v[k], u[k])`.
    #[inline(always)]
    pub fn step(&mut self, k: usize, y_prev: T::V2, r: &RefTable<T>) -> (T::V2, T::V2) {
        if k > 0 {
            let va = self.window()[0];
            self.observe(y_prev, va);
        }
        let pid = self.kind.is_pid();
        let zero = T::splat(T::zero());
        let y0 = T::v2(self.z[0][0], self.z[1][0]);
        let y1 = T::v2(self.z[0][1], self.z[1][1]);
        let rho = if pid {
            zero
        } else {
            T::v2(self.z[0][2], self.z[1][2])
        };
        // Predictor over τ̂ = D Ts with ÿ = v + ρ̂0 (ρ̂0 frozen): the sums over the D sent,
        // not yet applied accelerations v[k−D+j], weighted 1 and D − j − 1/2. They are
        // carried as deviations from v_hold (exactly 0 while the arm is held), slid by
        // one value per sample with Kahan compensation, and re-formed from the history
        // every RESUM_SAMPLES samples, so rounding cannot build up over a long run.
        if self.d > 0 && k.is_multiple_of(RESUM_SAMPLES) {
            self.win = self.window_sums();
        }
        let d = T::c(self.d as f64);
        let net = rho + self.v_hold;
        let y1p = y1 + (self.win[0] + net * d) * self.ts;
        let y0p = y0
            + y1 * self.tau_hat
            + (self.win[1] + net * (d * d * T::c(0.5))) * (self.ts * self.ts);
        let [qr, qdr, qddr] = r.samp[k + self.d];
        let ep0 = y0p - qr;
        let ep1 = y1p - qdr;
        let mut v = qddr - T::cmul(self.kp, ep0) - T::cmul(self.kd, ep1);
        if pid {
            if k > 0 {
                self.integ = self.integ + ep0 * self.ts;
            }
            v = v - T::cmul(self.ki, self.integ);
        } else {
            v = v - rho;
        }
        if self.d > 0 {
            let vout = self.window()[1];
            self.slide(vout, v);
        }
        // Push v[k]: mirrored ring buffer.
        let l = self.d + 1;
        self.pos = if self.pos + 1 == l { 0 } else { self.pos + 1 };
        self.vbuf[self.pos] = v;
        self.vbuf[self.pos + l] = v;
        (v, self.command(y0, v))
    }

    /// `u = Ĝ(q̂)⁻¹ v`.
    #[inline(always)]
    pub fn command(&self, qhat: T::V2, v: T::V2) -> T::V2 {
        match self.input_gain {
            InputGain::Model => self.nominal.mass(T::y(qhat).sin_cos_m().1, self.nominal.jm) * v,
            InputGain::Constant(m) => T::cmul(T::from2(m), v),
        }
    }
}
