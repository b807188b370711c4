//! Rust errors as Python exceptions, with the CLI's messages (the error and
//! its causes joined by ": ", see [`error_text::chain`]), and panics
//! caught before they reach Python.

use std::panic::{catch_unwind, AssertUnwindSafe};

use agent::AgentError;
use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::PyErr;
use simulator::SimError;

create_exception!(
    tclrl,
    TclrlError,
    PyException,
    "Base class of every error raised by tclrl."
);
create_exception!(
    tclrl,
    ConfigError,
    TclrlError,
    "A setting, an environment file or an argument is wrong (unknown variables come with suggestions)."
);
create_exception!(
    tclrl,
    ModelError,
    TclrlError,
    "The model could not be found, exported or opened."
);
create_exception!(
    tclrl,
    SimulationError,
    TclrlError,
    "The model failed while running (the message names the time and the FMU's last log lines)."
);
create_exception!(
    tclrl,
    ResetNeeded,
    TclrlError,
    "step() on an episode that has ended (or failed): call reset() first."
);

pub fn config_error(message: impl Into<String>) -> PyErr {
    ConfigError::new_err(message.into())
}

pub fn model_error(e: &env_model::ModelError) -> PyErr {
    ModelError::new_err(error_text::chain(e))
}

/// Which exception class an error becomes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Config,
    Simulation,
    ResetNeeded,
    Other,
}

/// The exception class of an environment's error.
pub fn kind_of(e: &AgentError) -> Kind {
    match e {
        AgentError::Setting { .. }
        | AgentError::OutOfRange { .. }
        | AgentError::Problems { .. }
        | AgentError::OneInstancePerProcess { .. }
        | AgentError::ActionOutOfRange { .. }
        | AgentError::ActionValues { .. }
        | AgentError::EpisodeOver
        | AgentError::TerminatedInWarmup { .. }
        | AgentError::PartialMismatch { .. }
        | AgentError::Discretizer(_) => Kind::Config,
        AgentError::Simulator(
            SimError::UnknownVariable { .. }
            | SimError::NotSettable { .. }
            | SimError::InvalidValue { .. },
        ) => Kind::Config,
        AgentError::Simulator(_) | AgentError::NonFinite { .. } => Kind::Simulation,
        _ => Kind::Other,
    }
}

/// The exception of `kind` with `text`.
pub fn raise(kind: Kind, text: String) -> PyErr {
    match kind {
        Kind::Config => ConfigError::new_err(text),
        Kind::Simulation => SimulationError::new_err(text),
        Kind::ResetNeeded => ResetNeeded::new_err(text),
        Kind::Other => TclrlError::new_err(text),
    }
}

pub fn agent_error(e: &AgentError) -> PyErr {
    raise(kind_of(e), error_text::chain(e))
}

/// The feeder's settings refused (a [`ConfigError`]), or its environment's
/// error as [`agent_error`] raises it.
pub fn feeder_error(e: &feeder::FeederError) -> PyErr {
    match e {
        feeder::FeederError::Agent(e) => agent_error(e),
        other => raise(Kind::Config, error_text::chain(other)),
    }
}

/// Run `f`, turning a panic into a [`TclrlError`] (a bug in tclrl; the
/// environment that panicked must be reset before its next step).
pub fn no_panic<T>(f: impl FnOnce() -> T) -> Result<T, PyErr> {
    catch_unwind(AssertUnwindSafe(f)).map_err(|payload| TclrlError::new_err(panic_text(&*payload)))
}

/// The message of a caught panic.
pub fn panic_text(payload: &(dyn std::any::Any + Send)) -> String {
    let what = payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into());
    format!("internal error (a bug in tclrl, please report it): {what}")
}
