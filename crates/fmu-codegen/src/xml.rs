//! `modelDescription.xml` (FMI 2.0, Co-Simulation, also a source FMU).

use std::collections::BTreeSet;
use std::fmt::Write as _;

use crate::analysis::{Analysis, Start, Value};
use crate::cgen::GUID_PLACEHOLDER;
use crate::ir::{Model, ScalarType, VarKind};

/// Relative tolerance the embedded solver uses when the importer does not
/// pass one to `fmi2SetupExperiment`.
pub(crate) const DEFAULT_TOLERANCE: f64 = 1e-10;

/// C files listed in `<SourceFiles>` (compiled together, no include path
/// other than `sources/`).
pub(crate) const SOURCE_FILES: [&str; 2] = ["fmu_runtime.c", "model.c"];

pub(crate) fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c if (c as u32) < 0x20 => {
                let _ = write!(out, "&#{};", c as u32);
            }
            c => out.push(c),
        }
    }
    out
}

fn xml_double(x: f64) -> String {
    format!("{x:?}")
}

fn start_attr(ty: ScalarType, v: Value) -> String {
    match (ty, v) {
        (ScalarType::Real, Value::Real(x)) => xml_double(x),
        (ScalarType::Real, Value::Boolean(b)) => if b { "1.0" } else { "0.0" }.to_string(),
        (ScalarType::Boolean, Value::Boolean(b)) => b.to_string(),
        (ScalarType::Boolean, Value::Real(x)) => (x != 0.0).to_string(),
        (ScalarType::Integer, Value::Real(x)) => format!("{}", x.round() as i64),
        (ScalarType::Integer, Value::Boolean(b)) => u8::from(b).to_string(),
    }
}

