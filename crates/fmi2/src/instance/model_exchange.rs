//! The model-exchange calls (FMI 2.0 section 3.2): the importer owns the
//! integration, so the instance exposes the continuous states, their
//! derivatives and the event indicators, and the event-mode calls.
//!
//! Phases (section 3.2.3): `fmi2ExitInitializationMode` leads to
//! [`Phase::EventMode`]; `fmi2EnterContinuousTimeMode` to
//! [`Phase::ContinuousTimeMode`], where time and states are set and
//! derivatives and event indicators read; `fmi2EnterEventMode` back to
//! event mode. A driver that turns this into communication steps lives
//! outside this crate (it needs an ODE solver).

use super::{fmi_bool, Instance, InterfaceKind};
use crate::error::{Fmi2Error, Phase};
use crate::ffi::{EventInfo, Interface};

/// Marker and per-instance data of the model-exchange interface
/// ([`ModelExchangeInstance`]).
#[derive(Debug)]
pub struct ModelExchange {
    /// `ModelStructure/Derivatives`: the number of continuous states.
    n_states: usize,
    /// `numberOfEventIndicators`.
    n_indicators: usize,
}

impl super::sealed::Sealed for ModelExchange {
    fn new_kind(md: &crate::ModelDescription, _tracing: bool) -> Self {
        ModelExchange {
            n_states: md.model_structure.derivatives.len(),
            n_indicators: md.number_of_event_indicators as usize,
        }
    }
}

impl InterfaceKind for ModelExchange {
    const INTERFACE: Interface = Interface::ModelExchange;
    const TYPE_NAME: &'static str = "ModelExchangeInstance";
    const RUNNING: &'static [Phase] = &[Phase::EventMode, Phase::ContinuousTimeMode];
}

/// A model-exchange instance of an FMU (`fmi2Component` of type
/// `fmi2ModelExchange`): the caller integrates `der(x) = f(t, x, u)`
/// between events.
pub type ModelExchangeInstance = Instance<ModelExchange>;

/// What `fmi2CompletedIntegratorStep` reported.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CompletedStep {
    /// A step event: enter event mode now (`enterEventMode`).
    pub enter_event_mode: bool,
    /// The model asks to end the simulation (`terminateSimulation`).
    pub terminate_simulation: bool,
}

/// Phases in which the state arrays can be read.
const ARRAYS_READABLE: &[Phase] = &[
    Phase::InitializationMode,
    Phase::EventMode,
    Phase::ContinuousTimeMode,
    Phase::Terminated,
    Phase::Failed,
];

impl ModelExchangeInstance {
    /// The number of continuous states (`ModelStructure/Derivatives`).
    pub fn number_of_continuous_states(&self) -> usize {
        self.kind.n_states
    }

    /// `numberOfEventIndicators`.
    pub fn number_of_event_indicators(&self) -> usize {
        self.kind.n_indicators
    }

    /// Whether the FMU needs `fmi2CompletedIntegratorStep` after each
    /// integrator step (`completedIntegratorStepNotNeeded = false`).
    pub fn completed_integrator_step_needed(&self) -> bool {
        !self
            .shared
            .md
            .model_exchange
            .as_ref()
            .is_some_and(|m| m.completed_integrator_step_not_needed)
    }

    fn check_length(
        &self,
        operation: &'static str,
        what: &'static str,
        expected: usize,
        got: usize,
    ) -> Result<(), Fmi2Error> {
        if expected == got {
            Ok(())
        } else {
            Err(Fmi2Error::WrongArrayLength {
                operation,
                what,
                expected,
                got,
            })
        }
    }

    /// `fmi2ExitInitializationMode`: the instance is then in event mode;
    /// call [`Self::new_discrete_states`] until no further iteration is
    /// needed, then [`Self::enter_continuous_time_mode`].
    pub fn exit_initialization_mode(&mut self) -> Result<(), Fmi2Error> {
        self.require_phase("fmi2ExitInitializationMode", &[Phase::InitializationMode])?;
        let status = self.raw.exit_initialization_mode();
        if self.tracing() {
            self.trace("fmi2ExitInitializationMode()".into(), status);
        }
        self.check("fmi2ExitInitializationMode", status, self.time)?;
        self.phase = Phase::EventMode;
        Ok(())
    }

