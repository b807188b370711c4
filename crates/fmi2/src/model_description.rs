//! Typed `modelDescription.xml` (FMI 2.0) and its streaming parser.
//!
//! The parser walks quick-xml's borrowed event stream once (no DOM, no serde
//! indirection), so a 700 KB description with thousands of variables parses
//! in a few milliseconds. Attribute defaults follow the FMI 2.0 standard
//! (section 2.2.7): causality `local`, variability `continuous` for Real
//! (our choice: `discrete` for the other types, which cannot be continuous),
//! and `initial` from the causality x variability table.
//!
//! Errors carry the line and column of the offending element.

use std::borrow::Cow;
use std::collections::HashSet;
use std::fmt;
use std::str::FromStr;

use quick_xml::events::{BytesStart, Event};
use quick_xml::Reader;
use serde::{Deserialize, Serialize};

use crate::error::Fmi2Error;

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
fn initial_rule(c: Causality, v: Variability) -> Option<(Option<Initial>, &'static [Initial])> {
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

impl ModelDescription {
    /// Parses a `modelDescription.xml` document.
    pub fn parse(xml: &[u8]) -> Result<ModelDescription, Fmi2Error> {
        Parser::new(xml).parse_document()
    }

    /// Parses from a string.
    pub fn parse_str(xml: &str) -> Result<ModelDescription, Fmi2Error> {
        Self::parse(xml.as_bytes())
    }

    /// The variable at a 1-based FMI index (as used in `ModelStructure`).
    pub fn variable_by_index(&self, index: u32) -> Option<&ScalarVariable> {
        let i = usize::try_from(index).ok()?.checked_sub(1)?;
        self.model_variables.get(i)
    }
}

/// 1-based line and column (in characters) of a byte offset.
pub(crate) fn line_column(input: &[u8], offset: usize) -> (usize, usize) {
    let offset = offset.min(input.len());
    let before = &input[..offset];
    let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
    let line_start = before
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |p| p + 1);
    let column = String::from_utf8_lossy(&before[line_start..])
        .chars()
        .count()
        + 1;
    (line, column)
}

struct Parser<'a> {
    input: &'a [u8],
    reader: Reader<&'a [u8]>,
    /// Byte offset where the element being handled starts.
    element_pos: u64,
    /// Names of open elements, for "not closed" messages.
    open: Vec<String>,
}

type PResult<T> = Result<T, Fmi2Error>;

fn lossy(bytes: &[u8]) -> Cow<'_, str> {
    String::from_utf8_lossy(bytes)
}

impl<'a> Parser<'a> {
    fn new(input: &'a [u8]) -> Self {
        let mut reader = Reader::from_reader(input);
        let config = reader.config_mut();
        config.check_end_names = true;
        config.trim_text(false);
        Parser {
            input,
            reader,
            element_pos: 0,
            open: Vec::new(),
        }
    }

    fn position(&self, offset: u64) -> (usize, usize) {
        line_column(self.input, usize::try_from(offset).unwrap_or(usize::MAX))
    }

    fn malformed_at(&self, offset: u64, message: String) -> Fmi2Error {
        let (line, column) = self.position(offset);
        Fmi2Error::MalformedXml {
            line,
            column,
            message,
        }
    }

    fn xml_error(&self, err: quick_xml::Error) -> Fmi2Error {
        let offset = match err {
            quick_xml::Error::Syntax(_) | quick_xml::Error::IllFormed(_) => {
                self.reader.error_position()
            }
            _ => self.element_pos,
        };
        self.malformed_at(offset, err.to_string())
    }

    fn attr_error(&self, err: quick_xml::events::attributes::AttrError) -> Fmi2Error {
        self.malformed_at(self.element_pos, err.to_string())
    }

    /// A schema violation at the current element.
    fn invalid(&self, message: impl Into<String>) -> Fmi2Error {
        let (line, column) = self.position(self.element_pos);
        Fmi2Error::InvalidModelDescription {
            line,
            column,
            message: message.into(),
        }
    }

