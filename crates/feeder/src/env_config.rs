//! The paper's feeder settings (the `[env]` table of `tclrl baseline|sweep|
//! train` configs, unchanged since before environment files) and their
//! translation onto the general environment file, starting from this
//! crate's `env.toml`. The translation is exact: the same seed gives
//! bit-identical `episodes.csv` as the feeder-specific code it replaced.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use agent::spec::{BinSpec, Distribution, DoneEnds, EnvSpec, ParamValue, ResetChoice};
use agent::{Binning, EqualWidthBins};

use crate::error::FeederError;

/// The feeder's environment file, the base of every translation. It lives
/// with this crate; `examples/feeder/env.toml` is its copy for readers (a
/// test keeps the two equal), so editing the example changes no result.
pub const FEEDER_ENV_TOML: &str = include_str!("../env.toml");

/// The number of TCLs the feeder settings are given for (the paper's).
pub const PAPER_TCLS: usize = 20;

/// The feeder's environment file as shipped.
pub fn feeder_env() -> EnvSpec {
    EnvSpec::from_toml(FEEDER_ENV_TOML).expect("the feeder's env.toml parses")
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

/// Initial temperatures of the TCLs (**our choice**: the paper gives none;
/// docs/model.md section 2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum InitialTemperatures {
    /// `modelica/TCLGrid.mo`'s grid: evenly spaced in the dead band within
    /// each half of the feeder (19.775 ... 20.225 for 20 TCLs).
    #[default]
    Grid,
    /// Uniform in the default dead band [19.75, 20.25), drawn for every TCL
    /// from the episode seed (after the `u`s and the switch states, so the
    /// `u`s stay the defaults').
    Uniform,
    /// Every TCL at this temperature.
    Constant(f64),
}

/// Initial switch states of the TCLs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum InitialSwitches {
    /// The paper's: the first half on, the rest off (TCLs 1-10 of 20).
    #[default]
    Paper,
    /// On or off with probability 1/2 each, drawn for every TCL from the
    /// episode seed (after the `u`s, before the temperatures).
    Random,
}

fn is_default<T: Default + PartialEq>(x: &T) -> bool {
    *x == T::default()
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
    /// `tcl3.C`, `v_min`, `T_v`, the native model's `tap_step`), after the
    /// ones the env derives itself.
    pub parameters: BTreeMap<String, f64>,
    /// Initial temperatures (default: the model's grid).
    #[serde(skip_serializing_if = "is_default")]
    pub initial_temperatures: InitialTemperatures,
    /// Initial switch states (default: the paper's half on).
    #[serde(skip_serializing_if = "is_default")]
    pub initial_switches: InitialSwitches,
    /// Stochastic case only: re-draw every `u` every so many seconds during
    /// the episode (sample and hold; a whole number of `dt`), continuing
    /// the episode's generator. None (default): drawn once per episode, as
    /// in the paper. Needs `u` settable during a run: a tunable parameter
    /// of the native feeder and of the exported FMU.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub u_redraw_every: Option<f64>,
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
            initial_temperatures: InitialTemperatures::default(),
            initial_switches: InitialSwitches::default(),
            u_redraw_every: None,
        }
    }
}

impl EnvConfig {
    /// The settings in `json` (an object of `[env]` keys, as the Python
    /// module takes them) over the defaults: an unknown name gets a
    /// suggestion, a wrong value serde's message.
    pub fn from_json_settings(json: &str) -> Result<EnvConfig, FeederError> {
        let given: serde_json::Map<String, serde_json::Value> =
            serde_json::from_str(json).map_err(FeederError::SettingsJson)?;
        let serde_json::Value::Object(mut all) =
            serde_json::to_value(EnvConfig::default()).expect("EnvConfig serialises")
        else {
            unreachable!("EnvConfig is a struct")
        };
        let known: Vec<String> = all.keys().cloned().collect();
        for (key, value) in given {
            if !all.contains_key(&key) {
                let hint = did_you_mean::hint(&key, known.iter().map(String::as_str));
                return Err(FeederError::UnknownSetting { key, hint, known });
            }
            all.insert(key, value);
        }
        serde_json::from_value(serde_json::Value::Object(all)).map_err(FeederError::SettingsJson)
    }

    /// Number of control steps in the window (`length / dt`).
    pub fn n_steps(&self) -> usize {
        (self.length / self.dt).round() as usize
    }

