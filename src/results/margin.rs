//! The folder of `mc-study margin`: every instance's bracket (`margins.csv`), the
//! quantiles of the tolerated values per controller, cell and side (`quantiles.csv`), and
//! the nominal linear loop's margin beside them (docs/outputs.md describes every column).

use std::path::Path;

use crate::analysis::bracket::{Bracket, BracketConfig, Outcome, run_all};
use crate::analysis::tolerated::{Summary, tolerated};
use crate::results::search::{Problem, key_header};
use crate::study::Study;
use crate::study::settings::Side;

/// One instance's margin with one controller, on one side.
#[derive(Clone, Debug, PartialEq)]
pub struct MarginRow {
    pub problem: Problem,
    pub sample: u64,
    pub side: Side,
    /// The instance's own value of the key.
    pub start: f64,
    pub outcome: Outcome,
    pub runs: usize,
}

/// The nominal linear loop's margin of one controller and cell on one side: where its
/// bracket ended, or `None` where the linear loop does not depend on the key.
#[derive(Clone, Debug, PartialEq)]
pub struct Linear {
    pub problem: Problem,
    pub side: Side,
    pub start: f64,
    pub outcome: Option<Outcome>,
}

/// What `mc-study margin` found.
pub struct MarginOutcome {
    /// Problem-major, then sample, then side.
    pub rows: Vec<MarginRow>,
    /// Per problem and side.
    pub linear: Vec<Linear>,
    pub engine: String,
    pub wall_s: f64,
    pub runs: u64,
    pub rounds: usize,
}

impl MarginOutcome {
    /// The rows of one controller, cell and side.
    pub fn group(&self, p: Problem, side: Side) -> Vec<&MarginRow> {
        self.rows
            .iter()
            .filter(|r| r.problem == p && r.side == side)
            .collect()
    }
    pub fn summary(&self, p: Problem, side: Side) -> Summary {
        let o: Vec<Outcome> = self.group(p, side).iter().map(|r| r.outcome).collect();
        Summary::of(&o, side)
    }
    pub fn linear_of(&self, p: Problem, side: Side) -> Option<&Linear> {
        self.linear
            .iter()
            .find(|l| l.problem == p && l.side == side)
    }
}

/// The nominal linear loop's margin per problem and side: the same scan and bisection as
/// the instances', on each cell's nominal parameters (the `[random]` keys at their nominal
/// values), a run failing where the loop's spectral radius is at least 1.
pub fn linear_margins(s: &Study, problems: &[Problem]) -> Result<Vec<Linear>, String> {
    use crate::analysis::stability::cells::{loops, stability};
    let m = s.margin.as_ref().expect("a margin study");
    let c = BracketConfig::of(m);
    let mut out = Vec::new();
    for &p in problems {
        let kind = s.controllers[p.controller];
        let base = s.cell_params(p.cell);
        let start = m.value_in(&base);
        for &side in m.direction.sides() {
            let end = m.end(side);
            let ahead = match side {
                Side::Up => end > start,
                Side::Down => end < start,
            };
            let acts = loops(s, &base, kind) != loops(s, &m.pushed(&base, end), kind);
            let outcome = if !ahead || !acts {
                None
            } else {
                let mut b = [Bracket::new(start, end)];
                let mut err = None;
                run_all(&mut b, c, |asks| {
                    asks.iter()
                        .map(|xs| {
                            xs.iter()
                                .map(|&x| match stability(s, &m.pushed(&base, x), kind) {
                                    Ok(st) => !st.spectrum.stable(),
                                    Err(e) => {
                                        err.get_or_insert(e);
                                        true
                                    }
                                })
                                .collect()
                        })
                        .collect()
                });
                if let Some(e) = err {
                    return Err(e);
                }
                b[0].outcome
            };
            out.push(Linear {
                problem: p,
                side,
                start,
                outcome,
            });
        }
    }
    Ok(out)
}

type Res = Result<(), csv::Error>;

/// An outcome's name in the tables.
pub fn outcome_name(o: Outcome) -> &'static str {
    match o {
        Outcome::FailsAtStart => "fails_at_start",
        Outcome::Margin { .. } => "margin",
        Outcome::Beyond => "beyond",
    }
}

