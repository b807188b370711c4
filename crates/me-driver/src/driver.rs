//! [`ModelExchangeDriver`]: a Model Exchange instance plus an integrator,
//! stepped like a Co-Simulation instance ([`fmi2::Stepper`]).
//!
//! One communication step `step(t, h)` integrates from `t` to `t + h`:
//! 1. up to the next stop: `t + h`, or the next time event
//!    (`nextEventTime`) when it comes first;
//! 2. the integrator stops early at a state event (an event indicator
//!    changes sign; located by diffsol's root finder on its dense output,
//!    the Illinois-modified secant of SUNDIALS, to `100 ε (|t| + |h|)` in
//!    time), at a step event (`fmi2CompletedIntegratorStep` returned
//!    `enterEventMode`) or when the FMU asks to terminate;
//! 3. at an event: `fmi2EnterEventMode`, `fmi2NewDiscreteStates` until
//!    `newDiscreteStatesNeeded` is false, `fmi2EnterContinuousTimeMode`,
//!    the states read back, and the integrator restarted there;
//! 4. `terminateSimulation` (from the event iteration or the completed
//!    step) ends the run: [`StepOutcome::Terminated`] at that time.
//!
//! Inputs set between steps: continuous inputs directly (continuous-time
//! mode allows it) and the integrator restarts, since `der(x)` jumps; an
//! event indicator the new value moved across zero is an event at once;
//! discrete inputs and tunable parameters through event mode (set, event
//! iteration, back), as FMI 2.0 requires.

use std::sync::{Arc, Mutex};

use fmi2::{
    EventInfo, Fmi2Error, FmuState, Interface, ModelDescription, ModelExchangeInstance, Phase,
    StepOutcome, Stepper, Value,
};

use crate::integrator::{
    self, lock, Integrator, IntegratorStatistics, Model, Settings, Shared, Stop,
};
use crate::DriverOptions;

/// At most this many event iterations at one time instant.
const MAX_EVENT_ITERATIONS: usize = 1000;

/// At most this many events in a row without time advancing (a model
/// whose event indicator stays at a crossing, or chattering): each less
/// than [`TIME_EVENT_TOLERANCE`] (relative to the time) after the last.
const MAX_EVENTS_WITHOUT_PROGRESS: usize = 1000;

/// A time event this close to the end of a step (relative to the time)
/// is handled at the end of the step.
const TIME_EVENT_TOLERANCE: f64 = 1e-12;

/// A Model Exchange instance driven by communication steps, with its
/// integrator (see the module docs).
pub struct ModelExchangeDriver {
    shared: Shared,
    md: Arc<ModelDescription>,
    options: DriverOptions,
    /// Made at the end of initialisation (the tolerances are known then).
    integrator: Option<Box<dyn Integrator>>,
    time: f64,
    tolerance: Option<f64>,
    next_event_time: Option<f64>,
    /// The FMU asked to end the simulation, at this time.
    terminated: Option<f64>,
    /// States at `time` (length `nx`, at least 1).
    x: Vec<f64>,
    /// Events handled so far (state, time and step events).
    events: u64,
}

impl std::fmt::Debug for ModelExchangeDriver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ModelExchangeDriver")
            .field("model", &self.md.model_name)
            .field("method", &self.options.method)
            .field("time", &self.time)
            .field("next_event_time", &self.next_event_time)
            .field("terminated", &self.terminated)
            .finish_non_exhaustive()
    }
}

/// A saved state of a [`ModelExchangeDriver`]: the FMU's state and the
/// driver's time and event bookkeeping ([`ModelExchangeDriver::get_state`]).
#[derive(Debug)]
pub struct DriverState {
    fmu: FmuState,
    time: f64,
    next_event_time: Option<f64>,
    terminated: Option<f64>,
    x: Vec<f64>,
    phase: Phase,
}

/// What a driver did so far ([`ModelExchangeDriver::statistics`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DriverStatistics {
    /// `fmi2GetDerivatives` evaluations.
    pub derivative_evaluations: u64,
    /// Events handled (state, time and step events).
    pub events: u64,
    /// The integrator's counters.
    pub integrator: IntegratorStatistics,
}

