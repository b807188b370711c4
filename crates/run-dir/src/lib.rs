//! An experiment's output directory knows what produced it, admits one
//! writer at a time, lets a resume reuse only results of the very same
//! run, and removes only what tclrl wrote there.
//!
//! * **Fingerprint** (`fingerprint.json`): the tool and its version, the
//!   experiment kind, the fully resolved configuration (seeds included) and
//!   the simulator's identity (an FMU's GUID and SHA-256, the native model's
//!   version). It is written before any result, so a directory never holds
//!   results under another run's name.
//! * **Lock** (`.tclrl.lock`): an advisory exclusive lock (`flock`, through
//!   `std::fs::File::try_lock`) held for the life of the [`RunDir`]; a second
//!   run into the same directory fails at once with [`RunDirError::Busy`].
//!   A link or special file under that name is refused, never written.
//! * **Manifest** (`.tclrl-outputs.json`, see `manifest`): every file the
//!   directory's runs wrote, recorded before it is renamed into place.
//!   Every write goes through the [`RunDir`] ([`RunDir::write`],
//!   [`RunDir::create`], partial results, journals), so nothing escapes it.
//! * **Modes** ([`Mode`]): a fresh run goes into an empty directory or over
//!   an earlier run with the same fingerprint; a directory that holds another
//!   run, or anything that is not a tclrl run, is refused unless
//!   [`Mode::Overwrite`], which first removes the manifest's files that are
//!   still what tclrl wrote (never anything else, never recursively).
//!   [`Mode::Resume`] continues only when the fingerprints match and
//!   otherwise stops with the differences.
//! * **Partial results** (`partial/<name>`): each stored with the run's
//!   digest and a SHA-256 of digest and content; [`RunDir::load_partial`]
//!   returns only those whose digest and hash match, so a stale or edited
//!   file is recomputed, never mixed into a resumed run. (The hash detects
//!   changes, not forgery: anyone can recompute it.)
//! * **Journals** (`partial/<name>.jsonl`, [`Journal`]): many small results
//!   (one line per finished episode) appended as they come, so a run that
//!   fails or is killed keeps what it finished; the header line carries the
//!   run's digest, each line its own hash, and a torn last line is dropped
//!   on reading.
//! * **Temporaries** of writers killed outright (`.<name>.tmp-<pid>-<n>`)
//!   are removed when the run is opened again.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, Write};
use std::path::{Component, Path, PathBuf};
use std::sync::Mutex;

use infile::file_kind;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::value::RawValue;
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
mod lock;
mod manifest;
pub use journal::Journal;
pub use manifest::MANIFEST_FILE;
use manifest::{Entry, Manifest};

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
    /// Replace whatever is there: the files an earlier run recorded in the
    /// manifest are removed first (those still as tclrl wrote them);
    /// everything else is left alone (and outputs written over files of the
    /// same name). A directory with a fingerprint but no manifest (an older
    /// version's run, or a forged one) is treated as not a tclrl run.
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
    /// An earlier, different run, whose files were removed because of
    /// [`Mode::Overwrite`].
    ReplacedRun,
    /// Files not made by tclrl (or by a version without a manifest), kept
    /// because of [`Mode::Overwrite`].
    ForeignFiles,
}

/// What [`RunDir::load_partial`] found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Loaded<T> {
    /// No such partial result.
    Missing,
    /// Stored by this very run, unchanged since.
    Ours(T),
    /// A file that must not be reused; why, for a note.
    NotOurs(String),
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
    #[error("{}: is a symbolic link to {}, which does not exist; create that directory first, remove the link, or choose another --out", dir.display(), points_to.display())]
    DanglingLink { dir: PathBuf, points_to: PathBuf },
    /// A name tclrl keeps its own bookkeeping under holds something else.
    #[error("{}: is a {kind}, not a file tclrl wrote; tclrl never writes through it: remove it or choose another --out", path.display())]
    NotOurs { path: PathBuf, kind: &'static str },
    #[error("{}: is not inside the run directory {}", path.display(), dir.display())]
    Outside { path: PathBuf, dir: PathBuf },
    /// Reading or writing `path` failed; the cause says how.
    #[error("{}", path.display())]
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

pub(crate) fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 (hex) of `parts`, each followed by a newline: what ties a
/// partial result or a journal line to its run and its content.
pub(crate) fn content_hash(parts: &[&[u8]]) -> String {
    let mut h = Sha256::new();
    for p in parts {
        h.update(p);
        h.update(b"\n");
    }
    hex(&h.finalize())
}

/// A partial result as stored: the run's digest, the hash of digest and
/// value, and the value exactly as hashed.
#[derive(Serialize, Deserialize)]
struct Stored<'a> {
    fingerprint: String,
    #[serde(default)]
    sha256: Option<String>,
    #[serde(borrow)]
    value: &'a RawValue,
}

