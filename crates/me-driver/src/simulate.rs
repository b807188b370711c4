//! fmi2's simulation loop on either interface: the same plan, inputs and
//! recording; Co-Simulation through fmi2 itself, Model Exchange through a
//! [`crate::ModelExchangeDriver`].

use std::path::Path;

use fmi2::simulation::{check_log_categories, simulate_stepper};
use fmi2::{
    Fmu, InstanceOptions, Interface, Recorder, SimulationError, SimulationOptions, SimulationPlan,
    SimulationResult, SimulationSummary,
};

use crate::{DriverOptions, ModelExchangeDriver};

/// Runs `options` (its `interface`, default Co-Simulation when the FMU has
/// it), handing each row to `recorder`.
pub fn simulate_streaming(
    fmu: &Fmu,
    options: SimulationOptions,
    driver: DriverOptions,
    recorder: &mut dyn Recorder,
) -> Result<SimulationSummary, SimulationError> {
    let plan = SimulationPlan::new(fmu.model_description(), &options)?;
    simulate_plan(fmu, &plan, options, driver, recorder)
}

/// Runs an already made plan (from the same options).
pub fn simulate_plan(
    fmu: &Fmu,
    plan: &SimulationPlan,
    mut options: SimulationOptions,
    driver: DriverOptions,
    recorder: &mut dyn Recorder,
) -> Result<SimulationSummary, SimulationError> {
    if plan.interface == Interface::CoSimulation {
        // fmi2's own loop: the Co-Simulation path stays exactly as it is.
        return fmi2::simulation::simulate_plan(fmu, plan, options, recorder);
    }
    check_log_categories(fmu, &options)?;
    let mut stepper = ModelExchangeDriver::instantiate(
        fmu,
        options.instance_name.as_deref().unwrap_or("instance"),
        InstanceOptions {
            visible: false,
            logging_on: options.debug_logging.is_some(),
            call_logger: options.call_logger.take(),
            message_handler: options.message_handler.take(),
        },
        driver,
    )?;
    simulate_stepper(&mut stepper, plan, options, recorder)
}

/// Runs `options` keeping every row.
pub fn simulate(
    fmu: &Fmu,
    options: SimulationOptions,
    driver: DriverOptions,
) -> Result<SimulationResult, SimulationError> {
    let mut collect = Collect::default();
    let summary = simulate_streaming(fmu, options, driver, &mut collect)?;
    Ok(SimulationResult {
        columns: collect.columns,
        time: collect.time,
        rows: collect.rows,
        summary,
    })
}

/// Opens the FMU at `path` and runs `options` (fmpy's `simulate_fmu`).
pub fn simulate_fmu(
    path: impl AsRef<Path>,
    options: SimulationOptions,
    driver: DriverOptions,
) -> Result<SimulationResult, SimulationError> {
    let fmu = Fmu::open(path)?;
    simulate(&fmu, options, driver)
}

#[derive(Default)]
struct Collect {
    columns: Vec<fmi2::simulation::OutputColumn>,
    time: Vec<f64>,
    rows: Vec<Vec<fmi2::Value>>,
}

impl Recorder for Collect {
    fn start(
        &mut self,
        columns: &[fmi2::simulation::OutputColumn],
    ) -> Result<(), fmi2::simulation::RecorderError> {
        self.columns = columns.to_vec();
        Ok(())
    }
    fn record(
        &mut self,
        time: f64,
        values: &[fmi2::Value],
    ) -> Result<(), fmi2::simulation::RecorderError> {
        self.time.push(time);
        self.rows.push(values.to_vec());
        Ok(())
    }
}
