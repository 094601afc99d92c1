//! mc-study: Monte Carlo robustness studies of a delayed two-link arm under the
//! predictor-based ADRC of Castañeda, Luviano-Juárez et al. (CEP 78, 2018) and its two
//! baselines.
//!
//! Data flows one way:
//! study file → [`study`] (raw TOML → validated `Study` → instances) → [`engine`]
//! (integrates each instance of the [`model`]) → per-instance [`model::Metrics`] →
//! [`analysis`] (aggregates) → [`report`] (tables, summary, manifest). [`stability`] gives
//! the exact sampled-data stability of the linear nominal loop beside it.

// `!(x <= limit)` is deliberate throughout: it is also true for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod analysis;
pub mod engine;
pub mod model;
pub mod report;
pub mod rng;
pub mod stability;
pub mod study;

/// The commit this binary was built from.
pub const GIT_COMMIT: &str = env!("MC_STUDY_GIT_COMMIT");