/// `margins.csv`: one row per instance, controller and side: its cell and draws, its own
/// value, where its bracket ended, the tolerated value and the first failing one, the
/// bracket's width and the runs it took.
pub fn write_margins(path: &Path, s: &Study, o: &MarginOutcome) -> Res {
    let mut w = csv::Writer::from_path(path)?;
    let mut h = key_header(s);
    h.extend(["sample", "instance", "side"].map(String::from));
    h.extend(s.random.iter().map(|r| r.key.clone()));
    h.extend(["own", "outcome", "tolerated", "fails_at", "width", "runs"].map(String::from));
    w.write_record(&h)?;
    let mut draws = None::<(u64, Vec<f64>)>;
    for r in &o.rows {
        let d = match &draws {
            Some((j, d)) if *j == r.sample => d.clone(),
            _ => {
                let d = s.draws(r.sample);
                draws = Some((r.sample, d.clone()));
                d
            }
        };
        let mut row = r.problem.key_row(s);
        row.push(r.sample.to_string());
        row.push((r.problem.cell * s.samples + r.sample).to_string());
        row.push(r.side.name().into());
        row.extend(d.iter().map(|x| x.to_string()));
        row.push(r.start.to_string());
        row.push(outcome_name(r.outcome).into());
        let (tol, fail, width) = match r.outcome {
            Outcome::Margin { pass, fail } => (
                pass.to_string(),
                fail.to_string(),
                (fail - pass).abs().to_string(),
            ),
            Outcome::FailsAtStart => (String::new(), r.start.to_string(), String::new()),
            Outcome::Beyond => (String::new(), String::new(), String::new()),
        };
        row.extend([tol, fail, width, r.runs.to_string()]);
        w.write_record(&row)?;
    }
    w.flush()?;
    Ok(())
}

/// A tolerated value in a table: the number, `-inf` or `inf` at the ends (pushed up,
/// `-inf` fails at its own value and `inf` is beyond the range; pushed down the other way
/// round; an interval's end the sample cannot bound is infinite too).
pub fn value_cell(x: f64) -> String {
    if x.is_infinite() {
        if x > 0.0 { "inf" } else { "-inf" }.into()
    } else {
        x.to_string()
    }
}

/// `quantiles.csv`: per controller, cell, side and quantile, the tolerated value with its
/// 95 % interval, the instances, those failing at their own value and those beyond the
/// range, the DKW band's half-width, and the nominal linear loop's margin.
pub fn write_quantiles(path: &Path, s: &Study, o: &MarginOutcome) -> Res {
    let m = s.margin.as_ref().expect("a margin study");
    let mut w = csv::Writer::from_path(path)?;
    let mut h = key_header(s);
    h.extend(
        [
            "side",
            "n",
            "fails_at_start",
            "beyond",
            "p",
            "tolerated",
            "lo95",
            "hi95",
            "lo95_rank",
            "hi95_rank",
            "dkw95",
            "linear",
        ]
        .map(String::from),
    );
    w.write_record(&h)?;
    for p in Problem::all(s) {
        for &side in m.direction.sides() {
            let sm = o.summary(p, side);
            let lin = o
                .linear_of(p, side)
                .and_then(|l| l.outcome)
                .map_or(String::new(), |x| value_cell(tolerated(x, side)));
            let eps = crate::analysis::tolerated::dkw_epsilon(sm.sorted.len(), 0.95);
            for q in &sm.quantiles {
                let mut row = p.key_row(s);
                row.extend([
                    side.name().to_string(),
                    sm.sorted.len().to_string(),
                    sm.fails_at_start.to_string(),
                    sm.beyond.to_string(),
                    q.p.to_string(),
                    value_cell(q.value),
                    value_cell(q.lo),
                    value_cell(q.hi),
                    q.lo_rank.map_or(String::new(), |r| r.to_string()),
                    q.hi_rank.map_or(String::new(), |r| r.to_string()),
                    eps.to_string(),
                    lin.clone(),
                ]);
                w.write_record(&row)?;
            }
        }
    }
    w.flush()?;
    Ok(())
}
