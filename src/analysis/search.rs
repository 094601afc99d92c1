//! Worst-case search: CMA-ES (Hansen's (μ/μ_w, λ) evolution strategy with cumulative
//! step-size adaptation, default parameters of his 2016 tutorial, arXiv:1604.00772) over the
//! unit box, written as ask/tell so that every generation of every search of a study is
//! integrated in one batch. A search maximises a [`Score`]; what the box's coordinates mean
//! (the `[random]` keys' supports) and which metric is scored is [`Objective`]'s and the
//! caller's business.
//!
//! Why CMA-ES rather than the cross-entropy method: both need only the ranking of a
//! generation (so a diverged run, which has no value, ranks simply as worst), and both cost
//! nothing beyond their runs. But the cross-entropy method's law shrinks by a fixed factor
//! each generation whatever progress it makes: here it stopped short on a linear slope
//! towards a corner (3.92 of 4.5 after 30 generations of 100) and, with a diagonal law, on
//! a rotated quadratic; enlarging its spread by the step it made instead let it grow without
//! bound on a flat coordinate. CMA-ES's step-size control is exactly the missing piece, and
//! its covariance learns the correlated, ill-conditioned directions that coupled plant
//! parameters give (delay against gain, say).
//!
//! The generations follow a fixed schedule ([`Cmaes::phase_of`]), each one batch:
//!
//! - **Generation 0** is a space-filling design over the box rather than a first normal
//!   sample: its `2^k` vertices where they fit in the generation (the worst plant of a box
//!   of parameters often lies on one, as with interval plants in robust control, though
//!   nothing guarantees it for this nonlinear loop), the rest scrambled Sobol' points.
//! - **Generation 1** scans each coordinate over its whole range through the design's
//!   worst point, the others held (the population shared among the coordinates). On the
//!   model the worst is often on a face or inside the box, not at a vertex: the backlash gap
//!   makes ub non-monotone (at a vertex's worst, the largest ub lay at a gap of 0.0005 of
//!   0.003), and a shorter delay can diverge earlier. Before the scan, every worst case the
//!   search reported on `studies/worst_case.toml` was a vertex of generation 0.
//! - **CMA-ES** then starts from the best point so far with step 0.3 and, whenever
//!   [`PATIENCE`] generations pass without a more severe run (or its law shrinks to a
//!   point), restarts there with identity covariance and half its last starting step
//!   (IPOP's restarts, with the step shrinking rather than the population growing: the
//!   population is the batch, fixed by the study). On the model a search that began at the
//!   box's centre walked to the nearest bad corner and stayed there, while the worst lay at
//!   the opposite one.
//! - **The last generation** scans each coordinate over [`LOCAL_SCAN`] of the box either
//!   side of the best point: a local refinement of what CMA-ES's last steps left.
//!
//! docs/search.md publishes this schedule's worst cases against dense grids of the box at
//! the shipped budget and at ten times it (`tests/it/search_brute.rs`).
//!
//! The box: the strategy moves in `R^k` and each candidate `y` is evaluated at its mirror
//! image in `[0, 1]^k` (the triangle wave `y mod 2`, folded), so the objective it sees is
//! continuous with no flat region outside, and faces and corners, where the worst plant of
//! a box usually lies, are reached without a penalty.

use serde::{Deserialize, Serialize};

use crate::model::Metrics;
use crate::rng;
use crate::study::settings::Objective;

/// How bad a run is, larger worse: any diverged run is worse than every bounded one, and
/// among diverged runs the earlier divergence is worse (`value` is then `T − t_div`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Score {
    pub diverged: bool,
    #[serde(with = "super::serde_num")]
    pub value: f64,
}

impl Score {
    pub fn bounded(value: f64) -> Self {
        Score {
            diverged: false,
            value,
        }
    }
    /// The total order searches rank by (NaN, which no run yields, below everything).
    pub fn rank(&self, o: &Score) -> std::cmp::Ordering {
        let v = |s: &Score| {
            if s.value.is_nan() {
                f64::NEG_INFINITY
            } else {
                s.value
            }
        };
        self.diverged
            .cmp(&o.diverged)
            .then(v(self).total_cmp(&v(o)))
    }
}

