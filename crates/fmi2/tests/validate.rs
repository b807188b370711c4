//! `validate_fmu` and `FmuArchive` never load the FMU's code; the fixtures
//! pass every check; each seeded defect (one FMU each) is reported with
//! the XML line of its element; `smoke_test` reports each call's status.

mod common;

use std::path::Path;

use common::{fixture_fmu, fixture_library, fixture_source, fmu_with, Entry, Md, Variant};
use fmi2::{smoke_test, validate_fmu, Fmu, FmuArchive};

/// The fixture's description with one edit, packaged with the library of
/// the load-tracing variant (a load would leave a trace).
fn fmu_with_description(xml: &str, with_sources: bool) -> common::TestFmu {
    let lib = std::fs::read(fixture_library(Variant::TraceLoad)).unwrap();
    let mut entries = vec![
        Entry::File("modelDescription.xml", xml.as_bytes().to_vec()),
        Entry::File("binaries/linux64/first_order.so", lib),
    ];
    if with_sources {
        entries.push(Entry::File("sources/first_order.c", fixture_source()));
    }
    fmu_with(&entries)
}

/// 1-based line of the first line containing `marker`.
fn line_of(xml: &str, marker: &str) -> usize {
    xml.lines()
        .position(|l| l.contains(marker))
        .unwrap_or_else(|| panic!("no line with {marker}"))
        + 1
}

struct Defect {
    what: &'static str,
    find: &'static str,
    replace: &'static str,
    /// A text on the line the problem must name.
    line_marker: &'static str,
    /// A text the problem's message must contain.
    message: &'static str,
}

