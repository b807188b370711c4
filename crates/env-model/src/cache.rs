//! The user cache ([`cache_dir`]) and what [`list`] and [`clean`] say is
//! tclrl's in it. The cache holds only this, and [`clean`] removes only
//! this (a user's files that happen to be there, with `TCLRL_CACHE_DIR=.`
//! say, are left alone and listed as such):
//!
//! * `unpacked/`: FMUs unpacked once per archive by fmi2's unpack cache
//!   ([`unpack_dir`]; its layout is in `fmi2::unpack_cache`: `<sha256>/`
//!   holding a manifest, `<sha256>.lock`, `.tmp-<pid>-XXXXXX/`).
//! * `fmus/<Class>-<key>.fmu`: FMUs exported from Modelica sources
//!   ([`crate::cached_export`]): `<Class>` the class name with every
//!   character but ASCII letters and digits replaced by `_`, `<key>` the
//!   16 hex digits of [`crate::export_key`]; made by tclrl's exporter
//!   (their `generationTool`). `.<Class>-<key>.<pid>.tmp.fmu` while one is
//!   exported.
//! * `sources/<name>-<digest>.mo`: the feeder source built into the binary
//!   ([`crate::embedded_feeder_fmu`]), `<digest>` the first 16 hex digits
//!   of the file's own SHA-256 (`.<name>-<digest>.mo.tmp-<pid>-<n>.mo`
//!   while it is written).

use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::ModelError;

/// Where exported models are cached: `$TCLRL_CACHE_DIR`, else
/// `$XDG_CACHE_HOME/tclrl`, else `~/.cache/tclrl`.
pub fn cache_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("TCLRL_CACHE_DIR").filter(|d| !d.is_empty()) {
        return PathBuf::from(d);
    }
    if let Some(d) = std::env::var_os("XDG_CACHE_HOME").filter(|d| !d.is_empty()) {
        return PathBuf::from(d).join("tclrl");
    }
    match std::env::var_os("HOME") {
        Some(h) => PathBuf::from(h).join(".cache/tclrl"),
        None => std::env::temp_dir().join("tclrl-cache"),
    }
}

/// Where FMUs are unpacked (fmi2's unpack cache) in the cache at `root`.
pub fn unpack_dir(root: &Path) -> PathBuf {
    root.join("unpacked")
}

pub(crate) fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Hex digits in an exported FMU's key and a source's digest.
pub(crate) const KEY_HEX_DIGITS: usize = 16;

fn is_key(text: &str) -> bool {
    text.len() == KEY_HEX_DIGITS && text.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f'))
}

/// `<Class>-<key>` as [`crate::cached_export`] names an FMU.
fn is_export_stem(stem: &str) -> bool {
    stem.rsplit_once('-').is_some_and(|(class, key)| {
        !class.is_empty()
            && class
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_')
            && is_key(key)
    })
}

/// Whether process `pid` (decimal) is alive (Linux: `/proc/<pid>` exists).
fn alive(pid: &str) -> bool {
    Path::new("/proc").join(pid).exists()
}

/// The pid of a partial export `.<Class>-<key>.<pid>.tmp.fmu`.
fn partial_export_pid(name: &str) -> Option<&str> {
    let rest = name.strip_prefix('.')?.strip_suffix(".tmp.fmu")?;
    let (stem, pid) = rest.rsplit_once('.')?;
    (is_export_stem(stem) && !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
        .then_some(pid)
}

/// Whether `path`, named `<Class>-<key>.fmu`, was made by tclrl's exporter.
fn is_export(name: &str, path: &Path) -> bool {
    let tool = fmu_codegen::BuildOptions::default().generation_tool;
    // "tclrl fmu-codegen <version>": any version's.
    let ours = tool
        .rsplit_once(' ')
        .map_or(tool.as_str(), |(name, _)| name);
    name.strip_suffix(".fmu").is_some_and(is_export_stem)
        && fmi2::FmuArchive::read(path).is_ok_and(|a| {
            a.model_description()
                .generation_tool
                .as_deref()
                .is_some_and(|t| t.starts_with(ours))
        })
}

/// Whether `path`, named `<name>-<digest>.mo`, holds what its digest says.
fn is_source(name: &str, path: &Path) -> bool {
    let Some((_, digest)) = name.strip_suffix(".mo").and_then(|s| s.rsplit_once('-')) else {
        return false;
    };
    is_key(digest)
        && std::fs::read(path)
            .is_ok_and(|text| hex(&Sha256::digest(&text)[..KEY_HEX_DIGITS / 2]) == digest)
}

/// The pid of a partial source `.<name>-<digest>.mo.tmp-<pid>-<n>.mo`
/// (outfile's temporary name).
fn partial_source_pid(name: &str) -> Option<&str> {
    let rest = name.strip_prefix('.')?.strip_suffix(".mo")?;
    let (file, tmp) = rest.split_once(".mo.tmp-")?;
    let (pid, n) = tmp.split_once('-')?;
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    let digest_ok = file.rsplit_once('-').is_some_and(|(_, d)| is_key(d));
    (digest_ok && digits(pid) && digits(n)).then_some(pid)
}

/// What a file in `fmus/` or `sources/` is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Found {
    Export,
    Source,
    /// A partial write; `alive`: of a running process.
    Partial {
        alive: bool,
    },
    Foreign,
}

