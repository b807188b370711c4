//! [`AnyInstance`]: either interface behind one stepping surface, chosen
//! per FMU (`--interface me|cs`; Co-Simulation by default when the FMU has
//! both, Model Exchange when it has only that).

use fmi2::{
    CoSimulationInstance, Fmi2Error, Fmu, FmuState, InstanceOptions, Interface, ModelDescription,
    Phase, StepOutcome, Stepper, Value,
};

use crate::{DriverOptions, DriverState, ModelExchangeDriver};

/// A Co-Simulation instance or a driven Model Exchange instance.
#[derive(Debug)]
// Neither is boxed: the Co-Simulation step is the hot path of every
// experiment and should not pay an indirection.
#[allow(clippy::large_enum_variant)]
pub enum AnyInstance {
    /// The FMU integrates itself (`fmi2DoStep`).
    CoSimulation(CoSimulationInstance),
    /// Our integrator drives the FMU's equations.
    ModelExchange(ModelExchangeDriver),
}

/// A saved state of an [`AnyInstance`] ([`AnyInstance::get_state`]).
#[derive(Debug)]
pub enum AnyState {
    /// `fmi2GetFMUstate` of a Co-Simulation instance.
    CoSimulation(FmuState),
    /// The FMU's state and the driver's bookkeeping.
    ModelExchange(DriverState),
}

impl AnyInstance {
    /// Instantiates `fmu` for `interface` (default:
    /// [`fmi2::default_interface`]).
    pub fn instantiate(
        fmu: &Fmu,
        interface: Option<Interface>,
        instance_name: &str,
        instance_options: InstanceOptions,
        driver_options: DriverOptions,
    ) -> Result<AnyInstance, Fmi2Error> {
        let md = fmu.model_description();
        let interface = match interface {
            Some(i) => i,
            None => fmi2::default_interface(md).ok_or(Fmi2Error::NoInterface)?,
        };
        Ok(match interface {
            Interface::CoSimulation => {
                AnyInstance::CoSimulation(fmu.instantiate_with(instance_name, instance_options)?)
            }
            Interface::ModelExchange => {
                AnyInstance::ModelExchange(ModelExchangeDriver::instantiate(
                    fmu,
                    instance_name,
                    instance_options,
                    driver_options,
                )?)
            }
        })
    }

    fn stepper(&self) -> &dyn Stepper {
        match self {
            AnyInstance::CoSimulation(i) => i,
            AnyInstance::ModelExchange(d) => d,
        }
    }

    fn stepper_mut(&mut self) -> &mut dyn Stepper {
        match self {
            AnyInstance::CoSimulation(i) => i,
            AnyInstance::ModelExchange(d) => d,
        }
    }

    /// Whether the FMU declares `canGetAndSetFMUstate` for this interface.
    pub fn can_get_and_set_state(&self) -> bool {
        let md = self.stepper().model_description();
        match self {
            AnyInstance::CoSimulation(_) => md
                .co_simulation
                .as_ref()
                .is_some_and(|c| c.can_get_and_set_fmu_state),
            AnyInstance::ModelExchange(_) => md
                .model_exchange
                .as_ref()
                .is_some_and(|m| m.can_get_and_set_fmu_state),
        }
    }

    /// Saves the instance's state (`fmi2GetFMUstate`, and for Model
    /// Exchange the driver's time and events).
    pub fn get_state(&mut self) -> Result<AnyState, Fmi2Error> {
        Ok(match self {
            AnyInstance::CoSimulation(i) => AnyState::CoSimulation(i.get_fmu_state()?),
            AnyInstance::ModelExchange(d) => AnyState::ModelExchange(d.get_state()?),
        })
    }

    /// Restores a state saved by this instance.
    pub fn set_state(&mut self, state: &AnyState) -> Result<(), Fmi2Error> {
        match (self, state) {
            (AnyInstance::CoSimulation(i), AnyState::CoSimulation(s)) => i.set_fmu_state(s),
            (AnyInstance::ModelExchange(d), AnyState::ModelExchange(s)) => d.set_state(s),
            _ => Err(Fmi2Error::ForeignFmuState),
        }
    }

