//! `mc-study search` (the worst case in the study's uncertainty set, by CMA-ES, with plain
//! sampling at the same number of runs beside it) and `mc-study rare` (failure
//! probabilities by subset simulation). Every controller on every sweep cell is one
//! problem; each round asks every problem for its candidates, integrates them all in one
//! batch on the chosen engine, and tells each its results; the rounds, their saved state
//! and its resumption are [`super::rounds`]'.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::Result;
use serde::{Deserialize, Serialize};

use super::Engine;
use super::cli::SearchArgs;
use super::rounds::{
    Body, Setup, State, begin, check_round_memory, duration, integrate, interrupt, save_state,
    setup, stream, stream_name,
};
pub use super::rounds::{Command, Finished, ROUND_MEMORY_MAX};
use crate::analysis::search::{self as cma, Cmaes, Score, SearchConfig};
use crate::analysis::subset::{Subset, SusConfig};
use crate::model::Metrics;
use crate::report::text::{shell_path, shell_word};
use crate::results::search::{
    Found, Problem, RareOutcome, RareProblem, SearchOutcome, SearchProblem,
};
use crate::study::{P, Study};

/// The strategy settings of the study's `[search]` (a new search's and a saved one's).
fn search_config(s: &Study) -> SearchConfig {
    let set = s.search_settings();
    SearchConfig::new(set.population as usize, set.generations as usize)
}

/// The subset-simulation settings of the study's `[rare]` (a new one's and a saved one's).
fn sus_config(s: &Study) -> SusConfig {
    let set = s.rare_settings();
    SusConfig {
        n: set.runs as usize,
        p0: set.p0,
        max_levels: set.max_levels as usize,
    }
}

/// `f` for each problem, with its index; the first error names the problem.
fn each_problem(
    s: &Study,
    problems: &[Problem],
    mut f: impl FnMut(usize, Problem) -> Result<(), String>,
) -> Result<(), String> {
    for (i, &p) in problems.iter().enumerate() {
        f(i, p).map_err(|e| format!("the problem of {} on cell {}: {e}", p.name(s), p.cell))?;
    }
    Ok(())
}

impl Body for SearchBody {
    fn check(
        &self,
        cmd: Command,
        s: &Study,
        problems: &[Problem],
        round: usize,
    ) -> Result<(), String> {
        let n = problems.len();
        if [
            self.searches.len(),
            self.worst.len(),
            self.plain.len(),
            self.plain_history.len(),
        ]
        .iter()
        .any(|&l| l != n)
        {
            return Err(format!("it does not hold one search per problem ({n})"));
        }
        let config = search_config(s);
        let k = s.random.len();
        let found_ok = |f: &Option<Found>| match f {
            None => round == 0,
            Some(f) => {
                round > 0
                    && f.values.len() == k
                    && f.values.iter().all(|x| x.is_finite())
                    && f.metrics.len() == crate::model::metrics::METRICS.len()
                    && f.generation < round
            }
        };
        each_problem(s, problems, |i, p| {
            let c = &self.searches[i];
            c.check(k, config, s.seed, stream(cmd, s, p))?;
            if c.generation != round || self.plain_history[i].len() != round {
                return Err(format!("generation {} in round {round}", c.generation));
            }
            if !found_ok(&self.worst[i]) || !found_ok(&self.plain[i]) {
                return Err("its worst run is not one of the rounds run".into());
            }
            Ok(())
        })
    }
}

impl Body for RareBody {
    fn check(
        &self,
        _cmd: Command,
        s: &Study,
        problems: &[Problem],
        _round: usize,
    ) -> Result<(), String> {
        let reps = s.rare_settings().repetitions as usize;
        if self.sims.len() != problems.len() * reps {
            return Err(format!(
                "it holds {} subset simulations, not rare.repetitions = {reps} for each of the {} problems",
                self.sims.len(),
                problems.len()
            ));
        }
        let config = sus_config(s);
        each_problem(s, problems, |i, p| {
            (0..reps).try_for_each(|r| {
                self.sims[i * reps + r]
                    .check(s.random.len(), config, s.seed, rare_stream(s, p, r))
                    .map_err(|e| format!("repetition {r}: {e}"))
            })
        })
    }
}

#[derive(Serialize, Deserialize)]
struct SearchBody {
    searches: Vec<Cmaes>,
    worst: Vec<Option<Found>>,
    plain: Vec<Option<Found>>,
    plain_history: Vec<Vec<Score>>,
}

