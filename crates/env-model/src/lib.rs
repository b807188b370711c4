//! The model an environment file runs on, resolved once for every front
//! end (the `tclrl` CLI and the Python module) by a [`ModelResolver`]: an
//! FMU (in process or isolated in worker processes), a Modelica source
//! exported on demand into the user cache, or the built-in native feeder;
//! a [`SimulatorFactory`] that makes one instance of it per worker, and
//! its identity in a run's fingerprint.
//!
//! * [`resolver`]: the [`ModelResolver`] and its policy.
//! * [`export`]: every export's key ([`export_key`], with the
//!   [`ExporterIdentity`]) and the user cache's exports.
//! * [`checkout`]: the project's `fmus/Feeder.fmu`.
//! * [`cache`]: the user cache's layout, [`cache::list`] and [`cache::clean`].
//! * [`isolation`]: when an FMU runs in worker processes.
//! * [`warnings`]: an FMU's model-description warnings in one line.
//! * [`Model::claim_instance`]: one instance at a time of an FMU that
//!   allows one per process.
//!
//! The messages are the CLI's: an error names the environment file (its
//! label) and says what to give instead.

pub mod cache;
pub mod checkout;
pub mod export;
mod identity;
mod instances;

pub mod isolation;
pub mod resolver;
pub mod warnings;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use agent::SimulatorFactory;
use simulator::{Capabilities, SimError, Simulator, VariableTable};
use tcl_model::NativeFeeder;

pub use cache::cache_dir;
pub use export::{
    cached_export, embedded_feeder_fmu, export_key, ExporterIdentity, FEEDER_CLASS, FEEDER_MODELICA,
};
pub use identity::native_identity;
pub use instances::InstanceGuard;
pub use isolation::{Isolate, IsolationPolicy};
pub use resolver::{base_dir, Backend, EnvRequest, ModelResolver};

/// The built-in models an environment file can name with `simulator = ...`.
pub const BUILT_IN: &[&str] = &["native-feeder"];

/// TCLs of the native feeder an environment file's `simulator =
/// "native-feeder"` runs on (the paper's feeder).
pub const NATIVE_FEEDER_TCLS: usize = 20;

