//! Modelica sources exported to FMUs on first use, cached per user, and the
//! feeder's own source embedded in the binary (so a front end without a
//! checkout, such as the Python wheel, can still make the feeder's FMU).
//!
//! The user cache ([`cache_dir`]) holds only this, and [`clean_exports`]
//! and `fmi2::unpack_cache::clean` remove only this (a user's files that
//! happen to be there, with `TCLRL_CACHE_DIR=.` say, are left alone):
//!
//! * `unpacked/`: FMUs unpacked once per archive by fmi2's unpack cache
//!   ([`unpack_dir`]; its layout is in `fmi2::unpack_cache`: `<sha256>/`
//!   holding a manifest, `<sha256>.lock`, `.tmp-<pid>-XXXXXX/`).
//! * `fmus/<Class>-<key>.fmu`: FMUs exported from Modelica sources
//!   ([`cached_export_with`]): `<Class>` the class name with every
//!   character but ASCII letters and digits replaced by `_`, `<key>` 16
//!   hex digits of the export key; made by tclrl's exporter (their
//!   `generationTool`). `.<Class>-<key>.<pid>.tmp.fmu` while one is
//!   exported.
//! * `sources/<name>-<digest>.mo`: the feeder source built into the binary
//!   ([`embedded_feeder_fmu`]), `<digest>` the first 16 hex digits of the
//!   file's own SHA-256 (`.<name>-<digest>.mo.tmp-<pid>-<n>.mo` while it is
//!   written).

use std::path::{Path, PathBuf};
use std::time::Instant;

use sha2::{Digest, Sha256};

use modelica_fmu::StructuralParameters;

use crate::ModelError;

/// `modelica/TCLGrid.mo`, the feeder's Modelica source, as built into this binary.
pub const FEEDER_MODELICA: &str = include_str!("../../../modelica/TCLGrid.mo");

/// The feeder's class in [`FEEDER_MODELICA`].
pub const FEEDER_CLASS: &str = "TCLGrid.Feeder";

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

/// Where FMUs are unpacked (fmi2's unpack cache).
pub fn unpack_dir() -> PathBuf {
    cache_dir().join("unpacked")
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Hex digits in an exported FMU's key and a source's digest.
const KEY_HEX_DIGITS: usize = 16;

fn is_key(text: &str) -> bool {
    text.len() == KEY_HEX_DIGITS && text.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f'))
}

/// `<Class>-<key>` as [`cached_export_with`] names an FMU.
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
        && std::fs::read(path).is_ok_and(|text| hex(&Sha256::digest(&text)[..8]) == digest)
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

/// What [`clean_exports`] did.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct ExportsCleaned {
    /// Exported FMUs, sources and partial writes of gone processes removed.
    pub removed: Vec<PathBuf>,
    /// Bytes they held.
    pub bytes: u64,
    /// Files in `fmus/` and `sources/` that are not of the cache's layout
    /// (see the module docs): left as they are.
    pub foreign: Vec<PathBuf>,
}

/// Removes the exported FMUs (`fmus/`) and sources (`sources/`) of the
/// cache at `root`, and only those (see the module docs). An exported FMU
/// in use stays valid: a loaded library and an open archive outlive their
/// file's removal, and the next run exports it again.
pub fn clean_exports(root: &Path) -> Result<ExportsCleaned, ModelError> {
    let mut report = ExportsCleaned::default();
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
            let ours = regular
                && match (sub, partial) {
                    (_, Some(pid)) => !alive(pid),
                    ("fmus", None) => is_export(&name, &path),
                    _ => is_source(&name, &path),
                };
            if ours {
                std::fs::remove_file(&path).map_err(|e| ModelError::Io {
                    what: "removing",
                    path: path.clone(),
                    source: e,
                })?;
                report.bytes += meta.map_or(0, |m| m.len());
                report.removed.push(path);
            } else if partial.is_none() {
                report.foreign.push(path);
            }
        }
    }
    Ok(report)
}

/// The FMU of `class` in `source`, exported on first use and again
/// whenever the source or the exporter changes: the cache key hashes the
/// source text, the class name, `exporter_id` (the CLI passes its binary's
/// size and modification time, the Python module its extension's) and the
/// crate version. Exporting compiles C, so it needs a C compiler (`$CC` or
/// `cc`); a cached FMU does not.
pub fn cached_export(
    source: &Path,
    class: &str,
    exporter_id: &[u8],
    quiet: bool,
) -> Result<PathBuf, ModelError> {
    cached_export_with(
        source,
        class,
        &StructuralParameters::new(),
        exporter_id,
        quiet,
    )
}

