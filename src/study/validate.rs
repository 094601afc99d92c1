//! Turns the raw document into a [`Study`]: every key known, every value of the right
//! type and in range, the sample grid consistent, sweeps and draws well formed. Each
//! error names the file, line, column and key and says what would be valid.

use std::path::Path;

use toml::Value;

use super::error::StudyError;
use super::params::{self, DEFS, P, ParamDef, Params};
use super::raw::{self, Doc, Item};
use super::settings::Objective;
use super::{Axis, Dist, RandomParam, Study};
use crate::model::{ControllerKind, Reference};

/// Reads, parses and validates a study file with `--set` overrides.
pub fn load(path: &Path, sets: &[String]) -> Result<Study, StudyError> {
    let shown = path.display().to_string();
    let fail = |message: String| StudyError {
        location: shown.clone(),
        key: String::new(),
        message,
        snippet: String::new(),
        line: 0,
    };
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|f| {
            std::io::Read::read_to_end(&mut std::io::Read::take(f, MAX_STUDY_BYTES + 1), &mut bytes)
        })
        .map_err(|e| fail(format!("cannot read the study file: {e}")))?;
    if bytes.len() as u64 > MAX_STUDY_BYTES {
        return Err(fail(format!(
            "the study file is larger than {} KiB: is it a study file?",
            MAX_STUDY_BYTES / 1024
        )));
    }
    let text = String::from_utf8(bytes)
        .map_err(|e| fail(format!("the study file is not UTF-8 text: {e}")))?;
    from_str(&shown, &text, sets)
}

/// Parses and validates study text; `path` is only used in messages.
pub fn from_str(path: &str, text: &str, sets: &[String]) -> Result<Study, StudyError> {
    let doc = raw::parse(path, text, sets)?;
    validate(&doc, path)
}

fn type_name(v: &Value) -> &'static str {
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

fn as_num(v: &Value) -> Option<f64> {
    match v {
        Value::Integer(i) => Some(*i as f64),
        Value::Float(f) => Some(*f),
        _ => None,
    }
}

fn num(doc: &Doc, it: &Item, key: &str) -> Result<f64, StudyError> {
    as_num(&it.value).ok_or_else(|| {
        doc.err(
            it,
            key,
            &format!("expected a number, found {}", type_name(&it.value)),
        )
    })
}

fn pair(doc: &Doc, it: &Item, key: &str, what: &str) -> Result<[f64; 2], StudyError> {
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

fn describe(v: &Value) -> String {
    match v {
        Value::Array(a) => format!("an array of {} element(s)", a.len()),
        v => type_name(v).to_string(),
    }
}

fn string<'a>(doc: &Doc, it: &'a Item, key: &str, valid: &[&str]) -> Result<&'a str, StudyError> {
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

