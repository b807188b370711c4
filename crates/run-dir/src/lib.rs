//! An experiment's output directory knows what produced it, admits one
//! writer at a time, and lets a resume reuse only results of the very same
//! run.
//!
//! * **Fingerprint** (`fingerprint.json`): the tool and its version, the
//!   experiment kind, the fully resolved configuration (seeds included) and
//!   the simulator's identity (an FMU's GUID and SHA-256, the native model's
//!   version). It is written before any result, so a directory never holds
//!   results under another run's name.
//! * **Lock** (`.tclrl.lock`): an advisory exclusive lock (`flock`, through
//!   `std::fs::File::try_lock`) held for the life of the [`RunDir`]; a second
//!   run into the same directory fails at once with [`RunDirError::Busy`].
//! * **Modes** ([`Mode`]): a fresh run goes into an empty directory or over
//!   an earlier run with the same fingerprint; a directory that holds another
//!   run, or anything that is not a tclrl run, is refused unless
//!   [`Mode::Overwrite`], which first empties an earlier run's directory.
//!   [`Mode::Resume`] continues only when the fingerprints match and
//!   otherwise stops with the differences.
//! * **Partial results** (`partial/<name>`): each stored with the run's
//!   digest; [`RunDir::load_partial`] returns only those whose digest matches,
//!   so even a tampered or stale file cannot be mixed into a resumed run.
//! * **Journals** (`partial/<name>.jsonl`, [`Journal`]): many small results
//!   (one line per finished episode) appended as they come, so a run that
//!   fails or is killed keeps what it finished; the header line carries the
//!   run's digest and a torn last line is dropped on reading.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions, TryLockError};
use std::io::{self, Read, Seek, Write};
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// The fingerprint's file name inside a run directory.
pub const FINGERPRINT_FILE: &str = "fingerprint.json";
/// The lock file's name inside a run directory.
pub const LOCK_FILE: &str = ".tclrl.lock";
/// Subdirectory of resumable partial results.
pub const PARTIAL_DIR: &str = "partial";
/// The producing tool as recorded in fingerprints (every crate of the
/// workspace shares its version).
pub const TOOL: &str = concat!("tclrl ", env!("CARGO_PKG_VERSION"));

mod journal;
pub use journal::Journal;

/// Which simulator produced the results.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SimulatorIdentity {
    /// `fmu`, `native-feeder`, ...
    pub kind: String,
    /// What identifies it within the kind (`guid`, `sha256`, `version`,
    /// `model`, ...).
    #[serde(default)]
    pub details: BTreeMap<String, String>,
}

impl SimulatorIdentity {
    /// An identity with no details yet.
    pub fn new(kind: impl Into<String>) -> Self {
        SimulatorIdentity {
            kind: kind.into(),
            details: BTreeMap::new(),
        }
    }

    /// Add one detail (builder style).
    pub fn with(mut self, key: impl Into<String>, value: impl Into<String>) -> Self {
        self.details.insert(key.into(), value.into());
        self
    }
}

/// Everything that decides a run's results.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Fingerprint {
    /// Producing tool and version, e.g. `tclrl 0.1.0`.
    pub tool: String,
    /// Experiment kind: `train`, `sweep`, `baseline`, `reproduce`, ...
    pub experiment: String,
    pub simulator: SimulatorIdentity,
    /// The fully resolved configuration (TOML, seeds included).
    pub config: String,
}

impl Fingerprint {
    /// SHA-256 (hex) of the fingerprint's canonical JSON form.
    pub fn digest(&self) -> String {
        let json = serde_json::to_vec(self).expect("a fingerprint always serialises");
        hex(&Sha256::digest(json))
    }

