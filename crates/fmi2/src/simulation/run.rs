//! The simulation loop on an instantiated stepper: set up, initialise,
//! then for each communication point apply the inputs, step, and record.

use std::time::Instant;

use super::plan::{Assignment, InputColumn, SimulationPlan};
use super::{
    NonFinite, Recorder, SimulationEnd, SimulationError, SimulationSpec, SimulationSummary,
};
use crate::fmu::suggest;
use crate::input::InputTable;
use crate::instance::StepOutcome;
use crate::model_description::{ModelDescription, VariableType};
use crate::stepper::Stepper;
use crate::value::Value;

/// Value references of the recorded columns, grouped by access type, and
/// where each value goes in the row.
struct RowReader {
    real: (Vec<u32>, Vec<usize>, Vec<f64>),
    integer: (Vec<u32>, Vec<usize>, Vec<i32>),
    boolean: (Vec<u32>, Vec<usize>, Vec<bool>),
    string: (Vec<u32>, Vec<usize>, Vec<String>),
    row: Vec<Value>,
    /// Per column: a non-finite value was already reported.
    reported: Vec<bool>,
}

impl RowReader {
    fn new(plan: &SimulationPlan) -> Self {
        let mut r = RowReader {
            real: Default::default(),
            integer: Default::default(),
            boolean: Default::default(),
            string: Default::default(),
            row: Vec::with_capacity(plan.columns.len()),
            reported: vec![false; plan.columns.len()],
        };
        for (j, c) in plan.columns.iter().enumerate() {
            let vr = c.value_reference;
            match c.variable_type.access_type() {
                VariableType::Real => {
                    r.real.0.push(vr);
                    r.real.1.push(j);
                    r.row.push(Value::Real(0.0));
                }
                VariableType::Boolean => {
                    r.boolean.0.push(vr);
                    r.boolean.1.push(j);
                    r.row.push(Value::Boolean(false));
                }
                VariableType::String => {
                    r.string.0.push(vr);
                    r.string.1.push(j);
                    r.row.push(Value::String(String::new()));
                }
                _ => {
                    r.integer.0.push(vr);
                    r.integer.1.push(j);
                    r.row.push(Value::Integer(0));
                }
            }
        }
        r.real.2 = vec![0.0; r.real.0.len()];
        r.integer.2 = vec![0; r.integer.0.len()];
        r.boolean.2 = vec![false; r.boolean.0.len()];
        r.string.2 = vec![String::new(); r.string.0.len()];
        r
    }

    /// Reads the columns (one call per type) and hands the row over.
    fn record<S: Stepper + ?Sized>(
        &mut self,
        inst: &mut S,
        plan: &SimulationPlan,
        time: f64,
        recorder: &mut dyn Recorder,
        summary: &mut SimulationSummary,
    ) -> Result<(), SimulationError> {
        if !self.real.0.is_empty() {
            inst.get_real(&self.real.0, &mut self.real.2)?;
            for (&j, &x) in self.real.1.iter().zip(&self.real.2) {
                self.row[j] = Value::Real(x);
                if !x.is_finite() && !self.reported[j] {
                    self.reported[j] = true;
                    let column = &plan.columns[j];
                    recorder.non_finite(column, time, x);
                    summary.non_finite.push(NonFinite {
                        variable: column.name.clone(),
                        time,
                        value: x,
                    });
                }
            }
        }
        if !self.integer.0.is_empty() {
            inst.get_integer(&self.integer.0, &mut self.integer.2)?;
            for (&j, &x) in self.integer.1.iter().zip(&self.integer.2) {
                self.row[j] = Value::Integer(x);
            }
        }
        if !self.boolean.0.is_empty() {
            inst.get_boolean(&self.boolean.0, &mut self.boolean.2)?;
            for (&j, &x) in self.boolean.1.iter().zip(&self.boolean.2) {
                self.row[j] = Value::Boolean(x);
            }
        }
        if !self.string.0.is_empty() {
            inst.get_string(&self.string.0, &mut self.string.2)?;
            for (&j, x) in self.string.1.iter().zip(&self.string.2) {
                self.row[j] = Value::String(x.clone());
            }
        }
        recorder
            .record(time, &self.row)
            .map_err(SimulationError::Recorder)?;
        summary.rows += 1;
        summary.last_time = time;
        Ok(())
    }
}

/// Sets an input table's values for time `t`, one call per type.
struct InputWriter<'a> {
    table: &'a InputTable,
    real: Vec<(usize, &'a InputColumn)>,
    real_vrs: Vec<u32>,
    real_values: Vec<f64>,
    /// Integer, Enumeration and Boolean columns, set one by one (rare).
    other: Vec<&'a InputColumn>,
}

