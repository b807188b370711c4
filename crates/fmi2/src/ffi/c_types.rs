//! The FMI 2.0 C types, written from the standard (section 2.1): every
//! type is a C `int`, `unsigned int`, `double`, `char*` or `void*` on Linux
//! x86-64, every enumeration is passed as `int`; the function-pointer
//! types, the logger shim's declarations and the trampoline that hands its
//! formatted messages to Rust.

use std::ffi::{c_char, c_double, c_int, c_uint, c_void, CStr};
use std::panic::{catch_unwind, AssertUnwindSafe};

use crate::error::Fmi2Status;
use crate::logging::{LogRecord, LogSink};

/// `fmi2Component`: opaque instance pointer.
pub(super) type Component = *mut c_void;
/// `fmi2ComponentEnvironment`: opaque pointer handed back to callbacks.
pub(super) type ComponentEnvironment = *mut c_void;
/// `fmi2FMUstate`: opaque state pointer.
pub(super) type StatePtr = *mut c_void;
/// `fmi2ValueReference`.
pub(super) type ValueReference = c_uint;
/// `fmi2Boolean` (`fmi2True` = 1, `fmi2False` = 0).
pub(crate) type RawBoolean = c_int;
/// `fmi2Status` as returned.
pub(super) type RawStatus = c_int;
/// `fmi2String`.
pub(super) type FmiString = *const c_char;

/// `fmi2Type::fmi2ModelExchange`.
pub(super) const FMI2_MODEL_EXCHANGE: c_int = 0;
/// `fmi2Type::fmi2CoSimulation`.
pub(super) const FMI2_CO_SIMULATION: c_int = 1;

/// Which FMI 2.0 interface an instance is created for (`fmi2Type`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Interface {
    /// `fmi2ModelExchange`: the importer integrates the model's equations.
    ModelExchange,
    /// `fmi2CoSimulation`: the FMU integrates itself in `fmi2DoStep`.
    CoSimulation,
}

impl Interface {
    /// The `fmi2Type` enumeration value.
    pub(super) fn raw(self) -> c_int {
        match self {
            Interface::ModelExchange => FMI2_MODEL_EXCHANGE,
            Interface::CoSimulation => FMI2_CO_SIMULATION,
        }
    }

    /// The C name, e.g. `fmi2ModelExchange` (for call traces).
    pub fn fmi_type_name(self) -> &'static str {
        match self {
            Interface::ModelExchange => "fmi2ModelExchange",
            Interface::CoSimulation => "fmi2CoSimulation",
        }
    }
}

impl std::fmt::Display for Interface {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Interface::ModelExchange => "Model Exchange",
            Interface::CoSimulation => "Co-Simulation",
        })
    }
}

/// `fmi2EventInfo` (FMI 2.0 section 3.2.2), as filled by
/// `fmi2NewDiscreteStates`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct RawEventInfo {
    pub(super) new_discrete_states_needed: RawBoolean,
    pub(super) terminate_simulation: RawBoolean,
    pub(super) nominals_of_continuous_states_changed: RawBoolean,
    pub(super) values_of_continuous_states_changed: RawBoolean,
    pub(super) next_event_time_defined: RawBoolean,
    pub(super) next_event_time: c_double,
}

/// What `fmi2NewDiscreteStates` reported (`fmi2EventInfo` as Rust values).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EventInfo {
    /// Another event iteration is needed (call `new_discrete_states` again).
    pub new_discrete_states_needed: bool,
    /// The model asks to end the simulation.
    pub terminate_simulation: bool,
    /// The nominal values of the continuous states changed.
    pub nominals_of_continuous_states_changed: bool,
    /// The continuous states were re-initialised: the integrator must
    /// read them again and restart.
    pub values_of_continuous_states_changed: bool,
    /// The next time event, if the model has one scheduled.
    pub next_event_time: Option<f64>,
}

/// `fmi2StatusKind`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(i32)]
pub enum StatusKind {
    /// `fmi2DoStepStatus`.
    DoStepStatus = 0,
    /// `fmi2PendingStatus`.
    PendingStatus = 1,
    /// `fmi2LastSuccessfulTime`.
    LastSuccessfulTime = 2,
    /// `fmi2Terminated`.
    Terminated = 3,
}

