//! Delay margins measured and predicted, and the linear nominal loop's stability against
//! the runs.

use std::fmt::Write as _;

use crate::analysis::aggregate::CellSummary;
use crate::analysis::margins::DelayMargin;
use crate::analysis::stability::cells::rho_summary;
use crate::analysis::stability::stable;
use crate::report::format::coord;
use crate::results::LinearStability;
use crate::study::Study;

/// ρ per controller and cell; NaN (not stable, not unstable) where it was not computed.
pub(super) fn rho_of(s: &Study, linear: &LinearStability) -> Vec<Vec<f64>> {
    linear
        .controllers
        .iter()
        .map(|c| {
            if linear.skipped.is_some() {
                vec![f64::NAN; s.n_cells() as usize]
            } else {
                c.rho.clone()
            }
        })
        .collect()
}

/// The measured delay ranges (does not fail, robust) beside the linear loop's ρ < 1, per
/// controller and value of the other axis, and where the two disagree.
pub(super) fn margins_section(s: &Study, margins: &[DelayMargin]) -> String {
    let range = |r: Option<(f64, f64)>| {
        r.map_or("–".into(), |(a, b)| {
            if a == b {
                format!("{} s", coord(a))
            } else {
                format!("{}–{} s", coord(a), coord(b))
            }
        })
    };
    let follows = s.nominal.assumed_follows_true();
    let mut out = format!(
        "Along `plant.delay`, the contiguous range of true delay around {} over which the runs do not fail (the upper bound of the failure probability at most {}{}), over which they are robust (the reading's rule), and over which the linear loop is stable (ρ < 1, the line on the heatmaps; on them the dashed line outlines the cells shown not to fail). – : not even at that delay.\n\n",
        if follows {
            "the smallest swept delay (the assumed delay follows the true one)".to_string()
        } else {
            format!("the assumed delay ({} s)", coord(margins[0].anchor))
        },
        s.p_fail_max,
        if s.samples == 1 {
            "; with one run per cell: its run did not diverge"
        } else {
            ""
        }
    );
    let other = margins[0].other.as_ref().map(|(k, _)| k.clone());
    writeln!(
        out,
        "| controller |{} does not fail | robust | ρ < 1 | disagreement |\n|---|{}---|---|---|---|",
        other
            .as_ref()
            .map_or(String::new(), |k| format!(" `{k}` |")),
        if other.is_some() { "---|" } else { "" }
    )
    .ok();
    let mut seen_inert: Vec<&str> = Vec::new();
    for m in margins {
        // Along an axis that does not act on the controller its rows repeat: one, as "any".
        let inert = s.sweep.iter().any(|a| {
            m.other.as_ref().is_some_and(|(k, _)| *k == a.key)
                && crate::model::ControllerKind::from_name(&m.controller)
                    .is_some_and(|c| s.inert(a.def, c).is_some())
        });
        if inert {
            if seen_inert.contains(&m.controller.as_str()) {
                continue;
            }
            seen_inert.push(&m.controller);
        }
        let (fail_in, quiet_out): (Vec<f64>, Vec<f64>) = (
            m.disagree.iter().filter(|d| d.1).map(|d| d.0).collect(),
            m.disagree.iter().filter(|d| !d.1).map(|d| d.0).collect(),
        );
        let list = |v: &[f64]| v.iter().map(|x| coord(*x)).collect::<Vec<_>>().join(", ");
        let mut dis = Vec::new();
        if !fail_in.is_empty() {
            dis.push(format!("runs diverge though ρ < 1 at {} s", list(&fail_in)));
        }
        if !quiet_out.is_empty() {
            dis.push(format!(
                "no run diverges though ρ ≥ 1 at {} s",
                list(&quiet_out)
            ));
        }
        writeln!(
            out,
            "| {} |{} {} | {} | {} | {} |",
            m.controller,
            m.other.as_ref().map_or(String::new(), |(_, v)| {
                if inert {
                    " any (does not act) |".to_string()
                } else {
                    format!(" {} |", coord(*v))
                }
            }),
            range(m.no_fail),
            range(m.robust),
            range(m.linear),
            if dis.is_empty() {
                "none".into()
            } else {
                dis.join("; ")
            }
        )
        .ok();
    }
    out
}

/// Per controller: in how many cells the linear nominal loop is stable, the range of ρ, and
/// how often the Monte Carlo runs diverged on either side of ρ = 1.
pub(super) fn stability_summary(
    s: &Study,
    linear: &LinearStability,
    cells: &[CellSummary],
) -> String {
    if let Some(why) = &linear.skipped {
        return format!("The linear nominal loop's stability is {why}.\n");
    }
    let mut out = String::from(
        "The exact sampled-data model of each cell's loop with the plant replaced by the nominal double integrator `ÿ = ka v(t − τ)` (randomized parameters at their nominal values); ρ < 1 means its error dynamics are exponentially stable. It is the paper's condition on the linear dominant part, not a guarantee for the arm with friction, backlash and saturation (mc-study docs/stability.md). Delay margins: `mc-study stability`.\n\n| controller | cells with ρ < 1 | ρ min | ρ max | runs diverged where ρ < 1 | where ρ ≥ 1 |\n|---|---|---|---|---|---|\n",
    );
    for (c, r) in s
        .controllers
        .iter()
        .zip(linear.controllers.iter().map(|c| &c.rho))
    {
        let (n_stable, lo, hi) = rho_summary(r);
        // (diverged, runs) over the cells on each side.
        let mut side = [(0u64, 0u64); 2];
        for x in cells.iter().filter(|x| x.controller == c.name()) {
            let k = usize::from(!stable(r[x.cell as usize]));
            side[k].0 += x.diverged;
            side[k].1 += x.n;
        }
        let frac = |(d, n): (u64, u64)| {
            if n == 0 {
                "–".to_string()
            } else {
                format!("{d} of {n} ({:.1} %)", 100.0 * d as f64 / n as f64)
            }
        };
        writeln!(
            out,
            "| {} | {n_stable} of {} | {lo:.5} | {hi:.5} | {} | {} |",
            c.name(),
            r.len(),
            frac(side[0]),
            frac(side[1])
        )
        .ok();
    }
    out
}
