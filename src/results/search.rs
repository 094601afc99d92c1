//! The folders of `mc-study search` (`worst.csv`, `generations.csv`) and `mc-study rare`
//! (`rare.csv`, `levels.csv`): what each search and each subset simulation found, as
//! values the commands computed, and their CSV tables (docs/outputs.md describes every
//! column).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::analysis::search::{Cmaes, Score};
use crate::analysis::subset::{Combined, SusResult};
use crate::model::Metrics;
use crate::model::metrics::METRICS;
use crate::study::Study;

/// One search or subset simulation of a study: controller `controller` (an index into the
/// study's list) on sweep cell `cell`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Problem {
    pub controller: usize,
    pub cell: u64,
}

impl Problem {
    /// Every controller on every cell, controller-major.
    pub fn all(s: &Study) -> Vec<Problem> {
        (0..s.controllers.len())
            .flat_map(|controller| (0..s.n_cells()).map(move |cell| Problem { controller, cell }))
            .collect()
    }
    pub fn name<'a>(&self, s: &'a Study) -> &'a str {
        s.controllers[self.controller].name()
    }
}

/// A run found: its `[random]` values (file order), metrics and score.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Found {
    pub values: Vec<f64>,
    /// In [`METRICS`] order.
    #[serde(with = "crate::analysis::serde_num::vec_opt")]
    pub metrics: Vec<Option<f64>>,
    pub score: Score,
    /// The generation (search) or round (plain sampling) it came from.
    pub generation: usize,
    /// Plain sampling: the sample of the cell it is.
    pub sample: Option<u64>,
}

impl Found {
    pub fn new(values: Vec<f64>, m: &Metrics, score: Score, generation: usize) -> Self {
        Found {
            values,
            metrics: METRICS.iter().map(|d| d.get(m)).collect(),
            score,
            generation,
            sample: None,
        }
    }
    pub fn run(&self) -> Metrics {
        let mut m = Metrics::default();
        for (d, x) in METRICS.iter().zip(&self.metrics) {
            d.set(&mut m, *x);
        }
        m
    }
    /// Keeps `other` where it is strictly worse.
    pub fn keep_worse(slot: &mut Option<Found>, other: Found) {
        if slot
            .as_ref()
            .is_none_or(|f| other.score.rank(&f.score).is_gt())
        {
            *slot = Some(other);
        }
    }
}

/// One finished search and its comparison.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SearchProblem {
    pub problem: Problem,
    pub search: Cmaes,
    pub worst: Found,
    /// The worst of plain sampling at the same number of runs.
    pub plain: Found,
    /// Plain sampling's worst so far after each round (one round per generation).
    pub plain_history: Vec<Score>,
}

/// A finished `mc-study search`.
#[derive(Clone, Debug)]
pub struct SearchOutcome {
    pub problems: Vec<SearchProblem>,
    /// How the engine is named (`the CPU engine (2 threads)`).
    pub engine: String,
    pub wall_s: f64,
    /// Runs integrated, the search's and plain sampling's.
    pub runs: u64,
    /// Replay commands, per problem: `mc-study sim … --at …`.
    pub replay: Vec<String>,
}

/// One problem of a finished `mc-study rare`: its independent subset simulations and
/// their combined estimate.
#[derive(Clone, Debug)]
pub struct RareProblem {
    pub problem: Problem,
    pub reps: Vec<SusResult>,
    pub combined: Combined,
}

/// A finished `mc-study rare`.
#[derive(Clone, Debug)]
pub struct RareOutcome {
    pub problems: Vec<RareProblem>,
    pub engine: String,
    pub wall_s: f64,
    pub runs: u64,
}

type Res = Result<(), csv::Error>;

/// The columns every table of a problem starts with: `controller`, `cell`, `<axis>`.
pub(crate) fn key_header(s: &Study) -> Vec<String> {
    ["controller", "cell"]
        .into_iter()
        .map(String::from)
        .chain(s.sweep.iter().map(|a| a.key.clone()))
        .collect()
}

impl Problem {
    /// This problem's cells under [`key_header`].
    pub(crate) fn key_row(&self, s: &Study) -> Vec<String> {
        [self.name(s).to_string(), self.cell.to_string()]
            .into_iter()
            .chain(s.cell_values(self.cell).iter().map(|x| x.to_string()))
            .collect()
    }
}

fn opt(x: Option<f64>) -> String {
    x.map_or(String::new(), |v| v.to_string())
}

/// The objective's value of a score, empty where the run diverged (its `diverged_at` is
/// in the metrics' columns).
fn value(s: &Score) -> String {
    if s.diverged {
        String::new()
    } else {
        s.value.to_string()
    }
}

/// `worst.csv`: per controller and cell, the worst run the search found (its metrics and
/// `[random]` values), the generation, the runs, plain sampling's worst at the same runs,
/// and the replay command.
pub fn write_worst(path: &Path, s: &Study, o: &SearchOutcome) -> Res {
    let mut w = csv::Writer::from_path(path)?;
    let mut h = key_header(s);
    h.push("objective".into());
    h.push("value".into());
    h.extend(METRICS.iter().map(|d| d.name.to_string()));
    h.extend(s.random.iter().map(|r| r.key.clone()));
    h.extend(
        [
            "generation",
            "runs",
            "plain_value",
            "plain_diverged_at",
            "plain_sample",
            "search_found_worse",
            "replay",
        ]
        .map(String::from),
    );
    w.write_record(&h)?;
    let obj = s.search_settings().objective.name();
    for (p, replay) in o.problems.iter().zip(&o.replay) {
        let mut r = p.problem.key_row(s);
        r.push(obj.into());
        r.push(value(&p.worst.score));
        let m = p.worst.run();
        r.extend(METRICS.iter().map(|d| d.cell(&m)));
        r.extend(p.worst.values.iter().map(|x| x.to_string()));
        let pm = p.plain.run();
        r.push(p.worst.generation.to_string());
        r.push(p.search.runs.to_string());
        r.push(value(&p.plain.score));
        r.push(opt(pm.diverged_at));
        r.push(p.plain.sample.map_or(String::new(), |x| x.to_string()));
        r.push(p.worst.score.rank(&p.plain.score).is_gt().to_string());
        r.push(replay.clone());
        w.write_record(&r)?;
    }
    w.flush()?;
    Ok(())
}

