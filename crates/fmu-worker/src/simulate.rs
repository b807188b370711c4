//! One FMU simulation, fmpy's `simulate_fmu`: a planned
//! [`fmi2::SimulationSpec`] run on either interface (Co-Simulation by the
//! FMU, Model Exchange by `me-driver`'s integrator), in this process or in
//! a worker, through fmi2's one simulation loop. It lives here because it
//! needs both the driver and the worker launcher; the worker runs the very
//! same in-process path ([`run_in_process`]).

use std::path::Path;

use fmi2::simulation::{check_log_categories, run, NonFinite, OutputColumn};
use fmi2::{
    CallLogger, Fmu, InstanceOptions, Recorder, SimulationEnd, SimulationError, SimulationPlan,
    SimulationSummary,
};
use me_driver::{AnyInstance, DriverOptions};

use crate::black_box::{self, Announced, SharedBlackBox};
use crate::error::WorkerError;
use crate::launch::{Connection, IsolationOptions};
use crate::protocol::{Reply, Request};

/// Where the FMU's code runs.
#[derive(Debug, Clone, Copy)]
pub enum Isolation<'a> {
    /// In this process, on an FMU the caller opened.
    InProcess(&'a Fmu),
    /// In a worker process: this process never loads the FMU's code.
    Worker {
        /// The FMU file (the worker opens it).
        fmu: &'a Path,
        /// Its model name, for messages.
        model_name: &'a str,
        /// How the worker is started and watched.
        options: &'a IsolationOptions,
    },
}

/// Why a simulation failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimulateError {
    /// The run itself (in process, or as the worker reported it when
    /// planning it there failed).
    #[error(transparent)]
    Simulation(#[from] SimulationError),
    /// The worker crashed, hung, broke the protocol or reported a failure.
    #[error(transparent)]
    Worker(#[from] WorkerError),
}

/// Runs `plan` (made from the FMU's model description: the caller can
/// judge its size first) where `isolation` says, Model Exchange
/// integrated with `driver`; each row goes to `recorder` as it is read,
/// each FMI call's trace line to `call_logger`. The FMU's messages go to
/// the `log` crate (target `fmi2::fmu`). In a worker, a crash, exit or
/// hang of the FMU is [`WorkerError::Died`]; with a step timeout the
/// worker must show progress (a row, a trace line or a heartbeat after an
/// FMI call) within it.
pub fn simulate_fmu(
    isolation: Isolation<'_>,
    plan: &SimulationPlan,
    driver: &DriverOptions,
    recorder: &mut dyn Recorder,
    call_logger: Option<CallLogger>,
) -> Result<SimulationSummary, SimulateError> {
    match isolation {
        Isolation::InProcess(fmu) => Ok(run_in_process(
            fmu,
            plan,
            driver,
            plan.instance_options(call_logger, None),
            recorder,
            None,
        )?),
        Isolation::Worker {
            fmu,
            model_name,
            options,
        } => Ok(run_isolated(
            fmu,
            model_name,
            plan,
            driver,
            recorder,
            call_logger,
            options,
        )?),
    }
}

/// The in-process run: the log categories checked, the FMU instantiated
/// for the plan's interface, fmi2's loop on it. With a black box (in a
/// worker), each FMI call is in it before it is made.
pub(crate) fn run_in_process(
    fmu: &Fmu,
    plan: &SimulationPlan,
    driver: &DriverOptions,
    instance_options: InstanceOptions,
    recorder: &mut dyn Recorder,
    black_box: Option<&SharedBlackBox>,
) -> Result<SimulationSummary, SimulationError> {
    check_log_categories(fmu.model_description(), plan)?;
    if let Some(b) = black_box {
        black_box::lock(b).entering("fmi2Instantiate", plan.grid.start);
    }
    let mut inst = AnyInstance::instantiate(
        fmu,
        Some(plan.interface),
        plan.instance_name(),
        instance_options,
        driver.clone(),
    )?;
    match black_box {
        None => run(&mut inst, plan, recorder),
        Some(b) => {
            let mut announced = Announced {
                inner: inst,
                black_box: b.clone(),
            };
            run(&mut announced, plan, recorder)
        }
    }
}

/// The run in a worker: the spec goes as it is, the worker plans and runs
/// it, its rows come back to `recorder` (whose `start` gets the plan's
/// columns here) and its trace lines to `call_logger`.
fn run_isolated(
    fmu: &Path,
    model_name: &str,
    plan: &SimulationPlan,
    driver: &DriverOptions,
    recorder: &mut dyn Recorder,
    mut call_logger: Option<CallLogger>,
    isolation: &IsolationOptions,
) -> Result<SimulationSummary, WorkerError> {
    let mut conn = Connection::spawn(isolation, format!("{model_name} ({})", fmu.display()))?;
    conn.send(&Request::Simulate {
        fmu: fmu.to_path_buf(),
        unpack_cache: isolation.unpack_cache.clone(),
        spec: Box::new(plan.spec().clone()),
        driver: driver.clone(),
        trace_calls: call_logger.is_some(),
    })?;
    let columns: &[OutputColumn] = &plan.columns;
    let recording = WorkerError::Recording;
    recorder.start(columns).map_err(recording)?;
    let mut non_finite = Vec::new();
    loop {
        match conn.recv()? {
            Reply::Row { time, values } => {
                let row: Vec<fmi2::Value> = values.into_iter().map(Into::into).collect();
                recorder.record(time, &row).map_err(recording)?;
            }
            Reply::NonFinite {
                column,
                time,
                value,
            } => {
                if let Some(c) = columns.get(column as usize) {
                    recorder.non_finite(c, time, value);
                    non_finite.push(NonFinite {
                        variable: c.name.clone(),
                        time,
                        value,
                    });
                }
            }
            Reply::Trace(line) => {
                if let Some(t) = call_logger.as_mut() {
                    t(&line);
                }
            }
            Reply::Heartbeat => {}
            Reply::Finished {
                terminated_at,
                steps,
                rows,
                last_time,
            } => {
                return Ok(SimulationSummary {
                    end: match terminated_at {
                        Some(time) => SimulationEnd::Terminated { time },
                        None => SimulationEnd::StopTime,
                    },
                    steps,
                    rows,
                    last_time,
                    non_finite,
                })
            }
            Reply::SimulationFailed(e) => return Err(WorkerError::Simulation(e)),
            other => {
                return Err(WorkerError::Protocol {
                    fmu: conn.fmu.clone(),
                    reason: format!("unexpected {other:?} in a simulation"),
                })
            }
        }
    }
}
