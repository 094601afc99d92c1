//! `[margin]` against the rest of the study: the pushed key is one that may be swept, the
//! range's ends lie beyond every value an instance of the study can have of it, on the
//! side it is pushed, and a per-joint key pushed on both joints has one value on both.

use super::keys::{Keys, MarginKeys};
use super::value::did_you_mean;
use crate::study::error::StudyError;
use crate::study::params::{self, DEFS, P, ParamDef, num_text};
use crate::study::raw::{Doc, Item};
use crate::study::settings::{Criterion, DEFAULT_MARGIN_SCAN, Direction, Margin};
use crate::study::{Axis, RandomParam};

/// The error at `it`, or at the file's start where the key is not written.
fn err(doc: &Doc, it: Option<&Item>, key: &str, msg: &str) -> StudyError {
    match it {
        Some(it) => doc.err(it, key, msg),
        None => doc.err_file(key, msg),
    }
}

/// Every key `margin.key` may name: those that may be swept, per-joint ones also per joint.
fn pushable() -> Vec<String> {
    DEFS.iter()
        .filter(|d| d.sweepable)
        .flat_map(|d| {
            let mut v = vec![d.key.to_string()];
            if d.joint {
                v.extend([format!("{}.1", d.key), format!("{}.2", d.key)]);
            }
            v
        })
        .collect()
}

/// Whether a sweep axis or draw of `(def, joint)` sets the pushed key `(d, j)`.
fn sets(def: &ParamDef, joint: Option<usize>, d: &ParamDef, j: Option<usize>) -> bool {
    std::ptr::eq(def, d) && (joint.is_none() || j.is_none() || joint == j)
}

/// The `[margin]` section checked, or `None` where the study has none.
pub(super) fn margin(
    doc: &Doc,
    k: &Keys,
    sweep: &[Axis],
    random: &[RandomParam],
) -> Result<Option<Margin>, StudyError> {
    let Some(m) = &k.margin else {
        return Ok(None);
    };
    let (def, joint, key) = pushed_key(doc, m)?;
    let (lo_own, hi_own, own_from) = own_range(doc, k, m, sweep, random, def, joint, &key)?;
    let (direction, dir_it) = m
        .direction
        .map_or((Direction::Up, None), |(d, it)| (d, Some(it)));
    let wants = |side_up: bool| match direction {
        Direction::Both => true,
        Direction::Up => side_up,
        Direction::Down => !side_up,
    };
    let unit = def.unit;
    // The range's ends: each given where its side is pushed, in the key's range, beyond
    // every own value.
    let mut ends = [None, None];
    for (i, (name, given, up)) in [("min", m.min, false), ("max", m.max, true)]
        .into_iter()
        .enumerate()
    {
        let field = format!("margin.{name}");
        match (given, wants(up)) {
            (Some((_, it)), false) => {
                return Err(doc.err(it, &field, &format!(
                    "direction = \"{}\" pushes the key {} only: margin.{name} is for direction = \"{}\" or \"both\"; remove it",
                    direction.name(),
                    if up { "down" } else { "up" },
                    if up { "up" } else { "down" },
                )));
            }
            (None, true) => {
                return Err(err(
                    doc,
                    dir_it,
                    &field,
                    &format!(
                        "missing: direction = \"{}\" pushes {key} {} from each instance's own value to margin.{name}: give it in [margin], in {unit} (every instance's own value lies in [{}, {}] {unit})",
                        direction.name(),
                        if up { "up" } else { "down" },
                        num_text(lo_own),
                        num_text(hi_own),
                    ),
                ));
            }
            (Some((x, it)), true) => {
                def.check(x)
                    .map_err(|e| doc.err(it, &field, &format!("{e} (the range of {key})")))?;
                let beyond = if up { x > hi_own } else { x < lo_own };
                if !beyond {
                    let own = if up { hi_own } else { lo_own };
                    return Err(doc.err(it, &field, &format!(
                        "{} {unit} is not {} every instance's own value of {key} ({own_from} reaches {} {unit}): the push goes {} from each instance's own value to here; give a margin.{name} {} it",
                        num_text(x),
                        if up { "above" } else { "below" },
                        num_text(own),
                        if up { "up" } else { "down" },
                        if up { "above" } else { "below" },
                    )));
                }
                ends[i] = Some(x);
            }
            (None, false) => {}
        }
    }
    let [min, max] = ends;
    // The narrowest range an instance is pushed over (each side from the own value
    // nearest its end), and the widest: the tolerance must lie below the one and need not
    // be finer than floating point resolves over the other.
    let spans: Vec<f64> = [(min, lo_own), (max, hi_own)]
        .into_iter()
        .filter_map(|(end, own)| end.map(|e| (e - own).abs()))
        .collect();
    let narrowest = spans.iter().copied().fold(f64::INFINITY, f64::min);
    let span = max.unwrap_or(hi_own) - min.unwrap_or(lo_own);
    let finest = span * 1e-9;
    let tolerance = match m.tolerance {
        Some((t, it)) if t >= narrowest => {
            return Err(doc.err(it, "margin.tolerance", &format!(
                "{} {unit} is not narrower than the range pushed over ({} {unit} from the nearest own value to its end): expected a bracket width well below it, e.g. {}",
                num_text(t),
                num_text(narrowest),
                num_text(narrowest / 1000.0)
            )));
        }
        Some((t, it)) if t < finest => {
            return Err(doc.err(it, "margin.tolerance", &format!(
                "{} {unit} is finer than a billionth of the range ({} {unit}), which no run resolves{}: expected at least {}",
                num_text(t),
                num_text(span),
                if def.slot == P::DELAY {
                    " (a true delay acts in whole plant steps, sim.h: the finest meaningful tolerance is h)"
                } else {
                    ""
                },
                num_text(finest)
            )));
        }
        Some((t, _)) => t,
        None => span / 1000.0,
    };
    Ok(Some(Margin {
        key,
        def,
        joint,
        direction,
        min,
        max,
        tolerance,
        scan: m.scan.unwrap_or(DEFAULT_MARGIN_SCAN),
        criterion: m.criterion.unwrap_or(Criterion::Divergence),
    }))
}