/// [`cached_export`] with structural parameters fixed at export (e.g.
/// `n = 200`, the feeder's number of TCLs), which are part of the cache key.
pub fn cached_export_with(
    source: &Path,
    class: &str,
    structural: &StructuralParameters,
    exporter_id: &[u8],
    quiet: bool,
) -> Result<PathBuf, ModelError> {
    let text = infile::read(source, infile::MODELICA_SOURCE)?;
    let mut h = Sha256::new();
    h.update(&text);
    h.update(class.as_bytes());
    h.update(exporter_id);
    h.update(env!("CARGO_PKG_VERSION").as_bytes());
    for (name, value) in structural {
        h.update(format!("\n{name}={value}").as_bytes());
    }
    let key = hex(&h.finalize()[..8]);
    let dir = cache_dir().join("fmus");
    let safe: String = class
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    let path = dir.join(format!("{safe}-{key}.fmu"));
    if path.is_file() {
        return Ok(path);
    }
    std::fs::create_dir_all(&dir).map_err(|e| ModelError::Io {
        what: "creating",
        path: dir.clone(),
        source: e,
    })?;
    // Exported beside its final name and renamed into place: a concurrent
    // process (another worker, another notebook) never opens half an FMU.
    let tmp = dir.join(format!(".{safe}-{key}.{}.tmp.fmu", std::process::id()));
    let started = Instant::now();
    let exported = modelica_fmu::export_with(
        source,
        class,
        structural,
        &tmp,
        &fmu_codegen::BuildOptions::default(),
    )
    .map_err(|e| ModelError::Export {
        class: class.to_string(),
        source_path: source.to_path_buf(),
        source: Box::new(e),
    });
    if let Err(e) = exported {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, &path).map_err(|e| ModelError::Io {
        what: "moving the FMU to",
        path: path.clone(),
        source: e,
    })?;
    if !quiet {
        eprintln!(
            "exported {class} from {} to {} in {:.2} s",
            source.display(),
            path.display(),
            started.elapsed().as_secs_f64()
        );
    }
    Ok(path)
}

/// The feeder's FMU exported from [`FEEDER_MODELICA`] into the cache on
/// first use (the source is written to `<cache>/sources/` first, so export
/// messages can point at its lines).
pub fn embedded_feeder_fmu(exporter_id: &[u8], quiet: bool) -> Result<PathBuf, ModelError> {
    embedded_feeder_fmu_sized(None, exporter_id, quiet)
}

/// [`embedded_feeder_fmu`] with `tcls` TCLs (the structural parameter `n`;
/// None: the source's default, the paper's 20).
pub fn embedded_feeder_fmu_sized(
    tcls: Option<usize>,
    exporter_id: &[u8],
    quiet: bool,
) -> Result<PathBuf, ModelError> {
    let digest = hex(&Sha256::digest(FEEDER_MODELICA.as_bytes())[..8]);
    let source = cache_dir()
        .join("sources")
        .join(format!("TCLGrid-{digest}.mo"));
    let current = std::fs::read(&source).is_ok_and(|t| t == FEEDER_MODELICA.as_bytes());
    if !current {
        let dir = source.parent().unwrap_or(Path::new("."));
        std::fs::create_dir_all(dir).map_err(|e| ModelError::Io {
            what: "creating",
            path: dir.to_path_buf(),
            source: e,
        })?;
        outfile::write_atomic(&source, FEEDER_MODELICA.as_bytes())?;
    }
    let mut structural = StructuralParameters::new();
    if let Some(n) = tcls {
        structural.insert("n".to_string(), n as i64);
    }
    cached_export_with(&source, FEEDER_CLASS, &structural, exporter_id, quiet)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_embedded_feeder_source_declares_the_feeder_class() {
        assert!(FEEDER_MODELICA.contains("package TCLGrid"));
        assert!(FEEDER_MODELICA.contains("model Feeder"));
    }

    #[test]
    fn a_missing_source_is_reported_with_its_path() {
        let e = cached_export(Path::new("/nonexistent/M.mo"), "M", b"", true)
            .err()
            .unwrap();
        assert!(
            e.to_string().starts_with("reading /nonexistent/M.mo"),
            "{e}"
        );
    }
}
