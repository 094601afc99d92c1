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
                .all(|w| w[1].best_so_far.rank(&w[0].best_so_far).is_ge())
        );
        assert_eq!(h.last().unwrap().best_so_far, s);
    }
}

/// A linear objective increasing towards one corner: the maximiser is a vertex, which the
/// first generation's design holds (all 32 vertices fit in a generation of 100), exactly.
#[test]
fn cmaes_finds_a_corner_maximiser_exactly() {
    let w = [1.0, -2.0, 0.5, -0.1, 3.0];
    let corner = [1.0, 0.0, 1.0, 0.0, 1.0];
    let es = search::maximise(5, SearchConfig::new(100, 3), 7, |pts| {
        pts.iter()
            .map(|p| Score::bounded(p.iter().zip(&w).map(|(x, a)| x * a).sum()))
            .collect()
    });
    assert_eq!(es.best.unwrap().0, corner);
}

/// A maximiser on a face of the box, neither a vertex nor inside: two coordinates at the
/// faces (linear terms), three inside (a coupled quadratic). With 20 candidates a
/// generation the first holds only some vertices, so the strategy must walk there: to
/// within 1 % of the box from each of five seeds.
#[test]
fn cmaes_finds_a_maximiser_on_a_face() {
    let want = [0.3, 0.7, 1.0, 0.0, 0.55];
    let f = |x: &[f64]| {
        let (a, b, c) = (x[0] - 0.3, x[1] - 0.7, x[4] - 0.55);
        -(20.0 * a * a + 5.0 * b * b + 10.0 * c * c + 8.0 * a * b) + 0.5 * x[2] - 0.3 * x[3]
    };
    for seed in 0..5 {
        let es = search::maximise(5, SearchConfig::new(20, 40), seed, |pts| {
            pts.iter().map(|p| Score::bounded(f(p))).collect()
        });
        let (x, _) = es.best.unwrap();
        assert!(dist(&x, &want) < 0.01, "seed {seed}: {x:?}");
    }
}

