//! Planning a run before anything is integrated: the study, its results folder, the
//! instances of this run (all, or a shard's), the engine, and the checkpoint chunk size.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};

use super::cli::RunArgs;
use super::{Backend, Engine};
use crate::engine::gpu;
use crate::report::text::{shell_path, shell_word};
use crate::results::rows::Format;
use crate::study::Study;

/// A run, planned.
pub struct Plan {
    /// This process's exclusive hold on `out` and its checkpoint, for the whole run.
    pub lock: crate::results::folder::Lock,
    pub study: Study,
    pub out: PathBuf,
    pub shard: Option<(u64, u64)>,
    /// The instances this run integrates, in order.
    pub instances: crate::study::jobs::Instances,
    pub engine: Engine,
    /// Instances per chunk unless `--chunk` or the checkpoint says otherwise.
    pub default_chunk: u64,
}

/// Plans `args`; `env` reads the environment (the cluster's shard variables).
pub fn plan(args: &RunArgs, env: &dyn Fn(&str) -> Option<String>) -> Result<Plan> {
    let s = args.common.file.load()?;
    let shard = args
        .shard
        .as_deref()
        .map(|x| parse_shard(x, env))
        .transpose()?;
    if shard.is_some() && args.instances == Format::None {
        bail!(
            "--instances none with --shard: a shard's runs are only kept in its per-run table, which `mc-study merge` reads; use --instances csv or parquet (the merge can then drop the table: mc-study merge ... --instances none)"
        );
    }
    let out = crate::results::folder::normalize_out(
        &args
            .common
            .out
            .clone()
            .unwrap_or_else(|| default_out(&s, shard)),
    )?;
    if let Some((_, n)) = shard
        && n > s.n_instances()
    {
        bail!(
            "--shard: {n} shards for {} instances would leave shards with nothing to run; use at most {} shards",
            s.n_instances(),
            s.n_instances()
        );
    }
    let instances = match shard {
        Some((k, n)) => s.shard_instances(k, n),
        None => crate::study::jobs::Instances::all(s.n_instances()),
    };
    if args.common.resume && out.is_dir() && !super::checkpoint::partial_dir(&out).exists() {
        bail!(
            "--resume: the run is complete, its results are in {}; nothing to resume (run again with --force to start over)",
            out.display()
        );
    }
    let kind = if shard.is_some() {
        crate::results::write::Kind::Shard
    } else {
        crate::results::write::Kind::Results
    };
    crate::results::write::check_out(&out, args.common.force, kind)?;
    check_disk(&out, &s, instances.len, args.instances, args.common.resume)?;
    let lock = crate::results::folder::Lock::take(&out)?;
    let engine = open_engine(
        &s,
        args.common.backend,
        args.common.adapter.as_deref(),
        args.common.threads,
    )?;
    let default_chunk = default_chunk(
        instances.len,
        s.controllers.len() as u64,
        s.steps_per_job(),
        engine.hardware_gpu(),
    );
    Ok(Plan {
        lock,
        study: s,
        out,
        shard,
        instances,
        engine,
        default_chunk,
    })
}

/// About how many bytes a run's row of `instances.csv` (and of the checkpoint's chunks)
/// takes: the instance's swept values and draws as the first instance has them, its
/// metrics at the length they print, ~20 characters each.
pub fn row_bytes(s: &Study) -> u64 {
    let values: usize = crate::results::columns::value_cells(s, 0, 0)
        .iter()
        .map(|v| v.len() + 1)
        .sum();
    (40 + values + 20 * crate::model::metrics::METRICS.len()) as u64
}

/// About how many bytes a run of `instances` needs on disk: its checkpoint's chunks (CSV)
/// while it runs, none of them yet where it resumes (partly written already), and the
/// final table in `format` (Parquet at most half the CSV; none for `none`).
pub fn disk_bytes(s: &Study, instances: u64, format: Format, resume: bool) -> u64 {
    let csv = row_bytes(s) * instances * s.controllers.len() as u64;
    let table = match format {
        Format::Csv => csv,
        Format::Parquet => csv / 2,
        Format::None => 0,
    };
    table + if resume { 0 } else { csv }
}

/// Refuses a run whose tables would not fit on the disk that `out` is on (a run that fills
/// it stops at the chunk where it does, resumable once there is room, but hours may be lost
/// to learn it).
fn check_disk(
    out: &std::path::Path,
    s: &Study,
    instances: u64,
    format: Format,
    resume: bool,
) -> Result<()> {
    let need = disk_bytes(s, instances, format, resume);
    let Some(free) = free_bytes(out) else {
        return Ok(());
    };
    if need > free {
        let table = match format.file() {
            Some(f) => format!(
                "its {} runs' rows in {f}, and the checkpoint's while it runs",
                instances * s.controllers.len() as u64
            ),
            None => format!(
                "its {} runs' rows in the checkpoint while it runs",
                instances * s.controllers.len() as u64
            ),
        };
        bail!(
            "the run needs about {} on the disk of {} ({table}), but {} are free: free space, choose another --out, or run fewer samples (or shards on other machines: --shard K/N)",
            bytes_text(need),
            out.display(),
            bytes_text(free)
        );
    }
    Ok(())
}

