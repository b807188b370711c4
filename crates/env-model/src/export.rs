//! Modelica sources exported to FMUs, each export named by one content
//! key ([`export_key`]: the source text, the class, the structural
//! parameters and the exporter's build identity), whether it goes into the
//! user cache (`fmus/<Class>-<key>.fmu`, the key in the name) or is the
//! checkout's `fmus/Feeder.fmu` (the key beside it, see [`crate::checkout`]);
//! and the feeder's own source embedded in the binary, so a front end
//! without a checkout (the Python wheel) can still make the feeder's FMU.

use std::path::{Path, PathBuf};
use std::time::Instant;

use sha2::{Digest, Sha256};

use modelica_fmu::StructuralParameters;

use crate::cache::{hex, KEY_HEX_DIGITS};
use crate::ModelError;

/// `modelica/TCLGrid.mo`, the feeder's Modelica source, as built into this binary.
pub const FEEDER_MODELICA: &str = include_str!("../../../modelica/TCLGrid.mo");

/// The feeder's class in [`FEEDER_MODELICA`].
pub const FEEDER_CLASS: &str = "TCLGrid.Feeder";

/// What made an export: a hash of the exporter's sources, its C runtime
/// and its Modelica front end's version, computed when this crate is built
/// (see `build.rs`). Two builds of the same sources agree, so a rebuilt
/// binary reuses the cache; any change to the exporter exports again.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExporterIdentity(String);

impl ExporterIdentity {
    /// The exporter linked into this binary.
    pub fn of_this_build() -> Self {
        ExporterIdentity(env!("TCLRL_EXPORTER_IDENTITY").to_string())
    }

    /// Any identity (tests make a changed exporter with one).
    pub fn new(text: impl Into<String>) -> Self {
        ExporterIdentity(text.into())
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }
}

/// The key of exporting `class` of `source_text` with `structural` fixed,
/// by `exporter`: [`KEY_HEX_DIGITS`] hex digits of a SHA-256 over
/// length-prefixed fields (no two inputs share a byte stream).
pub fn export_key(
    source_text: &[u8],
    class: &str,
    structural: &StructuralParameters,
    exporter: &ExporterIdentity,
) -> String {
    let mut h = Sha256::new();
    let mut field = |bytes: &[u8]| {
        h.update((bytes.len() as u64).to_le_bytes());
        h.update(bytes);
    };
    field(b"tclrl export key 1");
    field(source_text);
    field(class.as_bytes());
    field(exporter.as_str().as_bytes());
    for (name, value) in structural {
        field(format!("{name}={value}").as_bytes());
    }
    hex(&h.finalize()[..KEY_HEX_DIGITS / 2])
}

/// `class` with every character but ASCII letters and digits replaced by `_`.
pub(crate) fn file_stem(class: &str) -> String {
    class
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect()
}

/// Export `class` of `source` to `out` through a temporary file beside it
/// renamed into place: a concurrent process (another worker, another
/// notebook) never opens half an FMU. Says so on stderr unless `quiet`.
pub(crate) fn export_to(
    source: &Path,
    class: &str,
    structural: &StructuralParameters,
    out: &Path,
    quiet: bool,
) -> Result<(), ModelError> {
    let dir = out.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| ModelError::Io {
        what: "creating",
        path: dir.to_path_buf(),
        source: e,
    })?;
    let name = out
        .file_stem()
        .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
    let tmp = dir.join(format!(".{name}.{}.tmp.fmu", std::process::id()));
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
    std::fs::rename(&tmp, out).map_err(|e| ModelError::Io {
        what: "moving the FMU to",
        path: out.to_path_buf(),
        source: e,
    })?;
    if !quiet {
        eprintln!(
            "exported {class} from {} to {} in {:.2} s",
            source.display(),
            out.display(),
            started.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

/// The FMU of `class` in `source` with `structural` fixed, in the cache at
/// `cache` (`fmus/<Class>-<key>.fmu`), exported on first use and again
/// whenever the key changes. Exporting compiles C, so it needs a C
/// compiler (`$CC` or `cc`); a cached FMU does not.
pub fn cached_export(
    cache: &Path,
    source: &Path,
    class: &str,
    structural: &StructuralParameters,
    exporter: &ExporterIdentity,
    quiet: bool,
) -> Result<PathBuf, ModelError> {
    let text = infile::read(source, infile::MODELICA_SOURCE)?;
    let key = export_key(&text, class, structural, exporter);
    let path = cache
        .join("fmus")
        .join(format!("{}-{key}.fmu", file_stem(class)));
    if !path.is_file() {
        export_to(source, class, structural, &path, quiet)?;
    }
    Ok(path)
}

/// The feeder's FMU of `tcls` TCLs (the structural parameter `n`; None:
/// the source's default, the paper's 20) exported from [`FEEDER_MODELICA`]
/// into the cache at `cache` on first use (the source is written to
/// `sources/` first, so export messages can point at its lines).
pub fn embedded_feeder_fmu(
    cache: &Path,
    tcls: Option<usize>,
    exporter: &ExporterIdentity,
    quiet: bool,
) -> Result<PathBuf, ModelError> {
    let digest = hex(&Sha256::digest(FEEDER_MODELICA.as_bytes())[..KEY_HEX_DIGITS / 2]);
    let source = cache.join("sources").join(format!("TCLGrid-{digest}.mo"));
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
    cached_export(cache, &source, FEEDER_CLASS, &structural, exporter, quiet)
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
        let e = cached_export(
            Path::new("/nonexistent-cache"),
            Path::new("/nonexistent/M.mo"),
            "M",
            &StructuralParameters::new(),
            &ExporterIdentity::new("a"),
            true,
        )
        .err()
        .unwrap();
        assert!(
            e.to_string().starts_with("reading /nonexistent/M.mo"),
            "{e}"
        );
    }

    #[test]
    fn the_export_key_changes_with_each_of_its_inputs() {
        let a = ExporterIdentity::new("a");
        let none = StructuralParameters::new();
        let n2: StructuralParameters = [("n".to_string(), 2)].into_iter().collect();
        let key = export_key(b"model M end M;", "M", &none, &a);
        assert_eq!(key.len(), KEY_HEX_DIGITS);
        assert_eq!(key, export_key(b"model M end M;", "M", &none, &a));
        for other in [
            export_key(b"model M  end M;", "M", &none, &a),
            export_key(b"model M end M;", "N", &none, &a),
            export_key(b"model M end M;", "M", &n2, &a),
            export_key(b"model M end M;", "M", &none, &ExporterIdentity::new("b")),
        ] {
            assert_ne!(key, other);
        }
    }

    #[test]
    fn this_build_has_a_sha256_identity() {
        let id = ExporterIdentity::of_this_build();
        assert_eq!(id.as_str().len(), 64, "{id:?}");
    }
}
