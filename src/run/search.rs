//! `mc-study search` (the worst case in the study's uncertainty set, by CMA-ES, with plain
//! sampling at the same number of runs beside it) and `mc-study rare` (failure
//! probabilities by subset simulation). Every controller on every sweep cell is one
//! problem; each round asks every problem for its candidates, integrates them all in one
//! batch on the chosen engine, and tells each its results. After every round the state is
//! saved in `<out>.partial/state.json`, so an interrupted command resumes (`--resume`) to
//! the very results an uninterrupted one gives.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use super::{Backend, Engine};
use crate::analysis::search::{self as cma, Cmaes, Score, SearchConfig};
use crate::analysis::subset::{Subset, SusConfig};
use crate::engine::Batch;
use crate::model::{InstanceSpec, Metrics};
use crate::results::folder::Kind;
use crate::results::search::{Found, Problem, RareOutcome, SearchOutcome, SearchProblem};
use crate::study::{P, Study};

/// The flags of `search` and `rare`.
#[derive(Clone, Debug, clap::Args)]
pub struct SearchArgs {
    #[arg(help = super::cli::STUDY)]
    pub study: PathBuf,
    /// Output folder (default: results/<study name>.search, or .rare).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The engine that integrates the runs.
    #[arg(long, value_enum, default_value = "cpu")]
    pub backend: Backend,
    #[arg(long, help = super::cli::ADAPTER)]
    pub adapter: Option<String>,
    /// Worker threads of the CPU engine (default: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    #[arg(long = "set", value_name = "KEY=VALUE", help = super::cli::SET)]
    pub sets: Vec<String>,
    /// Replace an existing output folder.
    #[arg(long)]
    pub force: bool,
    /// Continue an interrupted search from its saved state (<out>.partial).
    #[arg(long)]
    pub resume: bool,
}

/// Which of the two commands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Command {
    Search,
    Rare,
}

impl Command {
    fn name(self) -> &'static str {
        match self {
            Command::Search => "search",
            Command::Rare => "rare",
        }
    }
    fn kind(self) -> Kind {
        match self {
            Command::Search => Kind::Search,
            Command::Rare => Kind::Rare,
        }
    }
}

/// How a command ended.
pub enum Finished {
    /// The report's path, the runs integrated and the seconds they took (all rounds,
    /// resumed ones included; writing the folder not counted).
    Done {
        report: PathBuf,
        runs: u64,
        wall_s: f64,
    },
    /// Stopped between rounds (Ctrl-C); the state is saved.
    Interrupted,
}

/// The version of `state.json`.
const STATE_VERSION: u32 = 1;

#[derive(Serialize, Deserialize)]
struct State<T> {
    version: u32,
    command: String,
    /// The study as resolved: a resumed command must run the same one.
    resolved: String,
    /// `cpu` or `gpu`: the engine's precision is part of the results.
    engine: String,
    round: usize,
    runs: u64,
    wall_s: f64,
    problems: Vec<Problem>,
    body: T,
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

fn engine_tag(e: &Engine) -> &'static str {
    match e {
        Engine::Cpu { .. } => "cpu",
        Engine::Gpu(_) => "gpu",
    }
}