    /// Human-readable differences from `other` (empty when equal): fields
    /// that differ, and for the configuration the lines only one side has.
    pub fn differences(&self, other: &Fingerprint) -> Vec<String> {
        let mut out = Vec::new();
        if self.tool != other.tool {
            out.push(format!(
                "tool: {} (there) vs {} (now)",
                self.tool, other.tool
            ));
        }
        if self.experiment != other.experiment {
            out.push(format!(
                "experiment: {} (there) vs {} (now)",
                self.experiment, other.experiment
            ));
        }
        if self.simulator.kind != other.simulator.kind {
            out.push(format!(
                "simulator: {} (there) vs {} (now)",
                self.simulator.kind, other.simulator.kind
            ));
        } else {
            let keys: std::collections::BTreeSet<&String> = self
                .simulator
                .details
                .keys()
                .chain(other.simulator.details.keys())
                .collect();
            for k in keys {
                let (a, b) = (
                    self.simulator.details.get(k),
                    other.simulator.details.get(k),
                );
                if a != b {
                    let show = |v: Option<&String>| v.map_or("-".to_string(), Clone::clone);
                    out.push(format!(
                        "simulator {k}: {} (there) vs {} (now)",
                        show(a),
                        show(b)
                    ));
                }
            }
        }
        let there: Vec<&str> = self.config.lines().collect();
        let now: Vec<&str> = other.config.lines().collect();
        let only = |a: &[&str], b: &[&str]| -> Vec<String> {
            a.iter()
                .filter(|l| !b.contains(l))
                .map(|l| l.trim().to_string())
                .collect()
        };
        let (gone, new) = (only(&there, &now), only(&now, &there));
        const SHOW: usize = 8;
        for (label, lines) in [("config there", gone), ("config now", new)] {
            for l in lines.iter().take(SHOW) {
                out.push(format!("{label}: {l}"));
            }
            if lines.len() > SHOW {
                out.push(format!(
                    "{label}: ... and {} more lines",
                    lines.len() - SHOW
                ));
            }
        }
        if out.is_empty() && self != other {
            out.push("configuration differs (line order)".into());
        }
        out
    }
}

/// How a run treats what is already in its directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Into an empty directory, or over an earlier run with the same
    /// fingerprint (its results would be the same); anything else is refused.
    #[default]
    Fresh,
    /// Continue the run found there: only with the same fingerprint.
    Resume,
    /// Replace whatever is there: an earlier run's directory is emptied
    /// first; files of a directory that is not a tclrl run are left alone
    /// (and outputs written over them).
    Overwrite,
}

/// What [`RunDir::open`] found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Found {
    /// Nothing (a new or empty directory).
    Empty,
    /// An earlier run with the same fingerprint (its partial results can be
    /// reused on resume).
    SameRun,
    /// An earlier, different run, removed because of [`Mode::Overwrite`].
    ReplacedRun,
    /// Files not made by tclrl, kept because of [`Mode::Overwrite`].
    ForeignFiles,
}

/// Why a run directory could not be opened or used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunDirError {
    #[error("{}: another run is writing this directory{}; wait for it to finish or choose another --out", dir.display(), pid.as_ref().map(|p| format!(" (pid {p})")).unwrap_or_default())]
    Busy { dir: PathBuf, pid: Option<String> },
    #[error("{}: holds a different run; use --overwrite to replace it or another --out:\n  {}", dir.display(), differences.join("\n  "))]
    OtherRun {
        dir: PathBuf,
        differences: Vec<String>,
    },
    #[error("{}: is not empty and holds no tclrl run ({}); use --overwrite to write into it anyway, or another --out", dir.display(), entries.join(", "))]
    NotARunDir { dir: PathBuf, entries: Vec<String> },
    #[error("cannot resume in {}: {}", dir.display(), differences.join("; "))]
    ResumeMismatch {
        dir: PathBuf,
        differences: Vec<String>,
    },
    #[error("{}: unreadable {FINGERPRINT_FILE} ({message}); use --overwrite to replace the run", dir.display())]
    BadFingerprint { dir: PathBuf, message: String },
    #[error("{}: exists and is not a directory; --out needs a directory", dir.display())]
    NotADirectory { dir: PathBuf },
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("{}: {message}", path.display())]
    Format { path: PathBuf, message: String },
    #[error(transparent)]
    Output(#[from] outfile::OutputError),
}

