//! `tclrl fmu simulate`: the arguments (fmpy's / fmi-sim's options) as a
//! `fmi2::SimulationSpec` for `fmu_worker::simulate_fmu`, its CSV streamed
//! into a temporary file that is renamed into place only when the run
//! succeeded.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::Args;
use fmi2::simulation::{OutputColumn, RecorderError};
use fmi2::{
    CsvRecorder, Interpolation, Recorder, SimulationEnd, SimulationPlan, SimulationSpec, Value,
};
use fmu_worker::Isolation;
use outfile::AtomicFile;

#[derive(Args)]
pub struct FmuSimulateArgs {
    /// The FMU file.
    pub fmu: PathBuf,
    /// The FMI interface to drive (default: Co-Simulation when the FMU has
    /// it, else Model Exchange, integrated by tclrl with --solver).
    #[arg(long, value_enum)]
    pub interface: Option<crate::InterfaceArg>,
    /// Model Exchange integrator: bdf (variable-order BDF, for stiff
    /// models; fmpy's CVode is a BDF too) or tsit45 (explicit Runge-Kutta
    /// 5(4) with error control, for non-stiff ones).
    #[arg(long, default_value = "bdf", value_parser = ["bdf", "tsit45"])]
    pub solver: String,
    /// Model Exchange: absolute tolerance of every state (default: the
    /// relative tolerance times the state's nominal value).
    #[arg(long)]
    pub absolute_tolerance: Option<f64>,
    /// Start time (default: the FMU's DefaultExperiment startTime, else 0).
    #[arg(long = "start-time", visible_alias = "start")]
    pub start: Option<f64>,
    /// Stop time (default: DefaultExperiment stopTime, else start + 1).
    #[arg(long = "stop-time", visible_alias = "stop")]
    pub stop: Option<f64>,
    /// Communication step size (default: --output-interval, else
    /// DefaultExperiment stepSize, else a round step giving 500-1000 steps).
    #[arg(long, visible_alias = "step-size")]
    pub step: Option<f64>,
    /// Write a row every this much time, a whole multiple of --step
    /// (default: every step); the stop time is always written.
    #[arg(long)]
    pub output_interval: Option<f64>,
    /// Start value, set before initialisation: NAME=VALUE (repeatable).
    #[arg(long = "set", value_parser = crate::parse_assignment)]
    pub set: Vec<(String, String)>,
    /// Start values of parameters and inputs: NAME=VALUE ..., each set in
    /// the phase FMI allows for it (same as --set).
    #[arg(long = "start-values", value_parser = crate::parse_assignment, num_args = 1..)]
    pub start_values: Vec<(String, String)>,
    /// Constant input value, set in initialisation mode: NAME=VALUE.
    #[arg(long = "input", value_parser = crate::parse_assignment)]
    pub input: Vec<(String, String)>,
    /// Time-varying inputs (fmpy's format): CSV, first column the time, one
    /// column per input or tunable parameter. A value holds from its row's
    /// time until the next row (for discrete and continuous inputs alike);
    /// two rows with the same time make a step.
    #[arg(long)]
    pub input_file: Option<PathBuf>,
    /// Interpolate continuous Real inputs of --input-file linearly between
    /// rows (fmpy's default) instead of holding them.
    #[arg(long, requires = "input_file")]
    pub interpolate: bool,
    /// Variables to record, comma separated (default: all outputs).
    #[arg(long, visible_alias = "output-variables", value_delimiter = ',', num_args = 1..)]
    pub output: Vec<String>,
    /// Relative tolerance passed to fmi2SetupExperiment, and of the Model
    /// Exchange integrator (default: DefaultExperiment tolerance, else none;
    /// the integrator then uses 1e-5, as fmpy).
    #[arg(long)]
    pub relative_tolerance: Option<f64>,
    /// Log every FMI call with its arguments and status, to stderr, or to
    /// a file with --fmi-logging=FILE.
    #[arg(long, num_args = 0..=1, require_equals = true, default_missing_value = "-", value_name = "FILE")]
    pub fmi_logging: Option<PathBuf>,
    /// Turn on the FMU's logging for these categories (none given: all)
    /// and show its messages on stderr.
    #[arg(long, num_args = 0.., value_delimiter = ',', value_name = "CATEGORY")]
    pub debug_logging: Option<Vec<String>>,
    /// Wall-clock limit for the whole run, in seconds (checked between
    /// steps); past it the run fails and no output is written.
    #[arg(long, value_name = "SECONDS")]
    pub timeout: Option<f64>,
    /// Run even when the run's size (steps, CSV bytes) looks absurd.
    #[arg(long)]
    pub force: bool,
    /// Output CSV (written only when the run completes).
    #[arg(long, visible_alias = "output-file")]
    pub out: PathBuf,
    #[command(flatten)]
    pub isolation: crate::isolation::IsolationArgs,
}

