//! The `mc-study` command line: parses flags, calls the library, prints errors (exit 2).

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};

use mc_study::engine::gpu;
use mc_study::model::{ControllerKind, TraceRow, simulate};
use mc_study::report::tables::{self, RunInfo};
use mc_study::study::{self, P, Study};

#[derive(Parser)]
#[command(
    name = "mc-study",
    version,
    about = "Monte Carlo robustness studies of a delayed two-link arm under predictor-based ADRC"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Clone, Copy, PartialEq, ValueEnum)]
enum Backend {
    /// The float64 reference engine on a rayon thread pool.
    Cpu,
    /// The float32 WGSL engine on any wgpu adapter (a software one such as lavapipe too).
    Gpu,
    /// A hardware GPU adapter if there is one, else the CPU engine.
    Auto,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a study and write results/<name>/.
    Run {
        study: PathBuf,
        /// Results folder (default: results/<study name>).
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long, value_enum, default_value = "cpu")]
        backend: Backend,
        /// With --backend gpu/auto: use the adapter whose name contains this.
        #[arg(long)]
        adapter: Option<String>,
        /// Worker threads (default: all cores).
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Override any key of the study file, e.g. --set study.samples=10.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// Replace an existing results folder.
        #[arg(long)]
        force: bool,
        /// Continue an interrupted run from its checkpoint folder (<out>.partial).
        #[arg(long)]
        resume: bool,
        /// Instances per checkpointed chunk (default: about 1/100 of the run, at least 64).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        chunk: Option<u64>,
        /// Run only shard K of N (`K/N`, K from 0), or take the shard from the cluster
        /// engine: `slurm` (SLURM_ARRAY_TASK_ID/_MIN/_COUNT) or `k8s/N`
        /// (JOB_COMPLETION_INDEX). Results go to results/<name>.shard-K-of-N.
        #[arg(long)]
        shard: Option<String>,
    },
    /// Merge shard folders into one results folder (identical to an unsharded run).
    Merge {
        dirs: Vec<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        force: bool,
    },
    /// Parse, validate and expand a study; print its size.
    Validate {
        study: PathBuf,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
    },
    /// Simulate one instance and print its metrics as JSON.
    Sim {
        study: PathBuf,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// Controller (default: the study's first).
        #[arg(long)]
        controller: Option<String>,
        /// Run instance N of the study (its sweep cell and random draws) instead of the
        /// nominal plant.
        #[arg(long)]
        instance: Option<u64>,
        /// Write the time series (one row per sample) to this CSV file, and draw it.
        #[arg(long)]
        trace: Option<PathBuf>,
        /// Keep one trace row every N samples.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
        trace_every: u64,
        /// `gpu`: run the instance (and its trace) on the GPU engine.
        #[arg(long, value_enum, default_value = "cpu")]
        backend: Backend,
        #[arg(long)]
        adapter: Option<String>,
    },
    /// Benchmark the CPU engine on the default backlash circle scenario (adrc_predictor).
    Bench {
        /// Instances per measurement.
        #[arg(long, default_value_t = 128)]
        instances: u64,
        /// Simulated time per instance [s] (the default scenario's 8 s).
        #[arg(long, default_value_t = 8.0)]
        duration: f64,
        /// Also run the GPU engine on these batch sizes (e.g. --gpu 1000,10000,100000).
        #[arg(long, value_delimiter = ',')]
        gpu: Vec<u64>,
        #[arg(long)]
        adapter: Option<String>,
    },
    /// Exact stability of each cell's linear nominal loop: spectral radius, dominant
    /// eigenvalue, delay margin. Writes stability.csv, stability.md and ρ charts.
    Stability {
        study: PathBuf,
        /// Output folder (default: results/<study name>.stability).
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// Largest true delay the delay-margin scan looks at [s].
        #[arg(long, default_value_t = 0.2)]
        max_delay: f64,
        /// Replace an existing output folder.
        #[arg(long)]
        force: bool,
    },
    /// Print the reference of every numeric study key (markdown).
    Keys,
    /// Rebuild report.md and its charts from a results folder, without simulating.
    Report { dir: PathBuf },
    /// Run the same instances on the GPU and CPU engines and compare them.
    Verify {
        study: PathBuf,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// Random instances per cell (overrides study.samples).
        #[arg(long)]
        samples: Option<u64>,
        #[arg(long)]
        adapter: Option<String>,
    },
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = real_main(cli) {
        eprintln!("error: {e:#}");
        std::process::exit(2);
    }
}

