//! Owen-scrambled Sobol' points: the quasi-random alternative to independent draws
//! (`study.sampling = "sobol"`). Point `n` of dimension `d` is a pure function of
//! (`n`, `d`, seed), so shards, backends and resumed runs see the same instances, and the
//! first `2^m` points of a longer sequence are the shorter one's.
//!
//! The direction numbers are Joe and Kuo's (`new-joe-kuo-6.21201`, S. Joe and F. Y. Kuo,
//! *Constructing Sobol sequences with better two-dimensional projections*, SIAM J. Sci.
//! Comput. 30 (2008) 2635–2654), first [`MAX_DIMS`] dimensions; the scramble is Burley's
//! hash-based nested uniform (Owen) scramble (*Practical hash-based Owen scrambling*,
//! JCGT 9(4), 2020), keyed per dimension, which keeps every elementary interval's count.

/// Dimensions available (one per `[random]` key).
pub const MAX_DIMS: usize = 21;

/// Primitive polynomials of dimensions 1..=21, coded with their leading and trailing
/// bits (`7 = x² + x + 1`); dimension 1 is van der Corput's.
const POLY: [u32; MAX_DIMS] = [
    1, 3, 7, 11, 13, 19, 25, 37, 41, 47, 55, 59, 61, 67, 91, 97, 103, 109, 115, 131, 137,
];
/// Their initial direction integers `m_1 … m_s`.
const M_INIT: [&[u32]; MAX_DIMS] = [
    &[1],
    &[1],
    &[1, 3],
    &[1, 3, 1],
    &[1, 1, 1],
    &[1, 1, 3, 3],
    &[1, 3, 5, 13],
    &[1, 1, 5, 5, 17],
    &[1, 1, 5, 5, 5],
    &[1, 1, 7, 11, 19],
    &[1, 1, 5, 1, 1],
    &[1, 1, 1, 3, 11],
    &[1, 3, 5, 5, 31],
    &[1, 3, 3, 9, 7, 49],
    &[1, 1, 1, 15, 21, 21],
    &[1, 3, 1, 13, 27, 49],
    &[1, 1, 1, 15, 7, 5],
    &[1, 3, 1, 15, 13, 25],
    &[1, 1, 5, 5, 19, 61],
    &[1, 3, 7, 11, 23, 15, 103],
    &[1, 3, 7, 13, 13, 15, 69],
];

/// The 32 direction numbers `V_1 … V_32` of dimension `d` (0-based), as 32-bit fractions.
fn directions(d: usize) -> [u32; 32] {
    let mut v = [0u32; 32];
    if d == 0 {
        for (i, x) in v.iter_mut().enumerate() {
            *x = 1 << (31 - i);
        }
        return v;
    }
    let p = POLY[d];
    let s = (31 - p.leading_zeros()) as usize;
    let a = (p >> 1) & ((1 << (s - 1)) - 1);
    for i in 0..32 {
        v[i] = if i < s {
            M_INIT[d][i] << (31 - i)
        } else {
            let mut x = v[i - s] ^ (v[i - s] >> s);
            for k in 1..s {
                if (a >> (s - 1 - k)) & 1 == 1 {
                    x ^= v[i - k];
                }
            }
            x
        };
    }
    v
}

/// Point `n` of dimension `d` of the unscrambled sequence, as a 32-bit fraction (Gray-code
/// order, as Joe and Kuo's generator and SciPy's produce it).
pub fn sobol_bits(n: u32, d: usize) -> u32 {
    static TABLE: std::sync::OnceLock<Vec<[u32; 32]>> = std::sync::OnceLock::new();
    let v = &TABLE.get_or_init(|| (0..MAX_DIMS).map(directions).collect())[d];
    let gray = n ^ (n >> 1);
    (0..32)
        .filter(|j| (gray >> j) & 1 == 1)
        .fold(0, |x, j| x ^ v[j])
}

/// Burley's hash-based nested uniform scramble of a 32-bit fraction: each bit flipped by a
/// hash of the bits above it (a Laine–Karras permutation on the bit-reversed value).
pub fn owen_scramble(x: u32, seed: u32) -> u32 {
    let mut r = x.reverse_bits();
    r ^= r.wrapping_mul(0x3d20_adea);
    r = r.wrapping_add(seed);
    r = r.wrapping_mul((seed >> 16) | 1);
    r ^= r.wrapping_mul(0x0552_6c56);
    r ^= r.wrapping_mul(0x53a2_2864);
    r.reverse_bits()
}

/// Point `n` of dimension `d`, scrambled with `seed`, in (0, 1): the centre of its 2^-32
/// cell, so never 0 or 1 (an inverse CDF is finite there).
pub fn sobol_point(n: u32, d: usize, seed: u32) -> f64 {
    (owen_scramble(sobol_bits(n, d), seed) as f64 + 0.5) / 4_294_967_296.0
}
