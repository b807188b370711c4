//! The only module with `unsafe` code: FMI 2.0 C types, library loading,
//! symbol resolution and thin call wrappers.
//!
//! The declarations below are written from the FMI 2.0 standard's function
//! descriptions (section 2.1 and 4.2): every FMI 2.0 type is a C `int`,
//! `unsigned int`, `double`, `char*` or `void*` on Linux x86-64, and every
//! enumeration is passed as `int`.
//!
//! Soundness rests on four invariants kept here:
//! 1. Function pointers are copied out of the `libloading::Library` and
//!    stored in [`Library`] next to it; every holder of a pointer holds an
//!    `Arc<Library>`, so the code cannot be unloaded while callable.
//! 2. An instance's callback struct, logger environment and log sink are
//!    boxed/`Arc`ed and outlive `fmi2FreeInstance`.
//! 3. A component is only used through `&mut RawInstance` (one call at a
//!    time), and FMU states are freed on the instance's own thread (states
//!    dropped elsewhere are queued, see [`StateRegistry`]).
//! 4. Slices passed to the FMU are checked to have the lengths we announce.

use std::ffi::{c_char, c_double, c_int, c_uint, c_void, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::ptr::{self, NonNull};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use crate::error::{Fmi2Error, Fmi2Status};
use crate::logging::{LogRecord, LogSink};

// ---------------------------------------------------------------------------
// FMI 2.0 C types (own declarations).

/// `fmi2Component`: opaque instance pointer.
type Component = *mut c_void;
/// `fmi2ComponentEnvironment`: opaque pointer handed back to callbacks.
type ComponentEnvironment = *mut c_void;
/// `fmi2FMUstate`: opaque state pointer.
type StatePtr = *mut c_void;
/// `fmi2ValueReference`.
type ValueReference = c_uint;
/// `fmi2Boolean` (`fmi2True` = 1, `fmi2False` = 0).
pub(crate) type RawBoolean = c_int;
/// `fmi2Status` as returned.
type RawStatus = c_int;
/// `fmi2String`.
type FmiString = *const c_char;

/// `fmi2Type::fmi2ModelExchange`.
const FMI2_MODEL_EXCHANGE: c_int = 0;
/// `fmi2Type::fmi2CoSimulation`.
const FMI2_CO_SIMULATION: c_int = 1;

/// Which FMI 2.0 interface an instance is created for (`fmi2Type`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Interface {
    /// `fmi2ModelExchange`: the importer integrates the model's equations.
    ModelExchange,
    /// `fmi2CoSimulation`: the FMU integrates itself in `fmi2DoStep`.
    CoSimulation,
}

