//! The controllers of docs/model.md §3, one code path: the predictor-based ADRC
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
    /// Whether it integrates the tracking error (the PID's integral action; the linear
    /// loop of the stability analysis then has an integrator state). An exhaustive match,
    /// so that a new law is asked the question.
    pub const fn integrates(self) -> bool {
        match self {
            Law::Adrc => false,
            Law::Pid => true,
        }
    }
    /// Whether it cancels the observer's disturbance estimate `ρ̂0` (the GPI observer's
    /// third state).
    pub const fn cancels_disturbance(self) -> bool {
        match self {
            Law::Adrc => true,
            Law::Pid => false,
        }
    }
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
    /// Every controller, in [`CONTROLLERS`]' order (made from it).
    pub const ALL: [ControllerKind; CONTROLLERS.len()] = {
        let mut all = [CONTROLLERS[0].kind; CONTROLLERS.len()];
        let mut i = 0;
        while i < all.len() {
            all[i] = CONTROLLERS[i].kind;
            i += 1;
        }
        all
    };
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

/// One lane's history of `v`, mirrored (each value stored at `i` and `i + L`) so that the
/// last `L = D + 1` values `v[k−1−D] … v[k−1]` are one contiguous slice.
struct History<T: Real> {
    buf: Vec<[T; 2]>,
    /// `L`, and where `v[k−1]` is (so `v[k−1−D]` is at `pos + 1`).
    l: usize,
    pos: usize,
}

impl<T: Real> History<T> {
    fn new(d: usize, v_hold: [T; 2]) -> Self {
        let l = d + 1;
        History {
            buf: vec![v_hold; 2 * l],
            l,
            pos: l - 1,
        }
    }
    /// `v[k−1−D] … v[k−1]`.
    #[inline(always)]
    fn window(&self) -> &[[T; 2]] {
        &self.buf[self.pos + 1..self.pos + 1 + self.l]
    }
    /// `v[k−1−D+i]`.
    #[inline(always)]
    fn at(&self, i: usize) -> [T; 2] {
        self.buf[self.pos + 1 + i]
    }
    /// Pushes `v[k]`.
    #[inline(always)]
    fn push(&mut self, v: [T; 2]) {
        let l = self.l;
        self.pos = if self.pos + 1 == l { 0 } else { self.pos + 1 };
        self.buf[self.pos] = v;
        self.buf[self.pos + l] = v;
    }
}

/// What a controller starts from: its configuration, the nominal arm it models, the first
/// measurement and the held arm's `v_hold` (docs/model.md §3).
pub struct ControllerStart<'a, T: Real> {
    pub cfg: &'a ControllerConfig,
    pub nominal: Arm<T>,
    pub y0: T::V2,
    pub v_hold: T::V2,
}

/// Running state of `N` controllers of one kind in lockstep, laid out
/// structure-of-arrays (`[joint][..][lane]`) so that each step is a loop over lanes that
/// vectorizes: `N = 1` is one instance (`model::sim`), the CPU engine runs a group of
/// lanes. Each lane does exactly the one-instance operations in the same order, so a lane's
/// results are bit-identical to its instance's alone. The lanes may differ in everything
/// but the kind: gains, horizon `D`, observer matrices, input gain.
pub struct Controller<T: Real, const N: usize = 1> {
    pid: bool,
    n_obs: usize,
    kp: [[T; N]; 2],
    kd: [[T; N]; 2],
    ki: [[T; N]; 2],
    d: [usize; N],
    ts: [T; N],
    tau_hat: [T; N],
    phi: [[[T; N]; 5]; 5],
    gv: [[T; N]; 5],
    gy: [[T; N]; 5],
    /// Observer state per joint: `(ŷ0, ŷ1, ρ̂0, ρ̂1, ρ̂2)` or `(ŷ0, ŷ1)`, as `z[joint][i][lane]`.
    pub z: [[[T; N]; 5]; 2],
    hist: [History<T>; N],
    /// The predictor's window sums over `v[k−D] … v[k−1]`, as deviations from `v_hold`:
    /// `(Σ a_j, Σ w_j a_j)` with `a_j = v_j − v_hold`, and their Kahan compensations, as
    /// `win[sum][joint][lane]`. Slid by one value per sample (O(1)), re-formed from the
    /// history every [`RESUM_SAMPLES`] samples.
    win: [[[T; N]; 2]; 4],
    v_hold: [[T; N]; 2],
    integ: [[T; N]; 2],
    input_gain: [InputGain; N],
    nominal: [Arm<T>; N],
}

