//! The typed `modelDescription.xml` of FMI 2.0: plain data, with the
//! standard's defaults already applied by the parser.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// The whole `fmiModelDescription` element.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelDescription {
    /// Always `"2.0"` (other versions are rejected while parsing).
    pub fmi_version: String,
    /// `modelName`.
    pub model_name: String,
    /// `guid`: passed to `fmi2Instantiate` so the binary can check it.
    pub guid: String,
    /// `description`.
    pub description: Option<String>,
    /// `author`.
    pub author: Option<String>,
    /// `version` (of the model).
    pub version: Option<String>,
    /// `copyright`.
    pub copyright: Option<String>,
    /// `license`.
    pub license: Option<String>,
    /// `generationTool`.
    pub generation_tool: Option<String>,
    /// `generationDateAndTime`.
    pub generation_date_and_time: Option<String>,
    /// `variableNamingConvention`.
    pub variable_naming_convention: VariableNamingConvention,
    /// `numberOfEventIndicators`.
    pub number_of_event_indicators: u32,
    /// The `CoSimulation` element, if any.
    pub co_simulation: Option<CoSimulation>,
    /// The `ModelExchange` element, if any.
    pub model_exchange: Option<ModelExchange>,
    /// `UnitDefinitions`.
    pub unit_definitions: Vec<Unit>,
    /// `TypeDefinitions`.
    pub type_definitions: Vec<SimpleType>,
    /// `LogCategories`.
    pub log_categories: Vec<LogCategory>,
    /// `DefaultExperiment`.
    pub default_experiment: Option<DefaultExperiment>,
    /// `ModelVariables`, in document order (FMI indices are 1-based into this).
    pub model_variables: Vec<ScalarVariable>,
    /// `ModelStructure`.
    pub model_structure: ModelStructure,
}

/// `variableNamingConvention`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum VariableNamingConvention {
    /// `flat` (default).
    #[default]
    Flat,
    /// `structured`.
    Structured,
}

/// The `CoSimulation` element and its capability flags.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct CoSimulation {
    /// File stem of the shared library under `binaries/<platform>/`.
    pub model_identifier: String,
    /// `needsExecutionTool`.
    pub needs_execution_tool: bool,
    /// `canHandleVariableCommunicationStepSize`.
    pub can_handle_variable_communication_step_size: bool,
    /// `canInterpolateInputs`.
    pub can_interpolate_inputs: bool,
    /// `maxOutputDerivativeOrder`.
    pub max_output_derivative_order: u32,
    /// `canRunAsynchronuously` (sic, spelled as in the standard).
    pub can_run_asynchronuously: bool,
    /// `canBeInstantiatedOnlyOncePerProcess`.
    pub can_be_instantiated_only_once_per_process: bool,
    /// `canNotUseMemoryManagementFunctions`.
    pub can_not_use_memory_management_functions: bool,
    /// `canGetAndSetFMUstate`.
    pub can_get_and_set_fmu_state: bool,
    /// `canSerializeFMUstate`.
    pub can_serialize_fmu_state: bool,
    /// `providesDirectionalDerivative`.
    pub provides_directional_derivative: bool,
    /// `SourceFiles/File/@name`.
    pub source_files: Vec<String>,
}

/// The `ModelExchange` element and its capability flags.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ModelExchange {
    /// File stem of the shared library.
    pub model_identifier: String,
    /// `needsExecutionTool`.
    pub needs_execution_tool: bool,
    /// `completedIntegratorStepNotNeeded`.
    pub completed_integrator_step_not_needed: bool,
    /// `canBeInstantiatedOnlyOncePerProcess`.
    pub can_be_instantiated_only_once_per_process: bool,
    /// `canNotUseMemoryManagementFunctions`.
    pub can_not_use_memory_management_functions: bool,
    /// `canGetAndSetFMUstate`.
    pub can_get_and_set_fmu_state: bool,
    /// `canSerializeFMUstate`.
    pub can_serialize_fmu_state: bool,
    /// `providesDirectionalDerivative`.
    pub provides_directional_derivative: bool,
    /// `SourceFiles/File/@name`.
    pub source_files: Vec<String>,
}