impl Interface {
    /// The `fmi2Type` enumeration value.
    fn raw(self) -> c_int {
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
struct RawEventInfo {
    new_discrete_states_needed: RawBoolean,
    terminate_simulation: RawBoolean,
    nominals_of_continuous_states_changed: RawBoolean,
    values_of_continuous_states_changed: RawBoolean,
    next_event_time_defined: RawBoolean,
    next_event_time: c_double,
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

type LoggerFn =
    unsafe extern "C" fn(ComponentEnvironment, FmiString, RawStatus, FmiString, FmiString, ...);
type AllocateMemoryFn = unsafe extern "C" fn(usize, usize) -> *mut c_void;
type FreeMemoryFn = unsafe extern "C" fn(*mut c_void);
type StepFinishedFn = unsafe extern "C" fn(ComponentEnvironment, RawStatus);

/// `fmi2CallbackFunctions`.
#[repr(C)]
struct CallbackFunctions {
    logger: Option<LoggerFn>,
    allocate_memory: Option<AllocateMemoryFn>,
    free_memory: Option<FreeMemoryFn>,
    step_finished: Option<StepFinishedFn>,
    component_environment: ComponentEnvironment,
}

/// What we pass as component environment; layout shared with
/// `csrc/logger_shim.c` (`tclrl_fmi2_environment`).
#[repr(C)]
struct LoggerEnvironment {
    sink: unsafe extern "C" fn(*mut c_void, FmiString, RawStatus, FmiString, FmiString),
    user: *const c_void,
}

type GetTypesPlatformFn = unsafe extern "C" fn() -> FmiString;
type GetVersionFn = unsafe extern "C" fn() -> FmiString;
type SetDebugLoggingFn =
    unsafe extern "C" fn(Component, RawBoolean, usize, *const FmiString) -> RawStatus;
type InstantiateFn = unsafe extern "C" fn(
    FmiString,
    c_int,
    FmiString,
    FmiString,
    *const CallbackFunctions,
    RawBoolean,
    RawBoolean,
) -> Component;
type FreeInstanceFn = unsafe extern "C" fn(Component);
type SetupExperimentFn = unsafe extern "C" fn(
    Component,
    RawBoolean,
    c_double,
    c_double,
    RawBoolean,
    c_double,
) -> RawStatus;
type ComponentFn = unsafe extern "C" fn(Component) -> RawStatus;
type GetRealFn =
    unsafe extern "C" fn(Component, *const ValueReference, usize, *mut c_double) -> RawStatus;
type GetIntegerFn =
    unsafe extern "C" fn(Component, *const ValueReference, usize, *mut c_int) -> RawStatus;
type GetBooleanFn =
    unsafe extern "C" fn(Component, *const ValueReference, usize, *mut RawBoolean) -> RawStatus;
type GetStringFn =
    unsafe extern "C" fn(Component, *const ValueReference, usize, *mut FmiString) -> RawStatus;
type SetRealFn =
    unsafe extern "C" fn(Component, *const ValueReference, usize, *const c_double) -> RawStatus;
type SetIntegerFn =
    unsafe extern "C" fn(Component, *const ValueReference, usize, *const c_int) -> RawStatus;
type SetBooleanFn =
    unsafe extern "C" fn(Component, *const ValueReference, usize, *const RawBoolean) -> RawStatus;
type SetStringFn =
    unsafe extern "C" fn(Component, *const ValueReference, usize, *const FmiString) -> RawStatus;
type GetFmuStateFn = unsafe extern "C" fn(Component, *mut StatePtr) -> RawStatus;
type SetFmuStateFn = unsafe extern "C" fn(Component, StatePtr) -> RawStatus;
type FreeFmuStateFn = unsafe extern "C" fn(Component, *mut StatePtr) -> RawStatus;
type SerializedSizeFn = unsafe extern "C" fn(Component, StatePtr, *mut usize) -> RawStatus;
type SerializeFn = unsafe extern "C" fn(Component, StatePtr, *mut c_char, usize) -> RawStatus;
type DeSerializeFn =
    unsafe extern "C" fn(Component, *const c_char, usize, *mut StatePtr) -> RawStatus;
type DirectionalDerivativeFn = unsafe extern "C" fn(
    Component,
    *const ValueReference,
    usize,
    *const ValueReference,
    usize,
    *const c_double,
    *mut c_double,
) -> RawStatus;
type InputDerivativesFn = unsafe extern "C" fn(
    Component,
    *const ValueReference,
    usize,
    *const c_int,
    *const c_double,
) -> RawStatus;
type OutputDerivativesFn = unsafe extern "C" fn(
    Component,
    *const ValueReference,
    usize,
    *const c_int,
    *mut c_double,
) -> RawStatus;
type DoStepFn = unsafe extern "C" fn(Component, c_double, c_double, RawBoolean) -> RawStatus;
type GetStatusFn = unsafe extern "C" fn(Component, c_int, *mut RawStatus) -> RawStatus;
type GetRealStatusFn = unsafe extern "C" fn(Component, c_int, *mut c_double) -> RawStatus;
type GetIntegerStatusFn = unsafe extern "C" fn(Component, c_int, *mut c_int) -> RawStatus;
type GetBooleanStatusFn = unsafe extern "C" fn(Component, c_int, *mut RawBoolean) -> RawStatus;
type GetStringStatusFn = unsafe extern "C" fn(Component, c_int, *mut FmiString) -> RawStatus;
type NewDiscreteStatesFn = unsafe extern "C" fn(Component, *mut RawEventInfo) -> RawStatus;
type CompletedIntegratorStepFn =
    unsafe extern "C" fn(Component, RawBoolean, *mut RawBoolean, *mut RawBoolean) -> RawStatus;
type SetTimeFn = unsafe extern "C" fn(Component, c_double) -> RawStatus;
type SetRealArrayFn = unsafe extern "C" fn(Component, *const c_double, usize) -> RawStatus;
type GetRealArrayFn = unsafe extern "C" fn(Component, *mut c_double, usize) -> RawStatus;

extern "C" {
    // Defined in csrc/logger_shim.c.
    fn tclrl_fmi2_logger(
        environment: ComponentEnvironment,
        instance_name: FmiString,
        status: RawStatus,
        category: FmiString,
        message: FmiString,
        ...
    );
    fn tclrl_fmi2_calloc(count: usize, size: usize) -> *mut c_void;
    fn tclrl_fmi2_free(object: *mut c_void);
}

/// Receives the formatted message from the C shim.
unsafe extern "C" fn log_sink_trampoline(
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

// ---------------------------------------------------------------------------
// Library and function table.

/// Which optional function groups the model description promises.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Capabilities {
    pub get_set_state: bool,
    pub serialize_state: bool,
    pub directional_derivative: bool,
}

/// Every FMI 2.0 function common to both interfaces.
#[derive(Clone, Copy)]
struct FunctionTable {
    get_types_platform: GetTypesPlatformFn,
    get_version: GetVersionFn,
    set_debug_logging: SetDebugLoggingFn,
    instantiate: InstantiateFn,
    free_instance: FreeInstanceFn,
    setup_experiment: SetupExperimentFn,
    enter_initialization_mode: ComponentFn,
    exit_initialization_mode: ComponentFn,
    terminate: ComponentFn,
    reset: ComponentFn,
    get_real: GetRealFn,
    get_integer: GetIntegerFn,
    get_boolean: GetBooleanFn,
    get_string: GetStringFn,
    set_real: SetRealFn,
    set_integer: SetIntegerFn,
    set_boolean: SetBooleanFn,
    set_string: SetStringFn,
    get_fmu_state: Option<GetFmuStateFn>,
    set_fmu_state: Option<SetFmuStateFn>,
    free_fmu_state: Option<FreeFmuStateFn>,
    serialized_fmu_state_size: Option<SerializedSizeFn>,
    serialize_fmu_state: Option<SerializeFn>,
    de_serialize_fmu_state: Option<DeSerializeFn>,
    get_directional_derivative: Option<DirectionalDerivativeFn>,
}

/// The co-simulation functions (FMI 2.0 section 4.2).
#[derive(Clone, Copy)]
pub(crate) struct CsFunctions {
    set_real_input_derivatives: InputDerivativesFn,
    get_real_output_derivatives: OutputDerivativesFn,
    do_step: DoStepFn,
    cancel_step: ComponentFn,
    get_status: GetStatusFn,
    get_real_status: GetRealStatusFn,
    get_integer_status: GetIntegerStatusFn,
    get_boolean_status: GetBooleanStatusFn,
    get_string_status: GetStringStatusFn,
}

/// The model-exchange functions (FMI 2.0 section 3.2).
#[derive(Clone, Copy)]
pub(crate) struct MeFunctions {
    enter_event_mode: ComponentFn,
    new_discrete_states: NewDiscreteStatesFn,
    enter_continuous_time_mode: ComponentFn,
    completed_integrator_step: CompletedIntegratorStepFn,
    set_time: SetTimeFn,
    set_continuous_states: SetRealArrayFn,
    get_derivatives: GetRealArrayFn,
    get_event_indicators: GetRealArrayFn,
    get_continuous_states: GetRealArrayFn,
    get_nominals_of_continuous_states: GetRealArrayFn,
}

/// The interface-specific functions an instance calls.
#[derive(Clone, Copy)]
enum InterfaceFunctions {
    Cs(CsFunctions),
    Me(MeFunctions),
}

/// A loaded FMU shared library and its resolved functions.
pub(crate) struct Library {
    fns: FunctionTable,
    /// The co-simulation functions, when asked for and all exported.
    cs: Option<CsFunctions>,
    /// The model-exchange functions, when asked for and all exported.
    me: Option<MeFunctions>,
    path: PathBuf,
    live_instances: AtomicUsize,
    types_platform: String,
    version: String,
    // Dropped last: unloads the code the pointers above point into.
    _lib: libloading::Library,
}

impl std::fmt::Debug for Library {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Library")
            .field("path", &self.path)
            .field("types_platform", &self.types_platform)
            .field("version", &self.version)
            .finish_non_exhaustive()
    }
}

fn lookup<T: Copy>(lib: &libloading::Library, name: &'static str) -> Option<T> {
    let mut with_nul = Vec::with_capacity(name.len() + 1);
    with_nul.extend_from_slice(name.as_bytes());
    with_nul.push(0);
    // SAFETY: every caller instantiates `T` with the function-pointer type
    // that FMI 2.0 prescribes for `name`. The pointer is copied out and kept
    // only inside `Library`, which also owns `lib` (invariant 1).
    unsafe { lib.get::<T>(&with_nul).ok().map(|s| *s) }
}

fn c_str_or_empty(p: FmiString) -> String {
    if p.is_null() {
        String::new()
    } else {
        // SAFETY: fmi2GetTypesPlatform/fmi2GetVersion return pointers to
        // static NUL-terminated strings (FMI 2.0 section 2.1.4).
        unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
    }
}

/// Which interfaces' functions [`Library::load`] resolves, and what to do
/// when some are missing.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Wanted {
    /// Resolve the co-simulation functions.
    pub cs: bool,
    /// Resolve the model-exchange functions.
    pub me: bool,
    /// A missing model-exchange function is an error (else that interface
    /// is just unavailable, reported when an ME instance is asked for).
    pub me_required: bool,
}

impl Library {
    /// Loads the shared library and resolves every FMI 2.0 function common
    /// to both interfaces, plus those of the interfaces in `wanted`.
    pub(crate) fn load(
        path: &Path,
        caps: Capabilities,
        wanted: Wanted,
    ) -> Result<Library, Fmi2Error> {
        use libloading::os::unix::{Library as UnixLibrary, RTLD_LOCAL, RTLD_NOW};
        // SAFETY: loading runs the library's initialisers: that is foreign
        // code, which is exactly what importing an FMU means. RTLD_NOW makes
        // missing dependencies fail here instead of at first call; RTLD_LOCAL
        // keeps two FMUs' identically named symbols apart.
        let unix =
            unsafe { UnixLibrary::open(Some(path), RTLD_NOW | RTLD_LOCAL) }.map_err(|e| {
                Fmi2Error::LibraryLoad {
                    path: path.to_path_buf(),
                    message: e.to_string(),
                }
            })?;
        let lib = libloading::Library::from(unix);
        let missing = |symbol| Fmi2Error::MissingSymbol {
            symbol,
            library: path.to_path_buf(),
        };
        macro_rules! required {
            ($name:literal) => {
                lookup(&lib, $name).ok_or_else(|| missing($name))?
            };
        }
        macro_rules! optional {
            ($name:literal, $needed:expr) => {{
                let f = lookup(&lib, $name);
                if $needed && f.is_none() {
                    return Err(missing($name));
                }
                f
            }};
        }
        let fns = FunctionTable {
            get_types_platform: required!("fmi2GetTypesPlatform"),
            get_version: required!("fmi2GetVersion"),
            set_debug_logging: required!("fmi2SetDebugLogging"),
            instantiate: required!("fmi2Instantiate"),
            free_instance: required!("fmi2FreeInstance"),
            setup_experiment: required!("fmi2SetupExperiment"),
            enter_initialization_mode: required!("fmi2EnterInitializationMode"),
            exit_initialization_mode: required!("fmi2ExitInitializationMode"),
            terminate: required!("fmi2Terminate"),
            reset: required!("fmi2Reset"),
            get_real: required!("fmi2GetReal"),
            get_integer: required!("fmi2GetInteger"),
            get_boolean: required!("fmi2GetBoolean"),
            get_string: required!("fmi2GetString"),
            set_real: required!("fmi2SetReal"),
            set_integer: required!("fmi2SetInteger"),
            set_boolean: required!("fmi2SetBoolean"),
            set_string: required!("fmi2SetString"),
            get_fmu_state: optional!("fmi2GetFMUstate", caps.get_set_state),
            set_fmu_state: optional!("fmi2SetFMUstate", caps.get_set_state),
            free_fmu_state: optional!("fmi2FreeFMUstate", caps.get_set_state),
            serialized_fmu_state_size: optional!(
                "fmi2SerializedFMUstateSize",
                caps.serialize_state
            ),
            serialize_fmu_state: optional!("fmi2SerializeFMUstate", caps.serialize_state),
            de_serialize_fmu_state: optional!("fmi2DeSerializeFMUstate", caps.serialize_state),
            get_directional_derivative: optional!(
                "fmi2GetDirectionalDerivative",
                caps.directional_derivative
            ),
        };
        let cs = if wanted.cs {
            Some(CsFunctions {
                set_real_input_derivatives: required!("fmi2SetRealInputDerivatives"),
                get_real_output_derivatives: required!("fmi2GetRealOutputDerivatives"),
                do_step: required!("fmi2DoStep"),
                cancel_step: required!("fmi2CancelStep"),
                get_status: required!("fmi2GetStatus"),
                get_real_status: required!("fmi2GetRealStatus"),
                get_integer_status: required!("fmi2GetIntegerStatus"),
                get_boolean_status: required!("fmi2GetBooleanStatus"),
                get_string_status: required!("fmi2GetStringStatus"),
            })
        } else {
            None
        };
        let me = if wanted.me {
            // Resolved as a group: all or nothing.
            let resolve = || -> Result<MeFunctions, Fmi2Error> {
                Ok(MeFunctions {
                    enter_event_mode: required!("fmi2EnterEventMode"),
                    new_discrete_states: required!("fmi2NewDiscreteStates"),
                    enter_continuous_time_mode: required!("fmi2EnterContinuousTimeMode"),
                    completed_integrator_step: required!("fmi2CompletedIntegratorStep"),
                    set_time: required!("fmi2SetTime"),
                    set_continuous_states: required!("fmi2SetContinuousStates"),
                    get_derivatives: required!("fmi2GetDerivatives"),
                    get_event_indicators: required!("fmi2GetEventIndicators"),
                    get_continuous_states: required!("fmi2GetContinuousStates"),
                    get_nominals_of_continuous_states: required!(
                        "fmi2GetNominalsOfContinuousStates"
                    ),
                })
            };
            match resolve() {
                Ok(me) => Some(me),
                Err(e) if wanted.me_required => return Err(e),
                Err(e) => {
                    log::warn!(target: "fmi2", "the Model Exchange interface is unusable: {e}");
                    None
                }
            }
        } else {
            None
        };
        // SAFETY: both functions take no arguments and return static strings
        // (FMI 2.0 section 2.1.4); the library is loaded (held in `lib`).
        let (types_platform, version) = unsafe {
            (
                c_str_or_empty((fns.get_types_platform)()),
                c_str_or_empty((fns.get_version)()),
            )
        };
        if types_platform != "default" {
            log::warn!(target: "fmi2", "{}: fmi2GetTypesPlatform returned \"{types_platform}\", expected \"default\"", path.display());
        }
        if version != "2.0" {
            log::warn!(target: "fmi2", "{}: fmi2GetVersion returned \"{version}\", expected \"2.0\"", path.display());
        }
        Ok(Library {
            fns,
            cs,
            me,
            path: path.to_path_buf(),
            live_instances: AtomicUsize::new(0),
            types_platform,
            version,
            _lib: lib,
        })
    }

