//! Typed readers of one study-file value: each error names the file, line, column and key
//! and says what would be valid.

use toml::Value;

use crate::study::error::StudyError;
use crate::study::params::{self, ParamDef};
use crate::study::raw::{Doc, Item};

pub(super) fn type_name(v: &Value) -> &'static str {
    match v {
        Value::String(_) => "a string",
        Value::Integer(_) => "an integer",
        Value::Float(_) => "a float",
        Value::Boolean(_) => "a boolean",
        Value::Datetime(_) => "a date-time",
        Value::Array(_) => "an array",
        Value::Table(_) => "a table",
    }
}

pub(super) fn as_num(v: &Value) -> Option<f64> {
    match v {
        Value::Integer(i) => Some(*i as f64),
        Value::Float(f) => Some(*f),
        _ => None,
    }
}

pub(super) fn num(doc: &Doc, it: &Item, key: &str) -> Result<f64, StudyError> {
    as_num(&it.value).ok_or_else(|| {
        doc.err(
            it,
            key,
            &format!("expected a number, found {}", type_name(&it.value)),
        )
    })
}

pub(super) fn pair(doc: &Doc, it: &Item, key: &str, what: &str) -> Result<[f64; 2], StudyError> {
    if let Some(x) = as_num(&it.value) {
        return Ok([x, x]);
    }
    if let Value::Array(a) = &it.value
        && let [a0, a1] = a.as_slice()
        && let (Some(x), Some(y)) = (as_num(a0), as_num(a1))
    {
        return Ok([x, y]);
    }
    Err(doc.err(
        it,
        key,
        &format!("expected {what}, found {}", describe(&it.value)),
    ))
}

pub(super) fn describe(v: &Value) -> String {
    match v {
        Value::Array(a) => format!("an array of {} element(s)", a.len()),
        v => type_name(v).to_string(),
    }
}

pub(super) fn string<'a>(
    doc: &Doc,
    it: &'a Item,
    key: &str,
    valid: &[&str],
) -> Result<&'a str, StudyError> {
    match &it.value {
        Value::String(s) if valid.is_empty() || valid.contains(&s.as_str()) => Ok(s),
        v if valid.is_empty() => Err(doc.err(
            it,
            key,
            &format!("expected a string, found {}", type_name(v)),
        )),
        v => Err(doc.err(
            it,
            key,
            &format!(
                "expected one of {}, found {}",
                valid
                    .iter()
                    .map(|s| format!("\"{s}\""))
                    .collect::<Vec<_>>()
                    .join(", "),
                match v {
                    Value::String(s) => format!("\"{s}\""),
                    v => type_name(v).to_string(),
                }
            ),
        )),
    }
}

pub(super) fn int(doc: &Doc, it: &Item, key: &str, lo: i64) -> Result<u64, StudyError> {
    match it.value {
        Value::Integer(i) if i >= lo => Ok(i as u64),
        Value::Integer(i) => Err(doc.err(
            it,
            key,
            &format!("{i} is out of range: expected an integer of at least {lo}"),
        )),
        ref v => Err(doc.err(
            it,
            key,
            &format!("expected an integer, found {}", type_name(v)),
        )),
    }
}

/// A bound on the tracking error: a finite number > 0 [rad].
pub(super) fn bound_rad(doc: &Doc, it: &Item, key: &str) -> Result<f64, StudyError> {
    let x = num(doc, it, key)?;
    if !(x > 0.0 && x.is_finite()) {
        return Err(doc.err(
            it,
            key,
            &format!(
                "{} is out of range: expected a bound > 0 in rad",
                params::num_text(x)
            ),
        ));
    }
    Ok(x)
}

pub(super) fn check(
    doc: &Doc,
    it: &Item,
    key: &str,
    d: &ParamDef,
    x: f64,
) -> Result<f64, StudyError> {
    d.check(x).map_err(|m| doc.err(it, key, &m))?;
    Ok(x)
}

/// " (did you mean `x`?)" when some of `valid` are spelled like `key`, else "".
pub(super) fn did_you_mean<'a>(key: &str, valid: impl IntoIterator<Item = &'a str>) -> String {
    let near = params::closest(key, valid);
    if near.is_empty() {
        return String::new();
    }
    let names: Vec<String> = near.iter().map(|k| format!("`{k}`")).collect();
    format!(" (did you mean {}?)", names.join(" or "))
}

pub(super) fn unknown(doc: &Doc, it: &Item, key: &str, section: &str) -> StudyError {
    let valid = params::section_keys(section);
    let rest = key.split_once('.').map_or(key, |(_, r)| r);
    doc.err(
        it,
        key,
        &format!(
            "unknown key in [{section}]{}; valid keys are: {}",
            did_you_mean(rest, valid.iter().copied()),
            valid.join(", ")
        ),
    )
}

/// A number in the open interval (0, 1), `what` saying what it is in the error
/// ("a probability", "a quantile").
pub(super) fn open_unit(doc: &Doc, it: &Item, key: &str, what: &str) -> Result<f64, StudyError> {
    let x = num(doc, it, key)?;
    if !(x > 0.0 && x < 1.0) {
        return Err(doc.err(
            it,
            key,
            &format!(
                "{} is out of range: expected {what} in (0, 1)",
                params::num_text(x)
            ),
        ));
    }
    Ok(x)
}