impl Stored<'_> {
    fn intact(&self) -> bool {
        self.sha256.as_deref()
            == Some(&content_hash(&[
                self.fingerprint.as_bytes(),
                self.value.get().as_bytes(),
            ]))
    }
}

/// Whether `bytes` are a partial result whose content matches its hash
/// (whichever run stored it).
pub(crate) fn partial_is_intact(bytes: &[u8]) -> bool {
    serde_json::from_slice::<Stored>(bytes).is_ok_and(|s| s.intact())
}

/// An open, locked run directory.
#[derive(Debug)]
pub struct RunDir {
    dir: PathBuf,
    digest: String,
    found: Found,
    notes: Vec<String>,
    manifest: Mutex<Manifest>,
    /// Holds the advisory lock until dropped.
    _lock: File,
}

impl RunDir {
    /// Create or open `dir` for the run `fingerprint` (see [`Mode`]), take
    /// its lock and record the fingerprint.
    pub fn open(dir: &Path, fingerprint: &Fingerprint, mode: Mode) -> Result<RunDir, RunDirError> {
        check_out_dir(dir)?;
        std::fs::create_dir_all(dir)
            .map_err(|e| dangling_ancestor(dir).unwrap_or(io_err(dir)(e)))?;
        let lock = lock::take_lock(dir)?;
        for name in [FINGERPRINT_FILE, MANIFEST_FILE] {
            check_own_file(&dir.join(name))?;
        }
        let old = Manifest::read(dir);
        let found = match (read_fingerprint(dir), mode) {
            (Ok(Some(old)), _) if &old == fingerprint => Found::SameRun,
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
                if old.is_some() {
                    Found::ReplacedRun
                } else {
                    Found::ForeignFiles
                }
            }
            (Err(e), _) => return Err(e),
            (Ok(None), mode) => {
                let entries = foreign_entries(dir)?;
                match (entries.is_empty(), mode) {
                    (true, _) => Found::Empty,
                    // A run interrupted while replacing another (no
                    // fingerprint yet) still has its manifest.
                    (false, Mode::Overwrite) if old.is_some() => Found::ReplacedRun,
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
        let mut notes = Vec::new();
        let manifest = match (&found, old) {
            (Found::SameRun | Found::ReplacedRun, Some(old)) => {
                let temps = remove_stale_temps(dir, &old)?;
                if !temps.is_empty() {
                    notes.push(format!(
                        "removed {} temporary file(s) left by a writer that no longer runs: {}",
                        temps.len(),
                        temps.join(", ")
                    ));
                }
                if found == Found::SameRun && mode != Mode::Overwrite {
                    old
                } else {
                    let cleaned = old.clean(dir)?;
                    let kept = kept_entries(dir)?;
                    let mut parts = Vec::new();
                    if !kept.is_empty() {
                        parts.push(format!(
                            "kept what tclrl did not write: {}",
                            kept.join(", ")
                        ));
                    }
                    if !cleaned.changed.is_empty() {
                        parts.push(format!(
                            "kept what changed since tclrl wrote it: {}",
                            few(cleaned.changed).join(", ")
                        ));
                    }
                    if !parts.is_empty() {
                        notes.push(format!(
                            "removed {} file(s) of the earlier run; {}",
                            cleaned.removed,
                            parts.join("; ")
                        ));
                    }
                    Manifest::default()
                }
            }
            (Found::ForeignFiles, _) => {
                let kept = kept_entries(dir)?;
                if !kept.is_empty() {
                    notes.push(format!(
                        "no record of tclrl's own outputs there, so nothing was removed; kept: {}",
                        kept.join(", ")
                    ));
                }
                Manifest::default()
            }
            _ => Manifest::default(),
        };
        let run = RunDir {
            dir: dir.to_path_buf(),
            digest: fingerprint.digest(),
            found,
            notes,
            manifest: Mutex::new(manifest),
            _lock: lock,
        };
        // Also on the same run: records it in a manifest that lost it.
        let json = serde_json::to_vec_pretty(fingerprint).expect("serialisable");
        run.write(&dir.join(FINGERPRINT_FILE), &json)?;
        Ok(run)
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// What was there before this run.
    pub fn found(&self) -> &Found {
        &self.found
    }

    /// What opening did besides the expected (temporaries of a killed run
    /// removed, files kept), one line each, for the user.
    pub fn notes(&self) -> &[String] {
        &self.notes
    }

    /// The run's fingerprint digest (stored with every partial result).
    pub fn digest(&self) -> &str {
        &self.digest
    }

    /// `path` (inside the directory) relative to it, `/`-separated.
    fn relative(&self, path: &Path) -> Result<String, RunDirError> {
        let outside = || RunDirError::Outside {
            path: path.to_path_buf(),
            dir: self.dir.clone(),
        };
        let rel = path.strip_prefix(&self.dir).map_err(|_| outside())?;
        let mut parts = Vec::new();
        for c in rel.components() {
            match c {
                Component::Normal(p) => {
                    parts.push(p.to_str().ok_or_else(|| RunDirError::Format {
                        path: path.to_path_buf(),
                        message: "output names must be UTF-8".into(),
                    })?)
                }
                Component::CurDir => {}
                _ => return Err(outside()),
            }
        }
        if parts.is_empty() {
            return Err(outside());
        }
        Ok(parts.join("/"))
    }

    /// Record `entry` for `rel` (the manifest is rewritten only on a change).
    fn record(&self, rel: &str, entry: Entry) -> Result<(), RunDirError> {
        let mut m = self.manifest.lock().unwrap_or_else(|p| p.into_inner());
        if m.files.get(rel) == Some(&entry) {
            return Ok(());
        }
        m.files.insert(rel.to_string(), entry);
        m.save(&self.dir)
    }

    /// Create the missing directories above `rel`, recording each.
    fn make_parents(&self, rel: &str) -> Result<(), RunDirError> {
        let mut sub = String::new();
        let parts: Vec<&str> = rel.split('/').collect();
        for part in &parts[..parts.len() - 1] {
            if !sub.is_empty() {
                sub.push('/');
            }
            sub.push_str(part);
            let path = self.dir.join(&sub);
            if std::fs::symlink_metadata(&path).is_ok() {
                continue;
            }
            match std::fs::create_dir(&path) {
                Ok(()) => {
                    let mut m = self.manifest.lock().unwrap_or_else(|p| p.into_inner());
                    m.dirs.insert(sub.clone());
                    m.save(&self.dir)?;
                }
                Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {}
                Err(e) => return Err(io_err(&path)(e)),
            }
        }
        Ok(())
    }

    /// Write `bytes` to `path` (inside the directory) atomically, recorded
    /// in the manifest before it is renamed into place.
    pub fn write(&self, path: &Path, bytes: &[u8]) -> Result<(), RunDirError> {
        let mut file = self.create(path)?;
        file.write_all(bytes)
            .map_err(|e| io_err(file.file.temp_path())(e))?;
        file.commit()
    }

    /// Start writing `path` (inside the directory) atomically; see
    /// [`RunFile`].
    pub fn create(&self, path: &Path) -> Result<RunFile<'_>, RunDirError> {
        let rel = self.relative(path)?;
        self.make_parents(&rel)?;
        Ok(RunFile {
            run: self,
            file: outfile::AtomicFile::create(&self.dir.join(&rel))?,
            rel,
        })
    }

    /// Open the journal `partial/<name>.jsonl` (see [`Journal`]): with
    /// `reuse` (a resume) the entries this very run left there are kept
    /// and available through [`Journal::get`]; otherwise it starts empty.
    pub fn journal<T: Serialize + DeserializeOwned>(
        &self,
        name: &str,
        reuse: bool,
    ) -> Result<Journal<T>, RunDirError> {
        let path = self.partial_path(&format!("{name}.jsonl"));
        let rel = self.relative(&path)?;
        self.make_parents(&rel)?;
        self.record(&rel, Entry::Journal)?;
        Journal::open(&path, &self.digest, reuse)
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

    /// Store a partial result under `partial/<name>` with this run's digest
    /// and the hash of digest and content.
    pub fn store_partial<T: Serialize>(&self, name: &str, value: &T) -> Result<(), RunDirError> {
        let path = self.partial_path(name);
        let format = |e: serde_json::Error| RunDirError::Format {
            path: path.clone(),
            message: e.to_string(),
        };
        let value = serde_json::value::to_raw_value(value).map_err(format)?;
        let stored = Stored {
            sha256: Some(content_hash(&[
                self.digest.as_bytes(),
                value.get().as_bytes(),
            ])),
            fingerprint: self.digest.clone(),
            value: &value,
        };
        let json = serde_json::to_vec(&stored).map_err(format)?;
        let rel = self.relative(&path)?;
        self.make_parents(&rel)?;
        self.record(&rel, Entry::Partial)?;
        Ok(outfile::write_atomic(&path, &json)?)
    }

    /// The partial result `partial/<name>` if it exists, was stored by this
    /// very run (same digest) and is unchanged since (same hash); otherwise
    /// why not, and it gets recomputed.
    pub fn load_partial<T: DeserializeOwned>(&self, name: &str) -> Result<Loaded<T>, RunDirError> {
        let path = self.partial_path(name);
        match std::fs::symlink_metadata(&path) {
            Ok(m) if m.file_type().is_file() => {}
            Ok(m) => {
                return Ok(Loaded::NotOurs(format!(
                    "is a {}",
                    file_kind(m.file_type())
                )))
            }
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(Loaded::Missing),
            Err(e) => return Err(io_err(&path)(e)),
        }
        let bytes = std::fs::read(&path).map_err(io_err(&path))?;
        // A stale file of another shape is simply not ours, not an error.
        let Ok(stored) = serde_json::from_slice::<Stored>(&bytes) else {
            return Ok(Loaded::NotOurs("is not a partial result of tclrl's".into()));
        };
        if stored.fingerprint != self.digest {
            return Ok(Loaded::NotOurs("was stored by another run".into()));
        }
        if !stored.intact() {
            return Ok(Loaded::NotOurs(
                "does not match its hash (changed since tclrl wrote it)".into(),
            ));
        }
        serde_json::from_str(stored.value.get())
            .map(Loaded::Ours)
            .map_err(|e| RunDirError::Format {
                path: path.clone(),
                message: e.to_string(),
            })
    }
}

/// A file being written into a [`RunDir`] (from [`RunDir::create`]): bytes
/// go to a hidden temporary until [`RunFile::commit`] records the file in
/// the manifest and renames it into place; dropped without `commit`, it
/// leaves nothing.
#[derive(Debug)]
pub struct RunFile<'a> {
    run: &'a RunDir,
    rel: String,
    file: outfile::AtomicFile,
}

impl RunFile<'_> {
    /// The temporary file, for writers that insist on a path of their own
    /// (they must write it completely before `commit`).
    pub fn temp_path(&self) -> &Path {
        self.file.temp_path()
    }

    /// Record the file (size and SHA-256 of what was written) and rename
    /// it into place.
    pub fn commit(mut self) -> Result<(), RunDirError> {
        let tmp = self.file.temp_path().to_path_buf();
        self.file.flush().map_err(io_err(&tmp))?;
        let mut hasher = Sha256::new();
        let mut f = File::open(&tmp).map_err(io_err(&tmp))?;
        let size = io::copy(&mut f, &mut hasher).map_err(io_err(&tmp))?;
        self.run.record(
            &self.rel,
            Entry::Output {
                size,
                sha256: hex(&hasher.finalize()),
            },
        )?;
        Ok(self.file.commit()?)
    }
}

impl Write for RunFile<'_> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.file.write(buf)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.file.flush()
    }
}

