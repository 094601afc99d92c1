//! The CPU engine's kernel: `LANES` instances integrated in lockstep, their states laid
//! out structure-of-arrays, one RK4 stage at a time across all of them, so that the
//! branch-free derivative (`Arm::deriv8`) vectorizes across instances. Each instance runs
//! exactly the operations of `model::sim::simulate` in the same order, so results are
//! bit-identical to it whatever the grouping (tested). Between samples the group's state,
//! trigonometry and per-step metrics stay in lane arrays: each stage's derivative and the
//! next stage point are one pass over the lanes, the step's end runs across lanes, and so
//! does the angles' trigonometry at each sample. A group runs one controller kind, whose
//! controller (`Controller<f64, LANES>`: observer, predictor, law, input gain) runs in
//! lockstep too; the measurement, the delay line and the command's metrics stay per
//! instance (`sim::Instance`), which the lanes meet at each sample and at the end.

use crate::model::arm::{Arm, Trig, axpy, rk4_comb};
use crate::model::controller::Controller;
use crate::model::fastmath::TANH_ONE;
use crate::model::metrics::{ise_term, running_max};
use crate::model::real::Real;
use crate::model::sim::Instance;
use crate::model::{ControllerKind, InstanceSpec, Metrics, RefTable, SimConfig};

/// Instances per lockstep group: two AVX-512 registers of f64 (four AVX2 ones). The kernel
/// is latency-bound (the derivative's divisions and `tanh` are long chains), so more
/// independent lanes than one register holds keep the vector units busy: on a 2-core AVX2
/// host, 16 lanes ran 1.20–1.30× as fast as 8 and 32 lanes 1.20× (docs/engines.md). The
/// results do not depend on it: each lane runs its instance's own operations.
pub const LANES: usize = 16;
const L: usize = LANES;

