//! The paper's experiments: baseline (k = 0), constant-k sweep with the
//! competing approach (best constant k), and Q-learning training with
//! repeats, run in parallel with results independent of the thread count.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use tcl_model::{Backend, BackendError, Outputs};

use crate::discretize::{Binning, EdgeBins, EqualWidthBins, StateEncoder};
use crate::env::{EnvConfig, Sample, TclEnv};
use crate::error::AgentError;
use crate::output::{self, EpisodeRecord};
use crate::plot;
use crate::qlearn::{QLearner, QLearnerConfig};
use crate::seed::derive_seed;
use crate::stats::{mean_curve, moving_average, Stats};

/// Makes one backend instance; called once per parallel task.
pub type BackendFactory = dyn Fn() -> Result<Box<dyn Backend>, BackendError> + Sync;

/// Progress reporting hook (the CLI plugs a progress bar in). Counts episodes.
pub trait Progress: Sync {
    fn start(&self, label: &str, total: u64);
    fn inc(&self, n: u64);
    fn finish(&self);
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
    /// Creates the simulator (native model or FMU); one instance per task.
    pub factory: &'a BackendFactory,
    /// Worker threads of the local pool (0 = one per core).
    pub threads: usize,
    /// Where to write the outputs (`None`: compute and return only).
    pub out_dir: Option<&'a Path>,
    /// Reuse the finished parts of a training run found in `out_dir/partial/`
    /// (refused if `config.toml` differs). Baselines and sweeps are cheap and
    /// always rerun; for them `resume` only checks the config.
    pub resume: bool,
    pub progress: &'a dyn Progress,
}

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

    pub fn validate(&self) -> Result<(), AgentError> {
        self.env.validate()?;
        self.test_env().validate()?;
        self.qlearning.validate()?;
        if self.repeats == 0 || self.train_episodes == 0 || self.test_episodes == 0 {
            return Err(AgentError::InvalidConfig(
                "repeats, train_episodes and test_episodes must be >= 1".into(),
            ));
        }
        let needs_ca = self.binning.needs_history()
            && matches!(self.history, HistorySource::CompetingApproach);
        if (self.competing.enabled || needs_ca)
            && (self.competing.ks.is_empty() || self.competing.select_episodes == 0)
        {
            return Err(AgentError::InvalidConfig(
                "competing approach needs non-empty ks and select_episodes >= 1".into(),
            ));
        }
        if let HistorySource::QLearning { episodes: 0 } = self.history {
            if self.binning.needs_history() {
                return Err(AgentError::InvalidConfig(
                    "history.episodes must be >= 1".into(),
                ));
            }
        }
        Ok(())
    }
}

/// Statistics of one constant gain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KStats {
    pub k: f64,
    pub stats: Stats,
}

/// Result of a baseline or sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepSummary {
    /// `baseline` or `sweep`.
    pub label: String,
    pub seed: u64,
    pub env: EnvConfig,
    pub per_k: Vec<KStats>,
    /// Lowest median MSE among `per_k` (ties: first).
    pub best_k: f64,
    /// The best k measured on fresh episodes (unbiased estimate of its median).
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
    /// The best k on the test episodes.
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
    /// Smoothed training MSE of this repeat.
    pub curve: Vec<f64>,
    pub final_exploration_rate: f64,
}

/// Result of a training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainSummary {
    pub seed: u64,
    pub env: EnvConfig,
    /// Length of the test window when it differs from `env.length`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub test_length: Option<f64>,
    pub binning: Binning,
    pub repeats: Vec<RepeatSummary>,
    /// Test MSE pooled over all repeats (repeats x test_episodes values).
    pub test: Stats,
    /// Smoothed training curve averaged over repeats (paper's figure).
    pub training_curve: Vec<f64>,
    pub competing: Option<CompetingSummary>,
    /// k = 0 on the test episodes.
    pub baseline: Option<Stats>,
    /// Q-learning test median / competing approach test median.
    pub ratio_to_competing: Option<f64>,
    pub episodes: usize,
    pub wall_time_s: f64,
}

/// Outcome of one simulated episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Episode {
    mse: f64,
    steps: usize,
    terminated: bool,
    seed: u64,
}

impl Episode {
    fn record(&self, repeat: usize, phase: &str, episode: usize, k: Option<f64>) -> EpisodeRecord {
        EpisodeRecord {
            repeat,
            phase: phase.into(),
            episode,
            mse: self.mse,
            steps: self.steps,
            seed: self.seed,
            k,
            terminated: self.terminated,
        }
    }
}

/// Lets a task drive a backend it borrows from its worker.
struct Borrowed<'a>(&'a mut dyn Backend);

impl Backend for Borrowed<'_> {
    fn n_tcl(&self) -> usize {
        self.0.n_tcl()
    }
    fn set_parameter(&mut self, name: &str, value: f64) -> Result<(), BackendError> {
        self.0.set_parameter(name, value)
    }
    fn reset(&mut self, s: Option<u64>) -> Result<(), BackendError> {
        self.0.reset(s)
    }
    fn set_k(&mut self, k: f64) -> Result<(), BackendError> {
        self.0.set_k(k)
    }
    fn advance(&mut self, dt: f64) -> Result<(), BackendError> {
        self.0.advance(dt)
    }
    fn time(&self) -> f64 {
        self.0.time()
    }
    fn outputs(&self) -> Result<Outputs, BackendError> {
        self.0.outputs()
    }
}

