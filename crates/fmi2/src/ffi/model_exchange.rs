//! The model-exchange calls of [`RawInstance`] (FMI 2.0 section 3.2).

use crate::error::Fmi2Status;

use super::c_types::*;
use super::instance::*;

impl RawInstance {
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
    pub(super) fn get_real_array(&mut self, f: GetRealArrayFn, out: &mut [f64]) -> Fmi2Status {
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
}
