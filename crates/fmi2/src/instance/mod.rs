//! [`Instance`]: the safe, phase-checked face of an FMU instance, for
//! either interface ([`CoSimulationInstance`], [`ModelExchangeInstance`]).
//!
//! The wrapper tracks the FMI 2.0 state machine (co-simulation: section
//! 4.2.4; model exchange: section 3.2.3) so that calls the standard forbids
//! are refused with a typed error before they reach the FMU (many FMUs
//! crash instead of reporting), and so that set calls obey the "allowed set
//! calls" rules per causality, variability and initial.
//!
//! What both interfaces share (values, FMU states, life cycle up to
//! initialisation, logging) is implemented once on `Instance<K>` (here);
//! the interface-specific calls are on `Instance<CoSimulation>`
//! (`co_simulation.rs`) and `Instance<ModelExchange>` (`model_exchange.rs`).
//!
//! Hot path: `do_step` and `get_real` do a phase check, a binary search per
//! value reference, the FFI call and a status match; no allocation, no lock.

mod co_simulation;
mod model_exchange;
mod rules;
mod state;
mod values;

use std::ffi::CString;
use std::sync::Arc;

pub use co_simulation::{CoSimulation, CoSimulationInstance};
pub use model_exchange::{CompletedStep, ModelExchange, ModelExchangeInstance};
pub(crate) use rules::settable_phases;

use crate::error::{Fmi2Error, Fmi2Status, Phase};
use crate::ffi::{Interface, RawInstance};
use crate::fmu::FmuShared;
use crate::logging::{CallLogger, LogRecord};

/// How a communication step ended ([`CoSimulationInstance::step`]).
#[derive(Debug, Clone, Copy, PartialEq)]
#[must_use]
pub enum StepOutcome {
    /// The FMU reached `current_time + step_size`.
    Completed,
    /// The FMU ended the simulation itself (`fmi2DoStep` returned
    /// `fmi2Discard` and `fmi2GetBooleanStatus(fmi2Terminated)` is true), as a
    /// model reaching its end condition does. It got as far as
    /// `last_successful_time` (`fmi2GetRealStatus(fmi2LastSuccessfulTime)`),
    /// where its variables can still be read and [`CoSimulationInstance::time`]
    /// now stands. No further step is possible; `terminate` (or drop) next.
    /// For an environment this is an episode's `terminated = true`.
    Terminated {
        /// How far the FMU got.
        last_successful_time: f64,
    },
}

mod sealed {
    /// Keeps [`super::InterfaceKind`] to this crate's two kinds, and builds
    /// their per-instance part.
    pub trait Sealed: Sized {
        /// The interface's part of a freshly created (or reset) instance.
        fn new_kind(md: &crate::ModelDescription, tracing: bool) -> Self;
    }
}

/// The interface an [`Instance`] was created for, with what only that
/// interface needs to track. Implemented by [`CoSimulation`] and
/// [`ModelExchange`] only.
pub trait InterfaceKind: sealed::Sealed + Send + Sized + 'static {
    /// The `fmi2Type` of the instance.
    const INTERFACE: Interface;
    /// The Rust type name (for `Debug`).
    const TYPE_NAME: &'static str;
    /// Phases after initialisation in which the model runs
    /// (`fmi2Terminate` is allowed there; dropping terminates first).
    const RUNNING: &'static [Phase];
}

/// An instance of an FMU (`fmi2Component`) for interface `K`: a
/// [`CoSimulationInstance`] or a [`ModelExchangeInstance`].
///
/// `Send` but not `Sync`: move it to a worker thread, drive it from one
/// thread at a time. It keeps the library and the unpacked directory alive,
/// so it may outlive its [`crate::Fmu`]. Dropping it terminates it (when
/// running) and frees it.
pub struct Instance<K: InterfaceKind> {
    raw: RawInstance,
    shared: Arc<FmuShared>,
    instance_name: String,
    phase: Phase,
    time: f64,
    /// Receives one line per FMI call, when the caller asked for it.
    calls: Option<CallLogger>,
    kind: K,
}

impl<K: InterfaceKind> std::fmt::Debug for Instance<K> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct(K::TYPE_NAME)
            .field("instance_name", &self.instance_name)
            .field("model", &self.shared.md.model_name)
            .field("phase", &self.phase)
            .field("time", &self.time)
            .finish()
    }
}

