//! The `[sweep]` axes and the `[random]` draws: each key sweepable, swept or drawn once,
//! its values or distribution valid for the parameter.

use toml::Value;

use super::value::{as_num, check, did_you_mean, type_name};
use crate::study::error::StudyError;
use crate::study::params::{self, DEFS, P, ParamDef};
use crate::study::raw::{Doc, Item};
use crate::study::{Axis, Dist, RandomParam};

/// Most values one sweep axis may have (checked before any is made).
pub const MAX_AXIS: usize = 1_000_000;

/// The keys already swept or drawn: `(parameter, joint, key as written)`.
type Seen<'a> = Vec<(&'static ParamDef, Option<usize>, &'a str)>;

/// The key of `seen` that sets the same parameter (and joint) as `d`, `j`.
fn clash(seen: &Seen, d: &ParamDef, j: Option<usize>) -> Option<String> {
    seen.iter()
        .find(|(d2, j2, _)| d2.key == d.key && (j.is_none() || j2.is_none() || j == *j2))
        .map(|s| s.2.to_string())
}

pub(super) fn sweep_random(doc: &Doc) -> Result<(Vec<Axis>, Vec<RandomParam>), StudyError> {
    let mut axes: Vec<Axis> = Vec::new();
    let mut seen: Seen = Vec::new();
    for (key, it) in &doc.sweep {
        let (d, joint) = param_key(doc, it, key)?;
        if let Some(other) = clash(&seen, d, joint) {
            return Err(doc.err(
                it,
                key,
                &format!("`{other}` is already swept: a parameter can be swept on one axis only"),
            ));
        }
        let values = axis_values(doc, it, key)?;
        check_axis(doc, it, key, d, &values)?;
        if axes.len() == 2 {
            return Err(doc.err(
                it,
                key,
                "at most two sweep axes (the heatmap's): move this one to [random] or fix it",
            ));
        }
        seen.push((d, joint, key));
        axes.push(Axis {
            key: key.clone(),
            def: d,
            joint,
            values,
        });
    }
    let mut random = Vec::new();
    for (key, it) in &doc.random {
        let (d, joint) = param_key(doc, it, key)?;
        if let Some(other) = clash(&seen, d, joint) {
            let what = if axes.iter().any(|a| a.key == other) {
                "swept"
            } else {
                "drawn"
            };
            return Err(doc.err(
                it,
                key,
                &format!("`{other}` is already {what}: a parameter is either swept or drawn, once"),
            ));
        }
        if d.slot == P::COUNTS {
            return Err(doc.err(
                it,
                key,
                "encoder counts are an integer: sweep them instead of drawing them",
            ));
        }
        let dist = dist(doc, it, key, d)?;
        seen.push((d, joint, key));
        random.push(RandomParam {
            key: key.clone(),
            def: d,
            joint,
            dist,
        });
    }
    Ok((axes, random))
}

/// An axis's values: an array, or a `{ from, to, steps, scale }` range.
fn axis_values(doc: &Doc, it: &Item, key: &str) -> Result<Vec<f64>, StudyError> {
    match &it.value {
        Value::Array(a) => {
            if a.is_empty() {
                return Err(doc.err(
                    it,
                    key,
                    "an empty sweep: give at least one value, or remove the axis",
                ));
            }
            a.iter()
                .map(|v| {
                    as_num(v).ok_or_else(|| {
                        doc.err(
                            it,
                            key,
                            &format!("sweep values must be numbers, found {}", type_name(v)),
                        )
                    })
                })
                .collect()
        }
        Value::Table(t) => range(doc, it, key, t),
        v => Err(doc.err(
            it,
            key,
            &format!(
                "expected an array of values or {{ from, to, steps }}, found {}",
                type_name(v)
            ),
        )),
    }
}

