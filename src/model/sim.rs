//! One instance from start to end (docs/model.md §1–§4): the sample loop of the
//! controller, the plant's delay line at step resolution, RK4 steps between samples, the
//! measurement, and the metrics. Generic over the float type and, at compile time, over
//! the transmission, so the step loop does not branch on configuration.

use super::arm::{Arm, ArmParams, State, Trig};
use super::controller::{Controller, ControllerConfig, ControllerStart, InputGain};
use super::metrics::{Acc, Metrics};
use super::real::Real;
use super::reference::RefTable;
use crate::rng;

/// The integration grid, shared by every instance of a study.
#[derive(Clone, Debug, PartialEq)]
pub struct SimConfig {
    pub h: f64,
    /// Plant steps per controller sample, `Ts / h`.
    pub r: usize,
    /// Total plant steps, `T / h`.
    pub n_steps: usize,
    /// First plant-grid index of the ultimate-bound window (`t_n ≥ T − Tw`).
    pub n_window: usize,
    pub e_fail: f64,
}

/// Encoder model: Gaussian noise (drawn from the counter-based generator, keyed by the
/// instance's draw index) then quantization to `2π / counts`.
#[derive(Clone, Debug, PartialEq)]
pub struct Encoder {
    pub sigma: f64,
    pub counts: u32,
    pub seed: u64,
    pub draw_index: u64,
}

/// Everything that defines one instance with one controller.
#[derive(Clone, Debug, PartialEq)]
pub struct InstanceSpec {
    pub arm: ArmParams,
    pub nominal: ArmParams,
    pub backlash: bool,
    /// True input delay in plant steps, `round(τ / h)`.
    pub delay_steps: usize,
    pub q_offset: [f64; 2],
    pub controller: ControllerConfig,
    pub encoder: Encoder,
}

/// One row of a trace, at each sample instant.
#[derive(Clone, Debug, Default)]
pub struct TraceRow {
    pub t: f64,
    pub q: [f64; 2],
    pub q_ref: [f64; 2],
    pub y_hat0: [f64; 2],
    pub rho0: [f64; 2],
    pub v: [f64; 2],
    pub u: [f64; 2],
    /// The torque reaching the joints at the start of the sample interval.
    pub ud: [f64; 2],
    /// End-effector position (true link lengths) and the reference point.
    pub p: [f64; 2],
    pub p_ref: [f64; 2],
}

/// Nominal static torque `ĝ(q0)` and `v_hold = Ĝ(q0) ĝ(q0)` of the held arm.
pub fn hold<T: Real>(nominal: &Arm<T>, gain: InputGain, q0: T::V2) -> (T::V2, T::V2) {
    let g = nominal.gravity(q0);
    let v = match gain {
        InputGain::Model => T::inverse(nominal.mass(T::y(q0).sin_cos_m().1, nominal.jm)) * g,
        InputGain::Constant(m) => T::v2(T::x(g) / T::c(m[0]), T::y(g) / T::c(m[1])),
    };
    (g, v)
}

pub const NOISE_STREAM: &str = "plant.sigma_meas";

/// Integrates one instance. `trace`, when given, receives one row per sample.
pub fn simulate<T: Real>(
    spec: &InstanceSpec,
    sim: &SimConfig,
    table: &RefTable<T>,
    trace: Option<&mut Vec<TraceRow>>,
) -> Metrics {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the processor has FMA (checked above).
        return unsafe { simulate_fma(spec, sim, table, trace) };
    }
    simulate_any(spec, sim, table, trace)
}

/// [`simulate`] with the model's `mul_add`s as FMA instructions rather than calls to the
/// library's `fma`: the same correctly rounded results, as fast as the CPU engine's kernel.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "fma")]
fn simulate_fma<T: Real>(
    spec: &InstanceSpec,
    sim: &SimConfig,
    table: &RefTable<T>,
    trace: Option<&mut Vec<TraceRow>>,
) -> Metrics {
    simulate_any(spec, sim, table, trace)
}

#[inline(always)]
fn simulate_any<T: Real>(
    spec: &InstanceSpec,
    sim: &SimConfig,
    table: &RefTable<T>,
    trace: Option<&mut Vec<TraceRow>>,
) -> Metrics {
    if spec.backlash {
        run::<T, true>(spec, sim, table, trace)
    } else {
        run::<T, false>(spec, sim, table, trace)
    }
}

