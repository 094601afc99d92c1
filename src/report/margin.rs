//! The folder of `mc-study margin`: `margin.md` and `report.html` (what was pushed and
//! how, a sentence per controller and cell, the quantiles with their intervals beside the
//! nominal linear loop's margin, the empirical CDFs), `margins.csv` and `quantiles.csv`,
//! written whole into a temporary folder and moved into place.

use std::fmt::Write as _;
use std::path::Path;

use super::format::{coord, g};
use super::plots::{self, MarginSeries};
use crate::analysis::bracket::Outcome;
use crate::analysis::tolerated::{Quantile, dkw_epsilon, tolerated};
use crate::results::folder::Kind;
use crate::results::margin::{self as tables, MarginOutcome};
use crate::results::search::Problem;
use crate::results::write::{WriteError, atomic_dir, io};
use crate::study::jobs::plural;
use crate::study::settings::{Criterion, Margin, Side};
use crate::study::{P, Study};

/// Most ECDF charts a page draws (one per cell and side; beyond, `quantiles.csv`).
const MAX_CHARTS: usize = 12;

fn write_err(e: impl std::fmt::Display) -> WriteError {
    WriteError::Derive(anyhow::anyhow!("{e}"))
}

/// A setting of the pushed key (a range's end, the assumed delay) as typed, with its unit:
/// `120 ms`, `50 ms`, `0 ms`.
fn setting_text(m: &Margin, x: f64) -> String {
    match m.def.unit {
        "s" if x.is_finite() => format!("{} ms", coord(x * 1e3)),
        "1" => coord(x),
        u => format!("{} {u}", coord(x)),
    }
}

/// A value of the pushed key with its unit: milliseconds for a time in seconds.
pub fn value_text(m: &Margin, x: f64) -> String {
    if m.def.unit == "s" && x.is_finite() {
        let ms = x * 1e3;
        if ms.abs() >= 100.0 {
            format!("{ms:.1} ms")
        } else {
            format!("{ms:.2} ms")
        }
    } else {
        match x {
            // A ratio (`plant.ka`) has no unit to print.
            x if x.is_finite() && m.def.unit == "1" => g(Some(x)),
            x if x.is_finite() => format!("{} {}", g(Some(x)), m.def.unit),
            _ => "–".into(),
        }
    }
}

/// A tolerated value in words: its value, or what an infinite end means on `side`.
fn tolerated_text(m: &Margin, x: f64, side: Side) -> String {
    let worst = match side {
        Side::Up => f64::NEG_INFINITY,
        Side::Down => f64::INFINITY,
    };
    if x == worst {
        "fails at own value".into()
    } else if x.is_infinite() {
        format!("beyond {}", value_text(m, m.end(side)))
    } else {
        value_text(m, x)
    }
}

/// An interval's end in words: `unbounded` where the sample is too small to bound that
/// side (`bounded` false), else the order statistic's value in words ([`tolerated_text`]).
fn end_text(m: &Margin, x: f64, side: Side, bounded: bool) -> String {
    if bounded {
        tolerated_text(m, x, side)
    } else {
        "unbounded".into()
    }
}

fn quantile_text(m: &Margin, q: &Quantile, side: Side) -> String {
    format!(
        "{} [{}, {}]",
        tolerated_text(m, q.value, side),
        end_text(m, q.lo, side, q.lo_rank.is_some()),
        end_text(m, q.hi, side, q.hi_rank.is_some())
    )
}

