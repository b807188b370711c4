//! Unpacking each FMU once, into a cache keyed by the SHA-256 of its
//! archive ([`crate::OpenOptions::unpack_cache`]).
//!
//! A private temporary directory per open costs an extraction every time
//! and, when the process is killed or crashes (an FMU's segfault is enough),
//! stays behind with the FMU's library in it. The cache's layout, under
//! its `<root>`, is all it ever writes and all [`clean`] ever removes:
//!
//! * `<sha256>/` (64 lower-case hex digits) is a complete unpacked
//!   archive, with its manifest [`MANIFEST`] (every file's path, size and
//!   SHA-256) written last: it is built in a hidden `.tmp-<pid>-XXXXXX/`
//!   and renamed into place, so it never exists half-written, and two
//!   processes unpacking the same FMU at once both end up using one
//!   directory.
//! * `<sha256>.lock`: every open holds a shared advisory lock on it for as
//!   long as the [`crate::Fmu`] or one of its instances lives; [`clean`]
//!   takes the exclusive lock and removes only what is not in use.
//! * `.tmp-<pid>-XXXXXX/` whose process is gone (killed mid-unpack) is
//!   removed by the next unpack or clean.
//!
//! The archive is read into memory once, hashed, and unpacked from those
//! very bytes, so the key always matches what was unpacked. An entry is
//! verified against its manifest before every reuse (a few milliseconds
//! per megabyte): a truncated library would crash the process with
//! SIGBUS, a replaced one would run other code under the FMU's identity. A
//! damaged entry (a file missing, of another size or content, no manifest)
//! is reported in one warning, removed and unpacked again.
//!
//! The unpacked files are shared: an FMU that changes a file in its own
//! `resources/` makes the entry fail verification, and the next run of the
//! same archive gets a fresh copy.

use std::fs::{self, File, OpenOptions as FsOpenOptions};
use std::io::{self, Cursor, Write};
use std::os::unix::ffi::{OsStrExt, OsStringExt};
use std::path::{Component, Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::archive::{self, OpenOptions};
use crate::error::Fmi2Error;

/// The manifest in every entry: what was unpacked, checked before reuse.
pub const MANIFEST: &str = ".tclrl-manifest";

/// The manifest's first line (its format's version).
const MANIFEST_HEADER: &str = "tclrl unpack manifest 1";

/// A manifest larger than this is not one of ours (100 000 entries of
/// long names fit).
const MAX_MANIFEST_BYTES: u64 = 64 << 20;

/// Random characters in a temporary directory's name.
const TEMP_SUFFIX_LEN: usize = 6;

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
    hex(&Sha256::digest(bytes))
}

/// SHA-256 (hex) of the file at `path`, which must be a regular file.
pub fn sha256_file(path: &Path) -> Result<String, Fmi2Error> {
    archive::check_regular(path)?;
    let mut file = File::open(path).map_err(io_err(path))?;
    let mut h = Sha256::new();
    io::copy(&mut file, &mut h).map_err(io_err(path))?;
    Ok(hex(&h.finalize()))
}

