//! A fixed-step simulation of an FMU, modelled on fmpy's `simulate_fmu`:
//! a [`SimulationSpec`] (data: times, values, inputs, outputs, logging) in,
//! rows out, over any [`Stepper`], so every interface and every front end
//! shares one loop. Opening the FMU and choosing the stepper (a
//! Co-Simulation instance, a Model Exchange driver, in process or in a
//! worker) is the caller's: the `fmu-worker` crate's `simulate_fmu` does
//! both.
//!
//! * The run is planned from the model description first
//!   ([`SimulationPlan::new`]: time grid, columns, values and their phases
//!   checked, the input file read, nothing loaded), so a typo fails before
//!   the FMU runs and a caller can judge the run's size.
//! * [`run()`] drives a stepper through the plan, handing each row to a
//!   [`Recorder`] as soon as it is read (memory independent of the run's
//!   length; [`CsvRecorder`] writes CSV, [`Collect`] keeps every row).
//! * Communication points are `start + i * step` (never a running sum); an
//!   FMU with `canHandleVariableCommunicationStepSize = false` gets exactly
//!   `step` every time, and a stop time that would need another step is
//!   refused; no step is ever zero.
//! * Values: start values before initialisation (or in initialisation
//!   mode when only allowed there), constant inputs in initialisation mode,
//!   an input table before each step (held, or interpolated for continuous
//!   Real inputs); `fmi2SetupExperiment` gets the tolerance and the stop time.
//! * An FMU that ends the simulation itself ([`crate::StepOutcome::Terminated`])
//!   ends the run cleanly with a last row at its last successful time
//!   ([`SimulationEnd::Terminated`]), as fmpy does.
//! * The first NaN or infinite value of each Real column is reported once
//!   ([`Recorder::non_finite`], [`SimulationSummary::non_finite`]).

mod csv;
mod plan;
mod run;

use std::path::PathBuf;
use std::time::Duration;

use serde::{Deserialize, Serialize};

pub use self::csv::CsvRecorder;
pub use plan::{declared_interfaces, default_interface, OutputColumn, SimulationPlan, TimeGrid};

use crate::error::Fmi2Error;
use crate::ffi::Interface;
use crate::input::{InputError, Interpolation};
use crate::model_description::{Causality, ModelDescription, Variability, VariableType};
use crate::stepper::Stepper;
use crate::value::{Value, ValueError};

/// What to simulate and how, as data (every field optional; see
/// [`SimulationPlan::new`] for the defaults). Serialisable: an isolated
/// run's worker gets it as it is.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SimulationSpec {
    /// The interface to drive (default: Co-Simulation when the FMU has
    /// it, else Model Exchange; see [`crate::default_interface`]). A Model
    /// Exchange run needs a stepper with an integrator ([`run()`] on the
    /// `me-driver` crate's driver).
    pub interface: Option<Interface>,
    /// First communication point (default: `DefaultExperiment/@startTime`, else 0).
    pub start_time: Option<f64>,
    /// Last communication point (default: `@stopTime`, else start + 1).
    pub stop_time: Option<f64>,
    /// Communication step size (default: the output interval, else
    /// `@stepSize` doubled until at most 1000 steps, else a round interval
    /// giving 500 to 1000 steps).
    pub step_size: Option<f64>,
    /// Record a row every this much time: a whole multiple of the step
    /// (default: every step). The stop time is always recorded.
    pub output_interval: Option<f64>,
    /// `fmi2SetupExperiment`'s tolerance (default: `@tolerance`, else none).
    pub relative_tolerance: Option<f64>,
    /// `NAME=VALUE` start values (parameters, inputs, anything settable
    /// before or during initialisation), read by the variable's type.
    pub start_values: Vec<(String, String)>,
    /// Inputs held at one value, set in initialisation mode.
    pub constant_inputs: Vec<(String, String)>,
    /// Time-varying inputs (inputs and tunable parameters), set before
    /// each step: a CSV file read by [`crate::InputTable::from_csv_path`] when the
    /// run is planned.
    pub input_file: Option<PathBuf>,
    /// How the inputs apply between rows (continuous Real inputs only; the
    /// others are always held).
    pub interpolation: Interpolation,
    /// The variables to record, in this order (default: every output).
    pub output_variables: Vec<String>,
    /// Wall-clock limit for the whole run, checked before each step.
    pub timeout: Option<Duration>,
    /// `None`: FMU logging off. `Some(categories)`: `loggingOn` and
    /// `fmi2SetDebugLogging(true, categories)` (empty: all categories).
    pub debug_logging: Option<Vec<String>>,
    /// `fmi2Instantiate`'s instance name (default `"instance"`).
    pub instance_name: Option<String>,
}