impl ModelExchangeDriver {
    /// Wraps an instantiated (not yet initialised) Model Exchange instance.
    pub fn new(inst: ModelExchangeInstance, options: DriverOptions) -> Result<Self, Fmi2Error> {
        options.check()?;
        let md = Arc::new(inst.model_description().clone());
        let nx = inst.number_of_continuous_states();
        let nz = inst.number_of_event_indicators();
        let time = inst.time();
        Ok(ModelExchangeDriver {
            shared: Arc::new(Mutex::new(Model {
                inst,
                error: None,
                nx,
                nz,
                x_start: vec![0.0; nx.max(1)],
                rhs_calls: 0,
            })),
            md,
            options,
            integrator: None,
            time,
            tolerance: None,
            next_event_time: None,
            terminated: None,
            x: vec![0.0; nx.max(1)],
            events: 0,
        })
    }

    /// Opens nothing, instantiates `fmu` for Model Exchange and wraps it.
    pub fn instantiate(
        fmu: &fmi2::Fmu,
        instance_name: &str,
        instance_options: fmi2::InstanceOptions,
        options: DriverOptions,
    ) -> Result<Self, Fmi2Error> {
        let inst = fmu.instantiate_model_exchange(instance_name, instance_options)?;
        Self::new(inst, options)
    }

    /// The options the driver integrates with.
    pub fn options(&self) -> &DriverOptions {
        &self.options
    }

    /// Runs `f` on the Model Exchange instance (for calls the stepping
    /// surface does not cover). Changing its phase, time or states behind
    /// the driver's back is the caller's responsibility.
    pub fn with_instance<R>(&mut self, f: impl FnOnce(&mut ModelExchangeInstance) -> R) -> R {
        f(&mut lock(&self.shared).inst)
    }

    /// The continuous states at [`Stepper::time`].
    pub fn continuous_states(&self) -> &[f64] {
        let nx = lock(&self.shared).nx;
        &self.x[..nx]
    }

    /// The next time event the FMU announced, if any.
    pub fn next_event_time(&self) -> Option<f64> {
        self.next_event_time
    }

    /// When the FMU asked to end the simulation, if it did.
    pub fn terminated_by_fmu(&self) -> Option<f64> {
        self.terminated
    }

    /// Counters of the run so far.
    pub fn statistics(&self) -> DriverStatistics {
        DriverStatistics {
            derivative_evaluations: lock(&self.shared).rhs_calls,
            events: self.events,
            integrator: self
                .integrator
                .as_ref()
                .map(|i| i.statistics())
                .unwrap_or_default(),
        }
    }

    /// `fmi2GetFMUstate` plus the driver's time and event bookkeeping
    /// (requires `canGetAndSetFMUstate` on the ModelExchange element).
    pub fn get_state(&mut self) -> Result<DriverState, Fmi2Error> {
        let mut m = lock(&self.shared);
        let phase = m.inst.phase();
        let fmu = m.inst.get_fmu_state()?;
        Ok(DriverState {
            fmu,
            time: self.time,
            next_event_time: self.next_event_time,
            terminated: self.terminated,
            x: self.x.clone(),
            phase,
        })
    }

    /// Restores a state from [`Self::get_state`] of this driver; the
    /// integrator restarts there.
    pub fn set_state(&mut self, state: &DriverState) -> Result<(), Fmi2Error> {
        {
            let mut m = lock(&self.shared);
            m.inst.set_fmu_state(&state.fmu)?;
            if m.inst.phase() != state.phase {
                return Err(Fmi2Error::WrongPhase {
                    operation: "fmi2SetFMUstate (the driver's state was taken in another phase)",
                    phase: m.inst.phase(),
                });
            }
        }
        self.time = state.time;
        self.next_event_time = state.next_event_time;
        self.terminated = state.terminated;
        self.x.clone_from(&state.x);
        self.restart_integrator();
        Ok(())
    }

    /// Frees a state now (dropping it does the same later).
    pub fn free_state(&mut self, state: DriverState) -> Result<(), Fmi2Error> {
        lock(&self.shared).inst.free_fmu_state(state.fmu)
    }

    // -- events --------------------------------------------------------------

