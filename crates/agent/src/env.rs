//! A Gymnasium-like episode over any [`Backend`]: `reset(seed)`, `step(a)`.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use tcl_model::Backend;

use crate::error::AgentError;

/// Reference power profile over the episode window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "profile", rename_all = "snake_case")]
pub enum RplProfile {
    /// Constant RPL (paper: 1.2 p.u.).
    Constant { height: f64 },
    /// `high` during the first half of the episode window, `low` after it
    /// (paper: 1.4 -> 1.1 p.u.).
    StepDown { high: f64, low: f64 },
}

impl Default for RplProfile {
    fn default() -> Self {
        RplProfile::Constant { height: 1.2 }
    }
}

impl RplProfile {
    /// The distinct RPL values the agent can observe (one Q-table block each).
    pub fn levels(&self) -> Vec<f64> {
        match *self {
            RplProfile::Constant { height } => vec![height],
            RplProfile::StepDown { high, low } => vec![high, low],
        }
    }
}

/// How the TCLs are initialised at every reset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum InitMode {
    /// All `u = 0`: every episode is the same (paper, Table 1).
    Deterministic,
    /// `u_i ~ U[0, 1)` drawn from the episode seed (paper, Table 2 on).
    #[default]
    Stochastic,
}

/// When an overshoot (`APL > RPL + overshoot_limit`) ends the episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Termination {
    /// Only in learning episodes (our default): the end is a training signal,
    /// while every evaluation (baseline, constant k, greedy test) runs the
    /// whole window so its MSE covers `t_start..=t_start + length` as
    /// specified. With the paper's rule applied to the uncontrolled
    /// deterministic feeder the episode would end near t = 37 s (APL 2.24 >
    /// 2.2) and its MSE would cover only that part.
    #[default]
    TrainingOnly,
    /// In every episode (the paper's environment code).
    Always,
    /// Never: the overshoot step just gets `overshoot_reward`.
    Never,
}

/// Episode settings; defaults are the paper's main case (stochastic, RPL 1.2,
/// 1 s control step, window [0, 200] s).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvConfig {
    /// Control step in seconds (the paper uses 1 and 5).
    pub dt: f64,
    /// Start of the episode window; with `t_start > 0` the feeder is first
    /// simulated from 0 with `k = 0` (the paper's "skipping transition" case).
    pub t_start: f64,
    /// Length of the episode window (a multiple of `dt`).
    pub length: f64,
    pub rpl: RplProfile,
    pub init: InitMode,
    /// The action space: controller gains k (paper: [0.1, 0.5, 1, 2, 7]).
    pub actions: Vec<f64>,
    /// Reward = `-reward_scale * (APL - RPL)^2` (paper: 1000).
    pub reward_scale: f64,
    /// The episode ends if `APL > RPL + overshoot_limit` (paper's code: 1) ...
    pub overshoot_limit: f64,
    /// ... with this reward (paper's code: -1000) ...
    pub overshoot_reward: f64,
    /// ... in the episodes selected here.
    pub termination: Termination,
    /// Extra backend parameters set before every reset (e.g. `theta_a`,
    /// `tcl3.C`), after the ones the env derives itself.
    pub parameters: BTreeMap<String, f64>,
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig {
            dt: 1.0,
            t_start: 0.0,
            length: 200.0,
            rpl: RplProfile::default(),
            init: InitMode::default(),
            actions: vec![0.1, 0.5, 1.0, 2.0, 7.0],
            reward_scale: 1000.0,
            overshoot_limit: 1.0,
            overshoot_reward: -1000.0,
            termination: Termination::default(),
            parameters: BTreeMap::new(),
        }
    }
}

impl EnvConfig {
    /// Number of control steps in the window (`length / dt`).
    pub fn n_steps(&self) -> usize {
        (self.length / self.dt).round() as usize
    }

    pub fn validate(&self) -> Result<(), AgentError> {
        let bad = |m: String| Err(AgentError::InvalidConfig(m));
        if !(self.dt > 0.0 && self.dt.is_finite()) {
            return bad(format!("env.dt must be > 0, got {}", self.dt));
        }
        if !(self.t_start >= 0.0 && self.t_start.is_finite()) {
            return bad(format!("env.t_start must be >= 0, got {}", self.t_start));
        }
        if !(self.length > 0.0 && self.length.is_finite()) {
            return bad(format!("env.length must be > 0, got {}", self.length));
        }
        let n = self.length / self.dt;
        if (n - n.round()).abs() > 1e-9 * n.max(1.0) {
            return bad(format!(
                "env.length ({}) must be a whole number of control steps dt ({})",
                self.length, self.dt
            ));
        }
        if self.actions.is_empty() || self.actions.iter().any(|k| !k.is_finite()) {
            return bad(format!(
                "env.actions must be a non-empty list of finite gains, got {:?}",
                self.actions
            ));
        }
        let levels = self.rpl.levels();
        if levels.iter().any(|l| !l.is_finite()) {
            return bad(format!("env.rpl levels must be finite, got {levels:?}"));
        }
        if let RplProfile::StepDown { high, low } = self.rpl {
            if high == low {
                return bad("env.rpl step_down needs high != low (use constant)".into());
            }
        }
        Ok(())
    }

