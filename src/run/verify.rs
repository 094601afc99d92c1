//! `mc-study verify`: the same jobs on the GPU and CPU engines, compared run by run with
//! a conditioning probe, or by distribution where backlash or encoder quantization makes
//! single runs depend on rounding (`analysis::verify`).

use std::time::Instant;

use anyhow::Result;

use crate::analysis::verify::{
    Report, compare, compare_distributions, probe_study, rounding_sensitive,
};
use crate::engine::{Batch, cpu, gpu};
use crate::study::Study;

/// The comparison with both engines' wall times [s].
pub struct Verified {
    pub report: Report,
    pub adapter: String,
    pub gpu_s: f64,
    pub cpu_s: f64,
}

/// Runs every job of `s` on both engines and compares them.
pub fn verify(s: &Study, adapter: Option<&str>) -> Result<Verified> {
    gpu::check_supported(s)?;
    let g = gpu::Gpu::open(adapter)?;
    crate::note!(
        "verifying {}: {} runs on {} against the CPU engine (f64)",
        s.name,
        s.n_jobs(),
        g.adapter
    );
    let batch = Batch::all(s)?;
    let t0 = Instant::now();
    let got = g.run(&batch, &|_| {})?;
    let gpu_s = t0.elapsed().as_secs_f64();
    let t0 = Instant::now();
    let want = cpu::run(&batch, 0, &|_| {})?;
    let cpu_s = t0.elapsed().as_secs_f64();
    let report = if let Some(why) = rounding_sensitive(s) {
        Report {
            by_distribution: Some(why),
            ..compare_distributions(&got, &want)
        }
    } else {
        // The conditioning probe: the same runs under a tiny persistent perturbation.
        let sp = probe_study(s);
        let probe = cpu::run(&Batch::all(&sp)?, 0, &|_| {})?;
        compare(&got, &want, Some(&probe))
    };
    Ok(Verified {
        report,
        adapter: g.adapter.clone(),
        gpu_s,
        cpu_s,
    })
}

/// `mc-study verify`: the comparison's report and timing, and whether the engines agree.
pub fn command(a: &super::cli::VerifyArgs) -> Result<(String, bool)> {
    let mut file = a.file.clone();
    if let Some(n) = a.samples {
        file.sets.push(format!("study.samples={n}"));
    }
    let s = file.load()?;
    let v = verify(&s, a.adapter.as_deref())?;
    let text = format!("{}GPU {:.2} s, CPU {:.2} s\n", v.report, v.gpu_s, v.cpu_s);
    Ok((text, v.report.pass))
}
