//! Constant actions: the baseline (e.g. the uncontrolled feeder, k = 0) and
//! a sweep over action values with the best one re-measured on fresh
//! episodes (the minimum of noisy medians is biased low).

use std::time::Instant;

use crate::env::Trajectory;
use crate::error::AgentError;
use crate::output::EpisodeRecord;
use crate::seed::derive_seed;
use crate::spec::EnvSpec;
use crate::stats::Stats;

use super::artifacts;
use super::run::Run;
use super::runner::{constant_episode, Episode, Workers};
use super::size::Tables;
use super::{ConfigFile, KStats, RunContext, SweepSummary};

/// Seed of constant-action episode `e` (shared by baseline, sweep and
/// selection, so all constant actions are compared on the same realisations).
pub(crate) fn constant_seed(master: u64, phase: &str, e: usize) -> u64 {
    derive_seed(master, "constant", 0, phase, e as u64)
}

/// Constant-action episodes for every (action, seed) pair, in that order.
/// Each finished episode goes to the journal `name` of the run, and a
/// resume takes the finished ones from there.
pub(crate) fn constant_grid(
    workers: &Workers,
    run: &Run,
    name: &str,
    actions: &[Vec<f64>],
    steps: usize,
    seeds: &[u64],
) -> Result<Vec<Vec<Episode>>, AgentError> {
    let n = seeds.len();
    let journal = run.journal::<Episode>(name)?;
    let progress = run.ctx.progress;
    let flat = workers.run(actions.len() * n, |w, i| {
        if let Some(done) = journal.as_ref().and_then(|j| j.get(i as u64)) {
            progress.inc(1);
            return Ok(done.clone());
        }
        let (ep, _) = constant_episode(w, &actions[i / n], steps, seeds[i % n], false)?;
        if let Some(j) = &journal {
            j.record(i as u64, &ep)?;
        }
        progress.inc(1);
        Ok(ep)
    })?;
    if let Some(j) = &journal {
        j.flush()?;
    }
    let mut it = flat.into_iter();
    Ok(actions
        .iter()
        .map(|_| it.by_ref().take(n).collect())
        .collect())
}

/// One trajectory per action on `seed`, for the figures.
pub(crate) fn trajectories(
    workers: &Workers,
    actions: &[Vec<f64>],
    steps: usize,
    seeds: &[u64],
) -> Result<Vec<Trajectory>, AgentError> {
    let n = seeds.len();
    workers.run(actions.len() * n, |w, i| {
        constant_episode(w, &actions[i / n], steps, seeds[i % n], true)
            .map(|x| x.1.unwrap_or_default())
    })
}

pub(crate) fn metrics(eps: &[Episode]) -> Vec<f64> {
    eps.iter().map(|e| e.metric).collect()
}

pub(crate) fn kstats(action: &[f64], stats: Stats) -> KStats {
    KStats {
        k: action.first().copied().unwrap_or(f64::NAN),
        action: action.to_vec(),
        stats,
    }
}

/// Every action of `actions` on the same selection seeds, ranked by median.
pub(crate) struct ConstantSelection {
    pub seeds: Vec<u64>,
    pub grid: Vec<Vec<Episode>>,
    pub per_k: Vec<KStats>,
    pub best: usize,
}

/// Column value of a constant action in `episodes.csv`: its value for one
/// action variable, its index among `actions` for several.
pub(crate) fn k_column(actions: &[Vec<f64>], i: usize) -> Option<f64> {
    match actions[i].as_slice() {
        [k] => Some(*k),
        _ => Some(i as f64),
    }
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn select_constant(
    workers: &Workers,
    run: &Run,
    actions: &[Vec<f64>],
    steps: usize,
    master_seed: u64,
    episodes: usize,
    phase: &str,
    records: &mut Vec<EpisodeRecord>,
) -> Result<ConstantSelection, AgentError> {
    let seeds: Vec<u64> = (0..episodes)
        .map(|e| constant_seed(master_seed, "select", e))
        .collect();
    let grid = constant_grid(workers, run, phase, actions, steps, &seeds)?;
    let per_k: Vec<KStats> = actions
        .iter()
        .zip(&grid)
        .map(|(a, eps)| kstats(a, Stats::of(&metrics(eps))))
        .collect();
    for (i, eps) in grid.iter().enumerate() {
        records.extend(
            eps.iter()
                .enumerate()
                .map(|(e, ep)| ep.record(0, phase, e, k_column(actions, i))),
        );
    }
    let best = best_by_median(&per_k);
    Ok(ConstantSelection {
        seeds,
        grid,
        per_k,
        best,
    })
}

/// Index of the lowest median (ties: the first).
pub(crate) fn best_by_median(per_k: &[KStats]) -> usize {
    per_k
        .iter()
        .enumerate()
        .fold(None::<(usize, &KStats)>, |best, (i, s)| match best {
            Some((j, b)) if b.stats.median <= s.stats.median => Some((j, b)),
            _ => Some((i, s)),
        })
        .map_or(0, |(i, _)| i)
}

/// The sweep's candidates: `[sweep] values`, or the whole action space.
fn sweep_actions(spec: &EnvSpec) -> Vec<Vec<f64>> {
    if spec.sweep.values.is_empty() {
        spec.all_action_values()
    } else {
        spec.sweep.values.iter().map(|v| v.values()).collect()
    }
}

/// What a constant-action run measures: each of `actions` on `episodes`
/// episodes, then the best one on `evaluate_episodes` fresh ones.
pub struct ConstantRun<'a> {
    /// `baseline` or `sweep` (also the fingerprint's experiment).
    pub label: &'a str,
    pub actions: Vec<Vec<f64>>,
    pub episodes: usize,
    /// 0 = no fresh evaluation of the best action.
    pub evaluate_episodes: usize,
}

