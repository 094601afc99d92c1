//! The `mc-study` command line: parses flags, calls the library, prints errors (exit 2).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};

use mc_study::run::{self, execute::Outcome, plan::RunArgs};
use mc_study::study;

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

impl From<Backend> for run::Backend {
    fn from(b: Backend) -> Self {
        match b {
            Backend::Cpu => run::Backend::Cpu,
            Backend::Gpu => run::Backend::Gpu,
            Backend::Auto => run::Backend::Auto,
        }
    }
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = real_main(cli) {
        eprintln!("error: {e:#}");
        std::process::exit(2);
    }
}

/// Ctrl-C asks the run to stop after its chunk; a second Ctrl-C stops at once.
static STOP: AtomicBool = AtomicBool::new(false);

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
        } => {
            let _ = ctrlc::set_handler(|| {
                if STOP.swap(true, Ordering::SeqCst) {
                    eprintln!("\nstopped at once; finished chunks are kept");
                    std::process::exit(130);
                }
                eprintln!("\nstopping after the running chunk (Ctrl-C again to stop at once)");
            });
            let args = RunArgs {
                study,
                out,
                backend: backend.into(),
                adapter,
                threads,
                sets,
                force,
                shard,
                resume,
                chunk,
            };
            match run::execute::execute(&args, &STOP)? {
                Outcome::Done { out } => println!("{}", out.display()),
                Outcome::Interrupted { .. } => std::process::exit(130),
            }
        }
        Cmd::Merge { dirs, out, force } => {
            run::merge::merge(&dirs, &out, force)?;
            println!("{}", out.display());
        }
        Cmd::Report { dir } => println!("{}", run::report(&dir)?.display()),
        Cmd::Verify {
            study,
            mut sets,
            samples,
            adapter,
        } => {
            if let Some(n) = samples {
                sets.push(format!("study.samples={n}"));
            }
            let s = study::validate::load(&study, &sets)?;
            let v = run::verify::verify(&s, adapter.as_deref())?;
            print!("{}", v.report);
            println!("GPU {:.2} s, CPU {:.2} s", v.gpu_s, v.cpu_s);
            if !v.report.pass {
                bail!("the GPU engine differs from the CPU engine beyond the tolerances above");
            }
        }
        Cmd::Validate { study, sets } => {
            let s = study::validate::load(&study, &sets)?;
            print!("{}", s.describe());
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
        } => {
            let s = study::validate::load(&study, &sets)?;
            let spec = run::sim::spec(&s, controller.as_deref(), instance)?;
            let kind = spec.controller.kind;
            let tau = spec.delay_steps as f64 * s.nominal.get(mc_study::study::P::H);
            let umax = spec.arm.umax;
            let on_gpu = (backend == Backend::Gpu).then_some(adapter.as_deref());
            let (m, rows) = run::sim::run(&s, spec, trace.is_some(), trace_every, on_gpu)?;
            if let Some(t) = trace {
                run::sim::write_trace(&t, &rows)
                    .with_context(|| format!("cannot write the trace to {}", t.display()))?;
                let circle = matches!(s.reference, mc_study::model::Reference::Circle { .. });
                let title = format!(
                    "{}: {}, true delay {:.4} s",
                    kind.name(),
                    instance.map_or("the nominal plant".into(), |i| format!("instance {i}")),
                    tau
                );
                let png = mc_study::report::plots::trace(
                    &t.with_extension(""),
                    &rows,
                    circle,
                    &title,
                    umax,
                )
                .map_err(anyhow::Error::msg)?;
                eprintln!("trace: {} and {} (+ .svg)", t.display(), png.display());
            }
            let json = run::sim::metrics_json(&m, kind);
            println!("{}", serde_json::to_string_pretty(&json)?);
        }
        Cmd::Bench {
            instances,
            duration,
            gpu,
            adapter,
        } => run::bench::bench(instances, duration, &gpu, adapter.as_deref())?,
        Cmd::Stability {
            study,
            out,
            sets,
            max_delay,
            force,
        } => {
            let s = study::validate::load(&study, &sets)?;
            let out = out.unwrap_or_else(|| PathBuf::from(format!("results/{}.stability", s.name)));
            let (md, secs) = run::stability::stability(&s, &out, force, max_delay)?;
            println!(
                "stability of {} cells × {} controllers in {secs:.2} s: {}",
                s.n_cells(),
                s.controllers.len(),
                md.display()
            );
        }
        Cmd::Keys => print!("{}", study::params::markdown_reference()),
    }
    Ok(())
}