#[inline(always)]
fn sat<T: Real>(u: T::V2, umax: T::V2, ka: T::V2) -> T::V2 {
    let c = |x: T, m: T| x.max(-m).min(m);
    T::cmul(ka, T::v2(c(T::x(u), T::x(umax)), c(T::y(u), T::y(umax))))
}

/// One running instance: everything but the RK4 step itself and the controller, which the
/// caller runs (one instance at a time here, several in lockstep in `engine::lanes`), so
/// both paths run the same code in the same order and give bit-identical results.
pub struct Instance<'a, T: Real> {
    pub arm: Arm<T>,
    /// The state, on the one-instance path (the CPU engine's lanes keep theirs in lane
    /// arrays and pass the angles to [`Instance::measurement`]).
    pub x: State<T>,
    /// The trigonometry of `x.q`: from the library at each sample, carried across the
    /// steps by angle addition (at most R chained shifts: a few ulp).
    pub tr: Trig<T>,
    /// What the controller starts from: the first measurement and `v_hold`.
    y0: T::V2,
    v_hold: T::V2,
    /// The metrics so far (the CPU engine's lockstep kernel keeps the per-step ones in its
    /// lane arrays and writes them back before `finish`).
    pub acc: Acc<T>,
    umax: T::V2,
    ka: T::V2,
    /// Plant delay line at sample resolution: the torque applied on step n is the one
    /// commanded at sample floor((n − Nd)/R), so within sample k it switches once, at
    /// step `dr = Nd mod R`, from sample k − dq − 1 to k − dq (dq = Nd div R). A ring of
    /// `dq + 2` torques, filled with the held one (what reaches the joints before t = 0):
    /// sample k writes slot `k mod (dq + 2)`, and samples k − dq − 1 and k − dq are in the
    /// next two slots, the held torque until they are first written.
    pub dr: usize,
    ubuf: Vec<T::V2>,
    /// `k mod (dq + 2)` of the next sample k, carried (no division per sample).
    uslot: usize,
    pub ua: T::V2,
    pub ub: T::V2,
    y_prev: T::V2,
    quantum: T,
    noise_stream: u32,
    pub e_fail2: T,
    pub half_h: T,
    pub diverged_at: Option<f64>,
    spec: &'a InstanceSpec,
    sim: &'a SimConfig,
    table: &'a RefTable<T>,
}

impl<'a, T: Real> Instance<'a, T> {
    pub fn new(spec: &'a InstanceSpec, sim: &'a SimConfig, table: &'a RefTable<T>) -> Self {
        let st = Start::of(spec, sim, T::to2(table.q[0]));
        let arm = Arm::<T>::new(&spec.arm);
        let umax = T::from2(spec.arm.umax);
        let ka = T::from2(spec.arm.ka);
        let q0 = table.q[0] + T::from2(spec.q_offset);
        let zero = T::splat(T::zero());
        let x = State::<T> {
            q: q0,
            qd: zero,
            th: q0,
            thd: zero,
        };
        let ud_hold = T::from2(st.ud_hold);
        let y0 = T::from2(st.y0);
        Instance {
            arm,
            x,
            tr: Trig::of(q0),
            y0,
            v_hold: T::from2(st.v_hold),
            acc: Acc::<T>::new(q0 - table.q[0]),
            umax,
            ka,
            dr: st.dr,
            ubuf: vec![ud_hold; st.dq + 2],
            uslot: 0,
            ua: ud_hold,
            ub: ud_hold,
            y_prev: y0,
            quantum: T::c(st.quantum),
            noise_stream: rng::stream_id(NOISE_STREAM),
            e_fail2: T::c(sim.e_fail * sim.e_fail),
            half_h: T::c(0.5 * sim.h),
            diverged_at: None,
            spec,
            sim,
            table,
        }
    }

    /// Encoder model: noise, then quantization.
    #[inline(always)]
    fn measure(&self, q: T::V2, k: usize) -> T::V2 {
        let enc = &self.spec.encoder;
        let mut y = q;
        if enc.sigma > 0.0 {
            let u = rng::uniform2(enc.seed, enc.draw_index, self.noise_stream, k as u32);
            let n = T::v2(T::c(probit(u[0])), T::c(probit(u[1])));
            y = y + n * T::c(enc.sigma);
        }
        if enc.counts > 0 {
            let qn = self.quantum;
            y = T::v2((T::x(y) / qn).round() * qn, (T::y(y) / qn).round() * qn);
        }
        y
    }

