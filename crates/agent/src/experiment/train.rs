//! Tabular Q-learning over any environment: `repeats` independent agents,
//! each `train_episodes` learning episodes then `test_episodes` greedy
//! ones; plus, when configured, the competing approach (best constant
//! action) and the baseline action on the same test episodes.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::discretize::{build_bins, DigitMap, ObservationDigit, StateEncoder};
use crate::env::{Compiled, Trajectory};
use crate::error::AgentError;
use crate::output::{self, EpisodeRecord};
use crate::qlearn::QLearner;
use crate::seed::derive_seed;
use crate::spec::{EnvSpec, HistorySpec};
use crate::stats::{mean_curve, moving_average, Stats};

use super::artifacts;
use super::runner::{q_episode, Worker, Workers};
use super::sweep::{
    constant_grid, k_column, kstats, metrics, select_constant, trajectories, ConstantSelection,
};
use super::{
    feeder_size, CompetingSummary, ConfigFile, Progress, RepeatSummary, RunContext, TrainConfig,
    TrainSummary,
};

/// Seed of Q-learning test episode `e`: the same test set for every repeat.
fn test_seed(master: u64, e: usize) -> u64 {
    derive_seed(master, "train", 0, "test", e as u64)
}

/// Whether some observation's bins need historical data.
fn needs_history(spec: &EnvSpec) -> bool {
    spec.observation
        .iter()
        .any(|o| o.bins.as_ref().is_some_and(|b| b.needs_history()))
}

/// The state encoder of `spec`'s observations; `history[i]` feeds
/// observation `i`'s data-driven bins; with `bootstrap`, data-driven bins
/// are replaced by the observation's `history_bins` (to collect history).
pub fn build_encoder(
    spec: &EnvSpec,
    compiled: &Compiled,
    history: &[Vec<f64>],
    bootstrap: bool,
) -> Result<StateEncoder, AgentError> {
    let mut digits = Vec::new();
    for (i, o) in spec.observation.iter().enumerate() {
        let slot = compiled.obs_slots[i];
        let (map, radix) = match (&o.levels, &o.bins) {
            (Some(levels), _) => (DigitMap::Levels(levels.clone()), levels.len()),
            (None, Some(bins)) => {
                let bins = if bootstrap && bins.needs_history() {
                    o.history_bins.as_ref().ok_or_else(|| {
                        AgentError::InvalidConfig(format!(
                            "observation `{}`: history from Q-learning needs history_bins",
                            o.variable
                        ))
                    })?
                } else {
                    bins
                };
                let (refs, reference) = match bins {
                    crate::spec::BinSpec::ReferenceEdge { reference, .. } => {
                        let r = spec
                            .observation
                            .iter()
                            .position(|p| &p.variable == reference && p.levels.is_some())
                            .ok_or_else(|| {
                                AgentError::InvalidConfig(format!(
                                    "observation `{}`: reference `{reference}` must be an observation with levels",
                                    o.variable
                                ))
                            })?;
                        (
                            spec.observation[r].levels.clone().unwrap_or_default(),
                            Some(r),
                        )
                    }
                    _ => (vec![f64::NAN], None),
                };
                let sets = build_bins(bins, history.get(i).map_or(&[][..], |h| h), &refs)?;
                let radix = sets
                    .iter()
                    .map(crate::discretize::Discretizer::n_bins)
                    .max()
                    .unwrap_or(1);
                (
                    DigitMap::Bins {
                        bins: sets,
                        reference,
                    },
                    radix,
                )
            }
            (None, None) => {
                return Err(AgentError::InvalidConfig(format!(
                    "observation `{}` needs `levels` or `bins`",
                    o.variable
                )))
            }
        };
        digits.push(ObservationDigit {
            name: o.variable.clone(),
            slot,
            map,
            radix,
        });
    }
    StateEncoder::new(digits)
}

/// Per observation, its samples over `trajs` (all samples, in order).
fn history_of(spec: &EnvSpec, trajs: &[Trajectory]) -> Vec<Vec<f64>> {
    spec.observation
        .iter()
        .map(|o| trajs.iter().flat_map(|t| t.column(&o.variable)).collect())
        .collect()
}

/// What a finished repeat leaves in `partial/` (enough to resume and to
/// write every output).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct RepeatResult {
    pub repeat: usize,
    pub agent_seed: u64,
    pub records: Vec<EpisodeRecord>,
    pub train_metric: Vec<f64>,
    pub train_steps: Vec<usize>,
    pub test_metric: Vec<f64>,
    pub encoder: StateEncoder,
    pub agent: QLearner,
    pub first_train: Trajectory,
    pub first_test: Trajectory,
}

