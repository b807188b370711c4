//! The environment file (`env.toml`): which model, the episode's time grid,
//! parameters, per-episode random draws, actions, observations and their
//! bins, reward / done / metric expressions, and every hyperparameter of the
//! experiments run on it. Field by field in `docs/env-config.md`;
//! `tclrl env template` prints a commented example.

use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;

use serde::de::{self, MapAccess, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize};
use simulator::ResetStrategy;

use crate::qlearn::QLearnerConfig;

/// A Modelica source exported to an FMU on demand (and cached).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelicaSource {
    /// The `.mo` file, relative to the environment file.
    pub file: PathBuf,
    /// The class to export, e.g. `CartPole`.
    pub model: String,
}

/// Which FMI interface of an FMU runs the episodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FmuInterface {
    /// Co-Simulation: the FMU's own solver steps it (the default when the
    /// FMU has this interface).
    Cs,
    /// Model Exchange: tclrl's integrator (`me-driver`) steps it (the
    /// default for an FMU with this interface only).
    Me,
}

/// How episodes are restarted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ResetChoice {
    /// From the model's capabilities: a snapshot after initialisation when
    /// the model can take one and every randomized variable is an input,
    /// else `reset`, else `reinstantiate`. (A tunable parameter may feed
    /// what initialisation computes; `Snapshot` sets it after restoring.)
    #[default]
    Auto,
    Snapshot,
    Reset,
    Reinstantiate,
}

impl ResetChoice {
    pub fn fixed(self) -> Option<ResetStrategy> {
        match self {
            ResetChoice::Auto => None,
            ResetChoice::Snapshot => Some(ResetStrategy::Snapshot),
            ResetChoice::Reset => Some(ResetStrategy::Reset),
            ResetChoice::Reinstantiate => Some(ResetStrategy::Reinstantiate),
        }
    }
}

/// The episode's time grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimeSpec {
    /// Communication step (s): the agent acts once per step.
    pub step: f64,
    /// Start of the episode window; with `start > 0` the model is first
    /// simulated from 0 with the `warmup` action.
    #[serde(default)]
    pub start: f64,
    /// Steps per episode (or give `stop`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steps: Option<usize>,
    /// End of the episode window (instead of `steps`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stop: Option<f64>,
    /// Action values (by variable) set before initialisation and held
    /// during the warm-up from 0 to `start`.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub warmup: BTreeMap<String, f64>,
}

/// A parameter value: a number, a Boolean, or a constant expression
/// (`"85*pi/180"`, may use `[constants]`).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum ParamValue {
    Number(f64),
    Bool(bool),
    Expression(String),
}

/// By hand rather than `untagged`, whose error names no type ("data did
/// not match any variant of untagged enum").
impl<'de> Deserialize<'de> for ParamValue {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = ParamValue;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str(
                    "a number, a Boolean or a constant expression in a string (\"85 * deg\")",
                )
            }
            fn visit_f64<E: de::Error>(self, x: f64) -> Result<ParamValue, E> {
                Ok(ParamValue::Number(x))
            }
            fn visit_i64<E: de::Error>(self, x: i64) -> Result<ParamValue, E> {
                Ok(ParamValue::Number(x as f64))
            }
            fn visit_u64<E: de::Error>(self, x: u64) -> Result<ParamValue, E> {
                Ok(ParamValue::Number(x as f64))
            }
            fn visit_bool<E: de::Error>(self, b: bool) -> Result<ParamValue, E> {
                Ok(ParamValue::Bool(b))
            }
            fn visit_str<E: de::Error>(self, e: &str) -> Result<ParamValue, E> {
                Ok(ParamValue::Expression(e.to_string()))
            }
        }
        d.deserialize_any(V)
    }
}

/// A list of numbers, with a message that says so.
fn numbers<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    struct V;
    impl<'de> Visitor<'de> for V {
        type Value = Vec<f64>;
        fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
            f.write_str("a list of numbers, e.g. [-15.0, 15.0]")
        }
        fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> Result<Vec<f64>, A::Error> {
            Vec::<f64>::deserialize(de::value::SeqAccessDeserializer::new(seq))
        }
    }
    d.deserialize_any(V)
}

/// A value drawn at every reset from the episode seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Distribution {
    /// `[a, b)`: `a + (b - a) * U`, `U` a uniform f64 in [0, 1).
    Uniform([f64; 2]),
    /// `[mean, std]` (Box-Muller on two uniforms).
    Normal([f64; 2]),
    /// One of the values, uniformly.
    Choice(Vec<f64>),
}