fn pool(threads: usize) -> Result<rayon::ThreadPool, AgentError> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| AgentError::ThreadPool(e.to_string()))
}

/// Run `n` independent tasks on the pool, results in index order. Each rayon
/// job gets its own backend from the factory; a task's result depends only on
/// its index, never on which backend instance or thread ran it (every
/// episode starts with a full reset).
fn par_tasks<T, F>(
    pool: &rayon::ThreadPool,
    factory: &BackendFactory,
    n: usize,
    f: F,
) -> Result<Vec<T>, AgentError>
where
    T: Send,
    F: Fn(&mut dyn Backend, usize) -> Result<T, AgentError> + Sync,
{
    pool.install(|| {
        (0..n)
            .into_par_iter()
            .map_init(factory, |backend, i| match backend {
                Ok(b) => f(b.as_mut(), i),
                Err(e) => Err(AgentError::Backend(BackendError::Other(format!(
                    "could not create backend: {e}"
                )))),
            })
            .collect()
    })
}

fn constant_episode(
    backend: &mut dyn Backend,
    env_cfg: &EnvConfig,
    k: f64,
    seed: u64,
    keep: bool,
) -> Result<(Episode, Option<Vec<Sample>>), AgentError> {
    let mut env = TclEnv::new(Borrowed(backend), env_cfg.clone())?;
    env.set_training(false);
    env.reset(seed)?;
    let terminated = loop {
        let r = env.step_k(k)?;
        if r.terminated || r.truncated {
            break r.terminated;
        }
    };
    let ep = Episode {
        mse: env.mse(),
        steps: env.steps(),
        terminated,
        seed,
    };
    Ok((ep, keep.then(|| env.trajectory().to_vec())))
}

fn q_episode<B: Backend>(
    env: &mut TclEnv<B>,
    agent: &mut QLearner,
    enc: &StateEncoder,
    rng: &mut ChaCha8Rng,
    seed: u64,
    learn: bool,
) -> Result<Episode, AgentError> {
    env.set_training(learn);
    let obs = env.reset(seed)?;
    let mut s = enc.state(obs.apl, obs.rpl);
    let terminated = loop {
        let a = if learn {
            agent.act(s, rng)
        } else {
            agent.act_greedy(s, rng)
        };
        let r = env.step(a)?;
        let s_next = enc.state(r.obs.apl, r.obs.rpl);
        if learn {
            agent.learn(s, a, r.reward, s_next, r.terminated);
        }
        s = s_next;
        if r.terminated || r.truncated {
            break r.terminated;
        }
    };
    Ok(Episode {
        mse: env.mse(),
        steps: env.steps(),
        terminated,
        seed,
    })
}

/// Seed of constant-k episode `e` (shared by baseline, sweep and selection,
/// so all constant gains are compared on the same realisations).
fn constant_seed(master: u64, phase: &str, e: usize) -> u64 {
    derive_seed(master, "constant", 0, phase, e as u64)
}

/// Seed of Q-learning test episode `e`: the same test set for every repeat.
fn test_seed(master: u64, e: usize) -> u64 {
    derive_seed(master, "train", 0, "test", e as u64)
}

/// Constant-gain episodes for every (k, seed) pair, in (k, seed) order.
fn constant_grid(
    pool: &rayon::ThreadPool,
    ctx: &RunContext,
    env: &EnvConfig,
    ks: &[f64],
    seeds: &[u64],
) -> Result<Vec<Vec<Episode>>, AgentError> {
    let n = seeds.len();
    let flat = par_tasks(pool, ctx.factory, ks.len() * n, |b, i| {
        let out = constant_episode(b, env, ks[i / n], seeds[i % n], false).map(|x| x.0);
        ctx.progress.inc(1);
        out
    })?;
    let mut it = flat.into_iter();
    Ok(ks.iter().map(|_| it.by_ref().take(n).collect()).collect())
}

fn mses(eps: &[Episode]) -> Vec<f64> {
    eps.iter().map(|e| e.mse).collect()
}

/// Every gain of `ks` on the same `episodes` selection seeds, ranked by
/// median MSE; the episodes are appended to `records` under `phase`.
struct ConstantSelection {
    seeds: Vec<u64>,
    /// Episodes per k, in the order of `ks`.
    grid: Vec<Vec<Episode>>,
    per_k: Vec<KStats>,
    best_k: f64,
}

#[allow(clippy::too_many_arguments)]
fn select_constant_k(
    pool: &rayon::ThreadPool,
    ctx: &RunContext,
    env: &EnvConfig,
    ks: &[f64],
    master_seed: u64,
    episodes: usize,
    phase: &str,
    records: &mut Vec<EpisodeRecord>,
) -> Result<ConstantSelection, AgentError> {
    let seeds: Vec<u64> = (0..episodes)
        .map(|e| constant_seed(master_seed, "select", e))
        .collect();
    let grid = constant_grid(pool, ctx, env, ks, &seeds)?;
    let per_k: Vec<KStats> = ks
        .iter()
        .zip(&grid)
        .map(|(&k, eps)| KStats {
            k,
            stats: Stats::of(&mses(eps)),
        })
        .collect();
    for (&k, eps) in ks.iter().zip(&grid) {
        records.extend(
            eps.iter()
                .enumerate()
                .map(|(e, ep)| ep.record(0, phase, e, Some(k))),
        );
    }
    let best_k = best_by_median(&per_k);
    Ok(ConstantSelection {
        seeds,
        grid,
        per_k,
        best_k,
    })
}

