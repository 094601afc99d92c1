//! Aggregates: quantiles, order-statistic intervals and Clopper–Pearson against exact
//! values and coverage computed independently.

use mc_study::analysis::stats::{clopper_pearson, quantile_ci_ranks, quantile_sorted, summarize};

#[test]
fn clopper_pearson_known_values() {
    // k = 0: upper = 1 − (α/2)^(1/n).
    let (lo, hi) = clopper_pearson(0, 10, 0.95);
    assert_eq!(lo, 0.0);
    assert!((hi - (1.0 - 0.025f64.powf(0.1))).abs() < 1e-9, "{hi}");
    let (lo, hi) = clopper_pearson(10, 10, 0.95);
    assert!((lo - 0.025f64.powf(0.1)).abs() < 1e-9 && hi == 1.0);
    // Tabulated (e.g. R's binom.test(5, 10)): 0.187086, 0.812914.
    let (lo, hi) = clopper_pearson(5, 10, 0.95);
    assert!(
        (lo - 0.187086).abs() < 1e-5 && (hi - 0.812914).abs() < 1e-5,
        "{lo} {hi}"
    );
}

fn binom_cdf(k: i64, n: u64, p: f64) -> f64 {
    // Independent of statrs: direct sum of the pmf in log space.
    let mut s = 0.0;
    let mut lg = vec![0.0f64; n as usize + 2];
    for i in 1..=n as usize + 1 {
        lg[i] = lg[i - 1] + (i as f64).ln();
    }
    for i in 0..=k.min(n as i64) {
        let i = i as usize;
        let l = lg[n as usize] - lg[i] - lg[n as usize - i]
            + i as f64 * p.ln()
            + (n as usize - i) as f64 * (1.0 - p).ln();
        s += l.exp();
    }
    s
}

#[test]
fn quantile_intervals_cover_at_least_95_percent() {
    for (n, p) in [
        (1000u64, 0.95),
        (200, 0.5),
        (200, 0.9),
        (50, 0.5),
        (1000, 0.99),
    ] {
        let (l, u) = quantile_ci_ranks(n, p, 0.95);
        let (l, u) = (l.unwrap(), u.unwrap());
        // Coverage P(l ≤ B ≤ u − 1), B ~ Bin(n, p), with each tail at most 2.5 %.
        let lower_tail = binom_cdf(l as i64 - 1, n, p);
        let upper_tail = 1.0 - binom_cdf(u as i64 - 1, n, p);
        assert!(
            lower_tail <= 0.025 + 1e-12 && upper_tail <= 0.025 + 1e-12,
            "n={n} p={p}: ranks {l} {u}, tails {lower_tail} {upper_tail}"
        );
        // ... and tight: one rank further in would break it.
        assert!(binom_cdf(l as i64, n, p) > 0.025 && 1.0 - binom_cdf(u as i64 - 2, n, p) > 0.025);
    }
    // n = 1000, p95 → ranks 936 and 964 (from exact binomial sums in Python, each tail ≤ 2.5 %).
    assert_eq!(quantile_ci_ranks(1000, 0.95, 0.95), (Some(936), Some(964)));
    // Too few samples to bound p99 from above.
    assert_eq!(quantile_ci_ranks(20, 0.99, 0.95).1, None);
}

#[test]
fn quantiles_interpolate_like_numpy() {
    let xs = [1.0, 2.0, 3.0, 4.0, 10.0];
    assert_eq!(quantile_sorted(&xs, 0.5), 3.0);
    assert!((quantile_sorted(&xs, 0.9) - 7.6).abs() < 1e-12); // numpy.quantile([1,2,3,4,10], 0.9)
    assert_eq!(quantile_sorted(&xs, 1.0), 10.0);
    let s = summarize(vec![3.0, 1.0, 2.0]);
    assert_eq!((s.n, s.mean, s.max), (3, Some(2.0), Some(3.0)));
    let e = summarize(vec![]);
    assert_eq!((e.n, e.mean), (0, None));
}

#[test]
fn ks_statistic_and_critical_value() {
    use mc_study::analysis::stats::{ks_critical, ks_statistic};
    assert_eq!(ks_statistic(vec![1.0, 2.0, 3.0], vec![1.0, 2.0, 3.0]), 0.0);
    assert_eq!(ks_statistic(vec![1.0, 2.0], vec![3.0, 4.0]), 1.0);
    // {1,2,3,4} vs {3,4,5,6}: F1 − F2 peaks at 0.5 between 2 and 3.
    assert_eq!(
        ks_statistic(vec![1.0, 2.0, 3.0, 4.0], vec![3.0, 4.0, 5.0, 6.0]),
        0.5
    );
    // Diverged runs count as +∞.
    assert_eq!(ks_statistic(vec![1.0, f64::INFINITY], vec![1.0, 2.0]), 0.5);
    assert!((ks_critical(100, 100) - 0.19205).abs() < 1e-4);
}