const DEFECTS: &[Defect] = &[
    Defect {
        what: "duplicate variable name",
        find: r#"name="y" valueReference="6""#,
        replace: r#"name="x" valueReference="6""#,
        line_marker: r#"name="x" valueReference="6""#,
        message: "duplicate variable name 'x' (first defined on line",
    },
    Defect {
        what: "Integer variable with variability continuous",
        find: r#"name="steps" valueReference="0" causality="output" variability="discrete""#,
        replace: r#"name="steps" valueReference="0" causality="output" variability="continuous""#,
        line_marker: r#"name="steps""#,
        message: "is Integer but has variability=\"continuous\"",
    },
    Defect {
        what: "input without start value",
        find: r#"causality="input"><Real start="0"/>"#,
        replace: r#"causality="input"><Real/>"#,
        line_marker: r#"name="u""#,
        message: "'u' (causality=\"input\", initial=\"none\") has no start value",
    },
    Defect {
        what: "illegal causality/variability combination",
        find: r#"name="gain" valueReference="5" causality="parameter" variability="tunable""#,
        replace: r#"name="gain" valueReference="5" causality="parameter" variability="continuous""#,
        line_marker: r#"name="gain""#,
        message: "causality=\"parameter\" with variability=\"continuous\" is not allowed",
    },
    Defect {
        what: "initial not allowed for the combination",
        find: r#"name="k" valueReference="2" causality="parameter" variability="fixed""#,
        replace: r#"name="k" valueReference="2" causality="parameter" variability="fixed" initial="calculated""#,
        line_marker: r#"name="k""#,
        message: "initial=\"calculated\" is not allowed for causality=\"parameter\"",
    },
    Defect {
        what: "calculated variable with a start value",
        find: r#"initial="calculated"><Real/>"#,
        replace: r#"initial="calculated"><Real start="2"/>"#,
        line_marker: r#"name="x" valueReference="0""#,
        message: "'x' has initial=\"calculated\" but a start value",
    },
    Defect {
        what: "independent variable with a start value",
        find: r#"causality="independent"><Real/>"#,
        replace: r#"causality="independent"><Real start="0"/>"#,
        line_marker: r#"name="time""#,
        message: "'time' is the independent variable but has a start value",
    },
    Defect {
        what: "undefined unit",
        find: r#"<Real start="1" unit="1/s"/>"#,
        replace: r#"<Real start="1" unit="1/min"/>"#,
        line_marker: r#"name="k""#,
        message: "the unit \"1/min\" of variable 'k' is not defined",
    },
    Defect {
        what: "undefined display unit",
        find: r#"<Real start="1" unit="1/s"/>"#,
        replace: r#"<Real start="1" unit="1/s" displayUnit="1/h"/>"#,
        line_marker: r#"name="k""#,
        message: "the display unit \"1/h\" of variable 'k' is not a DisplayUnit",
    },
    Defect {
        what: "declared type not defined",
        find: r#"declaredType="Color""#,
        replace: r#"declaredType="Colour""#,
        line_marker: r#"name="color""#,
        message: "declaredType=\"Colour\", which is not in <TypeDefinitions>",
    },
    Defect {
        what: "start value outside min/max",
        find: r#"name="x0" valueReference="3" causality="parameter" variability="fixed"><Real start="1"/>"#,
        replace: r#"name="x0" valueReference="3" causality="parameter" variability="fixed"><Real start="1" min="2"/>"#,
        line_marker: r#"name="x0""#,
        message: "'x0' has start=1 outside [min, max] = [2, inf]",
    },
    Defect {
        what: "enumeration start value that is no item",
        find: r#"declaredType="Color" start="1""#,
        replace: r#"declaredType="Color" start="3""#,
        line_marker: r#"name="color""#,
        message: "start=\"3\", which is not an item",
    },
    Defect {
        what: "Outputs entry pointing at a non-output",
        find: r#"<Unknown index="7" dependencies="1" dependenciesKind="dependent"/>"#,
        replace: r#"<Unknown index="6" dependencies="1" dependenciesKind="dependent"/>"#,
        line_marker: r#"<Unknown index="6""#,
        message: "Outputs/Unknown index=\"6\" points at 'gain', whose causality is \"parameter\"",
    },
    Defect {
        what: "output missing from Outputs",
        find: "      <Unknown index=\"13\" dependencies=\"1\"/>\n    </Outputs>",
        replace: "    </Outputs>",
        line_marker: r#"name="positive""#,
        message: "output 'positive' (index 13) is missing from ModelStructure/Outputs",
    },
    Defect {
        what: "Derivatives entry pointing at a variable without derivative",
        find: r#"<Derivatives><Unknown index="2" dependencies="1 5"/></Derivatives>"#,
        replace: r#"<Derivatives><Unknown index="5" dependencies="1 5"/></Derivatives>"#,
        line_marker: "<Derivatives>",
        message: "Derivatives/Unknown index=\"5\" points at 'u'",
    },
    Defect {
        what: "initial unknown missing",
        find: "      <Unknown index=\"9\" dependencies=\"\"/>\n",
        replace: "",
        line_marker: "<InitialUnknowns>",
        message: "InitialUnknowns is missing 'steps' (index 9",
    },
    Defect {
        what: "dependencies and dependenciesKind of different lengths",
        find: r#"dependencies="1" dependenciesKind="dependent""#,
        replace: r#"dependencies="1" dependenciesKind="dependent fixed""#,
        line_marker: r#"dependenciesKind="dependent fixed""#,
        message: "has 1 dependencies but 2 dependenciesKind",
    },
    Defect {
        what: "model structure index out of range",
        find: r#"<Unknown index="13" dependencies="1"/>"#,
        replace: r#"<Unknown index="99" dependencies="1"/>"#,
        line_marker: r#"<Unknown index="99""#,
        message: "Outputs/Unknown index=\"99\" is outside 1..=15",
    },
    Defect {
        what: "derivative attribute out of range",
        find: r#"<Real derivative="1"/>"#,
        replace: r#"<Real derivative="42"/>"#,
        line_marker: r#"name="der(x)""#,
        message: "derivative=\"42\", outside 1..=15",
    },
    Defect {
        what: "attribute the schema does not define",
        find: r#"name="label" valueReference="0" causality="parameter""#,
        replace: r#"name="label" valueReference="0" causalty="local" causality="parameter""#,
        line_marker: r#"name="label""#,
        message: "<ScalarVariable> has an attribute \"causalty\" that FMI 2.0 does not define",
    },
    Defect {
        what: "illegal structured name",
        find: r#"name="mode""#,
        replace: r#"name="2mode""#,
        line_marker: r#"name="2mode""#,
        message: "'2mode' is not a legal name under variableNamingConvention=\"structured\"",
    },
    Defect {
        what: "element out of schema order",
        find: "  <DefaultExperiment",
        replace: "  <VendorAnnotations/>\n  <DefaultExperiment",
        line_marker: "<DefaultExperiment",
        message: "<DefaultExperiment> is out of order: FMI 2.0 puts it before <VendorAnnotations>",
    },
    Defect {
        what: "stop time before start time",
        find: r#"stopTime="5""#,
        replace: r#"stopTime="-5""#,
        line_marker: "<DefaultExperiment",
        message: "DefaultExperiment stopTime=-5 is before startTime=0",
    },
];

#[test]
fn every_fixture_description_passes_every_check() {
    for md in [
        Md::default(),
        Md {
            variable_step: false,
            ..Md::default()
        },
        Md {
            once_per_process: true,
            ..Md::default()
        },
        Md {
            get_set_state: false,
            serialize_state: false,
            ..Md::default()
        },
    ] {
        let fmu = fixture_fmu(Variant::FirstOrder, &md);
        let problems = validate_fmu(&fmu.path).unwrap();
        assert!(problems.is_empty(), "{md:?}: {problems:#?}");
    }
    let committed =
        std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/first_order.xml"))
            .unwrap();
    assert!(fmi2::ModelDescription::validate(&committed).is_empty());
}

