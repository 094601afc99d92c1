//! The Saltelli design of a `[sensitivity]` study: which point of the unit cube each
//! sample of a cell is, and its role in the design.
//!
//! With `k` drawn keys, `N` base rows and `R` replicates, a cell has `R · N · (k + 2)`
//! samples, replicate-major, then matrix (`A`, `B`, `A_B^1` … `A_B^k`), then row:
//! sample `s = (r · (k + 2) + m) · N + j`. Matrices `A` and `B` of replicate `r` are the
//! dimensions `0..k` and `k..2k` of one Owen-scrambled Sobol' sequence, scrambled by a
//! seed of (study seed, `r`), so the `R` replicates are independent randomizations of the
//! same design; `A_B^i` is `A` with column `i` from `B`. So a design's draws are a pure
//! function of (seed, sample, key position) like every other study's, and adding
//! replicates keeps the existing runs.

use super::sobol::{MAX_DIMS, sobol_point};

/// The most drawn keys a design can have (it uses two Sobol' dimensions per key).
pub const MAX_KEYS: usize = MAX_DIMS / 2;

/// Replicates chosen by default: 10 scramblings give a t-interval with 9 degrees of
/// freedom (t = 2.26, against 1.96 for infinitely many), and cost ten designs' runs.
pub const DEFAULT_REPLICATES: u32 = 10;

/// `[sensitivity]`: `base` rows per matrix, `replicates` independent scramblings.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Saltelli {
    pub base: u32,
    pub replicates: u32,
}

/// One of a design's matrices.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Matrix {
    A,
    B,
    /// `A_B^i`: `A` with the coordinate of drawn key `i` (0-based) from `B`.
    AB(usize),
}

impl Matrix {
    /// As `instances.csv` writes it (`design_matrix`).
    pub fn name(self) -> &'static str {
        match self {
            Matrix::A => "A",
            Matrix::B => "B",
            Matrix::AB(_) => "AB",
        }
    }
    fn index(self) -> u64 {
        match self {
            Matrix::A => 0,
            Matrix::B => 1,
            Matrix::AB(i) => 2 + i as u64,
        }
    }
}

/// A sample's place in the design.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Role {
    pub replicate: u32,
    pub matrix: Matrix,
    pub row: u32,
}

impl Saltelli {
    /// Samples per cell for `k` drawn keys.
    pub fn samples(&self, k: usize) -> u64 {
        self.replicates as u64 * self.base as u64 * (k as u64 + 2)
    }
    /// The role of sample `s` (of `k` drawn keys).
    pub fn role(&self, s: u64, k: usize) -> Role {
        let n = self.base as u64;
        let per = n * (k as u64 + 2);
        let m = (s % per) / n;
        Role {
            replicate: (s / per) as u32,
            matrix: match m {
                0 => Matrix::A,
                1 => Matrix::B,
                i => Matrix::AB(i as usize - 2),
            },
            row: (s % n) as u32,
        }
    }
    /// The sample that has `role` (inverse of [`Saltelli::role`]).
    pub fn sample(&self, role: Role, k: usize) -> u64 {
        (role.replicate as u64 * (k as u64 + 2) + role.matrix.index()) * self.base as u64
            + role.row as u64
    }
}

/// Coordinates of `row` of `matrix` in the design scrambled by `seed`, for `k` inputs, in
/// (0, 1).
pub fn unit_point(seed: u32, k: usize, matrix: Matrix, row: u32) -> Vec<f64> {
    // Each Sobol' dimension scrambled independently, keyed by (seed, dimension).
    let dim = |d: usize| {
        let s = seed
            .wrapping_mul(0x9e37_79b9)
            .wrapping_add((d as u32).wrapping_mul(0x85eb_ca6b));
        sobol_point(row, d, s)
    };
    (0..k)
        .map(|d| match matrix {
            Matrix::A => dim(d),
            Matrix::B => dim(k + d),
            Matrix::AB(i) if i == d => dim(k + d),
            Matrix::AB(_) => dim(d),
        })
        .collect()
}
