//! Every file the workspace reads as an input (environment files, settings,
//! Modelica sources, input tables) is opened here, and every command checks
//! its outputs against its inputs here before it writes anything: the input
//! side of what `outfile` does for outputs.
//!
//! * **Regular files only**: a file is opened with `O_NONBLOCK` (opening a
//!   FIFO then returns at once instead of waiting for a writer; on a regular
//!   file the flag changes nothing) and `O_NOCTTY`, and its type is checked
//!   on the opened handle, so nothing can be swapped in between the check and
//!   the read. A symbolic link to a regular file is followed; a FIFO, socket,
//!   device node or directory is an [`InputFileError`] naming the path and
//!   what it is, and is never read (`/dev/zero` as a Modelica source).
//! * **Bounded**: each kind of input has a [`Limit`]; a larger file is
//!   refused with its size and the limit before anything is read, and one
//!   that grows past the limit while it is read fails the read.
//! * **Outputs are not inputs**: [`check_outputs`] refuses an output that
//!   is the same file (device and inode, through symbolic and hard links) as
//!   an input, or as another output of the same command; outputs that do not
//!   exist yet are compared by the path they would be created at.
//!
//! ```
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("env.toml");
//! std::fs::write(&path, "fmu = \"m.fmu\"\n").unwrap();
//! let text = infile::read_to_string(&path, infile::SETTINGS).unwrap();
//! assert_eq!(text, "fmu = \"m.fmu\"\n");
//! let err = infile::check_outputs(&[("--input-file", &path)], &[("--out", &path)]);
//! assert!(err.unwrap_err().to_string().contains("is the same file as --input-file"));
//! ```

use std::ffi::OsString;
use std::fs::{File, OpenOptions};
use std::io::{self, Read};
use std::os::unix::fs::{FileTypeExt, MetadataExt, OpenOptionsExt};
use std::path::{Component, Path, PathBuf};

/// The largest file accepted for one kind of input, and what that kind is
/// called in messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limit {
    /// Bytes.
    pub bytes: u64,
    /// The kind of input ("an input table").
    pub what: &'static str,
}

impl Limit {
    /// A limit of `bytes` for inputs described as `what`.
    pub const fn new(bytes: u64, what: &'static str) -> Limit {
        Limit { bytes, what }
    }
}

/// Environment files, experiment settings (`--config`), JSON settings:
/// hand-written text, far below this.
pub const SETTINGS: Limit = Limit::new(8 << 20, "an environment or settings file");

/// A Modelica source file (the feeder's is 10 KiB; whole libraries in one
/// file are a few MiB).
pub const MODELICA_SOURCE: Limit = Limit::new(64 << 20, "a Modelica source file");

/// A CSV table of input values over time (`--input-file`, `--k-schedule`):
/// held in memory as 8-byte numbers, at most about 4 times its text.
pub const INPUT_TABLE: Limit = Limit::new(256 << 20, "an input table");

/// Why an input could not be read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum InputFileError {
    /// The path is a FIFO, socket or device node (directly or through a
    /// symbolic link).
    #[error("{}: is a {kind}; inputs are read from regular files only", path.display())]
    SpecialFile {
        /// The path as given.
        path: PathBuf,
        /// What it is ("FIFO (named pipe)").
        kind: &'static str,
    },
    /// The path is a directory.
    #[error("{}: is a directory, not a file", path.display())]
    IsDirectory {
        /// The path as given.
        path: PathBuf,
    },
    /// The file is larger than the limit of its kind.
    #[error(
        "{}: is {}, over the limit of {} for {what}",
        path.display(),
        human_bytes(*size),
        human_bytes(*limit)
    )]
    TooLarge {
        /// The path as given.
        path: PathBuf,
        /// Its size in bytes (at least this much, for a file that grew).
        size: u64,
        /// The limit in bytes.
        limit: u64,
        /// The kind of input.
        what: &'static str,
    },
    /// The file is not UTF-8 text.
    #[error("{}: is not UTF-8 text", path.display())]
    NotText {
        /// The path as given.
        path: PathBuf,
        /// Where the first invalid byte is.
        #[source]
        source: std::str::Utf8Error,
    },
    /// Opening or reading failed.
    #[error("reading {}", path.display())]
    Io {
        /// The path as given.
        path: PathBuf,
        /// What the system said.
        #[source]
        source: io::Error,
    },
}

impl InputFileError {
    /// The error of a failed read of an [`InputFile`] of `path`: the file
    /// grew past its limit, or the system's error.
    pub fn from_read(path: &Path, e: io::Error) -> InputFileError {
        match e.get_ref().and_then(|i| i.downcast_ref::<InputFileError>()) {
            Some(InputFileError::TooLarge {
                size, limit, what, ..
            }) => InputFileError::TooLarge {
                path: path.to_path_buf(),
                size: *size,
                limit: *limit,
                what,
            },
            _ => InputFileError::Io {
                path: path.to_path_buf(),
                source: e,
            },
        }
    }