/// Reference measurements shared by all repeats (competing approach,
/// baseline, historical data).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct Reference {
    pub records: Vec<EpisodeRecord>,
    pub competing: Option<CompetingSummary>,
    pub competing_test_metric: Vec<f64>,
    pub baseline_test_metric: Option<Vec<f64>>,
    /// Per observation, the samples of the best action's selection episodes.
    pub history: Vec<Vec<f64>>,
    /// The baseline on test episode 0 (the "before" of the behaviour figure).
    pub baseline_trajectory: Trajectory,
    /// The best constant action on test episode 0.
    pub competing_trajectory: Trajectory,
}

fn competing_actions(spec: &EnvSpec) -> Vec<Vec<f64>> {
    if spec.train.competing.values.is_empty() {
        spec.all_action_values()
    } else {
        spec.train
            .competing
            .values
            .iter()
            .map(|v| v.values())
            .collect()
    }
}

fn reference_run(
    spec: &EnvSpec,
    workers: &Workers,
    ctx: &RunContext,
    train_steps: usize,
    test_steps: usize,
) -> Result<Reference, AgentError> {
    let t = &spec.train;
    let needs_ca = needs_history(spec) && matches!(t.history, HistorySpec::CompetingApproach);
    let tseeds: Vec<u64> = (0..t.test_episodes)
        .map(|e| test_seed(spec.seed, e))
        .collect();
    let mut reference = Reference {
        records: Vec::new(),
        competing: None,
        competing_test_metric: Vec::new(),
        baseline_test_metric: None,
        history: Vec::new(),
        baseline_trajectory: Trajectory::default(),
        competing_trajectory: Trajectory::default(),
    };
    if t.competing.enabled || needs_ca {
        let actions = competing_actions(spec);
        let ConstantSelection {
            seeds: sseeds,
            per_k,
            best,
            ..
        } = select_constant(
            workers,
            ctx,
            &actions,
            train_steps,
            spec.seed,
            t.competing.select_episodes,
            "select",
            &mut reference.records,
        )?;
        let best_action = actions[best].clone();
        let one = std::slice::from_ref(&best_action);
        if needs_ca {
            let trajs = trajectories(workers, one, train_steps, &sseeds)?;
            reference.history = history_of(spec, &trajs);
        }
        if t.competing.enabled {
            let eps = constant_grid(workers, ctx, one, test_steps, &tseeds)?.remove(0);
            reference.records.extend(
                eps.iter()
                    .enumerate()
                    .map(|(e, ep)| ep.record(0, "evaluate", e, k_column(&actions, best))),
            );
            reference.competing_test_metric = metrics(&eps);
            reference.competing = Some(CompetingSummary {
                per_k,
                best_k: best_action[0],
                best_action: best_action.clone(),
                test: Stats::of(&reference.competing_test_metric),
            });
            reference.competing_trajectory =
                trajectories(workers, one, test_steps, &tseeds[..1])?.remove(0);
        }
    }
    let baseline = vec![spec.baseline_values()];
    if t.baseline {
        let eps = constant_grid(workers, ctx, &baseline, test_steps, &tseeds)?.remove(0);
        reference.records.extend(
            eps.iter()
                .enumerate()
                .map(|(e, ep)| ep.record(0, "baseline", e, k_column(&baseline, 0))),
        );
        reference.baseline_test_metric = Some(metrics(&eps));
    }
    if t.baseline || t.competing.enabled {
        reference.baseline_trajectory =
            trajectories(workers, &baseline, test_steps, &tseeds[..1])?.remove(0);
    }
    Ok(reference)
}