    /// The backend parameters that realise the RPL profile over the window.
    pub fn rpl_parameters(&self) -> [(&'static str, f64); 3] {
        match self.rpl {
            RplProfile::Constant { height } => [
                ("P_ref_height", height),
                ("P_ref_step", 0.0),
                ("t_ref_step", 0.0),
            ],
            RplProfile::StepDown { high, low } => [
                ("P_ref_height", low),
                ("P_ref_step", high - low),
                ("t_ref_step", self.t_start + self.length / 2.0),
            ],
        }
    }
}

/// What the agent observes after a reset or step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    pub t: f64,
    /// Aggregate power (APL), p.u.
    pub apl: f64,
    /// Reference power (RPL), p.u.
    pub rpl: f64,
    /// Bus voltage, p.u.
    pub v: f64,
}

/// One recorded sample of an episode; `k` is the gain applied during the
/// step that ended at `t` (0 for the initial sample: warm-up/uncontrolled).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    pub t: f64,
    pub apl: f64,
    pub rpl: f64,
    pub v: f64,
    pub k: f64,
}

/// Result of one [`TclEnv::step`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepResult {
    pub obs: Observation,
    pub reward: f64,
    /// The episode ended by overshoot (`APL > RPL + limit`): do not bootstrap.
    pub terminated: bool,
    /// The window is over (time limit).
    pub truncated: bool,
}

/// The feeder as a control episode. Generic over the backend so that the same
/// code drives the native model and an FMU.
pub struct TclEnv<B: Backend> {
    backend: B,
    cfg: EnvConfig,
    steps: usize,
    done: bool,
    seed: u64,
    training: bool,
    trajectory: Vec<Sample>,
}