/// `margin.key`: a key that may be swept, as the registry knows it.
fn pushed_key(
    doc: &Doc,
    m: &MarginKeys,
) -> Result<(&'static ParamDef, Option<usize>, String), StudyError> {
    let Some((key, it)) = &m.key else {
        return Err(doc.err_file(
            "margin.key",
            "missing: [margin] needs the key to push, e.g. key = \"plant.delay\" (any key that may be swept: plant.delay, plant.ka, plant.m2, plant.alpha, controller.observer.omega_n, ...)",
        ));
    };
    match params::lookup(key) {
        Some((d, j)) if d.sweepable => Ok((d, j, key.clone())),
        _ => {
            let valid = pushable();
            Err(doc.err(it, "margin.key", &format!(
                "`{key}` is not a key mc-study margin can push{}: expected a key that may be swept or drawn (`mc-study keys` lists them; per-joint keys also as KEY.1 or KEY.2)",
                did_you_mean(key, valid.iter().map(String::as_str))
            )))
        }
    }
}

/// The lowest and highest value of the pushed key any instance of the study can have, and
/// what sets it (its draw, its sweep axis or its nominal value), in words.
#[allow(clippy::too_many_arguments)]
fn own_range(
    doc: &Doc,
    k: &Keys,
    m: &MarginKeys,
    sweep: &[Axis],
    random: &[RandomParam],
    def: &'static ParamDef,
    joint: Option<usize>,
    key: &str,
) -> Result<(f64, f64, String), StudyError> {
    let key_it = m.key.as_ref().map(|(_, it)| *it);
    if def.joint && joint.is_none() {
        let per_joint = sweep
            .iter()
            .map(|a| (&a.key, a.joint))
            .chain(random.iter().map(|r| (&r.key, r.joint)))
            .find(|(k, j)| j.is_some() && k.starts_with(def.key));
        let nominal = k.p.joint(def.slot);
        if let Some((k2, _)) = per_joint {
            return Err(err(
                doc,
                key_it,
                "margin.key",
                &format!(
                    "{key} sets both joints to one value, but the study sets {k2} on its own: push one joint ({}.1 or {}.2), or sweep or draw {key} on both",
                    def.key, def.key
                ),
            ));
        }
        if nominal[0].to_bits() != nominal[1].to_bits()
            && !sweep.iter().any(|a| std::ptr::eq(a.def, def))
            && !random.iter().any(|r| std::ptr::eq(r.def, def))
        {
            return Err(err(
                doc,
                key_it,
                "margin.key",
                &format!(
                    "{key} sets both joints to one value, but its nominal values differ ([{}, {}]): push one joint ({}.1 or {}.2)",
                    num_text(nominal[0]),
                    num_text(nominal[1]),
                    def.key,
                    def.key
                ),
            ));
        }
    }
    if let Some(r) = random
        .iter()
        .rev()
        .find(|r| sets(r.def, r.joint, def, joint))
    {
        let (lo, hi) = r.dist.search_box(f64::INFINITY);
        return Ok((lo, hi, format!("its draw [random] {} = {}", r.key, r.dist)));
    }
    if let Some(a) = sweep
        .iter()
        .rev()
        .find(|a| sets(a.def, a.joint, def, joint))
    {
        let lo = a.values.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = a.values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        return Ok((lo, hi, format!("its sweep axis {}", a.key)));
    }
    let x = k.p.v[def.slot as usize + joint.unwrap_or(0)];
    if def.slot == P::ASSUMED_DELAY && x.is_nan() {
        return Err(err(
            doc,
            key_it,
            "margin.key",
            "controller.assumed_delay = \"true\" follows each instance's true delay, so it has no value of its own to push: push plant.delay (the assumed delay follows it), or give controller.assumed_delay a value",
        ));
    }
    Ok((x, x, "its nominal value".to_string()))
}