/// One action variable and its discrete values. Several action variables
/// span the product of their values (the first varies slowest).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionSpec {
    /// An input or a tunable parameter of the model.
    pub variable: String,
    #[serde(deserialize_with = "numbers")]
    pub values: Vec<f64>,
    /// Label in outputs (column of constant-action episodes, Q-table
    /// headers); default: the variable's name.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
}

/// Bins of one observed variable for tabular agents. Every strategy is a
/// set of increasing inner edges with open-ended outer bins.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "strategy", rename_all = "snake_case", deny_unknown_fields)]
pub enum BinSpec {
    /// `n` bins of equal width on `[lo, hi]`.
    EqualWidth { lo: f64, hi: f64, n: usize },
    /// Explicit inner edges (strictly increasing).
    Edges { edges: Vec<f64> },
    /// Freedman-Diaconis width over historical data.
    FreedmanDiaconis,
    /// Edges at the `q, 2q, ...` quantiles of historical data.
    Quantile { q: f64 },
    /// `n` equal-width bins over historical data, shifted so that the
    /// reference is an edge: one bin set per level of the `reference`
    /// observation (the feeder's RPL).
    ReferenceEdge { n: usize, reference: String },
}

/// Most bins (or levels) of one observation: a state digit beyond that is
/// a typo, not a tabular agent.
pub const MAX_BINS: usize = 1_000_000;

/// Most discrete actions (the product of the action variables' value
/// counts): each is a column of the Q table and a candidate of sweeps.
pub const MAX_ACTIONS: usize = 1_000_000;

impl BinSpec {
    pub fn needs_history(&self) -> bool {
        matches!(
            self,
            BinSpec::FreedmanDiaconis | BinSpec::Quantile { .. } | BinSpec::ReferenceEdge { .. }
        )
    }

    /// The most bins this strategy can make; `None` when only the data
    /// tells (Freedman-Diaconis).
    pub fn max_bins(&self) -> Option<u64> {
        match self {
            BinSpec::EqualWidth { n, .. } | BinSpec::ReferenceEdge { n, .. } => Some(*n as u64),
            BinSpec::Edges { edges } => Some(edges.len() as u64 + 1),
            BinSpec::FreedmanDiaconis => None,
            // NaN and q <= 0 saturate (q is checked on its own).
            BinSpec::Quantile { q } => {
                Some(((1.0 / q - 1e-9).floor().max(0.0) as u64).saturating_add(1))
            }
        }
    }
}

/// A variable the agent observes: with `levels` its state digit is the
/// index of the nearest level; with `bins` the bin index.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObservationSpec {
    pub variable: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub levels: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bins: Option<BinSpec>,
    /// Bins used while collecting Q-learning history for data-driven `bins`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub history_bins: Option<BinSpec>,
    /// `[low, high]`: the bounds of the variable, for front ends that
    /// declare an observation space (the Python module's Gymnasium `Box`);
    /// unbounded without it. Not a clip: the agent sees the model's values.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range: Option<[f64; 2]>,
}

/// When a true `done` ends the episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum DoneEnds {
    /// In every episode.
    #[default]
    Always,
    /// Only in learning episodes: evaluation episodes run the whole window
    /// (the step still gets `reward_on_done`). The feeder's choice.
    Training,
    /// Never (the step still gets `reward_on_done`).
    Never,
}

/// How per-sample metric values make the episode's metric.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Aggregate {
    #[default]
    Mean,
    Sum,
    Last,
}

/// Reward, termination and metric.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeSpec {
    /// Reward of a step, over the values at its end.
    pub reward: String,
    /// The step ends the episode when this holds (nonzero).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub done: Option<String>,
    /// Reward of a step where `done` holds (or the model terminated);
    /// default: the `reward` expression.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reward_on_done: Option<f64>,
    #[serde(default)]
    pub done_ends: DoneEnds,
    /// Evaluated at every sample (the initial one included) and aggregated
    /// into the episode's metric; default: the reward.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub metric: Option<String>,
    /// Column name of the metric in `episodes.csv`.
    #[serde(default = "default_metric_name")]
    pub metric_name: String,
    #[serde(default)]
    pub metric_aggregate: Aggregate,
    /// Extra variables written to the trajectories.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub record: Vec<String>,
}

fn default_metric_name() -> String {
    "metric".into()
}

/// A constant action: one value (one action variable) or one per action
/// variable.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum ActionValue {
    Scalar(f64),
    Vector(Vec<f64>),
}

