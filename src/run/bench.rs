//! `mc-study bench`: instance-steps per second of the CPU engine (1 thread and all) on
//! the default backlash circle scenario with `adrc_predictor`, and of the GPU engine at
//! given batch sizes, with its ratio to the CPU engine in the same run.

use std::time::Instant;

use anyhow::Result;

use crate::engine::{Batch, cpu, gpu};
use crate::study::{self, Study};

/// The benchmark's study: `instances` random payloads, `duration` seconds each.
pub fn bench_study(instances: u64, duration: f64) -> Result<Study> {
    let text = format!(
        "[study]\nname = \"bench\"\nsamples = {instances}\ncontrollers = [\"adrc_predictor\"]\n[sim]\nduration = {duration:?}\n[random]\n\"plant.m2\" = {{ dist = \"uniform\", min = 0.55, max = 0.65 }}\n"
    );
    // Errors name the flags, not the study text built from them.
    study::validate::from_str("<bench>", &text, &[]).map_err(|e| {
        let flag = if e.key.contains("samples") {
            "--instances"
        } else {
            "--duration"
        };
        anyhow::anyhow!("bench {flag}: {}", e.message)
    })
}

/// Runs the benchmark and prints its lines to stdout.
pub fn bench(
    instances: u64,
    duration: f64,
    gpu_sizes: &[u64],
    adapter: Option<&str>,
) -> Result<()> {
    let s = bench_study(instances, duration)?;
    let all = super::threads(0);
    println!(
        "default backlash circle scenario, adrc_predictor, {duration} s ({} steps per instance)",
        s.steps_per_job()
    );
    println!("CPU engine, {instances} instances:");
    let mut rates = Vec::new();
    for threads in [1, all] {
        // The job list is built inside the timing on both engines.
        let t0 = Instant::now();
        let m = cpu::run(&Batch::all(&s)?, threads, &|_| {})?;
        let wall = t0.elapsed().as_secs_f64();
        let rate = (s.n_jobs() * s.steps_per_job()) as f64 / wall;
        let div = m.iter().filter(|m| m.diverged).count();
        println!(
            "  f64, {threads} thread(s): {rate:.3e} instance-steps/s ({wall:.2} s, {div} diverged)"
        );
        rates.push(rate);
    }
    println!("  parallel speed-up: {:.2}×", rates[1] / rates[0]);
    if gpu_sizes.is_empty() {
        return Ok(());
    }
    let g = gpu::Gpu::open(adapter)?;
    println!(
        "GPU engine on {}, workgroups of {} (end to end: job list, packing, upload, dispatch and readback; kernel: the dispatches alone):",
        g.adapter, g.workgroup
    );
    for &n in gpu_sizes {
        let s = bench_study(n, duration)?;
        let t0 = Instant::now();
        let batch = Batch::all(&s)?;
        let build = t0.elapsed().as_secs_f64();
        let m = g.run(&batch, &|_| {})?;
        let wall = t0.elapsed().as_secs_f64();
        let steps = (s.n_jobs() * s.steps_per_job()) as f64;
        let rate = steps / wall;
        let div = m.iter().filter(|m| m.diverged).count();
        let st = g.last_run_stats();
        let jobs = s.n_jobs() as f64;
        println!(
            "  f32, {n} instances: {rate:.3e} instance-steps/s end to end ({wall:.2} s, {div} diverged), {:.2}× the CPU engine on {all} threads; kernel {:.3e} instance-steps/s ({:.2} s in {} dispatches, longest {:.3} s); host {:.2} µs per instance (job specs {:.2}, packing, upload and readback {:.2})",
            rate / rates[1],
            steps / st.kernel_s.max(1e-9),
            st.kernel_s,
            st.dispatches,
            st.longest_s,
            (build + st.host_s) / jobs * 1e6,
            build / jobs * 1e6,
            st.host_s / jobs * 1e6,
        );
    }
    Ok(())
}
