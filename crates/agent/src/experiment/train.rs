//! Tabular Q-learning over any environment: `repeats` independent agents,
//! each `train_episodes` learning episodes then `test_episodes` greedy
//! ones; plus, when configured, the competing approach (best constant
//! action) and the baseline action on the same test episodes.

use std::time::{Duration, Instant};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::discretize::{build_bins, DigitMap, ObservationDigit, StateEncoder};
use crate::env::{Compiled, Trajectory};
use crate::error::AgentError;
use crate::output::EpisodeRecord;
use crate::qlearn::QLearner;
use crate::seed::derive_seed;
use crate::spec::{EnvSpec, HistorySpec};
use crate::stats::{mean_curve, moving_average, Stats};

use super::artifacts;
use super::run::Run;
use super::runner::{q_episode, Worker, Workers};
use super::size::Tables;
use super::sweep::{
    constant_grid, k_column, metrics, select_constant, trajectories, ConstantSelection,
};
use super::{CompetingSummary, ConfigFile, RepeatSummary, RunContext, TrainSummary};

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
                        AgentError::setting(
                            format!("observation `{}`", o.variable),
                            "history from Q-learning needs history_bins",
                        )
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
                                AgentError::setting(
                                    format!("observation `{}`", o.variable),
                                    format!("reference `{reference}` must be an observation with levels"),
                                )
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
                return Err(AgentError::setting(
                    format!("observation `{}`", o.variable),
                    "needs `levels` or `bins`",
                ))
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
    run: &Run,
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
            run,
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
            let eps = constant_grid(workers, run, "evaluate", one, test_steps, &tseeds)?.remove(0);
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
        let eps =
            constant_grid(workers, run, "baseline", &baseline, test_steps, &tseeds)?.remove(0);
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

/// How often a training repeat in progress is checkpointed (at an episode
/// boundary), so that even a killed run loses little. A run that fails
/// with an error checkpoints at once, keeping every finished episode.
const CHECKPOINT_INTERVAL: Duration = Duration::from_secs(10);

/// A training repeat in progress: everything needed to continue it after
/// its last finished episode exactly as if it had never stopped (the
/// agents, the generator's position, what was recorded so far).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct RepeatProgress {
    pub repeat: usize,
    pub agent_seed: u64,
    /// Word position of the agent's generator (high, low 64 bits) before
    /// the next episode.
    pub rng_word_pos: (u64, u64),
    pub records: Vec<EpisodeRecord>,
    /// Q-learning history episodes finished (data-driven bins "QL HD").
    pub history_done: usize,
    /// The agent of the history episodes, while they run.
    pub history_agent: Option<QLearner>,
    /// Per observation, the samples of the finished history episodes.
    pub history_samples: Vec<Vec<f64>>,
    /// The encoder and agent trained (once the history is known).
    pub encoder: Option<StateEncoder>,
    pub agent: Option<QLearner>,
    pub train_metric: Vec<f64>,
    pub train_steps: Vec<usize>,
    pub test_metric: Vec<f64>,
    pub first_train: Trajectory,
    pub first_test: Trajectory,
}

/// The phase of a repeat's next episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Next {
    History(usize),
    Train(usize),
    Test(usize),
    Done,
}

impl RepeatProgress {
    fn new(spec: &EnvSpec, r: usize) -> RepeatProgress {
        RepeatProgress {
            repeat: r,
            agent_seed: derive_seed(spec.seed, "train", r as u64, "agent", 0),
            rng_word_pos: (0, 0),
            records: Vec::new(),
            history_done: 0,
            history_agent: None,
            history_samples: vec![Vec::new(); spec.observation.len()],
            encoder: None,
            agent: None,
            train_metric: Vec::new(),
            train_steps: Vec::new(),
            test_metric: Vec::new(),
            first_train: Trajectory::default(),
            first_test: Trajectory::default(),
        }
    }

    fn episodes_done(&self) -> usize {
        self.records.len()
    }

