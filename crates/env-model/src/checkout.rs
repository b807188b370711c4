//! The checkout's feeder FMU: inside a project (a directory holding
//! `modelica/TCLGrid.mo`, or below one) the feeder runs on
//! `fmus/Feeder.fmu`, exported from that source and exported again
//! whenever its [`export_key`] changes (the source, or the exporter).
//!
//! The key is kept beside the FMU, in `fmus/.Feeder.fmu.export-key`
//! (`<key> <sha256 of the FMU>[ <parameter>=<value>...]`), not inside the
//! archive: the FMU stays byte for byte what the exporter writes (the
//! SHA-256 a run's fingerprint records, the same as `tclrl export` gives),
//! and the FMU's own digest in the record tells an FMU tclrl exported from
//! one put there by hand. The structural parameters it was exported with
//! (`tclrl export --param n=200 -o fmus/Feeder.fmu` records them too) are
//! kept when it is exported again. `fmus/` is tclrl's output directory: an
//! FMU there without a matching record (a copy, an older tclrl's export) is
//! replaced by a fresh export.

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

/// What [`key_file`] holds: the export key, the FMU's SHA-256 and the
/// structural parameters of the export.
#[derive(Debug, PartialEq)]
struct Record {
    key: String,
    digest: String,
    structural: StructuralParameters,
}

impl Record {
    /// The record of `fmu`, just exported with `structural` under `key`.
    fn of(
        key: String,
        fmu: &Path,
        structural: &StructuralParameters,
    ) -> Result<Record, ModelError> {
        let digest = fmi2::unpack_cache::sha256_file(fmu).map_err(|e| ModelError::Open {
            path: fmu.to_path_buf(),
            source: Box::new(e),
        })?;
        Ok(Record {
            key,
            digest,
            structural: structural.clone(),
        })
    }

    fn text(&self) -> String {
        let mut line = format!("{} {}", self.key, self.digest);
        for (name, value) in &self.structural {
            line.push_str(&format!(" {name}={value}"));
        }
        line.push('\n');
        line
    }

    /// `None` for anything that is not a record (then the FMU is exported
    /// again, as without one).
    fn parse(text: &str) -> Option<Record> {
        let mut words = text.split_whitespace();
        let key = words.next()?.to_string();
        let digest = words.next()?.to_string();
        let mut structural = StructuralParameters::new();
        for w in words {
            let (name, value) = w.split_once('=')?;
            structural.insert(name.to_string(), value.parse().ok()?);
        }
        Some(Record {
            key,
            digest,
            structural,
        })
    }

    fn write(&self, fmu: &Path) -> Result<(), ModelError> {
        Ok(outfile::write_atomic(
            &key_file(fmu),
            self.text().as_bytes(),
        )?)
    }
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
    let text = infile::read(&source, infile::MODELICA_SOURCE)?;
    let digest = fmu
        .is_file()
        .then(|| fmi2::unpack_cache::sha256_file(&fmu).ok())
        .flatten();
    // The record of this very file, if there is one.
    let recorded = std::fs::read_to_string(key_file(&fmu))
        .ok()
        .and_then(|r| Record::parse(&r))
        .filter(|r| Some(&r.digest) == digest.as_ref());
    let structural = recorded
        .as_ref()
        .map_or_else(StructuralParameters::new, |r| r.structural.clone());
    let key = export_key(&text, FEEDER_CLASS, &structural, exporter);
    if recorded.is_none_or(|r| r.key != key) {
        export_to(&source, FEEDER_CLASS, &structural, &fmu, quiet)?;
        Record::of(key, &fmu, &structural)?.write(&fmu)?;
    }
    Ok(fmu)
}

/// After `tclrl export` wrote `fmu`: when that is the checkout's feeder
/// FMU exported from the checkout's feeder source, record its key (and
/// its structural parameters), so that runs use it as it is until the
/// source or the exporter changes. Anything else is left alone.
pub fn record_export(
    root: &Path,
    source: &Path,
    class: &str,
    structural: &StructuralParameters,
    fmu: &Path,
    exporter: &ExporterIdentity,
) -> Result<(), ModelError> {
    let same = |a: &Path, b: &Path| match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if class != FEEDER_CLASS
        || !same(source, &root.join(FEEDER_SOURCE))
        || !same(fmu, &root.join(FEEDER_FMU))
    {
        return Ok(());
    }
    let text = infile::read(source, infile::MODELICA_SOURCE)?;
    let key = export_key(&text, FEEDER_CLASS, structural, exporter);
    Record::of(key, fmu, structural)?.write(fmu)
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
    fn a_recorded_export_keeps_its_structural_parameters_when_exported_again() {
        let dir = project();
        let source = dir.path().join(FEEDER_SOURCE);
        let fmu = dir.path().join(FEEDER_FMU);
        std::fs::write(
            &source,
            "package TCLGrid\n  model Cell\n    Real x(start = 1, fixed = true);\n  equation\n    der(x) = -x;\n  end Cell;\n  model Feeder\n    parameter Integer n = 1;\n    Cell c[n];\n  end Feeder;\nend TCLGrid;\n",
        )
        .unwrap();
        let n2: StructuralParameters = [("n".to_string(), 2)].into_iter().collect();
        let a = ExporterIdentity::new("exporter a");
        export_to(&source, FEEDER_CLASS, &n2, &fmu, true).unwrap();
        record_export(dir.path(), &source, FEEDER_CLASS, &n2, &fmu, &a).unwrap();
        let exported = std::fs::read(&fmu).unwrap();
        let first = modified(&fmu);
        checkout_feeder_fmu(dir.path(), &a, true).unwrap();
        assert_eq!(modified(&fmu), first, "the user's export is used as it is");
        let b = ExporterIdentity::new("exporter b");
        checkout_feeder_fmu(dir.path(), &b, true).unwrap();
        assert_eq!(
            std::fs::read(&fmu).unwrap(),
            exported,
            "exported again with n = 2"
        );
        let record = std::fs::read_to_string(key_file(&fmu)).unwrap();
        assert!(record.trim_end().ends_with(" n=2"), "{record}");
    }

    #[test]
    fn a_record_reads_back_as_written() {
        let structural: StructuralParameters = [("n".to_string(), 200)].into_iter().collect();
        let r = Record {
            key: "k".into(),
            digest: "d".into(),
            structural,
        };
        assert_eq!(Record::parse(&r.text()), Some(r));
        assert_eq!(Record::parse("k d n=x"), None);
        assert_eq!(Record::parse("k"), None);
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
