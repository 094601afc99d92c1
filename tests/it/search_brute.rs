//! The worst-case search against brute force on the model: problems whose worst case a dense
//! grid of the box finds (the shipped `studies/worst_case.toml` problems and three of our
//! own, one where the backlash gap makes the objective non-monotone), and the search's
//! worst at the shipped budget and at ten times it. The full table (`--ignored`) is the one
//! docs/search.md publishes; the suite runs its cheapest problem and checks the claim there.

use mc_study::analysis::search::{self as cma, Cmaes, Score, SearchConfig};
use mc_study::engine::Batch;
use mc_study::run::Engine;
use mc_study::study::{P, Study};

use crate::common::study;

/// One search problem: a study, the controller (index) and cell searched.
struct Problem {
    name: &'static str,
    text: String,
    controller: usize,
    cell: u64,
}

/// The scores of the points `xs` of the unit box (the study's search box) for `p`.
fn evaluate(s: &Study, p: &Problem, xs: &[Vec<f64>]) -> Vec<Score> {
    let bx = s.search_box();
    let kind = s.controllers[p.controller];
    let set = s.search_settings();
    let (t_end, e_fail) = (s.nominal.get(P::DURATION), s.nominal.get(P::E_FAIL));
    let engine = Engine::Cpu { threads: 0 };
    let mut out = Vec::with_capacity(xs.len());
    for chunk in xs.chunks(4096) {
        let specs = chunk
            .iter()
            .map(|x| {
                let v = mc_study::run::search::box_values(&bx, x);
                s.spec_from(&s.params_at(p.cell, &v), 0, kind)
            })
            .collect();
        let m = engine
            .run(&Batch::with_specs(s, specs).unwrap(), &|_| {})
            .unwrap();
        out.extend(
            m.iter()
                .map(|m| cma::score(set.objective, m, t_end, e_fail)),
        );
    }
    out
}

/// The `m^k` points of a regular grid of the unit box, its vertices included.
fn grid(k: usize, m: usize) -> Vec<Vec<f64>> {
    (0..m.pow(k as u32))
        .map(|mut i| {
            (0..k)
                .map(|_| {
                    let j = i % m;
                    i /= m;
                    j as f64 / (m - 1) as f64
                })
                .collect()
        })
        .collect()
}

fn best(sc: &[Score]) -> Score {
    *sc.iter().max_by(|a, b| a.rank(b)).expect("scores")
}

/// A score as the table prints it: `ub 0.5162` or `div 1.083 s`.
fn text(s: &Score, t_end: f64) -> String {
    if s.diverged {
        format!("div {:.4} s", t_end - s.value)
    } else {
        format!("ub {:.4}", s.value)
    }
}

/// How far `found` falls short of `truth`: 0 where as bad or worse, else the relative
/// shortfall of ub, or of how early it diverges (1 where it did not diverge and truth does).
fn shortfall(found: &Score, truth: &Score, t_end: f64) -> f64 {
    match (found.diverged, truth.diverged) {
        _ if !truth.rank(found).is_gt() => 0.0,
        (false, true) => 1.0,
        (true, true) => ((t_end - found.value) - (t_end - truth.value)) / (t_end - truth.value),
        _ => (truth.value - found.value) / truth.value,
    }
}

/// One search of `p` with `population × generations` runs from `seed`.
fn search(s: &Study, p: &Problem, population: usize, generations: usize, seed: u64) -> Cmaes {
    let k = s.random.len();
    cma::maximise(k, SearchConfig::new(population, generations), seed, |xs| {
        evaluate(s, p, xs)
    })
}

fn worst_case(controller: usize, cell: u64) -> Problem {
    // The shipped study, its normal payload replaced by a uniform one on the same box (the
    // search only sees the box).
    let text = std::fs::read_to_string("studies/worst_case.toml")
        .unwrap()
        .replace(
            r#""plant.m2" = { dist = "normal", mean = 0.6, std = 0.05, min = 0.45, max = 0.75 }"#,
            r#""plant.m2" = { dist = "uniform", min = 0.45, max = 0.75 }"#,
        );
    Problem {
        name: [
            "worst_case adrc_predictor",
            "worst_case adrc",
            "worst_case pid_predictor",
        ][controller],
        text,
        controller,
        cell,
    }
}

/// Our own problems, 2 s runs: the backlash gap and Coulomb friction for the predictor
/// ADRC at ωn = 20 (ub non-monotone in the gap); delay, payload and actuator gain for the
/// predictor PID; delay, viscous friction and actuator gain for the predictor ADRC at
/// ωn = 30, assuming 50 ms (failures inside the box).
fn own(i: usize) -> Problem {
    let head = r#"
[study]
name = "brute"
seed = 3
controllers = ["adrc_predictor", "pid_predictor"]
[sim]
duration = 2.0
window = 1.0
[reference]
kind = "circle"
[plant]
transmission = "backlash"
delay = 0.05
[controller]
assumed_delay = 0.05
"#;
    let (name, body, controller) = [
        (
            "backlash × Coulomb, adrc_predictor ωn = 20",
            r#"observer = { omega_n = 20.0 }
[random]
"plant.alpha" = { dist = "uniform", min = 0.0, max = 0.003 }
"plant.fc" = { dist = "uniform", min = 0.025, max = 0.075 }
"#,
            0,
        ),
        (
            "delay × payload × gain, pid_predictor",
            r#"[random]
"plant.delay" = { dist = "uniform", min = 0.04, max = 0.06 }
"plant.m2" = { dist = "uniform", min = 0.45, max = 0.75 }
"plant.ka" = { dist = "uniform", min = 0.85, max = 1.15 }
"#,
            1,
        ),
        (
            "delay × viscous × gain, adrc_predictor ωn = 30",
            r#"observer = { omega_n = 30.0 }
[random]
"plant.delay" = { dist = "uniform", min = 0.045, max = 0.055 }
"plant.b" = { dist = "uniform", min = 0.025, max = 0.075 }
"plant.ka" = { dist = "uniform", min = 0.9, max = 1.1 }
"#,
            0,
        ),
    ][i];
    Problem {
        name,
        text: format!("{head}{body}"),
        controller,
        cell: 0,
    }
}

