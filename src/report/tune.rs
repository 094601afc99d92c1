//! The folder of `mc-study tune`: `tune.md` and `report.html` (how the designs raced, per
//! controller the claim made on fresh plants against the study's own design, the
//! optimism of the race's estimate, a `[controller]` snippet) and `candidates.csv`.

use std::fmt::Write as _;
use std::path::Path;

use super::format::g;
use crate::analysis::compare::{Paired, Z95, quantile, quantile_interval};
use crate::analysis::stats::clopper_pearson;
use crate::results::folder::Kind;
use crate::results::tune::{self as tables, Checked, TuneOutcome, TuneProblem};
use crate::results::write::{WriteError, atomic_dir, io};
use crate::study::Study;

fn write_err(e: impl std::fmt::Display) -> WriteError {
    WriteError::Derive(anyhow::anyhow!("{e}"))
}

/// A design in words: `controller.observer.omega_n = 18.2`.
fn design_text(s: &Study, x: &[f64]) -> String {
    let t = s.tune.as_ref().expect("a tune study");
    t.design
        .iter()
        .zip(x)
        .map(|(d, v)| format!("{} = {}", d.key, g(Some(*v))))
        .collect::<Vec<_>>()
        .join(", ")
}

fn ub_text(x: f64) -> String {
    if x.is_infinite() {
        "∞".into()
    } else {
        format!("{} rad", g(Some(x)))
    }
}

/// A checked design's figures on its worst cell: the cell, the failures and runs, the
/// one-sided 95 % upper bound of its failure probability, and the quantile of `ub` with
/// its 95 % interval.
struct Figures {
    cell: usize,
    fails: u64,
    n: u64,
    upper: f64,
    q: f64,
    lo: f64,
    hi: f64,
}

fn figures(c: &Checked, q: f64) -> Figures {
    c.cells
        .iter()
        .enumerate()
        .map(|(cell, runs)| {
            let fails = runs.iter().filter(|r| r.0).count() as u64;
            let n = runs.len() as u64;
            let mut v: Vec<f64> = runs.iter().map(|r| r.1).collect();
            v.sort_by(f64::total_cmp);
            let (lo, hi) = quantile_interval(&v, q, 0.95);
            Figures {
                cell,
                fails,
                n,
                upper: clopper_pearson(fails, n, 0.90).1,
                q: quantile(&v, q).unwrap_or(f64::INFINITY),
                lo,
                hi,
            }
        })
        .max_by(|a, b| a.upper.total_cmp(&b.upper).then(a.q.total_cmp(&b.q)))
        .expect("a cell")
}

/// The snippet that sets design `x` in a study file.
fn snippet(s: &Study, x: &[f64]) -> String {
    let t = s.tune.as_ref().expect("a tune study");
    let mut out = String::from("```toml\n[controller]\n");
    for (d, v) in t.design.iter().zip(x) {
        let key = d.key.strip_prefix("controller.").unwrap_or(&d.key);
        let _ = writeln!(out, "{key} = {}", toml::Value::Float(*v));
    }
    out.push_str("```\n");
    out
}