fn best_by_median(per_k: &[KStats]) -> f64 {
    per_k
        .iter()
        .fold(None::<&KStats>, |best, s| match best {
            Some(b) if b.stats.median <= s.stats.median => Some(b),
            _ => Some(s),
        })
        .map_or(f64::NAN, |s| s.k)
}

/// Create `dir` and write `config.toml`; with `resume`, an existing config
/// must be the same.
fn prepare_dir<T: Serialize>(dir: &Path, cfg: &T, resume: bool) -> Result<(), AgentError> {
    std::fs::create_dir_all(dir).map_err(|e| AgentError::io(dir, e))?;
    let text = format!(
        "# Fully resolved configuration of this run (seed included).\n{}",
        output::to_toml(cfg)?
    );
    let path = dir.join("config.toml");
    if resume && path.exists() {
        let old = std::fs::read_to_string(&path).map_err(|e| AgentError::io(&path, e))?;
        if old != text {
            return Err(AgentError::ResumeMismatch {
                dir: dir.display().to_string(),
                reason: "config.toml differs from the current configuration".into(),
            });
        }
        return Ok(());
    }
    output::write_atomic(&path, text.as_bytes())
}

fn trajectory_csv(path: &Path, samples: &[Sample]) -> Result<(), AgentError> {
    output::write_csv(path, samples)
}

fn sweep_inner(
    label: &str,
    cfg: &SweepConfig,
    ctx: &RunContext,
    cfg_for_file: &dyn ErasedConfig,
) -> Result<SweepSummary, AgentError> {
    let SweepConfig {
        seed,
        ref ks,
        episodes,
        evaluate_episodes,
        ref env,
    } = *cfg;
    env.validate()?;
    if ks.is_empty() || episodes == 0 {
        return Err(AgentError::InvalidConfig(
            "need at least one k and one episode".into(),
        ));
    }
    let t0 = Instant::now();
    if let Some(dir) = ctx.out_dir {
        cfg_for_file.prepare(dir, ctx.resume)?;
    }
    let pool = pool(ctx.threads)?;
    let total = ks.len() * episodes + evaluate_episodes;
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
        best_k,
    } = select_constant_k(&pool, ctx, env, ks, seed, episodes, phase, &mut records)?;
    let mut evaluation = None;
    let mut eval_eps = Vec::new();
    if evaluate_episodes > 0 {
        let eseeds: Vec<u64> = (0..evaluate_episodes)
            .map(|e| constant_seed(seed, "evaluate", e))
            .collect();
        eval_eps = constant_grid(&pool, ctx, env, &[best_k], &eseeds)?.remove(0);
        records.extend(
            eval_eps
                .iter()
                .enumerate()
                .map(|(e, ep)| ep.record(0, "evaluate", e, Some(best_k))),
        );
        evaluation = Some(KStats {
            k: best_k,
            stats: Stats::of(&mses(&eval_eps)),
        });
    }
    // One trajectory per k on the first episode seed, for inspection.
    let trajs = par_tasks(&pool, ctx.factory, ks.len(), |b, i| {
        constant_episode(b, env, ks[i], seeds[0], true).map(|x| x.1.unwrap_or_default())
    })?;
    ctx.progress.finish();
    let summary = SweepSummary {
        label: label.into(),
        seed,
        env: env.clone(),
        per_k,
        best_k,
        evaluation,
        episodes: records.len(),
        wall_time_s: t0.elapsed().as_secs_f64(),
    };
    if let Some(dir) = ctx.out_dir {
        output::write_csv(&dir.join("episodes.csv"), &records)?;
        for (k, t) in ks.iter().zip(&trajs) {
            trajectory_csv(&dir.join(format!("trajectory_{phase}_k{k}.csv")), t)?;
        }
        let mut groups: Vec<(String, Vec<f64>)> = ks
            .iter()
            .zip(&grid)
            .map(|(k, eps)| (format!("k = {k}"), mses(eps)))
            .collect();
        if !eval_eps.is_empty() {
            groups.push((format!("k = {best_k} (fresh)"), mses(&eval_eps)));
        }
        plot::boxplot(
            &dir.join("mse_by_k"),
            &format!("{label}: episode MSE per constant k"),
            &groups,
        )?;
        let panels: Vec<(String, &[Sample])> = ks
            .iter()
            .zip(&trajs)
            .take(4)
            .map(|(k, t)| (format!("k = {k}"), t.as_slice()))
            .collect();
        plot::behaviour(&dir.join("behaviour"), &panels)?;
        output::write_json(&dir.join("summary.json"), &summary)?;
    }
    Ok(summary)
}

/// Lets `sweep_inner` write whichever config it was called with.
trait ErasedConfig {
    fn prepare(&self, dir: &Path, resume: bool) -> Result<(), AgentError>;
}
impl<T: Serialize> ErasedConfig for T {
    fn prepare(&self, dir: &Path, resume: bool) -> Result<(), AgentError> {
        prepare_dir(dir, self, resume)
    }
}

/// The uncontrolled system (paper's "baseline"): k = 0 on `episodes` episodes.
pub fn run_baseline(cfg: &BaselineConfig, ctx: &RunContext) -> Result<SweepSummary, AgentError> {
    let as_sweep = SweepConfig {
        seed: cfg.seed,
        ks: vec![0.0],
        episodes: cfg.episodes,
        evaluate_episodes: 0,
        env: cfg.env.clone(),
    };
    sweep_inner("baseline", &as_sweep, ctx, cfg)
}

