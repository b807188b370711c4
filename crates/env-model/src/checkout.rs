//! The checkout's feeder FMU: inside a project (a directory holding
//! `modelica/TCLGrid.mo`, or below one) the feeder runs on
//! `fmus/Feeder.fmu`, exported from that source and exported again
//! whenever its [`export_key`] changes (the source, or the exporter).
//!
//! The key is kept beside the FMU, in `fmus/.Feeder.fmu.export-key`
//! (`<key> <sha256 of the FMU>`), not inside the archive: the FMU stays
//! byte for byte what the exporter writes (the SHA-256 a run's fingerprint
//! records, the same as `tclrl export` gives), and the FMU's own digest in
//! the record tells an FMU tclrl exported from one put there by hand.
//! `fmus/` is tclrl's output directory: an FMU there without a matching
//! record (a copy, an older tclrl's export) is replaced by a fresh export.

use std::path::{Path, PathBuf};

use modelica_fmu::StructuralParameters;

use crate::export::{export_key, export_to, ExporterIdentity, FEEDER_CLASS};
use crate::ModelError;

/// The feeder model inside a project.
pub const FEEDER_SOURCE: &str = "modelica/TCLGrid.mo";
/// The feeder FMU inside a project.
pub const FEEDER_FMU: &str = "fmus/Feeder.fmu";

/// The project this process runs in: the current directory or the nearest
/// of its ancestors holding the feeder model ([`FEEDER_SOURCE`]). Never the
/// directory the binary was built from: an installed binary run elsewhere
/// has no project and uses the user cache.
pub fn project_root() -> Option<PathBuf> {
    let cwd = std::env::current_dir().ok()?;
    cwd.ancestors()
        .find(|d| d.join(FEEDER_SOURCE).is_file())
        .map(Path::to_path_buf)
}

/// The record of the export key beside `fmu`.
pub fn key_file(fmu: &Path) -> PathBuf {
    let name = fmu
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    fmu.with_file_name(format!(".{name}.export-key"))
}

/// `<key> <sha256>` as [`key_file`] holds it.
fn record(key: &str, fmu: &Path) -> Result<String, ModelError> {
    let digest = fmi2::unpack_cache::sha256_file(fmu).map_err(|e| ModelError::Open {
        path: fmu.to_path_buf(),
        source: Box::new(e),
    })?;
    Ok(format!("{key} {digest}\n"))
}

/// `fmus/Feeder.fmu` of the project at `root`, exported first when its
/// record is missing or does not match (see the module docs).
pub fn checkout_feeder_fmu(
    root: &Path,
    exporter: &ExporterIdentity,
    quiet: bool,
) -> Result<PathBuf, ModelError> {
    let source = root.join(FEEDER_SOURCE);
    let fmu = root.join(FEEDER_FMU);
    let structural = StructuralParameters::new();
    let text = infile::read(&source, infile::MODELICA_SOURCE)?;
    let key = export_key(&text, FEEDER_CLASS, &structural, exporter);
    let recorded = std::fs::read_to_string(key_file(&fmu)).ok();
    let current =
        fmu.is_file() && recorded.is_some_and(|r| record(&key, &fmu).is_ok_and(|now| now == r));
    if !current {
        export_to(&source, FEEDER_CLASS, &structural, &fmu, quiet)?;
        outfile::write_atomic(&key_file(&fmu), record(&key, &fmu)?.as_bytes())?;
    }
    Ok(fmu)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A project whose "feeder" is a one-state model (fast to export).
    fn project() -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("modelica")).unwrap();
        std::fs::write(
            dir.path().join(FEEDER_SOURCE),
            "package TCLGrid\n  model Feeder\n    parameter Real a = 1;\n    Real x(start = 1, fixed = true);\n  equation\n    der(x) = -a * x;\n  end Feeder;\nend TCLGrid;\n",
        )
        .unwrap();
        dir
    }

    fn modified(p: &Path) -> std::time::SystemTime {
        std::fs::metadata(p).unwrap().modified().unwrap()
    }

    #[test]
    fn the_checkout_fmu_is_exported_again_when_the_exporter_or_the_source_changes() {
        let dir = project();
        let a = ExporterIdentity::new("exporter a");
        let fmu = checkout_feeder_fmu(dir.path(), &a, true).unwrap();
        assert!(key_file(&fmu).is_file());
        let first = modified(&fmu);
        std::thread::sleep(std::time::Duration::from_millis(20));
        assert_eq!(checkout_feeder_fmu(dir.path(), &a, true).unwrap(), fmu);
        assert_eq!(modified(&fmu), first, "reused under the same exporter");
        let b = ExporterIdentity::new("exporter b");
        checkout_feeder_fmu(dir.path(), &b, true).unwrap();
        let second = modified(&fmu);
        assert!(second > first, "exported again for another exporter");
        let source = dir.path().join(FEEDER_SOURCE);
        let text = std::fs::read_to_string(&source).unwrap();
        std::fs::write(&source, text.replace("a = 1", "a = 2")).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(20));
        checkout_feeder_fmu(dir.path(), &b, true).unwrap();
        assert!(modified(&fmu) > second, "exported again for another source");
    }

    #[test]
    fn an_fmu_put_in_place_of_the_export_is_replaced() {
        let dir = project();
        let a = ExporterIdentity::new("exporter a");
        let fmu = checkout_feeder_fmu(dir.path(), &a, true).unwrap();
        let exported = std::fs::read(&fmu).unwrap();
        std::fs::write(&fmu, b"not the export").unwrap();
        checkout_feeder_fmu(dir.path(), &a, true).unwrap();
        assert_eq!(std::fs::read(&fmu).unwrap(), exported);
    }
}
