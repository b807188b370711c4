//! Everything about a run that can be decided from the model description
//! alone, before the FMU's library is touched: the time grid, the recorded
//! columns, and which value goes to which variable in which phase.

use std::collections::HashMap;

use super::{SimulationError, SimulationSpec};
use crate::error::Fmi2Error;
use crate::ffi::Interface;
use crate::fmu::suggest;
use crate::fmu::InstanceOptions;
use crate::input::{InputTable, Interpolation};
use crate::instance::settable_phases;
use crate::logging::{CallLogger, MessageHandler};
use crate::model_description::{
    Causality, ModelDescription, ScalarVariable, Variability, VariableType,
};
use crate::value::Value;

/// Phase bits of [`settable_phases`].
const IN_INSTANTIATED: u8 = 1;
const IN_INITIALIZATION: u8 = 2;
const IN_STEP: u8 = 4;

/// Relative tolerance for "is a multiple of" on times.
const TIME_TOLERANCE: f64 = 1e-9;

/// The communication points `start + i * step`, `i = 0..=n_steps` (the
/// last one is `stop` exactly), computed from `i`, never as a running sum.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeGrid {
    /// First communication point.
    pub start: f64,
    /// Last communication point.
    pub stop: f64,
    /// The communication step size.
    pub step: f64,
    /// Number of `fmi2DoStep` calls of a complete run.
    pub n_steps: u64,
    /// `canHandleVariableCommunicationStepSize = false`: every step is
    /// passed as exactly `step` (so `stop - start` must be a multiple).
    pub fixed_step: bool,
}

impl TimeGrid {
    /// The points from `start` to `stop` (after it) every `step` (> 0),
    /// any step size passed as is. A span within [`TIME_TOLERANCE`]
    /// (relative) of a whole multiple of `step` ends on that multiple;
    /// otherwise the last step is shorter and ends at `stop`.
    pub fn new(start: f64, stop: f64, step: f64) -> Result<Self, SimulationError> {
        Ok(Self::uniform(start, stop, step)?.0)
    }

    /// [`TimeGrid::new`], and whether the span is a whole multiple of `step`.
    fn uniform(start: f64, stop: f64, step: f64) -> Result<(Self, bool), SimulationError> {
        let invalid = |m: String| Err(SimulationError::InvalidOptions(m));
        if !start.is_finite() || !stop.is_finite() || stop <= start {
            return invalid(format!(
                "the stop time ({stop}) must be a finite number after the start time ({start})"
            ));
        }
        if !(step.is_finite() && step > 0.0) {
            return invalid(format!(
                "the step size must be a positive number, not {step}"
            ));
        }
        let span = stop - start;
        // Below this the points start + i * step cannot be told apart.
        let resolution = 8.0 * f64::EPSILON * start.abs().max(stop.abs());
        if step <= resolution {
            return invalid(format!(
                "the step size {step} is below the time resolution ({resolution:e}) at t = {stop}"
            ));
        }
        let ratio = span / step;
        if ratio > 2f64.powi(52) {
            return invalid(format!(
                "{ratio:e} steps of {step} from {start} to {stop} are more than can be counted"
            ));
        }
        let nearest = ratio.round();
        let whole = (ratio - nearest).abs() <= TIME_TOLERANCE * ratio.max(1.0);
        let n_steps = if whole { nearest } else { ratio.ceil() } as u64;
        let n_steps = n_steps.max(1);
        Ok((
            TimeGrid {
                start,
                stop,
                step,
                n_steps,
                fixed_step: false,
            },
            whole,
        ))
    }

    /// Communication point `i`.
    #[inline]
    pub fn point(&self, i: u64) -> f64 {
        if i >= self.n_steps {
            self.stop
        } else {
            self.start + i as f64 * self.step
        }
    }

    /// The size of step `i` (from point `i` to point `i + 1`).
    #[inline]
    pub fn step_size(&self, i: u64) -> f64 {
        if self.fixed_step {
            self.step
        } else {
            self.point(i + 1) - self.point(i)
        }
    }
}