    /// `fmi2NewDiscreteStates`: one event iteration (event mode only).
    pub fn new_discrete_states(&mut self) -> Result<EventInfo, Fmi2Error> {
        self.require_phase("fmi2NewDiscreteStates", &[Phase::EventMode])?;
        let (status, info) = self.raw.new_discrete_states();
        if self.tracing() {
            self.trace(
                format!(
                    "fmi2NewDiscreteStates(newDiscreteStatesNeeded={}, terminateSimulation={}, \
                     nominalsOfContinuousStatesChanged={}, valuesOfContinuousStatesChanged={}, \
                     nextEventTimeDefined={}, nextEventTime={})",
                    fmi_bool(info.new_discrete_states_needed),
                    fmi_bool(info.terminate_simulation),
                    fmi_bool(info.nominals_of_continuous_states_changed),
                    fmi_bool(info.values_of_continuous_states_changed),
                    fmi_bool(info.next_event_time.is_some()),
                    info.next_event_time.unwrap_or(0.0)
                ),
                status,
            );
        }
        self.check("fmi2NewDiscreteStates", status, self.time)?;
        Ok(info)
    }

    /// `fmi2EnterContinuousTimeMode` (from event mode).
    pub fn enter_continuous_time_mode(&mut self) -> Result<(), Fmi2Error> {
        self.require_phase("fmi2EnterContinuousTimeMode", &[Phase::EventMode])?;
        let status = self.raw.enter_continuous_time_mode();
        if self.tracing() {
            self.trace("fmi2EnterContinuousTimeMode()".into(), status);
        }
        self.check("fmi2EnterContinuousTimeMode", status, self.time)?;
        self.phase = Phase::ContinuousTimeMode;
        Ok(())
    }

    /// `fmi2EnterEventMode` (from continuous-time mode): at a state, time
    /// or step event, or to change discrete inputs and tunable parameters.
    pub fn enter_event_mode(&mut self) -> Result<(), Fmi2Error> {
        self.require_phase("fmi2EnterEventMode", &[Phase::ContinuousTimeMode])?;
        let status = self.raw.enter_event_mode();
        if self.tracing() {
            self.trace("fmi2EnterEventMode()".into(), status);
        }
        self.check("fmi2EnterEventMode", status, self.time)?;
        self.phase = Phase::EventMode;
        Ok(())
    }

    /// `fmi2CompletedIntegratorStep(noSetFMUStatePriorToCurrentPoint)`,
    /// after an accepted integrator step (continuous-time mode).
    pub fn completed_integrator_step(
        &mut self,
        no_set_fmu_state_prior: bool,
    ) -> Result<CompletedStep, Fmi2Error> {
        self.require_phase("fmi2CompletedIntegratorStep", &[Phase::ContinuousTimeMode])?;
        let (status, enter_event_mode, terminate_simulation) =
            self.raw.completed_integrator_step(no_set_fmu_state_prior);
        if self.tracing() {
            self.trace(
                format!(
                    "fmi2CompletedIntegratorStep(noSetFMUStatePriorToCurrentPoint={}, \
                     enterEventMode={}, terminateSimulation={})",
                    fmi_bool(no_set_fmu_state_prior),
                    fmi_bool(enter_event_mode),
                    fmi_bool(terminate_simulation)
                ),
                status,
            );
        }
        self.check("fmi2CompletedIntegratorStep", status, self.time)?;
        Ok(CompletedStep {
            enter_event_mode,
            terminate_simulation,
        })
    }

    /// `fmi2SetTime` (event or continuous-time mode); [`Self::time`] follows.
    #[inline]
    pub fn set_time(&mut self, time: f64) -> Result<(), Fmi2Error> {
        if !matches!(self.phase, Phase::EventMode | Phase::ContinuousTimeMode) {
            return Err(Fmi2Error::WrongPhase {
                operation: "fmi2SetTime",
                phase: self.phase,
            });
        }
        let status = self.raw.set_time(time);
        if self.tracing() {
            self.trace(format!("fmi2SetTime(time={time})"), status);
        }
        self.check("fmi2SetTime", status, time)?;
        self.time = time;
        Ok(())
    }

