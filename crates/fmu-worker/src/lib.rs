//! Crash isolation: an FMU's instance in a child worker process, so that an
//! FMU that segfaults, calls `exit`, hangs or corrupts its logger's
//! formatting ends with a typed error ([`WorkerError::Died`]: the FMU, how
//! the worker died, the FMI call it was in, the simulation time and the
//! FMU's last messages) instead of taking the caller down.
//!
//! * [`IsolatedSimulator`] is a [`simulator::Simulator`] over an FMU in a
//!   worker (one round trip per episode step, see [`proxy`]): everything
//!   that drives a `Simulator` (environments, experiments) runs on it
//!   unchanged, with the same FMI calls and values as in process.
//! * [`simulate_fmu`] is the one FMU simulation (`fmu simulate`, fmpy's
//!   `simulate_fmu`): fmi2's simulation loop on either interface, in
//!   process or in a worker that gets the [`fmi2::SimulationSpec`] as it
//!   is and streams the rows back ([`Isolation`]); [`smoke_test_isolated`]
//!   runs fmi2's life-cycle smoke test (`fmu validate --run`) in a worker.
//! * The worker is [`worker_main`], served by `tclrl __fmu-worker` (the CLI
//!   runs itself, [`WorkerCommand::this_executable`]) or by the
//!   `tclrl-fmu-worker` binary of this crate, for front ends that are not
//!   `tclrl` (the Python module): [`WorkerCommand`] says which, and
//!   `$TCLRL_FMU_WORKER` overrides it.
//! * How the parent starts, watches and diagnoses a worker: [`launch`];
//!   what they say: [`protocol`]; what the FMU prints, kept bounded:
//!   [`output`].
//!
//! The parent never loads the FMU's code: it reads the model description
//! from the archive (`fmi2::FmuArchive`) and leaves opening to the worker.

mod black_box;
pub mod error;
mod group;
pub mod launch;
pub mod output;
pub mod protocol;
pub mod proxy;
mod serve;
mod simulate;
mod smoke;

pub use error::{Death, Omitted, SpawnError, WorkerError};
pub use launch::{IsolationOptions, WorkerCommand};
pub use output::{KEPT_BYTES, KEPT_LINE, KEPT_LINES, MAX_LINE};
pub use protocol::{Drive, RemoteError};
pub use proxy::IsolatedSimulator;
pub use serve::worker_main;
pub use simulate::{simulate_fmu, Isolation, SimulateError};
pub use smoke::smoke_test_isolated;