    /// The path of the input.
    pub fn path(&self) -> &Path {
        match self {
            InputFileError::SpecialFile { path, .. }
            | InputFileError::IsDirectory { path }
            | InputFileError::TooLarge { path, .. }
            | InputFileError::NotText { path, .. }
            | InputFileError::Io { path, .. } => path,
        }
    }
}

/// A file type, for messages: "FIFO (named pipe)", "socket", "symbolic
/// link"... Shared by the crates that refuse a file for its type (outfile,
/// run-dir) so every message names a type the same way.
pub fn file_kind(t: std::fs::FileType) -> &'static str {
    if t.is_symlink() {
        "symbolic link"
    } else if t.is_dir() {
        "directory"
    } else if t.is_fifo() {
        "FIFO (named pipe)"
    } else if t.is_socket() {
        "socket"
    } else if t.is_char_device() {
        "character device"
    } else if t.is_block_device() {
        "block device"
    } else if t.is_file() {
        "regular file"
    } else {
        "special file"
    }
}

/// An opened input: a regular file within its limit, read through
/// [`Read`], which fails once more than the limit has been read.
#[derive(Debug)]
pub struct InputFile {
    file: File,
    path: PathBuf,
    limit: Limit,
    read: u64,
}

impl InputFile {
    /// The path as given.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Read for InputFile {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        // One byte past the limit is enough to tell that the file grew.
        let room = (self.limit.bytes + 1).saturating_sub(self.read);
        let want = buf.len().min(usize::try_from(room).unwrap_or(usize::MAX));
        let n = self.file.read(&mut buf[..want])?;
        self.read += n as u64;
        if self.read > self.limit.bytes {
            return Err(io::Error::new(
                io::ErrorKind::InvalidData,
                too_large(&self.path, self.read, self.limit),
            ));
        }
        Ok(n)
    }
}

fn too_large(path: &Path, size: u64, limit: Limit) -> InputFileError {
    InputFileError::TooLarge {
        path: path.to_path_buf(),
        size,
        limit: limit.bytes,
        what: limit.what,
    }
}

/// Opens `path` for reading if it is a regular file (or a symbolic link to
/// one) no larger than `limit` (see the crate docs).
pub fn open(path: &Path, limit: Limit) -> Result<InputFile, InputFileError> {
    let io_err = |source| InputFileError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK | libc::O_NOCTTY)
        .open(path)
        .map_err(io_err)?;
    let meta = file.metadata().map_err(io_err)?;
    let t = meta.file_type();
    if t.is_dir() {
        return Err(InputFileError::IsDirectory {
            path: path.to_path_buf(),
        });
    }
    if !t.is_file() {
        return Err(InputFileError::SpecialFile {
            path: path.to_path_buf(),
            kind: file_kind(t),
        });
    }
    if meta.len() > limit.bytes {
        return Err(too_large(path, meta.len(), limit));
    }
    Ok(InputFile {
        file,
        path: path.to_path_buf(),
        limit,
        read: 0,
    })
}

/// The whole of `path`, checked as by [`open`].
pub fn read(path: &Path, limit: Limit) -> Result<Vec<u8>, InputFileError> {
    let mut input = open(path, limit)?;
    let mut bytes = Vec::new();
    input
        .read_to_end(&mut bytes)
        .map_err(|e| InputFileError::from_read(path, e))?;
    Ok(bytes)
}

/// The whole of `path` as UTF-8 text, checked as by [`open`].
pub fn read_to_string(path: &Path, limit: Limit) -> Result<String, InputFileError> {
    let bytes = read(path, limit)?;
    String::from_utf8(bytes).map_err(|e| InputFileError::NotText {
        path: path.to_path_buf(),
        source: e.utf8_error(),
    })
}

/// An output that would overwrite an input or another output.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SameFileError {
    /// An output is an input of the same command.
    #[error(
        "{output_role} {} is the same file as {input_role} {}; refusing to overwrite an input \
         (choose another output)",
        output.display(),
        input.display()
    )]
    OutputIsInput {
        /// How the output was given (`--out`).
        output_role: String,
        /// The output as given.
        output: PathBuf,
        /// How the input was given (`--input-file`).
        input_role: String,
        /// The input as given.
        input: PathBuf,
    },
    /// Two outputs of the same command are one file.
    #[error(
        "{first_role} {} and {second_role} {} are the same file; each output needs a file of its own",
        first.display(),
        second.display()
    )]
    OutputsCollide {
        /// How the first output was given.
        first_role: String,
        /// The first output as given.
        first: PathBuf,
        /// How the second output was given.
        second_role: String,
        /// The second output as given.
        second: PathBuf,
    },
}

