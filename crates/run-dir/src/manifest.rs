//! `.tclrl-outputs.json`: every file and directory the runs of a run
//! directory wrote, so that replacing a run removes exactly those and
//! nothing the user put there.
//!
//! An entry is recorded before its file is renamed into place, so a crash
//! cannot leave an output that is not listed; an entry whose file is missing
//! (the crash came first) is harmless. A file is removed only while it is
//! still what tclrl wrote: an output with the recorded size and SHA-256, a
//! partial result whose content matches its stored hash, a journal that
//! starts with a journal header. Directories are removed only when tclrl
//! created them and they are empty; nothing is ever removed recursively,
//! and no path through a symbolic link is followed.

use std::collections::{BTreeMap, BTreeSet};
use std::io::{self, BufRead, BufReader, Read};
use std::path::{Component, Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::{hex, io_err, RunDirError};

/// The manifest's file name inside a run directory.
pub const MANIFEST_FILE: &str = ".tclrl-outputs.json";

/// Largest manifest read (a run lists tens to thousands of files).
const MAX_MANIFEST_BYTES: u64 = 64 << 20;

/// What a run directory's runs wrote (paths relative, `/`-separated).
#[derive(Debug, Default, Clone, Serialize, Deserialize)]
pub(crate) struct Manifest {
    pub files: BTreeMap<String, Entry>,
    /// Directories tclrl created.
    pub dirs: BTreeSet<String>,
}

/// How a listed file is recognised as still being what tclrl wrote.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub(crate) enum Entry {
    /// A result file: this size and content.
    Output { size: u64, sha256: String },
    /// A partial result (rewritten often): its content matches its hash.
    Partial,
    /// A journal (appended to): it starts with a journal header.
    Journal,
}

/// What removing a manifest's files did.
#[derive(Debug, Default)]
pub(crate) struct Cleaned {
    pub removed: usize,
    /// Listed files that changed since tclrl wrote them (kept).
    pub changed: Vec<String>,
}

impl Manifest {
    /// The manifest of `dir`, if it has a readable one.
    pub fn read(dir: &Path) -> Option<Manifest> {
        let path = dir.join(MANIFEST_FILE);
        let meta = std::fs::symlink_metadata(&path).ok()?;
        if !meta.file_type().is_file() || meta.len() > MAX_MANIFEST_BYTES {
            return None;
        }
        let bytes = std::fs::read(&path).ok()?;
        serde_json::from_slice(&bytes).ok()
    }

    /// Write the manifest of `dir` atomically.
    pub fn save(&self, dir: &Path) -> Result<(), RunDirError> {
        let json = serde_json::to_vec_pretty(self).expect("a manifest always serialises");
        Ok(outfile::write_atomic(&dir.join(MANIFEST_FILE), &json)?)
    }

    /// Every directory temporaries of this manifest's files may be in.
    pub fn directories(&self, dir: &Path) -> BTreeSet<PathBuf> {
        let mut out: BTreeSet<PathBuf> = self.dirs.iter().filter_map(|d| inside(dir, d)).collect();
        for f in self.files.keys() {
            if let Some(parent) = inside(dir, f).and_then(|p| p.parent().map(Path::to_path_buf)) {
                out.insert(parent);
            }
        }
        out
    }

    /// Remove the listed files that are still what tclrl wrote, then the
    /// listed directories that are empty (deepest first).
    pub fn clean(&self, dir: &Path) -> Result<Cleaned, RunDirError> {
        let mut cleaned = Cleaned::default();
        for (rel, entry) in &self.files {
            let Some(path) = inside(dir, rel) else {
                cleaned.changed.push(rel.clone());
                continue;
            };
            let meta = match std::fs::symlink_metadata(&path) {
                Ok(m) => m,
                Err(e) if e.kind() == io::ErrorKind::NotFound => continue,
                Err(e) => return Err(io_err(&path)(e)),
            };
            if !meta.file_type().is_file() || !still_ours(&path, meta.len(), entry) {
                cleaned.changed.push(rel.clone());
                continue;
            }
            match std::fs::remove_file(&path) {
                Ok(()) => cleaned.removed += 1,
                Err(e) if e.kind() == io::ErrorKind::NotFound => {}
                Err(e) => return Err(io_err(&path)(e)),
            }
        }
        let mut dirs: Vec<&String> = self.dirs.iter().collect();
        dirs.sort_by_key(|d| std::cmp::Reverse(d.matches('/').count()));
        for rel in dirs {
            if let Some(path) = inside(dir, rel) {
                if std::fs::symlink_metadata(&path).is_ok_and(|m| m.file_type().is_dir()) {
                    // Fails, and keeps it, unless it is empty.
                    let _ = std::fs::remove_dir(&path);
                }
            }
        }
        Ok(cleaned)
    }
}

/// `dir/rel` when `rel` is a plain relative path (no `..`, not absolute)
/// whose every directory below `dir` is a real directory, not a link: a
/// forged or stale entry never reaches outside the run directory.
fn inside(dir: &Path, rel: &str) -> Option<PathBuf> {
    let rel = Path::new(rel);
    if rel.components().any(|c| !matches!(c, Component::Normal(_))) || rel.as_os_str().is_empty() {
        return None;
    }
    let mut path = dir.to_path_buf();
    let mut parts = rel.components().peekable();
    while let Some(c) = parts.next() {
        path.push(c);
        if parts.peek().is_some() && !std::fs::symlink_metadata(&path).is_ok_and(|m| m.is_dir()) {
            return None;
        }
    }
    Some(path)
}

fn still_ours(path: &Path, len: u64, entry: &Entry) -> bool {
    match entry {
        Entry::Output { size, sha256 } => {
            len == *size && file_sha256(path, *size).is_some_and(|h| &h == sha256)
        }
        Entry::Partial => std::fs::read(path)
            .ok()
            .is_some_and(|b| crate::partial_is_intact(&b)),
        Entry::Journal => std::fs::File::open(path).ok().is_some_and(|f| {
            let mut first = String::new();
            BufReader::new(f.take(4096))
                .read_line(&mut first)
                .is_ok_and(|_| crate::journal::is_header(&first))
        }),
    }
}

/// SHA-256 (hex) of the first `size` bytes of `path`.
fn file_sha256(path: &Path, size: u64) -> Option<String> {
    let mut hasher = Sha256::new();
    let mut f = std::fs::File::open(path).ok()?.take(size);
    io::copy(&mut f, &mut hasher).ok()?;
    Some(hex(&hasher.finalize()))
}
