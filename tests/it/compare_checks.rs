//! `mc-study compare`'s statistics against published values and hand computations:
//! McNemar's exact test, Newcombe's intervals for paired and independent proportions, and
//! the quantile difference's interval.

use mc_study::analysis::compare::{
    Paired, Z95, mcnemar_exact, newcombe_unpaired, quantile, quantile_difference, wilson,
};

/// McNemar's exact test by hand: 10 plants fail only with the first design and 2 only with
/// the second: P(X ≤ 2 | 12, 1/2) = (1 + 12 + 66) / 4096, doubled.
#[test]
fn mcnemar_matches_a_hand_computation() {
    let want = 2.0 * 79.0 / 4096.0;
    assert!((mcnemar_exact(10, 2) - want).abs() < 1e-15);
    assert!((mcnemar_exact(2, 10) - want).abs() < 1e-15);
    // 6 against 16 (Cavo et al. 2012, in Fagerland, Lydersen and Laake 2017): 2 Σ_{k≤6}
    // C(22, k) / 2^22 = 2 · 110056 / 4194304.
    assert!((mcnemar_exact(6, 16) - 2.0 * 110_056.0 / 4_194_304.0).abs() < 1e-14);
    assert_eq!(mcnemar_exact(0, 0), 1.0);
    assert_eq!(mcnemar_exact(5, 5), 1.0);
}

/// Newcombe's intervals against the reference implementation's published examples
/// (the R package contingencytables, Fagerland, Lydersen and Laake 2017, to its printed
/// four decimals): paired, Cavo et al. 2012 [[59, 6], [16, 80]]: −0.0621 (−0.1186 to
/// −0.0046); independent, Perondi et al. 2004, 7/34 against 1/34: 0.1765 (0.0189 to
/// 0.3404).
#[test]
fn newcombe_intervals_match_the_published_examples() {
    let t = Paired {
        both: 59,
        first: 6,
        second: 16,
        neither: 80,
    };
    let (p1, p2) = t.p();
    assert!((p1 - p2 - (-0.0621)).abs() < 5e-5);
    let (lo, hi) = t.newcombe(Z95);
    assert!((lo - (-0.1186)).abs() < 5e-5, "{lo}");
    assert!((hi - (-0.0046)).abs() < 5e-5, "{hi}");
    let (lo, hi) = newcombe_unpaired(7, 34, 1, 34, Z95);
    assert!((lo - 0.0189).abs() < 5e-5, "{lo}");
    assert!((hi - 0.3404).abs() < 5e-5, "{hi}");
    // Wilson's interval of 0 of 10: [0, z²/(n + z²)].
    let (l, u) = wilson(0, 10, Z95);
    assert_eq!(l, 0.0);
    assert!((u - Z95 * Z95 / (10.0 + Z95 * Z95)).abs() < 1e-12);
}

/// The quantile difference's interval covers the true difference in at least 95 % of
/// repeated samples (two shifted uniform laws, 200 runs each), and a quantile reached by a
/// diverged run is infinite.
#[test]
fn the_quantile_differences_interval_covers() {
    let reps = 1000;
    let mut cover = 0;
    for r in 0..reps {
        let draw = |k: u64, shift: f64| -> Vec<f64> {
            let mut v: Vec<f64> = (0..200)
                .map(|i| mc_study::rng::uniform2(3, r * 1000 + i, k as u32, 0)[0] + shift)
                .collect();
            v.sort_by(f64::total_cmp);
            v
        };
        let (a, b) = (draw(1, 0.0), draw(2, 0.3));
        let (_, lo, hi) = quantile_difference(&a, &b, 0.95).unwrap();
        if lo <= 0.3 && 0.3 <= hi {
            cover += 1;
        }
    }
    assert!(cover as f64 / reps as f64 >= 0.95, "{cover} of {reps}");
    let v = [0.1, 0.2, f64::INFINITY];
    assert_eq!(quantile(&v, 0.95), Some(f64::INFINITY));
    assert_eq!(quantile(&v, 0.25), Some(0.15000000000000002));
    assert!(quantile_difference(&v, &v, 0.95).is_none());
}

use crate::common;
use std::collections::HashMap;

const STUDY: &str = r#"
[study]
name = "c"
seed = 4
samples = 60
controllers = ["adrc_predictor"]
[sim]
duration = 2.0
[plant]
delay = 0.05
[controller]
assumed_delay = 0.05
[random]
"plant.delay" = { dist = "uniform", min = 0.04, max = 0.065 }
"plant.ka" = { dist = "uniform", min = 0.85, max = 1.15 }
"#;

