//! The folders of `mc-study search` (`search.md`, `worst.csv`, `generations.csv`, the
//! progress chart and the worst runs' traces) and `mc-study rare` (`rare.md`, `rare.csv`,
//! `levels.csv`, the levels chart), written whole into a temporary folder and moved into
//! place.

use std::fmt::Write as _;
use std::path::Path;

use super::format::{coord, g};
use super::plots;
use crate::analysis::search::Score;
use crate::analysis::subset::Basis;
use crate::model::TraceRow;
use crate::results::folder::Kind;
use crate::results::search::{self as tables, Found, RareOutcome, SearchOutcome};

use crate::results::write::{WriteError, atomic_dir, io};
use crate::study::{P, Study};

/// A score as the report says it: its value with unit, or when it diverged.
fn score_text(s: &Study, f: &Found) -> String {
    let unit = s.search_settings().objective.unit();
    match f.score {
        Score { diverged: true, .. } => {
            format!("diverged at {} s", g(f.run().diverged_at))
        }
        Score { value, .. } => format!("{} {unit}", g(Some(value))),
    }
}

/// Plain sampling's worst as the report says it: [`score_text`], marked where its draws
/// lie outside the searched box (an untruncated normal or lognormal side beyond
/// `search.sigmas`), which the search could not have reached.
fn plain_text(s: &Study, f: &Found) -> String {
    let outside = s
        .search_box()
        .iter()
        .zip(&f.values)
        .any(|(&(lo, hi), &x)| x < lo || x > hi);
    if outside {
        format!("{} (outside the searched box)", score_text(s, f))
    } else {
        score_text(s, f)
    }
}

/// The ratio of the search's worst to plain sampling's, in words.
fn versus(w: &Found, p: &Found) -> String {
    match (w.score.diverged, p.score.diverged) {
        (true, false) => "diverged; plain sampling did not".into(),
        (false, true) => "plain sampling diverged; the search did not".into(),
        (true, true) => {
            if w.score.value > p.score.value {
                "both diverged, the search's earlier".into()
            } else if w.score.value == p.score.value {
                "both diverged at the same time".into()
            } else {
                "both diverged, plain sampling's earlier".into()
            }
        }
        (false, false) if p.score.value > 0.0 => {
            format!("{:.2}× plain sampling's", w.score.value / p.score.value)
        }
        _ => "–".into(),
    }
}

fn cell_text(s: &Study, cell: u64) -> String {
    if s.sweep.is_empty() {
        return "–".into();
    }
    s.sweep
        .iter()
        .zip(s.cell_values(cell))
        .map(|(a, x)| format!("{} = {}", a.key, coord(x)))
        .collect::<Vec<_>>()
        .join(", ")
}

fn header(md: &mut String, s: &Study, what: &str) {
    let _ = writeln!(md, "# {what}: {}\n", s.name);
    if !s.description.is_empty() {
        let _ = writeln!(md, "{}\n", super::text::md_text(&s.description));
    }
}

/// The line that says how many runs took how long, on which engine, at what rate.
fn speed(md: &mut String, runs: u64, engine: &str, wall_s: f64, steps_per_run: f64) {
    let _ = writeln!(
        md,
        "{runs} runs on {engine} in {wall_s:.1} s: {:.3e} instance-steps/s, {:.0} runs/s.\n",
        runs as f64 * steps_per_run / wall_s.max(1e-9),
        runs as f64 / wall_s.max(1e-9)
    );
}

fn write_err(e: impl std::fmt::Display) -> WriteError {
    WriteError::Derive(anyhow::anyhow!("{e}"))
}

