//! What a run leaves behind: per-instance and per-cell tables, the machine-readable
//! summary and the manifest (`tables`), written atomically into the results folder; and the
//! report (`page`, with `plots`), rebuilt from the saved folder (`load`).

pub mod chunks;
pub mod load;
pub mod page;
pub mod plots;
pub mod tables;
