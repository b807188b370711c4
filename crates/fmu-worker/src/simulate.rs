//! `fmu simulate` in a worker: fmi2's simulation loop runs there, its rows
//! come back to a [`Recorder`] here.

use std::path::Path;

use fmi2::simulation::NonFinite;
use fmi2::simulation::OutputColumn;
use fmi2::{Recorder, SimulationEnd, SimulationSummary};

use crate::error::WorkerError;
use crate::launch::{Connection, IsolationOptions};
use crate::protocol::{Reply, Request, SimulateRequest};

/// Run fmi2's simulation of `fmu` with `options` in a worker; rows go to
/// `recorder` (whose `start` gets `columns`, the plan the caller made from
/// the same options), trace lines to `trace`. A crash, exit or hang of the
/// FMU is [`WorkerError::Died`]; with a step timeout the worker must show
/// progress (a row, a trace line or a heartbeat after an FMI call) within
/// it.
pub fn simulate_isolated(
    fmu: &Path,
    model_name: &str,
    options: SimulateRequest,
    columns: &[OutputColumn],
    recorder: &mut dyn Recorder,
    mut trace: Option<&mut dyn FnMut(&str)>,
    isolation: &IsolationOptions,
) -> Result<SimulationSummary, WorkerError> {
    let mut conn = Connection::spawn(isolation, format!("{model_name} ({})", fmu.display()))?;
    conn.send(&Request::Simulate {
        fmu: fmu.to_path_buf(),
        unpack_cache: isolation.unpack_cache.clone(),
        options: Box::new(options),
    })?;
    let recording = |e: Box<dyn std::error::Error + Send + Sync>| {
        WorkerError::Simulation(format!("recording a row: {e}"))
    };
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
                if let Some(t) = trace.as_mut() {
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
            Reply::SimulationFailed(message) => return Err(WorkerError::Simulation(message)),
            other => {
                return Err(WorkerError::Protocol {
                    fmu: conn.fmu.clone(),
                    reason: format!("unexpected {other:?} in a simulation"),
                })
            }
        }
    }
}
