//! The transcendental functions the step loop spends its time in, evaluated with
//! basic arithmetic and fused multiply-adds only, branch-free (so loops over lanes of
//! instances vectorize) and identical on every machine (a fused multiply-add is correctly
//! rounded wherever it runs, in hardware or by the library; no other library call, except
//! `sin_cos` beyond 1e6 rad): `tanh` of the Coulomb
//! friction, `sin`/`cos` at the RK4 stage points by angle addition from the step's
//! start, since a stage moves an angle by at most `h·|q̇|` (a truncated series in that
//! small shift is exact to rounding), and `sin`/`cos` of the joint angles at each sample.

/// `tanh(x)` in float64 within 3 ulp of the correctly rounded value, branch-free, one
/// division. With `e^{−2|x|} = 2^k e^r` (`r` reduced by a Cody–Waite split of ln 2, |r| ≤
/// ln2/2), fdlibm's `exp` writes `e^r = (R + r)/(R − r)`, where `R(r²) = r (e^r + 1)/(e^r −
/// 1)` is its published degree-5 minimax polynomial in `r²` (error below 2^-59). Then
/// `tanh|x| = (1 − e^{−2|x|})/(1 + e^{−2|x|}) = (R (1 − s) − r (1 + s)) / (R (1 + s) − r (1
/// − s))` with `s = 2^k`: no second division, and no cancellation for small |x| (there
/// `k = 0` and the numerator is `−2r = 4|x|` exactly). Beyond |x| ≈ 18.7 it rounds to ±1
/// exactly, as libm's does; NaN gives NaN.
#[inline(always)]
pub fn tanh(x: f64) -> f64 {
    // fdlibm's e_exp.c: ln2_hi, ln2_lo and P1–P5, as bit patterns.
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    const P: [f64; 5] = [
        f64::from_bits(0x3fc5_5555_5555_553e),
        f64::from_bits(0xbf66_c16c_16be_bd93),
        f64::from_bits(0x3f11_566a_af25_de2c),
        f64::from_bits(0xbebb_bd41_c5d2_6bf1),
        f64::from_bits(0x3e66_3769_72be_a4d0),
    ];
    // Round to nearest by the 1.5·2^52 trick (no library call, no branch).
    const SHIFTER: f64 = 6_755_399_441_055_744.0;
    // A select, not `min`: `f64::min` ignores a NaN and would return tanh = ±1 for it;
    // this keeps NaN (the comparison is false) so a non-finite state propagates.
    let a = x.abs();
    let a = if a > 40.0 { 40.0 } else { a };
    let y = -2.0 * a;
    let v = y * std::f64::consts::LOG2_E + SHIFTER;
    let k = v - SHIFTER;
    // The same integer k, read from v's bits rather than converted from k: v = 2^52 +
    // 2^51 + k holds k in its low mantissa bits, so bits(v) − bits(SHIFTER) is k. Integer
    // vector instructions do this on every x86-64 vector unit, where `k as i64` has no
    // packed form before AVX-512DQ and was done lane by lane.
    let k_int = v.to_bits().wrapping_sub(SHIFTER.to_bits()) as i64;
    let r = (-k).mul_add(LN2_LO, (-k).mul_add(LN2_HI, y));
    let z = r * r;
    // R = 2 + P1 z + … + P5 z⁵, Horner in fused multiply-adds (correctly rounded wherever
    // they run, so the result does not depend on the machine).
    let big_r = horner(z, &[2.0, P[0], P[1], P[2], P[3], P[4]]);
    // k ∈ [−116, 0]: s = 2^k is a normal power of two, and 1 ± s are exact down to 2^-52
    // (below, they round to 1, and the result to ±1).
    let s = f64::from_bits(((k_int + 1023) as u64) << 52);
    let (sp, sm) = (1.0 + s, 1.0 - s);
    let num = big_r.mul_add(sm, -(r * sp));
    let den = big_r.mul_add(sp, -(r * sm));
    (num / den).copysign(x)
}

