//! The study file: raw TOML with spans (`raw`) → validated [`Study`] (`validate`) →
//! expanded instances (`expand`). Errors name the file, line, column and key.

pub mod error;
pub mod expand;
pub mod inert;
pub mod jobs;
pub mod params;
pub mod raw;
pub mod saltelli;
pub mod settings;
pub mod sobol;
pub mod validate;

use crate::model::{ControllerKind, Reference};
pub use error::StudyError;
pub use jobs::Job;
pub use params::{P, ParamDef, Params};

/// One sweep axis: a parameter and its grid values.
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    pub key: String,
    pub def: &'static ParamDef,
    pub joint: Option<usize>,
    pub values: Vec<f64>,
}

/// A per-instance distribution.
#[derive(Clone, Debug, PartialEq)]
pub enum Dist {
    Uniform {
        min: f64,
        max: f64,
    },
    /// Optionally truncated to `[min, max]` (drawn by the inverse CDF, one uniform).
    Normal {
        mean: f64,
        std: f64,
        min: f64,
        max: f64,
    },
    /// `exp(N(mu, sigma²))`, optionally truncated to `[min, max]`.
    LogNormal {
        mu: f64,
        sigma: f64,
        min: f64,
        max: f64,
    },
}

impl Dist {
    /// Its name and fields as a study file writes them (`uniform`, `min`, `max`; bounds
    /// that do not truncate left out).
    pub fn fields(&self) -> (&'static str, Vec<(&'static str, f64)>) {
        let finite = |v: Vec<(&'static str, f64)>| -> Vec<(&'static str, f64)> {
            v.into_iter().filter(|(_, x)| x.is_finite()).collect()
        };
        match *self {
            Dist::Uniform { min, max } => ("uniform", finite(vec![("min", min), ("max", max)])),
            Dist::Normal {
                mean,
                std,
                min,
                max,
            } => (
                "normal",
                finite(vec![
                    ("mean", mean),
                    ("std", std),
                    ("min", min),
                    ("max", max),
                ]),
            ),
            Dist::LogNormal {
                mu,
                sigma,
                min,
                max,
            } => {
                let mut v = vec![("mu", mu), ("sigma", sigma)];
                if min > 0.0 {
                    v.push(("min", min));
                }
                v.push(("max", max));
                ("lognormal", finite(v))
            }
        }
    }
}

/// As in a study file: `{ dist = "uniform", min = 0.9, max = 1.1 }`.
impl std::fmt::Display for Dist {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        let (name, fields) = self.fields();
        write!(f, "{{ dist = \"{name}\"")?;
        for (k, x) in fields {
            write!(f, ", {k} = {}", toml::Value::Float(x))?;
        }
        write!(f, " }}")
    }
}

/// One randomized parameter.
#[derive(Clone, Debug, PartialEq)]
pub struct RandomParam {
    pub key: String,
    pub def: &'static ParamDef,
    pub joint: Option<usize>,
    pub dist: Dist,
}

/// A validated study.
#[derive(Clone, Debug)]
pub struct Study {
    pub name: String,
    pub description: String,
    pub seed: u64,
    /// Random instances per sweep cell (each run with every controller).
    pub samples: u64,
    pub controllers: Vec<ControllerKind>,
    pub reference: Reference,
    pub backlash: bool,
    /// `plant.kind = "double_integrator"`: the linear nominal plant.
    pub double_integrator: bool,
    pub constant_input_gain: bool,
    /// The nominal plant (also the controller's model), controller and sim settings.
    pub nominal: Params,
    pub sweep: Vec<Axis>,
    pub random: Vec<RandomParam>,
    /// The study as resolved (defaults filled, overrides applied), as TOML.
    pub resolved: String,
    /// Path of the study file, as given.
    pub path: String,
    /// The report's robustness threshold on p95 of `ub` [rad].
    pub ub_threshold: f64,
    /// The report's tolerated failure probability: a cell is robust only where the upper
    /// bound of its diverged fraction is at most this (default 0.05).
    pub p_fail_max: f64,
    /// How the `[random]` draws are made.
    pub sampling: Sampling,
    /// `[sensitivity]`: the samples of each cell are a Saltelli design over the `[random]`
    /// keys ([`saltelli`]; `sampling` is then `Sobol`).
    pub sensitivity: Option<saltelli::Saltelli>,
    /// `[search]`: the settings of `mc-study search` (defaults where absent).
    pub search: Option<settings::Search>,
    /// `[rare]`: the settings of `mc-study rare` (defaults where absent).
    pub rare: Option<settings::Rare>,
    /// `[margin]`: the settings of `mc-study margin` (it needs the section).
    pub margin: Option<settings::Margin>,
    /// `[tune]`: the settings of `mc-study tune` (it needs the section).
    pub tune: Option<settings::Tune>,
    /// The float64 reference table on this study's grid, built once on first use
    /// ([`Study::shared_reference_table`]) and shared by every batch of the run. It
    /// depends on `reference`, the nominal link lengths and `sim`: code that changes
    /// those on a study already used must reset it (`Default::default()`); changing
    /// anything else (the probe's noise, the samples) leaves it valid.
    pub table_cache: std::sync::OnceLock<std::sync::Arc<crate::model::RefTable<f64>>>,
}

/// How the `[random]` draws of each sample are made (`study.sampling`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sampling {
    /// Independent uniforms from Philox4x32-10, keyed by (seed, sample, key).
    Random,
    /// Owen-scrambled Sobol' points ([`sobol`]): sample `s` is point `s`, one dimension
    /// per `[random]` key in file order, each scrambled by a hash of (seed, key).
    Sobol,
}

impl Sampling {
    pub const ALL: [Sampling; 2] = [Sampling::Random, Sampling::Sobol];
    /// As `study.sampling` names it.
    pub fn name(self) -> &'static str {
        match self {
            Sampling::Random => "random",
            Sampling::Sobol => "sobol",
        }
    }
}
