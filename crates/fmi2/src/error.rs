//! The one error type of the crate.
//!
//! Every variant names the thing that went wrong (the archive entry, the
//! symbol, the variable, the FMI call and its time) so that a user handed a
//! broken or hostile FMU can see what to fix without a debugger.

use std::fmt;
use std::path::PathBuf;

use crate::ffi::Interface;
use crate::model_description::{Causality, Variability, VariableType};

/// Status codes returned by FMI 2.0 functions (`fmi2Status`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Fmi2Status {
    /// `fmi2OK`: all well.
    Ok,
    /// `fmi2Warning`: something is questionable but the call completed.
    Warning,
    /// `fmi2Discard`: the call could not be completed (e.g. step too large).
    Discard,
    /// `fmi2Error`: the instance is unusable until reset.
    Error,
    /// `fmi2Fatal`: every instance of the model is unusable.
    Fatal,
    /// `fmi2Pending`: asynchronous step still running (unsupported here).
    Pending,
    /// A value outside the FMI 2.0 enumeration (a broken FMU).
    Unknown(i32),
}

impl Fmi2Status {
    /// Converts the raw C enumeration value.
    pub fn from_raw(raw: i32) -> Self {
        match raw {
            0 => Fmi2Status::Ok,
            1 => Fmi2Status::Warning,
            2 => Fmi2Status::Discard,
            3 => Fmi2Status::Error,
            4 => Fmi2Status::Fatal,
            5 => Fmi2Status::Pending,
            other => Fmi2Status::Unknown(other),
        }
    }

    /// The C name of the status, e.g. `fmi2Error`.
    pub fn name(self) -> &'static str {
        match self {
            Fmi2Status::Ok => "fmi2OK",
            Fmi2Status::Warning => "fmi2Warning",
            Fmi2Status::Discard => "fmi2Discard",
            Fmi2Status::Error => "fmi2Error",
            Fmi2Status::Fatal => "fmi2Fatal",
            Fmi2Status::Pending => "fmi2Pending",
            Fmi2Status::Unknown(_) => "unknown fmi2Status",
        }
    }
}

impl fmt::Display for Fmi2Status {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Fmi2Status::Unknown(v) => write!(f, "unknown fmi2Status {v}"),
            other => f.write_str(other.name()),
        }
    }
}

/// Life-cycle phase of an instance (FMI 2.0 sections 4.2.4 and 3.2.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Phase {
    /// After `fmi2Instantiate` or `fmi2Reset`.
    Instantiated,
    /// Between `fmi2EnterInitializationMode` and `fmi2ExitInitializationMode`.
    InitializationMode,
    /// Co-simulation, after `fmi2ExitInitializationMode`: `fmi2DoStep` may
    /// be called.
    StepMode,
    /// Model exchange, after `fmi2ExitInitializationMode` or
    /// `fmi2EnterEventMode`: discrete states are updated
    /// (`fmi2NewDiscreteStates`).
    EventMode,
    /// Model exchange, after `fmi2EnterContinuousTimeMode`: the importer
    /// integrates (`fmi2SetTime`, `fmi2SetContinuousStates`,
    /// `fmi2GetDerivatives`, `fmi2GetEventIndicators`).
    ContinuousTimeMode,
    /// After `fmi2Terminate`.
    Terminated,
    /// After a call returned `fmi2Error`: only getters, reset and free.
    Failed,
    /// After a call returned `fmi2Fatal`: only free (drop).
    Fatal,
}

impl fmt::Display for Phase {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Phase::Instantiated => "Instantiated",
            Phase::InitializationMode => "InitializationMode",
            Phase::StepMode => "StepMode",
            Phase::EventMode => "EventMode",
            Phase::ContinuousTimeMode => "ContinuousTimeMode",
            Phase::Terminated => "Terminated",
            Phase::Failed => "Failed (after fmi2Error)",
            Phase::Fatal => "Fatal (after fmi2Fatal)",
        })
    }
}

/// Joins the last FMU log messages for an error message.
fn format_messages(messages: &[String]) -> String {
    if messages.is_empty() {
        " (the FMU logged no message)".to_string()
    } else {
        let mut out = String::from("; last FMU messages:");
        for m in messages {
            out.push_str("\n  ");
            out.push_str(m);
        }
        out
    }
}

fn format_suggestions(suggestions: &[String]) -> String {
    if suggestions.is_empty() {
        String::new()
    } else {
        format!(
            "; did you mean {}?",
            suggestions
                .iter()
                .map(|s| format!("'{s}'"))
                .collect::<Vec<_>>()
                .join(", ")
        )
    }
}

fn format_platforms(platforms: &[String]) -> String {
    if platforms.is_empty() {
        "none (the archive has no binaries/ folder)".to_string()
    } else {
        platforms.join(", ")
    }
}