    /// What `fmi2GetTypesPlatform` returned.
    pub(crate) fn types_platform(&self) -> &str {
        &self.types_platform
    }

    /// What `fmi2GetVersion` returned.
    pub(crate) fn version(&self) -> &str {
        &self.version
    }

    /// The shared library's path.
    pub(crate) fn path(&self) -> &Path {
        &self.path
    }

    /// Whether the library exports every function of `interface`.
    pub(crate) fn provides(&self, interface: Interface) -> bool {
        match interface {
            Interface::CoSimulation => self.cs.is_some(),
            Interface::ModelExchange => self.me.is_some(),
        }
    }
}

/// Counts a live instance; for once-per-process FMUs at most one.
struct LiveReservation {
    lib: Arc<Library>,
}

impl LiveReservation {
    fn acquire(lib: &Arc<Library>, only_once: bool) -> Option<LiveReservation> {
        if only_once {
            lib.live_instances
                .compare_exchange(0, 1, Ordering::AcqRel, Ordering::Acquire)
                .ok()?;
        } else {
            lib.live_instances.fetch_add(1, Ordering::AcqRel);
        }
        Some(LiveReservation { lib: lib.clone() })
    }
}

impl Drop for LiveReservation {
    fn drop(&mut self) {
        self.lib.live_instances.fetch_sub(1, Ordering::AcqRel);
    }
}

// ---------------------------------------------------------------------------
// FMU states.

/// Shared between an instance and its [`FmuState`]s: states dropped while
/// the instance lives are queued here and freed by the instance on its own
/// thread; once the instance is gone its states are already invalid.
#[derive(Debug, Default)]
struct StateRegistry {
    inner: Mutex<RegistryInner>,
    pending: AtomicBool,
}

#[derive(Debug, Default)]
struct RegistryInner {
    instance_alive: bool,
    graveyard: Vec<SendPtr>,
}

#[derive(Debug)]
struct SendPtr(StatePtr);
// SAFETY: the pointer is an opaque handle that Rust never dereferences; it is
// only passed back to the FMU by the owning instance (invariant 3).
unsafe impl Send for SendPtr {}

/// A snapshot of an instance's state (`fmi2FMUstate`), taken with
/// [`crate::CoSimulationInstance::get_fmu_state`]. Freed (`fmi2FreeFMUstate`)
/// when dropped or via [`crate::CoSimulationInstance::free_fmu_state`].
#[derive(Debug)]
pub struct FmuState {
    ptr: StatePtr,
    registry: Arc<StateRegistry>,
    /// Wrapper communication time when taken (None when deserialised).
    time: Option<f64>,
}

impl FmuState {
    /// The wrapper's communication time when the state was taken.
    pub(crate) fn time(&self) -> Option<f64> {
        self.time
    }
}

// SAFETY: FmuState holds an opaque pointer that is only handed to the FMU by
// the instance that created it (through `&mut RawInstance`); dropping it on
// another thread only queues the pointer under a mutex.
unsafe impl Send for FmuState {}
// SAFETY: `&FmuState` exposes nothing but the opaque pointer value.
unsafe impl Sync for FmuState {}

impl Drop for FmuState {
    fn drop(&mut self) {
        if self.ptr.is_null() {
            return;
        }
        let mut inner = self
            .registry
            .inner
            .lock()
            .unwrap_or_else(|p| p.into_inner());
        if inner.instance_alive {
            inner.graveyard.push(SendPtr(self.ptr));
            self.registry.pending.store(true, Ordering::Release);
        }
        self.ptr = ptr::null_mut();
    }
}

// ---------------------------------------------------------------------------
// Instances.

/// An `fmi2Component` with everything its callbacks need.
pub(crate) struct RawInstance {
    component: NonNull<c_void>,
    fns: FunctionTable,
    iface: InterfaceFunctions,
    states: Arc<StateRegistry>,
    // Must outlive fmi2FreeInstance (invariant 2); dropped after Drop::drop.
    _callbacks: Box<CallbackFunctions>,
    _environment: Box<LoggerEnvironment>,
    sink: Arc<LogSink>,
    _reservation: LiveReservation,
    // Dropped after the reservation (field order): keeps the code loaded.
    lib: Arc<Library>,
}

// SAFETY: the component is only used through `&mut self`, so one thread at a
// time; FMI 2.0 lets each instance be driven independently. The log sink is
// Sync (mutex) and the function pointers are plain code addresses kept valid
// by `lib`. RawInstance is deliberately not Sync.
unsafe impl Send for RawInstance {}

/// Why [`RawInstance::instantiate`] produced no instance.
pub(crate) enum InstantiateError {
    /// The once-per-process FMU already has a live instance.
    AlreadyLive,
    /// `fmi2Instantiate` returned NULL.
    Null,
    /// The library does not export every function of the interface.
    Unsupported,
}

/// What an interface-specific call on an instance of the other interface
/// returns (never reached through the instance types).
const WRONG_INTERFACE: Fmi2Status = Fmi2Status::Error;

fn fmi_bool(b: bool) -> RawBoolean {
    RawBoolean::from(b)
}

impl RawInstance {
    /// Calls `fmi2Instantiate` for `interface`.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn instantiate(
        lib: &Arc<Library>,
        interface: Interface,
        only_once: bool,
        instance_name: &CStr,
        guid: &CStr,
        resource_location: &CStr,
        visible: bool,
        logging_on: bool,
        sink: Arc<LogSink>,
    ) -> Result<RawInstance, InstantiateError> {
        let iface = match interface {
            Interface::CoSimulation => lib.cs.map(InterfaceFunctions::Cs),
            Interface::ModelExchange => lib.me.map(InterfaceFunctions::Me),
        }
        .ok_or(InstantiateError::Unsupported)?;
        let reservation =
            LiveReservation::acquire(lib, only_once).ok_or(InstantiateError::AlreadyLive)?;
        let environment = Box::new(LoggerEnvironment {
            sink: log_sink_trampoline,
            user: Arc::as_ptr(&sink).cast(),
        });
        let callbacks = Box::new(CallbackFunctions {
            logger: Some(tclrl_fmi2_logger),
            allocate_memory: Some(tclrl_fmi2_calloc),
            free_memory: Some(tclrl_fmi2_free),
            step_finished: None,
            component_environment: (&*environment as *const LoggerEnvironment)
                .cast_mut()
                .cast(),
        });
        let fns = lib.fns;
        // SAFETY: all string arguments are NUL-terminated and live across
        // the call; the callbacks struct and the environment it points to are
        // boxed and stored in the returned RawInstance, so they stay valid
        // until after fmi2FreeInstance (invariant 2).
        let component = unsafe {
            (fns.instantiate)(
                instance_name.as_ptr(),
                interface.raw(),
                guid.as_ptr(),
                resource_location.as_ptr(),
                &*callbacks,
                fmi_bool(visible),
                fmi_bool(logging_on),
            )
        };
        let component = NonNull::new(component).ok_or(InstantiateError::Null)?;
        Ok(RawInstance {
            component,
            fns,
            iface,
            states: Arc::new(StateRegistry {
                inner: Mutex::new(RegistryInner {
                    instance_alive: true,
                    graveyard: Vec::new(),
                }),
                pending: AtomicBool::new(false),
            }),
            _callbacks: callbacks,
            _environment: environment,
            sink,
            _reservation: reservation,
            lib: lib.clone(),
        })
    }

