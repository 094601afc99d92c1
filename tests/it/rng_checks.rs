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
