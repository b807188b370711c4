//! A Gymnasium-like episode over any [`Simulator`], run from a
//! [`Compiled`] environment file (`compile.rs`: names resolved to variable
//! ids and expressions bound to value slots once), so a step is `set` +
//! `step` + one `get` + a few expression evaluations, with no allocation.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use simulator::{ResetStrategy, SimError, Simulator, StepOutcome, VarId};

use crate::error::AgentError;
use crate::expr::Expression;
use crate::spec::{Aggregate, Distribution, DoneEnds, EnvSpec};

mod compile;

pub use compile::Compiled;

/// Slot 0 of the value buffer holds the simulation time.
pub const TIME_SLOT: usize = 0;

/// Samples of one episode: one row per communication point (the initial
/// one included), columns `t`, the recorded variables, then the action
/// values applied during the step that ended at `t` (warm-up values, or 0,
/// for the initial row).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    pub columns: Vec<String>,
    pub data: Vec<f64>,
}

impl Trajectory {
    pub fn width(&self) -> usize {
        self.columns.len()
    }
    pub fn len(&self) -> usize {
        if self.columns.is_empty() {
            0
        } else {
            self.data.len() / self.columns.len()
        }
    }
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
    pub fn rows(&self) -> impl Iterator<Item = &[f64]> {
        self.data.chunks_exact(self.width().max(1))
    }
    /// Index of a column.
    pub fn column_index(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| c == name)
    }
    /// The values of one column (empty if there is none of that name).
    pub fn column(&self, name: &str) -> Vec<f64> {
        match self.column_index(name) {
            Some(j) => self.rows().map(|r| r[j]).collect(),
            None => Vec::new(),
        }
    }
}

/// Result of one [`Env::step`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepResult {
    pub reward: f64,
    /// The episode ended (`done` held where it ends episodes, or the model
    /// terminated itself): do not bootstrap.
    pub terminated: bool,
    /// The window is over (time limit).
    pub truncated: bool,
}