    fn rng(&self) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::seed_from_u64(self.agent_seed);
        let (hi, lo) = self.rng_word_pos;
        rng.set_word_pos((u128::from(hi) << 64) | u128::from(lo));
        rng
    }

    fn save_rng(&mut self, rng: &ChaCha8Rng) {
        let pos = rng.get_word_pos();
        self.rng_word_pos = ((pos >> 64) as u64, pos as u64);
    }

    fn next(&self, spec: &EnvSpec, history_episodes: usize) -> Next {
        let t = &spec.train;
        if self.encoder.is_none() && self.history_done < history_episodes {
            Next::History(self.history_done)
        } else if self.train_metric.len() < t.train_episodes {
            Next::Train(self.train_metric.len())
        } else if self.test_metric.len() < t.test_episodes {
            Next::Test(self.test_metric.len())
        } else {
            Next::Done
        }
    }
}

/// Episodes of Q-learning history per repeat (0 when the bins need none
/// or take the competing approach's).
fn history_episodes(spec: &EnvSpec) -> usize {
    match spec.train.history {
        HistorySpec::QLearning { episodes } if needs_history(spec) => episodes,
        _ => 0,
    }
}

/// One episode of repeat `p` in phase `next`; on success its results are
/// in `p`. On an error `p` may hold a half-trained agent: the caller
/// restores it.
#[allow(clippy::too_many_arguments)]
fn repeat_episode(
    spec: &EnvSpec,
    p: &mut RepeatProgress,
    next: Next,
    env: &mut Worker,
    rng: &mut ChaCha8Rng,
    bootstrap: Option<&StateEncoder>,
    ca_history: &[Vec<f64>],
    steps: (usize, usize),
    force: bool,
) -> Result<(), AgentError> {
    let (train_steps, test_steps) = steps;
    let r = p.repeat;
    let n_actions = env.n_actions();
    let seed_of =
        |phase: &str, e: usize| derive_seed(spec.seed, "train", r as u64, phase, e as u64);
    match next {
        Next::History(e) => {
            env.set_steps(train_steps);
            let bootstrap = bootstrap.ok_or_else(|| {
                AgentError::Internal("history episodes without a bootstrap binning")
            })?;
            let agent = match &mut p.history_agent {
                Some(a) => a,
                none => none.insert(new_agent(spec, bootstrap, n_actions, force)?),
            };
            let ep = q_episode(env, agent, bootstrap, rng, seed_of("history", e), true)?;
            for (samples, o) in p.history_samples.iter_mut().zip(&spec.observation) {
                samples.extend(env.trajectory().column(&o.variable));
            }
            p.records.push(ep.record(r, "history", e, None));
            p.history_done += 1;
        }
        Next::Train(e) => {
            env.set_steps(train_steps);
            let (enc, agent) = trained(spec, p, env, ca_history, force)?;
            let ep = q_episode(env, agent, enc, rng, seed_of("train", e), true)?;
            if e == 0 {
                p.first_train = env.trajectory().clone();
            }
            p.train_metric.push(ep.metric);
            p.train_steps.push(ep.steps);
            p.records.push(ep.record(r, "train", e, None));
        }
        Next::Test(e) => {
            env.set_steps(test_steps);
            let (enc, agent) = trained(spec, p, env, ca_history, force)?;
            let ep = q_episode(env, agent, enc, rng, test_seed(spec.seed, e), false)?;
            if e == 0 {
                p.first_test = env.trajectory().clone();
            }
            p.test_metric.push(ep.metric);
            p.records.push(ep.record(r, "test", e, None));
        }
        Next::Done => {}
    }
    Ok(())
}

/// A fresh agent for `enc`'s states, once its table passes the size guard
/// (data-driven bins are known only now).
fn new_agent(
    spec: &EnvSpec,
    enc: &StateEncoder,
    n_actions: usize,
    force: bool,
) -> Result<QLearner, AgentError> {
    Tables {
        entries: (enc.n_states() as u64).checked_mul(n_actions as u64),
        agents: spec.train.repeats as u64,
    }
    .check(force)?;
    QLearner::new(enc.n_states(), n_actions, spec.qlearning.clone())
}