#[derive(Serialize, Deserialize)]
struct RareBody {
    sims: Vec<Subset>,
}

/// The command that replays a run of controller `controller` on cell `cell` with the
/// `[random]` keys at `values`: `mc-study sim` with `--at` for every swept and drawn key
/// (encoder noise, where on, is sample 0's, as in the search).
pub fn replay_command(
    args: &SearchArgs,
    engine: &Engine,
    s: &Study,
    p: Problem,
    values: &[f64],
) -> String {
    let mut c = format!("mc-study sim {}", shell_path(&args.common.file.study));
    c.push_str(&super::plan::set_flags(&args.common.file.sets));
    // The engine that found it: the GPU engine's float32 runs differ from the CPU's (and
    // the adapter asked for, where one was: the default choice is the same each time).
    if let Engine::Gpu(_) = engine {
        c.push_str(" --backend gpu");
        if let Some(a) = &args.common.adapter {
            c.push_str(&format!(" --adapter {}", shell_word(a)));
        }
    }
    c.push_str(&format!(" --controller {}", p.name(s)));
    for (a, x) in s.sweep.iter().zip(s.cell_values(p.cell)) {
        c.push_str(&format!(" --at {}={x}", a.key));
    }
    for (r, x) in s.random.iter().zip(values) {
        c.push_str(&format!(" --at {}={x}", r.key));
    }
    c
}

/// Recomputes the checksum of the saved state at `path` in place: for tests of the checks
/// behind it (an edit that keeps the format and matches the checksum must still be found).
pub fn reseal_state(path: &Path) -> Result<()> {
    let text = std::fs::read_to_string(path)?;
    let bytes = if text.contains("\"command\":\"rare\"") {
        super::rounds::reseal::<RareBody>(&text)?
    } else if text.contains("\"command\":\"margin\"") {
        super::margin::reseal(&text)?
    } else if text.contains("\"command\":\"tune\"") {
        super::tune::reseal(&text)?
    } else {
        super::rounds::reseal::<SearchBody>(&text)?
    };
    std::fs::write(path, bytes)?;
    Ok(())
}

/// The searched box's values at `x ∈ [0, 1]^k`.
pub fn box_values(bx: &[(f64, f64)], x: &[f64]) -> Vec<f64> {
    bx.iter()
        .zip(x)
        .map(|(&(lo, hi), &u)| if u >= 1.0 { hi } else { lo + u * (hi - lo) })
        .collect()
}

/// `mc-study search`: runs it, or resumes it, to its folder.
pub fn search(args: &SearchArgs, stop: &AtomicBool) -> Result<Finished> {
    let cmd = Command::Search;
    let su = setup(cmd, args)?;
    let s = &su.study;
    let set = s.search_settings();
    let config = search_config(s);
    let problems = Problem::all(s);
    let k = s.random.len();
    let mut st = begin(cmd, &su, &problems, || SearchBody {
        searches: problems
            .iter()
            .map(|&p| Cmaes::new(k, config, s.seed, stream(cmd, s, p)))
            .collect(),
        worst: vec![None; problems.len()],
        plain: vec![None; problems.len()],
        plain_history: vec![Vec::new(); problems.len()],
    })?;
    let (t_end, e_fail) = duration(s);
    let round = SearchRound {
        s,
        // Plain sampling: the study's own draws, sample after sample, as `run` makes them.
        plain_study: Study {
            sensitivity: None,
            ..s.clone()
        },
        problems: &problems,
        bx: s.search_box(),
        pop: config.population,
        objective: set.objective,
        t_end,
        e_fail,
    };
    let pop = config.population;
    let runs_per_round = 2 * pop * problems.len();
    check_round_memory(
        &args.common.file.study,
        ("search.population", pop as u64),
        "",
        runs_per_round as u64,
        k,
    )?;
    crate::note!(
        "searching {}: {} controllers × {} cells = {} searches, {} generations of {} candidates, and plain sampling as many runs: {} runs of {} steps on {}",
        s.name,
        s.controllers.len(),
        s.n_cells(),
        problems.len(),
        config.generations,
        pop,
        runs_per_round * config.generations,
        s.steps_per_job(),
        su.engine.describe()
    );
    while st.round < config.generations {
        if stop.load(Ordering::SeqCst) {
            return interrupt(cmd, args, &su, &mut st, "generation");
        }
        let t0 = Instant::now();
        // Stopped within the round: the state is still the last round's (asking changes
        // nothing).
        let Some(n_specs) = round.run(&su, &mut st.body, st.round, stop)? else {
            return interrupt(cmd, args, &su, &mut st, "generation");
        };
        let (dt, rate) = st.close_round(t0, n_specs, s.steps_per_job());
        let worse = (0..problems.len())
            .filter(|&i| {
                let (w, p) = (&st.body.worst[i], &st.body.plain[i]);
                w.as_ref()
                    .expect("ran")
                    .score
                    .rank(&p.as_ref().expect("ran").score)
                    .is_gt()
            })
            .count();
        crate::note!(
            "generation {}/{}: {} runs in {dt:.2} s ({:.3e} instance-steps/s); so far the search has found a more severe run than plain sampling in {worse} of {} problems",
            st.round,
            config.generations,
            n_specs,
            rate,
            problems.len()
        );
        save_state(cmd, &su.partial, &mut st)?;
    }
    let out = search_outcome(args, &su, &problems, &st);
    let traces = worst_traces(s, &su, &out)?;
    crate::report::search::write_search(s, &out, &traces, &su.out, args.common.force)
        .map_err(anyhow::Error::msg)?;
    let _ = std::fs::remove_dir_all(&su.partial);
    Ok(Finished::Done {
        report: su.out.join("search.md"),
        runs: st.runs,
        wall_s: st.wall_s,
    })
}