/// One recorded variable.
#[derive(Debug, Clone, PartialEq)]
pub struct OutputColumn {
    /// The variable name (the CSV header).
    pub name: String,
    /// Its type.
    pub variable_type: VariableType,
    /// Its value reference.
    pub value_reference: u32,
    /// Its unit, if declared on the variable.
    pub unit: Option<String>,
}

/// A value to set before the first step, and when.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Assignment {
    pub name: String,
    pub value: Value,
    /// Set while instantiated (before `fmi2EnterInitializationMode`) when
    /// allowed there, else in initialisation mode.
    pub before_initialization: bool,
}

/// A table column bound to a variable.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct InputColumn {
    pub column: usize,
    pub variable: ScalarVariable,
    pub interpolation: Interpolation,
}

impl InputColumn {
    /// A held cell of this column as a value of its variable. The plan has
    /// checked every cell against the variable ([`check_cells`]), and a held
    /// value is always one of them.
    pub(crate) fn value_of(&self, x: f64) -> Value {
        match self.variable.variable_type() {
            VariableType::Integer | VariableType::Enumeration => Value::Integer(x as i32),
            VariableType::Boolean => Value::Boolean(x != 0.0),
            VariableType::Real | VariableType::String => Value::Real(x),
        }
    }
}

/// A resolved run: what [`super::run()`] will do, known before the FMU is
/// instantiated ([`SimulationPlan::new`] never loads the FMU's code).
#[derive(Debug, Clone)]
pub struct SimulationPlan {
    /// The interface the run drives.
    pub interface: Interface,
    /// The communication points.
    pub grid: TimeGrid,
    /// A row is recorded every `record_every` steps (and at the stop time).
    pub record_every: u64,
    /// The recorded columns, in order (time excluded).
    pub columns: Vec<OutputColumn>,
    /// `fmi2SetupExperiment`'s tolerance.
    pub tolerance: Option<f64>,
    pub(crate) start_values: Vec<Assignment>,
    pub(crate) constant_inputs: Vec<Assignment>,
    pub(crate) inputs: Option<(InputTable, Vec<InputColumn>)>,
    /// What the plan was made from.
    spec: SimulationSpec,
}

impl SimulationPlan {
    /// Resolves `spec` against the model description: its input file read
    /// first, then defaults from `DefaultExperiment` (as fmpy: start 0,
    /// stop start + 1, the step from `stepSize` doubled until at most 1000
    /// steps, else a round interval giving 500 to 1000 steps), then every
    /// name, value and time checked.
    pub fn new(
        md: &ModelDescription,
        spec: &SimulationSpec,
    ) -> Result<SimulationPlan, SimulationError> {
        let inputs = spec
            .input_file
            .as_deref()
            .map(InputTable::from_csv_path)
            .transpose()?;
        Self::with_inputs(md, spec, inputs)
    }

    /// [`Self::new`] with the input table given (built in memory, say)
    /// instead of read from `spec.input_file`, which is not read.
    pub fn with_inputs(
        md: &ModelDescription,
        spec: &SimulationSpec,
        inputs: Option<InputTable>,
    ) -> Result<SimulationPlan, SimulationError> {
        let interface = match spec.interface {
            Some(i) => {
                let declared = match i {
                    Interface::CoSimulation => md.co_simulation.is_some(),
                    Interface::ModelExchange => md.model_exchange.is_some(),
                };
                if !declared {
                    return Err(SimulationError::Fmi(Fmi2Error::InterfaceNotDeclared {
                        interface: i,
                        declared: declared_interfaces(md),
                    }));
                }
                i
            }
            None => default_interface(md).ok_or(SimulationError::Fmi(Fmi2Error::NoInterface))?,
        };
        let grid = time_grid(md, spec, interface)?;
        let record_every = record_every(&grid, spec.output_interval)?;
        let index: HashMap<&str, &ScalarVariable> = md
            .model_variables
            .iter()
            .map(|v| (v.name.as_str(), v))
            .collect();
        let lookup = |name: &str| -> Result<&ScalarVariable, SimulationError> {
            index.get(name).copied().ok_or_else(|| {
                SimulationError::Fmi(Fmi2Error::UnknownVariable {
                    name: name.to_string(),
                    suggestions: suggest(name, md.model_variables.iter().map(|v| &*v.name)),
                })
            })
        };

        let columns = output_columns(md, spec, &lookup)?;

        // Every variable is given a value by at most one source.
        let mut assigned: HashMap<String, &'static str> = HashMap::new();
        let mut claim = |name: &str, source: &'static str| -> Result<(), SimulationError> {
            match assigned.insert(name.to_string(), source) {
                Some(first) => Err(SimulationError::AssignedTwice {
                    name: name.to_string(),
                    first,
                    second: source,
                }),
                None => Ok(()),
            }
        };

