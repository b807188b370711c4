//! [`FmuArchive`]: an FMU read without unpacking it or loading its code.
//!
//! Loading a shared library runs its constructors: foreign code, with the
//! user's rights. Describing an FMU (`tclrl fmu info`) or checking it
//! (`tclrl fmu validate`) needs only the archive's entry list and
//! `modelDescription.xml`, so that is all this reads, with the same entry
//! checks and size limits as [`crate::Fmu::open`].

use std::path::{Path, PathBuf};

use crate::archive::{self, OpenOptions};
use crate::error::Fmi2Error;
use crate::model_description::{ModelDescription, Problem};

/// An FMU's model description and archive listing; no code loaded.
#[derive(Debug, Clone)]
pub struct FmuArchive {
    path: PathBuf,
    entries: Vec<String>,
    xml: Vec<u8>,
    model_description: ModelDescription,
    warnings: Vec<Problem>,
}

impl FmuArchive {
    /// Reads `path` with the default [`OpenOptions`].
    pub fn read(path: impl AsRef<Path>) -> Result<FmuArchive, Fmi2Error> {
        Self::read_with(path, &OpenOptions::default())
    }

    /// Reads `path`: entry names checked as when unpacking, the model
    /// description parsed as [`crate::Fmu::open`] parses it.
    pub fn read_with(
        path: impl AsRef<Path>,
        options: &OpenOptions,
    ) -> Result<FmuArchive, Fmi2Error> {
        let path = path.as_ref();
        let listing = read_listing(path, options)?;
        let (model_description, md_warnings) = ModelDescription::parse_with_warnings(&listing.xml)?;
        let mut warnings = duplicate_problems(&listing.identical_duplicates);
        warnings.extend(md_warnings);
        Ok(FmuArchive {
            path: path.to_path_buf(),
            entries: listing.entries,
            xml: listing.xml,
            model_description,
            warnings,
        })
    }

    /// What is wrong with the FMU but does not stop it from being used:
    /// identical duplicate entries in the archive, then the model
    /// description's warnings ([`ModelDescription::parse_with_warnings`]).
    pub fn warnings(&self) -> &[Problem] {
        &self.warnings
    }

    /// The archive's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The parsed `modelDescription.xml`.
    pub fn model_description(&self) -> &ModelDescription {
        &self.model_description
    }

    /// The bytes of `modelDescription.xml`.
    pub fn model_description_xml(&self) -> &[u8] {
        &self.xml
    }

    /// Every entry name, as stored in the archive.
    pub fn entries(&self) -> &[String] {
        &self.entries
    }

    /// The folders under `binaries/`, sorted (as [`crate::Fmu::platforms`]).
    pub fn platforms(&self) -> Vec<String> {
        platforms(&self.entries)
    }
}

/// An archive's entry list, the bytes of its model description and the
/// names it stores more than once (identical copies).
pub(crate) struct ArchiveListing {
    pub entries: Vec<String>,
    pub xml: Vec<u8>,
    pub identical_duplicates: Vec<String>,
}

/// The entry list and the model description's bytes.
pub(crate) fn read_listing(
    path: &Path,
    options: &OpenOptions,
) -> Result<ArchiveListing, Fmi2Error> {
    let listing = archive::inspect(path, options)?;
    let xml = listing
        .model_description
        .ok_or(Fmi2Error::MissingModelDescription)?;
    Ok(ArchiveListing {
        entries: listing.entries,
        xml,
        identical_duplicates: listing.identical_duplicates,
    })
}

/// One problem per entry name the archive stores more than once with the
/// same bytes.
pub(crate) fn duplicate_problems(names: &[String]) -> Vec<Problem> {
    names
        .iter()
        .map(|name| {
            Problem::unplaced(format!(
                "archive entry \"{name}\" is stored more than once (identical copies; one is used)"
            ))
        })
        .collect()
}

/// Platform folders named by entries `binaries/<platform>/...`.
pub(crate) fn platforms(entries: &[String]) -> Vec<String> {
    let mut out: Vec<String> = entries
        .iter()
        .filter_map(|e| {
            let mut parts = e.split(['/', '\\']).filter(|p| !p.is_empty() && *p != ".");
            (parts.next() == Some("binaries"))
                .then(|| parts.next())
                .flatten()
                .filter(|_| parts.next().is_some() || e.ends_with('/'))
                .map(str::to_string)
        })
        .collect();
    out.sort();
    out.dedup();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn platforms_are_the_folders_under_binaries() {
        let entries: Vec<String> = [
            "modelDescription.xml",
            "binaries/",
            "binaries/linux64/",
            "binaries/linux64/m.so",
            "binaries/win64/m.dll",
            "binaries/README.txt",
            "sources/m.c",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        assert_eq!(platforms(&entries), ["linux64", "win64"]);
    }
}