    /// What this instance's controller starts from (before the first sample).
    pub fn controller_start(&self) -> ControllerStart<'a, T> {
        ControllerStart {
            cfg: &self.spec.controller,
            nominal: Arm::<T>::new(&self.spec.nominal),
            y0: self.y0,
            v_hold: self.v_hold,
        }
    }

    /// Its controller, started held ([`Controller::new`]).
    pub fn controller(&self) -> Controller<T> {
        Controller::lanes([self.controller_start()])
    }

    /// Sample `k`: measure, run the controller `ctrl` (this instance's), push its command
    /// into the delay line, set the two torques of this sample interval and the angles'
    /// trigonometry.
    #[inline(always)]
    pub fn sample(
        &mut self,
        ctrl: &mut Controller<T>,
        k: usize,
        trace: Option<&mut Vec<TraceRow>>,
    ) {
        let y = self.measurement(k, self.x.q);
        let (v, u) = ctrl.step(k, self.y_prev, self.table);
        self.commanded(k, y, u);
        self.tr = Trig::of(self.x.q);
        if let Some(tr) = trace {
            let r = self.sim.r;
            tr.push(TraceRow {
                t: (k * r) as f64 * self.sim.h,
                q: T::to2(self.x.q),
                q_ref: T::to2(self.table.q[k * r]),
                y_hat0: [ctrl.z[0][0][0].f64(), ctrl.z[1][0][0].f64()],
                rho0: [ctrl.z[0][2][0].f64(), ctrl.z[1][2][0].f64()],
                v: T::to2(v),
                u: T::to2(u),
                ud: T::to2(if self.dr > 0 { self.ua } else { self.ub }),
                p: T::to2(self.arm.fk(self.x.q)),
                p_ref: T::to2(self.table.p[k * r]),
            });
        }
    }

    /// The measurement taken at sample `k` of the angles `q` (at `k = 0`, the one taken at
    /// the start), which the controller uses at sample `k + 1`.
    #[inline(always)]
    pub fn measurement(&self, k: usize, q: T::V2) -> T::V2 {
        if k == 0 {
            self.y_prev
        } else {
            self.measure(q, k)
        }
    }

    /// The measurement sample `k`'s controller uses, `y[k−1]`.
    #[inline(always)]
    pub fn y_prev(&self) -> T::V2 {
        self.y_prev
    }

    /// After sample `k`'s controller commanded `u` (`y`: this sample's measurement): the
    /// command's metrics, the delay line, and the two torques of this sample interval.
    #[inline(always)]
    pub fn commanded(&mut self, k: usize, y: T::V2, u: T::V2) {
        self.y_prev = y;
        self.acc.command(u, self.umax);
        let lu = self.ubuf.len();
        let next = |i: usize| if i + 1 == lu { 0 } else { i + 1 };
        let p = self.uslot;
        debug_assert_eq!(p, k % lu, "samples come in order");
        self.ubuf[p] = sat::<T>(u, self.umax, self.ka);
        // Slots (k − dq − 1) mod lu and (k − dq) mod lu.
        let (pa, pb) = (next(p), next(next(p)));
        (self.ua, self.ub) = (self.ubuf[pa], self.ubuf[pb]);
        self.uslot = pa;
    }

    /// The torque on step `i` of the current sample interval.
    #[inline(always)]
    pub fn ud(&self, i: usize) -> T::V2 {
        if i < self.dr { self.ua } else { self.ub }
    }

    /// Takes the new state of plant-grid point `n` (`q_old`: the angles it came from):
    /// divergence check, metrics, trigonometry. Returns false once diverged.
    #[inline(always)]
    pub fn advance(&mut self, n: usize, x: State<T>, q_old: T::V2) -> bool {
        self.x = x;
        self.tr = self.tr.at(q_old, x.q);
        let e = x.q - self.table.q[n];
        let e2 = T::cmul(e, e);
        let en2 = T::x(e2) + T::y(e2);
        if !(en2 <= self.e_fail2) {
            self.diverged_at = Some(n as f64 * self.sim.h);
            return false;
        }
        self.acc.ise_step(e2, self.half_h);
        if n >= self.sim.n_window {
            let d = self.arm.fk_t(&self.tr) - self.table.p[n];
            self.acc.window(e, e2, T::dot(d, d));
        }
        true
    }

    pub fn finish(mut self) -> Metrics {
        if self.sim.n_window == 0 && self.diverged_at.is_none() {
            let (e, ee2) =
                start_window(self.spec, T::to2(self.table.q[0]), T::to2(self.table.p[0]));
            let e = T::from2(e);
            self.acc.window(e, T::cmul(e, e), T::c(ee2));
        }
        self.acc.finish(self.diverged_at)
    }
}