    /// Frees a saved state now.
    pub fn free_state(&mut self, state: AnyState) -> Result<(), Fmi2Error> {
        match (self, state) {
            (AnyInstance::CoSimulation(i), AnyState::CoSimulation(s)) => i.free_fmu_state(s),
            (AnyInstance::ModelExchange(d), AnyState::ModelExchange(s)) => d.free_state(s),
            _ => Err(Fmi2Error::ForeignFmuState),
        }
    }
}

impl Stepper for AnyInstance {
    fn interface(&self) -> Interface {
        self.stepper().interface()
    }
    fn model_description(&self) -> &ModelDescription {
        self.stepper().model_description()
    }
    fn phase(&self) -> Phase {
        self.stepper().phase()
    }
    fn time(&self) -> f64 {
        self.stepper().time()
    }
    fn set_debug_logging(&mut self, on: bool, categories: &[&str]) -> Result<(), Fmi2Error> {
        self.stepper_mut().set_debug_logging(on, categories)
    }
    fn setup_experiment(
        &mut self,
        tolerance: Option<f64>,
        start_time: f64,
        stop_time: Option<f64>,
    ) -> Result<(), Fmi2Error> {
        self.stepper_mut()
            .setup_experiment(tolerance, start_time, stop_time)
    }
    fn enter_initialization_mode(&mut self) -> Result<(), Fmi2Error> {
        self.stepper_mut().enter_initialization_mode()
    }
    fn exit_initialization_mode(&mut self) -> Result<(), Fmi2Error> {
        self.stepper_mut().exit_initialization_mode()
    }
    #[inline]
    fn step(&mut self, current_time: f64, step_size: f64) -> Result<StepOutcome, Fmi2Error> {
        match self {
            AnyInstance::CoSimulation(i) => i.step(current_time, step_size),
            AnyInstance::ModelExchange(d) => d.step(current_time, step_size),
        }
    }
    fn terminate(&mut self) -> Result<(), Fmi2Error> {
        self.stepper_mut().terminate()
    }
    fn reset(&mut self) -> Result<(), Fmi2Error> {
        self.stepper_mut().reset()
    }
    #[inline]
    fn get_real(&mut self, vrs: &[u32], values: &mut [f64]) -> Result<(), Fmi2Error> {
        match self {
            AnyInstance::CoSimulation(i) => i.get_real(vrs, values),
            AnyInstance::ModelExchange(d) => d.get_real(vrs, values),
        }
    }
    #[inline]
    fn set_real(&mut self, vrs: &[u32], values: &[f64]) -> Result<(), Fmi2Error> {
        match self {
            AnyInstance::CoSimulation(i) => i.set_real(vrs, values),
            AnyInstance::ModelExchange(d) => d.set_real(vrs, values),
        }
    }
    fn get_integer(&mut self, vrs: &[u32], values: &mut [i32]) -> Result<(), Fmi2Error> {
        self.stepper_mut().get_integer(vrs, values)
    }
    fn set_integer(&mut self, vrs: &[u32], values: &[i32]) -> Result<(), Fmi2Error> {
        self.stepper_mut().set_integer(vrs, values)
    }
    fn get_boolean(&mut self, vrs: &[u32], values: &mut [bool]) -> Result<(), Fmi2Error> {
        self.stepper_mut().get_boolean(vrs, values)
    }
    fn set_boolean(&mut self, vrs: &[u32], values: &[bool]) -> Result<(), Fmi2Error> {
        self.stepper_mut().set_boolean(vrs, values)
    }
    fn get_string(&mut self, vrs: &[u32], values: &mut [String]) -> Result<(), Fmi2Error> {
        self.stepper_mut().get_string(vrs, values)
    }
    fn set_string(&mut self, vrs: &[u32], values: &[&str]) -> Result<(), Fmi2Error> {
        self.stepper_mut().set_string(vrs, values)
    }
    fn set_value(&mut self, name: &str, value: &Value) -> Result<(), Fmi2Error> {
        self.stepper_mut().set_value(name, value)
    }
}