/// Integrates `specs` on `engine`, in batches of the size it takes.
fn integrate(s: &Study, engine: &Engine, specs: Vec<InstanceSpec>) -> Result<Vec<Metrics>> {
    let mut out = Vec::with_capacity(specs.len());
    for chunk in specs.chunks(engine.batch_jobs()) {
        out.extend(engine.run(&Batch::with_specs(s, chunk.to_vec())?, &|_| {})?);
    }
    Ok(out)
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
    let mut c = format!("mc-study sim {}", args.study.display());
    c.push_str(&super::plan::set_flags(&args.sets));
    // The engine that found it: the GPU engine's float32 runs differ from the CPU's (and
    // the adapter asked for, where one was: the default choice is the same each time).
    if let Engine::Gpu(_) = engine {
        c.push_str(" --backend gpu");
        if let Some(a) = &args.adapter {
            c.push_str(&format!(" --adapter '{a}'"));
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

/// The command that resumes `args`.
fn resume_command(cmd: Command, args: &SearchArgs) -> String {
    let mut c = format!("mc-study {} {} --resume", cmd.name(), args.study.display());
    c.push_str(&super::plan::set_flags(&args.sets));
    if let Some(o) = &args.out {
        c.push_str(&format!(" --out {}", o.display()));
    }
    c.push_str(&super::plan::engine_flags(
        args.backend,
        args.adapter.as_deref(),
    ));
    if args.force {
        c.push_str(" --force");
    }
    c
}

/// Everything a command needs before its first round.
struct Setup {
    study: Study,
    out: PathBuf,
    partial: PathBuf,
    engine: Engine,
    resume: bool,
    _lock: crate::results::folder::Lock,
}

fn setup(cmd: Command, args: &SearchArgs) -> Result<Setup> {
    let study = crate::study::validate::load(&args.study, &args.sets)?;
    if study.random.is_empty() {
        bail!(
            "{}: `mc-study {}` explores the uncertainty set of the [random] keys, and this study draws none: add a [random] table",
            args.study.display(),
            cmd.name()
        );
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("results").join(format!("{}.{}", study.name, cmd.name())));
    crate::results::folder::check_replace(&out, args.force, &[cmd.kind()])?;
    let lock = crate::results::folder::Lock::take(&out)?;
    let partial = super::checkpoint::partial_dir(&out);
    if !args.resume && partial.exists() {
        crate::results::folder::check_replace(&partial, true, &[Kind::Checkpoint])?;
        if !args.force {
            bail!(
                "{} holds the saved state of an interrupted {}: resume it with --resume, or pass --force to start again",
                partial.display(),
                cmd.name()
            );
        }
    }
    if args.backend == Backend::Gpu {
        crate::engine::gpu::check_supported(&study)?;
    }
    let engine =
        super::plan::open_engine(&study, args.backend, args.adapter.as_deref(), args.threads)?;
    Ok(Setup {
        study,
        out,
        partial,
        engine,
        resume: args.resume,
        _lock: lock,
    })
}

fn load_state<T: for<'de> Deserialize<'de>>(cmd: Command, su: &Setup) -> Result<State<T>> {
    let path = su.partial.join("state.json");
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "--resume: there is no saved state at {} (nothing to resume; run without --resume)",
            path.display()
        )
    })?;
    let st: State<T> = serde_json::from_str(&text).with_context(|| {
        format!(
            "{}: not a state this version of mc-study saved",
            path.display()
        )
    })?;
    if st.version != STATE_VERSION || st.command != cmd.name() {
        bail!("{}: saved by another version or command", path.display());
    }
    if st.resolved != su.study.resolved {
        bail!(
            "--resume: the study differs from the one the saved state ran (a key or --set changed); run it again without --resume, with --force"
        );
    }
    if st.engine != engine_tag(&su.engine) {
        bail!(
            "--resume: the saved state was integrated on the {} engine, and this command opened the {} one: resume with --backend {}",
            st.engine,
            engine_tag(&su.engine),
            st.engine
        );
    }
    Ok(st)
}

fn save_state<T: Serialize>(partial: &Path, st: &State<T>) -> Result<()> {
    if !partial.exists() {
        std::fs::create_dir_all(partial)
            .with_context(|| format!("cannot create {}", partial.display()))?;
        crate::results::folder::mark(partial, Kind::Checkpoint)?;
    }
    let tmp = partial.join("state.json.tmp");
    std::fs::write(&tmp, serde_json::to_vec(st)?)
        .with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, partial.join("state.json"))
        .with_context(|| format!("cannot write {}", partial.display()))?;
    Ok(())
}

/// The state `su` starts from: the saved one with `--resume` (checked against this
/// study and engine), else a new one of `problems` around `body`.
fn begin<T: for<'de> Deserialize<'de>>(
    cmd: Command,
    su: &Setup,
    problems: &[Problem],
    body: impl FnOnce() -> T,
) -> Result<State<T>> {
    if su.resume {
        return load_state(cmd, su);
    }
    Ok(State {
        version: STATE_VERSION,
        command: cmd.name().into(),
        resolved: su.study.resolved.clone(),
        engine: engine_tag(&su.engine).into(),
        round: 0,
        runs: 0,
        wall_s: 0.0,
        problems: problems.to_vec(),
        body: body(),
    })
}