/// `c[0] + z (c[1] + z (… + z c[n−1]))`, Horner's scheme in fused multiply-adds from the
/// highest coefficient (each correctly rounded wherever it runs). Inlined with a constant
/// `c`, the loop unrolls into the chain written out.
#[inline(always)]
fn horner(z: f64, c: &[f64]) -> f64 {
    let (last, rest) = c.split_last().expect("at least one coefficient");
    rest.iter().rev().fold(*last, |p, &ci| p.mul_add(z, ci))
}

/// From this |x| on, [`tanh`] is exactly ±1: `k ≤ −55`, so `1 ± 2^k` round to 1 and the
/// numerator and denominator are the same `R − r`.
/// The CPU engine skips the evaluation for a group of lanes that are all this far out.
pub const TANH_ONE: f64 = 19.0;

/// Largest shift for which [`sin_cos_shift`] is exact to rounding. A stage moves an angle
/// by at most `h·|q̇|`, 1e-4 × 10 rad/s at the defaults; a larger shift goes to
/// [`sin_cos`] instead (the caller checks).
pub const SHIFT_MAX: f64 = 1e-3;

/// `(sin(a + d), cos(a + d))` from `(sin a, cos a)` for a shift `|d| ≤ SHIFT_MAX` (the
/// caller checks), branch-free.
#[inline(always)]
pub fn sin_cos_shift(s: f64, c: f64, d: f64) -> (f64, f64) {
    // sin d = d − d³/6 + d⁵/120, cos d = 1 − d²/2 + d⁴/24: for |d| ≤ 1e-3 the next terms,
    // d⁷/5040 and d⁶/720, are below 2e-25 and 1.4e-21 (1e-5 of an ulp of 1). Horner in d²,
    // fused multiply-adds.
    let d2 = d * d;
    let ps = (1.0 / 120.0f64).mul_add(d2, -1.0 / 6.0);
    let sd = (d * d2).mul_add(ps, d);
    // cos d − 1, kept separate so adding it to c loses nothing.
    let cdm1 = d2 * (1.0 / 24.0f64).mul_add(d2, -0.5);
    (s + s.mul_add(cdm1, c * sd), c + c.mul_add(cdm1, -(s * sd)))
}

/// Up to this |x|, [`sin_cos`] reduces by its own arithmetic (k·π/2 with |k| < 2^20, so
/// each product with a 33-bit part of π/2 is exact); beyond, and for NaN and ±∞, it calls
/// the library. Joint angles are far inside: a run diverges at |e| ≥ e_fail ≤ 100 rad.
pub const SIN_COS_MAX: f64 = 1.0e6;

/// `(sin x, cos x)` within 1 ulp: Cody–Waite reduction by π/2 into a double-double
/// `r + r_lo`, |r| ≤ π/4, fdlibm's minimax kernels on it (Sun Microsystems' published
/// coefficients, accurate to 2^-58 on [−π/4, π/4]), and the quadrant's swap and signs.
/// Branch-free below [`SIN_COS_MAX`]. It replaces the library's `sin_cos` in the model (the
/// angles' trigonometry at each sample, the input gain's cos q̂2), because that is a
/// call the step loop cannot vectorize, and its last bit may differ between C libraries:
/// this gives the same bits on every machine.
#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    // A comparison with NaN is false: NaN and ±∞ go to the library, which returns NaN.
    if !(x.abs() <= SIN_COS_MAX) {
        return x.sin_cos();
    }
    sin_cos_in_range(x)
}

