//! Unpacking each FMU once, into a cache keyed by the SHA-256 of its
//! archive ([`crate::OpenOptions::unpack_cache`]).
//!
//! A private temporary directory per open costs an extraction every time
//! and, when the process is killed or crashes (an FMU's segfault is enough),
//! stays behind with the FMU's library in it. In the cache:
//!
//! * `<root>/<sha256>/` is a complete unpacked archive: it is built in a
//!   hidden `<root>/.tmp-<pid>-<random>/` and renamed into place, so it never
//!   exists half-written, and two processes unpacking the same FMU at once
//!   both end up using one directory.
//! * The archive is read into memory once, hashed, and unpacked from those
//!   very bytes, so the key always matches what was unpacked.
//! * Every open holds a shared advisory lock on `<root>/<sha256>.lock` for
//!   as long as the [`crate::Fmu`] or one of its instances lives;
//!   [`clean`] takes the exclusive lock and removes only what is not in use.
//! * A `.tmp-<pid>-*` directory whose process is gone (killed mid-unpack) is
//!   removed by the next unpack or clean.
//!
//! The unpacked files are shared: an FMU that writes into its own
//! `resources/` writes there for every later run of the same archive.

use std::fs::{self, File, OpenOptions as FsOpenOptions};
use std::io::{self, Cursor};
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::archive::{self, OpenOptions};
use crate::error::Fmi2Error;

/// Where an opened FMU's files are.
#[derive(Debug)]
pub(crate) enum UnpackedDir {
    /// A private temporary directory, removed on drop.
    Temp(tempfile::TempDir),
    /// A cache entry, in use while the shared lock is held.
    Cached { path: PathBuf, _lock: File },
}

impl UnpackedDir {
    pub fn path(&self) -> &Path {
        match self {
            UnpackedDir::Temp(t) => t.path(),
            UnpackedDir::Cached { path, .. } => path,
        }
    }
}

fn io_err(path: &Path) -> impl FnOnce(io::Error) -> Fmi2Error + '_ {
    move |source| Fmi2Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Lower-case hex SHA-256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// SHA-256 (hex) of the file at `path`, which must be a regular file.
pub fn sha256_file(path: &Path) -> Result<String, Fmi2Error> {
    archive::check_regular(path)?;
    let mut file = File::open(path).map_err(io_err(path))?;
    let mut h = Sha256::new();
    io::copy(&mut file, &mut h).map_err(io_err(path))?;
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

/// Unpack `archive` into the cache at `root` (or reuse its entry) and hold
/// it in use.
pub(crate) fn unpack_cached(
    archive: &Path,
    root: &Path,
    options: &OpenOptions,
) -> Result<(UnpackedDir, String), Fmi2Error> {
    let meta = archive::check_regular(archive)?;
    if meta.len() > options.max_unpacked_bytes {
        return Err(Fmi2Error::TooLarge {
            entry: archive.display().to_string(),
            size: meta.len(),
            limit: options.max_unpacked_bytes,
        });
    }
    let bytes = fs::read(archive).map_err(io_err(archive))?;
    let sha = sha256_hex(&bytes);
    fs::create_dir_all(root).map_err(io_err(root))?;
    let lock_path = root.join(format!("{sha}.lock"));
    let lock = FsOpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&lock_path)
        .map_err(io_err(&lock_path))?;
    lock.lock_shared().map_err(io_err(&lock_path))?;
    let dir = root.join(&sha);
    if !dir.is_dir() {
        sweep_stale(root);
        let tmp = tempfile::Builder::new()
            .prefix(&format!(".tmp-{}-", std::process::id()))
            .tempdir_in(root)
            .map_err(io_err(root))?;
        let mut zip = archive::zip_of(archive, Cursor::new(&bytes[..]))?;
        archive::unpack_zip(&mut zip, tmp.path(), options)?;
        let built = tmp.keep();
        if let Err(e) = fs::rename(&built, &dir) {
            let _ = fs::remove_dir_all(&built);
            // Another process finished the same unpack first: use its copy.
            if !dir.is_dir() {
                return Err(io_err(&dir)(e));
            }
        }
    }
    Ok((
        UnpackedDir::Cached {
            path: dir,
            _lock: lock,
        },
        sha,
    ))
}

/// Whether process `pid` is alive (Linux: `/proc/<pid>` exists).
fn alive(pid: &str) -> bool {
    Path::new("/proc").join(pid).exists()
}

/// Remove `.tmp-<pid>-*` directories of processes that are gone.
fn sweep_stale(root: &Path) -> Vec<PathBuf> {
    let mut removed = Vec::new();
    let Ok(entries) = fs::read_dir(root) else {
        return removed;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(rest) = name.strip_prefix(".tmp-") else {
            continue;
        };
        let pid = rest.split('-').next().unwrap_or("");
        if !pid.is_empty() && !alive(pid) && fs::remove_dir_all(e.path()).is_ok() {
            removed.push(e.path());
        }
    }
    removed
}

/// What [`clean`] did.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct CleanReport {
    /// Unpacked archives (and stale partial unpacks) removed.
    pub removed: Vec<PathBuf>,
    /// Bytes they held.
    pub bytes: u64,
    /// Entries kept because a process is using them.
    pub in_use: Vec<PathBuf>,
}

fn dir_size(path: &Path) -> u64 {
    let Ok(meta) = fs::symlink_metadata(path) else {
        return 0;
    };
    if !meta.is_dir() {
        return meta.len();
    }
    fs::read_dir(path)
        .map(|rd| rd.flatten().map(|e| dir_size(&e.path())).sum())
        .unwrap_or(0)
}

/// Remove every unpacked archive of the cache at `root` that no process is
/// using, and stale partial unpacks. A missing cache is empty.
pub fn clean(root: &Path) -> Result<CleanReport, Fmi2Error> {
    let mut report = CleanReport::default();
    let entries = match fs::read_dir(root) {
        Ok(e) => e,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(report),
        Err(e) => return Err(io_err(root)(e)),
    };
    for stale in sweep_stale(root) {
        report.removed.push(stale);
    }
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let path = e.path();
        if name.starts_with('.') || !path.is_dir() {
            continue;
        }
        // The lock files stay (empty): removing one while another process
        // is about to lock it would let two processes disagree on the lock.
        let lock_path = root.join(format!("{name}.lock"));
        let lock = FsOpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&lock_path)
            .map_err(io_err(&lock_path))?;
        match lock.try_lock() {
            Ok(()) => {
                let size = dir_size(&path);
                fs::remove_dir_all(&path).map_err(io_err(&path))?;
                report.bytes += size;
                report.removed.push(path);
            }
            Err(fs::TryLockError::WouldBlock) => report.in_use.push(path),
            Err(fs::TryLockError::Error(e)) => return Err(io_err(&lock_path)(e)),
        }
    }
    Ok(report)
}
