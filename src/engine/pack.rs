//! The host side of the shader contract (the structs are in `layout`): each instance's
//! constants packed in float64 and rounded once to float32 ([`pack`]), the reference as the
//! shader reads it ([`RefTables`]), and a finished state's metrics closed exactly as the
//! CPU engine closes its own ([`metrics`]). The float32 twin (`step`) uses the same three.

use super::layout::{GpuArm, GpuInstance, GpuNominal, GpuState};
use crate::model::controller::Held;
use crate::model::metrics::Acc;
use crate::model::sim::{Start, start_window};
use crate::model::{Arm, InputGain, InstanceSpec, Metrics, Real, RefTable, SimConfig};

fn f2(a: [f64; 2]) -> [f32; 2] {
    [a[0] as f32, a[1] as f32]
}

/// The reference as the shader reads it, in float32: `q` = (q*, q̇*) on the plant grid,
/// `s` = (q*_hi, q*_lo, q̇*, q̈*) per sample (a head and tail, so differences of reference
/// angles are exact to the rounding of the small difference), `dq` = the per-step
/// increments of (q*, q̇*), differenced in float64.
pub struct RefTables {
    pub q: Vec<[f32; 4]>,
    pub s: Vec<[f32; 2]>,
    pub dq: Vec<[f32; 4]>,
    /// `(sin q*1, cos q*1, sin(q*1 + q*2), cos(q*1 + q*2))` on the plant grid, formed in
    /// float64: the window metrics' reference trigonometry.
    pub w: Vec<[f32; 4]>,
}

impl RefTables {
    pub fn of(table: &RefTable<f64>) -> RefTables {
        let q: Vec<[f32; 4]> = table
            .q
            .iter()
            .zip(&table.qd)
            .map(|(q, qd)| [q.x as f32, q.y as f32, qd.x as f32, qd.y as f32])
            .collect();
        // Per sample: q* split into float32 head and tail (q* = hi + lo to ~1e-15 rad), so
        // the controller's differences of reference angles are exact to float32 rounding of
        // the (small) difference; then q̇*, q̈*.
        let s: Vec<[f32; 2]> = table
            .samp
            .iter()
            .flat_map(|s| {
                let hi = [s[0].x as f32, s[0].y as f32];
                let lo = [
                    (s[0].x - hi[0] as f64) as f32,
                    (s[0].y - hi[1] as f64) as f32,
                ];
                [
                    hi,
                    lo,
                    [s[1].x as f32, s[1].y as f32],
                    [s[2].x as f32, s[2].y as f32],
                ]
            })
            .collect();
        let dq: Vec<[f32; 4]> = table
            .q
            .windows(2)
            .zip(table.qd.windows(2))
            .map(|(w, v)| {
                [
                    (w[1].x - w[0].x) as f32,
                    (w[1].y - w[0].y) as f32,
                    (v[1].x - v[0].x) as f32,
                    (v[1].y - v[0].y) as f32,
                ]
            })
            .collect();
        let w: Vec<[f32; 4]> = table
            .q
            .iter()
            .map(|q| {
                let (s1, c1) = q.x.sin_cos();
                let (s12, c12) = (q.x + q.y).sin_cos();
                [s1 as f32, c1 as f32, s12 as f32, c12 as f32]
            })
            .collect();
        RefTables { q, s, dq, w }
    }
}

