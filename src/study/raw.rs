//! The study file as written: TOML parsed with byte spans, sections flattened to dotted
//! keys (`controller.observer.omega_n`), `--set KEY=VALUE` overrides merged on top. No
//! meaning is given to any value here; `validate` does that.

use std::ops::Range;

use serde::Deserialize;
use serde::de::{Deserializer, MapAccess, Visitor};
use toml::Spanned;

use super::error::{Origin, Sources, StudyError};

/// One value with where it came from.
#[derive(Clone, Debug)]
pub struct Item {
    pub value: toml::Value,
    pub span: Range<usize>,
    pub origin: Origin,
}

/// Map entries in file order, each value with its span.
#[derive(Debug, Default)]
pub struct Entries(pub Vec<(String, Spanned<toml::Value>)>);

impl<'de> Deserialize<'de> for Entries {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Entries;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a table")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut m: A) -> Result<Entries, A::Error> {
                let mut v = Vec::new();
                while let Some((k, val)) = m.next_entry::<String, Spanned<toml::Value>>()? {
                    v.push((k, val));
                }
                Ok(Entries(v))
            }
        }
        d.deserialize_map(V)
    }
}

/// The sections a study file may have.
#[derive(Deserialize, Debug, Default)]
#[serde(deny_unknown_fields)]
pub struct RawDoc {
    pub study: Option<Entries>,
    pub sim: Option<Entries>,
    pub reference: Option<Entries>,
    pub plant: Option<Entries>,
    pub controller: Option<Entries>,
    pub sweep: Option<Entries>,
    pub random: Option<Entries>,
    pub sensitivity: Option<Entries>,
    pub search: Option<Entries>,
    pub rare: Option<Entries>,
    pub margin: Option<Entries>,
    pub tune: Option<Entries>,
}

/// The merged, flattened study document.
#[derive(Debug)]
pub struct Doc {
    pub sources: Sources,
    /// Every key of `[study]`, `[sim]`, `[reference]`, `[plant]`, `[controller]`,
    /// `[sensitivity]`, `[search]`, `[rare]`, `[margin]`, `[tune]`, dotted.
    pub keys: Vec<(String, Item)>,
    /// `[sweep]` axes and `[random]` draws, in file order, keyed by parameter.
    pub sweep: Vec<(String, Item)>,
    pub random: Vec<(String, Item)>,
}

impl Doc {
    pub fn get(&self, key: &str) -> Option<&Item> {
        self.keys.iter().find(|(k, _)| k == key).map(|(_, i)| i)
    }
    pub fn err(&self, item: &Item, key: &str, msg: &str) -> StudyError {
        self.sources
            .error(&item.origin, item.span.clone(), key, msg)
    }
    /// An error not tied to a value (a missing key): points at the file's start.
    pub fn err_file(&self, key: &str, msg: &str) -> StudyError {
        self.sources.error(&Origin::File, 0..0, key, msg)
    }
}

fn parse_toml(text: &str) -> Result<RawDoc, (Range<usize>, String)> {
    toml::from_str::<RawDoc>(text).map_err(|e| {
        let msg = e.message().trim().to_string();
        let span = e.span().unwrap_or(0..0);
        // The key of the line the error is on (the toml crate's words name none).
        let line = text[..span.start.min(text.len())]
            .rsplit('\n')
            .next()
            .unwrap_or("")
            .to_string()
            + text[span.start.min(text.len())..]
                .split('\n')
                .next()
                .unwrap_or("");
        let key = line
            .split_once('=')
            .map(|(k, _)| k.trim().trim_matches('"').to_string())
            .filter(|k| !k.is_empty() && !k.starts_with('['));
        let msg = if msg.starts_with("unknown field") {
            format!(
                "unknown section: {}",
                msg.trim_start_matches("unknown field ")
            )
        } else if msg.contains("value was too large")
            || msg.contains("number too large")
            || msg.contains("as i128")
        {
            format!(
                "{}: the integer is too large (at most {})",
                key.as_deref()
                    .map_or("a value".to_string(), |k| format!("`{k}`")),
                i64::MAX
            )
        } else if msg.starts_with("duplicate key") {
            match &key {
                Some(k) => format!("duplicate key `{k}`: it is given twice in its table; keep one"),
                None => msg,
            }
        } else {
            msg
        };
        (span, msg)
    })
}

fn flatten(prefix: &str, entries: Entries, origin: &Origin, out: &mut Vec<(String, Item)>) {
    for (k, v) in entries.0 {
        let span = v.span();
        let key = format!("{prefix}.{k}");
        flatten_value(key, v.into_inner(), span, origin, out);
    }
}