/// By hand rather than `untagged` (see [`ParamValue`]).
impl<'de> Deserialize<'de> for ActionValue {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = ActionValue;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number or a list of numbers (one per action variable)")
            }
            fn visit_f64<E: de::Error>(self, x: f64) -> Result<ActionValue, E> {
                Ok(ActionValue::Scalar(x))
            }
            fn visit_i64<E: de::Error>(self, x: i64) -> Result<ActionValue, E> {
                Ok(ActionValue::Scalar(x as f64))
            }
            fn visit_u64<E: de::Error>(self, x: u64) -> Result<ActionValue, E> {
                Ok(ActionValue::Scalar(x as f64))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> Result<ActionValue, A::Error> {
                Vec::<f64>::deserialize(de::value::SeqAccessDeserializer::new(seq))
                    .map(ActionValue::Vector)
            }
        }
        d.deserialize_any(V)
    }
}

impl ActionValue {
    pub fn values(&self) -> Vec<f64> {
        match self {
            ActionValue::Scalar(x) => vec![*x],
            ActionValue::Vector(v) => v.clone(),
        }
    }
}

/// Where the historical data of data-driven bins comes from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "source", rename_all = "snake_case", deny_unknown_fields)]
pub enum HistorySpec {
    /// The samples of the best constant action's selection episodes.
    #[default]
    CompetingApproach,
    /// The samples of the first `episodes` Q-learning episodes under the
    /// observations' `history_bins`, per repeat.
    QLearning { episodes: usize },
}

/// The best constant action, selected on its own episodes and measured on
/// the test episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CompetingSpec {
    #[serde(default)]
    pub enabled: bool,
    /// Candidates (default: every action of the action space).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub values: Vec<ActionValue>,
    #[serde(default = "fifty")]
    pub select_episodes: usize,
}

impl Default for CompetingSpec {
    fn default() -> Self {
        CompetingSpec {
            enabled: false,
            values: Vec::new(),
            select_episodes: 50,
        }
    }
}

fn fifty() -> usize {
    50
}

/// Q-learning runs: `repeats` x (`train_episodes` + `test_episodes`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainSpec {
    pub repeats: usize,
    pub train_episodes: usize,
    pub test_episodes: usize,
    /// Moving-average window of the training curve.
    pub smoothing_window: usize,
    /// Also run the `[baseline]` action on the test episodes.
    pub baseline: bool,
    pub competing: CompetingSpec,
    pub history: HistorySpec,
    /// Steps of the test episodes when they differ from training.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub test_steps: Option<usize>,
}

impl Default for TrainSpec {
    fn default() -> Self {
        TrainSpec {
            repeats: 5,
            train_episodes: 100,
            test_episodes: 50,
            smoothing_window: 20,
            baseline: false,
            competing: CompetingSpec::default(),
            history: HistorySpec::default(),
            test_steps: None,
        }
    }
}

/// Constant actions, `episodes` each; the best re-measured on
/// `evaluate_episodes` fresh ones.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SweepSpec {
    /// Default: every action of the action space.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub values: Vec<ActionValue>,
    pub episodes: usize,
    pub evaluate_episodes: usize,
}

impl Default for SweepSpec {
    fn default() -> Self {
        SweepSpec {
            values: Vec::new(),
            episodes: 50,
            evaluate_episodes: 50,
        }
    }
}

/// The constant-action baseline (e.g. the uncontrolled system).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BaselineSpec {
    /// Value of each action variable (default: 0 for every one).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub action: BTreeMap<String, f64>,
    pub episodes: usize,
}

impl Default for BaselineSpec {
    fn default() -> Self {
        BaselineSpec {
            action: BTreeMap::new(),
            episodes: 50,
        }
    }
}