pub(crate) fn io_err(path: &Path) -> impl FnOnce(io::Error) -> RunDirError + '_ {
    move |source| RunDirError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// A partial result as stored: the run's digest beside the value.
#[derive(Serialize, Deserialize)]
struct Stored<T> {
    fingerprint: String,
    value: T,
}

/// An open, locked run directory.
#[derive(Debug)]
pub struct RunDir {
    dir: PathBuf,
    digest: String,
    found: Found,
    /// Holds the advisory lock until dropped.
    _lock: File,
}

impl RunDir {
    /// Create or open `dir` for the run `fingerprint` (see [`Mode`]), take
    /// its lock and record the fingerprint.
    pub fn open(dir: &Path, fingerprint: &Fingerprint, mode: Mode) -> Result<RunDir, RunDirError> {
        if std::fs::metadata(dir).is_ok_and(|m| !m.is_dir()) {
            return Err(RunDirError::NotADirectory {
                dir: dir.to_path_buf(),
            });
        }
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        let lock = take_lock(dir)?;
        let found = match (read_fingerprint(dir), mode) {
            (Ok(Some(old)), _) if &old == fingerprint => {
                if mode == Mode::Overwrite {
                    empty_dir(dir)?;
                }
                Found::SameRun
            }
            (Ok(Some(old)), Mode::Resume) => {
                return Err(RunDirError::ResumeMismatch {
                    dir: dir.to_path_buf(),
                    differences: old.differences(fingerprint),
                })
            }
            (Ok(Some(old)), Mode::Fresh) => {
                return Err(RunDirError::OtherRun {
                    dir: dir.to_path_buf(),
                    differences: old.differences(fingerprint),
                })
            }
            (Ok(Some(_)) | Err(RunDirError::BadFingerprint { .. }), Mode::Overwrite) => {
                empty_dir(dir)?;
                Found::ReplacedRun
            }
            (Err(e), _) => return Err(e),
            (Ok(None), mode) => {
                let entries = foreign_entries(dir)?;
                match (entries.is_empty(), mode) {
                    (true, _) => Found::Empty,
                    (false, Mode::Overwrite) => Found::ForeignFiles,
                    (false, Mode::Resume) => {
                        return Err(RunDirError::ResumeMismatch {
                            dir: dir.to_path_buf(),
                            differences: vec![format!(
                                "there is no {FINGERPRINT_FILE} (not a tclrl run, or one from an \
                                 older version), so nothing there can be safely reused"
                            )],
                        })
                    }
                    (false, Mode::Fresh) => {
                        return Err(RunDirError::NotARunDir {
                            dir: dir.to_path_buf(),
                            entries,
                        })
                    }
                }
            }
        };
        if found != Found::SameRun || !dir.join(FINGERPRINT_FILE).exists() {
            let json = serde_json::to_vec_pretty(fingerprint).expect("serialisable");
            outfile::write_atomic(&dir.join(FINGERPRINT_FILE), &json)?;
        }
        Ok(RunDir {
            dir: dir.to_path_buf(),
            digest: fingerprint.digest(),
            found,
            _lock: lock,
        })
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// What was there before this run.
    pub fn found(&self) -> &Found {
        &self.found
    }

    /// The run's fingerprint digest (stored with every partial result).
    pub fn digest(&self) -> &str {
        &self.digest
    }

    /// Open the journal `partial/<name>.jsonl` (see [`Journal`]): with
    /// `reuse` (a resume) the entries this very run left there are kept
    /// and available through [`Journal::get`]; otherwise it starts empty.
    pub fn journal<T: Serialize + DeserializeOwned>(
        &self,
        name: &str,
        reuse: bool,
    ) -> Result<Journal<T>, RunDirError> {
        Journal::open(
            &self.partial_path(&format!("{name}.jsonl")),
            &self.digest,
            reuse,
        )
    }

    /// Remove the partial result `partial/<name>` (missing is fine).
    pub fn remove_partial(&self, name: &str) -> Result<(), RunDirError> {
        let path = self.partial_path(name);
        match std::fs::remove_file(&path) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(()),
            Err(e) => Err(io_err(&path)(e)),
        }
    }

