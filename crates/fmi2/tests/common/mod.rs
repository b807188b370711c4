//! Test helpers: compile the C fixture into shared libraries, write model
//! descriptions and zip everything into `.fmu` files in temp dirs.
#![allow(dead_code)]

use std::collections::HashMap;
use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Mutex, OnceLock};

use zip::write::SimpleFileOptions;

pub const GUID: &str = "{fixture-first-order-0001}";

/// Compile-time variants of `tests/fixtures/first_order.c`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Variant {
    /// RK4 first-order system.
    FirstOrder,
    /// doStep fails from t >= 1.
    FailsAfterOne,
    /// No fmi2DoStep export.
    WithoutDoStep,
    /// One Euler update per step (benchmark).
    Trivial,
    /// No FMU-state functions.
    WithoutState,
    /// Ends the simulation itself at t = 0.95 (fmi2Discard + fmi2Terminated).
    TerminatesAt095,
    /// doStep from t >= 1 returns fmi2Discard without terminating.
    DiscardsAtOne,
    /// doStep returns fmi2Pending.
    Pending,
    /// doStep fails unless every step has the first step's size.
    FixedStep,
    /// x is NaN from t = 1 on.
    NanAtOne,
    /// A load-time constructor appends to $FMI2_FIXTURE_TRACE.
    TraceLoad,
}

impl Variant {
    fn defines(self) -> &'static [&'static str] {
        match self {
            Variant::FirstOrder => &[],
            Variant::FailsAfterOne => &["-DFIXTURE_FAIL_AFTER=1.0"],
            Variant::WithoutDoStep => &["-DFIXTURE_OMIT_DO_STEP"],
            Variant::Trivial => &["-DFIXTURE_TRIVIAL"],
            Variant::WithoutState => &["-DFIXTURE_OMIT_STATE"],
            Variant::TerminatesAt095 => &["-DFIXTURE_TERMINATE_AT=0.95"],
            Variant::DiscardsAtOne => &["-DFIXTURE_DISCARD_AT=1.0"],
            Variant::Pending => &["-DFIXTURE_PENDING"],
            Variant::FixedStep => &["-DFIXTURE_FIXED_STEP"],
            Variant::NanAtOne => &["-DFIXTURE_NAN_AT=1.0"],
            Variant::TraceLoad => &["-DFIXTURE_TRACE_LOAD"],
        }
    }
}

fn build_dir() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        tempfile::Builder::new()
            .prefix("fmi2-fixtures-")
            .tempdir()
            .unwrap()
    })
    .path()
}