impl<'a> InputWriter<'a> {
    fn new(table: &'a InputTable, columns: &'a [InputColumn]) -> Self {
        let mut w = InputWriter {
            table,
            real: Vec::new(),
            real_vrs: Vec::new(),
            real_values: Vec::new(),
            other: Vec::new(),
        };
        for c in columns {
            if c.variable.variable_type() == VariableType::Real {
                w.real.push((w.real_vrs.len(), c));
                w.real_vrs.push(c.variable.value_reference);
                w.real_values.push(0.0);
            } else {
                w.other.push(c);
            }
        }
        w
    }

    fn apply<S: Stepper + ?Sized>(&mut self, inst: &mut S, t: f64) -> Result<(), SimulationError> {
        for &(k, c) in &self.real {
            self.real_values[k] = self.table.value_at(c.column, t, c.interpolation);
        }
        if !self.real_vrs.is_empty() {
            inst.set_real(&self.real_vrs, &self.real_values)?;
        }
        for c in &self.other {
            let x = self.table.value_at(c.column, t, c.interpolation);
            inst.set_value(&c.variable.name, &c.value_of(x))?;
        }
        Ok(())
    }
}

fn set_all<'a, S: Stepper + ?Sized>(
    inst: &mut S,
    values: impl Iterator<Item = &'a Assignment>,
) -> Result<(), SimulationError> {
    for a in values {
        inst.set_value(&a.name, &a.value)?;
    }
    Ok(())
}

/// Debug-logging categories must be ones the FMU declares (when it
/// declares any).
pub(super) fn check_log_categories(
    md: &ModelDescription,
    spec: &SimulationSpec,
) -> Result<(), SimulationError> {
    if let Some(categories) = &spec.debug_logging {
        let declared: Vec<String> = md.log_categories.iter().map(|c| c.name.clone()).collect();
        if !declared.is_empty() {
            if let Some(unknown) = categories.iter().find(|c| !declared.contains(c)) {
                return Err(SimulationError::UnknownLogCategory {
                    name: unknown.clone(),
                    suggestions: suggest(unknown, declared.iter().map(String::as_str)),
                    declared,
                });
            }
        }
    }
    Ok(())
}

/// Runs the plan on an instantiated stepper (any interface): set up,
/// initialise, then record, apply inputs and step at each communication
/// point.
pub(super) fn run_on<S: Stepper + ?Sized>(
    inst: &mut S,
    plan: &SimulationPlan,
    recorder: &mut dyn Recorder,
) -> Result<SimulationSummary, SimulationError> {
    let started = Instant::now();
    let SimulationSpec {
        timeout,
        debug_logging,
        ..
    } = plan.spec();
    let timeout = *timeout;

    // 1. Set up.
    if let Some(categories) = debug_logging {
        let categories: Vec<&str> = categories.iter().map(String::as_str).collect();
        inst.set_debug_logging(true, &categories)?;
    }
    let grid = plan.grid;
    inst.setup_experiment(plan.tolerance, grid.start, Some(grid.stop))?;
    // 2. Start values, constant inputs and the first input row.
    set_all(
        inst,
        plan.start_values.iter().filter(|a| a.before_initialization),
    )?;
    inst.enter_initialization_mode()?;
    set_all(
        inst,
        plan.start_values
            .iter()
            .filter(|a| !a.before_initialization),
    )?;
    set_all(inst, plan.constant_inputs.iter())?;
    let mut inputs = plan
        .inputs
        .as_ref()
        .map(|(table, columns)| InputWriter::new(table, columns));
    if let Some(w) = inputs.as_mut() {
        w.apply(inst, grid.start)?;
    }
    inst.exit_initialization_mode()?;

    // 3. The loop: record, apply inputs, step.
    let mut summary = SimulationSummary {
        end: SimulationEnd::StopTime,
        steps: 0,
        rows: 0,
        last_time: grid.start,
        non_finite: Vec::new(),
    };
    let mut reader = RowReader::new(plan);
    recorder
        .start(&plan.columns)
        .map_err(SimulationError::Recorder)?;
    reader.record(inst, plan, grid.start, recorder, &mut summary)?;
    for i in 0..grid.n_steps {
        let t = grid.point(i);
        if let Some(limit) = timeout {
            if started.elapsed() > limit {
                return Err(SimulationError::Timeout { limit, time: t });
            }
        }
        if let Some(w) = inputs.as_mut() {
            w.apply(inst, t)?;
        }
        let outcome = inst.step(t, grid.step_size(i))?;
        summary.steps += 1;
        match outcome {
            StepOutcome::Completed => {
                if plan.records_after(i) {
                    let next = grid.point(i + 1);
                    reader.record(inst, plan, next, recorder, &mut summary)?;
                }
            }
            StepOutcome::Terminated {
                last_successful_time,
            } => {
                if last_successful_time > summary.last_time {
                    reader.record(inst, plan, last_successful_time, recorder, &mut summary)?;
                }
                summary.end = SimulationEnd::Terminated {
                    time: last_successful_time,
                };
                break;
            }
        }
    }
    inst.terminate()?;
    Ok(summary)
}