    fn partial_path(&self, name: &str) -> PathBuf {
        self.dir.join(PARTIAL_DIR).join(name)
    }

    /// Store a partial result under `partial/<name>` with this run's digest.
    pub fn store_partial<T: Serialize>(&self, name: &str, value: &T) -> Result<(), RunDirError> {
        let path = self.partial_path(name);
        let stored = Stored {
            fingerprint: self.digest.clone(),
            value,
        };
        let json = serde_json::to_vec(&stored).map_err(|e| RunDirError::Format {
            path: path.clone(),
            message: e.to_string(),
        })?;
        Ok(outfile::write_atomic(&path, &json)?)
    }

    /// The partial result `partial/<name>` if it exists *and* was stored by
    /// this very run (same digest); `None` otherwise, so it gets recomputed.
    pub fn load_partial<T: DeserializeOwned>(&self, name: &str) -> Result<Option<T>, RunDirError> {
        let path = self.partial_path(name);
        let bytes = match std::fs::read(&path) {
            Ok(b) => b,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(io_err(&path)(e)),
        };
        // Read the digest first, so a stale file of another shape is simply
        // not ours rather than a parse error.
        #[derive(Deserialize)]
        struct Header {
            fingerprint: String,
        }
        match serde_json::from_slice::<Header>(&bytes) {
            Ok(h) if h.fingerprint == self.digest => {}
            _ => return Ok(None),
        }
        let stored: Stored<T> =
            serde_json::from_slice(&bytes).map_err(|e| RunDirError::Format {
                path: path.clone(),
                message: e.to_string(),
            })?;
        Ok(Some(stored.value))
    }
}

/// Take the directory's lock, or fail at once if another process holds it.
fn take_lock(dir: &Path) -> Result<File, RunDirError> {
    let path = dir.join(LOCK_FILE);
    let mut file = OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(io_err(&path))?;
    match file.try_lock() {
        Ok(()) => {}
        Err(TryLockError::WouldBlock) => {
            let mut pid = String::new();
            let _ = file.read_to_string(&mut pid);
            let pid = pid.trim().to_string();
            return Err(RunDirError::Busy {
                dir: dir.to_path_buf(),
                pid: (!pid.is_empty()).then_some(pid),
            });
        }
        Err(TryLockError::Error(e)) => return Err(io_err(&path)(e)),
    }
    // Who holds it, for the other run's message.
    let _ = file.set_len(0);
    let _ = file.rewind();
    let _ = write!(file, "{}", std::process::id());
    let _ = file.flush();
    Ok(file)
}

fn read_fingerprint(dir: &Path) -> Result<Option<Fingerprint>, RunDirError> {
    let path = dir.join(FINGERPRINT_FILE);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(io_err(&path)(e)),
    };
    serde_json::from_slice(&bytes)
        .map(Some)
        .map_err(|e| RunDirError::BadFingerprint {
            dir: dir.to_path_buf(),
            message: e.to_string(),
        })
}

/// Entries other than the lock file (sorted; at most a few, for messages).
fn foreign_entries(dir: &Path) -> Result<Vec<String>, RunDirError> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map_err(io_err(dir))?
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n != LOCK_FILE)
        .collect();
    names.sort();
    if names.len() > 5 {
        let more = names.len() - 4;
        names.truncate(4);
        names.push(format!("... {more} more"));
    }
    Ok(names)
}