#[test]
fn each_seeded_defect_is_reported_with_its_xml_line() {
    let original = Md::default().xml();
    assert!(DEFECTS.len() >= 10);
    for d in DEFECTS {
        assert_eq!(original.matches(d.find).count(), 1, "{}: find text", d.what);
        let xml = original.replace(d.find, d.replace);
        let fmu = fmu_with_description(&xml, true);
        let problems = validate_fmu(&fmu.path).unwrap();
        let line = line_of(&xml, d.line_marker);
        assert!(
            problems
                .iter()
                .any(|p| p.line == Some(line) && p.message.contains(d.message)),
            "{}: expected line {line}: ...{}...; got {problems:#?}",
            d.what,
            d.message
        );
        assert!(
            problems.iter().all(|p| p.line.is_some()),
            "{}: {problems:#?}",
            d.what
        );
    }
}

#[test]
fn archive_level_defects_are_reported() {
    // A listed source file that is not in the archive: at <CoSimulation>.
    let xml = Md::default().xml();
    let fmu = fmu_with_description(&xml, false);
    let problems = validate_fmu(&fmu.path).unwrap();
    assert_eq!(problems.len(), 1, "{problems:#?}");
    assert_eq!(problems[0].line, Some(line_of(&xml, "<CoSimulation")));
    assert!(problems[0].message.contains(
        "lists the source file \"first_order.c\", but the archive has no sources/first_order.c"
    ));
    // A backslash in an entry name.
    let fmu = fmu_with(&[
        Entry::File("modelDescription.xml", xml.into_bytes()),
        Entry::File("sources\\first_order.c", fixture_source()),
    ]);
    let problems = validate_fmu(&fmu.path).unwrap();
    assert!(
        problems
            .iter()
            .any(|p| p.line.is_none() && p.message.contains("backslash")),
        "{problems:#?}"
    );
    // Malformed XML: the one problem that stopped the parser, with its line.
    let broken = Md::default()
        .xml()
        .replace("</ModelVariables>", "</ModelVariable>");
    let fmu = fmu_with_description(&broken, true);
    let problems = validate_fmu(&fmu.path).unwrap();
    assert_eq!(problems.len(), 1, "{problems:#?}");
    assert_eq!(problems[0].line, Some(line_of(&broken, "</ModelVariable>")));
}

#[test]
fn reading_or_validating_an_fmu_never_loads_its_library() {
    let dir = tempfile::tempdir().unwrap();
    let trace = dir.path().join("loaded.txt");
    // Only this test of this binary loads the tracing library, so setting
    // the variable here races with nothing that reads it.
    std::env::set_var("FMI2_FIXTURE_TRACE", &trace);
    let fmu = fmu_with_description(&Md::default().xml(), true);

    let archive = FmuArchive::read(&fmu.path).unwrap();
    assert_eq!(archive.model_description().model_name, "FirstOrder");
    assert_eq!(archive.platforms(), ["linux64"]);
    assert!(validate_fmu(&fmu.path).unwrap().is_empty());
    assert!(
        !trace.exists(),
        "reading or validating ran the library's constructor"
    );

    // The control: opening it does run the constructor.
    let opened = Fmu::open(&fmu.path).unwrap();
    assert!(
        trace.exists(),
        "the tracing fixture left no trace when loaded"
    );
    drop(opened);
}

#[test]
fn the_smoke_test_reports_each_call_of_the_life_cycle() {
    let fmu = fixture_fmu(Variant::FirstOrder, &Md::default());
    let report = smoke_test(&fmu.path, 3).unwrap();
    assert_eq!(report.failure, None);
    let names: Vec<&str> = report
        .calls
        .iter()
        .map(|c| c.split('(').next().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "fmi2Instantiate",
            "fmi2SetupExperiment",
            "fmi2EnterInitializationMode",
            "fmi2ExitInitializationMode",
            "fmi2DoStep",
            "fmi2DoStep",
            "fmi2DoStep",
            "fmi2Reset",
            "fmi2SetupExperiment",
            "fmi2EnterInitializationMode",
            "fmi2ExitInitializationMode",
            "fmi2DoStep",
            "fmi2Terminate",
            "fmi2FreeInstance",
        ]
    );
    assert!(
        report.calls[1..13].iter().all(|c| c.ends_with("-> fmi2OK")),
        "{:#?}",
        report.calls
    );

    // A failing FMU: the failure is named and the trace shows the status.
    let failing = fixture_fmu(Variant::FailsAfterOne, &Md::default());
    let report = smoke_test(&failing.path, 20).unwrap();
    let failure = report.failure.expect("the fixture fails at t = 1");
    assert!(
        failure.contains("fmi2DoStep returned fmi2Error at t = 1"),
        "{failure}"
    );
    assert!(report.calls.iter().any(|c| c.ends_with("-> fmi2Error")));
    assert_eq!(
        report.calls.last().map(String::as_str),
        Some("fmi2FreeInstance()")
    );
}