/// Everything that can go wrong finding, exporting or opening a model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("opening {}", path.display())]
    Open {
        path: PathBuf,
        #[source]
        source: Box<fmi2::Fmi2Error>,
    },
    #[error("{env}: --backend native needs simulator = \"native-feeder\" (the only native model); drop --backend to run the file's model")]
    NativeNeedsNativeFeeder { env: String },
    #[error("{env}: give one of `fmu`, `modelica` and `simulator` (or --fmu)")]
    SeveralModels { env: String },
    #[error("{env}: simulator = \"{name}\" is not a built-in model{hint} (built in: {built_in})")]
    NotBuiltIn {
        env: String,
        name: String,
        hint: String,
        built_in: String,
    },
    #[error("{}: the FMU has no usable {interface} interface (it has: {has})", path.display())]
    NoSuchInterface {
        path: PathBuf,
        interface: fmi2::Interface,
        has: String,
    },
    #[error("{env}: `interface` (or --interface) chooses an FMU's interface; the file's model is a built-in simulator, not an FMU")]
    InterfaceOfBuiltIn { env: String },
    #[error("{env}: the file names no model: give `fmu = \"...\"`, `modelica = {{ file = ..., model = ... }}` or `simulator = \"native-feeder\"` (or pass --fmu)")]
    NoModel { env: String },
    #[error("exporting {class} from {}", source_path.display())]
    Export {
        class: String,
        source_path: PathBuf,
        #[source]
        source: Box<modelica_fmu::ExportError>,
    },
    /// Reading a source or writing into the cache failed.
    #[error("{what} {}", path.display())]
    Io {
        what: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Output(#[from] outfile::OutputError),
    /// A source (environment file, Modelica file) is missing, not a
    /// regular file or too large.
    #[error(transparent)]
    Input(#[from] infile::InputFileError),
    #[error("{model}: the FMU declares canBeInstantiatedOnlyOncePerProcess and an instance of it is alive in this process")]
    InstanceAlive { model: String },
    /// An FMU is to be isolated, but the front end has no worker to start.
    #[error("no FMU worker to isolate the FMU in (this front end runs FMUs in process only)")]
    NoWorker,
    /// Reading or cleaning the unpack cache failed.
    #[error("the unpack cache {}", path.display())]
    Cache {
        path: PathBuf,
        #[source]
        source: Box<fmi2::Fmi2Error>,
    },
}

/// The model an environment file runs on.
#[derive(Clone)]
pub enum Model {
    /// The native feeder of `tcls` TCLs.
    Native { tcls: usize },
    Fmu {
        fmu: Arc<fmi2::Fmu>,
        path: PathBuf,
        /// `None`: the FMU's default interface.
        interface: Option<fmi2::Interface>,
    },
    /// An FMU whose code runs only in worker processes (crash isolation):
    /// known here by its model description alone, nothing of it loaded.
    Isolated {
        path: PathBuf,
        md: Box<fmi2::ModelDescription>,
        /// `None`: the FMU's default interface.
        interface: Option<fmi2::Interface>,
        isolation: fmu_worker::IsolationOptions,
    },
}

/// The interface an environment file asks for, in fmi2's terms.
pub fn fmi_interface(i: agent::FmuInterface) -> fmi2::Interface {
    match i {
        agent::FmuInterface::Cs => fmi2::Interface::CoSimulation,
        agent::FmuInterface::Me => fmi2::Interface::ModelExchange,
    }
}

/// `interface` is one of `has` (the FMU at `path`'s), or the error naming both.
fn check_interface(
    path: &Path,
    interface: Option<fmi2::Interface>,
    has: &[fmi2::Interface],
) -> Result<(), ModelError> {
    match interface {
        Some(i) if !has.contains(&i) => Err(ModelError::NoSuchInterface {
            path: path.to_path_buf(),
            interface: i,
            has: has
                .iter()
                .map(|i| i.to_string())
                .collect::<Vec<_>>()
                .join(", "),
        }),
        _ => Ok(()),
    }
}

impl Model {
    /// An FMU already opened (from `path`), to run through `interface`,
    /// checked to be one it has.
    pub fn from_fmu(
        fmu: fmi2::Fmu,
        path: &Path,
        interface: Option<agent::FmuInterface>,
    ) -> Result<Model, ModelError> {
        let interface = interface.map(fmi_interface);
        check_interface(path, interface, &fmu.interfaces())?;
        Ok(Model::Fmu {
            fmu: Arc::new(fmu),
            path: path.to_path_buf(),
            interface,
        })
    }

    /// An FMU to run in worker processes with `isolation`, through
    /// `interface` (checked against its model description, read from the
    /// archive without loading its code).
    pub fn isolated_fmu(
        path: &Path,
        md: fmi2::ModelDescription,
        interface: Option<agent::FmuInterface>,
        isolation: fmu_worker::IsolationOptions,
    ) -> Result<Model, ModelError> {
        let interface = interface.map(fmi_interface);
        check_interface(path, interface, &fmi2::declared_interfaces(&md))?;
        Ok(Model::Isolated {
            path: path.to_path_buf(),
            md: Box::new(md),
            interface,
            isolation,
        })
    }

    /// The FMU's path (none for the native feeder).
    pub fn fmu_path(&self) -> Option<&Path> {
        match self {
            Model::Native { .. } => None,
            Model::Fmu { path, .. } | Model::Isolated { path, .. } => Some(path),
        }
    }

    /// The FMU's model description (none for the native feeder).
    pub fn model_description(&self) -> Option<&fmi2::ModelDescription> {
        match self {
            Model::Native { .. } => None,
            Model::Fmu { fmu, .. } => Some(fmu.model_description()),
            Model::Isolated { md, .. } => Some(md),
        }
    }

    pub fn describe(&self) -> String {
        match self {
            Model::Native {
                tcls: NATIVE_FEEDER_TCLS,
            } => "the native feeder (simulator = \"native-feeder\")".into(),
            Model::Native { tcls } => format!("the native feeder of {tcls} TCLs"),
            Model::Fmu {
                fmu,
                path,
                interface,
            } => format!(
                "{} ({}, {})",
                fmu.model_description().model_name,
                path.display(),
                interface
                    .or_else(|| fmi2::default_interface(fmu.model_description()))
                    .map_or("no interface".to_string(), |i| i.to_string())
            ),
            Model::Isolated {
                path,
                md,
                interface,
                ..
            } => format!(
                "{} ({}, {}, isolated)",
                md.model_name,
                path.display(),
                interface
                    .or_else(|| fmi2::default_interface(md))
                    .map_or("no interface".to_string(), |i| i.to_string())
            ),
        }
    }

    pub fn variables(&self) -> VariableTable {
        match self {
            Model::Native { tcls } => NativeFeeder::new(*tcls).variables().clone(),
            Model::Fmu { fmu, .. } => fmu_simulator::variable_table(fmu.model_description()),
            Model::Isolated { md, .. } => fmu_simulator::variable_table(md),
        }
    }

    pub fn capabilities(&self) -> Capabilities {
        match self {
            Model::Native { tcls } => NativeFeeder::new(*tcls).capabilities(),
            Model::Fmu { fmu, interface, .. } => {
                let md = fmu.model_description();
                match interface.or_else(|| fmi2::default_interface(md)) {
                    Some(i) => fmu_simulator::capabilities_of(md, i),
                    None => fmu_simulator::capabilities(md),
                }
            }
            // Each instance has a process of its own.
            Model::Isolated { md, interface, .. } => Capabilities {
                one_instance_per_process: false,
                ..match interface.or_else(|| fmi2::default_interface(md)) {
                    Some(i) => fmu_simulator::capabilities_of(md, i),
                    None => fmu_simulator::capabilities(md),
                }
            },
        }
    }

    /// A new instance. An FMU with the feeder's variables gets the
    /// feeder's physical checks of its parameters
    /// ([`tcl_model::with_feeder_checks`]), as the native feeder has them.
    pub fn instantiate(&self) -> Result<Box<dyn Simulator>, SimError> {
        let fmu: Box<dyn Simulator> = match self {
            Model::Native { tcls } => return Ok(Box::new(NativeFeeder::new(*tcls))),
            Model::Fmu { fmu, interface, .. } => {
                Box::new(fmu_simulator::FmuSimulator::with_interface(
                    fmu.clone(),
                    *interface,
                    me_driver::DriverOptions::default(),
                )?)
            }
            Model::Isolated {
                path,
                md,
                interface,
                isolation,
            } => Box::new(
                fmu_worker::IsolatedSimulator::spawn_with(
                    path,
                    md,
                    isolation,
                    fmu_worker::Drive::new(*interface, &me_driver::DriverOptions::default()),
                )
                .map_err(|e| SimError::Simulation {
                    time: 0.0,
                    message: error_text::chain(&e),
                    source: Some(Box::new(e)),
                })?,
            ),
        };
        Ok(tcl_model::with_feeder_checks(fmu))
    }

    /// One simulator per worker.
    pub fn into_factory(self) -> Box<SimulatorFactory> {
        Box::new(move || self.instantiate())
    }
}