    /// Event iteration in event mode, then continuous-time mode with the
    /// states read back; returns whether the FMU asked to terminate.
    fn event_iteration(&mut self) -> Result<bool, Fmi2Error> {
        let mut m = lock(&self.shared);
        let mut info = EventInfo {
            new_discrete_states_needed: true,
            ..EventInfo::default()
        };
        let mut iterations = 0;
        while info.new_discrete_states_needed {
            if iterations == MAX_EVENT_ITERATIONS {
                return Err(Fmi2Error::IntegrationFailed {
                    method: self.options.method.name(),
                    time: self.time,
                    message: format!(
                        "the event iteration did not converge: fmi2NewDiscreteStates still \
                         needs another iteration after {MAX_EVENT_ITERATIONS}"
                    ),
                });
            }
            info = m.inst.new_discrete_states()?;
            iterations += 1;
            if info.terminate_simulation {
                self.next_event_time = None;
                return Ok(true);
            }
        }
        self.next_event_time = info.next_event_time;
        m.inst.enter_continuous_time_mode()?;
        if m.nx > 0 {
            let nx = m.nx;
            m.inst.get_continuous_states(&mut self.x[..nx])?;
        }
        drop(m);
        self.restart_integrator();
        Ok(false)
    }

    /// From continuous-time mode at `self.time`: event mode, iteration,
    /// back. Returns whether the FMU asked to terminate.
    fn handle_event(&mut self) -> Result<bool, Fmi2Error> {
        self.events += 1;
        lock(&self.shared).inst.enter_event_mode()?;
        let terminate = self.event_iteration()?;
        if terminate {
            self.terminated = Some(self.time);
        }
        Ok(terminate)
    }

    fn restart_integrator(&mut self) {
        lock(&self.shared).x_start.clone_from(&self.x);
        if let Some(i) = self.integrator.as_mut() {
            i.restart(self.time);
        }
    }

    /// Sets the FMU's time and states to the driver's (the solver's
    /// callbacks leave them wherever they evaluated last).
    fn sync_point(&mut self) -> Result<(), Fmi2Error> {
        let mut m = lock(&self.shared);
        m.inst.set_time(self.time)?;
        if m.nx > 0 {
            let nx = m.nx;
            m.inst.set_continuous_states(&self.x[..nx])?;
        }
        Ok(())
    }

    /// The event indicators at the driver's time and states (none read
    /// when the model has none).
    fn event_indicators(&mut self) -> Result<Vec<f64>, Fmi2Error> {
        let nz = lock(&self.shared).nz;
        if nz == 0 {
            return Ok(Vec::new());
        }
        self.sync_point()?;
        let mut z = vec![0.0; nz];
        lock(&self.shared).inst.get_event_indicators(&mut z)?;
        Ok(z)
    }

    fn make_integrator(&mut self) -> Result<(), Fmi2Error> {
        let rtol = self
            .options
            .relative_tolerance
            .or(self.tolerance)
            .unwrap_or(crate::DEFAULT_RELATIVE_TOLERANCE);
        let (nx, completed_step_needed) = {
            let m = lock(&self.shared);
            (m.nx, m.inst.completed_integrator_step_needed())
        };
        let atol = match &self.options.absolute_tolerance {
            Some(a) => vec![*a; nx.max(1)],
            None => {
                // rtol * nominal, as fmpy's CVode.
                let mut nominals = vec![1.0; nx];
                if nx > 0 {
                    lock(&self.shared)
                        .inst
                        .get_nominals_of_continuous_states(&mut nominals)?;
                }
                let mut atol: Vec<f64> = nominals
                    .iter()
                    .map(|n| rtol * if n.is_finite() && *n > 0.0 { *n } else { 1.0 })
                    .collect();
                atol.resize(nx.max(1), rtol);
                atol
            }
        };
        let mut integrator = integrator::make(
            self.shared.clone(),
            Settings {
                method: self.options.method,
                rtol,
                atol,
                completed_step_needed,
                max_steps: self.options.max_steps_per_communication_step,
            },
        )?;
        integrator.restart(self.time);
        self.integrator = Some(integrator);
        Ok(())
    }