/// One draw from `dist`.
#[inline]
fn sample(dist: &Distribution, rng: &mut ChaCha8Rng) -> f64 {
    match dist {
        Distribution::Uniform([a, b]) => a + (b - a) * rng.gen::<f64>(),
        Distribution::Normal([mean, std]) => {
            let u1: f64 = rng.gen();
            let u2: f64 = rng.gen();
            mean + std * (-2.0 * (1.0 - u1).ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        }
        Distribution::Choice(values) => values[rng.gen_range(0..values.len())],
    }
}

/// One episode at a time over a simulator.
pub struct Env<S: Simulator> {
    sim: S,
    c: Compiled,
    buf: Vec<f64>,
    draw_values: Vec<f64>,
    draw_ids: Vec<VarId>,
    /// The episode's generator after the reset's draws (continued by
    /// `[resample]` re-draws).
    rng: ChaCha8Rng,
    /// Steps simulated since t = 0 in this episode (warm-up included): the
    /// clock of `[resample]`.
    steps_since_zero: usize,
    /// Scratch for one re-draw.
    redraw_values: Vec<f64>,
    n_steps: usize,
    steps: usize,
    done: bool,
    seed: u64,
    training: bool,
    rewards: bool,
    initialized_once: bool,
    last_action: Vec<f64>,
    trajectory: Trajectory,
    metric_samples: Vec<f64>,
}

impl<S: Simulator> Env<S> {
    pub fn new(sim: S, compiled: Compiled) -> Env<S> {
        let draw_ids = compiled
            .draws
            .iter()
            .flat_map(|d| d.ids.iter().copied())
            .collect();
        Env {
            buf: compiled.buf_template.clone(),
            draw_values: vec![0.0; compiled.n_draws],
            draw_ids,
            rng: ChaCha8Rng::seed_from_u64(0),
            steps_since_zero: 0,
            redraw_values: Vec::new(),
            n_steps: compiled.n_steps,
            steps: 0,
            done: true,
            seed: 0,
            training: true,
            rewards: true,
            initialized_once: false,
            last_action: vec![0.0; compiled.action_ids.len()],
            trajectory: Trajectory {
                columns: compiled.columns.clone(),
                data: Vec::new(),
            },
            metric_samples: Vec::new(),
            c: compiled,
            sim,
        }
    }

    /// Compile `spec` for `sim` and wrap it.
    pub fn from_spec(sim: S, spec: &EnvSpec) -> Result<Env<S>, AgentError> {
        let c = Compiled::new(spec, &sim)?;
        Ok(Env::new(sim, c))
    }

    pub fn compiled(&self) -> &Compiled {
        &self.c
    }
    pub fn simulator(&self) -> &S {
        &self.sim
    }
    pub fn n_actions(&self) -> usize {
        self.c.n_actions()
    }
    /// The reset strategy in use.
    pub fn reset_strategy(&self) -> ResetStrategy {
        self.c.strategy
    }

    /// Mark the following episodes as learning (`true`, the default) or
    /// evaluation episodes (decides termination under `done_ends = "training"`).
    pub fn set_training(&mut self, training: bool) {
        self.training = training;
    }

    /// Compute rewards (the default); off, [`StepResult::reward`] is NaN.
    /// The experiments switch them off in episodes whose rewards nobody
    /// reads (constant actions, greedy tests), saving an expression
    /// evaluation per step.
    pub fn set_rewards(&mut self, on: bool) {
        self.rewards = on;
    }

    /// Steps of the following episodes (the test window may differ).
    pub fn set_steps(&mut self, n: usize) {
        self.n_steps = n;
    }

    /// The value buffer after the last reset or step: time, the read
    /// variables, the constants.
    #[inline]
    pub fn values(&self) -> &[f64] {
        &self.buf
    }

    fn draw(&mut self, seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut k = 0;
        for d in &self.c.draws {
            for _ in &d.ids {
                self.draw_values[k] = sample(&d.dist, &mut rng);
                k += 1;
            }
        }
        self.rng = rng;
        self.steps_since_zero = 0;
    }

    /// Count one simulated step; at every `[resample]` period, re-draw
    /// those variables (in key order, then declaration order) from the
    /// episode's generator and set them.
    #[inline]
    fn count_step(&mut self) -> Result<(), SimError> {
        self.steps_since_zero += 1;
        for d in &self.c.draws {
            let Some(every) = d.every_steps else {
                continue;
            };
            if !self.steps_since_zero.is_multiple_of(every) {
                continue;
            }
            self.redraw_values.clear();
            for _ in &d.ids {
                let x = sample(&d.dist, &mut self.rng);
                self.redraw_values.push(x);
            }
            self.sim.set(&d.ids, &self.redraw_values)?;
        }
        Ok(())
    }

    fn set_start_values(&mut self) -> Result<(), SimError> {
        self.sim.set(&self.c.fixed_ids, &self.c.fixed_values)?;
        if let Some(w) = &self.c.warmup {
            self.sim.set(&self.c.action_ids, w)?;
        }
        Ok(())
    }

    /// Start an episode: restart the model by the reset strategy, set the
    /// parameters and this episode's draws (from `seed`), initialise, warm
    /// up until `time.start`; the first sample is recorded.
    pub fn reset(&mut self, seed: u64) -> Result<(), AgentError> {
        self.draw(seed);
        match self.c.strategy {
            ResetStrategy::Snapshot => {
                if self.initialized_once {
                    self.sim.restore_snapshot()?;
                } else {
                    self.set_start_values()?;
                    self.sim.initialize(0.0)?;
                    self.sim.save_snapshot()?;
                    self.initialized_once = true;
                }
                self.sim.set(&self.draw_ids, &self.draw_values)?;
            }
            ResetStrategy::Reset | ResetStrategy::Reinstantiate => {
                if self.initialized_once {
                    if self.c.strategy == ResetStrategy::Reset {
                        self.sim.reset()?;
                    } else {
                        self.sim.reinstantiate()?;
                    }
                }
                self.set_start_values()?;
                self.sim.set(&self.draw_ids, &self.draw_values)?;
                self.sim.initialize(0.0)?;
                self.initialized_once = true;
            }
        }
        match &self.c.warmup {
            Some(w) => {
                self.sim.set(&self.c.action_ids, w)?;
                self.last_action.copy_from_slice(w);
            }
            None => self.last_action.iter_mut().for_each(|x| *x = 0.0),
        }
        let eps = 1e-9 * self.c.step;
        while self.sim.time() < self.c.start - eps {
            let h = self.c.step.min(self.c.start - self.sim.time());
            if self.sim.step(h)? == StepOutcome::Terminated {
                return Err(AgentError::TerminatedInWarmup {
                    time: self.sim.time(),
                });
            }
            if self.c.resampled {
                self.count_step()?;
            }
        }
        self.steps = 0;
        self.done = false;
        self.seed = seed;
        self.trajectory.data.clear();
        self.metric_samples.clear();
        self.observe()?;
        self.record()
    }

    /// Read every needed variable into the buffer; NaN or infinite values
    /// are caught here, naming the variable and the time.
    #[inline]
    fn observe(&mut self) -> Result<(), AgentError> {
        let t = self.sim.time();
        self.buf[TIME_SLOT] = t;
        let n = self.c.read_ids.len();
        self.sim.get(&self.c.read_ids, &mut self.buf[1..1 + n])?;
        if let Some(j) = self.buf[1..1 + n].iter().position(|x| !x.is_finite()) {
            return Err(SimError::NonFinite {
                name: self.c.read_names[j].clone(),
                value: self.buf[1 + j],
                time: t,
            }
            .into());
        }
        Ok(())
    }

    /// The error for expression `e` (of environment-file key `key`)
    /// having computed the non-finite `value` on the current buffer.
    #[cold]
    fn non_finite(&self, key: &str, e: &Expression, value: f64) -> AgentError {
        let reads = e.reads(&self.buf);
        AgentError::NonFinite {
            key: key.to_string(),
            expr: crate::expr::abbreviate(e.source()).into_owned(),
            value,
            step: self.steps,
            time: self.buf[TIME_SLOT],
            reads: if reads.is_empty() {
                "no variable".into()
            } else {
                reads
            },
        }
    }

    #[inline]
    fn record(&mut self) -> Result<(), AgentError> {
        let m = self.c.metric.eval(&self.buf);
        if !m.is_finite() {
            return Err(self.non_finite(self.c.metric_key, &self.c.metric, m));
        }
        self.metric_samples.push(m);
        let n = self.c.read_ids.len();
        self.trajectory.data.extend_from_slice(&self.buf[..1 + n]);
        self.trajectory.data.extend_from_slice(&self.last_action);
        Ok(())
    }

    /// Apply action `a` (an index into the action space) for one step.
    pub fn step(&mut self, a: usize) -> Result<StepResult, AgentError> {
        if a >= self.c.n_actions() {
            return Err(AgentError::ActionOutOfRange {
                action: a,
                n_actions: self.c.n_actions(),
            });
        }
        let n = self.c.action_ids.len();
        self.last_action
            .copy_from_slice(&self.c.action_table[a * n..(a + 1) * n]);
        self.advance()
    }

    /// Apply any action values (one per action variable) for one step.
    pub fn step_values(&mut self, values: &[f64]) -> Result<StepResult, AgentError> {
        if values.len() != self.last_action.len() {
            return Err(AgentError::ActionValues {
                given: values.len(),
                expected: self.last_action.len(),
            });
        }
        self.last_action.copy_from_slice(values);
        self.advance()
    }

    #[inline]
    fn advance(&mut self) -> Result<StepResult, AgentError> {
        if self.done {
            return Err(AgentError::EpisodeOver);
        }
        self.sim.set(&self.c.action_ids, &self.last_action)?;
        let outcome = self.sim.step(self.c.step)?;
        self.observe()?;
        if self.c.resampled {
            // after the observation: the new values act from t on
            self.count_step()?;
        }
        self.steps += 1;
        self.record()?;
        let model_ended = outcome == StepOutcome::Terminated;
        let ends = match self.c.spec.episode.done_ends {
            DoneEnds::Always => true,
            DoneEnds::Training => self.training,
            DoneEnds::Never => false,
        };
        // `done` only matters when it can end the episode or set a reward
        // someone reads.
        let done = match &mut self.c.done {
            Some(d) if ends || self.rewards => d.eval(&self.buf),
            _ => 0.0,
        };
        if let (false, Some(d)) = (done.is_finite(), &self.c.done) {
            return Err(self.non_finite("episode.done", d, done));
        }
        let done = done != 0.0;
        let terminated = model_ended || (done && ends);
        let reward = match self.c.spec.episode.reward_on_done {
            Some(r) if done || model_ended => r,
            _ if !self.rewards => f64::NAN,
            _ => {
                let r = self.c.reward.eval(&self.buf);
                if !r.is_finite() {
                    return Err(self.non_finite("episode.reward", &self.c.reward, r));
                }
                r
            }
        };
        let truncated = !terminated && self.steps >= self.n_steps;
        self.done = terminated || truncated;
        Ok(StepResult {
            reward,
            terminated,
            truncated,
        })
    }

    /// Steps taken in the current episode.
    pub fn steps(&self) -> usize {
        self.steps
    }
    /// Seed of the current episode.
    pub fn seed(&self) -> u64 {
        self.seed
    }
    /// Samples of the current episode, the initial one included.
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// The episode's metric: the per-sample metric aggregated (mean: sum in
    /// sample order divided by the count, the initial sample included).
    pub fn metric(&self) -> f64 {
        let s = &self.metric_samples;
        if s.is_empty() {
            return f64::NAN;
        }
        match self.c.spec.episode.metric_aggregate {
            Aggregate::Mean => s.iter().sum::<f64>() / s.len() as f64,
            Aggregate::Sum => s.iter().sum::<f64>(),
            Aggregate::Last => s[s.len() - 1],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mock::ToySim;

    fn spec(extra: &str) -> EnvSpec {
        EnvSpec::from_toml(&format!(
            r#"
            [time]
            step = 1.0
            steps = 20
            warmup = {{ k_in = 0.0 }}
            [parameters]
            P_ref_height = 1.2
            [[action]]
            variable = "k_in"
            values = [0.5, 2.0]
            [[observation]]
            variable = "P_total"
            bins = {{ strategy = "equal_width", lo = 0.5, hi = 2.0, n = 10 }}
            [episode]
            reward = "-(P_total - P_ref)^2"
            metric = "(P_total - P_ref)^2"
            {extra}
            "#
        ))
        .unwrap()
    }

    #[test]
    fn uniform_draws_are_the_episode_seeds_generator_in_declaration_order() {
        let mut s = spec("");
        s.randomize
            .insert("tcl*.u".into(), Distribution::Uniform([0.0, 1.0]));
        let mut env = Env::from_spec(ToySim::default(), &s).unwrap();
        assert_eq!(env.reset_strategy(), ResetStrategy::Reset, "u is fixed");
        env.reset(42).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        let want: Vec<f64> = (0..20).map(|_| rng.gen::<f64>()).collect();
        let mut sim = env.sim.clone();
        let ids = sim.variables().expand("tcl*.u");
        let mut got = vec![0.0; 20];
        sim.get(&ids, &mut got).unwrap();
        assert_eq!(got, want);
    }

    #[test]
    fn episode_runs_its_steps_records_every_sample_and_means_the_metric() {
        let mut env = Env::from_spec(ToySim::default(), &spec("")).unwrap();
        env.reset(1).unwrap();
        let mut n = 0;
        loop {
            let r = env.step(1).unwrap();
            n += 1;
            if r.terminated || r.truncated {
                assert!(r.truncated);
                break;
            }
        }
        assert_eq!(n, 20);
        let t = env.trajectory();
        assert_eq!(t.len(), 21);
        assert_eq!(t.columns, ["t", "P_total", "P_ref", "k_in"]);
        let m: f64 = t.rows().map(|r| (r[1] - r[2]).powi(2)).sum::<f64>() / 21.0;
        assert_eq!(env.metric(), m);
        assert_eq!(t.column("k_in")[0], 0.0);
        assert_eq!(t.column("k_in")[1], 2.0);
        assert!(env.step(0).is_err(), "stepping a finished episode fails");
    }

    #[test]
    fn done_ends_training_episodes_only_when_asked_and_gets_reward_on_done() {
        let s = spec("done = \"P_total > -10\"\nreward_on_done = -100\ndone_ends = \"training\"");
        let mut env = Env::from_spec(ToySim::default(), &s).unwrap();
        env.reset(0).unwrap();
        let r = env.step(0).unwrap();
        assert!(r.terminated && r.reward == -100.0);
        env.set_training(false);
        env.reset(0).unwrap();
        let r = env.step(0).unwrap();
        assert!(!r.terminated && r.reward == -100.0);
    }

    #[test]
    fn a_non_finite_reward_done_or_metric_is_an_error_naming_the_expression_step_and_values() {
        // P_total of the toy model is 0 at the start, then moves toward P_ref.
        let s = |extra: &str| {
            let mut s = spec(extra);
            s.episode.reward = "log(P_total - 1000)".into();
            s
        };
        let mut env = Env::from_spec(ToySim::default(), &s("")).unwrap();
        env.reset(0).unwrap();
        let e = env.step(0).unwrap_err().to_string();
        assert!(
            e.contains("episode.reward `log(P_total - 1000)` is NaN at step 1")
                && e.contains("(t = ")
                && e.contains("it read P_total = "),
            "{e}"
        );
        // rewards off (constant actions): nothing computed, nothing refused
        env.set_rewards(false);
        env.reset(0).unwrap();
        assert!(env.step(0).unwrap().reward.is_nan());
        let done = s("done = \"log(P_total - 2000)\"");
        let mut env = Env::from_spec(ToySim::default(), &done).unwrap();
        env.reset(0).unwrap();
        let e = env.step(0).unwrap_err().to_string();
        assert!(
            e.contains("episode.done `log(P_total - 2000)` is NaN at step 1"),
            "{e}"
        );
        let mut m = spec("");
        m.episode.metric = Some("sqrt(P_total - 1000)".into());
        let mut env = Env::from_spec(ToySim::default(), &m).unwrap();
        let e = env.reset(0).unwrap_err().to_string();
        assert!(
            e.contains("episode.metric `sqrt(P_total - 1000)` is NaN at step 0"),
            "{e}"
        );
    }

    #[test]
    fn a_spec_the_checks_refuse_is_never_compiled() {
        let edits: [fn(&mut EnvSpec); 5] = [
            |s: &mut EnvSpec| s.episode.metric_name = "../x".into(),
            |s: &mut EnvSpec| s.action[0].values[0] = f64::NAN,
            |s: &mut EnvSpec| s.episode.reward_on_done = Some(f64::INFINITY),
            |s: &mut EnvSpec| {
                s.constants.insert("P_total".into(), 1.0);
            },
            |s: &mut EnvSpec| {
                s.randomize
                    .insert("tcl*.u".into(), Distribution::Choice(Vec::new()));
            },
        ];
        for edit in edits {
            let mut s = spec("");
            edit(&mut s);
            let e = Env::from_spec(ToySim::default(), &s)
                .err()
                .expect("refused");
            assert!(
                matches!(e, AgentError::Setting { .. } | AgentError::Problems { .. }),
                "{e}"
            );
        }
    }

    #[test]
    fn a_model_that_terminates_itself_ends_the_episode() {
        let sim = ToySim {
            terminate_at: Some(3.0),
            ..ToySim::default()
        };
        let mut env = Env::from_spec(sim, &spec("reward_on_done = -5")).unwrap();
        env.reset(0).unwrap();
        assert!(!env.step(0).unwrap().terminated);
        assert!(!env.step(0).unwrap().terminated);
        let r = env.step(0).unwrap();
        assert!(r.terminated && r.reward == -5.0);
        assert_eq!(env.steps(), 3);
    }

    #[test]
    fn reset_strategy_follows_capabilities_and_draws() {
        let mut env = Env::from_spec(ToySim::default(), &spec("")).unwrap();
        assert_eq!(env.reset_strategy(), ResetStrategy::Snapshot);
        for seed in 0..3 {
            env.reset(seed).unwrap();
        }
        assert_eq!(env.sim.initializations, 1, "snapshot: one initialisation");
        let no_snapshot = ToySim {
            caps: simulator::Capabilities {
                snapshot: false,
                reset: false,
                one_instance_per_process: false,
            },
            ..ToySim::default()
        };
        let env = Env::from_spec(no_snapshot, &spec("")).unwrap();
        assert_eq!(env.reset_strategy(), ResetStrategy::Reinstantiate);
        let mut s = spec("");
        s.reset = crate::spec::ResetChoice::Snapshot;
        s.randomize
            .insert("tcl1.u".into(), Distribution::Normal([0.0, 1.0]));
        let e = Env::from_spec(ToySim::default(), &s).err().unwrap();
        assert!(
            e.to_string().contains("settable after initialisation"),
            "{e}"
        );
    }

    #[test]
    fn warm_up_runs_to_start_and_start_needs_a_warmup_action() {
        let mut s = spec("");
        s.time.start = 4.5;
        let mut env = Env::from_spec(ToySim::default(), &s).unwrap();
        env.reset(0).unwrap();
        assert!((env.values()[TIME_SLOT] - 4.5).abs() < 1e-9);
        s.time.warmup.clear();
        assert!(Env::from_spec(ToySim::default(), &s).is_err());
    }

    #[test]
    fn several_action_variables_span_the_product_space() {
        let mut s = spec("");
        s.action.push(crate::spec::ActionSpec {
            variable: "P_ref_height".into(),
            values: vec![1.0, 2.0, 3.0],
            name: None,
        });
        s.time.warmup.clear();
        let env = Env::from_spec(ToySim::default(), &s).unwrap();
        assert_eq!(env.n_actions(), 6);
        assert_eq!(env.compiled().action(4), [2.0, 2.0]);
    }
}