/// What a generation of `search` needs besides the searches' state.
struct SearchRound<'a> {
    s: &'a Study,
    /// The study whose draws plain sampling takes (its `[sensitivity]` design dropped).
    plain_study: Study,
    problems: &'a [Problem],
    bx: Vec<(f64, f64)>,
    pop: usize,
    objective: crate::study::settings::Objective,
    t_end: f64,
    e_fail: f64,
}

impl SearchRound<'_> {
    /// Generation `g`: every search's candidates and as many plain draws per problem, in
    /// one batch, told to the searches; the runs it integrated, or `None` where stopped
    /// within it.
    fn run(
        &self,
        su: &Setup,
        body: &mut SearchBody,
        g: usize,
        stop: &AtomicBool,
    ) -> Result<Option<u64>> {
        let SearchRound {
            s,
            plain_study,
            problems,
            bx,
            pop,
            objective,
            t_end,
            e_fail,
        } = self;
        let (pop, t_end, e_fail) = (*pop, *t_end, *e_fail);
        let runs_per_round = 2 * pop * problems.len();
        let asks: Vec<Vec<Vec<f64>>> = body.searches.iter().map(|c| c.ask()).collect();
        let mut specs = Vec::with_capacity(runs_per_round);
        let mut values = Vec::with_capacity(problems.len());
        for (p, pts) in problems.iter().zip(&asks) {
            let kind = s.controllers[p.controller];
            let vs: Vec<Vec<f64>> = pts.iter().map(|x| box_values(bx, x)).collect();
            for v in &vs {
                specs.push(s.spec_from(&s.params_at(p.cell, v), 0, kind));
            }
            values.push(vs);
        }
        let samples = (g * pop) as u64..((g + 1) * pop) as u64;
        let draws: Vec<Vec<f64>> = samples.clone().map(|j| plain_study.draws(j)).collect();
        for p in problems.iter() {
            let kind = s.controllers[p.controller];
            for (sample, d) in samples.clone().zip(&draws) {
                specs.push(plain_study.spec_from(&plain_study.params_at(p.cell, d), sample, kind));
            }
        }
        let n_specs = specs.len() as u64;
        let Some(m) = integrate(s, &su.engine, specs, stop)? else {
            return Ok(None);
        };
        let (searched, plain) = m.split_at(pop * problems.len());
        for i in 0..problems.len() {
            let ms = &searched[i * pop..(i + 1) * pop];
            let scores: Vec<Score> = ms
                .iter()
                .map(|m| cma::score(*objective, m, t_end, e_fail))
                .collect();
            for (j, (m, sc)) in ms.iter().zip(&scores).enumerate() {
                Found::keep_worse(
                    &mut body.worst[i],
                    Found::new(values[i][j].clone(), m, *sc, g),
                );
            }
            body.searches[i].tell(&scores);
            for (j, m) in plain[i * pop..(i + 1) * pop].iter().enumerate() {
                let sample = (g * pop + j) as u64;
                let mut f = Found::new(
                    draws[j].clone(),
                    m,
                    cma::score(*objective, m, t_end, e_fail),
                    g,
                );
                f.sample = Some(sample);
                Found::keep_worse(&mut body.plain[i], f);
            }
            let ps = body.plain[i].as_ref().expect("a round ran").score;
            body.plain_history[i].push(ps);
        }
        Ok(Some(n_specs))
    }
}