    /// A setter in the run: directly in continuous-time mode when allowed
    /// (then the integrator restarts), else through event mode.
    fn set_during_run(
        &mut self,
        set: &mut dyn FnMut(&mut ModelExchangeInstance) -> Result<(), Fmi2Error>,
    ) -> Result<(), Fmi2Error> {
        let phase = lock(&self.shared).inst.phase();
        if phase != Phase::ContinuousTimeMode {
            return set(&mut lock(&self.shared).inst);
        }
        // A continuous input can move an event indicator across zero at
        // once; the restarted solver would only compare the indicators
        // after the jump, so the crossing is an event here and now.
        let before = self.event_indicators()?;
        let direct = set(&mut lock(&self.shared).inst);
        match direct {
            Ok(()) => {
                let after = self.event_indicators()?;
                let crossed = before
                    .iter()
                    .zip(&after)
                    .any(|(b, a)| (*b > 0.0) != (*a > 0.0));
                if crossed {
                    if self.handle_event()? {
                        self.terminated = Some(self.time);
                    }
                } else {
                    self.restart_integrator();
                }
                Ok(())
            }
            Err(Fmi2Error::SetNotAllowed { .. }) => {
                // Discrete inputs and tunable parameters change at an event.
                self.sync_point()?;
                self.events += 1;
                {
                    let mut m = lock(&self.shared);
                    m.inst.enter_event_mode()?;
                    set(&mut m.inst)?;
                }
                if self.event_iteration()? {
                    self.terminated = Some(self.time);
                }
                Ok(())
            }
            Err(e) => Err(e),
        }
    }

    /// Integrates from `self.time` to `t_end`, handling events on the way.
    fn integrate_to(&mut self, t_end: f64) -> Result<StepOutcome, Fmi2Error> {
        let close = |a: f64, b: f64| (a - b).abs() <= TIME_EVENT_TOLERANCE * a.abs().max(1.0);
        let (mut stuck, mut last_event_time) = (0usize, f64::NAN);
        loop {
            let time_event = self
                .next_event_time
                .filter(|&te| te < t_end || close(te, t_end));
            let t_stop = match time_event {
                Some(te) if !close(te, t_end) => te.max(self.time),
                _ => t_end,
            };
            let (stop, t) = if t_stop > self.time {
                let integrator = self.integrator.as_mut().expect("made at initialisation");
                integrator.advance(t_stop, &mut self.x)?
            } else {
                (Stop::Reached, self.time)
            };
            // A stop at the requested time is that time exactly.
            self.time = if stop == Stop::Reached { t_stop } else { t };
            self.sync_point()?;
            let event = match stop {
                Stop::Terminate => {
                    self.terminated = Some(self.time);
                    return Ok(StepOutcome::Terminated {
                        last_successful_time: self.time,
                    });
                }
                Stop::StateEvent | Stop::StepEvent => true,
                Stop::Reached => time_event.is_some_and(|te| close(te, self.time)),
            };
            if event {
                if close(self.time, last_event_time) {
                    stuck += 1;
                    if stuck == MAX_EVENTS_WITHOUT_PROGRESS {
                        return Err(Fmi2Error::IntegrationFailed {
                            method: self.options.method.name(),
                            time: self.time,
                            message: format!(
                                "{MAX_EVENTS_WITHOUT_PROGRESS} events in a row without time \
                                 advancing: the model's event indicators do not move away \
                                 from zero (chattering)"
                            ),
                        });
                    }
                } else {
                    stuck = 0;
                }
                last_event_time = self.time;
            }
            if event && self.handle_event()? {
                return Ok(StepOutcome::Terminated {
                    last_successful_time: self.time,
                });
            }
            if stop == Stop::Reached && t_stop == t_end {
                return Ok(StepOutcome::Completed);
            }
        }
    }
}

impl Stepper for ModelExchangeDriver {
    fn interface(&self) -> Interface {
        Interface::ModelExchange
    }

    fn model_description(&self) -> &ModelDescription {
        &self.md
    }

    fn phase(&self) -> Phase {
        lock(&self.shared).inst.phase()
    }

    fn time(&self) -> f64 {
        self.time
    }

    fn set_debug_logging(&mut self, on: bool, categories: &[&str]) -> Result<(), Fmi2Error> {
        lock(&self.shared).inst.set_debug_logging(on, categories)
    }

    fn setup_experiment(
        &mut self,
        tolerance: Option<f64>,
        start_time: f64,
        stop_time: Option<f64>,
    ) -> Result<(), Fmi2Error> {
        lock(&self.shared)
            .inst
            .setup_experiment(tolerance, start_time, stop_time)?;
        self.tolerance = tolerance;
        self.time = start_time;
        Ok(())
    }

