//! The `mc-study` command line: parses flags, calls the library, prints errors (exit 2).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Result, bail};
use clap::{Parser, Subcommand};

use mc_study::run::{self, Backend, execute::Outcome, plan::RunArgs};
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

#[derive(Subcommand)]
enum Cmd {
    /// Run a study and write results/<name>/.
    Run(RunArgs),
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
    // SAFETY: first thing in main, before any thread starts.
    unsafe { mc_study::engine::gpu::quiet_device_select() };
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
        Cmd::Run(args) => {
            let _ = ctrlc::set_handler(|| {
                if STOP.swap(true, Ordering::SeqCst) {
                    eprintln!("\nstopped at once; finished chunks are kept");
                    std::process::exit(130);
                }
                eprintln!("\nstopping after the running chunk (Ctrl-C again to stop at once)");
            });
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
            let (m, rows) = run::sim::run(
                &s,
                spec.clone(),
                trace.is_some(),
                trace_every,
                backend,
                adapter.as_deref(),
            )?;
            if let Some(t) = trace {
                let png = run::sim::save_trace(&s, &spec, instance, &t, &rows)?;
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
            let out = out.unwrap_or_else(|| run::stability::default_out(&s));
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
