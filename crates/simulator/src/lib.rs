//! One named-variable simulator interface for everything the agent drives.
//!
//! An FMU (through `fmi2`, in `fmu-simulator`) and the native feeder (in
//! `tcl-model`) both implement [`Simulator`], so the reinforcement-learning
//! side (`agent`) knows a model only by its variables' names, causalities
//! and variabilities, exactly as an FMU's `modelDescription.xml` states them.
//!
//! Names are resolved once ([`VariableTable::lookup`], [`VariableTable::expand`])
//! to [`VarId`]s; the hot path (`set`, `step`, `get`) takes ids only.
//!
//! The life cycle follows FMI 2.0 co-simulation: values set after creation
//! or after [`Simulator::reset`] are start values; [`Simulator::initialize`]
//! starts the run at a time; [`Simulator::step`] advances one communication
//! step and says whether the model terminated itself ([`StepOutcome`]).
//! How an episode is restarted is the caller's choice among the
//! [`Capabilities`] of the model ([`ResetStrategy`]).

mod table;

use serde::{Deserialize, Serialize};

pub use table::{glob_match, VariableTable};

/// Index of a variable in its simulator's [`VariableTable`] (declaration order).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct VarId(pub u32);

impl VarId {
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// Value type of a variable; every value crosses the interface as `f64`
/// (Booleans as 0/1, Integers as whole numbers).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum VarType {
    Real,
    Integer,
    Boolean,
    /// Strings cannot be set or read through this interface.
    String,
}

/// FMI 2.0 `causality`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub enum Causality {
    Parameter,
    CalculatedParameter,
    Input,
    Output,
    Local,
    Independent,
}

/// FMI 2.0 `variability`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Variability {
    Constant,
    Fixed,
    Tunable,
    Discrete,
    Continuous,
}

impl std::fmt::Display for Causality {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Causality::Parameter => "parameter",
            Causality::CalculatedParameter => "calculatedParameter",
            Causality::Input => "input",
            Causality::Output => "output",
            Causality::Local => "local",
            Causality::Independent => "independent",
        })
    }
}

impl std::fmt::Display for Variability {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Variability::Constant => "constant",
            Variability::Fixed => "fixed",
            Variability::Tunable => "tunable",
            Variability::Discrete => "discrete",
            Variability::Continuous => "continuous",
        })
    }
}

/// What a model declares about one of its variables.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Variable {
    pub name: String,
    pub causality: Causality,
    pub variability: Variability,
    pub var_type: VarType,
    /// Declared start value, if any (Booleans as 0/1).
    pub start: Option<f64>,
    pub description: Option<String>,
}

impl Variable {
    /// May be given a value before initialisation (a start value): inputs,
    /// parameters and other non-constant variables with a start value.
    pub fn settable_before_init(&self) -> bool {
        self.var_type != VarType::String
            && self.variability != Variability::Constant
            && match self.causality {
                Causality::Input | Causality::Parameter => true,
                Causality::Output | Causality::Independent | Causality::CalculatedParameter => {
                    false
                }
                Causality::Local => self.start.is_some(),
            }
    }

    /// May be set between communication steps (FMI: inputs and tunable
    /// parameters): what an action or a post-initialisation draw may drive.
    pub fn settable_during_run(&self) -> bool {
        self.var_type != VarType::String
            && (self.causality == Causality::Input
                || (self.causality == Causality::Parameter
                    && self.variability == Variability::Tunable))
    }
}

/// What a model allows for restarting an episode and for running it in
/// parallel (FMI: `canGetAndSetFMUstate`, `canBeInstantiatedOnlyOncePerProcess`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Capabilities {
    /// The state after initialisation can be saved and restored.
    pub snapshot: bool,
    /// The model can be reset to its freshly created state.
    pub reset: bool,
    /// At most one live instance per process.
    pub one_instance_per_process: bool,
}

/// How an episode is restarted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ResetStrategy {
    /// Restore the state saved right after the first initialisation
    /// (`fmi2SetFMUstate`): no re-initialisation cost.
    Snapshot,
    /// Back to the freshly created state (`fmi2Reset`), set the start values
    /// again and initialise.
    Reset,
    /// Free the instance and create a new one, then as for `Reset`.
    Reinstantiate,
}

impl std::fmt::Display for ResetStrategy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ResetStrategy::Snapshot => "snapshot",
            ResetStrategy::Reset => "reset",
            ResetStrategy::Reinstantiate => "reinstantiate",
        })
    }
}

