//! The one error type of the crate.

use simulator::SimError;

/// Everything that can go wrong in an experiment.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    /// The simulator failed (unknown variable, bad value, solver failure,
    /// a NaN output, ...).
    #[error("simulator")]
    Simulator(#[from] SimError),
    /// A reward, termination or metric expression computed NaN or an
    /// infinity: the run stops rather than learn from it or record it.
    #[error(
        "{key} `{expr}` is {value} at step {step} of the episode (t = {time}; it read {reads})"
    )]
    NonFinite {
        /// The environment file's key, e.g. `episode.reward`.
        key: String,
        expr: String,
        value: f64,
        step: usize,
        time: f64,
        /// The values of the variables it read (`x = 1, y = 0`).
        reads: String,
    },
    /// A configuration value is out of range or inconsistent.
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),
    /// A discretizer could not be built from the data it was given.
    #[error("discretizer: {0}")]
    Discretizer(String),
    /// Reading or writing an output file failed; the cause says how.
    #[error("{path}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// An output file could not be written (or was refused: a special file,
    /// a dangling link).
    #[error(transparent)]
    Output(#[from] outfile::OutputError),
    /// Serialising or parsing an output file failed.
    #[error("{path}: {message}")]
    Format { path: String, message: String },
    /// The output directory cannot take this run (another run's, busy,
    /// not a run directory, a resume of something else).
    #[error(transparent)]
    RunDir(#[from] run_dir::RunDirError),
    /// The run's size is beyond the limits (see `experiment::size`).
    #[error("{0}")]
    TooLarge(String),
    /// The worker pool could not be built.
    #[error("thread pool: {0}")]
    ThreadPool(String),
    /// Drawing a figure failed.
    #[error("figure {path}: {message}")]
    Plot { path: String, message: String },
}

impl AgentError {
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        AgentError::Io {
            path: path.display().to_string(),
            source,
        }
    }
    pub(crate) fn format(path: &std::path::Path, message: impl std::fmt::Display) -> Self {
        AgentError::Format {
            path: path.display().to_string(),
            message: message.to_string(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn denied() -> std::io::Error {
        std::io::Error::new(std::io::ErrorKind::PermissionDenied, "permission denied")
    }

    #[test]
    fn no_error_repeats_its_cause() {
        let errors = [
            AgentError::Simulator(SimError::Simulation {
                time: 1.0,
                message: "permission denied".into(),
                source: Some(Box::new(denied())),
            }),
            AgentError::io(std::path::Path::new("q.csv"), denied()),
        ];
        for e in &errors {
            assert_eq!(error_text::repeated_cause(e), None);
            assert!(error_text::chain(e).ends_with(": permission denied"), "{e}");
        }
        assert_eq!(error_text::chain(&errors[1]), "q.csv: permission denied");
    }
}
