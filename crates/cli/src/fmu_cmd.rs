//! `tclrl fmu info` and `tclrl fmu simulate`: any FMI 2.0 CS FMU.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use fmi2::{Causality, CoSimulationInstance, Fmu, ScalarVariable, VariableKind, VariableType};

use crate::simulate::fmt;

#[derive(Subcommand)]
pub enum FmuCommand {
    /// Describe an FMU: version, kind, generator, platforms, variables.
    Info {
        /// The FMU file.
        fmu: PathBuf,
    },
    /// Step an FMU with fixed communication steps and write its outputs.
    Simulate(FmuSimulateArgs),
}

#[derive(Args)]
pub struct FmuSimulateArgs {
    /// The FMU file.
    pub fmu: PathBuf,
    /// Stop time.
    #[arg(long)]
    pub stop: f64,
    /// Start time.
    #[arg(long, default_value_t = 0.0)]
    pub start: f64,
    /// Communication step size.
    #[arg(long)]
    pub step: f64,
    /// Parameter or start value, set before initialisation: NAME=VALUE.
    #[arg(long = "set", value_parser = crate::parse_assignment)]
    pub set: Vec<(String, String)>,
    /// Constant input value: NAME=VALUE.
    #[arg(long = "input", value_parser = crate::parse_assignment)]
    pub input: Vec<(String, String)>,
    /// Time-varying inputs: CSV with a `time` column and one column per input
    /// (zero-order hold: the row with the latest time <= t applies on [t, t + step)).
    #[arg(long)]
    pub input_file: Option<PathBuf>,
    /// Variables to record, comma separated (default: all outputs).
    #[arg(long, value_delimiter = ',')]
    pub output: Vec<String>,
    /// Output CSV.
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(cmd: FmuCommand) -> Result<()> {
    match cmd {
        FmuCommand::Info { fmu } => {
            let fmu = Fmu::open(&fmu).with_context(|| format!("opening {}", fmu.display()))?;
            print!("{}", info(&fmu));
            Ok(())
        }
        FmuCommand::Simulate(args) => simulate(&args),
    }
}

/// The `fmu info` text.
pub fn info(fmu: &Fmu) -> String {
    let md = fmu.model_description();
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
    row(&mut s, "Platforms", &fmu.platforms().join(", "));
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

/// Set one variable from its text form, by the variable's type.
fn set_from_text(inst: &mut CoSimulationInstance, name: &str, text: &str) -> Result<()> {
    let ty = inst.variable(name)?.variable_type();
    let bad = || format!("`{name}`: cannot read `{text}` as {ty}");
    match ty {
        VariableType::Real => inst.set_real_by_name(name, text.parse().with_context(bad)?)?,
        VariableType::Integer | VariableType::Enumeration => {
            inst.set_integer_by_name(name, text.parse().with_context(bad)?)?
        }
        VariableType::Boolean => {
            let b = match text {
                "true" | "1" | "1.0" => true,
                "false" | "0" | "0.0" => false,
                _ => bail!(bad()),
            };
            inst.set_boolean_by_name(name, b)?
        }
        VariableType::String => inst.set_string_by_name(name, text)?,
    }
    Ok(())
}

fn get_as_text(inst: &mut CoSimulationInstance, name: &str, ty: VariableType) -> Result<String> {
    Ok(match ty {
        VariableType::Real => fmt(inst.get_real_by_name(name)?),
        VariableType::Integer | VariableType::Enumeration => {
            inst.get_integer_by_name(name)?.to_string()
        }
        VariableType::Boolean => u8::from(inst.get_boolean_by_name(name)?).to_string(),
        VariableType::String => inst.get_string_by_name(name)?,
    })
}

/// Time-varying inputs read from CSV, held constant between rows.
struct InputTable {
    names: Vec<String>,
    rows: Vec<(f64, Vec<String>)>,
}

impl InputTable {
    fn read(path: &Path) -> Result<Self> {
        let mut reader =
            csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
        let header = reader.headers()?.clone();
        if header.get(0).map(str::trim) != Some("time") {
            bail!("{}: the first column must be `time`", path.display());
        }
        let names: Vec<String> = header
            .iter()
            .skip(1)
            .map(|s| s.trim().to_string())
            .collect();
        let mut rows: Vec<(f64, Vec<String>)> = Vec::new();
        for (i, rec) in reader.records().enumerate() {
            let rec = rec.with_context(|| format!("{}: row {}", path.display(), i + 2))?;
            let t: f64 = rec
                .get(0)
                .unwrap_or("")
                .trim()
                .parse()
                .with_context(|| format!("{}: row {}: bad time", path.display(), i + 2))?;
            if rows.last().is_some_and(|(t0, _)| t < *t0) {
                bail!("{}: row {}: time goes backwards", path.display(), i + 2);
            }
            let values: Vec<String> = rec.iter().skip(1).map(|s| s.trim().to_string()).collect();
            if values.len() != names.len() {
                bail!(
                    "{}: row {}: expected {} values",
                    path.display(),
                    i + 2,
                    names.len()
                );
            }
            rows.push((t, values));
        }
        if rows.is_empty() {
            bail!("{}: no rows", path.display());
        }
        Ok(Self { names, rows })
    }

    fn at(&self, t: f64) -> &[String] {
        let eps = 1e-9 * t.abs().max(1.0);
        let i = self.rows.partition_point(|(ti, _)| *ti <= t + eps);
        &self.rows[i.saturating_sub(1)].1
    }

    fn apply(&self, inst: &mut CoSimulationInstance, t: f64) -> Result<()> {
        for (name, value) in self.names.iter().zip(self.at(t)) {
            set_from_text(inst, name, value)?;
        }
        Ok(())
    }
}

fn simulate(args: &FmuSimulateArgs) -> Result<()> {
    if !crate::positive(args.step) || !crate::positive(args.stop - args.start) {
        bail!("need --step > 0 and --stop > --start");
    }
    let fmu = Fmu::open(&args.fmu).with_context(|| format!("opening {}", args.fmu.display()))?;
    let md = fmu.model_description();
    let outputs: Vec<String> = if args.output.is_empty() {
        md.model_variables
            .iter()
            .filter(|v| v.causality == Causality::Output)
            .map(|v| v.name.clone())
            .collect()
    } else {
        args.output.clone()
    };
    let mut columns = Vec::with_capacity(outputs.len());
    for name in &outputs {
        columns.push((name.clone(), fmu.variable(name)?.variable_type()));
    }
    let inputs = args
        .input_file
        .as_deref()
        .map(InputTable::read)
        .transpose()?;

    let mut inst = fmu.instantiate("tclrl", false, false)?;
    for (name, value) in &args.set {
        set_from_text(&mut inst, name, value)?;
    }
    inst.setup_experiment(None, args.start, Some(args.stop))?;
    inst.enter_initialization_mode()?;
    for (name, value) in &args.input {
        set_from_text(&mut inst, name, value)?;
    }
    if let Some(table) = &inputs {
        table.apply(&mut inst, args.start)?;
    }
    inst.exit_initialization_mode()?;

    let mut writer = csv::Writer::from_writer(Vec::new());
    let mut header = vec!["time".to_string()];
    header.extend(outputs.iter().cloned());
    writer.write_record(&header)?;
    let n_steps = ((args.stop - args.start) / args.step - 1e-9).ceil() as usize;
    let mut t = args.start;
    for i in 0..=n_steps {
        let mut row = vec![fmt(t)];
        for (name, ty) in &columns {
            row.push(get_as_text(&mut inst, name, *ty)?);
        }
        writer.write_record(&row)?;
        if i == n_steps {
            break;
        }
        if let Some(table) = &inputs {
            table.apply(&mut inst, t)?;
        }
        let next = (args.start + args.step * (i + 1) as f64).min(args.stop);
        inst.do_step(t, next - t)?;
        t = next;
    }
    inst.terminate()?;
    let bytes = writer.into_inner().context("writing CSV")?;
    crate::write_atomically(&args.out, &bytes)?;
    Ok(())
}