fn real_main(cli: Cli) -> Result<()> {
    match cli.cmd {
        Cmd::Run {
            study,
            out,
            backend,
            adapter,
            threads,
            sets,
            force,
            shard,
            resume,
            chunk,
        } => run(
            study, out, backend, adapter, threads, sets, force, shard, resume, chunk,
        ),
        Cmd::Merge { dirs, out, force } => merge(dirs, out, force),
        Cmd::Report { dir } => {
            let res = mc_study::report::load::load(&dir)?;
            let p = mc_study::report::page::generate(&res).map_err(anyhow::Error::msg)?;
            println!("{}", p.display());
            Ok(())
        }
        Cmd::Verify {
            study,
            sets,
            samples,
            adapter,
        } => verify(study, sets, samples, adapter),
        Cmd::Validate { study, sets } => {
            let s = study::validate::load(&study, &sets)?;
            println!(
                "study {}: {} cells × {} samples = {} instances, {} controllers → {} runs, {} plant steps each, {:.3e} instance-steps",
                s.name,
                s.n_cells(),
                s.samples,
                s.n_instances(),
                s.controllers.len(),
                s.n_jobs(),
                s.steps_per_job(),
                (s.n_jobs() * s.steps_per_job()) as f64
            );
            for a in &s.sweep {
                println!(
                    "  sweep {} over {} values: {:?}",
                    a.key,
                    a.values.len(),
                    a.values
                );
            }
            for r in &s.random {
                println!("  random {} ~ {:?}", r.key, r.dist);
            }
            for n in s.inert_notes() {
                println!("  note: {n}");
            }
            Ok(())
        }
        Cmd::Sim {
            study,
            sets,
            controller,
            instance,
            trace,
            trace_every,
            backend,
            adapter,
        } => sim(
            study,
            sets,
            controller,
            instance,
            trace,
            trace_every,
            backend,
            adapter,
        ),
        Cmd::Bench {
            instances,
            duration,
            gpu,
            adapter,
        } => bench(instances, duration, gpu, adapter),
        Cmd::Stability {
            study,
            out,
            sets,
            max_delay,
            force,
        } => {
            if !(max_delay > 0.0 && max_delay <= 2.0) {
                bail!("--max-delay {max_delay} is out of range: expected a delay in (0, 2] s");
            }
            let s = study::validate::load(&study, &sets)?;
            let out = out.unwrap_or_else(|| PathBuf::from(format!("results/{}.stability", s.name)));
            let t0 = Instant::now();
            let md = mc_study::stability::output::write(&s, &out, force, max_delay)
                .map_err(anyhow::Error::msg)?;
            println!(
                "stability of {} cells × {} controllers in {:.2} s: {}",
                s.n_cells(),
                s.controllers.len(),
                t0.elapsed().as_secs_f64(),
                md.display()
            );
            Ok(())
        }
        Cmd::Keys => {
            print!("{}", study::params::markdown_reference());
            Ok(())
        }
    }
}

/// Progress on a terminal (a bar) or as plain lines every 10 %.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    total: u64,
    steps_per_job: u64,
    start: Instant,
    last_decile: Mutex<u64>,
    /// Runs this process did not integrate (resumed from the checkpoint, or copied from
    /// an equal run by engine::repeats): not in the rate.
    skipped: std::sync::atomic::AtomicU64,
}