/// `[x, y]` of a 2-vector.
#[inline(always)]
fn xy<T: Real>(v: T::V2) -> [T; 2] {
    [T::x(v), T::y(v)]
}

impl<T: Real> Controller<T, 1> {
    /// One controller, started held at `q0` (docs/model.md §3): `ŷ0 = y0`, `ρ̂0 = −v_hold`,
    /// every past `v` is `v_hold`, and the PID integrator starts bumpless at `−v_hold/ki`.
    pub fn new(cfg: &ControllerConfig, nominal: Arm<T>, y0: T::V2, v_hold: T::V2) -> Self {
        Self::lanes([ControllerStart {
            cfg,
            nominal,
            y0,
            v_hold,
        }])
    }

    /// [`Controller::step_lanes`] of the one instance: `(v[k], u[k])`.
    #[inline(always)]
    pub fn step(&mut self, k: usize, y_prev: T::V2, r: &RefTable<T>) -> (T::V2, T::V2) {
        let (v, u) = self.step_lanes(k, &xy::<T>(y_prev).map(|a| [a]), r);
        (T::v2(v[0][0], v[1][0]), T::v2(u[0][0], u[1][0]))
    }

    /// The predictor's window sums `(Σ a_j, Σ w_j a_j)` as carried (slid sample by sample)
    /// and as formed directly from the history, for the tests.
    pub fn predictor_sums(&self) -> ([T::V2; 2], [T::V2; 2]) {
        let f = self.window_sums(0);
        let w = |s: usize| T::v2(self.win[s][0][0], self.win[s][1][0]);
        (
            [w(0), w(1)],
            [T::v2(f[0][0], f[0][1]), T::v2(f[1][0], f[1][1])],
        )
    }
}