/// Everything an environment file holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvSpec {
    /// An FMU, relative to the environment file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fmu: Option<PathBuf>,
    /// Or a Modelica source exported on demand.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub modelica: Option<ModelicaSource>,
    /// Or a built-in model: `native-feeder`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub simulator: Option<String>,
    /// The FMU's interface: `"cs"` or `"me"` (default: Co-Simulation when
    /// the FMU has it, else Model Exchange). Not for built-in models.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interface: Option<FmuInterface>,
    /// Master seed of every experiment.
    #[serde(default)]
    pub seed: u64,
    #[serde(default)]
    pub reset: ResetChoice,
    pub time: TimeSpec,
    /// Named numbers usable in every expression.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub constants: BTreeMap<String, f64>,
    /// Start values set before initialisation after every reset; keys are
    /// names or glob patterns (`tcl*.u`), expanded in declaration order.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub parameters: BTreeMap<String, ParamValue>,
    /// Values drawn at every reset from the episode seed, in key order
    /// (and declaration order within a pattern).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub randomize: BTreeMap<String, Distribution>,
    /// `[randomize]` keys re-drawn during the episode, every so many seconds
    /// of simulated time (sample and hold; a whole number of `time.step`s):
    /// at every communication point `t = j * period` (j >= 1) the key's
    /// variables get fresh draws from the episode's generator, continuing
    /// its stream. The variables must be settable during a run (inputs or
    /// tunable parameters, e.g. the native feeder's `tcl[N].u`).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub resample: BTreeMap<String, f64>,
    #[serde(deserialize_with = "one_or_many")]
    pub action: Vec<ActionSpec>,
    #[serde(default)]
    pub observation: Vec<ObservationSpec>,
    pub episode: EpisodeSpec,
    #[serde(default)]
    pub qlearning: QLearnerConfig,
    #[serde(default)]
    pub train: TrainSpec,
    #[serde(default)]
    pub sweep: SweepSpec,
    #[serde(default)]
    pub baseline: BaselineSpec,
}

/// One `[action]` table or a list of `[[action]]` tables; by hand rather
/// than `untagged`, so that an error inside a table (a mistyped `values`)
/// is reported as itself.
fn one_or_many<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<ActionSpec>, D::Error> {
    struct V;
    impl<'de> Visitor<'de> for V {
        type Value = Vec<ActionSpec>;
        fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
            f.write_str("an [action] table or a list of [[action]] tables")
        }
        fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<Vec<ActionSpec>, A::Error> {
            ActionSpec::deserialize(de::value::MapAccessDeserializer::new(map)).map(|a| vec![a])
        }
        fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> Result<Vec<ActionSpec>, A::Error> {
            Vec::<ActionSpec>::deserialize(de::value::SeqAccessDeserializer::new(seq))
        }
    }
    d.deserialize_any(V)
}

impl EnvSpec {
    /// Parse an environment file's text (structure only; see
    /// [`crate::check`] for the checks against the model).
    pub fn from_toml(text: &str) -> Result<EnvSpec, toml::de::Error> {
        toml::from_str(text)
    }

    /// Steps per episode from `time.steps` or `time.stop`.
    pub fn steps(&self) -> Option<usize> {
        match (self.time.steps, self.time.stop) {
            (Some(n), _) => Some(n),
            (None, Some(stop)) => {
                let n = (stop - self.time.start) / self.time.step;
                Some(n.round().max(0.0) as usize)
            }
            (None, None) => None,
        }
    }

    /// Label of the action in outputs: the action's `name`, its variable,
    /// or `action` for several action variables.
    pub fn action_label(&self) -> String {
        match self.action.as_slice() {
            [a] => a.name.clone().unwrap_or_else(|| a.variable.clone()),
            _ => "action".into(),
        }
    }

    /// Number of discrete actions (product of the value counts; at most
    /// [`MAX_ACTIONS`] in a checked file).
    pub fn n_actions(&self) -> usize {
        self.action.iter().map(|a| a.values.len()).product()
    }

    /// [`EnvSpec::n_actions`], `None` when the product overflows.
    pub fn n_actions_checked(&self) -> Option<u64> {
        self.action
            .iter()
            .try_fold(1u64, |n, a| n.checked_mul(a.values.len() as u64))
    }

    /// Rows of the Q table as far as the file tells: the product of every
    /// observation's levels or bins (data-driven bins at their most, the
    /// larger of `bins` and `history_bins`; Freedman-Diaconis bins, known
    /// only from the data, count 1). `None` when the product overflows.
    pub fn known_states(&self) -> Option<u64> {
        self.observation.iter().try_fold(1u64, |n, o| {
            let digit = match (&o.levels, &o.bins) {
                (Some(l), _) => l.len() as u64,
                (None, Some(b)) => {
                    let of = |b: &BinSpec| b.max_bins().unwrap_or(1);
                    of(b).max(o.history_bins.as_ref().map_or(1, of))
                }
                (None, None) => 1,
            };
            n.checked_mul(digit.max(1))
        })
    }

