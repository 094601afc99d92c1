//! Small failure probabilities by subset simulation (Au and Beck, Probabilistic Engineering
//! Mechanics 16, 2001), in standard normal space, written as ask/tell so that the chains
//! of every (controller, cell) of a study advance in one batch.
//!
//! A limit state `G(x)` (larger worse) fails where `G ≥ 1`. Level 0 is plain Monte Carlo
//! with `n` runs. While fewer than `p0 · n` of a level's runs fail, its `p0 · n` worst runs
//! seed as many Markov chains, which the modified Metropolis algorithm (one component at a
//! time, uniform proposal of half-width 1 about the current value, accepted by the ratio of
//! standard normal densities; the candidate then kept only where `G` stays at or above the
//! level's threshold) grows to `1 / p0` states each: `n` runs conditional on exceeding the
//! threshold, the `p0 · n`-th largest `G` of the level before. The probability is the
//! product of the levels' fractions; its coefficient of variation is Au and Beck's, each
//! level's `(1 − p_j) / (p_j n) · (1 + γ_j)` with `γ_j` from the correlation of the
//! indicator along the chains, summed over levels as if they were independent (which, as
//! they note, errs low: the levels share seeds).

use serde::{Deserialize, Serialize};

use super::search::normal;
use crate::rng;

/// The settings of a subset simulation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SusConfig {
    /// Runs per level.
    pub n: usize,
    /// Conditional probability of each intermediate level: `n · p0` chains of `1 / p0`.
    pub p0: f64,
    /// Levels at most after plain Monte Carlo (so probabilities down to about `p0^levels`).
    pub max_levels: usize,
}

impl SusConfig {
    /// Chains (seeds) per level.
    pub fn seeds(&self) -> usize {
        (self.n as f64 * self.p0).round() as usize
    }
    /// States per chain, the seed included.
    pub fn chain_len(&self) -> usize {
        self.n / self.seeds().max(1)
    }
    /// Why the settings cannot be used, if they cannot.
    pub fn check(&self) -> Result<(), String> {
        crate::study::settings::chain_layout(self.n as u64, self.p0).map(|_| ())
    }
}

/// One level of a finished simulation: runs conditional on `G ≥ threshold`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Level {
    pub level: usize,
    /// The level's threshold (−∞ for level 0, plain Monte Carlo).
    #[serde(with = "super::serde_num")]
    pub threshold: f64,
    /// Fraction of the level's runs at or above the next threshold (1 for the last level:
    /// that fail).
    #[serde(with = "super::serde_num")]
    pub p: f64,
    /// Au and Beck's chain correlation factor (0 for level 0).
    #[serde(with = "super::serde_num")]
    pub gamma: f64,
    /// The level's coefficient of variation.
    #[serde(with = "super::serde_num")]
    pub cov: f64,
    /// Runs integrated for this level.
    pub runs: usize,
    /// Fraction of the chains' candidates kept (NaN for level 0).
    #[serde(with = "super::serde_num")]
    pub acceptance: f64,
    /// The largest `G` among the level's runs.
    #[serde(with = "super::serde_num")]
    pub max_g: f64,
}

/// The estimate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SusResult {
    #[serde(with = "super::serde_num")]
    pub p: f64,
    #[serde(with = "super::serde_num")]
    pub cov: f64,
    pub levels: Vec<Level>,
    pub runs: usize,
    /// Whether any run failed (`false`: `max_levels` ran out first with none, and `p` is 0:
    /// the probability is then below about `p0^levels / n`).
    pub reached: bool,
}

/// A point of the space and its limit state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Pt {
    x: Vec<f64>,
    #[serde(with = "super::serde_num")]
    g: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Chain {
    states: Vec<Pt>,
    /// The candidate asked for this chain's next state, if one was.
    candidate: Option<Vec<f64>>,
}

/// A subset simulation in `R^k`, asked and told one batch of candidates at a time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Subset {
    pub config: SusConfig,
    pub seed: u64,
    pub stream: u32,
    pub k: usize,
    /// Random draws made so far (the counter of the next one).
    draws: u64,
    /// The current level's runs and their `G` (once complete).
    samples: Vec<Pt>,
    chains: Vec<Chain>,
    #[serde(with = "super::serde_num")]
    threshold: f64,
    #[serde(with = "super::serde_num")]
    p_before: f64,
    asked: usize,
    accepted: usize,
    level_runs: usize,
    pub levels: Vec<Level>,
    pub runs: usize,
    pub result: Option<SusResult>,
}

