//! A loaded FMU library and its table of resolved FMI 2.0 functions
//! (invariant 1: the pointers live next to the library that holds their
//! code), and the live-instance count of once-per-process FMUs.

use std::ffi::CStr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use crate::error::Fmi2Error;

use super::c_types::*;

/// Which optional function groups the model description promises.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Capabilities {
    pub get_set_state: bool,
    pub serialize_state: bool,
    pub directional_derivative: bool,
}

/// Every FMI 2.0 function common to both interfaces.
#[derive(Clone, Copy)]
pub(super) struct FunctionTable {
    pub(super) get_types_platform: GetTypesPlatformFn,
    pub(super) get_version: GetVersionFn,
    pub(super) set_debug_logging: SetDebugLoggingFn,
    pub(super) instantiate: InstantiateFn,
    pub(super) free_instance: FreeInstanceFn,
    pub(super) setup_experiment: SetupExperimentFn,
    pub(super) enter_initialization_mode: ComponentFn,
    pub(super) exit_initialization_mode: ComponentFn,
    pub(super) terminate: ComponentFn,
    pub(super) reset: ComponentFn,
    pub(super) get_real: GetRealFn,
    pub(super) get_integer: GetIntegerFn,
    pub(super) get_boolean: GetBooleanFn,
    pub(super) get_string: GetStringFn,
    pub(super) set_real: SetRealFn,
    pub(super) set_integer: SetIntegerFn,
    pub(super) set_boolean: SetBooleanFn,
    pub(super) set_string: SetStringFn,
    pub(super) get_fmu_state: Option<GetFmuStateFn>,
    pub(super) set_fmu_state: Option<SetFmuStateFn>,
    pub(super) free_fmu_state: Option<FreeFmuStateFn>,
    pub(super) serialized_fmu_state_size: Option<SerializedSizeFn>,
    pub(super) serialize_fmu_state: Option<SerializeFn>,
    pub(super) de_serialize_fmu_state: Option<DeSerializeFn>,
    pub(super) get_directional_derivative: Option<DirectionalDerivativeFn>,
}

/// The co-simulation functions (FMI 2.0 section 4.2).
#[derive(Clone, Copy)]
pub(crate) struct CsFunctions {
    pub(super) set_real_input_derivatives: InputDerivativesFn,
    pub(super) get_real_output_derivatives: OutputDerivativesFn,
    pub(super) do_step: DoStepFn,
    pub(super) cancel_step: ComponentFn,
    pub(super) get_status: GetStatusFn,
    pub(super) get_real_status: GetRealStatusFn,
    pub(super) get_integer_status: GetIntegerStatusFn,
    pub(super) get_boolean_status: GetBooleanStatusFn,
    pub(super) get_string_status: GetStringStatusFn,
}

/// The model-exchange functions (FMI 2.0 section 3.2).
#[derive(Clone, Copy)]
pub(crate) struct MeFunctions {
    pub(super) enter_event_mode: ComponentFn,
    pub(super) new_discrete_states: NewDiscreteStatesFn,
    pub(super) enter_continuous_time_mode: ComponentFn,
    pub(super) completed_integrator_step: CompletedIntegratorStepFn,
    pub(super) set_time: SetTimeFn,
    pub(super) set_continuous_states: SetRealArrayFn,
    pub(super) get_derivatives: GetRealArrayFn,
    pub(super) get_event_indicators: GetRealArrayFn,
    pub(super) get_continuous_states: GetRealArrayFn,
    pub(super) get_nominals_of_continuous_states: GetRealArrayFn,
}

/// The interface-specific functions an instance calls.
#[derive(Clone, Copy)]
pub(super) enum InterfaceFunctions {
    Cs(CsFunctions),
    Me(MeFunctions),
}

/// A loaded FMU shared library and its resolved functions.
pub(crate) struct Library {
    pub(super) fns: FunctionTable,
    /// The co-simulation functions, when asked for and all exported.
    pub(super) cs: Option<CsFunctions>,
    /// The model-exchange functions, when asked for and all exported.
    pub(super) me: Option<MeFunctions>,
    pub(super) path: PathBuf,
    pub(super) live_instances: AtomicUsize,
    pub(super) types_platform: String,
    pub(super) version: String,
    // Dropped last: unloads the code the pointers above point into.
    pub(super) _lib: libloading::Library,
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

pub(super) fn lookup<T: Copy>(lib: &libloading::Library, name: &'static str) -> Option<T> {
    let mut with_nul = Vec::with_capacity(name.len() + 1);
    with_nul.extend_from_slice(name.as_bytes());
    with_nul.push(0);
    // SAFETY: every caller instantiates `T` with the function-pointer type
    // that FMI 2.0 prescribes for `name`. The pointer is copied out and kept
    // only inside `Library`, which also owns `lib` (invariant 1).
    unsafe { lib.get::<T>(&with_nul).ok().map(|s| *s) }
}

pub(super) fn c_str_or_empty(p: FmiString) -> String {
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
pub(super) struct LiveReservation {
    pub(super) lib: Arc<Library>,
}

impl LiveReservation {
    pub(super) fn acquire(lib: &Arc<Library>, only_once: bool) -> Option<LiveReservation> {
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
