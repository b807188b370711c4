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
//! initialisation, logging) is implemented once on `Instance<K>`; the
//! interface-specific calls are on `Instance<CoSimulation>` (here) and
//! `Instance<ModelExchange>` (`model_exchange.rs`).
//!
//! Hot path: `do_step` and `get_real` do a phase check, a binary search per
//! value reference, the FFI call and a status match; no allocation, no lock.

mod model_exchange;
mod rules;
mod state;
mod values;

use std::ffi::CString;
use std::sync::Arc;

pub use model_exchange::{CompletedStep, ModelExchange, ModelExchangeInstance};
pub(crate) use rules::settable_phases;

use crate::error::{Fmi2Error, Fmi2Status, Phase};
use crate::ffi::{Interface, RawInstance, StatusKind};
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

/// Marker and per-instance data of the co-simulation interface
/// ([`CoSimulationInstance`]).
#[derive(Debug)]
pub struct CoSimulation {
    /// Set when the FMU terminated itself, to the last successful time.
    fmu_terminated: Option<f64>,
    /// `fmu_terminated.is_some() || tracing`: one test on the step hot
    /// path sends both cases to the cold path.
    step_needs_care: bool,
}

impl sealed::Sealed for CoSimulation {
    fn new_kind(_md: &crate::ModelDescription, tracing: bool) -> Self {
        CoSimulation {
            fmu_terminated: None,
            step_needs_care: tracing,
        }
    }
}

impl InterfaceKind for CoSimulation {
    const INTERFACE: Interface = Interface::CoSimulation;
    const TYPE_NAME: &'static str = "CoSimulationInstance";
    const RUNNING: &'static [Phase] = &[Phase::StepMode];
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

/// A co-simulation instance of an FMU: the FMU integrates itself in
/// `fmi2DoStep` ([`Instance::step`]).
pub type CoSimulationInstance = Instance<CoSimulation>;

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

impl CoSimulationInstance {
    /// `fmi2ExitInitializationMode`: afterwards `do_step` may be called.
    pub fn exit_initialization_mode(&mut self) -> Result<(), Fmi2Error> {
        self.require_phase("fmi2ExitInitializationMode", &[Phase::InitializationMode])?;
        let status = self.raw.exit_initialization_mode();
        if self.tracing() {
            self.trace("fmi2ExitInitializationMode()".into(), status);
        }
        self.check("fmi2ExitInitializationMode", status, self.time)?;
        self.phase = Phase::StepMode;
        Ok(())
    }

    /// `fmi2DoStep(current_time, step_size, noSetFMUStatePriorToCurrentPoint = true)`,
    /// with the FMU ending the simulation itself as an outcome, not an error.
    ///
    /// * `fmi2OK`/`fmi2Warning`: [`StepOutcome::Completed`], [`Self::time`]
    ///   is `current_time + step_size`.
    /// * `fmi2Discard` with `fmi2Terminated = true`:
    ///   [`StepOutcome::Terminated`] at `fmi2LastSuccessfulTime`; later steps
    ///   fail with [`Fmi2Error::FmuTerminated`].
    /// * `fmi2Discard` otherwise: [`Fmi2Error::StepDiscarded`] with the time,
    ///   the last successful time and the FMU's messages.
    /// * `fmi2Pending` (asynchronous steps are not supported):
    ///   `fmi2CancelStep`, then [`Fmi2Error::AsynchronousStep`].
    /// * `fmi2Error`/`fmi2Fatal`: [`Fmi2Error::CallFailed`].
    ///
    /// A step size that is not > 0 (zero, negative or NaN) is refused before
    /// the call ([`Fmi2Error::InvalidStep`]): FMI 2.0 forbids it. (Times and
    /// steps are otherwise the caller's; [`crate::simulate`] only makes
    /// finite ones.)
    #[inline]
    pub fn step(&mut self, current_time: f64, step_size: f64) -> Result<StepOutcome, Fmi2Error> {
        let status = self.call_do_step(current_time, step_size)?;
        if status == Fmi2Status::Ok {
            self.time = current_time + step_size;
            Ok(StepOutcome::Completed)
        } else {
            self.step_not_ok(current_time, step_size, status)
        }
    }

