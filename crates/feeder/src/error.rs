//! Errors of the feeder's settings and runners.

use agent::AgentError;

/// What went wrong with the feeder's settings or one of its runs.
#[derive(Debug, thiserror::Error)]
pub enum FeederError {
    /// A setting of `[env]` or of an experiment is out of its range or
    /// makes no physical sense (the message names the key and the value).
    #[error("invalid configuration: {0}")]
    InvalidSettings(String),
    /// The model has no `tcl*.u`: the feeder settings do not apply to it.
    #[error(
        "invalid configuration: the model ({model}) has no TCL parameters `tcl*.u`, so it is not a feeder; \
         the feeder settings of baseline/sweep/train do not apply to it: \
         describe it in an environment file and pass --env (see `tclrl env template`)"
    )]
    NotAFeeder { model: String },
    /// The generic environment or experiment failed.
    #[error(transparent)]
    Agent(#[from] AgentError),
}