/// `generations.csv`: per controller, cell and generation, the search's best of the
/// generation and so far, the median, the diverged candidates, the runs so far, the spread,
/// and plain sampling's worst so far at the same runs.
pub fn write_generations(path: &Path, s: &Study, o: &SearchOutcome) -> Res {
    let mut w = csv::Writer::from_path(path)?;
    let mut h = key_header(s);
    h.extend(
        [
            "generation",
            "phase",
            "restarted",
            "runs",
            "best_value",
            "best_diverged",
            "so_far_value",
            "so_far_diverged",
            "median",
            "diverged",
            "spread",
            "plain_value",
            "plain_diverged",
        ]
        .map(String::from),
    );
    w.write_record(&h)?;
    for p in &o.problems {
        for (g, plain) in p.search.history.iter().zip(&p.plain_history) {
            let mut r = p.problem.key_row(s);
            r.push(g.generation.to_string());
            r.push(g.phase.name().to_string());
            r.push(g.restarted.to_string());
            r.push(g.runs.to_string());
            for sc in [&g.best, &g.best_so_far] {
                r.push(sc.value.to_string());
                r.push(sc.diverged.to_string());
            }
            r.push(g.median.to_string());
            r.push(g.diverged.to_string());
            r.push(g.spread.to_string());
            r.push(plain.value.to_string());
            r.push(plain.diverged.to_string());
            w.write_record(&r)?;
        }
    }
    w.flush()?;
    Ok(())
}

/// `rare.csv`: per controller and cell, the combined estimate of its repetitions, its
/// interval (or the proven bound where no failure was reached), its coefficient of
/// variation and that of one repetition (seen in their spread, and as Au and Beck state
/// it), the runs spent, and the runs plain Monte Carlo would need for the same CoV.
pub fn write_rare(path: &Path, s: &Study, o: &RareOutcome) -> Res {
    let mut w = csv::Writer::from_path(path)?;
    let mut h = key_header(s);
    h.extend(
        [
            "p_fail",
            "p_lo",
            "p_hi",
            "p_upper95",
            "basis",
            "cov",
            "cov_one_seen",
            "cov_one_stated",
            "repetitions",
            "reached",
            "levels_max",
            "runs",
            "plain_runs_same_cov",
        ]
        .map(String::from),
    );
    w.write_record(&h)?;
    for r in &o.problems {
        let c = &r.combined;
        let mut row = r.problem.key_row(s);
        let num = |x: f64| {
            if x.is_nan() {
                String::new()
            } else {
                x.to_string()
            }
        };
        // No failure: no estimate (a 0 would pass any threshold), only the bound.
        let p = if c.basis == crate::analysis::subset::Basis::NoFailure {
            f64::NAN
        } else {
            c.p
        };
        row.extend([
            num(p),
            num(c.lo),
            num(c.hi),
            num(c.bound),
            c.basis.name().to_string(),
            num(c.cov),
            num(c.cov_one),
            num(c.cov_stated),
            c.repetitions.to_string(),
            c.reached.to_string(),
            r.reps
                .iter()
                .map(|x| x.levels.len())
                .max()
                .unwrap_or(0)
                .to_string(),
            c.runs.to_string(),
            opt(plain_runs(c.p, c.cov)),
        ]);
        w.write_record(&row)?;
    }
    w.flush()?;
    Ok(())
}

/// Runs plain Monte Carlo needs for coefficient of variation `cov` at probability `p`:
/// `(1 − p) / (p · cov²)`.
pub fn plain_runs(p: f64, cov: f64) -> Option<f64> {
    (p > 0.0 && cov.is_finite() && cov > 0.0).then(|| ((1.0 - p) / (p * cov * cov)).ceil())
}

/// `levels.csv`: every level of every repetition of every subset simulation.
pub fn write_levels(path: &Path, s: &Study, o: &RareOutcome) -> Res {
    let mut w = csv::Writer::from_path(path)?;
    let mut h = key_header(s);
    h.extend(
        [
            "repetition",
            "level",
            "threshold",
            "p",
            "gamma",
            "cov",
            "runs",
            "acceptance",
            "max_g",
        ]
        .map(String::from),
    );
    w.write_record(&h)?;
    for rp in &o.problems {
        let levels = rp
            .reps
            .iter()
            .enumerate()
            .flat_map(|(rep, r)| r.levels.iter().map(move |l| (rep, l)));
        for (rep, l) in levels {
            let mut row = rp.problem.key_row(s);
            row.push(rep.to_string());
            for x in [
                l.level as f64,
                l.threshold,
                l.p,
                l.gamma,
                l.cov,
                l.runs as f64,
                l.acceptance,
                l.max_g,
            ] {
                row.push(x.to_string());
            }
            w.write_record(&row)?;
        }
    }
    w.flush()?;
    Ok(())
}