/// What makes two paths the same file.
#[derive(Debug, PartialEq, Eq)]
enum Identity {
    /// An existing file: its device and inode (links followed).
    Inode(u64, u64),
    /// A file still to be created, where it would be created.
    Path(PathBuf),
}

fn existing(path: &Path) -> Option<Identity> {
    std::fs::metadata(path)
        .ok()
        .map(|m| Identity::Inode(m.dev(), m.ino()))
}

/// The file writing `path` would write: the existing file it names, else
/// the path it would be created at (a dangling link's target, followed;
/// `missing/../x` is `x`, since writing it creates `missing` first).
fn output_identity(path: &Path) -> Identity {
    if let Some(id) = existing(path) {
        return id;
    }
    let mut target = path.to_path_buf();
    for _ in 0..40 {
        match std::fs::read_link(&target) {
            Ok(next) => {
                let dir = target.parent().unwrap_or(Path::new("")).to_path_buf();
                target = dir.join(next);
            }
            Err(_) => break,
        }
    }
    let target = normalize(&target);
    existing(&target).unwrap_or(Identity::Path(target))
}

/// `path` made absolute, its longest existing prefix canonicalised and the
/// rest (which does not exist, so holds no links) resolved lexically.
fn normalize(path: &Path) -> PathBuf {
    let abs = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let parts: Vec<Component<'_>> = abs.components().collect();
    for split in (0..=parts.len()).rev() {
        let prefix: PathBuf = parts[..split].iter().collect();
        let Ok(mut out) = std::fs::canonicalize(&prefix) else {
            continue;
        };
        for part in &parts[split..] {
            match part {
                Component::ParentDir => {
                    out.pop();
                }
                Component::CurDir => {}
                other => out.push(OsString::from(other.as_os_str())),
            }
        }
        return out;
    }
    abs
}

/// Refuses an output that is the same file as one of `inputs` or as
/// another of `outputs`. Each entry is `(role, path)`, the role being how
/// the user gave it (`"--out"`, `"the FMU"`). Inputs that do not exist are
/// skipped (reading them will say so).
pub fn check_outputs(
    inputs: &[(&str, &Path)],
    outputs: &[(&str, &Path)],
) -> Result<(), SameFileError> {
    let inputs: Vec<(&str, &Path, Identity)> = inputs
        .iter()
        .filter_map(|&(role, path)| existing(path).map(|id| (role, path, id)))
        .collect();
    let mut seen: Vec<(&str, &Path, Identity)> = Vec::with_capacity(outputs.len());
    for &(role, path) in outputs {
        let id = output_identity(path);
        if let Some((input_role, input, _)) = inputs.iter().find(|(_, _, i)| *i == id) {
            return Err(SameFileError::OutputIsInput {
                output_role: role.to_string(),
                output: path.to_path_buf(),
                input_role: input_role.to_string(),
                input: input.to_path_buf(),
            });
        }
        if let Some((first_role, first, _)) = seen.iter().find(|(_, _, i)| *i == id) {
            return Err(SameFileError::OutputsCollide {
                first_role: first_role.to_string(),
                first: first.to_path_buf(),
                second_role: role.to_string(),
                second: path.to_path_buf(),
            });
        }
        seen.push((role, path, id));
    }
    Ok(())
}