impl Subset {
    pub fn new(k: usize, config: SusConfig, seed: u64, stream: u32) -> Self {
        Subset {
            config,
            seed,
            stream,
            k,
            draws: 0,
            samples: Vec::new(),
            chains: Vec::new(),
            threshold: f64::NEG_INFINITY,
            p_before: 1.0,
            asked: 0,
            accepted: 0,
            level_runs: 0,
            levels: Vec::new(),
            runs: 0,
            result: None,
        }
    }
    pub fn done(&self) -> bool {
        self.result.is_some()
    }
    /// Why this simulation, read back from saved state, is not one that [`Self::new`]`(k,
    /// config, seed, stream)` and its rounds could have made (its settings, the sizes of its
    /// levels and chains, its counters), if it is not.
    pub fn check(&self, k: usize, config: SusConfig, seed: u64, stream: u32) -> Result<(), String> {
        if self.config != config {
            return Err("its settings differ from the study's [rare]".into());
        }
        if self.seed != seed {
            return Err(format!("its seed {} is not the study's {seed}", self.seed));
        }
        if self.stream != stream {
            return Err("its random stream is not this problem's and repetition's".into());
        }
        if self.k != k {
            return Err(format!(
                "its dimension {} is not the study's {k} drawn keys",
                self.k
            ));
        }
        let len = config.chain_len();
        let point = |x: &[f64]| x.len() == k && x.iter().all(|v| v.is_finite());
        if self.levels.len() > config.max_levels + 1
            || self.levels.iter().enumerate().any(|(i, l)| l.level != i)
        {
            return Err(format!(
                "{} levels, of at most {} (rare.max_levels + 1)",
                self.levels.len(),
                config.max_levels + 1
            ));
        }
        if self.chains.len() > config.seeds()
            || self.samples.len() > config.n
            || self.chains.iter().any(|c| {
                c.states.is_empty()
                    || c.states.len() > len
                    || c.states.iter().any(|p| !point(&p.x))
                    || c.candidate.as_ref().is_some_and(|x| !point(x))
            })
            || self.samples.iter().any(|p| !point(&p.x))
        {
            return Err(format!(
                "its chains or runs are not those of {} runs per level in {} chains of {len}",
                config.n,
                config.seeds()
            ));
        }
        if self.accepted > self.asked
            || self.threshold.is_nan()
            || !(self.p_before > 0.0 && self.p_before <= 1.0)
        {
            return Err("its counters, threshold or level probability are not possible".into());
        }
        if let Some(r) = &self.result
            && !(r.p.is_finite()
                && (0.0..=1.0).contains(&r.p)
                && r.levels.len() <= config.max_levels + 1
                && r.levels == self.levels
                && r.runs == self.runs)
        {
            return Err("its result is not a probability of its own levels".into());
        }
        self.check_levels(config)
    }
    /// The levels and counters against each other and the settings: the runs are the
    /// levels' and the current level's, at most what the settings allow; level 0 is plain
    /// Monte Carlo, later thresholds rise; the probability carried is the levels' product;
    /// chains exist only after level 0.
    fn check_levels(&self, config: SusConfig) -> Result<(), String> {
        let n = config.n;
        let most = n + config.max_levels * (n - config.seeds());
        let counted: usize = self.levels.iter().map(|l| l.runs).sum::<usize>() + self.level_runs;
        if self.runs != counted
            || self.runs > most
            || self.level_runs > n
            || self.asked > n
            || self.draws > ((config.max_levels + 1) * n) as u64
        {
            return Err(format!(
                "its counters ({} runs, {} in the current level, {} draws) are not those of its levels, or beyond the {most} runs its settings allow",
                self.runs, self.level_runs, self.draws
            ));
        }
        let thresholds_ok = self.levels.iter().enumerate().all(|(i, l)| {
            (0.0..=1.0).contains(&l.p)
                && l.runs <= n
                && if i == 0 {
                    l.threshold == f64::NEG_INFINITY
                } else {
                    l.threshold.is_finite() && l.threshold >= self.levels[i - 1].threshold
                }
        });
        if !thresholds_ok || (!self.chains.is_empty() && self.levels.is_empty()) {
            return Err("its levels are not a subset simulation's".into());
        }
        if self.result.is_none() {
            let product = self.levels.iter().fold(1.0, |a, l| a * l.p);
            if (self.p_before - product).abs() > 1e-12 * product {
                return Err("its level probability is not the product of its levels'".into());
            }
        }
        Ok(())
    }
    /// The most runs it can still ask for: the current level's chains' missing states and
    /// `n − p0 n` for each level it may still add (fewer where chains stand still).
    pub fn runs_left_at_most(&self) -> usize {
        if self.done() {
            return 0;
        }
        let len = self.config.chain_len();
        let later = self.config.max_levels.saturating_sub(self.levels.len())
            * (self.config.n - self.config.seeds());
        if self.chains.is_empty() {
            self.config.n + later
        } else {
            self.chains
                .iter()
                .map(|c| len.saturating_sub(c.states.len()))
                .sum::<usize>()
                + later
        }
    }
    fn uniforms(&mut self, d: usize) -> [f64; 2] {
        rng::uniform2(self.seed, self.draws, self.stream, d as u32)
    }
    /// The points to evaluate next (empty once done).
    pub fn ask(&mut self) -> Vec<Vec<f64>> {
        if self.done() {
            return Vec::new();
        }
        if self.chains.is_empty() {
            // Level 0: plain Monte Carlo.
            let mut pts = Vec::with_capacity(self.config.n);
            for _ in 0..self.config.n {
                let x = (0..self.k).map(|d| normal(self.uniforms(d))).collect();
                self.draws += 1;
                pts.push(x);
            }
            return pts;
        }
        // One modified-Metropolis step of every chain still growing; a candidate that moved
        // no component is the current state again and costs no run.
        let len = self.config.chain_len();
        loop {
            let mut pts = Vec::new();
            for c in 0..self.chains.len() {
                if self.chains[c].states.len() >= len {
                    continue;
                }
                let cur = self.chains[c].states.last().expect("seeded").clone();
                let mut cand = cur.x.clone();
                let mut moved = false;
                for (d, x) in cand.iter_mut().enumerate() {
                    let u = self.uniforms(d);
                    let xi = *x + (2.0 * u[0] - 1.0);
                    // φ(ξ)/φ(x) = exp((x² − ξ²)/2).
                    if u[1] < ((*x * *x - xi * xi) / 2.0).exp() {
                        *x = xi;
                        moved = true;
                    }
                }
                self.draws += 1;
                self.asked += 1;
                if moved {
                    pts.push(cand.clone());
                    self.chains[c].candidate = Some(cand);
                } else {
                    self.chains[c].states.push(cur);
                }
            }
            if !pts.is_empty() {
                return pts;
            }
            if self.chains.iter().all(|c| c.states.len() >= len) {
                // Every chain stood still on its last step: the level is complete already.
                self.close_level();
                if self.done() {
                    return Vec::new();
                }
            }
        }
    }
    /// Takes `G` of the points [`Self::ask`] gave, in its order.
    pub fn tell(&mut self, points: &[Vec<f64>], g: &[f64]) {
        assert_eq!(points.len(), g.len());
        self.runs += points.len();
        self.level_runs += points.len();
        if self.chains.is_empty() {
            self.samples = points
                .iter()
                .zip(g)
                .map(|(x, &g)| Pt { x: x.clone(), g })
                .collect();
            self.advance();
            return;
        }
        let mut it = g.iter();
        let threshold = self.threshold;
        for c in &mut self.chains {
            if let Some(cand) = c.candidate.take() {
                let gc = *it.next().expect("one value per candidate");
                if gc >= threshold {
                    c.states.push(Pt { x: cand, g: gc });
                    self.accepted += 1;
                } else {
                    let cur = c.states.last().expect("seeded").clone();
                    c.states.push(cur);
                }
            }
        }
        if self
            .chains
            .iter()
            .all(|c| c.states.len() >= self.config.chain_len())
        {
            self.close_level();
        }
    }
    fn close_level(&mut self) {
        self.samples = self
            .chains
            .iter()
            .flat_map(|c| c.states.iter().cloned())
            .collect();
        self.advance();
    }
    /// With the current level's runs complete: finish, or seed the next level.
    fn advance(&mut self) {
        let n = self.samples.len();
        let nc = self.config.seeds();
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| self.samples[b].g.total_cmp(&self.samples[a].g));
        let failed = self.samples.iter().filter(|s| s.g >= 1.0).count();
        let level = self.levels.len();
        let last = failed >= nc || level >= self.config.max_levels;
        let next = if last {
            1.0
        } else {
            self.samples[order[nc - 1]].g
        };
        let hits = self.samples.iter().filter(|s| s.g >= next).count();
        let p = hits as f64 / n as f64;
        let gamma = if self.chains.is_empty() {
            0.0
        } else {
            self.gamma(next, p)
        };
        let cov = if p > 0.0 {
            ((1.0 - p) / (p * n as f64) * (1.0 + gamma)).sqrt()
        } else {
            f64::INFINITY
        };
        self.levels.push(Level {
            level,
            threshold: self.threshold,
            p,
            gamma,
            cov,
            runs: self.level_runs,
            acceptance: if self.asked > 0 {
                self.accepted as f64 / self.asked as f64
            } else {
                f64::NAN
            },
            max_g: self.samples[order[0]].g,
        });
        self.level_runs = 0;
        self.asked = 0;
        self.accepted = 0;
        if last {
            let cov2: f64 = self.levels.iter().map(|l| l.cov * l.cov).sum();
            self.result = Some(SusResult {
                p: self.p_before * p,
                cov: cov2.sqrt(),
                levels: self.levels.clone(),
                runs: self.runs,
                reached: failed > 0,
            });
            self.chains.clear();
            self.samples.clear();
            return;
        }
        self.p_before *= p;
        self.threshold = next;
        self.chains = order[..nc]
            .iter()
            .map(|&i| Chain {
                states: vec![self.samples[i].clone()],
                candidate: None,
            })
            .collect();
        self.samples.clear();
    }
    /// Au and Beck's γ of the current chains for the indicator `G ≥ b`, whose mean is `p`.
    fn gamma(&self, b: f64, p: f64) -> f64 {
        let ns = self.config.chain_len();
        let nc = self.chains.len();
        let n = (ns * nc) as f64;
        let r0 = p * (1.0 - p);
        if r0 <= 0.0 {
            return 0.0;
        }
        let ind: Vec<Vec<f64>> = self
            .chains
            .iter()
            .map(|c| {
                c.states
                    .iter()
                    .map(|s| if s.g >= b { 1.0 } else { 0.0 })
                    .collect()
            })
            .collect();
        let mut g = 0.0;
        for k in 1..ns {
            let mut sum = 0.0;
            for c in &ind {
                for l in 0..ns - k {
                    sum += c[l] * c[l + k];
                }
            }
            let rk = sum / (n - (k * nc) as f64) - p * p;
            g += 2.0 * (1.0 - k as f64 / ns as f64) * rk / r0;
        }
        g
    }
}