        let mut start_values = Vec::new();
        for (name, text) in &spec.start_values {
            let v = lookup(name)?;
            claim(name, "a start value")?;
            let mask = settable_phases(v);
            if mask & (IN_INSTANTIATED | IN_INITIALIZATION) == 0 {
                return Err(not_settable(
                    v,
                    "a start value",
                    "before or during initialisation",
                ));
            }
            start_values.push(Assignment {
                name: name.clone(),
                value: Value::parse(text, v, md)?,
                before_initialization: mask & IN_INSTANTIATED != 0,
            });
        }

        let mut constant_inputs = Vec::new();
        for (name, text) in &spec.constant_inputs {
            let v = lookup(name)?;
            claim(name, "a constant input")?;
            if settable_phases(v) & IN_INITIALIZATION == 0 {
                return Err(not_settable(
                    v,
                    "a constant input",
                    "in initialisation mode",
                ));
            }
            constant_inputs.push(Assignment {
                name: name.clone(),
                value: Value::parse(text, v, md)?,
                before_initialization: false,
            });
        }

        let inputs = match inputs {
            None => None,
            Some(table) => {
                let mut bound = Vec::with_capacity(table.names().len());
                for (column, name) in table.names().iter().enumerate() {
                    let v = lookup(name)?;
                    claim(name, "an input-file column")?;
                    let mask = settable_phases(v);
                    if mask & IN_STEP == 0 || mask & IN_INITIALIZATION == 0 {
                        return Err(not_settable(
                            v,
                            "an input-file column",
                            "in initialisation and step mode (inputs and tunable parameters)",
                        ));
                    }
                    if v.variable_type() == VariableType::String {
                        return Err(SimulationError::UnsupportedInputType {
                            name: name.clone(),
                            variable_type: VariableType::String,
                        });
                    }
                    // Interpolation is for continuous Real inputs; the
                    // others change at events only and are held.
                    let continuous = v.variable_type() == VariableType::Real
                        && v.variability == Variability::Continuous
                        && v.causality == Causality::Input;
                    bound.push(InputColumn {
                        column,
                        variable: v.clone(),
                        interpolation: if continuous {
                            spec.interpolation
                        } else {
                            Interpolation::Hold
                        },
                    });
                }
                check_cells(&table, &bound, md)?;
                Some((table, bound))
            }
        };

        let tolerance = spec.relative_tolerance.or_else(|| {
            md.default_experiment
                .and_then(|d| d.tolerance)
                .filter(|t| t.is_finite() && *t > 0.0)
        });
        if let Some(t) = spec.relative_tolerance {
            if !(t.is_finite() && t > 0.0) {
                return Err(SimulationError::InvalidOptions(format!(
                    "the relative tolerance must be a positive number, not {t}"
                )));
            }
        }