pub(super) type LoggerFn =
    unsafe extern "C" fn(ComponentEnvironment, FmiString, RawStatus, FmiString, FmiString, ...);
pub(super) type AllocateMemoryFn = unsafe extern "C" fn(usize, usize) -> *mut c_void;
pub(super) type FreeMemoryFn = unsafe extern "C" fn(*mut c_void);
pub(super) type StepFinishedFn = unsafe extern "C" fn(ComponentEnvironment, RawStatus);

/// `fmi2CallbackFunctions`.
#[repr(C)]
pub(super) struct CallbackFunctions {
    pub(super) logger: Option<LoggerFn>,
    pub(super) allocate_memory: Option<AllocateMemoryFn>,
    pub(super) free_memory: Option<FreeMemoryFn>,
    pub(super) step_finished: Option<StepFinishedFn>,
    pub(super) component_environment: ComponentEnvironment,
}

/// What we pass as component environment; layout shared with
/// `csrc/logger_shim.c` (`tclrl_fmi2_environment`).
#[repr(C)]
pub(super) struct LoggerEnvironment {
    pub(super) sink: unsafe extern "C" fn(*mut c_void, FmiString, RawStatus, FmiString, FmiString),
    pub(super) user: *const c_void,
}

pub(super) type GetTypesPlatformFn = unsafe extern "C" fn() -> FmiString;
pub(super) type GetVersionFn = unsafe extern "C" fn() -> FmiString;
pub(super) type SetDebugLoggingFn =
    unsafe extern "C" fn(Component, RawBoolean, usize, *const FmiString) -> RawStatus;
pub(super) type InstantiateFn = unsafe extern "C" fn(
    FmiString,
    c_int,
    FmiString,
    FmiString,
    *const CallbackFunctions,
    RawBoolean,
    RawBoolean,
) -> Component;
pub(super) type FreeInstanceFn = unsafe extern "C" fn(Component);
pub(super) type SetupExperimentFn = unsafe extern "C" fn(
    Component,
    RawBoolean,
    c_double,
    c_double,
    RawBoolean,
    c_double,
) -> RawStatus;
pub(super) type ComponentFn = unsafe extern "C" fn(Component) -> RawStatus;
pub(super) type GetRealFn =
    unsafe extern "C" fn(Component, *const ValueReference, usize, *mut c_double) -> RawStatus;
pub(super) type GetIntegerFn =
    unsafe extern "C" fn(Component, *const ValueReference, usize, *mut c_int) -> RawStatus;
pub(super) type GetBooleanFn =
    unsafe extern "C" fn(Component, *const ValueReference, usize, *mut RawBoolean) -> RawStatus;
pub(super) type GetStringFn =
    unsafe extern "C" fn(Component, *const ValueReference, usize, *mut FmiString) -> RawStatus;
pub(super) type SetRealFn =
    unsafe extern "C" fn(Component, *const ValueReference, usize, *const c_double) -> RawStatus;
pub(super) type SetIntegerFn =
    unsafe extern "C" fn(Component, *const ValueReference, usize, *const c_int) -> RawStatus;
pub(super) type SetBooleanFn =
    unsafe extern "C" fn(Component, *const ValueReference, usize, *const RawBoolean) -> RawStatus;
pub(super) type SetStringFn =
    unsafe extern "C" fn(Component, *const ValueReference, usize, *const FmiString) -> RawStatus;
pub(super) type GetFmuStateFn = unsafe extern "C" fn(Component, *mut StatePtr) -> RawStatus;
pub(super) type SetFmuStateFn = unsafe extern "C" fn(Component, StatePtr) -> RawStatus;
pub(super) type FreeFmuStateFn = unsafe extern "C" fn(Component, *mut StatePtr) -> RawStatus;
pub(super) type SerializedSizeFn =
    unsafe extern "C" fn(Component, StatePtr, *mut usize) -> RawStatus;