fn train_repeat(
    spec: &EnvSpec,
    r: usize,
    env: &mut Worker,
    ca_history: &[Vec<f64>],
    progress: &dyn Progress,
    steps: (usize, usize),
) -> Result<RepeatResult, AgentError> {
    let t = &spec.train;
    let (train_steps, test_steps) = steps;
    let agent_seed = derive_seed(spec.seed, "train", r as u64, "agent", 0);
    let mut rng = ChaCha8Rng::seed_from_u64(agent_seed);
    let n_actions = env.n_actions();
    let compiled = env.compiled().clone();
    let mut records = Vec::new();
    let mut first_train = Trajectory::default();
    let mut first_test = Trajectory::default();
    env.set_steps(train_steps);

    let history: Vec<Vec<f64>> = match t.history {
        HistorySpec::QLearning { episodes } if needs_history(spec) => {
            let enc = build_encoder(spec, &compiled, &[], true)?;
            let mut agent = QLearner::new(enc.n_states(), n_actions, spec.qlearning.clone());
            let mut trajs = Vec::new();
            for e in 0..episodes {
                let seed = derive_seed(spec.seed, "train", r as u64, "history", e as u64);
                let ep = q_episode(env, &mut agent, &enc, &mut rng, seed, true)?;
                trajs.push(env.trajectory().clone());
                records.push(ep.record(r, "history", e, None));
                progress.inc(1);
            }
            history_of(spec, &trajs)
        }
        _ => ca_history.to_vec(),
    };
    let enc = build_encoder(spec, &compiled, &history, false)?;
    let mut agent = QLearner::new(enc.n_states(), n_actions, spec.qlearning.clone());
    let mut train_metric = Vec::with_capacity(t.train_episodes);
    let mut train_steps_taken = Vec::with_capacity(t.train_episodes);
    for e in 0..t.train_episodes {
        let seed = derive_seed(spec.seed, "train", r as u64, "train", e as u64);
        let ep = q_episode(env, &mut agent, &enc, &mut rng, seed, true)?;
        if e == 0 {
            first_train = env.trajectory().clone();
        }
        train_metric.push(ep.metric);
        train_steps_taken.push(ep.steps);
        records.push(ep.record(r, "train", e, None));
        progress.inc(1);
    }
    let mut test_metric = Vec::with_capacity(t.test_episodes);
    env.set_steps(test_steps);
    for e in 0..t.test_episodes {
        let ep = q_episode(
            env,
            &mut agent,
            &enc,
            &mut rng,
            test_seed(spec.seed, e),
            false,
        )?;
        if e == 0 {
            first_test = env.trajectory().clone();
        }
        test_metric.push(ep.metric);
        records.push(ep.record(r, "test", e, None));
        progress.inc(1);
    }
    Ok(RepeatResult {
        repeat: r,
        agent_seed,
        records,
        train_metric,
        train_steps: train_steps_taken,
        test_metric,
        encoder: enc,
        agent,
        first_train,
        first_test,
    })
}

fn partial_path(dir: &Path, name: &str) -> PathBuf {
    dir.join("partial").join(name)
}

/// Load a finished part if resuming, else compute and store it.
fn load_or_compute<T, F>(ctx: &RunContext, name: &str, compute: F) -> Result<(T, bool), AgentError>
where
    T: Serialize + serde::de::DeserializeOwned,
    F: FnOnce() -> Result<T, AgentError>,
{
    let path = ctx.out_dir.map(|d| partial_path(d, name));
    if let (Some(p), true) = (&path, ctx.resume) {
        if p.exists() {
            return Ok((output::read_json(p)?, true));
        }
    }
    let value = compute()?;
    if let Some(p) = &path {
        output::write_json(p, &value)?;
    }
    Ok((value, false))
}

fn validate(spec: &EnvSpec) -> Result<(), AgentError> {
    let t = &spec.train;
    spec.qlearning.validate()?;
    if t.repeats == 0 || t.train_episodes == 0 || t.test_episodes == 0 {
        return Err(AgentError::InvalidConfig(
            "repeats, train_episodes and test_episodes must be >= 1".into(),
        ));
    }
    if t.test_steps == Some(0) {
        return Err(AgentError::InvalidConfig(
            "train.test_steps must be >= 1".into(),
        ));
    }
    let needs_ca = needs_history(spec) && matches!(t.history, HistorySpec::CompetingApproach);
    if (t.competing.enabled || needs_ca) && t.competing.select_episodes == 0 {
        return Err(AgentError::InvalidConfig(
            "competing approach needs non-empty ks and select_episodes >= 1".into(),
        ));
    }
    if let HistorySpec::QLearning { episodes: 0 } = t.history {
        if needs_history(spec) {
            return Err(AgentError::InvalidConfig(
                "history.episodes must be >= 1".into(),
            ));
        }
    }
    Ok(())
}