    fn enter_initialization_mode(&mut self) -> Result<(), Fmi2Error> {
        lock(&self.shared).inst.enter_initialization_mode()
    }

    /// `fmi2ExitInitializationMode`, the event iteration at the start
    /// time, continuous-time mode, and the integrator made.
    fn exit_initialization_mode(&mut self) -> Result<(), Fmi2Error> {
        {
            let mut m = lock(&self.shared);
            m.inst.exit_initialization_mode()?;
            m.inst.set_time(self.time)?;
        }
        self.terminated = None;
        if self.event_iteration()? {
            self.terminated = Some(self.time);
        }
        self.make_integrator()?;
        self.restart_integrator();
        Ok(())
    }

    #[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(h > 0)` on purpose: true for NaN
    fn step(&mut self, current_time: f64, step_size: f64) -> Result<StepOutcome, Fmi2Error> {
        if let Some(t) = self.terminated {
            return Err(Fmi2Error::FmuTerminated {
                time: t,
                messages: Vec::new(),
            });
        }
        let phase = lock(&self.shared).inst.phase();
        if phase != Phase::ContinuousTimeMode || self.integrator.is_none() {
            return Err(Fmi2Error::WrongPhase {
                operation: "a communication step (Model Exchange driver)",
                phase,
            });
        }
        if !(step_size > 0.0) || !step_size.is_finite() || !current_time.is_finite() {
            return Err(Fmi2Error::InvalidStep {
                time: current_time,
                step_size,
            });
        }
        // The caller's time is the communication point (as fmi2DoStep's
        // currentCommunicationPoint); it must be where the driver stands.
        if (current_time - self.time).abs() > TIME_EVENT_TOLERANCE * self.time.abs().max(1.0) {
            return Err(Fmi2Error::IntegrationFailed {
                method: self.options.method.name(),
                time: self.time,
                message: format!(
                    "a communication step from t = {current_time} was asked for, but the \
                     model stands at t = {}",
                    self.time
                ),
            });
        }
        self.time = current_time;
        self.integrate_to(current_time + step_size)
    }

    fn terminate(&mut self) -> Result<(), Fmi2Error> {
        lock(&self.shared).inst.terminate()
    }

    fn reset(&mut self) -> Result<(), Fmi2Error> {
        lock(&self.shared).inst.reset()?;
        self.integrator = None;
        self.terminated = None;
        self.next_event_time = None;
        self.time = 0.0;
        self.tolerance = None;
        self.x.fill(0.0);
        Ok(())
    }

    fn get_real(&mut self, vrs: &[u32], values: &mut [f64]) -> Result<(), Fmi2Error> {
        lock(&self.shared).inst.get_real(vrs, values)
    }
    fn set_real(&mut self, vrs: &[u32], values: &[f64]) -> Result<(), Fmi2Error> {
        self.set_during_run(&mut |inst| inst.set_real(vrs, values))
    }
    fn get_integer(&mut self, vrs: &[u32], values: &mut [i32]) -> Result<(), Fmi2Error> {
        lock(&self.shared).inst.get_integer(vrs, values)
    }
    fn set_integer(&mut self, vrs: &[u32], values: &[i32]) -> Result<(), Fmi2Error> {
        self.set_during_run(&mut |inst| inst.set_integer(vrs, values))
    }
    fn get_boolean(&mut self, vrs: &[u32], values: &mut [bool]) -> Result<(), Fmi2Error> {
        lock(&self.shared).inst.get_boolean(vrs, values)
    }
    fn set_boolean(&mut self, vrs: &[u32], values: &[bool]) -> Result<(), Fmi2Error> {
        self.set_during_run(&mut |inst| inst.set_boolean(vrs, values))
    }
    fn get_string(&mut self, vrs: &[u32], values: &mut [String]) -> Result<(), Fmi2Error> {
        lock(&self.shared).inst.get_string(vrs, values)
    }
    fn set_string(&mut self, vrs: &[u32], values: &[&str]) -> Result<(), Fmi2Error> {
        self.set_during_run(&mut |inst| inst.set_string(vrs, values))
    }
    fn set_value(&mut self, name: &str, value: &Value) -> Result<(), Fmi2Error> {
        self.set_during_run(&mut |inst| inst.set_value(name, value))
    }
}
