//! Counter-based random numbers: Philox4x32-10 (Salmon et al., SC'11), written with u32
//! arithmetic only, so that it could be mirrored in WGSL (which has no 64-bit multiply);
//! no shader draws random numbers today (the GPU engine refuses encoder noise), so there
//! is no WGSL twin yet; the tests check it against Random123's known-answer vectors. A
//! draw is a pure function of (seed, draw index, stream name, counter), so no draw depends
//! on threads, shards or which other instances run.

const M0: u32 = 0xD251_1F53;
const M1: u32 = 0xCD9E_8D57;
const W0: u32 = 0x9E37_79B9;
const W1: u32 = 0xBB67_AE85;

#[inline(always)]
fn mulhilo(a: u32, b: u32) -> (u32, u32) {
    let p = (a as u64) * (b as u64);
    ((p >> 32) as u32, p as u32)
}

/// Philox4x32 with 10 rounds on counter `c` and key `k`.
pub fn philox4x32_10(mut c: [u32; 4], mut k: [u32; 2]) -> [u32; 4] {
    for round in 0..10 {
        if round > 0 {
            k[0] = k[0].wrapping_add(W0);
            k[1] = k[1].wrapping_add(W1);
        }
        let (hi0, lo0) = mulhilo(M0, c[0]);
        let (hi1, lo1) = mulhilo(M1, c[2]);
        c = [hi1 ^ c[1] ^ k[0], lo1, hi0 ^ c[3] ^ k[1], lo0];
    }
    c
}

/// 32-bit FNV-1a of a stream name (a parameter's dotted key).
pub fn stream_id(name: &str) -> u32 {
    let mut h: u32 = 0x811C_9DC5;
    for b in name.bytes() {
        h ^= b as u32;
        h = h.wrapping_mul(0x0100_0193);
    }
    h
}

/// Two uniforms in the open interval (0, 1), each with 53 random bits, for
/// (seed, index, stream, counter).
pub fn uniform2(seed: u64, index: u64, stream: u32, counter: u32) -> [f64; 2] {
    let r = philox4x32_10(
        [index as u32, (index >> 32) as u32, stream, counter],
        [seed as u32, (seed >> 32) as u32],
    );
    let to = |a: u32, b: u32| {
        let m = ((a as u64) << 21) ^ (b as u64 >> 11); // 53 bits
        (m as f64 + 0.5) * (1.0 / 9_007_199_254_740_992.0)
    };
    [to(r[0], r[1]), to(r[2], r[3])]
}