        Ok(SimulationPlan {
            interface,
            grid,
            record_every,
            columns,
            tolerance,
            start_values,
            constant_inputs,
            inputs,
            spec: spec.clone(),
        })
    }

    /// The spec the plan was made from.
    pub fn spec(&self) -> &SimulationSpec {
        &self.spec
    }

    /// `fmi2Instantiate`'s instance name.
    pub fn instance_name(&self) -> &str {
        self.spec.instance_name.as_deref().unwrap_or("instance")
    }

    /// How to instantiate the FMU for this run (logging on when debug
    /// logging is asked for), with these observers.
    pub fn instance_options(
        &self,
        call_logger: Option<CallLogger>,
        message_handler: Option<MessageHandler>,
    ) -> InstanceOptions {
        InstanceOptions {
            visible: false,
            logging_on: self.spec.debug_logging.is_some(),
            call_logger,
            message_handler,
        }
    }

    /// Rows a complete run records (the start row included).
    pub fn n_rows(&self) -> u64 {
        let n = self.grid.n_steps;
        1 + n / self.record_every + u64::from(!n.is_multiple_of(self.record_every))
    }

    /// Whether the row after step `i` (at point `i + 1`) is recorded.
    #[inline]
    pub(crate) fn records_after(&self, i: u64) -> bool {
        (i + 1).is_multiple_of(self.record_every) || i + 1 == self.grid.n_steps
    }
}

/// Every cell of the Integer, Enumeration and Boolean columns is a value
/// of its variable (Real cells are finite numbers, checked by the table),
/// so that a bad cell is refused before the run, naming its line.
fn check_cells(
    table: &InputTable,
    columns: &[InputColumn],
    md: &ModelDescription,
) -> Result<(), SimulationError> {
    for c in columns {
        if c.variable.variable_type() == VariableType::Real {
            continue;
        }
        for row in 0..table.len() {
            Value::from_number(table.cell(row, c.column), &c.variable, md).map_err(|source| {
                SimulationError::InputCell {
                    source_name: table.source_name().to_string(),
                    line: table.line(row),
                    column: c.variable.name.clone(),
                    source: Box::new(source),
                }
            })?;
        }
    }
    Ok(())
}

fn not_settable(v: &ScalarVariable, what: &'static str, when: &'static str) -> SimulationError {
    SimulationError::NotSettable {
        name: v.name.clone(),
        causality: v.causality,
        variability: v.variability,
        what,
        when,
    }
}

fn output_columns<'a>(
    md: &'a ModelDescription,
    options: &SimulationSpec,
    lookup: &dyn Fn(&str) -> Result<&'a ScalarVariable, SimulationError>,
) -> Result<Vec<OutputColumn>, SimulationError> {
    let chosen: Vec<&ScalarVariable> = if options.output_variables.is_empty() {
        md.model_variables
            .iter()
            .filter(|v| v.causality == Causality::Output)
            .collect()
    } else {
        let mut chosen: Vec<&ScalarVariable> = Vec::new();
        for name in &options.output_variables {
            if chosen.iter().any(|v| &v.name == name) {
                return Err(SimulationError::OutputTwice { name: name.clone() });
            }
            chosen.push(lookup(name)?);
        }
        chosen
    };
    Ok(chosen
        .into_iter()
        .map(|v| OutputColumn {
            name: v.name.clone(),
            variable_type: v.variable_type(),
            value_reference: v.value_reference,
            unit: match &v.kind {
                crate::model_description::VariableKind::Real(r) => r.attributes.unit.clone(),
                _ => None,
            },
        })
        .collect())
}

/// fmpy's automatic output interval: a round number giving 500 to 1000
/// points over `span`.
fn auto_interval(span: f64) -> f64 {
    let mut h = 10f64.powf(span.log10().round() - 3.0);
    let n = span / h;
    if n >= 2500.0 {
        h *= 5.0;
    } else if n >= 2000.0 {
        h *= 4.0;
    } else if n >= 1000.0 {
        h *= 2.0;
    } else if n <= 200.0 {
        h /= 5.0;
    } else if n <= 250.0 {
        h /= 4.0;
    } else if n <= 500.0 {
        h /= 2.0;
    }
    h
}

/// The interfaces a model description declares, co-simulation first.
pub fn declared_interfaces(md: &ModelDescription) -> Vec<Interface> {
    let mut out = Vec::with_capacity(2);
    if md.co_simulation.is_some() {
        out.push(Interface::CoSimulation);
    }
    if md.model_exchange.is_some() {
        out.push(Interface::ModelExchange);
    }
    out
}

