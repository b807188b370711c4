//! Load and drive any FMI 2.0 FMU on Linux x86-64, through either
//! interface.
//!
//! Two levels, as in fmpy: a whole simulation planned from data and run
//! over any [`Stepper`] ([`SimulationSpec`], [`SimulationPlan`],
//! [`simulation::run`]: spec in, rows out; opening the FMU and choosing
//! the interface and isolation is the `fmu-worker` crate's
//! `simulate_fmu`), over a faithful, phase-checked FMI layer ([`Fmu`],
//! [`CoSimulationInstance`], [`ModelExchangeInstance`]). [`FmuArchive`] and
//! [`validate_fmu`] read and check an FMU without loading its code.
//! [`Stepper`] is the communication-step surface every loop drives: a
//! Co-Simulation instance is one; a Model Exchange instance becomes one
//! through the `me-driver` crate's integrator (kept out of this crate, the
//! faithful FMI layer).
//!
//! ```no_run
//! # fn main() -> Result<(), fmi2::SimulationError> {
//! let fmu = fmi2::Fmu::open("feeder.fmu")?;
//! let spec = fmi2::SimulationSpec {
//!     stop_time: Some(200.0),
//!     step_size: Some(1.0),
//!     start_values: vec![("k_in".into(), "2".into())],
//!     ..Default::default()
//! };
//! let plan = fmi2::SimulationPlan::new(fmu.model_description(), &spec)?;
//! let mut inst = fmu.instantiate_with(plan.instance_name(), plan.instance_options(None, None))?;
//! let mut rows = fmi2::simulation::Collect::default();
//! let summary = fmi2::simulation::run(&mut inst, &plan, &mut rows)?;
//! let p_total = rows.into_result(summary).column("P_total");
//! # Ok(()) }
//! ```
//!
//! The low level:
//!
//! ```no_run
//! # fn main() -> Result<(), fmi2::Fmi2Error> {
//! let fmu = fmi2::Fmu::open("feeder.fmu")?;
//! let mut inst = fmu.instantiate("feeder", false, false)?;
//! inst.setup_experiment(None, 0.0, Some(10.0))?;
//! inst.enter_initialization_mode()?;
//! inst.exit_initialization_mode()?;
//! let p = inst.value_reference("P_total")?;
//! let mut value = [0.0];
//! for i in 0..10 {
//!     // Communication points from the step index, not a running sum.
//!     match inst.step(i as f64 * 1.0, 1.0)? {
//!         fmi2::StepOutcome::Completed => inst.get_real(&[p], &mut value)?,
//!         // The FMU ended the simulation itself (an episode's `terminated`).
//!         fmi2::StepOutcome::Terminated { .. } => break,
//!     }
//! }
//! # Ok(()) }
//! ```
//!
//! # Design
//!
//! * **Opening** ([`Fmu::open`]): the archive is unpacked into a private
//!   temporary directory ([`archive`] rejects absolute paths, `..`, symlink
//!   entries and archives larger than [`OpenOptions::max_unpacked_bytes`],
//!   counting both declared and actually decompressed bytes), then
//!   `modelDescription.xml` is parsed by a single-pass streaming parser over
//!   quick-xml events ([`model_description`]) into typed structs with the FMI
//!   default rules applied, and `binaries/linux64/<modelIdentifier>.so` is
//!   loaded with every FMI 2.0 function resolved up front, so a missing
//!   symbol is reported when opening, not mid-simulation.
//! * **Instances** ([`CoSimulationInstance`]) share the library, the parsed
//!   description and the unpacked directory through an `Arc`, so they can
//!   outlive the [`Fmu`] and move to other threads (`Send`, not `Sync`).
//!   Each tracks the FMI state machine ([`Phase`]) and checks every set call
//!   against the standard's rules for the variable's causality, variability
//!   and initial, so forbidden calls become a typed error naming the
//!   variable instead of undefined behaviour inside the FMU. Value
//!   references are validated too (FMUs commonly index arrays with them).
//! * **Logging**: the FMI logger is a C-variadic printf-style callback,
//!   which stable Rust cannot define; a ten-line C shim (`csrc/`, built by
//!   `build.rs`) formats the message and passes it to Rust. Messages go to
//!   the `log` crate (target `fmi2::fmu`), to a ring of the last 64 that is
//!   attached to the next [`Fmi2Error::CallFailed`], and, while logging is
//!   on, to the list drained by [`CoSimulationInstance::take_log`].
//! * **Status codes**: `fmi2Warning` is logged and the call succeeds;
//!   `fmi2Error` and `fmi2Fatal` become [`Fmi2Error::CallFailed`] with the
//!   function name, the communication time and the FMU's last messages.
//!   `fmi2DoStep` has its own outcomes ([`CoSimulationInstance::step`]): an
//!   FMU that ends the simulation itself (`fmi2Discard` with
//!   `fmi2Terminated = true`) gives [`StepOutcome::Terminated`] at its last
//!   successful time, a discard without termination
//!   [`Fmi2Error::StepDiscarded`], and `fmi2Pending` (asynchronous stepping
//!   is not supported) is cancelled and reported as
//!   [`Fmi2Error::AsynchronousStep`]. A step size that is not > 0 (zero,
//!   negative, NaN) never reaches the FMU.
//! * **Safety**: all `unsafe` code is in one private module (`ffi`), with the
//!   FMI C types declared there from the standard, and each `unsafe` block
//!   justified by a `// SAFETY:` comment. FMU states ([`FmuState`]) free
//!   themselves; one dropped on another thread is queued and freed by its
//!   instance at the next call, so the FMU is never entered concurrently.
//! * **Speed**: the step hot path (`do_step`, `get_real`) does a phase check,
//!   a binary search per value reference, the call and a status match: no
//!   allocation, no lock (see the `step_overhead` benchmark).
//! * `canBeInstantiatedOnlyOncePerProcess` is enforced with a live-instance
//!   count per loaded library.
//! * **Checking** ([`validate_fmu`], [`ModelDescription::validate`]): the
//!   static checks of fmpy's `validate_fmu` and more, one [`Problem`] per
//!   element with its XML line; [`smoke_test`] runs the life cycle of one
//!   instance and reports each call's status ([`InstanceOptions::call_logger`]
//!   traces every call of any instance the same way).

