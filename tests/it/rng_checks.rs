//! The counter-based generator against Random123's known-answer vectors, and the samplers
//! statistically (means, 68–95–99.7 bins, truncation).

use mc_study::rng::{philox4x32_10, uniform2};
use mc_study::study::Dist;

#[test]
fn philox_matches_random123_known_answers() {
    assert_eq!(
        philox4x32_10([0; 4], [0; 2]),
        [0x6627e8d5, 0xe169c58d, 0xbc57ac4c, 0x9b00dbd8]
    );
    assert_eq!(
        philox4x32_10([u32::MAX; 4], [u32::MAX; 2]),
        [0x408f276d, 0x41c83b0e, 0xa20bc7c6, 0x6d5451fd]
    );
    assert_eq!(
        philox4x32_10(
            [0x243f6a88, 0x85a308d3, 0x13198a2e, 0x03707344],
            [0xa4093822, 0x299f31d0]
        ),
        [0xd16cfe09, 0x94fdcceb, 0x5001e420, 0x24126ea1]
    );
}

#[test]
fn uniforms_are_uniform_and_open() {
    let n = 200_000;
    let mut bins = [0u32; 10];
    let mut sum = 0.0;
    for i in 0..n {
        let [a, b] = uniform2(7, i, 123, 0);
        for u in [a, b] {
            assert!(u > 0.0 && u < 1.0);
            bins[(u * 10.0) as usize] += 1;
            sum += u;
        }
    }
    let m = sum / (2 * n) as f64;
    // Standard error of the mean: sqrt(1/12 / 4e5) ≈ 4.6e-4; 5 σ.
    assert!((m - 0.5).abs() < 2.3e-3, "mean {m}");
    // Each bin ~ Bin(4e5, 0.1): σ ≈ 190; 5 σ.
    for b in bins {
        assert!((b as f64 - 40_000.0).abs() < 950.0, "bins {bins:?}");
    }
}

#[test]
fn normal_draws_follow_68_95_99_7() {
    let d = Dist::Normal {
        mean: 2.0,
        std: 0.5,
        min: f64::NEG_INFINITY,
        max: f64::INFINITY,
    };
    let n = 100_000;
    let (mut w1, mut w2, mut w3) = (0, 0, 0);
    for i in 0..n {
        let x = d.sample(uniform2(1, i, 9, 0)[0]);
        let z = ((x - 2.0) / 0.5).abs();
        w1 += (z < 1.0) as u32;
        w2 += (z < 2.0) as u32;
        w3 += (z < 3.0) as u32;
    }
    let f = |w: u32| w as f64 / n as f64;
    // Binomial σ at n = 1e5 is at most 1.6e-3; 4 σ.
    assert!((f(w1) - 0.6827).abs() < 6e-3, "1σ {}", f(w1));
    assert!((f(w2) - 0.9545).abs() < 4e-3, "2σ {}", f(w2));
    assert!((f(w3) - 0.9973).abs() < 1e-3, "3σ {}", f(w3));
}

#[test]
fn truncated_draws_stay_inside_and_keep_their_shape() {
    let d = Dist::Normal {
        mean: 0.6,
        std: 0.06,
        min: 0.55,
        max: 0.8,
    };
    let ln = Dist::LogNormal {
        mu: 0.0,
        sigma: 0.2,
        min: 0.9,
        max: 1.3,
    };
    let mut below_mean = 0;
    let n = 50_000;
    for i in 0..n {
        let u = uniform2(3, i, 5, 0);
        let x = d.sample(u[0]);
        let y = ln.sample(u[1]);
        assert!((0.55..=0.8).contains(&x), "{x}");
        assert!((0.9..=1.3).contains(&y), "{y}");
        below_mean += (x < 0.6) as u32;
    }
    // P(X < 0.6 | 0.55 ≤ X ≤ 0.8) = (Φ(0) − Φ(−5/6)) / (Φ(10/3) − Φ(−5/6)) ≈ 0.3734;
    // binomial σ ≈ 2.2e-3 at n = 5e4, 4.5 σ.
    let f = below_mean as f64 / n as f64;
    assert!((f - 0.3734).abs() < 0.01, "{f}");
}

#[test]
fn draws_depend_only_on_seed_index_and_stream() {
    assert_eq!(uniform2(1, 2, 3, 0), uniform2(1, 2, 3, 0));
    assert_ne!(uniform2(1, 2, 3, 0), uniform2(2, 2, 3, 0));
    assert_ne!(uniform2(1, 2, 3, 0), uniform2(1, 3, 3, 0));
    assert_ne!(uniform2(1, 2, 3, 0), uniform2(1, 2, 4, 0));
    assert_ne!(uniform2(1, 1 << 32, 3, 0), uniform2(1, 0, 3, 0));
}

