//! [`RawInstance`]: an `fmi2Component` with its callbacks, and the calls
//! both interfaces share (life cycle, values, FMU states, directional
//! derivatives; invariants 2 to 4).

use std::ffi::{c_void, CStr, CString};
use std::path::Path;
use std::ptr::{self, NonNull};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use crate::error::Fmi2Status;
use crate::logging::LogSink;

use super::c_types::*;
use super::library::*;
use super::state::*;

/// An `fmi2Component` with everything its callbacks need.
pub(crate) struct RawInstance {
    pub(super) component: NonNull<c_void>,
    pub(super) fns: FunctionTable,
    pub(super) iface: InterfaceFunctions,
    pub(super) states: Arc<StateRegistry>,
    // Must outlive fmi2FreeInstance (invariant 2); dropped after Drop::drop.
    pub(super) _callbacks: Box<CallbackFunctions>,
    pub(super) _environment: Box<LoggerEnvironment>,
    pub(super) sink: Arc<LogSink>,
    pub(super) _reservation: LiveReservation,
    // Dropped after the reservation (field order): keeps the code loaded.
    pub(super) lib: Arc<Library>,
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
pub(super) const WRONG_INTERFACE: Fmi2Status = Fmi2Status::Error;

pub(super) fn fmi_bool(b: bool) -> RawBoolean {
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

    pub(super) fn c(&self) -> Component {
        self.component.as_ptr()
    }

    /// The co-simulation functions; `None` for a model-exchange instance
    /// (the instance types never make such a call, see `crate::instance`).
    #[inline(always)]
    pub(super) fn cs(&self) -> Option<&CsFunctions> {
        match &self.iface {
            InterfaceFunctions::Cs(f) => Some(f),
            InterfaceFunctions::Me(_) => None,
        }
    }

    /// The model-exchange functions; `None` for a co-simulation instance.
    #[inline(always)]
    pub(super) fn me(&self) -> Option<&MeFunctions> {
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
    pub(super) fn collect_dropped_states(&mut self) {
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

    pub(super) fn call_component(&mut self, f: ComponentFn) -> Fmi2Status {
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
    pub(super) component: Component,
    pub(super) do_step: DoStepFn,
    pub(super) get_real: GetRealFn,
    pub(super) vr: u32,
    pub(super) _instance: std::marker::PhantomData<&'a mut RawInstance>,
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