    fn c(&self) -> Component {
        self.component.as_ptr()
    }

    /// The co-simulation functions; `None` for a model-exchange instance
    /// (the instance types never make such a call, see `crate::instance`).
    #[inline(always)]
    fn cs(&self) -> Option<&CsFunctions> {
        match &self.iface {
            InterfaceFunctions::Cs(f) => Some(f),
            InterfaceFunctions::Me(_) => None,
        }
    }

    /// The model-exchange functions; `None` for a co-simulation instance.
    #[inline(always)]
    fn me(&self) -> Option<&MeFunctions> {
        match &self.iface {
            InterfaceFunctions::Me(f) => Some(f),
            InterfaceFunctions::Cs(_) => None,
        }
    }

    /// The instance's log sink.
    pub(crate) fn sink(&self) -> &LogSink {
        &self.sink
    }

    /// The library path (for messages).
    pub(crate) fn library_path(&self) -> &Path {
        &self.lib.path
    }

    /// Frees the states dropped since the last call (cheap when none).
    #[inline]
    fn collect_dropped_states(&mut self) {
        if !self.states.pending.load(Ordering::Acquire) {
            return;
        }
        let dead = {
            let mut inner = self.states.inner.lock().unwrap_or_else(|p| p.into_inner());
            self.states.pending.store(false, Ordering::Release);
            std::mem::take(&mut inner.graveyard)
        };
        if let Some(free) = self.fns.free_fmu_state {
            for SendPtr(mut p) in dead {
                // SAFETY: `p` came from this instance's fmi2GetFMUstate and
                // was not freed yet (FmuState nulls its pointer when queued);
                // we hold `&mut self`, so no other call runs on the component.
                let status = unsafe { free(self.c(), &mut p) };
                if status != 0 {
                    log::warn!(target: "fmi2", "fmi2FreeFMUstate returned {}", Fmi2Status::from_raw(status));
                }
            }
        }
    }