/// The CSV recorder, warning once per variable about NaN/Inf values.
struct CliRecorder {
    csv: CsvRecorder<AtomicFile>,
}

impl Recorder for CliRecorder {
    fn start(&mut self, columns: &[OutputColumn]) -> Result<(), RecorderError> {
        self.csv.start(columns)
    }

    fn record(&mut self, time: f64, values: &[Value]) -> Result<(), RecorderError> {
        self.csv.record(time, values)
    }

    fn non_finite(&mut self, column: &OutputColumn, time: f64, value: f64) {
        eprintln!(
            "warning: output '{}' is {value} at t = {time} (written as is; further non-finite \
             values of '{}' are not reported)",
            column.name, column.name
        );
    }
}

/// Where `--fmi-logging` lines go.
enum CallLog {
    Stderr,
    File(Arc<Mutex<AtomicFile>>),
}

pub fn run(args: &FmuSimulateArgs) -> Result<()> {
    // Everything that can be checked without the FMU's code, first.
    check_files(args)?;
    let archive = fmi2::FmuArchive::read(&args.fmu)
        .with_context(|| format!("reading {}", args.fmu.display()))?;
    env_model::warnings::summarise(&args.fmu, archive.warnings(), false);
    let (spec, driver) = spec(args)?;
    let plan = SimulationPlan::new(archive.model_description(), &spec)?;
    check_size(&plan, args.force)?;
    let out = AtomicFile::create(&args.out)?;
    let call_log = match args.fmi_logging.as_deref() {
        None => None,
        Some(p) if p == Path::new("-") => Some(CallLog::Stderr),
        Some(p) => Some(CallLog::File(Arc::new(Mutex::new(AtomicFile::create(p)?)))),
    };
    let call_logger = call_log.as_ref().map(|log| -> fmi2::CallLogger {
        match log {
            CallLog::Stderr => Box::new(|line: &str| eprintln!("{line}")),
            CallLog::File(file) => {
                let file = file.clone();
                Box::new(move |line: &str| {
                    let mut f = file.lock().unwrap_or_else(|p| p.into_inner());
                    // A failed write surfaces when the file is committed.
                    let _ = writeln!(f, "{line}");
                })
            }
        }
    });

    let mut recorder = CliRecorder {
        csv: CsvRecorder::new(out),
    };
    let md = archive.model_description();
    let result = match args.isolation.decide(md)? {
        None => {
            let fmu = crate::cache::open_fmu(&args.fmu)?;
            let r = fmu_worker::simulate_fmu(
                Isolation::InProcess(&fmu),
                &plan,
                &driver,
                &mut recorder,
                call_logger,
            );
            drop(fmu);
            r
        }
        Some(options) => {
            crate::cache::prepare_for_workers(&args.fmu)
                .with_context(|| format!("opening {}", args.fmu.display()))?;
            let isolation = Isolation::Worker {
                fmu: &args.fmu,
                model_name: &md.model_name,
                options: &options,
            };
            fmu_worker::simulate_fmu(isolation, &plan, &driver, &mut recorder, call_logger)
        }
    };
    // The call log is kept whether or not the run succeeded: it is how a
    // failure is understood.
    if let Some(CallLog::File(file)) = call_log {
        let path = args.fmi_logging.clone().unwrap_or_default();
        let file = Arc::try_unwrap(file)
            .map_err(|_| anyhow::anyhow!("the FMI call log is still in use"))?
            .into_inner()
            .unwrap_or_else(|p| p.into_inner());
        file.commit()
            .with_context(|| format!("writing the FMI call log {}", path.display()))?;
    }
    let summary = result.with_context(|| format!("simulating {}", args.fmu.display()))?;
    let file = recorder
        .csv
        .into_inner()
        .map_err(|e| anyhow::anyhow!("writing {}: {e}", args.out.display()))?;
    file.commit()?;
    if let SimulationEnd::Terminated { time } = summary.end {
        let how = match plan.interface {
            fmi2::Interface::CoSimulation => {
                "fmi2DoStep returned fmi2Discard with fmi2Terminated = true"
            }
            fmi2::Interface::ModelExchange => "it set terminateSimulation",
        };
        eprintln!(
            "note: the FMU ended the simulation itself at t = {time} ({how}), before the stop \
             time {}; {} rows up to t = {time} written to {}",
            plan.grid.stop,
            summary.rows,
            args.out.display()
        );
    }
    Ok(())
}