/// `DefaultExperiment`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct DefaultExperiment {
    /// `startTime`.
    pub start_time: Option<f64>,
    /// `stopTime`.
    pub stop_time: Option<f64>,
    /// `tolerance`.
    pub tolerance: Option<f64>,
    /// `stepSize`.
    pub step_size: Option<f64>,
}

/// `UnitDefinitions/Unit`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Unit {
    /// `name`, e.g. `"kW"`.
    pub name: String,
    /// `BaseUnit`, if given.
    pub base_unit: Option<BaseUnit>,
    /// `DisplayUnit` children.
    pub display_units: Vec<DisplayUnit>,
}

/// `Unit/BaseUnit`: exponents of the SI base units, factor and offset.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BaseUnit {
    /// Exponent of kg.
    pub kg: i32,
    /// Exponent of m.
    pub m: i32,
    /// Exponent of s.
    pub s: i32,
    /// Exponent of A.
    pub a: i32,
    /// Exponent of K.
    pub k: i32,
    /// Exponent of mol.
    pub mol: i32,
    /// Exponent of cd.
    pub cd: i32,
    /// Exponent of rad.
    pub rad: i32,
    /// `factor` (default 1).
    pub factor: f64,
    /// `offset` (default 0).
    pub offset: f64,
}

impl Default for BaseUnit {
    fn default() -> Self {
        BaseUnit {
            kg: 0,
            m: 0,
            s: 0,
            a: 0,
            k: 0,
            mol: 0,
            cd: 0,
            rad: 0,
            factor: 1.0,
            offset: 0.0,
        }
    }
}

/// `Unit/DisplayUnit`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DisplayUnit {
    /// `name`.
    pub name: String,
    /// `factor` (default 1).
    pub factor: f64,
    /// `offset` (default 0).
    pub offset: f64,
}

/// `TypeDefinitions/SimpleType`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimpleType {
    /// `name`, referenced by `declaredType`.
    pub name: String,
    /// `description`.
    pub description: Option<String>,
    /// The type element.
    pub kind: SimpleTypeKind,
}

/// The type element of a `SimpleType`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum SimpleTypeKind {
    /// `Real`.
    Real(RealAttributes),
    /// `Integer`.
    Integer(IntegerAttributes),
    /// `Boolean`.
    Boolean,
    /// `String`.
    String,
    /// `Enumeration` with its items.
    Enumeration {
        /// `quantity`.
        quantity: Option<String>,
        /// `Item` children.
        items: Vec<EnumerationItem>,
    },
}

impl SimpleTypeKind {
    /// The variable type this simple type describes.
    pub fn variable_type(&self) -> VariableType {
        match self {
            SimpleTypeKind::Real(_) => VariableType::Real,
            SimpleTypeKind::Integer(_) => VariableType::Integer,
            SimpleTypeKind::Boolean => VariableType::Boolean,
            SimpleTypeKind::String => VariableType::String,
            SimpleTypeKind::Enumeration { .. } => VariableType::Enumeration,
        }
    }
}

/// `Enumeration/Item`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnumerationItem {
    /// `name`.
    pub name: String,
    /// `value`.
    pub value: i32,
    /// `description`.
    pub description: Option<String>,
}

/// Attributes shared by `Real` type definitions and `Real` variables.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct RealAttributes {
    /// `quantity`.
    pub quantity: Option<String>,
    /// `unit`.
    pub unit: Option<String>,
    /// `displayUnit`.
    pub display_unit: Option<String>,
    /// `relativeQuantity`.
    pub relative_quantity: bool,
    /// `min`.
    pub min: Option<f64>,
    /// `max`.
    pub max: Option<f64>,
    /// `nominal`.
    pub nominal: Option<f64>,
    /// `unbounded`.
    pub unbounded: bool,
}

/// Attributes shared by `Integer` type definitions and variables.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct IntegerAttributes {
    /// `quantity`.
    pub quantity: Option<String>,
    /// `min`.
    pub min: Option<i32>,
    /// `max`.
    pub max: Option<i32>,
}

/// `LogCategories/Category`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogCategory {
    /// `name`, passed to `fmi2SetDebugLogging`.
    pub name: String,
    /// `description`.
    pub description: Option<String>,
}