/// Refuse an `--out` that is not (a link to) a directory, naming a
/// dangling link as such; a link to a directory is followed.
fn check_out_dir(dir: &Path) -> Result<(), RunDirError> {
    let meta = match std::fs::symlink_metadata(dir) {
        Ok(m) => m,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(io_err(dir)(e)),
    };
    if meta.is_dir() {
        return Ok(());
    }
    if meta.file_type().is_symlink() {
        return match std::fs::metadata(dir) {
            Ok(m) if m.is_dir() => Ok(()),
            Ok(_) => Err(RunDirError::NotADirectory {
                dir: dir.to_path_buf(),
            }),
            Err(e) if e.kind() == io::ErrorKind::NotFound => Err(RunDirError::DanglingLink {
                dir: dir.to_path_buf(),
                points_to: std::fs::read_link(dir).unwrap_or_default(),
            }),
            Err(e) => Err(io_err(dir)(e)),
        };
    }
    Err(RunDirError::NotADirectory {
        dir: dir.to_path_buf(),
    })
}

/// The dangling link among `dir`'s ancestors, which makes creating `dir`
/// fail with a bare "File exists".
fn dangling_ancestor(dir: &Path) -> Option<RunDirError> {
    dir.ancestors().find_map(|a| {
        let is_link = std::fs::symlink_metadata(a).is_ok_and(|m| m.file_type().is_symlink());
        (is_link && std::fs::metadata(a).is_err()).then(|| RunDirError::DanglingLink {
            dir: a.to_path_buf(),
            points_to: std::fs::read_link(a).unwrap_or_default(),
        })
    })
}

