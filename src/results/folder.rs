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
    /// The saved state of an interrupted `mc-study search` (`<out>.partial`).
    SearchCheckpoint,
    /// The saved state of an interrupted `mc-study rare` (`<out>.partial`).
    RareCheckpoint,
}

/// Every kind.
const KINDS: [Kind; 8] = [
    Kind::Results,
    Kind::Shard,
    Kind::Stability,
    Kind::Checkpoint,
    Kind::Search,
    Kind::Rare,
    Kind::SearchCheckpoint,
    Kind::RareCheckpoint,
];

impl Kind {
    fn line(self) -> &'static str {
        match self {
            Kind::Results => "mc-study results",
            Kind::Shard => "mc-study shard",
            Kind::Stability => "mc-study stability",
            Kind::Checkpoint => "mc-study checkpoint",
            Kind::Search => "mc-study search",
            Kind::Rare => "mc-study rare",
            Kind::SearchCheckpoint => "mc-study search checkpoint",
            Kind::RareCheckpoint => "mc-study rare checkpoint",
        }
    }
}

/// Writes the marker of `kind` into `dir`.
pub fn mark(dir: &Path, kind: Kind) -> std::io::Result<()> {
    std::fs::write(dir.join(MARKER), format!("{}\n", kind.line()))
}

/// The kind of folder `dir` is, if the tool wrote it. (Before search and rare marked their
/// saved state with kinds of their own, it was marked as a run's checkpoint: such a folder
/// holds a `state.json` that names its command, and is taken as that command's.)
pub fn kind_of(dir: &Path) -> Option<Kind> {
    let text = std::fs::read_to_string(dir.join(MARKER)).ok()?;
    let first = text.lines().next()?;
    let kind = KINDS.into_iter().find(|k| k.line() == first)?;
    if kind == Kind::Checkpoint && dir.join("state.json").is_file() {
        let head = std::fs::read(dir.join("state.json")).ok()?;
        let head = String::from_utf8_lossy(&head[..head.len().min(4096)]).to_string();
        if head.contains("\"command\":\"rare\"") {
            return Some(Kind::RareCheckpoint);
        }
        return Some(Kind::SearchCheckpoint);
    }
    Some(kind)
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
    #[error(
        "{0} is where mc-study keeps its lock on this output, but it is not a lock file mc-study made (a symbolic link, a folder or special file, or a file with other contents): refusing to open or change it; move it away, or choose another --out"
    )]
    NotALock(PathBuf),
    #[error("cannot write {0}: {1}")]
    Io(PathBuf, std::io::Error),
}

/// What a folder of kind `k` is, in words ("a run's checkpoint", ...).
pub fn describe(k: Kind) -> &'static str {
    match k {
        Kind::Results => "a results folder",
        Kind::Shard => "a shard's results folder",
        Kind::Stability => "a stability folder",
        Kind::Checkpoint => "a run's checkpoint",
        Kind::Search => "a worst-case search folder",
        Kind::Rare => "a failure-probability folder",
        Kind::SearchCheckpoint => "the saved state of an interrupted `mc-study search`",
        Kind::RareCheckpoint => "the saved state of an interrupted `mc-study rare`",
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
/// dropped. The lock file is opened without following a symbolic link (`O_NOFOLLOW`), and
/// one that is not a regular file, or that holds anything but a PID, is refused and left
/// as it is: the tool never truncates a file it did not create.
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
            let mut f = open_lock_file(&path)?;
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
            // Ours or a dead mc-study's: empty, or a PID (checked under the lock).
            let mut old = String::new();
            let ours = f.read_to_string(&mut old).is_ok()
                && old.len() <= 20
                && old.trim().chars().all(|c| c.is_ascii_digit());
            if !ours {
                return Err(FolderError::NotALock(path.clone()));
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

/// Opens (or creates) the lock file at `path` for reading and writing, never through a
/// symbolic link, and only if it is a regular file.
fn open_lock_file(path: &Path) -> Result<File, FolderError> {
    let mut o = std::fs::OpenOptions::new();
    o.read(true).write(true).create(true).truncate(false);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        // O_NONBLOCK: a FIFO planted at the path must not block the open.
        o.custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK | libc::O_CLOEXEC);
    }
    let f = match o.open(path) {
        Ok(f) => f,
        Err(e) if e.raw_os_error() == Some(libc::ELOOP) => {
            return Err(FolderError::NotALock(path.to_path_buf()));
        }
        Err(e) => return Err(FolderError::Io(path.to_path_buf(), e)),
    };
    match f.metadata() {
        Ok(m) if m.is_file() => Ok(f),
        Ok(_) => Err(FolderError::NotALock(path.to_path_buf())),
        Err(e) => Err(FolderError::Io(path.to_path_buf(), e)),
    }
}

#[cfg(unix)]
fn same_file(f: &File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (f.metadata(), std::fs::symlink_metadata(path)) {
        (Ok(a), Ok(b)) => a.ino() == b.ino() && a.dev() == b.dev(),
        _ => false,
    }
}

#[cfg(not(unix))]
fn same_file(_: &File, path: &Path) -> bool {
    path.exists()
}

/// Removes the temporary folders a killed mc-study process left in `parent`: each entry
/// named `<prefix><pid>` for one of `prefixes` that is a folder (not a link) and whose
/// process is no longer running. The caller holds the lock of the output they belong to.
pub fn remove_stale(parent: &Path, prefixes: &[String]) {
    let Ok(entries) = std::fs::read_dir(parent) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        let Some(pid) = prefixes
            .iter()
            .find_map(|p| name.strip_prefix(p.as_str()))
            .and_then(|rest| rest.parse::<u32>().ok())
        else {
            continue;
        };
        let is_dir = std::fs::symlink_metadata(e.path()).is_ok_and(|m| m.is_dir());
        if is_dir && pid != std::process::id() && !alive(pid) {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

/// Whether process `pid` is running (or may be: only "no such process" says it is not).
fn alive(pid: u32) -> bool {
    #[cfg(unix)]
    {
        let Ok(p) = libc::pid_t::try_from(pid) else {
            return true;
        };
        // SAFETY: signal 0 only checks that the process exists.
        let r = unsafe { libc::kill(p, 0) };
        r == 0 || std::io::Error::last_os_error().raw_os_error() != Some(libc::ESRCH)
    }
    #[cfg(not(unix))]
    {
        let _ = pid;
        true
    }
}