/// The nominal linear loop's margin of `p` on `side`, in words.
fn linear_text(s: &Study, o: &MarginOutcome, p: Problem, side: Side) -> String {
    let m = s.margin.as_ref().expect("a margin study");
    match o.linear_of(p, side).map(|l| l.outcome) {
        None | Some(None) => "not defined (the linear loop does not depend on this key)".into(),
        Some(Some(Outcome::FailsAtStart)) => "unstable at the nominal value".into(),
        Some(Some(x)) => tolerated_text(m, tolerated(x, side), side),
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

/// What is pushed, in words: "a true delay", "plant.ka".
fn what(m: &Margin) -> String {
    match m.def.slot {
        P::DELAY => "a true delay".into(),
        _ => format!("`{}`", m.key),
    }
}

/// The assumed delay's clause where the true delay is pushed.
fn assumed(s: &Study, m: &Margin) -> String {
    if m.def.slot != P::DELAY {
        return String::new();
    }
    if s.nominal.assumed_follows_true() {
        " (the assumed delay following it)".into()
    } else {
        format!(
            " with the assumed {}",
            setting_text(m, s.nominal.get(P::ASSUMED_DELAY))
        )
    }
}

/// Writes the folder of a finished margin study to `dir`.
pub fn write(s: &Study, o: &MarginOutcome, dir: &Path, force: bool) -> Result<(), WriteError> {
    atomic_dir(dir, force, Kind::Margin, |tmp| {
        tables::write_margins(&tmp.join("margins.csv"), s, o).map_err(write_err)?;
        tables::write_quantiles(&tmp.join("quantiles.csv"), s, o).map_err(write_err)?;
        let charts = tmp.join("charts");
        std::fs::create_dir(&charts).map_err(io(&charts))?;
        let mut md = String::new();
        let _ = writeln!(md, "# Margins: {}\n", s.name);
        if !s.description.is_empty() {
            let _ = writeln!(md, "{}\n", super::text::md_text(&s.description));
        }
        method(&mut md, s, o);
        sentences(&mut md, s, o);
        quantile_tables(&mut md, s, o);
        charts_section(&mut md, &charts, s, o)?;
        let _ = writeln!(
            md,
            "*mc-study {} ({}).*",
            env!("CARGO_PKG_VERSION"),
            crate::GIT_COMMIT
        );
        std::fs::write(tmp.join("margin.md"), &md).map_err(io(tmp))?;
        std::fs::write(tmp.join("study.toml"), &s.resolved).map_err(io(tmp))?;
        super::html::write_page(&s.name, &md, tmp).map_err(write_err)?;
        Ok(())
    })
}

/// The widest scan step of any bracket: its range from its instance's own value, over the
/// scan's steps.
fn scan_step(m: &Margin, o: &MarginOutcome) -> f64 {
    o.rows
        .iter()
        .map(|r| (m.end(r.side) - r.start).abs())
        .fold(0.0, f64::max)
        / m.scan as f64
}

/// What was pushed, how, and what a margin means.
fn method(md: &mut String, s: &Study, o: &MarginOutcome) {
    let m = s.margin.as_ref().expect("a margin study");
    let sides: Vec<String> = m
        .direction
        .sides()
        .iter()
        .map(|&side| {
            format!(
                "{} to {}",
                if side == Side::Up { "up" } else { "down" },
                setting_text(m, m.end(side))
            )
        })
        .collect();
    let failure = match m.criterion {
        Criterion::Divergence => format!(
            "it diverges (‖e‖ passes e_fail = {} rad, or the state goes non-finite)",
            coord(s.nominal.get(P::E_FAIL))
        ),
        Criterion::Ub => format!(
            "it diverges or its ultimate bound `ub` passes study.ub_threshold = {} rad",
            coord(s.ub_threshold)
        ),
    };
    let _ = writeln!(
        md,
        "Each instance of the study ({} × {}: its cell and drawn plant as `mc-study run` makes them, seed {}) with each controller, `{}` pushed from the instance's own value {}{}; a run of {} s fails where {failure}. The study as run is `study.toml`.\n",
        plural(s.n_cells(), "cell"),
        plural(s.samples, "sample"),
        s.seed,
        m.key,
        sides.join(" and "),
        assumed(s, m),
        coord(s.nominal.get(P::DURATION)),
    );
    let _ = writeln!(
        md,
        "Each bracket first scans its range in {} equal steps (the instance's own value included), then bisects the first failing step until the bracket is at most {} wide. The **tolerated value** is the last value seen to pass below the first failure found: stability need not be monotone in the key, so this is the first failure *at the scan's resolution* (a step of at most {}, the widest of any instance's range); a failing window narrower than a step may lie closer. An instance that fails at its own value tolerates no push; one that passes the whole range tolerates more than it shows.\n",
        m.scan,
        value_text(m, m.tolerance),
        value_text(m, scan_step(m, o)),
    );
    let _ = writeln!(
        md,
        "Quantiles are order statistics, q_p = T(⌈n p⌉) of the sorted tolerated values T: pushed up, at least a fraction 1 − p of the instances tolerate up to q_p or more; pushed down, at least a fraction p tolerate down to q_p or further. Their distribution-free 95 % intervals are order statistics too, from the binomial law of the ranks (an end the sample is too small to bound is *unbounded*); the charts' bands are the 95 % Dvoretzky–Kiefer–Wolfowitz bands of the whole empirical CDF. The nominal linear loop's margin is the same scan and bisection on each cell's nominal parameters (drawn keys at their nominal values), failing where the spectral radius of its exact sampled-data loop is at least 1.\n",
    );
    let steps = s.steps_per_job() as f64;
    let _ = writeln!(
        md,
        "{} runs in {} rounds on {} in {:.1} s: {:.3e} instance-steps/s, {:.0} runs/s.\n",
        o.runs,
        o.rounds,
        o.engine,
        o.wall_s,
        o.runs as f64 * steps / o.wall_s.max(1e-9),
        o.runs as f64 / o.wall_s.max(1e-9)
    );
    for &c in &s.controllers {
        if let Some(why) = crate::study::inert::why(m.def, c, s.backlash, s.double_integrator) {
            let _ = writeln!(
                md,
                "`{}` cannot act on {}: {why}; its runs are the same at every push, so it fails at its own value or passes the whole range.\n",
                m.key,
                c.name()
            );
        }
    }
    super::format::inert_list(md, s, "a margin in such a key is the same for every push");
}

/// A sentence per controller, cell and side.
fn sentences(md: &mut String, s: &Study, o: &MarginOutcome) {
    let m = s.margin.as_ref().expect("a margin study");
    md.push_str("## What each controller tolerates\n\n");
    for p in Problem::all(s) {
        for &side in m.direction.sides() {
            let sm = o.summary(p, side);
            let Some(q) = sm.ninety(side) else { continue };
            let cell = if s.sweep.is_empty() {
                String::new()
            } else {
                format!(" ({})", cell_text(s, p.cell))
            };
            let dir = if side == Side::Up { "up to" } else { "down to" };
            let worst = match side {
                Side::Up => f64::NEG_INFINITY,
                Side::Down => f64::INFINITY,
            };
            let told = if q.value == -worst {
                format!(
                    "{} of {} plants pass the whole range: at least 90 % tolerate {} {dir} {} and beyond",
                    sm.beyond,
                    sm.sorted.len(),
                    what(m),
                    value_text(m, m.end(side)),
                )
            } else if q.value == worst {
                format!(
                    "{} of {} plants fail at their own value already: fewer than 90 % tolerate any push {}",
                    sm.fails_at_start,
                    sm.sorted.len(),
                    side.name()
                )
            } else {
                format!(
                    "90 % of the plants tolerate {} {dir} {}{}; {} of {} fail at their own value, {} pass the whole range",
                    what(m),
                    quantile_text(m, &q, side),
                    assumed(s, m),
                    sm.fails_at_start,
                    sm.sorted.len(),
                    sm.beyond,
                )
            };
            let _ = writeln!(
                md,
                "- **{}**{cell}, pushed {}: {told}; the nominal linear loop: {}.",
                p.name(s),
                side.name(),
                linear_text(s, o, p, side),
            );
        }
    }
    md.push('\n');
}

/// The quantiles per side: a row per controller and cell.
fn quantile_tables(md: &mut String, s: &Study, o: &MarginOutcome) {
    let m = s.margin.as_ref().expect("a margin study");
    for &side in m.direction.sides() {
        let _ = writeln!(
            md,
            "## Quantiles of the tolerated value, pushed {}\n",
            side.name()
        );
        let probs = crate::analysis::tolerated::PROBS;
        let mut head = String::from("| controller | cell | n | fail at own | beyond |");
        for p in probs {
            let _ = write!(head, " q{} [95 %] |", (p * 100.0).round());
        }
        head.push_str(" nominal linear |");
        let _ = writeln!(md, "{head}\n|{}", "---|".repeat(6 + probs.len()));
        for p in Problem::all(s) {
            let sm = o.summary(p, side);
            let mut row = format!(
                "| {} | {} | {} | {} | {} |",
                p.name(s),
                if s.sweep.is_empty() {
                    "–".into()
                } else {
                    cell_text(s, p.cell)
                },
                sm.sorted.len(),
                sm.fails_at_start,
                sm.beyond
            );
            for q in &sm.quantiles {
                let _ = write!(row, " {} |", quantile_text(m, q, side));
            }
            let _ = write!(row, " {} |", linear_text(s, o, p, side));
            let _ = writeln!(md, "{row}");
        }
        md.push('\n');
    }
}

/// The ECDF charts: one per cell and side, a line per controller.
fn charts_section(
    md: &mut String,
    charts: &Path,
    s: &Study,
    o: &MarginOutcome,
) -> Result<(), WriteError> {
    let m = s.margin.as_ref().expect("a margin study");
    md.push_str("## Empirical distributions\n\n");
    let mut drawn = 0;
    for cell in 0..s.n_cells() {
        for &side in m.direction.sides() {
            if drawn == MAX_CHARTS {
                let _ = writeln!(
                    md,
                    "(The first {MAX_CHARTS} charts are drawn; `quantiles.csv` holds every cell.)\n"
                );
                return Ok(());
            }
            let summaries: Vec<_> = (0..s.controllers.len())
                .map(|controller| {
                    let p = Problem { controller, cell };
                    let lin = o
                        .linear_of(p, side)
                        .and_then(|l| l.outcome)
                        .map(|x| tolerated(x, side));
                    (p, o.summary(p, side), lin)
                })
                .collect();
            let unit = if m.def.unit == "1" {
                String::new()
            } else {
                format!(" {}", m.def.unit)
            };
            let series: Vec<MarginSeries> = summaries
                .iter()
                .map(|(p, sm, lin)| MarginSeries {
                    controller: p.name(s),
                    sorted: &sm.sorted,
                    epsilon: dkw_epsilon(sm.sorted.len(), 0.95),
                    linear: *lin,
                    up: side == Side::Up,
                    unit: &unit,
                })
                .collect();
            let own = m.value_in(&s.cell_params(cell));
            // From the nominal value over every finite tolerated value and linear margin,
            // to the range's end only where some instance passes the whole range.
            let finite: Vec<f64> = summaries
                .iter()
                .flat_map(|(_, sm, lin)| sm.sorted.iter().copied().chain(*lin))
                .filter(|x| x.is_finite())
                .collect();
            let beyond = summaries.iter().any(|(_, sm, _)| sm.beyond > 0);
            let far = if beyond || finite.is_empty() {
                m.end(side)
            } else {
                own + 1.1
                    * finite
                        .iter()
                        .map(|x| x - own)
                        .fold(0.0_f64, |a, d| if d.abs() > a.abs() { d } else { a })
            };
            let lo = finite.iter().copied().fold(own.min(far), f64::min);
            let hi = finite.iter().copied().fold(own.max(far), f64::max);
            let stem = format!("margin_{}_cell{cell}", side.name());
            let title = if s.sweep.is_empty() {
                format!("Tolerated {}, pushed {}", m.key, side.name())
            } else {
                format!(
                    "Tolerated {}, pushed {} ({})",
                    m.key,
                    side.name(),
                    cell_text(s, cell)
                )
            };
            plots::margin_ecdf(
                &charts.join(&stem),
                &title,
                &format!("tolerated {} [{}]", m.key, m.def.unit),
                (lo, hi),
                own,
                &series,
            )
            .map_err(write_err)?;
            let _ = writeln!(
                md,
                "![{title}](charts/{stem}.png)\n\nA line per controller: the fraction of instances whose tolerated value is at most x, with its 95 % DKW band shaded; dashed in the controller's colour, the nominal linear loop's margin; dotted grey, the cell's nominal value of the key. The curve starts above 0 by the fraction of instances {}, and stops short of 1 by those {}.\n",
                if side == Side::Up {
                    "that fail at their own value"
                } else {
                    "that pass the whole range"
                },
                if side == Side::Up {
                    "that pass the whole range"
                } else {
                    "that fail at their own value"
                },
            );
            drawn += 1;
        }
    }
    Ok(())
}