/// Writes the folder of a finished search to `dir`; `traces`: per controller (index), the
/// cell of its worst run and that run's trace.
pub fn write_search(
    s: &Study,
    o: &SearchOutcome,
    traces: &[(usize, u64, Vec<TraceRow>)],
    dir: &Path,
    force: bool,
) -> Result<(), WriteError> {
    atomic_dir(dir, force, Kind::Search, |tmp| {
        tables::write_worst(&tmp.join("worst.csv"), s, o).map_err(write_err)?;
        tables::write_generations(&tmp.join("generations.csv"), s, o).map_err(write_err)?;
        let charts = tmp.join("charts");
        std::fs::create_dir(&charts).map_err(io(&charts))?;
        let mut md = String::new();
        header(&mut md, s, "Worst-case search");
        search_intro(&mut md, s, o);
        let worst_of = worst_per_controller(&mut md, s, o);
        replay_and_every_search(&mut md, s, o, &worst_of);
        progress_chart(&charts, s, o)?;
        md.push_str("\n## How the search went\n\n![The worst found so far per generation](charts/search.png)\n\nOne line per cell: the search solid, plain sampling dashed grey, each at the runs it had spent; a diverged worst is drawn on the band at the top.\n\n");
        worst_traces(&mut md, tmp, &charts, s, o, traces)?;
        let _ = writeln!(
            md,
            "*mc-study {} ({}).*",
            env!("CARGO_PKG_VERSION"),
            crate::GIT_COMMIT
        );
        std::fs::write(tmp.join("search.md"), md).map_err(io(tmp))?;
        Ok(())
    })
}

/// What the generations of a search of `g` generations do ([`Cmaes::phase_of`]).
///
/// [`Cmaes::phase_of`]: crate::analysis::search::Cmaes::phase_of
fn schedule_text(g: usize) -> String {
    let design = "a space-filling design (the box's vertices and scrambled Sobol' points)";
    let scan = "scans each key over its whole range through the design's worst point, the others held (where the worst lies on a face or inside the box rather than at a vertex, a scan can reach it or its neighbourhood)";
    let cmaes = format!(
        "CMA-ES starts from the best point so far and restarts from it with half its step whenever {} generations pass without a more severe run",
        crate::analysis::search::PATIENCE
    );
    match g {
        1 => format!("Its one generation is {design}."),
        2 => format!(
            "Generation 0 is {design}; generation 1 is CMA-ES's, started at the design's worst point."
        ),
        3 => format!(
            "Generation 0 is {design}; generation 1 {scan}; generation 2 is CMA-ES's, from the best point so far."
        ),
        _ => format!(
            "Generation 0 is {design}; generation 1 {scan}; then {cmaes}; the last generation scans each key over a tenth of the box either side of the best point."
        ),
    }
}

/// What was searched, how fast, and the box.
fn search_intro(md: &mut String, s: &Study, o: &SearchOutcome) {
    let set = s.search_settings();
    let n = o.problems.len();
    let per = o.problems.first().map_or(0, |p| p.search.runs);
    let steps = s.steps_per_job() as f64;
    let _ = writeln!(
        md,
        "The worst run inside the study's uncertainty set, searched for rather than sampled: for each controller and sweep cell, the search maximised **{}** ({}) over the box the `[random]` keys span, {} generations of {} candidates ({per} runs per search, {n} searches). {} What the search found is a lower bound on the box's worst case: the box holds a plant at least this bad (for a divergence, one that diverges at least this early), and nothing proves that no worse one lies in it. Beside each search, plain sampling ran as many runs: the study's own draws, samples 0 to {} of the cell, as `mc-study run --set study.samples={per}` makes them. A diverged run is worse than any bounded one, and an earlier divergence worse than a later.\n",
        set.objective.name(),
        set.objective.meaning(),
        set.generations,
        set.population,
        schedule_text(set.generations as usize),
        per.saturating_sub(1),
    );
    speed(md, o.runs, &o.engine, o.wall_s, steps);
    md.push_str("## The searched box\n\n| key | searched from | to | distribution of plain sampling |\n|---|---|---|---|\n");
    for (r, (lo, hi)) in s.random.iter().zip(s.search_box()) {
        let _ = writeln!(
            md,
            "| `{}` | {} | {} | `{}` |",
            r.key,
            g(Some(lo)),
            g(Some(hi)),
            r.dist
        );
    }
    let _ = writeln!(
        md,
        "\nAn untruncated side of a normal or lognormal draw is cut at {} standard deviations (`search.sigmas`). Encoder noise, where the study has it, is sample 0's in every candidate: it is not searched.\n",
        set.sigmas
    );
}