fn int(doc: &Doc, it: &Item, key: &str, lo: i64) -> Result<u64, StudyError> {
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
fn bound_rad(doc: &Doc, it: &Item, key: &str) -> Result<f64, StudyError> {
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

fn check(doc: &Doc, it: &Item, key: &str, d: &ParamDef, x: f64) -> Result<f64, StudyError> {
    d.check(x).map_err(|m| doc.err(it, key, &m))?;
    Ok(x)
}

/// Most values one sweep axis may have (checked before any is made).
pub const MAX_AXIS: usize = 1_000_000;

/// Largest study file read (a study is a few kilobytes; this keeps `/dev/zero` out).
pub const MAX_STUDY_BYTES: u64 = 1 << 20;

/// Most (instance, controller) runs one study may have: 2^40, about 1.1e12. Results are
/// streamed (memory does not grow with the runs), so the real limit is the disk: about
/// 300 bytes a run in `instances.csv` and as much again in the checkpoint while it runs
/// (`run::plan` checks the free space before a run starts).
pub const MAX_RUNS: u64 = 1 << 40;

/// Most runs in one cell (samples × controllers): a cell's runs are held together while it
/// is summarised (its exact quantiles, filtering, sensitivity indices), about 200 bytes
/// each, so 2^22 runs take about 0.8 GB.
pub const MAX_CELL_RUNS: u64 = 1 << 22;

/// `[sensitivity] base` where only `replicates` is given.
pub const DEFAULT_BASE: u32 = 128;

fn validate(doc: &Doc, path: &str) -> Result<Study, StudyError> {
    let mut p = Params::default();
    let mut name = None;
    let mut description = String::new();
    let mut seed = 0;
    let mut samples = 1;
    let mut controllers: Vec<ControllerKind> = ControllerKind::ALL.to_vec();
    let mut backlash = true;
    let mut transmission_item: Option<&Item> = None;
    let mut double_integrator = false;
    let mut constant_gain = false;
    let mut assumed_given = false;
    let mut ub_threshold = 0.02;
    let mut p_fail_max = 0.05;
    let mut sampling = super::Sampling::Random;
    let mut sampling_item: Option<&Item> = None;
    let mut window_given = false;
    let mut base: Option<(u64, &Item)> = None;
    let mut replicates: Option<(u64, &Item)> = None;
    let mut samples_item: Option<&Item> = None;
    let mut search: Option<super::settings::Search> = None;
    let mut rare: Option<super::settings::Rare> = None;
    let mut rare_items: (Option<&Item>, Option<&Item>) = (None, None);

    for (key, it) in &doc.keys {
        let (section, rest) = key.split_once('.').unwrap_or((key, ""));
        match section {
            "study" => match rest {
                "name" => {
                    let s = string(doc, it, key, &[])?;
                    if s.is_empty()
                        || !s
                            .chars()
                            .all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c))
                        || s.starts_with('.')
                    {
                        return Err(doc.err(it, key, "expected a name of letters, digits, '_', '-' and '.' (it names the results folder)"));
                    }
                    name = Some(s.to_string());
                }
                "description" => description = string(doc, it, key, &[])?.to_string(),
                "ub_threshold" => ub_threshold = bound_rad(doc, it, key)?,
                "p_fail_max" => {
                    let x = num(doc, it, key)?;
                    if !(x > 0.0 && x < 1.0) {
                        return Err(doc.err(
                            it,
                            key,
                            &format!(
                                "{} is out of range: expected a probability in (0, 1)",
                                params::num_text(x)
                            ),
                        ));
                    }
                    p_fail_max = x;
                }
                "sampling" => {
                    let names = super::Sampling::ALL.map(super::Sampling::name);
                    let v = string(doc, it, key, &names)?;
                    sampling = super::Sampling::ALL
                        .into_iter()
                        .find(|x| x.name() == v)
                        .expect("one of the names");
                    sampling_item = Some(it);
                }
                "seed" => seed = int(doc, it, key, 0)?,
                "samples" => {
                    samples = int(doc, it, key, 1)?;
                    samples_item = Some(it);
                }
                "controllers" => {
                    let valid: Vec<&str> = ControllerKind::ALL.iter().map(|c| c.name()).collect();
                    let bad = || {
                        doc.err(it, key, &format!("expected a non-empty array of distinct controller names from {valid:?}"))
                    };
                    let Value::Array(a) = &it.value else {
                        return Err(bad());
                    };
                    let mut cs = Vec::new();
                    for v in a {
                        let c = v
                            .as_str()
                            .and_then(ControllerKind::from_name)
                            .ok_or_else(bad)?;
                        if cs.contains(&c) {
                            return Err(bad());
                        }
                        cs.push(c);
                    }
                    if cs.is_empty() {
                        return Err(bad());
                    }
                    controllers = cs;
                }
                _ => return Err(unknown(doc, it, key, "study")),
            },
            "sensitivity" => match rest {
                "base" => {
                    let n = int(doc, it, key, 2)?;
                    if n > 1 << 24 {
                        return Err(doc.err(
                            it,
                            key,
                            &format!("{n} rows: expected a power of two from 2 to 2^24 = 16777216"),
                        ));
                    }
                    if !n.is_power_of_two() {
                        let lo = 1u64 << (63 - n.leading_zeros());
                        return Err(doc.err(it, key, &format!(
                            "{n} rows: expected a power of two from 2 to 2^24, which keeps the Sobol' design balanced (e.g. {lo} or {})",
                            lo * 2
                        )));
                    }
                    base = Some((n, it));
                }
                "replicates" => {
                    let r = int(doc, it, key, 2)?;
                    if r > 1000 {
                        return Err(doc.err(
                            it,
                            key,
                            &format!("{r} replicates: expected 2 to 1000 (each is a whole design)"),
                        ));
                    }
                    replicates = Some((r, it));
                }
                _ => return Err(unknown(doc, it, key, "sensitivity")),
            },
            "search" => {
                let v = search.get_or_insert_with(Default::default);
                match rest {
                    "objective" => {
                        let names: Vec<&str> = Objective::ALL.iter().map(|o| o.name()).collect();
                        v.objective = Objective::from_name(string(doc, it, key, &names)?)
                            .expect("one of the names");
                    }
                    "population" => {
                        let n = int(doc, it, key, 4)?;
                        if n > 1 << 20 {
                            return Err(doc.err(
                                it,
                                key,
                                &format!(
                                    "{n} candidates: expected 4 to 2^20 = 1048576 per generation"
                                ),
                            ));
                        }
                        v.population = n;
                    }
                    "generations" => {
                        let n = int(doc, it, key, 1)?;
                        if n > 10_000 {
                            return Err(doc.err(
                                it,
                                key,
                                &format!("{n} generations: expected 1 to 10000"),
                            ));
                        }
                        v.generations = n;
                    }
                    "sigmas" => {
                        let x = num(doc, it, key)?;
                        if !(x > 0.0 && x <= 8.0) {
                            return Err(doc.err(it, key, &format!("{} is out of range: expected (0, 8] standard deviations (validation keeps an untruncated side valid to 8)", params::num_text(x))));
                        }
                        v.sigmas = x;
                    }
                    _ => return Err(unknown(doc, it, key, "search")),
                }
            }
            "rare" => {
                let v = rare.get_or_insert_with(Default::default);
                match rest {
                    "runs" => {
                        let n = int(doc, it, key, 20)?;
                        if n > 1 << 24 {
                            return Err(doc.err(
                                it,
                                key,
                                &format!("{n} runs: expected 20 to 2^24 = 16777216 per level"),
                            ));
                        }
                        v.runs = n;
                        rare_items.0 = Some(it);
                    }
                    "p0" => {
                        let x = num(doc, it, key)?;
                        if !(x > 0.0 && x <= 0.5) {
                            return Err(doc.err(it, key, &format!("{} is out of range: expected a conditional probability in (0, 0.5], usually 0.1", params::num_text(x))));
                        }
                        v.p0 = x;
                        rare_items.1 = Some(it);
                    }
                    "max_levels" => {
                        let n = int(doc, it, key, 1)?;
                        if n > 60 {
                            return Err(doc.err(it, key, &format!("{n} levels: expected 1 to 60")));
                        }
                        v.max_levels = n;
                    }
                    "ub_fail" => v.ub_fail = Some(bound_rad(doc, it, key)?),
                    _ => return Err(unknown(doc, it, key, "rare")),
                }
            }
            "reference" => {
                if !params::section_keys("reference").contains(&rest) {
                    return Err(unknown(doc, it, key, "reference"));
                }
            }
            "plant" if rest == "transmission" => {
                backlash = string(doc, it, key, &["backlash", "rigid"])? == "backlash";
                transmission_item = Some(it);
            }
            "plant" if rest == "kind" => {
                double_integrator =
                    string(doc, it, key, &["arm", "double_integrator"])? == "double_integrator";
            }
            "controller" if rest == "input_gain" => {
                constant_gain = string(doc, it, key, &["model", "constant"])? == "constant";
            }
            "controller" if rest == "assumed_delay" => {
                assumed_given = true;
                let d = params::lookup(key).expect("registry").0;
                match &it.value {
                    Value::String(s) if s == "true" => p.set(P::ASSUMED_DELAY, f64::NAN),
                    v if as_num(v).is_some() => {
                        let x = check(doc, it, key, d, as_num(v).unwrap())?;
                        p.set(P::ASSUMED_DELAY, x);
                    }
                    v => {
                        return Err(doc.err(it, key, &format!("expected a delay in seconds or \"true\" (follow each instance's true delay), found {}", describe(v))));
                    }
                }
            }
            "plant" | "controller" | "sim" => {
                let Some((d, joint)) = params::lookup(key) else {
                    return Err(unknown(doc, it, key, section));
                };
                if d.joint && joint.is_none() {
                    let v = pair(
                        doc,
                        it,
                        key,
                        "a number (both joints) or an array of two numbers",
                    )?;
                    for x in v {
                        check(doc, it, key, d, x)?;
                    }
                    p.set(d.slot, v[0]);
                    p.v[d.slot as usize + 1] = v[1];
                } else {
                    let x = check(doc, it, key, d, num(doc, it, key)?)?;
                    p.set_def(d, joint, x);
                }
                window_given |= d.slot == P::WINDOW;
            }
            _ => unreachable!("raw::parse admits only known sections"),
        }
    }
    if double_integrator {
        if let Some(it) = transmission_item.filter(|_| backlash) {
            return Err(doc.err(
                it,
                "plant.transmission",
                "plant.kind = \"double_integrator\" has no transmission: remove the key or set it to \"rigid\"",
            ));
        }
        backlash = false;
    }
    if !assumed_given {
        p.set(P::ASSUMED_DELAY, p.get(P::DELAY));
    }
    let name =
        match name {
            Some(n) => n,
            None => return Err(doc.err_file(
                "study.name",
                "missing: every study needs [study] name = \"...\" (it names the results folder)",
            )),
        };

    // The sample grid.
    let (h, ts, dur) = (p.get(P::H), p.get(P::TS), p.get(P::DURATION));
    let item_or_file = |key: &str, msg: &str| match doc.get(key) {
        Some(it) => doc.err(it, key, msg),
        None => doc.err_file(key, msg),
    };
    let r = ts / h;
    if r.round() < 1.0 || (r - r.round()).abs() > 1e-6 * r.max(1.0) {
        return Err(item_or_file(
            "sim.ts",
            &format!("ts = {ts} s must be an integer multiple of h = {h} s (ts/h = {r})"),
        ));
    }
    let k = dur / ts;
    if (k - k.round()).abs() > 1e-6 * k.max(1.0) || k.round() < 1.0 {
        return Err(item_or_file(
            "sim.duration",
            &format!(
                "duration = {dur} s must be a whole number of samples of ts = {ts} s (duration/ts = {k})"
            ),
        ));
    }
    if !window_given {
        p.set(P::WINDOW, dur / 2.0);
    } else if p.get(P::WINDOW) > dur * (1.0 + 1e-12) {
        return Err(item_or_file(
            "sim.window",
            &format!(
                "window = {} s is longer than duration = {dur} s; expected (0, {dur}]",
                p.get(P::WINDOW)
            ),
        ));
    }
    if k.round() * r.round() > 2.0e9 {
        return Err(item_or_file(
            "sim.duration",
            "too many plant steps (duration/h must stay below 2e9)",
        ));
    }

    let reference = reference(doc)?;
    let (sweep, random) = sweep_random(doc)?;
    // The key that sets a [sensitivity] study's samples (its design's), for the errors
    // about them below.
    let design_key = match (base, replicates) {
        (Some(_), _) => Some("sensitivity.base"),
        (None, Some(_)) => Some("sensitivity.replicates"),
        (None, None) => None,
    };
    let sensitivity = match (base, replicates) {
        (None, None) => None,
        (b, r) => {
            let (b_item, r_item) = (b.map(|x| x.1), r.map(|x| x.1));
            let at = b_item.or(r_item).expect("one is given");
            let d = super::saltelli::Saltelli {
                base: b.map_or(DEFAULT_BASE, |x| x.0 as u32),
                replicates: r.map_or(super::saltelli::DEFAULT_REPLICATES, |x| x.0 as u32),
            };
            let k = random.len();
            if k == 0 {
                return Err(doc.err(at, "sensitivity", "a [sensitivity] design apportions the variance among the [random] keys, and this study draws none: add a [random] table"));
            }
            if k > super::saltelli::MAX_KEYS {
                return Err(doc.err(at, "sensitivity", &format!(
                    "a [sensitivity] design uses two Sobol' dimensions per drawn key, so at most {} keys; this study draws {k}",
                    super::saltelli::MAX_KEYS
                )));
            }
            if let Some(it) = sampling_item.filter(|_| sampling != super::Sampling::Sobol) {
                return Err(doc.err(it, "study.sampling", "a [sensitivity] study's samples are its Saltelli design, built from Sobol' points: remove study.sampling or set it to \"sobol\""));
            }
            let want = d.samples(k);
            if let Some(it) = samples_item.filter(|_| samples != want) {
                return Err(doc.err(it, "study.samples", &format!(
                    "a [sensitivity] study has base × (k + 2) × replicates = {} × {} × {} = {want} samples per cell ({k} drawn keys): remove study.samples or set it to {want} (for fewer runs, lower sensitivity.base or sensitivity.replicates)",
                    d.base, k + 2, d.replicates
                )));
            }
            samples = want;
            sampling = super::Sampling::Sobol;
            Some(d)
        }
    };
    if let (Some(r), Some(it)) = (&rare, rare_items.0.or(rare_items.1))
        && let Err(msg) = super::settings::chain_layout(r.runs, r.p0)
    {
        let key = if rare_items.0.is_some() {
            "rare.runs"
        } else {
            "rare.p0"
        };
        return Err(doc.err(it, key, &msg));
    }
    // A cell's runs are held together while it is summarised; the study's, never.
    let cell_runs = samples.checked_mul(controllers.len() as u64);
    if cell_runs.is_none_or(|n| n > MAX_CELL_RUNS) {
        let hint = if sensitivity.is_some() {
            "lower sensitivity.base or sensitivity.replicates"
        } else {
            "lower samples (for more runs, sweep more cells)"
        };
        return Err(item_or_file(
            design_key.unwrap_or("study.samples"),
            &format!(
                "each cell has {} runs (samples × controllers); at most {MAX_CELL_RUNS} fit in one cell, which is held in memory while it is summarised: {hint}",
                cell_runs.map_or("more than 2^64".to_string(), |n| n.to_string())
            ),
        ));
    }
    let cells = sweep
        .iter()
        .try_fold(1u64, |a, x| a.checked_mul(x.values.len() as u64));
    let runs = cells
        .and_then(|c| c.checked_mul(samples))
        .and_then(|n| n.checked_mul(controllers.len() as u64));
    if runs.is_none_or(|n| n > MAX_RUNS) {
        return Err(item_or_file(
            design_key.unwrap_or("study.samples"),
            &format!(
                "the study has {} runs (cells × samples × controllers); at most {MAX_RUNS} (2^40) fit in one run: lower samples or the sweep",
                runs.map_or("more than 2^64".to_string(), |n| n.to_string())
            ),
        ));
    }
    let mut study = Study {
        name,
        description,
        seed,
        samples,
        controllers,
        reference,
        backlash,
        double_integrator,
        constant_input_gain: constant_gain,
        nominal: p,
        sweep,
        random,
        resolved: String::new(),
        path: path.to_string(),
        ub_threshold,
        p_fail_max,
        sampling,
        sensitivity,
        search,
        rare,
        table_cache: Default::default(),
    };
    // The reference must be reachable by the nominal arm over the whole run and horizon.
    // Only a circle can fail; the error points at what the file set of it (the radius
    // first: a circle too large for the arm is the usual case).
    if let Err(e) = study.reference_table::<f64>() {
        let key = ["reference.radius", "reference.center", "reference.kind"]
            .into_iter()
            .find(|k| doc.get(k).is_some())
            .unwrap_or("reference.kind");
        return Err(item_or_file(key, &e.to_string()));
    }
    // An override of a swept or drawn key would change nothing (the axis or the draw sets
    // it in every instance): say so rather than run the study unchanged.
    for (key, it) in &doc.keys {
        if !matches!(it.origin, super::error::Origin::Set(_)) {
            continue;
        }
        let hit = |k: &str, def_key: &str| k == key || def_key == key;
        if let Some(a) = study.sweep.iter().find(|a| hit(&a.key, a.def.key)) {
            return Err(doc.err(
                it,
                key,
                &format!(
                    "{} is swept in [sweep], which sets it in every cell, so this override would change nothing; override the axis instead, e.g. --set 'sweep.\"{}\"=[…]'",
                    a.key, a.key
                ),
            ));
        }
        if let Some(r) = study.random.iter().find(|r| hit(&r.key, r.def.key)) {
            return Err(doc.err(
                it,
                key,
                &format!(
                    "{} is drawn in [random], which sets it in every instance, so this override would change nothing; override the distribution instead, e.g. --set 'random.\"{}\"={{ dist = \"uniform\", min = …, max = … }}'",
                    r.key, r.key
                ),
            ));
        }
    }
    if sampling == super::Sampling::Sobol && study.random.len() > super::sobol::MAX_DIMS {
        let msg = format!(
            "sobol sampling has {} dimensions, and this study draws {} keys: use sampling = \"random\" or draw fewer",
            super::sobol::MAX_DIMS,
            study.random.len()
        );
        return Err(match sampling_item {
            Some(it) => doc.err(it, "study.sampling", &msg),
            None => doc.err_file("study.sampling", &msg),
        });
    }
    study.resolved = super::expand::resolved_toml(&study);
    Ok(study)
}