fn range(
    doc: &Doc,
    it: &Item,
    key: &str,
    t: &toml::map::Map<String, Value>,
) -> Result<Vec<f64>, StudyError> {
    let f = table_nums(doc, it, key, &["from", "to", "steps", "scale"])?;
    let get = |n: &str| f.iter().find(|x| x.0 == n).map(|x| x.1);
    let (Some(from), Some(to), Some(steps)) = (get("from"), get("to"), get("steps")) else {
        return Err(doc.err(
            it,
            key,
            "a range sweep needs from, to and steps, e.g. { from = 0.0, to = 0.1, steps = 11 }",
        ));
    };
    if steps < 1.0 || steps.fract() != 0.0 || !matches!(t.get("steps"), Some(Value::Integer(_))) {
        return Err(doc.err(it, key, &format!("steps = {steps}: expected an integer of at least 1 (0 steps would be an empty sweep)")));
    }
    if steps > MAX_AXIS as f64 {
        return Err(doc.err(
            it,
            key,
            &format!(
                "steps = {}: at most {MAX_AXIS} values per axis",
                params::num_text(steps)
            ),
        ));
    }
    let log = match t.get("scale") {
        None => false,
        Some(Value::String(s)) if s == "linear" => false,
        Some(Value::String(s)) if s == "log" => true,
        Some(_) => {
            return Err(doc.err(it, key, "scale: expected \"linear\" or \"log\""));
        }
    };
    if log && (from <= 0.0 || to <= 0.0) {
        return Err(doc.err(it, key, "a log sweep needs from > 0 and to > 0"));
    }
    let n = steps as usize;
    Ok((0..n)
        .map(|i| {
            let s = if n == 1 {
                0.0
            } else {
                i as f64 / (n - 1) as f64
            };
            let x = if log {
                (from.ln() + s * (to.ln() - from.ln())).exp()
            } else {
                from + s * (to - from)
            };
            // 0.05500000000000001 → 0.055: grid points as the user means them.
            format!("{x:.12e}")
                .parse::<f64>()
                .expect("a formatted float parses")
        })
        .collect())
}

/// An axis's values: at most [`MAX_AXIS`], each valid for the parameter, none twice.
fn check_axis(
    doc: &Doc,
    it: &Item,
    key: &str,
    d: &ParamDef,
    values: &[f64],
) -> Result<(), StudyError> {
    if values.len() > MAX_AXIS {
        return Err(doc.err(
            it,
            key,
            &format!("{} values: at most {MAX_AXIS} per axis", values.len()),
        ));
    }
    for x in values {
        check(doc, it, key, d, *x)?;
    }
    // Duplicates, in n log n (the values are finite, checked above).
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
        return Err(doc.err(
            it,
            key,
            &format!(
                "the value {} appears twice in this sweep",
                params::num_text(w[0])
            ),
        ));
    }
    Ok(())
}

/// A `[random]` key's distribution: uniform, normal or lognormal, optionally truncated to
/// `[min, max]`, every value it can reach valid for the parameter.
fn dist(doc: &Doc, it: &Item, key: &str, d: &ParamDef) -> Result<Dist, StudyError> {
    let Value::Table(t) = &it.value else {
        return Err(doc.err(
            it,
            key,
            &format!(
                "expected a table such as {{ dist = \"uniform\", min = 0.0, max = 1.0 }}, found {}",
                type_name(&it.value)
            ),
        ));
    };
    let dist_name = match t.get("dist") {
        Some(Value::String(s)) => s.as_str(),
        _ => {
            return Err(doc.err(
                it,
                key,
                "missing or invalid `dist`: expected \"uniform\", \"normal\" or \"lognormal\"",
            ));
        }
    };
    let allowed: &[&str] = match dist_name {
        "uniform" => &["dist", "min", "max"],
        "normal" => &["dist", "mean", "std", "min", "max"],
        "lognormal" => &["dist", "mu", "median", "sigma", "min", "max"],
        other => {
            return Err(doc.err(
                it,
                key,
                &format!(
                    "unknown dist \"{other}\": expected \"uniform\", \"normal\" or \"lognormal\""
                ),
            ));
        }
    };
    let f = table_nums(doc, it, key, allowed)?;
    let get = |n: &str| f.iter().find(|x| x.0 == n).map(|x| x.1);
    let need = |n: &str| {
        get(n).ok_or_else(|| doc.err(it, key, &format!("a {dist_name} draw needs `{n}`")))
    };
    let (lo, hi) = (get("min"), get("max"));
    if let (Some(a), Some(b)) = (lo, hi)
        && a > b
    {
        return Err(doc.err(
            it,
            key,
            &format!(
                "min = {} is above max = {}",
                params::num_text(a),
                params::num_text(b)
            ),
        ));
    }
    for x in [lo, hi].into_iter().flatten() {
        check(doc, it, key, d, x)?;
    }
    Ok(match dist_name {
        "uniform" => Dist::Uniform {
            min: need("min")?,
            max: need("max")?,
        },
        "normal" => {
            let (mean, std) = (need("mean")?, need("std")?);
            if !(std > 0.0) {
                return Err(doc.err(it, key, "std must be > 0"));
            }
            let (min, max) = (lo.unwrap_or(f64::NEG_INFINITY), hi.unwrap_or(f64::INFINITY));
            tails(doc, it, key, d, mean - 8.0 * std, mean + 8.0 * std, lo, hi)?;
            let mass = crate::study::expand::normal_mass(mean, std, min, max);
            if mass < 1e-9 {
                return Err(doc.err(it, key, &format!("[min, max] holds only {mass:.1e} of the normal's probability: widen it or move the mean")));
            }
            Dist::Normal {
                mean,
                std,
                min,
                max,
            }
        }
        _ => {
            let mu = match (get("mu"), get("median")) {
                (Some(m), None) => m,
                (None, Some(md)) if md > 0.0 => md.ln(),
                _ => return Err(doc.err(it, key, "a lognormal draw needs exactly one of `mu` (log-space mean) and `median` (> 0)")),
            };
            let sigma = need("sigma")?;
            if !(sigma > 0.0) {
                return Err(doc.err(it, key, "sigma must be > 0"));
            }
            let (min, max) = (lo.unwrap_or(0.0), hi.unwrap_or(f64::INFINITY));
            tails(
                doc,
                it,
                key,
                d,
                (mu - 8.0 * sigma).exp(),
                (mu + 8.0 * sigma).exp(),
                lo,
                hi,
            )?;
            let mass = crate::study::expand::normal_mass(mu, sigma, min.max(1e-300).ln(), max.ln());
            if mass < 1e-9 {
                return Err(doc.err(
                    it,
                    key,
                    &format!("[min, max] holds only {mass:.1e} of the distribution's probability"),
                ));
            }
            Dist::LogNormal {
                mu,
                sigma,
                min,
                max,
            }
        }
    })
}

