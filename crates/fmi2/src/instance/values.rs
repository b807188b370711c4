//! Getting and setting values, by value reference and by name, with the
//! phase rules and value-reference checks applied before the FMU sees them.

use std::ffi::CString;

use super::rules::{phase_bit, set_rule};
use super::{Instance, InterfaceKind};
use crate::error::{Fmi2Error, Fmi2Status, Phase};
use crate::ffi::RawBoolean;
use crate::model_description::{ScalarVariable, VariableType};

impl<K: InterfaceKind> Instance<K> {
    // -- value checks -------------------------------------------------------

    #[inline]
    pub(super) fn require_readable(&self, operation: &'static str) -> Result<(), Fmi2Error> {
        match self.phase {
            Phase::InitializationMode
            | Phase::StepMode
            | Phase::EventMode
            | Phase::ContinuousTimeMode
            | Phase::Terminated
            | Phase::Failed => Ok(()),
            phase => Err(Fmi2Error::WrongPhase { operation, phase }),
        }
    }

    #[inline]
    pub(super) fn check_get(
        &self,
        operation: &'static str,
        family: VariableType,
        vrs: &[u32],
        n_values: usize,
    ) -> Result<(), Fmi2Error> {
        self.require_readable(operation)?;
        if vrs.len() != n_values {
            return Err(Fmi2Error::LengthMismatch {
                operation,
                vrs: vrs.len(),
                values: n_values,
            });
        }
        for &vr in vrs {
            if self.shared.tables.find(family, vr).is_none() {
                return Err(Fmi2Error::UnknownValueReference {
                    vr,
                    var_type: family,
                });
            }
        }
        Ok(())
    }

    pub(super) fn check_set(
        &self,
        operation: &'static str,
        family: VariableType,
        vrs: &[u32],
        n_values: usize,
    ) -> Result<(), Fmi2Error> {
        if self.phase == Phase::Fatal {
            return Err(Fmi2Error::WrongPhase {
                operation,
                phase: self.phase,
            });
        }
        if vrs.len() != n_values {
            return Err(Fmi2Error::LengthMismatch {
                operation,
                vrs: vrs.len(),
                values: n_values,
            });
        }
        let bit = phase_bit(self.phase);
        for &vr in vrs {
            let entry =
                self.shared
                    .tables
                    .find(family, vr)
                    .ok_or(Fmi2Error::UnknownValueReference {
                        vr,
                        var_type: family,
                    })?;
            if entry.set_mask & bit == 0 {
                let v = &self.shared.md.model_variables[entry.index];
                return Err(Fmi2Error::SetNotAllowed {
                    name: v.name.clone(),
                    causality: v.causality,
                    variability: v.variability,
                    phase: self.phase,
                    rule: set_rule(v, self.phase),
                });
            }
        }
        Ok(())
    }

    // -- by value reference -------------------------------------------------

    /// `fmi2GetReal`.
    #[inline]
    pub fn get_real(&mut self, vrs: &[u32], values: &mut [f64]) -> Result<(), Fmi2Error> {
        self.check_get("fmi2GetReal", VariableType::Real, vrs, values.len())?;
        let status = self.raw.get_real(vrs, values);
        if self.tracing() {
            self.trace_values("fmi2GetReal", vrs, values, status);
        }
        self.check("fmi2GetReal", status, self.time)
    }

    /// `fmi2SetReal` (checked against the phase rules).
    pub fn set_real(&mut self, vrs: &[u32], values: &[f64]) -> Result<(), Fmi2Error> {
        self.check_set("fmi2SetReal", VariableType::Real, vrs, values.len())?;
        let status = self.raw.set_real(vrs, values);
        if self.tracing() {
            self.trace_values("fmi2SetReal", vrs, values, status);
        }
        self.check("fmi2SetReal", status, self.time)
    }