    pub(crate) fn set_debug_logging(&mut self, on: bool, categories: &[CString]) -> Fmi2Status {
        let ptrs: Vec<FmiString> = categories.iter().map(|c| c.as_ptr()).collect();
        // SAFETY: `ptrs` holds `ptrs.len()` valid NUL-terminated strings
        // (borrowed from `categories`) for the duration of the call.
        let raw = unsafe {
            (self.fns.set_debug_logging)(self.c(), fmi_bool(on), ptrs.len(), ptrs.as_ptr())
        };
        Fmi2Status::from_raw(raw)
    }

    pub(crate) fn setup_experiment(
        &mut self,
        tolerance: Option<f64>,
        start: f64,
        stop: Option<f64>,
    ) -> Fmi2Status {
        // SAFETY: scalar arguments only; valid component (invariant 3).
        let raw = unsafe {
            (self.fns.setup_experiment)(
                self.c(),
                fmi_bool(tolerance.is_some()),
                tolerance.unwrap_or(0.0),
                start,
                fmi_bool(stop.is_some()),
                stop.unwrap_or(0.0),
            )
        };
        Fmi2Status::from_raw(raw)
    }

    fn call_component(&mut self, f: ComponentFn) -> Fmi2Status {
        // SAFETY: `f` is one of the fmi2Component -> fmi2Status functions of
        // this library; valid component (invariant 3).
        Fmi2Status::from_raw(unsafe { f(self.c()) })
    }

    pub(crate) fn enter_initialization_mode(&mut self) -> Fmi2Status {
        self.call_component(self.fns.enter_initialization_mode)
    }

    pub(crate) fn exit_initialization_mode(&mut self) -> Fmi2Status {
        self.call_component(self.fns.exit_initialization_mode)
    }

    pub(crate) fn terminate(&mut self) -> Fmi2Status {
        self.call_component(self.fns.terminate)
    }

    pub(crate) fn reset(&mut self) -> Fmi2Status {
        self.collect_dropped_states();
        self.call_component(self.fns.reset)
    }

    pub(crate) fn cancel_step(&mut self) -> Fmi2Status {
        match self.cs() {
            Some(cs) => self.call_component(cs.cancel_step),
            None => WRONG_INTERFACE,
        }
    }

    #[inline]
    pub(crate) fn do_step(&mut self, t: f64, h: f64, no_set_prior: bool) -> Fmi2Status {
        self.collect_dropped_states();
        let Some(cs) = self.cs() else {
            return WRONG_INTERFACE;
        };
        // SAFETY: scalar arguments only; valid component (invariant 3).
        let raw = unsafe { (cs.do_step)(self.c(), t, h, fmi_bool(no_set_prior)) };
        Fmi2Status::from_raw(raw)
    }

    #[inline]
    pub(crate) fn get_real(&mut self, vrs: &[u32], values: &mut [f64]) -> Fmi2Status {
        assert_eq!(vrs.len(), values.len(), "caller checks lengths");
        // SAFETY: `vrs` and `values` both hold `vrs.len()` elements (checked
        // above), u32 == fmi2ValueReference and f64 == fmi2Real.
        let raw =
            unsafe { (self.fns.get_real)(self.c(), vrs.as_ptr(), vrs.len(), values.as_mut_ptr()) };
        Fmi2Status::from_raw(raw)
    }

    pub(crate) fn set_real(&mut self, vrs: &[u32], values: &[f64]) -> Fmi2Status {
        assert_eq!(vrs.len(), values.len(), "caller checks lengths");
        // SAFETY: equal lengths checked above; the FMU only reads the arrays.
        let raw =
            unsafe { (self.fns.set_real)(self.c(), vrs.as_ptr(), vrs.len(), values.as_ptr()) };
        Fmi2Status::from_raw(raw)
    }

    pub(crate) fn get_integer(&mut self, vrs: &[u32], values: &mut [i32]) -> Fmi2Status {
        assert_eq!(vrs.len(), values.len(), "caller checks lengths");
        // SAFETY: equal lengths checked above; i32 == fmi2Integer.
        let raw = unsafe {
            (self.fns.get_integer)(self.c(), vrs.as_ptr(), vrs.len(), values.as_mut_ptr())
        };
        Fmi2Status::from_raw(raw)
    }