/// Remove everything of an earlier run but the lock (which this process holds).
fn empty_dir(dir: &Path) -> Result<(), RunDirError> {
    for entry in std::fs::read_dir(dir).map_err(io_err(dir))? {
        let entry = entry.map_err(io_err(dir))?;
        if entry.file_name() == LOCK_FILE {
            continue;
        }
        let path = entry.path();
        let is_dir = entry.file_type().map_err(io_err(&path))?.is_dir();
        let removed = if is_dir {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        removed.map_err(io_err(&path))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fp(seed: u64) -> Fingerprint {
        Fingerprint {
            tool: "tclrl 0.1.0".into(),
            experiment: "train".into(),
            simulator: SimulatorIdentity::new("native-feeder").with("version", "0.1.0"),
            config: format!("seed = {seed}\nrepeats = 8\n"),
        }
    }

    #[test]
    fn a_new_directory_gets_the_fingerprint_before_any_result() {
        let d = tempfile::tempdir().unwrap();
        let dir = d.path().join("run");
        let r = RunDir::open(&dir, &fp(11), Mode::Fresh).unwrap();
        assert_eq!(r.found(), &Found::Empty);
        let stored: Fingerprint =
            serde_json::from_slice(&std::fs::read(dir.join(FINGERPRINT_FILE)).unwrap()).unwrap();
        assert_eq!(stored, fp(11));
    }

    #[test]
    fn the_same_run_may_run_again_and_resume() {
        let d = tempfile::tempdir().unwrap();
        drop(RunDir::open(d.path(), &fp(11), Mode::Fresh).unwrap());
        let again = RunDir::open(d.path(), &fp(11), Mode::Fresh).unwrap();
        assert_eq!(again.found(), &Found::SameRun);
        drop(again);
        let resumed = RunDir::open(d.path(), &fp(11), Mode::Resume).unwrap();
        assert_eq!(resumed.found(), &Found::SameRun);
    }

    #[test]
    fn another_run_is_refused_without_overwrite_and_the_message_shows_the_difference() {
        let d = tempfile::tempdir().unwrap();
        let first = RunDir::open(d.path(), &fp(11), Mode::Fresh).unwrap();
        first.store_partial("repeat_000.json", &42u32).unwrap();
        drop(first);
        let e = RunDir::open(d.path(), &fp(12), Mode::Fresh).unwrap_err();
        assert!(matches!(e, RunDirError::OtherRun { .. }), "{e}");
        let msg = e.to_string();
        assert!(
            msg.contains("seed = 11") && msg.contains("seed = 12"),
            "{msg}"
        );
        let e = RunDir::open(d.path(), &fp(12), Mode::Resume).unwrap_err();
        assert!(matches!(e, RunDirError::ResumeMismatch { .. }), "{e}");
        // Nothing of the first run was touched by the refusals.
        let stored: Fingerprint =
            serde_json::from_slice(&std::fs::read(d.path().join(FINGERPRINT_FILE)).unwrap())
                .unwrap();
        assert_eq!(stored, fp(11));
        assert!(d.path().join("partial/repeat_000.json").exists());
    }

    #[test]
    fn overwrite_removes_the_earlier_run_before_recording_the_new_one() {
        let d = tempfile::tempdir().unwrap();
        let first = RunDir::open(d.path(), &fp(11), Mode::Fresh).unwrap();
        first.store_partial("repeat_000.json", &42u32).unwrap();
        std::fs::write(d.path().join("episodes.csv"), "old").unwrap();
        drop(first);
        let second = RunDir::open(d.path(), &fp(12), Mode::Overwrite).unwrap();
        assert_eq!(second.found(), &Found::ReplacedRun);
        assert!(!d.path().join("episodes.csv").exists());
        assert!(!d.path().join("partial").exists());
        assert_eq!(second.load_partial::<u32>("repeat_000.json").unwrap(), None);
    }

    #[test]
    fn a_directory_that_is_not_a_run_is_refused_unless_overwrite_which_keeps_its_files() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("notes.txt"), "mine").unwrap();
        let e = RunDir::open(d.path(), &fp(1), Mode::Fresh).unwrap_err();
        assert!(matches!(e, RunDirError::NotARunDir { .. }), "{e}");
        assert!(e.to_string().contains("notes.txt"), "{e}");
        assert!(!d.path().join(FINGERPRINT_FILE).exists());
        let e = RunDir::open(d.path(), &fp(1), Mode::Resume).unwrap_err();
        assert!(matches!(e, RunDirError::ResumeMismatch { .. }), "{e}");
        let r = RunDir::open(d.path(), &fp(1), Mode::Overwrite).unwrap();
        assert_eq!(r.found(), &Found::ForeignFiles);
        assert_eq!(
            std::fs::read_to_string(d.path().join("notes.txt")).unwrap(),
            "mine"
        );
    }

    #[test]
    fn a_second_writer_fails_at_once_while_the_first_holds_the_lock() {
        let d = tempfile::tempdir().unwrap();
        let first = RunDir::open(d.path(), &fp(21), Mode::Fresh).unwrap();
        let e = RunDir::open(d.path(), &fp(21), Mode::Fresh).unwrap_err();
        assert!(matches!(e, RunDirError::Busy { .. }), "{e}");
        assert!(
            e.to_string().contains(&std::process::id().to_string()),
            "{e}"
        );
        drop(first);
        RunDir::open(d.path(), &fp(21), Mode::Fresh).unwrap();
    }

    #[test]
    fn partials_of_another_run_are_never_loaded() {
        let d = tempfile::tempdir().unwrap();
        let run = RunDir::open(d.path(), &fp(5), Mode::Fresh).unwrap();
        run.store_partial("r.json", &vec![1.5f64, 2.0]).unwrap();
        assert_eq!(
            run.load_partial::<Vec<f64>>("r.json").unwrap(),
            Some(vec![1.5, 2.0])
        );
        assert_eq!(run.load_partial::<Vec<f64>>("missing.json").unwrap(), None);
        // A file planted by another run (other digest) or of another shape.
        let other = Stored {
            fingerprint: fp(6).digest(),
            value: vec![9.0f64],
        };
        std::fs::write(
            d.path().join("partial/r.json"),
            serde_json::to_vec(&other).unwrap(),
        )
        .unwrap();
        assert_eq!(run.load_partial::<Vec<f64>>("r.json").unwrap(), None);
        std::fs::write(d.path().join("partial/r.json"), b"[1, 2, 3]").unwrap();
        assert_eq!(run.load_partial::<Vec<f64>>("r.json").unwrap(), None);
    }

    #[test]
    fn a_corrupt_fingerprint_is_an_error_that_overwrite_clears() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join(FINGERPRINT_FILE), b"{not json").unwrap();
        let e = RunDir::open(d.path(), &fp(1), Mode::Fresh).unwrap_err();
        assert!(matches!(e, RunDirError::BadFingerprint { .. }), "{e}");
        let r = RunDir::open(d.path(), &fp(1), Mode::Overwrite).unwrap();
        assert_eq!(r.found(), &Found::ReplacedRun);
    }

    #[test]
    fn differences_name_simulator_details_and_tool_versions() {
        let mut b = fp(1);
        b.tool = "tclrl 0.2.0".into();
        b.simulator = SimulatorIdentity::new("native-feeder").with("version", "0.2.0");
        let diff = fp(1).differences(&b);
        assert!(diff.iter().any(|l| l.starts_with("tool:")), "{diff:?}");
        assert!(
            diff.iter().any(|l| l.starts_with("simulator version:")),
            "{diff:?}"
        );
        assert!(fp(1).differences(&fp(1)).is_empty());
    }
}