    /// `fmi2GetInteger` (also for Enumeration variables).
    pub fn get_integer(&mut self, vrs: &[u32], values: &mut [i32]) -> Result<(), Fmi2Error> {
        self.check_get("fmi2GetInteger", VariableType::Integer, vrs, values.len())?;
        let status = self.raw.get_integer(vrs, values);
        if self.tracing() {
            self.trace_values("fmi2GetInteger", vrs, values, status);
        }
        self.check("fmi2GetInteger", status, self.time)
    }

    /// `fmi2SetInteger` (also for Enumeration variables).
    pub fn set_integer(&mut self, vrs: &[u32], values: &[i32]) -> Result<(), Fmi2Error> {
        self.check_set("fmi2SetInteger", VariableType::Integer, vrs, values.len())?;
        let status = self.raw.set_integer(vrs, values);
        if self.tracing() {
            self.trace_values("fmi2SetInteger", vrs, values, status);
        }
        self.check("fmi2SetInteger", status, self.time)
    }

    /// `fmi2GetBoolean`, converting `fmi2Boolean` to `bool`.
    pub fn get_boolean(&mut self, vrs: &[u32], values: &mut [bool]) -> Result<(), Fmi2Error> {
        self.check_get("fmi2GetBoolean", VariableType::Boolean, vrs, values.len())?;
        let mut buf: [RawBoolean; 64] = [0; 64];
        for (vr_chunk, out_chunk) in vrs.chunks(64).zip(values.chunks_mut(64)) {
            let raw = &mut buf[..vr_chunk.len()];
            let status = self.raw.get_boolean(vr_chunk, raw);
            if self.tracing() {
                self.trace(
                    format!(
                        "fmi2GetBoolean(vr={vr_chunk:?}, nvr={}, value={raw:?})",
                        vr_chunk.len()
                    ),
                    status,
                );
            }
            self.check("fmi2GetBoolean", status, self.time)?;
            for (out, r) in out_chunk.iter_mut().zip(raw.iter()) {
                *out = *r != 0;
            }
        }
        Ok(())
    }

    /// `fmi2SetBoolean`, converting `bool` to `fmi2Boolean`.
    pub fn set_boolean(&mut self, vrs: &[u32], values: &[bool]) -> Result<(), Fmi2Error> {
        self.check_set("fmi2SetBoolean", VariableType::Boolean, vrs, values.len())?;
        let mut buf: [RawBoolean; 64] = [0; 64];
        for (vr_chunk, in_chunk) in vrs.chunks(64).zip(values.chunks(64)) {
            let raw = &mut buf[..vr_chunk.len()];
            for (r, v) in raw.iter_mut().zip(in_chunk) {
                *r = RawBoolean::from(*v);
            }
            let status = self.raw.set_boolean(vr_chunk, raw);
            if self.tracing() {
                self.trace(
                    format!(
                        "fmi2SetBoolean(vr={vr_chunk:?}, nvr={}, value={raw:?})",
                        vr_chunk.len()
                    ),
                    status,
                );
            }
            self.check("fmi2SetBoolean", status, self.time)?;
        }
        Ok(())
    }

    /// `fmi2GetString` (copied into owned strings).
    pub fn get_string(&mut self, vrs: &[u32], values: &mut [String]) -> Result<(), Fmi2Error> {
        self.check_get("fmi2GetString", VariableType::String, vrs, values.len())?;
        let result = self.raw.get_string(vrs, values);
        if self.tracing() {
            let status = result.unwrap_or(Fmi2Status::Error);
            self.trace(
                format!(
                    "fmi2GetString(vr={vrs:?}, nvr={}, value={values:?})",
                    vrs.len()
                ),
                status,
            );
        }
        match result {
            Ok(status) => self.check("fmi2GetString", status, self.time),
            Err(i) => {
                log::error!(target: "fmi2", "fmi2GetString returned a NULL string for vr {}", vrs[i]);
                Err(Fmi2Error::CallFailed {
                    function: "fmi2GetString",
                    status: Fmi2Status::Error,
                    time: self.time,
                    messages: vec![format!("the FMU returned a NULL string for vr {}", vrs[i])],
                })
            }
        }
    }

