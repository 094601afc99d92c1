//! Checkpoints of a running study: `<out>.partial/` holds the resolved study and one
//! `chunk-NNNNNN.csv` per finished chunk of instances, each written to a temporary file
//! and renamed into place, so a crash, Ctrl-C or SIGKILL at any moment leaves only whole
//! chunks. `run --resume` continues from them; the finished run assembles the chunks and
//! removes the folder. The instances are dealt to the chunks round-robin ([`deal`]), so
//! each chunk is a sample of the whole study.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::model::Metrics;
use crate::results::read::LoadError;
use crate::results::rows::Tables;
use crate::results::write::write_instances;
use crate::study::Study;
use crate::study::jobs::Instances;

/// The chunks of a run: `instances` dealt round-robin into ⌈len/size⌉ chunks of at most
/// `size`, chunk `c` holding positions `c, c + n, c + 2n, …`. Each chunk is then a sample of
/// the whole study (one sample of every cell where there are at least as many samples per
/// cell as chunks) rather than its next few cells, so the progress line's rate and ETA and
/// the aggregates of an interrupted run describe the whole study: runs that diverge stop
/// early, and the cells where they do are not all at the end. The finished run reads the
/// chunks back interleaved, in instance order ([`Partial::runs`]).
pub fn deal(instances: Instances, size: u64) -> Vec<Instances> {
    let n = instances.len.div_ceil(size.max(1)).max(1);
    (0..n).map(|c| instances.every(c, n)).collect()
}

/// Why a checkpoint folder cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ChunkError {
    #[error(
        "an interrupted run of this study is at {0}: pass --resume to continue it, or --force to start over"
    )]
    Exists(PathBuf),
    #[error("--resume: nothing to resume, {0} does not exist")]
    Nothing(PathBuf),
    #[error(
        "--resume: {0} holds a run of a different study (its study.toml differs from this study file with these --set values); pass --force to start over"
    )]
    Differs(PathBuf),
    #[error(
        "--resume: {dir} was checkpointed in chunks of {recorded} instances, not {given}: resume without --chunk (or with --chunk {recorded})"
    )]
    ChunkDiffers {
        dir: PathBuf,
        recorded: u64,
        given: u64,
    },
    #[error(
        "--resume: {0} is not a valid chunk size record (a positive integer); pass --force to start over"
    )]
    BadChunk(PathBuf),
    #[error("--resume: cannot read the checkpoint's {path} ({cause}); pass --force to start over")]
    Read {
        path: PathBuf,
        cause: std::io::Error,
    },
    #[error(
        "--resume: {0} was changed after mc-study saved it (its CRC-32 is not the one saved beside it); pass --force to start over"
    )]
    Changed(PathBuf),
    #[error("cannot write the checkpoint {path}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(transparent)]
    Load(#[from] LoadError),
    #[error(
        "{0} is where this run's checkpoint goes, but it is not a checkpoint mc-study wrote (a link, or a folder without a run checkpoint's .mc-study marker): refusing to use or delete it; move it away or choose another --out"
    )]
    NotOurs(PathBuf),
    #[error(
        "{dir} is {what}, not a run's checkpoint: refusing to use or delete it, with --force or not; resume that command with its --resume, or give this run another --out"
    )]
    OtherKind { dir: PathBuf, what: &'static str },
    #[error(
        "--resume: {dir} was integrated on {recorded}, and this command opened {given}: one results folder never mixes engines (their precision differs); resume it with:\n  {command}"
    )]
    EngineDiffers {
        dir: PathBuf,
        recorded: String,
        given: String,
        command: String,
    },
    #[error(
        "--resume: {0} does not record the engine that wrote it (an older mc-study did not); pass --force to start over"
    )]
    NoEngine(PathBuf),
    #[error(
        "--resume: {0} is not an engine record mc-study writes (`cpu float64`, or `gpu float32 <adapter>`): it was edited; pass --force to start over"
    )]
    BadEngine(PathBuf),
}

/// The engine an engine record ([`super::Engine::record`]) names, in words; `None` for text
/// that is not a record mc-study writes.
pub fn engine_words(record: &str) -> Option<String> {
    if record == "cpu float64" {
        return Some("the CPU engine (float64)".into());
    }
    let adapter = record.strip_prefix("gpu float32 ")?;
    (!adapter.is_empty() && !adapter.contains(['\n', '\r']))
        .then(|| format!("the GPU engine (float32) on {adapter}"))
}

/// Where the checkpoint of the run writing `out` lives: `<out>.partial`.
pub fn partial_dir(out: &Path) -> PathBuf {
    let name = out
        .file_name()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| "results".into());
    out.with_file_name(format!("{name}.partial"))
}

