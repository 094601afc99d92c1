//! `mc-study compare A B`: two results folders of `mc-study run`, per common controller and
//! cell, the difference in failure probability (paired on the plants where both ran the same
//! ones, else independent) and in p50 and p95 of `ub`, with intervals and a test
//! (`analysis::compare`), written as `compare.md`, `report.html` and `compare.csv`.

use std::path::PathBuf;

use anyhow::{Result, bail};

use crate::results::compare::{pairing, read_side, rows, same_cells};

/// `mc-study compare`: the folder written; its `compare.md`.
pub fn command(a: &super::cli::CompareArgs) -> Result<PathBuf> {
    let ra = crate::results::read::load(&a.a)?;
    let rb = crate::results::read::load(&a.b)?;
    if let Err(why) = same_cells(&ra.study, &rb.study) {
        bail!(
            "{} and {} cannot be compared cell by cell: {why}",
            a.a.display(),
            a.b.display()
        );
    }
    let common = ra
        .study
        .controllers
        .iter()
        .filter(|k| rb.study.controllers.contains(k))
        .count();
    if common == 0 {
        bail!(
            "{} and {} share no controller (A ran {:?}, B {:?}): compare sets each controller's runs beside the same controller's",
            a.a.display(),
            a.b.display(),
            ra.study
                .controllers
                .iter()
                .map(|c| c.name())
                .collect::<Vec<_>>(),
            rb.study
                .controllers
                .iter()
                .map(|c| c.name())
                .collect::<Vec<_>>()
        );
    }
    let out = crate::results::folder::normalize_out(&a.out.clone().unwrap_or_else(|| {
        PathBuf::from("results").join(format!("{}.vs.{}.compare", ra.study.name, rb.study.name))
    }))?;
    crate::results::write::check_out(&out, a.force, crate::results::folder::Kind::Compare)?;
    let _lock = crate::results::folder::Lock::take(&out)?;
    let (sa, sb) = (read_side(&ra)?, read_side(&rb)?);
    let paired = pairing(&ra.study, &rb.study);
    let rows = rows(&sa, &sb, paired.is_ok());
    crate::report::compare::write(&ra.study, (&a.a, &a.b), &paired, &rows, &out, a.force)
        .map_err(anyhow::Error::msg)?;
    Ok(out.join("compare.md"))
}