pub(super) type SerializeFn =
    unsafe extern "C" fn(Component, StatePtr, *mut c_char, usize) -> RawStatus;
pub(super) type DeSerializeFn =
    unsafe extern "C" fn(Component, *const c_char, usize, *mut StatePtr) -> RawStatus;
pub(super) type DirectionalDerivativeFn = unsafe extern "C" fn(
    Component,
    *const ValueReference,
    usize,
    *const ValueReference,
    usize,
    *const c_double,
    *mut c_double,
) -> RawStatus;
pub(super) type InputDerivativesFn = unsafe extern "C" fn(
    Component,
    *const ValueReference,
    usize,
    *const c_int,
    *const c_double,
) -> RawStatus;
pub(super) type OutputDerivativesFn = unsafe extern "C" fn(
    Component,
    *const ValueReference,
    usize,
    *const c_int,
    *mut c_double,
) -> RawStatus;
pub(super) type DoStepFn =
    unsafe extern "C" fn(Component, c_double, c_double, RawBoolean) -> RawStatus;
pub(super) type GetStatusFn = unsafe extern "C" fn(Component, c_int, *mut RawStatus) -> RawStatus;
pub(super) type GetRealStatusFn =
    unsafe extern "C" fn(Component, c_int, *mut c_double) -> RawStatus;
pub(super) type GetIntegerStatusFn =
    unsafe extern "C" fn(Component, c_int, *mut c_int) -> RawStatus;
pub(super) type GetBooleanStatusFn =
    unsafe extern "C" fn(Component, c_int, *mut RawBoolean) -> RawStatus;
pub(super) type GetStringStatusFn =
    unsafe extern "C" fn(Component, c_int, *mut FmiString) -> RawStatus;
pub(super) type NewDiscreteStatesFn =
    unsafe extern "C" fn(Component, *mut RawEventInfo) -> RawStatus;
pub(super) type CompletedIntegratorStepFn =
    unsafe extern "C" fn(Component, RawBoolean, *mut RawBoolean, *mut RawBoolean) -> RawStatus;
pub(super) type SetTimeFn = unsafe extern "C" fn(Component, c_double) -> RawStatus;
pub(super) type SetRealArrayFn =
    unsafe extern "C" fn(Component, *const c_double, usize) -> RawStatus;
pub(super) type GetRealArrayFn = unsafe extern "C" fn(Component, *mut c_double, usize) -> RawStatus;

extern "C" {
    // Defined in csrc/logger_shim.c.
    pub(super) fn tclrl_fmi2_logger(
        environment: ComponentEnvironment,
        instance_name: FmiString,
        status: RawStatus,
        category: FmiString,
        message: FmiString,
        ...
    );
    pub(super) fn tclrl_fmi2_calloc(count: usize, size: usize) -> *mut c_void;
    pub(super) fn tclrl_fmi2_free(object: *mut c_void);
}

/// Receives the formatted message from the C shim.
pub(super) unsafe extern "C" fn log_sink_trampoline(
    user: *mut c_void,
    instance_name: FmiString,
    status: RawStatus,
    category: FmiString,
    message: FmiString,
) {
    let text = |p: FmiString| -> String {
        if p.is_null() {
            String::new()
        } else {
            // SAFETY: the FMU passes NUL-terminated strings (FMI 2.0
            // fmi2String), valid for the duration of the logger call; the
            // shim passes its own NUL-terminated buffer for `message`.
            unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
        }
    };
    // A panic must not unwind into C; the sink does not panic, but be sure.
    let _ = catch_unwind(AssertUnwindSafe(|| {
        if user.is_null() {
            return;
        }
        // SAFETY: `user` is the `Arc<LogSink>` pointer we stored in the
        // environment; RawInstance keeps that Arc alive until after
        // fmi2FreeInstance returned, so it is valid whenever the FMU logs.
        let sink = unsafe { &*(user as *const LogSink) };
        sink.record(LogRecord {
            instance_name: text(instance_name),
            status: Fmi2Status::from_raw(status),
            category: text(category),
            message: text(message),
        });
    }));
}