    /// The values of action `a` (one per action variable; the first
    /// variable varies slowest).
    pub fn action_values(&self, mut a: usize) -> Vec<f64> {
        let mut out = vec![0.0; self.action.len()];
        for (i, spec) in self.action.iter().enumerate().rev() {
            let n = spec.values.len().max(1);
            out[i] = spec.values[a % n];
            a /= n;
        }
        out
    }

    /// Every action of the action space as constant values.
    pub fn all_action_values(&self) -> Vec<Vec<f64>> {
        (0..self.n_actions())
            .map(|a| self.action_values(a))
            .collect()
    }

    /// The baseline's constant action (0 for unnamed variables).
    pub fn baseline_values(&self) -> Vec<f64> {
        self.action
            .iter()
            .map(|a| {
                self.baseline
                    .action
                    .get(&a.variable)
                    .copied()
                    .unwrap_or(0.0)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_action_table_or_many_and_product_space() {
        let one = r#"
            [time]
            step = 1.0
            steps = 10
            [action]
            variable = "f"
            values = [-15.0, 15.0]
            [episode]
            reward = "1"
        "#;
        let s = EnvSpec::from_toml(one).unwrap();
        assert_eq!(s.action.len(), 1);
        assert_eq!(s.action_label(), "f");
        let many = r#"
            [time]
            step = 1.0
            stop = 10.0
            [[action]]
            variable = "a"
            values = [1.0, 2.0]
            [[action]]
            variable = "b"
            values = [10.0, 20.0, 30.0]
            [episode]
            reward = "1"
        "#;
        let s = EnvSpec::from_toml(many).unwrap();
        assert_eq!(s.n_actions(), 6);
        assert_eq!(s.action_values(0), [1.0, 10.0]);
        assert_eq!(s.action_values(4), [2.0, 20.0]);
        assert_eq!(s.steps(), Some(10));
        assert!(EnvSpec::from_toml(&many.replace("reward", "rewrd")).is_err());
    }

    #[test]
    fn mistyped_values_say_what_was_expected() {
        let base = r#"
            [time]
            step = 1.0
            steps = 10
            [parameters]
            m = 1.0
            [action]
            variable = "f"
            values = [-15.0, 15.0]
            [sweep]
            values = [1.0, [2.0]]
            [episode]
            reward = "1"
        "#;
        let s = EnvSpec::from_toml(base).unwrap();
        assert_eq!(
            s.sweep.values,
            [ActionValue::Scalar(1.0), ActionValue::Vector(vec![2.0])]
        );
        for (from, to, want) in [
            (
                "values = [-15.0, 15.0]",
                "values = \"x\"",
                "a list of numbers",
            ),
            (
                "values = [-15.0, 15.0]",
                "values = [\"x\"]",
                "invalid type: string",
            ),
            (
                "values = [1.0, [2.0]]",
                "values = [\"a\"]",
                "a number or a list of numbers",
            ),
            (
                "m = 1.0",
                "m = [1.0]",
                "a number, a Boolean or a constant expression",
            ),
            ("variable = \"f\"", "variable = 1", "invalid type: integer"),
        ] {
            let e = EnvSpec::from_toml(&base.replace(from, to))
                .unwrap_err()
                .to_string();
            assert!(e.contains(want) && !e.contains("untagged"), "{to}: {e}");
        }
    }

    #[test]
    fn tables_and_action_spaces_are_counted_without_overflow() {
        let mut s = EnvSpec::from_toml(
            r#"
            [time]
            step = 1.0
            steps = 10
            [action]
            variable = "f"
            values = [-15.0, 15.0]
            [[observation]]
            variable = "x"
            bins = { strategy = "equal_width", lo = 0, hi = 1, n = 100000 }
            [[observation]]
            variable = "y"
            levels = [1.0, 2.0]
            [[observation]]
            variable = "z"
            bins = { strategy = "freedman_diaconis" }
            [episode]
            reward = "1"
        "#,
        )
        .unwrap();
        assert_eq!(s.known_states(), Some(200_000));
        assert_eq!(s.n_actions_checked(), Some(2));
        for _ in 0..3 {
            s.observation.push(s.observation[0].clone());
        }
        assert_eq!(s.known_states(), None, "2e20 states");
        s.action[0].values = vec![0.0; 1 << 13];
        for _ in 0..4 {
            s.action.push(s.action[0].clone());
        }
        assert_eq!(s.n_actions_checked(), None, "2^65 actions");
        assert_eq!(BinSpec::Quantile { q: 0.1 }.max_bins(), Some(10));
        assert_eq!(BinSpec::Quantile { q: 0.0 }.max_bins(), Some(u64::MAX));
    }
}