impl ResetStrategy {
    /// The cheapest strategy the model allows: a snapshot when the model can
    /// take one and nothing that varies between episodes needs a fresh
    /// initialisation (`per_episode_values_need_init == false`), else
    /// `Reset`, else `Reinstantiate`.
    pub fn choose(caps: Capabilities, per_episode_values_need_init: bool) -> ResetStrategy {
        if caps.snapshot && !per_episode_values_need_init {
            ResetStrategy::Snapshot
        } else if caps.reset {
            ResetStrategy::Reset
        } else {
            ResetStrategy::Reinstantiate
        }
    }

    /// Whether `caps` allow this strategy.
    pub fn allowed(self, caps: Capabilities) -> bool {
        match self {
            ResetStrategy::Snapshot => caps.snapshot,
            ResetStrategy::Reset => caps.reset,
            ResetStrategy::Reinstantiate => true,
        }
    }
}

/// How a communication step ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[must_use]
pub enum StepOutcome {
    /// The step completed; the run can go on.
    Continue,
    /// The model ended the run itself (FMI: `fmi2Discard` with
    /// `fmi2Terminated` true); no further step is possible.
    Terminated,
}

/// Everything a simulator can report.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("unknown variable `{name}`{hint}")]
    UnknownVariable { name: String, hint: String },
    #[error("`{name}` ({causality}, {variability}) cannot be set {when}")]
    NotSettable {
        name: String,
        causality: Causality,
        variability: Variability,
        when: &'static str,
    },
    #[error("invalid value {value} for `{name}`: {reason}")]
    InvalidValue {
        name: String,
        value: f64,
        reason: String,
    },
    /// A value read from the model is NaN or infinite.
    #[error("`{name}` is {value} at t = {time}")]
    NonFinite { name: String, value: f64, time: f64 },
    #[error("{operation} is not possible {reason}")]
    Unsupported {
        operation: &'static str,
        reason: String,
    },
    /// The model failed while running. Shown with `message` when nothing
    /// else says why; with a `source`, the source says why and `message`
    /// holds its chain as text (`error_text::chain`), which is what
    /// crosses a process boundary.
    #[error("simulation failed at t = {time}{}", unless_sourced(message, source.is_some()))]
    Simulation {
        time: f64,
        message: String,
        #[source]
        source: Option<Box<dyn std::error::Error + Send + Sync>>,
    },
    #[error("{0}")]
    Other(String),
}

/// `": message"`, or nothing when a source gives the reason.
fn unless_sourced(message: &str, sourced: bool) -> String {
    if sourced {
        String::new()
    } else {
        format!(": {message}")
    }
}

/// A model driven by named variables (see the crate docs for the life cycle).
pub trait Simulator: Send {
    /// Name of the model (FMI `modelName`).
    fn model_name(&self) -> &str;

    /// Every variable, in declaration order, with name lookup.
    fn variables(&self) -> &VariableTable;

    fn capabilities(&self) -> Capabilities;

    /// Set values: start values before [`Simulator::initialize`], inputs
    /// and tunable parameters after it. Booleans take `value != 0`.
    fn set(&mut self, ids: &[VarId], values: &[f64]) -> Result<(), SimError>;

    /// Read current values into `out` (same length as `ids`).
    fn get(&mut self, ids: &[VarId], out: &mut [f64]) -> Result<(), SimError>;

    /// Initialise the run at `start_time` with the values set so far.
    fn initialize(&mut self, start_time: f64) -> Result<(), SimError>;

    /// Advance one communication step of length `h` (> 0).
    fn step(&mut self, h: f64) -> Result<StepOutcome, SimError>;

    /// Current communication time.
    fn time(&self) -> f64;

    /// Back to the freshly created state: start values are the declared
    /// ones again; set them anew, then initialise.
    fn reset(&mut self) -> Result<(), SimError>;

    /// Free and create the instance again (same effect as `reset`, for
    /// models that cannot reset).
    fn reinstantiate(&mut self) -> Result<(), SimError>;

    /// Save the current (just initialised) state to restore it with
    /// [`Simulator::restore_snapshot`]; replaces an earlier snapshot.
    fn save_snapshot(&mut self) -> Result<(), SimError>;

    /// Return to the saved state (the time included).
    fn restore_snapshot(&mut self) -> Result<(), SimError>;

    /// Check parameter values against what the model itself requires of
    /// them beyond their type (physical sense: a positive capacitance, a
    /// lower edge below an upper one), before anything is set: `values`
    /// are applied in order over the model's start values and checked
    /// together, nothing is changed. A model that knows no such rules
    /// accepts everything (the default); one that does also enforces them
    /// when the values are set and initialised.
    fn check_parameters(&self, values: &[(VarId, f64)]) -> Result<(), SimError> {
        let _ = values;
        Ok(())
    }
}

