//! The one integration-test binary of mc-study, a module per concern.

mod browser_checks;
mod cli;
mod common;
mod determinism;
mod engine_checks;
mod fuzz_checks;
mod gpu_checks;
mod hardening_checks;
mod hostile_checks;
mod inert_checks;
mod layering;
mod model_checks;
mod outputs_schema;
mod report_checks;
mod resume_checks;
mod rng_checks;
mod run_checks;
mod search_checks;
mod sensitivity_checks;
mod shard_checks;
mod stability_checks;
mod stats_checks;
mod study_errors;
mod table_checks;
mod tamper_checks;
mod verdict_checks;