impl Progress {
    fn new(total: u64, steps_per_job: u64) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let b = indicatif::ProgressBar::new(total);
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "{bar:30} {pos}/{len} runs  {msg}  ETA {eta}",
                )
                .expect("template"),
            );
            b
        });
        Progress {
            bar,
            total,
            steps_per_job,
            start: Instant::now(),
            last_decile: Mutex::new(0),
            skipped: Default::default(),
        }
    }
    fn rate(&self, done: u64) -> f64 {
        let ran = done.saturating_sub(self.skipped.load(Ordering::Relaxed));
        (ran * self.steps_per_job) as f64 / self.start.elapsed().as_secs_f64().max(1e-9)
    }
    fn tick(&self, done: u64) {
        if let Some(b) = &self.bar {
            b.set_position(done);
            b.set_message(format!("{:.2e} instance-steps/s", self.rate(done)));
            return;
        }
        let decile = done * 10 / self.total.max(1);
        let mut last = self.last_decile.lock().expect("progress lock");
        if decile > *last {
            *last = decile;
            let el = self.start.elapsed().as_secs_f64();
            let eta = el * (self.total - done) as f64 / done.max(1) as f64;
            eprintln!(
                "progress: {done}/{} runs ({}%), {:.2e} instance-steps/s, ETA {:.0} s",
                self.total,
                decile * 10,
                self.rate(done),
                eta
            );
        }
    }
    fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn run(
    path: PathBuf,
    out: Option<PathBuf>,
    backend: Backend,
    adapter: Option<String>,
    threads: usize,
    sets: Vec<String>,
    force: bool,
    shard: Option<String>,
    resume: bool,
    chunk: Option<u64>,
) -> Result<()> {
    let s = study::validate::load(&path, &sets)?;
    let (out_arg, shard_arg) = (out.clone(), shard.clone());
    let shard = shard
        .map(|x| parse_shard(&x, &|k| std::env::var(k).ok()))
        .transpose()?;
    let out = out.unwrap_or_else(|| match shard {
        Some((k, n)) => PathBuf::from("results").join(format!("{}.shard-{k}-of-{n}", s.name)),
        None => PathBuf::from("results").join(&s.name),
    });
    // The instances this run integrates (all, or the shard's), in checkpointed chunks.
    let nc = s.controllers.len() as u64;
    let instances: Vec<u64> = match shard {
        Some((k, n)) => tables::shard_instances(&s, k, n),
        None => (0..s.n_instances()).collect(),
    };
    let jobs_of = |inst: &[u64]| -> Vec<u64> {
        inst.iter()
            .flat_map(|&i| (0..nc).map(move |c| i * nc + c))
            .collect()
    };
    tables::check_out(&out, force)?;
    let threads_used = if threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        threads
    };
    let gpu = match backend {
        Backend::Cpu => None,
        Backend::Gpu => {
            gpu::check_supported(&s)?;
            Some(gpu::Gpu::open(adapter.as_deref())?)
        }
        Backend::Auto => match gpu::Gpu::open(adapter.as_deref()) {
            Ok(g) if g.software => {
                eprintln!(
                    "auto: only a software adapter ({}) was found; using the CPU engine",
                    g.adapter
                );
                None
            }
            Ok(g) => match gpu::check_supported(&s) {
                Ok(()) => Some(g),
                Err(e) => {
                    eprintln!("auto: {e}; using the CPU engine");
                    None
                }
            },
            Err(e) => {
                eprintln!("auto: {e}; using the CPU engine");
                None
            }
        },
    };
    // Chunks of about 1/100 of the run, at least 64 instances; on a hardware GPU at least
    // 2^18 runs, enough to fill a data-centre GPU (progress is reported per dispatch
    // there, so large chunks cost only the granularity of Ctrl-C).
    let mut default_chunk = (instances.len() as u64 / 100).max(64);
    if gpu.as_ref().is_some_and(|g| !g.software) {
        default_chunk = default_chunk.max((1u64 << 18).div_ceil(nc));
    }
    let partial =
        mc_study::report::chunks::Partial::open(&out, &s, resume, force, chunk, default_chunk)?;
    let chunks: Vec<&[u64]> = instances.chunks(partial.chunk as usize).collect();
    let engine = match &gpu {
        Some(g) => format!("the GPU engine on {}", g.adapter),
        None => format!("the CPU engine ({threads_used} threads)"),
    };
    eprintln!(
        "running {}: {} instances × {} controllers = {} runs of {} steps on {engine}",
        s.name,
        s.n_instances(),
        s.controllers.len(),
        s.n_jobs(),
        s.steps_per_job()
    );
    for n in s.inert_notes() {
        eprintln!("note: {n}");
    }
    let started = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let progress = Progress::new(instances.len() as u64 * nc, s.steps_per_job());
    let t0 = Instant::now();
    // Ctrl-C stops at the end of the running chunk; a second Ctrl-C stops at once.
    static STOP: AtomicBool = AtomicBool::new(false);
    let _ = ctrlc::set_handler(|| {
        if STOP.swap(true, Ordering::SeqCst) {
            eprintln!("\nstopped at once; finished chunks are kept");
            std::process::exit(130);
        }
        eprintln!("\nstopping after the running chunk (Ctrl-C again to stop at once)");
    });
    let mut done_jobs = 0u64;
    // Integrated, and copied from an equal run (engine::repeats), by this process.
    let mut ran_jobs = 0u64;
    let mut repeats = mc_study::engine::repeats::Repeats::new(&s);
    for (c, inst) in chunks.iter().enumerate() {
        let cj = jobs_of(inst);
        if partial.done(c) {
            done_jobs += cj.len() as u64;
            progress
                .skipped
                .store(done_jobs - ran_jobs, Ordering::Relaxed);
            progress.tick(done_jobs);
            continue;
        }
        let base = done_jobs;
        let m = repeats.run(&s, &cj, |todo| {
            ran_jobs += todo.len() as u64;
            match &gpu {
                Some(g) => run_gpu_jobs(&s, todo, g, &|d| progress.tick(base + d)),
                None => mc_study::engine::cpu::run_jobs::<f64>(&s, todo, threads_used, &|d| {
                    progress.tick(base + d)
                })
                .map_err(anyhow::Error::from),
            }
        });
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                // Nothing half-written: a checkpoint with no finished chunk goes too.
                if !partial.any_saved() {
                    partial.remove();
                }
                return Err(e);
            }
        };
        partial.write(c, &s, inst, &m)?;
        done_jobs += cj.len() as u64;
        progress
            .skipped
            .store(done_jobs - ran_jobs, Ordering::Relaxed);
        progress.tick(done_jobs);
        if STOP.load(Ordering::SeqCst) && c + 1 < chunks.len() {
            progress.finish();
            // The aggregates of what finished, per controller, beside the chunks.
            let finished = partial.read_chunks(&s, &chunks)?;
            let summ = tables::controller_summaries(&s, &finished);
            partial.write_summary(&serde_json::json!({
                "study": s.name,
                "finished_instances": finished.len() / nc as usize,
                "of_instances": instances.len(),
                "controllers": summ,
            }))?;
            for c in &summ {
                let ub = c.metrics.iter().find(|(n, _)| n == "ub").map(|x| &x.1);
                let p95 = ub
                    .and_then(|m| m.quantiles.get(2))
                    .map(|q| format!("{:.4}", q.value))
                    .unwrap_or_else(|| "–".into());
                eprintln!(
                    "  so far, {}: {} runs, {:.1} % diverged, ub p95 {p95} rad",
                    c.controller,
                    c.n,
                    100.0 * c.diverged_frac
                );
            }
            let mut again = format!("mc-study run {} --resume", path.display());
            for x in &sets {
                again.push_str(&format!(" --set '{x}'"));
            }
            if let Some(o) = out_arg.as_ref() {
                again.push_str(&format!(" --out {}", o.display()));
            }
            if let Some(sh) = shard_arg.as_ref() {
                again.push_str(&format!(" --shard {sh}"));
            }
            eprintln!(
                "interrupted: {} of {} chunks are saved in {}; continue with\n  {again}",
                c + 1,
                chunks.len(),
                partial.dir.display()
            );
            std::process::exit(130);
        }
    }
    let metrics = partial.read_all(&s, &chunks)?;
    let wall = t0.elapsed().as_secs_f64();
    progress.finish();
    let rate = (ran_jobs.max(1) * s.steps_per_job()) as f64 / wall.max(1e-9);
    let info = RunInfo {
        tool: "mc-study".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        git_commit: mc_study::GIT_COMMIT.into(),
        backend: match &gpu {
            Some(g) => format!("gpu: {}", g.adapter),
            None => "cpu".into(),
        },
        threads: if gpu.is_some() { 1 } else { threads_used },
        precision: if gpu.is_some() { "f32" } else { "f64" }.into(),
        started_unix_s: started,
        wall_s: wall,
        instance_steps_per_s: rate,
        copied_runs: repeats.copied,
    };
    if let Some((k, n)) = shard {
        tables::write_shard(&out, &s, (k, n), &metrics, &info, force)?;
        partial.remove();
        eprintln!(
            "shard {k} of {n}: {} runs in {wall:.2} s ({rate:.3e} instance-steps/s); merge the shards with `mc-study merge DIR... --out DIR`",
            metrics.len()
        );
        println!("{}", out.display());
        return Ok(());
    }
    tables::write_all(&out, &s, &metrics, &info, force)?;
    partial.remove();
    // The report is built from the saved folder, exactly as `mc-study report` rebuilds it.
    let res = mc_study::report::load::load(&out)?;
    let report = mc_study::report::page::generate(&res).map_err(|e| {
        anyhow::anyhow!(
            "the results are saved in {}, but the report failed: {e}",
            out.display()
        )
    })?;
    eprintln!("report: {}", report.display());
    let div = metrics.iter().filter(|m| m.diverged).count();
    eprintln!(
        "done in {wall:.2} s ({rate:.3e} instance-steps/s); {div} of {} runs diverged",
        metrics.len()
    );
    println!("{}", out.display());
    Ok(())
}

