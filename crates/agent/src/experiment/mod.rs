//! Experiments over any environment: the constant-action baseline, a sweep
//! of constant actions with the competing approach (best constant action),
//! and tabular Q-learning with repeats, run in parallel with results
//! independent of the thread count.
//!
//! * [`runner`]: workers, one simulator and compiled environment each, and
//!   single episodes.
//! * [`sweep`]: baseline and sweep. [`train`]: Q-learning.
//! * [`artifacts`]: every output file and figure.
//! * `run`: the output directory of a run (fingerprint, lock, resumable
//!   partial results); `size`: refusing runs of absurd size.

pub mod artifacts;
mod run;
pub mod runner;
mod size;
pub mod sweep;
pub mod train;

use std::path::Path;

use run_dir::{Mode, SimulatorIdentity};
use serde::{Deserialize, Serialize};
use simulator::{SimError, Simulator};

use crate::error::AgentError;
use crate::output;
use crate::stats::Stats;

pub use size::{
    SizeError, ALLOCATABLE_QTABLE_ENTRIES, MAX_QTABLE_ENTRIES, MAX_STEPS_PER_EPISODE,
    MAX_TOTAL_STEPS, MAX_TRAJECTORY_BYTES, QTABLE_ENTRY_BYTES,
};
pub use sweep::{run_baseline_env, run_constant, run_sweep_env, ConstantRun};
pub use train::{run_q_learning, run_train_env};

/// Makes one simulator instance; called once per worker.
pub type SimulatorFactory = dyn Fn() -> Result<Box<dyn Simulator>, SimError> + Sync;

/// Progress reporting hook (the CLI plugs a progress bar in). Counts episodes.
pub trait Progress: Sync {
    fn start(&self, label: &str, total: u64);
    fn inc(&self, n: u64);
    fn finish(&self);
    /// A remark for the user: what a resume reuses, a clamped thread count.
    fn note(&self, _message: &str) {}
}

/// A [`Progress`] that reports nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoProgress;

impl Progress for NoProgress {
    fn start(&self, _label: &str, _total: u64) {}
    fn inc(&self, _n: u64) {}
    fn finish(&self) {}
}

/// Everything an experiment needs besides its config.
pub struct RunContext<'a> {
    /// Creates the simulator (native model or FMU); one instance per worker.
    pub factory: &'a SimulatorFactory,
    /// What the factory simulates (an FMU's GUID and SHA-256, the native
    /// model's version): part of the output directory's fingerprint, so a
    /// resume never mixes results of two models.
    pub simulator: SimulatorIdentity,
    /// Worker threads (0 = one per core); clamped to the cores and to the
    /// tasks that can run at once (with a note). A model that allows one
    /// instance per process runs only with 1.
    pub threads: usize,
    /// Where to write the outputs (`None`: compute and return only). The
    /// directory is a [`run_dir::RunDir`]: fingerprinted, locked, refused
    /// when it holds another run unless [`Mode::Overwrite`].
    pub out_dir: Option<&'a Path>,
    /// Fresh, resume (reuse every finished episode of the same run found in
    /// `out_dir`) or overwrite.
    pub mode: Mode,
    /// Run even when the run's size (steps, memory) looks absurd.
    pub force: bool,
    pub progress: &'a dyn Progress,
}

/// Statistics of one constant action.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KStats {
    /// The action's value (the first action variable's, for several).
    pub k: f64,
    /// Every action variable's value.
    pub action: Vec<f64>,
    pub stats: Stats,
}

/// Result of a baseline or sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepSummary {
    /// `baseline` or `sweep`.
    pub label: String,
    pub seed: u64,
    pub model: String,
    /// How episodes were restarted (from the model's capabilities).
    pub reset_strategy: String,
    pub metric_name: String,
    pub per_k: Vec<KStats>,
    /// Lowest median metric among `per_k` (ties: first).
    pub best_k: f64,
    pub best_action: Vec<f64>,
    /// The best action measured on fresh episodes.
    pub evaluation: Option<KStats>,
    pub episodes: usize,
    pub wall_time_s: f64,
}

/// The competing approach as measured inside a training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CompetingSummary {
    /// Selection statistics of every candidate.
    pub per_k: Vec<KStats>,
    pub best_k: f64,
    pub best_action: Vec<f64>,
    /// The best action on the test episodes.
    pub test: Stats,
}

/// One training repeat.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RepeatSummary {
    pub repeat: usize,
    /// Seed of the agent's exploration / tie-breaking generator.
    pub agent_seed: u64,
    pub n_states: usize,
    pub train: Stats,
    pub test: Stats,
    /// Steps of the training episodes (episode lengths).
    pub train_steps: Stats,
    /// Smoothed training metric of this repeat.
    pub curve: Vec<f64>,
    pub final_exploration_rate: f64,
}

/// Result of a training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainSummary {
    pub seed: u64,
    pub model: String,
    pub reset_strategy: String,
    pub metric_name: String,
    pub repeats: Vec<RepeatSummary>,
    /// Test metric pooled over all repeats.
    pub test: Stats,
    /// Smoothed training curve averaged over repeats.
    pub training_curve: Vec<f64>,
    /// Episode length (steps) of every training episode, averaged over
    /// repeats, in episode order.
    pub mean_train_steps: Vec<f64>,
    pub competing: Option<CompetingSummary>,
    /// The baseline action on the test episodes.
    pub baseline: Option<Stats>,
    /// Q-learning test median / competing approach test median.
    pub ratio_to_competing: Option<f64>,
    pub episodes: usize,
    pub wall_time_s: f64,
}

/// The fully resolved configuration of a run as `config.toml` holds it.
pub trait ConfigFile {
    fn config_text(&self) -> Result<String, AgentError>;
}
impl<T: Serialize> ConfigFile for T {
    fn config_text(&self) -> Result<String, AgentError> {
        Ok(format!(
            "# Fully resolved configuration of this run (seed included).\n{}",
            output::to_toml(self)?
        ))
    }
}