/// No output replaces the FMU, the input file or the other output.
fn check_files(args: &FmuSimulateArgs) -> Result<()> {
    let mut inputs = vec![("the FMU", args.fmu.as_path())];
    if let Some(p) = &args.input_file {
        inputs.push(("--input-file", p.as_path()));
    }
    let mut outputs = vec![("--out", args.out.as_path())];
    if let Some(p) = args.fmi_logging.as_deref().filter(|p| *p != Path::new("-")) {
        outputs.push(("--fmi-logging", p));
    }
    Ok(infile::check_outputs(&inputs, &outputs)?)
}

/// The arguments as the run's spec and the Model Exchange integrator's
/// options.
fn spec(args: &FmuSimulateArgs) -> Result<(SimulationSpec, me_driver::DriverOptions)> {
    if let Some(a) = args.absolute_tolerance.filter(|a| !crate::positive(*a)) {
        bail!("--absolute-tolerance must be a positive number, got {a}");
    }
    let timeout =
        match args.timeout {
            None => None,
            Some(s) => Some(Duration::try_from_secs_f64(s).map_err(|_| {
                anyhow::anyhow!("--timeout needs a number of seconds >= 0, not {s}")
            })?),
        };
    let spec = SimulationSpec {
        interface: args.interface.map(crate::InterfaceArg::interface),
        start_time: args.start,
        stop_time: args.stop,
        step_size: args.step,
        output_interval: args.output_interval,
        relative_tolerance: args.relative_tolerance,
        start_values: args.set.iter().chain(&args.start_values).cloned().collect(),
        constant_inputs: args.input.clone(),
        input_file: args.input_file.clone(),
        interpolation: if args.interpolate {
            Interpolation::Linear
        } else {
            Interpolation::Hold
        },
        output_variables: args.output.clone(),
        timeout,
        debug_logging: args.debug_logging.clone(),
        instance_name: Some("tclrl".into()),
    };
    let driver = me_driver::DriverOptions {
        method: args.solver.parse().context("--solver")?,
        relative_tolerance: args.relative_tolerance,
        absolute_tolerance: args.absolute_tolerance,
        ..me_driver::DriverOptions::default()
    };
    Ok((spec, driver))
}

/// Refuses a run whose size looks like a mistake, saying how big it is.
fn check_size(plan: &SimulationPlan, force: bool) -> Result<()> {
    let size = crate::run_size::RunSize {
        start: plan.grid.start,
        stop: plan.grid.stop,
        step: plan.grid.step,
        steps: plan.grid.n_steps,
        rows: plan.n_rows(),
        columns: plan.columns.len() as u64,
    };
    crate::run_size::check(&size, force, "--stop-time", "--step")
}