/// `K/N`, `slurm` or `k8s/N` → (K, N); `env` reads the environment.
fn parse_shard(spec: &str, env: &dyn Fn(&str) -> Option<String>) -> Result<(u64, u64)> {
    let num = |name: &str, v: &str| {
        v.trim()
            .parse::<u64>()
            .with_context(|| format!("{name} = `{v}` is not a whole number"))
    };
    let var = |name: &str| {
        env(name).with_context(|| {
            format!("--shard {spec}: {name} is not set (is this running as an array task?)")
        })
    };
    let (k, n) = if spec == "slurm" {
        let id = num("SLURM_ARRAY_TASK_ID", &var("SLURM_ARRAY_TASK_ID")?)?;
        let min = match env("SLURM_ARRAY_TASK_MIN") {
            Some(v) => num("SLURM_ARRAY_TASK_MIN", &v)?,
            None => 0,
        };
        let n = num("SLURM_ARRAY_TASK_COUNT", &var("SLURM_ARRAY_TASK_COUNT")?)?;
        (
            id.checked_sub(min).with_context(|| {
                format!("SLURM_ARRAY_TASK_ID {id} is below SLURM_ARRAY_TASK_MIN {min}")
            })?,
            n,
        )
    } else if let Some(n) = spec.strip_prefix("k8s/") {
        (
            num("JOB_COMPLETION_INDEX", &var("JOB_COMPLETION_INDEX")?)?,
            num("the shard count", n)?,
        )
    } else if let Some((k, n)) = spec.split_once('/') {
        (num("K", k)?, num("N", n)?)
    } else {
        bail!("--shard `{spec}`: expected K/N (e.g. 0/4), `slurm`, or `k8s/N`");
    };
    if n == 0 || k >= n {
        bail!("--shard: shard {k} of {n} does not exist; expected 0 <= K < N");
    }
    Ok((k, n))
}