/// The Kolmogorov distribution's tail at its tabulated quantiles (λ = 1.224, 1.358, 1.628
/// are its 10 %, 5 % and 1 % points).
#[test]
fn kolmogorov_tail_matches_its_tabulated_quantiles() {
    use mc_study::analysis::stats::{kolmogorov_q, ks_p_value};
    for (lambda, p) in [(1.224, 0.10), (1.358, 0.05), (1.628, 0.01), (1.949, 0.001)] {
        let q = kolmogorov_q(lambda);
        assert!(
            (q - p).abs() < 0.02 * p + 1e-4,
            "Q({lambda}) = {q}, want {p}"
        );
    }
    assert_eq!(ks_p_value(0.0, 50, 50), 1.0);
    assert!(ks_p_value(1.0, 50, 50) < 1e-20);
}

/// Monte Carlo filtering finds the parameter that decides failure and not one that cannot
/// act: conventional ADRC diverges above about 11 ms of delay, so with the delay drawn the
/// failing runs are those with the long delays, while `plant.alpha` (backlash) does
/// nothing with a rigid transmission.
#[test]
fn filtering_names_the_driver_of_failure_and_not_an_inert_key() {
    use mc_study::analysis::filtering::Split;
    let s = crate::common::study(
        "[study]\nname = \"f\"\nsamples = 60\nseed = 5\ncontrollers = [\"adrc\"]\n[sim]\nduration = 1.5\nwindow = 0.5\n[plant]\ntransmission = \"rigid\"\n[random]\n\"plant.delay\" = { dist = \"uniform\", min = 0.0, max = 0.03 }\n\"plant.alpha\" = { dist = \"uniform\", min = 0.0, max = 0.005 }\n",
    );
    let m =
        mc_study::engine::cpu::run(&mc_study::engine::Batch::all(&s).unwrap(), 2, &|_| {}).unwrap();
    let div = m.iter().filter(|x| x.diverged).count();
    assert!(div > 10 && div < 50, "{div} of 60 diverged");
    let rows = mc_study::analysis::stream::in_memory(&s, &m).filtering;
    let get = |key: &str| {
        rows.iter()
            .find(|r| r.split == Split::Diverged && r.key == key)
            .unwrap()
    };
    let (delay, alpha) = (get("plant.delay"), get("plant.alpha"));
    assert_eq!(delay.n_in + delay.n_out, 60);
    assert!(
        delay.d.unwrap() > 0.9 && delay.p.unwrap() < 1e-8,
        "{delay:?}"
    );
    assert!(alpha.p.unwrap() > 0.01, "{alpha:?}");
}

/// The Saltelli/Jansen estimators on the Ishigami function (a = 7, b = 0.1), whose indices
/// are known: S1 = 0.3139, 0.4424, 0 and ST = 0.5576, 0.4424, 0.2437. Each estimate's
/// t-interval from 10 scramblings holds the true value, and over 20 seeds the intervals
/// cover it about 95 % of the time.
#[test]
fn sensitivity_estimators_recover_the_ishigami_indices() {
    use mc_study::analysis::sensitivity::{DEFAULT_REPLICATES, Design, indices, t_interval};
    use std::f64::consts::PI;
    let f = |u: &[f64]| {
        let x: Vec<f64> = u.iter().map(|v| -PI + 2.0 * PI * v).collect();
        x[0].sin() + 7.0 * x[1].sin().powi(2) + 0.1 * x[2].powi(4) * x[0].sin()
    };
    let s1 = [0.3139, 0.4424, 0.0];
    let st = [0.5576, 0.4424, 0.2437];
    let (mut covered, mut total) = (0, 0);
    for seed in 0..20u32 {
        let mut reps: Vec<(Vec<f64>, Vec<f64>)> = Vec::new();
        for r in 0..DEFAULT_REPLICATES {
            let d = Design::new(1 << 11, 3, seed * 1000 + r).unwrap();
            let fa: Vec<f64> = d.a.iter().map(|x| f(x)).collect();
            let fb: Vec<f64> = d.b.iter().map(|x| f(x)).collect();
            let fab: Vec<Vec<f64>> = (0..3)
                .map(|i| d.ab(i).iter().map(|x| f(x)).collect())
                .collect();
            let ix = indices(&fa, &fb, &fab);
            reps.push((ix.first, ix.total));
        }
        for i in 0..3 {
            for (want, got) in [
                (s1[i], reps.iter().map(|r| r.0[i]).collect::<Vec<_>>()),
                (st[i], reps.iter().map(|r| r.1[i]).collect()),
            ] {
                let iv = t_interval(&got);
                assert!(
                    (iv.value - want).abs() < 0.02,
                    "seed {seed}: {iv:?} for {want}"
                );
                total += 1;
                covered += usize::from(iv.lo <= want && want <= iv.hi);
            }
        }
    }
    let coverage = covered as f64 / total as f64;
    eprintln!("Ishigami: intervals cover the true index in {covered} of {total} ({coverage:.2})");
    assert!(coverage >= 0.85, "coverage {coverage}");
}