/// The encoder and agent being trained, built on first use from the
/// history (Q-learning history episodes, or the competing approach's).
fn trained<'p>(
    spec: &EnvSpec,
    p: &'p mut RepeatProgress,
    env: &Worker,
    ca_history: &[Vec<f64>],
    force: bool,
) -> Result<(&'p StateEncoder, &'p mut QLearner), AgentError> {
    if p.encoder.is_none() {
        let history = if history_episodes(spec) > 0 {
            std::mem::take(&mut p.history_samples)
        } else {
            ca_history.to_vec()
        };
        p.history_agent = None;
        let enc = build_encoder(spec, env.compiled(), &history, false)?;
        p.agent = Some(new_agent(spec, &enc, env.n_actions(), force)?);
        p.encoder = Some(enc);
    }
    match (&p.encoder, &mut p.agent) {
        (Some(e), Some(a)) => Ok((e, a)),
        _ => Err(AgentError::Internal("a training repeat lost its agent")),
    }
}

/// One training repeat, continued from its checkpoint when resuming;
/// checkpointed every [`CHECKPOINT_INTERVAL`] and at once on a failure.
fn train_repeat(
    spec: &EnvSpec,
    r: usize,
    env: &mut Worker,
    ca_history: &[Vec<f64>],
    run: &Run,
    steps: (usize, usize),
) -> Result<RepeatResult, AgentError> {
    let ckpt = format!("repeat_{r:03}.ckpt.json");
    let mut p = match run.load::<RepeatProgress>(&ckpt)? {
        Some(p) if p.repeat == r && p.agent_seed == RepeatProgress::new(spec, r).agent_seed => {
            run.note(&format!(
                "repeat {r}: continuing after its {} finished episode(s)",
                p.episodes_done()
            ));
            run.ctx.progress.inc(p.episodes_done() as u64);
            p
        }
        _ => RepeatProgress::new(spec, r),
    };
    let mut rng = p.rng();
    let history_eps = history_episodes(spec);
    let bootstrap = if history_eps > 0 {
        Some(build_encoder(spec, env.compiled(), &[], true)?)
    } else {
        None
    };
    let mut last_checkpoint = Instant::now();
    loop {
        let next = p.next(spec, history_eps);
        if next == Next::Done {
            break;
        }
        // What an episode changes besides what it appends: restored if it fails.
        let (agent_before, history_agent_before, rng_before) =
            (p.agent.clone(), p.history_agent.clone(), rng.clone());
        let encoder_was_built = p.encoder.is_some();
        let samples_before = (!encoder_was_built).then(|| p.history_samples.clone());
        if let Err(e) = repeat_episode(
            spec,
            &mut p,
            next,
            env,
            &mut rng,
            bootstrap.as_ref(),
            ca_history,
            steps,
            run.ctx.force,
        ) {
            p.agent = agent_before;
            p.history_agent = history_agent_before;
            if let Some(samples) = samples_before {
                p.encoder = None;
                p.history_samples = samples;
            }
            p.save_rng(&rng_before);
            if p.episodes_done() > 0 {
                // Keep what was finished; the episode's own error matters more
                // than one storing the checkpoint.
                if let Err(store) = run.store(&ckpt, &p) {
                    log::warn!("repeat {r}: checkpoint not stored: {store}");
                }
            }
            return Err(e);
        }
        run.ctx.progress.inc(1);
        if last_checkpoint.elapsed() >= CHECKPOINT_INTERVAL {
            p.save_rng(&rng);
            run.store(&ckpt, &p)?;
            last_checkpoint = Instant::now();
        }
    }
    let (encoder, agent) = match (p.encoder, p.agent) {
        (Some(e), Some(a)) => (e, a),
        _ => {
            return Err(AgentError::Internal(
                "a training repeat finished without an agent",
            ))
        }
    };
    Ok(RepeatResult {
        repeat: r,
        agent_seed: p.agent_seed,
        records: p.records,
        train_metric: p.train_metric,
        train_steps: p.train_steps,
        test_metric: p.test_metric,
        encoder,
        agent,
        first_train: p.first_train,
        first_test: p.first_test,
    })
}

