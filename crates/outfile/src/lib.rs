//! Every file the workspace writes goes through here, so that no output can
//! clobber what it should not or look complete when it is not.
//!
//! * **Atomic**: bytes go to a hidden temporary sibling
//!   (`.<name>.tmp-<pid>-<n>[.<ext>]`), which is flushed, synced and renamed
//!   over the target only by [`AtomicFile::commit`]. A run that stops halfway
//!   leaves at most that hidden file, never a truncated file under the real
//!   name; an [`AtomicFile`] dropped without `commit` removes its temporary.
//! * **Regular files only**: temp + rename is right for a regular file or a
//!   new name, and wrong for anything else. A symbolic link is followed to
//!   the regular file it names (the link stays a link, its target gets the new
//!   contents); a dangling link, a directory, a FIFO, a socket or a device
//!   node is refused with [`OutputError`] naming the path and its kind, and
//!   left untouched. (Running as root, `--out /dev/null` must not replace the
//!   system's `/dev/null` with a regular file.)
//! * **Permissions**: a new output is created like any file the user creates
//!   (mode 0666 masked by the umask), so outputs are not left 0600; an
//!   existing output keeps its permission bits when replaced. An existing
//!   output that is read-only (no write bit, or not writable by this user)
//!   is refused with [`OutputError::ReadOnly`]: the user protected it.
//! * **Temporaries** are named `.<name>.tmp-<pid>-<n>[.<ext>]` and nothing
//!   else is: [`remove_stale_temps`] removes those of writers that no longer
//!   run (a process killed outright cannot remove its own).
//! * Missing parent directories are created.
//!
//! ```
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("out/result.csv");
//! outfile::write_atomic(&path, b"time,x\n0,1\n").unwrap();
//! assert_eq!(std::fs::read(&path).unwrap(), b"time,x\n0,1\n");
//! ```

