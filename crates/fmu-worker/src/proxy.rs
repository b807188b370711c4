//! [`IsolatedSimulator`]: a [`Simulator`] whose FMU runs in a worker
//! process.
//!
//! Calls that return nothing (sets, resets, initialisation, snapshots) are
//! queued and sent with the next call that needs an answer; a step also
//! reads, in the same round trip, the variables the previous `get` asked
//! for, so an episode's step (set the action, step, read the observation)
//! is one exchange. An error of a queued call is reported by the call that
//! sent it, with the worker's message. The time is tracked locally and
//! corrected by every answer.

use std::path::Path;

use simulator::{Capabilities, SimError, Simulator, StepOutcome, VarId, VariableTable};

use crate::error::WorkerError;
use crate::launch::{Connection, IsolationOptions};
use crate::protocol::{Drive, Op, Reply, Request};

/// An FMU instance in a worker process, as a [`Simulator`] (see the
/// module docs). Dropping it ends the worker.
pub struct IsolatedSimulator {
    conn: Connection,
    model_name: String,
    vars: VariableTable,
    caps: Capabilities,
    time: f64,
    snapshot_time: f64,
    pending: Vec<Op>,
    /// Ids of the last `get`, read along with every step.
    prefetch_ids: Vec<u32>,
    prefetch_values: Vec<f64>,
    prefetch_valid: bool,
}

fn to_sim(time: f64, e: WorkerError) -> SimError {
    SimError::Simulation {
        time: match &e {
            WorkerError::Died { time, .. } => *time,
            _ => time,
        },
        message: error_text::chain(&e),
        source: Some(Box::new(e)),
    }
}

impl IsolatedSimulator {
    /// Start a worker, have it open `fmu` (whose model description the
    /// caller read, without loading its code) and instantiate it.
    pub fn spawn(
        fmu: &Path,
        md: &fmi2::ModelDescription,
        options: &IsolationOptions,
    ) -> Result<IsolatedSimulator, WorkerError> {
        Self::spawn_with(fmu, md, options, Drive::default())
    }

    /// [`Self::spawn`], the worker driving the FMU as `drive` says (its
    /// interface and, for Model Exchange, the integrator).
    pub fn spawn_with(
        fmu: &Path,
        md: &fmi2::ModelDescription,
        options: &IsolationOptions,
        drive: Drive,
    ) -> Result<IsolatedSimulator, WorkerError> {
        let label = format!("{} ({})", md.model_name, fmu.display());
        let interface = drive
            .interface
            .or_else(|| fmi2::default_interface(md))
            .unwrap_or(fmi2::Interface::CoSimulation);
        let mut conn = Connection::spawn(options, label)?;
        conn.send(&Request::Open {
            fmu: fmu.to_path_buf(),
            unpack_cache: options.unpack_cache.clone(),
            drive,
        })?;
        match conn.recv()? {
            Reply::Opened => {}
            Reply::SimulationFailed(message) => return Err(WorkerError::Simulation(message)),
            other => {
                return Err(WorkerError::Protocol {
                    fmu: conn.fmu.clone(),
                    reason: format!("expected Opened, got {other:?}"),
                })
            }
        }
        let caps = fmu_simulator::capabilities_of(md, interface);
        Ok(IsolatedSimulator {
            conn,
            model_name: md.model_name.clone(),
            vars: fmu_simulator::variable_table(md),
            caps: Capabilities {
                // Each instance has a process of its own.
                one_instance_per_process: false,
                ..caps
            },
            time: 0.0,
            snapshot_time: 0.0,
            pending: Vec::new(),
            prefetch_ids: Vec::new(),
            prefetch_values: Vec::new(),
            prefetch_valid: false,
        })
    }

    /// The worker's process id.
    pub fn worker_pid(&self) -> u32 {
        self.conn.pid()
    }

