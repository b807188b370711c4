//! The paper's feeder (Lukianykhin & Bogodorova, 2020) as one environment
//! of the generic agent.
//!
//! * [`env_config`]: the feeder's episode settings ([`EnvConfig`], the
//!   `[env]` of `tclrl baseline|sweep|train` configs) and their exact
//!   translation onto the feeder's environment file (`env.toml` of this
//!   crate): reward `-1000 (APL - RPL)^2`, episode end with -1000 when
//!   `APL > RPL + 1` in learning episodes only (our choice,
//!   [`Termination::TrainingOnly`]: evaluation episodes run the whole
//!   window, since the uncontrolled deterministic feeder overshoots at
//!   t = 37 s), MSE over the window (initial sample included).
//! * [`config`]: the settings of `tclrl baseline|sweep|train` without an
//!   environment file (keys `env.dt`, `binning.strategy`, `competing.ks`,
//!   ...), each translated onto an [`agent::EnvSpec`].
//! * [`run`]: those runs on agent's generic runners, with the settings as
//!   the run's `config.toml`.
//! * [`feeder_simulator`]: the feeder's names and protocol over any
//!   [`simulator::Simulator`] of it (native or FMU), and [`simulate`]: a
//!   run of it over a time grid (`tclrl simulate`).

pub mod config;
pub mod env_config;
pub mod error;
pub mod feeder_simulator;
pub mod run;
pub mod simulate;

pub use config::{
    paper_constant_ks, BaselineConfig, CompetingConfig, HistorySource, SweepConfig, TrainConfig,
};
pub use env_config::{
    feeder_env, EnvConfig, InitMode, InitialSwitches, InitialTemperatures, RplProfile, Termination,
    FEEDER_ENV_TOML, PAPER_TCLS,
};
pub use error::FeederError;
pub use feeder_simulator::{FeederSimulator, FeederSimulatorError};
pub use run::{feeder_size, run_baseline, run_sweep, run_train};
pub use simulate::{simulate, Sample};
