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

/// Lane groups per thread `mc-study validate` times for its estimate (the CPU engine
/// integrates its runs in groups of `LANES`: fewer would time idle lanes).
const PROBE_GROUPS_PER_THREAD: u64 = 2;

/// What `mc-study validate` adds after the study's description: how long `mc-study run`
/// would take on this machine's CPU engine, timed on a few of the study's own runs spread
/// over it (every controller and part of the grid) and scaled to the runs it integrates
/// (runs along a swept key that does not act are copied, not integrated).
pub fn estimate(s: &Study) -> Result<String> {
    let threads = super::threads(0);
    let n = s.n_jobs();
    let k = (PROBE_GROUPS_PER_THREAD * crate::engine::lanes::LANES as u64 * threads as u64).min(n);
    if k == 0 {
        return Ok(String::new());
    }
    // Evenly spread, so the probe sees the grid's fast and slow corners alike.
    let jobs: Vec<u64> = (0..k).map(|i| i * n / k).collect();
    let batch = Batch::of(s, &jobs)?;
    let t0 = Instant::now();
    cpu::run(&batch, threads, &|_| {})?;
    let wall = t0.elapsed().as_secs_f64();
    let share = crate::engine::repeats::integrated_share(s);
    let total = wall / k as f64 * n as f64 * share;
    let rate = (k * s.steps_per_job()) as f64 / wall.max(1e-9);
    Ok(format!(
        "  time: about {} for `mc-study run` on this machine's CPU engine ({threads} threads; timed on {k} of its {n} runs: {rate:.2e} instance-steps/s{})\n",
        duration_text(total),
        if share < 1.0 {
            format!(
                "; {:.0} % of the runs are integrated, the rest copied",
                100.0 * share
            )
        } else {
            String::new()
        }
    ))
}

