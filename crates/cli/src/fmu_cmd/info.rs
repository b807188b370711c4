//! `tclrl fmu info`: what an FMU is, from its model description and archive
//! listing alone (like `fmpy info`): the FMU's library is never loaded.

use std::fmt::Write as _;

use fmi2::{Causality, FmuArchive, ScalarVariable, VariableKind};

/// The `fmu info` text.
pub fn info(archive: &FmuArchive) -> String {
    let md = archive.model_description();
    let mut s = String::new();
    let kinds = match (&md.co_simulation, &md.model_exchange) {
        (Some(_), Some(_)) => "Co-Simulation, Model Exchange",
        (Some(_), None) => "Co-Simulation",
        (None, Some(_)) => "Model Exchange",
        (None, None) => "none",
    };
    let opt = |o: &Option<String>| o.clone().unwrap_or_else(|| "-".to_string());
    let _ = writeln!(s, "Model Info\n");
    let row = |s: &mut String, k: &str, v: &str| {
        let _ = writeln!(s, "  {k:<20} {v}");
    };
    row(&mut s, "FMI Version", &md.fmi_version);
    row(&mut s, "FMI Type", kinds);
    row(&mut s, "Model Name", &md.model_name);
    row(&mut s, "Description", &opt(&md.description));
    row(&mut s, "GUID", &md.guid);
    row(&mut s, "Platforms", &archive.platforms().join(", "));
    if let Some(cs) = &md.co_simulation {
        row(&mut s, "Model Identifier", &cs.model_identifier);
        let mut caps = Vec::new();
        if cs.can_handle_variable_communication_step_size {
            caps.push("variable step size");
        }
        if cs.can_get_and_set_fmu_state {
            caps.push("get/set FMU state");
        }
        if cs.can_serialize_fmu_state {
            caps.push("serialize FMU state");
        }
        if cs.can_be_instantiated_only_once_per_process {
            caps.push("one instance per process");
        }
        if cs.needs_execution_tool {
            caps.push("needs execution tool");
        }
        if !cs.source_files.is_empty() {
            caps.push("source code");
        }
        row(&mut s, "Capabilities", &caps.join(", "));
    }
    if let Some(me) = &md.model_exchange {
        row(&mut s, "ME Model Identifier", &me.model_identifier);
        let mut caps = Vec::new();
        if me.can_get_and_set_fmu_state {
            caps.push("get/set FMU state");
        }
        if me.can_serialize_fmu_state {
            caps.push("serialize FMU state");
        }
        if me.completed_integrator_step_not_needed {
            caps.push("completed integrator step not needed");
        }
        if me.can_be_instantiated_only_once_per_process {
            caps.push("one instance per process");
        }
        if me.needs_execution_tool {
            caps.push("needs execution tool");
        }
        if !me.source_files.is_empty() {
            caps.push("source code");
        }
        row(&mut s, "ME Capabilities", &caps.join(", "));
    }
    row(
        &mut s,
        "Continuous States",
        &md.model_structure.derivatives.len().to_string(),
    );
    row(
        &mut s,
        "Event Indicators",
        &md.number_of_event_indicators.to_string(),
    );
    row(&mut s, "Variables", &md.model_variables.len().to_string());
    row(&mut s, "Generation Tool", &opt(&md.generation_tool));
    row(
        &mut s,
        "Generation Date",
        &opt(&md.generation_date_and_time),
    );

    let _ = writeln!(s, "\nDefault Experiment\n");
    match &md.default_experiment {
        Some(de) => {
            let f = |x: Option<f64>| x.map_or("-".to_string(), |v| v.to_string());
            row(&mut s, "Start Time", &f(de.start_time));
            row(&mut s, "Stop Time", &f(de.stop_time));
            row(&mut s, "Tolerance", &f(de.tolerance));
            row(&mut s, "Step Size", &f(de.step_size));
        }
        None => row(&mut s, "(none)", ""),
    }

    let _ = writeln!(s, "\nVariables (input, output, parameter)\n");
    let _ = writeln!(
        s,
        "{:<28} {:<10} {:<8} {:>18} {:<10} Description",
        "Name", "Causality", "Type", "Start", "Unit"
    );
    for v in md.model_variables.iter().filter(|v| {
        matches!(
            v.causality,
            Causality::Input | Causality::Output | Causality::Parameter
        )
    }) {
        let _ = writeln!(
            s,
            "{:<28} {:<10} {:<8} {:>18} {:<10} {}",
            v.name,
            v.causality.as_str(),
            v.variable_type().as_str(),
            start_text(v),
            unit_of(v).unwrap_or(""),
            v.description.as_deref().unwrap_or("")
        );
    }
    s
}

fn start_text(v: &ScalarVariable) -> String {
    match &v.kind {
        VariableKind::Real(r) => r.start.map(|x| x.to_string()),
        VariableKind::Integer(i) => i.start.map(|x| x.to_string()),
        VariableKind::Enumeration(e) => e.start.map(|x| x.to_string()),
        VariableKind::Boolean(b) => b.start.map(|x| x.to_string()),
        VariableKind::String(t) => t.start.as_ref().map(|x| format!("{x:?}")),
    }
    .unwrap_or_default()
}

fn unit_of(v: &ScalarVariable) -> Option<&str> {
    match &v.kind {
        VariableKind::Real(r) => r.attributes.unit.as_deref(),
        _ => None,
    }
}