    /// The `(name, unescaped value)` pairs of an element's attributes,
    /// borrowed from the element (no copy unless the value has escapes).
    fn attributes<'e>(&self, e: &'e BytesStart<'a>) -> PResult<Vec<(&'e [u8], Cow<'e, str>)>> {
        let mut out = Vec::with_capacity(8);
        for attr in e.attributes() {
            let attr = attr.map_err(|err| self.attr_error(err))?;
            let value = attr.unescape_value().map_err(|err| self.xml_error(err))?;
            out.push((attr.key.into_inner(), value));
        }
        Ok(out)
    }

    fn parse_number<T: FromStr>(&self, element: &str, attr: &[u8], value: &str) -> PResult<T> {
        value.trim().parse::<T>().map_err(|_| {
            self.invalid(format!(
                "attribute {}=\"{}\" of <{}> is not a valid {}",
                lossy(attr),
                value,
                element,
                std::any::type_name::<T>()
            ))
        })
    }

    fn parse_bool(&self, element: &str, attr: &[u8], value: &str) -> PResult<bool> {
        match value.trim() {
            "true" | "1" => Ok(true),
            "false" | "0" => Ok(false),
            _ => Err(self.invalid(format!(
                "attribute {}=\"{}\" of <{}> is not a boolean (true/false)",
                lossy(attr),
                value,
                element
            ))),
        }
    }

    fn parse_keyword<T: FromStr<Err = String>>(&self, value: &str) -> PResult<T> {
        value.trim().parse::<T>().map_err(|m| self.invalid(m))
    }

    /// Reads events until the end of the current element, calling `on_child`
    /// for each child element. `on_child` must consume a non-empty child
    /// completely (via `children` or `skip`).
    fn children(
        &mut self,
        empty: bool,
        mut on_child: impl FnMut(&mut Self, BytesStart<'a>, bool) -> PResult<()>,
    ) -> PResult<()> {
        if empty {
            return Ok(());
        }
        loop {
            let pos = self.reader.buffer_position();
            let event = self.reader.read_event().map_err(|e| self.xml_error(e))?;
            match event {
                Event::Start(e) => {
                    self.element_pos = pos;
                    self.open.push(lossy(e.name().as_ref()).into_owned());
                    on_child(self, e, false)?;
                    self.open.pop();
                }
                Event::Empty(e) => {
                    self.element_pos = pos;
                    on_child(self, e, true)?;
                }
                Event::End(_) => return Ok(()),
                Event::Eof => {
                    let name = self.open.last().cloned().unwrap_or_default();
                    return Err(self.malformed_at(
                        pos,
                        format!("unexpected end of document: element <{name}> is not closed"),
                    ));
                }
                _ => {}
            }
        }
    }

    /// Skips the content of an element we do not interpret (annotations,
    /// vendor extensions).
    fn skip(&mut self, e: &BytesStart<'a>, empty: bool) -> PResult<()> {
        if !empty {
            self.reader
                .read_to_end(e.name())
                .map_err(|err| self.xml_error(err))?;
        }
        Ok(())
    }

    fn parse_document(mut self) -> PResult<ModelDescription> {
        loop {
            let pos = self.reader.buffer_position();
            let event = self.reader.read_event().map_err(|e| self.xml_error(e))?;
            match event {
                Event::Start(e) | Event::Empty(e)
                    if e.name().as_ref() != b"fmiModelDescription" =>
                {
                    self.element_pos = pos;
                    return Err(self.invalid(format!(
                        "root element is <{}>, expected <fmiModelDescription>",
                        lossy(e.name().as_ref())
                    )));
                }
                Event::Start(e) => {
                    self.element_pos = pos;
                    self.open.push("fmiModelDescription".into());
                    let md = self.parse_root(e, false)?;
                    self.expect_end_of_document()?;
                    return Ok(md);
                }
                Event::Empty(e) => {
                    self.element_pos = pos;
                    let md = self.parse_root(e, true)?;
                    self.expect_end_of_document()?;
                    return Ok(md);
                }
                Event::Text(t) if !t.iter().all(u8::is_ascii_whitespace) => {
                    return Err(self.malformed_at(pos, "text before the root element".into()));
                }
                Event::Eof => {
                    return Err(self.malformed_at(pos, "the document has no root element".into()))
                }
                Event::End(_) => {
                    return Err(self.malformed_at(pos, "closing tag without opening tag".into()))
                }
                _ => {}
            }
        }
    }

    fn expect_end_of_document(&mut self) -> PResult<()> {
        loop {
            let pos = self.reader.buffer_position();
            match self.reader.read_event().map_err(|e| self.xml_error(e))? {
                Event::Eof => return Ok(()),
                Event::Comment(_) | Event::PI(_) => {}
                Event::Text(t) if t.iter().all(u8::is_ascii_whitespace) => {}
                _ => {
                    return Err(self.malformed_at(pos, "content after the root element".to_string()))
                }
            }
        }
    }

    fn parse_root(&mut self, e: BytesStart<'a>, empty: bool) -> PResult<ModelDescription> {
        let attrs = self.attributes(&e)?;
        let find = |name: &[u8]| attrs.iter().find(|(k, _)| *k == name).map(|(_, v)| v);
        let version = find(b"fmiVersion")
            .ok_or_else(|| self.invalid("<fmiModelDescription> has no fmiVersion attribute"))?;
        if version.trim() != "2.0" {
            return Err(Fmi2Error::UnsupportedFmiVersion {
                found: version.to_string(),
            });
        }
        let required = |name: &[u8]| -> PResult<String> {
            find(name).map(|v| v.to_string()).ok_or_else(|| {
                self.invalid(format!(
                    "<fmiModelDescription> has no {} attribute",
                    lossy(name)
                ))
            })
        };
        let optional = |name: &[u8]| find(name).map(|v| v.to_string());
        let mut md = ModelDescription {
            fmi_version: version.trim().to_string(),
            model_name: required(b"modelName")?,
            guid: required(b"guid")?,
            description: optional(b"description"),
            author: optional(b"author"),
            version: optional(b"version"),
            copyright: optional(b"copyright"),
            license: optional(b"license"),
            generation_tool: optional(b"generationTool"),
            generation_date_and_time: optional(b"generationDateAndTime"),
            variable_naming_convention: match find(b"variableNamingConvention").map(|v| v.trim()) {
                None | Some("flat") => VariableNamingConvention::Flat,
                Some("structured") => VariableNamingConvention::Structured,
                Some(other) => {
                    return Err(self.invalid(format!(
                        "variableNamingConvention=\"{other}\" is neither flat nor structured"
                    )))
                }
            },
            number_of_event_indicators: match find(b"numberOfEventIndicators") {
                Some(v) => {
                    self.parse_number("fmiModelDescription", b"numberOfEventIndicators", v)?
                }
                None => 0,
            },
            co_simulation: None,
            model_exchange: None,
            unit_definitions: Vec::new(),
            type_definitions: Vec::new(),
            log_categories: Vec::new(),
            default_experiment: None,
            model_variables: Vec::new(),
            model_structure: ModelStructure::default(),
        };
        drop(attrs);

        // Positions of variables, for error messages in the final checks.
        let mut variable_positions: Vec<u64> = Vec::new();
        let mut seen_model_variables = false;
        let mut seen_model_structure = false;
        self.children(empty, |p, child, child_empty| {
            match child.name().as_ref() {
                b"CoSimulation" => {
                    let (cs, files) = p.parse_co_simulation(&child, child_empty)?;
                    md.co_simulation = Some(CoSimulation {
                        source_files: files,
                        ..cs
                    });
                }
                b"ModelExchange" => {
                    let (me, files) = p.parse_model_exchange(&child, child_empty)?;
                    md.model_exchange = Some(ModelExchange {
                        source_files: files,
                        ..me
                    });
                }
                b"UnitDefinitions" => {
                    p.children(child_empty, |p, unit, unit_empty| {
                        if unit.name().as_ref() == b"Unit" {
                            let u = p.parse_unit(&unit, unit_empty)?;
                            md.unit_definitions.push(u);
                            Ok(())
                        } else {
                            p.skip(&unit, unit_empty)
                        }
                    })?;
                }
                b"TypeDefinitions" => {
                    p.children(child_empty, |p, st, st_empty| {
                        if st.name().as_ref() == b"SimpleType" {
                            let t = p.parse_simple_type(&st, st_empty)?;
                            md.type_definitions.push(t);
                            Ok(())
                        } else {
                            p.skip(&st, st_empty)
                        }
                    })?;
                }
                b"LogCategories" => {
                    p.children(child_empty, |p, cat, cat_empty| {
                        if cat.name().as_ref() == b"Category" {
                            let attrs = p.attributes(&cat)?;
                            let mut name = None;
                            let mut description = None;
                            for (k, v) in attrs {
                                match k {
                                    b"name" => name = Some(v.into_owned()),
                                    b"description" => description = Some(v.into_owned()),
                                    _ => {}
                                }
                            }
                            let name =
                                name.ok_or_else(|| p.invalid("<Category> has no name attribute"))?;
                            md.log_categories.push(LogCategory { name, description });
                        }
                        p.skip(&cat, cat_empty)
                    })?;
                }
                b"DefaultExperiment" => {
                    let attrs = p.attributes(&child)?;
                    let mut de = DefaultExperiment::default();
                    for (k, v) in attrs {
                        let slot = match k {
                            b"startTime" => &mut de.start_time,
                            b"stopTime" => &mut de.stop_time,
                            b"tolerance" => &mut de.tolerance,
                            b"stepSize" => &mut de.step_size,
                            _ => continue,
                        };
                        *slot = Some(p.parse_number("DefaultExperiment", k, &v)?);
                    }
                    md.default_experiment = Some(de);
                    p.skip(&child, child_empty)?;
                }
                b"ModelVariables" => {
                    seen_model_variables = true;
                    p.children(child_empty, |p, sv, sv_empty| {
                        if sv.name().as_ref() == b"ScalarVariable" {
                            variable_positions.push(p.element_pos);
                            let v = p.parse_scalar_variable(&sv, sv_empty)?;
                            md.model_variables.push(v);
                            Ok(())
                        } else {
                            p.skip(&sv, sv_empty)
                        }
                    })?;
                }
                b"ModelStructure" => {
                    seen_model_structure = true;
                    let ms = &mut md.model_structure;
                    p.children(child_empty, |p, list, list_empty| {
                        let target = match list.name().as_ref() {
                            b"Outputs" => &mut ms.outputs,
                            b"Derivatives" => &mut ms.derivatives,
                            b"InitialUnknowns" => &mut ms.initial_unknowns,
                            _ => return p.skip(&list, list_empty),
                        };
                        p.children(list_empty, |p, u, u_empty| {
                            if u.name().as_ref() == b"Unknown" {
                                let unknown = p.parse_unknown(&u)?;
                                target.push(unknown);
                            }
                            p.skip(&u, u_empty)
                        })
                    })?;
                }
                _ => p.skip(&child, child_empty)?,
            }
            Ok(())
        })?;

        if !seen_model_variables {
            return Err(self.invalid("<fmiModelDescription> has no <ModelVariables> element"));
        }
        if !seen_model_structure {
            return Err(self.invalid("<fmiModelDescription> has no <ModelStructure> element"));
        }
        self.check_references(&md, &variable_positions)?;
        Ok(md)
    }

    /// Cross-element checks: unique names, declared types, derivative and
    /// model-structure indices in range.
    fn check_references(&mut self, md: &ModelDescription, positions: &[u64]) -> PResult<()> {
        let n = md.model_variables.len();
        let mut names: HashSet<&str> = HashSet::with_capacity(n);
        for (i, v) in md.model_variables.iter().enumerate() {
            self.element_pos = positions.get(i).copied().unwrap_or(0);
            if !names.insert(v.name.as_str()) {
                return Err(self.invalid(format!("duplicate variable name '{}'", v.name)));
            }
            let declared = match &v.kind {
                VariableKind::Real(r) => r.declared_type.as_deref(),
                VariableKind::Integer(r) => r.declared_type.as_deref(),
                VariableKind::Boolean(r) => r.declared_type.as_deref(),
                VariableKind::String(r) => r.declared_type.as_deref(),
                VariableKind::Enumeration(r) => Some(r.declared_type.as_str()),
            };
            if let Some(declared) = declared {
                match md.type_definitions.iter().find(|t| t.name == declared) {
                    None => {
                        return Err(self.invalid(format!(
                            "variable '{}' has declaredType=\"{declared}\", which is not in \
                             <TypeDefinitions>",
                            v.name
                        )))
                    }
                    Some(t) if t.kind.variable_type() != v.variable_type() => {
                        return Err(self.invalid(format!(
                            "variable '{}' is {} but its declaredType \"{declared}\" is {}",
                            v.name,
                            v.variable_type(),
                            t.kind.variable_type()
                        )))
                    }
                    Some(_) => {}
                }
            }
            if let VariableKind::Real(RealVariable {
                derivative: Some(d),
                ..
            }) = v.kind
            {
                if d == 0 || d as usize > n {
                    return Err(self.invalid(format!(
                        "variable '{}' has derivative=\"{d}\", outside 1..={n}",
                        v.name
                    )));
                }
            }
        }
        self.element_pos = 0;
        let ms = &md.model_structure;
        for (list, unknowns) in [
            ("Outputs", &ms.outputs),
            ("Derivatives", &ms.derivatives),
            ("InitialUnknowns", &ms.initial_unknowns),
        ] {
            for u in unknowns {
                let bad = |idx: u32| idx == 0 || idx as usize > n;
                if bad(u.index) {
                    return Err(self.invalid(format!(
                        "ModelStructure/{list}/Unknown index=\"{}\" is outside 1..={n}",
                        u.index
                    )));
                }
                if let Some(dep) = u.dependencies.iter().flatten().find(|&&d| bad(d)) {
                    return Err(self.invalid(format!(
                        "ModelStructure/{list}/Unknown index=\"{}\" has dependency {dep}, \
                         outside 1..={n}",
                        u.index
                    )));
                }
            }
        }
        Ok(())
    }

    fn parse_source_files(&mut self, empty: bool) -> PResult<Vec<String>> {
        let mut files = Vec::new();
        self.children(empty, |p, child, child_empty| {
            if child.name().as_ref() == b"SourceFiles" {
                p.children(child_empty, |p, file, file_empty| {
                    if file.name().as_ref() == b"File" {
                        let attrs = p.attributes(&file)?;
                        let name = attrs
                            .into_iter()
                            .find(|(k, _)| *k == b"name")
                            .map(|(_, v)| v.into_owned())
                            .ok_or_else(|| p.invalid("<File> has no name attribute"))?;
                        files.push(name);
                    }
                    p.skip(&file, file_empty)
                })
            } else {
                p.skip(&child, child_empty)
            }
        })?;
        Ok(files)
    }

    fn parse_co_simulation(
        &mut self,
        e: &BytesStart<'a>,
        empty: bool,
    ) -> PResult<(CoSimulation, Vec<String>)> {
        let mut cs = CoSimulation::default();
        let mut identifier = None;
        for (k, v) in self.attributes(e)? {
            let flag = match k {
                b"modelIdentifier" => {
                    identifier = Some(v.into_owned());
                    continue;
                }
                b"maxOutputDerivativeOrder" => {
                    cs.max_output_derivative_order = self.parse_number("CoSimulation", k, &v)?;
                    continue;
                }
                b"needsExecutionTool" => &mut cs.needs_execution_tool,
                b"canHandleVariableCommunicationStepSize" => {
                    &mut cs.can_handle_variable_communication_step_size
                }
                b"canInterpolateInputs" => &mut cs.can_interpolate_inputs,
                b"canRunAsynchronuously" => &mut cs.can_run_asynchronuously,
                b"canBeInstantiatedOnlyOncePerProcess" => {
                    &mut cs.can_be_instantiated_only_once_per_process
                }
                b"canNotUseMemoryManagementFunctions" => {
                    &mut cs.can_not_use_memory_management_functions
                }
                b"canGetAndSetFMUstate" => &mut cs.can_get_and_set_fmu_state,
                b"canSerializeFMUstate" => &mut cs.can_serialize_fmu_state,
                b"providesDirectionalDerivative" => &mut cs.provides_directional_derivative,
                _ => continue,
            };
            *flag = self.parse_bool("CoSimulation", k, &v)?;
        }
        cs.model_identifier = self.model_identifier("CoSimulation", identifier)?;
        let files = self.parse_source_files(empty)?;
        Ok((cs, files))
    }

    fn parse_model_exchange(
        &mut self,
        e: &BytesStart<'a>,
        empty: bool,
    ) -> PResult<(ModelExchange, Vec<String>)> {
        let mut me = ModelExchange::default();
        let mut identifier = None;
        for (k, v) in self.attributes(e)? {
            let flag = match k {
                b"modelIdentifier" => {
                    identifier = Some(v.into_owned());
                    continue;
                }
                b"needsExecutionTool" => &mut me.needs_execution_tool,
                b"completedIntegratorStepNotNeeded" => &mut me.completed_integrator_step_not_needed,
                b"canBeInstantiatedOnlyOncePerProcess" => {
                    &mut me.can_be_instantiated_only_once_per_process
                }
                b"canNotUseMemoryManagementFunctions" => {
                    &mut me.can_not_use_memory_management_functions
                }
                b"canGetAndSetFMUstate" => &mut me.can_get_and_set_fmu_state,
                b"canSerializeFMUstate" => &mut me.can_serialize_fmu_state,
                b"providesDirectionalDerivative" => &mut me.provides_directional_derivative,
                _ => continue,
            };
            *flag = self.parse_bool("ModelExchange", k, &v)?;
        }
        me.model_identifier = self.model_identifier("ModelExchange", identifier)?;
        let files = self.parse_source_files(empty)?;
        Ok((me, files))
    }

    /// The model identifier becomes a file name: it must be a plain,
    /// non-empty name so it cannot point elsewhere (`../x`, `/etc/x`).
    fn model_identifier(&self, element: &str, identifier: Option<String>) -> PResult<String> {
        let id = identifier
            .ok_or_else(|| self.invalid(format!("<{element}> has no modelIdentifier")))?;
        let valid = !id.is_empty()
            && id
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.')
            && id != "."
            && id != "..";
        if !valid {
            return Err(self.invalid(format!(
                "<{element}> modelIdentifier=\"{id}\" is not a valid file name stem"
            )));
        }
        Ok(id)
    }

    fn parse_unit(&mut self, e: &BytesStart<'a>, empty: bool) -> PResult<Unit> {
        let name = self
            .attributes(e)?
            .into_iter()
            .find(|(k, _)| *k == b"name")
            .map(|(_, v)| v.into_owned())
            .ok_or_else(|| self.invalid("<Unit> has no name attribute"))?;
        let mut unit = Unit {
            name,
            base_unit: None,
            display_units: Vec::new(),
        };
        self.children(empty, |p, child, child_empty| {
            match child.name().as_ref() {
                b"BaseUnit" => {
                    let mut b = BaseUnit::default();
                    for (k, v) in p.attributes(&child)? {
                        let exp = match k {
                            b"kg" => &mut b.kg,
                            b"m" => &mut b.m,
                            b"s" => &mut b.s,
                            b"A" => &mut b.a,
                            b"K" => &mut b.k,
                            b"mol" => &mut b.mol,
                            b"cd" => &mut b.cd,
                            b"rad" => &mut b.rad,
                            b"factor" => {
                                b.factor = p.parse_number("BaseUnit", k, &v)?;
                                continue;
                            }
                            b"offset" => {
                                b.offset = p.parse_number("BaseUnit", k, &v)?;
                                continue;
                            }
                            _ => continue,
                        };
                        *exp = p.parse_number("BaseUnit", k, &v)?;
                    }
                    unit.base_unit = Some(b);
                }
                b"DisplayUnit" => {
                    let mut d = DisplayUnit {
                        name: String::new(),
                        factor: 1.0,
                        offset: 0.0,
                    };
                    let mut has_name = false;
                    for (k, v) in p.attributes(&child)? {
                        match k {
                            b"name" => {
                                d.name = v.into_owned();
                                has_name = true;
                            }
                            b"factor" => d.factor = p.parse_number("DisplayUnit", k, &v)?,
                            b"offset" => d.offset = p.parse_number("DisplayUnit", k, &v)?,
                            _ => {}
                        }
                    }
                    if !has_name {
                        return Err(p.invalid("<DisplayUnit> has no name attribute"));
                    }
                    unit.display_units.push(d);
                }
                _ => {}
            }
            p.skip(&child, child_empty)
        })?;
        Ok(unit)
    }

    fn real_attribute(
        &self,
        element: &str,
        a: &mut RealAttributes,
        k: &[u8],
        v: Cow<'a, str>,
    ) -> PResult<bool> {
        match k {
            b"quantity" => a.quantity = Some(v.into_owned()),
            b"unit" => a.unit = Some(v.into_owned()),
            b"displayUnit" => a.display_unit = Some(v.into_owned()),
            b"relativeQuantity" => a.relative_quantity = self.parse_bool(element, k, &v)?,
            b"min" => a.min = Some(self.parse_number(element, k, &v)?),
            b"max" => a.max = Some(self.parse_number(element, k, &v)?),
            b"nominal" => a.nominal = Some(self.parse_number(element, k, &v)?),
            b"unbounded" => a.unbounded = self.parse_bool(element, k, &v)?,
            _ => return Ok(false),
        }
        Ok(true)
    }

    fn integer_attribute(
        &self,
        element: &str,
        a: &mut IntegerAttributes,
        k: &[u8],
        v: Cow<'a, str>,
    ) -> PResult<bool> {
        match k {
            b"quantity" => a.quantity = Some(v.into_owned()),
            b"min" => a.min = Some(self.parse_number(element, k, &v)?),
            b"max" => a.max = Some(self.parse_number(element, k, &v)?),
            _ => return Ok(false),
        }
        Ok(true)
    }

    fn parse_simple_type(&mut self, e: &BytesStart<'a>, empty: bool) -> PResult<SimpleType> {
        let mut name = None;
        let mut description = None;
        for (k, v) in self.attributes(e)? {
            match k {
                b"name" => name = Some(v.into_owned()),
                b"description" => description = Some(v.into_owned()),
                _ => {}
            }
        }
        let name = name.ok_or_else(|| self.invalid("<SimpleType> has no name attribute"))?;
        let mut kind = None;
        self.children(empty, |p, child, child_empty| {
            let k = match child.name().as_ref() {
                b"Real" => {
                    let mut a = RealAttributes::default();
                    for (k, v) in p.attributes(&child)? {
                        p.real_attribute("Real", &mut a, k, v)?;
                    }
                    SimpleTypeKind::Real(a)
                }
                b"Integer" => {
                    let mut a = IntegerAttributes::default();
                    for (k, v) in p.attributes(&child)? {
                        p.integer_attribute("Integer", &mut a, k, v)?;
                    }
                    SimpleTypeKind::Integer(a)
                }
                b"Boolean" => SimpleTypeKind::Boolean,
                b"String" => SimpleTypeKind::String,
                b"Enumeration" => {
                    let quantity = p
                        .attributes(&child)?
                        .into_iter()
                        .find(|(k, _)| *k == b"quantity")
                        .map(|(_, v)| v.into_owned());
                    let mut items = Vec::new();
                    p.children(child_empty, |p, item, item_empty| {
                        if item.name().as_ref() == b"Item" {
                            let mut name = None;
                            let mut value = None;
                            let mut description = None;
                            for (k, v) in p.attributes(&item)? {
                                match k {
                                    b"name" => name = Some(v.into_owned()),
                                    b"value" => value = Some(p.parse_number("Item", k, &v)?),
                                    b"description" => description = Some(v.into_owned()),
                                    _ => {}
                                }
                            }
                            items.push(EnumerationItem {
                                name: name
                                    .ok_or_else(|| p.invalid("<Item> has no name attribute"))?,
                                value: value
                                    .ok_or_else(|| p.invalid("<Item> has no value attribute"))?,
                                description,
                            });
                        }
                        p.skip(&item, item_empty)
                    })?;
                    kind = Some(SimpleTypeKind::Enumeration { quantity, items });
                    return Ok(());
                }
                _ => return p.skip(&child, child_empty),
            };
            kind = Some(k);
            p.skip(&child, child_empty)
        })?;
        let kind = kind.ok_or_else(|| {
            self.invalid(format!(
                "<SimpleType name=\"{name}\"> has no Real/Integer/Boolean/String/Enumeration element"
            ))
        })?;
        Ok(SimpleType {
            name,
            description,
            kind,
        })
    }

    fn parse_scalar_variable(
        &mut self,
        e: &BytesStart<'a>,
        empty: bool,
    ) -> PResult<ScalarVariable> {
        let sv_pos = self.element_pos;
        let mut name = None;
        let mut vr = None;
        let mut description = None;
        let mut causality = None;
        let mut variability = None;
        let mut initial = None;
        let mut multiple_set = false;
        for (k, v) in self.attributes(e)? {
            match k {
                b"name" => name = Some(v.into_owned()),
                b"valueReference" => vr = Some(self.parse_number("ScalarVariable", k, &v)?),
                b"description" => description = Some(v.into_owned()),
                b"causality" => causality = Some(self.parse_keyword::<Causality>(&v)?),
                b"variability" => variability = Some(self.parse_keyword::<Variability>(&v)?),
                b"initial" => initial = Some(self.parse_keyword::<Initial>(&v)?),
                b"canHandleMultipleSetPerTimeInstant" => {
                    multiple_set = self.parse_bool("ScalarVariable", k, &v)?
                }
                _ => {}
            }
        }
        let name = name.ok_or_else(|| self.invalid("<ScalarVariable> has no name attribute"))?;
        let value_reference: u32 = vr.ok_or_else(|| {
            self.invalid(format!(
                "<ScalarVariable name=\"{name}\"> has no valueReference attribute"
            ))
        })?;

        let mut kind: Option<VariableKind> = None;
        let mut extra_type = false;
        self.children(empty, |p, child, child_empty| {
            let parsed = match child.name().as_ref() {
                b"Real" => Some(p.parse_real_variable(&child)?),
                b"Integer" => Some(p.parse_integer_variable(&child, false)?),
                b"Enumeration" => Some(p.parse_integer_variable(&child, true)?),
                b"Boolean" => {
                    let mut b = BooleanVariable::default();
                    for (k, v) in p.attributes(&child)? {
                        match k {
                            b"declaredType" => b.declared_type = Some(v.into_owned()),
                            b"start" => b.start = Some(p.parse_bool("Boolean", k, &v)?),
                            _ => {}
                        }
                    }
                    Some(VariableKind::Boolean(b))
                }
                b"String" => {
                    let mut s = StringVariable::default();
                    for (k, v) in p.attributes(&child)? {
                        match k {
                            b"declaredType" => s.declared_type = Some(v.into_owned()),
                            b"start" => s.start = Some(v.into_owned()),
                            _ => {}
                        }
                    }
                    Some(VariableKind::String(s))
                }
                _ => None,
            };
            if let Some(parsed) = parsed {
                if kind.is_some() {
                    extra_type = true;
                }
                kind = Some(parsed);
            }
            p.skip(&child, child_empty)
        })?;
        self.element_pos = sv_pos;
        if extra_type {
            return Err(self.invalid(format!("variable '{name}' has more than one type element")));
        }
        let kind = kind.ok_or_else(|| {
            self.invalid(format!(
                "variable '{name}' has no Real/Integer/Boolean/String/Enumeration element"
            ))
        })?;
        let is_real = matches!(kind, VariableKind::Real(_));
        let causality = causality.unwrap_or_default();
        let variability = variability.unwrap_or(if is_real {
            Variability::Continuous
        } else {
            Variability::Discrete
        });
        if !is_real && variability == Variability::Continuous {
            return Err(self.invalid(format!(
                "variable '{name}' is not Real but has variability=\"continuous\""
            )));
        }
        let (default_initial, allowed) = initial_rule(causality, variability).ok_or_else(|| {
            self.invalid(format!(
                "variable '{name}': causality=\"{causality}\" with variability=\"{variability}\" \
                     is not allowed by FMI 2.0"
            ))
        })?;
        let initial = match initial {
            Some(i) if allowed.contains(&i) => Some(i),
            Some(i) => {
                log::warn!(
                    target: "fmi2::model_description",
                    "variable '{name}': initial=\"{i}\" is not allowed for causality=\"{causality}\", \
                     variability=\"{variability}\"; using the default"
                );
                default_initial
            }
            None => default_initial,
        };
        let has_start = match &kind {
            VariableKind::Real(r) => r.start.is_some(),
            VariableKind::Integer(r) => r.start.is_some(),
            VariableKind::Boolean(r) => r.start.is_some(),
            VariableKind::String(r) => r.start.is_some(),
            VariableKind::Enumeration(r) => r.start.is_some(),
        };
        let needs_start = causality == Causality::Input
            || matches!(initial, Some(Initial::Exact | Initial::Approx));
        if needs_start && !has_start {
            log::warn!(
                target: "fmi2::model_description",
                "variable '{name}' (causality {causality}, initial {}) has no start value",
                initial.map_or("none", Initial::as_str)
            );
        }
        Ok(ScalarVariable {
            name,
            value_reference,
            description,
            causality,
            variability,
            initial,
            can_handle_multiple_set_per_time_instant: multiple_set,
            kind,
        })
    }

    fn parse_real_variable(&mut self, e: &BytesStart<'a>) -> PResult<VariableKind> {
        let mut r = RealVariable::default();
        for (k, v) in self.attributes(e)? {
            match k {
                b"declaredType" => r.declared_type = Some(v.into_owned()),
                b"start" => r.start = Some(self.parse_number("Real", k, &v)?),
                b"derivative" => r.derivative = Some(self.parse_number("Real", k, &v)?),
                b"reinit" => r.reinit = self.parse_bool("Real", k, &v)?,
                _ => {
                    self.real_attribute("Real", &mut r.attributes, k, v)?;
                }
            }
        }
        Ok(VariableKind::Real(r))
    }

    fn parse_integer_variable(
        &mut self,
        e: &BytesStart<'a>,
        enumeration: bool,
    ) -> PResult<VariableKind> {
        let element = if enumeration {
            "Enumeration"
        } else {
            "Integer"
        };
        let mut declared_type = None;
        let mut attributes = IntegerAttributes::default();
        let mut start = None;
        for (k, v) in self.attributes(e)? {
            match k {
                b"declaredType" => declared_type = Some(v.into_owned()),
                b"start" => start = Some(self.parse_number(element, k, &v)?),
                _ => {
                    self.integer_attribute(element, &mut attributes, k, v)?;
                }
            }
        }
        if enumeration {
            let declared_type = declared_type
                .ok_or_else(|| self.invalid("<Enumeration> variable has no declaredType"))?;
            Ok(VariableKind::Enumeration(EnumerationVariable {
                declared_type,
                attributes,
                start,
            }))
        } else {
            Ok(VariableKind::Integer(IntegerVariable {
                declared_type,
                attributes,
                start,
            }))
        }
    }

    fn parse_unknown(&mut self, e: &BytesStart<'a>) -> PResult<Unknown> {
        let mut index = None;
        let mut dependencies = None;
        let mut kinds = None;
        for (k, v) in self.attributes(e)? {
            match k {
                b"index" => index = Some(self.parse_number("Unknown", k, &v)?),
                b"dependencies" => {
                    let list = v
                        .split_ascii_whitespace()
                        .map(|d| self.parse_number::<u32>("Unknown", k, d))
                        .collect::<PResult<Vec<u32>>>()?;
                    dependencies = Some(list);
                }
                b"dependenciesKind" => {
                    let list = v
                        .split_ascii_whitespace()
                        .map(|d| self.parse_keyword::<DependencyKind>(d))
                        .collect::<PResult<Vec<_>>>()?;
                    kinds = Some(list);
                }
                _ => {}
            }
        }
        let index = index.ok_or_else(|| self.invalid("<Unknown> has no index attribute"))?;
        match (&dependencies, &kinds) {
            (Some(d), Some(k)) if d.len() != k.len() => {
                return Err(self.invalid(format!(
                    "<Unknown index=\"{index}\"> has {} dependencies but {} dependenciesKind",
                    d.len(),
                    k.len()
                )))
            }
            (None, Some(_)) => {
                return Err(self.invalid(format!(
                    "<Unknown index=\"{index}\"> has dependenciesKind without dependencies"
                )))
            }
            _ => {}
        }
        Ok(Unknown {
            index,
            dependencies,
            dependencies_kind: kinds,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wrap(vars: &str) -> String {
        format!(
            r#"<?xml version="1.0"?>
<fmiModelDescription fmiVersion="2.0" modelName="m" guid="{{g}}">
  <CoSimulation modelIdentifier="m"/>
  <ModelVariables>
{vars}
  </ModelVariables>
  <ModelStructure/>
</fmiModelDescription>"#
        )
    }

    fn err_text(xml: &str) -> String {
        ModelDescription::parse_str(xml).unwrap_err().to_string()
    }

    #[test]
    fn defaults_follow_the_fmi_rules() {
        let md = ModelDescription::parse_str(&wrap(
            r#"<ScalarVariable name="a" valueReference="1"><Real/></ScalarVariable>
               <ScalarVariable name="p" valueReference="2" causality="parameter" variability="fixed"><Real start="1"/></ScalarVariable>
               <ScalarVariable name="cp" valueReference="3" causality="calculatedParameter" variability="fixed"><Real/></ScalarVariable>
               <ScalarVariable name="i" valueReference="4" causality="input"><Integer start="2"/></ScalarVariable>
               <ScalarVariable name="c" valueReference="5" variability="constant"><Boolean start="true"/></ScalarVariable>"#,
        ))
        .unwrap();
        let v = &md.model_variables;
        assert_eq!(
            (v[0].causality, v[0].variability, v[0].initial),
            (
                Causality::Local,
                Variability::Continuous,
                Some(Initial::Calculated)
            )
        );
        assert_eq!(v[1].initial, Some(Initial::Exact));
        assert_eq!(v[2].initial, Some(Initial::Calculated));
        assert_eq!(
            (v[3].variability, v[3].initial),
            (Variability::Discrete, None)
        );
        assert_eq!(v[4].initial, Some(Initial::Exact));
        assert_eq!(
            md.variable_naming_convention,
            VariableNamingConvention::Flat
        );
        assert_eq!(md.number_of_event_indicators, 0);
        let cs = md.co_simulation.unwrap();
        assert!(!cs.can_get_and_set_fmu_state && cs.max_output_derivative_order == 0);
    }

    #[test]
    fn typed_start_values_and_attributes_are_parsed() {
        let md = ModelDescription::parse_str(&wrap(
            r#"<ScalarVariable name="r" valueReference="0" causality="parameter" variability="tunable" description="a &amp; b">
                 <Real start="-1.5e3" min="-1e4" max="INF" nominal="2" unit="W" reinit="false"/>
               </ScalarVariable>
               <ScalarVariable name="s" valueReference="0" causality="parameter" variability="fixed"><String start="x&lt;y"/></ScalarVariable>"#,
        ))
        .unwrap();
        let r = &md.model_variables[0];
        assert_eq!(r.description.as_deref(), Some("a & b"));
        match &r.kind {
            VariableKind::Real(real) => {
                assert_eq!(real.start, Some(-1500.0));
                assert_eq!(real.attributes.max, Some(f64::INFINITY));
                assert_eq!(real.attributes.unit.as_deref(), Some("W"));
            }
            other => panic!("{other:?}"),
        }
        match &md.model_variables[1].kind {
            VariableKind::String(s) => assert_eq!(s.start.as_deref(), Some("x<y")),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn invalid_causality_variability_combination_is_rejected() {
        let text = err_text(&wrap(
            r#"<ScalarVariable name="bad" valueReference="0" causality="parameter" variability="continuous"><Real/></ScalarVariable>"#,
        ));
        assert!(
            text.contains("'bad'") && text.contains("not allowed"),
            "{text}"
        );
    }

    #[test]
    fn unknown_keyword_lists_the_valid_ones() {
        let text = err_text(&wrap(
            r#"<ScalarVariable name="v" valueReference="0" causality="outptu"><Real/></ScalarVariable>"#,
        ));
        assert!(text.contains("outptu") && text.contains("output"), "{text}");
    }

    #[test]
    fn a_bad_number_names_attribute_and_position() {
        let text = err_text(&wrap(
            r#"<ScalarVariable name="v" valueReference="zero"><Real/></ScalarVariable>"#,
        ));
        assert!(text.contains("valueReference=\"zero\""), "{text}");
        assert!(text.contains("line 5, column 1"), "{text}");
    }

    #[test]
    fn duplicate_names_and_dangling_indices_are_rejected() {
        let dup = err_text(&wrap(
            r#"<ScalarVariable name="a" valueReference="0"><Real/></ScalarVariable>
<ScalarVariable name="a" valueReference="1"><Real/></ScalarVariable>"#,
        ));
        assert!(dup.contains("duplicate variable name 'a'"), "{dup}");
        let xml = wrap(
            r#"<ScalarVariable name="a" valueReference="0"><Real derivative="7"/></ScalarVariable>"#,
        );
        assert!(err_text(&xml).contains("derivative=\"7\""));
        let xml = wrap(r#"<ScalarVariable name="a" valueReference="0"><Real/></ScalarVariable>"#)
            .replace(
                "<ModelStructure/>",
                r#"<ModelStructure><Outputs><Unknown index="2"/></Outputs></ModelStructure>"#,
            );
        assert!(err_text(&xml).contains("index=\"2\""));
    }

    #[test]
    fn a_variable_without_type_element_is_rejected() {
        let text = err_text(&wrap(r#"<ScalarVariable name="a" valueReference="0"/>"#));
        assert!(text.contains("no Real/Integer"), "{text}");
    }

    #[test]
    fn unknown_elements_and_annotations_are_skipped() {
        let md = ModelDescription::parse_str(&wrap(
            r#"<ScalarVariable name="a" valueReference="0"><Real/><Annotations><Tool name="x"><Real/></Tool></Annotations></ScalarVariable>"#,
        ).replace("<ModelStructure/>", "<VendorAnnotations><Tool name=\"t\"><ModelVariables/></Tool></VendorAnnotations><ModelStructure/>"))
        .unwrap();
        assert_eq!(md.model_variables.len(), 1);
    }

    #[test]
    fn truncated_document_reports_the_unclosed_element() {
        let full = wrap(r#"<ScalarVariable name="a" valueReference="0"><Real/></ScalarVariable>"#);
        let cut = &full[..full.find("</ModelVariables>").unwrap()];
        match ModelDescription::parse_str(cut).unwrap_err() {
            Fmi2Error::MalformedXml { message, line, .. } => {
                assert!(
                    message.contains("not closed") || message.contains("ModelVariables"),
                    "{message}"
                );
                assert!(line >= 5);
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn mismatched_end_tag_is_malformed_with_position() {
        let xml = "<fmiModelDescription fmiVersion=\"2.0\" modelName=\"m\" guid=\"g\">\n  <ModelVariables>\n  </ModelVariablez>\n</fmiModelDescription>";
        match ModelDescription::parse_str(xml).unwrap_err() {
            Fmi2Error::MalformedXml { line, column, .. } => assert_eq!((line, column), (3, 3)),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn other_fmi_versions_and_roots_are_rejected() {
        let v1 = "<fmiModelDescription fmiVersion=\"1.0\" modelName=\"m\" guid=\"g\"/>";
        assert!(matches!(
            ModelDescription::parse_str(v1),
            Err(Fmi2Error::UnsupportedFmiVersion { found }) if found == "1.0"
        ));
        assert!(err_text("<html/>").contains("root element is <html>"));
        assert!(err_text("").contains("no root element"));
    }

    #[test]
    fn model_identifier_must_be_a_plain_file_stem() {
        let xml = wrap("").replace("modelIdentifier=\"m\"", "modelIdentifier=\"../evil\"");
        assert!(err_text(&xml).contains("not a valid file name stem"));
    }

    #[test]
    fn line_column_counts_characters_not_bytes() {
        let s = "ab\nçd<x".as_bytes();
        assert_eq!(line_column(s, s.len() - 2), (2, 3));
        assert_eq!(line_column(s, 0), (1, 1));
    }
}