/// The score of a run of `duration` seconds with divergence threshold `e_fail` under
/// `objective`: its value, or for a diverged run `T − t_div`, ranked above every bounded one.
pub fn score(objective: Objective, m: &Metrics, duration: f64, e_fail: f64) -> Score {
    if let Some(t) = m.diverged_at.filter(|_| m.diverged) {
        return Score {
            diverged: true,
            value: duration - t,
        };
    }
    let v = match objective {
        Objective::Ub => m.ub,
        Objective::EeUb => m.ee_ub,
        Objective::Ise => m.ise[0].zip(m.ise[1]).map(|(a, b)| a + b),
        Objective::Divergence => m.ub.map(|u| u / e_fail),
    };
    Score::bounded(v.unwrap_or(f64::NAN))
}

/// The settings of a search: `population` candidates (λ) in each of `generations`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SearchConfig {
    pub population: usize,
    pub generations: usize,
    /// Initial step size in the unit box.
    pub sigma0: f64,
}

impl SearchConfig {
    pub fn new(population: usize, generations: usize) -> Self {
        SearchConfig {
            population,
            generations,
            sigma0: 0.3,
        }
    }
}

/// What a generation of a search does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Phase {
    /// Generation 0: vertices and scrambled Sobol' points over the box.
    Design,
    /// Line scans through the best point so far: each coordinate over the whole range,
    /// the others held.
    Scan,
    /// A generation of CMA-ES.
    Cmaes,
    /// The last generation: line scans through the best point over a tenth of the box
    /// either side.
    LocalScan,
}

impl Phase {
    pub fn name(self) -> &'static str {
        match self {
            Phase::Design => "design",
            Phase::Scan => "scan",
            Phase::Cmaes => "cmaes",
            Phase::LocalScan => "local_scan",
        }
    }
    /// As the report names it.
    pub fn label(self) -> &'static str {
        match self {
            Phase::Design => "design",
            Phase::Scan => "scan",
            Phase::Cmaes => "CMA-ES",
            Phase::LocalScan => "local scan",
        }
    }
}

/// One generation's account.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Generation {
    pub generation: usize,
    /// What the generation did.
    pub phase: Phase,
    /// Whether CMA-ES was restarted after it, from the best point so far.
    pub restarted: bool,
    /// The best of this generation.
    pub best: Score,
    /// The best found so far (this generation included).
    pub best_so_far: Score,
    /// The median score of this generation's bounded candidates (NaN if none).
    #[serde(with = "super::serde_num")]
    pub median: f64,
    /// Candidates of this generation that diverged.
    pub diverged: usize,
    /// Runs spent so far.
    pub runs: usize,
    /// The step size after this generation, times the largest axis of the covariance.
    #[serde(with = "super::serde_num")]
    pub spread: f64,
}

/// The point of the box a strategy point stands for: its mirror image (period 2).
pub fn fold(y: f64) -> f64 {
    let t = y.rem_euclid(2.0);
    if t <= 1.0 { t } else { 2.0 - t }
}

/// A CMA-ES search of `[0, 1]^k`, one generation asked and told at a time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cmaes {
    pub config: SearchConfig,
    /// Seed and stream of its random numbers (a pure function of them and the generation).
    pub seed: u64,
    pub stream: u32,
    pub mean: Vec<f64>,
    pub sigma: f64,
    /// Covariance, row-major `k × k`.
    pub cov: Vec<f64>,
    pub p_sigma: Vec<f64>,
    pub p_c: Vec<f64>,
    pub generation: usize,
    /// The best point found (in the box) and its score.
    pub best: Option<(Vec<f64>, Score)>,
    /// The generation the best was found in.
    pub best_generation: usize,
    pub history: Vec<Generation>,
    pub runs: usize,
    /// The step CMA-ES was last (re)started with: each restart from the best point so far
    /// halves it.
    pub restart_sigma: f64,
    /// CMA-ES generations since its candidates last improved the best point so far.
    pub stall: usize,
}

/// CMA-ES generations without improving the best point after which it restarts there.
pub const PATIENCE: usize = 3;

/// Half-width of the final local line scans, in the unit box.
pub const LOCAL_SCAN: f64 = 0.1;

/// The smallest step a restart gives CMA-ES.
pub const MIN_RESTART_SIGMA: f64 = 0.01;

/// The strategy's constants for dimension `n` and population `lambda`.
struct Consts {
    mu: usize,
    w: Vec<f64>,
    mu_eff: f64,
    c_sigma: f64,
    d_sigma: f64,
    c_c: f64,
    c_1: f64,
    c_mu: f64,
    chi_n: f64,
}