/// Refuse a link or special file where tclrl keeps its own bookkeeping.
fn check_own_file(path: &Path) -> Result<(), RunDirError> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if !m.file_type().is_file() => Err(RunDirError::NotOurs {
            path: path.to_path_buf(),
            kind: file_kind(m.file_type()),
        }),
        _ => Ok(()),
    }
}

/// Remove the temporaries of writers that no longer run in the run's own
/// directories (relative names of what was removed).
fn remove_stale_temps(dir: &Path, manifest: &Manifest) -> Result<Vec<String>, RunDirError> {
    let mut dirs = manifest.directories(dir);
    dirs.insert(dir.to_path_buf());
    dirs.insert(dir.join(PARTIAL_DIR));
    let mut removed = Vec::new();
    for d in dirs {
        if !std::fs::symlink_metadata(&d).is_ok_and(|m| m.is_dir()) {
            continue;
        }
        for p in outfile::remove_stale_temps(&d)? {
            let rel = p.strip_prefix(dir).unwrap_or(&p);
            removed.push(rel.display().to_string());
        }
    }
    Ok(removed)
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

/// Entries other than tclrl's bookkeeping (sorted; at most a few, for
/// messages).
fn foreign_entries(dir: &Path) -> Result<Vec<String>, RunDirError> {
    let names: Vec<String> = std::fs::read_dir(dir)
        .map_err(io_err(dir))?
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n != LOCK_FILE && n != MANIFEST_FILE)
        .collect();
    Ok(few(names))
}