/// Grid points per axis for `k` keys: about 8 000 points, at least 6 per axis.
fn grid_side(k: usize) -> usize {
    match k {
        1 => 201,
        2 => 61,
        3 => 21,
        4 => 10,
        _ => 6,
    }
}

/// The table row of one problem: the grid's worst, then the search at the shipped budget
/// (3 seeds) and at ten times it (1 seed).
fn row(p: &Problem) -> (Score, Vec<Score>, Vec<Score>, String) {
    let s = study(&p.text);
    let k = s.random.len();
    let t_end = s.nominal.get(P::DURATION);
    let g = grid(k, grid_side(k));
    let truth = best(&evaluate(&s, p, &g));
    let at = |pop, gens, seeds: &[u64]| -> Vec<Score> {
        seeds
            .iter()
            .map(|&seed| search(&s, p, pop, gens, seed).best.expect("searched").1)
            .collect()
    };
    let small = at(50, 10, &[1, 2, 3]);
    let large = at(50, 100, &[1]);
    let cells = |v: &[Score]| {
        v.iter()
            .map(|x| {
                format!(
                    "{} ({:.2} %)",
                    text(x, t_end),
                    100.0 * shortfall(x, &truth, t_end)
                )
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    let line = format!(
        "| {} (cell {}) | {} | {} | {} | {} |",
        p.name,
        p.cell,
        g.len(),
        text(&truth, t_end),
        cells(&small),
        cells(&large)
    );
    (truth, small, large, line)
}

/// The whole table, printed: `cargo test --profile ci --test it -- --ignored
/// search_against_brute_force --nocapture` (about ten minutes on 2 cores).
#[test]
#[ignore]
fn search_against_brute_force() {
    let mut problems: Vec<Problem> = (0..3)
        .flat_map(|c| [0, 1].map(|cell| worst_case(c, cell)))
        .collect();
    problems.extend((0..3).map(own));
    eprintln!(
        "| problem | grid runs | grid's worst | search, 50 × 10 runs, seeds 1–3 (short of the grid) | search, 50 × 100 runs |\n|---|---|---|---|---|"
    );
    for p in &problems {
        eprintln!("{}", row(p).3);
    }
}

/// The suite's check, on the cheapest problem where the search used to stop at a vertex:
/// the shipped study's adrc_predictor at ωn = 20 with the payload and actuator gain drawn
/// at the vertex the old search reported (a true payload of 0.45 kg and gain 1.1, the
/// controller's model keeping the nominal ones), the delay, backlash gap and Coulomb
/// friction searched. With 300 runs the search's worst is within 0.5 % of an 11³ grid's
/// (1 331 runs) or worse, where the design of generation 0 alone falls short of it.
#[test]
fn the_search_matches_a_grid_where_the_worst_is_not_a_vertex() {
    let text = std::fs::read_to_string("studies/worst_case.toml")
        .unwrap()
        .replace(
            r#"controllers = ["adrc_predictor", "adrc", "pid_predictor"]"#,
            r#"controllers = ["adrc_predictor"]"#,
        )
        .replace(
            r#""controller.observer.omega_n" = [20.0, 35.0]"#,
            r#""controller.observer.omega_n" = [20.0]"#,
        )
        .replace(
            r#""plant.m2" = { dist = "normal", mean = 0.6, std = 0.05, min = 0.45, max = 0.75 }"#,
            r#""plant.m2" = { dist = "uniform", min = 0.45, max = 0.45 }"#,
        )
        .replace(
            r#""plant.ka" = { dist = "uniform", min = 0.9, max = 1.1 }"#,
            r#""plant.ka" = { dist = "uniform", min = 1.1, max = 1.1 }"#,
        );
    let p = Problem {
        name: "adrc_predictor ωn = 20: delay, gap, Coulomb",
        text,
        controller: 0,
        cell: 0,
    };
    let s = study(&p.text);
    let keys: Vec<&str> = s.random.iter().map(|r| r.key.as_str()).collect();
    assert_eq!(
        keys,
        [
            "plant.delay",
            "plant.m2",
            "plant.ka",
            "plant.alpha",
            "plant.fc"
        ]
    );
    // The 11³ grid over delay, gap and friction (the held keys' coordinate is any).
    let g: Vec<Vec<f64>> = grid(3, 11)
        .into_iter()
        .map(|x| vec![x[0], 0.0, 0.0, x[1], x[2]])
        .collect();
    let truth = best(&evaluate(&s, &p, &g));
    let es = search(&s, &p, 30, 10, 1);
    let found = es.best.as_ref().unwrap().1;
    let design = es.history[0].best_so_far;
    eprintln!(
        "grid {truth:?}; search {found:?} (design alone {design:?}); phases {:?}",
        es.history
            .iter()
            .map(|h| (h.phase.name(), h.best_so_far.value))
            .collect::<Vec<_>>()
    );
    assert!(!truth.diverged && !found.diverged);
    assert!(
        found.value >= 0.995 * truth.value,
        "search {found:?} against the grid's {truth:?}"
    );
    assert!(
        design.value < truth.value,
        "the design alone already had {design:?}"
    );
}
