//! Statistics of a study's results (aggregates per sweep cell and controller).

pub mod stats;
