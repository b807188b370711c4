//! Workers (one simulator and compiled environment each) and single
//! episodes. A task's result depends only on its index, never on which
//! worker or thread ran it: every episode starts with a full reset.

use std::sync::Mutex;

use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use simulator::{SimError, Simulator};

use crate::discretize::StateEncoder;
use crate::env::{Compiled, Env, Trajectory};
use crate::error::AgentError;
use crate::output::EpisodeRecord;
use crate::qlearn::QLearner;
use crate::spec::EnvSpec;

use super::size::{RunSize, Tables};
use super::{RunContext, SimulatorFactory};

/// What every task drives: an environment over a simulator of its own.
pub type Worker = Env<Box<dyn Simulator>>;

/// Outcome of one simulated episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    pub metric: f64,
    pub steps: usize,
    pub terminated: bool,
    pub seed: u64,
}

impl Episode {
    pub fn record(
        &self,
        repeat: usize,
        phase: &str,
        episode: usize,
        k: Option<f64>,
    ) -> EpisodeRecord {
        EpisodeRecord {
            repeat,
            phase: phase.into(),
            episode,
            mse: self.metric,
            steps: self.steps,
            seed: self.seed,
            k,
            terminated: self.terminated,
        }
    }
}

/// Facts of the model found while setting the workers up.
#[derive(Debug, Clone)]
pub struct ModelFacts {
    pub model: String,
    pub reset_strategy: String,
    pub compiled: Compiled,
}

impl ModelFacts {
    /// The size of a run of `episodes` episodes of up to `steps` steps on
    /// `threads` workers, with the Q tables `tables`.
    pub(crate) fn size(
        &self,
        episodes: usize,
        steps: usize,
        threads: usize,
        tables: Tables,
    ) -> RunSize {
        RunSize {
            episodes: episodes as u64,
            steps_per_episode: (steps as u64).saturating_add(self.compiled.warmup_steps() as u64),
            values_per_step: self.compiled.columns().len() as u64,
            threads: threads as u64,
            tables,
        }
    }
}

fn make_worker(factory: &SimulatorFactory, spec: &EnvSpec) -> Result<Worker, AgentError> {
    let sim = factory().map_err(|e| {
        SimError::Other(format!(
            "could not create the simulator: {}",
            error_text::chain(&e)
        ))
    })?;
    Env::from_spec(sim, spec)
}

/// A worker that could not be made, for each task it would have run (the
/// error itself stays with the thread that made it).
fn worker_failed(e: &AgentError) -> AgentError {
    let text = match e {
        AgentError::Simulator(s) => error_text::chain(s),
        other => error_text::chain(other),
    };
    AgentError::Simulator(SimError::Other(text))
}

/// The workers of one experiment. With one thread every task runs on the
/// same instance, in index order (the only way for a model that allows one
/// instance per process: `--threads 0` then means 1, and a larger explicit
/// count is refused).
pub struct Workers<'a> {
    factory: &'a SimulatorFactory,
    spec: EnvSpec,
    pool: Option<rayon::ThreadPool>,
    sequential: Option<Mutex<Worker>>,
    pub facts: ModelFacts,
    threads: usize,
}

