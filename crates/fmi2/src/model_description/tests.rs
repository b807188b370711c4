//! Parser and checks on small documents.

use super::*;

fn wrap(vars: &str) -> String {
    format!(
        r#"<?xml version="1.0"?>
<fmiModelDescription fmiVersion="2.0" modelName="m" guid="{{g}}">
  <CoSimulation modelIdentifier="m"/>
  <ModelVariables>
{vars}
  </ModelVariables>
  <ModelStructure/>
</fmiModelDescription>"#
    )
}

fn err_text(xml: &str) -> String {
    ModelDescription::parse_str(xml).unwrap_err().to_string()
}

#[test]
fn defaults_follow_the_fmi_rules() {
    let md = ModelDescription::parse_str(&wrap(
        r#"<ScalarVariable name="a" valueReference="1"><Real/></ScalarVariable>
           <ScalarVariable name="p" valueReference="2" causality="parameter" variability="fixed"><Real start="1"/></ScalarVariable>
           <ScalarVariable name="cp" valueReference="3" causality="calculatedParameter" variability="fixed"><Real/></ScalarVariable>
           <ScalarVariable name="i" valueReference="4" causality="input"><Integer start="2"/></ScalarVariable>
           <ScalarVariable name="c" valueReference="5" variability="constant"><Boolean start="true"/></ScalarVariable>"#,
    ))
    .unwrap();
    let v = &md.model_variables;
    assert_eq!(
        (v[0].causality, v[0].variability, v[0].initial),
        (
            Causality::Local,
            Variability::Continuous,
            Some(Initial::Calculated)
        )
    );
    assert_eq!(v[1].initial, Some(Initial::Exact));
    assert_eq!(v[2].initial, Some(Initial::Calculated));
    assert_eq!(
        (v[3].variability, v[3].initial),
        (Variability::Discrete, None)
    );
    assert_eq!(v[4].initial, Some(Initial::Exact));
    assert_eq!(
        md.variable_naming_convention,
        VariableNamingConvention::Flat
    );
    assert_eq!(md.number_of_event_indicators, 0);
    let cs = md.co_simulation.unwrap();
    assert!(!cs.can_get_and_set_fmu_state && cs.max_output_derivative_order == 0);
}

#[test]
fn typed_start_values_and_attributes_are_parsed() {
    let md = ModelDescription::parse_str(&wrap(
        r#"<ScalarVariable name="r" valueReference="0" causality="parameter" variability="tunable" description="a &amp; b">
             <Real start="-1.5e3" min="-1e4" max="INF" nominal="2" unit="W" reinit="false"/>
           </ScalarVariable>
           <ScalarVariable name="s" valueReference="0" causality="parameter" variability="fixed"><String start="x&lt;y"/></ScalarVariable>"#,
    ))
    .unwrap();
    let r = &md.model_variables[0];
    assert_eq!(r.description.as_deref(), Some("a & b"));
    match &r.kind {
        VariableKind::Real(real) => {
            assert_eq!(real.start, Some(-1500.0));
            assert_eq!(real.attributes.max, Some(f64::INFINITY));
            assert_eq!(real.attributes.unit.as_deref(), Some("W"));
        }
        other => panic!("{other:?}"),
    }
    match &md.model_variables[1].kind {
        VariableKind::String(s) => assert_eq!(s.start.as_deref(), Some("x<y")),
        other => panic!("{other:?}"),
    }
}

#[test]
fn invalid_causality_variability_combination_is_rejected() {
    let text = err_text(&wrap(
        r#"<ScalarVariable name="bad" valueReference="0" causality="parameter" variability="continuous"><Real/></ScalarVariable>"#,
    ));
    assert!(
        text.contains("'bad'") && text.contains("not allowed"),
        "{text}"
    );
}

#[test]
fn unknown_keyword_lists_the_valid_ones() {
    let text = err_text(&wrap(
        r#"<ScalarVariable name="v" valueReference="0" causality="outptu"><Real/></ScalarVariable>"#,
    ));
    assert!(text.contains("outptu") && text.contains("output"), "{text}");
}

#[test]
fn a_bad_number_names_attribute_and_position() {
    let text = err_text(&wrap(
        r#"<ScalarVariable name="v" valueReference="zero"><Real/></ScalarVariable>"#,
    ));
    assert!(text.contains("valueReference=\"zero\""), "{text}");
    assert!(text.contains("line 5, column 1"), "{text}");
}