/// The intervals of a near-zero first-order index hold, on a failure indicator like the
/// shipped study's: f = 1{x1 + x2 + 0.05 x3 > 1.4}, whose S3 is known exactly (about
/// 5e-4: `E[f | x3] = (0.6 + 0.05 x3)² / 2`). Uncentred (the estimator before SALib's
/// convention), the intervals over 200 seeds covered it about 3 times in 4; centred they
/// must cover it at least 90 % of the time.
#[test]
fn a_near_zero_first_order_index_gets_intervals_that_cover_it() {
    use mc_study::analysis::sensitivity::{DEFAULT_REPLICATES, Design, indices, t_interval};
    let f = |u: &[f64]| f64::from(u8::from(u[0] + u[1] + 0.05 * u[2] > 1.4));
    // The true index by the midpoint rule (g is a quadratic: exact to rounding).
    let g = |x: f64| (0.6 + 0.05 * x).powi(2) / 2.0;
    let m = 100_000;
    let xs = (0..m).map(|i| (i as f64 + 0.5) / m as f64);
    let p = xs.clone().map(g).sum::<f64>() / m as f64;
    let v3 = xs.map(|x| (g(x) - p).powi(2)).sum::<f64>() / m as f64;
    let s3 = v3 / (p * (1.0 - p));
    assert!(s3 > 1e-4 && s3 < 1e-3, "S3 = {s3}");
    let (mut covered, mut uncentred_covered, seeds) = (0, 0, 200u32);
    for seed in 0..seeds {
        let mut uncentred = Vec::new();
        let reps: Vec<f64> = (0..DEFAULT_REPLICATES)
            .map(|r| {
                let d = Design::new(128, 3, 7919 * seed + r).unwrap();
                let fa: Vec<f64> = d.a.iter().map(|x| f(x)).collect();
                let fb: Vec<f64> = d.b.iter().map(|x| f(x)).collect();
                let fab: Vec<Vec<f64>> = (0..3)
                    .map(|i| d.ab(i).iter().map(|x| f(x)).collect())
                    .collect();
                // The same index without centring, for the record.
                let ab: Vec<f64> = fa.iter().chain(&fb).copied().collect();
                let mean = ab.iter().sum::<f64>() / 256.0;
                let var = ab.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 256.0;
                let raw = (0..128).map(|j| fb[j] * (fab[2][j] - fa[j])).sum::<f64>() / 128.0;
                uncentred.push(raw / var);
                indices(&fa, &fb, &fab).first[2]
            })
            .collect();
        let iv = t_interval(&reps);
        covered += usize::from(iv.lo <= s3 && s3 <= iv.hi);
        let iu = t_interval(&uncentred);
        uncentred_covered += usize::from(iu.lo <= s3 && s3 <= iu.hi);
    }
    let coverage = covered as f64 / seeds as f64;
    eprintln!(
        "near-zero S3 = {s3:.3e}: intervals cover it in {covered} of {seeds} ({coverage:.3}); uncentred, {uncentred_covered} of {seeds}"
    );
    assert!(coverage >= 0.90, "coverage {coverage}");
}

