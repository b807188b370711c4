//! [`simulator::Simulator`] over any FMI 2.0 FMU, through the `fmi2`
//! importer: the variables are the model description's, looked up by name
//! once and driven by value reference. Either interface: a Co-Simulation
//! instance, or a Model Exchange instance stepped by `me-driver`'s
//! integrator ([`FmuSimulator::with_interface`]); the environment sees no
//! difference.

use std::sync::Arc;

use fmi2::{Fmi2Error, Interface, Stepper, VariableType};
use me_driver::{AnyInstance, AnyState, DriverOptions};
use simulator::{
    Capabilities, Causality, SimError, Simulator, StepOutcome, VarId, VarType, Variability,
    Variable, VariableTable,
};

/// Instance name given to `fmi2Instantiate`.
const INSTANCE_NAME: &str = "tclrl";

#[derive(Debug, Clone, Copy, PartialEq)]
enum Family {
    Real,
    Integer,
    Boolean,
    String,
}

/// Told about every FMI call an [`FmuSimulator`] is about to make: the
/// function's name and the communication time. An isolation worker keeps
/// the last one where it survives a crash of the FMU (its "black box").
pub type CallHook = Box<dyn FnMut(&'static str, f64) + Send>;

/// What an [`FmuSimulator`] does besides driving the FMU.
#[derive(Default)]
pub struct SimulatorHooks {
    /// Called before every FMI call.
    pub call: Option<CallHook>,
    /// Every message the FMU logs, as it logs it (besides the `log` crate
    /// and the error reports).
    pub messages: Option<fmi2::MessageHandler>,
}

/// Any FMU as a [`Simulator`].
pub struct FmuSimulator {
    fmu: Arc<fmi2::Fmu>,
    hook: Option<CallHook>,
    messages: Option<fmi2::MessageHandler>,
    interface: Interface,
    driver: DriverOptions,
    instance: Option<AnyInstance>,
    vars: VariableTable,
    /// (family, value reference) of every variable, by [`VarId`].
    refs: Vec<(Family, u32)>,
    caps: Capabilities,
    snapshot: Option<AnyState>,
    time: f64,
    /// Communication points of a run of equal steps are `grid_start + n * grid_step`
    /// (as fmpy computes them), not a running sum that drifts.
    grid_start: f64,
    grid_step: f64,
    grid_n: u64,
    initialized: bool,
    /// Reused by [`Simulator::get`] for one `fmi2GetReal` over all ids.
    scratch_vrs: Vec<u32>,
}

fn fmi_err(time: f64, e: Fmi2Error) -> SimError {
    SimError::Simulation {
        time,
        message: error_text::chain(&e),
        source: Some(Box::new(e)),
    }
}

fn causality(c: fmi2::Causality) -> Causality {
    match c {
        fmi2::Causality::Parameter => Causality::Parameter,
        fmi2::Causality::CalculatedParameter => Causality::CalculatedParameter,
        fmi2::Causality::Input => Causality::Input,
        fmi2::Causality::Output => Causality::Output,
        fmi2::Causality::Local => Causality::Local,
        fmi2::Causality::Independent => Causality::Independent,
    }
}

fn variability(v: fmi2::Variability) -> Variability {
    match v {
        fmi2::Variability::Constant => Variability::Constant,
        fmi2::Variability::Fixed => Variability::Fixed,
        fmi2::Variability::Tunable => Variability::Tunable,
        fmi2::Variability::Discrete => Variability::Discrete,
        fmi2::Variability::Continuous => Variability::Continuous,
    }
}

/// The model description's variables as the simulator interface sees them.
pub fn variable_table(md: &fmi2::ModelDescription) -> VariableTable {
    VariableTable::new(
        md.model_variables
            .iter()
            .map(|v| {
                let (var_type, start) = match &v.kind {
                    fmi2::VariableKind::Real(r) => (VarType::Real, r.start),
                    fmi2::VariableKind::Integer(i) => (VarType::Integer, i.start.map(f64::from)),
                    fmi2::VariableKind::Enumeration(e) => {
                        (VarType::Integer, e.start.map(f64::from))
                    }
                    fmi2::VariableKind::Boolean(b) => {
                        (VarType::Boolean, b.start.map(|x| f64::from(u8::from(x))))
                    }
                    fmi2::VariableKind::String(_) => (VarType::String, None),
                };
                Variable {
                    name: v.name.clone(),
                    causality: causality(v.causality),
                    variability: variability(v.variability),
                    var_type,
                    start,
                    description: v.description.clone(),
                }
            })
            .collect(),
    )
}

/// What the FMU declares about resetting and instantiation (for its
/// default interface: Co-Simulation when it has it).
pub fn capabilities(md: &fmi2::ModelDescription) -> Capabilities {
    capabilities_of(
        md,
        fmi2::default_interface(md).unwrap_or(Interface::CoSimulation),
    )
}

/// What the FMU declares about resetting and instantiation for `interface`
/// (the two elements carry their own flags).
pub fn capabilities_of(md: &fmi2::ModelDescription, interface: Interface) -> Capabilities {
    let (state, once) = match interface {
        Interface::CoSimulation => md.co_simulation.as_ref().map_or((false, false), |c| {
            (
                c.can_get_and_set_fmu_state,
                c.can_be_instantiated_only_once_per_process,
            )
        }),
        Interface::ModelExchange => md.model_exchange.as_ref().map_or((false, false), |m| {
            (
                m.can_get_and_set_fmu_state,
                m.can_be_instantiated_only_once_per_process,
            )
        }),
    };
    Capabilities {
        snapshot: state,
        // fmi2Reset is mandatory in FMI 2.0.
        reset: true,
        one_instance_per_process: once,
    }
}

/// An instance of `fmu` for `interface`.
fn instantiate(
    fmu: &fmi2::Fmu,
    interface: Interface,
    driver: &DriverOptions,
    messages: Option<fmi2::MessageHandler>,
) -> Result<AnyInstance, SimError> {
    AnyInstance::instantiate(
        fmu,
        Some(interface),
        INSTANCE_NAME,
        fmi2::InstanceOptions {
            message_handler: messages,
            ..fmi2::InstanceOptions::default()
        },
        driver.clone(),
    )
    .map_err(|e| fmi_err(0.0, e))
}

impl FmuSimulator {
    /// The next step starts a new run of communication points at `self.time`.
    fn restart_grid(&mut self) {
        (self.grid_start, self.grid_step, self.grid_n) = (self.time, f64::NAN, 0);
    }

    /// Instantiate `fmu` (not yet initialised) through its default
    /// interface: Co-Simulation when it has it, else Model Exchange.
    pub fn new(fmu: Arc<fmi2::Fmu>) -> Result<Self, SimError> {
        Self::with_interface(fmu, None, DriverOptions::default())
    }

    /// Tell the hook about the FMI call about to be made.
    #[inline]
    fn enter(&mut self, call: &'static str) {
        if let Some(h) = self.hook.as_mut() {
            h(call, self.time);
        }
    }

    /// A new instance of the FMU through this simulator's interface.
    fn instantiate(&mut self) -> Result<AnyInstance, SimError> {
        self.enter("fmi2Instantiate");
        instantiate(
            &self.fmu,
            self.interface,
            &self.driver,
            self.messages.clone(),
        )
    }

    /// Instantiate `fmu` with `hooks` (not yet initialised) through its
    /// default interface.
    pub fn with_hooks(fmu: Arc<fmi2::Fmu>, hooks: SimulatorHooks) -> Result<Self, SimError> {
        Self::with_interface_and_hooks(fmu, None, DriverOptions::default(), hooks)
    }

    /// Instantiate `fmu` through `interface` (`None`: the default one);
    /// `driver` says how a Model Exchange instance is integrated (without a
    /// relative tolerance: the FMU's `DefaultExperiment` tolerance, as
    /// `tclrl fmu simulate` does, else the driver's default).
    pub fn with_interface(
        fmu: Arc<fmi2::Fmu>,
        interface: Option<Interface>,
        driver: DriverOptions,
    ) -> Result<Self, SimError> {
        Self::with_interface_and_hooks(fmu, interface, driver, SimulatorHooks::default())
    }

    /// [`Self::with_interface`] with `hooks`.
    pub fn with_interface_and_hooks(
        fmu: Arc<fmi2::Fmu>,
        interface: Option<Interface>,
        mut driver: DriverOptions,
        hooks: SimulatorHooks,
    ) -> Result<Self, SimError> {
        let md = fmu.model_description();
        let interface = match interface {
            Some(i) => i,
            None => {
                fmi2::default_interface(md).ok_or_else(|| fmi_err(0.0, Fmi2Error::NoInterface))?
            }
        };
        if driver.relative_tolerance.is_none() {
            driver.relative_tolerance = md
                .default_experiment
                .and_then(|d| d.tolerance)
                .filter(|t| t.is_finite() && *t > 0.0);
        }
        let vars = variable_table(md);
        let caps = capabilities_of(md, interface);
        let refs = md
            .model_variables
            .iter()
            .map(|v| {
                let f = match v.variable_type() {
                    VariableType::Real => Family::Real,
                    VariableType::Integer | VariableType::Enumeration => Family::Integer,
                    VariableType::Boolean => Family::Boolean,
                    VariableType::String => Family::String,
                };
                (f, v.value_reference)
            })
            .collect();
        let mut sim = FmuSimulator {
            fmu,
            hook: hooks.call,
            messages: hooks.messages,
            interface,
            driver,
            instance: None,
            vars,
            refs,
            caps,
            snapshot: None,
            time: 0.0,
            grid_start: 0.0,
            grid_step: f64::NAN,
            grid_n: 0,
            initialized: false,
            scratch_vrs: Vec::new(),
        };
        sim.instance = Some(sim.instantiate()?);
        Ok(sim)
    }

    /// The interface the FMU is driven through.
    pub fn interface(&self) -> Interface {
        self.interface
    }

    /// The underlying instance (for anything the interface does not cover).
    pub fn instance_mut(&mut self) -> Result<&mut AnyInstance, SimError> {
        self.instance.as_mut().ok_or_else(|| {
            SimError::Other("the FMU instance was freed by a failed re-instantiation".into())
        })
    }

    fn inst(&mut self) -> Result<&mut AnyInstance, SimError> {
        self.instance_mut()
    }

    fn set_one(&mut self, id: VarId, value: f64) -> Result<(), SimError> {
        let (family, vr) = self.refs[id.index()];
        let time = self.time;
        let r = match family {
            Family::Real => {
                self.enter("fmi2SetReal");
                self.inst()?.set_real(&[vr], &[value])
            }
            Family::Boolean => {
                self.enter("fmi2SetBoolean");
                self.inst()?.set_boolean(&[vr], &[value != 0.0])
            }
            Family::Integer => {
                if value.fract() != 0.0 || value.abs() > f64::from(i32::MAX) {
                    return Err(SimError::InvalidValue {
                        name: self.vars.name(id).to_string(),
                        value,
                        reason: "an Integer variable needs a whole number".into(),
                    });
                }
                self.enter("fmi2SetInteger");
                self.inst()?.set_integer(&[vr], &[value as i32])
            }
            Family::String => {
                return Err(SimError::Unsupported {
                    operation: "setting a String variable",
                    reason: format!("through the numeric interface (`{}`)", self.vars.name(id)),
                })
            }
        };
        r.map_err(|e| fmi_err(time, e))
    }
}

impl Simulator for FmuSimulator {
    fn model_name(&self) -> &str {
        &self.fmu.model_description().model_name
    }

    fn variables(&self) -> &VariableTable {
        &self.vars
    }

    fn capabilities(&self) -> Capabilities {
        self.caps
    }

    #[inline]
    fn set(&mut self, ids: &[VarId], values: &[f64]) -> Result<(), SimError> {
        for (&id, &v) in ids.iter().zip(values) {
            self.set_one(id, v)?;
        }
        Ok(())
    }

    #[inline]
    fn get(&mut self, ids: &[VarId], out: &mut [f64]) -> Result<(), SimError> {
        let time = self.time;
        if ids.iter().all(|id| self.refs[id.index()].0 == Family::Real) {
            self.scratch_vrs.clear();
            self.scratch_vrs
                .extend(ids.iter().map(|id| self.refs[id.index()].1));
            self.enter("fmi2GetReal");
            let inst = self.instance.as_mut().ok_or_else(|| {
                SimError::Other("the FMU instance was freed by a failed re-instantiation".into())
            })?;
            return inst
                .get_real(&self.scratch_vrs, out)
                .map_err(|e| fmi_err(time, e));
        }
        for (&id, o) in ids.iter().zip(out.iter_mut()) {
            let (family, vr) = self.refs[id.index()];
            *o = match family {
                Family::Real => {
                    let mut x = [0.0];
                    self.enter("fmi2GetReal");
                    self.inst()?
                        .get_real(&[vr], &mut x)
                        .map_err(|e| fmi_err(time, e))?;
                    x[0]
                }
                Family::Integer => {
                    let mut x = [0];
                    self.enter("fmi2GetInteger");
                    self.inst()?
                        .get_integer(&[vr], &mut x)
                        .map_err(|e| fmi_err(time, e))?;
                    f64::from(x[0])
                }
                Family::Boolean => {
                    let mut x = [false];
                    self.enter("fmi2GetBoolean");
                    self.inst()?
                        .get_boolean(&[vr], &mut x)
                        .map_err(|e| fmi_err(time, e))?;
                    f64::from(u8::from(x[0]))
                }
                Family::String => {
                    return Err(SimError::Unsupported {
                        operation: "reading a String variable",
                        reason: format!("through the numeric interface (`{}`)", self.vars.name(id)),
                    })
                }
            };
        }
        Ok(())
    }

    fn initialize(&mut self, start_time: f64) -> Result<(), SimError> {
        let fail = |e| fmi_err(start_time, e);
        self.enter("fmi2SetupExperiment");
        self.inst()?
            .setup_experiment(None, start_time, None)
            .map_err(fail)?;
        self.enter("fmi2EnterInitializationMode");
        self.inst()?.enter_initialization_mode().map_err(fail)?;
        self.enter("fmi2ExitInitializationMode");
        self.inst()?.exit_initialization_mode().map_err(fail)?;
        self.time = start_time;
        self.restart_grid();
        self.initialized = true;
        Ok(())
    }

    #[inline]
    fn step(&mut self, h: f64) -> Result<StepOutcome, SimError> {
        if !self.initialized {
            return Err(SimError::Other(
                "step before initialize: initialise the FMU first".into(),
            ));
        }
        if !(h > 0.0 && h.is_finite()) {
            return Err(SimError::InvalidValue {
                name: "step".into(),
                value: h,
                reason: "the communication step must be positive".into(),
            });
        }
        let time = self.time;
        self.enter("fmi2DoStep");
        let inst = self.inst()?;
        match inst.step(time, h) {
            Ok(fmi2::StepOutcome::Completed) => {
                if h == self.grid_step {
                    self.grid_n += 1;
                } else {
                    (self.grid_start, self.grid_step, self.grid_n) = (time, h, 1);
                }
                self.time = self.grid_start + self.grid_n as f64 * h;
                Ok(StepOutcome::Continue)
            }
            Ok(fmi2::StepOutcome::Terminated {
                last_successful_time,
            }) => {
                self.time = last_successful_time;
                self.restart_grid();
                Ok(StepOutcome::Terminated)
            }
            Err(e) => Err(fmi_err(time, e)),
        }
    }

    #[inline]
    fn time(&self) -> f64 {
        self.time
    }

    fn reset(&mut self) -> Result<(), SimError> {
        let time = self.time;
        if self.initialized {
            self.enter("fmi2Reset");
            self.inst()?.reset().map_err(|e| fmi_err(time, e))?;
        }
        self.initialized = false;
        self.time = 0.0;
        self.restart_grid();
        Ok(())
    }

    fn reinstantiate(&mut self) -> Result<(), SimError> {
        // Free first: an FMU that allows one instance per process must never
        // see two.
        if self.snapshot.is_some() {
            self.enter("fmi2FreeFMUstate");
        }
        self.snapshot = None;
        if self.instance.is_some() {
            self.enter("fmi2FreeInstance");
        }
        self.instance = None;
        self.instance = Some(self.instantiate()?);
        self.initialized = false;
        self.time = 0.0;
        self.restart_grid();
        Ok(())
    }

    fn save_snapshot(&mut self) -> Result<(), SimError> {
        let time = self.time;
        self.enter("fmi2GetFMUstate");
        let inst = self.inst()?;
        let state = inst.get_state().map_err(|e| fmi_err(time, e))?;
        if let Some(old) = self.snapshot.replace(state) {
            self.enter("fmi2FreeFMUstate");
            let inst = self.inst()?;
            inst.free_state(old).map_err(|e| fmi_err(time, e))?;
        }
        Ok(())
    }

    fn restore_snapshot(&mut self) -> Result<(), SimError> {
        let time = self.time;
        let state = self
            .snapshot
            .take()
            .ok_or_else(|| SimError::Other("restore_snapshot before save_snapshot".into()))?;
        self.enter("fmi2SetFMUstate");
        let inst = self.inst()?;
        let r = inst.set_state(&state);
        let t = inst.time();
        self.snapshot = Some(state);
        r.map_err(|e| fmi_err(time, e))?;
        self.time = t;
        self.restart_grid();
        self.initialized = true;
        Ok(())
    }
}
