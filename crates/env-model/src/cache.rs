//! Modelica sources exported to FMUs on first use, cached per user, and the
//! feeder's own source embedded in the binary (so a front end without a
//! checkout, such as the Python wheel, can still make the feeder's FMU).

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

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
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
