//! The run directory's lock file, `.tclrl.lock`: opened without following a
//! symbolic link, used only when it is a regular file, and truncated (to
//! record the holder's pid) only once this process holds the lock, so a
//! link or a special file planted under that name is never written.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{self, Read, Seek, Write};
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;

use crate::{file_kind, io_err, RunDirError, LOCK_FILE};

/// Take the directory's lock, or fail at once if another process holds it.
pub(crate) fn take_lock(dir: &Path) -> Result<File, RunDirError> {
    let path = dir.join(LOCK_FILE);
    // Refuse a link or special file before opening it: opening a device
    // node can act on the device.
    if let Ok(meta) = std::fs::symlink_metadata(&path) {
        if !meta.file_type().is_file() {
            return Err(RunDirError::NotOurs {
                path,
                kind: file_kind(meta.file_type()),
            });
        }
    }
    // No-follow closes the race with a link swapped in after the check;
    // non-blocking keeps a FIFO swapped in from hanging the open.
    let flags = rustix::fs::OFlags::NOFOLLOW | rustix::fs::OFlags::NONBLOCK;
    let opened = OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .custom_flags(flags.bits() as i32)
        .open(&path);
    let mut file = match opened {
        Ok(f) => f,
        Err(e) if e.raw_os_error() == Some(rustix::io::Errno::LOOP.raw_os_error()) => {
            return Err(RunDirError::NotOurs {
                path,
                kind: "symbolic link",
            })
        }
        Err(e) => return Err(io_err(&path)(e)),
    };
    let meta = file.metadata().map_err(io_err(&path))?;
    if !meta.file_type().is_file() {
        return Err(RunDirError::NotOurs {
            path,
            kind: file_kind(meta.file_type()),
        });
    }
    match file.try_lock() {
        Ok(()) => {}
        Err(TryLockError::WouldBlock) => {
            let mut pid = String::new();
            let _ = (&mut file).take(64).read_to_string(&mut pid);
            let pid = pid.trim().to_string();
            return Err(RunDirError::Busy {
                dir: dir.to_path_buf(),
                pid: (!pid.is_empty()).then_some(pid),
            });
        }
        Err(TryLockError::Error(e)) => return Err(io_err(&path)(e)),
    }
    // Who holds it, for the other run's message.
    let record = |f: &mut File| -> io::Result<()> {
        f.set_len(0)?;
        f.rewind()?;
        write!(f, "{}", std::process::id())?;
        f.flush()
    };
    let _ = record(&mut file);
    Ok(file)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::symlink;

    #[test]
    fn a_symlink_as_the_lock_is_refused_and_its_target_untouched() {
        let d = tempfile::tempdir().unwrap();
        let run = d.path().join("run");
        std::fs::create_dir(&run).unwrap();
        let precious = d.path().join("precious");
        std::fs::write(&precious, "mine").unwrap();
        symlink("../precious", run.join(LOCK_FILE)).unwrap();
        let e = take_lock(&run).unwrap_err();
        assert!(
            matches!(e, RunDirError::NotOurs { kind, .. } if kind == "symbolic link"),
            "{e}"
        );
        assert!(e.to_string().contains(LOCK_FILE), "{e}");
        assert_eq!(std::fs::read_to_string(&precious).unwrap(), "mine");
        // A dangling link is not followed to create its target either.
        std::fs::remove_file(run.join(LOCK_FILE)).unwrap();
        symlink("../created", run.join(LOCK_FILE)).unwrap();
        assert!(take_lock(&run).is_err());
        assert!(!d.path().join("created").exists());
    }

    #[test]
    fn a_fifo_or_directory_as_the_lock_is_refused_and_left_in_place() {
        let d = tempfile::tempdir().unwrap();
        let lock = d.path().join(LOCK_FILE);
        let ok = std::process::Command::new("mkfifo")
            .arg(&lock)
            .status()
            .unwrap()
            .success();
        assert!(ok);
        let e = take_lock(d.path()).unwrap_err();
        assert!(e.to_string().contains("FIFO"), "{e}");
        assert!(std::os::unix::fs::FileTypeExt::is_fifo(
            &std::fs::symlink_metadata(&lock).unwrap().file_type()
        ));
        std::fs::remove_file(&lock).unwrap();
        std::fs::create_dir(&lock).unwrap();
        let e = take_lock(d.path()).unwrap_err();
        assert!(e.to_string().contains("directory"), "{e}");
    }

    #[test]
    fn a_regular_lock_records_the_holders_pid() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join(LOCK_FILE), "a much longer old content").unwrap();
        let _held = take_lock(d.path()).unwrap();
        assert_eq!(
            std::fs::read_to_string(d.path().join(LOCK_FILE)).unwrap(),
            std::process::id().to_string()
        );
    }
}