impl<K: InterfaceKind> Instance<K> {
    pub(crate) fn new(
        raw: RawInstance,
        shared: Arc<FmuShared>,
        instance_name: String,
        phase: Phase,
        calls: Option<CallLogger>,
    ) -> Self {
        let time = shared
            .md
            .default_experiment
            .and_then(|d| d.start_time)
            .unwrap_or(0.0);
        let kind = <K as sealed::Sealed>::new_kind(&shared.md, calls.is_some());
        Instance {
            raw,
            shared,
            instance_name,
            phase,
            time,
            calls,
            kind,
        }
    }

    /// The interface this instance was created for.
    pub fn interface(&self) -> Interface {
        K::INTERFACE
    }

    /// The model description of the instance's FMU.
    pub fn model_description(&self) -> &crate::ModelDescription {
        &self.shared.md
    }

    /// The name given at instantiation.
    pub fn instance_name(&self) -> &str {
        &self.instance_name
    }

    /// The current life-cycle phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Time tracked by the wrapper: the start time after `setup_experiment`,
    /// then (co-simulation) `current_time + step_size` of each successful
    /// `do_step`, or (model exchange) the last `set_time`.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Drains the messages the FMU logged since the last call (collected
    /// while logging is on: `logging_on` at instantiation or
    /// `set_debug_logging(true, ..)`).
    pub fn take_log(&mut self) -> Vec<LogRecord> {
        self.raw.sink().take()
    }

    // -- call trace ----------------------------------------------------------

    /// Whether FMI calls are traced (see `InstanceOptions::call_logger`).
    #[inline(always)]
    pub(super) fn tracing(&self) -> bool {
        self.calls.is_some()
    }

    /// Reports one FMI call, `function(arguments) -> status`, to the call
    /// logger. Callers build `call` only when [`Self::tracing`].
    #[cold]
    #[inline(never)]
    pub(super) fn trace(&mut self, call: String, status: Fmi2Status) {
        if let Some(log) = self.calls.as_mut() {
            log(&format!("{call} -> {status}"));
        }
    }

    /// [`Self::trace`] of a get/set call, formatted out of the hot path.
    #[cold]
    #[inline(never)]
    pub(super) fn trace_values<T: std::fmt::Debug>(
        &mut self,
        function: &str,
        vrs: &[u32],
        values: &[T],
        status: Fmi2Status,
    ) {
        let call = format!(
            "{function}(vr={vrs:?}, nvr={}, value={values:?})",
            vrs.len()
        );
        self.trace(call, status);
    }

    /// [`Self::trace`] of `fmi2DoStep`, formatted out of the hot path.
    #[cold]
    #[inline(never)]
    fn trace_do_step(&mut self, current_time: f64, step_size: f64, status: Fmi2Status) {
        let call = format!(
            "fmi2DoStep(currentCommunicationPoint={current_time}, \
             communicationStepSize={step_size}, noSetFMUStatePriorToCurrentPoint=fmi2True)"
        );
        self.trace(call, status);
    }

    // -- status handling ---------------------------------------------------

    #[inline]
    pub(super) fn check(
        &mut self,
        function: &'static str,
        status: Fmi2Status,
        time: f64,
    ) -> Result<(), Fmi2Error> {
        match status {
            Fmi2Status::Ok => Ok(()),
            Fmi2Status::Warning => {
                log::warn!(target: "fmi2", "{function} returned fmi2Warning at t = {time} (instance '{}')", self.instance_name);
                Ok(())
            }
            other => Err(self.failed(function, other, time)),
        }
    }

    #[cold]
    fn failed(&mut self, function: &'static str, status: Fmi2Status, time: f64) -> Fmi2Error {
        match status {
            Fmi2Status::Fatal => self.phase = Phase::Fatal,
            Fmi2Status::Discard => {}
            _ => self.phase = Phase::Failed,
        }
        Fmi2Error::CallFailed {
            function,
            status,
            time,
            messages: self.raw.sink().drain_recent(),
        }
    }

    pub(super) fn require_phase(
        &self,
        operation: &'static str,
        allowed: &[Phase],
    ) -> Result<(), Fmi2Error> {
        if allowed.contains(&self.phase) {
            Ok(())
        } else {
            Err(Fmi2Error::WrongPhase {
                operation,
                phase: self.phase,
            })
        }
    }

    // -- life cycle -------------------------------------------------------

