//! One test per rejection case of `Fmu::open`: each hostile or broken
//! archive gets a typed error whose message names the problem.

mod common;

use std::io::Write;

use common::{fixture_fmu, fixture_library, fmu_with, Entry, Md, Variant};
use fmi2::{Fmi2Error, Fmu, OpenOptions};
use zip::write::SimpleFileOptions;

fn md_bytes(md: &Md) -> Vec<u8> {
    md.xml().into_bytes()
}

fn fixture_so() -> Vec<u8> {
    std::fs::read(fixture_library(Variant::FirstOrder)).unwrap()
}

#[test]
fn a_file_that_is_not_a_zip_is_rejected_as_not_a_zip() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("plain.fmu");
    std::fs::write(&path, b"this is not a zip archive at all").unwrap();
    let err = Fmu::open(&path).unwrap_err();
    assert!(matches!(err, Fmi2Error::NotAZip { .. }), "{err:?}");
    assert!(err.to_string().contains("not a valid zip archive"), "{err}");
}

#[test]
fn a_missing_file_is_an_io_error_naming_the_path() {
    let err = Fmu::open("/nonexistent/dir/model.fmu").unwrap_err();
    assert!(matches!(err, Fmi2Error::Io { .. }), "{err:?}");
    assert!(
        err.to_string().contains("/nonexistent/dir/model.fmu"),
        "{err}"
    );
}

#[test]
fn an_archive_without_model_description_is_rejected() {
    let fmu = fmu_with(&[Entry::File("binaries/linux64/first_order.so", fixture_so())]);
    let err = Fmu::open(&fmu.path).unwrap_err();
    assert!(matches!(err, Fmi2Error::MissingModelDescription), "{err:?}");
    assert!(err.to_string().contains("modelDescription.xml"), "{err}");
}

#[test]
fn malformed_xml_reports_line_and_column() {
    let xml = "<?xml version=\"1.0\"?>\n<fmiModelDescription fmiVersion=\"2.0\" modelName=\"m\" guid=\"g\">\n  <ModelVariables>\n    <ScalarVariable name=\"a\" valueReference=\"0\"><Real/></Oops>\n";
    let fmu = fmu_with(&[Entry::File("modelDescription.xml", xml.as_bytes().to_vec())]);
    let err = Fmu::open(&fmu.path).unwrap_err();
    match &err {
        Fmi2Error::MalformedXml { line, column, .. } => {
            assert_eq!(*line, 4, "{err}");
            assert!(*column > 1, "{err}");
        }
        other => panic!("expected MalformedXml, got {other:?}"),
    }
    let text = err.to_string();
    assert!(text.contains("line 4, column"), "{text}");
}

#[test]
fn fmi_version_3_is_rejected_naming_the_version() {
    let md = Md {
        fmi_version: "3.0",
        ..Md::default()
    };
    let fmu = fmu_with(&[Entry::File("modelDescription.xml", md_bytes(&md))]);
    let err = Fmu::open(&fmu.path).unwrap_err();
    assert!(
        matches!(&err, Fmi2Error::UnsupportedFmiVersion { found } if found == "3.0"),
        "{err:?}"
    );
    assert!(err.to_string().contains("\"3.0\""), "{err}");
}

