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

// The command, `mc-study margin`, end to end.

use crate::common;
use std::collections::HashMap;
use std::path::Path;

/// The rows of a CSV file as maps from column to cell.
fn rows(path: &Path) -> Vec<HashMap<String, String>> {
    let mut r = csv::Reader::from_path(path).unwrap();
    let h = r.headers().unwrap().clone();
    r.records()
        .map(|x| {
            let x = x.unwrap();
            h.iter()
                .zip(x.iter())
                .map(|(a, b)| (a.to_string(), b.to_string()))
                .collect()
        })
        .collect()
}

fn num(r: &HashMap<String, String>, k: &str) -> f64 {
    r[k].parse().unwrap_or_else(|_| panic!("{k} = {:?}", r[k]))
}

/// Runs `mc-study margin` on `text` with `args`, into `dir/<out>`; its folder.
fn margin(dir: &Path, text: &str, out: &str, args: &[&str]) -> std::path::PathBuf {
    let p = common::write(dir, &format!("{out}.toml"), text);
    let o = dir.join(out);
    let mut a = vec!["margin", p.to_str().unwrap(), "--out", o.to_str().unwrap()];
    a.extend_from_slice(args);
    let r = common::run(&a);
    assert!(r.status.success(), "{}", common::stderr(&r));
    o
}

/// The linear nominal plant (the double integrator, rigid, unsaturated): the bisected
/// delay margin of each side and controller equals the exact sampled-data margin that
/// `mc-study stability` computes. The command's own linear margin is that margin to the
/// tolerance; the simulated loop's divergence margin approaches it as the run grows
/// (a loop just past the boundary grows slowly): at 120 s within 0.25 ms, from 0.9 ms at
/// 8 s.
#[test]
fn the_linear_plants_margin_is_the_exact_sampled_data_margin() {
    let text = r#"
[study]
name = "di"
controllers = ["adrc_predictor", "pid_predictor"]
[sim]
duration = 120.0
[plant]
kind = "double_integrator"
transmission = "rigid"
delay = 0.05
umax = 1e6
[controller]
assumed_delay = 0.05
[margin]
key = "plant.delay"
direction = "both"
min = 0.0
max = 0.12
tolerance = 0.0001
"#;
    let dir = tempfile::tempdir().unwrap();
    let out = margin(dir.path(), text, "di", &[]);
    let s = common::study(text);
    let exact = mc_study::analysis::stability::cells::margins(&s, 0.2).unwrap();
    let h = 1e-4;
    let q = rows(&out.join("quantiles.csv"));
    let m = rows(&out.join("margins.csv"));
    for (ci, name) in ["adrc_predictor", "pid_predictor"].iter().enumerate() {
        let iv = exact[ci][0].expect("stable at 50 ms");
        for (side, want) in [("up", iv.hi as f64 * h), ("down", iv.lo as f64 * h)] {
            let lin = q
                .iter()
                .find(|r| r["controller"] == *name && r["side"] == side)
                .map(|r| num(r, "linear"))
                .unwrap();
            // The last stable plant step, and the bracket's pass within a tolerance of it.
            assert!(
                (lin - want).abs() <= 1e-4 + h / 2.0,
                "{name} {side}: linear {lin} against stability's {want}"
            );
            let r = m
                .iter()
                .find(|r| r["controller"] == *name && r["side"] == side)
                .unwrap();
            assert_eq!(r["outcome"], "margin");
            let sim = num(r, "tolerated");
            assert!(
                (sim - want).abs() <= 2.5e-4,
                "{name} {side}: simulated {sim} against the exact {want}"
            );
        }
    }
}

const DRAWN: &str = r#"
[study]
name = "d"
seed = 3
samples = 4
controllers = ["adrc_predictor"]
[sim]
duration = 2.0
[plant]
delay = 0.05
[controller]
assumed_delay = 0.05
[random]
"plant.alpha" = { dist = "uniform", min = 0.0, max = 0.002 }
"plant.m2" = { dist = "uniform", min = 0.45, max = 0.75 }
"plant.ka" = { dist = "uniform", min = 0.85, max = 1.15 }
"#;