    pub(crate) fn set_integer(&mut self, vrs: &[u32], values: &[i32]) -> Fmi2Status {
        assert_eq!(vrs.len(), values.len(), "caller checks lengths");
        // SAFETY: equal lengths checked above; the FMU only reads the arrays.
        let raw =
            unsafe { (self.fns.set_integer)(self.c(), vrs.as_ptr(), vrs.len(), values.as_ptr()) };
        Fmi2Status::from_raw(raw)
    }

    pub(crate) fn get_boolean(&mut self, vrs: &[u32], values: &mut [RawBoolean]) -> Fmi2Status {
        assert_eq!(vrs.len(), values.len(), "caller checks lengths");
        // SAFETY: equal lengths checked above; RawBoolean == fmi2Boolean.
        let raw = unsafe {
            (self.fns.get_boolean)(self.c(), vrs.as_ptr(), vrs.len(), values.as_mut_ptr())
        };
        Fmi2Status::from_raw(raw)
    }

    pub(crate) fn set_boolean(&mut self, vrs: &[u32], values: &[RawBoolean]) -> Fmi2Status {
        assert_eq!(vrs.len(), values.len(), "caller checks lengths");
        // SAFETY: equal lengths checked above; the FMU only reads the arrays.
        let raw =
            unsafe { (self.fns.set_boolean)(self.c(), vrs.as_ptr(), vrs.len(), values.as_ptr()) };
        Fmi2Status::from_raw(raw)
    }

    /// `fmi2GetString`; copies the strings before the FMU may reuse them.
    /// A NULL string from the FMU is reported as `Err(index)`.
    pub(crate) fn get_string(
        &mut self,
        vrs: &[u32],
        values: &mut [String],
    ) -> Result<Fmi2Status, usize> {
        assert_eq!(vrs.len(), values.len(), "caller checks lengths");
        let mut ptrs: Vec<FmiString> = vec![ptr::null(); vrs.len()];
        // SAFETY: `ptrs` has `vrs.len()` slots for the FMU to fill.
        let raw =
            unsafe { (self.fns.get_string)(self.c(), vrs.as_ptr(), vrs.len(), ptrs.as_mut_ptr()) };
        let status = Fmi2Status::from_raw(raw);
        if matches!(status, Fmi2Status::Ok | Fmi2Status::Warning) {
            for (i, (p, out)) in ptrs.iter().zip(values.iter_mut()).enumerate() {
                if p.is_null() {
                    return Err(i);
                }
                // SAFETY: on success the FMU filled each slot with a
                // NUL-terminated string valid until its next call; we copy
                // it right away, before any other call.
                *out = unsafe { CStr::from_ptr(*p) }.to_string_lossy().into_owned();
            }
        }
        Ok(status)
    }

    pub(crate) fn set_string(&mut self, vrs: &[u32], values: &[CString]) -> Fmi2Status {
        assert_eq!(vrs.len(), values.len(), "caller checks lengths");
        let ptrs: Vec<FmiString> = values.iter().map(|s| s.as_ptr()).collect();
        // SAFETY: equal lengths; every pointer is a NUL-terminated string
        // borrowed from `values`, alive across the call.
        let raw =
            unsafe { (self.fns.set_string)(self.c(), vrs.as_ptr(), vrs.len(), ptrs.as_ptr()) };
        Fmi2Status::from_raw(raw)
    }

    /// `fmi2GetFMUstate` into a new state. `None` if the library lacks it.
    pub(crate) fn get_fmu_state(&mut self, time: f64) -> Option<(Fmi2Status, Option<FmuState>)> {
        self.collect_dropped_states();
        let f = self.fns.get_fmu_state?;
        let mut p: StatePtr = ptr::null_mut();
        // SAFETY: `p` is a valid out-pointer; NULL asks the FMU for a new
        // state (FMI 2.0 section 2.1.8).
        let raw = unsafe { f(self.c(), &mut p) };
        let state = (!p.is_null()).then(|| FmuState {
            ptr: p,
            registry: self.states.clone(),
            time: Some(time),
        });
        Some((Fmi2Status::from_raw(raw), state))
    }

    /// Whether `state` was created by this instance.
    pub(crate) fn owns(&self, state: &FmuState) -> bool {
        Arc::ptr_eq(&self.states, &state.registry)
    }

    /// `fmi2SetFMUstate`. `None` if the library lacks it or the state is
    /// foreign (callers check [`Self::owns`] first).
    pub(crate) fn set_fmu_state(&mut self, state: &FmuState) -> Option<Fmi2Status> {
        self.collect_dropped_states();
        let f = self.fns.set_fmu_state?;
        if !self.owns(state) || state.ptr.is_null() {
            return None;
        }
        // SAFETY: the state was created by this instance and not freed yet
        // (a live FmuState owns it); valid component.
        Some(Fmi2Status::from_raw(unsafe { f(self.c(), state.ptr) }))
    }

    /// `fmi2FreeFMUstate` right away.
    pub(crate) fn free_fmu_state(&mut self, mut state: FmuState) -> Option<Fmi2Status> {
        let f = self.fns.free_fmu_state?;
        if !self.owns(&state) || state.ptr.is_null() {
            return None;
        }
        let mut p = std::mem::replace(&mut state.ptr, ptr::null_mut());
        // SAFETY: the state belongs to this instance and is freed exactly
        // once: its FmuState no longer holds the pointer.
        Some(Fmi2Status::from_raw(unsafe { f(self.c(), &mut p) }))
    }

    /// `fmi2SerializedFMUstateSize` + `fmi2SerializeFMUstate`.
    pub(crate) fn serialize_fmu_state(
        &mut self,
        state: &FmuState,
    ) -> Option<(Fmi2Status, Vec<u8>)> {
        let size_fn = self.fns.serialized_fmu_state_size?;
        let ser_fn = self.fns.serialize_fmu_state?;
        if !self.owns(state) || state.ptr.is_null() {
            return None;
        }
        let mut size = 0usize;
        // SAFETY: valid state of this instance; `size` is a valid out-pointer.
        let raw = unsafe { size_fn(self.c(), state.ptr, &mut size) };
        let status = Fmi2Status::from_raw(raw);
        if !matches!(status, Fmi2Status::Ok | Fmi2Status::Warning) {
            return Some((status, Vec::new()));
        }
        let mut buf = vec![0u8; size];
        // SAFETY: `buf` has exactly `size` bytes, as the FMU asked for.
        let raw = unsafe { ser_fn(self.c(), state.ptr, buf.as_mut_ptr().cast(), size) };
        Some((Fmi2Status::from_raw(raw), buf))
    }