/// Constant-k sweep and the competing approach (best k, re-measured fresh).
pub fn run_sweep(cfg: &SweepConfig, ctx: &RunContext) -> Result<SweepSummary, AgentError> {
    sweep_inner("sweep", cfg, ctx, cfg)
}

/// What a finished repeat leaves in `partial/` (enough to resume and to
/// write every output).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct RepeatResult {
    repeat: usize,
    agent_seed: u64,
    records: Vec<EpisodeRecord>,
    train_mse: Vec<f64>,
    test_mse: Vec<f64>,
    rpl_levels: Vec<f64>,
    apl_edges: Vec<Vec<f64>>,
    agent: QLearner,
    first_train: Vec<Sample>,
    first_test: Vec<Sample>,
}

/// Reference measurements shared by all repeats (competing approach,
/// baseline, CA historical data).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Reference {
    records: Vec<EpisodeRecord>,
    competing: Option<CompetingSummary>,
    competing_test_mse: Vec<f64>,
    baseline_test_mse: Option<Vec<f64>>,
    /// APL samples of the best k's selection episodes.
    history: Vec<f64>,
    /// k = 0 on test episode 0 (the "before" of the behaviour figure).
    baseline_trajectory: Vec<Sample>,
    /// Best constant k on test episode 0.
    competing_trajectory: Vec<Sample>,
}

fn reference_run(
    cfg: &TrainConfig,
    pool: &rayon::ThreadPool,
    ctx: &RunContext,
) -> Result<Reference, AgentError> {
    let needs_ca =
        cfg.binning.needs_history() && matches!(cfg.history, HistorySource::CompetingApproach);
    let test_env = cfg.test_env();
    let tseeds: Vec<u64> = (0..cfg.test_episodes)
        .map(|e| test_seed(cfg.seed, e))
        .collect();
    let mut records = Vec::new();
    let mut competing = None;
    let mut competing_test_mse = Vec::new();
    let mut history = Vec::new();
    let mut competing_trajectory = Vec::new();
    if cfg.competing.enabled || needs_ca {
        let ks = &cfg.competing.ks;
        let ConstantSelection {
            seeds: sseeds,
            per_k,
            best_k,
            ..
        } = select_constant_k(
            pool,
            ctx,
            &cfg.env,
            ks,
            cfg.seed,
            cfg.competing.select_episodes,
            "select",
            &mut records,
        )?;
        if needs_ca {
            let trajs = par_tasks(pool, ctx.factory, sseeds.len(), |b, i| {
                constant_episode(b, &cfg.env, best_k, sseeds[i], true)
                    .map(|x| x.1.unwrap_or_default())
            })?;
            history = trajs.iter().flatten().map(|s| s.apl).collect();
        }
        if cfg.competing.enabled {
            let eps = constant_grid(pool, ctx, &test_env, &[best_k], &tseeds)?.remove(0);
            records.extend(
                eps.iter()
                    .enumerate()
                    .map(|(e, ep)| ep.record(0, "evaluate", e, Some(best_k))),
            );
            competing_test_mse = mses(&eps);
            competing = Some(CompetingSummary {
                per_k,
                best_k,
                test: Stats::of(&competing_test_mse),
            });
            competing_trajectory = par_tasks(pool, ctx.factory, 1, |b, _| {
                constant_episode(b, &test_env, best_k, tseeds[0], true)
                    .map(|x| x.1.unwrap_or_default())
            })?
            .remove(0);
        }
    }
    let mut baseline_test_mse = None;
    let mut baseline_trajectory = Vec::new();
    if cfg.baseline {
        let eps = constant_grid(pool, ctx, &test_env, &[0.0], &tseeds)?.remove(0);
        records.extend(
            eps.iter()
                .enumerate()
                .map(|(e, ep)| ep.record(0, "baseline", e, Some(0.0))),
        );
        baseline_test_mse = Some(mses(&eps));
    }
    if cfg.baseline || cfg.competing.enabled {
        baseline_trajectory = par_tasks(pool, ctx.factory, 1, |b, _| {
            constant_episode(b, &test_env, 0.0, tseeds[0], true).map(|x| x.1.unwrap_or_default())
        })?
        .remove(0);
    }
    Ok(Reference {
        records,
        competing,
        competing_test_mse,
        baseline_test_mse,
        history,
        baseline_trajectory,
        competing_trajectory,
    })
}