    /// Send the queued calls and `get`; the answer's time, termination and
    /// values.
    fn exchange(&mut self, get: Option<Vec<u32>>) -> Result<(bool, Vec<f64>), SimError> {
        let ops = std::mem::take(&mut self.pending);
        let time = self.time;
        self.conn
            .send(&Request::Batch { ops, get })
            .map_err(|e| to_sim(time, e))?;
        match self.conn.recv().map_err(|e| to_sim(time, e))? {
            Reply::Done {
                time,
                terminated,
                values,
            } => {
                self.time = time;
                Ok((terminated, values))
            }
            Reply::Failed { time, error, .. } => {
                self.time = time;
                self.prefetch_valid = false;
                Err(SimError::from(error))
            }
            other => Err(to_sim(
                time,
                WorkerError::Protocol {
                    fmu: self.conn.fmu.clone(),
                    reason: format!("expected a batch answer, got {other:?}"),
                },
            )),
        }
    }

    fn queue(&mut self, op: Op) {
        self.pending.push(op);
        self.prefetch_valid = false;
    }
}

impl Simulator for IsolatedSimulator {
    fn model_name(&self) -> &str {
        &self.model_name
    }

    fn variables(&self) -> &VariableTable {
        &self.vars
    }

    fn capabilities(&self) -> Capabilities {
        self.caps
    }

    fn set(&mut self, ids: &[VarId], values: &[f64]) -> Result<(), SimError> {
        if ids.len() != values.len() {
            return Err(SimError::Other(format!(
                "{} ids but {} values",
                ids.len(),
                values.len()
            )));
        }
        if ids.is_empty() {
            return Ok(());
        }
        self.queue(Op::Set {
            ids: ids.iter().map(|i| i.0).collect(),
            values: values.to_vec(),
        });
        Ok(())
    }

    fn get(&mut self, ids: &[VarId], out: &mut [f64]) -> Result<(), SimError> {
        if out.len() != ids.len() {
            return Err(SimError::Other(format!(
                "{} ids but room for {} values",
                ids.len(),
                out.len()
            )));
        }
        let same = self.prefetch_valid
            && self.prefetch_ids.len() == ids.len()
            && self.prefetch_ids.iter().zip(ids).all(|(a, b)| *a == b.0);
        if !same {
            let ids: Vec<u32> = ids.iter().map(|i| i.0).collect();
            let (_, values) = self.exchange(Some(ids.clone()))?;
            self.prefetch_ids = ids;
            self.prefetch_values = values;
            self.prefetch_valid = true;
        }
        if self.prefetch_values.len() != out.len() {
            return Err(to_sim(
                self.time,
                WorkerError::Protocol {
                    fmu: self.conn.fmu.clone(),
                    reason: "wrong number of values".into(),
                },
            ));
        }
        out.copy_from_slice(&self.prefetch_values);
        Ok(())
    }

    fn initialize(&mut self, start_time: f64) -> Result<(), SimError> {
        self.queue(Op::Initialize { start_time });
        self.time = start_time;
        Ok(())
    }

    fn step(&mut self, h: f64) -> Result<StepOutcome, SimError> {
        self.queue(Op::Step { h });
        let get = (!self.prefetch_ids.is_empty()).then(|| self.prefetch_ids.clone());
        let prefetching = get.is_some();
        let (terminated, values) = self.exchange(get)?;
        if prefetching {
            self.prefetch_values = values;
            self.prefetch_valid = true;
        }
        Ok(if terminated {
            StepOutcome::Terminated
        } else {
            StepOutcome::Continue
        })
    }

    fn time(&self) -> f64 {
        self.time
    }

    fn reset(&mut self) -> Result<(), SimError> {
        self.queue(Op::Reset);
        self.time = 0.0;
        Ok(())
    }

    fn reinstantiate(&mut self) -> Result<(), SimError> {
        self.queue(Op::Reinstantiate);
        self.time = 0.0;
        Ok(())
    }

    fn save_snapshot(&mut self) -> Result<(), SimError> {
        self.queue(Op::SaveSnapshot);
        self.snapshot_time = self.time;
        Ok(())
    }

    fn restore_snapshot(&mut self) -> Result<(), SimError> {
        self.queue(Op::RestoreSnapshot);
        self.time = self.snapshot_time;
        Ok(())
    }
}