fn merge(dirs: Vec<PathBuf>, out: PathBuf, force: bool) -> Result<()> {
    let (s, metrics, manifests) = mc_study::report::load::merge(&dirs)?;
    tables::check_out(&out, force)?;
    let get = |k: &str| {
        manifests
            .iter()
            .filter_map(|m| m[k].as_f64())
            .collect::<Vec<_>>()
    };
    let wall: f64 = get("wall_s").iter().sum();
    let copied = (get("copied_runs").iter().sum::<f64>() as u64).min(s.n_jobs());
    let mut backends: Vec<String> = manifests
        .iter()
        .filter_map(|m| m["backend"].as_str().map(str::to_string))
        .collect();
    backends.sort();
    backends.dedup();
    let info = RunInfo {
        tool: "mc-study".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        git_commit: manifests[0]["git_commit"]
            .as_str()
            .unwrap_or("unknown")
            .to_string(),
        backend: backends.join(" + "),
        threads: manifests[0]["threads"].as_u64().unwrap_or(0) as usize,
        precision: manifests[0]["precision"]
            .as_str()
            .unwrap_or("f64")
            .to_string(),
        started_unix_s: manifests
            .iter()
            .filter_map(|m| m["started_unix_s"].as_u64())
            .min()
            .unwrap_or(0),
        wall_s: wall,
        instance_steps_per_s: ((s.n_jobs() - copied) * s.steps_per_job()) as f64 / wall.max(1e-9),
        copied_runs: copied,
    };
    tables::write_all(&out, &s, &metrics, &info, force)?;
    let res = mc_study::report::load::load(&out)?;
    mc_study::report::page::generate(&res).map_err(anyhow::Error::msg)?;
    eprintln!("merged {} shards: {} runs", dirs.len(), metrics.len());
    println!("{}", out.display());
    Ok(())
}