impl<B: Backend> TclEnv<B> {
    pub fn new(backend: B, cfg: EnvConfig) -> Result<Self, AgentError> {
        cfg.validate()?;
        Ok(TclEnv {
            backend,
            cfg,
            steps: 0,
            done: true,
            seed: 0,
            training: true,
            trajectory: Vec::new(),
        })
    }

    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }
    pub fn n_actions(&self) -> usize {
        self.cfg.actions.len()
    }
    pub fn backend(&self) -> &B {
        &self.backend
    }

    /// Mark the following episodes as learning (`true`, the default) or
    /// evaluation episodes; decides termination under
    /// [`Termination::TrainingOnly`].
    pub fn set_training(&mut self, training: bool) {
        self.training = training;
    }

    /// Start an episode. `seed` draws the TCLs' `u` in the stochastic case
    /// (ignored, but recorded, in the deterministic one). Warms up with
    /// `k = 0` until `t_start`; returns the first observation, which is also
    /// the first MSE sample.
    pub fn reset(&mut self, seed: u64) -> Result<Observation, AgentError> {
        let b = &mut self.backend;
        if self.cfg.init == InitMode::Deterministic {
            b.set_parameter("u", 0.0)?;
        }
        for (name, value) in self.cfg.rpl_parameters() {
            b.set_parameter(name, value)?;
        }
        for (name, &value) in &self.cfg.parameters {
            b.set_parameter(name, value)?;
        }
        let stochastic = (self.cfg.init == InitMode::Stochastic).then_some(seed);
        b.reset(stochastic)?;
        b.set_k(0.0)?;
        let eps = 1e-9 * self.cfg.dt;
        while b.time() < self.cfg.t_start - eps {
            let h = self.cfg.dt.min(self.cfg.t_start - b.time());
            b.advance(h)?;
        }
        self.steps = 0;
        self.done = false;
        self.seed = seed;
        self.trajectory.clear();
        let obs = self.observe()?;
        self.record(obs, 0.0);
        Ok(obs)
    }

    fn observe(&self) -> Result<Observation, AgentError> {
        let o = self.backend.outputs()?;
        Ok(Observation {
            t: self.backend.time(),
            apl: o.p_total,
            rpl: o.p_ref,
            v: o.v,
        })
    }

    fn record(&mut self, o: Observation, k: f64) {
        self.trajectory.push(Sample {
            t: o.t,
            apl: o.apl,
            rpl: o.rpl,
            v: o.v,
            k,
        });
    }

    /// Apply action `action` (an index into `EnvConfig::actions`) for one step.
    pub fn step(&mut self, action: usize) -> Result<StepResult, AgentError> {
        let k = *self.cfg.actions.get(action).ok_or_else(|| {
            AgentError::InvalidConfig(format!(
                "action {action} out of range (0..{})",
                self.cfg.actions.len()
            ))
        })?;
        self.step_k(k)
    }

    /// Apply gain `k` (any value, not only the action set) for one step.
    pub fn step_k(&mut self, k: f64) -> Result<StepResult, AgentError> {
        if self.done {
            return Err(AgentError::InvalidConfig(
                "step called on a finished episode; call reset first".into(),
            ));
        }
        self.backend.set_k(k)?;
        self.backend.advance(self.cfg.dt)?;
        let obs = self.observe()?;
        self.steps += 1;
        self.record(obs, k);
        let err = obs.apl - obs.rpl;
        let overshoot = obs.apl > obs.rpl + self.cfg.overshoot_limit;
        let terminated = overshoot
            && match self.cfg.termination {
                Termination::Always => true,
                Termination::TrainingOnly => self.training,
                Termination::Never => false,
            };
        let reward = if overshoot {
            self.cfg.overshoot_reward
        } else {
            -self.cfg.reward_scale * err * err
        };
        let truncated = !terminated && self.steps >= self.cfg.n_steps();
        self.done = terminated || truncated;
        Ok(StepResult {
            obs,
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
    pub fn trajectory(&self) -> &[Sample] {
        &self.trajectory
    }

    /// MSE of the current episode: mean of `(APL - RPL)^2` over all recorded
    /// samples, i.e. `t_start, t_start + dt, ..., t_start + length` for a full
    /// episode (initial sample included). After an early termination the mean
    /// is over the samples up to and including the terminating one (the
    /// overshoot sample itself carries an error > 1, so such an episode still
    /// scores badly).
    pub fn mse(&self) -> f64 {
        mse_of(&self.trajectory)
    }
}

/// Mean of `(APL - RPL)^2` over samples (NaN for none).
pub fn mse_of(samples: &[Sample]) -> f64 {
    if samples.is_empty() {
        return f64::NAN;
    }
    samples.iter().map(|s| (s.apl - s.rpl).powi(2)).sum::<f64>() / samples.len() as f64
}

#[cfg(test)]
pub(crate) mod mock {
    //! A toy backend for unit tests only: first-order APL dynamics with a
    //! voltage-like gain, so tests do not depend on the real feeder.
    use tcl_model::{stochastic_u, Backend, BackendError, Outputs};

    #[derive(Debug, Clone, Default)]
    pub struct ToyBackend {
        t: f64,
        k: f64,
        p: f64,
        bias: f64,
        pub params: std::collections::BTreeMap<String, f64>,
        pub resets: Vec<Option<u64>>,
    }

    impl ToyBackend {
        fn par(&self, n: &str) -> f64 {
            self.params.get(n).copied().unwrap_or(0.0)
        }
        fn p_ref(&self) -> f64 {
            self.par("P_ref_height")
                + if self.t < self.par("t_ref_step") {
                    self.par("P_ref_step")
                } else {
                    0.0
                }
        }
    }

    impl Backend for ToyBackend {
        fn n_tcl(&self) -> usize {
            20
        }
        fn set_parameter(&mut self, name: &str, value: f64) -> Result<(), BackendError> {
            if name == "bogus" {
                return Err(BackendError::UnknownParameter {
                    name: name.into(),
                    hint: String::new(),
                });
            }
            self.params.insert(name.into(), value);
            Ok(())
        }
        fn reset(&mut self, seed: Option<u64>) -> Result<(), BackendError> {
            self.resets.push(seed);
            self.t = 0.0;
            self.k = 0.0;
            self.bias = seed.map_or(0.0, |s| stochastic_u(s, 1)[0] - 0.5);
            self.p = 1.4 + 0.2 * self.bias;
            Ok(())
        }
        fn set_k(&mut self, k: f64) -> Result<(), BackendError> {
            self.k = k;
            Ok(())
        }
        fn advance(&mut self, dt: f64) -> Result<(), BackendError> {
            // Oscillating load pulled toward the reference by k.
            let n = (dt / 0.1).round().max(1.0) as usize;
            let h = dt / n as f64;
            for _ in 0..n {
                let drive = 0.3 * (0.4 * self.t).sin() + 0.2 * self.bias;
                let target = 1.2 + drive + (self.k / (1.0 + self.k)) * (self.p_ref() - 1.2 - drive);
                self.p += h * (target - self.p);
                self.t += h;
            }
            Ok(())
        }
        fn time(&self) -> f64 {
            self.t
        }
        fn outputs(&self) -> Result<Outputs, BackendError> {
            Ok(Outputs {
                p_total: self.p,
                p_ref: self.p_ref(),
                v: 1.0,
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::mock::ToyBackend;
    use super::*;

    #[test]
    fn episode_has_length_over_dt_steps_and_mse_over_all_samples() {
        let mut env = TclEnv::new(ToyBackend::default(), EnvConfig::default()).unwrap();
        let o = env.reset(3).unwrap();
        assert_eq!(o.t, 0.0);
        let mut n = 0;
        loop {
            let r = env.step(2).unwrap();
            n += 1;
            let e = r.obs.apl - r.obs.rpl;
            assert!((r.reward + 1000.0 * e * e).abs() < 1e-9);
            if r.truncated || r.terminated {
                assert!(r.truncated);
                break;
            }
        }
        assert_eq!(n, 200);
        assert_eq!(env.trajectory().len(), 201);
        assert!((env.trajectory()[200].t - 200.0).abs() < 1e-6);
        let m = env
            .trajectory()
            .iter()
            .map(|s| (s.apl - s.rpl).powi(2))
            .sum::<f64>()
            / 201.0;
        assert_eq!(env.mse(), m);
        assert!(
            env.step(0).is_err(),
            "stepping a finished episode must fail"
        );
        assert_eq!(env.backend().resets, vec![Some(3)]);
    }

    #[test]
    fn step_down_profile_sets_backend_parameters_and_warm_up() {
        let cfg = EnvConfig {
            t_start: 10.0,
            length: 20.0,
            dt: 5.0,
            init: InitMode::Deterministic,
            rpl: RplProfile::StepDown {
                high: 1.4,
                low: 1.1,
            },
            ..EnvConfig::default()
        };
        let mut env = TclEnv::new(ToyBackend::default(), cfg).unwrap();
        let o = env.reset(9).unwrap();
        let p = &env.backend().params;
        assert_eq!(p["P_ref_height"], 1.1);
        assert!((p["P_ref_step"] - 0.3).abs() < 1e-12);
        assert_eq!(p["t_ref_step"], 20.0);
        assert_eq!(p["u"], 0.0);
        assert_eq!(env.backend().resets, vec![None]);
        assert!((o.t - 10.0).abs() < 1e-9);
        assert!((o.rpl - 1.4).abs() < 1e-12);
        let mut rpl = vec![];
        while !env.done {
            rpl.push(env.step(0).unwrap().obs.rpl);
        }
        assert_eq!(rpl.len(), 4);
        assert!((rpl[0] - 1.4).abs() < 1e-12 && (rpl[3] - 1.1).abs() < 1e-12);
    }

    #[test]
    fn overshoot_terminates_with_fixed_reward() {
        let cfg = EnvConfig {
            overshoot_limit: -10.0, // any APL overshoots
            ..EnvConfig::default()
        };
        let mut env = TclEnv::new(ToyBackend::default(), cfg).unwrap();
        env.reset(0).unwrap();
        let r = env.step(0).unwrap();
        assert!(r.terminated && !r.truncated);
        assert_eq!(r.reward, -1000.0);
        assert_eq!(env.trajectory().len(), 2);
        // Evaluation episodes run the whole window under the default mode.
        env.set_training(false);
        env.reset(0).unwrap();
        let r = env.step(0).unwrap();
        assert!(!r.terminated && r.reward == -1000.0);
        let mut cfg = env.config().clone();
        cfg.termination = Termination::Always;
        let mut env = TclEnv::new(ToyBackend::default(), cfg).unwrap();
        env.set_training(false);
        env.reset(0).unwrap();
        assert!(env.step(0).unwrap().terminated);
    }

    #[test]
    fn invalid_settings_are_rejected_with_a_message() {
        let cfg = EnvConfig {
            length: 7.0,
            dt: 2.0,
            ..EnvConfig::default()
        };
        let e = TclEnv::new(ToyBackend::default(), cfg).err().unwrap();
        assert!(e.to_string().contains("whole number"), "{e}");
        let mut env = TclEnv::new(ToyBackend::default(), EnvConfig::default()).unwrap();
        env.reset(0).unwrap();
        assert!(env.step(5).is_err());
        let mut cfg = EnvConfig::default();
        cfg.parameters.insert("bogus".into(), 1.0);
        let mut env = TclEnv::new(ToyBackend::default(), cfg).unwrap();
        assert!(matches!(env.reset(0), Err(AgentError::Backend(_))));
    }
}