use std::ffi::OsStr;
use std::fs::{File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Why an output could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OutputError {
    /// The target is a FIFO, socket or device node (directly or through a
    /// symbolic link): it is never replaced or written.
    #[error("{}: is a {kind}; outputs are written to regular files only", path.display())]
    SpecialFile { path: PathBuf, kind: &'static str },
    /// The target is a directory.
    #[error("{}: is a directory, not a file", path.display())]
    IsDirectory { path: PathBuf },
    /// The target is a symbolic link to nothing; creating its target could
    /// write anywhere the link points.
    #[error("{}: is a symbolic link to {}, which does not exist; refusing to create what it points to (create it first, or remove the link)", path.display(), points_to.display())]
    DanglingSymlink { path: PathBuf, points_to: PathBuf },
    /// The target exists and is read-only: the user protected it.
    #[error("{}: is read-only (mode {mode:04o}); not replaced: make it writable (chmod u+w) or remove it first", path.display())]
    ReadOnly { path: PathBuf, mode: u32 },
    /// The file system refused.
    #[error("writing {}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
}

impl OutputError {
    fn io(path: &Path, source: io::Error) -> Self {
        OutputError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// Refuse an existing regular file that is read-only: no write bit at all
/// (which root would otherwise ignore) or not writable by this user.
fn check_writable(path: &Path, meta: &std::fs::Metadata) -> Result<(), OutputError> {
    let mode = meta.mode() & 0o7777;
    if mode & 0o222 == 0 || rustix::fs::access(path, rustix::fs::Access::WRITE_OK).is_err() {
        return Err(OutputError::ReadOnly {
            path: path.to_path_buf(),
            mode,
        });
    }
    Ok(())
}

/// The regular file that writing `path` would replace: `path` itself when it
/// does not exist or is a regular file, the canonical target when it is a
/// symbolic link to a regular file. Anything else, or an existing file that
/// is read-only, is an error, so callers can check an output path before a
/// long run.
pub fn resolve_target(path: &Path) -> Result<PathBuf, OutputError> {
    let meta = match std::fs::symlink_metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(path.to_path_buf()),
        Err(e) => return Err(OutputError::io(path, e)),
    };
    let t = meta.file_type();
    if t.is_file() {
        check_writable(path, &meta)?;
        return Ok(path.to_path_buf());
    }
    if t.is_dir() {
        return Err(OutputError::IsDirectory {
            path: path.to_path_buf(),
        });
    }
    if !t.is_symlink() {
        return Err(OutputError::SpecialFile {
            path: path.to_path_buf(),
            kind: infile::file_kind(t),
        });
    }
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => {
            let target = std::fs::canonicalize(path).map_err(|e| OutputError::io(path, e))?;
            check_writable(&target, &m)?;
            Ok(target)
        }
        Ok(m) if m.is_dir() => Err(OutputError::IsDirectory {
            path: path.to_path_buf(),
        }),
        Ok(m) => Err(OutputError::SpecialFile {
            path: path.to_path_buf(),
            kind: infile::file_kind(m.file_type()),
        }),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Err(OutputError::DanglingSymlink {
            path: path.to_path_buf(),
            points_to: std::fs::read_link(path).unwrap_or_default(),
        }),
        Err(e) => Err(OutputError::io(path, e)),
    }
}

/// The pid of the writer of `name` when it is one of this crate's
/// temporaries (`.<name>.tmp-<pid>-<n>[.<ext>]`, the extension that of
/// `<name>`), `None` for any other name.
pub fn temp_writer_pid(name: &OsStr) -> Option<u32> {
    let name = name.to_str()?;
    let rest = name.strip_prefix('.')?;
    let at = rest.rfind(".tmp-")?;
    let (target, tail) = (&rest[..at], &rest[at + ".tmp-".len()..]);
    if target.is_empty() {
        return None;
    }
    let (pid, tail) = tail.split_once('-')?;
    let digits = tail.bytes().take_while(u8::is_ascii_digit).count();
    let (n, ext) = tail.split_at(digits);
    let target_ext = Path::new(target)
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    let numeric = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    (numeric(pid) && numeric(n) && ext == target_ext)
        .then(|| pid.parse().ok())
        .flatten()
}

/// Whether process `pid` exists (a process of another user counts).
fn process_alive(pid: u32) -> bool {
    let Some(pid) = i32::try_from(pid)
        .ok()
        .and_then(rustix::process::Pid::from_raw)
    else {
        return false;
    };
    match rustix::process::test_kill_process(pid) {
        Ok(()) => true,
        Err(e) => e != rustix::io::Errno::SRCH,
    }
}

/// Remove the temporaries in `dir` (not below it) whose writer no longer
/// runs: only regular files named as [`temp_writer_pid`] recognises, never
/// this process's own or a live process's. Returns what was removed.
pub fn remove_stale_temps(dir: &Path) -> Result<Vec<PathBuf>, OutputError> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(OutputError::io(dir, e)),
    };
    let mut removed = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| OutputError::io(dir, e))?;
        let Some(pid) = temp_writer_pid(&entry.file_name()) else {
            continue;
        };
        if pid == std::process::id() || process_alive(pid) {
            continue;
        }
        let path = entry.path();
        // symlink_metadata: a link or special file with that name is not ours.
        if !std::fs::symlink_metadata(&path).is_ok_and(|m| m.file_type().is_file()) {
            continue;
        }
        match std::fs::remove_file(&path) {
            Ok(()) => removed.push(path),
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(e) => return Err(OutputError::io(&path, e)),
        }
    }
    removed.sort();
    Ok(removed)
}

static TMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// A file being written: bytes go to a hidden temporary sibling of the
/// target until [`AtomicFile::commit`] renames it into place.
#[derive(Debug)]
pub struct AtomicFile {
    target: PathBuf,
    tmp: PathBuf,
    writer: Option<BufWriter<File>>,
}