impl<T: Real, const N: usize> Controller<T, N> {
    /// `N` controllers of one kind (panics otherwise: the engine groups lanes by kind),
    /// each started as [`Controller::new`] starts one.
    pub fn lanes(st: [ControllerStart<'_, T>; N]) -> Self {
        let kind = st[0].cfg.kind;
        assert!(
            st.iter().all(|s| s.cfg.kind == kind),
            "a lockstep group runs one controller kind"
        );
        let c = T::c;
        let n_obs = st[0].cfg.observer.n;
        let lane = |f: &dyn Fn(&ControllerStart<'_, T>) -> T| -> [T; N] {
            std::array::from_fn(|l| f(&st[l]))
        };
        let joint = |f: &dyn Fn(&ControllerStart<'_, T>, usize) -> T| -> [[T; N]; 2] {
            [lane(&|s| f(s, 0)), lane(&|s| f(s, 1))]
        };
        let held: [Held; N] = std::array::from_fn(|l| Held::of(st[l].cfg, T::to2(st[l].v_hold)));
        let mut z = [[[T::zero(); N]; 5]; 2];
        for (j, zj) in z.iter_mut().enumerate() {
            for l in 0..N {
                zj[0][l] = xy::<T>(st[l].y0)[j];
                zj[2][l] = c(held[l].rho0[j]);
            }
        }
        Controller {
            pid: kind.is_pid(),
            n_obs,
            kp: joint(&|s, j| c(s.cfg.kp[j])),
            kd: joint(&|s, j| c(s.cfg.kd[j])),
            ki: joint(&|s, j| c(s.cfg.ki[j])),
            d: std::array::from_fn(|l| st[l].cfg.d),
            ts: lane(&|s| c(s.cfg.ts)),
            tau_hat: lane(&|s| c(s.cfg.ts * s.cfg.d as f64)),
            phi: std::array::from_fn(|i| {
                std::array::from_fn(|m| lane(&|s| c(s.cfg.observer.phi[i][m])))
            }),
            gv: std::array::from_fn(|i| lane(&|s| c(s.cfg.observer.gv[i]))),
            gy: std::array::from_fn(|i| lane(&|s| c(s.cfg.observer.gy[i]))),
            z,
            hist: std::array::from_fn(|l| History::new(st[l].cfg.d, xy::<T>(st[l].v_hold))),
            win: [[[T::zero(); N]; 2]; 4],
            v_hold: joint(&|s, j| xy::<T>(s.v_hold)[j]),
            integ: std::array::from_fn(|j| std::array::from_fn(|l| c(held[l].integ[j]))),
            input_gain: std::array::from_fn(|l| st[l].cfg.input_gain),
            nominal: std::array::from_fn(|l| st[l].nominal),
        }
    }

    /// Lane `l`'s window sums formed directly from `v[k−D] … v[k−1]` (weights
    /// `D − j − 1/2`), as `[sum][joint]`, compensations 0.
    fn window_sums(&self, l: usize) -> [[T; 2]; 4] {
        let d = self.d[l] as f64;
        let mut s = [[T::zero(); 2]; 4];
        for (j, vj) in self.hist[l].window()[1..].iter().enumerate() {
            let wj = T::c(d - j as f64 - 0.5);
            for i in 0..2 {
                let a = vj[i] - self.v_hold[i][l];
                s[0][i] += a;
                s[1][i] += a * wj;
            }
        }
        s
    }

    /// Advances both joints' observers over `[t_{k−1}, t_k]` with inputs held: the GPI
    /// observer (n = 5) and the PID's state observer (n = 2) as fixed-size loops, which the
    /// compiler unrolls.
    #[inline(always)]
    fn observe(&mut self, y: &[[T; N]; 2], va: &[[T; N]; 2]) {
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
    #[allow(clippy::needless_range_loop)] // i, j, m and l index several arrays at once
    fn observe_n(&mut self, n: usize, y: &[[T; N]; 2], va: &[[T; N]; 2]) {
        let z = &self.z;
        let mut out = [[[T::zero(); N]; 5]; 2];
        for i in 0..n {
            for j in 0..2 {
                for l in 0..N {
                    let mut acc = self.gv[i][l].mul_add(va[j][l], self.gy[i][l] * y[j][l]);
                    for m in 0..n {
                        acc = self.phi[i][m][l].mul_add(z[j][m][l], acc);
                    }
                    out[j][i][l] = acc;
                }
            }
        }
        self.z = out;
    }

    /// Sample `k` at `t = k Ts` in every lane: advance the observer with `y[k−1]` (k ≥ 1)
    /// and the `v` it believes was applied, then compute `v[k]`. Returns `(v[k], u[k])` as
    /// `[joint][lane]`.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // j and l index several arrays at once
    pub fn step_lanes(
        &mut self,
        k: usize,
        y_prev: &[[T; N]; 2],
        r: &RefTable<T>,
    ) -> ([[T; N]; 2], [[T; N]; 2]) {
        let zero = T::zero();
        if k > 0 {
            let mut va = [[zero; N]; 2];
            for l in 0..N {
                let w = self.hist[l].at(0);
                (va[0][l], va[1][l]) = (w[0], w[1]);
            }
            self.observe(y_prev, &va);
        }
        // Predictor over τ̂ = D Ts with ÿ = v + ρ̂0 (ρ̂0 frozen): the sums over the D sent,
        // not yet applied accelerations v[k−D+j], weighted 1 and D − j − 1/2. They are
        // carried as deviations from v_hold (exactly 0 while the arm is held), slid by
        // one value per sample with Kahan compensation, and re-formed from the history
        // every RESUM_SAMPLES samples, so rounding cannot build up over a long run.
        if k.is_multiple_of(RESUM_SAMPLES) {
            for l in (0..N).filter(|&l| self.d[l] > 0) {
                let f = self.window_sums(l);
                for (w, f) in self.win.iter_mut().zip(f) {
                    (w[0][l], w[1][l]) = (f[0], f[1]);
                }
            }
        }
        // Each lane's reference at t + τ̂ and the value leaving its window, v[k−D] (v_hold,
        // unused, where D = 0).
        let (mut rf, mut vout) = ([[[zero; N]; 2]; 3], self.v_hold);
        for l in 0..N {
            let s = r.samp[k + self.d[l]];
            for (rf, s) in rf.iter_mut().zip(s) {
                (rf[0][l], rf[1][l]) = (T::x(s), T::y(s));
            }
            if self.d[l] > 0 {
                let w = self.hist[l].at(1);
                (vout[0][l], vout[1][l]) = (w[0], w[1]);
            }
        }
        let (half, ts_k) = (T::c(0.5), k > 0);
        let mut v = [[zero; N]; 2];
        for j in 0..2 {
            for l in 0..N {
                let z = |i: usize| self.z[j][i][l];
                let (y0, y1) = (z(0), z(1));
                let rho = if self.pid { zero } else { z(2) };
                let (ts, vh) = (self.ts[l], self.v_hold[j][l]);
                let d = T::c(self.d[l] as f64);
                let [s1, sw, c1, cw]: [T; 4] = std::array::from_fn(|s| self.win[s][j][l]);
                let net = rho + vh;
                let y1p = y1 + (s1 + net * d) * ts;
                let y0p = y0 + y1 * self.tau_hat[l] + (sw + net * (d * d * half)) * (ts * ts);
                let ep0 = y0p - rf[0][j][l];
                let ep1 = y1p - rf[1][j][l];
                let mut vj = rf[2][j][l] - self.kp[j][l] * ep0 - self.kd[j][l] * ep1;
                if self.pid {
                    let integ = if ts_k {
                        self.integ[j][l] + ep0 * ts
                    } else {
                        self.integ[j][l]
                    };
                    self.integ[j][l] = integ;
                    vj = vj - self.ki[j][l] * integ;
                } else {
                    vj = vj - rho;
                }
                v[j][l] = vj;
                // Slide the window sums by one sample: a_out = v[k−D] − v_hold leaves,
                // a_in = v[k] − v_hold enters, and every other value's weight grows by 1:
                // Σw ← Σw + Σ1 − (D + 1/2) a_out + a_in/2, Σ1 ← Σ1 − a_out + a_in, each with
                // its Kahan compensation. Only where D > 0 (else the sums stay 0).
                let (xo, xi) = (vout[j][l] - vh, vj - vh);
                let yw = ((s1 - xo * (d + half)) + xi * half) - cw;
                let tw = sw + yw;
                let ys = (xi - xo) - c1;
                let ts1 = s1 + ys;
                if self.d[l] > 0 {
                    let slid = [ts1, tw, (ts1 - s1) - ys, (tw - sw) - yw];
                    for (w, s) in self.win.iter_mut().zip(slid) {
                        w[j][l] = s;
                    }
                }
            }
        }
        for l in 0..N {
            self.hist[l].push([v[0][l], v[1][l]]);
        }
        (v, self.command(&[self.z[0][0], self.z[1][0]], &v))
    }

    /// `u = Ĝ(q̂)⁻¹ v` in every lane.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // l indexes several arrays at once
    fn command(&self, qhat: &[[T; N]; 2], v: &[[T; N]; 2]) -> [[T; N]; 2] {
        let model = self.input_gain.contains(&InputGain::Model);
        let c2 = if model {
            T::sin_cos_lanes(&qhat[1]).1
        } else {
            [T::zero(); N]
        };
        let mut u = [[T::zero(); N]; 2];
        for l in 0..N {
            let vl = T::v2(v[0][l], v[1][l]);
            let ul = match self.input_gain[l] {
                InputGain::Model => self.nominal[l].mass(c2[l], self.nominal[l].jm) * vl,
                InputGain::Constant(m) => T::cmul(T::from2(m), vl),
            };
            (u[0][l], u[1][l]) = (T::x(ul), T::y(ul));
        }
        u
    }
}
