//! `fmu validate --run` in a worker: fmi2's life-cycle smoke test runs
//! there, each call's trace line comes back as it is made.

use std::path::Path;

use fmi2::SmokeTest;

use crate::error::WorkerError;
use crate::launch::{Connection, IsolationOptions};
use crate::protocol::{Reply, Request};

/// Run [`fmi2::smoke_test`] of `fmu` (`steps` steps) in a worker; each FMI
/// call's trace line goes to `on_call` as the worker makes it. A crash, an
/// exit (even with status 0) or, with a step timeout, a call that does not
/// return within it is [`WorkerError::Died`], naming the call.
pub fn smoke_test_isolated(
    fmu: &Path,
    model_name: &str,
    steps: u64,
    on_call: &mut dyn FnMut(&str),
    isolation: &IsolationOptions,
) -> Result<SmokeTest, WorkerError> {
    let mut conn = Connection::spawn(isolation, format!("{model_name} ({})", fmu.display()))?;
    conn.send(&Request::SmokeTest {
        fmu: fmu.to_path_buf(),
        unpack_cache: isolation.unpack_cache.clone(),
        steps,
    })?;
    let mut calls = Vec::new();
    loop {
        match conn.recv()? {
            Reply::Trace(line) => {
                on_call(&line);
                calls.push(line);
            }
            Reply::Heartbeat => {}
            Reply::SmokeTestDone { failure } => return Ok(SmokeTest { calls, failure }),
            Reply::SimulationFailed(message) => return Err(WorkerError::Simulation(message)),
            other => {
                return Err(WorkerError::Protocol {
                    fmu: conn.fmu.clone(),
                    reason: format!("unexpected {other:?} in a smoke test"),
                })
            }
        }
    }
}