/// Per-lane arm parameters, transposed so each field is one contiguous vector; made from
/// the arm's field list (`model::arm::arm_fields`), and `lane` builds a whole `Arm`.
macro_rules! arm_soa {
    ($($(#[doc = $d:literal])* $f:ident,)*) => {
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

crate::model::arm::arm_fields!(arm_soa);

type S8 = [[f64; L]; 8];
type T4 = [[f64; L]; 4];
/// The rows (q̈1, q̈2, θ̈m1, θ̈m2) of a derivative.
type A4 = [[f64; L]; 4];

/// The velocity rows of the state `(q1, q2, q̇1, q̇2, θm1, θm2, θ̇m1, θ̇m2)`, which are
/// the derivative's rows of the position rows `POS`.
const VEL: [usize; 4] = [2, 3, 6, 7];
const POS: [usize; 4] = [0, 1, 4, 5];

/// One RK4 step's scratch across lanes: the stage points 2–4 and their trigonometry, the
/// friction `tanh` and each stage's accelerations.
#[derive(Default)]
struct Work {
    xs: [S8; 3],
    ts: [T4; 3],
    tf: [[f64; L]; 2],
    acc: [A4; 4],
}

/// One RK4 step of every lane from `(x, t)` to `(xn, tn)` with `ud` held: the stages (each
/// derivative with the next stage point in one pass), the weighted sum as `arm::rk4_sum`
/// forms it, and the new point's trigonometry by angle addition.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn rk4_step<const BL: bool>(
    arms: &ArmSoa,
    x: &S8,
    t: &T4,
    ud: &[[f64; L]; 2],
    (h, half, sixth): (f64, f64, f64),
    w: &mut Work,
    xn: &mut S8,
    tn: &mut T4,
) {
    let Work {
        xs: [x2, x3, x4],
        ts: [t2, t3, t4],
        tf,
        acc: [a1, a2, a3, a4],
    } = w;
    friction(arms, x, tf);
    derivs::<BL, true>(arms, x, t, ud, tf, a1, (half, x, t), x2, t2);
    friction(arms, x2, tf);
    derivs::<BL, true>(arms, x2, t2, ud, tf, a2, (half, x, t), x3, t3);
    friction(arms, x3, tf);
    derivs::<BL, true>(arms, x3, t3, ud, tf, a3, (h, x, t), x4, t4);
    friction(arms, x4, tf);
    // The last stage has no next point: `xn` and `tn` are not written here.
    derivs::<BL, false>(arms, x4, t4, ud, tf, a4, (h, x, t), xn, tn);
    // A position row's k is its stage point's velocity (the derivative returns it as it
    // is), a velocity row's the stage's acceleration.
    for (p, v) in POS.into_iter().zip(VEL) {
        for l in 0..L {
            xn[p][l] = rk4_comb(x[p][l], x[v][l], x2[v][l], x3[v][l], x4[v][l], sixth);
        }
    }
    for (i, v) in VEL.into_iter().enumerate() {
        for l in 0..L {
            xn[v][l] = rk4_comb(x[v][l], a1[i][l], a2[i][l], a3[i][l], a4[i][l], sixth);
        }
    }
    shift_trig(x, xn, t, tn);
}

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

/// `k = f(xs, ts)` for every lane (the friction's `tanh` taken from `tf`), of which it
/// stores the accelerations (`k`'s other rows are `xs`'s own velocities), and, with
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
    acc: &mut A4,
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
        for (r, v) in acc.iter_mut().zip(VEL) {
            r[l] = o[v];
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

/// The angles' trigonometry at a sample, `Trig::of` (`fastmath::sin_cos`) across lanes.
#[inline(always)]
fn sample_trig(x: &S8, t: &mut T4) {
    for j in 0..2 {
        (t[2 * j], t[2 * j + 1]) = f64::sin_cos_lanes(&x[j]);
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

/// Lane `l` of [`shift_trig`], `Trig::shifted`; false where its shift is too large for
/// that (then [`fix_trig`] must mend the lane).
#[inline(always)]
fn shift_lane(from: &S8, to: &S8, t: &T4, ts: &mut T4, l: usize) -> bool {
    let d = glam::DVec2::new(to[0][l] - from[0][l], to[1][l] - from[1][l]);
    set_trig(ts, l, trig_at(t, l).shifted(d));
    Trig::<f64>::shift_ok(d)
}

fn fix_trig(from: &S8, to: &S8, ts: &mut T4) {
    for l in 0..L {
        let d = glam::DVec2::new(to[0][l] - from[0][l], to[1][l] - from[1][l]);
        if !Trig::<f64>::shift_ok(d) {
            set_trig(ts, l, Trig::of(glam::DVec2::new(to[0][l], to[1][l])));
        }
    }
}

/// Lane `l` of a group's trigonometry.
#[inline(always)]
fn trig_at(t: &T4, l: usize) -> Trig<f64> {
    Trig {
        s1: t[0][l],
        c1: t[1][l],
        s2: t[2][l],
        c2: t[3][l],
    }
}

#[inline(always)]
fn set_trig(t: &mut T4, l: usize, tr: Trig<f64>) {
    (t[0][l], t[1][l], t[2][l], t[3][l]) = (tr.s1, tr.c1, tr.s2, tr.c2);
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

/// `specs` (indices into it) in lockstep groups: each of at most [`LANES`] runs with one
/// controller kind (its controller runs in lockstep too), in order within a kind.
pub fn groups(specs: &[InstanceSpec]) -> Vec<Vec<usize>> {
    ControllerKind::ALL
        .iter()
        .flat_map(|&kind| {
            let of_kind: Vec<usize> = (0..specs.len())
                .filter(|&i| specs[i].controller.kind == kind)
                .collect();
            of_kind.chunks(L).map(<[usize]>::to_vec).collect::<Vec<_>>()
        })
        .collect()
}

/// Integrates `specs`, which share a transmission, in [`groups`] with the widest vector
/// instructions this processor has ([`run_group`]); results in `specs`' order.
pub fn run(
    backlash: bool,
    specs: &[InstanceSpec],
    sim: &SimConfig,
    table: &RefTable<f64>,
) -> Vec<Metrics> {
    run_with(specs, |g| run_group(backlash, g, sim, table))
}

/// [`run`] on the portable path (SSE2 on x86-64), which the tests check the wide paths by.
pub fn run_baseline(
    backlash: bool,
    specs: &[InstanceSpec],
    sim: &SimConfig,
    table: &RefTable<f64>,
) -> Vec<Metrics> {
    run_with(specs, |g| run_either(backlash, g, sim, table))
}

fn run_with(
    specs: &[InstanceSpec],
    group: impl Fn(&[&InstanceSpec]) -> Vec<Metrics>,
) -> Vec<Metrics> {
    let groups = groups(specs);
    let per_group = groups
        .iter()
        .map(|g| group(&g.iter().map(|&i| &specs[i]).collect::<Vec<_>>()))
        .collect();
    in_order(specs.len(), &groups, per_group)
}

/// The results of [`groups`] of `n` runs (`per_group`, in the groups' order) back in the
/// runs' order.
pub fn in_order(n: usize, groups: &[Vec<usize>], per_group: Vec<Vec<Metrics>>) -> Vec<Metrics> {
    let mut out: Vec<Option<Metrics>> = (0..n).map(|_| None).collect();
    for (g, m) in groups.iter().zip(per_group) {
        for (&i, m) in g.iter().zip(m) {
            out[i] = Some(m);
        }
    }
    out.into_iter()
        .map(|m| m.expect("every run is in one group"))
        .collect()
}

/// Integrates up to [`LANES`] instances that share a transmission and a controller kind
/// (one of [`groups`]), with the widest vector instructions this processor has (AVX-512,
/// AVX2 with FMA, else the SSE2 baseline). The arithmetic is IEEE add/sub/mul/div/min/max
/// and explicit fused multiply-adds (`mul_add`), in the same order on every path: a fused
/// multiply-add is correctly rounded whether the processor does it or the library (the
/// baseline path), and Rust never contracts a multiply and an add on its own, so every
/// path gives the same bits.
pub fn run_group(
    backlash: bool,
    specs: &[&InstanceSpec],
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
        _ => run_either(backlash, specs, sim, table),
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

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn run_avx2(
    backlash: bool,
    specs: &[&InstanceSpec],
    sim: &SimConfig,
    table: &RefTable<f64>,
) -> Vec<Metrics> {
    run_either(backlash, specs, sim, table)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,fma")]
fn run_avx512(
    backlash: bool,
    specs: &[&InstanceSpec],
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
    specs: &[&InstanceSpec],
    sim: &SimConfig,
    table: &RefTable<f64>,
) -> Vec<Metrics> {
    if backlash {
        run_lanes::<true>(specs, sim, table)
    } else {
        run_lanes::<false>(specs, sim, table)
    }
}

/// One group of up to `L` runs in lockstep, start to end.
///
/// Longer than the project's 120-line rule, on purpose: it is the CPU engine's hot loop, and
/// the lane arrays it holds (state, trigonometry, torques, metrics) stay local to it across
/// every step, which is what lets LLVM keep them in vector registers. The pieces that are
/// whole operations are their own inlined functions (`rk4_step`, `sample_trig`,
/// `ise_term`, `AccLanes`); what remains is the sample and step loop itself, whose speed
/// `mc-study bench` measures.
#[inline(always)]
fn run_lanes<const BL: bool>(
    specs: &[&InstanceSpec],
    sim: &SimConfig,
    table: &RefTable<f64>,
) -> Vec<Metrics> {
    assert!(!specs.is_empty() && specs.len() <= L);
    // A short group is padded with copies of its first instance, whose results are dropped.
    let mut inst: Vec<Instance<f64>> = (0..L)
        .map(|l| Instance::new(specs[if l < specs.len() { l } else { 0 }], sim, table))
        .collect();
    let mut live = [false; L];
    for (l, a) in live.iter_mut().enumerate() {
        *a = l < specs.len();
    }
    let arms = ArmSoa::new(&std::array::from_fn(|l| inst[l].arm));
    let mut ctrl = Controller::<f64, L>::lanes(std::array::from_fn(|l| inst[l].controller_start()));
    let (h, half, r) = (sim.h, 0.5 * sim.h, sim.r);
    let sixth = h / 6.0;
    let (e_fail2, half_h) = (inst[0].e_fail2, inst[0].half_h);
    // The group's state, its angles' trigonometry and its per-step metrics stay in lane
    // arrays across the steps of a sample; they meet the per-instance structs only at
    // samples (the controller, the delay line) and at the end.
    // The state and its trigonometry alternate between two buffers (`flip`: the current
    // step's are in b), so that a step reads one and writes the other without a copy.
    let (mut xa, mut ta, mut xb, mut tb): (S8, T4, S8, T4) = Default::default();
    let mut flip = false;
    let mut w = Work::default();
    for (l, it) in inst.iter().enumerate() {
        let xl = it.x.to8();
        for j in 0..8 {
            xa[j][l] = xl[j];
        }
    }
    let mut acc = AccLanes::load(&inst);
    let (mut ua, mut ub, mut ud) = ([[0.0; L]; 2], [[0.0; L]; 2], [[0.0; L]; 2]);
    let mut dr = [0usize; L];
    // Whether any lane has stopped (diverged, or pads a short group).
    let mut dead = specs.len() < L;
    for k in 0..sim.n_steps / r {
        let (x, t) = if flip { (&xb, &mut tb) } else { (&xa, &mut ta) };
        // Sample k, `Instance::sample` with the controller in lockstep across the lanes (a
        // stopped lane's controller runs on, unused).
        let mut y = [glam::DVec2::ZERO; L];
        let mut y_prev = [[0.0; L]; 2];
        for (l, it) in inst.iter().enumerate() {
            if live[l] {
                y[l] = it.measurement(k, glam::DVec2::new(x[0][l], x[1][l]));
            }
            (y_prev[0][l], y_prev[1][l]) = (it.y_prev().x, it.y_prev().y);
        }
        let (_, u) = ctrl.step_lanes(k, &y_prev, table);
        for (l, it) in inst.iter_mut().enumerate() {
            if live[l] {
                it.commanded(k, y[l], glam::DVec2::new(u[0][l], u[1][l]));
            }
            (ua[0][l], ua[1][l], ub[0][l], ub[1][l]) = (it.ua.x, it.ua.y, it.ub.x, it.ub.y);
            dr[l] = it.dr;
        }
        sample_trig(x, t);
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
            let (x, t, xs, ts) = if flip {
                (&xb, &tb, &mut xa, &mut ta)
            } else {
                (&xa, &ta, &mut xb, &mut tb)
            };
            rk4_step::<BL>(&arms, x, t, &ud, (h, half, sixth), &mut w, xs, ts);
            // The step's end, `Instance::advance` across lanes: divergence, metrics. A lane
            // that has diverged keeps its last state, unused.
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
                    let d = arms.lane(l).fk_t(&trig_at(ts, l)) - pr;
                    for (u, e) in acc.ub_j.iter_mut().zip(&err) {
                        u[l] = running_max(u[l], e[l].abs());
                    }
                    acc.ub2[l] = running_max(acc.ub2[l], sq[0][l] + sq[1][l]);
                    acc.ee2[l] = running_max(acc.ee2[l], d.dot(d));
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
            if dead {
                for l in (0..L).filter(|&l| !live[l]) {
                    for j in 0..8 {
                        xs[j][l] = x[j][l];
                    }
                    for j in 0..4 {
                        ts[j][l] = t[j][l];
                    }
                }
            }
            flip = !flip;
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