    pub fn validate(&self) -> Result<(), FeederError> {
        let out_of_range = |key, allowed, got| Err(FeederError::OutOfRange { key, allowed, got });
        if !(self.dt > 0.0 && self.dt.is_finite()) {
            return out_of_range("env.dt", "> 0", self.dt);
        }
        if !(self.t_start >= 0.0 && self.t_start.is_finite()) {
            return out_of_range("env.t_start", ">= 0", self.t_start);
        }
        if !(self.length > 0.0 && self.length.is_finite()) {
            return out_of_range("env.length", "> 0", self.length);
        }
        let n = self.length / self.dt;
        if (n - n.round()).abs() > 1e-9 * n.max(1.0) {
            return Err(FeederError::LengthNotWholeSteps {
                length: self.length,
                dt: self.dt,
            });
        }
        if self.actions.is_empty() || self.actions.iter().any(|k| !k.is_finite()) {
            return Err(FeederError::Actions {
                actions: self.actions.clone(),
            });
        }
        let levels = self.rpl.levels();
        if levels.iter().any(|l| !l.is_finite()) {
            return Err(FeederError::RplNotFinite { levels });
        }
        if let RplProfile::StepDown { high, low } = self.rpl {
            if high == low {
                return Err(FeederError::RplStepDownFlat);
            }
        }
        if let Some(&level) = levels.iter().find(|l| **l < 0.0) {
            return Err(FeederError::RplNegative { level, levels });
        }
        if let InitialTemperatures::Constant(x) = self.initial_temperatures {
            if !x.is_finite() {
                return out_of_range("env.initial_temperatures.constant", "finite", x);
            }
        }
        if let Some(every) = self.u_redraw_every {
            if self.init != InitMode::Stochastic {
                return Err(FeederError::RedrawNeedsStochastic);
            }
            let n = every / self.dt;
            if !(every > 0.0 && every.is_finite())
                || n.round() < 1.0
                || (n - n.round()).abs() > 1e-9 * n.max(1.0)
            {
                return Err(FeederError::RedrawNotWholeSteps { every, dt: self.dt });
            }
        }
        self.validate_physics()
    }

