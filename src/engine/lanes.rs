//! The CPU engine's kernel: `LANES` instances integrated in lockstep, their states laid
//! out structure-of-arrays, one RK4 stage at a time across all of them, so that the
//! branch-free derivative (`Arm::deriv8`) vectorizes across instances. Each instance runs
//! exactly the operations of `model::sim::simulate` in the same order, so results are
//! bit-identical to it whatever the grouping (tested). Between samples the group's state,
//! trigonometry and per-step metrics stay in lane arrays (the step's end runs across lanes);
//! the per-sample work (measurement, controller, delay line) stays per instance
//! (`sim::Instance`), which the lanes meet at each sample and at the end.

use crate::model::arm::{Arm, Trig, axpy, rk4_comb};
use crate::model::fastmath::TANH_ONE;
use crate::model::metrics::ise_term;
use crate::model::real::Real;
use crate::model::sim::Instance;
use crate::model::{InstanceSpec, Metrics, RefTable, SimConfig, State};

/// Instances per lockstep group: two AVX-512 registers of f64 (four AVX2 ones). The kernel
/// is latency-bound (the derivative's divisions and `tanh` are long chains), so more
/// independent lanes than one register holds keep the vector units busy: on a 2-core AVX2
/// host, 16 lanes ran 1.20–1.30× as fast as 8 and 32 lanes 1.20× (docs/engines.md). The
/// results do not depend on it: each lane runs its instance's own operations.
pub const LANES: usize = 16;
const L: usize = LANES;

/// Per-lane arm parameters, transposed so each field is one contiguous vector; the field
/// list is written once, and `lane` builds a whole `Arm`, so a field `Arm` gains and this
/// list lacks does not compile.
macro_rules! arm_soa {
    ($($f:ident),* $(,)?) => {
        struct ArmSoa {
            $($f: [f64; L],)*
        }

        impl ArmSoa {
            fn new(arms: &[Arm<f64>; L]) -> Self {
                ArmSoa {
                    $($f: std::array::from_fn(|l| arms[l].$f),)*
                }
            }
            #[inline(always)]
            fn lane(&self, l: usize) -> Arm<f64> {
                Arm {
                    $($f: self.$f[l],)*
                }
            }
        }
    };
}

arm_soa!(
    a1, a2, a3, g1, g2, b1, b2, fc1, fc2, inv_vs, jm, inv_jm, bm, ks, cs, alpha1, alpha2, l1, l2,
);

type S8 = [[f64; L]; 8];
type T4 = [[f64; L]; 4];

/// The friction `tanh` of both joints at state `x`, for every lane.
#[inline(always)]
fn friction(arms: &ArmSoa, x: &S8, tf: &mut [[f64; L]; 2]) {
    for (j, tf) in tf.iter_mut().enumerate() {
        let mut arg = [0.0; L];
        for l in 0..L {
            arg[l] = arms.lane(l).friction_arg(x[2 + j][l]);
        }
        // Where every lane's joint slides fast, its tanh is exactly ±1 (`TANH_ONE`): the
        // same bits without the evaluation. A comparison with NaN is false, so a
        // non-finite state still goes through `tanh`.
        // Without an early exit, so the test itself runs across lanes.
        let fast = arg.iter().fold(true, |f, a| f & (a.abs() >= TANH_ONE));
        if fast {
            for l in 0..L {
                tf[l] = 1.0f64.copysign(arg[l]);
            }
        } else {
            for l in 0..L {
                tf[l] = arg[l].tanh_m();
            }
        }
    }
}

/// `k = f(xs, ts)` for every lane (the friction's `tanh` taken from `tf`), and, with
/// `NEXT`, the next stage point `xn = x + a·k` with its trigonometry from `t` by angle
/// addition (as [`shift_trig`] forms it) in the same pass, so each lane's derivative stays
/// in registers for its stage point.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn derivs<const BL: bool, const NEXT: bool>(
    arms: &ArmSoa,
    xs: &S8,
    ts: &T4,
    ud: &[[f64; L]; 2],
    tf: &[[f64; L]; 2],
    k: &mut S8,
    (a, x, t): (f64, &S8, &T4),
    xn: &mut S8,
    tn: &mut T4,
) {
    let mut ok = true;
    for l in 0..L {
        let xl = [
            xs[0][l], xs[1][l], xs[2][l], xs[3][l], xs[4][l], xs[5][l], xs[6][l], xs[7][l],
        ];
        let tl = [ts[0][l], ts[1][l], ts[2][l], ts[3][l]];
        let o = arms
            .lane(l)
            .deriv8_f::<BL>(&xl, &tl, [ud[0][l], ud[1][l]], [tf[0][l], tf[1][l]]);
        for j in 0..8 {
            k[j][l] = o[j];
        }
        if NEXT {
            for j in 0..8 {
                xn[j][l] = axpy(x[j][l], o[j], a);
            }
            ok &= shift_lane(x, xn, t, tn, l);
        }
    }
    if NEXT && !ok {
        fix_trig(x, xn, tn);
    }
}