/// The interface a run uses unless told otherwise: Co-Simulation when the
/// FMU has it (its own solver is the exporter's choice), else Model
/// Exchange; `None` when it declares neither.
pub fn default_interface(md: &ModelDescription) -> Option<Interface> {
    declared_interfaces(md).first().copied()
}

fn time_grid(
    md: &ModelDescription,
    o: &SimulationSpec,
    interface: Interface,
) -> Result<TimeGrid, SimulationError> {
    let de = md.default_experiment.unwrap_or_default();
    let invalid = |m: String| Err(SimulationError::InvalidOptions(m));
    let start = o.start_time.or(de.start_time).unwrap_or(0.0);
    let stop = o.stop_time.or(de.stop_time).unwrap_or(start + 1.0);
    if !start.is_finite() || !stop.is_finite() {
        return invalid(format!(
            "start time {start} and stop time {stop} must be finite numbers"
        ));
    }
    if stop <= start {
        return invalid(format!(
            "the stop time ({stop}) must be after the start time ({start})"
        ));
    }
    let span = stop - start;
    if let Some(interval) = o.output_interval.filter(|h| !(h.is_finite() && *h > 0.0)) {
        // Checked here too: it is the step when no step is given.
        return invalid(format!(
            "the output interval must be a positive number, not {interval}"
        ));
    }
    let step = match (o.step_size, o.output_interval) {
        (Some(h), _) => h,
        (None, Some(h)) => h,
        (None, None) => match de.step_size.filter(|h| h.is_finite() && *h > 0.0) {
            Some(mut h) => {
                while span / h > 1000.0 {
                    h *= 2.0;
                }
                h
            }
            None => auto_interval(span),
        },
    };
    if !(step.is_finite() && step > 0.0) {
        return invalid(format!(
            "the step size must be a positive number, not {step}"
        ));
    }
    let (grid, whole) = TimeGrid::uniform(start, stop, step)?;
    // Only a co-simulation FMU's own solver can be fixed-step; a Model
    // Exchange driver takes any step.
    let fixed_step = interface == Interface::CoSimulation
        && md
            .co_simulation
            .as_ref()
            .is_some_and(|cs| !cs.can_handle_variable_communication_step_size);
    if fixed_step && !whole {
        let n_steps = grid.n_steps;
        let last = stop - (start + (n_steps - 1) as f64 * step);
        let below = start + (n_steps - 1) as f64 * step;
        let above = start + n_steps as f64 * step;
        return Err(SimulationError::FixedStepMismatch {
            step,
            span,
            last_step: last,
            stop_below: below,
            stop_above: above,
        });
    }
    Ok(TimeGrid { fixed_step, ..grid })
}