/// The searches' results, each with the command that replays its worst run.
fn search_outcome(
    args: &SearchArgs,
    su: &Setup,
    problems: &[Problem],
    st: &State<SearchBody>,
) -> SearchOutcome {
    let s = &su.study;
    SearchOutcome {
        problems: problems
            .iter()
            .enumerate()
            .map(|(i, &p)| SearchProblem {
                problem: p,
                search: st.body.searches[i].clone(),
                worst: st.body.worst[i].clone().expect("ran"),
                plain: st.body.plain[i].clone().expect("ran"),
                plain_history: st.body.plain_history[i].clone(),
            })
            .collect(),
        engine: su.engine.describe(),
        wall_s: st.wall_s,
        runs: st.runs,
        replay: problems
            .iter()
            .enumerate()
            .map(|(i, &p)| {
                replay_command(
                    args,
                    &su.engine,
                    s,
                    p,
                    &st.body.worst[i].as_ref().expect("ran").values,
                )
            })
            .collect(),
    }
}

/// The trace of each controller's worst run over the cells, integrated again.
fn worst_traces(
    s: &Study,
    su: &Setup,
    out: &SearchOutcome,
) -> Result<Vec<(usize, u64, Vec<crate::model::TraceRow>)>> {
    let mut traces = Vec::new();
    for ci in 0..s.controllers.len() {
        let Some(w) = out
            .problems
            .iter()
            .filter(|p| p.problem.controller == ci)
            .max_by(|a, b| {
                a.worst
                    .score
                    .rank(&b.worst.score)
                    .then(b.problem.cell.cmp(&a.problem.cell))
            })
        else {
            continue;
        };
        let spec = s.spec_from(
            &s.params_at(w.problem.cell, &w.worst.values),
            0,
            s.controllers[ci],
        );
        let (m, mut rows) = su.engine.run_one(s, spec, true, 1)?;
        if m != w.worst.run() {
            crate::note!(
                "warning: the replay of the worst {} run differs from the search's",
                s.controllers[ci].name()
            );
        }
        let every = rows.len().div_ceil(super::WORST_TRACE_ROWS).max(1);
        let ts = s.nominal.get(P::TS);
        rows.retain(|r| ((r.t / ts).round() as usize).is_multiple_of(every));
        traces.push((ci, w.problem.cell, rows));
    }
    Ok(traces)
}

/// The limit state of a run for `mc-study rare`: `ub / c` for a bounded run (`c` the
/// study's `rare.ub_fail`, else `e_fail`), and for a diverged one `max(1, e_fail / c)` plus
/// how early it diverged, `(T − t_div) / T`; the run fails where this is at least 1.
pub fn limit_state(m: &Metrics, t_end: f64, e_fail: f64, c: f64) -> f64 {
    match (m.diverged, m.diverged_at, m.ub) {
        (true, t, _) => (e_fail / c).max(1.0) + (t_end - t.unwrap_or(t_end)) / t_end,
        (false, _, Some(u)) => u / c,
        (false, _, None) => f64::NAN,
    }
}

/// The random stream of repetition `rep` of problem `p` of `rare`
/// (`rare/<controller>/<cell>/<rep>`).
fn rare_stream(s: &Study, p: Problem, rep: usize) -> u32 {
    crate::rng::stream_id(&format!("{}/{rep}", stream_name(Command::Rare, s, p)))
}

