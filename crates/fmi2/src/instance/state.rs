//! FMU states (get, set, free, serialise) and derivatives.

use super::{CoSimulationInstance, Instance, InterfaceKind};
use crate::error::{Fmi2Error, Fmi2Status, Phase};
use crate::ffi::FmuState;
#[cfg(feature = "bench-internals")]
use crate::ffi::RawDirect;
use crate::model_description::VariableType;

impl<K: InterfaceKind> Instance<K> {
    // -- FMU state --------------------------------------------------------------

    fn require_state_support(&self) -> Result<(), Fmi2Error> {
        if self.shared.flags(K::INTERFACE).can_get_and_set_fmu_state {
            Ok(())
        } else {
            Err(Fmi2Error::CapabilityMissing {
                capability: "getting and setting the FMU state",
                flag: "canGetAndSetFMUstate",
            })
        }
    }

    /// `fmi2GetFMUstate`: a snapshot to restore later with
    /// [`Self::set_fmu_state`]. Requires `canGetAndSetFMUstate`.
    pub fn get_fmu_state(&mut self) -> Result<FmuState, Fmi2Error> {
        self.require_state_support()?;
        self.require_phase(
            "fmi2GetFMUstate",
            &[
                Phase::Instantiated,
                Phase::InitializationMode,
                Phase::StepMode,
                Phase::EventMode,
                Phase::ContinuousTimeMode,
                Phase::Terminated,
                Phase::Failed,
            ],
        )?;
        let (status, state) =
            self.raw
                .get_fmu_state(self.time)
                .ok_or(Fmi2Error::CapabilityMissing {
                    capability: "fmi2GetFMUstate",
                    flag: "canGetAndSetFMUstate",
                })?;
        if self.tracing() {
            self.trace("fmi2GetFMUstate(FMUstate=new)".to_string(), status);
        }
        self.check("fmi2GetFMUstate", status, self.time)?;
        state.ok_or_else(|| Fmi2Error::CallFailed {
            function: "fmi2GetFMUstate",
            status: Fmi2Status::Error,
            time: self.time,
            messages: vec!["the FMU returned a NULL state".into()],
        })
    }

    /// `fmi2SetFMUstate`: restores a snapshot of this instance (and the
    /// wrapper's time, for states taken with `get_fmu_state`).
    pub fn set_fmu_state(&mut self, state: &FmuState) -> Result<(), Fmi2Error> {
        self.require_state_support()?;
        if self.phase == Phase::Fatal {
            return Err(Fmi2Error::WrongPhase {
                operation: "fmi2SetFMUstate",
                phase: self.phase,
            });
        }
        if !self.raw.owns(state) {
            return Err(Fmi2Error::ForeignFmuState);
        }
        let status = self
            .raw
            .set_fmu_state(state)
            .ok_or(Fmi2Error::ForeignFmuState)?;
        if self.tracing() {
            self.trace("fmi2SetFMUstate(FMUstate)".to_string(), status);
        }
        self.check("fmi2SetFMUstate", status, self.time)?;
        if let Some(t) = state.time() {
            self.time = t;
        }
        Ok(())
    }

    /// `fmi2FreeFMUstate` now (dropping the state does the same later).
    pub fn free_fmu_state(&mut self, state: FmuState) -> Result<(), Fmi2Error> {
        self.require_state_support()?;
        if !self.raw.owns(&state) {
            return Err(Fmi2Error::ForeignFmuState);
        }
        let status = self
            .raw
            .free_fmu_state(state)
            .ok_or(Fmi2Error::ForeignFmuState)?;
        if self.tracing() {
            self.trace("fmi2FreeFMUstate(FMUstate)".to_string(), status);
        }
        self.check("fmi2FreeFMUstate", status, self.time)
    }

    fn require_serialize_support(&self) -> Result<(), Fmi2Error> {
        if self.shared.flags(K::INTERFACE).can_serialize_fmu_state {
            Ok(())
        } else {
            Err(Fmi2Error::CapabilityMissing {
                capability: "serialising the FMU state",
                flag: "canSerializeFMUstate",
            })
        }
    }

    /// `fmi2SerializedFMUstateSize` + `fmi2SerializeFMUstate`.
    pub fn serialize_fmu_state(&mut self, state: &FmuState) -> Result<Vec<u8>, Fmi2Error> {
        self.require_serialize_support()?;
        if !self.raw.owns(state) {
            return Err(Fmi2Error::ForeignFmuState);
        }
        let (status, bytes) = self
            .raw
            .serialize_fmu_state(state)
            .ok_or(Fmi2Error::ForeignFmuState)?;
        if self.tracing() {
            self.trace(
                format!("fmi2SerializeFMUstate(size={})", bytes.len()),
                status,
            );
        }
        self.check("fmi2SerializeFMUstate", status, self.time)?;
        Ok(bytes)
    }