/// Every file of `fmus/` and `sources/` in the cache at `root`, sorted,
/// with what it is and its size.
fn export_files(root: &Path) -> Result<Vec<(PathBuf, Found, u64)>, ModelError> {
    let mut found = Vec::new();
    for sub in ["fmus", "sources"] {
        let dir = root.join(sub);
        let entries = match std::fs::read_dir(&dir) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => {
                return Err(ModelError::Io {
                    what: "reading",
                    path: dir,
                    source: e,
                })
            }
        };
        let mut files: Vec<(String, PathBuf)> = entries
            .flatten()
            .map(|e| (e.file_name().to_string_lossy().into_owned(), e.path()))
            .collect();
        files.sort();
        for (name, path) in files {
            let meta = std::fs::symlink_metadata(&path).ok();
            let regular = meta.as_ref().is_some_and(|m| m.is_file());
            let partial = match sub {
                "fmus" => partial_export_pid(&name),
                _ => partial_source_pid(&name),
            };
            let what = match (regular, sub, partial) {
                (false, _, _) => Found::Foreign,
                (_, _, Some(pid)) => Found::Partial { alive: alive(pid) },
                (_, "fmus", None) if is_export(&name, &path) => Found::Export,
                (_, "sources", None) if is_source(&name, &path) => Found::Source,
                _ => Found::Foreign,
            };
            found.push((path, what, meta.map_or(0, |m| m.len())));
        }
    }
    Ok(found)
}

/// What the cache holds that tclrl wrote.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EntryKind {
    /// An FMU unpacked by fmi2's unpack cache (`unpacked/<sha256>/`).
    Unpacked,
    /// An FMU exported from a Modelica source (`fmus/<Class>-<key>.fmu`).
    Exported,
    /// The built-in feeder source (`sources/<name>-<digest>.mo`).
    Source,
    /// A file being written by a running tclrl.
    Partial,
}

impl std::fmt::Display for EntryKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            EntryKind::Unpacked => "unpacked",
            EntryKind::Exported => "exported",
            EntryKind::Source => "source",
            EntryKind::Partial => "partial",
        })
    }
}

/// One thing the cache holds that tclrl wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CacheEntry {
    pub kind: EntryKind,
    pub path: PathBuf,
    pub bytes: u64,
}

/// Everything in the cache at `root` that tclrl wrote (see the module
/// docs), and nothing else: unpacked FMUs, exported FMUs, sources and
/// partial writes of running processes (a partial write of a process that
/// is gone is debris [`clean`] removes, listed too).
pub fn list(root: &Path) -> Result<Vec<CacheEntry>, ModelError> {
    let unpack = unpack_dir(root);
    let mut entries: Vec<CacheEntry> = fmi2::unpack_cache::entries(&unpack)
        .map_err(|e| ModelError::Cache {
            path: unpack.clone(),
            source: Box::new(e),
        })?
        .into_iter()
        .map(|(path, bytes)| CacheEntry {
            kind: EntryKind::Unpacked,
            path,
            bytes,
        })
        .collect();
    for (path, found, bytes) in export_files(root)? {
        let kind = match found {
            Found::Export => EntryKind::Exported,
            Found::Source => EntryKind::Source,
            Found::Partial { .. } => EntryKind::Partial,
            Found::Foreign => continue,
        };
        entries.push(CacheEntry { kind, path, bytes });
    }
    Ok(entries)
}