#[test]
fn a_model_exchange_only_fmu_opens_and_instantiates_as_model_exchange() {
    let md = Md {
        co_simulation: false,
        model_exchange: true,
        ..Md::default()
    };
    let fmu = fixture_fmu(Variant::FirstOrder, &md);
    let fmu = Fmu::open(&fmu.path).unwrap();
    assert_eq!(fmu.interfaces(), vec![fmi2::Interface::ModelExchange]);
    let mut inst = fmu
        .instantiate_model_exchange("me", fmi2::InstanceOptions::default())
        .unwrap();
    assert_eq!(inst.number_of_continuous_states(), 1);
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    assert_eq!(inst.phase(), fmi2::Phase::EventMode);
    let info = inst.new_discrete_states().unwrap();
    assert!(!info.new_discrete_states_needed && info.next_event_time.is_none());
    inst.enter_continuous_time_mode().unwrap();
    inst.set_time(0.5).unwrap();
    inst.set_continuous_states(&[2.0]).unwrap();
    let mut dx = [0.0];
    inst.get_derivatives(&mut dx).unwrap();
    assert_eq!(dx[0], -2.0, "der(x) = -k*x with k = 1");
    // No co-simulation instance of an ME-only FMU.
    let err = fmu.instantiate("cs", false, false).unwrap_err();
    assert!(
        matches!(
            &err,
            Fmi2Error::InterfaceNotDeclared {
                interface: fmi2::Interface::CoSimulation,
                ..
            }
        ),
        "{err:?}"
    );
    assert!(
        err.to_string().contains("no Co-Simulation interface"),
        "{err}"
    );
}

#[test]
fn an_fmu_with_neither_interface_is_rejected_saying_so() {
    let md = Md {
        co_simulation: false,
        model_exchange: false,
        ..Md::default()
    };
    let fmu = fmu_with(&[Entry::File("modelDescription.xml", md_bytes(&md))]);
    let err = Fmu::open(&fmu.path).unwrap_err();
    assert!(matches!(err, Fmi2Error::NoInterface), "{err:?}");
    assert!(
        err.to_string()
            .contains("neither CoSimulation nor ModelExchange"),
        "{err}"
    );
}

#[test]
fn no_linux64_binary_lists_the_platforms_present() {
    let md = Md::default();
    let fmu = fmu_with(&[
        Entry::File("modelDescription.xml", md_bytes(&md)),
        Entry::File("binaries/win64/first_order.dll", b"MZ".to_vec()),
        Entry::File("binaries/darwin64/first_order.dylib", b"\xcf\xfa".to_vec()),
    ]);
    let err = Fmu::open(&fmu.path).unwrap_err();
    match &err {
        Fmi2Error::NoBinaryForPlatform { present, .. } => {
            assert_eq!(present, &["darwin64".to_string(), "win64".to_string()])
        }
        other => panic!("expected NoBinaryForPlatform, got {other:?}"),
    }
    let text = err.to_string();
    assert!(text.contains("darwin64, win64"), "{text}");
    assert!(text.contains("binaries/linux64/first_order.so"), "{text}");
}

#[test]
fn a_library_without_fmi2_do_step_is_rejected_naming_the_symbol() {
    let fmu = fixture_fmu(Variant::WithoutDoStep, &Md::default());
    let err = Fmu::open(&fmu.path).unwrap_err();
    assert!(
        matches!(
            err,
            Fmi2Error::MissingSymbol {
                symbol: "fmi2DoStep",
                ..
            }
        ),
        "{err:?}"
    );
    assert!(err.to_string().contains("fmi2DoStep"), "{err}");
}

#[test]
fn a_library_that_is_not_an_elf_file_fails_to_load_with_its_path() {
    let fmu = fmu_with(&[
        Entry::File("modelDescription.xml", md_bytes(&Md::default())),
        Entry::File(
            "binaries/linux64/first_order.so",
            b"not a shared object".to_vec(),
        ),
    ]);
    let err = Fmu::open(&fmu.path).unwrap_err();
    assert!(matches!(err, Fmi2Error::LibraryLoad { .. }), "{err:?}");
    assert!(err.to_string().contains("first_order.so"), "{err}");
}

#[test]
fn an_absolute_path_entry_is_rejected_naming_it() {
    let fmu = fmu_with(&[
        Entry::File("modelDescription.xml", md_bytes(&Md::default())),
        Entry::File("/tmp/evil.txt", b"owned".to_vec()),
    ]);
    let err = Fmu::open(&fmu.path).unwrap_err();
    assert!(
        matches!(&err, Fmi2Error::AbsolutePathEntry { entry } if entry == "/tmp/evil.txt"),
        "{err:?}"
    );
    assert!(err.to_string().contains("/tmp/evil.txt"), "{err}");
}