/// Runs one subset simulation of `g` in `R^k` to the end, each batch at once (for analytic
/// limit states and tests; the model's simulations batch many of these together).
pub fn estimate(
    k: usize,
    config: SusConfig,
    seed: u64,
    mut g: impl FnMut(&[Vec<f64>]) -> Vec<f64>,
) -> SusResult {
    let mut s = Subset::new(k, config, seed, rng::stream_id("rare"));
    while !s.done() {
        let pts = s.ask();
        let v = g(&pts);
        s.tell(&pts, &v);
    }
    s.result.expect("done")
}

/// How a [`Combined`] estimate and its interval were obtained.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Basis {
    /// From the spread of the repetitions' estimates.
    Spread,
    /// Every repetition stopped at plain Monte Carlo (at least `p0 · n` of its first `n`
    /// runs failed): the pooled fraction with its exact Clopper–Pearson interval.
    Plain,
    /// No repetition reached a failure: the estimate is 0 and only an upper bound is proven,
    /// by the plain Monte Carlo levels (no failure in `R · n` runs).
    NoFailure,
}

impl Basis {
    pub fn name(self) -> &'static str {
        match self {
            Basis::Spread => "spread",
            Basis::Plain => "plain",
            Basis::NoFailure => "no_failure",
        }
    }
}