/// The checkpoint folder of one run.
pub struct Partial {
    pub dir: PathBuf,
    /// Instances per chunk: as given or defaulted on a fresh start, as recorded in the
    /// folder (`chunk.txt`) on `--resume`, so a resumed run cuts the study the same way
    /// whatever its backend or arguments.
    pub chunk: u64,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ChunkError + '_ {
    move |source| ChunkError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ChunkError> {
    write_atomic_with(path, |f| f.write_all(bytes))
}

/// Writes what `fill` writes to `path` through a temporary file and a rename.
fn write_atomic_with(
    path: &Path,
    fill: impl FnOnce(&mut std::io::BufWriter<&std::fs::File>) -> std::io::Result<()>,
) -> Result<(), ChunkError> {
    let tmp = path.with_extension("tmp");
    let written = (|| {
        let f = std::fs::File::create(&tmp).map_err(io(&tmp))?;
        let mut w = std::io::BufWriter::new(&f);
        fill(&mut w).and_then(|_| w.flush()).map_err(io(&tmp))?;
        drop(w);
        f.sync_all().map_err(io(&tmp))?;
        std::fs::rename(&tmp, path).map_err(io(path))
    })();
    if written.is_err() {
        // A full disk must not leave a stray (often empty) temporary file behind.
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

impl Partial {
    /// Opens (or, with `force` or on a fresh start, creates) the checkpoint of `out`;
    /// `chunk` is `--chunk` if given, `default_chunk` the size to use otherwise; `engine` is
    /// [`super::Engine::record`] of the engine this run opened, and `resume_with(record)`
    /// the command that resumes on the engine a checkpoint records.
    #[allow(clippy::too_many_arguments)]
    pub fn open(
        out: &Path,
        study: &Study,
        resume: bool,
        force: bool,
        chunk: Option<u64>,
        default_chunk: u64,
        engine: &str,
        resume_with: &dyn Fn(&str) -> String,
    ) -> Result<Partial, ChunkError> {
        use crate::results::folder::{Kind, describe, kind_of};
        let dir = partial_dir(out);
        if std::fs::symlink_metadata(&dir).is_ok() {
            // Only a checkpoint the tool wrote is resumed or replaced (`results/foo.partial`
            // could be another study's results folder, a search's saved state, or a user's).
            match kind_of(&dir) {
                Some(Kind::Checkpoint)
                    if !std::fs::symlink_metadata(&dir)
                        .is_ok_and(|m| m.file_type().is_symlink()) => {}
                Some(k @ (Kind::SearchCheckpoint | Kind::RareCheckpoint)) => {
                    return Err(ChunkError::OtherKind {
                        dir,
                        what: describe(k),
                    });
                }
                _ => return Err(ChunkError::NotOurs(dir)),
            }
            if force && !resume {
                std::fs::remove_dir_all(&dir).map_err(io(&dir))?;
            } else if resume {
                // A chunk half-written when its process was killed (this one holds the lock).
                if let Ok(entries) = std::fs::read_dir(&dir) {
                    for e in entries.flatten() {
                        if e.file_name().to_string_lossy().ends_with(".tmp") {
                            let _ = std::fs::remove_file(e.path());
                        }
                    }
                }
                let read = |p: &Path| {
                    crate::results::folder::read_regular(p, 1 << 26).map_err(|source| {
                        ChunkError::Read {
                            path: p.to_path_buf(),
                            cause: source,
                        }
                    })
                };
                let recorded = read(&dir.join("study.toml"))?;
                if recorded != study.resolved {
                    return Err(ChunkError::Differs(dir));
                }
                let rec = dir.join("chunk.txt");
                let text = read(&rec)?;
                let recorded = text
                    .trim()
                    .parse::<u64>()
                    .ok()
                    .filter(|&n| n > 0)
                    .ok_or_else(|| ChunkError::BadChunk(rec.clone()))?;
                if let Some(given) = chunk.filter(|&g| g != recorded) {
                    return Err(ChunkError::ChunkDiffers {
                        dir,
                        recorded,
                        given,
                    });
                }
                let rec = dir.join("engine.txt");
                if std::fs::symlink_metadata(&rec).is_err() {
                    return Err(ChunkError::NoEngine(dir));
                }
                let text = read(&rec)?;
                let was = text.strip_suffix('\n').unwrap_or(&text);
                let Some(was_words) = engine_words(was) else {
                    return Err(ChunkError::BadEngine(rec));
                };
                if was != engine {
                    return Err(ChunkError::EngineDiffers {
                        recorded: was_words,
                        given: engine_words(engine).unwrap_or_else(|| engine.to_string()),
                        command: resume_with(was),
                        dir,
                    });
                }
                return Ok(Partial {
                    dir,
                    chunk: recorded,
                });
            } else {
                return Err(ChunkError::Exists(dir));
            }
        } else if resume {
            return Err(ChunkError::Nothing(dir));
        }
        let chunk = chunk.unwrap_or(default_chunk).max(1);
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        crate::results::folder::mark(&dir, crate::results::folder::Kind::Checkpoint)
            .map_err(io(&dir))?;
        write_atomic(&dir.join("study.toml"), study.resolved.as_bytes())?;
        write_atomic(&dir.join("chunk.txt"), format!("{chunk}\n").as_bytes())?;
        write_atomic(&dir.join("engine.txt"), format!("{engine}\n").as_bytes())?;
        Ok(Partial { dir, chunk })
    }

    fn chunk(&self, c: usize) -> PathBuf {
        self.dir.join(format!("chunk-{c:06}.csv"))
    }

    /// The CRC-32 of chunk `c`, written (as 8 hex digits) before the chunk itself is
    /// renamed into place, so a saved chunk always has one.
    fn chunk_crc(&self, c: usize) -> PathBuf {
        self.dir.join(format!("chunk-{c:06}.crc"))
    }

    /// Why the saved chunks `saved` are not as this checkpoint wrote them (a value edited,
    /// a bit flipped), if they are not: each one's CRC-32 against the one saved beside it.
    pub fn check_sums(&self, saved: &[bool]) -> Result<(), ChunkError> {
        for (c, _) in saved.iter().enumerate().filter(|(_, s)| **s) {
            let (path, rec) = (self.chunk(c), self.chunk_crc(c));
            let read = |p: &Path| ChunkError::Read {
                path: p.to_path_buf(),
                cause: std::io::Error::other("missing, not a regular file, or not 8 hex digits"),
            };
            let want = crate::results::folder::read_regular(&rec, 64)
                .ok()
                .and_then(|t| u32::from_str_radix(t.trim(), 16).ok())
                .ok_or_else(|| read(&rec))?;
            let got =
                crate::results::write::file_crc32(&path).map_err(|cause| ChunkError::Read {
                    path: path.clone(),
                    cause,
                })?;
            if got != want {
                return Err(ChunkError::Changed(path));
            }
        }
        Ok(())
    }

    /// Whether any chunk is saved.
    pub fn any_saved(&self) -> bool {
        std::fs::read_dir(&self.dir).is_ok_and(|d| {
            d.flatten().any(|e| {
                let n = e.file_name().to_string_lossy().to_string();
                n.starts_with("chunk-0") && n.ends_with(".csv")
            })
        })
    }

    pub fn done(&self, c: usize) -> bool {
        self.chunk(c).is_file()
    }

    /// Saves chunk `c`: the rows of `instances` with their runs.
    pub fn write(
        &self,
        c: usize,
        study: &Study,
        instances: &[u64],
        metrics: &[Metrics],
    ) -> Result<(), ChunkError> {
        let mut bytes = Vec::new();
        write_instances(study, instances, metrics, &mut bytes).map_err(io(&self.chunk(c)))?;
        write_atomic(
            &self.chunk_crc(c),
            format!("{:08x}\n", crc32fast::hash(&bytes)).as_bytes(),
        )?;
        write_atomic(&self.chunk(c), &bytes)
    }

    /// Every chunk's runs, read back in the order of `instances`, which the chunks were
    /// dealt from (a missing chunk is an error when read).
    pub fn runs<'a>(&self, study: &'a Study, instances: Instances, n_chunks: usize) -> Tables<'a> {
        let paths = (0..n_chunks).map(|c| self.chunk(c)).collect();
        Tables::interleaved(study, instances, paths)
    }

    /// The runs of the chunks that are saved (any subset, after an interruption), chunk
    /// after chunk.
    pub fn saved_runs<'a>(&self, study: &'a Study, chunks: &[Instances]) -> Tables<'a> {
        Tables {
            study,
            parts: chunks
                .iter()
                .enumerate()
                .filter(|(c, _)| self.done(*c))
                .map(|(c, inst)| (self.chunk(c), *inst))
                .collect(),
            interleaved: false,
        }
    }

    /// Writes `summary.json` (the aggregates of the finished chunks) into the checkpoint.
    pub fn write_summary(&self, v: &serde_json::Value) -> Result<(), ChunkError> {
        let text = serde_json::to_string_pretty(v).map_err(|e| io(&self.dir)(e.into()))?;
        write_atomic(&self.dir.join("summary.json"), text.as_bytes())
    }

    pub fn remove(self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}