#[test]
fn a_parent_dir_entry_is_rejected_as_zip_slip() {
    let fmu = fmu_with(&[
        Entry::File("modelDescription.xml", md_bytes(&Md::default())),
        Entry::File("resources/../../escaped.txt", b"owned".to_vec()),
    ]);
    let err = Fmu::open(&fmu.path).unwrap_err();
    assert!(
        matches!(&err, Fmi2Error::ParentDirEntry { entry } if entry == "resources/../../escaped.txt"),
        "{err:?}"
    );
    assert!(err.to_string().contains("zip-slip"), "{err}");
}

#[test]
fn a_symlink_entry_is_rejected_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("link.fmu");
    let file = std::fs::File::create(&path).unwrap();
    let mut zip = zip::ZipWriter::new(file);
    let options = SimpleFileOptions::default();
    zip.start_file("modelDescription.xml", options).unwrap();
    zip.write_all(&md_bytes(&Md::default())).unwrap();
    zip.add_symlink("resources/passwd", "/etc/passwd", options)
        .unwrap();
    zip.finish().unwrap();
    let err = Fmu::open(&path).unwrap_err();
    assert!(
        matches!(&err, Fmi2Error::SymlinkEntry { entry } if entry == "resources/passwd"),
        "{err:?}"
    );
    assert!(err.to_string().contains("symbolic link"), "{err}");
}

#[test]
fn an_archive_over_the_size_limit_is_rejected() {
    let fmu = fmu_with(&[
        Entry::File("modelDescription.xml", md_bytes(&Md::default())),
        Entry::File("resources/big.bin", vec![0u8; 200_000]),
    ]);
    let options = OpenOptions {
        max_unpacked_bytes: 100_000,
        ..OpenOptions::default()
    };
    let err = Fmu::open_with(&fmu.path, &options).unwrap_err();
    assert!(
        matches!(&err, Fmi2Error::TooLarge { entry, limit: 100_000, .. } if entry == "resources/big.bin"),
        "{err:?}"
    );
    assert!(err.to_string().contains("100000"), "{err}");
}

/// The size check must not trust the declared sizes: patch the central
/// directory and local header to claim a tiny size for a large entry.
#[test]
fn an_entry_that_lies_about_its_size_is_stopped_while_extracting() {
    let big = vec![b'a'; 300_000];
    let fmu = fmu_with(&[
        Entry::File("modelDescription.xml", md_bytes(&Md::default())),
        Entry::File("resources/liar.bin", big),
    ]);
    let mut bytes = std::fs::read(&fmu.path).unwrap();
    let claimed: u32 = 10;
    // Local file header: signature PK\x03\x04, uncompressed size at +22.
    // Central directory header: PK\x01\x02, uncompressed size at +24.
    let name = b"resources/liar.bin";
    let mut patched = 0;
    let mut i = 0;
    while i + 46 < bytes.len() {
        if bytes[i..i + 4] == *b"PK\x03\x04" {
            let nlen = u16::from_le_bytes([bytes[i + 26], bytes[i + 27]]) as usize;
            if bytes.get(i + 30..i + 30 + nlen) == Some(&name[..]) {
                bytes[i + 22..i + 26].copy_from_slice(&claimed.to_le_bytes());
                patched += 1;
            }
        }
        if bytes[i..i + 4] == *b"PK\x01\x02" {
            let nlen = u16::from_le_bytes([bytes[i + 28], bytes[i + 29]]) as usize;
            if bytes.get(i + 46..i + 46 + nlen) == Some(&name[..]) {
                bytes[i + 24..i + 28].copy_from_slice(&claimed.to_le_bytes());
                patched += 1;
            }
        }
        i += 1;
    }
    assert_eq!(patched, 2, "test archive layout not as expected");
    std::fs::write(&fmu.path, &bytes).unwrap();
    let options = OpenOptions {
        max_unpacked_bytes: 100_000,
        ..OpenOptions::default()
    };
    let err = Fmu::open_with(&fmu.path, &options).unwrap_err();
    // The declared sizes pass the first check; counting the decompressed
    // bytes stops the extraction one byte past the limit.
    assert!(
        matches!(&err, Fmi2Error::TooLarge { entry, size: 100_001, .. } if entry == "resources/liar.bin"),
        "{err:?}"
    );
}

