//! The CPU engine's kernel: `LANES` instances integrated in lockstep, their states laid
//! out structure-of-arrays, one RK4 stage at a time across all of them, so that the
//! branch-free derivative (`Arm::deriv8`) vectorizes across instances. Each instance runs
//! exactly the operations of `model::sim::simulate` in the same order, so results are
//! bit-identical to it whatever the grouping (tested); the per-sample work (measurement,
//! controller, delay line) and the per-step metrics stay per instance (`sim::Instance`).

use crate::model::arm::{Arm, Trig};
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

/// `k = f(x, t)` for every lane.
#[inline(always)]
fn derivs<const BL: bool>(arms: &ArmSoa, x: &S8, t: &T4, ud: &[[f64; L]; 2], k: &mut S8) {
    for l in 0..L {
        let xl = [
            x[0][l], x[1][l], x[2][l], x[3][l], x[4][l], x[5][l], x[6][l], x[7][l],
        ];
        let tl = [t[0][l], t[1][l], t[2][l], t[3][l]];
        let o = arms.lane(l).deriv8::<BL>(&xl, &tl, [ud[0][l], ud[1][l]]);
        for j in 0..8 {
            k[j][l] = o[j];
        }
    }
}

/// Stage point `xs = x + a·k` and its trigonometry by angle addition from `t`; returns
/// whether every shift was small enough (else the caller recomputes those lanes).
#[inline(always)]
fn stage(x: &S8, t: &T4, k: &S8, a: f64, xs: &mut S8, ts: &mut T4) -> bool {
    let mut ok = true;
    for l in 0..L {
        for j in 0..8 {
            xs[j][l] = x[j][l] + k[j][l] * a;
        }
        let d1 = xs[0][l] - x[0][l];
        let d2 = xs[1][l] - x[1][l];
        let (s1, c1) = crate::model::fastmath::sin_cos_shift(t[0][l], t[1][l], d1);
        let (s2, c2) = crate::model::fastmath::sin_cos_shift(t[2][l], t[3][l], d2);
        ts[0][l] = s1;
        ts[1][l] = c1;
        ts[2][l] = s2;
        ts[3][l] = c2;
        ok &= Trig::<f64>::shift_ok(glam::DVec2::new(d1, d2));
    }
    ok
}

fn fix_trig(x: &S8, xs: &S8, ts: &mut T4) {
    for l in 0..L {
        let d = glam::DVec2::new(xs[0][l] - x[0][l], xs[1][l] - x[1][l]);
        if !Trig::<f64>::shift_ok(d) {
            let t = Trig::<f64>::of(glam::DVec2::new(xs[0][l], xs[1][l]));
            ts[0][l] = t.s1;
            ts[1][l] = t.c1;
            ts[2][l] = t.s2;
            ts[3][l] = t.c2;
        }
    }
}

/// Integrates up to [`LANES`] instances that share a transmission, with the widest
/// vector instructions this processor has (AVX-512, AVX2, else the SSE2 baseline). The
/// arithmetic is IEEE add/sub/mul/div/min/max in the same order on every path (Rust never
/// contracts to FMA), so every path gives the same bits.
pub fn run(
    backlash: bool,
    specs: &[InstanceSpec],
    sim: &SimConfig,
    table: &RefTable<f64>,
) -> Vec<Metrics> {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512dq")
            && std::arch::is_x86_feature_detected!("avx512vl")
        {
            // SAFETY: the processor has AVX-512F/DQ/VL (checked above).
            return unsafe { run_avx512(backlash, specs, sim, table) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the processor has AVX2 (checked above).
            return unsafe { run_avx2(backlash, specs, sim, table) };
        }
    }
    run_baseline(backlash, specs, sim, table)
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
#[target_feature(enable = "avx2")]
fn run_avx2(
    backlash: bool,
    specs: &[InstanceSpec],
    sim: &SimConfig,
    table: &RefTable<f64>,
) -> Vec<Metrics> {
    run_either(backlash, specs, sim, table)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl")]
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
    let (mut x, mut t, mut xs, mut ts): (S8, T4, S8, T4) = Default::default();
    let (mut k1, mut k2, mut k3, mut k4): (S8, S8, S8, S8) = Default::default();
    let mut ud = [[0.0; L]; 2];
    for k in 0..sim.n_steps / r {
        for (l, it) in inst.iter_mut().enumerate() {
            if live[l] {
                it.sample(k, None);
            }
        }
        for (l, it) in inst.iter().enumerate() {
            let (xl, tr) = (it.x.to8(), it.tr);
            for j in 0..8 {
                x[j][l] = xl[j];
            }
            for (j, v) in [tr.s1, tr.c1, tr.s2, tr.c2].into_iter().enumerate() {
                t[j][l] = v;
            }
        }
        for i in 0..r {
            for (l, it) in inst.iter().enumerate() {
                let u = it.ud(i);
                ud[0][l] = u.x;
                ud[1][l] = u.y;
            }
            derivs::<BL>(&arms, &x, &t, &ud, &mut k1);
            if !stage(&x, &t, &k1, half, &mut xs, &mut ts) {
                fix_trig(&x, &xs, &mut ts);
            }
            derivs::<BL>(&arms, &xs, &ts, &ud, &mut k2);
            if !stage(&x, &t, &k2, half, &mut xs, &mut ts) {
                fix_trig(&x, &xs, &mut ts);
            }
            derivs::<BL>(&arms, &xs, &ts, &ud, &mut k3);
            if !stage(&x, &t, &k3, h, &mut xs, &mut ts) {
                fix_trig(&x, &xs, &mut ts);
            }
            derivs::<BL>(&arms, &xs, &ts, &ud, &mut k4);
            // RK4's weighted sum, as `arm::rk4_sum` forms it.
            for j in 0..8 {
                for l in 0..L {
                    xs[j][l] =
                        x[j][l] + (k1[j][l] + (k2[j][l] + k3[j][l]) * 2.0 + k4[j][l]) * sixth;
                }
            }
            let n = k * r + i + 1;
            for (l, it) in inst.iter_mut().enumerate() {
                if live[l] {
                    let q_old = it.x.q;
                    let xn = State::from8(std::array::from_fn(|j| xs[j][l]));
                    live[l] = it.advance(n, xn, q_old);
                    let tr = it.tr;
                    for (j, v) in [tr.s1, tr.c1, tr.s2, tr.c2].into_iter().enumerate() {
                        t[j][l] = v;
                    }
                }
                // A finished lane keeps integrating its last state, unused.
                let xl = it.x.to8();
                for j in 0..8 {
                    x[j][l] = xl[j];
                }
            }
        }
        if !live.iter().any(|a| *a) {
            break;
        }
    }
    inst.into_iter()
        .take(specs.len())
        .map(|i| i.finish())
        .collect()
}
