//! Variance-based global sensitivity: the Saltelli design and the first-order (Saltelli
//! 2010) and total (Jansen 1999) Sobol' indices, with confidence intervals from independent
//! scramblings of the design. The estimators, checked on the Ishigami function; the study
//! design built on them (`[sensitivity]`) is not written yet.
//!
//! For `k` inputs, matrices `A` and `B` of `N` rows each are the dimensions `0..k` and
//! `k..2k` of one Owen-scrambled Sobol' sequence; `A_B^i` is `A` with column `i` from `B`.
//! With `f_A`, `f_B`, `f_ABi` the outputs and `V` the variance of `f_A ∪ f_B`:
//! `S_i = mean(f_B (f_ABi − f_A)) / V` and `ST_i = mean((f_A − f_ABi)²) / (2 V)`.

use statrs::distribution::{ContinuousCDF, StudentsT};

use crate::study::sobol::{MAX_DIMS, sobol_point};

/// The design's points in the unit cube: `a[n]`, `b[n]` (each `k` coordinates).
pub struct Design {
    pub a: Vec<Vec<f64>>,
    pub b: Vec<Vec<f64>>,
}

impl Design {
    /// `n` rows (a power of two keeps the Sobol' balance) for `k` inputs, scrambled by
    /// `seed`; `k` at most half the tabulated dimensions.
    pub fn new(n: u32, k: usize, seed: u32) -> Result<Design, String> {
        if 2 * k > MAX_DIMS {
            return Err(format!(
                "a Saltelli design of {k} inputs needs {} Sobol' dimensions; {MAX_DIMS} are tabulated",
                2 * k
            ));
        }
        let dim_seed = |d: usize| {
            seed.wrapping_mul(0x9e37_79b9)
                .wrapping_add((d as u32).wrapping_mul(0x85eb_ca6b))
        };
        let row = |i: u32, off: usize| -> Vec<f64> {
            (0..k)
                .map(|d| sobol_point(i, off + d, dim_seed(off + d)))
                .collect()
        };
        Ok(Design {
            a: (0..n).map(|i| row(i, 0)).collect(),
            b: (0..n).map(|i| row(i, k)).collect(),
        })
    }
    /// `A_B^i`: the rows of `A` with coordinate `i` taken from `B`.
    pub fn ab(&self, i: usize) -> Vec<Vec<f64>> {
        self.a
            .iter()
            .zip(&self.b)
            .map(|(a, b)| {
                let mut r = a.clone();
                r[i] = b[i];
                r
            })
            .collect()
    }
}

/// First-order and total indices of each input.
#[derive(Clone, Debug, PartialEq)]
pub struct Indices {
    pub first: Vec<f64>,
    pub total: Vec<f64>,
}

/// The estimators on one design's outputs (`fab[i]` the outputs at `A_B^i`).
pub fn indices(fa: &[f64], fb: &[f64], fab: &[Vec<f64>]) -> Indices {
    let n = fa.len() as f64;
    let all: Vec<f64> = fa.iter().chain(fb).copied().collect();
    let mean = all.iter().sum::<f64>() / all.len() as f64;
    let var = all.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (all.len() as f64 - 1.0);
    let first = fab
        .iter()
        .map(|f| {
            fb.iter()
                .zip(f)
                .zip(fa)
                .map(|((b, ab), a)| b * (ab - a))
                .sum::<f64>()
                / n
                / var
        })
        .collect();
    let total = fab
        .iter()
        .map(|f| {
            fa.iter()
                .zip(f)
                .map(|(a, ab)| (a - ab).powi(2))
                .sum::<f64>()
                / n
                / (2.0 * var)
        })
        .collect();
    Indices { first, total }
}

/// An estimate with its 95 % interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    pub value: f64,
    pub lo: f64,
    pub hi: f64,
}

/// Replicate estimates (one per independent scrambling) as their mean with a 95 %
/// Student-t interval, `mean ± t_{0.975, R−1} s/√R`.
pub fn t_interval(reps: &[f64]) -> Interval {
    let r = reps.len() as f64;
    let mean = reps.iter().sum::<f64>() / r;
    let sd = (reps.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (r - 1.0)).sqrt();
    let t = StudentsT::new(0.0, 1.0, r - 1.0)
        .expect("R ≥ 2")
        .inverse_cdf(0.975);
    let h = t * sd / r.sqrt();
    Interval {
        value: mean,
        lo: mean - h,
        hi: mean + h,
    }
}

/// Replicates chosen by default: 10 scramblings give a t-interval with 9 degrees of
/// freedom (t = 2.26, against 1.96 for infinitely many).
pub const DEFAULT_REPLICATES: u32 = 10;