impl<'a> Workers<'a> {
    /// Workers for tasks of which at most `max_tasks` can run at once (the
    /// thread count is clamped to it and to the cores, with a note).
    pub fn new(
        ctx: &RunContext<'a>,
        spec: &EnvSpec,
        max_tasks: usize,
    ) -> Result<Workers<'a>, AgentError> {
        let probe = make_worker(ctx.factory, spec)?;
        let caps = probe.simulator().capabilities();
        let facts = ModelFacts {
            model: probe.simulator().model_name().to_string(),
            reset_strategy: probe.reset_strategy().to_string(),
            compiled: probe.compiled().clone(),
        };
        let (threads, note) = if caps.one_instance_per_process && ctx.threads == 0 {
            (
                1,
                (super::size::cores() > 1 && max_tasks > 1).then(|| {
                    format!(
                        "{} declares canBeInstantiatedOnlyOncePerProcess: running on one \
                         thread (results do not depend on it; --isolate runs instances in \
                         processes of their own)",
                        facts.model
                    )
                }),
            )
        } else {
            super::size::effective_threads(ctx.threads, max_tasks, super::size::cores())
        };
        if let Some(n) = note {
            ctx.progress.note(&n);
        }
        if caps.one_instance_per_process && threads != 1 {
            return Err(AgentError::OneInstancePerProcess {
                model: facts.model.clone(),
            });
        }
        let (pool, sequential) = if threads == 1 {
            (None, Some(Mutex::new(probe)))
        } else {
            drop(probe);
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .map_err(AgentError::ThreadPool)?;
            (Some(pool), None)
        };
        Ok(Workers {
            factory: ctx.factory,
            spec: spec.clone(),
            pool,
            sequential,
            facts,
            threads,
        })
    }

    /// Threads in use (after clamping).
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Run `n` tasks, results in index order.
    pub fn run<T, F>(&self, n: usize, f: F) -> Result<Vec<T>, AgentError>
    where
        T: Send,
        F: Fn(&mut Worker, usize) -> Result<T, AgentError> + Sync,
    {
        if let Some(w) = &self.sequential {
            let mut w = w.lock().map_err(|_| AgentError::WorkerPoisoned)?;
            return (0..n).map(|i| f(&mut w, i)).collect();
        }
        let pool = self.pool.as_ref().expect("a pool when not sequential");
        pool.install(|| {
            (0..n)
                .into_par_iter()
                .map_init(
                    || make_worker(self.factory, &self.spec),
                    |w, i| match w {
                        Ok(w) => f(w, i),
                        Err(e) => Err(worker_failed(e)),
                    },
                )
                .collect()
        })
    }
}

/// One episode with constant action values (`steps` long, evaluation mode).
pub fn constant_episode(
    env: &mut Worker,
    values: &[f64],
    steps: usize,
    seed: u64,
    keep: bool,
) -> Result<(Episode, Option<Trajectory>), AgentError> {
    env.set_training(false);
    env.set_rewards(false);
    env.set_steps(steps);
    env.reset(seed)?;
    let terminated = loop {
        let r = env.step_values(values)?;
        if r.terminated || r.truncated {
            break r.terminated;
        }
    };
    let ep = Episode {
        metric: episode_metric(env)?,
        steps: env.steps(),
        terminated,
        seed,
    };
    Ok((ep, keep.then(|| env.trajectory().clone())))
}

/// One Q-learning episode: epsilon-greedy and learning, or greedy.
pub fn q_episode<S: Simulator>(
    env: &mut Env<S>,
    agent: &mut QLearner,
    enc: &StateEncoder,
    rng: &mut ChaCha8Rng,
    seed: u64,
    learn: bool,
) -> Result<Episode, AgentError> {
    env.set_training(learn);
    env.set_rewards(learn);
    env.reset(seed)?;
    let mut s = enc.state(env.values());
    let terminated = loop {
        let a = if learn {
            agent.act(s, rng)
        } else {
            agent.act_greedy(s, rng)
        };
        let r = env.step(a)?;
        let s_next = enc.state(env.values());
        if learn {
            agent.learn(s, a, r.reward, s_next, r.terminated);
        }
        s = s_next;
        if r.terminated || r.truncated {
            break r.terminated;
        }
    };
    if learn {
        agent.end_episode();
    }
    Ok(Episode {
        metric: episode_metric(env)?,
        steps: env.steps(),
        terminated,
        seed,
    })
}

/// The finished episode's metric; a sum or mean of finite samples that
/// overflows is an error, as a non-finite sample is.
fn episode_metric<S: Simulator>(env: &Env<S>) -> Result<f64, AgentError> {
    let m = env.metric();
    if m.is_finite() {
        return Ok(m);
    }
    let spec = &env.compiled().spec.episode;
    Err(AgentError::NonFinite {
        key: "the episode's metric".into(),
        expr: format!(
            "{} of {}",
            match spec.metric_aggregate {
                crate::spec::Aggregate::Mean => "mean",
                crate::spec::Aggregate::Sum => "sum",
                crate::spec::Aggregate::Last => "last",
            },
            crate::expr::abbreviate(spec.metric.as_deref().unwrap_or(&spec.reward))
        ),
        value: m,
        step: env.steps(),
        time: env.values()[crate::env::TIME_SLOT],
        reads: format!("{} finite samples", env.trajectory().len()),
    })
}
