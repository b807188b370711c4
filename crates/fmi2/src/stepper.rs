//! [`Stepper`]: the communication-step surface that every loop of tclrl
//! drives, whatever the interface behind it.
//!
//! A [`CoSimulationInstance`] is one (the FMU integrates itself in
//! `fmi2DoStep`); a Model Exchange instance becomes one through a driver
//! that owns an ODE solver (crate `me-driver`), which is why the trait is
//! here and the solver is not: this crate stays the faithful FMI layer.

use crate::error::{Fmi2Error, Phase};
use crate::ffi::Interface;
use crate::instance::{CoSimulationInstance, StepOutcome};
use crate::model_description::ModelDescription;
use crate::value::Value;

/// An FMU instance advanced by communication steps: values by value
/// reference, the life cycle up to initialisation, `step(t, h)`.
///
/// Times follow the co-simulation conventions: `setup_experiment` sets the
/// start, `step(t, h)` advances from `t` (the current time) to `t + h` or
/// ends with [`StepOutcome::Terminated`] when the model ends the run.
pub trait Stepper: Send {
    /// The interface the FMU is driven through.
    fn interface(&self) -> Interface;
    /// The FMU's model description.
    fn model_description(&self) -> &ModelDescription;
    /// The instance's life-cycle phase.
    fn phase(&self) -> Phase;
    /// The current communication time.
    fn time(&self) -> f64;
    /// `fmi2SetDebugLogging` (empty `categories`: all).
    fn set_debug_logging(&mut self, on: bool, categories: &[&str]) -> Result<(), Fmi2Error>;
    /// `fmi2SetupExperiment`.
    fn setup_experiment(
        &mut self,
        tolerance: Option<f64>,
        start_time: f64,
        stop_time: Option<f64>,
    ) -> Result<(), Fmi2Error>;
    /// `fmi2EnterInitializationMode`.
    fn enter_initialization_mode(&mut self) -> Result<(), Fmi2Error>;
    /// `fmi2ExitInitializationMode`, and whatever makes the instance ready
    /// for its first step.
    fn exit_initialization_mode(&mut self) -> Result<(), Fmi2Error>;
    /// One communication step from `current_time` to `current_time + step_size`.
    fn step(&mut self, current_time: f64, step_size: f64) -> Result<StepOutcome, Fmi2Error>;
    /// `fmi2Terminate`.
    fn terminate(&mut self) -> Result<(), Fmi2Error>;
    /// `fmi2Reset`: back to the freshly instantiated state.
    fn reset(&mut self) -> Result<(), Fmi2Error>;
    /// `fmi2GetReal`.
    fn get_real(&mut self, vrs: &[u32], values: &mut [f64]) -> Result<(), Fmi2Error>;
    /// `fmi2SetReal`.
    fn set_real(&mut self, vrs: &[u32], values: &[f64]) -> Result<(), Fmi2Error>;
    /// `fmi2GetInteger`.
    fn get_integer(&mut self, vrs: &[u32], values: &mut [i32]) -> Result<(), Fmi2Error>;
    /// `fmi2SetInteger`.
    fn set_integer(&mut self, vrs: &[u32], values: &[i32]) -> Result<(), Fmi2Error>;
    /// `fmi2GetBoolean`.
    fn get_boolean(&mut self, vrs: &[u32], values: &mut [bool]) -> Result<(), Fmi2Error>;
    /// `fmi2SetBoolean`.
    fn set_boolean(&mut self, vrs: &[u32], values: &[bool]) -> Result<(), Fmi2Error>;
    /// `fmi2GetString`.
    fn get_string(&mut self, vrs: &[u32], values: &mut [String]) -> Result<(), Fmi2Error>;
    /// `fmi2SetString`.
    fn set_string(&mut self, vrs: &[u32], values: &[&str]) -> Result<(), Fmi2Error>;
    /// Sets a variable by name to a typed value.
    fn set_value(&mut self, name: &str, value: &Value) -> Result<(), Fmi2Error>;
}

impl Stepper for CoSimulationInstance {
    fn interface(&self) -> Interface {
        Interface::CoSimulation
    }
    fn model_description(&self) -> &ModelDescription {
        CoSimulationInstance::model_description(self)
    }
    fn phase(&self) -> Phase {
        CoSimulationInstance::phase(self)
    }
    fn time(&self) -> f64 {
        CoSimulationInstance::time(self)
    }
    fn set_debug_logging(&mut self, on: bool, categories: &[&str]) -> Result<(), Fmi2Error> {
        CoSimulationInstance::set_debug_logging(self, on, categories)
    }
    fn setup_experiment(
        &mut self,
        tolerance: Option<f64>,
        start_time: f64,
        stop_time: Option<f64>,
    ) -> Result<(), Fmi2Error> {
        CoSimulationInstance::setup_experiment(self, tolerance, start_time, stop_time)
    }
    fn enter_initialization_mode(&mut self) -> Result<(), Fmi2Error> {
        CoSimulationInstance::enter_initialization_mode(self)
    }
    fn exit_initialization_mode(&mut self) -> Result<(), Fmi2Error> {
        CoSimulationInstance::exit_initialization_mode(self)
    }
    #[inline]
    fn step(&mut self, current_time: f64, step_size: f64) -> Result<StepOutcome, Fmi2Error> {
        CoSimulationInstance::step(self, current_time, step_size)
    }
    fn terminate(&mut self) -> Result<(), Fmi2Error> {
        CoSimulationInstance::terminate(self)
    }
    fn reset(&mut self) -> Result<(), Fmi2Error> {
        CoSimulationInstance::reset(self)
    }
    #[inline]
    fn get_real(&mut self, vrs: &[u32], values: &mut [f64]) -> Result<(), Fmi2Error> {
        CoSimulationInstance::get_real(self, vrs, values)
    }
    #[inline]
    fn set_real(&mut self, vrs: &[u32], values: &[f64]) -> Result<(), Fmi2Error> {
        CoSimulationInstance::set_real(self, vrs, values)
    }
    fn get_integer(&mut self, vrs: &[u32], values: &mut [i32]) -> Result<(), Fmi2Error> {
        CoSimulationInstance::get_integer(self, vrs, values)
    }
    fn set_integer(&mut self, vrs: &[u32], values: &[i32]) -> Result<(), Fmi2Error> {
        CoSimulationInstance::set_integer(self, vrs, values)
    }
    fn get_boolean(&mut self, vrs: &[u32], values: &mut [bool]) -> Result<(), Fmi2Error> {
        CoSimulationInstance::get_boolean(self, vrs, values)
    }
    fn set_boolean(&mut self, vrs: &[u32], values: &[bool]) -> Result<(), Fmi2Error> {
        CoSimulationInstance::set_boolean(self, vrs, values)
    }
    fn get_string(&mut self, vrs: &[u32], values: &mut [String]) -> Result<(), Fmi2Error> {
        CoSimulationInstance::get_string(self, vrs, values)
    }
    fn set_string(&mut self, vrs: &[u32], values: &[&str]) -> Result<(), Fmi2Error> {
        CoSimulationInstance::set_string(self, vrs, values)
    }
    fn set_value(&mut self, name: &str, value: &Value) -> Result<(), Fmi2Error> {
        CoSimulationInstance::set_value(self, name, value)
    }
}
