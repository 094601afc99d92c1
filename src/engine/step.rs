//! The exact float32 twin of `shaders/step.wgsl`: the GPU's algorithm (deviation
//! coordinates, the innovation-form observer, the Kahan-carried window sums, its own
//! sin/cos/tanh polynomials) line by line in Rust, function by function with the same
//! names and in the same order, on the same packed inputs (`gpu::pack`, `gpu::RefTables`)
//! and closed by the same `gpu::metrics`. The GPU is tested against it (it should agree to
//! float32 rounding, where a driver may contract or approximate) as well as against the
//! float64 reference engine (to the tolerances of `verify`).
//!
//! Differences from the shader: one instance at a time with its own history rings (the
//! shader's slot-major buffers hold the same values), all samples in one call (the shader
//! gives the same results wherever its dispatches begin), no trace.

// The shader's constants are written with its own digits (see `lit!`), not as std consts.
#![allow(clippy::excessive_precision, clippy::approx_constant)]

use glam::{Vec2, Vec4};

use super::Batch;
use super::layout::{GpuArm, GpuInstance, GpuState};
use super::pack::{RESUM_SAMPLES, RefTables, metrics, pack};
use crate::model::Metrics;
use crate::model::controller::Law;

/// WGSL's `round`: to the nearest integer, ties to even.
fn round(x: f32) -> f32 {
    x.round_ties_even()
}

/// WGSL's `clamp(e, lo, hi)` = `min(max(e, lo), hi)`.
fn clamp(e: f32, lo: f32, hi: f32) -> f32 {
    e.max(lo).min(hi)
}

fn v2(a: [f32; 2]) -> Vec2 {
    Vec2::new(a[0], a[1])
}

// ---- model/fastmath.rs --------------------------------------------------------------------

/// A WGSL float literal as naga makes it: the decimal read as float64, then rounded to
/// float32 (as an abstract float concretized), written with the shader's own digits.
macro_rules! lit {
    ($x:literal) => {
        $x as f32
    };
}

fn sin_cos(x: f32) -> Vec2 {
    let j = round(x * lit!(0.63661977236758134));
    let r = ((x - j * lit!(1.5703125)) - j * lit!(4.837512969970703125e-4))
        - j * lit!(7.54978995489188216e-8);
    let z = r * r;
    let s = r + r
        * z
        * (lit!(-1.6666654611e-1) + z * (lit!(8.3321608736e-3) + z * lit!(-1.9515295891e-4)));
    let co = 1.0 - 0.5 * z
        + z * z
            * (lit!(4.166664568298827e-2)
                + z * (lit!(-1.388731625493765e-3) + z * lit!(2.443315711809948e-5)));
    match (j as i32) & 3 {
        0 => Vec2::new(s, co),
        1 => Vec2::new(co, -s),
        2 => Vec2::new(-s, -co),
        _ => Vec2::new(-co, s),
    }
}

fn exp_neg(y: f32) -> f32 {
    let k = round(y * lit!(1.4426950408889634));
    let r = (y - k * lit!(0.693145751953125)) - k * lit!(1.428606765330187e-6);
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (lit!(1.6666667e-1)
                    + r * (lit!(4.1666668e-2)
                        + r * (lit!(8.333334e-3) + r * lit!(1.3888889e-3))))));
    p * f32::from_bits(((k as i32 + 127) as u32) << 23)
}

fn fast_tanh(x: f32) -> f32 {
    let e = exp_neg(-2.0 * x.abs().min(40.0));
    let t = (1.0 - e) / (1.0 + e);
    if x < 0.0 { -t } else { t }
}

// ---- model/arm.rs -------------------------------------------------------------------------

fn spring(arm: &GpuArm, delta: f32, ddelta: f32, alpha: f32) -> f32 {
    let dz = delta - clamp(delta, -alpha, alpha);
    let damp = if delta.abs() > alpha {
        arm.cs * ddelta
    } else {
        0.0
    };
    arm.ks * dz + damp
}