/// The constant actions of `run` on `spec`'s episodes, with `config_file`
/// as the run's `config.toml` (the environment file itself, or the settings
/// a front end translated into it).
pub fn run_constant(
    run: ConstantRun,
    spec: &EnvSpec,
    ctx: &RunContext,
    config_file: &dyn ConfigFile,
) -> Result<SweepSummary, AgentError> {
    let ConstantRun {
        label,
        ref actions,
        episodes,
        evaluate_episodes,
    } = run;
    if actions.is_empty() || episodes == 0 {
        return Err(AgentError::setting(
            "sweep",
            "need at least one k and one episode",
        ));
    }
    if let Some(a) = actions.iter().find(|a| a.len() != spec.action.len()) {
        return Err(AgentError::setting(
            format!("constant action {a:?}"),
            format!(
                "has {} values for {} action variables",
                a.len(),
                spec.action.len()
            ),
        ));
    }
    let t0 = Instant::now();
    let total = actions.len() * episodes + evaluate_episodes;
    let workers = Workers::new(ctx, spec, total)?;
    let steps = workers.facts.compiled.n_steps();
    workers
        .facts
        .size(total, steps, workers.threads(), Tables::NONE)
        .check(label, ctx.force)?;
    let run = Run::open(ctx, label, config_file)?;
    let seed = spec.seed;
    ctx.progress.start(label, total as u64);
    let phase = if label == "baseline" {
        "baseline"
    } else {
        "sweep"
    };
    let mut records: Vec<EpisodeRecord> = Vec::new();
    let ConstantSelection {
        seeds,
        grid,
        per_k,
        best,
    } = select_constant(
        &workers,
        &run,
        actions,
        steps,
        seed,
        episodes,
        phase,
        &mut records,
    )?;
    let best_action = actions[best].clone();
    let mut evaluation = None;
    let mut eval_eps = Vec::new();
    if evaluate_episodes > 0 {
        let eseeds: Vec<u64> = (0..evaluate_episodes)
            .map(|e| constant_seed(seed, "evaluate", e))
            .collect();
        eval_eps = constant_grid(
            &workers,
            &run,
            "evaluate",
            std::slice::from_ref(&best_action),
            steps,
            &eseeds,
        )?
        .remove(0);
        records.extend(
            eval_eps
                .iter()
                .enumerate()
                .map(|(e, ep)| ep.record(0, "evaluate", e, k_column(actions, best))),
        );
        evaluation = Some(kstats(&best_action, Stats::of(&metrics(&eval_eps))));
    }
    let trajs = trajectories(&workers, actions, steps, &seeds[..1])?;
    ctx.progress.finish();
    let summary = SweepSummary {
        label: label.into(),
        seed,
        model: workers.facts.model.clone(),
        reset_strategy: workers.facts.reset_strategy.clone(),
        metric_name: spec.episode.metric_name.clone(),
        per_k,
        best_k: best_action.first().copied().unwrap_or(f64::NAN),
        best_action,
        evaluation,
        episodes: records.len(),
        wall_time_s: t0.elapsed().as_secs_f64(),
    };
    if let Some(out) = run.dir() {
        artifacts::write_sweep(
            out, spec, &summary, phase, actions, &records, &grid, &eval_eps, &trajs,
        )?;
    }
    Ok(summary)
}

/// The baseline action (the uncontrolled system) on `[baseline] episodes`
/// episodes of an environment file.
pub fn run_baseline_env(spec: &EnvSpec, ctx: &RunContext) -> Result<SweepSummary, AgentError> {
    run_constant(
        ConstantRun {
            label: "baseline",
            actions: vec![spec.baseline_values()],
            episodes: spec.baseline.episodes,
            evaluate_episodes: 0,
        },
        spec,
        ctx,
        spec,
    )
}

/// Constant actions of `[sweep]` and the best one re-measured fresh.
pub fn run_sweep_env(spec: &EnvSpec, ctx: &RunContext) -> Result<SweepSummary, AgentError> {
    run_constant(
        ConstantRun {
            label: "sweep",
            actions: sweep_actions(spec),
            episodes: spec.sweep.episodes,
            evaluate_episodes: spec.sweep.evaluate_episodes,
        },
        spec,
        ctx,
        spec,
    )
}