    /// `fmi2DeSerializeFMUstate` into a new state.
    pub(crate) fn deserialize_fmu_state(
        &mut self,
        bytes: &[u8],
    ) -> Option<(Fmi2Status, Option<FmuState>)> {
        let f = self.fns.de_serialize_fmu_state?;
        let mut p: StatePtr = ptr::null_mut();
        // SAFETY: `bytes` is valid for `bytes.len()` bytes; `p` is a valid
        // out-pointer (NULL: allocate a new state).
        let raw = unsafe { f(self.c(), bytes.as_ptr().cast(), bytes.len(), &mut p) };
        let state = (!p.is_null()).then(|| FmuState {
            ptr: p,
            registry: self.states.clone(),
            time: None,
        });
        Some((Fmi2Status::from_raw(raw), state))
    }

    /// `fmi2GetDirectionalDerivative`.
    pub(crate) fn get_directional_derivative(
        &mut self,
        unknowns: &[u32],
        knowns: &[u32],
        dv_known: &[f64],
        dv_unknown: &mut [f64],
    ) -> Option<Fmi2Status> {
        let f = self.fns.get_directional_derivative?;
        assert_eq!(knowns.len(), dv_known.len(), "caller checks lengths");
        assert_eq!(unknowns.len(), dv_unknown.len(), "caller checks lengths");
        // SAFETY: each array has the length passed next to it (checked).
        let raw = unsafe {
            f(
                self.c(),
                unknowns.as_ptr(),
                unknowns.len(),
                knowns.as_ptr(),
                knowns.len(),
                dv_known.as_ptr(),
                dv_unknown.as_mut_ptr(),
            )
        };
        Some(Fmi2Status::from_raw(raw))
    }

    /// `fmi2SetRealInputDerivatives`.
    pub(crate) fn set_real_input_derivatives(
        &mut self,
        vrs: &[u32],
        orders: &[i32],
        values: &[f64],
    ) -> Fmi2Status {
        assert!(vrs.len() == orders.len() && vrs.len() == values.len());
        let Some(cs) = self.cs() else {
            return WRONG_INTERFACE;
        };
        // SAFETY: the three arrays have the announced length (checked).
        let raw = unsafe {
            (cs.set_real_input_derivatives)(
                self.c(),
                vrs.as_ptr(),
                vrs.len(),
                orders.as_ptr(),
                values.as_ptr(),
            )
        };
        Fmi2Status::from_raw(raw)
    }

    /// `fmi2GetRealOutputDerivatives`.
    pub(crate) fn get_real_output_derivatives(
        &mut self,
        vrs: &[u32],
        orders: &[i32],
        values: &mut [f64],
    ) -> Fmi2Status {
        assert!(vrs.len() == orders.len() && vrs.len() == values.len());
        let Some(cs) = self.cs() else {
            return WRONG_INTERFACE;
        };
        // SAFETY: the three arrays have the announced length (checked).
        let raw = unsafe {
            (cs.get_real_output_derivatives)(
                self.c(),
                vrs.as_ptr(),
                vrs.len(),
                orders.as_ptr(),
                values.as_mut_ptr(),
            )
        };
        Fmi2Status::from_raw(raw)
    }

    /// `fmi2GetStatus`.
    pub(crate) fn get_status(&mut self, kind: StatusKind) -> (Fmi2Status, Fmi2Status) {
        let mut value: RawStatus = 0;
        let Some(cs) = self.cs() else {
            return (WRONG_INTERFACE, Fmi2Status::Error);
        };
        // SAFETY: valid out-pointer; kind is a valid fmi2StatusKind.
        let raw = unsafe { (cs.get_status)(self.c(), kind as c_int, &mut value) };
        (Fmi2Status::from_raw(raw), Fmi2Status::from_raw(value))
    }

    /// `fmi2GetRealStatus`.
    pub(crate) fn get_real_status(&mut self, kind: StatusKind) -> (Fmi2Status, f64) {
        let mut value = 0.0;
        let Some(cs) = self.cs() else {
            return (WRONG_INTERFACE, f64::NAN);
        };
        // SAFETY: valid out-pointer; kind is a valid fmi2StatusKind.
        let raw = unsafe { (cs.get_real_status)(self.c(), kind as c_int, &mut value) };
        (Fmi2Status::from_raw(raw), value)
    }

    /// `fmi2GetIntegerStatus`.
    pub(crate) fn get_integer_status(&mut self, kind: StatusKind) -> (Fmi2Status, i32) {
        let mut value = 0;
        let Some(cs) = self.cs() else {
            return (WRONG_INTERFACE, 0);
        };
        // SAFETY: valid out-pointer; kind is a valid fmi2StatusKind.
        let raw = unsafe { (cs.get_integer_status)(self.c(), kind as c_int, &mut value) };
        (Fmi2Status::from_raw(raw), value)
    }

    /// `fmi2GetBooleanStatus`.
    pub(crate) fn get_boolean_status(&mut self, kind: StatusKind) -> (Fmi2Status, bool) {
        let mut value: RawBoolean = 0;
        let Some(cs) = self.cs() else {
            return (WRONG_INTERFACE, false);
        };
        // SAFETY: valid out-pointer; kind is a valid fmi2StatusKind.
        let raw = unsafe { (cs.get_boolean_status)(self.c(), kind as c_int, &mut value) };
        (Fmi2Status::from_raw(raw), value != 0)
    }

    /// `fmi2GetStringStatus` (copied).
    pub(crate) fn get_string_status(&mut self, kind: StatusKind) -> (Fmi2Status, String) {
        let mut value: FmiString = ptr::null();
        let Some(cs) = self.cs() else {
            return (WRONG_INTERFACE, String::new());
        };
        // SAFETY: valid out-pointer; kind is a valid fmi2StatusKind.
        let raw = unsafe { (cs.get_string_status)(self.c(), kind as c_int, &mut value) };
        let text = if value.is_null() {
            String::new()
        } else {
            // SAFETY: on return the FMU points `value` at a NUL-terminated
            // string valid until its next call; copied immediately.
            unsafe { CStr::from_ptr(value) }
                .to_string_lossy()
                .into_owned()
        };
        (Fmi2Status::from_raw(raw), text)
    }

    // -- model exchange --------------------------------------------------

    /// `fmi2EnterEventMode`.
    pub(crate) fn enter_event_mode(&mut self) -> Fmi2Status {
        match self.me() {
            Some(me) => self.call_component(me.enter_event_mode),
            None => WRONG_INTERFACE,
        }
    }

    /// `fmi2EnterContinuousTimeMode`.
    pub(crate) fn enter_continuous_time_mode(&mut self) -> Fmi2Status {
        match self.me() {
            Some(me) => self.call_component(me.enter_continuous_time_mode),
            None => WRONG_INTERFACE,
        }
    }

