//! Reads a results folder's data and draws: `page` writes `report.md` with its charts
//! (`plots`) and `html` the same as one self-contained `report.html`, `stability` the folder of `mc-study stability` and the ρ charts. It takes
//! aggregates from `analysis` and saved results from `results`; it never simulates or
//! solves an eigenproblem.

pub mod compare;
pub mod format;
pub mod heatmap;
pub mod html;
pub mod layout;
pub mod margin;
pub mod page;
pub mod plots;
pub mod search;
pub mod side;
pub mod stability;
pub mod text;
pub mod tune;
