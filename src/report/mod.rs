//! What a run leaves behind: per-instance and per-cell tables, the machine-readable
//! summary and the manifest (`tables`), written atomically into the results folder.

pub mod tables;
