//! The paper's feeder settings (the `[env]` table of `tclrl baseline|sweep|
//! train` configs, unchanged since before environment files) and their
//! translation onto the general environment file, starting from
//! `examples/feeder/env.toml`. The translation is exact: the same seed gives
//! bit-identical `episodes.csv` as the feeder-specific code it replaced.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::discretize::Binning;
use crate::error::AgentError;
use crate::spec::{BinSpec, DoneEnds, EnvSpec, ParamValue, ResetChoice};

/// `examples/feeder/env.toml`, the base of every translation.
pub const FEEDER_ENV_TOML: &str = include_str!("../../../examples/feeder/env.toml");

/// The feeder's environment file as shipped.
pub fn feeder_env() -> EnvSpec {
    EnvSpec::from_toml(FEEDER_ENV_TOML).expect("examples/feeder/env.toml parses")
}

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

/// A bare TCL parameter name (`u`, `theta_a`) means every TCL's.
fn feeder_key(name: &str) -> String {
    if !name.contains('.') && tcl_model::params::TCL_PARAMETER_NAMES.contains(&name) {
        format!("tcl*.{name}")
    } else {
        name.to_string()
    }
}

/// The legacy binning of APL as the observation's bins.
pub fn bin_spec(b: &Binning) -> BinSpec {
    match b {
        Binning::EqualWidth(e) => BinSpec::EqualWidth {
            lo: e.lo,
            hi: e.hi,
            n: e.n,
        },
        Binning::FreedmanDiaconis => BinSpec::FreedmanDiaconis,
        Binning::Quantile(q) => BinSpec::Quantile { q: q.q },
        Binning::ReferenceEdge(r) => BinSpec::ReferenceEdge {
            n: r.n,
            reference: "P_ref".into(),
        },
    }
}

impl EnvConfig {
    /// The same episodes as an environment file (the base is
    /// `examples/feeder/env.toml`), observing `P_ref` (levels of the RPL
    /// profile) and `P_total` binned by `binning`.
    pub fn to_spec(&self, seed: u64, binning: &Binning) -> Result<EnvSpec, AgentError> {
        self.validate()?;
        let mut s = feeder_env();
        s.seed = seed;
        s.reset = ResetChoice::Reset;
        s.time.step = self.dt;
        s.time.start = self.t_start;
        s.time.steps = Some(self.n_steps());
        s.time.stop = None;
        s.constants = BTreeMap::from([
            ("reward_scale".to_string(), self.reward_scale),
            ("overshoot_limit".to_string(), self.overshoot_limit),
        ]);
        let mut params = BTreeMap::new();
        if self.init == InitMode::Deterministic {
            params.insert("tcl*.u".to_string(), ParamValue::Number(0.0));
        }
        for (name, value) in self.rpl_parameters() {
            params.insert(name.to_string(), ParamValue::Number(value));
        }
        for (name, &value) in &self.parameters {
            params.insert(feeder_key(name), ParamValue::Number(value));
        }
        s.parameters = params;
        if self.init == InitMode::Deterministic {
            s.randomize.clear();
        }
        s.action[0].values = self.actions.clone();
        s.observation[0].levels = Some(self.rpl.levels());
        s.observation[1].bins = Some(bin_spec(binning));
        s.episode.reward_on_done = Some(self.overshoot_reward);
        s.episode.done_ends = match self.termination {
            Termination::TrainingOnly => DoneEnds::Training,
            Termination::Always => DoneEnds::Always,
            Termination::Never => DoneEnds::Never,
        };
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_feeder_env_is_the_default_translation() {
        let t = EnvConfig::default()
            .to_spec(0, &Binning::default())
            .unwrap();
        let mut shipped = feeder_env();
        // The shipped file also holds the experiments' settings, which the
        // translation of [env] alone leaves as they are.
        shipped.parameters = t.parameters.clone();
        assert_eq!(t, shipped);
        let det = EnvConfig {
            init: InitMode::Deterministic,
            rpl: RplProfile::StepDown {
                high: 1.4,
                low: 1.1,
            },
            parameters: BTreeMap::from([("theta_a".to_string(), 30.0)]),
            ..EnvConfig::default()
        }
        .to_spec(3, &Binning::default())
        .unwrap();
        assert!(det.randomize.is_empty());
        assert_eq!(det.parameters["tcl*.u"], ParamValue::Number(0.0));
        assert_eq!(det.parameters["tcl*.theta_a"], ParamValue::Number(30.0));
        assert_eq!(det.parameters["t_ref_step"], ParamValue::Number(100.0));
        assert_eq!(det.observation[0].levels, Some(vec![1.4, 1.1]));
    }
}