fn deriv8(arm: &GpuArm, backlash: bool, x: &[f32; 8], tr: Vec4, qdref: Vec2, ud: Vec2) -> [f32; 8] {
    let (s1, c1) = (tr.x, tr.y);
    let (s2, c2) = (tr.z, tr.w);
    let c12 = c1 * c2 - s1 * s2;
    let (qd1, qd2) = (qdref.x + x[2], qdref.y + x[3]);
    let (thd1, thd2) = (qdref.x + x[6], qdref.y + x[7]);
    let hh = arm.a2 * s2;
    let cor1 = -hh * qd2 * (2.0 * qd1 + qd2);
    let cor2 = hh * qd1 * qd1;
    let g1 = arm.g1 * c1 + arm.g2 * c12;
    let g2 = arm.g2 * c12;
    let f1 = arm.b1 * qd1 + arm.fc1 * fast_tanh(qd1 * arm.inv_vs);
    let f2 = arm.b2 * qd2 + arm.fc2 * fast_tanh(qd2 * arm.inv_vs);
    let bias1 = cor1 + g1 + f1;
    let bias2 = cor2 + g2 + f2;
    let extra = if backlash { 0.0 } else { arm.jm };
    let m11 = arm.a1 + 2.0 * arm.a2 * c2 + extra;
    let m12 = arm.a3 + arm.a2 * c2;
    let m22 = arm.a3 + extra;
    let inv_det = 1.0 / (m11 * m22 - m12 * m12);
    let mut o = [0f32; 8];
    o[0] = qd1;
    o[1] = qd2;
    if backlash {
        let ts1 = spring(arm, x[4] - x[0], x[6] - x[2], arm.alpha1);
        let ts2 = spring(arm, x[5] - x[1], x[7] - x[3], arm.alpha2);
        let (r1, r2) = (ts1 - bias1, ts2 - bias2);
        o[2] = (m22 * r1 - m12 * r2) * inv_det;
        o[3] = (m11 * r2 - m12 * r1) * inv_det;
        o[4] = thd1;
        o[5] = thd2;
        o[6] = (ud.x - ts1 - thd1 * arm.bm) * arm.inv_jm;
        o[7] = (ud.y - ts2 - thd2 * arm.bm) * arm.inv_jm;
    } else {
        let r1 = ud.x - bias1 - qd1 * arm.bm;
        let r2 = ud.y - bias2 - qd2 * arm.bm;
        o[2] = (m22 * r1 - m12 * r2) * inv_det;
        o[3] = (m11 * r2 - m12 * r1) * inv_det;
    }
    o
}

fn trig(qref: Vec2, x: &[f32; 8]) -> Vec4 {
    let a = sin_cos(qref.x + x[0]);
    let b = sin_cos(qref.y + x[1]);
    Vec4::new(a.x, a.y, b.x, b.y)
}

const SHIFT_MAX: f32 = 0.1;

fn shift(s: f32, co: f32, d: f32) -> Vec2 {
    let d2 = d * d;
    let sd = d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0)));
    let cdm1 = -d2 * 0.5 * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0)));
    Vec2::new(s + (s * cdm1 + co * sd), co + (co * cdm1 - s * sd))
}

fn trig_shift(t0: Vec4, x0: &[f32; 8], xs: &[f32; 8], qref: Vec2) -> Vec4 {
    let (d1, d2) = (xs[0] - x0[0], xs[1] - x0[1]);
    if d1.abs() > SHIFT_MAX || d2.abs() > SHIFT_MAX {
        return trig(qref, xs);
    }
    let (a, b) = (shift(t0.x, t0.y, d1), shift(t0.z, t0.w, d2));
    Vec4::new(a.x, a.y, b.x, b.y)
}

fn axpy(x: &[f32; 8], k: &[f32; 8], a: f32) -> [f32; 8] {
    std::array::from_fn(|j| x[j] + k[j] * a)
}

fn rk4(
    arm: &GpuArm,
    backlash: bool,
    x: &[f32; 8],
    r: Vec4,
    dr: Vec4,
    ud: Vec2,
    h: f32,
) -> [f32; 8] {
    let (qref, qdref) = (Vec2::new(r.x, r.y), Vec2::new(r.z, r.w));
    let t0 = trig(qref, x);
    let k1 = deriv8(arm, backlash, x, t0, qdref, ud);
    let x2 = axpy(x, &k1, 0.5 * h);
    let k2 = deriv8(arm, backlash, &x2, trig_shift(t0, x, &x2, qref), qdref, ud);
    let x3 = axpy(x, &k2, 0.5 * h);
    let k3 = deriv8(arm, backlash, &x3, trig_shift(t0, x, &x3, qref), qdref, ud);
    let x4 = axpy(x, &k3, h);
    let k4 = deriv8(arm, backlash, &x4, trig_shift(t0, x, &x4, qref), qdref, ud);
    let sixth = h / 6.0;
    let sub = [dr.x, dr.y, dr.z, dr.w, dr.x, dr.y, dr.z, dr.w];
    std::array::from_fn(|j| {
        let inc = (k1[j] + (k2[j] + k3[j]) * 2.0 + k4[j]) * sixth - sub[j];
        x[j] + inc
    })
}