    /// The feeder's parameters as this config sets them must make physical
    /// sense ([`tcl_model::FeederParams::validate`]: `R`, `C`, `g0` > 0, a
    /// dead band with `theta_min < theta_max`, `u` in [0, 1], `range >= 0`,
    /// `T_v > 0`, `0 < v_min <= v_max`), checked on the paper's 20 TCLs
    /// before anything runs; the model checks them again for its own size
    /// when the environment is compiled ([`simulator::Simulator::check_parameters`]).
    fn validate_physics(&self) -> Result<(), FeederError> {
        let mut p = tcl_model::FeederParams::default();
        let rpl = self.rpl_parameters();
        let user = self.parameters.iter().map(|(k, v)| (k.as_str(), *v));
        for (name, value) in rpl.iter().copied().chain(user) {
            if let Err(e) = p.set(name, value) {
                // Names the feeder does not know are the simulator's to
                // report (with suggestions); only values matter here.
                if !matches!(e, tcl_model::ModelError::UnknownParameter { .. }) {
                    return Err(FeederError::Parameter {
                        name: name.to_string(),
                        source: e,
                    });
                }
            }
        }
        p.validate()
            .map_err(|source| FeederError::Unphysical { source })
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

/// The `[randomize]` key of the stochastic `u` in the feeder's `env.toml`.
pub const U_KEY: &str = "tcl*.u";

/// `[randomize]` keys of the random initial states. Written `tcl[*]` so that
/// they sort after [`U_KEY`] (`[` > `*`): draws follow key order, so the
/// `u`s of a variant with random initial states are the defaults' `u`s.
pub const THETA_START_KEY: &str = "tcl[*].theta_start";
/// See [`THETA_START_KEY`]: sorts after [`U_KEY`] (and before the temperatures).
pub const ON_START_KEY: &str = "tcl[*].on_start";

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

/// `binning` with its fixed bounds (equal width) scaled by `factor`.
fn scaled_binning(binning: &Binning, factor: f64) -> Binning {
    match binning {
        Binning::EqualWidth(e) if factor != 1.0 => Binning::EqualWidth(EqualWidthBins {
            lo: e.lo * factor,
            hi: e.hi * factor,
            n: e.n,
        }),
        b => b.clone(),
    }
}

/// The history binning of data-driven strategies (the paper's default
/// equal-width bins) for a feeder of `n_tcl` TCLs.
pub fn history_binning(n_tcl: usize) -> Binning {
    scaled_binning(
        &Binning::EqualWidth(EqualWidthBins::default()),
        tcl_factor(n_tcl),
    )
}

/// `n_tcl / 20`: the settings of this module are the paper's, for 20 TCLs.
fn tcl_factor(n_tcl: usize) -> f64 {
    n_tcl as f64 / PAPER_TCLS as f64
}

impl EnvConfig {
    /// The initial-state settings as `[parameters]` and `[randomize]` of `s`.
    fn add_initial_state(&self, s: &mut EnvSpec) {
        let band = tcl_model::TclParams::default();
        match self.initial_temperatures {
            InitialTemperatures::Grid => {}
            InitialTemperatures::Constant(x) => {
                s.parameters
                    .insert("tcl*.theta_start".into(), ParamValue::Number(x));
            }
            InitialTemperatures::Uniform => {
                s.randomize.insert(
                    THETA_START_KEY.into(),
                    Distribution::Uniform([band.theta_min, band.theta_max]),
                );
            }
        }
        if self.initial_switches == InitialSwitches::Random {
            s.randomize
                .insert(ON_START_KEY.into(), Distribution::Choice(vec![0.0, 1.0]));
        }
    }

    /// The same episodes as an environment file for the paper's 20 TCLs
    /// (see [`EnvConfig::to_spec_for`]).
    pub fn to_spec(&self, seed: u64, binning: &Binning) -> Result<EnvSpec, FeederError> {
        self.to_spec_for(seed, binning, PAPER_TCLS)
    }

    /// The same episodes as an environment file (the base is
    /// [`feeder_env`]), observing `P_ref` (levels of the RPL
    /// profile) and `P_total` binned by `binning`, on a feeder of `n_tcl`
    /// TCLs.
    ///
    /// The reference powers and equal-width APL bins of these settings are
    /// the paper's, for 20 TCLs; on a feeder of another size they are
    /// scaled by `n_tcl / 20` (our choice: the same reference per TCL,
    /// 0.06 p.u., as `modelica/TCLGrid.mo`'s default, and the same relative
    /// bins). At 20 TCLs nothing is scaled. An environment file (`--env`)
    /// takes every value as written instead.
    pub fn to_spec_for(
        &self,
        seed: u64,
        binning: &Binning,
        n_tcl: usize,
    ) -> Result<EnvSpec, FeederError> {
        self.validate()?;
        if n_tcl == 0 {
            return Err(FeederError::NoTcl);
        }
        let factor = tcl_factor(n_tcl);
        let scale = |x: f64| if n_tcl == PAPER_TCLS { x } else { x * factor };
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
            let value = if name == "t_ref_step" {
                value
            } else {
                scale(value)
            };
            params.insert(name.to_string(), ParamValue::Number(value));
        }
        for (name, &value) in &self.parameters {
            params.insert(feeder_key(name), ParamValue::Number(value));
        }
        s.parameters = params;
        if self.init == InitMode::Deterministic {
            s.randomize.clear();
        }
        self.add_initial_state(&mut s);
        if let Some(every) = self.u_redraw_every {
            s.resample.insert(U_KEY.to_string(), every);
        }
        s.action[0].values = self.actions.clone();
        // The observation ranges (the Python module's Box) are powers too:
        // scaled like the references, then P_ref's widened to its levels.
        let levels: Vec<f64> = self.rpl.levels().into_iter().map(scale).collect();
        for o in &mut s.observation {
            if let Some([lo, hi]) = &mut o.range {
                *lo = scale(*lo);
                *hi = scale(*hi);
            }
        }
        if let Some([lo, hi]) = &mut s.observation[0].range {
            for &l in &levels {
                *lo = lo.min(l);
                *hi = hi.max(l);
            }
        }
        s.observation[0].levels = Some(levels);
        if n_tcl != PAPER_TCLS {
            s.observation[1].history_bins = Some(bin_spec(&history_binning(n_tcl)));
        }
        s.observation[1].bins = Some(bin_spec(&if n_tcl == PAPER_TCLS {
            binning.clone()
        } else {
            scaled_binning(binning, factor)
        }));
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
    fn json_settings_override_the_defaults_and_unknown_names_get_a_suggestion() {
        let cfg = EnvConfig::from_json_settings(r#"{"length": 100.0}"#).unwrap();
        assert_eq!(cfg.length, 100.0);
        assert_eq!(cfg.dt, EnvConfig::default().dt);
        let e = EnvConfig::from_json_settings(r#"{"lenght": 100.0}"#).unwrap_err();
        assert!(
            e.to_string().starts_with(
                "unknown feeder setting `lenght` (did you mean `length`?) (settings: "
            ),
            "{e}"
        );
        let e = EnvConfig::from_json_settings(r#"{"length": "long"}"#).unwrap_err();
        assert!(matches!(e, FeederError::SettingsJson(_)), "{e:?}");
        assert!(
            error_text::chain(&e).starts_with("feeder settings: "),
            "{e}"
        );
    }

    #[test]
    fn the_example_env_file_is_a_byte_equal_copy_of_the_library_s() {
        let example =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/feeder/env.toml");
        let text = std::fs::read_to_string(&example).unwrap();
        assert!(
            text == FEEDER_ENV_TOML,
            "{} differs from crates/feeder/env.toml: copy the library's file there",
            example.display()
        );
    }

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
        let high = EnvConfig {
            rpl: RplProfile::Constant { height: 5.0 },
            ..EnvConfig::default()
        }
        .to_spec(0, &Binning::default())
        .unwrap();
        assert_eq!(
            high.observation[0].range,
            Some([0.0, 5.0]),
            "range covers the RPL"
        );
    }

    /// The refusal as the CLI and Python print it (with its cause).
    fn refused(cfg: EnvConfig) -> String {
        error_text::chain(&cfg.validate().unwrap_err())
    }

    #[test]
    fn refusals_are_variants_that_name_the_key_and_value_and_say_why_once() {
        let with = |name: &str, value: f64| EnvConfig {
            parameters: BTreeMap::from([(name.to_string(), value)]),
            ..EnvConfig::default()
        };
        let e = EnvConfig {
            dt: -1.0,
            ..EnvConfig::default()
        }
        .validate()
        .unwrap_err();
        assert!(
            matches!(e, FeederError::OutOfRange { key: "env.dt", allowed: "> 0", got } if got == -1.0),
            "{e:?}"
        );
        assert_eq!(
            e.to_string(),
            "invalid configuration: env.dt must be > 0, got -1"
        );
        let e = EnvConfig {
            length: 7.5,
            ..EnvConfig::default()
        }
        .validate()
        .unwrap_err();
        assert!(
            matches!(e, FeederError::LengthNotWholeSteps { length, .. } if length == 7.5),
            "{e:?}"
        );
        let bad_value = with("C", f64::NAN).validate().unwrap_err();
        assert!(
            matches!(&bad_value, FeederError::Parameter { name, .. } if name == "C"),
            "{bad_value:?}"
        );
        let unphysical = with("C", -2.0).validate().unwrap_err();
        assert!(
            matches!(unphysical, FeederError::Unphysical { .. }),
            "{unphysical:?}"
        );
        for e in [&bad_value, &unphysical] {
            assert_eq!(error_text::repeated_cause(e), None, "{e}");
            assert!(error_text::chain(e).len() > e.to_string().len(), "{e}");
        }
        let e = EnvConfig::default()
            .to_spec_for(0, &Binning::default(), 0)
            .unwrap_err();
        assert!(matches!(e, FeederError::NoTcl), "{e:?}");
    }

    #[test]
    fn settings_without_physical_sense_are_refused() {
        let with = |name: &str, value: f64| EnvConfig {
            parameters: BTreeMap::from([(name.to_string(), value)]),
            ..EnvConfig::default()
        };
        let e = refused(EnvConfig {
            rpl: RplProfile::Constant { height: -5.0 },
            ..EnvConfig::default()
        });
        assert!(e.contains("cannot be negative") && e.contains("-5"), "{e}");
        let e = refused(EnvConfig {
            rpl: RplProfile::StepDown {
                high: 1.4,
                low: -1.0,
            },
            ..EnvConfig::default()
        });
        assert!(e.contains("cannot be negative"), "{e}");
        let e = refused(with("C", -2.0));
        assert!(e.contains("tcl[1].C") && e.contains("-2"), "{e}");
        let e = refused(with("tcl7.C", 0.0));
        assert!(e.contains("tcl[7].C"), "{e}");
        let e = refused(with("theta_min", 21.0));
        assert!(e.contains("theta_max") && e.contains("theta_min"), "{e}");
        let e = refused(EnvConfig {
            parameters: BTreeMap::from([
                ("tcl2.theta_min".to_string(), 22.0),
                ("tcl2.theta_max".to_string(), 21.0),
            ]),
            ..EnvConfig::default()
        });
        assert!(e.contains("tcl[2].theta_max"), "{e}");
        for (name, value) in [
            ("R", 0.0),
            ("R", -200.0),
            ("g0", 0.0),
            ("g0", -0.1),
            ("u", 1.5),
            ("T_v", 0.0),
        ] {
            let e = refused(with(name, value));
            assert!(e.contains(name), "{name} = {value}: {e}");
        }
        let e = refused(EnvConfig {
            dt: -1.0,
            ..EnvConfig::default()
        });
        assert!(e.contains("env.dt"), "{e}");
        // worded as every refused configuration is, by the CLI and Python
        assert!(e.starts_with("invalid configuration: env.dt"), "{e}");
        // Sensible changes still pass, names the feeder does not know are
        // left to the simulator.
        with("theta_a", 30.0).validate().unwrap();
        with("tcl3.C", 2.5).validate().unwrap();
        with("not_a_parameter", 1.0).validate().unwrap();
    }

    #[test]
    fn settings_for_another_feeder_size_scale_references_and_power_bins_by_n_over_20() {
        let cfg = EnvConfig {
            rpl: RplProfile::StepDown {
                high: 1.4,
                low: 1.1,
            },
            ..EnvConfig::default()
        };
        let paper = cfg.to_spec(0, &Binning::default()).unwrap();
        assert_eq!(paper, cfg.to_spec_for(0, &Binning::default(), 20).unwrap());
        let big = cfg.to_spec_for(0, &Binning::default(), 200).unwrap();
        let num = |s: &EnvSpec, k: &str| match &s.parameters[k] {
            ParamValue::Number(x) => *x,
            other => panic!("{k}: {other:?}"),
        };
        for name in ["P_ref_height", "P_ref_step"] {
            assert!(
                (num(&big, name) - 10.0 * num(&paper, name)).abs() < 1e-12,
                "{name}"
            );
        }
        // the time of the step is not a power
        assert_eq!(num(&big, "t_ref_step"), num(&paper, "t_ref_step"));
        assert_eq!(big.observation[0].levels, Some(vec![14.0, 11.0]));
        assert_eq!(big.observation[0].range, Some([0.0, 40.0]));
        assert_eq!(big.observation[1].range, Some([0.0, 40.0]));
        assert_eq!(
            big.observation[1].bins,
            Some(BinSpec::EqualWidth {
                lo: 1.0,
                hi: 17.0,
                n: 100
            })
        );
        assert_eq!(
            big.observation[1].history_bins,
            Some(BinSpec::EqualWidth {
                lo: 1.0,
                hi: 17.0,
                n: 100
            })
        );
        // data-driven binnings have no fixed bounds to scale
        let fd = cfg.to_spec_for(0, &Binning::FreedmanDiaconis, 200).unwrap();
        assert_eq!(fd.observation[1].bins, Some(BinSpec::FreedmanDiaconis));
        assert!(cfg.to_spec_for(0, &Binning::default(), 0).is_err());
    }

    fn native_env(cfg: &EnvConfig) -> agent::Env<tcl_model::NativeFeeder> {
        let spec = cfg.to_spec(0, &Binning::default()).unwrap();
        agent::Env::from_spec(tcl_model::NativeFeeder::new(20), &spec).unwrap()
    }

    fn read(env: &agent::Env<tcl_model::NativeFeeder>, pattern: &str) -> Vec<f64> {
        let mut sim = env.simulator().clone();
        let ids = simulator::Simulator::variables(&sim).expand(pattern);
        let mut out = vec![0.0; ids.len()];
        simulator::Simulator::get(&mut sim, &ids, &mut out).unwrap();
        out
    }

    #[test]
    fn initial_state_settings_become_parameters_and_draws_after_the_us() {
        let cfg = EnvConfig {
            initial_temperatures: InitialTemperatures::Uniform,
            initial_switches: InitialSwitches::Random,
            ..EnvConfig::default()
        };
        let s = cfg.to_spec(0, &Binning::default()).unwrap();
        let keys: Vec<&str> = s.randomize.keys().map(String::as_str).collect();
        assert_eq!(keys, [U_KEY, ON_START_KEY, THETA_START_KEY], "draw order");
        assert_eq!(
            s.randomize[THETA_START_KEY],
            Distribution::Uniform([19.75, 20.25])
        );
        let mut env = native_env(&cfg);
        env.reset(17).unwrap();
        // the u draws are the defaults' (paired comparisons)
        assert_eq!(read(&env, "tcl[*].u"), tcl_model::stochastic_u(17, 20));
        let theta = read(&env, "tcl[*].theta_start");
        assert!(
            theta.iter().all(|t| (19.75..20.25).contains(t)),
            "{theta:?}"
        );
        assert_eq!(read(&env, "tcl[*].theta"), theta);
        let on = read(&env, "tcl[*].on");
        assert!(on.iter().all(|&x| x == 0.0 || x == 1.0));
        assert!(on.contains(&0.0) && on.contains(&1.0), "{on:?}");
        env.reset(18).unwrap();
        assert_ne!(
            read(&env, "tcl[*].theta_start"),
            theta,
            "a new draw per episode"
        );

        // deterministic: only the initial-state draws; constant temperatures
        let det = EnvConfig {
            init: InitMode::Deterministic,
            initial_temperatures: InitialTemperatures::Constant(20.1),
            ..EnvConfig::default()
        };
        let s = det.to_spec(0, &Binning::default()).unwrap();
        assert!(s.randomize.is_empty());
        assert_eq!(s.parameters["tcl*.theta_start"], ParamValue::Number(20.1));
        let mut env = native_env(&det);
        env.reset(0).unwrap();
        assert_eq!(read(&env, "tcl[*].theta"), vec![20.1; 20]);
        assert_eq!(read(&env, "tcl[*].u"), vec![0.0; 20]);
        let bad = EnvConfig {
            initial_temperatures: InitialTemperatures::Constant(f64::NAN),
            ..EnvConfig::default()
        };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn u_redrawn_every_t_u_continues_the_episode_generator_and_holds_in_between() {
        use rand::{Rng, SeedableRng};
        let cfg = EnvConfig {
            u_redraw_every: Some(10.0),
            ..EnvConfig::default()
        };
        let s = cfg.to_spec(0, &Binning::default()).unwrap();
        assert_eq!(s.resample[U_KEY], 10.0);
        let mut env = native_env(&cfg);
        env.reset(5).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut next = || (0..20).map(|_| rng.gen::<f64>()).collect::<Vec<f64>>();
        let first = next();
        assert_eq!(read(&env, "tcl[*].u"), first);
        for _ in 0..9 {
            env.step(2).unwrap();
            assert_eq!(read(&env, "tcl[*].u"), first, "held between re-draws");
        }
        env.step(2).unwrap(); // t = 10
        let second = next();
        assert_eq!(read(&env, "tcl[*].u"), second);
        for _ in 0..10 {
            env.step(2).unwrap();
        }
        assert_eq!(read(&env, "tcl[*].u"), next(), "t = 20");
        // the next episode starts from its own seed again
        env.reset(5).unwrap();
        assert_eq!(read(&env, "tcl[*].u"), first);

        for bad in [
            EnvConfig {
                u_redraw_every: Some(2.5),
                dt: 5.0,
                ..EnvConfig::default()
            },
            EnvConfig {
                u_redraw_every: Some(10.0),
                init: InitMode::Deterministic,
                ..EnvConfig::default()
            },
            EnvConfig {
                u_redraw_every: Some(0.0),
                ..EnvConfig::default()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }

    #[test]
    fn redrawing_a_fixed_parameter_is_rejected_with_the_reason() {
        // The toy model's u is a fixed parameter (the exported FMU's and the
        // native feeder's are tunable: crates/feeder/tests/parity.rs).
        let mut s = EnvConfig {
            u_redraw_every: Some(10.0),
            ..EnvConfig::default()
        }
        .to_spec(0, &Binning::default())
        .unwrap();
        s.simulator = None;
        let e = agent::Env::from_spec(agent::mock::ToySim::default(), &s)
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("resample") && e.contains("cannot be changed during a run"),
            "{e}"
        );
        s.resample.insert("nothing*".into(), 1.0);
        let e = agent::Env::from_spec(tcl_model::NativeFeeder::new(20), &s)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("not a key of [randomize]"), "{e}");
    }
}
