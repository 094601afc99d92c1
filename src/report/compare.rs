//! The folder of `mc-study compare`: `compare.md` and `report.html` (how the two folders'
//! runs are paired, a sentence per common controller and cell, the table) and
//! `compare.csv`, written whole into a temporary folder and moved into place.

use std::fmt::Write as _;
use std::path::Path;

use super::format::g;
use crate::results::compare::{self as tables, Row};
use crate::results::folder::Kind;
use crate::results::write::{WriteError, atomic_dir, io};
use crate::study::Study;

fn write_err(e: impl std::fmt::Display) -> WriteError {
    WriteError::Derive(anyhow::anyhow!("{e}"))
}

/// A probability in per cent, one decimal.
fn pct(x: f64) -> String {
    format!("{:.1} %", 100.0 * x)
}

/// A difference of probabilities in percentage points with its interval.
fn points(d: (f64, f64, f64)) -> String {
    format!(
        "{:+.1} points [{:+.1}, {:+.1}]",
        100.0 * d.0,
        100.0 * d.1,
        100.0 * d.2
    )
}

/// A number, with the infinities signed.
fn num(x: f64) -> String {
    if x == f64::NEG_INFINITY {
        "−∞".into()
    } else {
        g(Some(x))
    }
}

/// A value of `ub` in words: `∞` where the quantile reaches diverged runs.
fn ub_text(x: f64) -> String {
    if x.is_infinite() {
        "∞".into()
    } else {
        format!("{} rad", g(Some(x)))
    }
}

fn cell_text(s: &Study, cell: u64) -> String {
    s.sweep
        .iter()
        .zip(s.cell_values(cell))
        .map(|(a, x)| format!("{} = {x}", a.key))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The sentence of one controller and cell.
fn sentence(s: &Study, r: &Row) -> String {
    let cell = if s.sweep.is_empty() {
        String::new()
    } else {
        format!(" ({})", cell_text(s, r.cell))
    };
    let (pa, pb) = (
        r.fail_a as f64 / r.n_a.max(1) as f64,
        r.fail_b as f64 / r.n_b.max(1) as f64,
    );
    // A difference is claimed where the interval excludes 0 and, paired, McNemar's exact
    // test agrees at 5 % (near the edge Newcombe's interval can be the narrower of the two).
    let interval = r.diff.1 > 0.0 || r.diff.2 < 0.0;
    let test = r.p_value.is_none_or(|p| p < 0.05);
    let dir = if r.diff.0 < 0.0 { "less" } else { "more" };
    let verdict = match (interval, test) {
        (true, true) => format!("B fails {dir} often"),
        (true, false) => format!(
            "not shown: the interval excludes 0, but McNemar's exact test does not confirm it at 5 % (p = {})",
            g(r.p_value)
        ),
        (false, _) => "no difference shown at 95 %".into(),
    };
    let how = match (r.paired, r.p_value) {
        (Some(t), Some(p)) => format!(
            "paired on {} plants: {} fail only with A, {} only with B; McNemar's exact p = {}",
            t.n(),
            t.first,
            t.second,
            g(Some(p))
        ),
        _ => format!("independent runs, {} and {}", r.n_a, r.n_b),
    };
    let mut q = String::new();
    for &(p, qa, qb, d) in &r.quantiles {
        let label = format!("p{}", (p * 100.0).round());
        let _ = write!(q, " {label} of ub: A {}, B {}", ub_text(qa), ub_text(qb));
        match d {
            Some((x, lo, hi)) if x.is_finite() => {
                let _ = write!(q, ", B − A = {} rad [{}, {}];", num(x), num(lo), num(hi));
            }
            _ => q.push(';'),
        }
    }
    format!(
        "- **{}**{cell}: fails in {} of the runs with B against {} with A, B − A = {} ({how}): {verdict}.{}",
        r.controller,
        pct(pb),
        pct(pa),
        points(r.diff),
        q.trim_end_matches(';')
    )
}

/// Writes the comparison of folder `a` (study `sa`) and `b` to `dir`.
pub fn write(
    sa: &Study,
    (a, b): (&Path, &Path),
    pairing: &Result<(), String>,
    notes: &str,
    rows: &[Row],
    dir: &Path,
    force: bool,
) -> Result<(), WriteError> {
    atomic_dir(dir, force, Kind::Compare, |tmp| {
        tables::write_csv(&tmp.join("compare.csv"), sa, rows).map_err(write_err)?;
        let mut md = String::new();
        let _ = writeln!(md, "# Comparison: B against A\n");
        let _ = writeln!(
            md,
            "- A: `{}`\n- B: `{}`\n",
            super::text::md_text(&a.display().to_string()),
            super::text::md_text(&b.display().to_string())
        );
        if a == b {
            md.push_str(
                "**A and B are the same folder**: every difference is 0 by construction.\n\n",
            );
        }
        match pairing {
            Ok(()) => md.push_str("The two folders drew the same plants (the same seed, samples, sampling and `[random]` laws on the same cells), so each plant's run with A is set beside its run with B: the failure probabilities' difference has Newcombe's square-and-add interval for paired proportions, and McNemar's exact test counts the plants that fail with one design only.\n\n"),
            Err(why) => { let _ = writeln!(md, "The two folders' runs are independent ({why}): the failure probabilities' difference has Newcombe's hybrid score interval for independent proportions.\n"); }
        }
        md.push_str(notes);
        md.push_str("A run fails where it diverges. p50 and p95 of `ub` count a diverged run as ∞ (as the run's report does); their difference's interval combines each folder's distribution-free interval at 97.5 %, so it holds with at least 95 % whether the runs are paired or not (conservative). Every difference is B − A. Each controller and cell is judged at 95 % on its own: over many cells, about one in twenty of those where the designs do not differ would still show a difference.\n\n## Per controller and cell\n\n");
        for r in rows {
            let _ = writeln!(md, "{}", sentence(sa, r));
        }
        md.push_str("\n## Table\n\n| controller | cell | runs A, B | fail A | fail B | B − A [95 %] | McNemar p | p95 of ub, A | p95 of ub, B |\n|---|---|---|---|---|---|---|---|---|\n");
        for r in rows {
            let q95 = r.quantiles.iter().find(|q| q.0 == 0.95).expect("p95");
            let _ = writeln!(
                md,
                "| {} | {} | {}, {} | {} | {} | {} | {} | {} | {} |",
                r.controller,
                if sa.sweep.is_empty() {
                    "–".into()
                } else {
                    cell_text(sa, r.cell)
                },
                r.n_a,
                r.n_b,
                pct(r.fail_a as f64 / r.n_a.max(1) as f64),
                pct(r.fail_b as f64 / r.n_b.max(1) as f64),
                points(r.diff),
                r.p_value.map_or("–".into(), |p| g(Some(p))),
                ub_text(q95.1),
                ub_text(q95.2),
            );
        }
        let _ = writeln!(
            md,
            "\n*mc-study {} ({}).*",
            env!("CARGO_PKG_VERSION"),
            crate::GIT_COMMIT
        );
        std::fs::write(tmp.join("compare.md"), &md).map_err(io(tmp))?;
        super::html::write_page("comparison", &md, tmp).map_err(write_err)?;
        Ok(())
    })
}