    /// `fmi2DeSerializeFMUstate` into a new state of this instance. The
    /// bytes carry no wrapper time: `set_fmu_state` of such a state keeps
    /// [`Self::time`] unchanged.
    pub fn deserialize_fmu_state(&mut self, bytes: &[u8]) -> Result<FmuState, Fmi2Error> {
        self.require_serialize_support()?;
        let (status, state) =
            self.raw
                .deserialize_fmu_state(bytes)
                .ok_or(Fmi2Error::CapabilityMissing {
                    capability: "fmi2DeSerializeFMUstate",
                    flag: "canSerializeFMUstate",
                })?;
        if self.tracing() {
            self.trace(
                format!("fmi2DeSerializeFMUstate(size={})", bytes.len()),
                status,
            );
        }
        self.check("fmi2DeSerializeFMUstate", status, self.time)?;
        state.ok_or_else(|| Fmi2Error::CallFailed {
            function: "fmi2DeSerializeFMUstate",
            status: Fmi2Status::Error,
            time: self.time,
            messages: vec!["the FMU returned a NULL state".into()],
        })
    }

    // -- derivatives --------------------------------------------------------------

    /// `fmi2GetDirectionalDerivative`: `dv_unknown = J * dv_known`.
    /// Requires `providesDirectionalDerivative`.
    pub fn get_directional_derivative(
        &mut self,
        unknowns: &[u32],
        knowns: &[u32],
        dv_known: &[f64],
        dv_unknown: &mut [f64],
    ) -> Result<(), Fmi2Error> {
        if !self
            .shared
            .flags(K::INTERFACE)
            .provides_directional_derivative
        {
            return Err(Fmi2Error::CapabilityMissing {
                capability: "directional derivatives",
                flag: "providesDirectionalDerivative",
            });
        }
        self.check_get(
            "fmi2GetDirectionalDerivative",
            VariableType::Real,
            unknowns,
            dv_unknown.len(),
        )?;
        self.check_get(
            "fmi2GetDirectionalDerivative",
            VariableType::Real,
            knowns,
            dv_known.len(),
        )?;
        let status = self
            .raw
            .get_directional_derivative(unknowns, knowns, dv_known, dv_unknown)
            .ok_or(Fmi2Error::CapabilityMissing {
                capability: "fmi2GetDirectionalDerivative",
                flag: "providesDirectionalDerivative",
            })?;
        if self.tracing() {
            self.trace(format!("fmi2GetDirectionalDerivative(vUnknown_ref={unknowns:?}, vKnown_ref={knowns:?}, dvKnown={dv_known:?}, dvUnknown={dv_unknown:?})"), status);
        }
        self.check("fmi2GetDirectionalDerivative", status, self.time)
    }
}

impl CoSimulationInstance {
    /// `fmi2SetRealInputDerivatives` (for `canInterpolateInputs` FMUs).
    pub fn set_real_input_derivatives(
        &mut self,
        vrs: &[u32],
        orders: &[i32],
        values: &[f64],
    ) -> Result<(), Fmi2Error> {
        if orders.len() != vrs.len() {
            return Err(Fmi2Error::LengthMismatch {
                operation: "fmi2SetRealInputDerivatives",
                vrs: vrs.len(),
                values: orders.len(),
            });
        }
        self.check_set(
            "fmi2SetRealInputDerivatives",
            VariableType::Real,
            vrs,
            values.len(),
        )?;
        let status = self.raw.set_real_input_derivatives(vrs, orders, values);
        if self.tracing() {
            self.trace(
                format!(
                    "fmi2SetRealInputDerivatives(vr={vrs:?}, order={orders:?}, value={values:?})"
                ),
                status,
            );
        }
        self.check("fmi2SetRealInputDerivatives", status, self.time)
    }

    /// `fmi2GetRealOutputDerivatives` (up to `maxOutputDerivativeOrder`).
    pub fn get_real_output_derivatives(
        &mut self,
        vrs: &[u32],
        orders: &[i32],
        values: &mut [f64],
    ) -> Result<(), Fmi2Error> {
        if orders.len() != vrs.len() {
            return Err(Fmi2Error::LengthMismatch {
                operation: "fmi2GetRealOutputDerivatives",
                vrs: vrs.len(),
                values: orders.len(),
            });
        }
        self.check_get(
            "fmi2GetRealOutputDerivatives",
            VariableType::Real,
            vrs,
            values.len(),
        )?;
        let status = self.raw.get_real_output_derivatives(vrs, orders, values);
        if self.tracing() {
            self.trace(
                format!(
                    "fmi2GetRealOutputDerivatives(vr={vrs:?}, order={orders:?}, value={values:?})"
                ),
                status,
            );
        }
        self.check("fmi2GetRealOutputDerivatives", status, self.time)
    }

    /// Benchmark baseline: a handle that calls `fmi2DoStep` and
    /// `fmi2GetReal` of `vr` through the raw function pointers, bypassing
    /// every wrapper check (status, phase, time). Not part of the API: it
    /// exists only with the `bench-internals` feature.
    #[cfg(feature = "bench-internals")]
    #[doc(hidden)]
    pub fn raw_direct(&mut self, vr: u32) -> Result<RawDirect<'_>, Fmi2Error> {
        self.check_get("fmi2GetReal", VariableType::Real, &[vr], 1)?;
        if self.phase != Phase::StepMode {
            return Err(Fmi2Error::WrongPhase {
                operation: "fmi2DoStep",
                phase: self.phase,
            });
        }
        Ok(self.raw.raw_direct(vr))
    }
}
