//! The settings of the two commands that search a study's uncertainty set rather than
//! sample it: `[search]` (`mc-study search`, the worst case) and `[rare]` (`mc-study rare`,
//! small failure probabilities). `mc-study run` ignores both sections.

/// What a worst-case search maximises (`search.objective`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Objective {
    /// The ultimate bound `ub` [rad].
    Ub,
    /// The end-effector bound `ee_ub` [m].
    EeUb,
    /// `ise_1 + ise_2` [rad² s].
    Ise,
    /// Closeness to divergence: `ub / e_fail`.
    Divergence,
}

impl Objective {
    pub const ALL: [Objective; 4] = [
        Objective::Ub,
        Objective::EeUb,
        Objective::Ise,
        Objective::Divergence,
    ];
    /// As the study file names it.
    pub fn name(self) -> &'static str {
        match self {
            Objective::Ub => "ub",
            Objective::EeUb => "ee_ub",
            Objective::Ise => "ise",
            Objective::Divergence => "divergence",
        }
    }
    pub fn from_name(s: &str) -> Option<Objective> {
        Self::ALL.into_iter().find(|o| o.name() == s)
    }
    /// Its unit, for tables and charts.
    pub fn unit(self) -> &'static str {
        match self {
            Objective::Ub => "rad",
            Objective::EeUb => "m",
            Objective::Ise => "rad² s",
            Objective::Divergence => "1",
        }
    }
    /// What it is, in words.
    pub fn meaning(self) -> &'static str {
        match self {
            Objective::Ub => "the ultimate bound, max ‖e‖ over the window",
            Objective::EeUb => "the end-effector bound, max end-effector error over the window",
            Objective::Ise => "the tracking index, ise_1 + ise_2",
            Objective::Divergence => "the closeness to divergence, ub / e_fail",
        }
    }
}

/// `[search]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Search {
    pub objective: Objective,
    /// Candidates per generation (λ).
    pub population: u64,
    pub generations: u64,
    /// Standard deviations an untruncated side of a normal or lognormal draw spans in the
    /// searched box.
    pub sigmas: f64,
}

impl Default for Search {
    fn default() -> Self {
        Search {
            objective: Objective::Ub,
            population: 100,
            generations: 20,
            sigmas: 4.0,
        }
    }
}

/// `[rare]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rare {
    /// Runs per level.
    pub runs: u64,
    pub p0: f64,
    pub max_levels: u64,
    /// Failure: `ub ≥ ub_fail` or divergence; `None`: divergence alone.
    pub ub_fail: Option<f64>,
}

impl Default for Rare {
    fn default() -> Self {
        Rare {
            runs: 1000,
            p0: 0.1,
            max_levels: 6,
            ub_fail: None,
        }
    }
}

/// The chains of a subset-simulation level of `n` runs at conditional probability `p0`:
/// `(seeds, states per chain)`, or why `n` and `p0` do not make whole chains.
pub fn chain_layout(n: u64, p0: f64) -> Result<(u64, u64), String> {
    let s = (n as f64 * p0).round() as u64;
    if !(p0 > 0.0 && p0 <= 0.5) {
        return Err(format!("p0 = {p0} is out of range: expected (0, 0.5]"));
    }
    if s < 2 || (s as f64 - n as f64 * p0).abs() > 1e-9 || !n.is_multiple_of(s) {
        return Err(format!(
            "{n} runs per level at p0 = {p0}: runs · p0 must be a whole number of chains, at least 2, that divides the runs (e.g. runs = 1000, p0 = 0.1)"
        ));
    }
    Ok((s, n / s))
}

impl super::Dist {
    /// The interval a worst-case search spans for this draw: its support, an untruncated
    /// side of a normal (lognormal) cut at `sigmas` standard deviations of it (of its log).
    pub fn search_box(&self, sigmas: f64) -> (f64, f64) {
        match *self {
            super::Dist::Uniform { min, max } => (min, max),
            super::Dist::Normal {
                mean,
                std,
                min,
                max,
            } => (min.max(mean - sigmas * std), max.min(mean + sigmas * std)),
            super::Dist::LogNormal {
                mu,
                sigma,
                min,
                max,
            } => (
                min.max((mu - sigmas * sigma).exp()),
                max.min((mu + sigmas * sigma).exp()),
            ),
        }
    }
    /// The draw at the point `x` of standard normal space: the law's own inverse CDF at
    /// `Φ(x)`, `x` held within ±8 (validation keeps an untruncated side valid that far).
    pub fn at_normal(&self, x: f64) -> f64 {
        use statrs::distribution::{ContinuousCDF, Normal};
        let n = Normal::standard();
        let x = x.clamp(-8.0, 8.0);
        let u = if x < 0.0 { n.cdf(x) } else { 1.0 - n.cdf(-x) };
        self.sample(u.clamp(f64::MIN_POSITIVE, 1.0 - f64::EPSILON / 2.0))
    }
}

impl super::Study {
    /// `[search]` as given, or its defaults.
    pub fn search_settings(&self) -> Search {
        self.search.unwrap_or_default()
    }
    /// `[rare]` as given, or its defaults.
    pub fn rare_settings(&self) -> Rare {
        self.rare.unwrap_or_default()
    }
    /// The box a worst-case search spans, one interval per `[random]` key in file order.
    pub fn search_box(&self) -> Vec<(f64, f64)> {
        let sigmas = self.search_settings().sigmas;
        self.random
            .iter()
            .map(|r| r.dist.search_box(sigmas))
            .collect()
    }
    /// The parameters of cell `cell` with the `[random]` keys at `values` (file order).
    pub fn params_at(&self, cell: u64, values: &[f64]) -> super::Params {
        let mut p = self.cell_params(cell);
        for (r, &x) in self.random.iter().zip(values) {
            p.set_def(r.def, r.joint, x);
        }
        p
    }
}