    /// `fmi2DoStep(current_time, step_size, noSetFMUStatePriorToCurrentPoint = true)`,
    /// as [`Self::step`] but with the FMU's self-termination reported as
    /// [`Fmi2Error::FmuTerminated`] (for callers that treat any early end as
    /// a failure; match that variant, or use `step`, to tell it apart).
    #[inline]
    pub fn do_step(&mut self, current_time: f64, step_size: f64) -> Result<(), Fmi2Error> {
        let status = self.call_do_step(current_time, step_size)?;
        if status == Fmi2Status::Ok {
            self.time = current_time + step_size;
            return Ok(());
        }
        match self.step_not_ok(current_time, step_size, status)? {
            StepOutcome::Completed => Ok(()),
            StepOutcome::Terminated {
                last_successful_time,
            } => Err(Fmi2Error::FmuTerminated {
                time: last_successful_time,
                messages: self.raw.sink().drain_recent(),
            }),
        }
    }

    /// The checks before `fmi2DoStep` and the call (the hot path: one
    /// branch for everything unusual).
    #[inline(always)]
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(h > 0)` on purpose: true for NaN
    fn call_do_step(&mut self, current_time: f64, step_size: f64) -> Result<Fmi2Status, Fmi2Error> {
        // `!(h > 0)` is also true for a NaN step.
        if self.phase != Phase::StepMode || !(step_size > 0.0) || self.kind.step_needs_care {
            return self.call_do_step_with_care(current_time, step_size);
        }
        Ok(self.raw.do_step(current_time, step_size, true))
    }

    /// [`Self::call_do_step`] for a refused step, a step after the FMU
    /// terminated, or a traced call.
    #[cold]
    #[inline(never)]
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(h > 0)` on purpose: true for NaN
    fn call_do_step_with_care(
        &mut self,
        current_time: f64,
        step_size: f64,
    ) -> Result<Fmi2Status, Fmi2Error> {
        if self.phase != Phase::StepMode || !(step_size > 0.0) || self.kind.fmu_terminated.is_some()
        {
            return Err(self.refused_step(current_time, step_size));
        }
        let status = self.raw.do_step(current_time, step_size, true);
        if self.tracing() {
            self.trace_do_step(current_time, step_size, status);
        }
        Ok(status)
    }

    /// Every `fmi2DoStep` status but `fmi2OK` (see [`Self::step`]).
    #[cold]
    #[inline(never)]
    fn step_not_ok(
        &mut self,
        current_time: f64,
        step_size: f64,
        status: Fmi2Status,
    ) -> Result<StepOutcome, Fmi2Error> {
        match status {
            Fmi2Status::Discard => return self.discarded(current_time, step_size),
            Fmi2Status::Pending => return Err(self.pending(current_time)),
            other => self.check("fmi2DoStep", other, current_time)?,
        }
        self.time = current_time + step_size;
        Ok(StepOutcome::Completed)
    }

    /// The last successful time if the FMU ended the simulation itself
    /// (see [`StepOutcome::Terminated`]); cleared by [`Self::reset`].
    pub fn terminated_by_fmu(&self) -> Option<f64> {
        self.kind.fmu_terminated
    }

    #[cold]
    #[inline(never)]
    fn refused_step(&mut self, time: f64, step_size: f64) -> Fmi2Error {
        if self.phase != Phase::StepMode {
            return Fmi2Error::WrongPhase {
                operation: "fmi2DoStep",
                phase: self.phase,
            };
        }
        match self.kind.fmu_terminated {
            Some(t) => Fmi2Error::FmuTerminated {
                time: t,
                messages: self.raw.sink().drain_recent(),
            },
            None => Fmi2Error::InvalidStep { time, step_size },
        }
    }

    /// `fmi2Discard` from `fmi2DoStep`: did the FMU terminate?
    #[cold]
    fn discarded(&mut self, time: f64, step_size: f64) -> Result<StepOutcome, Fmi2Error> {
        let (status, terminated) = self.raw.get_boolean_status(StatusKind::Terminated);
        if self.tracing() {
            self.trace(
                format!(
                    "fmi2GetBooleanStatus(s=fmi2Terminated, value={})",
                    fmi_bool(terminated)
                ),
                status,
            );
        }
        let terminated = matches!(status, Fmi2Status::Ok | Fmi2Status::Warning) && terminated;
        let (status, last) = self.raw.get_real_status(StatusKind::LastSuccessfulTime);
        if self.tracing() {
            self.trace(
                format!("fmi2GetRealStatus(s=fmi2LastSuccessfulTime, value={last})"),
                status,
            );
        }
        let last = (matches!(status, Fmi2Status::Ok | Fmi2Status::Warning) && last.is_finite())
            .then_some(last);
        if !terminated {
            return Err(Fmi2Error::StepDiscarded {
                time,
                step_size,
                last_successful_time: last,
                messages: self.raw.sink().drain_recent(),
            });
        }
        let last_successful_time = last.unwrap_or_else(|| {
            log::warn!(
                target: "fmi2",
                "instance '{}' terminated at a step from t = {time} but gave no \
                 fmi2LastSuccessfulTime; using {time}",
                self.instance_name
            );
            time
        });
        log::info!(
            target: "fmi2",
            "instance '{}' terminated the simulation itself at t = {last_successful_time}",
            self.instance_name
        );
        self.kind.fmu_terminated = Some(last_successful_time);
        self.kind.step_needs_care = true;
        self.time = last_successful_time;
        Ok(StepOutcome::Terminated {
            last_successful_time,
        })
    }