/// A size in the unit that shows it with two or three digits (`340 kB`, `12 MB`, `1.5 GB`).
pub fn bytes_text(b: u64) -> String {
    let x = b as f64;
    let (v, unit) = match x {
        x if x >= 1e12 => (x / 1e12, "TB"),
        x if x >= 1e9 => (x / 1e9, "GB"),
        x if x >= 1e6 => (x / 1e6, "MB"),
        x if x >= 1e3 => (x / 1e3, "kB"),
        _ => return format!("{b} bytes"),
    };
    if v < 10.0 {
        format!("{v:.1} {unit}")
    } else {
        format!("{v:.0} {unit}")
    }
}

/// Bytes free to this user on the filesystem that holds `p` (its nearest existing
/// ancestor), where the system says.
fn free_bytes(p: &std::path::Path) -> Option<u64> {
    #[cfg(unix)]
    {
        use std::os::unix::ffi::OsStrExt;
        let abs = std::path::absolute(p).ok()?;
        let dir = abs.ancestors().find(|a| a.exists())?;
        let c = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
        // SAFETY: statvfs with a NUL-terminated path and a pointer to a zeroed local.
        let mut v: libc::statvfs = unsafe { std::mem::zeroed() };
        if unsafe { libc::statvfs(c.as_ptr(), &mut v) } == 0 {
            return Some((v.f_bavail as u64).saturating_mul(v.f_frsize as u64));
        }
    }
    #[cfg(not(unix))]
    let _ = p;
    None
}

/// `results/<name>`, or `results/<name>.shard-K-of-N` for a shard.
pub fn default_out(s: &Study, shard: Option<(u64, u64)>) -> PathBuf {
    match shard {
        Some((k, n)) => PathBuf::from("results").join(format!("{}.shard-{k}-of-{n}", s.name)),
        None => PathBuf::from("results").join(&s.name),
    }
}

/// Chunks of about 1/100 of the run but at least [`CHUNK_STEPS`] instance-steps (a few
/// seconds of the CPU engine), at least 64 instances and at most [`CHUNK_RUNS`] runs (what a
/// chunk holds in memory while it runs), and at least 1/[`MAX_CHUNKS`] of the run (a
/// finished run reads every chunk at once); on a hardware GPU at least 2^18 runs, enough to
/// fill a data-centre GPU (progress is reported per dispatch there, so large chunks cost
/// only the granularity of Ctrl-C). `steps` is the plant steps of one run.
pub fn default_chunk(instances: u64, controllers: u64, steps: u64, hardware_gpu: bool) -> u64 {
    let per = controllers.max(1);
    let work = CHUNK_STEPS.div_ceil(per * steps.max(1));
    let mut c = (instances / 100)
        .max(work)
        .min(CHUNK_RUNS / per)
        .max(instances.div_ceil(MAX_CHUNKS))
        .max(64);
    if hardware_gpu {
        c = c.max((1u64 << 18).div_ceil(controllers.max(1)));
    }
    c
}

/// Instance-steps at least in a default chunk: 2^27, about 4 s of the CPU engine on 2 cores.
/// Each chunk ends in a barrier (the engine's threads wait for its last group) and a synced
/// checkpoint file; chunks of 64 instances of 0.5 s took 30 % longer end to end than one
/// chunk on a 2-core host (docs/engines.md).
pub const CHUNK_STEPS: u64 = 1 << 27;

/// Runs at most in a default chunk: what one holds in memory while it runs (about 270
/// bytes each: its metrics, as integrated and as saved), so 2^16 take some 17 MiB.
pub const CHUNK_RUNS: u64 = 1 << 16;

/// Chunks at most by default: a finished run reads them interleaved, each file open.
pub const MAX_CHUNKS: u64 = 4096;

/// Opens the engine `backend` asks for; `auto` says on stderr why it took the CPU.
pub fn open_engine(
    s: &Study,
    backend: Backend,
    adapter: Option<&str>,
    threads: usize,
) -> Result<Engine> {
    let cpu = Engine::Cpu {
        threads: super::threads(threads),
    };
    Ok(match backend {
        Backend::Cpu => cpu,
        Backend::Gpu => {
            gpu::check_supported(s)?;
            Engine::Gpu(Box::new(gpu::Gpu::open(adapter)?))
        }
        Backend::Auto => match gpu::Gpu::open(adapter) {
            Ok(g) if g.software => {
                crate::note!(
                    "auto: only a software adapter ({}) was found; using the CPU engine",
                    g.adapter
                );
                cpu
            }
            Ok(g) => match gpu::check_supported(s) {
                Ok(()) => Engine::Gpu(Box::new(g)),
                Err(e) => {
                    crate::note!("auto: {e}; using the CPU engine");
                    cpu
                }
            },
            Err(e) => {
                crate::note!("auto: {e}; using the CPU engine");
                cpu
            }
        },
    })
}

