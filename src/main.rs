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

/// How `search` and `rare` end: the report's path printed, or exit 130 when stopped.
fn searched(f: run::search::Finished) -> Result<()> {
    match f {
        run::search::Finished::Done { report, .. } => say!("{}", report.display()),
        run::search::Finished::Interrupted => std::process::exit(130),
    }
    Ok(())
}

/// Runs the command: its paths checked ([`check_path`]), then the library's function,
/// what it prints written to standard output.
fn real_main(cli: Cli) -> Result<()> {
    for (what, p) in cli.cmd.paths() {
        check_path(what, p)?;
    }
    match cli.cmd {
        Cmd::Run(args) => {
            on_ctrl_c();
            match run::execute::execute(&args, &STOP)? {
                Outcome::Done { out } => say!("{}", out.display()),
                Outcome::Interrupted { .. } => std::process::exit(130),
            }
        }
        Cmd::Search(args) => {
            on_ctrl_c();
            searched(run::search::search(&args, &STOP)?)?
        }
        Cmd::Rare(args) => {
            on_ctrl_c();
            searched(run::search::rare(&args, &STOP)?)?
        }
        Cmd::Margin(args) => {
            on_ctrl_c();
            searched(run::margin::margin(&args, &STOP)?)?
        }
        Cmd::Tune(args) => {
            on_ctrl_c();
            searched(run::tune::tune(&args, &STOP)?)?
        }
        Cmd::Compare(a) => say!("{}", run::compare::command(&a)?.display()),
        Cmd::Merge(a) => {
            run::merge::merge(&a.dirs, &a.out, a.instances, a.force)?;
            say!("{}", a.out.display());
        }
        Cmd::Report(a) => say!("{}", run::report(&a.dir)?.display()),
        Cmd::Verify(a) => {
            let (text, pass) = run::verify::command(&a)?;
            say_raw!("{text}");
            if !pass {
                bail!("the GPU engine differs from the CPU engine beyond the tolerances above");
            }
        }
        Cmd::Validate(a) => {
            let s = a.load()?;
            say_raw!("{}{}", s.describe(), run::bench::estimate(&s)?)
        }
        Cmd::Sim(a) => say_raw!("{}", run::sim::command(&a)?),
        Cmd::Bench(a) => run::bench::command(&a)?,
        Cmd::Stability(a) => say_raw!("{}", run::stability::command(&a)?),
        Cmd::Keys => say_raw!("{}", study::params::markdown_reference()),
        Cmd::Shader => say_raw!("{}", mc_study::engine::layout::STEP_WGSL),
    }
    use std::io::Write as _;
    std::io::stdout()
        .flush()
        .map_err(|e| anyhow::anyhow!("cannot write to standard output: {e}"))?;
    Ok(())
}