/// Bytes in binary units (`8.0 MiB`).
pub fn human_bytes(b: u64) -> String {
    const UNITS: [&str; 6] = ["B", "KiB", "MiB", "GiB", "TiB", "PiB"];
    let mut x = b as f64;
    let mut u = 0;
    while x >= 1024.0 && u + 1 < UNITS.len() {
        x /= 1024.0;
        u += 1;
    }
    format!("{x:.1} {}", UNITS[u])
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::symlink;
    use std::time::{Duration, Instant};

    fn mkfifo(path: &Path) {
        let ok = std::process::Command::new("mkfifo")
            .arg(path)
            .status()
            .unwrap()
            .success();
        assert!(ok, "mkfifo {}", path.display());
    }

    #[test]
    fn a_regular_file_or_a_link_to_one_is_read_whole() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.toml");
        std::fs::write(&p, "x = 1\n").unwrap();
        let link = d.path().join("link.toml");
        symlink(&p, &link).unwrap();
        assert_eq!(read_to_string(&p, SETTINGS).unwrap(), "x = 1\n");
        assert_eq!(read(&link, SETTINGS).unwrap(), b"x = 1\n");
    }

    #[test]
    fn a_fifo_is_refused_at_once_without_waiting_for_a_writer() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("pipe.toml");
        mkfifo(&p);
        let link = d.path().join("to_pipe.toml");
        symlink(&p, &link).unwrap();
        let started = Instant::now();
        for path in [&p, &link] {
            let e = read(path, SETTINGS).unwrap_err();
            assert!(matches!(e, InputFileError::SpecialFile { .. }), "{e}");
            assert_eq!(
                e.to_string(),
                format!(
                    "{}: is a FIFO (named pipe); inputs are read from regular files only",
                    path.display()
                )
            );
        }
        assert!(started.elapsed() < Duration::from_secs(5));
    }

    #[test]
    fn devices_and_directories_are_refused_naming_what_they_are() {
        let e = read(Path::new("/dev/zero"), MODELICA_SOURCE).unwrap_err();
        assert_eq!(
            e.to_string(),
            "/dev/zero: is a character device; inputs are read from regular files only"
        );
        let d = tempfile::tempdir().unwrap();
        let e = read(d.path(), SETTINGS).unwrap_err();
        assert!(matches!(e, InputFileError::IsDirectory { .. }), "{e}");
    }

    #[test]
    fn a_file_over_its_limit_is_refused_with_its_size_and_the_limit() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("big.csv");
        std::fs::write(&p, vec![b'1'; 3000]).unwrap();
        let small = Limit::new(2048, "a test input");
        let e = read(&p, small).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "{}: is 2.9 KiB, over the limit of 2.0 KiB for a test input",
                p.display()
            )
        );
        assert_eq!(read(&p, Limit::new(3000, "x")).unwrap().len(), 3000);
    }

    #[test]
    fn a_file_that_grows_past_its_limit_while_read_fails_the_read() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("growing.csv");
        std::fs::write(&p, b"12345").unwrap();
        let mut f = open(&p, Limit::new(8, "x")).unwrap();
        std::fs::write(&p, b"1234567890").unwrap();
        let mut buf = Vec::new();
        let e = f.read_to_end(&mut buf).unwrap_err();
        assert!(e.to_string().contains("over the limit of 8.0 B"), "{e}");
    }

    #[test]
    fn missing_files_and_bad_text_name_the_path() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("nope.toml");
        let e = read(&p, SETTINGS).unwrap_err();
        assert_eq!(e.to_string(), format!("reading {}", p.display()));
        assert!(std::error::Error::source(&e).is_some());
        std::fs::write(&p, [0xff, 0xfe]).unwrap();
        let e = read_to_string(&p, SETTINGS).unwrap_err();
        assert!(e.to_string().ends_with("is not UTF-8 text"), "{e}");
    }

    #[test]
    fn an_output_that_is_an_input_is_refused_through_links() {
        let d = tempfile::tempdir().unwrap();
        let input = d.path().join("in.csv");
        std::fs::write(&input, "time,u\n0,1\n").unwrap();
        let soft = d.path().join("soft.csv");
        symlink(&input, &soft).unwrap();
        let hard = d.path().join("hard.csv");
        std::fs::hard_link(&input, &hard).unwrap();
        let dotted = d.path().join("sub/../in.csv");
        for out in [&input, &soft, &hard, &dotted] {
            let e = check_outputs(&[("--input-file", &input)], &[("--out", out)]).unwrap_err();
            assert!(matches!(e, SameFileError::OutputIsInput { .. }), "{e}");
        }
        let e = check_outputs(&[("--input-file", &soft)], &[("--out", &input)]).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "--out {} is the same file as --input-file {}; refusing to overwrite an input \
                 (choose another output)",
                input.display(),
                soft.display()
            )
        );
        let other = d.path().join("out.csv");
        check_outputs(&[("--input-file", &input)], &[("--out", &other)]).unwrap();
    }

    #[test]
    fn two_outputs_at_one_path_collide_even_before_they_exist() {
        let d = tempfile::tempdir().unwrap();
        let a = d.path().join("new/o.csv");
        let b = d.path().join("new/./x/../o.csv");
        let e = check_outputs(&[], &[("--out", &a), ("--fmi-logging", &b)]).unwrap_err();
        assert!(matches!(e, SameFileError::OutputsCollide { .. }), "{e}");
        assert!(e
            .to_string()
            .contains("each output needs a file of its own"));
        // A dangling link's target is where the link would write.
        let link = d.path().join("log");
        symlink(d.path().join("new/o.csv"), &link).unwrap();
        assert!(check_outputs(&[], &[("--out", &a), ("--fmi-logging", &link)]).is_err());
        check_outputs(
            &[],
            &[("--out", &a), ("--fmi-logging", &d.path().join("p.csv"))],
        )
        .unwrap();
        // A missing input is left to the read to report.
        check_outputs(
            &[("--input-file", &d.path().join("none"))],
            &[("--out", &a)],
        )
        .unwrap();
    }
}
