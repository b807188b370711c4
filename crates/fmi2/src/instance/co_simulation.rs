//! The co-simulation calls (FMI 2.0 section 4.2): the FMU integrates
//! itself in `fmi2DoStep`; the instance tracks whether it ended the
//! simulation itself (`fmi2Discard` with `fmi2Terminated`), cancels a
//! pending step, and reads the step's status.
//!
//! Hot path: `do_step` does a phase check, the FFI call and a status
//! match; a traced or terminated instance takes the cold path.

use super::{fmi_bool, sealed, Instance, InterfaceKind, StepOutcome};
use crate::error::{Fmi2Error, Fmi2Status, Phase};
use crate::ffi::{Interface, StatusKind};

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

/// A co-simulation instance of an FMU: the FMU integrates itself in
/// `fmi2DoStep` ([`Instance::step`]).
pub type CoSimulationInstance = Instance<CoSimulation>;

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
    /// steps are otherwise the caller's; [`crate::simulation::run()`] only makes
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