    /// `fmi2Pending` from `fmi2DoStep`: cancel the asynchronous step.
    #[cold]
    fn pending(&mut self, time: f64) -> Fmi2Error {
        let cancel = self.raw.cancel_step();
        if self.tracing() {
            self.trace("fmi2CancelStep()".into(), cancel);
        }
        if !matches!(cancel, Fmi2Status::Ok | Fmi2Status::Warning) {
            log::warn!(target: "fmi2", "fmi2CancelStep returned {cancel} after fmi2Pending");
        }
        self.phase = Phase::Failed;
        Fmi2Error::AsynchronousStep {
            time,
            declared_asynchronous: self
                .shared
                .md
                .co_simulation
                .as_ref()
                .is_some_and(|c| c.can_run_asynchronuously),
            messages: self.raw.sink().drain_recent(),
        }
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

impl CoSimulationInstance {
    /// `fmi2CancelStep` (only meaningful for asynchronous FMUs).
    pub fn cancel_step(&mut self) -> Result<(), Fmi2Error> {
        self.require_phase("fmi2CancelStep", &[Phase::StepMode])?;
        let status = self.raw.cancel_step();
        if self.tracing() {
            self.trace("fmi2CancelStep()".into(), status);
        }
        self.check("fmi2CancelStep", status, self.time)
    }

    /// `fmi2GetRealStatus(fmi2LastSuccessfulTime)`: after a discarded step,
    /// how far the FMU got.
    pub fn last_successful_time(&mut self) -> Result<f64, Fmi2Error> {
        self.require_readable("fmi2GetRealStatus")?;
        let (status, value) = self.raw.get_real_status(StatusKind::LastSuccessfulTime);
        if self.tracing() {
            self.trace(
                format!(
                    "fmi2GetRealStatus(s={:?}, value={value:?})",
                    StatusKind::LastSuccessfulTime
                ),
                status,
            );
        }
        self.check("fmi2GetRealStatus", status, self.time)?;
        Ok(value)
    }

    /// `fmi2GetStatus(kind)`.
    pub fn status(&mut self, kind: StatusKind) -> Result<Fmi2Status, Fmi2Error> {
        self.require_readable("fmi2GetStatus")?;
        let (status, value) = self.raw.get_status(kind);
        if self.tracing() {
            self.trace(
                format!("fmi2GetStatus(s={:?}, value={value:?})", kind),
                status,
            );
        }
        self.check("fmi2GetStatus", status, self.time)?;
        Ok(value)
    }

    /// `fmi2GetIntegerStatus(kind)`.
    pub fn integer_status(&mut self, kind: StatusKind) -> Result<i32, Fmi2Error> {
        self.require_readable("fmi2GetIntegerStatus")?;
        let (status, value) = self.raw.get_integer_status(kind);
        if self.tracing() {
            self.trace(
                format!("fmi2GetIntegerStatus(s={:?}, value={value:?})", kind),
                status,
            );
        }
        self.check("fmi2GetIntegerStatus", status, self.time)?;
        Ok(value)
    }

    /// `fmi2GetBooleanStatus(kind)` (e.g. `Terminated`: the FMU wants to stop).
    pub fn boolean_status(&mut self, kind: StatusKind) -> Result<bool, Fmi2Error> {
        self.require_readable("fmi2GetBooleanStatus")?;
        let (status, value) = self.raw.get_boolean_status(kind);
        if self.tracing() {
            self.trace(
                format!("fmi2GetBooleanStatus(s={:?}, value={value:?})", kind),
                status,
            );
        }
        self.check("fmi2GetBooleanStatus", status, self.time)?;
        Ok(value)
    }

    /// `fmi2GetStringStatus(kind)`.
    pub fn string_status(&mut self, kind: StatusKind) -> Result<String, Fmi2Error> {
        self.require_readable("fmi2GetStringStatus")?;
        let (status, value) = self.raw.get_string_status(kind);
        if self.tracing() {
            self.trace(
                format!("fmi2GetStringStatus(s={:?}, value={value:?})", kind),
                status,
            );
        }
        self.check("fmi2GetStringStatus", status, self.time)?;
        Ok(value)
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
