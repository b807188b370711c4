//! Hostile input never panics: random bytes and truncated archives given to
//! `Fmu::open`, random and truncated XML given to the parser, all return
//! `Err`.

mod common;

use common::{fmu_with, generated_model_description, Entry, Md};
use fmi2::{Fmu, ModelDescription};
use proptest::prelude::*;

fn valid_archive() -> Vec<u8> {
    let fmu = fmu_with(&[
        Entry::File("modelDescription.xml", Md::default().xml().into_bytes()),
        Entry::File("resources/data.txt", b"some resource data".repeat(20)),
    ]);
    std::fs::read(&fmu.path).unwrap()
}

fn open_bytes(bytes: &[u8]) -> Result<Fmu, fmi2::Fmi2Error> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("input.fmu");
    std::fs::write(&path, bytes).unwrap();
    Fmu::open(&path)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, .. ProptestConfig::default() })]

    #[test]
    fn random_bytes_are_rejected_without_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        prop_assert!(open_bytes(&bytes).is_err());
    }

    #[test]
    fn truncated_archives_are_rejected_without_panic(fraction in 0.0f64..1.0) {
        let full = valid_archive();
        let cut = ((full.len() as f64) * fraction) as usize;
        prop_assert!(open_bytes(&full[..cut.min(full.len() - 1)]).is_err());
    }

    #[test]
    fn corrupted_archives_never_panic(index in 0usize..4096, value in any::<u8>()) {
        let mut bytes = valid_archive();
        let i = index % bytes.len();
        bytes[i] = value;
        // The archive has no binary, so even a harmless flip (say in a
        // stored file's data) cannot make it open: it must return Err.
        prop_assert!(open_bytes(&bytes).is_err());
    }

    #[test]
    fn random_xml_is_rejected_without_panic(text in "[<>/=\"a-zA-Z0-9 \n&;?!-]{0,400}") {
        prop_assert!(ModelDescription::parse_str(&text).is_err());
    }

    #[test]
    fn truncated_model_descriptions_are_rejected(fraction in 0.0f64..1.0) {
        let full = Md::default().xml();
        let cut = ((full.len() as f64) * fraction) as usize;
        let mut cut = cut.min(full.len() - 1);
        while !full.is_char_boundary(cut) {
            cut -= 1;
        }
        prop_assert!(ModelDescription::parse_str(&full[..cut]).is_err());
    }

    #[test]
    fn random_bytes_in_valid_xml_never_panic(index in 0usize..8192, value in any::<u8>()) {
        let mut bytes = Md::default().xml().into_bytes();
        let i = index % bytes.len();
        bytes[i] = value;
        let _ = ModelDescription::parse(&bytes);
    }
}

#[test]
fn a_generated_2500_variable_description_parses() {
    let xml = generated_model_description(2500);
    assert!(xml.len() > 700_000, "{} bytes", xml.len());
    let md = ModelDescription::parse_str(&xml).unwrap();
    assert_eq!(md.model_variables.len(), 2500);
    assert_eq!(md.model_structure.outputs.len(), 500);
    assert_eq!(
        md.model_variables[7].description.as_deref(),
        Some("Generated variable number 7 of the feeder & its loads")
    );
}