/// The trigonometry of `to`'s angles from `t`, that of `from`'s: `Trig::at` across lanes,
/// by angle addition, and directly ([`fix_trig`]) in a lane whose shift is too large.
#[inline(always)]
fn shift_trig(from: &S8, to: &S8, t: &T4, ts: &mut T4) {
    let mut ok = true;
    for l in 0..L {
        ok &= shift_lane(from, to, t, ts, l);
    }
    if !ok {
        fix_trig(from, to, ts);
    }
}

/// Lane `l` of [`shift_trig`] by angle addition; false where its shift is too large for
/// that (then [`fix_trig`] must mend the lane).
#[inline(always)]
fn shift_lane(from: &S8, to: &S8, t: &T4, ts: &mut T4, l: usize) -> bool {
    let d1 = to[0][l] - from[0][l];
    let d2 = to[1][l] - from[1][l];
    let (s1, c1) = crate::model::fastmath::sin_cos_shift(t[0][l], t[1][l], d1);
    let (s2, c2) = crate::model::fastmath::sin_cos_shift(t[2][l], t[3][l], d2);
    ts[0][l] = s1;
    ts[1][l] = c1;
    ts[2][l] = s2;
    ts[3][l] = c2;
    Trig::<f64>::shift_ok(glam::DVec2::new(d1, d2))
}

fn fix_trig(from: &S8, to: &S8, ts: &mut T4) {
    for l in 0..L {
        let d = glam::DVec2::new(to[0][l] - from[0][l], to[1][l] - from[1][l]);
        if !Trig::<f64>::shift_ok(d) {
            let t = Trig::<f64>::of(glam::DVec2::new(to[0][l], to[1][l]));
            ts[0][l] = t.s1;
            ts[1][l] = t.c1;
            ts[2][l] = t.s2;
            ts[3][l] = t.c2;
        }
    }
}

/// The per-step metrics of the group (`metrics::Acc`'s, across lanes).
#[derive(Default)]
struct AccLanes {
    ise: [[f64; L]; 2],
    ise_c: [[f64; L]; 2],
    e2_prev: [[f64; L]; 2],
    ub_j: [[f64; L]; 2],
    ub2: [f64; L],
    ee2: [f64; L],
}

impl AccLanes {
    fn load(inst: &[Instance<f64>]) -> Self {
        let mut a = AccLanes::default();
        for (l, it) in inst.iter().enumerate() {
            let c = &it.acc;
            for j in 0..2 {
                a.ise[j][l] = c.ise[j];
                a.ise_c[j][l] = c.ise_c[j];
                a.e2_prev[j][l] = c.e2_prev[j];
                a.ub_j[j][l] = c.ub_j[j];
            }
            a.ub2[l] = c.ub2;
            a.ee2[l] = c.ee2;
        }
        a
    }
    fn store(&self, inst: &mut [Instance<f64>]) {
        for (l, it) in inst.iter_mut().enumerate() {
            let c = &mut it.acc;
            let v = |a: &[[f64; L]; 2]| glam::DVec2::new(a[0][l], a[1][l]);
            c.ise = v(&self.ise);
            c.ise_c = v(&self.ise_c);
            c.e2_prev = v(&self.e2_prev);
            c.ub_j = v(&self.ub_j);
            c.ub2 = self.ub2[l];
            c.ee2 = self.ee2[l];
        }
    }
}

/// Integrates up to [`LANES`] instances that share a transmission, with the widest
/// vector instructions this processor has (AVX-512, AVX2 with FMA, else the SSE2
/// baseline). The arithmetic is IEEE add/sub/mul/div/min/max and explicit fused
/// multiply-adds (`mul_add`), in the same order on every path: a fused multiply-add is
/// correctly rounded whether the processor does it or the library (the baseline path), and
/// Rust never contracts a multiply and an add on its own, so every path gives the same bits.
pub fn run(
    backlash: bool,
    specs: &[InstanceSpec],
    sim: &SimConfig,
    table: &RefTable<f64>,
) -> Vec<Metrics> {
    match Isa::here() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the processor has AVX-512F/DQ/VL, which implies FMA (`Isa::here`).
        Isa::Avx512 => unsafe { run_avx512(backlash, specs, sim, table) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the processor has AVX2 and FMA (`Isa::here`).
        Isa::Avx2Fma => unsafe { run_avx2(backlash, specs, sim, table) },
        _ => run_baseline(backlash, specs, sim, table),
    }
}