/// An instance's margin is what a dense `mc-study run` sweep of the same instances over
/// the key shows (a sweep cell keeps each sample's plant): every swept delay from the own
/// value to the tolerated one passes, and the first failing swept delay lies within one
/// sweep step past the bracket's first failure.
#[test]
fn an_instances_margin_is_what_a_run_sweep_of_it_shows() {
    let dir = tempfile::tempdir().unwrap();
    let text = format!(
        "{DRAWN}[margin]\nkey = \"plant.delay\"\nmax = 0.09\nscan = 10\ntolerance = 0.0002\n"
    );
    let out = margin(dir.path(), &text, "m", &[]);
    let grid: Vec<f64> = (0..=80).map(|i| 0.05 + i as f64 * 0.0005).collect();
    let sweep = format!(
        "{DRAWN}[sweep]\n\"plant.delay\" = [{}]\n",
        grid.iter()
            .map(|x| format!("{x:.4}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let p = common::write(dir.path(), "sweep.toml", &sweep);
    let res = dir.path().join("sweep");
    let o = common::run(&["run", p.to_str().unwrap(), "--out", res.to_str().unwrap()]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let runs = rows(&res.join("instances.csv"));
    let mut seen = 0;
    for r in rows(&out.join("margins.csv")) {
        let sample = num(&r, "sample") as u64;
        let failed_at = |x: f64| {
            let row = runs
                .iter()
                .find(|q| {
                    (num(q, "plant.delay") - x).abs() < 1e-9 && num(q, "sample") as u64 == sample
                })
                .unwrap();
            row["diverged"] == "true"
        };
        assert_eq!(r["outcome"], "margin", "sample {sample}");
        let (tol, fail) = (num(&r, "tolerated"), num(&r, "fails_at"));
        for &x in grid.iter().filter(|&&x| x <= tol) {
            assert!(
                !failed_at(x),
                "sample {sample}: the sweep fails at {x} below {tol}"
            );
        }
        let first = grid.iter().copied().find(|&x| failed_at(x)).unwrap();
        assert!(
            first > tol && first <= fail + 0.0005 + 1e-9,
            "sample {sample}: the sweep first fails at {first}, the bracket at ({tol}, {fail}]"
        );
        seen += 1;
    }
    assert_eq!(seen, 4);
}

/// The same margins whatever the CPU engine's threads, and after an interrupted margin
/// study is resumed; a changed study is refused on resume.
#[test]
fn margins_are_identical_across_threads_and_after_a_resume() {
    use mc_study::run::cli::{Integrate, SearchArgs, StudyFile};
    use mc_study::run::search::Finished;
    use std::sync::atomic::{AtomicBool, Ordering};
    let dir = tempfile::tempdir().unwrap();
    let text = format!(
        "{DRAWN}[margin]\nkey = \"plant.ka\"\ndirection = \"both\"\nmin = 0.3\nmax = 3.0\nscan = 6\ntolerance = 0.005\n"
    );
    let study = common::write(dir.path(), "k.toml", &text);
    let args = |out: &str, threads: usize, resume: bool| SearchArgs {
        common: Integrate {
            file: StudyFile {
                study: study.clone(),
                sets: vec![],
            },
            out: Some(dir.path().join(out)),
            backend: mc_study::run::Backend::Cpu,
            adapter: None,
            threads,
            force: false,
            resume,
        },
    };
    let f = mc_study::run::margin::margin;
    f(&args("one", 1, false), &AtomicBool::new(false)).unwrap();
    f(&args("two", 2, false), &AtomicBool::new(false)).unwrap();
    let stop = AtomicBool::new(false);
    let state = dir.path().join("cut.partial").join("state.json");
    std::thread::scope(|sc| {
        sc.spawn(|| {
            while !state.exists() {
                std::thread::sleep(std::time::Duration::from_millis(2));
            }
            stop.store(true, Ordering::SeqCst);
        });
        let r = f(&args("cut", 2, false), &stop).unwrap();
        assert!(matches!(r, Finished::Interrupted), "not interrupted");
    });
    let mut changed = args("cut", 2, true);
    changed.common.file.sets.push("margin.max=2.5".into());
    let e = f(&changed, &AtomicBool::new(false)).err().unwrap();
    assert!(e.to_string().contains("the study differs"), "{e}");
    // A bracket's start edited within the format and checksum is found.
    let text_state = std::fs::read_to_string(&state).unwrap();
    let at = text_state.find("\"start\":").expect("a bracket") + 8;
    let len = text_state[at..].find(',').unwrap();
    let edited = format!("{}0.777{}", &text_state[..at], &text_state[at + len..]);
    std::fs::write(&state, &edited).unwrap();
    mc_study::run::search::reseal_state(&state).unwrap();
    let e = f(&args("cut", 2, true), &AtomicBool::new(false))
        .err()
        .unwrap();
    assert!(
        e.to_string().contains("is not a state of this study"),
        "{e}"
    );
    // So is a bracket's end moved off its scan's points and halvings, and a state whose
    // round count is rewound, each with its checksum recomputed.
    let v: serde_json::Value = serde_json::from_str(&text_state).unwrap();
    let open = v["body"]["brackets"]
        .as_array()
        .unwrap()
        .iter()
        .position(|b| b["outcome"].is_null() && !b["fail"].is_null())
        .expect("an open bracket after the first round");
    for edit in ["pass", "round"] {
        let mut w = v.clone();
        if edit == "pass" {
            let b = &mut w["body"]["brackets"][open];
            let x = b["pass"].as_f64().unwrap();
            b["pass"] = serde_json::json!(x + 1e-4);
        } else {
            w["round"] = serde_json::json!(0);
        }
        std::fs::write(&state, serde_json::to_vec(&w).unwrap()).unwrap();
        mc_study::run::search::reseal_state(&state).unwrap();
        let e = f(&args("cut", 2, true), &AtomicBool::new(false))
            .err()
            .unwrap();
        assert!(
            e.to_string().contains("is not a state of this study"),
            "{edit}: {e}"
        );
    }
    std::fs::write(&state, &text_state).unwrap();
    f(&args("cut", 2, true), &AtomicBool::new(false)).unwrap();
    for file in ["margins.csv", "quantiles.csv", "margin.md"] {
        let a = std::fs::read_to_string(dir.path().join("one").join(file)).unwrap();
        for other in ["two", "cut"] {
            let b = std::fs::read_to_string(dir.path().join(other).join(file)).unwrap();
            // margin.md's speed line differs; everything else must not.
            let strip = |t: &str| -> String {
                t.lines()
                    .filter(|l| !l.contains("runs/s"))
                    .collect::<Vec<_>>()
                    .join("\n")
            };
            assert_eq!(strip(&a), strip(&b), "{file}: {other} differs");
        }
    }
}

/// What `mc-study margin` cannot do is refused with the file, line and key, and what
/// would be valid.
#[test]
fn margin_refuses_what_it_cannot_do() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&str, &str, &[&str]); 9] = [
        (
            "[margin]\nkey = \"plant.delay\"\nmax = 0.1\ntolerance = 1e-16\n",
            "a tolerance finer than floating point resolves",
            &["margin.tolerance", "finer than a billionth", "sim.h"],
        ),
        (
            "[margin]\nkey = \"plant.delay\"\ndirection = \"both\"\nmin = 0.04\nmax = 0.2\ntolerance = 0.02\n",
            "a tolerance wider than the narrower side",
            &[
                "margin.tolerance",
                "not narrower than the range pushed over",
            ],
        ),
        ("", "no [margin]", &["has none", "[margin]"]),
        (
            "[margin]\nkey = \"plant.dealy\"\nmax = 0.1\n",
            "misspelt key",
            &["margin.key", "did you mean `plant.delay`"],
        ),
        (
            "[margin]\nkey = \"plant.delay\"\nmax = 0.04\n",
            "max below the own value",
            &["margin.max", "not above every instance's own value", "0.05"],
        ),
        (
            "[margin]\nkey = \"plant.ka\"\nmax = 1.1\n",
            "max within the draw",
            &["margin.max", "1.15", "its draw"],
        ),
        (
            "[margin]\nkey = \"plant.delay\"\n",
            "no max",
            &["margin.max", "missing"],
        ),
        (
            "[margin]\nkey = \"plant.delay\"\nmax = 0.1\nmin = 0.01\n",
            "min while pushing up",
            &["margin.min", "remove it"],
        ),
        (
            "[margin]\nkey = \"sim.h\"\nmax = 0.1\n",
            "a key that cannot be swept",
            &["margin.key", "not a key mc-study margin can push"],
        ),
    ];
    for (i, (extra, what, want)) in cases.iter().enumerate() {
        let p = common::write(
            dir.path(),
            &format!("c{i}.toml"),
            &format!("{DRAWN}{extra}"),
        );
        let o = common::run(&[
            "margin",
            p.to_str().unwrap(),
            "--out",
            dir.path().join(format!("o{i}")).to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2), "{what}");
        let e = common::stderr(&o);
        for w in *want {
            assert!(e.contains(w), "{what}: {w:?} not in {e}");
        }
        assert!(
            !dir.path().join(format!("o{i}")).exists(),
            "{what}: left a folder"
        );
    }
    // Both joints pushed to one value while one joint is drawn on its own.
    let p = common::write(
        dir.path(),
        "j.toml",
        "[study]\nname = \"j\"\n[random]\n\"plant.ka.1\" = { dist = \"uniform\", min = 0.9, max = 1.1 }\n[margin]\nkey = \"plant.ka\"\nmax = 2.0\n",
    );
    let o = common::run(&["validate", p.to_str().unwrap()]);
    let e = common::stderr(&o);
    assert!(
        e.contains("plant.ka.1") && e.contains("push one joint"),
        "{e}"
    );
}

/// The committed `results/reference/delay_margin.margin` is what the tool writes now: each
/// instance's margin depends on that instance alone, so the first 10 samples' rows of a run
/// of 10 samples are the committed rows of those samples, byte for byte; its page says
/// what each controller tolerates beside the nominal linear loop, and its HTML page holds
/// the charts inline.
#[test]
fn delay_margin_reference_is_what_the_tool_writes_now() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("dm");
    let o = common::run(&[
        "margin",
        "studies/delay_margin.toml",
        "--set",
        "study.samples=10",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let committed =
        std::fs::read_to_string("results/reference/delay_margin.margin/margins.csv").unwrap();
    let mut lines = committed.lines();
    let head = lines.next().unwrap();
    let sample = head.split(',').position(|c| c == "sample").unwrap();
    let want: Vec<&str> = std::iter::once(head)
        .chain(lines.filter(|l| l.split(',').nth(sample).unwrap().parse::<u64>().unwrap() < 10))
        .collect();
    let got = std::fs::read_to_string(out.join("margins.csv")).unwrap();
    assert_eq!(
        got.lines().collect::<Vec<_>>(),
        want,
        "results/reference/delay_margin.margin/margins.csv differs from what `mc-study margin` writes now: refresh it with `mc-study margin studies/delay_margin.toml --out results/reference/delay_margin.margin --force`"
    );
    let md = std::fs::read_to_string(out.join("margin.md")).unwrap();
    assert!(
        md.contains(
            "- **adrc_predictor**, pushed up: 90 % of the plants tolerate a true delay up to "
        ) && md.contains("with the assumed 50 ms")
            && md.contains("the nominal linear loop: 57."),
        "{md}"
    );
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.matches("<figure class=\"chart\"><svg").count() == 2,
        "two charts inline"
    );
}

/// The claims of the margins' statistics, measured: over repeated samples of a known
/// distribution (with a tenth of the instances failing at their own value and a tenth
/// beyond the range, as infinite values), each quantile's interval covers the true
/// quantile in at least 95 % of the samples, and the DKW band holds the whole true CDF in
/// at least 95 %; the table is docs/margin.md's.
#[test]
fn margin_quantile_intervals_and_the_dkw_band_cover_as_claimed() {
    use mc_study::analysis::tolerated::{PROBS, Summary, dkw_epsilon};
    use mc_study::study::settings::Side;
    // T: −∞ with probability 0.1, +∞ with 0.1, else uniform on (0, 1); its quantile p.
    let truth = |p: f64| {
        if p <= 0.1 {
            f64::NEG_INFINITY
        } else if p > 0.9 {
            f64::INFINITY
        } else {
            (p - 0.1) / 0.8
        }
    };
    let cdf = |x: f64| 0.1 + 0.8 * x.clamp(0.0, 1.0);
    let reps = 2000;
    for n in [20usize, 100, 1000] {
        let mut cover = vec![0usize; PROBS.len()];
        let mut band = 0;
        for r in 0..reps {
            let outcomes: Vec<Outcome> = (0..n)
                .map(|i| {
                    let u = mc_study::rng::uniform2(7, (r * n + i) as u64, 1, 0)[0];
                    if u < 0.1 {
                        Outcome::FailsAtStart
                    } else if u >= 0.9 {
                        Outcome::Beyond
                    } else {
                        let x = (u - 0.1) / 0.8;
                        Outcome::Margin { pass: x, fail: x }
                    }
                })
                .collect();
            let sm = Summary::of(&outcomes, Side::Up);
            for (k, q) in sm.quantiles.iter().enumerate() {
                let t = truth(q.p);
                if q.lo <= t && t <= q.hi {
                    cover[k] += 1;
                }
            }
            // The largest distance of the empirical CDF from the true one (on both sides
            // of every jump), against the band.
            let eps = dkw_epsilon(n, 0.95);
            let finite: Vec<f64> = sm
                .sorted
                .iter()
                .copied()
                .filter(|x| x.is_finite())
                .collect();
            let below = sm.fails_at_start;
            let mut worst = (below as f64 / n as f64 - cdf(0.0)).abs();
            for (j, &x) in finite.iter().enumerate() {
                let before = (below + j) as f64 / n as f64;
                let after = (below + j + 1) as f64 / n as f64;
                worst = worst
                    .max((before - cdf(x)).abs())
                    .max((after - cdf(x)).abs());
            }
            if worst <= eps {
                band += 1;
            }
        }
        let rates: Vec<String> = cover
            .iter()
            .map(|&c| format!("{:.3}", c as f64 / reps as f64))
            .collect();
        println!(
            "n = {n}: quantile intervals' coverage at p = {PROBS:?}: {}; DKW band {:.3}",
            rates.join(", "),
            band as f64 / reps as f64
        );
        // 95 % less three binomial standard errors of `reps` samples.
        let floor = 0.95 - 3.0 * (0.95f64 * 0.05 / reps as f64).sqrt();
        for (k, &c) in cover.iter().enumerate() {
            assert!(
                c as f64 / reps as f64 >= floor,
                "n = {n}, p = {}: {c}",
                PROBS[k]
            );
        }
        assert!(band as f64 / reps as f64 >= floor, "n = {n}: DKW {band}");
    }
}

/// A tolerance below the spacing of floating-point numbers near the margin still ends:
/// the bracket closes once its midpoint is one of its ends.
#[test]
fn a_tolerance_finer_than_floating_point_still_ends() {
    let c = BracketConfig { scan: 4, tol: 0.0 };
    let (b, rounds) = brackets(&[1.0], 3.0, c, |x| x >= 2.345678);
    assert!(rounds < 70, "{rounds} rounds");
    match b[0].outcome {
        Some(Outcome::Margin { pass, fail }) => {
            assert!(pass < 2.345678 && fail >= 2.345678 && (fail - pass) <= 4.0 * f64::EPSILON)
        }
        o => panic!("{o:?}"),
    }
}