/// " (did you mean `x`?)" when some of `valid` are spelled like `key`, else "".
fn did_you_mean<'a>(key: &str, valid: impl IntoIterator<Item = &'a str>) -> String {
    let near = params::closest(key, valid);
    if near.is_empty() {
        return String::new();
    }
    let names: Vec<String> = near.iter().map(|k| format!("`{k}`")).collect();
    format!(" (did you mean {}?)", names.join(" or "))
}

fn unknown(doc: &Doc, it: &Item, key: &str, section: &str) -> StudyError {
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

fn reference(doc: &Doc) -> Result<Reference, StudyError> {
    let kind = match doc.get("reference.kind") {
        Some(it) => string(doc, it, "reference.kind", &["circle", "joint_sine"])?,
        None => "circle",
    };
    let allowed: &[&str] = if kind == "circle" {
        &["kind", "center", "radius", "omega", "elbow"]
    } else {
        &["kind", "a", "b", "omega"]
    };
    for (key, it) in &doc.keys {
        if let Some(rest) = key.strip_prefix("reference.")
            && !allowed.contains(&rest)
        {
            return Err(doc.err(
                it,
                key,
                &format!(
                    "not a key of the {kind} reference{}; valid keys are: {}",
                    did_you_mean(rest, allowed.iter().copied()),
                    allowed.join(", ")
                ),
            ));
        }
    }
    let finite = |key: &str, v: &[f64], positive: bool| -> Result<(), StudyError> {
        let it = doc.get(key).expect("present");
        if v.iter().any(|x| !x.is_finite() || (positive && *x <= 0.0)) {
            return Err(doc.err(
                it,
                key,
                if positive {
                    "expected a finite value > 0"
                } else {
                    "expected finite values"
                },
            ));
        }
        Ok(())
    };
    if kind == "circle" {
        let mut center = [0.2, 0.2];
        let mut radius = 0.05;
        let mut omega = std::f64::consts::FRAC_PI_4;
        let mut elbow_up = false;
        if let Some(it) = doc.get("reference.center") {
            let Value::Array(_) = it.value else {
                return Err(doc.err(it, "reference.center", "expected an array [x, y] in m"));
            };
            center = pair(doc, it, "reference.center", "an array [x, y] in m")?;
            finite("reference.center", &center, false)?;
        }
        if let Some(it) = doc.get("reference.radius") {
            radius = num(doc, it, "reference.radius")?;
            finite("reference.radius", &[radius], true)?;
        }
        if let Some(it) = doc.get("reference.omega") {
            omega = num(doc, it, "reference.omega")?;
            finite("reference.omega", &[omega], false)?;
        }
        if let Some(it) = doc.get("reference.elbow") {
            elbow_up = string(doc, it, "reference.elbow", &["down", "up"])? == "up";
        }
        Ok(Reference::Circle {
            center,
            radius,
            omega,
            elbow_up,
        })
    } else {
        let mut a = [0.3, 1.2];
        let mut b = [0.2, 0.2];
        let mut omega = [std::f64::consts::FRAC_PI_4; 2];
        for (key, slot) in [
            ("reference.a", &mut a),
            ("reference.b", &mut b),
            ("reference.omega", &mut omega),
        ] {
            if let Some(it) = doc.get(key) {
                *slot = pair(
                    doc,
                    it,
                    key,
                    "a number (both joints) or an array of two numbers",
                )?;
                finite(key, slot.as_slice(), false)?;
            }
        }
        Ok(Reference::JointSine { a, b, omega })
    }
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

fn sweep_random(doc: &Doc) -> Result<(Vec<Axis>, Vec<RandomParam>), StudyError> {
    let mut axes: Vec<Axis> = Vec::new();
    let mut seen: Vec<(&'static ParamDef, Option<usize>, &str)> = Vec::new();
    let clash =
        |seen: &Vec<(&'static ParamDef, Option<usize>, &str)>, d: &ParamDef, j: Option<usize>| {
            seen.iter()
                .find(|(d2, j2, _)| d2.key == d.key && (j.is_none() || j2.is_none() || j == *j2))
                .map(|s| s.2.to_string())
        };
    for (key, it) in &doc.sweep {
        let (d, joint) = param_key(doc, it, key)?;
        if let Some(other) = clash(&seen, d, joint) {
            return Err(doc.err(
                it,
                key,
                &format!("`{other}` is already swept: a parameter can be swept on one axis only"),
            ));
        }
        let values = match &it.value {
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
                    .collect::<Result<Vec<_>, _>>()?
            }
            Value::Table(t) => {
                let f = table_nums(doc, it, key, &["from", "to", "steps", "scale"])?;
                let get = |n: &str| f.iter().find(|x| x.0 == n).map(|x| x.1);
                let (Some(from), Some(to), Some(steps)) = (get("from"), get("to"), get("steps"))
                else {
                    return Err(doc.err(it, key, "a range sweep needs from, to and steps, e.g. { from = 0.0, to = 0.1, steps = 11 }"));
                };
                if steps < 1.0
                    || steps.fract() != 0.0
                    || !matches!(t.get("steps"), Some(Value::Integer(_)))
                {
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
                (0..n)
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
                    .collect()
            }
            v => {
                return Err(doc.err(
                    it,
                    key,
                    &format!(
                        "expected an array of values or {{ from, to, steps }}, found {}",
                        type_name(v)
                    ),
                ));
            }
        };
        if values.len() > MAX_AXIS {
            return Err(doc.err(
                it,
                key,
                &format!("{} values: at most {MAX_AXIS} per axis", values.len()),
            ));
        }
        for x in &values {
            check(doc, it, key, d, *x)?;
        }
        // Duplicates, in n log n (the values are finite, checked above).
        let mut sorted = values.clone();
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
        let Value::Table(t) = &it.value else {
            return Err(doc.err(it, key, &format!("expected a table such as {{ dist = \"uniform\", min = 0.0, max = 1.0 }}, found {}", type_name(&it.value))));
        };
        let dist_name =
            match t.get("dist") {
                Some(Value::String(s)) => s.as_str(),
                _ => return Err(doc.err(
                    it,
                    key,
                    "missing or invalid `dist`: expected \"uniform\", \"normal\" or \"lognormal\"",
                )),
            };
        let allowed: &[&str] = match dist_name {
            "uniform" => &["dist", "min", "max"],
            "normal" => &["dist", "mean", "std", "min", "max"],
            "lognormal" => &["dist", "mu", "median", "sigma", "min", "max"],
            other => return Err(doc.err(
                it,
                key,
                &format!(
                    "unknown dist \"{other}\": expected \"uniform\", \"normal\" or \"lognormal\""
                ),
            )),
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
        let dist = match dist_name {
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
                let mass = super::expand::normal_mass(mean, std, min, max);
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
                let mass = super::expand::normal_mass(mu, sigma, min.max(1e-300).ln(), max.ln());
                if mass < 1e-9 {
                    return Err(doc.err(
                        it,
                        key,
                        &format!(
                            "[min, max] holds only {mass:.1e} of the distribution's probability"
                        ),
                    ));
                }
                Dist::LogNormal {
                    mu,
                    sigma,
                    min,
                    max,
                }
            }
        };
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