/// The first-order index's estimator is shift-invariant (SALib centres the outputs): adding
/// a constant to every output changes no index beyond rounding.
#[test]
fn sensitivity_indices_do_not_move_when_the_output_is_shifted() {
    use mc_study::analysis::sensitivity::{Design, indices};
    let d = Design::new(256, 3, 11).unwrap();
    let f = |u: &[f64], c: f64| c + u[0] * u[0] + 0.3 * u[1] * u[2];
    let at = |c: f64| {
        let fa: Vec<f64> = d.a.iter().map(|x| f(x, c)).collect();
        let fb: Vec<f64> = d.b.iter().map(|x| f(x, c)).collect();
        let fab: Vec<Vec<f64>> = (0..3)
            .map(|i| d.ab(i).iter().map(|x| f(x, c)).collect())
            .collect();
        indices(&fa, &fb, &fab)
    };
    let (a, b) = (at(0.0), at(1000.0));
    for i in 0..3 {
        assert!((a.first[i] - b.first[i]).abs() < 1e-9, "{a:?} {b:?}");
        assert!((a.total[i] - b.total[i]).abs() < 1e-9, "{a:?} {b:?}");
    }
}

/// The given-data first-order index (the correlation ratio) recovers the Ishigami
/// function's first-order indices from plain random points, ranks change no order, and a
/// key without effect scores about 0.
#[test]
fn the_correlation_ratio_recovers_first_order_indices_from_given_data() {
    use mc_study::analysis::sensitivity::{correlation_ratio, ranks};
    use std::f64::consts::PI;
    let mut state = 5u64;
    let n = 8192;
    let pts: Vec<[f64; 4]> = (0..n)
        .map(|_| std::array::from_fn(|_| (splitmix(&mut state) >> 11) as f64 / (1u64 << 53) as f64))
        .collect();
    let f = |u: &[f64; 4]| {
        let x: Vec<f64> = u[..3].iter().map(|v| -PI + 2.0 * PI * v).collect();
        x[0].sin() + 7.0 * x[1].sin().powi(2) + 0.1 * x[2].powi(4) * x[0].sin()
    };
    let y: Vec<f64> = pts.iter().map(f).collect();
    for (i, want) in [0.3139, 0.4424, 0.0, 0.0].into_iter().enumerate() {
        let x: Vec<f64> = pts.iter().map(|p| p[i]).collect();
        let got = correlation_ratio(&x, &y);
        assert!((got - want).abs() < 0.02, "key {i}: {got} for {want}");
    }
    assert_eq!(ranks(&[3.0, 1.0, 2.0, 1.0]), vec![4.0, 1.5, 3.0, 1.5]);
    // No variance: no index.
    assert!(correlation_ratio(&[0.1; 40], &[1.0; 40]).is_nan());
}

/// A small deterministic generator (SplitMix64), independent of the tool's own streams.
fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// `analysis::select` gives the very order statistics a full sort gives, over as many
/// passes as it asks for, on data it cannot hold: spread, clustered within one binary
/// order of magnitude, heavy with ties and +∞, and constant.
#[test]
fn streamed_order_statistics_equal_a_full_sort() {
    use mc_study::analysis::select::{COLLECT, Select};
    use mc_study::analysis::stats::quantile_ranks;
    let n = 40 * COLLECT + 7;
    let mut st = 7u64;
    let mut u = move || (splitmix(&mut st) >> 11) as f64 / (1u64 << 53) as f64;
    let sets: Vec<(&str, Vec<f64>)> = vec![
        (
            "log-spread",
            (0..n).map(|_| (20.0 * u() - 10.0).exp()).collect(),
        ),
        ("one octave", (0..n).map(|_| 1.0 + 0.999 * u()).collect()),
        (
            "ties and +inf",
            (0..n)
                .map(|_| {
                    let x = u();
                    if x < 0.07 {
                        f64::INFINITY
                    } else {
                        (x * 50.0).floor() / 8.0
                    }
                })
                .collect(),
        ),
        ("constant", vec![0.25; n]),
        ("tiny", vec![3.0, 1.0, 2.0]),
    ];
    for (name, xs) in sets {
        let mut sorted = xs.clone();
        sorted.sort_by(f64::total_cmp);
        let mut ranks = quantile_ranks(xs.len() as u64);
        ranks.extend([0, xs.len() as u64 / 3]);
        let mut s = Select::new();
        xs.iter().for_each(|&x| s.push(x));
        s.want(&ranks);
        let mut passes = 1;
        while s.needs_pass() {
            // Later passes may come in any order.
            xs.iter().rev().for_each(|&x| s.offer(x));
            s.end_pass().expect("the same values");
            passes += 1;
            assert!(passes <= 8, "{name}: too many passes");
        }
        for &r in &ranks {
            assert_eq!(
                s.get(r).to_bits(),
                sorted[r as usize].to_bits(),
                "{name}: rank {r}"
            );
        }
        eprintln!("{name}: {passes} passes");
        if xs.len() > COLLECT && name != "constant" {
            assert!(passes >= 2, "{name}: more than it holds, yet one pass");
        }
    }
}