/// `Simulator` for a pointer to one, every method forwarded.
macro_rules! forward_simulator {
    ($(#[$doc:meta])* $ptr:ty) => {
        $(#[$doc])*
        impl<S: Simulator + ?Sized> Simulator for $ptr {
            fn model_name(&self) -> &str {
                (**self).model_name()
            }
            fn variables(&self) -> &VariableTable {
                (**self).variables()
            }
            fn capabilities(&self) -> Capabilities {
                (**self).capabilities()
            }
            #[inline]
            fn set(&mut self, ids: &[VarId], values: &[f64]) -> Result<(), SimError> {
                (**self).set(ids, values)
            }
            #[inline]
            fn get(&mut self, ids: &[VarId], out: &mut [f64]) -> Result<(), SimError> {
                (**self).get(ids, out)
            }
            fn initialize(&mut self, start_time: f64) -> Result<(), SimError> {
                (**self).initialize(start_time)
            }
            #[inline]
            fn step(&mut self, h: f64) -> Result<StepOutcome, SimError> {
                (**self).step(h)
            }
            #[inline]
            fn time(&self) -> f64 {
                (**self).time()
            }
            fn reset(&mut self) -> Result<(), SimError> {
                (**self).reset()
            }
            fn reinstantiate(&mut self) -> Result<(), SimError> {
                (**self).reinstantiate()
            }
            fn save_snapshot(&mut self) -> Result<(), SimError> {
                (**self).save_snapshot()
            }
            fn restore_snapshot(&mut self) -> Result<(), SimError> {
                (**self).restore_snapshot()
            }
            fn check_parameters(&self, values: &[(VarId, f64)]) -> Result<(), SimError> {
                (**self).check_parameters(values)
            }
        }
    };
}

forward_simulator!(
    /// A borrowed simulator is a simulator: workers lend theirs to each task.
    &mut S
);
forward_simulator!(
    /// A boxed simulator is a simulator (factories hand out `Box<dyn Simulator>`).
    Box<S>
);

#[cfg(test)]
mod tests {
    use super::*;

    fn caps(snapshot: bool, reset: bool) -> Capabilities {
        Capabilities {
            snapshot,
            reset,
            one_instance_per_process: false,
        }
    }

    #[test]
    fn reset_strategy_prefers_snapshot_then_reset_then_reinstantiation() {
        assert_eq!(
            ResetStrategy::choose(caps(true, true), false),
            ResetStrategy::Snapshot
        );
        assert_eq!(
            ResetStrategy::choose(caps(true, true), true),
            ResetStrategy::Reset
        );
        assert_eq!(
            ResetStrategy::choose(caps(false, true), false),
            ResetStrategy::Reset
        );
        assert_eq!(
            ResetStrategy::choose(caps(false, false), false),
            ResetStrategy::Reinstantiate
        );
        assert!(!ResetStrategy::Snapshot.allowed(caps(false, true)));
        assert!(ResetStrategy::Reinstantiate.allowed(caps(false, false)));
    }

    #[test]
    fn settability_follows_fmi_causality_and_variability() {
        let v = |causality, variability| Variable {
            name: "x".into(),
            causality,
            variability,
            var_type: VarType::Real,
            start: Some(0.0),
            description: None,
        };
        let input = v(Causality::Input, Variability::Continuous);
        assert!(input.settable_before_init() && input.settable_during_run());
        let fixed = v(Causality::Parameter, Variability::Fixed);
        assert!(fixed.settable_before_init() && !fixed.settable_during_run());
        let tunable = v(Causality::Parameter, Variability::Tunable);
        assert!(tunable.settable_during_run());
        let out = v(Causality::Output, Variability::Continuous);
        assert!(!out.settable_before_init() && !out.settable_during_run());
    }

    #[test]
    fn a_simulation_failure_with_a_cause_leaves_the_why_to_it() {
        let e = SimError::Simulation {
            time: 2.0,
            message: "permission denied".into(),
            source: Some(Box::new(std::io::Error::new(
                std::io::ErrorKind::PermissionDenied,
                "permission denied",
            ))),
        };
        assert_eq!(error_text::repeated_cause(&e), None);
        assert_eq!(
            error_text::chain(&e),
            "simulation failed at t = 2: permission denied"
        );
        let e = SimError::Simulation {
            time: 2.0,
            message: "fmi2DoStep failed".into(),
            source: None,
        };
        assert_eq!(
            e.to_string(),
            "simulation failed at t = 2: fmi2DoStep failed"
        );
    }
}