/// Compiles the fixture variant once per test process; returns the `.so`.
pub fn fixture_library(variant: Variant) -> PathBuf {
    static BUILT: OnceLock<Mutex<HashMap<Variant, PathBuf>>> = OnceLock::new();
    let built = BUILT.get_or_init(|| Mutex::new(HashMap::new()));
    let mut built = built.lock().unwrap();
    if let Some(p) = built.get(&variant) {
        return p.clone();
    }
    let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/first_order.c");
    let out = build_dir().join(format!("{variant:?}.so"));
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".to_string());
    let output = Command::new(&cc)
        .args(["-shared", "-fPIC", "-O2", "-fvisibility=hidden", "-Wall"])
        .args(variant.defines())
        .arg("-o")
        .arg(&out)
        .arg(&source)
        .arg("-lm")
        .output()
        .unwrap_or_else(|e| panic!("cannot run C compiler {cc}: {e}"));
    assert!(
        output.status.success(),
        "compiling the fixture failed:\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    built.insert(variant, out.clone());
    out
}

/// What the generated modelDescription.xml declares.
#[derive(Debug, Clone)]
pub struct Md {
    pub fmi_version: &'static str,
    pub guid: &'static str,
    pub model_identifier: &'static str,
    pub co_simulation: bool,
    pub model_exchange: bool,
    pub once_per_process: bool,
    pub get_set_state: bool,
    pub serialize_state: bool,
    /// canHandleVariableCommunicationStepSize.
    pub variable_step: bool,
}

impl Default for Md {
    fn default() -> Self {
        Md {
            fmi_version: "2.0",
            guid: GUID,
            model_identifier: "first_order",
            co_simulation: true,
            model_exchange: false,
            once_per_process: false,
            get_set_state: true,
            serialize_state: true,
            variable_step: true,
        }
    }
}

impl Md {
    /// The fixture's model description.
    pub fn xml(&self) -> String {
        let cs = if self.co_simulation {
            format!(
                r#"  <CoSimulation modelIdentifier="{id}" canHandleVariableCommunicationStepSize="{var}"
      canBeInstantiatedOnlyOncePerProcess="{once}" canGetAndSetFMUstate="{gs}"
      canSerializeFMUstate="{ser}" canNotUseMemoryManagementFunctions="false">
    <SourceFiles><File name="first_order.c"/></SourceFiles>
  </CoSimulation>
"#,
                id = self.model_identifier,
                once = self.once_per_process,
                gs = self.get_set_state,
                ser = self.serialize_state,
                var = self.variable_step,
            )
        } else {
            String::new()
        };
        let me = if self.model_exchange {
            format!(
                r#"  <ModelExchange modelIdentifier="{id}" canBeInstantiatedOnlyOncePerProcess="{once}"
      canGetAndSetFMUstate="{gs}" canSerializeFMUstate="{ser}" canNotUseMemoryManagementFunctions="false">
    <SourceFiles><File name="first_order.c"/></SourceFiles>
  </ModelExchange>
"#,
                id = self.model_identifier,
                once = self.once_per_process,
                gs = self.get_set_state,
                ser = self.serialize_state,
            )
        } else {
            String::new()
        };
        format!(
            r#"<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="{ver}" modelName="FirstOrder" guid="{guid}"
    description="der(x) = -k*x + u" generationTool="fmi2 test helper"
    generationDateAndTime="2024-01-01T00:00:00Z" variableNamingConvention="structured"
    numberOfEventIndicators="0">
{me}{cs}  <UnitDefinitions>
    <Unit name="1/s"><BaseUnit s="-1"/></Unit>
  </UnitDefinitions>
  <TypeDefinitions>
    <SimpleType name="Color"><Enumeration><Item name="red" value="1"/><Item name="green" value="2"/></Enumeration></SimpleType>
  </TypeDefinitions>
  <LogCategories>
    <Category name="logEvents" description="steps"/>
    <Category name="logStatusWarning"/>
    <Category name="logStatusError"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="5" stepSize="0.1"/>
  <ModelVariables>
    <ScalarVariable name="x" valueReference="0" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="der(x)" valueReference="1" causality="local" variability="continuous"><Real derivative="1"/></ScalarVariable>
    <ScalarVariable name="k" valueReference="2" causality="parameter" variability="fixed"><Real start="1" unit="1/s"/></ScalarVariable>
    <ScalarVariable name="x0" valueReference="3" causality="parameter" variability="fixed"><Real start="1"/></ScalarVariable>
    <ScalarVariable name="u" valueReference="4" causality="input"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="gain" valueReference="5" causality="parameter" variability="tunable"><Real start="1"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="6" causality="output"><Real/></ScalarVariable>
    <ScalarVariable name="time" valueReference="7" causality="independent"><Real/></ScalarVariable>
    <ScalarVariable name="steps" valueReference="0" causality="output" variability="discrete"><Integer/></ScalarVariable>
    <ScalarVariable name="mode" valueReference="1" causality="parameter" variability="tunable"><Integer start="0"/></ScalarVariable>
    <ScalarVariable name="color" valueReference="2" causality="parameter" variability="tunable"><Enumeration declaredType="Color" start="1"/></ScalarVariable>
    <ScalarVariable name="flag" valueReference="0" causality="input" variability="discrete"><Boolean start="false"/></ScalarVariable>
    <ScalarVariable name="positive" valueReference="1" causality="output" variability="discrete"><Boolean/></ScalarVariable>
    <ScalarVariable name="label" valueReference="0" causality="parameter" variability="fixed"><String start="fixture"/></ScalarVariable>
    <ScalarVariable name="pi" valueReference="100" causality="local" variability="constant"><Real start="3.14159"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="1"/>
      <Unknown index="7" dependencies="1" dependenciesKind="dependent"/>
      <Unknown index="9"/>
      <Unknown index="13" dependencies="1"/>
    </Outputs>
    <Derivatives><Unknown index="2" dependencies="1 5"/></Derivatives>
    <InitialUnknowns>
      <Unknown index="1" dependencies="4"/>
      <Unknown index="2" dependencies="3 4"/>
      <Unknown index="7" dependencies="4 6"/>
      <Unknown index="9" dependencies=""/>
      <Unknown index="13" dependencies="4"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>"#,
            ver = self.fmi_version,
            guid = self.guid,
        )
    }
}

/// An entry of a test archive.
pub enum Entry<'a> {
    /// A file with contents.
    File(&'a str, Vec<u8>),
    /// A directory.
    Dir(&'a str),
}

/// Writes a zip with the given entries.
pub fn write_zip(path: &Path, entries: &[Entry<'_>]) {
    let file = std::fs::File::create(path).unwrap();
    let mut zip = zip::ZipWriter::new(file);
    let options = SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    for e in entries {
        match e {
            Entry::File(name, data) => {
                zip.start_file(*name, options).unwrap();
                zip.write_all(data).unwrap();
            }
            Entry::Dir(name) => zip.add_directory(*name, options).unwrap(),
        }
    }
    zip.finish().unwrap();
}

/// A generated FMU file with its temp dir.
pub struct TestFmu {
    pub dir: tempfile::TempDir,
    pub path: PathBuf,
}

/// Builds an FMU of the fixture variant with the given description.
pub fn fixture_fmu(variant: Variant, md: &Md) -> TestFmu {
    let lib = std::fs::read(fixture_library(variant)).unwrap();
    let so = format!("binaries/linux64/{}.so", md.model_identifier);
    fmu_with(&[
        Entry::File("modelDescription.xml", md.xml().into_bytes()),
        Entry::Dir("binaries/"),
        Entry::Dir("binaries/linux64/"),
        Entry::File(&so, lib),
        Entry::Dir("resources/"),
        Entry::File("resources/readme.txt", b"fixture resources".to_vec()),
        Entry::File("sources/first_order.c", fixture_source()),
    ])
}

/// The fixture's C source (listed in its SourceFiles).
pub fn fixture_source() -> Vec<u8> {
    std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/first_order.c"))
        .unwrap()
}

/// Builds an FMU from raw entries.
pub fn fmu_with(entries: &[Entry<'_>]) -> TestFmu {
    let dir = tempfile::Builder::new()
        .prefix("fmi2-test-")
        .tempdir()
        .unwrap();
    let path = dir.path().join("test.fmu");
    write_zip(&path, entries);
    TestFmu { dir, path }
}

/// A model description with `n` variables, in the style of a large
/// exporter's output (descriptions, units, model structure): about 300
/// bytes per variable.
pub fn generated_model_description(n: usize) -> String {
    let mut s = String::with_capacity(n * 360 + 4096);
    s.push_str(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Generated" guid="{generated}"
    generationTool="fmi2 bench" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="generated" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions><Unit name="W"><BaseUnit kg="1" m="2" s="-3"/></Unit><Unit name="degC"><BaseUnit K="1" offset="273.15"/></Unit></UnitDefinitions>
  <TypeDefinitions><SimpleType name="Power"><Real quantity="Power" unit="W"/></SimpleType></TypeDefinitions>
  <DefaultExperiment startTime="0" stopTime="3600" stepSize="1"/>
  <ModelVariables>
"#,
    );
    for i in 0..n {
        let (causality, variability, extra) = match i % 5 {
            0 => (
                "parameter",
                "fixed",
                format!(r#" start="{}.5" min="0" max="1e6""#, i),
            ),
            1 => ("local", "continuous", String::new()),
            2 => ("output", "continuous", String::new()),
            3 => ("input", "continuous", r#" start="0""#.to_string()),
            _ => ("local", "continuous", format!(r#" derivative="{}""#, i)),
        };
        let _ = writeln!(
            s,
            r#"    <ScalarVariable name="feeder.tcl{g}.component{i}.value" valueReference="{i}" description="Generated variable number {i} of the feeder &amp; its loads" causality="{causality}" variability="{variability}">
      <Real declaredType="Power" unit="W" nominal="1000"{extra}/>
    </ScalarVariable>"#,
            g = i / 100,
        );
    }
    s.push_str("  </ModelVariables>\n  <ModelStructure>\n    <Outputs>\n");
    for i in (0..n).filter(|i| i % 5 == 2) {
        let _ = writeln!(
            s,
            r#"      <Unknown index="{}" dependencies="{}" dependenciesKind="dependent"/>"#,
            i + 1,
            i
        );
    }
    s.push_str("    </Outputs>\n    <Derivatives>\n");
    for i in (0..n).filter(|i| i % 5 == 4) {
        let _ = writeln!(
            s,
            r#"      <Unknown index="{}" dependencies="{}"/>"#,
            i + 1,
            i
        );
    }
    s.push_str("    </Derivatives>\n  </ModelStructure>\n</fmiModelDescription>");
    s
}
