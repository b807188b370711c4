//! Errors of the feeder's settings and runners.

use agent::AgentError;

/// What went wrong with the feeder's settings or one of its runs.
#[derive(Debug, thiserror::Error)]
pub enum FeederError {
    /// A number of `[env]` outside the values it can take.
    #[error("invalid configuration: {key} must be {allowed}, got {got}")]
    OutOfRange {
        /// `env.dt`, `env.t_start`, ...
        key: &'static str,
        /// What it can be: `> 0`, `>= 0`, `finite`.
        allowed: &'static str,
        got: f64,
    },
    /// An episode that is not a whole number of control steps.
    #[error(
        "invalid configuration: env.length ({length}) must be a whole number of control steps dt ({dt})"
    )]
    LengthNotWholeSteps { length: f64, dt: f64 },
    #[error(
        "invalid configuration: env.actions must be a non-empty list of finite gains, got {actions:?}"
    )]
    Actions { actions: Vec<f64> },
    #[error("invalid configuration: env.rpl levels must be finite, got {levels:?}")]
    RplNotFinite { levels: Vec<f64> },
    #[error("invalid configuration: env.rpl step_down needs high != low (use constant)")]
    RplStepDownFlat,
    #[error(
        "invalid configuration: env.rpl: a reference power cannot be negative, got {level} p.u. \
         (levels {levels:?})"
    )]
    RplNegative { level: f64, levels: Vec<f64> },
    #[error(
        "invalid configuration: env.u_redraw_every needs env.init = \"stochastic\" (there is no u \
         to re-draw)"
    )]
    RedrawNeedsStochastic,
    #[error(
        "invalid configuration: env.u_redraw_every ({every}) must be a positive whole number of \
         control steps dt ({dt})"
    )]
    RedrawNotWholeSteps { every: f64, dt: f64 },
    /// A value of `env.parameters` the feeder's parameters refuse.
    #[error("invalid configuration: env.parameters.{name}")]
    Parameter {
        name: String,
        #[source]
        source: tcl_model::ModelError,
    },
    /// Parameters that are valid one by one but not together.
    #[error("invalid configuration: env: the feeder's parameters make no physical sense")]
    Unphysical {
        #[source]
        source: tcl_model::ModelError,
    },
    /// The model has no TCL to scale the settings to.
    #[error("invalid configuration: the feeder settings need a feeder with at least one TCL")]
    NoTcl,
    #[error("invalid configuration: repeats, train_episodes and test_episodes must be >= 1")]
    NoEpisodes,
    #[error(
        "invalid configuration: competing approach needs non-empty ks and select_episodes >= 1"
    )]
    NoCompetingRuns,
    /// Bins built from Q-learning history, with no episode to learn it from.
    #[error("invalid configuration: history.episodes must be >= 1")]
    NoHistoryEpisodes,
    /// The model has no `tcl*.u`: the feeder settings do not apply to it.
    #[error(
        "invalid configuration: the model ({model}) has no TCL parameters `tcl*.u`, so it is not a feeder; \
         the feeder settings of baseline/sweep/train do not apply to it: \
         describe it in an environment file and pass --env (see `tclrl env template`)"
    )]
    NotAFeeder { model: String },
    /// A name given as a feeder setting that `[env]` does not have.
    #[error("unknown feeder setting `{key}`{hint} (settings: {})", known.join(", "))]
    UnknownSetting {
        key: String,
        /// " (did you mean `x`?)" or empty.
        hint: String,
        known: Vec<String>,
    },
    /// Feeder settings given as JSON that are not an object of `[env]` values.
    #[error("feeder settings")]
    SettingsJson(#[source] serde_json::Error),
    /// The generic environment or experiment failed.
    #[error(transparent)]
    Agent(#[from] AgentError),
}