/// Sobol' points, unscrambled, against SciPy's Joe–Kuo generator (`qmc.Sobol(d = 21,
/// scramble = False, bits = 32)`, points 4 and 13, as 32-bit integers).
#[test]
fn sobol_points_match_joe_kuo() {
    use mc_study::study::sobol::{MAX_DIMS, sobol_bits};
    let p4: [u32; 21] = [
        1610612736, 1610612736, 2684354560, 3758096384, 1610612736, 536870912, 1610612736,
        3758096384, 3758096384, 2684354560, 3758096384, 1610612736, 1610612736, 2684354560,
        1610612736, 3758096384, 1610612736, 3758096384, 3758096384, 536870912, 536870912,
    ];
    let p13: [u32; 21] = [
        3489660928, 2952790016, 3489660928, 268435456, 1879048192, 4026531840, 2415919104,
        2415919104, 2415919104, 1879048192, 3489660928, 4026531840, 268435456, 3489660928,
        805306368, 2415919104, 805306368, 2952790016, 2415919104, 4026531840, 2415919104,
    ];
    for d in 0..MAX_DIMS {
        assert_eq!(sobol_bits(0, d), 0);
        assert_eq!(sobol_bits(1, d), 1 << 31, "dimension {d}");
        assert_eq!(sobol_bits(4, d), p4[d], "point 4, dimension {d}");
        assert_eq!(sobol_bits(13, d), p13[d], "point 13, dimension {d}");
    }
}

/// Every elementary interval of a 2^m-point set holds its share: one point in each
/// [k/2^m, (k+1)/2^m) of every dimension, scrambled or not, and in the first two
/// dimensions (t = 0) one point in every box of area 2^-m.
#[test]
fn sobol_sets_fill_every_elementary_interval() {
    use mc_study::study::sobol::{MAX_DIMS, owen_scramble, sobol_bits};
    let m = 10;
    let n = 1u32 << m;
    for seed in [0u32, 1, 0xdead_beef] {
        let pt = |i: u32, d: usize| {
            let x = sobol_bits(i, d);
            if seed == 0 {
                x
            } else {
                owen_scramble(x, seed.wrapping_add(d as u32 * 7919))
            }
        };
        for d in 0..MAX_DIMS {
            let mut seen = vec![0u32; n as usize];
            for i in 0..n {
                seen[(pt(i, d) >> (32 - m)) as usize] += 1;
            }
            assert!(seen.iter().all(|&c| c == 1), "seed {seed}, dimension {d}");
        }
        for a in 0..=m {
            let mut seen = vec![0u32; n as usize];
            for i in 0..n {
                let (x, y) = (pt(i, 0), pt(i, 1));
                let top = |v: u32, bits: u32| {
                    if bits == 0 {
                        0
                    } else {
                        (v >> (32 - bits)) as usize
                    }
                };
                let k = (top(x, a) << (m - a)) | top(y, m - a);
                seen[k] += 1;
            }
            assert!(
                seen.iter().all(|&c| c == 1),
                "seed {seed}, boxes 2^-{a} x 2^-{}",
                m - a
            );
        }
    }
}

/// Integrating a smooth function over [0, 1]^5: the scrambled Sobol' estimate's error
/// falls far faster than independent draws' (measured over 20 scramblings and seeds).
#[test]
fn sobol_integrates_smooth_functions_faster_than_random() {
    use mc_study::study::sobol::sobol_point;
    // ∫ Π (1 + (u_i − ½)) du = 1 and Var = (1 + 1/12)^5 − 1.
    let f = |u: &[f64]| u.iter().map(|x| 1.0 + (x - 0.5)).product::<f64>();
    let rmse = |sobol: bool, n: u32| {
        let mut se = 0.0;
        for rep in 0..20u64 {
            let mut sum = 0.0;
            for i in 0..n {
                let u: Vec<f64> = (0..5)
                    .map(|d| {
                        if sobol {
                            sobol_point(
                                i,
                                d,
                                (rep as u32).wrapping_mul(2654435761).wrapping_add(d as u32),
                            )
                        } else {
                            mc_study::rng::uniform2(rep, i as u64, d as u32, 0)[0]
                        }
                    })
                    .collect();
                sum += f(&u);
            }
            se += (sum / n as f64 - 1.0).powi(2);
        }
        (se / 20.0).sqrt()
    };
    let (r, s) = (rmse(false, 1024), rmse(true, 1024));
    eprintln!("RMSE over 1024 points: random {r:.2e}, sobol {s:.2e}");
    assert!(s < r / 10.0, "random {r:.2e}, sobol {s:.2e}");
}

/// A study's Sobol' draws: a pure function of (seed, sample, key), the first 64 samples of
/// a 128-sample study are the 64-sample study's, and every draw stays in its range.
#[test]
fn sobol_studies_extend_without_resampling() {
    let text = |n: u32| {
        format!(
            "[study]\nname = \"s\"\nsamples = {n}\nseed = 9\nsampling = \"sobol\"\n[random]\n\"plant.m2\" = {{ dist = \"uniform\", min = 0.5, max = 0.7 }}\n\"plant.ka\" = {{ dist = \"normal\", mean = 1.0, std = 0.05, min = 0.8, max = 1.2 }}\n"
        )
    };
    let (a, b) = (
        crate::common::study(&text(64)),
        crate::common::study(&text(128)),
    );
    for s in 0..64 {
        assert_eq!(a.draws(s), b.draws(s), "sample {s}");
    }
    // One point in each 1/64 of the first key's range: the set is balanced.
    let mut seen = [0; 64];
    for s in 0..64 {
        let x = a.draws(s)[0];
        seen[(((x - 0.5) / 0.2) * 64.0) as usize] += 1;
    }
    assert!(seen.iter().all(|&c| c == 1), "{seen:?}");
    // Not the independent draws.
    let r = crate::common::study(&text(64).replace("sampling = \"sobol\"\n", ""));
    assert_ne!(r.draws(3), a.draws(3));
}
