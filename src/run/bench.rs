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

/// `bench --search`: `mc-study search` and `mc-study rare` end to end (every round's batch,
/// the state saved after each, the folder written) on 4 cells of the scenario with random
/// delay, payload, actuator gain and backlash; `population` candidates per generation
/// (3 generations) and `5 · population` runs per level (at most 2 levels). Runs per second
/// on the CPU engine and, with `gpu`, on the GPU engine, with their ratio.
pub fn bench_search(
    population: u64,
    duration: f64,
    gpu: bool,
    adapter: Option<&str>,
) -> Result<()> {
    use std::sync::atomic::AtomicBool;
    let dir = std::env::temp_dir().join(format!("mc-study-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let study = dir.join("bench_search.toml");
    std::fs::write(
        &study,
        format!(
            "[study]\nname = \"bench_search\"\ncontrollers = [\"adrc_predictor\"]\n[sim]\nduration = {duration:?}\n[controller]\nassumed_delay = 0.05\n[sweep]\n\"controller.observer.omega_n\" = [20.0, 25.0, 30.0, 35.0]\n[random]\n\"plant.delay\" = {{ dist = \"uniform\", min = 0.045, max = 0.055 }}\n\"plant.m2\" = {{ dist = \"uniform\", min = 0.5, max = 0.7 }}\n\"plant.ka\" = {{ dist = \"uniform\", min = 0.9, max = 1.1 }}\n\"plant.alpha\" = {{ dist = \"uniform\", min = 0.0, max = 0.002 }}\n[search]\npopulation = {population}\ngenerations = 3\n[rare]\nruns = {}\nmax_levels = 2\n",
            5 * population
        ),
    )?;
    let steps = crate::study::validate::load(&study, &[])?.steps_per_job() as f64;
    let mut backends = vec![super::Backend::Cpu];
    if gpu {
        backends.push(super::Backend::Gpu);
    }
    println!(
        "search and rare end to end, 4 cells, {duration} s runs: search {population} candidates × 3 generations and plain sampling as many; rare {} runs per level, at most 2 levels:",
        5 * population
    );
    let mut first: Vec<f64> = Vec::new();
    for (bi, backend) in backends.into_iter().enumerate() {
        for (ci, cmd) in ["search", "rare"].into_iter().enumerate() {
            let args = super::search::SearchArgs {
                study: study.clone(),
                out: Some(dir.join(format!("{cmd}-{bi}"))),
                backend,
                adapter: adapter.map(String::from),
                threads: 0,
                sets: Vec::new(),
                force: true,
                resume: false,
            };
            let stop = AtomicBool::new(false);
            let done = if cmd == "search" {
                super::search::search(&args, &stop)?
            } else {
                super::search::rare(&args, &stop)?
            };
            let super::search::Finished::Done { runs, wall_s, .. } = done else {
                anyhow::bail!("the benchmark's {cmd} stopped early");
            };
            let rate = runs as f64 / wall_s.max(1e-9);
            let ratio = if bi == 0 {
                first.push(rate);
                String::new()
            } else {
                format!(", {:.2}× the CPU engine", rate / first[ci])
            };
            println!(
                "  {cmd} on the {} engine: {runs} runs in {wall_s:.2} s, {rate:.0} runs/s ({:.3e} instance-steps/s){ratio}",
                if bi == 0 { "CPU" } else { "GPU" },
                rate * steps
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