/// One controller's section.
fn section(md: &mut String, s: &Study, o: &TuneOutcome, p: &TuneProblem) {
    let t = s.tune.as_ref().expect("a tune study");
    let qname = format!(
        "p{}",
        g(Some(t.quantile * 100.0))
            .trim_end_matches('0')
            .trim_end_matches('.')
    );
    let name = s.controllers[p.controller].name();
    let _ = writeln!(md, "## {name}\n");
    let winner = &p.checked[0];
    let own = p
        .checked
        .iter()
        .find(|c| c.candidate == 0)
        .expect("the study's own design is checked");
    let fw = figures(winner, t.quantile);
    let cell = |f: &Figures| {
        if s.sweep.is_empty() {
            String::new()
        } else {
            let at: Vec<String> = s
                .sweep
                .iter()
                .zip(s.cell_values(f.cell as u64))
                .map(|(a, x)| format!("{} = {x}", a.key))
                .collect();
            format!(" (worst cell: {})", at.join(", "))
        }
    };
    let _ = writeln!(
        md,
        "**With {}**{}, on {} fresh plants per cell (seed {}){}: the failure probability is at most {:.2} % (one-sided 95 % upper bound; {} of {} diverged) and {qname} of ub {} [{}, {}].",
        design_text(s, &o.candidates[winner.candidate].values),
        if winner.candidate == 0 {
            " (the study's own design won the race)"
        } else {
            ""
        },
        t.verify,
        o.verify_seed,
        cell(&fw),
        100.0 * fw.upper,
        fw.fails,
        fw.n,
        ub_text(fw.q),
        ub_text(fw.lo),
        ub_text(fw.hi),
    );
    if winner.candidate != 0 {
        let fo = figures(own, t.quantile);
        // Paired on the winner's worst cell: the same fresh plants.
        let tab = Paired::of(
            own.cells[fw.cell]
                .iter()
                .zip(&winner.cells[fw.cell])
                .map(|(a, b)| (a.0, b.0)),
        );
        let (lo, hi) = tab.newcombe(Z95);
        let (pa, pb) = tab.p();
        let _ = writeln!(
            md,
            "The study's own design ({}){}: at most {:.2} % ({} of {} diverged), {qname} of ub {}. On the same plants{}, the tuned design's failure probability minus the own design's is {:+.1} points [{:+.1}, {:+.1}] (Newcombe, paired; {} plants fail only with the own design, {} only with the tuned one; McNemar's exact p = {}).",
            design_text(s, &o.candidates[0].values),
            cell(&fo),
            100.0 * fo.upper,
            fo.fails,
            fo.n,
            ub_text(fo.q),
            cell(&fw),
            100.0 * (pb - pa),
            -100.0 * hi,
            -100.0 * lo,
            tab.first,
            tab.second,
            g(Some(tab.mcnemar())),
        );
    }
    let rec = &p.race.records[winner.candidate];
    let tuning_q = rec.quantile(t.quantile);
    let _ = writeln!(
        md,
        "\nThe race's own estimate on its {} plants per cell, which chose the design: {qname} of ub {}, failure fraction {:.2} %; on the fresh plants {} and {:.2} %: the race's estimate minus the fresh one is {} in {qname} (negative: the race was optimistic about its choice).\n",
        rec.n(),
        ub_text(tuning_q),
        100.0 * rec.fail_frac(),
        ub_text(fw.q),
        100.0 * fw.fails as f64 / fw.n.max(1) as f64,
        if tuning_q.is_finite() && fw.q.is_finite() {
            format!("{} rad", g(Some(tuning_q - fw.q)))
        } else {
            "not a number (an estimate is ∞)".into()
        },
    );
    let _ = writeln!(
        md,
        "To use it:\n\n{}",
        snippet(s, &o.candidates[winner.candidate].values)
    );
    if let Some(r) = p.checked.get(1).filter(|c| c.candidate != 0) {
        let fr = figures(r, t.quantile);
        let _ = writeln!(
            md,
            "The runner-up ({}) on the same fresh plants: at most {:.2} %, {qname} of ub {}.\n",
            design_text(s, &o.candidates[r.candidate].values),
            100.0 * fr.upper,
            ub_text(fr.q)
        );
    }
}

/// Writes the folder of a finished tune to `dir`.
pub fn write(s: &Study, o: &TuneOutcome, dir: &Path, force: bool) -> Result<(), WriteError> {
    let t = s.tune.as_ref().expect("a tune study");
    atomic_dir(dir, force, Kind::Tune, |tmp| {
        tables::write_candidates(&tmp.join("candidates.csv"), s, o).map_err(write_err)?;
        let mut md = String::new();
        let _ = writeln!(md, "# Tuning: {}\n", s.name);
        if !s.description.is_empty() {
            let _ = writeln!(md, "{}\n", super::text::md_text(&s.description));
        }
        let _ = writeln!(
            md,
            "{} candidate designs of {} (the study's own values and Sobol' points over the bounds) raced by successive halving: every candidate ran the same {} plants per cell (common random numbers), and each round kept the better half and ran it on as many new plants again, up to {} per cell. A candidate ranks first by whether at most study.p_fail_max = {} of its runs diverge in every cell, then by the quantile {} of ub over its worst cell (a diverged run as ∞). The claim below is not made on the plants the design was chosen on: the winner, the runner-up and the study's own design ran again on {} fresh plants per cell.\n",
            o.candidates.len(),
            t.design
                .iter()
                .map(|d| format!("`{}` in [{}, {}]", d.key, g(Some(d.min)), g(Some(d.max))))
                .collect::<Vec<_>>()
                .join(", "),
            t.samples,
            t.max_samples,
            s.p_fail_max,
            t.quantile,
            t.verify,
        );
        let _ = writeln!(
            md,
            "{} runs on {} in {:.1} s ({:.0} runs/s). Every candidate's race is in `candidates.csv`. Not yet in this version: the margin objective, the trade-off chart.\n",
            o.runs,
            o.engine,
            o.wall_s,
            o.runs as f64 / o.wall_s.max(1e-9)
        );
        for p in &o.problems {
            section(&mut md, s, o, p);
        }
        let _ = writeln!(
            md,
            "*mc-study {} ({}).*",
            env!("CARGO_PKG_VERSION"),
            crate::GIT_COMMIT
        );
        std::fs::write(tmp.join("tune.md"), &md).map_err(io(tmp))?;
        std::fs::write(tmp.join("study.toml"), &s.resolved).map_err(io(tmp))?;
        super::html::write_page(&s.name, &md, tmp).map_err(write_err)?;
        Ok(())
    })
}