pub mod archive;
mod error;
// The one module allowed to use `unsafe` (the crate denies it, the rest of
// the workspace forbids it): FMI C types, library loading and call wrappers.
#[allow(unsafe_code)]
mod ffi;
mod fmu;
mod fmu_archive;
pub mod input;
mod instance;
mod logging;
pub mod model_description;
pub mod simulation;
mod stepper;
pub mod unpack_cache;
mod validate;
mod value;

pub use archive::OpenOptions;
pub use error::{Fmi2Error, Fmi2Status, Phase};
#[cfg(feature = "bench-internals")]
#[doc(hidden)]
pub use ffi::RawDirect;
pub use ffi::{EventInfo, FmuState, Interface, StatusKind};
pub use fmu::{Fmu, InstanceOptions, PLATFORM};
pub use fmu_archive::FmuArchive;
pub use input::{InputError, InputTable, Interpolation};
pub use instance::{
    CoSimulation as CoSimulationKind, CoSimulationInstance, CompletedStep, Instance, InterfaceKind,
    ModelExchange as ModelExchangeKind, ModelExchangeInstance, StepOutcome,
};
pub use logging::{CallLogger, LogRecord, MessageHandler, COLLECT_CAPACITY, RECENT_CAPACITY};
pub use model_description::{
    Causality, CoSimulation, DefaultExperiment, Initial, ModelDescription, ModelExchange,
    ModelStructure, Problem, ScalarVariable, Variability, VariableKind, VariableType,
};
pub use simulation::{declared_interfaces, default_interface};
pub use simulation::{
    CsvRecorder, Recorder, SimulationEnd, SimulationError, SimulationPlan, SimulationResult,
    SimulationSpec, SimulationSummary, TimeGrid,
};
pub use stepper::Stepper;
pub use validate::{smoke_test, smoke_test_fmu, validate_fmu, SmokeCall, SmokeTest};
pub use value::{Value, ValueError};
