//! What the native model reports when it cannot do what it is asked.

/// Errors of the native model: a parameter it does not have, a value
/// that makes no physical sense, a failed simulation.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("unknown parameter `{name}`{hint}")]
    UnknownParameter { name: String, hint: String },
    #[error("invalid value {value} for `{name}`: {reason}")]
    InvalidValue {
        name: String,
        value: f64,
        reason: String,
    },
    #[error("simulation failed at t = {time}: {message}")]
    Simulation { time: f64, message: String },
    #[error("{0}")]
    Other(String),
}
