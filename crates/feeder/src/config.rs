//! The configs of `tclrl baseline|sweep|train` without an environment file:
//! the paper's feeder, with the keys they always had (`env.dt`,
//! `binning.strategy`, `competing.ks`, ...). Each translates exactly onto an
//! [`EnvSpec`] (see [`crate::env_config`]) that the general runners execute.

use agent::spec::{ActionValue, CompetingSpec, EnvSpec, HistorySpec, TrainSpec};
use agent::{Binning, QLearnerConfig};
use serde::{Deserialize, Serialize};

use crate::env_config::{bin_spec, history_binning, EnvConfig, PAPER_TCLS};
use crate::error::FeederError;

/// The 8 gains of the paper's constant-control tables (Tables 1 and 2).
pub fn paper_constant_ks() -> Vec<f64> {
    vec![0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]
}

/// Uncontrolled feeder (k = 0) over `episodes` episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BaselineConfig {
    /// Master seed; every episode seed is derived from it.
    pub seed: u64,
    pub episodes: usize,
    pub env: EnvConfig,
}

impl Default for BaselineConfig {
    fn default() -> Self {
        BaselineConfig {
            seed: 0,
            episodes: 50,
            env: EnvConfig::default(),
        }
    }
}

/// Constant gains, `episodes` episodes each (the same episode seeds for every
/// k, so the gains are compared on the same realisations); the best k by
/// median MSE is then re-measured on `evaluate_episodes` fresh episodes,
/// since the minimum of noisy medians is biased low.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SweepConfig {
    pub seed: u64,
    pub ks: Vec<f64>,
    pub episodes: usize,
    /// 0 = no fresh evaluation of the best k.
    pub evaluate_episodes: usize,
    pub env: EnvConfig,
}

impl Default for SweepConfig {
    fn default() -> Self {
        SweepConfig {
            seed: 0,
            ks: paper_constant_ks(),
            episodes: 50,
            evaluate_episodes: 50,
            env: EnvConfig::default(),
        }
    }
}

/// The competing approach inside a training run: best constant k selected on
/// `select_episodes` episodes, measured on the training run's test episodes
/// (fresh with respect to the selection, and paired with the Q-learning test).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CompetingConfig {
    pub enabled: bool,
    pub ks: Vec<f64>,
    pub select_episodes: usize,
}

impl Default for CompetingConfig {
    fn default() -> Self {
        CompetingConfig {
            enabled: true,
            ks: paper_constant_ks(),
            select_episodes: 50,
        }
    }
}

/// Where the historical APL data of data-driven binnings comes from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "source", rename_all = "snake_case")]
pub enum HistorySource {
    /// "CA HD": every APL sample of the best constant k's selection episodes
    /// (shared by all repeats).
    #[default]
    CompetingApproach,
    /// "QL HD": every APL sample of the first `episodes` Q-learning episodes
    /// under the default binning (100 bins on [0.1, 1.7]), run per repeat
    /// before training a fresh agent on the derived binning.
    QLearning { episodes: usize },
}

/// Q-learning: `repeats` x (`train_episodes` learning + `test_episodes`
/// greedy) episodes; defaults are the paper's (5 x (100 + 50)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    pub seed: u64,
    pub repeats: usize,
    pub train_episodes: usize,
    pub test_episodes: usize,
    /// Moving-average window of the training curve (paper: 20).
    pub smoothing_window: usize,
    /// Also measure k = 0 on the test episodes.
    pub baseline: bool,
    pub env: EnvConfig,
    pub qlearning: QLearnerConfig,
    pub binning: Binning,
    /// Only used when `binning` needs historical data.
    pub history: HistorySource,
    pub competing: CompetingConfig,
    /// Length of the test window when it differs from the training window
    /// (the paper's generalisation case: train on 175-375 s, test on
    /// 175-575 s). Applies to the greedy test episodes and to the competing
    /// approach's and baseline's test episodes; the best constant k is still
    /// selected on the training window. `None`: `env.length`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub test_length: Option<f64>,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            seed: 0,
            repeats: 5,
            train_episodes: 100,
            test_episodes: 50,
            smoothing_window: 20,
            baseline: true,
            env: EnvConfig::default(),
            qlearning: QLearnerConfig::default(),
            binning: Binning::default(),
            history: HistorySource::default(),
            competing: CompetingConfig::default(),
            test_length: None,
        }
    }
}