/// The `[train]` settings (`env check` reports the same).
pub(crate) fn validate(spec: &EnvSpec) -> Result<(), AgentError> {
    let t = &spec.train;
    if t.repeats == 0 || t.train_episodes == 0 || t.test_episodes == 0 {
        return Err(AgentError::out_of_range(
            "repeats, train_episodes and test_episodes",
            ">= 1",
            None,
        ));
    }
    if t.test_steps == Some(0) {
        return Err(AgentError::out_of_range("train.test_steps", ">= 1", None));
    }
    let needs_ca = needs_history(spec) && matches!(t.history, HistorySpec::CompetingApproach);
    if (t.competing.enabled || needs_ca) && t.competing.select_episodes == 0 {
        return Err(AgentError::setting(
            "train.competing",
            "the competing approach needs non-empty ks and select_episodes >= 1",
        ));
    }
    if let HistorySpec::QLearning { episodes: 0 } = t.history {
        if needs_history(spec) {
            return Err(AgentError::out_of_range("history.episodes", ">= 1", None));
        }
    }
    Ok(())
}

/// Q-learning on `spec` with `config_file` as the run's `config.toml` (the
/// environment file itself, or the settings a front end translated into it).
pub fn run_q_learning(
    spec: &EnvSpec,
    ctx: &RunContext,
    config_file: &dyn ConfigFile,
) -> Result<TrainSummary, AgentError> {
    spec.qlearning.validate()?;
    validate(spec)?;
    let t = &spec.train;
    let t0 = Instant::now();
    let history_eps = history_episodes(spec);
    let needs_ca = needs_history(spec) && matches!(t.history, HistorySpec::CompetingApproach);
    let n_competing = competing_actions(spec).len();
    let select_eps = if t.competing.enabled || needs_ca {
        n_competing * t.competing.select_episodes
    } else {
        0
    };
    let ref_eps = select_eps
        + if t.competing.enabled {
            t.test_episodes
        } else {
            0
        }
        + if t.baseline { t.test_episodes } else { 0 };
    let per_repeat = history_eps + t.train_episodes + t.test_episodes;
    let max_tasks = t.repeats.max(select_eps).max(t.test_episodes);
    let workers = Workers::new(ctx, spec, max_tasks)?;
    let train_steps = workers.facts.compiled.n_steps();
    let test_steps = t.test_steps.unwrap_or(train_steps);
    workers
        .facts
        .size(
            ref_eps + t.repeats * per_repeat,
            train_steps.max(test_steps),
            workers.threads(),
            Tables {
                entries: spec
                    .known_states()
                    .zip(spec.n_actions_checked())
                    .and_then(|(s, a)| s.checked_mul(a)),
                agents: t.repeats as u64,
            },
        )
        .check("training run", ctx.force)?;
    let run = Run::open(ctx, "train", config_file)?;
    ctx.progress
        .start("train", (ref_eps + t.repeats * per_repeat) as u64);

    let (reference, reused) = run.load_or_compute("reference.json", || {
        reference_run(spec, &workers, &run, train_steps, test_steps)
    })?;
    if reused {
        run.note(&format!(
            "the reference episodes ({ref_eps}: competing approach, baseline) reused"
        ));
        ctx.progress.inc(ref_eps as u64);
    }
    let repeats: Vec<RepeatResult> = workers.run(t.repeats, |w, r| {
        let name = format!("repeat_{r:03}.json");
        let (res, reused) = run.load_or_compute(&name, || {
            train_repeat(
                spec,
                r,
                w,
                &reference.history,
                &run,
                (train_steps, test_steps),
            )
        })?;
        if reused {
            if res.repeat != r || res.test_metric.len() != t.test_episodes {
                return Err(AgentError::PartialMismatch {
                    file: name.to_string(),
                    repeat: r,
                });
            }
            run.note(&format!("repeat {r}: finished, reused"));
            ctx.progress.inc(per_repeat as u64);
        } else {
            run.remove(&format!("repeat_{r:03}.ckpt.json"))?;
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
    if let Some(out) = run.dir() {
        artifacts::write_train(out, spec, &summary, &reference, &repeats, &curves)?;
    }
    Ok(summary)
}

/// Q-learning on an environment file (`[qlearning]`, `[train]`).
pub fn run_train_env(spec: &EnvSpec, ctx: &RunContext) -> Result<TrainSummary, AgentError> {
    run_q_learning(spec, ctx, spec)
}