/// Stopped between rounds (Ctrl-C): saves the state and says how to resume.
fn interrupt<T: Serialize>(
    cmd: Command,
    args: &SearchArgs,
    su: &Setup,
    st: &State<T>,
    round: &str,
) -> Result<Finished> {
    save_state(&su.partial, st)?;
    eprintln!(
        "stopped after {round} {}; resume with:\n  {}",
        st.round,
        resume_command(cmd, args)
    );
    Ok(Finished::Interrupted)
}

impl<T> State<T> {
    /// Counts a round begun at `t0` that integrated `runs` runs of `steps_per_run` steps;
    /// returns its seconds and its instance-steps per second.
    fn close_round(&mut self, t0: Instant, runs: u64, steps_per_run: u64) -> (f64, f64) {
        let dt = t0.elapsed().as_secs_f64();
        self.wall_s += dt;
        self.runs += runs;
        self.round += 1;
        (dt, (runs * steps_per_run) as f64 / dt.max(1e-9))
    }
}

/// The random stream of problem `p` of command `cmd` (`search/<controller>/<cell>`).
fn stream(cmd: Command, s: &Study, p: Problem) -> u32 {
    crate::rng::stream_id(&format!("{}/{}/{}", cmd.name(), p.name(s), p.cell))
}

fn duration(s: &Study) -> (f64, f64) {
    (s.nominal.get(P::DURATION), s.nominal.get(P::E_FAIL))
}

/// The searched box's values at `x ∈ [0, 1]^k`.
fn box_values(bx: &[(f64, f64)], x: &[f64]) -> Vec<f64> {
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
    let config = SearchConfig::new(set.population as usize, set.generations as usize);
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
    let bx = s.search_box();
    let (t_end, e_fail) = duration(s);
    // Plain sampling: the study's own draws, sample after sample, as `run` makes them.
    let plain_study = Study {
        sensitivity: None,
        ..s.clone()
    };
    let pop = config.population;
    let runs_per_round = 2 * pop * problems.len();
    eprintln!(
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
            return interrupt(cmd, args, &su, &st, "generation");
        }
        let t0 = Instant::now();
        let g = st.round;
        let asks: Vec<Vec<Vec<f64>>> = st.body.searches.iter().map(|c| c.ask()).collect();
        let mut specs = Vec::with_capacity(runs_per_round);
        let mut values = Vec::with_capacity(problems.len());
        for (p, pts) in problems.iter().zip(&asks) {
            let kind = s.controllers[p.controller];
            let vs: Vec<Vec<f64>> = pts.iter().map(|x| box_values(&bx, x)).collect();
            for v in &vs {
                specs.push(s.spec_from(&s.params_at(p.cell, v), 0, kind));
            }
            values.push(vs);
        }
        let samples = (g * pop) as u64..((g + 1) * pop) as u64;
        let draws: Vec<Vec<f64>> = samples.clone().map(|j| plain_study.draws(j)).collect();
        for p in &problems {
            let kind = s.controllers[p.controller];
            for (sample, d) in samples.clone().zip(&draws) {
                specs.push(plain_study.spec_from(&plain_study.params_at(p.cell, d), sample, kind));
            }
        }
        let n_specs = specs.len() as u64;
        let m = integrate(s, &su.engine, specs)?;
        let (searched, plain) = m.split_at(pop * problems.len());
        for i in 0..problems.len() {
            let ms = &searched[i * pop..(i + 1) * pop];
            let scores: Vec<Score> = ms
                .iter()
                .map(|m| cma::score(set.objective, m, t_end, e_fail))
                .collect();
            for (j, (m, sc)) in ms.iter().zip(&scores).enumerate() {
                Found::keep_worse(
                    &mut st.body.worst[i],
                    Found::new(values[i][j].clone(), m, *sc, g),
                );
            }
            st.body.searches[i].tell(&scores);
            for (j, m) in plain[i * pop..(i + 1) * pop].iter().enumerate() {
                let sample = (g * pop + j) as u64;
                let mut f = Found::new(
                    draws[j].clone(),
                    m,
                    cma::score(set.objective, m, t_end, e_fail),
                    g,
                );
                f.sample = Some(sample);
                Found::keep_worse(&mut st.body.plain[i], f);
            }
            let ps = st.body.plain[i].as_ref().expect("a round ran").score;
            st.body.plain_history[i].push(ps);
        }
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
        eprintln!(
            "generation {}/{}: {} runs in {dt:.2} s ({:.3e} instance-steps/s); the search is worse than plain sampling in {worse} of {} problems",
            st.round,
            config.generations,
            n_specs,
            rate,
            problems.len()
        );
        save_state(&su.partial, &st)?;
    }
    let out = SearchOutcome {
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
    };
    // The trace of each controller's worst run over the cells, integrated again.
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
            eprintln!(
                "warning: the replay of the worst {} run differs from the search's",
                s.controllers[ci].name()
            );
        }
        let every = rows.len().div_ceil(super::WORST_TRACE_ROWS).max(1);
        let ts = s.nominal.get(P::TS);
        rows.retain(|r| ((r.t / ts).round() as usize).is_multiple_of(every));
        traces.push((ci, w.problem.cell, rows));
    }
    crate::report::search::write_search(s, &out, &traces, &su.out, args.force)
        .map_err(anyhow::Error::msg)?;
    let _ = std::fs::remove_dir_all(&su.partial);
    Ok(Finished::Done {
        report: su.out.join("search.md"),
        runs: st.runs,
        wall_s: st.wall_s,
    })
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