/// Receives the rows of a run as they are read ([`run()`]).
pub trait Recorder {
    /// Called once before the first row with the recorded columns (the
    /// time is not among them).
    fn start(&mut self, columns: &[OutputColumn]) -> Result<(), RecorderError> {
        let _ = columns;
        Ok(())
    }

    /// One row: the communication point and the values, in column order.
    fn record(&mut self, time: f64, values: &[Value]) -> Result<(), RecorderError>;

    /// The first NaN or infinite value of a Real column (once per column,
    /// before the row that holds it is recorded).
    fn non_finite(&mut self, column: &OutputColumn, time: f64, value: f64) {
        let _ = (column, time, value);
    }
}

/// What a [`Recorder`] may fail with (e.g. an I/O error writing a file).
pub type RecorderError = Box<dyn std::error::Error + Send + Sync>;

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SimulationEnd {
    /// It reached the stop time.
    StopTime,
    /// The FMU ended the simulation itself at this time (its last
    /// successful time), where the last row was recorded.
    Terminated {
        /// The last successful time.
        time: f64,
    },
}

/// A NaN or infinite value of a Real column, first seen at `time`.
#[derive(Debug, Clone, PartialEq)]
pub struct NonFinite {
    /// The column.
    pub variable: String,
    /// The first time it was not finite.
    pub time: f64,
    /// The value (NaN, inf or -inf).
    pub value: f64,
}

/// What a run did.
#[derive(Debug, Clone, PartialEq)]
pub struct SimulationSummary {
    /// How it ended.
    pub end: SimulationEnd,
    /// `fmi2DoStep` calls made.
    pub steps: u64,
    /// Rows recorded.
    pub rows: u64,
    /// The time of the last row.
    pub last_time: f64,
    /// Columns that held a NaN or infinite value (first occurrence each).
    pub non_finite: Vec<NonFinite>,
}

/// Every row of a run ([`Collect`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SimulationResult {
    /// The recorded columns (time excluded).
    pub columns: Vec<OutputColumn>,
    /// The time of each row.
    pub time: Vec<f64>,
    /// The values of each row, in column order.
    pub rows: Vec<Vec<Value>>,
    /// How the run went.
    pub summary: SimulationSummary,
}

impl SimulationResult {
    /// One column as numbers (Booleans 0/1), `None` for an unknown or a
    /// String column.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let j = self.columns.iter().position(|c| c.name == name)?;
        self.rows.iter().map(|r| r[j].as_f64()).collect()
    }
}

/// Keeps every row in memory ([`Collect::into_result`]).
#[derive(Debug, Default)]
pub struct Collect {
    columns: Vec<OutputColumn>,
    time: Vec<f64>,
    rows: Vec<Vec<Value>>,
}

impl Collect {
    /// The rows kept, with the run's summary.
    pub fn into_result(self, summary: SimulationSummary) -> SimulationResult {
        SimulationResult {
            columns: self.columns,
            time: self.time,
            rows: self.rows,
            summary,
        }
    }
}

impl Recorder for Collect {
    fn start(&mut self, columns: &[OutputColumn]) -> Result<(), RecorderError> {
        self.columns = columns.to_vec();
        Ok(())
    }

    fn record(&mut self, time: f64, values: &[Value]) -> Result<(), RecorderError> {
        self.time.push(time);
        self.rows.push(values.to_vec());
        Ok(())
    }
}