/// The estimate of `R` independent subset simulations of one problem.
///
/// `p` is the mean of their estimates (each is unbiased to `O(1/n)`, so their mean is; the
/// geometric mean would be biased low by the spread). Its coefficient of variation comes
/// from the spread actually seen, `cov = s / (√R · p)` with `s` the repetitions' sample
/// standard deviation, not from Au and Beck's formula (which, for one simulation, leaves
/// out the correlation between levels and was 1.5 times too small on the model at 6e-4).
/// The 95 % interval treats the mean as log-normal with that CoV and uses Student's t
/// with `R − 1` degrees of freedom: `p · exp(±t σ)`, `σ² = ln(1 + cov²)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Combined {
    pub basis: Basis,
    #[serde(with = "super::serde_num")]
    pub p: f64,
    /// The CoV of `p` (of the mean of the repetitions).
    #[serde(with = "super::serde_num")]
    pub cov: f64,
    /// The CoV of one repetition seen in their spread, `s / p`.
    #[serde(with = "super::serde_num")]
    pub cov_one: f64,
    /// The mean of the CoVs Au and Beck's formula states for one repetition, for comparison.
    #[serde(with = "super::serde_num")]
    pub cov_stated: f64,
    #[serde(with = "super::serde_num")]
    pub lo: f64,
    #[serde(with = "super::serde_num")]
    pub hi: f64,
    /// Where no failure was reached: the one-sided 95 % upper bound that the `R · n` runs
    /// of plain Monte Carlo without a failure prove, `1 − 0.05^(1 / (R n))` (about `3 / (R n)`).
    #[serde(with = "super::serde_num")]
    pub bound: f64,
    pub repetitions: usize,
    /// Repetitions that reached a failure.
    pub reached: usize,
    pub runs: usize,
}