/// `mc-study rare`: runs it, or resumes it, to its folder.
pub fn rare(args: &SearchArgs, stop: &AtomicBool) -> Result<Finished> {
    let cmd = Command::Rare;
    let su = setup(cmd, args)?;
    let s = &su.study;
    let set = s.rare_settings();
    let config = sus_config(s);
    config.check().map_err(anyhow::Error::msg)?;
    let problems = Problem::all(s);
    let reps = set.repetitions as usize;
    let k = s.random.len();
    check_round_memory(
        &args.common.file.study,
        ("rare.runs", set.runs),
        ", or fewer rare.repetitions",
        set.runs
            .saturating_mul(problems.len() as u64)
            .saturating_mul(reps as u64),
        k,
    )?;
    let mut st = begin(cmd, &su, &problems, || RareBody {
        sims: problems
            .iter()
            .flat_map(|&p| (0..reps).map(move |r| (p, r)))
            .map(|(p, r)| Subset::new(k, config, s.seed, rare_stream(s, p, r)))
            .collect(),
    })?;
    let (t_end, e_fail) = duration(s);
    let c = set.ub_fail.unwrap_or(e_fail);
    let n_sims = problems.len() * reps;
    crate::note!(
        "estimating failure probabilities of {}: {} controllers × {} cells = {} problems, each {reps} independent subset simulations of {} runs per level (p0 = {}, at most {} levels): at most {} runs of {} steps on {}",
        s.name,
        s.controllers.len(),
        s.n_cells(),
        problems.len(),
        config.n,
        config.p0,
        config.max_levels,
        st.body
            .sims
            .iter()
            .map(|x| x.runs_left_at_most())
            .sum::<usize>(),
        s.steps_per_job(),
        su.engine.describe()
    );
    while st.body.sims.iter().any(|x| !x.done()) {
        if stop.load(Ordering::SeqCst) {
            return interrupt(cmd, args, &su, &mut st, "round");
        }
        let t0 = Instant::now();
        // Asking moves the simulations on: kept to go back to if stopped within the round.
        let before = st.body.sims.clone();
        let asks: Vec<Vec<Vec<f64>>> = st.body.sims.iter_mut().map(|x| x.ask()).collect();
        let mut specs = Vec::new();
        for (i, pts) in asks.iter().enumerate() {
            let p = problems[i / reps];
            let kind = s.controllers[p.controller];
            for x in pts {
                let v: Vec<f64> = s
                    .random
                    .iter()
                    .zip(x)
                    .map(|(r, &x)| r.dist.at_normal(x))
                    .collect();
                specs.push(s.spec_from(&s.params_at(p.cell, &v), 0, kind));
            }
        }
        let n_specs = specs.len() as u64;
        let Some(m) = integrate(s, &su.engine, specs, stop)? else {
            st.body.sims = before;
            return interrupt(cmd, args, &su, &mut st, "round");
        };
        let mut at = 0;
        for (sim, pts) in st.body.sims.iter_mut().zip(&asks) {
            let g: Vec<f64> = m[at..at + pts.len()]
                .iter()
                .map(|m| limit_state(m, t_end, e_fail, c))
                .collect();
            at += pts.len();
            if !pts.is_empty() {
                sim.tell(pts, &g);
            }
        }
        let (dt, rate) = st.close_round(t0, n_specs, s.steps_per_job());
        rare_progress(&st, n_sims, config.max_levels, dt, n_specs, rate);
        save_state(cmd, &su.partial, &mut st)?;
    }
    let out = RareOutcome {
        problems: problems
            .iter()
            .zip(st.body.sims.chunks(reps))
            .map(|(&problem, sims)| {
                let results: Vec<_> = sims
                    .iter()
                    .map(|x| x.result.clone().expect("done"))
                    .collect();
                RareProblem {
                    problem,
                    combined: crate::analysis::subset::combine(&results, config.n),
                    reps: results,
                }
            })
            .collect(),
        engine: su.engine.describe(),
        wall_s: st.wall_s,
        runs: st.runs,
    };
    crate::report::search::write_rare(s, &out, &su.out, args.common.force)
        .map_err(anyhow::Error::msg)?;
    let _ = std::fs::remove_dir_all(&su.partial);
    Ok(Finished::Done {
        report: su.out.join("rare.md"),
        runs: st.runs,
        wall_s: st.wall_s,
    })
}

/// A round's line: its runs and speed, the levels closed over all simulations, those
/// finished, and the most runs and seconds left at this round's rate.
fn rare_progress(
    st: &State<RareBody>,
    n_sims: usize,
    max_levels: usize,
    dt: f64,
    n_specs: u64,
    rate: f64,
) {
    let sims = &st.body.sims;
    let done = sims.iter().filter(|x| x.done()).count();
    let levels: usize = sims.iter().map(|x| x.levels.len()).sum();
    let left: usize = sims.iter().map(|x| x.runs_left_at_most()).sum();
    // Seconds per run over every round so far (this session's and resumed ones').
    let per_run = st.wall_s / st.runs.max(1) as f64;
    crate::note!(
        "round {}: {n_specs} runs in {dt:.2} s ({rate:.3e} instance-steps/s); {levels} levels closed (of at most {}), {done} of {n_sims} simulations finished; at most {left} runs left: ETA at most {:.0} s",
        st.round,
        n_sims * (max_levels + 1),
        left as f64 * per_run,
    );
}
