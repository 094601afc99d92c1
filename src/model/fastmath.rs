//! The two transcendental functions the step loop spends its time in, evaluated with
//! basic arithmetic only, branch-free (so loops over lanes of instances vectorize) and
//! identical on every x86-64 machine (no FMA, no library): `tanh` of the Coulomb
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
    let r = (y - k * LN2_HI) - k * LN2_LO;
    // Plain multiply-adds: `mul_add` is a library call without the FMA target feature,
    // and would make results depend on the machine.
    // Estrin's scheme: a short dependency chain (the step loop is latency-bound).
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    let p01 = C[0] + C[1] * r;
    let p23 = C[2] + C[3] * r;
    let p45 = C[4] + C[5] * r;
    let p67 = C[6] + C[7] * r;
    let p89 = C[8] + C[9] * r;
    let p1011 = C[10] + C[11] * r;
    let p1213 = C[12] + C[13] * r;
    let p03 = p01 + p23 * r2;
    let p47 = p45 + p67 * r2;
    let p811 = p89 + p1011 * r2;
    let p07 = p03 + p47 * r4;
    let p813 = p811 + p1213 * r4;
    let p = p07 + p813 * r8;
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
    // the next terms are below 1e-20 for |d| ≤ 1e-2.
    // (Plain multiply-adds: `mul_add` is a library call without the FMA target feature.)
    let d2 = d * d;
    let sd = d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0) * (1.0 - d2 * (1.0 / 42.0))));
    // cos d − 1, kept separate so adding it to c loses nothing.
    let cdm1 = -d2
        * 0.5
        * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0) * (1.0 - d2 * (1.0 / 56.0))));
    (s + (s * cdm1 + c * sd), c + (c * cdm1 - s * sd))
}
