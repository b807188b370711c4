//! `tclrl baseline|sweep|train` on the feeder: the settings translated for
//! the feeder's size, run by agent's generic runners, with the settings as
//! the run's `config.toml`.

use agent::{
    run_constant, run_q_learning, AgentError, ConstantRun, RunContext, SimulatorFactory,
    SweepSummary, TrainSummary,
};

use crate::config::{BaselineConfig, SweepConfig, TrainConfig};
use crate::error::FeederError;

/// The number of TCLs of the feeder `factory` makes (its stochastic
/// parameters `tcl*.u`, which the feeder settings draw), for the feeder
/// configs, whose reference powers and bins are given for the paper's 20
/// TCLs and scale with the feeder's size. The probe instance is dropped
/// before the workers make theirs (models that allow one instance per
/// process).
pub fn feeder_size(factory: &SimulatorFactory) -> Result<usize, FeederError> {
    let sim = factory().map_err(AgentError::from)?;
    let n = sim.variables().expand("tcl*.u").len();
    if n == 0 {
        return Err(FeederError::NotAFeeder {
            model: sim.model_name().to_string(),
        });
    }
    Ok(n)
}

/// The uncontrolled feeder (paper's "baseline"): k = 0 on `episodes` episodes.
pub fn run_baseline(cfg: &BaselineConfig, ctx: &RunContext) -> Result<SweepSummary, FeederError> {
    let spec = cfg.to_spec_for(feeder_size(ctx.factory)?)?;
    let run = ConstantRun {
        label: "baseline",
        actions: vec![vec![0.0]],
        episodes: cfg.episodes,
        evaluate_episodes: 0,
    };
    Ok(run_constant(run, &spec, ctx, cfg)?)
}

/// Constant-k sweep of the feeder and the competing approach.
pub fn run_sweep(cfg: &SweepConfig, ctx: &RunContext) -> Result<SweepSummary, FeederError> {
    let spec = cfg.to_spec_for(feeder_size(ctx.factory)?)?;
    let run = ConstantRun {
        label: "sweep",
        actions: cfg.ks.iter().map(|&k| vec![k]).collect(),
        episodes: cfg.episodes,
        evaluate_episodes: cfg.evaluate_episodes,
    };
    Ok(run_constant(run, &spec, ctx, cfg)?)
}

/// Q-learning on the paper's feeder: `repeats` agents in parallel, each
/// `train_episodes` learning episodes then `test_episodes` greedy ones;
/// plus, when configured, the competing approach and the baseline on the
/// same test episodes.
pub fn run_train(cfg: &TrainConfig, ctx: &RunContext) -> Result<TrainSummary, FeederError> {
    let spec = cfg.to_spec_for(feeder_size(ctx.factory)?)?;
    Ok(run_q_learning(&spec, ctx, cfg)?)
}