    /// `fmi2SetupExperiment`; sets [`Self::time`] to `start_time`.
    pub fn setup_experiment(
        &mut self,
        tolerance: Option<f64>,
        start_time: f64,
        stop_time: Option<f64>,
    ) -> Result<(), Fmi2Error> {
        self.require_phase("fmi2SetupExperiment", &[Phase::Instantiated])?;
        let status = self.raw.setup_experiment(tolerance, start_time, stop_time);
        if self.tracing() {
            self.trace(
                format!(
                    "fmi2SetupExperiment(toleranceDefined={}, tolerance={}, startTime={start_time}, \
                     stopTimeDefined={}, stopTime={})",
                    fmi_bool(tolerance.is_some()),
                    tolerance.unwrap_or(0.0),
                    fmi_bool(stop_time.is_some()),
                    stop_time.unwrap_or(0.0)
                ),
                status,
            );
        }
        self.check("fmi2SetupExperiment", status, start_time)?;
        self.time = start_time;
        Ok(())
    }

    /// `fmi2EnterInitializationMode`.
    pub fn enter_initialization_mode(&mut self) -> Result<(), Fmi2Error> {
        self.require_phase("fmi2EnterInitializationMode", &[Phase::Instantiated])?;
        let status = self.raw.enter_initialization_mode();
        if self.tracing() {
            self.trace("fmi2EnterInitializationMode()".into(), status);
        }
        self.check("fmi2EnterInitializationMode", status, self.time)?;
        self.phase = Phase::InitializationMode;
        Ok(())
    }
}

impl<K: InterfaceKind> Instance<K> {
    /// `fmi2Terminate`.
    pub fn terminate(&mut self) -> Result<(), Fmi2Error> {
        if !(K::RUNNING.contains(&self.phase) || self.phase == Phase::Failed) {
            return Err(Fmi2Error::WrongPhase {
                operation: "fmi2Terminate",
                phase: self.phase,
            });
        }
        let status = self.raw.terminate();
        if self.tracing() {
            self.trace("fmi2Terminate()".into(), status);
        }
        self.check("fmi2Terminate", status, self.time)?;
        self.phase = Phase::Terminated;
        Ok(())
    }

    /// `fmi2Reset`: back to [`Phase::Instantiated`] (time 0 until
    /// `setup_experiment`); forgets an end of simulation the FMU asked for.
    pub fn reset(&mut self) -> Result<(), Fmi2Error> {
        if self.phase == Phase::Fatal {
            return Err(Fmi2Error::WrongPhase {
                operation: "fmi2Reset",
                phase: self.phase,
            });
        }
        let status = self.raw.reset();
        if self.tracing() {
            self.trace("fmi2Reset()".into(), status);
        }
        self.check("fmi2Reset", status, self.time)?;
        self.phase = Phase::Instantiated;
        self.time = 0.0;
        self.kind = <K as sealed::Sealed>::new_kind(&self.shared.md, self.calls.is_some());
        Ok(())
    }

    /// `fmi2SetDebugLogging`; also switches collection for [`Self::take_log`].
    /// An empty `categories` means all categories.
    pub fn set_debug_logging(&mut self, on: bool, categories: &[&str]) -> Result<(), Fmi2Error> {
        if self.phase == Phase::Fatal {
            return Err(Fmi2Error::WrongPhase {
                operation: "fmi2SetDebugLogging",
                phase: self.phase,
            });
        }
        let cats = categories
            .iter()
            .map(|c| {
                CString::new(*c).map_err(|_| Fmi2Error::NulInString {
                    what: format!("log category {c:?}"),
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        self.raw.sink().set_collecting(on);
        let status = self.raw.set_debug_logging(on, &cats);
        if self.tracing() {
            self.trace(
                format!(
                    "fmi2SetDebugLogging(loggingOn={}, nCategories={}, categories={categories:?})",
                    fmi_bool(on),
                    categories.len()
                ),
                status,
            );
        }
        self.check("fmi2SetDebugLogging", status, self.time)
    }
}

impl<K: InterfaceKind> Drop for Instance<K> {
    fn drop(&mut self) {
        if K::RUNNING.contains(&self.phase) {
            let status = self.raw.terminate();
            if self.tracing() {
                self.trace("fmi2Terminate()".into(), status);
            }
            if !matches!(status, Fmi2Status::Ok | Fmi2Status::Warning) {
                log::warn!(
                    target: "fmi2",
                    "fmi2Terminate returned {status} while dropping instance '{}'",
                    self.instance_name
                );
            }
        }
        if let Some(log) = self.calls.as_mut() {
            log("fmi2FreeInstance()");
        }
        // RawInstance's drop calls fmi2FreeInstance.
    }
}

/// `fmi2True`/`fmi2False`, for the call trace.
pub(super) fn fmi_bool(b: bool) -> &'static str {
    if b {
        "fmi2True"
    } else {
        "fmi2False"
    }
}