/// A narrow interior peak that no vertex and few design points come near (like the
/// backlash gap's ub on the model): f = 1.5 exp(−((x0 − 0.3)/0.05)²) + 0.5 x1 − 0.1 x2, whose
/// vertices give at most 0.5 and whose maximum 2.0 lies at (0.3, 1, 0). The scan of
/// generation 1 reaches the peak's flank and CMA-ES (restarted as it stalls) climbs it: to
/// within 0.1 of the maximum from each of five seeds (the weak slope of x2 is what is left),
/// and the history says which phase found what.
#[test]
fn the_search_finds_a_narrow_interior_peak_that_vertices_miss() {
    use mc_study::analysis::search::Phase;
    let f = |x: &[f64]| 1.5 * (-((x[0] - 0.3) / 0.05).powi(2)).exp() + 0.5 * x[1] - 0.1 * x[2];
    let mut missed = 0;
    for seed in 0..5 {
        let es = search::maximise(3, SearchConfig::new(12, 15), seed, |pts| {
            pts.iter().map(|p| Score::bounded(f(p))).collect()
        });
        let (x, sc) = es.best.clone().unwrap();
        assert!(sc.value > 1.9, "seed {seed}: {sc:?} at {x:?}");
        let phases: Vec<Phase> = es.history.iter().map(|h| h.phase).collect();
        assert_eq!(phases[0], Phase::Design);
        assert_eq!(phases[1], Phase::Scan);
        assert_eq!(phases[14], Phase::LocalScan);
        assert!(phases[2..14].iter().all(|&p| p == Phase::Cmaes));
        missed += usize::from(es.history[0].best_so_far.value < 1.0);
    }
    // The design alone mostly stays far below the peak.
    assert!(
        missed >= 3,
        "the design came near the peak in {} of 5 seeds",
        5 - missed
    );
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
    assert!(late.rank(&b).is_gt());
    assert!(early.rank(&late).is_gt());
    assert!(b.rank(&Score::bounded(f64::NAN)).is_gt());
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

/// The combined estimate of R = 8 independent subset simulations (500 and 1000 runs per
/// level) on the linear limit state of 6 dimensions at P = Φ(−β) ≈ 1e-3, 1e-5 and 1e-7:
/// over 100 independent studies per case, its 95 % interval (from the repetitions' spread)
/// holds the exact P in at least 88 % of them (over 200 studies it held in 91.5 to 96.5 %).
/// Prints the table docs/statistics.md publishes, with the bias (subset simulation's is
/// O(1/n), upwards here) and the CoV of one repetition seen against Au and Beck's.
#[test]
fn repeated_subset_simulations_give_intervals_that_hold_on_a_linear_limit_state() {
    let a = [1.0, -0.5, 2.0, 0.3, -1.2, 0.7];
    let na = a.iter().map(|x| x * x).sum::<f64>().sqrt();
    let phi = Normal::new(0.0, 1.0).unwrap();
    let (reps, studies) = (8u64, 100u64);
    for (n, beta) in [500, 1000]
        .into_iter()
        .flat_map(|n| [3.0902, 4.2649, 5.1993].map(|b| (n, b)))
    {
        let cfg = SusConfig {
            n,
            p0: 0.1,
            max_levels: 10,
        };
        let truth = phi.cdf(-beta);
        let (mut covered, mut est, mut covs, mut one, mut stated) =
            (0, vec![], vec![], vec![], vec![]);
        for study in 0..studies {
            let r: Vec<_> = (0..reps)
                .map(|rep| {
                    subset::estimate(6, cfg, 77 + study * reps + rep, |pts| {
                        pts.iter()
                            .map(|x| x.iter().zip(&a).map(|(x, a)| x * a).sum::<f64>() / na / beta)
                            .collect()
                    })
                })
                .collect();
            let c = subset::combine(&r, cfg.n);
            assert_eq!(c.basis, subset::Basis::Spread);
            covered += usize::from(c.lo <= truth && truth <= c.hi);
            est.push(c.p);
            covs.push(c.cov);
            one.push(c.cov_one);
            stated.push(c.cov_stated);
        }
        let ns = studies as f64;
        let mean = est.iter().sum::<f64>() / ns;
        let seen = (est.iter().map(|p| (p - truth).powi(2)).sum::<f64>() / ns).sqrt() / truth;
        let said = (covs.iter().map(|c| c * c).sum::<f64>() / ns).sqrt();
        let one = one.iter().sum::<f64>() / ns;
        let stated = stated.iter().sum::<f64>() / ns;
        eprintln!(
            "n = {n}, β = {beta}: P = {truth:.3e}; mean of {studies} combined estimates {mean:.3e}; CoV of the combined estimate: seen {seen:.3}, stated {said:.3}; one repetition: spread {one:.3}, Au–Beck {stated:.3}; interval holds P in {covered}/{studies}"
        );
        assert!(
            covered as f64 >= 0.88 * ns,
            "β = {beta}: coverage {covered}/{studies}"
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

// ---- On the model ----

use std::collections::HashMap;
use std::path::Path;

use crate::common;

/// A study whose worst case is not at the centre: a true delay off the assumed one, light
/// and heavy payloads, actuator gain, backlash and friction (six keys: more vertices than a
/// generation holds); 2 s runs.
const MODEL: &str = r#"
[study]
name = "worst"
seed = 11
controllers = ["adrc_predictor", "pid_predictor"]
[sim]
duration = 2.0
window = 1.0
[plant]
delay = 0.05
[controller]
assumed_delay = 0.05
observer = { omega_n = 20.0 }
[random]
"plant.delay" = { dist = "uniform", min = 0.042, max = 0.058 }
"plant.alpha" = { dist = "uniform", min = 0.0, max = 0.003 }
"plant.m2" = { dist = "normal", mean = 0.6, std = 0.05, min = 0.45, max = 0.75 }
"plant.ka" = { dist = "uniform", min = 0.85, max = 1.15 }
"plant.fc" = { dist = "uniform", min = 0.025, max = 0.075 }
"plant.b" = { dist = "uniform", min = 0.025, max = 0.075 }
[search]
population = 20
generations = 10
"#;

fn rows(path: &Path) -> Vec<HashMap<String, String>> {
    let mut rd = csv::Reader::from_path(path).unwrap();
    let h = rd.headers().unwrap().clone();
    rd.records()
        .map(|r| {
            let r = r.unwrap();
            h.iter()
                .zip(r.iter())
                .map(|(a, b)| (a.to_string(), b.to_string()))
                .collect()
        })
        .collect()
}

/// A row's score for `ub`: divergence first (earlier worse), then `ub`.
fn row_score(r: &HashMap<String, String>) -> Score {
    if r["diverged"] == "true" {
        Score {
            diverged: true,
            value: 2.0 - r["diverged_at"].parse::<f64>().unwrap(),
        }
    } else {
        Score::bounded(r["ub"].parse().unwrap())
    }
}

/// With 200 runs per controller, the search finds a run at least as bad as the worst of
/// 2000 runs of plain sampling (`mc-study run` with ten times the samples), for both
/// controllers and three seeds; its plain-sampling column is `run`'s first 200 samples, and
/// its replay command gives the same metrics, value for value.
#[test]
fn search_beats_plain_sampling_with_a_tenth_of_the_runs_and_replays_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let study = common::write(dir.path(), "worst.toml", MODEL);
    for seed in [11, 12, 13] {
        let seed_set = format!("study.seed={seed}");
        let out = dir.path().join(format!("worst{seed}.search"));
        let o = common::run(&[
            "search",
            study.to_str().unwrap(),
            "--set",
            &seed_set,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", common::stderr(&o));
        let found = rows(&out.join("worst.csv"));
        assert_eq!(found.len(), 2);
        let run_out = dir.path().join(format!("plain{seed}"));
        let o = common::run(&[
            "run",
            study.to_str().unwrap(),
            "--set",
            &seed_set,
            "--set",
            "study.samples=2000",
            "--out",
            run_out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", common::stderr(&o));
        let plain = rows(&run_out.join("instances.csv"));
        for f in &found {
            let c = &f["controller"];
            assert_eq!(f["runs"], "200");
            let worst_plain = plain
                .iter()
                .filter(|r| &r["controller"] == c)
                .map(row_score)
                .max_by(|a, b| a.rank(b))
                .unwrap();
            let s = row_score(f);
            eprintln!(
                "seed {seed}, {c}: search {s:?} in 200 runs (generation {}), plain sampling {worst_plain:?} in 2000",
                f["generation"]
            );
            assert!(
                s.rank(&worst_plain).is_ge(),
                "seed {seed}, {c}: the search's worst {s:?} is milder than plain sampling's {worst_plain:?}"
            );
            // The 200 runs of plain sampling the search compared itself with are the first
            // 200 samples of `run`.
            let first = plain
                .iter()
                .filter(|r| &r["controller"] == c && r["sample"].parse::<u64>().unwrap() < 200)
                .map(row_score)
                .max_by(|a, b| a.rank(b))
                .unwrap();
            let pv = &f["plain_value"];
            if first.diverged {
                assert_eq!(pv, "");
            } else {
                assert_eq!(pv.parse::<f64>().unwrap(), first.value);
            }
            if seed != 11 {
                continue;
            }
            common::assert_replay(&f["replay"], |name| f[name].clone());
        }
    }
}

/// Interrupted after its first rounds and resumed, `search` and `rare` write the very
/// tables an uninterrupted command does (the saved state holds NaN and infinities: a
/// level 0's threshold, a generation with no bounded run); a resume of a changed study is
/// refused.
#[test]
fn search_and_rare_resume_to_identical_results() {
    use mc_study::run::cli::{Integrate, SearchArgs, StudyFile};
    use mc_study::run::search::{self as cmd, Finished};
    use std::sync::atomic::{AtomicBool, Ordering};
    let dir = tempfile::tempdir().unwrap();
    let study = common::write(dir.path(), "worst.toml", MODEL);
    type Cmd = fn(&SearchArgs, &AtomicBool) -> anyhow::Result<Finished>;
    let cases: [(&str, Cmd, &[&str]); 2] = [
        (
            "search",
            cmd::search,
            &["worst.csv", "generations.csv", "worst-adrc_predictor.csv"],
        ),
        ("rare", cmd::rare, &["rare.csv", "levels.csv"]),
    ];
    for (name, f, files) in cases {
        let args = |out: &str, resume: bool| SearchArgs {
            common: Integrate {
                file: StudyFile {
                    study: study.clone(),
                    sets: vec![
                        "search.generations=5".into(),
                        "rare.runs=100".into(),
                        "rare.max_levels=2".into(),
                        "rare.repetitions=3".into(),
                    ],
                },
                out: Some(dir.path().join(format!("{name}-{out}"))),
                backend: mc_study::run::Backend::Cpu,
                adapter: None,
                threads: 0,
                force: false,
                resume,
            },
        };
        f(&args("whole", false), &AtomicBool::new(false)).unwrap();
        // Stop once the state of a round is saved.
        let stop = AtomicBool::new(false);
        let state = dir
            .path()
            .join(format!("{name}-cut.partial"))
            .join("state.json");
        std::thread::scope(|sc| {
            sc.spawn(|| {
                while !state.exists() {
                    std::thread::sleep(std::time::Duration::from_millis(2));
                }
                stop.store(true, Ordering::SeqCst);
            });
            let r = f(&args("cut", false), &stop).unwrap();
            assert!(
                matches!(r, Finished::Interrupted),
                "{name} was not interrupted"
            );
        });
        assert!(!dir.path().join(format!("{name}-cut")).exists());
        let mut changed = args("cut", true);
        changed.common.file.sets.push("study.seed=12".into());
        let e = f(&changed, &AtomicBool::new(false)).err().unwrap();
        assert!(e.to_string().contains("the study differs"), "{e}");
        f(&args("cut", true), &AtomicBool::new(false)).unwrap();
        assert!(!dir.path().join(format!("{name}-cut.partial")).exists());
        for file in files {
            let a = std::fs::read(dir.path().join(format!("{name}-whole")).join(file)).unwrap();
            let b = std::fs::read(dir.path().join(format!("{name}-cut")).join(file)).unwrap();
            assert!(a == b, "{name}: {file} differs after the resume");
        }
    }
}

/// On the model where divergence has a probability near 1e-2, `rare` (4 repetitions of
/// 500 runs per level) agrees with 8000 runs of plain Monte Carlo (`mc-study run`): its 95 %
/// interval overlaps plain Monte Carlo's Clopper–Pearson interval, for three seeds.
#[test]
fn subset_simulation_agrees_with_plain_monte_carlo_near_1e_2() {
    let text = r#"
[study]
name = "p"
seed = 5
controllers = ["adrc_predictor"]
[sim]
duration = 2.0
window = 1.0
[plant]
delay = 0.05
[controller]
assumed_delay = 0.05
observer = { omega_n = 20.0 }
[random]
"plant.delay" = { dist = "normal", mean = 0.05, std = 0.0055 }
"plant.m2" = { dist = "uniform", min = 0.45, max = 0.75 }
"plant.ka" = { dist = "uniform", min = 0.85, max = 1.15 }
[rare]
runs = 500
repetitions = 4
"#;
    let dir = tempfile::tempdir().unwrap();
    let study = common::write(dir.path(), "p.toml", text);
    let out = dir.path().join("mc");
    let o = common::run(&[
        "run",
        study.to_str().unwrap(),
        "--set",
        "study.samples=8000",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let mc = rows(&out.join("instances.csv"));
    let k = mc.iter().filter(|r| r["diverged"] == "true").count() as u64;
    let (lo, hi) = mc_study::analysis::stats::clopper_pearson(k, mc.len() as u64, 0.95);
    for seed in [1, 2, 3] {
        let rare = dir.path().join(format!("rare{seed}"));
        let o = common::run(&[
            "rare",
            study.to_str().unwrap(),
            "--set",
            &format!("study.seed={seed}"),
            "--out",
            rare.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", common::stderr(&o));
        let r = &rows(&rare.join("rare.csv"))[0];
        let f = |k: &str| -> f64 { r[k].parse().unwrap() };
        let (p, cov, runs, p_lo, p_hi) = (f("p_fail"), f("cov"), f("runs"), f("p_lo"), f("p_hi"));
        eprintln!(
            "seed {seed}: subset simulation {p:.4} [{p_lo:.4}, {p_hi:.4}] (CoV {cov:.2}, {runs} runs); plain MC {k}/{} = {:.4} [{lo:.4}, {hi:.4}]",
            mc.len(),
            k as f64 / mc.len() as f64
        );
        assert!(r["reached"] == "4" && r["basis"] == "spread" && runs < 4.0 * 1500.0);
        assert!(
            p_lo <= hi && p_hi >= lo,
            "seed {seed}: [{p_lo}, {p_hi}] against [{lo}, {hi}]"
        );
    }
}

/// The committed `results/reference/worst_case.search` and `.rare` are what the tool writes now:
/// their tables byte for byte (the reports carry the wall time, so they are not compared).
///
/// A golden test, and the suite's slowest (about 38 s of one search and one rare on this
/// 2-core machine), kept on purpose: docs/search.md quotes these folders'
/// numbers, and the correctness of the methods is checked elsewhere against known answers
/// (the tests above: analytic problems, and the model against plain Monte Carlo);
/// this one catches any change to what the shipped study returns, which those cannot.
#[test]
fn worst_case_references_are_what_the_tool_writes_now() {
    let dir = tempfile::tempdir().unwrap();
    for (cmd, files) in [
        (
            "search",
            &[
                "worst.csv",
                "generations.csv",
                "worst-adrc_predictor.csv",
                "worst-adrc.csv",
                "worst-pid_predictor.csv",
            ][..],
        ),
        ("rare", &["rare.csv", "levels.csv"][..]),
    ] {
        let out = dir.path().join(cmd);
        let o = common::run(&[
            cmd,
            "studies/worst_case.toml",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", common::stderr(&o));
        for f in files {
            let want =
                std::fs::read(Path::new(&format!("results/reference/worst_case.{cmd}")).join(f))
                    .unwrap();
            let got = std::fs::read(out.join(f)).unwrap();
            assert!(
                want == got,
                "results/reference/worst_case.{cmd}/{f} differs from what `mc-study {cmd}` writes now: refresh it with `mc-study {cmd} studies/worst_case.toml --out results/reference/worst_case.{cmd} --force`"
            );
        }
    }
}

/// What the commands refuse: a study with nothing drawn, a resume with nothing saved.
#[test]
fn search_and_rare_refuse_what_they_cannot_do() {
    let dir = tempfile::tempdir().unwrap();
    let p = common::write(
        dir.path(),
        "n.toml",
        "[study]\nname = \"n\"\n[sim]\nduration = 0.1\n",
    );
    for cmd in ["search", "rare"] {
        let o = common::run(&[cmd, p.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2));
        assert!(
            common::stderr(&o).contains("this study draws none: add a [random] table"),
            "{}",
            common::stderr(&o)
        );
    }
    let q = common::write(
        dir.path(),
        "q.toml",
        "[study]\nname = \"q\"\n[sim]\nduration = 0.1\n[random]\n\"plant.m2\" = { dist = \"uniform\", min = 0.5, max = 0.7 }\n",
    );
    let out = dir.path().join("q.search");
    let o = common::run(&[
        "search",
        q.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--resume",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        common::stderr(&o).contains("there is no saved state"),
        "{}",
        common::stderr(&o)
    );
    assert!(!out.exists());
}