/// [`sin_cos`] for |x| ≤ [`SIN_COS_MAX`] (unchecked; beyond it the result is wrong), so
/// that a loop over lanes of instances vectorizes it and mends the rare lane outside.
#[inline(always)]
pub fn sin_cos_in_range(x: f64) -> (f64, f64) {
    // π/2 in three 33-bit parts and tails (fdlibm's pio2_1, pio2_1t, pio2_2, pio2_2t).
    const P1: f64 = f64::from_bits(0x3ff9_21fb_5440_0000);
    const P2: f64 = f64::from_bits(0x3dd0_b461_1a60_0000);
    const P2T: f64 = f64::from_bits(0x3ba3_198a_2e03_7073);
    const SHIFTER: f64 = 6_755_399_441_055_744.0;
    let v = x.mul_add(std::f64::consts::FRAC_2_PI, SHIFTER);
    let k = v - SHIFTER;
    // k's low bits (two's complement for k < 0, so `& 3` is k mod 4 either way); every
    // operation on it wraps.
    let quadrant = v.to_bits().wrapping_sub(SHIFTER.to_bits());
    // x − k·π/2: k·P1 and k·P2 are exact (33 + 20 bits); t is exact (Sterbenz); the tail
    // w carries the rounding of t − k·P2 and k·P2t, good to about 118 bits in all.
    let t = (-k).mul_add(P1, x);
    let w = k * P2;
    let r0 = t - w;
    let w = k.mul_add(P2T, -((t - r0) - w));
    let r = r0 - w;
    let r_lo = (r0 - r) - w;
    let (s, c) = kernels(r, r_lo);
    // sin x, cos x by quadrant: (s, c), (c, −s), (−s, −c), (−c, s).
    let odd = quadrant & 1 == 1;
    let (sx, cx) = if odd { (c, s) } else { (s, c) };
    let sx = if quadrant & 2 == 2 { -sx } else { sx };
    let cx = if quadrant.wrapping_add(1) & 2 == 2 {
        -cx
    } else {
        cx
    };
    (sx, cx)
}

/// fdlibm's `__kernel_sin` and `__kernel_cos` of `r + r_lo`, |r| ≤ π/4, in fused
/// multiply-adds (Horner in r²).
#[inline(always)]
fn kernels(r: f64, r_lo: f64) -> (f64, f64) {
    // fdlibm's S1..S6 and C1..C6, as the bit patterns its sources give beside the decimals.
    const S: [f64; 6] = [
        f64::from_bits(0xbfc5_5555_5555_5549), // −1.66666666666666324348e-01
        f64::from_bits(0x3f81_1111_1110_f8a6), // 8.33333333332248946124e-03
        f64::from_bits(0xbf2a_01a0_19c1_61d5), // −1.98412698298579493134e-04
        f64::from_bits(0x3ec7_1de3_57b1_fe7d), // 2.75573137070700676789e-06
        f64::from_bits(0xbe5a_e5e6_8a2b_9ceb), // −2.50507602534068634195e-08
        f64::from_bits(0x3de5_d93a_5acf_d57c), // 1.58969099521155010221e-10
    ];
    const C: [f64; 6] = [
        f64::from_bits(0x3fa5_5555_5555_554c), // 4.16666666666666019037e-02
        f64::from_bits(0xbf56_c16c_16c1_5177), // −1.38888888888741095749e-03
        f64::from_bits(0x3efa_01a0_19cb_1590), // 2.48015872894767294178e-05
        f64::from_bits(0xbe92_7e4f_809c_52ad), // −2.75573143513906633035e-07
        f64::from_bits(0x3e21_ee9e_bdb4_b1c4), // 2.08757232129817482790e-09
        f64::from_bits(0xbda8_fae9_be88_38d4), // −1.13596475577881948265e-11
    ];
    let z = r * r;
    let ps = horner(z, &S[1..]);
    let v = z * r;
    // sin(r + r_lo) ≈ r + (S1 r³ + r⁵ P(r²)) + r_lo (1 − r²/2).
    let s = r - ((z * (0.5 * r_lo - v * ps) - r_lo) - v * S[0]);
    let pc = horner(z, &C);
    // cos(r + r_lo) ≈ 1 − r²/2 + r⁴ Q(r²) − r r_lo, with 1 − r²/2 split so as to lose nothing.
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    let c = w + (((1.0 - w) - hz) + (z * (z * pc) - r * r_lo));
    (s, c)
}