/// The combined estimate of independent simulations `r` of `n` runs per level (at least 2).
pub fn combine(r: &[SusResult], n: usize) -> Combined {
    let reps = r.len();
    let rf = reps as f64;
    let runs = r.iter().map(|x| x.runs).sum();
    let reached = r.iter().filter(|x| x.reached).count();
    let (p, sd) = super::stats::mean_sd(&r.iter().map(|x| x.p).collect::<Vec<_>>());
    let stated: Vec<f64> = r.iter().map(|x| x.cov).filter(|c| c.is_finite()).collect();
    let cov_stated = if stated.is_empty() {
        f64::NAN
    } else {
        stated.iter().sum::<f64>() / stated.len() as f64
    };
    let mut c = Combined {
        basis: Basis::Spread,
        p,
        cov: sd / (rf.sqrt() * p),
        cov_one: sd / p,
        cov_stated,
        lo: f64::NAN,
        hi: f64::NAN,
        bound: f64::NAN,
        repetitions: reps,
        reached,
        runs,
    };
    let plain_runs = (reps * n) as u64;
    if reached == 0 {
        c.basis = Basis::NoFailure;
        c.bound = -(0.05f64.ln() / plain_runs as f64).exp_m1();
        c.lo = 0.0;
        c.hi = c.bound;
        (c.cov, c.cov_one) = (f64::NAN, f64::NAN);
    } else if r.iter().all(|x| x.levels.len() == 1) {
        // Plain Monte Carlo throughout: the pooled count and its exact interval.
        let k: f64 = r.iter().map(|x| x.p * n as f64).sum();
        let k = k.round() as u64;
        c.basis = Basis::Plain;
        c.p = k as f64 / plain_runs as f64;
        (c.lo, c.hi) = super::stats::clopper_pearson(k, plain_runs, 0.95);
        c.cov = ((1.0 - c.p) / (c.p * plain_runs as f64)).sqrt();
        // No levels: one simulation's spread and Au and Beck's formula say nothing more.
        (c.cov_one, c.cov_stated) = (f64::NAN, f64::NAN);
    } else {
        let t = super::stats::t975(rf - 1.0);
        let sigma = c.cov.powi(2).ln_1p().sqrt();
        c.lo = p * (-t * sigma).exp();
        c.hi = (p * (t * sigma).exp()).min(1.0);
    }
    c
}