impl AtomicFile {
    /// Start writing `path` (see the crate docs for what is refused).
    pub fn create(path: &Path) -> Result<AtomicFile, OutputError> {
        let target = resolve_target(path)?;
        let dir = match target.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        std::fs::create_dir_all(&dir).map_err(|e| OutputError::io(&dir, e))?;
        // An existing output keeps its permission bits (not setuid/setgid).
        let keep_mode = std::fs::metadata(&target)
            .ok()
            .map(|m| std::fs::Permissions::from_mode(m.mode() & 0o777));
        let name = target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "output".into());
        // The extension stays last so format-sniffing writers (the PNG
        // encoder) that reopen the temporary by path still work.
        let ext = target
            .extension()
            .map(|e| format!(".{}", e.to_string_lossy()))
            .unwrap_or_default();
        loop {
            let n = TMP_COUNTER.fetch_add(1, Ordering::Relaxed);
            let tmp = dir.join(format!(".{name}.tmp-{}-{n}{ext}", std::process::id()));
            // create_new: never follow or reuse anything already there; the
            // default mode 0666 is masked by the umask like any user file.
            match OpenOptions::new().write(true).create_new(true).open(&tmp) {
                Ok(f) => {
                    if let Some(mode) = &keep_mode {
                        if let Err(e) = f.set_permissions(mode.clone()) {
                            let _ = std::fs::remove_file(&tmp);
                            return Err(OutputError::io(&tmp, e));
                        }
                    }
                    return Ok(AtomicFile {
                        target,
                        tmp,
                        writer: Some(BufWriter::new(f)),
                    });
                }
                Err(e) if e.kind() == io::ErrorKind::AlreadyExists => continue,
                Err(e) => return Err(OutputError::io(&tmp, e)),
            }
        }
    }

    /// The file that [`AtomicFile::commit`] will replace (symbolic links
    /// resolved).
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// The temporary file, for writers that insist on a path of their own
    /// (they must write it completely before `commit`).
    pub fn temp_path(&self) -> &Path {
        &self.tmp
    }

    /// Flush, sync and rename the temporary over the target.
    pub fn commit(mut self) -> Result<(), OutputError> {
        let writer = self.writer.take().expect("writer present until commit");
        let result = writer
            .into_inner()
            .map_err(|e| e.into_error())
            .and_then(|f| f.sync_all())
            .and_then(|()| std::fs::rename(&self.tmp, &self.target));
        result.map_err(|e| {
            let _ = std::fs::remove_file(&self.tmp);
            OutputError::io(&self.target, e)
        })
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.writer
            .as_mut()
            .expect("writer present until commit")
            .write(buf)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.writer
            .as_mut()
            .expect("writer present until commit")
            .flush()
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.writer.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Write `bytes` to `path` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes)
        .map_err(|e| OutputError::io(f.temp_path(), e))?;
    f.commit()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::{symlink, FileTypeExt, PermissionsExt};

    fn mkfifo(path: &Path) {
        let ok = std::process::Command::new("mkfifo")
            .arg(path)
            .status()
            .unwrap()
            .success();
        assert!(ok, "mkfifo {}", path.display());
    }

    fn leftovers(dir: &Path) -> Vec<String> {
        std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains(".tmp-"))
            .collect()
    }

    #[test]
    fn a_new_file_is_written_and_its_parent_created() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a/b/c.txt");
        write_atomic(&p, b"hello").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"hello");
        assert!(leftovers(&d.path().join("a/b")).is_empty());
    }

    #[test]
    fn an_existing_regular_file_is_replaced_whole() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("x.csv");
        std::fs::write(&p, b"old contents that are longer").unwrap();
        write_atomic(&p, b"new").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
    }

    #[test]
    fn a_fifo_is_refused_and_left_in_place() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("pipe");
        mkfifo(&p);
        let e = write_atomic(&p, b"x").unwrap_err();
        assert!(matches!(e, OutputError::SpecialFile { .. }), "{e}");
        assert!(e.to_string().contains("FIFO"), "{e}");
        let t = std::fs::symlink_metadata(&p).unwrap().file_type();
        assert!(t.is_fifo(), "the FIFO must still be a FIFO");
        assert!(leftovers(d.path()).is_empty());
    }

    #[test]
    fn a_character_device_is_refused_and_left_in_place() {
        // A null device of our own in the temp dir (the system's is never
        // touched); creating one needs CAP_MKNOD, as root in a container.
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("null");
        let made = std::process::Command::new("mknod")
            .arg(&p)
            .args(["c", "1", "3"])
            .status()
            .is_ok_and(|s| s.success());
        if !made {
            // Without the privilege: the same check, on the system's node,
            // which is only inspected, never written.
            let e = resolve_target(Path::new("/dev/null")).unwrap_err();
            assert!(
                matches!(e, OutputError::SpecialFile { kind, .. } if kind == "character device")
            );
            return;
        }
        let e = write_atomic(&p, b"x").unwrap_err();
        assert!(
            matches!(e, OutputError::SpecialFile { kind, .. } if kind == "character device"),
            "{e}"
        );
        let t = std::fs::symlink_metadata(&p).unwrap().file_type();
        assert!(t.is_char_device(), "the device node was replaced: {t:?}");
        assert!(leftovers(d.path()).is_empty());
    }

    #[test]
    fn a_symlink_to_a_regular_file_is_followed_and_stays_a_link() {
        let d = tempfile::tempdir().unwrap();
        let real = d.path().join("real.csv");
        std::fs::write(&real, b"old").unwrap();
        let link = d.path().join("link.csv");
        symlink(&real, &link).unwrap();
        write_atomic(&link, b"new").unwrap();
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read(&real).unwrap(), b"new");
    }

    #[test]
    fn symlinks_to_special_files_directories_or_nothing_are_refused() {
        let d = tempfile::tempdir().unwrap();
        let fifo = d.path().join("fifo");
        mkfifo(&fifo);
        let to_fifo = d.path().join("to_fifo");
        symlink(&fifo, &to_fifo).unwrap();
        assert!(matches!(
            write_atomic(&to_fifo, b"x"),
            Err(OutputError::SpecialFile { .. })
        ));
        let to_dir = d.path().join("to_dir");
        symlink(d.path(), &to_dir).unwrap();
        assert!(matches!(
            write_atomic(&to_dir, b"x"),
            Err(OutputError::IsDirectory { .. })
        ));
        let dangling = d.path().join("dangling");
        symlink(d.path().join("nowhere/x"), &dangling).unwrap();
        assert!(matches!(
            write_atomic(&dangling, b"x"),
            Err(OutputError::DanglingSymlink { .. })
        ));
        assert!(!d.path().join("nowhere").exists());
    }

    #[test]
    fn a_directory_is_refused() {
        let d = tempfile::tempdir().unwrap();
        let e = write_atomic(d.path(), b"x").unwrap_err();
        assert!(matches!(e, OutputError::IsDirectory { .. }), "{e}");
    }

    #[test]
    fn an_uncommitted_file_leaves_nothing_under_either_name() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("half.csv");
        {
            let mut f = AtomicFile::create(&p).unwrap();
            f.write_all(b"half a row").unwrap();
            assert!(f.temp_path().exists());
        }
        assert!(!p.exists());
        assert!(leftovers(d.path()).is_empty());
    }

    #[test]
    fn permissions_follow_the_umask_not_0600() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("perm.txt");
        write_atomic(&p, b"x").unwrap();
        // What a plain File::create gives in this process is the reference.
        let q = d.path().join("plain.txt");
        std::fs::File::create(&q).unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&p), mode(&q));
    }

    #[test]
    fn the_temporary_keeps_the_extension_for_path_based_writers() {
        let d = tempfile::tempdir().unwrap();
        let f = AtomicFile::create(&d.path().join("fig.png")).unwrap();
        assert_eq!(f.temp_path().extension().unwrap(), "png");
        assert!(f
            .temp_path()
            .file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with(".fig.png.tmp-"));
    }

    #[test]
    fn a_read_only_output_is_refused_and_left_as_it_was() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("kept.csv");
        std::fs::write(&p, b"precious").unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o444)).unwrap();
        let e = write_atomic(&p, b"new").unwrap_err();
        assert!(
            matches!(e, OutputError::ReadOnly { mode: 0o444, .. }),
            "{e}"
        );
        assert!(
            e.to_string().contains("kept.csv") && e.to_string().contains("0444"),
            "{e}"
        );
        // Through a link too.
        let link = d.path().join("link.csv");
        symlink(&p, &link).unwrap();
        assert!(matches!(
            write_atomic(&link, b"new"),
            Err(OutputError::ReadOnly { .. })
        ));
        assert_eq!(std::fs::read(&p).unwrap(), b"precious");
        let mode = std::fs::metadata(&p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o444);
        assert!(leftovers(d.path()).is_empty());
    }

    #[test]
    fn a_replaced_output_keeps_its_permission_bits() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("script.sh");
        std::fs::write(&p, b"old").unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o640)).unwrap();
        write_atomic(&p, b"new").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
        let mode = std::fs::metadata(&p).unwrap().permissions().mode() & 0o7777;
        assert_eq!(mode, 0o640);
    }

    #[test]
    fn a_dangling_link_names_what_it_points_to() {
        let d = tempfile::tempdir().unwrap();
        let link = d.path().join("out.csv");
        symlink("missing/target.csv", &link).unwrap();
        let msg = write_atomic(&link, b"x").unwrap_err().to_string();
        assert!(
            msg.contains("missing/target.csv") && msg.contains("does not exist"),
            "{msg}"
        );
    }

    #[test]
    fn temporaries_are_recognised_by_their_exact_pattern() {
        let pid = |n: &str| temp_writer_pid(OsStr::new(n));
        assert_eq!(pid(".episodes.csv.tmp-123-4.csv"), Some(123));
        assert_eq!(pid(".fig.png.tmp-9-0.png"), Some(9));
        assert_eq!(pid(".config.tmp-7-1"), Some(7));
        for not_ours in [
            "episodes.csv",
            ".episodes.csv.tmp-123-4",
            ".episodes.csv.tmp-123-4.txt",
            ".episodes.csv.tmp-x-4.csv",
            ".episodes.csv.tmp-123.csv",
            "episodes.csv.tmp-123-4.csv",
            "..tmp-1-2",
        ] {
            assert_eq!(pid(not_ours), None, "{not_ours}");
        }
    }

    #[test]
    fn stale_temporaries_of_dead_writers_are_removed_and_nothing_else() {
        let d = tempfile::tempdir().unwrap();
        // A pid that cannot be running: beyond the kernel's pid_max.
        let dead = d.path().join(".episodes.csv.tmp-99999999-0.csv");
        std::fs::write(&dead, b"half").unwrap();
        let live = d
            .path()
            .join(format!(".a.csv.tmp-{}-0.csv", std::process::id()));
        std::fs::write(&live, b"mine").unwrap();
        let mine = d.path().join("notes.tmp-99999999-0");
        std::fs::write(&mine, b"user's").unwrap();
        let fifo = d.path().join(".p.tmp-99999999-1");
        mkfifo(&fifo);
        let removed = remove_stale_temps(d.path()).unwrap();
        assert_eq!(removed, vec![dead.clone()]);
        assert!(!dead.exists() && live.exists() && mine.exists());
        assert!(std::fs::symlink_metadata(&fifo)
            .unwrap()
            .file_type()
            .is_fifo());
    }

    #[test]
    fn no_error_repeats_its_cause() {
        let e = OutputError::io(
            Path::new("out.csv"),
            std::io::Error::new(std::io::ErrorKind::PermissionDenied, "permission denied"),
        );
        assert_eq!(error_text::repeated_cause(&e), None);
        assert_eq!(error_text::chain(&e), "writing out.csv: permission denied");
    }
}