/// The worst found per controller, search against plain sampling; returns each
/// controller's worst problem.
fn worst_per_controller(md: &mut String, s: &Study, o: &SearchOutcome) -> Vec<usize> {
    let n = o.problems.len();
    md.push_str("## Worst found, per controller\n\n| controller | search: worst | in cell | plain sampling: worst | search against plain |\n|---|---|---|---|---|\n");
    let mut worst_of = Vec::new();
    for (ci, c) in s.controllers.iter().enumerate() {
        let mine: Vec<_> = o
            .problems
            .iter()
            .enumerate()
            .filter(|(_, p)| p.problem.controller == ci)
            .collect();
        let pick = |f: fn(&tables::SearchProblem) -> &Found| {
            mine.iter()
                .max_by(|a, b| {
                    f(a.1)
                        .score
                        .rank(&f(b.1).score)
                        .then(b.1.problem.cell.cmp(&a.1.problem.cell))
                })
                .map(|x| x.0)
        };
        let (Some(w), Some(p)) = (pick(|p| &p.worst), pick(|p| &p.plain)) else {
            continue;
        };
        let (wp, pp) = (&o.problems[w], &o.problems[p]);
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} (cell {}) | {} |",
            c.name(),
            score_text(s, &wp.worst),
            wp.problem.cell,
            plain_text(s, &pp.plain),
            pp.problem.cell,
            versus(&wp.worst, &pp.plain)
        );
        worst_of.push(w);
    }
    let count = |o_: std::cmp::Ordering| {
        o.problems
            .iter()
            .filter(|p| p.worst.score.rank(&p.plain.score) == o_)
            .count()
    };
    let (won, tied, lost) = (
        count(std::cmp::Ordering::Greater),
        count(std::cmp::Ordering::Equal),
        count(std::cmp::Ordering::Less),
    );
    let _ = writeln!(
        md,
        "\nSearch against plain sampling at the same number of runs: in {won} of {n} problems the search found a more severe run than any plain sampling drew (the search did better), in {tied} an equally severe one, and in {lost} plain sampling drew a more severe run than the search found.{}\n",
        same_problems(s, o)
    );
    worst_of
}

/// " Cells … repeat one problem", for each controller whose searches over the cells all
/// found the very same run (the swept key does not act on it); else nothing.
fn same_problems(s: &Study, o: &SearchOutcome) -> String {
    let mut out = String::new();
    for (ci, c) in s.controllers.iter().enumerate() {
        let mine: Vec<_> = o
            .problems
            .iter()
            .filter(|p| p.problem.controller == ci)
            .collect();
        let same = mine.len() > 1
            && mine.iter().all(|p| {
                p.worst.values == mine[0].worst.values
                    && p.worst.score == mine[0].worst.score
                    && p.plain.score == mine[0].plain.score
            });
        if same {
            let _ = write!(
                out,
                " {}'s {} cells found the very same worst run and plain sampling the same worst: the swept key does not act on it, so they count as {} problems but are one.",
                c.name(),
                mine.len(),
                mine.len()
            );
        }
    }
    out
}

/// How to replay each controller's worst run, and every search's result.
fn replay_and_every_search(md: &mut String, s: &Study, o: &SearchOutcome, worst_of: &[usize]) {
    md.push_str("## Replay\n\nEach controller's worst run, integrated again by `mc-study sim` (exactly: the values are written in full):\n\n");
    for &w in worst_of {
        let p = &o.problems[w];
        let _ = writeln!(
            md,
            "- {} (cell {}):\n\n  ```\n  {}\n  ```\n",
            p.problem.name(s),
            p.problem.cell,
            o.replay[w]
        );
    }
    md.push_str("`worst.csv` holds every search's worst run with its values, metrics and replay command.\n\n");
    md.push_str("## Every search\n\n*How it was found*: what the design of generation 0 found, then each generation that found a more severe run, what it did and by how much it raised the worst (ub's relative rise; for a divergence, how much earlier).\n\n| controller | cell | swept | search: worst | found in generation | how it was found | plain sampling: worst | search against plain |\n|---|---|---|---|---|---|---|---|\n");
    for p in &o.problems {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} |",
            p.problem.name(s),
            p.problem.cell,
            cell_text(s, p.problem.cell),
            score_text(s, &p.worst),
            p.worst.generation,
            improvements(s, p),
            plain_text(s, &p.plain),
            versus(&p.worst, &p.plain)
        );
    }
}

