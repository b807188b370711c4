//! The misbehaving fixture FMU (`tests/fixtures/faulty.c`), compiled and
//! packaged at test time.

#![allow(dead_code)]

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The fixture's modelDescription.xml.
pub const MODEL_DESCRIPTION: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Faulty" guid="{faulty-fixture-0001}"
    generationTool="hand-written test fixture" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="faulty" canHandleVariableCommunicationStepSize="true"
      canGetAndSetFMUstate="true"/>
  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.1"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous">
      <Real start="0"/>
    </ScalarVariable>
    <ScalarVariable name="x" valueReference="1" causality="output" variability="continuous" initial="exact">
      <Real start="0"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="2"/></Outputs>
    <InitialUnknowns/>
  </ModelStructure>
</fmiModelDescription>
"#;

/// Compile the fixture and package it as `dir/faulty.fmu`.
pub fn faulty_fmu(dir: &Path) -> PathBuf {
    let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/faulty.c");
    let so = dir.join("faulty.so");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let out = Command::new(cc)
        .args(["-O1", "-shared", "-fPIC", "-fvisibility=hidden", "-w", "-o"])
        .arg(&so)
        .arg(&source)
        .output()
        .expect("running the C compiler");
    assert!(
        out.status.success(),
        "compiling faulty.c: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let fmu = dir.join("faulty.fmu");
    let mut zip = zip::ZipWriter::new(std::fs::File::create(&fmu).unwrap());
    let opts = zip::write::SimpleFileOptions::default();
    zip.start_file("modelDescription.xml", opts).unwrap();
    zip.write_all(MODEL_DESCRIPTION.as_bytes()).unwrap();
    zip.start_file("binaries/linux64/faulty.so", opts).unwrap();
    zip.write_all(&std::fs::read(&so).unwrap()).unwrap();
    zip.finish().unwrap();
    fmu
}