/// The command that resumes an interrupted run of `args` (without `--chunk`: the
/// checkpoint records it).
pub fn resume_command(args: &RunArgs) -> String {
    let mut again = format!(
        "mc-study run {} --resume",
        shell_path(&args.common.file.study)
    );
    again.push_str(&set_flags(&args.common.file.sets));
    if let Some(o) = args.common.out.as_ref() {
        again.push_str(&format!(" --out {}", shell_path(o)));
    }
    if let Some(sh) = args.shard.as_ref() {
        again.push_str(&format!(" --shard {}", shell_word(sh)));
    }
    if args.instances != Format::Csv {
        again.push_str(&format!(" --instances {}", args.instances.name()));
    }
    // The same engine: the chunks still to run are integrated as the saved ones were (the
    // checkpoint records it and refuses another).
    again.push_str(&engine_flags(
        args.common.backend,
        args.common.adapter.as_deref(),
    ));
    // The run was replacing an earlier results folder, which is still there.
    if args.common.force {
        again.push_str(" --force");
    }
    again
}

/// The command that resumes `args` on the engine a checkpoint records
/// ([`super::Engine::record`]: `cpu float64`, `gpu float32 <adapter>`).
pub fn resume_command_on(args: &RunArgs, record: &str) -> String {
    let mut a = args.clone();
    let mut it = record.splitn(3, ' ');
    if it.next() == Some("gpu") {
        a.common.backend = Backend::Gpu;
        a.common.adapter = it.nth(1).map(String::from);
    } else {
        a.common.backend = Backend::Cpu;
        a.common.adapter = None;
    }
    resume_command(&a)
}

/// The `--set` flags of a printed command, each quoted for the shell.
pub fn set_flags(sets: &[String]) -> String {
    sets.iter()
        .map(|x| format!(" --set {}", shell_word(x)))
        .collect()
}

/// The `--backend` (unless the default `cpu`) and `--adapter` flags of a printed command.
pub fn engine_flags(backend: Backend, adapter: Option<&str>) -> String {
    use clap::ValueEnum;
    let mut c = String::new();
    if backend != Backend::Cpu
        && let Some(v) = backend.to_possible_value()
    {
        c.push_str(&format!(" --backend {}", v.get_name()));
    }
    if let Some(a) = adapter {
        c.push_str(&format!(" --adapter {}", shell_word(a)));
    }
    c
}

/// `K/N`, `slurm`, `k8s/N` or `aws/N` → (K, N); `env` reads the environment.
pub fn parse_shard(spec: &str, env: &dyn Fn(&str) -> Option<String>) -> Result<(u64, u64)> {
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
        // `--array=0-15:2` runs tasks 0, 2, …, 14: the shard is the task's position.
        let step = match env("SLURM_ARRAY_TASK_STEP") {
            Some(v) => num("SLURM_ARRAY_TASK_STEP", &v)?,
            None => 1,
        };
        if step == 0 {
            bail!("SLURM_ARRAY_TASK_STEP is 0: expected a step of at least 1");
        }
        let off = id.checked_sub(min).with_context(|| {
            format!("SLURM_ARRAY_TASK_ID {id} is below SLURM_ARRAY_TASK_MIN {min}")
        })?;
        if off % step != 0 {
            bail!(
                "SLURM_ARRAY_TASK_ID {id} is not on the array's grid (SLURM_ARRAY_TASK_MIN {min}, SLURM_ARRAY_TASK_STEP {step})"
            );
        }
        (off / step, n)
    } else if let Some(n) = spec.strip_prefix("k8s/") {
        (
            num("JOB_COMPLETION_INDEX", &var("JOB_COMPLETION_INDEX")?)?,
            num("the shard count", n)?,
        )
    } else if let Some(n) = spec.strip_prefix("aws/") {
        // AWS Batch array jobs: the child's index, from 0; the count is the array's size,
        // which the child is not told.
        (
            num(
                "AWS_BATCH_JOB_ARRAY_INDEX",
                &var("AWS_BATCH_JOB_ARRAY_INDEX")?,
            )?,
            num("the shard count", n)?,
        )
    } else if let Some((k, n)) = spec.split_once('/') {
        (num("K", k)?, num("N", n)?)
    } else {
        bail!("--shard `{spec}`: expected K/N (e.g. 0/4), `slurm`, `k8s/N` or `aws/N`");
    };
    if n == 0 || k >= n {
        bail!("--shard: shard {k} of {n} does not exist; expected 0 <= K < N");
    }
    Ok((k, n))
}