/// What [`clean`] did.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Cleaned {
    /// Unpacked FMUs removed.
    pub unpacked: Vec<PathBuf>,
    /// Exported FMUs, sources and partial writes of gone processes removed.
    pub exports: Vec<PathBuf>,
    /// Bytes they held.
    pub bytes: u64,
    /// Unpacked FMUs kept because a running tclrl is using them.
    pub in_use: Vec<PathBuf>,
    /// Files that are not of the cache's layout (see the module docs):
    /// left as they are.
    pub foreign: Vec<PathBuf>,
}

/// Removes what tclrl wrote into the cache at `root` and no running tclrl
/// is using, and only that (see the module docs), then `fmus/` and
/// `sources/` if that left them empty. The unpack cache's lock files stay
/// (see `fmi2::unpack_cache::clean`). An exported FMU in use stays valid:
/// a loaded library and an open archive outlive their file's removal, and
/// the next run exports it again.
pub fn clean(root: &Path) -> Result<Cleaned, ModelError> {
    let unpack = unpack_dir(root);
    let unpacked = fmi2::unpack_cache::clean(&unpack).map_err(|e| ModelError::Cache {
        path: unpack.clone(),
        source: Box::new(e),
    })?;
    let mut report = Cleaned {
        unpacked: unpacked.removed,
        bytes: unpacked.bytes,
        in_use: unpacked.in_use,
        foreign: unpacked.foreign,
        ..Cleaned::default()
    };
    for (path, found, bytes) in export_files(root)? {
        match found {
            Found::Export | Found::Source | Found::Partial { alive: false } => {
                std::fs::remove_file(&path).map_err(|e| ModelError::Io {
                    what: "removing",
                    path: path.clone(),
                    source: e,
                })?;
                report.bytes += bytes;
                report.exports.push(path);
            }
            Found::Partial { alive: true } => {}
            Found::Foreign => report.foreign.push(path),
        }
    }
    for sub in ["fmus", "sources"] {
        // Only a directory this clean emptied; the removal fails, leaving
        // it, unless it is empty now.
        let dir = root.join(sub);
        if report.exports.iter().any(|p| p.parent() == Some(&dir)) {
            let _ = std::fs::remove_dir(&dir);
        }
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn list_and_clean_see_only_what_tclrl_writes() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path();
        let text = b"package P end P;";
        let digest = hex(&Sha256::digest(text)[..KEY_HEX_DIGITS / 2]);
        let source = root.join(format!("sources/P-{digest}.mo"));
        // A partial export of a process that is gone (no pid is this large).
        let partial = root.join("fmus/.M-0123456789abcdef.4294967295.tmp.fmu");
        let users = [
            root.join("sources/Mine.mo"),
            root.join("fmus/notes.txt"),
            root.join("README.md"),
        ];
        for p in [&source, &partial].into_iter().chain(&users) {
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(p, text).unwrap();
        }
        let listed: Vec<(EntryKind, PathBuf)> = list(root)
            .unwrap()
            .into_iter()
            .map(|e| (e.kind, e.path))
            .collect();
        assert_eq!(
            listed,
            [
                (EntryKind::Partial, partial.clone()),
                (EntryKind::Source, source.clone())
            ]
        );
        let report = clean(root).unwrap();
        assert_eq!(report.exports, [partial.clone(), source.clone()]);
        assert_eq!(report.foreign, [users[1].clone(), users[0].clone()]);
        assert!(list(root).unwrap().is_empty());
        for p in &users {
            assert_eq!(std::fs::read(p).unwrap(), text, "{}", p.display());
        }
    }

    #[test]
    fn clean_leaves_an_empty_directory_it_did_not_empty() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("fmus")).unwrap();
        let report = clean(dir.path()).unwrap();
        assert!(report.exports.is_empty());
        assert!(dir.path().join("fmus").is_dir());
    }
}