fn record_every(grid: &TimeGrid, output_interval: Option<f64>) -> Result<u64, SimulationError> {
    let Some(interval) = output_interval else {
        return Ok(1);
    };
    if !(interval.is_finite() && interval > 0.0) {
        return Err(SimulationError::InvalidOptions(format!(
            "the output interval must be a positive number, not {interval}"
        )));
    }
    let k = interval / grid.step;
    let nearest = k.round();
    if nearest < 1.0 || (k - nearest).abs() > TIME_TOLERANCE * k.max(1.0) {
        return Err(SimulationError::InvalidOptions(format!(
            "the output interval ({interval}) must be a whole multiple of the step size ({})",
            grid.step
        )));
    }
    Ok(nearest as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn md(extra: &str, variable_step: bool) -> ModelDescription {
        ModelDescription::parse_str(&format!(
            r#"<fmiModelDescription fmiVersion="2.0" modelName="m" guid="g">
  <CoSimulation modelIdentifier="m" canHandleVariableCommunicationStepSize="{variable_step}"/>
  {extra}
  <ModelVariables>
    <ScalarVariable name="y" valueReference="0" causality="output"><Real/></ScalarVariable>
    <ScalarVariable name="u" valueReference="1" causality="input"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="p" valueReference="2" causality="parameter" variability="fixed"><Real start="1"/></ScalarVariable>
    <ScalarVariable name="c" valueReference="3" causality="calculatedParameter" variability="fixed"><Real/></ScalarVariable>
  </ModelVariables>
  <ModelStructure><Outputs><Unknown index="1"/></Outputs><InitialUnknowns><Unknown index="1"/><Unknown index="4"/></InitialUnknowns></ModelStructure>
</fmiModelDescription>"#
        ))
        .unwrap()
    }

    fn plan(md: &ModelDescription, o: SimulationSpec) -> Result<SimulationPlan, SimulationError> {
        SimulationPlan::new(md, &o)
    }

    #[test]
    fn points_are_start_plus_i_times_step_without_drift() {
        let m = md("", true);
        let p = plan(
            &m,
            SimulationSpec {
                start_time: Some(0.0),
                stop_time: Some(1000.0),
                step_size: Some(0.1),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(p.grid.n_steps, 10_000);
        assert_eq!(p.grid.point(7_777), 7_777.0 * 0.1);
        assert_eq!(p.grid.point(10_000), 1000.0);
        // A running sum of 0.1 drifts by ~1e-10 over 10 000 steps.
        let mut sum = 0.0f64;
        for _ in 0..10_000 {
            sum += 0.1;
        }
        assert!((sum - 1000.0).abs() > 1e-10);
        assert!((p.grid.point(9_999) + p.grid.step_size(9_999) - 1000.0).abs() == 0.0);
    }

    #[test]
    fn a_partial_last_step_ends_exactly_at_the_stop_time() {
        let m = md("", true);
        let p = plan(
            &m,
            SimulationSpec {
                stop_time: Some(1.05),
                step_size: Some(0.1),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(p.grid.n_steps, 11);
        assert!((p.grid.step_size(10) - 0.05).abs() < 1e-12);
        assert!((0..11).all(|i| p.grid.step_size(i) > 0.0));
    }

    #[test]
    fn a_fixed_step_fmu_refuses_a_span_that_is_not_a_multiple_of_the_step() {
        let m = md("", false);
        let err = plan(
            &m,
            SimulationSpec {
                stop_time: Some(1.05),
                step_size: Some(0.1),
                ..Default::default()
            },
        )
        .unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("canHandleVariableCommunicationStepSize"),
            "{text}"
        );
        assert!(text.contains("1 or 1.1"), "{text}");
        let ok = plan(
            &m,
            SimulationSpec {
                stop_time: Some(1.0),
                step_size: Some(0.1),
                ..Default::default()
            },
        )
        .unwrap();
        assert!(ok.grid.fixed_step);
        assert!((0..10).all(|i| ok.grid.step_size(i) == 0.1));
    }

    #[test]
    fn defaults_come_from_the_default_experiment_like_fmpy() {
        let m = md(
            r#"<DefaultExperiment startTime="1" stopTime="3" stepSize="0.001"/>"#,
            true,
        );
        let p = plan(&m, SimulationSpec::default()).unwrap();
        assert_eq!((p.grid.start, p.grid.stop), (1.0, 3.0));
        // 0.001 doubled until at most 1000 steps: 0.002.
        assert_eq!(p.grid.step, 0.002);
        let m = md("", true);
        let p = plan(&m, SimulationSpec::default()).unwrap();
        assert_eq!((p.grid.start, p.grid.stop, p.grid.step), (0.0, 1.0, 0.002));
        assert_eq!(auto_interval(200.0), 0.4);
        assert_eq!(auto_interval(10.0), 0.02);
    }

    #[test]
    fn the_output_interval_records_every_kth_point_and_the_last() {
        let m = md("", true);
        let p = plan(
            &m,
            SimulationSpec {
                stop_time: Some(1.2),
                step_size: Some(0.1),
                output_interval: Some(0.5),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(p.record_every, 5);
        assert_eq!(p.n_rows(), 4); // 0, 0.5, 1.0, 1.2
        let bad = plan(
            &m,
            SimulationSpec {
                step_size: Some(0.1),
                output_interval: Some(0.25),
                ..Default::default()
            },
        );
        assert!(bad.unwrap_err().to_string().contains("whole multiple"));
    }

    #[test]
    fn table_cells_outside_an_enumeration_or_a_boolean_are_refused_naming_line_and_column() {
        let m = ModelDescription::parse_str(
            r#"<fmiModelDescription fmiVersion="2.0" modelName="m" guid="g">
  <CoSimulation modelIdentifier="m"/>
  <TypeDefinitions><SimpleType name="Mode"><Enumeration><Item name="off" value="1"/><Item name="on" value="2"/></Enumeration></SimpleType></TypeDefinitions>
  <ModelVariables>
    <ScalarVariable name="mode" valueReference="0" causality="input" variability="discrete"><Enumeration declaredType="Mode" start="1"/></ScalarVariable>
    <ScalarVariable name="b" valueReference="0" causality="input" variability="discrete"><Boolean start="false"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure/>
</fmiModelDescription>"#,
        )
        .unwrap();
        let with_table = |text: &str| {
            let table = InputTable::from_csv_reader(text.as_bytes(), "in.csv").unwrap();
            SimulationPlan::with_inputs(&m, &SimulationSpec::default(), Some(table))
        };
        with_table("time,mode,b\n0,1,0\n1,2,1\n").unwrap();
        let chain = |e: SimulationError| {
            let source = std::error::Error::source(&e).map(|s| s.to_string());
            format!("{e}: {}", source.unwrap_or_default())
        };
        assert_eq!(
            chain(with_table("time,mode,b\n0,1,0\n1,3,1\n").unwrap_err()),
            "in.csv: line 3, column 'mode': variable 'mode' is Enumeration: cannot read `3` as \
             one of its items: 1 (off), 2 (on)"
        );
        assert_eq!(
            chain(with_table("time,mode,b\n0,1,2\n").unwrap_err()),
            "in.csv: line 2, column 'b': variable 'b' is Boolean: cannot read `2` as 0 (false) \
             or 1 (true)"
        );
        let nan = plan(
            &m,
            SimulationSpec {
                start_values: vec![("mode".into(), "7".into())],
                ..Default::default()
            },
        );
        assert!(nan.unwrap_err().to_string().contains("one of its items"));
    }

    #[test]
    fn names_values_and_phases_are_checked_before_anything_runs() {
        let m = md("", true);
        let o = |f: fn(&mut SimulationSpec)| {
            let mut o = SimulationSpec::default();
            f(&mut o);
            plan(&m, o).map(|_| ()).unwrap_err().to_string()
        };
        assert!(o(|o| o.output_variables = vec!["y".into(), "y".into()]).contains("twice"));
        assert!(
            o(|o| o.start_values = vec![("c".into(), "1".into())]).contains("calculatedParameter")
        );
        assert!(o(|o| o.start_values = vec![("y".into(), "1".into())]).contains("output"));
        assert!(
            o(|o| o.start_values = vec![("p".into(), "one".into())]).contains("cannot read `one`")
        );
        assert!(
            o(|o| o.start_values = vec![("pp".into(), "1".into())]).contains("did you mean 'p'")
        );
        let twice = o(|o| {
            o.start_values = vec![("u".into(), "1".into())];
            o.constant_inputs = vec![("u".into(), "2".into())];
        });
        assert!(twice.contains("'u'") && twice.contains("twice"), "{twice}");
        assert!(o(|o| o.start_values = vec![("p".into(), "nan".into())])
            .contains("cannot read `nan` as a finite number"));
        assert!(
            o(|o| o.constant_inputs = vec![("u".into(), "1e400".into())])
                .contains("cannot read `1e400` as a finite number")
        );
        assert!(o(|o| o.stop_time = Some(f64::NAN)).contains("finite"));
        assert!(o(|o| o.step_size = Some(0.0)).contains("positive"));
        let p = plan(
            &m,
            SimulationSpec {
                start_values: vec![("p".into(), "2".into()), ("u".into(), "3".into())],
                ..Default::default()
            },
        )
        .unwrap();
        assert!(p.start_values.iter().all(|a| a.before_initialization));
    }
}
