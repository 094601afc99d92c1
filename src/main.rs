//! The `mc-study` command line: parses flags, calls the library, prints errors (exit 2).

use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Result, bail};
use clap::Parser;

use mc_study::run::{
    self,
    cli::{Cli, Cmd, check_path},
    execute::Outcome,
};
use mc_study::study;

fn main() {
    // SAFETY: first thing in main, before any thread starts.
    unsafe { mc_study::engine::gpu::quiet_device_select() };
    // A closed pipe (`mc-study keys | head`) ends the process quietly, as it does any
    // other Unix tool, rather than failing a print.
    #[cfg(unix)]
    // SAFETY: restores the default action of one signal, before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    if let Err(e) = real_main(cli) {
        mc_study::note!("error: {e:#}");
        std::process::exit(2);
    }
}

/// Prints to standard output, an error (not a panic) where it cannot be written (a full
/// disk behind `> file`).
macro_rules! say {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout(), $($t)*)
            .map_err(|e| anyhow::anyhow!("cannot write to standard output: {e}"))?;
    }};
}

/// [`say`] without the line break.
macro_rules! say_raw {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        write!(std::io::stdout(), $($t)*)
            .map_err(|e| anyhow::anyhow!("cannot write to standard output: {e}"))?;
    }};
}

/// Ctrl-C asks the run to stop after its chunk; a second Ctrl-C stops at once.
static STOP: AtomicBool = AtomicBool::new(false);

/// Ctrl-C sets [`STOP`] (the command stops after its running chunk or round); a second one
/// stops at once.
fn on_ctrl_c() {
    let _ = ctrlc::set_handler(|| {
        if STOP.swap(true, Ordering::SeqCst) {
            mc_study::note!("\nstopped at once; what was saved is kept");
            std::process::exit(130);
        }
        mc_study::note!(
            "\nstopping after the running chunk or round (Ctrl-C again to stop at once)"
        );
    });
}

/// The paths of `search` and `rare` ([`check_path`]).
fn check_search_paths(args: &run::cli::SearchArgs) -> Result<()> {
    check_path("study file", &args.common.study)?;
    if let Some(o) = &args.common.out {
        check_path("--out", o)?;
    }
    Ok(())
}

fn real_main(cli: Cli) -> Result<()> {
    match cli.cmd {
        Cmd::Run(args) => {
            check_path("study file", &args.common.study)?;
            if let Some(o) = &args.common.out {
                check_path("--out", o)?;
            }
            on_ctrl_c();
            match run::execute::execute(&args, &STOP)? {
                Outcome::Done { out } => say!("{}", out.display()),
                Outcome::Interrupted { .. } => std::process::exit(130),
            }
        }
        Cmd::Search(args) => {
            check_search_paths(&args)?;
            on_ctrl_c();
            match run::search::search(&args, &STOP)? {
                run::search::Finished::Done { report, .. } => say!("{}", report.display()),
                run::search::Finished::Interrupted => std::process::exit(130),
            }
        }
        Cmd::Rare(args) => {
            check_search_paths(&args)?;
            on_ctrl_c();
            match run::search::rare(&args, &STOP)? {
                run::search::Finished::Done { report, .. } => say!("{}", report.display()),
                run::search::Finished::Interrupted => std::process::exit(130),
            }
        }
        Cmd::Merge {
            dirs,
            out,
            instances,
            force,
        } => {
            for d in &dirs {
                check_path("shard folder", d)?;
            }
            check_path("--out", &out)?;
            run::merge::merge(&dirs, &out, instances, force)?;
            say!("{}", out.display());
        }
        Cmd::Report { dir } => {
            check_path("results folder", &dir)?;
            say!("{}", run::report(&dir)?.display())
        }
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
            say_raw!("{}", v.report);
            say!("GPU {:.2} s, CPU {:.2} s", v.gpu_s, v.cpu_s);
            if !v.report.pass {
                bail!("the GPU engine differs from the CPU engine beyond the tolerances above");
            }
        }
        Cmd::Validate { study, sets } => {
            let s = study::validate::load(&study, &sets)?;
            say_raw!("{}", s.describe());
        }
        Cmd::Sim {
            study,
            sets,
            controller,
            instance,
            at,
            trace,
            trace_every,
            backend,
            adapter,
        } => {
            check_path("study file", &study)?;
            let s = study::validate::load(&study, &sets)?;
            if let Some(t) = &trace {
                check_path("--trace", t)?;
                run::sim::check_trace_path(&study, t)?;
            }
            let spec = run::sim::spec(&s, controller.as_deref(), instance, &at)?;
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
                mc_study::note!("trace: {} and {} (+ .svg)", t.display(), png.display());
            }
            let json = run::sim::metrics_json(&s, instance, &m, kind);
            say!("{}", serde_json::to_string_pretty(&json)?);
        }
        Cmd::Bench {
            instances,
            duration,
            gpu,
            search,
            compare,
            adapter,
        } => {
            run::bench::bench(instances, duration, &gpu, adapter.as_deref())?;
            if let Some(other) = compare {
                run::bench::compare(&other, instances, duration)?;
            }
            if let Some(pop) = search {
                run::bench::bench_search(pop, duration, !gpu.is_empty(), adapter.as_deref())?;
            }
        }
        Cmd::Stability {
            study,
            out,
            sets,
            max_delay,
            force,
        } => {
            check_path("study file", &study)?;
            if let Some(o) = &out {
                check_path("--out", o)?;
            }
            let s = study::validate::load(&study, &sets)?;
            let out = out.unwrap_or_else(|| run::stability::default_out(&s));
            let (md, secs) = run::stability::stability(&s, &out, force, max_delay)?;
            say!(
                "stability of {} cells × {} controllers in {secs:.2} s: {}",
                s.n_cells(),
                s.controllers.len(),
                md.display()
            );
        }
        Cmd::Keys => say_raw!("{}", study::params::markdown_reference()),
        Cmd::Shader => say_raw!("{}", mc_study::engine::layout::STEP_WGSL),
    }
    use std::io::Write as _;
    std::io::stdout()
        .flush()
        .map_err(|e| anyhow::anyhow!("cannot write to standard output: {e}"))?;
    Ok(())
}
