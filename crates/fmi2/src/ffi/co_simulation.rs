//! The co-simulation calls of [`RawInstance`] (FMI 2.0 section 4.2).

use std::ffi::{c_int, CStr};
use std::ptr;

use crate::error::Fmi2Status;

use super::c_types::*;
use super::instance::*;

impl RawInstance {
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
}