/// Why a run could not be done.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimulationError {
    /// An FMI call failed, or a name is unknown (with suggestions).
    #[error(transparent)]
    Fmi(#[from] Fmi2Error),
    /// A value's text does not fit its variable's type.
    #[error(transparent)]
    Value(#[from] ValueError),
    /// An input table is unusable.
    #[error(transparent)]
    Input(#[from] InputError),
    /// A cell of an input table is not a value of its column's variable
    /// (an Enumeration value outside its items, a Boolean other than 0/1).
    #[error("{source_name}: line {line}, column '{column}'")]
    InputCell {
        /// Where the table comes from.
        source_name: String,
        /// 1-based line.
        line: usize,
        /// The column (the variable's name).
        column: String,
        /// What is wrong with the value.
        #[source]
        source: Box<ValueError>,
    },
    /// Times, steps or tolerances that make no sense.
    #[error("{0}")]
    InvalidOptions(String),
    /// The FMU only takes one step size, and the run would need another.
    #[error(
        "the FMU has canHandleVariableCommunicationStepSize=\"false\": its step size is fixed, \
         and the span {span} is not a multiple of the step {step} (the last step would be \
         {last_step}); choose a stop time of {stop_below} or {stop_above}, or a step that \
         divides the span"
    )]
    FixedStepMismatch {
        /// The step size.
        step: f64,
        /// `stop - start`.
        span: f64,
        /// The step the end would need.
        last_step: f64,
        /// The nearest reachable stop time below.
        stop_below: f64,
        /// The nearest reachable stop time above.
        stop_above: f64,
    },
    /// A variable is listed twice among the recorded ones.
    #[error("output variable '{name}' is listed twice")]
    OutputTwice {
        /// The variable.
        name: String,
    },
    /// A variable gets a value from two sources.
    #[error("variable '{name}' is given a value twice: as {first} and as {second}")]
    AssignedTwice {
        /// The variable.
        name: String,
        /// The first source.
        first: &'static str,
        /// The second source.
        second: &'static str,
    },
    /// The FMI rules do not let this variable be set where it would be.
    #[error(
        "variable '{name}' (causality {causality}, variability {variability}) cannot be {what}: \
         FMI 2.0 does not allow setting it {when}"
    )]
    NotSettable {
        /// The variable.
        name: String,
        /// Its causality.
        causality: Causality,
        /// Its variability.
        variability: Variability,
        /// The role it was given.
        what: &'static str,
        /// When it would have been set.
        when: &'static str,
    },
    /// An input table column of a type tables cannot hold.
    #[error("variable '{name}' is a {variable_type} variable, which an input table cannot set")]
    UnsupportedInputType {
        /// The variable.
        name: String,
        /// Its type.
        variable_type: VariableType,
    },
    /// A debug-logging category the FMU does not declare.
    #[error(
        "the FMU declares no log category '{name}' (it declares: {}){}",
        .declared.join(", "),
        if .suggestions.is_empty() { String::new() } else { format!("; did you mean '{}'?", .suggestions.join("', '")) }
    )]
    UnknownLogCategory {
        /// The category asked for.
        name: String,
        /// The categories of `LogCategories`.
        declared: Vec<String>,
        /// The nearest declared ones.
        suggestions: Vec<String>,
    },
    /// The wall-clock limit passed.
    #[error("the run exceeded its time limit of {limit:?} at t = {time}")]
    Timeout {
        /// The limit.
        limit: Duration,
        /// The communication point reached.
        time: f64,
    },
    /// The recorder failed (e.g. writing the output file).
    #[error("recording the results")]
    Recorder(#[source] RecorderError),
}

/// Runs the plan on an instance the caller made (any [`Stepper`]: a
/// co-simulation instance, or a Model Exchange driver) from
/// [`SimulationPlan::instance_options`], after checking its log
/// categories ([`check_log_categories`]): set up, initialise, then record,
/// apply inputs and step at each communication point.
pub fn run<S: Stepper + ?Sized>(
    stepper: &mut S,
    plan: &SimulationPlan,
    recorder: &mut dyn Recorder,
) -> Result<SimulationSummary, SimulationError> {
    run::run_on(stepper, plan, recorder)
}

/// Refuses debug-logging categories the FMU does not declare (when it
/// declares any).
pub fn check_log_categories(
    md: &ModelDescription,
    plan: &SimulationPlan,
) -> Result<(), SimulationError> {
    run::check_log_categories(md, plan.spec())
}