/// Each sample's diverged flag in a results folder's `instances.csv`.
fn diverged(dir: &std::path::Path) -> HashMap<u64, bool> {
    let mut r = csv::Reader::from_path(dir.join("instances.csv")).unwrap();
    let h = r.headers().unwrap().clone();
    let col = |k: &str| h.iter().position(|x| x == k).unwrap();
    let (s, d) = (col("sample"), col("diverged"));
    r.records()
        .map(|x| {
            let x = x.unwrap();
            (x[s].parse().unwrap(), &x[d] == "true")
        })
        .collect()
}

/// The one row of a `compare.csv`.
fn row(dir: &std::path::Path) -> HashMap<String, String> {
    let mut r = csv::Reader::from_path(dir.join("compare.csv")).unwrap();
    let h = r.headers().unwrap().clone();
    let x = r.records().next().unwrap().unwrap();
    h.iter()
        .zip(x.iter())
        .map(|(a, b)| (a.into(), b.into()))
        .collect()
}

/// `mc-study compare` of two designs on the same plants (two observer bandwidths) pairs
/// them: its discordant counts are what the two `instances.csv` show plant by plant, its
/// p-value McNemar's on them, its interval Newcombe's paired one; of two seeds it compares
/// them as independent, with Newcombe's independent interval; and it refuses folders whose
/// cells differ.
#[test]
fn compare_pairs_the_same_plants_and_not_others() {
    let dir = tempfile::tempdir().unwrap();
    let p = common::write(dir.path(), "c.toml", STUDY);
    let run = |out: &str, sets: &[&str]| {
        let o = dir.path().join(out);
        let mut a = vec!["run", p.to_str().unwrap(), "--out", o.to_str().unwrap()];
        for s in sets {
            a.extend(["--set", s]);
        }
        let r = common::run(&a);
        assert!(r.status.success(), "{}", common::stderr(&r));
        o
    };
    let a = run("a", &[]);
    let b = run("b", &["controller.observer.omega_n=20"]);
    let c = run("c", &["study.seed=5"]);
    let cmp = |x: &std::path::Path, y: &std::path::Path, out: &str| {
        let o = dir.path().join(out);
        let r = common::run(&[
            "compare",
            x.to_str().unwrap(),
            y.to_str().unwrap(),
            "--out",
            o.to_str().unwrap(),
        ]);
        assert!(r.status.success(), "{}", common::stderr(&r));
        o
    };
    let (da, db) = (diverged(&a), diverged(&b));
    let t = Paired {
        both: (0..60).filter(|j| da[j] && db[j]).count() as u64,
        first: (0..60).filter(|j| da[j] && !db[j]).count() as u64,
        second: (0..60).filter(|j| !da[j] && db[j]).count() as u64,
        neither: (0..60).filter(|j| !da[j] && !db[j]).count() as u64,
    };
    assert!(
        t.first + t.second > 0,
        "the designs differ on some plant: {t:?}"
    );
    let r = row(&cmp(&a, &b, "ab"));
    assert_eq!(r["paired"], "true");
    assert_eq!(r["a_only"], t.first.to_string());
    assert_eq!(r["b_only"], t.second.to_string());
    let p_value: f64 = r["mcnemar_p"].parse().unwrap();
    assert!((p_value - mcnemar_exact(t.first, t.second)).abs() < 1e-15);
    let (lo, hi) = t.newcombe(Z95);
    let got: f64 = r["p_fail_diff_lo"].parse().unwrap();
    assert!(
        (got + hi).abs() < 1e-15,
        "B − A's lower end is −(A − B)'s upper"
    );
    let got: f64 = r["p_fail_diff_hi"].parse().unwrap();
    assert!((got + lo).abs() < 1e-15);
    let md = std::fs::read_to_string(dir.path().join("ab").join("compare.md")).unwrap();
    assert!(
        md.contains(
            "B's study differs from A's in:\n\n- `controller.observer.omega_n`: 35.0 → 20.0"
        ),
        "{md}"
    );
    let r = row(&cmp(&a, &c, "ac"));
    assert_eq!(r["paired"], "false");
    let dc = diverged(&c);
    let (fa, fc) = (
        da.values().filter(|x| **x).count() as u64,
        dc.values().filter(|x| **x).count() as u64,
    );
    let (lo, hi) = newcombe_unpaired(fc, 60, fa, 60, Z95);
    assert_eq!(r["p_fail_diff_lo"], lo.to_string());
    assert_eq!(r["p_fail_diff_hi"], hi.to_string());
    assert_eq!(r["mcnemar_p"], "");
    let md = std::fs::read_to_string(dir.path().join("ac").join("compare.md")).unwrap();
    assert!(
        md.contains("independent (the seeds differ (4 and 5))"),
        "{md}"
    );
    // Different sweeps cannot be compared cell by cell.
    let d = run("d", &["sweep.\"controller.observer.omega_n\"=[20.0, 35.0]"]);
    let o = common::run(&["compare", a.to_str().unwrap(), d.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        common::stderr(&o).contains("[sweep] differs"),
        "{}",
        common::stderr(&o)
    );
}