/// `causality` of a variable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub enum Causality {
    /// `parameter`: independent, set before initialisation (tunable ones later too).
    Parameter,
    /// `calculatedParameter`: computed from parameters during initialisation.
    CalculatedParameter,
    /// `input`: set by the environment.
    Input,
    /// `output`: computed by the FMU.
    Output,
    /// `local` (default): internal, may be read.
    #[default]
    Local,
    /// `independent`: the independent variable (time).
    Independent,
}

/// `variability` of a variable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Variability {
    /// `constant`: never changes.
    Constant,
    /// `fixed`: fixed after initialisation.
    Fixed,
    /// `tunable`: changes only at events / between steps when set.
    Tunable,
    /// `discrete`: changes only at events.
    Discrete,
    /// `continuous` (default for Real).
    Continuous,
}

/// `initial` of a variable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Initial {
    /// `exact`: initialised with the start value.
    Exact,
    /// `approx`: start value is an iteration guess.
    Approx,
    /// `calculated`: computed during initialisation.
    Calculated,
}

macro_rules! keyword_enum {
    ($ty:ident { $($variant:ident => $text:literal),+ $(,)? }) => {
        impl $ty {
            /// The spelling used in `modelDescription.xml`.
            pub fn as_str(self) -> &'static str {
                match self { $($ty::$variant => $text),+ }
            }
        }
        impl fmt::Display for $ty {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.as_str())
            }
        }
        impl FromStr for $ty {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                match s {
                    $($text => Ok($ty::$variant),)+
                    other => Err(format!(
                        "unknown {} \"{}\" (expected one of: {})",
                        stringify!($ty).to_lowercase(), other, [$($text),+].join(", ")
                    )),
                }
            }
        }
    };
}

keyword_enum!(Causality {
    Parameter => "parameter",
    CalculatedParameter => "calculatedParameter",
    Input => "input",
    Output => "output",
    Local => "local",
    Independent => "independent",
});
keyword_enum!(Variability {
    Constant => "constant",
    Fixed => "fixed",
    Tunable => "tunable",
    Discrete => "discrete",
    Continuous => "continuous",
});
keyword_enum!(Initial {
    Exact => "exact",
    Approx => "approx",
    Calculated => "calculated",
});
keyword_enum!(DependencyKind {
    Dependent => "dependent",
    Constant => "constant",
    Fixed => "fixed",
    Tunable => "tunable",
    Discrete => "discrete",
});

/// Which `initial` values the standard allows for a causality/variability
/// pair, and which is the default. `None`: the combination is invalid.
/// `Some((default, allowed))` with `default == None`: no `initial` allowed
/// (inputs and the independent variable).
pub(crate) fn initial_rule(
    c: Causality,
    v: Variability,
) -> Option<(Option<Initial>, &'static [Initial])> {
    use Causality as C;
    use Initial::*;
    use Variability as V;
    const EXACT: &[Initial] = &[Exact];
    const APPROX_CALC: &[Initial] = &[Approx, Calculated];
    const ANY: &[Initial] = &[Exact, Approx, Calculated];
    match (c, v) {
        (C::Output | C::Local, V::Constant) => Some((Some(Exact), EXACT)),
        (C::Parameter, V::Fixed | V::Tunable) => Some((Some(Exact), EXACT)),
        (C::CalculatedParameter | C::Local, V::Fixed | V::Tunable) => {
            Some((Some(Calculated), APPROX_CALC))
        }
        (C::Input, V::Discrete | V::Continuous) => Some((None, &[])),
        (C::Output | C::Local, V::Discrete | V::Continuous) => Some((Some(Calculated), ANY)),
        (C::Independent, V::Continuous) => Some((None, &[])),
        _ => None,
    }
}

/// The five FMI 2.0 variable types.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum VariableType {
    /// `Real` (`fmi2Real` = f64).
    Real,
    /// `Integer` (`fmi2Integer` = i32).
    Integer,
    /// `Boolean` (`fmi2Boolean`).
    Boolean,
    /// `String` (`fmi2String`).
    String,
    /// `Enumeration`, accessed through the Integer functions.
    Enumeration,
}

impl VariableType {
    /// Name as in the XML.
    pub fn as_str(self) -> &'static str {
        match self {
            VariableType::Real => "Real",
            VariableType::Integer => "Integer",
            VariableType::Boolean => "Boolean",
            VariableType::String => "String",
            VariableType::Enumeration => "Enumeration",
        }
    }

    /// The FMI accessor family (Enumeration uses the Integer functions).
    pub fn access_type(self) -> VariableType {
        match self {
            VariableType::Enumeration => VariableType::Integer,
            other => other,
        }
    }
}