fn train_core(
    spec: &EnvSpec,
    ctx: &RunContext,
    config_file: &dyn ConfigFile,
) -> Result<TrainSummary, AgentError> {
    validate(spec)?;
    let t = &spec.train;
    let t0 = Instant::now();
    let workers = Workers::new(ctx, spec)?;
    if let Some(dir) = ctx.out_dir {
        config_file.prepare(dir, ctx.resume)?;
        let p = dir.join("partial");
        std::fs::create_dir_all(&p).map_err(|e| AgentError::io(&p, e))?;
    }
    let train_steps = workers.facts.compiled.n_steps();
    let test_steps = t.test_steps.unwrap_or(train_steps);
    let history_eps = match t.history {
        HistorySpec::QLearning { episodes } if needs_history(spec) => episodes,
        _ => 0,
    };
    let needs_ca = needs_history(spec) && matches!(t.history, HistorySpec::CompetingApproach);
    let n_competing = competing_actions(spec).len();
    let ref_eps = if t.competing.enabled || needs_ca {
        n_competing * t.competing.select_episodes
    } else {
        0
    } + if t.competing.enabled {
        t.test_episodes
    } else {
        0
    } + if t.baseline { t.test_episodes } else { 0 };
    let per_repeat = history_eps + t.train_episodes + t.test_episodes;
    ctx.progress
        .start("train", (ref_eps + t.repeats * per_repeat) as u64);

    let (reference, reused) = load_or_compute(ctx, "reference.json", || {
        reference_run(spec, &workers, ctx, train_steps, test_steps)
    })?;
    if reused {
        ctx.progress.inc(ref_eps as u64);
    }
    let repeats: Vec<RepeatResult> = workers.run(t.repeats, |w, r| {
        let (res, reused) = load_or_compute(ctx, &format!("repeat_{r:03}.json"), || {
            train_repeat(
                spec,
                r,
                w,
                &reference.history,
                ctx.progress,
                (train_steps, test_steps),
            )
        })?;
        if reused {
            if res.repeat != r || res.test_metric.len() != t.test_episodes {
                return Err(AgentError::ResumeMismatch {
                    dir: ctx
                        .out_dir
                        .map(|d| d.display().to_string())
                        .unwrap_or_default(),
                    reason: format!("partial/repeat_{r:03}.json does not match repeat {r}"),
                });
            }
            ctx.progress.inc(per_repeat as u64);
        }
        Ok(res)
    })?;
    ctx.progress.finish();

    let w = t.smoothing_window;
    let curves: Vec<Vec<f64>> = repeats
        .iter()
        .map(|r| moving_average(&r.train_metric, w))
        .collect();
    let pooled: Vec<f64> = repeats
        .iter()
        .flat_map(|r| r.test_metric.iter().copied())
        .collect();
    let test = Stats::of(&pooled);
    let ratio = reference
        .competing
        .as_ref()
        .map(|c| test.median / c.test.median);
    let mean_train_steps = (0..t.train_episodes)
        .map(|e| {
            repeats.iter().map(|r| r.train_steps[e] as f64).sum::<f64>() / repeats.len() as f64
        })
        .collect();
    let summary = TrainSummary {
        seed: spec.seed,
        model: workers.facts.model.clone(),
        reset_strategy: workers.facts.reset_strategy.clone(),
        metric_name: spec.episode.metric_name.clone(),
        repeats: repeats
            .iter()
            .zip(&curves)
            .map(|(r, c)| RepeatSummary {
                repeat: r.repeat,
                agent_seed: r.agent_seed,
                n_states: r.agent.n_states(),
                train: Stats::of(&r.train_metric),
                test: Stats::of(&r.test_metric),
                train_steps: Stats::of(
                    &r.train_steps.iter().map(|&s| s as f64).collect::<Vec<_>>(),
                ),
                curve: c.clone(),
                final_exploration_rate: r.agent.epsilon(),
            })
            .collect(),
        test,
        training_curve: mean_curve(&curves),
        mean_train_steps,
        competing: reference.competing.clone(),
        baseline: reference.baseline_test_metric.as_deref().map(Stats::of),
        ratio_to_competing: ratio,
        episodes: reference.records.len() + repeats.iter().map(|r| r.records.len()).sum::<usize>(),
        wall_time_s: t0.elapsed().as_secs_f64(),
    };
    if let Some(dir) = ctx.out_dir {
        artifacts::write_train(dir, spec, &summary, &reference, &repeats, &curves)?;
    }
    let _ = kstats;
    Ok(summary)
}

/// Q-learning on an environment file (`[qlearning]`, `[train]`).
pub fn run_train_env(spec: &EnvSpec, ctx: &RunContext) -> Result<TrainSummary, AgentError> {
    train_core(spec, ctx, spec)
}

/// Q-learning on the paper's feeder: `repeats` agents in parallel, each
/// `train_episodes` learning episodes then `test_episodes` greedy ones;
/// plus, when configured, the competing approach and the baseline on the
/// same test episodes.
pub fn run_train(cfg: &TrainConfig, ctx: &RunContext) -> Result<TrainSummary, AgentError> {
    let spec = cfg.to_spec_for(feeder_size(ctx.factory)?)?;
    train_core(&spec, ctx, cfg)
}