/// What each generation added to a search: the design's worst, then each generation that
/// found a more severe run (its phase and the rise).
fn improvements(s: &Study, p: &tables::SearchProblem) -> String {
    let t_end = s.nominal.get(P::DURATION);
    let show = |x: &Score| {
        if x.diverged {
            format!("diverged at {} s", g(Some(t_end - x.value)))
        } else {
            g(Some(x.value))
        }
    };
    let h = &p.search.history;
    let Some(first) = h.first() else {
        return "–".into();
    };
    let mut out = vec![format!("design: {}", show(&first.best_so_far))];
    for w in h.windows(2) {
        let (a, b) = (&w[0].best_so_far, &w[1].best_so_far);
        if !b.rank(a).is_gt() {
            continue;
        }
        let rise = match (a.diverged, b.diverged) {
            (false, true) => "diverged".to_string(),
            (true, true) => format!("{} ms earlier", g(Some(1e3 * (b.value - a.value)))),
            _ if a.value > 0.0 => format!("+{} %", g(Some(100.0 * (b.value / a.value - 1.0)))),
            _ => show(b),
        };
        out.push(format!(
            "{} (gen {}): {rise}",
            w[1].phase.label(),
            w[1].generation
        ));
    }
    if out.len() == 1 {
        out.push("no later generation found worse".into());
    }
    if h.iter().all(|x| x.diverged == p.search.config.population) {
        out.push(
            "every candidate diverged, so the runs are ranked by divergence time alone".into(),
        );
    }
    out.join("; ")
}

/// The chart of the worst found so far, per generation and cell.
fn progress_chart(charts: &Path, s: &Study, o: &SearchOutcome) -> Result<(), WriteError> {
    let set = s.search_settings();
    let panels: Vec<(String, Vec<plots::Progress>)> = s
        .controllers
        .iter()
        .enumerate()
        .map(|(ci, c)| {
            let series = o
                .problems
                .iter()
                .filter(|p| p.problem.controller == ci)
                .map(|p| {
                    let v = |sc: &Score| (!sc.diverged).then_some(sc.value);
                    plots::Progress {
                        label: cell_text(s, p.problem.cell),
                        runs: p.search.history.iter().map(|h| h.runs as f64).collect(),
                        search: p.search.history.iter().map(|h| v(&h.best_so_far)).collect(),
                        plain: p.plain_history.iter().map(v).collect(),
                    }
                })
                .collect();
            (c.name().to_string(), series)
        })
        .collect();
    let label = format!(
        "worst {} so far [{}]",
        set.objective.name(),
        set.objective.unit()
    );
    plots::search_progress(
        &charts.join("search"),
        &format!(
            "Worst {} found: search against plain sampling",
            set.objective.name()
        ),
        &label,
        &panels,
    )
    .map_err(write_err)?;
    Ok(())
}

