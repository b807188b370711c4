//! The errors of the crate: [`AgentError`], and the discretizers' own
//! [`DiscretizerError`] it carries.

use simulator::SimError;

use crate::spec::MAX_BINS;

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
    /// A setting of the environment file or of an experiment is wrong:
    /// `key` names it (`time.step`, `observation \`x\``, `sweep`), `reason`
    /// says what is wrong with it.
    #[error("invalid configuration: {key}: {reason}")]
    Setting { key: String, reason: String },
    /// A number outside the values it can take.
    #[error(
        "invalid configuration: {key} must be {allowed}{}",
        got.as_ref().map(|g| format!(", got {g}")).unwrap_or_default()
    )]
    OutOfRange {
        key: String,
        /// What it can be: `>= 1`, `in [0, 1]`, `finite`.
        allowed: &'static str,
        got: Option<String>,
    },
    /// What the model-free checks of an environment file found
    /// ([`crate::check::check_spec`]), every problem at once.
    #[error("invalid configuration: {}", join(problems))]
    Problems {
        problems: Vec<crate::check::Problem>,
    },
    /// The model allows one instance per process and the run asks for
    /// several threads.
    #[error(
        "{model} declares canBeInstantiatedOnlyOncePerProcess, so it cannot run on several \
         threads of one process: run with --threads 1 or 0 (results do not depend on \
         it), or with --isolate"
    )]
    OneInstancePerProcess { model: String },
    /// [`crate::Env::step`] with an action index the environment does not have.
    #[error("invalid configuration: action {action} out of range (0..{n_actions})")]
    ActionOutOfRange { action: usize, n_actions: usize },
    /// Action values that do not match the action variables.
    #[error("invalid configuration: {given} action values for {expected} action variables")]
    ActionValues { given: usize, expected: usize },
    /// A step of an episode that has ended.
    #[error("invalid configuration: step called on a finished episode; call reset first")]
    EpisodeOver,
    /// The model ended the run itself before the episode started.
    #[error("invalid configuration: the model terminated during the warm-up, at t = {time}")]
    TerminatedInWarmup { time: f64 },
    /// A partial result of the run directory is not the one this run
    /// would have written.
    #[error("invalid configuration: partial/{file} does not match repeat {repeat}")]
    PartialMismatch { file: String, repeat: usize },
    /// A state the code never reaches (a bug in tclrl, reported rather
    /// than hidden).
    #[error("internal error: {0}")]
    Internal(&'static str),
    /// A discretizer could not be built from the data it was given.
    #[error("discretizer: {0}")]
    Discretizer(DiscretizerError),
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
    #[error(transparent)]
    TooLarge(#[from] crate::experiment::SizeError),
    /// The worker pool could not be built.
    #[error("thread pool")]
    ThreadPool(#[source] rayon::ThreadPoolBuildError),
    /// A task panicked on the one sequential worker earlier.
    #[error("thread pool: worker poisoned")]
    WorkerPoisoned,
    /// Drawing a figure failed.
    #[error("figure {path}: {message}")]
    Plot { path: String, message: String },
}

/// What is wrong with the bins asked for or with the data they are built
/// from.
#[derive(Debug, thiserror::Error)]
pub enum DiscretizerError {
    /// A strategy whose bin count is beyond [`MAX_BINS`].
    #[error("{what} would make {bins} bins; at most {MAX_BINS} per observation")]
    TooManyBins {
        /// The strategy (`equal-width binning`, ...).
        what: &'static str,
        bins: f64,
    },
    #[error("bin edges must be finite, got {edges:?}")]
    EdgesNotFinite { edges: Vec<f64> },
    #[error("bin edges must be strictly increasing, got {edges:?}")]
    EdgesNotIncreasing { edges: Vec<f64> },
    #[error("equal-width bins need n >= 1 and finite lo < hi, got n = {n}, [{lo}, {hi}]")]
    EqualWidth { n: usize, lo: f64, hi: f64 },
    #[error("{what} needs at least 2 finite historical samples, got {samples}")]
    TooFewSamples { what: &'static str, samples: usize },
    #[error("{what}: all historical samples equal {value}")]
    ConstantSamples { what: &'static str, value: f64 },
    #[error("Freedman-Diaconis binning: historical data has zero interquartile range")]
    ZeroInterquartileRange,
    #[error("quantile step q must be in (0, 1), got {q}")]
    QuantileStep { q: f64 },
    #[error(
        "reference-edge bins need n >= 2 and a finite reference, got n = {n}, reference {reference}"
    )]
    ReferenceEdge { n: usize, reference: f64 },
    /// An observation given an empty list of bin sets.
    #[error("`{observation}` has no bins")]
    NoBins { observation: String },
    /// Per-level bins whose reference is not an earlier observation with
    /// one level per bin set.
    #[error(
        "`{observation}`: its reference must be an earlier observation with one level per bin set"
    )]
    BadReference { observation: String },
    #[error("`{observation}` has no levels")]
    NoLevels { observation: String },
}

/// Not `#[from]`: [`AgentError::Discretizer`] says what happened with the
/// `DiscretizerError`'s own text, it is not a cause.
impl From<DiscretizerError> for AgentError {
    fn from(e: DiscretizerError) -> Self {
        AgentError::Discretizer(e)
    }
}

/// The problems, `; `-separated.
fn join(problems: &[crate::check::Problem]) -> String {
    let list: Vec<String> = problems.iter().map(|p| p.to_string()).collect();
    list.join("; ")
}

impl AgentError {
    pub(crate) fn setting(key: impl Into<String>, reason: impl Into<String>) -> Self {
        AgentError::Setting {
            key: key.into(),
            reason: reason.into(),
        }
    }
    pub(crate) fn out_of_range(
        key: impl Into<String>,
        allowed: &'static str,
        got: Option<String>,
    ) -> Self {
        AgentError::OutOfRange {
            key: key.into(),
            allowed,
            got,
        }
    }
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

    #[test]
    fn discretizer_errors_are_variants_that_carry_the_offending_values() {
        let e = crate::EdgeBins::new(vec![1.0, 0.5]).unwrap_err();
        assert!(
            matches!(&e, AgentError::Discretizer(DiscretizerError::EdgesNotIncreasing { edges })
                if edges == &[1.0, 0.5]),
            "{e:?}"
        );
        assert_eq!(
            e.to_string(),
            "discretizer: bin edges must be strictly increasing, got [1.0, 0.5]"
        );
        let e = crate::QuantileBins { q: 0.1 }.build(&[2.0; 5]).unwrap_err();
        assert!(
            matches!(
                &e,
                AgentError::Discretizer(DiscretizerError::ConstantSamples { what: "quantile binning", value })
                    if *value == 2.0
            ),
            "{e:?}"
        );
        assert_eq!(
            e.to_string(),
            "discretizer: quantile binning: all historical samples equal 2"
        );
        let e = crate::EqualWidthBins {
            lo: 0.0,
            hi: 1.0,
            n: MAX_BINS + 1,
        }
        .build()
        .unwrap_err();
        assert!(
            matches!(&e, AgentError::Discretizer(DiscretizerError::TooManyBins { bins, .. })
                if *bins == (MAX_BINS + 1) as f64),
            "{e:?}"
        );
        assert!(
            e.to_string().contains(&format!("at most {MAX_BINS}")),
            "{e}"
        );
        assert_eq!(error_text::repeated_cause(&e), None);
    }
}
