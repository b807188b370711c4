//! One environment as both front ends drive it: `agent::Env` over one
//! model instance, the current observation, whether the episode needs a
//! reset, and the episode seeds.

use agent::{AgentError, Env, StepResult};
use env_model::InstanceGuard;
use simulator::Simulator;

use crate::errors::{kind_of, raise, Kind};
use crate::spec::PySpec;

/// Why a step did not happen.
pub enum StepError {
    /// The episode ended (or failed): reset first.
    ResetNeeded,
    /// Not an action of the action space (`n` actions).
    BadAction {
        action: i64,
        n: usize,
    },
    Agent(AgentError),
}

/// The seeds of successive episodes: an explicit seed is used as is (the
/// CLI's episode seeds can be replayed); a reset without one takes the
/// next seed derived from the last explicit one, or from a random one if
/// there was none.
#[derive(Debug, Clone, Default)]
pub struct Seeds {
    base: Option<u64>,
    count: u64,
}

impl Seeds {
    pub fn next(&mut self, explicit: Option<u64>) -> u64 {
        match explicit {
            Some(s) => {
                self.base = Some(s);
                self.count = 0;
                s
            }
            None => {
                let base = *self.base.get_or_insert_with(rand::random::<u64>);
                self.count += 1;
                agent::seed::derive_seed(base, "python", 0, "reset", self.count)
            }
        }
    }
}

/// The fixed facts of an environment: its spaces and names.
#[derive(Debug, Clone)]
pub struct Layout {
    pub n_actions: usize,
    /// One row per action: the value of each action variable.
    pub action_values: Vec<Vec<f64>>,
    pub action_variables: Vec<String>,
    pub observation_names: Vec<String>,
    pub low: Vec<f64>,
    pub high: Vec<f64>,
    pub n_steps: usize,
    pub step_size: f64,
    pub model: String,
    pub reset_strategy: String,
}

pub struct Core {
    pub env: Env<Box<dyn Simulator>>,
    obs_slots: Vec<usize>,
    /// The observation after the last reset or step.
    pub obs: Vec<f64>,
    /// The episode has ended or failed: the next step needs a reset.
    pub needs_reset: bool,
    /// Learning episodes (`done` ends them under `done_ends = "training"`).
    pub training: bool,
    seeds: Seeds,
    _guard: InstanceGuard,
}

impl Core {
    pub fn new(spec: &PySpec) -> pyo3::PyResult<Core> {
        let (sim, guard) = spec.instantiate()?;
        let env = Env::from_spec(sim, &spec.spec).map_err(|e| crate::errors::agent_error(&e))?;
        let obs_slots = env.compiled().obs_slots.clone();
        Ok(Core {
            obs: vec![0.0; obs_slots.len()],
            obs_slots,
            env,
            needs_reset: true,
            training: true,
            seeds: Seeds::default(),
            _guard: guard,
        })
    }

    pub fn layout(&self, spec: &PySpec) -> Layout {
        let c = self.env.compiled();
        let s = &spec.spec;
        let unbounded = [-f64::MAX, f64::MAX];
        let (low, high) = s
            .observation
            .iter()
            .map(|o| {
                let [lo, hi] = o.range.unwrap_or(unbounded);
                (lo.max(-f64::MAX), hi.min(f64::MAX))
            })
            .unzip();
        Layout {
            n_actions: c.n_actions(),
            action_values: (0..c.n_actions()).map(|a| c.action(a).to_vec()).collect(),
            action_variables: s.action.iter().map(|a| a.variable.clone()).collect(),
            observation_names: s.observation.iter().map(|o| o.variable.clone()).collect(),
            low,
            high,
            n_steps: c.n_steps(),
            step_size: s.time.step,
            model: spec.model.describe(),
            reset_strategy: self.env.reset_strategy().to_string(),
        }
    }

    pub fn set_training(&mut self, training: bool) {
        self.training = training;
        self.env.set_training(training);
    }

    #[inline]
    fn observe(&mut self) {
        let v = self.env.values();
        for (o, &s) in self.obs.iter_mut().zip(&self.obs_slots) {
            *o = v[s];
        }
    }

    /// Start an episode; returns its seed.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<u64, AgentError> {
        self.needs_reset = true;
        let s = self.seeds.next(seed);
        self.env.reset(s)?;
        self.observe();
        self.needs_reset = false;
        Ok(s)
    }

    /// One step with action `a` (checked against the action space).
    #[inline]
    pub fn step(&mut self, action: i64) -> Result<StepResult, StepError> {
        let n = self.env.n_actions();
        let a = match usize::try_from(action) {
            Ok(a) if a < n => a,
            _ => return Err(StepError::BadAction { action, n }),
        };
        if self.needs_reset {
            return Err(StepError::ResetNeeded);
        }
        match self.env.step(a) {
            Ok(r) => {
                self.observe();
                self.needs_reset = r.terminated || r.truncated;
                Ok(r)
            }
            Err(e) => {
                self.needs_reset = true;
                Err(StepError::Agent(e))
            }
        }
    }

    /// The current simulation time.
    pub fn time(&self) -> f64 {
        self.env.values()[agent::env::TIME_SLOT]
    }
}

impl StepError {
    /// The exception class and message.
    pub fn describe(&self) -> (Kind, String) {
        match self {
            StepError::ResetNeeded => (
                Kind::ResetNeeded,
                "step called on a finished episode; call reset first".into(),
            ),
            StepError::BadAction { action, n } => (
                Kind::Config,
                format!("action {action} out of range (0..{n})"),
            ),
            StepError::Agent(e) => (kind_of(e), error_text::chain(e)),
        }
    }

    pub fn into_py(self) -> pyo3::PyErr {
        let (kind, text) = self.describe();
        raise(kind, text)
    }
}
