//! One instance from start to end (model.md sections 1–4): the sample loop of the
//! controller, the plant's delay line at step resolution, RK4 steps between samples, the
//! measurement, and the metrics. Generic over the float type and, at compile time, over
//! the transmission, so the step loop does not branch on configuration.

use super::arm::{Arm, ArmParams, State};
use super::controller::{Controller, ControllerConfig, InputGain};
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
}

/// Nominal static torque `ĝ(q0)` and `v_hold = Ĝ(q0) ĝ(q0)` of the held arm.
pub fn hold<T: Real>(nominal: &Arm<T>, gain: InputGain, q0: T::V2) -> (T::V2, T::V2) {
    let g = nominal.gravity(q0);
    let v = match gain {
        InputGain::Model => T::inverse(nominal.mass(T::y(q0).cos(), nominal.jm)) * g,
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

fn run<T: Real, const BL: bool>(
    spec: &InstanceSpec,
    sim: &SimConfig,
    table: &RefTable<T>,
    mut trace: Option<&mut Vec<TraceRow>>,
) -> Metrics {
    let arm = Arm::<T>::new(&spec.arm);
    let nominal = Arm::<T>::new(&spec.nominal);
    let umax = T::from2(spec.arm.umax);
    let ka = T::from2(spec.arm.ka);
    let h = T::c(sim.h);
    let half_h = T::c(0.5 * sim.h);
    let r = sim.r;
    let n_samples = sim.n_steps / r;
    let e_fail2 = T::c(sim.e_fail * sim.e_fail);

    let q0 = table.q[0] + T::from2(spec.q_offset);
    let zero = T::splat(T::zero());
    let mut x = State::<T> {
        q: q0,
        qd: zero,
        th: q0,
        thd: zero,
    };
    let (u_hold, v_hold) = hold(&nominal, spec.controller.input_gain, q0);
    let ud_hold = sat::<T>(u_hold, umax, ka);

    // Plant delay line at sample resolution: the torque applied on step n is the one
    // commanded at sample floor((n − Nd)/R), so within sample k it switches once, at step
    // dr = Nd mod R, from sample k − dq − 1 to k − dq (dq = Nd div R).
    let (dq, dr) = (spec.delay_steps / r, spec.delay_steps % r);
    let lu = dq + 2;
    let mut ubuf = vec![ud_hold; lu];
    let applied = |ubuf: &[T::V2], j: isize| -> T::V2 {
        if j < 0 {
            ud_hold
        } else {
            ubuf[j as usize % lu]
        }
    };

    let enc = &spec.encoder;
    let quantum = if enc.counts > 0 {
        T::c(std::f64::consts::TAU / enc.counts as f64)
    } else {
        T::zero()
    };
    let noise_stream = rng::stream_id(NOISE_STREAM);
    let measure = |q: T::V2, k: usize| -> T::V2 {
        let mut y = q;
        if enc.sigma > 0.0 {
            let u = rng::uniform2(enc.seed, enc.draw_index, noise_stream, k as u32);
            let n = T::v2(T::c(probit(u[0])), T::c(probit(u[1])));
            y = y + n * T::c(enc.sigma);
        }
        if enc.counts > 0 {
            y = T::v2(
                (T::x(y) / quantum).round() * quantum,
                (T::y(y) / quantum).round() * quantum,
            );
        }
        y
    };

    let y0 = measure(x.q, 0);
    let mut ctrl = Controller::<T>::new(&spec.controller, nominal, y0, v_hold);
    let mut acc = Acc::<T>::new(x.q - table.q[0]);
    let mut diverged_at = None;
    let mut y_prev = y0;

    'samples: for k in 0..n_samples {
        let y = if k == 0 { y0 } else { measure(x.q, k) };
        let (v, u) = ctrl.step(k, y_prev, table);
        y_prev = y;
        acc.command(u, umax);
        ubuf[k % lu] = sat::<T>(u, umax, ka);
        let ua = applied(&ubuf, k as isize - dq as isize - 1);
        let ub = applied(&ubuf, k as isize - dq as isize);
        if let Some(tr) = trace.as_deref_mut() {
            tr.push(TraceRow {
                t: (k * r) as f64 * sim.h,
                q: T::to2(x.q),
                q_ref: T::to2(table.q[k * r]),
                y_hat0: [ctrl.z[0][0].f64(), ctrl.z[1][0].f64()],
                rho0: [ctrl.z[0][2].f64(), ctrl.z[1][2].f64()],
                v: T::to2(v),
                u: T::to2(u),
                ud: T::to2(if dr > 0 { ua } else { ub }),
            });
        }
        for i in 0..r {
            let ud = if i < dr { ua } else { ub };
            x = arm.rk4::<BL>(&x, ud, h);
            let n = k * r + i + 1;
            let e = x.q - table.q[n];
            let e2 = T::cmul(e, e);
            let en2 = T::x(e2) + T::y(e2);
            if !(en2 <= e_fail2) {
                diverged_at = Some(n as f64 * sim.h);
                break 'samples;
            }
            acc.ise_step(e2, half_h);
            if n >= sim.n_window {
                let d = arm.fk(x.q) - table.p[n];
                acc.window(e, e2, T::dot(d, d));
            }
        }
    }
    if sim.n_window == 0 && diverged_at.is_none() {
        // t = 0 belongs to a window that covers the whole run.
        let e = q0 - table.q[0];
        let d = arm.fk(q0) - table.p[0];
        acc.window(e, T::cmul(e, e), T::dot(d, d));
    }
    acc.finish(diverged_at)
}

/// Standard normal quantile (inverse CDF) of `p ∈ (0, 1)`.
pub fn probit(p: f64) -> f64 {
    use statrs::distribution::{ContinuousCDF, Normal};
    Normal::standard().inverse_cdf(p)
}