/// The constants and initial state of one instance, computed in float64 on the host.
pub fn pack(
    spec: &InstanceSpec,
    sim: &SimConfig,
    q_ref0: [f64; 2],
    qd_ref0: [f64; 2],
) -> (GpuInstance, GpuState) {
    let arm = Arm::<f64>::new(&spec.arm);
    let nom = Arm::<f64>::new(&spec.nominal);
    let st = Start::of(spec, sim, q_ref0);
    let (q0, y0, v_hold, ud_hold, quantum) = (st.q0, st.y0, st.v_hold, st.ud_hold, st.quantum);
    let c = &spec.controller;
    let (diag, constant) = match c.input_gain {
        InputGain::Model => ([0.0, 0.0], 0),
        InputGain::Constant(m) => (m, 1),
    };
    let mut phi = [0f32; 25];
    for a in 0..5 {
        for b in 0..5 {
            // Φ − I + Γy e1ᵀ, formed in float64 (the shader's innovation form).
            // Zero outside the observer's n states, so the shader's unrolled 5 × 5
            // update leaves the padding as it is.
            if a >= c.observer.n || b >= c.observer.n {
                continue;
            }
            let eye = if a == b { 1.0 } else { 0.0 };
            let inj = if b == 0 { c.observer.gy[a] } else { 0.0 };
            phi[a * 5 + b] = (c.observer.phi[a][b] - eye + inj) as f32;
        }
    }
    let g = GpuInstance {
        arm: GpuArm::of(&arm),
        nom: GpuNominal {
            a1: nom.a1 as f32,
            a2: nom.a2 as f32,
            a3: nom.a3 as f32,
            jm: nom.jm as f32,
            diag: f2(diag),
        },
        umax: f2(spec.arm.umax),
        ka: f2(spec.arm.ka),
        kp: f2(c.kp),
        kd: f2(c.kd),
        ki: f2(c.ki),
        q0: f2(q0),
        ud_hold: f2(ud_hold),
        v_hold: f2(v_hold),
        ts: c.ts as f32,
        tau_hat: (c.ts * c.d as f64) as f32,
        quantum: quantum as f32,
        dq: st.dq as u32,
        dr: st.dr as u32,
        d: c.d as u32,
        law: c.kind.def().law as u32,
        n_obs: c.observer.n as u32,
        const_gain: constant,
        _pad0: 0,
        phi,
        gv: c.observer.gv.map(|x| x as f32),
        gy: c.observer.gy.map(|x| x as f32),
        _pad1: 0.0,
        dl: [
            (spec.arm.l1 - spec.nominal.l1) as f32,
            (spec.arm.l2 - spec.nominal.l2) as f32,
        ],
        ..Default::default()
    };
    // Deviations from the reference (see shaders/step.wgsl): δ = φ = q_offset.
    let off = spec.q_offset;
    let mut s = GpuState {
        // Velocities too: the arm starts at rest, w = ψ = −q̇*(0).
        x: [
            off[0],
            off[1],
            -qd_ref0[0],
            -qd_ref0[1],
            off[0],
            off[1],
            -qd_ref0[0],
            -qd_ref0[1],
        ]
        .map(|x| x as f32),
        // The controller's angles are deviations from q* too: y − q*, ŷ0 − q*.
        y_prev: f2([y0[0] - q_ref0[0], y0[1] - q_ref0[1]]),
        ..Default::default()
    };
    s.z0[0] = (y0[0] - q_ref0[0]) as f32;
    s.z1[0] = (y0[1] - q_ref0[1]) as f32;
    let held = Held::of(c, v_hold);
    s.integ = f2(held.integ);
    s.z0[2] = held.rho0[0] as f32;
    s.z1[2] = held.rho0[1] as f32;
    let e0 = [q0[0] - q_ref0[0], q0[1] - q_ref0[1]];
    s.e2_prev = [(e0[0] * e0[0]) as f32, (e0[1] * e0[1]) as f32];
    // What the shader needs to form this state itself at sample 0.
    let g = GpuInstance {
        off: f2(off),
        y0d: s.y_prev,
        integ0: s.integ,
        rho00: [s.z0[2], s.z1[2]],
        e2_0: s.e2_prev,
        ..g
    };
    (g, s)
}

/// The metrics of a finished state: the GPU's accumulators closed exactly as the CPU
/// instance closes its own (`Acc::finish`, `start_window`).
pub fn metrics(
    s: &GpuState,
    sim: &SimConfig,
    spec: &InstanceSpec,
    table: &RefTable<f64>,
) -> Metrics {
    let v = |a: [f32; 2]| glam::DVec2::new(a[0] as f64, a[1] as f64);
    let mut acc = Acc::<f64> {
        ise: v(s.ise),
        ise_c: glam::DVec2::ZERO,
        e2_prev: glam::DVec2::ZERO,
        ub_j: v(s.ub_j),
        ub2: s.ub2 as f64,
        ee2: s.ee2 as f64,
        u_peak: v(s.u_peak),
        sat: s.sat as usize,
        samples: s.samples as usize,
    };
    let diverged_at = (s.diverged_at != 0).then_some(s.diverged_at as f64 * sim.h);
    if sim.n_window == 0 && diverged_at.is_none() {
        let (e, ee2) = start_window(spec, f64::to2(table.q[0]), f64::to2(table.p[0]));
        let e = glam::DVec2::from(e);
        acc.window(e, e * e, ee2);
    }
    acc.finish(diverged_at)
}

/// The predictor's window sums are re-formed from the history every this many samples
/// (and carried in between), bounding the running sums' drift.
pub const RESUM_SAMPLES: u32 = crate::model::controller::RESUM_SAMPLES as u32;