/// A duration to the nearest useful unit: `0.4 s`, `35 s`, `12 min`, `3.2 h`.
fn duration_text(s: f64) -> String {
    if s < 10.0 {
        format!("{s:.1} s")
    } else if s < 120.0 {
        format!("{s:.0} s")
    } else if s < 7200.0 {
        format!("{:.0} min", s / 60.0)
    } else {
        format!("{:.1} h", s / 3600.0)
    }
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
    let peak = Peak::here(all);
    println!(
        "  {:.1} % of this machine's estimated float64 peak, {:.2e} instance-steps/s ({})",
        100.0 * rates[1] / peak.steps_per_s(),
        peak.steps_per_s(),
        peak.describe()
    );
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

/// `bench --search`: `mc-study search`, `rare`, `margin` and `tune` end to end (every round's batch,
/// the state saved after each, the folder written) on 4 cells of the scenario with random
/// delay, payload, actuator gain and backlash; `population` candidates per generation
/// (3 generations) and 3 repetitions of `5 · population` runs per level (at least 100; at
/// most 2 levels), and `margin` of the true delay for `population` samples per cell beside
/// `run` of the same instances, and `tune` of `kp` for both objectives. Runs per second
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
            "[study]\nname = \"bench_search\"\ncontrollers = [\"adrc_predictor\"]\n[sim]\nduration = {duration:?}\n[controller]\nassumed_delay = 0.05\n[sweep]\n\"controller.observer.omega_n\" = [20.0, 25.0, 30.0, 35.0]\n[random]\n\"plant.delay\" = {{ dist = \"uniform\", min = 0.045, max = 0.055 }}\n\"plant.m2\" = {{ dist = \"uniform\", min = 0.5, max = 0.7 }}\n\"plant.ka\" = {{ dist = \"uniform\", min = 0.9, max = 1.1 }}\n\"plant.alpha\" = {{ dist = \"uniform\", min = 0.0, max = 0.002 }}\n[search]\npopulation = {population}\ngenerations = 3\n[rare]\nruns = {}\nmax_levels = 2\nrepetitions = 3\n[margin]\nkey = \"plant.delay\"\nmax = 0.12\nscan = 10\ntolerance = 0.0005\n[tune]\ncandidates = 16\nsamples = 8\nmax_samples = 32\nverify = 100\n[tune.design]\n\"controller.kp\" = {{ min = 100.0, max = 600.0 }}\n",
            rare_runs(population)
        ),
    )?;
    let steps = crate::study::validate::load(&study, &[])?.steps_per_job() as f64;
    let mut backends = vec![super::Backend::Cpu];
    if gpu {
        backends.push(super::Backend::Gpu);
    }
    println!(
        "search, rare and margin end to end, 4 cells, {duration} s runs: search {population} candidates × 3 generations and plain sampling as many; rare 3 repetitions of {} runs per level, at most 2 levels; margin of the true delay for {population} samples per cell (scan 10, bisection to 0.5 ms), and `run` of the same instances; tune of kp, 16 candidates on 8 to 32 plants per cell and 100 to verify, for p95 of ub and (tune-margin) for the delay margin:",
        rare_runs(population)
    );
    let mut first: Vec<f64> = Vec::new();
    for (bi, backend) in backends.into_iter().enumerate() {
        let cmds = ["search", "rare", "margin", "run", "tune", "tune-margin"];
        for (ci, cmd) in cmds.into_iter().enumerate() {
            // margin and run: `population` samples per cell.
            let sets = match cmd {
                "margin" | "run" => vec![format!("study.samples={population}")],
                "tune-margin" => vec!["tune.objective=\"margin\"".to_string()],
                _ => Vec::new(),
            };
            let args = super::cli::SearchArgs {
                common: super::cli::Integrate {
                    file: super::cli::StudyFile {
                        study: study.clone(),
                        sets,
                    },
                    out: Some(dir.join(format!("{cmd}-{bi}"))),
                    backend,
                    adapter: adapter.map(String::from),
                    threads: 0,
                    force: true,
                    resume: false,
                },
            };
            let stop = AtomicBool::new(false);
            let done = match cmd {
                "search" => super::search::search(&args, &stop)?,
                "rare" => super::search::rare(&args, &stop)?,
                "margin" => super::margin::margin(&args, &stop)?,
                "tune" | "tune-margin" => super::tune::tune(&args, &stop)?,
                _ => timed_run(args.common, &stop)?,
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

/// `mc-study run` of `common`'s study (no per-run table), timed as the searches count
/// their time: the whole command.
fn timed_run(
    common: super::cli::Integrate,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<super::search::Finished> {
    let s = common.file.load()?;
    let runs = s.n_jobs();
    let t0 = std::time::Instant::now();
    let args = super::cli::RunArgs {
        common,
        shard: None,
        chunk: None,
        instances: crate::results::rows::Format::None,
    };
    let super::execute::Outcome::Done { out } = super::execute::execute(&args, stop)? else {
        anyhow::bail!("the benchmark's run stopped early");
    };
    Ok(super::search::Finished::Done {
        report: out,
        runs,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

/// Floating-point operations in one RK4 step of the backlash arm, counted by hand: four
/// derivatives of about 130 (two fast `tanh`, two dead-zone springs, one division), plus
/// the stage points and the weighted sum (docs/engines.md).
pub const FLOP_PER_STEP: f64 = 700.0;

/// The estimated float64 peak of this machine: cores × float64 lanes of the widest vector
/// unit the engine uses × 2 FMA pipes × 2 operations per FMA × clock.
pub struct Peak {
    pub cores: usize,
    pub lanes: usize,
    pub isa: &'static str,
    pub ghz: f64,
    /// Whether the clock was read (`/proc/cpuinfo`) or assumed (2.5 GHz).
    pub clock_read: bool,
}

impl Peak {
    pub fn here(cores: usize) -> Peak {
        let (isa, lanes) = crate::engine::lanes::Isa::here().describe();
        let mhz = std::fs::read_to_string("/proc/cpuinfo").ok().and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("cpu MHz"))
                .and_then(|l| l.split(':').nth(1))
                .and_then(|v| v.trim().parse::<f64>().ok())
        });
        Peak {
            cores,
            lanes,
            isa,
            ghz: mhz.map_or(2.5, |m| m / 1000.0),
            clock_read: mhz.is_some(),
        }
    }
    pub fn flops(&self) -> f64 {
        self.cores as f64 * self.lanes as f64 * 2.0 * 2.0 * self.ghz * 1e9
    }
    pub fn steps_per_s(&self) -> f64 {
        self.flops() / FLOP_PER_STEP
    }
    pub fn describe(&self) -> String {
        format!(
            "{} cores × {} float64 lanes ({}) × 2 FMA pipes × 2 flop × {:.2} GHz{} = {:.2e} flop/s, at {FLOP_PER_STEP} flop per step",
            self.cores,
            self.lanes,
            self.isa,
            self.ghz,
            if self.clock_read { "" } else { " (assumed)" },
            self.flops()
        )
    }
}

/// `bench --compare BINARY`: the other binary's CPU benchmark on the same scenario, run
/// after this one's, and the ratio of this binary's all-thread figure to its.
pub fn compare(other: &std::path::Path, instances: u64, duration: f64) -> Result<()> {
    let all_threads = |text: &str| -> Option<f64> {
        text.lines()
            .rfind(|l| l.contains("f64, ") && l.contains(" thread(s): "))
            .and_then(|l| l.split(": ").nth(1))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse::<f64>().ok())
    };
    let run = |bin: &std::path::Path| -> Result<f64> {
        let o = std::process::Command::new(bin)
            .args([
                "bench",
                "--instances",
                &instances.to_string(),
                "--duration",
                &duration.to_string(),
            ])
            .output()
            .map_err(|e| anyhow::anyhow!("--compare {}: cannot run it: {e}", bin.display()))?;
        let text = String::from_utf8_lossy(&o.stdout).to_string();
        all_threads(&text).ok_or_else(|| {
            anyhow::anyhow!(
                "--compare {}: its output has no CPU benchmark line (is it an mc-study binary?)",
                bin.display()
            )
        })
    };
    let me = std::env::current_exe()?;
    // Alternated, so a change in the machine's load hits both.
    let (a1, b1) = (run(&me)?, run(other)?);
    let (a2, b2) = (run(&me)?, run(other)?);
    let (a, b) = (a1.max(a2), b1.max(b2));
    println!(
        "against {}: {b:.3e} instance-steps/s on all threads; this binary {a:.3e}: {:.2}× (the better of two alternated runs each)",
        other.display(),
        a / b
    );
    Ok(())
}

/// The bench's runs per level of `rare`: `5 · population`, at least 100 (`rare.runs`' least)
/// and a multiple of 10 (whole chains at p0 = 0.1).
fn rare_runs(population: u64) -> u64 {
    (5 * population).max(100).div_ceil(10) * 10
}

/// `mc-study bench`: the CPU benchmark, then what the flags add (the GPU engine, another
/// binary, the searches).
pub fn command(a: &super::cli::BenchArgs) -> Result<()> {
    bench(a.instances, a.duration, &a.gpu, a.adapter.as_deref())?;
    if let Some(other) = &a.compare {
        compare(other, a.instances, a.duration)?;
    }
    if let Some(pop) = a.search {
        bench_search(pop, a.duration, !a.gpu.is_empty(), a.adapter.as_deref())?;
    }
    Ok(())
}
