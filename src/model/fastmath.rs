//! The two transcendental functions the step loop spends its time in, evaluated with
//! basic arithmetic and fused multiply-adds only, branch-free (so loops over lanes of
//! instances vectorize) and identical on every machine (a fused multiply-add is correctly
//! rounded wherever it runs, in hardware or by the library; no other library call): `tanh` of the Coulomb
//! friction, and `sin`/`cos` at the RK4 stage points by angle addition from the step's
//! start, since a stage moves an angle by at most `h·|q̇|` (a truncated series in that
//! small shift is exact to rounding).

/// `e^y` for `y ∈ [−80, 0]`, branch-free (so it vectorizes across lanes), within 2 ulp.
#[inline(always)]
fn exp_neg(y: f64) -> f64 {
    // 1/k! for k = 0..=13: the Taylor series is below 4e-18 relative on |r| ≤ ln2/2.
    const C: [f64; 14] = [
        1.0,
        1.0,
        1.0 / 2.0,
        1.0 / 6.0,
        1.0 / 24.0,
        1.0 / 120.0,
        1.0 / 720.0,
        1.0 / 5040.0,
        1.0 / 40320.0,
        1.0 / 362880.0,
        1.0 / 3628800.0,
        1.0 / 39916800.0,
        1.0 / 479001600.0,
        1.0 / 6227020800.0,
    ];
    // e^y = 2^k e^r, r = y − k ln 2 (Cody–Waite split of ln 2), |r| ≤ ln2/2.
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000); // fdlibm's ln2_hi
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76); // ln 2 − ln2_hi
    // Round to nearest by the 1.5·2^52 trick (no library call, no branch).
    const SHIFTER: f64 = 6_755_399_441_055_744.0;
    let v = y * std::f64::consts::LOG2_E + SHIFTER;
    let k = v - SHIFTER;
    // The same integer k, read from v's bits rather than converted from k: v = 2^52 +
    // 2^51 + k holds k in its low mantissa bits, so bits(v) − bits(SHIFTER) is k. Integer
    // vector instructions do this on every x86-64 vector unit, where `k as i64` has no
    // packed form before AVX-512DQ and was done lane by lane.
    let k_int = v.to_bits().wrapping_sub(SHIFTER.to_bits()) as i64;
    let r = (-k).mul_add(LN2_LO, (-k).mul_add(LN2_HI, y));
    // Estrin's scheme (short dependency chains) in fused multiply-adds. A fused
    // multiply-add is correctly rounded, in hardware or by the library, so the result does
    // not depend on the machine.
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    let p01 = C[1].mul_add(r, C[0]);
    let p23 = C[3].mul_add(r, C[2]);
    let p45 = C[5].mul_add(r, C[4]);
    let p67 = C[7].mul_add(r, C[6]);
    let p89 = C[9].mul_add(r, C[8]);
    let p1011 = C[11].mul_add(r, C[10]);
    let p1213 = C[13].mul_add(r, C[12]);
    let p03 = p23.mul_add(r2, p01);
    let p47 = p67.mul_add(r2, p45);
    let p811 = p1011.mul_add(r2, p89);
    let p07 = p47.mul_add(r4, p03);
    let p813 = p1213.mul_add(r4, p811);
    let p = p813.mul_add(r8, p07);
    // k ∈ [−116, 0]: a normal power of two.
    p * f64::from_bits(((k_int + 1023) as u64) << 52)
}

/// `tanh(x)` in float64 from `e = e^{−2|x|}`: `(1 − e)/(1 + e)`, branch-free. Within a few
/// ulp of libm for |x| ≥ 0.2; below, the absolute error stays under 1e-16 (the relative
/// error grows like 1e-16/|x|), which for the friction `Fc tanh(q̇/vs)` is an error below
/// 1e-17 N m. Beyond |x| ≈ 18.7 it rounds to ±1 exactly, as libm's does; NaN gives NaN.
#[inline(always)]
pub fn tanh(x: f64) -> f64 {
    // A select, not `min`: `f64::min` ignores a NaN and would return tanh = ±1 for it;
    // this keeps NaN (the comparison is false) so a non-finite state propagates.
    let a = x.abs();
    let a = if a > 40.0 { 40.0 } else { a };
    let e = exp_neg(-2.0 * a);
    ((1.0 - e) / (1.0 + e)).copysign(x)
}

/// From this |x| on, [`tanh`] is exactly ±1: `e = e^{−2|x|} ≤ e^{−38} ≈ 3.1e-17`, below
/// 2^-54 ≈ 5.6e-17 even with `exp_neg`'s 2 ulp, so `1 − e` and `1 + e` both round to 1.
/// The CPU engine skips the evaluation for a group of lanes that are all this far out.
pub const TANH_ONE: f64 = 19.0;

/// Largest shift for which [`sin_cos_shift`] is exact to rounding.
pub const SHIFT_MAX: f64 = 1e-2;

/// `(sin(a + d), cos(a + d))` from `(sin a, cos a)` for a shift `|d| ≤ SHIFT_MAX` (the
/// caller checks), branch-free.
#[inline(always)]
pub fn sin_cos_shift(s: f64, c: f64, d: f64) -> (f64, f64) {
    // sin d = d − d³/6 + d⁵/120 − d⁷/5040, cos d = 1 − d²/2 + d⁴/24 − d⁶/720 + d⁸/40320:
    // the next terms are below 1e-20 for |d| ≤ 1e-2. Horner in d², fused multiply-adds.
    let d2 = d * d;
    let ps = (-1.0 / 5040.0f64)
        .mul_add(d2, 1.0 / 120.0)
        .mul_add(d2, -1.0 / 6.0);
    let sd = (d * d2).mul_add(ps, d);
    // cos d − 1, kept separate so adding it to c loses nothing.
    let pc = (1.0 / 40320.0f64)
        .mul_add(d2, -1.0 / 720.0)
        .mul_add(d2, 1.0 / 24.0)
        .mul_add(d2, -0.5);
    let cdm1 = d2 * pc;
    (s + s.mul_add(cdm1, c * sd), c + c.mul_add(cdm1, -(s * sd)))
}