fn train_repeat(
    cfg: &TrainConfig,
    r: usize,
    backend: &mut dyn Backend,
    ca_history: &[f64],
    progress: &dyn Progress,
) -> Result<RepeatResult, AgentError> {
    let agent_seed = derive_seed(cfg.seed, "train", r as u64, "agent", 0);
    let mut rng = ChaCha8Rng::seed_from_u64(agent_seed);
    let mut env = TclEnv::new(Borrowed(&mut *backend), cfg.env.clone())?;
    let levels = cfg.env.rpl.levels();
    let n_actions = env.n_actions();
    let mut records = Vec::new();
    let mut first_train = Vec::new();
    let mut first_test = Vec::new();

    let qlhd_history;
    let history: &[f64] = match cfg.history {
        HistorySource::QLearning { episodes } if cfg.binning.needs_history() => {
            let enc = StateEncoder::build(
                &Binning::EqualWidth(EqualWidthBins::default()),
                &levels,
                &[],
            )?;
            let mut agent = QLearner::new(enc.n_states(), n_actions, cfg.qlearning.clone());
            let mut apl = Vec::new();
            for e in 0..episodes {
                let seed = derive_seed(cfg.seed, "train", r as u64, "history", e as u64);
                let ep = q_episode(&mut env, &mut agent, &enc, &mut rng, seed, true)?;
                apl.extend(env.trajectory().iter().map(|s| s.apl));
                records.push(ep.record(r, "history", e, None));
                progress.inc(1);
            }
            qlhd_history = apl;
            &qlhd_history
        }
        _ => ca_history,
    };
    let enc = StateEncoder::build(&cfg.binning, &levels, history)?;
    let mut agent = QLearner::new(enc.n_states(), n_actions, cfg.qlearning.clone());
    let mut train_mse = Vec::with_capacity(cfg.train_episodes);
    for e in 0..cfg.train_episodes {
        let seed = derive_seed(cfg.seed, "train", r as u64, "train", e as u64);
        let ep = q_episode(&mut env, &mut agent, &enc, &mut rng, seed, true)?;
        if e == 0 {
            first_train = env.trajectory().to_vec();
        }
        train_mse.push(ep.mse);
        records.push(ep.record(r, "train", e, None));
        progress.inc(1);
    }
    let mut test_mse = Vec::with_capacity(cfg.test_episodes);
    if cfg.test_length.is_some() {
        drop(env);
        env = TclEnv::new(Borrowed(backend), cfg.test_env())?;
    }
    for e in 0..cfg.test_episodes {
        let ep = q_episode(
            &mut env,
            &mut agent,
            &enc,
            &mut rng,
            test_seed(cfg.seed, e),
            false,
        )?;
        if e == 0 {
            first_test = env.trajectory().to_vec();
        }
        test_mse.push(ep.mse);
        records.push(ep.record(r, "test", e, None));
        progress.inc(1);
    }
    Ok(RepeatResult {
        repeat: r,
        agent_seed,
        records,
        train_mse,
        test_mse,
        rpl_levels: enc.rpl_levels().to_vec(),
        apl_edges: enc
            .apl_discretizers()
            .iter()
            .map(|d| crate::discretize::Discretizer::edges(d).to_vec())
            .collect(),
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

fn qtable_csv(path: &Path, res: &RepeatResult, actions: &[f64]) -> Result<(), AgentError> {
    let apl = res
        .apl_edges
        .iter()
        .map(|e| EdgeBins::new(e.clone()))
        .collect::<Result<Vec<_>, _>>()?;
    let enc = StateEncoder::new(res.rpl_levels.clone(), apl)?;
    let mut header: Vec<String> = ["state", "rpl", "apl_lo", "apl_hi"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    header.extend(actions.iter().map(|k| format!("q_k{k}")));
    header.extend(actions.iter().map(|k| format!("visits_k{k}")));
    let rows: Vec<Vec<String>> = (0..res.agent.n_states())
        .map(|s| {
            let (rpl, lo, hi) = enc.describe(s);
            let mut row = vec![
                s.to_string(),
                rpl.to_string(),
                lo.to_string(),
                hi.to_string(),
            ];
            row.extend(res.agent.row(s).iter().map(f64::to_string));
            row.extend(res.agent.visits(s).iter().map(u64::to_string));
            row
        })
        .collect();
    output::write_csv_records(path, &header, &rows)
}

/// Q-learning training: `repeats` independent agents in parallel, each
/// `train_episodes` learning episodes then `test_episodes` greedy ones; plus,
/// when configured, the competing approach and the baseline on the same test
/// episodes.
pub fn run_train(cfg: &TrainConfig, ctx: &RunContext) -> Result<TrainSummary, AgentError> {
    cfg.validate()?;
    let t0 = Instant::now();
    if let Some(dir) = ctx.out_dir {
        prepare_dir(dir, cfg, ctx.resume)?;
        let p = dir.join("partial");
        std::fs::create_dir_all(&p).map_err(|e| AgentError::io(&p, e))?;
    }
    let pool = pool(ctx.threads)?;
    let history_eps = match cfg.history {
        HistorySource::QLearning { episodes } if cfg.binning.needs_history() => episodes,
        _ => 0,
    };
    let needs_ca =
        cfg.binning.needs_history() && matches!(cfg.history, HistorySource::CompetingApproach);
    let ref_eps = if cfg.competing.enabled || needs_ca {
        cfg.competing.ks.len() * cfg.competing.select_episodes
    } else {
        0
    } + if cfg.competing.enabled {
        cfg.test_episodes
    } else {
        0
    } + if cfg.baseline { cfg.test_episodes } else { 0 };
    let per_repeat = history_eps + cfg.train_episodes + cfg.test_episodes;
    ctx.progress
        .start("train", (ref_eps + cfg.repeats * per_repeat) as u64);

    let (reference, reused) =
        load_or_compute(ctx, "reference.json", || reference_run(cfg, &pool, ctx))?;
    if reused {
        ctx.progress.inc(ref_eps as u64);
    }
    let repeats: Vec<RepeatResult> = par_tasks(&pool, ctx.factory, cfg.repeats, |b, r| {
        let (res, reused) = load_or_compute(ctx, &format!("repeat_{r:03}.json"), || {
            train_repeat(cfg, r, b, &reference.history, ctx.progress)
        })?;
        if reused {
            if res.repeat != r || res.test_mse.len() != cfg.test_episodes {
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

    let w = cfg.smoothing_window;
    let curves: Vec<Vec<f64>> = repeats
        .iter()
        .map(|r| moving_average(&r.train_mse, w))
        .collect();
    let pooled: Vec<f64> = repeats
        .iter()
        .flat_map(|r| r.test_mse.iter().copied())
        .collect();
    let test = Stats::of(&pooled);
    let ratio = reference
        .competing
        .as_ref()
        .map(|c| test.median / c.test.median);
    let summary = TrainSummary {
        seed: cfg.seed,
        env: cfg.env.clone(),
        test_length: cfg.test_length,
        binning: cfg.binning.clone(),
        repeats: repeats
            .iter()
            .zip(&curves)
            .map(|(r, c)| RepeatSummary {
                repeat: r.repeat,
                agent_seed: r.agent_seed,
                n_states: r.agent.n_states(),
                train: Stats::of(&r.train_mse),
                test: Stats::of(&r.test_mse),
                curve: c.clone(),
                final_exploration_rate: r.agent.epsilon(),
            })
            .collect(),
        test,
        training_curve: mean_curve(&curves),
        competing: reference.competing.clone(),
        baseline: reference.baseline_test_mse.as_deref().map(Stats::of),
        ratio_to_competing: ratio,
        episodes: reference.records.len() + repeats.iter().map(|r| r.records.len()).sum::<usize>(),
        wall_time_s: t0.elapsed().as_secs_f64(),
    };
    if let Some(dir) = ctx.out_dir {
        write_train_outputs(dir, cfg, &summary, &reference, &repeats, &curves)?;
    }
    Ok(summary)
}

fn write_train_outputs(
    dir: &Path,
    cfg: &TrainConfig,
    summary: &TrainSummary,
    reference: &Reference,
    repeats: &[RepeatResult],
    curves: &[Vec<f64>],
) -> Result<(), AgentError> {
    let mut records = reference.records.clone();
    for r in repeats {
        records.extend(r.records.iter().cloned());
    }
    output::write_csv(&dir.join("episodes.csv"), &records)?;
    for r in repeats {
        qtable_csv(
            &dir.join(format!("qtable_r{}.csv", r.repeat)),
            r,
            &cfg.env.actions,
        )?;
    }
    let r0 = &repeats[0];
    trajectory_csv(&dir.join("trajectory_test_r0.csv"), &r0.first_test)?;
    trajectory_csv(&dir.join("trajectory_untrained_r0.csv"), &r0.first_train)?;
    if !reference.baseline_trajectory.is_empty() {
        trajectory_csv(
            &dir.join("trajectory_baseline.csv"),
            &reference.baseline_trajectory,
        )?;
    }
    if !reference.competing_trajectory.is_empty() {
        trajectory_csv(
            &dir.join("trajectory_competing.csv"),
            &reference.competing_trajectory,
        )?;
    }
    // Training curve: the average and each repeat.
    let w = cfg.smoothing_window.max(1);
    let offset = if r0.train_mse.len() >= w {
        w
    } else {
        r0.train_mse.len()
    };
    let xy = |c: &[f64]| -> Vec<(f64, f64)> {
        c.iter()
            .enumerate()
            .map(|(i, &y)| ((i + offset) as f64, y))
            .collect()
    };
    let mut series: Vec<(String, Vec<(f64, f64)>)> =
        vec![("mean over repeats".into(), xy(&summary.training_curve))];
    for (i, c) in curves.iter().enumerate() {
        series.push((format!("repeat {i}"), xy(c)));
    }
    let mut hlines = Vec::new();
    if let Some(c) = &summary.competing {
        hlines.push((
            format!("best constant k = {} (test median)", c.best_k),
            c.test.median,
        ));
    }
    if let Some(b) = &summary.baseline {
        hlines.push(("no control (test median)".to_string(), b.median));
    }
    plot::lines(
        &dir.join("training_curve"),
        &format!("Training: episode MSE, moving average of {w}"),
        "training episode",
        "MSE",
        &series,
        &hlines,
    )?;
    // System behaviour before and after training, same test episode.
    let mut panels: Vec<(String, &[Sample])> = Vec::new();
    if !reference.baseline_trajectory.is_empty() {
        panels.push((
            "no control (k = 0), test episode 0".into(),
            &reference.baseline_trajectory,
        ));
    }
    panels.push((
        "untrained agent (training episode 0, repeat 0)".into(),
        &r0.first_train,
    ));
    panels.push((
        "trained agent (test episode 0, repeat 0)".into(),
        &r0.first_test,
    ));
    plot::behaviour(&dir.join("behaviour"), &panels)?;
    // Box plot of test MSE.
    let mut groups = vec![(
        "Q-learning".to_string(),
        repeats
            .iter()
            .flat_map(|r| r.test_mse.iter().copied())
            .collect::<Vec<_>>(),
    )];
    if let Some(c) = &summary.competing {
        groups.push((
            format!("best constant k = {}", c.best_k),
            reference.competing_test_mse.clone(),
        ));
    }
    if let Some(b) = &reference.baseline_test_mse {
        groups.push(("no control".into(), b.clone()));
    }
    plot::boxplot(&dir.join("test_mse_boxplot"), "Test episodes: MSE", &groups)?;
    output::write_json(&dir.join("summary.json"), summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::mock::ToyBackend;

    fn toy_factory() -> Result<Box<dyn Backend>, BackendError> {
        Ok(Box::new(ToyBackend::default()))
    }

    fn small_train() -> TrainConfig {
        TrainConfig {
            repeats: 3,
            train_episodes: 6,
            test_episodes: 4,
            smoothing_window: 3,
            env: EnvConfig {
                length: 30.0,
                ..EnvConfig::default()
            },
            competing: CompetingConfig {
                ks: vec![0.5, 7.0],
                select_episodes: 3,
                ..CompetingConfig::default()
            },
            ..TrainConfig::default()
        }
    }

    fn ctx<'a>(dir: Option<&'a Path>, threads: usize, resume: bool) -> RunContext<'a> {
        RunContext {
            factory: &toy_factory,
            threads,
            out_dir: dir,
            resume,
            progress: &NoProgress,
        }
    }

    #[test]
    fn episodes_csv_is_bit_identical_for_one_and_two_threads() {
        let a = tempfile::tempdir().unwrap();
        let b = tempfile::tempdir().unwrap();
        let cfg = small_train();
        let s1 = run_train(&cfg, &ctx(Some(a.path()), 1, false)).unwrap();
        let s2 = run_train(&cfg, &ctx(Some(b.path()), 2, false)).unwrap();
        for f in ["episodes.csv", "qtable_r2.csv", "trajectory_test_r0.csv"] {
            let x = std::fs::read(a.path().join(f)).unwrap();
            let y = std::fs::read(b.path().join(f)).unwrap();
            assert!(x == y, "{f} differs between 1 and 2 threads");
        }
        assert_eq!(s1.test, s2.test);
        assert_eq!(s1.training_curve, s2.training_curve);
        let recs: Vec<EpisodeRecord> = output::read_csv(&a.path().join("episodes.csv")).unwrap();
        // 2 ks x 3 select + 4 evaluate + 4 baseline + 3 x (6 + 4).
        assert_eq!(recs.len(), 6 + 4 + 4 + 30);
        let seeds: std::collections::BTreeSet<u64> = recs
            .iter()
            .filter(|r| r.phase == "train")
            .map(|r| r.seed)
            .collect();
        assert_eq!(seeds.len(), 18, "every training episode has its own seed");
        // The test set is the same for every repeat and for the competing approach.
        let t: Vec<u64> = recs
            .iter()
            .filter(|r| r.phase == "test" && r.repeat == 1)
            .map(|r| r.seed)
            .collect();
        let ev: Vec<u64> = recs
            .iter()
            .filter(|r| r.phase == "evaluate")
            .map(|r| r.seed)
            .collect();
        assert_eq!(t, ev);
        let sel: Vec<u64> = recs
            .iter()
            .filter(|r| r.phase == "select")
            .map(|r| r.seed)
            .collect();
        assert!(
            sel.iter().all(|s| !ev.contains(s)),
            "selection and evaluation seeds must differ"
        );
        for f in [
            "config.toml",
            "summary.json",
            "training_curve.svg",
            "training_curve.png",
            "behaviour.png",
            "test_mse_boxplot.svg",
            "qtable_r0.csv",
        ] {
            assert!(a.path().join(f).exists(), "{f} missing");
        }
        // A different master seed changes the episodes.
        let other = TrainConfig { seed: 1, ..cfg };
        let s3 = run_train(&other, &ctx(None, 2, false)).unwrap();
        assert_ne!(s3.test, s1.test);
    }

    #[test]
    fn resume_skips_finished_repeats_and_gives_the_same_result() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = small_train();
        let full = run_train(&cfg, &ctx(Some(dir.path()), 2, false)).unwrap();
        let csv = std::fs::read(dir.path().join("episodes.csv")).unwrap();
        // Simulate an interrupted run: outputs gone, repeat 2 unfinished, and
        // repeat 1's stored result marked so we can tell it was reused.
        std::fs::remove_file(dir.path().join("summary.json")).unwrap();
        std::fs::remove_file(dir.path().join("episodes.csv")).unwrap();
        std::fs::remove_file(dir.path().join("partial/repeat_002.json")).unwrap();
        let p1 = dir.path().join("partial/repeat_001.json");
        let mut r1: RepeatResult = output::read_json(&p1).unwrap();
        r1.test_mse[0] = 42.0;
        output::write_json(&p1, &r1).unwrap();

        let resumed = run_train(&cfg, &ctx(Some(dir.path()), 2, true)).unwrap();
        assert_eq!(
            resumed.repeats[1].test.max, 42.0,
            "repeat 1 must be reused, not rerun"
        );
        assert_eq!(
            resumed.repeats[2], full.repeats[2],
            "repeat 2 recomputed identically"
        );
        assert_eq!(resumed.repeats[0], full.repeats[0]);
        assert!(dir.path().join("partial/repeat_002.json").exists());
        assert_eq!(std::fs::read(dir.path().join("episodes.csv")).unwrap(), csv);

        // Resuming with another configuration is refused.
        let other = TrainConfig { seed: 5, ..cfg };
        let e = run_train(&other, &ctx(Some(dir.path()), 1, true)).unwrap_err();
        assert!(matches!(e, AgentError::ResumeMismatch { .. }), "{e}");
    }

    #[test]
    fn sweep_selects_best_median_and_reevaluates_on_fresh_episodes() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = SweepConfig {
            ks: vec![0.1, 1.0, 7.0],
            episodes: 4,
            evaluate_episodes: 3,
            env: EnvConfig {
                length: 20.0,
                ..EnvConfig::default()
            },
            ..SweepConfig::default()
        };
        let s = run_sweep(&cfg, &ctx(Some(dir.path()), 2, false)).unwrap();
        let best = s
            .per_k
            .iter()
            .min_by(|a, b| a.stats.median.total_cmp(&b.stats.median))
            .unwrap();
        assert_eq!(s.best_k, best.k);
        let ev = s.evaluation.as_ref().unwrap();
        assert_eq!(ev.stats.n, 3);
        assert_ne!(ev.stats.median, best.stats.median);
        let recs: Vec<EpisodeRecord> = output::read_csv(&dir.path().join("episodes.csv")).unwrap();
        assert_eq!(recs.len(), 12 + 3);
        assert!(dir.path().join("mse_by_k.png").exists());
        let b = run_baseline(
            &BaselineConfig {
                episodes: 4,
                env: cfg.env.clone(),
                ..BaselineConfig::default()
            },
            &ctx(None, 1, false),
        )
        .unwrap();
        assert_eq!(b.per_k.len(), 1);
        assert_eq!(b.best_k, 0.0);
    }

    #[test]
    fn test_length_lengthens_test_episodes_but_not_training_or_selection() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = TrainConfig {
            test_length: Some(50.0),
            repeats: 2,
            ..small_train()
        };
        let s = run_train(&cfg, &ctx(Some(dir.path()), 2, false)).unwrap();
        assert_eq!(s.test_length, Some(50.0));
        let recs: Vec<EpisodeRecord> = output::read_csv(&dir.path().join("episodes.csv")).unwrap();
        for r in &recs {
            let want = match r.phase.as_str() {
                "train" | "select" => 30,
                "test" | "evaluate" | "baseline" => 50,
                p => panic!("unexpected phase {p}"),
            };
            assert_eq!(r.steps, want, "{r:?}");
        }
        // Training is unchanged by the longer test window.
        let same = run_train(&small_train(), &ctx(None, 1, false)).unwrap();
        assert_eq!(s.repeats[1].curve, same.repeats[1].curve);
        assert_eq!(
            s.competing.as_ref().unwrap().per_k,
            same.competing.as_ref().unwrap().per_k
        );
        // A test window that is not a whole number of steps is rejected.
        let bad = TrainConfig {
            test_length: Some(50.5),
            ..small_train()
        };
        assert!(run_train(&bad, &ctx(None, 1, false)).is_err());
        // Without the override the config file does not mention it.
        let text = output::to_toml(&small_train()).unwrap();
        assert!(!text.contains("test_length"));
    }

    #[test]
    fn data_driven_binnings_build_from_both_history_sources() {
        for (binning, history) in [
            (Binning::FreedmanDiaconis, HistorySource::CompetingApproach),
            (
                Binning::Quantile(Default::default()),
                HistorySource::QLearning { episodes: 2 },
            ),
            (
                Binning::ReferenceEdge(Default::default()),
                HistorySource::CompetingApproach,
            ),
        ] {
            let cfg = TrainConfig {
                binning: binning.clone(),
                history,
                repeats: 1,
                ..small_train()
            };
            let s = run_train(&cfg, &ctx(None, 1, false)).unwrap();
            assert!(s.repeats[0].n_states >= 2, "{binning:?}");
        }
    }

    #[test]
    fn configs_round_trip_through_toml_with_defaults_filled_in() {
        let cfg = TrainConfig {
            binning: Binning::ReferenceEdge(Default::default()),
            history: HistorySource::QLearning { episodes: 32 },
            ..TrainConfig::default()
        };
        let text = output::to_toml(&cfg).unwrap();
        let back: TrainConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, cfg);
        let partial: TrainConfig = toml::from_str("seed = 3\n[env]\ndt = 5.0\n").unwrap();
        assert_eq!(partial.seed, 3);
        assert_eq!(partial.env.dt, 5.0);
        assert_eq!(partial.repeats, 5);
        assert!(
            toml::from_str::<TrainConfig>("sed = 3\n").is_err(),
            "typos are rejected"
        );
        let s: SweepConfig =
            toml::from_str(&output::to_toml(&SweepConfig::default()).unwrap()).unwrap();
        assert_eq!(s, SweepConfig::default());
    }

    #[derive(Default)]
    struct Counting {
        total: std::sync::atomic::AtomicU64,
        done: std::sync::atomic::AtomicU64,
    }
    impl Progress for Counting {
        fn start(&self, _label: &str, total: u64) {
            self.total
                .fetch_add(total, std::sync::atomic::Ordering::SeqCst);
        }
        fn inc(&self, n: u64) {
            self.done.fetch_add(n, std::sync::atomic::Ordering::SeqCst);
        }
        fn finish(&self) {}
    }

    #[test]
    fn progress_counts_every_episode_once() {
        let p = Counting::default();
        let cfg = TrainConfig {
            binning: Binning::Quantile(Default::default()),
            history: HistorySource::QLearning { episodes: 2 },
            ..small_train()
        };
        let c = RunContext {
            progress: &p,
            ..ctx(None, 2, false)
        };
        let s = run_train(&cfg, &c).unwrap();
        let total = p.total.load(std::sync::atomic::Ordering::SeqCst);
        assert_eq!(total, p.done.load(std::sync::atomic::Ordering::SeqCst));
        assert_eq!(total, s.episodes as u64);
    }

    #[test]
    fn backend_factory_failure_is_reported() {
        let failing = || -> Result<Box<dyn Backend>, BackendError> {
            Err(BackendError::Other("no FMU".into()))
        };
        let c = RunContext {
            factory: &failing,
            threads: 1,
            out_dir: None,
            resume: false,
            progress: &NoProgress,
        };
        let e = run_baseline(&BaselineConfig::default(), &c).unwrap_err();
        assert!(e.to_string().contains("no FMU"), "{e}");
    }
}