/// The listed jobs on the GPU, in their order.
fn run_gpu_jobs(
    s: &Study,
    jobs: &[u64],
    g: &gpu::Gpu,
    progress: &dyn Fn(u64),
) -> Result<Vec<mc_study::model::Metrics>> {
    let nc = s.controllers.len() as u64;
    let specs: Vec<_> = jobs
        .iter()
        .map(|&j| s.spec(j / nc, s.controllers[(j % nc) as usize]))
        .collect();
    let table = s.reference_table::<f64>()?;
    Ok(g.run(&specs, s.backlash, &s.sim_config(), &table, progress)?)
}

/// Every job of the study on the GPU, in job order.
fn run_gpu(
    s: &Study,
    g: &gpu::Gpu,
    progress: &dyn Fn(u64),
) -> Result<Vec<mc_study::model::Metrics>> {
    let all: Vec<u64> = (0..s.n_jobs()).collect();
    run_gpu_jobs(s, &all, g, progress)
}

fn verify(
    path: PathBuf,
    mut sets: Vec<String>,
    samples: Option<u64>,
    adapter: Option<String>,
) -> Result<()> {
    if let Some(n) = samples {
        sets.push(format!("study.samples={n}"));
    }
    let s = study::validate::load(&path, &sets)?;
    gpu::check_supported(&s)?;
    let g = gpu::Gpu::open(adapter.as_deref())?;
    eprintln!(
        "verifying {}: {} runs on {} against the CPU engine (f64)",
        s.name,
        s.n_jobs(),
        g.adapter
    );
    let t0 = Instant::now();
    let got = run_gpu(&s, &g, &|_| {})?;
    let t_gpu = t0.elapsed().as_secs_f64();
    let t0 = Instant::now();
    let want = mc_study::engine::cpu::run::<f64>(&s, 0..s.n_jobs(), 0, &|_| {})?;
    let t_cpu = t0.elapsed().as_secs_f64();
    let report = if mc_study::engine::verify::backlash_active(&s) {
        mc_study::engine::verify::compare_distributions(&got, &want)
    } else {
        // The conditioning probe: the same runs under a tiny persistent perturbation.
        let sp = mc_study::engine::verify::probe_study(&s);
        let probe = mc_study::engine::cpu::run::<f64>(&sp, 0..sp.n_jobs(), 0, &|_| {})?;
        mc_study::engine::verify::compare(&got, &want, Some(&probe))
    };
    print!("{report}");
    println!("GPU {t_gpu:.2} s, CPU {t_cpu:.2} s");
    if !report.pass {
        bail!("the GPU engine differs from the CPU engine beyond the tolerances above");
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn sim(
    path: PathBuf,
    sets: Vec<String>,
    controller: Option<String>,
    instance: Option<u64>,
    trace: Option<PathBuf>,
    every: u64,
    backend: Backend,
    adapter: Option<String>,
) -> Result<()> {
    let s = study::validate::load(&path, &sets)?;
    let kind = match controller {
        Some(c) => ControllerKind::from_name(&c).with_context(|| {
            format!("unknown controller `{c}`; expected one of adrc_predictor, adrc, pid_predictor")
        })?,
        None => s.controllers[0],
    };
    let spec = match instance {
        Some(i) if i >= s.n_instances() => bail!(
            "--instance {i} is out of range: the study has {} instances (0..{})",
            s.n_instances(),
            s.n_instances()
        ),
        Some(i) => s.spec(i, kind),
        None => s.spec_from(&s.nominal, 0, kind),
    };
    let table = s.reference_table::<f64>()?;
    let mut rows = Vec::new();
    let m = if backend == Backend::Gpu {
        gpu::check_supported(&s)?;
        let g = gpu::Gpu::open(adapter.as_deref())?;
        eprintln!("on {}", g.adapter);
        let n_trace = usize::from(trace.is_some());
        let (mut m, mut tr) = g.run_traced(
            std::slice::from_ref(&spec),
            s.backlash,
            &s.sim_config(),
            &table,
            &|_| {},
            n_trace,
            every as usize,
        )?;
        rows = tr.pop().unwrap_or_default();
        m.remove(0)
    } else {
        let m = simulate::<f64>(
            &spec,
            &s.sim_config(),
            &table,
            trace.as_ref().map(|_| &mut rows),
        );
        let ts = s.nominal.get(P::TS);
        rows.retain(|r| ((r.t / ts).round() as u64).is_multiple_of(every));
        m
    };
    if let Some(t) = trace {
        write_trace(&t, &rows)
            .with_context(|| format!("cannot write the trace to {}", t.display()))?;
        let circle = matches!(s.reference, mc_study::model::Reference::Circle { .. });
        let png = mc_study::report::plots::trace(&t.with_extension(""), &rows, circle)
            .map_err(anyhow::Error::msg)?;
        eprintln!("trace: {} and {} (+ .svg)", t.display(), png.display());
    }
    println!("{}", serde_json::to_string_pretty(&metrics_json(&m, kind))?);
    Ok(())
}

fn metrics_json(m: &mc_study::model::Metrics, kind: ControllerKind) -> serde_json::Value {
    serde_json::json!({
        "controller": kind.name(),
        "ise_1": m.ise[0], "ise_2": m.ise[1], "ub_1": m.ub_j[0], "ub_2": m.ub_j[1], "ub": m.ub,
        "ee_ub": m.ee_ub, "u_peak_1": m.u_peak[0], "u_peak_2": m.u_peak[1], "sat_frac": m.sat_frac,
        "diverged": m.diverged, "diverged_at": m.diverged_at,
    })
}

fn write_trace(path: &std::path::Path, rows: &[TraceRow]) -> Result<()> {
    let mut w = csv::Writer::from_path(path)?;
    w.write_record([
        "t", "q_1", "q_2", "q_ref_1", "q_ref_2", "y_hat0_1", "y_hat0_2", "rho0_1", "rho0_2", "v_1",
        "v_2", "u_1", "u_2", "ud_1", "ud_2", "x", "y", "x_ref", "y_ref",
    ])?;
    for r in rows {
        let f = [
            r.t,
            r.q[0],
            r.q[1],
            r.q_ref[0],
            r.q_ref[1],
            r.y_hat0[0],
            r.y_hat0[1],
            r.rho0[0],
            r.rho0[1],
            r.v[0],
            r.v[1],
            r.u[0],
            r.u[1],
            r.ud[0],
            r.ud[1],
            r.p[0],
            r.p[1],
            r.p_ref[0],
            r.p_ref[1],
        ];
        w.write_record(f.iter().map(|x| x.to_string()))?;
    }
    w.flush()?;
    Ok(())
}

fn bench_study(instances: u64, duration: f64) -> Result<Study> {
    let text = format!(
        "[study]\nname = \"bench\"\nsamples = {instances}\ncontrollers = [\"adrc_predictor\"]\n[sim]\nduration = {duration:?}\n[random]\n\"plant.m2\" = {{ dist = \"uniform\", min = 0.55, max = 0.65 }}\n"
    );
    Ok(study::validate::from_str("<bench>", &text, &[])?)
}

fn bench(
    instances: u64,
    duration: f64,
    gpu_sizes: Vec<u64>,
    adapter: Option<String>,
) -> Result<()> {
    let s = bench_study(instances, duration)?;
    let all = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!(
        "default backlash circle scenario, adrc_predictor, {duration} s ({} steps per instance)",
        s.steps_per_job()
    );
    println!("CPU engine, {instances} instances:");
    let mut rates = Vec::new();
    for threads in [1, all] {
        let t0 = Instant::now();
        let m = mc_study::engine::cpu::run::<f64>(&s, 0..s.n_jobs(), threads, &|_| {})?;
        let wall = t0.elapsed().as_secs_f64();
        let rate = (s.n_jobs() * s.steps_per_job()) as f64 / wall;
        let div = m.iter().filter(|m| m.diverged).count();
        println!(
            "  f64, {threads} thread(s): {rate:.3e} instance-steps/s ({wall:.2} s, {div} diverged)"
        );
        rates.push(rate);
    }
    println!("  parallel speed-up: {:.2}×", rates[1] / rates[0]);
    if !gpu_sizes.is_empty() {
        let g = gpu::Gpu::open(adapter.as_deref())?;
        println!(
            "GPU engine on {} (upload, dispatch and readback included):",
            g.adapter
        );
        for n in gpu_sizes {
            let s = bench_study(n, duration)?;
            let t0 = Instant::now();
            let m = run_gpu(&s, &g, &|_| {})?;
            let wall = t0.elapsed().as_secs_f64();
            let rate = (s.n_jobs() * s.steps_per_job()) as f64 / wall;
            let div = m.iter().filter(|m| m.diverged).count();
            let st = g.last_run_stats();
            println!(
                "  f32, {n} instances: {rate:.3e} instance-steps/s ({wall:.2} s, {div} diverged), {:.2}× the CPU engine on {all} threads; {} dispatches, longest {:.3} s",
                rate / rates[1],
                st.dispatches,
                st.longest_s
            );
        }
    }
    Ok(())
}