    /// `fmi2SetContinuousStates` (continuous-time mode; one value per state).
    #[inline]
    pub fn set_continuous_states(&mut self, x: &[f64]) -> Result<(), Fmi2Error> {
        self.require_phase("fmi2SetContinuousStates", &[Phase::ContinuousTimeMode])?;
        self.check_length(
            "fmi2SetContinuousStates",
            "continuous states",
            self.kind.n_states,
            x.len(),
        )?;
        let status = self.raw.set_continuous_states(x);
        if self.tracing() {
            self.trace(
                format!("fmi2SetContinuousStates(x={x:?}, nx={})", x.len()),
                status,
            );
        }
        self.check("fmi2SetContinuousStates", status, self.time)
    }

    /// `fmi2GetContinuousStates`.
    pub fn get_continuous_states(&mut self, x: &mut [f64]) -> Result<(), Fmi2Error> {
        self.require_phase("fmi2GetContinuousStates", ARRAYS_READABLE)?;
        self.check_length(
            "fmi2GetContinuousStates",
            "continuous states",
            self.kind.n_states,
            x.len(),
        )?;
        let status = self.raw.get_continuous_states(x);
        if self.tracing() {
            self.trace(
                format!("fmi2GetContinuousStates(x={x:?}, nx={})", x.len()),
                status,
            );
        }
        self.check("fmi2GetContinuousStates", status, self.time)
    }

    /// `fmi2GetDerivatives`: `der(x)` at the current time, states and inputs.
    #[inline]
    pub fn get_derivatives(&mut self, dx: &mut [f64]) -> Result<(), Fmi2Error> {
        self.require_phase("fmi2GetDerivatives", ARRAYS_READABLE)?;
        self.check_length(
            "fmi2GetDerivatives",
            "continuous states",
            self.kind.n_states,
            dx.len(),
        )?;
        let status = self.raw.get_derivatives(dx);
        if self.tracing() {
            self.trace(
                format!("fmi2GetDerivatives(derivatives={dx:?}, nx={})", dx.len()),
                status,
            );
        }
        self.check("fmi2GetDerivatives", status, self.time)
    }

    /// `fmi2GetEventIndicators`: a sign change between two integrator
    /// steps is a state event.
    #[inline]
    pub fn get_event_indicators(&mut self, z: &mut [f64]) -> Result<(), Fmi2Error> {
        self.require_phase("fmi2GetEventIndicators", ARRAYS_READABLE)?;
        self.check_length(
            "fmi2GetEventIndicators",
            "event indicators",
            self.kind.n_indicators,
            z.len(),
        )?;
        let status = self.raw.get_event_indicators(z);
        if self.tracing() {
            self.trace(
                format!(
                    "fmi2GetEventIndicators(eventIndicators={z:?}, ni={})",
                    z.len()
                ),
                status,
            );
        }
        self.check("fmi2GetEventIndicators", status, self.time)
    }

    /// `fmi2GetNominalsOfContinuousStates` (for the integrator's absolute
    /// tolerances).
    pub fn get_nominals_of_continuous_states(
        &mut self,
        nominals: &mut [f64],
    ) -> Result<(), Fmi2Error> {
        let mut phases = vec![Phase::Instantiated];
        phases.extend_from_slice(ARRAYS_READABLE);
        self.require_phase("fmi2GetNominalsOfContinuousStates", &phases)?;
        self.check_length(
            "fmi2GetNominalsOfContinuousStates",
            "continuous states",
            self.kind.n_states,
            nominals.len(),
        )?;
        let status = self.raw.get_nominals_of_continuous_states(nominals);
        if self.tracing() {
            self.trace(
                format!(
                    "fmi2GetNominalsOfContinuousStates(x_nominal={nominals:?}, nx={})",
                    nominals.len()
                ),
                status,
            );
        }
        self.check("fmi2GetNominalsOfContinuousStates", status, self.time)
    }
}
