//! The `[reference]` section: a circle in the workspace or a sine per joint.

use toml::Value;

use super::value::{did_you_mean, num, pair, string};
use crate::model::Reference;
use crate::study::error::StudyError;
use crate::study::raw::Doc;

pub(super) fn reference(doc: &Doc) -> Result<Reference, StudyError> {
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