impl TrainConfig {
    /// The episode settings of the test episodes: `env` with the window
    /// length replaced by `test_length` when given.
    pub fn test_env(&self) -> EnvConfig {
        EnvConfig {
            length: self.test_length.unwrap_or(self.env.length),
            ..self.env.clone()
        }
    }

    pub fn validate(&self) -> Result<(), FeederError> {
        self.env.validate()?;
        self.test_env().validate()?;
        self.qlearning.validate()?;
        if self.repeats == 0 || self.train_episodes == 0 || self.test_episodes == 0 {
            return Err(FeederError::NoEpisodes);
        }
        let needs_ca = self.binning.needs_history()
            && matches!(self.history, HistorySource::CompetingApproach);
        if (self.competing.enabled || needs_ca)
            && (self.competing.ks.is_empty() || self.competing.select_episodes == 0)
        {
            return Err(FeederError::NoCompetingRuns);
        }
        if let HistorySource::QLearning { episodes: 0 } = self.history {
            if self.binning.needs_history() {
                return Err(FeederError::NoHistoryEpisodes);
            }
        }
        Ok(())
    }
}

fn scalars(ks: &[f64]) -> Vec<ActionValue> {
    ks.iter().map(|&k| ActionValue::Scalar(k)).collect()
}

impl BaselineConfig {
    /// The same run as an environment file (for the paper's 20 TCLs).
    pub fn to_spec(&self) -> Result<EnvSpec, FeederError> {
        self.to_spec_for(PAPER_TCLS)
    }

    /// The same run as an environment file for a feeder of `n_tcl` TCLs
    /// (see [`EnvConfig::to_spec_for`]).
    pub fn to_spec_for(&self, n_tcl: usize) -> Result<EnvSpec, FeederError> {
        let mut s = self
            .env
            .to_spec_for(self.seed, &Binning::default(), n_tcl)?;
        s.baseline.action = [("k_in".to_string(), 0.0)].into();
        s.baseline.episodes = self.episodes;
        Ok(s)
    }
}

impl SweepConfig {
    /// The same run as an environment file (for the paper's 20 TCLs).
    pub fn to_spec(&self) -> Result<EnvSpec, FeederError> {
        self.to_spec_for(PAPER_TCLS)
    }

    /// The same run as an environment file for a feeder of `n_tcl` TCLs
    /// (see [`EnvConfig::to_spec_for`]).
    pub fn to_spec_for(&self, n_tcl: usize) -> Result<EnvSpec, FeederError> {
        let mut s = self
            .env
            .to_spec_for(self.seed, &Binning::default(), n_tcl)?;
        s.sweep.values = scalars(&self.ks);
        s.sweep.episodes = self.episodes;
        s.sweep.evaluate_episodes = self.evaluate_episodes;
        Ok(s)
    }
}

impl TrainConfig {
    /// The same run as an environment file (for the paper's 20 TCLs).
    pub fn to_spec(&self) -> Result<EnvSpec, FeederError> {
        self.to_spec_for(PAPER_TCLS)
    }

    /// The same run as an environment file for a feeder of `n_tcl` TCLs
    /// (see [`EnvConfig::to_spec_for`]).
    pub fn to_spec_for(&self, n_tcl: usize) -> Result<EnvSpec, FeederError> {
        self.validate()?;
        let mut s = self.env.to_spec_for(self.seed, &self.binning, n_tcl)?;
        s.qlearning = self.qlearning.clone();
        s.observation[1].history_bins = Some(bin_spec(&history_binning(n_tcl)));
        s.baseline.action = [("k_in".to_string(), 0.0)].into();
        s.train = TrainSpec {
            repeats: self.repeats,
            train_episodes: self.train_episodes,
            test_episodes: self.test_episodes,
            smoothing_window: self.smoothing_window,
            baseline: self.baseline,
            competing: CompetingSpec {
                enabled: self.competing.enabled,
                values: scalars(&self.competing.ks),
                select_episodes: self.competing.select_episodes,
            },
            history: match self.history {
                HistorySource::CompetingApproach => HistorySpec::CompetingApproach,
                HistorySource::QLearning { episodes } => HistorySpec::QLearning { episodes },
            },
            test_steps: self.test_length.map(|_| self.test_env().n_steps()),
        };
        Ok(s)
    }
}