fn flatten_value(
    key: String,
    value: toml::Value,
    span: Range<usize>,
    origin: &Origin,
    out: &mut Vec<(String, Item)>,
) {
    match value {
        toml::Value::Table(t) => {
            for (k, v) in t {
                flatten_value(format!("{key}.{k}"), v, span.clone(), origin, out);
            }
        }
        value => out.push((
            key,
            Item {
                value,
                span,
                origin: origin.clone(),
            },
        )),
    }
}

fn upsert(list: &mut Vec<(String, Item)>, key: String, item: Item) {
    match list.iter_mut().find(|(k, _)| *k == key) {
        Some(slot) => slot.1 = item,
        None => list.push((key, item)),
    }
}

fn absorb(doc: &mut Doc, raw: RawDoc, origin: Origin) {
    let mut keys = Vec::new();
    for (name, sec) in [
        ("study", raw.study),
        ("sim", raw.sim),
        ("reference", raw.reference),
        ("plant", raw.plant),
        ("controller", raw.controller),
        ("sensitivity", raw.sensitivity),
        ("search", raw.search),
        ("rare", raw.rare),
        ("margin", raw.margin),
        ("tune", raw.tune),
    ] {
        if let Some(sec) = sec {
            flatten(name, sec, &origin, &mut keys);
        }
    }
    for (k, item) in keys {
        upsert(&mut doc.keys, k, item);
    }
    for (list, sec) in [(&mut doc.sweep, raw.sweep), (&mut doc.random, raw.random)] {
        for (k, v) in sec.unwrap_or_default().0 {
            let span = v.span();
            upsert(
                list,
                k,
                Item {
                    value: v.into_inner(),
                    span,
                    origin: origin.clone(),
                },
            );
        }
    }
}

/// Parses the study text and applies `--set KEY=VALUE` overrides (a VALUE that is not a
/// TOML value is taken as a string, so `--set reference.kind=joint_sine` works).
pub fn parse(path: &str, text: &str, sets: &[String]) -> Result<Doc, StudyError> {
    let mut sources = Sources {
        path: path.to_string(),
        text: text.to_string(),
        sets: Vec::new(),
    };
    let raw =
        parse_toml(text).map_err(|(span, msg)| sources.error(&Origin::File, span, "", &msg))?;
    let mut raws = Vec::new();
    for (i, s) in sets.iter().enumerate() {
        let Some((k, v)) = s.split_once('=') else {
            sources.sets.push((s.clone(), String::new()));
            return Err(sources.error(
                &Origin::Set(i),
                0..0,
                "",
                "expected KEY=VALUE, for example --set study.samples=10",
            ));
        };
        let (k, v) = (k.trim(), v.trim());
        if s.contains(['\n', '\r']) {
            sources
                .sets
                .push((s.replace(['\n', '\r'], " "), String::new()));
            return Err(sources.error(
                &Origin::Set(i),
                0..0,
                k,
                "a --set value is one TOML value on one line (this one holds a line break)",
            ));
        }
        let as_value = format!("{k} = {v}");
        let as_string = format!("{k} = {}", toml::Value::String(v.to_string()));
        // A number that does not parse (too large) is that error, not a string.
        let numeric = !v.is_empty()
            && v.trim_start_matches(['-', '+'])
                .chars()
                .all(|c| c.is_ascii_digit() || c == '_');
        let (toml_text, parsed) = match parse_toml(&as_value) {
            Ok(r) => (as_value, Ok(r)),
            Err(e1) if numeric => (as_value, Err(e1)),
            Err(e1) => match parse_toml(&as_string) {
                Ok(r) => (as_string, Ok(r)),
                Err(_) => (as_value, Err(e1)),
            },
        };
        sources.sets.push((s.clone(), toml_text));
        match parsed {
            Ok(r) => raws.push(r),
            Err((_, msg)) => {
                // The error names the key already.
                let msg = msg.strip_prefix(&format!("`{k}`: ")).unwrap_or(&msg);
                return Err(sources.error(&Origin::Set(i), 0..0, k, msg));
            }
        }
    }
    let mut doc = Doc {
        sources,
        keys: Vec::new(),
        sweep: Vec::new(),
        random: Vec::new(),
    };
    absorb(&mut doc, raw, Origin::File);
    for (i, r) in raws.into_iter().enumerate() {
        absorb(&mut doc, r, Origin::Set(i));
    }
    Ok(doc)
}