/// Unpack `archive` into the cache at `root` (or reuse its entry, once
/// verified against its manifest) and hold it in use.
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
    let exists = fs::symlink_metadata(&dir).is_ok();
    if !exists {
        unpack_entry(archive, &bytes, root, &dir, options)?;
    } else if let Err(damage) = verify(&dir) {
        // One repair at a time (an exclusive lock on the cache directory
        // itself): a second process that found the same damage waits, then
        // finds the entry repaired instead of removing the fresh copy.
        let repair = File::open(root).map_err(io_err(root))?;
        repair.lock().map_err(io_err(root))?;
        if verify(&dir).is_err() {
            log::warn!(
                target: "fmi2::unpack_cache",
                "{} is damaged ({damage}); unpacking {} again",
                dir.display(),
                archive.display()
            );
            discard(root, &dir)?;
            unpack_entry(archive, &bytes, root, &dir, options)?;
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

/// Makes sure the cache at `root` holds a verified entry of `archive`,
/// unpacking or repairing it as [`crate::Fmu::open_with`] would, without
/// loading anything; returns the entry's directory. For a front end whose
/// FMUs run in worker processes: a damaged entry is then reported (logged)
/// by the front end's process rather than by a worker's.
pub fn prepare(archive: &Path, root: &Path, options: &OpenOptions) -> Result<PathBuf, Fmi2Error> {
    let (dir, _) = unpack_cached(archive, root, options)?;
    Ok(dir.path().to_path_buf())
}

/// A hidden `<root>/.tmp-<pid>-XXXXXX/` directory, removed on drop.
fn temp_dir_in(root: &Path) -> Result<tempfile::TempDir, Fmi2Error> {
    tempfile::Builder::new()
        .prefix(&format!(".tmp-{}-", std::process::id()))
        .rand_bytes(TEMP_SUFFIX_LEN)
        .tempdir_in(root)
        .map_err(io_err(root))
}

/// Unpacks `bytes` (of `archive`) into a temporary directory, writes the
/// manifest last, and renames the whole into place as `dir`.
fn unpack_entry(
    archive: &Path,
    bytes: &[u8],
    root: &Path,
    dir: &Path,
    options: &OpenOptions,
) -> Result<(), Fmi2Error> {
    sweep_stale(root);
    let tmp = temp_dir_in(root)?;
    let mut opened = archive::zip_of(archive, Cursor::new(bytes))?;
    let files = archive::unpack_zip(&mut opened.zip, tmp.path(), options)?;
    write_manifest(tmp.path(), &files)?;
    let built = tmp.keep();
    if let Err(e) = fs::rename(&built, dir) {
        let _ = fs::remove_dir_all(&built);
        // Another process finished the same unpack first: use its copy.
        if !dir.is_dir() {
            return Err(io_err(dir)(e));
        }
    }
    Ok(())
}

/// Moves a damaged entry out of the way (into a temporary directory, so
/// its name is free at once) and removes it.
fn discard(root: &Path, dir: &Path) -> Result<(), Fmi2Error> {
    let aside = temp_dir_in(root)?;
    match fs::rename(dir, aside.path().join("damaged")) {
        Ok(()) => {}
        Err(e) if e.kind() == io::ErrorKind::NotFound => {}
        Err(e) => return Err(io_err(dir)(e)),
    }
    aside.close().map_err(io_err(root))
}

/// The manifest of an entry: a header line, then one line per unpacked
/// file, `<size> <sha256> <path>` (the path percent-encoded: spaces,
/// newlines and non-ASCII bytes are `%XX`).
fn write_manifest(dir: &Path, files: &[archive::UnpackedFile]) -> Result<(), Fmi2Error> {
    let mut text = String::with_capacity(32 + files.len() * 128);
    text.push_str(MANIFEST_HEADER);
    text.push('\n');
    for f in files {
        text.push_str(&format!(
            "{} {} {}\n",
            f.size,
            hex(&f.sha256),
            encode_path(&f.path)
        ));
    }
    let path = dir.join(MANIFEST);
    let mut file = FsOpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&path)
        .map_err(|e| {
            if e.kind() == io::ErrorKind::AlreadyExists {
                Fmi2Error::InvalidEntryName {
                    entry: MANIFEST.to_string(),
                    reason: "the name is reserved for the unpack cache's manifest".into(),
                }
            } else {
                io_err(&path)(e)
            }
        })?;
    file.write_all(text.as_bytes()).map_err(io_err(&path))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn encode_path(path: &Path) -> String {
    let mut out = String::new();
    for &b in path.as_os_str().as_bytes() {
        if b.is_ascii_graphic() && b != b'%' {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

fn decode_path(text: &str) -> Option<PathBuf> {
    let bytes = text.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' {
            let code = std::str::from_utf8(bytes.get(i + 1..i + 3)?).ok()?;
            out.push(u8::from_str_radix(code, 16).ok()?);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    let path = PathBuf::from(std::ffi::OsString::from_vec(out));
    let plain = path.components().all(|c| matches!(c, Component::Normal(_)));
    (plain && !path.as_os_str().is_empty()).then_some(path)
}

/// Checks an entry against its manifest: every file there, a regular
/// file of the recorded size and SHA-256. `Err` says what is wrong, for
/// the one-line warning before the entry is unpacked again.
fn verify(dir: &Path) -> Result<(), String> {
    let meta = fs::symlink_metadata(dir).map_err(|e| e.to_string())?;
    if !meta.is_dir() {
        return Err("not a directory".into());
    }
    let manifest = dir.join(MANIFEST);
    let text = match fs::symlink_metadata(&manifest) {
        Ok(m) if m.is_file() && m.len() <= MAX_MANIFEST_BYTES => {
            fs::read_to_string(&manifest).map_err(|e| format!("its manifest: {e}"))?
        }
        Ok(_) => return Err("its manifest is not a regular file of sane size".into()),
        Err(e) if e.kind() == io::ErrorKind::NotFound => {
            return Err("it has no manifest".into());
        }
        Err(e) => return Err(format!("its manifest: {e}")),
    };
    let mut lines = text.lines();
    if lines.next() != Some(MANIFEST_HEADER) {
        return Err("its manifest has no valid header".into());
    }
    for (n, line) in lines.enumerate() {
        let bad = || format!("line {} of its manifest is not valid", n + 2);
        let mut fields = line.splitn(3, ' ');
        let (Some(size), Some(sha), Some(path)) = (fields.next(), fields.next(), fields.next())
        else {
            return Err(bad());
        };
        let size: u64 = size.parse().map_err(|_| bad())?;
        let relative = decode_path(path).ok_or_else(bad)?;
        let shown = relative.display();
        let file = dir.join(&relative);
        let meta = match fs::symlink_metadata(&file) {
            Ok(m) => m,
            Err(e) if e.kind() == io::ErrorKind::NotFound => {
                return Err(format!("{shown} is missing"))
            }
            Err(e) => return Err(format!("{shown}: {e}")),
        };
        if !meta.is_file() {
            return Err(format!("{shown} is not a regular file"));
        }
        if meta.len() != size {
            return Err(format!(
                "{shown} has {} bytes, {size} when unpacked",
                meta.len()
            ));
        }
        let mut h = Sha256::new();
        File::open(&file)
            .and_then(|mut f| io::copy(&mut f, &mut h))
            .map_err(|e| format!("{shown}: {e}"))?;
        if hex(&h.finalize()) != sha {
            return Err(format!(
                "{shown} is not the file unpacked (its SHA-256 differs)"
            ));
        }
    }
    Ok(())
}

/// Whether process `pid` is alive (Linux: `/proc/<pid>` exists).
fn alive(pid: &str) -> bool {
    Path::new("/proc").join(pid).exists()
}

/// The pid in a temporary directory's name `.tmp-<pid>-XXXXXX` (see
/// [`temp_dir_in`]), `None` for any other name.
fn temp_dir_pid(name: &str) -> Option<&str> {
    let (pid, suffix) = name.strip_prefix(".tmp-")?.split_once('-')?;
    let plain = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    (plain(pid)
        && suffix.len() == TEMP_SUFFIX_LEN
        && suffix.bytes().all(|b| b.is_ascii_alphanumeric()))
    .then_some(pid)
}

/// Remove the temporary directories of processes that are gone.
fn sweep_stale(root: &Path) -> Vec<PathBuf> {
    let mut removed = Vec::new();
    let Ok(entries) = fs::read_dir(root) else {
        return removed;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = temp_dir_pid(&name) else {
            continue;
        };
        let is_dir = e.file_type().is_ok_and(|t| t.is_dir());
        if is_dir && !alive(pid) && fs::remove_dir_all(e.path()).is_ok() {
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
    /// What is in the cache directory but not of its layout (not written
    /// by the cache): left as it is.
    pub foreign: Vec<PathBuf>,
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

/// Whether `name` is a lower-case hex SHA-256.
fn is_sha256_hex(name: &str) -> bool {
    name.len() == 64 && name.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f'))
}

/// Whether `path` (named `name` in `root`) is an entry of the cache: a
/// real directory named by a SHA-256 that holds a manifest, or (an entry
/// of a tclrl before manifests) has its lock file beside it.
fn is_entry(root: &Path, name: &str, path: &Path) -> bool {
    is_sha256_hex(name)
        && fs::symlink_metadata(path).is_ok_and(|m| m.is_dir())
        && (fs::symlink_metadata(path.join(MANIFEST)).is_ok_and(|m| m.is_file())
            || fs::symlink_metadata(root.join(format!("{name}.lock"))).is_ok_and(|m| m.is_file()))
}

/// The complete entries of the cache at `root` (unpacked archives, see
/// the module docs) with the bytes each holds, sorted; nothing else found
/// there. A missing cache is empty.
pub fn entries(root: &Path) -> Result<Vec<(PathBuf, u64)>, Fmi2Error> {
    let dir = match fs::read_dir(root) {
        Ok(d) => d,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(io_err(root)(e)),
    };
    let mut found: Vec<(PathBuf, u64)> = dir
        .flatten()
        .filter(|e| is_entry(root, &e.file_name().to_string_lossy(), &e.path()))
        .map(|e| (e.path(), dir_size(&e.path())))
        .collect();
    found.sort();
    Ok(found)
}

/// Remove every unpacked archive of the cache at `root` that no process is
/// using, and stale partial unpacks. Only the cache's own entries are
/// touched (see the module docs); anything else found in `root` is listed
/// in [`CleanReport::foreign`] and left alone. A missing cache is empty.
pub fn clean(root: &Path) -> Result<CleanReport, Fmi2Error> {
    let mut report = CleanReport::default();
    let entries = match fs::read_dir(root) {
        Ok(e) => e,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(report),
        Err(e) => return Err(io_err(root)(e)),
    };
    report.removed.extend(sweep_stale(root));
    let mut names: Vec<(String, PathBuf)> = entries
        .flatten()
        .map(|e| (e.file_name().to_string_lossy().into_owned(), e.path()))
        .collect();
    names.sort();
    for (name, path) in names {
        if report.removed.contains(&path) {
            continue;
        }
        if !is_entry(root, &name, &path) {
            // Lock files stay (empty): removing one while another process
            // is about to lock it would let two processes disagree on the
            // lock. A live process's partial unpack is its own.
            let lock_file = name.strip_suffix(".lock").is_some_and(is_sha256_hex)
                && fs::symlink_metadata(&path).is_ok_and(|m| m.is_file());
            if !lock_file && temp_dir_pid(&name).is_none() {
                report.foreign.push(path);
            }
            continue;
        }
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