/// Each controller's worst run: its trace as CSV and its chart.
fn worst_traces(
    md: &mut String,
    tmp: &Path,
    charts: &Path,
    s: &Study,
    o: &SearchOutcome,
    traces: &[(usize, u64, Vec<TraceRow>)],
) -> Result<(), WriteError> {
    for (ci, cell, rows) in traces {
        let name = s.controllers[*ci].name();
        let stem = format!("worst-{name}");
        crate::results::trace::write(&tmp.join(format!("{stem}.csv")), rows).map_err(io(tmp))?;
        let p = o
            .problems
            .iter()
            .find(|p| p.problem.controller == *ci && p.problem.cell == *cell)
            .expect("a problem");
        let spec = s.spec_from(&s.params_at(*cell, &p.worst.values), 0, s.controllers[*ci]);
        let title = format!(
            "{name}: the worst run found, cell {cell}, true delay {} ms",
            coord(1e3 * spec.delay_steps as f64 * s.nominal.get(P::H))
        );
        plots::trace(
            &charts.join(&stem),
            rows,
            &plots::TraceInfo::of(s, title, spec.arm.umax),
        )
        .map_err(write_err)?;
        let _ = writeln!(md, "![{name}'s worst run](charts/{stem}.png)\n");
    }
    Ok(())
}

/// Writes the folder of a finished `rare` to `dir`.
pub fn write_rare(s: &Study, o: &RareOutcome, dir: &Path, force: bool) -> Result<(), WriteError> {
    atomic_dir(dir, force, Kind::Rare, |tmp| {
        tables::write_rare(&tmp.join("rare.csv"), s, o).map_err(write_err)?;
        tables::write_levels(&tmp.join("levels.csv"), s, o).map_err(write_err)?;
        let charts = tmp.join("charts");
        std::fs::create_dir(&charts).map_err(io(&charts))?;
        let set = s.rare_settings();
        let mut md = String::new();
        header(&mut md, s, "Failure probabilities");
        let failure = match set.ub_fail {
            Some(c) => format!(
                "the run diverges or its ultimate bound `ub` reaches {} rad",
                coord(c)
            ),
            None => format!(
                "the run diverges (‖e‖ exceeds e_fail = {} rad, or the state goes non-finite)",
                coord(s.nominal.get(P::E_FAIL))
            ),
        };
        let steps = s.steps_per_job() as f64;
        let _ = writeln!(
            md,
            "The probability, under the study's `[random]` distributions, that {failure}: estimated for each controller and sweep cell by {} independent subset simulations, each with {} runs per level, conditional probability p0 = {} and at most {} levels after plain Monte Carlo. The limit state is G = ub / {} for a bounded run, and for a diverged one {} plus how early it diverged, (T − t_div) / T; a run fails where G ≥ 1. Encoder noise, where the study has it, is sample 0's in every run.\n",
            set.repetitions,
            set.runs,
            set.p0,
            set.max_levels,
            set.ub_fail.map_or("e_fail".to_string(), coord),
            set.ub_fail.map_or("1".to_string(), |c| format!(
                "max(1, e_fail / {})",
                coord(c)
            )),
        );
        speed(&mut md, o.runs, &o.engine, o.wall_s, steps);
        md.push_str(&rare_estimates(s, o));
        md.push_str(&levels_chart(&charts, s, o)?);
        md.push_str("\n## Levels\n\n![The estimated probability of reaching each level](charts/levels.png)\n\nOne line per repetition of each controller and cell, in the controller's colour: the probability of reaching each intermediate level of G, their product at G = 1 that repetition's failure probability. `levels.csv` holds each repetition's levels: threshold, conditional probability, chain correlation factor γ, CoV, runs and acceptance rate.\n\n");
        let _ = writeln!(
            md,
            "*mc-study {} ({}).*",
            env!("CARGO_PKG_VERSION"),
            crate::GIT_COMMIT
        );
        std::fs::write(tmp.join("rare.md"), md).map_err(io(tmp))?;
        Ok(())
    })
}