fn param_key(
    doc: &Doc,
    it: &Item,
    key: &str,
) -> Result<(&'static ParamDef, Option<usize>), StudyError> {
    let sweepable: Vec<&str> = DEFS.iter().filter(|d| d.sweepable).map(|d| d.key).collect();
    match params::lookup(key) {
        Some((d, j)) if d.sweepable => Ok((d, j)),
        Some(_) => Err(doc.err(it, key, "this key cannot be swept or drawn (the sample grid is fixed for a study)")),
        None => Err(doc.err(it, key, &format!(
            "unknown parameter{}; keys that can be swept or drawn are: {} (per-joint ones also as KEY.1 and KEY.2)",
            did_you_mean(key, sweepable.iter().copied()),
            sweepable.join(", ")
        ))),
    }
}

fn table_nums<'a>(
    doc: &Doc,
    it: &'a Item,
    key: &str,
    allowed: &[&str],
) -> Result<Vec<(&'a str, f64, &'a Value)>, StudyError> {
    let Value::Table(t) = &it.value else {
        unreachable!()
    };
    let mut out = Vec::new();
    for (k, v) in t {
        if !allowed.contains(&k.as_str()) {
            return Err(doc.err(
                it,
                key,
                &format!(
                    "unknown field `{k}`; valid fields are: {}",
                    allowed.join(", ")
                ),
            ));
        }
        if let Some(x) = as_num(v) {
            if !x.is_finite() {
                return Err(doc.err(
                    it,
                    key,
                    &format!("field `{k}`: expected a finite number, found {x}"),
                ));
            }
            out.push((k.as_str(), x, v));
        } else if k != "dist" && k != "scale" {
            return Err(doc.err(
                it,
                key,
                &format!("field `{k}`: expected a number, found {}", type_name(v)),
            ));
        }
    }
    Ok(out)
}

/// An untruncated side of a distribution must stay (to 8 σ) inside the valid range.
#[allow(clippy::too_many_arguments)]
fn tails(
    doc: &Doc,
    it: &Item,
    key: &str,
    d: &ParamDef,
    lo8: f64,
    hi8: f64,
    lo: Option<f64>,
    hi: Option<f64>,
) -> Result<(), StudyError> {
    if lo.is_none() && d.check(lo8).is_err() {
        return Err(doc.err(it, key, &format!("the distribution reaches {lo8:.4} (8 sigma), outside the valid range ({}): add `min`", d.check(lo8).unwrap_err())));
    }
    if hi.is_none() && d.check(hi8).is_err() {
        return Err(doc.err(it, key, &format!("the distribution reaches {hi8:.4} (8 sigma), outside the valid range ({}): add `max`", d.check(hi8).unwrap_err())));
    }
    Ok(())
}