    /// `fmi2NewDiscreteStates`.
    pub(crate) fn new_discrete_states(&mut self) -> (Fmi2Status, EventInfo) {
        let Some(me) = self.me() else {
            return (WRONG_INTERFACE, EventInfo::default());
        };
        let mut info = RawEventInfo::default();
        // SAFETY: `info` is a valid, writable fmi2EventInfo (repr(C),
        // declared from the standard); valid component (invariant 3).
        let raw = unsafe { (me.new_discrete_states)(self.c(), &mut info) };
        let info = EventInfo {
            new_discrete_states_needed: info.new_discrete_states_needed != 0,
            terminate_simulation: info.terminate_simulation != 0,
            nominals_of_continuous_states_changed: info.nominals_of_continuous_states_changed != 0,
            values_of_continuous_states_changed: info.values_of_continuous_states_changed != 0,
            next_event_time: (info.next_event_time_defined != 0).then_some(info.next_event_time),
        };
        (Fmi2Status::from_raw(raw), info)
    }

    /// `fmi2CompletedIntegratorStep`: (status, enterEventMode, terminateSimulation).
    pub(crate) fn completed_integrator_step(
        &mut self,
        no_set_prior: bool,
    ) -> (Fmi2Status, bool, bool) {
        let Some(me) = self.me() else {
            return (WRONG_INTERFACE, false, false);
        };
        let mut enter_event_mode: RawBoolean = 0;
        let mut terminate: RawBoolean = 0;
        // SAFETY: two valid out-pointers; scalar argument; valid component.
        let raw = unsafe {
            (me.completed_integrator_step)(
                self.c(),
                fmi_bool(no_set_prior),
                &mut enter_event_mode,
                &mut terminate,
            )
        };
        (
            Fmi2Status::from_raw(raw),
            enter_event_mode != 0,
            terminate != 0,
        )
    }

    /// `fmi2SetTime`.
    #[inline]
    pub(crate) fn set_time(&mut self, time: f64) -> Fmi2Status {
        let Some(me) = self.me() else {
            return WRONG_INTERFACE;
        };
        // SAFETY: scalar argument only; valid component (invariant 3).
        Fmi2Status::from_raw(unsafe { (me.set_time)(self.c(), time) })
    }

    /// `fmi2SetContinuousStates`.
    #[inline]
    pub(crate) fn set_continuous_states(&mut self, x: &[f64]) -> Fmi2Status {
        let Some(me) = self.me() else {
            return WRONG_INTERFACE;
        };
        // SAFETY: `x` holds exactly `x.len()` values, which is the length
        // passed; the FMU only reads them.
        Fmi2Status::from_raw(unsafe { (me.set_continuous_states)(self.c(), x.as_ptr(), x.len()) })
    }

    /// One of the `fmi2Get*(c, fmi2Real[], size_t)` functions of ME.
    #[inline]
    fn get_real_array(&mut self, f: GetRealArrayFn, out: &mut [f64]) -> Fmi2Status {
        // SAFETY: `out` has room for exactly `out.len()` values, which is the
        // length passed; `f` is one of this library's ME array getters.
        Fmi2Status::from_raw(unsafe { f(self.c(), out.as_mut_ptr(), out.len()) })
    }

    /// `fmi2GetDerivatives`.
    #[inline]
    pub(crate) fn get_derivatives(&mut self, out: &mut [f64]) -> Fmi2Status {
        match self.me() {
            Some(me) => {
                let f = me.get_derivatives;
                self.get_real_array(f, out)
            }
            None => WRONG_INTERFACE,
        }
    }

    /// `fmi2GetEventIndicators`.
    #[inline]
    pub(crate) fn get_event_indicators(&mut self, out: &mut [f64]) -> Fmi2Status {
        match self.me() {
            Some(me) => {
                let f = me.get_event_indicators;
                self.get_real_array(f, out)
            }
            None => WRONG_INTERFACE,
        }
    }

    /// `fmi2GetContinuousStates`.
    pub(crate) fn get_continuous_states(&mut self, out: &mut [f64]) -> Fmi2Status {
        match self.me() {
            Some(me) => {
                let f = me.get_continuous_states;
                self.get_real_array(f, out)
            }
            None => WRONG_INTERFACE,
        }
    }

    /// `fmi2GetNominalsOfContinuousStates`.
    pub(crate) fn get_nominals_of_continuous_states(&mut self, out: &mut [f64]) -> Fmi2Status {
        match self.me() {
            Some(me) => {
                let f = me.get_nominals_of_continuous_states;
                self.get_real_array(f, out)
            }
            None => WRONG_INTERFACE,
        }
    }

    /// A handle calling `fmi2DoStep` and `fmi2GetReal` through the raw
    /// pointers with no checks at all (benchmark baseline).
    #[cfg(feature = "bench-internals")]
    pub(crate) fn raw_direct(&mut self, vr: u32) -> RawDirect<'_> {
        RawDirect {
            component: self.c(),
            do_step: self.cs().expect("a co-simulation instance").do_step,
            get_real: self.fns.get_real,
            vr,
            _instance: std::marker::PhantomData,
        }
    }
}

impl Drop for RawInstance {
    fn drop(&mut self) {
        self.collect_dropped_states();
        {
            let mut inner = self.states.inner.lock().unwrap_or_else(|p| p.into_inner());
            // States still alive become invalid with the instance.
            inner.instance_alive = false;
            inner.graveyard.clear();
        }
        // SAFETY: the component came from fmi2Instantiate and is freed
        // exactly once, here; callbacks and sink are still alive (fields
        // drop after this body).
        unsafe { (self.fns.free_instance)(self.c()) };
    }
}

/// Direct-call baseline for the `step_overhead` benchmark: calls the FMU's
/// `fmi2DoStep` and `fmi2GetReal` through their raw pointers, nothing else.
/// The value reference was validated when the handle was made. Only with
/// the `bench-internals` feature.
#[cfg(feature = "bench-internals")]
#[doc(hidden)]
pub struct RawDirect<'a> {
    component: Component,
    do_step: DoStepFn,
    get_real: GetRealFn,
    vr: u32,
    _instance: std::marker::PhantomData<&'a mut RawInstance>,
}

#[cfg(feature = "bench-internals")]
impl RawDirect<'_> {
    /// One `fmi2DoStep(t, h, true)` then `fmi2GetReal` of the handle's vr;
    /// returns the two raw statuses and the value.
    #[inline]
    pub fn step_and_get(&mut self, t: f64, h: f64) -> (i32, i32, f64) {
        let mut value = 0.0;
        // SAFETY: the handle mutably borrows its RawInstance, so the
        // component is alive and used by no one else; `vr` was checked to be
        // a Real variable of the FMU; one value slot for one vr.
        unsafe {
            let s1 = (self.do_step)(self.component, t, h, 1);
            let s2 = (self.get_real)(self.component, &self.vr, 1, &mut value);
            (s1, s2, value)
        }
    }
}