/// A later pass that offers other values than the first (the data changed between passes:
/// a value dropped, or one added) is an error, not an assertion or a wrong order statistic.
#[test]
fn a_later_pass_of_other_values_is_an_error() {
    use mc_study::analysis::select::{COLLECT, Select};
    use mc_study::analysis::stats::quantile_ranks;
    let n = 3 * COLLECT;
    let xs: Vec<f64> = (0..n).map(|i| ((i * 7919) % n) as f64 * 1e-3).collect();
    for change in ["one dropped", "one added"] {
        let mut s = Select::new();
        xs.iter().for_each(|&x| s.push(x));
        s.want(&quantile_ranks(n as u64));
        assert!(s.needs_pass(), "more than one pass holds");
        let mut later = xs.clone();
        if change == "one dropped" {
            later.pop();
        } else {
            later.push(later[n / 2]);
        }
        later.iter().for_each(|&x| s.offer(x));
        assert!(s.end_pass().is_err(), "{change}: not found");
    }
}

/// The per-controller summaries made in passes (`analysis::stream`) equal those of
/// sorting every run, on more runs than one pass holds.
#[test]
fn study_summaries_over_many_runs_equal_sorting_them() {
    use mc_study::analysis::stats::summarize_runs;
    use mc_study::model::Metrics;
    let s = crate::common::study(
        "[study]\nname = \"many\"\nsamples = 70000\ncontrollers = [\"adrc\", \"pid_predictor\"]\n",
    );
    let mut st = 3u64;
    let metrics: Vec<Metrics> = (0..s.n_jobs())
        .map(|_| {
            let x = (splitmix(&mut st) >> 11) as f64 / (1u64 << 53) as f64;
            let diverged = x < 0.02;
            let v = (!diverged).then_some(0.01 + x * x);
            Metrics {
                ise: [v, v.map(|v| v * 2.0)],
                ub_j: [v, v],
                ub: v,
                ee_ub: v.map(|v| v / 3.0),
                u_peak: [1.0, 1.0],
                sat_frac: 0.0,
                diverged,
                diverged_at: diverged.then_some(1.0),
            }
        })
        .collect();
    let got = mc_study::analysis::stream::held_controller_summaries(&s, &metrics);
    for (ci, c) in got.iter().enumerate() {
        let runs: Vec<&Metrics> = metrics.iter().skip(ci).step_by(2).collect();
        let want = summarize_runs(runs.iter().map(|m| m.ub));
        let ub = c.metric("ub");
        assert_eq!(ub.quantiles, want.quantiles, "{}", c.controller);
        assert_eq!(ub.max, want.max);
        assert_eq!(ub.n_finite, want.n_finite);
        let (m, w) = (ub.mean.unwrap(), want.mean.unwrap());
        assert!((m - w).abs() <= 1e-12 * w, "mean {m} vs {w}");
    }
}

/// Clopper–Pearson with a few failures in ten million runs (statrs's beta inverse never
/// returned there): against the Poisson limit, upper = χ²₀.₉₇₅(2k + 2) / 2n and lower =
/// χ²₀.₀₂₅(2k) / 2n (tabulated quantiles), and k = 0 against its closed form.
#[test]
fn clopper_pearson_at_ten_million_runs() {
    let n = 10_000_000u64;
    let (lo, hi) = clopper_pearson(1, n, 0.95);
    let rel = |a: f64, b: f64| (a - b).abs() / b;
    assert!(rel(hi, 11.1433 / (2.0 * n as f64)) < 1e-4, "{hi}");
    assert!(rel(lo, 0.0506356 / (2.0 * n as f64)) < 1e-4, "{lo}");
    let (_, hi) = clopper_pearson(5, n, 0.95);
    assert!(rel(hi, 23.3367 / (2.0 * n as f64)) < 1e-4, "{hi}");
    let (lo, hi) = clopper_pearson(0, n, 0.95);
    assert_eq!(lo, 0.0);
    assert!(rel(hi, 3.688_879e-7) < 1e-6, "{hi}");
    // And the order-statistic ranks of a quantile at a billion runs, quickly.
    let (l, u) = quantile_ci_ranks(1_000_000_000, 0.95, 0.95);
    let (l, u) = (l.unwrap() as f64, u.unwrap() as f64);
    let sd = (1e9f64 * 0.95 * 0.05).sqrt();
    assert!((l - (0.95e9 - 1.96 * sd)).abs() < 3.0 && (u - (0.95e9 + 1.96 * sd)).abs() < 3.0);
}
