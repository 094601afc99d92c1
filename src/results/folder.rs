//! What the tool may replace or delete, and who may write it: every folder mc-study writes
//! (a results folder, a shard's, a stability folder, a run's checkpoint) carries a marker
//! file, [`MARKER`], naming its kind; `--force` replaces only a folder with that marker,
//! never anything else (a user's own folder, a study file). A [`Lock`] on an output folder
//! keeps a second process from writing it at the same time.

use std::fs::File;
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

/// The marker file in every folder the tool writes.
pub const MARKER: &str = ".mc-study";

/// The kinds of folder the tool writes (the marker's first line).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Results,
    Shard,
    Stability,
    Checkpoint,
    /// `mc-study search`'s folder.
    Search,
    /// `mc-study rare`'s folder.
    Rare,
}

impl Kind {
    fn line(self) -> &'static str {
        match self {
            Kind::Results => "mc-study results",
            Kind::Shard => "mc-study shard",
            Kind::Stability => "mc-study stability",
            Kind::Checkpoint => "mc-study checkpoint",
            Kind::Search => "mc-study search",
            Kind::Rare => "mc-study rare",
        }
    }
}

/// Writes the marker of `kind` into `dir`.
pub fn mark(dir: &Path, kind: Kind) -> std::io::Result<()> {
    std::fs::write(dir.join(MARKER), format!("{}\n", kind.line()))
}

/// The kind of folder `dir` is, if the tool wrote it.
pub fn kind_of(dir: &Path) -> Option<Kind> {
    let text = std::fs::read_to_string(dir.join(MARKER)).ok()?;
    let first = text.lines().next()?;
    [
        Kind::Results,
        Kind::Shard,
        Kind::Stability,
        Kind::Checkpoint,
        Kind::Search,
        Kind::Rare,
    ]
    .into_iter()
    .find(|k| k.line() == first)
}

/// Why `out` may not be written.
#[derive(Debug, thiserror::Error)]
pub enum FolderError {
    #[error("{0} exists; pass --force to replace it")]
    Exists(PathBuf),
    #[error(
        "{0} exists and is not a folder mc-study wrote (it has no {MARKER} marker): refusing to replace it, with --force or not; choose another --out (or delete it yourself if it is an old mc-study folder)"
    )]
    NotOurs(PathBuf),
    #[error("{0} is a {1}, not a folder: refusing to replace it; choose another --out")]
    NotAFolder(PathBuf, &'static str),
    #[error("{path} is {found}, not {wanted}: refusing to replace it; choose another --out")]
    OtherKind {
        path: PathBuf,
        found: &'static str,
        wanted: &'static str,
    },
    #[error("`{0}` does not name a folder to write (it must end in a folder name)")]
    NoName(PathBuf),
    #[error(
        "another mc-study process ({holder}) is writing {path}: wait for it to finish or stop it"
    )]
    Locked { path: PathBuf, holder: String },
    #[error("cannot write {0}: {1}")]
    Io(PathBuf, std::io::Error),
}

fn describe(k: Kind) -> &'static str {
    match k {
        Kind::Results => "a results folder",
        Kind::Shard => "a shard's results folder",
        Kind::Stability => "a stability folder",
        Kind::Checkpoint => "a run's checkpoint",
        Kind::Search => "a worst-case search folder",
        Kind::Rare => "a failure-probability folder",
    }
}

/// Checks that `out` may be written as a folder of one of `kinds`: it does not exist, or
/// `force` is given and it is a folder the tool wrote of one of those kinds.
pub fn check_replace(out: &Path, force: bool, kinds: &[Kind]) -> Result<(), FolderError> {
    match out.file_name().map(|n| n.to_string_lossy().to_string()) {
        Some(n) if n != "." && n != ".." => {}
        _ => return Err(FolderError::NoName(out.to_path_buf())),
    }
    let Ok(meta) = std::fs::symlink_metadata(out) else {
        return Ok(());
    };
    if !meta.is_dir() {
        let what = if meta.is_file() {
            "file"
        } else if meta.file_type().is_symlink() {
            "symbolic link"
        } else {
            "special file"
        };
        return Err(FolderError::NotAFolder(out.to_path_buf(), what));
    }
    match kind_of(out) {
        None => Err(FolderError::NotOurs(out.to_path_buf())),
        Some(k) if !kinds.contains(&k) => Err(FolderError::OtherKind {
            path: out.to_path_buf(),
            found: describe(k),
            wanted: describe(kinds[0]),
        }),
        Some(_) if !force => Err(FolderError::Exists(out.to_path_buf())),
        Some(_) => Ok(()),
    }
}

/// An exclusive lock on an output folder for as long as it lives: an advisory file lock
/// (`flock`) on the hidden sibling `.<name>.lock`, which holds the owner's PID. The
/// operating system releases it when the process ends, however it ends, so a lock left by
/// a killed process is never in the way; the file itself is removed when the lock is
/// dropped.
pub struct Lock {
    path: PathBuf,
    _file: File,
}

impl Lock {
    /// Takes the lock of `out`, or says which process holds it.
    pub fn take(out: &Path) -> Result<Lock, FolderError> {
        let parent = out
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let name = out
            .file_name()
            .ok_or_else(|| FolderError::NoName(out.to_path_buf()))?
            .to_string_lossy()
            .to_string();
        std::fs::create_dir_all(parent).map_err(|e| FolderError::Io(parent.to_path_buf(), e))?;
        let path = parent.join(format!(".{name}.lock"));
        let io = |e| FolderError::Io(path.clone(), e);
        loop {
            let mut f = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .map_err(io)?;
            match f.try_lock() {
                Ok(()) => {}
                Err(std::fs::TryLockError::WouldBlock) => {
                    let mut pid = String::new();
                    let _ = f.read_to_string(&mut pid);
                    let pid = pid.trim();
                    return Err(FolderError::Locked {
                        path: out.to_path_buf(),
                        holder: if pid.is_empty() {
                            "PID unknown".into()
                        } else {
                            format!("PID {pid}")
                        },
                    });
                }
                Err(std::fs::TryLockError::Error(e)) => return Err(io(e)),
            }
            // The holder before us may have removed the file between our open and our
            // lock: then we hold a lock on a file no one else will open; take it again.
            if !same_file(&f, &path) {
                continue;
            }
            f.set_len(0).map_err(io)?;
            f.rewind().map_err(io)?;
            write!(f, "{}", std::process::id()).map_err(io)?;
            f.flush().map_err(io)?;
            return Ok(Lock { path, _file: f });
        }
    }
}

impl Drop for Lock {
    fn drop(&mut self) {
        // Removed while still held, so whoever opens the path next makes a new file.
        let _ = std::fs::remove_file(&self.path);
    }
}

#[cfg(unix)]
fn same_file(f: &File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (f.metadata(), std::fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.ino() == b.ino() && a.dev() == b.dev(),
        _ => false,
    }
}

#[cfg(not(unix))]
fn same_file(_: &File, path: &Path) -> bool {
    path.exists()
}