/// The estimates' section of `rare.md`: how they are made, and a row per problem.
fn rare_estimates(s: &Study, o: &RareOutcome) -> String {
    let set = s.rare_settings();
    let plain = set.runs * set.repetitions;
    let mut md = format!(
        "## Estimates\n\nP(fail) is the mean of the {} repetitions' estimates; its coefficient of variation (CoV) is the one their spread shows, s / (√R · P), and the 95 % interval is P · exp(±t σ) with σ² = ln(1 + CoV²) and Student's t for R − 1 = {} degrees of freedom (with R = 8, over 100 studies of the linear limit state at 1e-3, 1e-5 and 1e-7 it held the exact probability in 89 to 98 % of them; on the model near 1e-2 the spread between studies was 1.6 times the CoV stated, so read intervals there as too narrow: the tables are in the tool's docs/search.md). *One simulation's CoV* sets the spread seen against what Au and Beck's formula states for a single simulation, which leaves out the correlation between levels (on the linear limit state it errs low by 1.1 to 1.4 times; on one problem, with R values, either may come out larger). Where every repetition stopped at plain Monte Carlo (at least p0 · runs failures among its first runs), P is the pooled fraction of the {plain} runs with its exact Clopper–Pearson interval. Where no repetition reached a failure, subset simulation proves nothing about how small P is: the only bound is plain Monte Carlo's, no failure in the {plain} runs of the repetitions' level 0, so P ≤ 1 − 0.05^(1/{plain}) at 95 % (one-sided; about 3 / {plain}). *Plain MC runs* is what plain Monte Carlo would need for the CoV stated, (1 − P) / (P · CoV²), beside the runs spent; it inherits the CoV's own uncertainty (estimated from R values, the CoV is uncertain by about 1 / √(2 (R − 1)), {:.0} % here, and the figure by twice that).\n\n| controller | cell | swept | P(fail) | 95 % interval | CoV | one simulation's CoV: seen / Au–Beck | reached failure | runs | plain MC runs for that CoV |\n|---|---|---|---|---|---|---|---|---|---|\n",
        set.repetitions,
        set.repetitions - 1,
        100.0 / (2.0 * (set.repetitions as f64 - 1.0)).sqrt(),
    );
    let cov = |x: f64| {
        if x.is_finite() {
            format!("{x:.2}")
        } else {
            "–".into()
        }
    };
    for r in &o.problems {
        let c = &r.combined;
        let (pt, iv) = match c.basis {
            Basis::NoFailure => (
                format!(
                    "no failure in any repetition: ≤ {} (95 %, one-sided, from the {plain} runs of their level 0)",
                    g(Some(c.bound))
                ),
                format!("≤ {} (one-sided)", g(Some(c.bound))),
            ),
            Basis::Plain => (
                format!(
                    "{} (plain MC: {:.0} of {plain})",
                    g(Some(c.p)),
                    c.p * plain as f64
                ),
                format!("[{}, {}]", g(Some(c.lo)), g(Some(c.hi))),
            ),
            Basis::Spread => (
                g(Some(c.p)),
                format!("[{}, {}]", g(Some(c.lo)), g(Some(c.hi))),
            ),
        };
        let _ = writeln!(
            md,
            "| {} | {} | {} | {pt} | {iv} | {} | {} / {} | {} of {} | {} | {} |",
            r.problem.name(s),
            r.problem.cell,
            cell_text(s, r.problem.cell),
            cov(c.cov),
            cov(c.cov_one),
            cov(c.cov_stated),
            c.reached,
            c.repetitions,
            c.runs,
            tables::plain_runs(c.p, c.cov).map_or("–".into(), |n| format!("{n:.0}"))
        );
    }
    md
}

/// The chart of every repetition's levels, and its section.
fn levels_chart(charts: &Path, s: &Study, o: &RareOutcome) -> Result<String, WriteError> {
    let lines: Vec<plots::Level> = o
        .problems
        .iter()
        .flat_map(|r| r.reps.iter().map(move |x| (r.problem, x)))
        .map(|(p, r)| {
            let mut pts = Vec::new();
            let mut acc = 1.0;
            for (i, l) in r.levels.iter().enumerate() {
                acc *= l.p;
                let b = r.levels.get(i + 1).map_or(1.0, |n| n.threshold);
                pts.push((b, acc));
            }
            plots::Level {
                controller: p.name(s).to_string(),
                cell: cell_text(s, p.cell),
                points: pts,
            }
        })
        .collect();
    plots::exceedance(
        &charts.join("levels"),
        "Subset simulation: the probability of each level",
        "limit state G (1: failure)",
        &lines,
    )
    .map_err(write_err)?;
    Ok("\n".to_string())
}
