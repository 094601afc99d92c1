//! Worst-case search and subset simulation: the algorithms on analytic problems whose answer
//! is known (a maximiser inside a box and on its corner; P = Φ(−β) of a linear limit state
//! in standard normal space), then on the model against plain Monte Carlo.

use mc_study::analysis::search::{self, Score, SearchConfig};
use mc_study::analysis::subset::{self, SusConfig};
use statrs::distribution::{ContinuousCDF, Normal};

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// A rotated, ill-conditioned concave quadratic (curvatures 100 : 1 and 30 : 3, turned 30°
/// in each of two planes) with its maximum at `c` inside the box: the search must find `c`
/// to within 1 % of the box from every one of five seeds. (A ridge this narrow that runs
/// into a face is folded by the box's mirror into a V, which slows the search: with `c` a
/// fifth of the box from a face, along the ridge, some seeds stopped up to 0.06 short.)
#[test]
fn cmaes_finds_the_maximiser_inside_a_box() {
    let c = [0.62, 0.41, 0.48, 0.66];
    let (s30, c30) = (0.5f64, 0.75f64.sqrt());
    // Rotations in the (0, 1) and (2, 3) planes; curvatures 100, 1, 30, 3.
    let f = |x: &[f64]| {
        let d: Vec<f64> = x.iter().zip(&c).map(|(a, b)| a - b).collect();
        let y = [
            c30 * d[0] - s30 * d[1],
            s30 * d[0] + c30 * d[1],
            c30 * d[2] - s30 * d[3],
            s30 * d[2] + c30 * d[3],
        ];
        -(100.0 * y[0] * y[0] + y[1] * y[1] + 30.0 * y[2] * y[2] + 3.0 * y[3] * y[3])
    };
    for seed in 0..5 {
        let ce = search::maximise(4, SearchConfig::new(200, 25), seed, |pts| {
            pts.iter().map(|p| Score::bounded(f(p))).collect()
        });
        let (x, s) = ce.best.clone().unwrap();
        assert!(
            dist(&x, &c) < 0.01,
            "seed {seed}: best {x:?} (score {s:?}) is {} from the maximiser {c:?}",
            dist(&x, &c)
        );
        assert_eq!(ce.runs, 200 * 25);
        // The history is monotone and ends at the best.
        let h = &ce.history;
        assert!(
            h.windows(2)
                .all(|w| w[1].best_so_far.cmp(&w[0].best_so_far).is_ge())
        );
        assert_eq!(h.last().unwrap().best_so_far, s);
    }
}

/// A linear objective increasing towards one corner: the maximiser is the corner itself,
/// which clipping to the box reaches (to within the search's smallest spread).
#[test]
fn cmaes_finds_a_corner_maximiser_exactly() {
    let w = [1.0, -2.0, 0.5, -0.1, 3.0];
    let corner = [1.0, 0.0, 1.0, 0.0, 1.0];
    let ce = search::maximise(5, SearchConfig::new(100, 30), 7, |pts| {
        pts.iter()
            .map(|p| Score::bounded(p.iter().zip(&w).map(|(x, a)| x * a).sum()))
            .collect()
    });
    let (x, _) = ce.best.unwrap();
    assert!(dist(&x, &corner) < 1e-3, "{x:?}");
}

/// A diverged candidate outranks every bounded one, and an earlier divergence a later one.
#[test]
fn scores_rank_divergence_first_and_earlier_worse() {
    let b = Score::bounded(0.9);
    let late = Score {
        diverged: true,
        value: 0.5,
    };
    let early = Score {
        diverged: true,
        value: 6.0,
    };
    assert!(late.cmp(&b).is_gt());
    assert!(early.cmp(&late).is_gt());
    assert!(b.cmp(&Score::bounded(f64::NAN)).is_gt());
}

/// Subset simulation of `G(x) = (a·x / |a|) / β`, failing where `a·x/|a| ≥ β`, so that
/// P = Φ(−β) exactly, in 6 dimensions. Over 40 independent seeds per β: the mean estimate
/// is within three of its standard errors of the truth, the stated coefficient of variation
/// is within a factor 2 of the spread actually seen, and most single estimates lie within
/// twice their own stated CoV (about 95 % expected for an unbiased normal estimate).
#[test]
fn subset_simulation_lands_within_its_cov_on_a_linear_limit_state() {
    let a = [1.0, -0.5, 2.0, 0.3, -1.2, 0.7];
    let na = a.iter().map(|x| x * x).sum::<f64>().sqrt();
    let phi = Normal::new(0.0, 1.0).unwrap();
    let cfg = SusConfig {
        n: 1000,
        p0: 0.1,
        max_levels: 12,
    };
    for beta in [3.0, 4.0, 5.0] {
        let truth = phi.cdf(-beta);
        let runs = 40;
        let mut est = Vec::new();
        let mut covs = Vec::new();
        let mut within = 0;
        for seed in 0..runs {
            let r = subset::estimate(6, cfg, 1000 + seed, |pts| {
                pts.iter()
                    .map(|x| x.iter().zip(&a).map(|(x, a)| x * a).sum::<f64>() / na / beta)
                    .collect()
            });
            assert!(r.reached, "β = {beta}: no failure reached");
            if (r.p - truth).abs() <= 2.0 * r.cov * truth {
                within += 1;
            }
            est.push(r.p);
            covs.push(r.cov);
            // Levels: about log10(1/P) of them, each about 900 runs after the first.
            assert!(r.levels.len() as f64 >= (1.0 / truth).log10().floor());
        }
        let n = est.len() as f64;
        let mean = est.iter().sum::<f64>() / n;
        let sd = (est.iter().map(|p| (p - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let seen_cov = sd / truth;
        let stated = covs.iter().sum::<f64>() / n;
        eprintln!(
            "β = {beta}: P = {truth:.3e}, mean estimate {mean:.3e}, CoV seen {seen_cov:.3}, stated {stated:.3}, {within}/{runs} within 2 stated CoV"
        );
        assert!(
            (mean - truth).abs() <= 3.0 * sd / n.sqrt(),
            "β = {beta}: mean {mean:e} vs {truth:e} (sd {sd:e})"
        );
        assert!(
            stated > seen_cov / 2.0 && stated < seen_cov * 2.0,
            "β = {beta}: stated CoV {stated} vs seen {seen_cov}"
        );
        assert!(
            within as f64 >= 0.8 * runs as f64,
            "β = {beta}: {within}/{runs}"
        );
    }
}

/// Where plain Monte Carlo level 0 already holds enough failures, the estimate is plain
/// Monte Carlo's fraction with the binomial CoV.
#[test]
fn subset_simulation_is_plain_monte_carlo_for_a_frequent_failure() {
    let cfg = SusConfig {
        n: 1000,
        p0: 0.1,
        max_levels: 5,
    };
    let r = subset::estimate(2, cfg, 3, |pts| pts.iter().map(|x| x[0] / 0.5).collect());
    assert_eq!(r.levels.len(), 1);
    assert_eq!(r.runs, 1000);
    let p = r.p;
    assert!((r.cov - ((1.0 - p) / (p * 1000.0)).sqrt()).abs() < 1e-12);
    // P(x > 0.5) = 0.3085.
    assert!((p - 0.3085).abs() < 4.0 * r.cov * p, "{p}");
}