/// What every engine derives from an instance before its first sample, in float64: the
/// CPU instance casts it, the GPU packer (`engine::gpu`) uploads it. The arm starts at
/// rest at `q0 = q*(0) + q_offset`, held by the nominal static torque (docs/model.md §3).
#[derive(Clone, Debug, PartialEq)]
pub struct Start {
    pub q0: [f64; 2],
    /// `ĝ(q0)` and `v_hold = Ĝ(q0) ĝ(q0)`.
    pub u_hold: [f64; 2],
    pub v_hold: [f64; 2],
    /// The held torque as it reaches the joints (saturated, times `ka`): what the delay
    /// line holds before `t = 0`.
    pub ud_hold: [f64; 2],
    /// The first measurement `y(0)` (encoder noise and quantization applied).
    pub y0: [f64; 2],
    /// Encoder quantum `2π / counts` (0: none).
    pub quantum: f64,
    /// The true delay as whole samples `dq` and remaining plant steps `dr`.
    pub dq: usize,
    pub dr: usize,
}

impl Start {
    pub fn of(spec: &InstanceSpec, sim: &SimConfig, q_ref0: [f64; 2]) -> Start {
        let nominal = Arm::<f64>::new(&spec.nominal);
        let q0 = [q_ref0[0] + spec.q_offset[0], q_ref0[1] + spec.q_offset[1]];
        let (u, v) = hold(&nominal, spec.controller.input_gain, glam::DVec2::from(q0));
        let ud = sat::<f64>(u, f64::from2(spec.arm.umax), f64::from2(spec.arm.ka));
        let enc = &spec.encoder;
        let quantum = if enc.counts > 0 {
            std::f64::consts::TAU / enc.counts as f64
        } else {
            0.0
        };
        Start {
            q0,
            u_hold: [u.x, u.y],
            v_hold: [v.x, v.y],
            ud_hold: [ud.x, ud.y],
            y0: measure(enc, rng::stream_id(NOISE_STREAM), quantum, q0, 0),
            quantum,
            dq: spec.delay_steps / sim.r,
            dr: spec.delay_steps % sim.r,
        }
    }
}

/// The encoder in float64 (the CPU instance runs the same steps in its own float type):
/// Gaussian noise keyed by (seed, draw index, sample), then quantization.
fn measure(enc: &Encoder, stream: u32, quantum: f64, q: [f64; 2], k: usize) -> [f64; 2] {
    let mut y = q;
    if enc.sigma > 0.0 {
        let u = rng::uniform2(enc.seed, enc.draw_index, stream, k as u32);
        y = [
            y[0] + probit(u[0]) * enc.sigma,
            y[1] + probit(u[1]) * enc.sigma,
        ];
    }
    if enc.counts > 0 {
        y = y.map(|x| (x / quantum).round() * quantum);
    }
    y
}

/// The error at `t = 0`, which belongs to the ultimate-bound window when the window is
/// the whole run: the joint error and the squared end-effector error.
pub fn start_window(spec: &InstanceSpec, q_ref0: [f64; 2], p_ref0: [f64; 2]) -> ([f64; 2], f64) {
    let arm = Arm::<f64>::new(&spec.arm);
    let r0 = glam::DVec2::from(q_ref0);
    let q0 = r0 + glam::DVec2::from(spec.q_offset);
    let e = q0 - r0;
    let d = arm.fk(q0) - glam::DVec2::from(p_ref0);
    ([e.x, e.y], d.dot(d))
}

#[inline(always)]
fn run<T: Real, const BL: bool>(
    spec: &InstanceSpec,
    sim: &SimConfig,
    table: &RefTable<T>,
    mut trace: Option<&mut Vec<TraceRow>>,
) -> Metrics {
    let mut inst = Instance::new(spec, sim, table);
    let mut ctrl = inst.controller();
    let h = T::c(sim.h);
    let r = sim.r;
    'samples: for k in 0..sim.n_steps / r {
        inst.sample(&mut ctrl, k, trace.as_deref_mut());
        for i in 0..r {
            let q_old = inst.x.q;
            let x = inst.arm.rk4_t::<BL>(&inst.x, &inst.tr, inst.ud(i), h);
            if !inst.advance(k * r + i + 1, x, q_old) {
                break 'samples;
            }
        }
    }
    inst.finish()
}

/// Standard normal quantile (inverse CDF) of `p ∈ (0, 1)`.
pub fn probit(p: f64) -> f64 {
    use statrs::distribution::{ContinuousCDF, Normal};
    Normal::standard().inverse_cdf(p)
}