/// `mc-study rare`: runs it, or resumes it, to its folder.
pub fn rare(args: &SearchArgs, stop: &AtomicBool) -> Result<Finished> {
    let cmd = Command::Rare;
    let su = setup(cmd, args)?;
    let s = &su.study;
    let set = s.rare_settings();
    let config = SusConfig {
        n: set.runs as usize,
        p0: set.p0,
        max_levels: set.max_levels as usize,
    };
    config.check().map_err(anyhow::Error::msg)?;
    let problems = Problem::all(s);
    let k = s.random.len();
    let mut st = begin(cmd, &su, &problems, || RareBody {
        sims: problems
            .iter()
            .map(|&p| Subset::new(k, config, s.seed, stream(cmd, s, p)))
            .collect(),
    })?;
    let (t_end, e_fail) = duration(s);
    let c = set.ub_fail.unwrap_or(e_fail);
    eprintln!(
        "estimating failure probabilities of {}: {} controllers × {} cells = {} subset simulations of {} runs per level (p0 = {}, at most {} levels) on {}",
        s.name,
        s.controllers.len(),
        s.n_cells(),
        problems.len(),
        config.n,
        config.p0,
        config.max_levels,
        su.engine.describe()
    );
    while st.body.sims.iter().any(|x| !x.done()) {
        if stop.load(Ordering::SeqCst) {
            return interrupt(cmd, args, &su, &st, "round");
        }
        let t0 = Instant::now();
        let asks: Vec<Vec<Vec<f64>>> = st.body.sims.iter_mut().map(|x| x.ask()).collect();
        let mut specs = Vec::new();
        for (p, pts) in problems.iter().zip(&asks) {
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
        let m = integrate(s, &su.engine, specs)?;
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
        let done = st.body.sims.iter().filter(|x| x.done()).count();
        eprintln!(
            "round {}: {} runs in {dt:.2} s ({:.3e} instance-steps/s); {done} of {} simulations finished",
            st.round,
            n_specs,
            rate,
            problems.len()
        );
        save_state(&su.partial, &st)?;
    }
    let out = RareOutcome {
        problems: problems
            .iter()
            .zip(&st.body.sims)
            .map(|(&p, x)| (p, x.result.clone().expect("done")))
            .collect(),
        engine: su.engine.describe(),
        wall_s: st.wall_s,
        runs: st.runs,
    };
    crate::report::search::write_rare(s, &out, &su.out, args.force).map_err(anyhow::Error::msg)?;
    let _ = std::fs::remove_dir_all(&su.partial);
    Ok(Finished::Done {
        report: su.out.join("rare.md"),
        runs: st.runs,
        wall_s: st.wall_s,
    })
}