/// What replacing a run kept: the entries that are neither tclrl's
/// bookkeeping nor directories of runs of their own (the experiments below
/// `reproduce`'s directory, which clean themselves when they run).
fn kept_entries(dir: &Path) -> Result<Vec<String>, RunDirError> {
    let names: Vec<String> = std::fs::read_dir(dir)
        .map_err(io_err(dir))?
        .filter_map(|e| e.ok())
        .filter(|e| !holds_runs(&e.path(), 3))
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n != LOCK_FILE && n != MANIFEST_FILE && n != FINGERPRINT_FILE)
        .collect();
    Ok(few(names))
}

/// Whether `path` is a directory (not a link) with a run's manifest in it
/// or up to `depth` levels below.
fn holds_runs(path: &Path, depth: usize) -> bool {
    if !std::fs::symlink_metadata(path).is_ok_and(|m| m.is_dir()) {
        return false;
    }
    if path.join(MANIFEST_FILE).exists() {
        return true;
    }
    depth > 0
        && std::fs::read_dir(path)
            .into_iter()
            .flatten()
            .flatten()
            .any(|e| holds_runs(&e.path(), depth - 1))
}

/// `names` sorted, at most five (the rest counted).
fn few(mut names: Vec<String>) -> Vec<String> {
    names.sort();
    if names.len() > 5 {
        let more = names.len() - 4;
        names.truncate(4);
        names.push(format!("... {more} more"));
    }
    names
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
    fn overwrite_removes_the_earlier_runs_outputs_before_recording_the_new_one() {
        let d = tempfile::tempdir().unwrap();
        let first = RunDir::open(d.path(), &fp(11), Mode::Fresh).unwrap();
        first.store_partial("repeat_000.json", &42u32).unwrap();
        first
            .write(&d.path().join("figures/episodes.csv"), b"old")
            .unwrap();
        drop(first);
        let second = RunDir::open(d.path(), &fp(12), Mode::Overwrite).unwrap();
        assert_eq!(second.found(), &Found::ReplacedRun);
        assert!(!d.path().join("figures").exists());
        assert!(!d.path().join("partial").exists());
        assert_eq!(
            second.load_partial::<u32>("repeat_000.json").unwrap(),
            Loaded::Missing
        );
        assert!(second.notes().is_empty(), "{:?}", second.notes());
    }

    #[test]
    fn overwrite_keeps_files_tclrl_did_not_write_and_outputs_changed_since() {
        let d = tempfile::tempdir().unwrap();
        let first = RunDir::open(d.path(), &fp(1), Mode::Fresh).unwrap();
        first
            .write(&d.path().join("episodes.csv"), b"ours")
            .unwrap();
        first
            .write(&d.path().join("summary.json"), b"ours")
            .unwrap();
        drop(first);
        // The user edits one output and adds files of their own, also in a
        // directory tclrl created.
        std::fs::write(d.path().join("summary.json"), b"edited").unwrap();
        std::fs::create_dir(d.path().join("src")).unwrap();
        std::fs::write(d.path().join("src/main.c"), b"code").unwrap();
        std::fs::write(d.path().join("partial_notes.txt"), b"mine").unwrap();
        let second = RunDir::open(d.path(), &fp(2), Mode::Overwrite).unwrap();
        assert_eq!(second.found(), &Found::ReplacedRun);
        assert!(!d.path().join("episodes.csv").exists());
        assert_eq!(
            std::fs::read(d.path().join("summary.json")).unwrap(),
            b"edited"
        );
        assert_eq!(std::fs::read(d.path().join("src/main.c")).unwrap(), b"code");
        assert!(d.path().join("partial_notes.txt").exists());
        let note = second.notes().join("\n");
        assert!(
            note.contains("src") && note.contains("summary.json") && note.contains("kept"),
            "{note}"
        );
    }

    #[test]
    fn runs_nested_below_a_run_are_not_reported_as_kept_foreign_files() {
        let d = tempfile::tempdir().unwrap();
        drop(RunDir::open(d.path(), &fp(1), Mode::Fresh).unwrap());
        drop(RunDir::open(&d.path().join("table1/case/baseline"), &fp(2), Mode::Fresh).unwrap());
        std::fs::write(d.path().join("mine.txt"), b"x").unwrap();
        let top = RunDir::open(d.path(), &fp(3), Mode::Overwrite).unwrap();
        let note = top.notes().join("\n");
        assert!(
            note.contains("mine.txt") && !note.contains("table1"),
            "{note}"
        );
        assert!(d
            .path()
            .join("table1/case/baseline")
            .join(FINGERPRINT_FILE)
            .exists());
    }

    #[test]
    fn a_forged_fingerprint_without_a_manifest_loses_nothing_to_overwrite() {
        // Issue 20, item 1 (a): a fingerprint of another shape beside the
        // user's code.
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join(FINGERPRINT_FILE), br#"{"version":3}"#).unwrap();
        std::fs::create_dir(d.path().join("src")).unwrap();
        std::fs::write(d.path().join("src/main.c"), b"code").unwrap();
        let r = RunDir::open(d.path(), &fp(1), Mode::Overwrite).unwrap();
        assert_eq!(r.found(), &Found::ForeignFiles);
        assert_eq!(std::fs::read(d.path().join("src/main.c")).unwrap(), b"code");
        assert!(r.notes().join("").contains("src"), "{:?}", r.notes());
        // (b) A second overwrite removes only what the first one wrote.
        r.write(&d.path().join("episodes.csv"), b"ours").unwrap();
        drop(r);
        std::fs::write(d.path().join("env.toml"), b"the run's input").unwrap();
        let r = RunDir::open(d.path(), &fp(2), Mode::Overwrite).unwrap();
        assert_eq!(r.found(), &Found::ReplacedRun);
        assert!(!d.path().join("episodes.csv").exists());
        assert_eq!(std::fs::read(d.path().join("src/main.c")).unwrap(), b"code");
        assert!(d.path().join("env.toml").exists());
    }

    #[test]
    fn a_forged_manifest_never_reaches_outside_the_directory() {
        let d = tempfile::tempdir().unwrap();
        let run = d.path().join("run");
        let outside = d.path().join("precious.txt");
        std::fs::write(&outside, b"mine").unwrap();
        std::os::unix::fs::symlink(d.path(), d.path().join("link")).unwrap();
        drop(RunDir::open(&run, &fp(1), Mode::Fresh).unwrap());
        std::os::unix::fs::symlink(d.path(), run.join("up")).unwrap();
        let sha = hex(&Sha256::digest(b"mine"));
        let entry = format!(r#"{{"kind":"output","size":4,"sha256":"{sha}"}}"#);
        let forged = format!(
            r#"{{"files":{{"../precious.txt":{entry},"up/precious.txt":{entry},"{}":{entry}}},"dirs":[".."]}}"#,
            outside.display()
        );
        std::fs::write(run.join(MANIFEST_FILE), forged).unwrap();
        drop(RunDir::open(&run, &fp(2), Mode::Overwrite).unwrap());
        assert_eq!(std::fs::read(&outside).unwrap(), b"mine");
    }

    #[test]
    fn temporaries_of_a_killed_writer_are_removed_when_the_run_is_opened_again() {
        let d = tempfile::tempdir().unwrap();
        let run = RunDir::open(d.path(), &fp(1), Mode::Fresh).unwrap();
        run.store_partial("r.json", &1u8).unwrap();
        drop(run);
        // A pid beyond the kernel's pid_max cannot be running.
        let stale = d.path().join(".episodes.csv.tmp-99999999-3.csv");
        let stale_partial = d.path().join("partial/.r.json.tmp-99999999-4.json");
        let user = d.path().join("episodes.csv.tmp-99999999-3.csv");
        for p in [&stale, &stale_partial, &user] {
            std::fs::write(p, b"half").unwrap();
        }
        let again = RunDir::open(d.path(), &fp(1), Mode::Resume).unwrap();
        assert!(!stale.exists() && !stale_partial.exists());
        assert!(user.exists());
        let note = again.notes().join("\n");
        assert!(note.contains("2 temporary file(s)"), "{note}");
        assert!(
            note.contains("partial/.r.json.tmp-99999999-4.json"),
            "{note}"
        );
    }

    #[test]
    fn outputs_outside_the_directory_are_refused() {
        let d = tempfile::tempdir().unwrap();
        let run = RunDir::open(&d.path().join("run"), &fp(1), Mode::Fresh).unwrap();
        for p in [d.path().join("x.csv"), d.path().join("run/../x.csv")] {
            let e = run.write(&p, b"x").unwrap_err();
            assert!(matches!(e, RunDirError::Outside { .. }), "{e}");
        }
        assert!(!d.path().join("x.csv").exists());
    }

    #[test]
    fn a_dangling_out_link_is_named_as_such() {
        let d = tempfile::tempdir().unwrap();
        let link = d.path().join("out");
        std::os::unix::fs::symlink("nowhere/run", &link).unwrap();
        for dir in [link.clone(), link.join("sub")] {
            let e = RunDir::open(&dir, &fp(1), Mode::Fresh).unwrap_err();
            assert!(matches!(e, RunDirError::DanglingLink { .. }), "{e}");
            let msg = e.to_string();
            assert!(
                msg.contains("nowhere/run") && msg.contains("does not exist"),
                "{msg}"
            );
        }
        assert!(!d.path().join("nowhere").exists());
        // A link to a file is not a directory; a link to a directory is followed.
        std::fs::write(d.path().join("file"), b"x").unwrap();
        std::os::unix::fs::symlink("file", d.path().join("to_file")).unwrap();
        let e = RunDir::open(&d.path().join("to_file"), &fp(1), Mode::Fresh).unwrap_err();
        assert!(matches!(e, RunDirError::NotADirectory { .. }), "{e}");
        std::fs::create_dir(d.path().join("real")).unwrap();
        std::os::unix::fs::symlink("real", d.path().join("to_dir")).unwrap();
        RunDir::open(&d.path().join("to_dir"), &fp(1), Mode::Fresh).unwrap();
        assert!(d.path().join("real").join(FINGERPRINT_FILE).exists());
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
    fn partials_of_another_run_or_edited_since_are_never_loaded() {
        let d = tempfile::tempdir().unwrap();
        let run = RunDir::open(d.path(), &fp(5), Mode::Fresh).unwrap();
        run.store_partial("r.json", &vec![1.5f64, 2.0]).unwrap();
        assert_eq!(
            run.load_partial::<Vec<f64>>("r.json").unwrap(),
            Loaded::Ours(vec![1.5, 2.0])
        );
        assert_eq!(
            run.load_partial::<Vec<f64>>("missing.json").unwrap(),
            Loaded::Missing
        );
        let path = d.path().join("partial/r.json");
        let stored = std::fs::read_to_string(&path).unwrap();
        // Issue 20, item 19: a value edited, digest and hash kept.
        std::fs::write(&path, stored.replace("1.5", "0.5")).unwrap();
        let not_ours = |run: &RunDir| match run.load_partial::<Vec<f64>>("r.json").unwrap() {
            Loaded::NotOurs(why) => why,
            other => panic!("reused: {other:?}"),
        };
        assert!(not_ours(&run).contains("hash"));
        // Another run's digest (with its own valid hash), another shape, a FIFO.
        let other = RunDir::open(&d.path().join("other"), &fp(6), Mode::Fresh).unwrap();
        other.store_partial("r.json", &vec![9.0f64]).unwrap();
        std::fs::copy(d.path().join("other/partial/r.json"), &path).unwrap();
        assert!(not_ours(&run).contains("another run"));
        std::fs::write(&path, b"[1, 2, 3]").unwrap();
        not_ours(&run);
        std::fs::remove_file(&path).unwrap();
        let ok = std::process::Command::new("mkfifo")
            .arg(&path)
            .status()
            .unwrap()
            .success();
        assert!(ok);
        assert!(not_ours(&run).contains("FIFO"));
    }

    #[test]
    fn bookkeeping_files_that_are_links_are_refused() {
        let d = tempfile::tempdir().unwrap();
        let run = d.path().join("run");
        std::fs::create_dir(&run).unwrap();
        std::fs::write(d.path().join("precious"), b"mine").unwrap();
        for name in [FINGERPRINT_FILE, MANIFEST_FILE] {
            let link = run.join(name);
            std::os::unix::fs::symlink("../precious", &link).unwrap();
            let e = RunDir::open(&run, &fp(1), Mode::Overwrite).unwrap_err();
            assert!(matches!(e, RunDirError::NotOurs { .. }), "{e}");
            assert!(e.to_string().contains(name), "{e}");
            std::fs::remove_file(&link).unwrap();
        }
        assert_eq!(std::fs::read(d.path().join("precious")).unwrap(), b"mine");
    }

    #[test]
    fn a_corrupt_fingerprint_is_an_error_that_overwrite_replaces() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join(FINGERPRINT_FILE), b"{not json").unwrap();
        let e = RunDir::open(d.path(), &fp(1), Mode::Fresh).unwrap_err();
        assert!(matches!(e, RunDirError::BadFingerprint { .. }), "{e}");
        // Without a manifest it is not known to be tclrl's: nothing removed.
        let r = RunDir::open(d.path(), &fp(1), Mode::Overwrite).unwrap();
        assert_eq!(r.found(), &Found::ForeignFiles);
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

    #[test]
    fn no_error_repeats_its_cause() {
        let e = io_err(Path::new("run/x.json"))(std::io::Error::new(
            std::io::ErrorKind::PermissionDenied,
            "permission denied",
        ));
        assert_eq!(error_text::repeated_cause(&e), None);
        assert_eq!(error_text::chain(&e), "run/x.json: permission denied");
    }
}