/// `1 GiB (1073741824 bytes)`: a limit as a reader sees it, and exactly.
pub(crate) fn byte_size(bytes: u64) -> String {
    let units = [(1u64 << 30, "GiB"), (1 << 20, "MiB"), (1 << 10, "KiB")];
    match units.iter().find(|(unit, _)| bytes >= *unit) {
        Some((unit, name)) => {
            let value = bytes as f64 / *unit as f64;
            let shown = if bytes.is_multiple_of(*unit) {
                format!("{value:.0}")
            } else {
                format!("{value:.1}")
            };
            format!("{shown} {name} ({bytes} bytes)")
        }
        None => format!("{bytes} bytes"),
    }
}

/// Everything that can go wrong while opening, loading or driving an FMU.
///
/// `#[non_exhaustive]`: new failure kinds may be added, so matches need a
/// catch-all arm.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Fmi2Error {
    /// Reading a file or creating the unpack directory failed.
    #[error("I/O error on {path}")]
    Io {
        /// The file or directory involved.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },

    /// The file is not a readable zip archive.
    #[error("{path} is not an FMU: not a valid zip archive ({reason})")]
    NotAZip {
        /// The archive.
        path: PathBuf,
        /// What the zip reader said.
        reason: String,
    },

    /// An entry could not be read or decompressed.
    #[error("cannot extract entry '{entry}': {reason}")]
    CorruptEntry {
        /// The entry name as stored in the archive.
        entry: String,
        /// What failed.
        reason: String,
    },

    /// An entry name is an absolute path (would write outside the unpack dir).
    #[error("archive entry '{entry}' has an absolute path; refusing to unpack")]
    AbsolutePathEntry {
        /// The entry name.
        entry: String,
    },

    /// An entry name contains `..` (zip-slip).
    #[error("archive entry '{entry}' contains a '..' component (zip-slip); refusing to unpack")]
    ParentDirEntry {
        /// The entry name.
        entry: String,
    },

    /// An entry name is not usable as a relative path (NUL byte, empty, ...).
    #[error("archive entry '{entry}' has an invalid name: {reason}")]
    InvalidEntryName {
        /// The entry name (lossily decoded).
        entry: String,
        /// Why it is rejected.
        reason: String,
    },

    /// An entry is a symbolic link (could point outside the unpack dir).
    #[error("archive entry '{entry}' is a symbolic link; refusing to unpack")]
    SymlinkEntry {
        /// The entry name.
        entry: String,
    },

    /// The archive would unpack to more than the configured limit
    /// ([`crate::OpenOptions::max_unpacked_bytes`]; the message is for the
    /// user of a program, who cannot change it).
    #[error(
        "archive unpacks to more than the limit of {} (at entry '{entry}', {size} bytes so far); \
         an FMU that large is refused",
        crate::error::byte_size(*limit)
    )]
    TooLarge {
        /// The entry at which the limit was crossed.
        entry: String,
        /// Bytes (declared or counted) up to and including that entry.
        size: u64,
        /// The configured limit.
        limit: u64,
    },

    /// The archive has more entries than the configured limit.
    #[error("archive has {count} entries, more than the limit of {limit}; an FMU with that many is refused")]
    TooManyEntries {
        /// Entries in the archive.
        count: usize,
        /// The configured limit.
        limit: usize,
    },

    /// The archive has no `modelDescription.xml` at its root.
    #[error("the FMU has no modelDescription.xml at the archive root")]
    MissingModelDescription,

    /// `modelDescription.xml` is not well-formed XML.
    #[error("malformed modelDescription.xml at line {line}, column {column}: {message}")]
    MalformedXml {
        /// 1-based line.
        line: usize,
        /// 1-based column (in characters).
        column: usize,
        /// What is wrong.
        message: String,
    },

    /// `modelDescription.xml` is well-formed but violates the FMI 2.0 schema.
    #[error("invalid modelDescription.xml at line {line}, column {column}: {message}")]
    InvalidModelDescription {
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What is wrong.
        message: String,
    },

    /// The FMU is not an FMI 2.0 FMU.
    #[error("unsupported fmiVersion \"{found}\": this importer reads FMI 2.0 only")]
    UnsupportedFmiVersion {
        /// The `fmiVersion` attribute found.
        found: String,
    },

    /// The FMU declares neither a `CoSimulation` nor a `ModelExchange` element.
    #[error(
        "the FMU declares neither CoSimulation nor ModelExchange: there is nothing to instantiate"
    )]
    NoInterface,

    /// An instance was asked for an interface the FMU does not declare.
    #[error(
        "the FMU has no {interface} interface (no {} element); it declares: {}",
        match .interface { Interface::CoSimulation => "CoSimulation", Interface::ModelExchange => "ModelExchange" },
        if .declared.is_empty() { "none usable".to_string() } else {
            .declared.iter().map(|i| i.to_string()).collect::<Vec<_>>().join(", ")
        }
    )]
    InterfaceNotDeclared {
        /// The interface asked for.
        interface: Interface,
        /// The usable interfaces of the FMU.
        declared: Vec<Interface>,
    },

    /// The FMU declares the interface but its library does not export all
    /// of that interface's functions.
    #[error(
        "the FMU declares the {interface} interface, but {library} does not export all of its \
         functions (run `tclrl fmu validate --run` or set RUST_LOG=fmi2=warn to see which)"
    )]
    InterfaceUnavailable {
        /// The interface.
        interface: Interface,
        /// The shared library.
        library: PathBuf,
    },

    /// A model-exchange array (continuous states, derivatives, event
    /// indicators, nominals) has another length than the model declares.
    #[error("{operation}: the model has {expected} {what}, but {got} values were passed")]
    WrongArrayLength {
        /// The call.
        operation: &'static str,
        /// What the array holds, e.g. "continuous states".
        what: &'static str,
        /// The declared length.
        expected: usize,
        /// The slice's length.
        got: usize,
    },

    /// No shared library for this platform in the archive.
    #[error(
        "no binary for platform {platform}: expected binaries/{platform}/{model_identifier}.so; \
         platforms present: {}", format_platforms(.present)
    )]
    NoBinaryForPlatform {
        /// The platform searched (`linux64`).
        platform: String,
        /// The model identifier (file stem of the library).
        model_identifier: String,
        /// The folders found under `binaries/`.
        present: Vec<String>,
    },

    /// `dlopen` failed.
    #[error("cannot load {path}: {message}")]
    LibraryLoad {
        /// The shared library.
        path: PathBuf,
        /// The loader's message.
        message: String,
    },

    /// A required `fmi2*` function is not exported by the library.
    #[error("the FMU library {library} does not export the required function {symbol}")]
    MissingSymbol {
        /// The missing function, e.g. `fmi2DoStep`.
        symbol: &'static str,
        /// The shared library.
        library: PathBuf,
    },

    /// No variable of that name.
    #[error("no variable named '{name}'{}", format_suggestions(.suggestions))]
    UnknownVariable {
        /// The name asked for.
        name: String,
        /// The nearest existing names.
        suggestions: Vec<String>,
    },

    /// No variable of that type has this value reference.
    #[error("no {var_type} variable has value reference {vr}")]
    UnknownValueReference {
        /// The value reference.
        vr: u32,
        /// The type of the call.
        var_type: VariableType,
    },

    /// The variable exists but has another type than the call.
    #[error("variable '{name}' is {actual}, not {expected}")]
    TypeMismatch {
        /// The variable.
        name: String,
        /// The type the call expected.
        expected: VariableType,
        /// The variable's type.
        actual: VariableType,
    },

    /// The FMI rules forbid setting this variable in this phase.
    #[error(
        "cannot set variable '{name}' (causality {causality}, variability {variability}) \
         in phase {phase}: {rule}"
    )]
    SetNotAllowed {
        /// The variable.
        name: String,
        /// Its causality.
        causality: Causality,
        /// Its variability.
        variability: Variability,
        /// The instance's phase.
        phase: Phase,
        /// The FMI rule that forbids it.
        rule: &'static str,
    },

    /// The call is not allowed in the instance's current phase.
    #[error("{operation} is not allowed in phase {phase}")]
    WrongPhase {
        /// The call, e.g. `fmi2DoStep`.
        operation: &'static str,
        /// The instance's phase.
        phase: Phase,
    },

    /// Value-reference and value slices differ in length.
    #[error("{operation}: {vrs} value references but {values} values")]
    LengthMismatch {
        /// The call.
        operation: &'static str,
        /// Length of the value-reference slice.
        vrs: usize,
        /// Length of the value slice.
        values: usize,
    },

    /// A string passed to the FMU contains a NUL byte.
    #[error("{what} contains a NUL byte and cannot be passed to the FMU")]
    NulInString {
        /// Which string.
        what: String,
    },

    /// The FMU does not support the requested optional capability.
    #[error("the FMU does not support {capability} ({flag}=\"false\")")]
    CapabilityMissing {
        /// What was asked for.
        capability: &'static str,
        /// The model-description flag that would enable it.
        flag: &'static str,
    },

    /// The FMU declares `canBeInstantiatedOnlyOncePerProcess` and one
    /// instance is alive.
    #[error(
        "the FMU '{model_identifier}' declares canBeInstantiatedOnlyOncePerProcess and an \
         instance is still alive; drop it before instantiating again"
    )]
    AlreadyInstantiated {
        /// The model identifier.
        model_identifier: String,
    },

    /// `fmi2Instantiate` returned NULL.
    #[error("fmi2Instantiate returned NULL for instance '{instance_name}'{}", format_messages(.messages))]
    InstantiationFailed {
        /// The instance name passed.
        instance_name: String,
        /// The messages the FMU logged meanwhile.
        messages: Vec<String>,
    },

    /// An FMI call returned fmi2Discard, fmi2Error, fmi2Fatal or fmi2Pending.
    #[error("{function} returned {status} at t = {time}{}", format_messages(.messages))]
    CallFailed {
        /// The C function, e.g. `fmi2DoStep`.
        function: &'static str,
        /// What it returned.
        status: Fmi2Status,
        /// Communication time of the call.
        time: f64,
        /// The last messages the FMU logged (at most 64, those since the
        /// previous reported failure).
        messages: Vec<String>,
    },

    /// An [`crate::FmuState`] was passed to an instance that did not create it.
    #[error("the FMU state belongs to another instance")]
    ForeignFmuState,

    /// The FMU ended the simulation itself: `fmi2DoStep` returned
    /// `fmi2Discard` and `fmi2GetBooleanStatus(fmi2Terminated)` is true.
    /// Normal FMI behaviour (a model reaching its end condition), not a
    /// failure of the FMU: [`crate::CoSimulationInstance::step`] reports it as
    /// [`crate::StepOutcome::Terminated`]; [`crate::CoSimulationInstance::do_step`],
    /// which has no outcome to return, reports it as this error, and so does
    /// every later step request.
    #[error(
        "the FMU terminated the simulation itself at t = {time} (fmi2DoStep returned \
         fmi2Discard with fmi2Terminated = true); no further step is possible{}",
        format_messages(.messages)
    )]
    FmuTerminated {
        /// `fmi2LastSuccessfulTime`: how far the FMU got.
        time: f64,
        /// The FMU's last messages.
        messages: Vec<String>,
    },

    /// `fmi2DoStep` returned `fmi2Discard` and the FMU did not terminate:
    /// it could not complete the step (e.g. its tolerance was not met).
    #[error(
        "fmi2DoStep returned fmi2Discard at t = {time} (step size {step_size}) without \
         terminating (fmi2Terminated = false){}{}",
        .last_successful_time.map(|t| format!("; last successful time {t}")).unwrap_or_default(),
        format_messages(.messages)
    )]
    StepDiscarded {
        /// Communication time of the step.
        time: f64,
        /// Its size.
        step_size: f64,
        /// `fmi2LastSuccessfulTime`, if the FMU reported it.
        last_successful_time: Option<f64>,
        /// The FMU's last messages.
        messages: Vec<String>,
    },

    /// `fmi2DoStep` returned `fmi2Pending`: the FMU started an asynchronous
    /// step, which this importer does not support (it never asks for one).
    /// The step was cancelled with `fmi2CancelStep`.
    #[error(
        "fmi2DoStep returned fmi2Pending at t = {time}: the FMU runs the step asynchronously, \
         which this importer does not support{}; the step was cancelled{}",
        if *.declared_asynchronous { "" } else { " (and the FMU declares canRunAsynchronuously=\"false\")" },
        format_messages(.messages)
    )]
    AsynchronousStep {
        /// Communication time of the step.
        time: f64,
        /// Whether the model description declares `canRunAsynchronuously`.
        declared_asynchronous: bool,
        /// The FMU's last messages.
        messages: Vec<String>,
    },

    /// A communication step that FMI 2.0 forbids (`communicationStepSize`
    /// must be > 0: zero, negative and NaN are refused before the call).
    #[error("fmi2DoStep needs a step size > 0; got step size {step_size} at t = {time}")]
    InvalidStep {
        /// The requested communication point.
        time: f64,
        /// The requested step size.
        step_size: f64,
    },

    /// The importer-side integrator of a Model Exchange instance failed
    /// (e.g. it could not meet its tolerances, or the step size underflowed).
    #[error("the {method} integrator failed at t = {time}: {message}")]
    IntegrationFailed {
        /// The integration method, e.g. `bdf`.
        method: &'static str,
        /// The time the integrator had reached.
        time: f64,
        /// What the integrator reported.
        message: String,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_error_repeats_its_cause() {
        let errors: [&(dyn std::error::Error + 'static); 2] = [
            &Fmi2Error::Io {
                path: PathBuf::from("m.fmu"),
                source: std::io::Error::new(
                    std::io::ErrorKind::PermissionDenied,
                    "permission denied",
                ),
            },
            &crate::SimulationError::Recorder(Box::new(std::io::Error::new(
                std::io::ErrorKind::PermissionDenied,
                "permission denied",
            ))),
        ];
        for e in errors {
            assert_eq!(error_text::repeated_cause(e), None);
            assert!(error_text::chain(e).ends_with(": permission denied"), "{e}");
        }
    }
}