impl Consts {
    fn new(n: usize, lambda: usize) -> Self {
        let nf = n as f64;
        let mu = (lambda / 2).max(1);
        let raw: Vec<f64> = (1..=mu)
            .map(|i| ((lambda as f64 + 1.0) / 2.0).ln() - (i as f64).ln())
            .collect();
        let sum: f64 = raw.iter().sum();
        let w: Vec<f64> = raw.iter().map(|x| x / sum).collect();
        let mu_eff = 1.0 / w.iter().map(|x| x * x).sum::<f64>();
        let c_sigma = (mu_eff + 2.0) / (nf + mu_eff + 5.0);
        let d_sigma = 1.0 + 2.0 * (((mu_eff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + c_sigma;
        let c_c = (4.0 + mu_eff / nf) / (nf + 4.0 + 2.0 * mu_eff / nf);
        let c_1 = 2.0 / ((nf + 1.3).powi(2) + mu_eff);
        let c_mu =
            (1.0 - c_1).min(2.0 * (mu_eff - 2.0 + 1.0 / mu_eff) / ((nf + 2.0).powi(2) + mu_eff));
        let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));
        Consts {
            mu,
            w,
            mu_eff,
            c_sigma,
            d_sigma,
            c_c,
            c_1,
            c_mu,
            chi_n,
        }
    }
}

impl Cmaes {
    pub fn new(k: usize, config: SearchConfig, seed: u64, stream: u32) -> Self {
        Cmaes {
            config,
            seed,
            stream,
            mean: vec![0.5; k],
            sigma: config.sigma0,
            cov: (0..k * k)
                .map(|i| if i % (k + 1) == 0 { 1.0 } else { 0.0 })
                .collect(),
            p_sigma: vec![0.0; k],
            p_c: vec![0.0; k],
            generation: 0,
            best: None,
            best_generation: 0,
            history: Vec::new(),
            runs: 0,
            restart_sigma: config.sigma0,
            stall: 0,
        }
    }
    pub fn done(&self) -> bool {
        self.generation >= self.config.generations
    }
    /// What generation `g` of `generations` does: the design; then, with at least 3
    /// generations, a full line scan; with at least 4, a final local scan; CMA-ES between.
    pub fn phase_of(g: usize, generations: usize) -> Phase {
        match g {
            0 => Phase::Design,
            1 if generations >= 3 => Phase::Scan,
            _ if generations >= 4 && g + 1 == generations => Phase::LocalScan,
            _ => Phase::Cmaes,
        }
    }
    fn phase(&self) -> Phase {
        Self::phase_of(self.generation, self.config.generations)
    }
    /// The line scans through the best point: the population shared among the
    /// coordinates (the first ones one more where it does not divide), each coordinate's
    /// points evenly spread over `[c − h, c + h] ∩ [0, 1]` about the best point's `c`, the
    /// ends included (one point: the middle).
    fn scan(&self, h: f64) -> Vec<Vec<f64>> {
        let k = self.mean.len();
        let lambda = self.config.population;
        let centre = self
            .best
            .as_ref()
            .map_or_else(|| vec![0.5; k], |(x, _)| x.clone());
        let mut out = Vec::with_capacity(lambda);
        for i in 0..k {
            let n = lambda / k + usize::from(i < lambda % k);
            let (lo, hi) = ((centre[i] - h).max(0.0), (centre[i] + h).min(1.0));
            for j in 0..n {
                let mut x = centre.clone();
                x[i] = if n == 1 {
                    (lo + hi) / 2.0
                } else {
                    lo + (hi - lo) * j as f64 / (n - 1) as f64
                };
                out.push(x);
            }
        }
        out
    }
    /// (Re)starts CMA-ES at the best point so far with step `sigma`, identity covariance
    /// and empty paths.
    fn restart(&mut self, sigma: f64) {
        let k = self.mean.len();
        self.mean = self.best.as_ref().expect("a best point").0.clone();
        self.sigma = sigma;
        self.restart_sigma = sigma;
        self.cov = (0..k * k)
            .map(|i| if i % (k + 1) == 0 { 1.0 } else { 0.0 })
            .collect();
        self.p_sigma = vec![0.0; k];
        self.p_c = vec![0.0; k];
        self.stall = 0;
    }
    /// Why this strategy, read back from saved state, is not one that [`Self::new`]`(k,
    /// config, seed, stream)` and its generations could have made (sizes, finite values, a
    /// positive step, a symmetric covariance), if it is not.
    pub fn check(
        &self,
        k: usize,
        config: SearchConfig,
        seed: u64,
        stream: u32,
    ) -> Result<(), String> {
        if self.config != config || self.seed != seed || self.stream != stream {
            return Err("its settings or seed differ from the study's [search]".into());
        }
        if self.generation > config.generations || self.history.len() != self.generation {
            return Err(format!(
                "generation {} with {} generations of history, of at most {}",
                self.generation,
                self.history.len(),
                config.generations
            ));
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if self.mean.len() != k
            || self.p_sigma.len() != k
            || self.p_c.len() != k
            || self.cov.len() != k * k
        {
            return Err(format!("its vectors are not of the search's dimension {k}"));
        }
        let values_ok = finite(&self.mean)
            && finite(&self.p_sigma)
            && finite(&self.p_c)
            && finite(&self.cov)
            && self.sigma.is_finite()
            && self.sigma > 0.0;
        if !values_ok {
            return Err("a value that is not finite, or a step that is not positive".into());
        }
        if !(self.restart_sigma >= MIN_RESTART_SIGMA && self.restart_sigma <= config.sigma0)
            || self.stall > PATIENCE
            || self
                .history
                .iter()
                .any(|h| h.phase != Self::phase_of(h.generation, config.generations))
        {
            return Err("its restart step, stall count or phases are not a search's".into());
        }
        // Symmetric as the update keeps it, to its rounding.
        let sym = (0..k).all(|i| {
            self.cov[i * k + i] >= 0.0
                && (0..i).all(|j| {
                    let (a, b) = (self.cov[i * k + j], self.cov[j * k + i]);
                    (a - b).abs() <= 1e-9 * (a.abs() + b.abs()) + 1e-300
                })
        });
        if !sym {
            return Err("its covariance is not symmetric with a non-negative diagonal".into());
        }
        match &self.best {
            Some((x, _)) if x.len() != k || !x.iter().all(|u| (0.0..=1.0).contains(u)) => {
                Err("its best point is not a point of the box".into())
            }
            None if self.generation > 0 => Err("no best point after a generation".into()),
            _ if self.best_generation > self.generation => {
                Err("its best point is from a later generation".into())
            }
            _ => Ok(()),
        }
    }
    /// `B` (eigenvectors, row-major, column `j` the `j`-th) and `D` (square roots of the
    /// eigenvalues) of the covariance.
    fn eigen(&self) -> (Vec<f64>, Vec<f64>) {
        let k = self.mean.len();
        let m = nalgebra::DMatrix::from_row_slice(k, k, &self.cov);
        let e = nalgebra::SymmetricEigen::new(m);
        let b = (0..k * k).map(|i| e.eigenvectors[(i / k, i % k)]).collect();
        let d = e.eigenvalues.iter().map(|x| x.max(1e-300).sqrt()).collect();
        (b, d)
    }
    /// The strategy points of the next generation (empty once done).
    fn sample(&self) -> Vec<Vec<f64>> {
        if self.done() {
            return Vec::new();
        }
        let k = self.mean.len();
        let (b, d) = self.eigen();
        (0..self.config.population)
            .map(|c| {
                let index = (self.generation as u64) << 32 | c as u64;
                let z: Vec<f64> = (0..k)
                    .map(|j| normal(rng::uniform2(self.seed, index, self.stream, j as u32)))
                    .collect();
                (0..k)
                    .map(|i| {
                        let bdz: f64 = (0..k).map(|j| b[i * k + j] * d[j] * z[j]).sum();
                        self.mean[i] + self.sigma * bdz
                    })
                    .collect()
            })
            .collect()
    }
    /// Generation 0: a space-filling design over the box. Its first part is vertices: all
    /// `2^k` where they fit in the generation, else half the generation, distinct vertices
    /// that scrambled Sobol' points round to (a balanced two-level design); the rest are
    /// scrambled Sobol' points (independent uniforms beyond the Sobol' dimensions).
    fn design(&self) -> Vec<Vec<f64>> {
        let k = self.mean.len();
        let lambda = self.config.population;
        let point = |n: u32| -> Vec<f64> {
            (0..k)
                .map(|d| {
                    if k <= crate::study::sobol::MAX_DIMS {
                        // Dimension d's scramble, the same for every point.
                        let u = rng::uniform2(self.seed, 0, self.stream, d as u32)[0];
                        crate::study::sobol::sobol_point(n, d, (u * 4_294_967_296.0) as u32)
                    } else {
                        rng::uniform2(self.seed, n as u64 + 1, self.stream, d as u32)[0]
                    }
                })
                .collect()
        };
        let mut out: Vec<Vec<f64>> = Vec::with_capacity(lambda);
        if k < 20 && (1usize << k) <= lambda {
            out.extend((0..1usize << k).map(|c| (0..k).map(|d| ((c >> d) & 1) as f64).collect()));
        } else {
            // Rounded points of a second scramble (offset in the sequence), distinct.
            let mut n = 1u32 << 20;
            while out.len() < lambda / 2 && n < (1 << 20) + 64 * lambda as u32 {
                let v: Vec<f64> = point(n).iter().map(|x| x.round()).collect();
                if !out.contains(&v) {
                    out.push(v);
                }
                n += 1;
            }
        }
        let mut n = 0;
        while out.len() < lambda {
            out.push(point(n));
            n += 1;
        }
        out
    }
    /// The candidates of the next generation, in the box (empty once done).
    pub fn ask(&self) -> Vec<Vec<f64>> {
        if self.done() {
            return Vec::new();
        }
        match self.phase() {
            Phase::Design => self.design(),
            Phase::Scan => self.scan(1.0),
            Phase::LocalScan => self.scan(LOCAL_SCAN),
            Phase::Cmaes => self
                .sample()
                .into_iter()
                .map(|y| y.into_iter().map(fold).collect())
                .collect(),
        }
    }
    /// Takes the scores of the candidates [`Self::ask`] gave, in its order.
    // The strategy's vector and matrix updates read best with their indices.
    #[allow(clippy::needless_range_loop)]
    pub fn tell(&mut self, scores: &[Score]) {
        let phase = self.phase();
        let ys = match phase {
            Phase::Cmaes => self.sample(),
            _ => self.ask(),
        };
        assert_eq!(ys.len(), scores.len());
        let k = self.mean.len();
        let c = Consts::new(k, ys.len());
        let mut order: Vec<usize> = (0..ys.len()).collect();
        // Worst first; ties to the earlier candidate (a stable sort).
        order.sort_by(|&a, &b| scores[b].rank(&scores[a]));
        let top = order[0];
        let improved = self
            .best
            .as_ref()
            .is_none_or(|(_, s)| scores[top].rank(s).is_gt());
        if improved {
            self.best = Some((ys[top].iter().copied().map(fold).collect(), scores[top]));
            self.best_generation = self.generation;
        }
        if phase != Phase::Cmaes {
            // CMA-ES (re)starts at the best point so far: from the design with the initial
            // step, after a scan with the step it last had.
            let sigma = if phase == Phase::Design {
                self.config.sigma0
            } else {
                self.restart_sigma
            };
            self.restart(sigma);
            self.record(scores, top, sigma, false, phase);
            return;
        }
        // Recombination.
        let old = self.mean.clone();
        let sel = &order[..c.mu.min(order.len())];
        for i in 0..k {
            self.mean[i] = sel.iter().zip(&c.w).map(|(&j, w)| w * ys[j][i]).sum();
        }
        let step: Vec<f64> = (0..k)
            .map(|i| (self.mean[i] - old[i]) / self.sigma)
            .collect();
        // C^{-1/2} step = B D^{-1} Bᵀ step.
        let (b, d) = self.eigen();
        let bt: Vec<f64> = (0..k)
            .map(|j| (0..k).map(|i| b[i * k + j] * step[i]).sum::<f64>() / d[j])
            .collect();
        let white: Vec<f64> = (0..k)
            .map(|i| (0..k).map(|j| b[i * k + j] * bt[j]).sum())
            .collect();
        let a_s = (c.c_sigma * (2.0 - c.c_sigma) * c.mu_eff).sqrt();
        for i in 0..k {
            self.p_sigma[i] = (1.0 - c.c_sigma) * self.p_sigma[i] + a_s * white[i];
        }
        let ps_norm = self.p_sigma.iter().map(|x| x * x).sum::<f64>().sqrt();
        // The strategy's own iterations (generation 0 was the design).
        let g1 = self.generation as f64;
        let h_sigma = ps_norm / (1.0 - (1.0 - c.c_sigma).powf(2.0 * g1)).sqrt()
            < (1.4 + 2.0 / (k as f64 + 1.0)) * c.chi_n;
        let h = if h_sigma { 1.0 } else { 0.0 };
        let a_c = (c.c_c * (2.0 - c.c_c) * c.mu_eff).sqrt();
        for i in 0..k {
            self.p_c[i] = (1.0 - c.c_c) * self.p_c[i] + h * a_c * step[i];
        }
        let dh = (1.0 - h) * c.c_c * (2.0 - c.c_c);
        for i in 0..k {
            for j in 0..k {
                let rank_mu: f64 = sel
                    .iter()
                    .zip(&c.w)
                    .map(|(&e, w)| {
                        w * (ys[e][i] - old[i]) * (ys[e][j] - old[j]) / (self.sigma * self.sigma)
                    })
                    .sum();
                let cij = self.cov[i * k + j];
                self.cov[i * k + j] = (1.0 - c.c_1 - c.c_mu) * cij
                    + c.c_1 * (self.p_c[i] * self.p_c[j] + dh * cij)
                    + c.c_mu * rank_mu;
            }
        }
        self.sigma *= ((c.c_sigma / c.d_sigma) * (ps_norm / c.chi_n - 1.0)).exp();
        // A mean outside the box stands for its mirror image: move it there, with the law
        // mirrored too (the coordinate's sign flipped in the paths and the covariance), so
        // the search stays about the box rather than about an image of it.
        for i in 0..k {
            let t = self.mean[i].rem_euclid(2.0);
            if (0.0..=1.0).contains(&self.mean[i]) {
                continue;
            }
            self.mean[i] = fold(self.mean[i]);
            if t > 1.0 {
                self.p_sigma[i] = -self.p_sigma[i];
                self.p_c[i] = -self.p_c[i];
                for j in (0..k).filter(|&j| j != i) {
                    self.cov[i * k + j] = -self.cov[i * k + j];
                    self.cov[j * k + i] = -self.cov[j * k + i];
                }
            }
        }
        // Keep the law from collapsing below a thousandth of the box, or past the box.
        let max_axis = self.eigen().1.iter().copied().fold(0.0, f64::max);
        self.sigma = self
            .sigma
            .clamp(MIN_STD / max_axis.max(1e-300), 1.0 / max_axis.max(1e-300));
        let mut spread = self.sigma * max_axis;
        // Stalled (no better point in PATIENCE generations, or the law shrunk to a point):
        // restart from the best point so far with half the last restart's step.
        self.stall = if improved { 0 } else { self.stall + 1 };
        let restarted = self.stall >= PATIENCE || spread < 10.0 * MIN_STD;
        if restarted {
            self.restart((self.restart_sigma / 2.0).max(MIN_RESTART_SIGMA));
            spread = self.sigma;
        }
        self.record(scores, top, spread, restarted, phase);
    }
    /// Closes a generation: its account, and the counter.
    fn record(&mut self, scores: &[Score], top: usize, spread: f64, restarted: bool, phase: Phase) {
        let mut bounded: Vec<f64> = scores
            .iter()
            .filter(|s| !s.diverged && !s.value.is_nan())
            .map(|s| s.value)
            .collect();
        bounded.sort_by(f64::total_cmp);
        self.runs += scores.len();
        self.history.push(Generation {
            generation: self.generation,
            phase,
            restarted,
            best: scores[top],
            best_so_far: self.best.as_ref().expect("set above").1,
            median: if bounded.is_empty() {
                f64::NAN
            } else {
                bounded[bounded.len() / 2]
            },
            diverged: scores.iter().filter(|s| s.diverged).count(),
            runs: self.runs,
            spread,
        });
        self.generation += 1;
    }
}

/// Smallest step (times the largest axis) a search keeps: a thousandth of the box.
pub const MIN_STD: f64 = 1e-3;

/// A standard normal from two uniforms in (0, 1) (Box–Muller, the cosine branch).
pub fn normal(u: [f64; 2]) -> f64 {
    (-2.0 * u[0].ln()).sqrt() * (std::f64::consts::TAU * u[1]).cos()
}

/// Maximises `f` over `[0, 1]^k` with one search, evaluating each generation at once (for
/// analytic objectives and tests; the model's searches batch many of these together).
pub fn maximise(
    k: usize,
    config: SearchConfig,
    seed: u64,
    mut f: impl FnMut(&[Vec<f64>]) -> Vec<Score>,
) -> Cmaes {
    let mut es = Cmaes::new(k, config, seed, rng::stream_id("search"));
    while !es.done() {
        let pts = es.ask();
        let sc = f(&pts);
        es.tell(&sc);
    }
    es
}