    /// `fmi2SetString`.
    pub fn set_string(&mut self, vrs: &[u32], values: &[&str]) -> Result<(), Fmi2Error> {
        self.check_set("fmi2SetString", VariableType::String, vrs, values.len())?;
        let owned = values
            .iter()
            .map(|s| {
                CString::new(*s).map_err(|_| Fmi2Error::NulInString {
                    what: format!("string value {s:?}"),
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let status = self.raw.set_string(vrs, &owned);
        if self.tracing() {
            self.trace(
                format!(
                    "fmi2SetString(vr={vrs:?}, nvr={}, value={values:?})",
                    vrs.len()
                ),
                status,
            );
        }
        self.check("fmi2SetString", status, self.time)
    }

    // -- by name --------------------------------------------------------------

    /// The value reference of a variable (any type).
    pub fn value_reference(&self, name: &str) -> Result<u32, Fmi2Error> {
        let i = self.shared.variable_index(name)?;
        Ok(self.shared.md.model_variables[i].value_reference)
    }

    /// The variable of that name (with suggestions when unknown).
    pub fn variable(&self, name: &str) -> Result<&ScalarVariable, Fmi2Error> {
        let i = self.shared.variable_index(name)?;
        Ok(&self.shared.md.model_variables[i])
    }

    fn vr_of(&self, name: &str, family: VariableType) -> Result<u32, Fmi2Error> {
        let v = self.variable(name)?;
        let actual = v.variable_type();
        if actual.access_type() != family {
            return Err(Fmi2Error::TypeMismatch {
                name: name.to_string(),
                expected: family,
                actual,
            });
        }
        Ok(v.value_reference)
    }

    /// Reads one Real variable by name.
    pub fn get_real_by_name(&mut self, name: &str) -> Result<f64, Fmi2Error> {
        let vr = self.vr_of(name, VariableType::Real)?;
        let mut v = [0.0];
        self.get_real(&[vr], &mut v)?;
        Ok(v[0])
    }

    /// Sets one Real variable by name.
    pub fn set_real_by_name(&mut self, name: &str, value: f64) -> Result<(), Fmi2Error> {
        let vr = self.vr_of(name, VariableType::Real)?;
        self.set_real(&[vr], &[value])
    }

    /// Reads one Integer or Enumeration variable by name.
    pub fn get_integer_by_name(&mut self, name: &str) -> Result<i32, Fmi2Error> {
        let vr = self.vr_of(name, VariableType::Integer)?;
        let mut v = [0];
        self.get_integer(&[vr], &mut v)?;
        Ok(v[0])
    }

    /// Sets one Integer or Enumeration variable by name.
    pub fn set_integer_by_name(&mut self, name: &str, value: i32) -> Result<(), Fmi2Error> {
        let vr = self.vr_of(name, VariableType::Integer)?;
        self.set_integer(&[vr], &[value])
    }

    /// Reads one Boolean variable by name.
    pub fn get_boolean_by_name(&mut self, name: &str) -> Result<bool, Fmi2Error> {
        let vr = self.vr_of(name, VariableType::Boolean)?;
        let mut v = [false];
        self.get_boolean(&[vr], &mut v)?;
        Ok(v[0])
    }

    /// Sets one Boolean variable by name.
    pub fn set_boolean_by_name(&mut self, name: &str, value: bool) -> Result<(), Fmi2Error> {
        let vr = self.vr_of(name, VariableType::Boolean)?;
        self.set_boolean(&[vr], &[value])
    }

    /// Reads one String variable by name.
    pub fn get_string_by_name(&mut self, name: &str) -> Result<String, Fmi2Error> {
        let vr = self.vr_of(name, VariableType::String)?;
        let mut v = [String::new()];
        self.get_string(&[vr], &mut v)?;
        Ok(std::mem::take(&mut v[0]))
    }

    /// Sets one String variable by name.
    pub fn set_string_by_name(&mut self, name: &str, value: &str) -> Result<(), Fmi2Error> {
        let vr = self.vr_of(name, VariableType::String)?;
        self.set_string(&[vr], &[value])
    }
}