#[test]
fn duplicate_names_and_dangling_indices_are_rejected() {
    let dup = err_text(&wrap(
        r#"<ScalarVariable name="a" valueReference="0"><Real/></ScalarVariable>
<ScalarVariable name="a" valueReference="1"><Real/></ScalarVariable>"#,
    ));
    assert!(dup.contains("duplicate variable name 'a'"), "{dup}");
    let xml = wrap(
        r#"<ScalarVariable name="a" valueReference="0"><Real derivative="7"/></ScalarVariable>"#,
    );
    assert!(err_text(&xml).contains("derivative=\"7\""));
    let xml = wrap(r#"<ScalarVariable name="a" valueReference="0"><Real/></ScalarVariable>"#)
        .replace(
            "<ModelStructure/>",
            r#"<ModelStructure><Outputs><Unknown index="2"/></Outputs></ModelStructure>"#,
        );
    assert!(err_text(&xml).contains("index=\"2\""));
}

#[test]
fn a_variable_without_type_element_is_rejected() {
    let text = err_text(&wrap(r#"<ScalarVariable name="a" valueReference="0"/>"#));
    assert!(text.contains("no Real/Integer"), "{text}");
}

#[test]
fn unknown_elements_and_annotations_are_skipped() {
    let md = ModelDescription::parse_str(&wrap(
        r#"<ScalarVariable name="a" valueReference="0"><Real/><Annotations><Tool name="x"><Real/></Tool></Annotations></ScalarVariable>"#,
    ).replace("<ModelStructure/>", "<VendorAnnotations><Tool name=\"t\"><ModelVariables/></Tool></VendorAnnotations><ModelStructure/>"))
    .unwrap();
    assert_eq!(md.model_variables.len(), 1);
}

#[test]
fn truncated_document_reports_the_unclosed_element() {
    let full = wrap(r#"<ScalarVariable name="a" valueReference="0"><Real/></ScalarVariable>"#);
    let cut = &full[..full.find("</ModelVariables>").unwrap()];
    match ModelDescription::parse_str(cut).unwrap_err() {
        Fmi2Error::MalformedXml { message, line, .. } => {
            assert!(
                message.contains("not closed") || message.contains("ModelVariables"),
                "{message}"
            );
            assert!(line >= 5);
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn mismatched_end_tag_is_malformed_with_position() {
    let xml = "<fmiModelDescription fmiVersion=\"2.0\" modelName=\"m\" guid=\"g\">\n  <ModelVariables>\n  </ModelVariablez>\n</fmiModelDescription>";
    match ModelDescription::parse_str(xml).unwrap_err() {
        Fmi2Error::MalformedXml { line, column, .. } => assert_eq!((line, column), (3, 3)),
        other => panic!("{other:?}"),
    }
}

#[test]
fn other_fmi_versions_and_roots_are_rejected() {
    let v1 = "<fmiModelDescription fmiVersion=\"1.0\" modelName=\"m\" guid=\"g\"/>";
    assert!(matches!(
        ModelDescription::parse_str(v1),
        Err(Fmi2Error::UnsupportedFmiVersion { found }) if found == "1.0"
    ));
    assert!(err_text("<html/>").contains("root element is <html>"));
    assert!(err_text("").contains("no root element"));
}

#[test]
fn model_identifier_must_be_a_plain_file_stem() {
    let xml = wrap("").replace("modelIdentifier=\"m\"", "modelIdentifier=\"../evil\"");
    assert!(err_text(&xml).contains("not a valid file name stem"));
}

#[test]
fn line_column_counts_characters_not_bytes() {
    let s = "ab\nçd<x".as_bytes();
    assert_eq!(line_column(s, s.len() - 2), (2, 3));
    assert_eq!(line_column(s, 0), (1, 1));
}

/// `<ScalarVariable>` (line 5 of [`wrap`]) with `extra` after its name.
fn variable_with(extra: &str) -> String {
    wrap(&format!(
        r#"<ScalarVariable name="a" valueReference="1"{extra}><Real/></ScalarVariable>"#
    ))
}

#[test]
fn a_repeated_attribute_is_malformed_xml_naming_the_element_and_the_attribute() {
    // Few attributes (compared pairwise) and many (hashed): both found.
    let few = err_text(&variable_with(r#" causality="input" causality="output""#));
    let many: String = (0..500).map(|i| format!(r#" x{i}="1""#)).collect();
    let many = err_text(&variable_with(&format!(r#"{many} x250="2""#)));
    for e in [few, many] {
        assert!(
            e.starts_with("malformed modelDescription.xml at line 5"),
            "{e}"
        );
        assert!(e.contains("<ScalarVariable>"), "{e}");
        assert!(e.contains("more than once"), "{e}");
    }
    assert!(
        err_text(&variable_with(r#" causality="input" causality="output""#))
            .contains("\"causality\"")
    );
    // Also on an element whose attributes are only checked against the schema.
    let e = err_text(&wrap("").replace("<ModelStructure/>", r#"<ModelStructure a="1" a="1"/>"#));
    assert!(e.contains("<ModelStructure>") && e.contains("\"a\""), "{e}");
}

#[test]
fn an_element_with_more_than_a_thousand_attributes_is_refused_with_its_line() {
    let attrs = |n: usize| -> String { (0..n).map(|i| format!(r#" x{i}="1""#)).collect() };
    // A thousand unknown attributes: read, each one a schema problem.
    let xml = variable_with(&attrs(998));
    assert!(ModelDescription::parse_str(&xml).is_ok());
    let problems = ModelDescription::validate(xml.as_bytes());
    assert_eq!(problems.len(), 998, "{:?}", problems.first());
    assert!(problems.iter().all(|p| p.line == Some(5)));
    // 100 000 (1.3 MB on one element): refused at the limit, at once.
    let e = err_text(&variable_with(&attrs(100_000)));
    assert!(e.contains("line 5"), "{e}");
    assert!(
        e.contains("<ScalarVariable> has more than 1000 attributes"),
        "{e}"
    );
}

#[test]
fn columns_of_many_problems_on_one_long_line_are_right() {
    // The whole document on one line: columns counted on from the previous
    // problem must equal columns counted from the line's start.
    let vars: String = (0..50)
        .map(|i| format!(r#"<ScalarVariable name="v{i}" valueReference="{i}" bogus="1"><Real/></ScalarVariable>"#))
        .collect();
    let xml = wrap(&vars).replace('\n', " ");
    let problems = ModelDescription::validate(xml.as_bytes());
    assert_eq!(problems.len(), 50, "{problems:?}");
    for (i, p) in problems.iter().enumerate() {
        let at = xml
            .find(&format!(r#"<ScalarVariable name="v{i}""#))
            .unwrap();
        assert_eq!((p.line, p.column), (Some(1), Some(at + 1)), "{p}");
    }
}
