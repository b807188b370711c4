//! `tclrl reproduce`: every experiment of Lukianykhin & Bogodorova (2020) on
//! one backend, and `report.md` with our numbers beside the paper's.
//!
//! The experiments themselves are the `feeder` crate's
//! ([`feeder::run_baseline`], [`feeder::run_sweep`], [`feeder::run_train`]);
//! this crate only decides *which* runs make up the paper ([`plan::Plan`]),
//! runs them into one subdirectory each, draws the cross-experiment figures
//! (RPL dependence, Table 4, transition, generalisation), computes whether
//! the paper's qualitative findings hold in our numbers ([`verdict`]) and
//! writes the report, which it then checks ([`check_report`]) so that a hole
//! in the results fails the run instead of passing silently.
//!
//! [`sensitivity`] (`tclrl sensitivity`, issue 15) re-runs Tables 1-2 and
//! the main Q-learning case under variants of our modelling choices and
//! writes `sensitivity.md` ("How much our choices matter").
//!
//! Quick mode runs exactly the same experiments (same gains, RPL values,
//! windows, binnings) with far fewer episodes ([`plan::Scale::quick`]); its
//! numbers are a smoke test, not a reproduction.

pub mod check;
mod figures;
pub mod paper_reference;
pub mod plan;
mod report;
mod run;
pub mod sensitivity;
pub mod verdict;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

pub use check::check_report;
pub use plan::{Plan, Scale};
pub use run::{ConstantResult, TrainResult};
pub use sensitivity::{sensitivity, SensitivityOptions, SensitivitySummary};
pub use verdict::Verdict;

/// What `tclrl reproduce` was asked to do.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReproduceOptions {
    /// Fewer episodes and repeats, same experiments (CI).
    pub quick: bool,
    /// Master seed of every experiment.
    pub seed: u64,
    /// Worker threads (0 = one per core).
    pub threads: usize,
    /// Where `report.md` and one subdirectory per experiment go.
    pub out_dir: PathBuf,
    /// Name of the backend behind the factory (`fmu` or `native`); shown in
    /// the report.
    pub backend: String,
    /// Fresh (refused over another run), resume (reuse every finished
    /// episode of the same reproduction found in `out_dir`) or overwrite;
    /// the same for each experiment's subdirectory.
    pub mode: agent::Mode,
    /// Run even when an experiment's size looks absurd.
    pub force: bool,
    /// What the factory simulates (see [`agent::RunContext::simulator`]).
    pub simulator: agent::SimulatorIdentity,
}

/// Errors of a reproduction.
#[derive(Debug, thiserror::Error)]
pub enum PaperError {
    /// An experiment failed; names the experiment's directory.
    #[error("experiment {experiment}")]
    Experiment {
        experiment: String,
        #[source]
        source: feeder::FeederError,
    },
    /// Writing the report or a figure failed.
    #[error(transparent)]
    Output(#[from] agent::AgentError),
    /// An experiment finished without a number the report needs.
    #[error("experiment {experiment}: {what}")]
    MissingResult { experiment: String, what: String },
    /// The plan could not be serialised (a bug, reported rather than hidden).
    #[error("configuration")]
    Config(#[source] toml::ser::Error),
    /// The report was written but is incomplete.
    #[error("report {path} is incomplete:\n  {}", problems.join("\n  "))]
    ReportCheck { path: String, problems: Vec<String> },
}

/// Wall time and size of one experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExperimentTime {
    /// Output subdirectory (relative to `out_dir`).
    pub dir: String,
    pub title: String,
    pub wall_time_s: f64,
    /// Simulated episodes (0 when reused).
    pub episodes: usize,
    /// Set when the configuration equals an earlier run's, whose results
    /// were reused instead of recomputing identical numbers.
    pub reused_from: Option<String>,
}

/// The machine the run happened on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Machine {
    pub nproc: usize,
    pub cpu_model: String,
}

impl Machine {
    /// Core count and `/proc/cpuinfo`'s model name (when readable).
    pub fn detect() -> Machine {
        let nproc = std::thread::available_parallelism().map_or(1, |n| n.get());
        let cpu_model = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with("model name"))
                    .and_then(|l| l.split_once(':'))
                    .map(|(_, v)| v.trim().to_string())
            })
            .filter(|s| !s.is_empty())
            .unwrap_or_else(|| "unknown (no /proc/cpuinfo model name)".into());
        Machine { nproc, cpu_model }
    }
}

/// Everything `reproduce` measured (also written as `summary.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReproduceSummary {
    pub backend: String,
    pub seed: u64,
    pub quick: bool,
    pub threads: usize,
    pub machine: Machine,
    pub total_wall_time_s: f64,
    /// Per experiment, in execution order.
    pub experiments: Vec<ExperimentTime>,
    /// Table 1 cases: constant RPL 1 s, 5 s, step down 1 s, 5 s.
    pub table1: Vec<ConstantResult>,
    pub table2: ConstantResult,
    pub qlearning: Vec<TrainResult>,
    /// RPL 1.05 ..= 1.35, in order.
    pub rpl_dependence: Vec<TrainResult>,
    pub skip_transition: TrainResult,
    pub generalisation: TrainResult,
    /// Constant k on the generalisation test window (the k that would have
    /// been optimal there).
    pub generalisation_test_window: ConstantResult,
    /// Table 4 rows 1-12.
    pub table4: Vec<TrainResult>,
    pub verdicts: Vec<Verdict>,
    pub report: PathBuf,
}

/// Run every experiment of the paper into `opts.out_dir` (one subdirectory
/// each), write `report.md` and `summary.json`, and check the report.
///
/// Fails if an experiment fails, or if the written report does not pass
/// [`check_report`] (it is left on disk for inspection).
pub fn reproduce(
    opts: &ReproduceOptions,
    factory: &agent::SimulatorFactory,
    progress: &dyn agent::Progress,
) -> Result<ReproduceSummary, PaperError> {
    run::reproduce(opts, factory, progress)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_error_repeats_its_cause() {
        let e = PaperError::Experiment {
            experiment: "table1".into(),
            source: feeder::FeederError::Agent(agent::AgentError::Simulator(
                simulator::SimError::Other("no FMU".into()),
            )),
        };
        assert_eq!(error_text::repeated_cause(&e), None);
        assert_eq!(
            error_text::chain(&e),
            "experiment table1: simulator: no FMU"
        );
    }

    #[test]
    fn a_plan_that_cannot_be_serialised_says_why_once() {
        // A bare number is no TOML document.
        let cause = toml::to_string(&1u8).unwrap_err();
        let why = cause.to_string();
        let e = PaperError::Config(cause);
        assert_eq!(error_text::repeated_cause(&e), None);
        assert_eq!(error_text::chain(&e), format!("configuration: {why}"));
    }
}
