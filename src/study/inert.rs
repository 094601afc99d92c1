//! Parameters that cannot act on a controller's runs in a study, and why: the PID has
//! no GPI observer and no ADRC gains, the ADRC controllers no PID gains, conventional
//! ADRC no predictor (so no assumed delay), the rigid transmission no spring and no gap,
//! and the double integrator no inertia, gravity, friction or transmission.
//!
//! With common random numbers (sample `s` is the same plant in every cell), the cells
//! along a swept axis that does not act on a controller repeat the same runs, bit for
//! bit (`tests/it/inert_checks.rs` checks every claim both ways on the engine itself).
//! `validate` and `run` say so, and the report reads such an axis as absent for that
//! controller rather than naming an arbitrary value of it as the best.

use super::Study;
use super::params::{P, ParamDef};
use crate::model::ControllerKind;
use crate::model::controller::{Law, ObserverKind};

/// The plant keys the double integrator (`q̈ = ka·sat(u(t − τ))`, unit inertia) ignores.
/// `plant.l1` and `plant.l2` still act: `ee_ub` measures the end effector through them.
const DI_IGNORES: &[P] = &[
    P::LC1,
    P::LC2,
    P::M1,
    P::M2,
    P::I1,
    P::I2,
    P::G0,
    P::B1,
    P::FC1,
    P::VS,
    P::JM,
    P::BM,
    P::KS,
    P::CS,
    P::ALPHA1,
];

/// Why `def` cannot act on the runs of controller `c` in a study with these plant
/// settings, or `None` if it can.
pub fn why(
    def: &ParamDef,
    c: ControllerKind,
    backlash: bool,
    double_integrator: bool,
) -> Option<String> {
    let k = def.key;
    let c = c.def();
    if double_integrator && DI_IGNORES.contains(&def.slot) {
        return Some(
            "plant.kind = \"double_integrator\" has unit inertia and no gravity, friction or transmission"
                .into(),
        );
    }
    if !backlash && matches!(def.slot, P::KS | P::CS | P::ALPHA1) {
        return Some("transmission = \"rigid\" has no spring and no gap".into());
    }
    // From the controller's registry entry: another observer's keys, another law's
    // gains, and the assumed delay without a predictor cannot act on it.
    if !c.observer.keys().contains(&k)
        && let Some(o) = ObserverKind::ALL.iter().find(|o| o.keys().contains(&k))
    {
        return Some(format!(
            "it has no {}, only {}",
            o.short(),
            c.observer.long()
        ));
    }
    if !c.law.gain_keys().contains(&k) && Law::ALL.iter().any(|l| l.gain_keys().contains(&k)) {
        return Some(format!("its gains are {}", c.law.gains()));
    }
    if !c.predictor && def.slot == P::ASSUMED_DELAY {
        return Some("it has no predictor, so no assumed delay".into());
    }
    None
}

impl Study {
    /// Why the parameter `def` cannot act on controller `c` in this study, if it cannot.
    pub fn inert(&self, def: &ParamDef, c: ControllerKind) -> Option<String> {
        why(def, c, self.backlash, self.double_integrator)
    }

    /// One sentence per swept or randomized key that does not act on some of the study's
    /// controllers, for `validate`, `run` and the report.
    pub fn inert_notes(&self) -> Vec<String> {
        let keys = self
            .sweep
            .iter()
            .map(|a| (a.key.as_str(), a.def, Some(a.values.len())))
            .chain(self.random.iter().map(|r| (r.key.as_str(), r.def, None)));
        let mut out = Vec::new();
        for (key, def, n) in keys {
            let idle: Vec<(ControllerKind, String)> = self
                .controllers
                .iter()
                .filter_map(|&c| self.inert(def, c).map(|w| (c, w)))
                .collect();
            let Some((_, why)) = idle.first() else {
                continue;
            };
            let all = idle.len() == self.controllers.len();
            let names: Vec<&str> = idle.iter().map(|(c, _)| c.name()).collect();
            let whom = if all && self.controllers.len() > 1 {
                "any of the study's controllers".to_string()
            } else {
                names.join(" or ")
            };
            // Reasons differ between controllers only for controller keys; name each.
            let reason = if idle.iter().all(|(_, w)| w == why) {
                why.to_string()
            } else {
                idle.iter()
                    .map(|(c, w)| format!("{}: {w}", c.name()))
                    .collect::<Vec<_>>()
                    .join("; ")
            };
            let effect = match n {
                Some(n) => format!(
                    "its {n} values repeat the same {} runs",
                    names.join(" and ")
                ),
                None => "its draws change nothing in those runs".to_string(),
            };
            let kind = if n.is_some() { "swept" } else { "random" };
            out.push(format!(
                "{key} ({kind}) does not act on {whom}: {reason}; {effect}"
            ));
        }
        out
    }
}