fn dcs(sc: Vec2, d: f32) -> Vec2 {
    let hh = sin_cos(0.5 * d);
    let ms = sc.x * hh.y + sc.y * hh.x;
    let mc = sc.y * hh.y - sc.x * hh.x;
    Vec2::new(-2.0 * ms * hh.x, 2.0 * mc * hh.x)
}

/// One invocation's inputs and histories (the shader's buffers, for one instance).
struct Inv<'a> {
    c: &'a GpuInstance,
    t: &'a RefTables,
    backlash: bool,
    h: f32,
    r: u32,
    n_window: u32,
    e_fail2: f32,
    vbuf: Vec<Vec2>,
    ubuf: Vec<Vec2>,
}

impl Inv<'_> {
    fn ref_s(&self, j: u32) -> Vec2 {
        v2(self.t.s[j as usize])
    }
    fn ref_q(&self, n: u32) -> Vec4 {
        Vec4::from_array(self.t.q[n as usize])
    }
    fn ref_dq(&self, n: u32) -> Vec4 {
        Vec4::from_array(self.t.dq[n as usize])
    }

    // ---- model/controller.rs ---------------------------------------------------------------

    fn ref_diff(&self, b: u32, a: u32) -> Vec2 {
        (self.ref_s(b * 4) - self.ref_s(a * 4)) + (self.ref_s(b * 4 + 1) - self.ref_s(a * 4 + 1))
    }

    fn observe_joint(&self, z0: &mut [f32; 5], z1: &mut [f32; 5], yp: Vec2, va: Vec2, k: u32) {
        let c = self.c;
        let mut o0 = [0f32; 5];
        let mut o1 = [0f32; 5];
        let inn0 = yp.x - z0[0];
        let inn1 = yp.y - z1[0];
        for a in 0..c.n_obs as usize {
            let mut acc0 = c.gv[a] * va.x + c.gy[a] * inn0;
            let mut acc1 = c.gv[a] * va.y + c.gy[a] * inn1;
            for b in 0..c.n_obs as usize {
                acc0 += c.phi[a * 5 + b] * z0[b];
                acc1 += c.phi[a * 5 + b] * z1[b];
            }
            o0[a] = z0[a] + acc0;
            o1[a] = z1[a] + acc1;
        }
        let dq = self.ref_diff(k, k - 1);
        o0[0] -= dq.x;
        o1[0] -= dq.y;
        *z0 = o0;
        *z1 = o1;
    }

    fn predict(&self, y0: Vec2, y1: Vec2, rho: Vec2, s1: Vec2, sw: Vec2) -> [Vec2; 2] {
        let c = self.c;
        let df = c.d as f32;
        let net = rho + v2(c.v_hold);
        let a1 = s1 + net * df;
        let aw = sw + net * (df * df * 0.5);
        let y1p = y1 + a1 * c.ts;
        let y0p = y0 + y1 * c.tau_hat + aw * (c.ts * c.ts);
        [y0p, y1p]
    }

    fn control(&self, k: u32, ep0: Vec2, ep1: Vec2, rho: Vec2, integ: &mut Vec2) -> Vec2 {
        let c = self.c;
        let rb = (k + c.d) * 4;
        let mut v = self.ref_s(rb + 3) - v2(c.kp) * ep0 - v2(c.kd) * ep1;
        if c.law == Law::Pid as u32 {
            if k > 0 {
                *integ += ep0 * c.ts;
            }
            v -= v2(c.ki) * *integ;
        } else {
            v -= rho;
        }
        v
    }

    fn command(&self, k: u32, y0: Vec2, v: Vec2) -> Vec2 {
        let n = &self.c.nom;
        if self.c.const_gain != 0 {
            return v2(n.diag) * v;
        }
        let cc = sin_cos(self.ref_s(k * 4).y + (self.ref_s(k * 4 + 1).y + y0.y)).y;
        let m11 = n.a1 + 2.0 * n.a2 * cc + n.jm;
        let m12 = n.a3 + n.a2 * cc;
        let m22 = n.a3 + n.jm;
        Vec2::new(m11 * v.x + m12 * v.y, m12 * v.x + m22 * v.y)
    }

    // ---- model/metrics.rs ------------------------------------------------------------------

    fn acc_command(&self, s: &mut GpuState, u: Vec2) {
        let au = u.abs();
        s.u_peak = v2(s.u_peak).max(au).to_array();
        if au.x >= self.c.umax[0] || au.y >= self.c.umax[1] {
            s.sat += 1;
        }
        s.samples += 1;
    }

    fn acc_ise_step(&self, s: &mut GpuState, e2: Vec2) {
        let term = (v2(s.e2_prev) + e2) * (0.5 * self.h);
        let yk = term - v2(s.ise_c);
        let t = v2(s.ise) + yk;
        s.ise_c = ((t - v2(s.ise)) - yk).to_array();
        s.ise = t.to_array();
        s.e2_prev = e2.to_array();
    }

    fn acc_window(&self, s: &mut GpuState, np: u32, e: Vec2, en2: f32) {
        let (c, arm) = (self.c, &self.c.arm);
        let tw = self.t.w[np as usize];
        let (r1, r12) = (Vec2::new(tw[0], tw[1]), Vec2::new(tw[2], tw[3]));
        let d = arm.l1 * dcs(r1, e.x)
            + arm.l2 * dcs(r12, e.x + e.y)
            + c.dl[0] * Vec2::new(r1.y, r1.x)
            + c.dl[1] * Vec2::new(r12.y, r12.x);
        s.ub_j = v2(s.ub_j).max(e.abs()).to_array();
        s.ub2 = s.ub2.max(en2);
        s.ee2 = s.ee2.max(d.x * d.x + d.y * d.y);
    }

    // ---- model/sim.rs ----------------------------------------------------------------------

    fn measure(&self, k: u32, delta: Vec2) -> Vec2 {
        let mut y = delta;
        let q = self.c.quantum;
        if q > 0.0 {
            let (qhi, qlo) = (self.ref_s(k * 4), self.ref_s(k * 4 + 1));
            let a = qhi + (qlo + y);
            let ya = Vec2::new(round(a.x / q) * q, round(a.y / q) * q);
            y = (ya - qhi) - qlo;
        }
        y
    }

    fn v_hist(&self, m_plus: u32, l: u32) -> Vec2 {
        self.vbuf[(m_plus % l) as usize]
    }

    fn applied(&self, k: u32, back: u32, lu: u32) -> Vec2 {
        if k < back {
            return v2(self.c.ud_hold);
        }
        self.ubuf[((k - back) % lu) as usize]
    }

    fn window_sums(&self, k: u32, l: u32) -> [Vec2; 2] {
        let c = self.c;
        let df = c.d as f32;
        let (mut s1, mut sw) = (Vec2::ZERO, Vec2::ZERO);
        for j in 0..c.d {
            // u32 arithmetic wraps in WGSL; the offset keeps the slot right for k < D.
            let m = k.wrapping_sub(c.d).wrapping_add(j).wrapping_add(4096 * l);
            let aj = self.v_hist(m, l) - v2(c.v_hold);
            s1 += aj;
            sw += aj * (df - j as f32 - 0.5);
        }
        [s1, sw]
    }

    fn slide_window(&self, w: &mut [Vec2; 4], vout: Vec2, v: Vec2) {
        let df = self.c.d as f32;
        let xo = vout - v2(self.c.v_hold);
        let xi = v - v2(self.c.v_hold);
        let [s1, sw, c1, cw] = *w;
        let yw = ((s1 - xo * (df + 0.5)) + xi * 0.5) - cw;
        let tw = sw + yw;
        let ys = (xi - xo) - c1;
        let ts1 = s1 + ys;
        *w = [ts1, tw, (ts1 - s1) - ys, (tw - sw) - yw];
    }

    /// The shader's `main` for this instance over samples `0 .. n_samples`.
    fn main(&mut self, s: &mut GpuState, n_samples: u32) {
        let c = self.c;
        let mut x = s.x;
        let (mut z0, mut z1) = (s.z0, s.z1);
        let mut integ = v2(s.integ);
        let l = c.d + 1;
        let lu = c.dq + 2;
        let mut w = [
            Vec2::new(s.win[0], s.win[1]),
            Vec2::new(s.win[2], s.win[3]),
            Vec2::new(s.win[4], s.win[5]),
            Vec2::new(s.win[6], s.win[7]),
        ];
        let mut va = v2(c.v_hold);
        for k in 0..n_samples {
            if k % RESUM_SAMPLES == 0 {
                let f = self.window_sums(k, l);
                w = [f[0], f[1], Vec2::ZERO, Vec2::ZERO];
            }
            let mut y = self.measure(k, Vec2::new(x[0], x[1]));
            if k == 0 {
                y = v2(s.y_prev);
            }
            if k > 0 {
                self.observe_joint(&mut z0, &mut z1, v2(s.y_prev), va, k);
            }
            let y0 = Vec2::new(z0[0], z1[0]);
            let y1 = Vec2::new(z0[1], z1[1]);
            let rho = if c.law == Law::Pid as u32 {
                Vec2::ZERO
            } else {
                Vec2::new(z0[2], z1[2])
            };
            let pr = self.predict(y0, y1, rho, w[0], w[1]);
            let ep0 = pr[0] - self.ref_diff(k + c.d, k);
            let ep1 = pr[1] - self.ref_s((k + c.d) * 4 + 2);
            let v = self.control(k, ep0, ep1, rho, &mut integ);
            if c.d > 0 {
                let vout = self.v_hist(k.wrapping_sub(c.d).wrapping_add(4096 * l), l);
                self.slide_window(&mut w, vout, v);
                va = vout;
            } else {
                va = v;
            }
            self.vbuf[(k % l) as usize] = v;
            let u = self.command(k, y0, v);
            s.y_prev = y.to_array();
            self.acc_command(s, u);
            let clamped = Vec2::new(
                clamp(u.x, -c.umax[0], c.umax[0]),
                clamp(u.y, -c.umax[1], c.umax[1]),
            );
            self.ubuf[(k % lu) as usize] = v2(c.ka) * clamped;
            let ua = self.applied(k, c.dq + 1, lu);
            let ub = self.applied(k, c.dq, lu);
            for st_i in 0..self.r {
                let ud = if st_i < c.dr { ua } else { ub };
                let np = k * self.r + st_i + 1;
                x = rk4(
                    &c.arm,
                    self.backlash,
                    &x,
                    self.ref_q(np - 1),
                    self.ref_dq(np - 1),
                    ud,
                    self.h,
                );
                let e = Vec2::new(x[0], x[1]);
                let e2 = e * e;
                let en2 = e2.x + e2.y;
                if !(en2 <= self.e_fail2) {
                    s.diverged_at = np;
                    (s.x, s.z0, s.z1, s.integ) = (x, z0, z1, integ.to_array());
                    return;
                }
                self.acc_ise_step(s, e2);
                if np >= self.n_window {
                    self.acc_window(s, np, e, en2);
                }
            }
        }
        (s.x, s.z0, s.z1, s.integ) = (x, z0, z1, integ.to_array());
        s.win = [
            w[0].x, w[0].y, w[1].x, w[1].y, w[2].x, w[2].y, w[3].x, w[3].y,
        ];
    }
}

/// Runs every job of `batch` through the twin and returns the final states (as the GPU
/// leaves them) and their metrics.
pub fn run(batch: &Batch) -> (Vec<GpuState>, Vec<Metrics>) {
    let sim = &batch.sim;
    let table = &batch.table;
    let t = RefTables::of(table);
    let n_samples = (sim.n_steps / sim.r) as u32;
    let q0 = [table.q[0].x, table.q[0].y];
    let qd0 = [table.qd[0].x, table.qd[0].y];
    batch
        .specs
        .iter()
        .map(|spec| {
            let (c, mut s) = pack(spec, sim, q0, qd0);
            let mut inv = Inv {
                c: &c,
                t: &t,
                backlash: batch.backlash,
                h: sim.h as f32,
                r: sim.r as u32,
                n_window: sim.n_window as u32,
                e_fail2: (sim.e_fail * sim.e_fail) as f32,
                vbuf: vec![v2(c.v_hold); (c.d + 1) as usize],
                ubuf: vec![Vec2::ZERO; (c.dq + 2) as usize],
            };
            inv.main(&mut s, n_samples);
            let m = metrics(&s, sim, spec, table);
            (s, m)
        })
        .unzip()
}
