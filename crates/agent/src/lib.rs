//! Tabular reinforcement learning over any model behind the
//! [`simulator::Simulator`] interface (any FMU, the native feeder). The
//! paper's feeder is one environment among others (crate `feeder`).
//!
//! # Design
//!
//! * [`spec::EnvSpec`] is an environment file (`docs/env-config.md`):
//!   model, time grid, parameters, per-episode draws, actions,
//!   observations and bins, reward / done / metric expressions
//!   ([`expr`], on exmex), every hyperparameter. [`check`] validates one
//!   against a model's variables.
//! * [`env::Env`] is a Gymnasium-like episode (`reset(seed)`, `step(a)`)
//!   compiled from a spec for one simulator: names resolved to ids and
//!   expressions bound to value slots once; the reset strategy (snapshot,
//!   `fmi2Reset`, re-instantiation) follows the model's capabilities.
//! * [`qlearn::QLearner`] is tabular Q-learning (defaults: the paper's
//!   Table 3); [`discretize`] holds the binning strategies of the paper's
//!   Table 4 behind one [`discretize::Discretizer`] trait and the
//!   mixed-radix state encoder over several observations.
//! * [`experiment`] runs the constant-action baseline, the sweep with the
//!   competing approach and Q-learning training with repeats on a local rayon
//!   pool (one simulator per worker; one thread and one instance for FMUs
//!   that allow only one instance per process). Every episode's seed is derived from the master seed and the
//!   episode's indices ([`seed::derive_seed`]) and results are collected in
//!   index order, so outputs are bit-identical for any thread count.
//! * Every hyperparameter sits in a serde config struct whose `Default` is
//!   the paper's setting; `config.toml` in the output directory is the fully
//!   resolved configuration.
//!
//! # Choices that are ours, not the paper's
//!
//! * ModelicaGym's QLearner drew random exploratory actions with numpy's
//!   `randint(0, n_actions - 1)`, whose upper bound is exclusive: the last
//!   action (here k = 7, the best constant gain in the stochastic case) was
//!   never explored at random. [`qlearn::QLearner::act`] draws from all
//!   actions. The target is the textbook `r + gamma max_a' Q(s', a')`, with
//!   no bootstrap after an overshoot termination (a time-limit truncation
//!   does bootstrap).
//! * The competing approach (best constant k) is selected by median MSE on
//!   one set of episodes and then measured on a fresh set: the minimum over
//!   noisy medians is biased low. Inside a training run the fresh set is the
//!   Q-learning test set (the same 50 realisations for every repeat), so the
//!   RL-vs-constant comparison is paired.
//! * All constant-k episodes (baseline, sweep, selection) of one master seed
//!   share their episode seeds, so gains are compared on the same
//!   realisations.
//! * Historical data for data-driven binning: "CA HD" = the APL samples of
//!   the best k's selection episodes; "QL HD" = the APL samples of 32
//!   Q-learning episodes under the default binning, run per repeat before a
//!   fresh agent is trained on the derived bins.
//! * Standard deviations are population (ddof = 0) values.
//!
//! # Output directory
//!
//! `config.toml`, `episodes.csv` (repeat, phase, episode, mse, steps, seed,
//! k, terminated), `summary.json`, `qtable_r{n}.csv`, `trajectory_*.csv`
//! (t, apl, rpl, v, k), figures as SVG and PNG (text in DejaVu Sans embedded
//! in the binary), and `partial/` with one JSON per finished repeat for
//! `resume`. Every file is written atomically (temporary sibling + rename).

pub mod check;
pub mod discretize;
pub mod env;
pub mod error;
pub mod experiment;
pub mod expr;
pub mod file_name;
#[cfg(any(test, feature = "mock"))]
pub mod mock;
pub mod output;
pub(crate) mod parameter_check;
pub mod plot;
pub mod qlearn;
pub mod seed;
pub mod spec;
pub mod stats;

pub use discretize::{
    Binning, DigitMap, Discretizer, EdgeBins, EqualWidthBins, FreedmanDiaconisBins,
    ObservationDigit, QuantileBins, ReferenceEdgeBins, StateEncoder,
};
pub use env::{Compiled, Env, StepResult, Trajectory};
pub use error::{AgentError, DiscretizerError};
pub use experiment::{
    run_baseline_env, run_constant, run_q_learning, run_sweep_env, run_train_env, CompetingSummary,
    ConfigFile, ConstantRun, KStats, NoProgress, Progress, RepeatSummary, RunContext,
    SimulatorFactory, SizeError, SweepSummary, TrainSummary, ALLOCATABLE_QTABLE_ENTRIES,
    MAX_QTABLE_ENTRIES, QTABLE_ENTRY_BYTES,
};
pub use output::EpisodeRecord;
pub use qlearn::{DecayEvery, QLearner, QLearnerConfig};
pub use run_dir::{Mode, SimulatorIdentity};
pub use spec::{EnvSpec, FmuInterface};
pub use stats::Stats;