#[test]
fn too_many_entries_are_rejected() {
    let fmu = fmu_with(&[
        Entry::File("modelDescription.xml", md_bytes(&Md::default())),
        Entry::File("a", vec![]),
        Entry::File("b", vec![]),
    ]);
    let options = OpenOptions {
        max_entries: 2,
        ..OpenOptions::default()
    };
    let err = Fmu::open_with(&fmu.path, &options).unwrap_err();
    assert!(
        matches!(err, Fmi2Error::TooManyEntries { count: 3, limit: 2 }),
        "{err:?}"
    );
}

#[test]
fn unknown_variable_names_get_suggestions() {
    let fmu = fixture_fmu(Variant::FirstOrder, &Md::default());
    let fmu = Fmu::open(&fmu.path).unwrap();
    let err = fmu.variable("gian").unwrap_err();
    match &err {
        Fmi2Error::UnknownVariable { suggestions, .. } => {
            assert_eq!(suggestions.first().map(String::as_str), Some("gain"))
        }
        other => panic!("expected UnknownVariable, got {other:?}"),
    }
    assert!(err.to_string().contains("did you mean 'gain'"), "{err}");
}

#[test]
fn a_wrong_guid_makes_instantiation_fail_with_the_fmu_message() {
    let md = Md {
        guid: "{some-other-guid}",
        ..Md::default()
    };
    let fmu = fixture_fmu(Variant::FirstOrder, &md);
    let fmu = Fmu::open(&fmu.path).unwrap();
    let err = fmu.instantiate("inst", false, false).unwrap_err();
    assert!(
        matches!(err, Fmi2Error::InstantiationFailed { .. }),
        "{err:?}"
    );
    let text = err.to_string();
    assert!(text.contains("wrong GUID {some-other-guid}"), "{text}");
}

#[test]
fn a_declared_state_capability_requires_the_state_functions() {
    let fmu = fixture_fmu(Variant::WithoutState, &Md::default());
    let err = Fmu::open(&fmu.path).unwrap_err();
    assert!(
        matches!(
            err,
            Fmi2Error::MissingSymbol {
                symbol: "fmi2GetFMUstate",
                ..
            }
        ),
        "{err:?}"
    );
}

#[test]
fn without_the_state_flag_the_state_functions_are_optional_and_refused() {
    let md = Md {
        get_set_state: false,
        serialize_state: false,
        ..Md::default()
    };
    let fmu = fixture_fmu(Variant::WithoutState, &md);
    let fmu = Fmu::open(&fmu.path).unwrap();
    let mut inst = fmu.instantiate("inst", false, false).unwrap();
    let err = inst.get_fmu_state().unwrap_err();
    assert!(
        matches!(
            err,
            Fmi2Error::CapabilityMissing {
                flag: "canGetAndSetFMUstate",
                ..
            }
        ),
        "{err:?}"
    );
}

#[test]
fn the_unpacked_dir_is_removed_when_the_last_user_is_dropped() {
    let fmu = fixture_fmu(Variant::FirstOrder, &Md::default());
    let fmu = Fmu::open(&fmu.path).unwrap();
    let dir = fmu.unpacked_dir().to_path_buf();
    assert!(dir.join("resources/readme.txt").is_file());
    let inst = fmu.instantiate("inst", false, false).unwrap();
    drop(fmu);
    assert!(dir.is_dir(), "the instance keeps the directory alive");
    drop(inst);
    assert!(!dir.exists(), "{} still exists", dir.display());
}
