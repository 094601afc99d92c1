//! Per-instance margins by batched bracketing (`analysis::bracket`) on failure sets whose
//! first failure is known: a threshold, a window narrower and wider than the scan's step,
//! a push downwards, a run that fails at its own value, and one that never fails.

use mc_study::analysis::bracket::{Bracket, BracketConfig, Outcome, run_all};

/// Brackets of `starts` pushed to `end`, failing where `fails(x)`; their outcomes and the
/// rounds taken.
fn brackets(
    starts: &[f64],
    end: f64,
    c: BracketConfig,
    fails: impl Fn(f64) -> bool,
) -> (Vec<Bracket>, usize) {
    let mut b: Vec<Bracket> = starts.iter().map(|&s| Bracket::new(s, end)).collect();
    let rounds = run_all(&mut b, c, |asks| {
        asks.iter()
            .map(|a| a.iter().map(|&x| fails(x)).collect())
            .collect()
    });
    (b, rounds)
}

#[test]
fn a_threshold_is_bracketed_to_the_tolerance_in_the_rounds_said() {
    let c = BracketConfig {
        scan: 10,
        tol: 1e-4,
    };
    // Instances starting at different values: every bracket in the same rounds.
    let (b, rounds) = brackets(&[0.0, 0.1, 0.305], 1.0, c, |x| x > 0.37);
    assert_eq!(
        rounds,
        b.iter().map(|x| c.rounds(x.start, 1.0)).max().unwrap()
    );
    for x in &b {
        let Some(Outcome::Margin { pass, fail }) = x.outcome else {
            panic!("{x:?}")
        };
        assert!(pass <= 0.37 && fail > 0.37, "{x:?}");
        assert!(fail - pass <= 1e-4, "{x:?}");
        assert_eq!(x.runs, 11 + c.rounds(x.start, 1.0) - 1, "{x:?}");
    }
}

#[test]
fn the_first_failure_is_found_at_the_scans_resolution() {
    // Fails in [0.23, 0.26] and from 0.5 on.
    let fails = |x: f64| (0.23..=0.26).contains(&x) || x >= 0.5;
    let margin = |scan| {
        let c = BracketConfig { scan, tol: 1e-5 };
        let (b, _) = brackets(&[0.0], 1.0, c, fails);
        match b[0].outcome {
            Some(Outcome::Margin { fail, .. }) => fail,
            o => panic!("{o:?}"),
        }
    };
    // A step of 0.1 steps over the narrow window (0.2, 0.3 pass) and finds 0.5 ...
    assert!((margin(10) - 0.5).abs() < 1e-5);
    // ... a step of 0.025 lands in it (0.25) and bisects to its lower edge.
    assert!((margin(40) - 0.23).abs() < 1e-5);
}

#[test]
fn pushing_down_a_run_that_fails_at_once_and_one_that_never_fails() {
    let c = BracketConfig { scan: 8, tol: 1e-3 };
    let (b, _) = brackets(&[1.0], 0.0, c, |x| x < 0.6);
    let Some(Outcome::Margin { pass, fail }) = b[0].outcome else {
        panic!("{:?}", b[0])
    };
    assert!(pass >= 0.6 && fail < 0.6 && pass - fail <= 1e-3);
    let (b, rounds) = brackets(&[0.2, 0.9], 1.0, c, |x| x > 0.8);
    assert_eq!(b[1].outcome, Some(Outcome::FailsAtStart));
    assert_eq!(b[1].runs, 9, "the scan only");
    assert!(matches!(b[0].outcome, Some(Outcome::Margin { .. })));
    assert!(rounds > 1);
    let (b, rounds) = brackets(&[0.0], 1.0, c, |_| false);
    assert_eq!(
        (b[0].outcome, rounds, b[0].runs),
        (Some(Outcome::Beyond), 1, 9)
    );
}

/// On the model: the margin of the true delay that the batched bracket finds for each of
/// four drawn plants (adrc_predictor at ωn = 35 assuming 50 ms, pushed up from each plant's
/// own delay to 80 ms, 12 scan steps, 0.1 ms tolerance) is what a dense sweep of the same
/// plant's delay (0.2 ms steps) shows: the sweep's first divergence lies in the bracket's
/// final interval, or within one sweep step of it.
#[test]
fn the_bracket_finds_what_a_dense_sweep_of_the_instance_shows() {
    use mc_study::engine::Batch;
    use mc_study::run::Engine;
    use mc_study::study::P;
    let s = crate::common::study(
        r#"
[study]
name = "m"
seed = 2
samples = 4
controllers = ["adrc_predictor"]
[sim]
duration = 2.0
window = 1.0
[plant]
delay = 0.05
[controller]
assumed_delay = 0.05
observer = { omega_n = 35.0 }
[random]
"plant.delay" = { dist = "uniform", min = 0.045, max = 0.055 }
"plant.m2" = { dist = "uniform", min = 0.45, max = 0.75 }
"plant.ka" = { dist = "uniform", min = 0.9, max = 1.1 }
"#,
    );
    let kind = s.controllers[0];
    let engine = Engine::Cpu { threads: 0 };
    // Whether instance i's run diverges at true delay d (its other draws its own).
    let fails = |runs: &[(u64, f64)]| -> Vec<bool> {
        let specs = runs
            .iter()
            .map(|&(i, d)| {
                let mut p = s.instance_params(i);
                p.set(P::DELAY, d);
                s.spec_from(&p, i, kind)
            })
            .collect();
        let m = engine
            .run(&Batch::with_specs(&s, specs).unwrap(), &|_| {})
            .unwrap();
        m.iter().map(|m| m.diverged).collect()
    };
    let c = BracketConfig {
        scan: 12,
        tol: 1e-4,
    };
    let starts: Vec<f64> = (0..4).map(|i| s.instance_params(i).get(P::DELAY)).collect();
    let mut b: Vec<Bracket> = starts.iter().map(|&d| Bracket::new(d, 0.08)).collect();
    run_all(&mut b, c, |asks| {
        let flat: Vec<(u64, f64)> = asks
            .iter()
            .enumerate()
            .flat_map(|(i, a)| a.iter().map(move |&d| (i as u64, d)))
            .collect();
        let f = fails(&flat);
        let mut at = 0;
        asks.iter()
            .map(|a| {
                at += a.len();
                f[at - a.len()..at].to_vec()
            })
            .collect()
    });
    for (i, x) in b.iter().enumerate() {
        let step = 2e-4;
        let sweep: Vec<(u64, f64)> = (0..)
            .map(|j| x.start + step * j as f64)
            .take_while(|&d| d <= 0.08)
            .map(|d| (i as u64, d))
            .collect();
        let first = sweep
            .iter()
            .zip(fails(&sweep))
            .find(|(_, f)| *f)
            .map(|((_, d), _)| *d);
        eprintln!(
            "instance {i}: from {:.4} s: {:?}; dense sweep's first failure {first:?}",
            x.start, x.outcome
        );
        match (x.outcome, first) {
            (Some(Outcome::Margin { pass, fail }), Some(d)) => assert!(
                d >= pass - step && d <= fail + step,
                "instance {i}: bracket [{pass}, {fail}], sweep {d}"
            ),
            (Some(Outcome::Beyond), None) | (Some(Outcome::FailsAtStart), Some(_)) => {}
            (o, d) => panic!("instance {i}: bracket {o:?}, sweep {d:?}"),
        }
    }
}