/// The instruction set the kernel runs on this processor.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    Avx512,
    Avx2Fma,
    Baseline,
}

impl Isa {
    pub fn here() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512dq")
                && std::arch::is_x86_feature_detected!("avx512vl")
            {
                return Isa::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Isa::Avx2Fma;
            }
        }
        Isa::Baseline
    }
    /// Its name and how many float64 values one vector holds.
    pub fn describe(self) -> (&'static str, usize) {
        match self {
            Isa::Avx512 => ("AVX-512", 8),
            Isa::Avx2Fma => ("AVX2", 4),
            Isa::Baseline => ("SSE2", 2),
        }
    }
}

/// The portable path (SSE2 on x86-64), also used by the tests to check the wide paths.
pub fn run_baseline(
    backlash: bool,
    specs: &[InstanceSpec],
    sim: &SimConfig,
    table: &RefTable<f64>,
) -> Vec<Metrics> {
    run_either(backlash, specs, sim, table)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn run_avx2(
    backlash: bool,
    specs: &[InstanceSpec],
    sim: &SimConfig,
    table: &RefTable<f64>,
) -> Vec<Metrics> {
    run_either(backlash, specs, sim, table)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,fma")]
fn run_avx512(
    backlash: bool,
    specs: &[InstanceSpec],
    sim: &SimConfig,
    table: &RefTable<f64>,
) -> Vec<Metrics> {
    run_either(backlash, specs, sim, table)
}

/// The transmission picked at compile time; inlined into each instruction-set entry point
/// above, so each gets its own vectorized copy of the kernel.
#[inline(always)]
fn run_either(
    backlash: bool,
    specs: &[InstanceSpec],
    sim: &SimConfig,
    table: &RefTable<f64>,
) -> Vec<Metrics> {
    if backlash {
        run_group::<true>(specs, sim, table)
    } else {
        run_group::<false>(specs, sim, table)
    }
}

#[inline(always)]
fn run_group<const BL: bool>(
    specs: &[InstanceSpec],
    sim: &SimConfig,
    table: &RefTable<f64>,
) -> Vec<Metrics> {
    assert!(!specs.is_empty() && specs.len() <= L);
    // A short group is padded with copies of its first instance, whose results are dropped.
    let mut inst: Vec<Instance<f64>> = (0..L)
        .map(|l| Instance::new(&specs[if l < specs.len() { l } else { 0 }], sim, table))
        .collect();
    let mut live = [false; L];
    for (l, a) in live.iter_mut().enumerate() {
        *a = l < specs.len();
    }
    let arms = ArmSoa::new(&std::array::from_fn(|l| inst[l].arm));
    let (h, half, r) = (sim.h, 0.5 * sim.h, sim.r);
    let sixth = h / 6.0;
    let (e_fail2, half_h) = (inst[0].e_fail2, inst[0].half_h);
    // The group's state, its angles' trigonometry and its per-step metrics stay in lane
    // arrays across the steps of a sample; they meet the per-instance structs only at
    // samples (the controller, the delay line) and at the end.
    let (mut x, mut t, mut xs, mut ts): (S8, T4, S8, T4) = Default::default();
    let (mut xs2, mut ts2, mut tf): (S8, T4, [[f64; L]; 2]) = Default::default();
    let (mut k1, mut k2, mut k3, mut k4): (S8, S8, S8, S8) = Default::default();
    for (l, it) in inst.iter().enumerate() {
        let xl = it.x.to8();
        for j in 0..8 {
            x[j][l] = xl[j];
        }
    }
    let mut acc = AccLanes::load(&inst);
    let (mut ua, mut ub, mut ud) = ([[0.0; L]; 2], [[0.0; L]; 2], [[0.0; L]; 2]);
    let mut dr = [0usize; L];
    // Whether any lane has stopped (diverged, or pads a short group).
    let mut dead = specs.len() < L;
    for k in 0..sim.n_steps / r {
        for (l, it) in inst.iter_mut().enumerate() {
            if live[l] {
                it.x = State::from8(std::array::from_fn(|j| x[j][l]));
                it.sample(k, None);
            }
            let tr = it.tr;
            for (j, v) in [tr.s1, tr.c1, tr.s2, tr.c2].into_iter().enumerate() {
                t[j][l] = v;
            }
            (ua[0][l], ua[1][l], ub[0][l], ub[1][l]) = (it.ua.x, it.ua.y, it.ub.x, it.ub.y);
            dr[l] = it.dr;
        }
        // Lane l applies ua on the sample interval's first dr[l] steps and ub after, so the
        // torques change only on steps between the group's smallest and largest dr.
        let (dr_min, dr_max) = (*dr.iter().min().unwrap(), *dr.iter().max().unwrap());
        for i in 0..r {
            if i == 0 || (dr_min..=dr_max).contains(&i) {
                for l in 0..L {
                    let a = i < dr[l];
                    ud[0][l] = if a { ua[0][l] } else { ub[0][l] };
                    ud[1][l] = if a { ua[1][l] } else { ub[1][l] };
                }
            }
            // Stage i's derivative and stage i+1's point in one pass; the points alternate
            // between `xs` and `xs2`, since a pass reads one and writes the other.
            friction(&arms, &x, &mut tf);
            derivs::<BL, true>(
                &arms,
                &x,
                &t,
                &ud,
                &tf,
                &mut k1,
                (half, &x, &t),
                &mut xs,
                &mut ts,
            );
            friction(&arms, &xs, &mut tf);
            derivs::<BL, true>(
                &arms,
                &xs,
                &ts,
                &ud,
                &tf,
                &mut k2,
                (half, &x, &t),
                &mut xs2,
                &mut ts2,
            );
            friction(&arms, &xs2, &mut tf);
            derivs::<BL, true>(
                &arms,
                &xs2,
                &ts2,
                &ud,
                &tf,
                &mut k3,
                (h, &x, &t),
                &mut xs,
                &mut ts,
            );
            friction(&arms, &xs, &mut tf);
            derivs::<BL, false>(
                &arms,
                &xs,
                &ts,
                &ud,
                &tf,
                &mut k4,
                (h, &x, &t),
                &mut xs2,
                &mut ts2,
            );
            // RK4's weighted sum, as `arm::rk4_sum` forms it.
            for j in 0..8 {
                for l in 0..L {
                    xs[j][l] = rk4_comb(x[j][l], k1[j][l], k2[j][l], k3[j][l], k4[j][l], sixth);
                }
            }
            // The step's end, `Instance::advance` across lanes: trigonometry, divergence,
            // metrics. A lane that has diverged keeps its last state, unused.
            shift_trig(&x, &xs, &t, &mut ts);
            let n = k * r + i + 1;
            let qr = table.q[n];
            // Each lane's joint error, its squares and whether it is still within e_fail.
            let (mut err, mut sq, mut ok) = ([[0.0; L]; 2], [[0.0; L]; 2], [false; L]);
            for l in 0..L {
                for j in 0..2 {
                    err[j][l] = xs[j][l] - qr[j];
                    sq[j][l] = err[j][l] * err[j][l];
                    let (ise, c) = ise_term(
                        acc.ise[j][l],
                        acc.ise_c[j][l],
                        acc.e2_prev[j][l],
                        sq[j][l],
                        half_h,
                    );
                    (acc.ise[j][l], acc.ise_c[j][l], acc.e2_prev[j][l]) = (ise, c, sq[j][l]);
                }
                ok[l] = sq[0][l] + sq[1][l] <= e_fail2;
            }
            if n >= sim.n_window {
                let pr = table.p[n];
                for l in 0..L {
                    let tr = Trig {
                        s1: ts[0][l],
                        c1: ts[1][l],
                        s2: ts[2][l],
                        c2: ts[3][l],
                    };
                    let d = arms.lane(l).fk_t(&tr) - pr;
                    for (u, e) in acc.ub_j.iter_mut().zip(&err) {
                        u[l] = u[l].max(e[l].abs());
                    }
                    acc.ub2[l] = acc.ub2[l].max(sq[0][l] + sq[1][l]);
                    acc.ee2[l] = acc.ee2[l].max(d.dot(d));
                }
            }
            // Without an early exit, so the test runs across lanes.
            if (0..L).fold(false, |d, l| d | (live[l] & !ok[l])) {
                dead = true;
                for (l, it) in inst.iter_mut().enumerate() {
                    if live[l] && !ok[l] {
                        live[l] = false;
                        it.diverged_at = Some(n as f64 * sim.h);
                    }
                }
            }
            std::mem::swap(&mut x, &mut xs);
            std::mem::swap(&mut t, &mut ts);
            if dead {
                for l in (0..L).filter(|&l| !live[l]) {
                    for j in 0..8 {
                        x[j][l] = xs[j][l];
                    }
                    for j in 0..4 {
                        t[j][l] = ts[j][l];
                    }
                }
            }
        }
        if !live.iter().any(|a| *a) {
            break;
        }
    }
    acc.store(&mut inst);
    inst.into_iter()
        .take(specs.len())
        .map(|i| i.finish())
        .collect()
}