/// The model description with [`GUID_PLACEHOLDER`] in place of the GUID.
pub(crate) fn model_description(model: &Model, an: &Analysis, generation_tool: &str) -> String {
    let vars = &model.variables;
    let n_vars = vars.len();
    let mut o = String::new();
    o.push_str("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(
        o,
        "<fmiModelDescription fmiVersion=\"2.0\" modelName=\"{}\" guid=\"{GUID_PLACEHOLDER}\" description=\"{}\" generationTool=\"{}\" variableNamingConvention=\"structured\" numberOfEventIndicators=\"{}\">",
        escape(&model.class_name),
        escape(&model.description),
        escape(generation_tool),
        an.relations.len()
    );
    // Model Exchange first (the schema's order): the same binary, the
    // importer integrating; no step events, so no completed-step calls.
    let _ = writeln!(
        o,
        "  <ModelExchange modelIdentifier=\"{}\" completedIntegratorStepNotNeeded=\"true\" canGetAndSetFMUstate=\"true\" canSerializeFMUstate=\"true\" providesDirectionalDerivative=\"false\">",
        escape(&model.identifier)
    );
    o.push_str("    <SourceFiles>\n");
    for f in SOURCE_FILES {
        let _ = writeln!(o, "      <File name=\"{f}\"/>");
    }
    o.push_str("    </SourceFiles>\n  </ModelExchange>\n");
    let _ = writeln!(
        o,
        "  <CoSimulation modelIdentifier=\"{}\" canHandleVariableCommunicationStepSize=\"true\" canInterpolateInputs=\"false\" maxOutputDerivativeOrder=\"0\" canGetAndSetFMUstate=\"true\" canSerializeFMUstate=\"true\" providesDirectionalDerivative=\"false\">",
        escape(&model.identifier)
    );
    o.push_str("    <SourceFiles>\n");
    for f in SOURCE_FILES {
        let _ = writeln!(o, "      <File name=\"{f}\"/>");
    }
    o.push_str("    </SourceFiles>\n  </CoSimulation>\n");

    let mut units: BTreeSet<String> = vars.iter().filter_map(|v| v.unit.clone()).collect();
    for s in &an.states {
        if let Some(u) = &vars[s.0].unit {
            units.insert(format!("{u}/s"));
        }
    }
    if !units.is_empty() {
        o.push_str("  <UnitDefinitions>\n");
        for u in &units {
            let _ = writeln!(o, "    <Unit name=\"{}\"/>", escape(u));
        }
        o.push_str("  </UnitDefinitions>\n");
    }

    o.push_str("  <LogCategories>\n");
    o.push_str("    <Category name=\"logEvents\" description=\"one message per discrete variable change at an event: event at t=...: name = value\"/>\n");
    o.push_str(
        "    <Category name=\"logStatusError\" description=\"errors (always reported)\"/>\n",
    );
    o.push_str("    <Category name=\"logAll\" description=\"everything, including lifecycle messages\"/>\n");
    o.push_str("  </LogCategories>\n");

    let ex = &model.experiment;
    let _ = write!(
        o,
        "  <DefaultExperiment startTime=\"{}\" stopTime=\"{}\" tolerance=\"{}\"",
        xml_double(ex.start_time),
        xml_double(ex.stop_time),
        xml_double(ex.tolerance.unwrap_or(DEFAULT_TOLERANCE))
    );
    if let Some(h) = ex.step_size {
        let _ = write!(o, " stepSize=\"{}\"", xml_double(h));
    }
    o.push_str("/>\n");

    // ModelVariables: the model's variables in order (index i + 1), then
    // der(states[j]) (index n_vars + j + 1).
    let state_index = |vid: usize| vid + 1;
    let mut outputs = Vec::new();
    let mut initial_unknowns = Vec::new();
    o.push_str("  <ModelVariables>\n");
    for (i, v) in vars.iter().enumerate() {
        let index = i + 1;
        let (causality, variability, initial): (&str, &str, Option<&str>) = match v.kind {
            VarKind::Parameter => {
                let variability = if an.tunable[i] { "tunable" } else { "fixed" };
                match an.start[i] {
                    Start::Exact(_) => ("parameter", variability, Some("exact")),
                    _ => ("calculatedParameter", variability, Some("calculated")),
                }
            }
            VarKind::Input => (
                "input",
                if v.ty == ScalarType::Real {
                    "continuous"
                } else {
                    "discrete"
                },
                None,
            ),
            VarKind::State => (
                if v.is_output { "output" } else { "local" },
                "continuous",
                Some(if matches!(an.start[i], Start::Exact(_)) {
                    "exact"
                } else {
                    "calculated"
                }),
            ),
            VarKind::Algebraic => (
                if v.is_output { "output" } else { "local" },
                if v.ty == ScalarType::Real {
                    "continuous"
                } else {
                    "discrete"
                },
                Some("calculated"),
            ),
            VarKind::Discrete => (
                if v.is_output { "output" } else { "local" },
                "discrete",
                Some(if matches!(an.start[i], Start::Exact(_)) {
                    "exact"
                } else {
                    "calculated"
                }),
            ),
        };
        if causality == "output" {
            outputs.push(index);
        }
        let calculated = initial == Some("calculated");
        if calculated
            && (causality == "output"
                || causality == "calculatedParameter"
                || v.kind == VarKind::State)
        {
            initial_unknowns.push(index);
        }
        let _ = write!(
            o,
            "    <ScalarVariable name=\"{}\" valueReference=\"{}\"",
            escape(&v.name),
            an.vr[i]
        );
        if !v.description.is_empty() {
            let _ = write!(o, " description=\"{}\"", escape(&v.description));
        }
        let _ = write!(
            o,
            " causality=\"{causality}\" variability=\"{variability}\""
        );
        if let Some(init) = initial {
            let _ = write!(o, " initial=\"{init}\"");
        }
        o.push_str(">\n      <");
        o.push_str(match v.ty {
            ScalarType::Real => "Real",
            ScalarType::Boolean => "Boolean",
            ScalarType::Integer => "Integer",
        });
        if let (Some(u), ScalarType::Real) = (&v.unit, v.ty) {
            let _ = write!(o, " unit=\"{}\"", escape(u));
        }
        if let Start::Exact(val) = an.start[i] {
            let _ = write!(o, " start=\"{}\"", start_attr(v.ty, val));
        }
        o.push_str("/>\n    </ScalarVariable>\n");
    }
    let mut derivative_indices = Vec::new();
    for (j, s) in an.states.iter().enumerate() {
        let index = n_vars + j + 1;
        derivative_indices.push(index);
        initial_unknowns.push(index);
        let sv = &vars[s.0];
        let _ = write!(
            o,
            "    <ScalarVariable name=\"der({})\" valueReference=\"{}\" causality=\"local\" variability=\"continuous\" initial=\"calculated\">\n      <Real",
            escape(&sv.name),
            an.der_vr(j)
        );
        if let Some(u) = &sv.unit {
            let _ = write!(o, " unit=\"{}/s\"", escape(u));
        }
        let _ = writeln!(
            o,
            " derivative=\"{}\"/>\n    </ScalarVariable>",
            state_index(s.0)
        );
    }
    o.push_str("  </ModelVariables>\n");

    initial_unknowns.sort_unstable();
    o.push_str("  <ModelStructure>\n");
    let section = |o: &mut String, tag: &str, items: &[usize]| {
        if items.is_empty() {
            return;
        }
        let _ = writeln!(o, "    <{tag}>");
        for i in items {
            let _ = writeln!(o, "      <Unknown index=\"{i}\"/>");
        }
        let _ = writeln!(o, "    </{tag}>");
    };
    section(&mut o, "Outputs", &outputs);
    section(&mut o, "Derivatives", &derivative_indices);
    section(&mut o, "InitialUnknowns", &initial_unknowns);
    o.push_str("  </ModelStructure>\n</fmiModelDescription>\n");
    o
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xml_special_characters_are_escaped() {
        assert_eq!(escape("a<b & \"c\"'"), "a&lt;b &amp; &quot;c&quot;&apos;");
    }
}
