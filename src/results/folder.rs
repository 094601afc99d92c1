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
    /// `mc-study margin`'s folder.
    Margin,
    /// The saved state of an interrupted `mc-study margin` (`<out>.partial`).
    MarginCheckpoint,
    /// `mc-study compare`'s folder.
    Compare,
    /// `mc-study tune`'s folder.
    Tune,
    /// The saved state of an interrupted `mc-study tune` (`<out>.partial`).
    TuneCheckpoint,
}

/// Every kind.
const KINDS: [Kind; 13] = [
    Kind::Results,
    Kind::Shard,
    Kind::Stability,
    Kind::Checkpoint,
    Kind::Search,
    Kind::Rare,
    Kind::SearchCheckpoint,
    Kind::RareCheckpoint,
    Kind::Margin,
    Kind::MarginCheckpoint,
    Kind::Compare,
    Kind::Tune,
    Kind::TuneCheckpoint,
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
            Kind::Margin => "mc-study margin",
            Kind::MarginCheckpoint => "mc-study margin checkpoint",
            Kind::Compare => "mc-study compare",
            Kind::Tune => "mc-study tune",
            Kind::TuneCheckpoint => "mc-study tune checkpoint",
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
    let text = read_regular(&dir.join(MARKER), 4096).ok()?;
    let first = text.lines().next()?;
    let kind = KINDS.into_iter().find(|k| k.line() == first)?;
    if kind == Kind::Checkpoint && dir.join("state.json").is_file() {
        let mut head = Vec::new();
        open_regular(&dir.join("state.json"))
            .ok()?
            .take(4096)
            .read_to_end(&mut head)
            .ok()?;
        let head = String::from_utf8_lossy(&head).to_string();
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
        Kind::Margin => "a margin folder",
        Kind::MarginCheckpoint => "the saved state of an interrupted `mc-study margin`",
        Kind::Compare => "a comparison folder",
        Kind::Tune => "a tuning folder",
        Kind::TuneCheckpoint => "the saved state of an interrupted `mc-study tune`",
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
        Err(e)
            if matches!(
                e.raw_os_error(),
                Some(libc::ELOOP | libc::EISDIR | libc::ENXIO)
            ) =>
        {
            return Err(FolderError::NotALock(path.to_path_buf()));
        }
        Err(e) => return Err(FolderError::Io(path.to_path_buf(), e)),
    };
    #[cfg(unix)]
    let single = |m: &std::fs::Metadata| std::os::unix::fs::MetadataExt::nlink(m) == 1;
    #[cfg(not(unix))]
    let single = |_: &std::fs::Metadata| true;
    match f.metadata() {
        // A hard link to a file elsewhere would be written through.
        Ok(m) if m.is_file() && single(&m) => Ok(f),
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
/// named `<prefix><pid>` for one of `prefixes` that is a folder (not a link) the tool
/// marked ([`MARKER`]), or that holds only charts (`.png`, `.svg`: a report's old charts),
/// and whose process is no longer running. The caller holds the lock of the output they
/// belong to.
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
        let ours = || {
            kind_of(&e.path()).is_some()
                || std::fs::read_dir(e.path()).is_ok_and(|d| {
                    d.flatten().all(|f| {
                        let n = f.file_name().to_string_lossy().to_string();
                        f.file_type().is_ok_and(|t| t.is_file())
                            && (n.ends_with(".png") || n.ends_with(".svg"))
                    })
                })
        };
        if is_dir && pid != std::process::id() && !alive(pid) && ours() {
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

/// Opens a file the tool saved, to read it back: only a regular file (a FIFO would block
/// the read for ever, a device such as `/dev/zero` never end), following a link only to a
/// regular file.
pub fn open_regular(path: &Path) -> std::io::Result<File> {
    let mut o = std::fs::OpenOptions::new();
    o.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        o.custom_flags(libc::O_NONBLOCK | libc::O_CLOEXEC);
    }
    let f = o.open(path)?;
    if !f.metadata()?.is_file() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "not a regular file (a folder, FIFO or device): not a file mc-study wrote",
        ));
    }
    Ok(f)
}

/// The text of a file the tool saved ([`open_regular`]), at most `max` bytes.
pub fn read_regular(path: &Path, max: u64) -> std::io::Result<String> {
    let f = open_regular(path)?;
    let len = f.metadata()?.len();
    if len > max {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("{len} bytes, more than the {max} mc-study writes there"),
        ));
    }
    let mut text = String::new();
    f.take(max + 1).read_to_string(&mut text)?;
    Ok(text)
}

/// `out` as the folder it names: `.` components dropped (`foo/.` is `foo`), refused where
/// it names no folder to write (`.`, `..`, `foo/..`, `/`).
pub fn normalize_out(out: &Path) -> Result<PathBuf, FolderError> {
    use std::path::Component;
    let mut p = PathBuf::new();
    for c in out.components() {
        if c != Component::CurDir {
            p.push(c);
        }
    }
    match p.components().next_back() {
        Some(Component::Normal(_)) => Ok(p),
        _ => Err(FolderError::NoName(out.to_path_buf())),
    }
}
