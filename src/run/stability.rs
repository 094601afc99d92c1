//! `mc-study stability`: the linear-loop analysis of every cell (`analysis::stability`),
//! written as a folder (`report::stability`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Result, bail};

use crate::analysis::stability::StudyStability;
use crate::study::Study;

/// `results/<name>.stability`.
pub fn default_out(s: &Study) -> PathBuf {
    PathBuf::from("results").join(format!("{}.stability", s.name))
}

/// Analyses `s` with delay-margin scans up to `max_delay` [s] and writes `out`; returns
/// the path of `stability.md` and the seconds it took.
pub fn stability(s: &Study, out: &Path, force: bool, max_delay: f64) -> Result<(PathBuf, f64)> {
    let out = &crate::results::folder::normalize_out(out)?;
    if !(max_delay > 0.0 && max_delay <= 2.0) {
        bail!("--max-delay {max_delay} is out of range: expected a delay in (0, 2] s");
    }
    crate::results::write::check_out(out, force, crate::results::write::Kind::Stability)?;
    let _lock = crate::results::folder::Lock::take(out)?;
    let t0 = Instant::now();
    let a = StudyStability::of(s, max_delay).map_err(anyhow::Error::msg)?;
    let md = crate::report::stability::write(s, &a, out, force, max_delay)
        .map_err(anyhow::Error::msg)?;
    Ok((md, t0.elapsed().as_secs_f64()))
}

/// `mc-study stability`: the analysis written to its folder; returns the line to print.
pub fn command(a: &super::cli::StabilityArgs) -> Result<String> {
    let s = a.file.load()?;
    let out = a.out.clone().unwrap_or_else(|| default_out(&s));
    let (md, secs) = stability(&s, &out, a.force, a.max_delay)?;
    Ok(format!(
        "stability of {} cells × {} controllers in {secs:.2} s: {}\n",
        s.n_cells(),
        s.controllers.len(),
        md.display()
    ))
}