impl fmt::Display for VariableType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One `ModelVariables/ScalarVariable`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScalarVariable {
    /// `name` (unique within the FMU).
    pub name: String,
    /// `valueReference` (aliases share one).
    pub value_reference: u32,
    /// `description`.
    pub description: Option<String>,
    /// `causality` (default `local`).
    pub causality: Causality,
    /// `variability` (default `continuous` for Real, `discrete` otherwise).
    pub variability: Variability,
    /// `initial` (explicit or the standard's default; `None` for inputs and
    /// the independent variable).
    pub initial: Option<Initial>,
    /// `canHandleMultipleSetPerTimeInstant`.
    pub can_handle_multiple_set_per_time_instant: bool,
    /// The type element and its attributes.
    pub kind: VariableKind,
}

impl ScalarVariable {
    /// The variable's type.
    pub fn variable_type(&self) -> VariableType {
        match self.kind {
            VariableKind::Real(_) => VariableType::Real,
            VariableKind::Integer(_) => VariableType::Integer,
            VariableKind::Boolean(_) => VariableType::Boolean,
            VariableKind::String(_) => VariableType::String,
            VariableKind::Enumeration(_) => VariableType::Enumeration,
        }
    }
}

/// The type element of a variable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum VariableKind {
    /// `Real`.
    Real(RealVariable),
    /// `Integer`.
    Integer(IntegerVariable),
    /// `Boolean`.
    Boolean(BooleanVariable),
    /// `String`.
    String(StringVariable),
    /// `Enumeration`.
    Enumeration(EnumerationVariable),
}

/// `ScalarVariable/Real`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct RealVariable {
    /// `declaredType`.
    pub declared_type: Option<String>,
    /// quantity, unit, displayUnit, relativeQuantity, min, max, nominal, unbounded.
    pub attributes: RealAttributes,
    /// `start`.
    pub start: Option<f64>,
    /// `derivative`: 1-based index of the variable this is the derivative of.
    pub derivative: Option<u32>,
    /// `reinit`.
    pub reinit: bool,
}

/// `ScalarVariable/Integer`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct IntegerVariable {
    /// `declaredType`.
    pub declared_type: Option<String>,
    /// quantity, min, max.
    pub attributes: IntegerAttributes,
    /// `start`.
    pub start: Option<i32>,
}

/// `ScalarVariable/Boolean`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct BooleanVariable {
    /// `declaredType`.
    pub declared_type: Option<String>,
    /// `start`.
    pub start: Option<bool>,
}

/// `ScalarVariable/String`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct StringVariable {
    /// `declaredType`.
    pub declared_type: Option<String>,
    /// `start`.
    pub start: Option<String>,
}

/// `ScalarVariable/Enumeration`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct EnumerationVariable {
    /// `declaredType` (required for enumerations).
    pub declared_type: String,
    /// quantity, min, max.
    pub attributes: IntegerAttributes,
    /// `start`.
    pub start: Option<i32>,
}

/// `ModelStructure`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ModelStructure {
    /// `Outputs/Unknown`.
    pub outputs: Vec<Unknown>,
    /// `Derivatives/Unknown`.
    pub derivatives: Vec<Unknown>,
    /// `InitialUnknowns/Unknown`.
    pub initial_unknowns: Vec<Unknown>,
}

/// `dependenciesKind` entries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum DependencyKind {
    /// `dependent`.
    Dependent,
    /// `constant`.
    Constant,
    /// `fixed`.
    Fixed,
    /// `tunable`.
    Tunable,
    /// `discrete`.
    Discrete,
}

/// One `Unknown` of the model structure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Unknown {
    /// 1-based index into `ModelVariables`.
    pub index: u32,
    /// `dependencies` (1-based indices); `None` when the attribute is absent
    /// (meaning: depends on everything).
    pub dependencies: Option<Vec<u32>>,
    /// `dependenciesKind`, same length as `dependencies`.
    pub dependencies_kind: Option<Vec<DependencyKind>>,
}
