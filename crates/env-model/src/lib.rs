//! The model an environment file runs on, resolved once for every front
//! end (the `tclrl` CLI and the Python module): an FMU, a Modelica source
//! exported on demand into a user cache, or the built-in native feeder; and
//! a [`SimulatorFactory`] that makes one instance of it per worker.
//!
//! The messages are the CLI's: an error names the environment file (its
//! label) and says what to give instead.

mod cache;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use agent::{EnvSpec, SimulatorFactory};
use simulator::{Capabilities, SimError, Simulator, VariableTable};
use tcl_model::NativeFeeder;

pub use cache::{
    cache_dir, cached_export, cached_export_with, clean_exports, embedded_feeder_fmu,
    embedded_feeder_fmu_sized, unpack_dir, ExportsCleaned, FEEDER_CLASS, FEEDER_MODELICA,
};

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
    /// The caller's way of finding the feeder FMU failed.
    #[error(transparent)]
    FeederFmu(Box<dyn std::error::Error + Send + Sync>),
    /// The front end could not decide or set up how to isolate the FMU.
    #[error(transparent)]
    Isolation(Box<dyn std::error::Error + Send + Sync>),
}

/// Which feeder model `--backend` (or the Python `backend=`) asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    Native,
    Fmu,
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
    /// Open an FMU (extracted once; every instance shares it), run
    /// through its default interface.
    pub fn open_fmu(path: &Path) -> Result<Model, ModelError> {
        Model::open_fmu_with(path, None)
    }

    /// Open an FMU to run through `interface` (an environment file's
    /// `interface`; None: the FMU's default), checked to be one it has.
    pub fn open_fmu_with(
        path: &Path,
        interface: Option<agent::FmuInterface>,
    ) -> Result<Model, ModelError> {
        let fmu = fmi2::Fmu::open(path).map_err(|source| ModelError::Open {
            path: path.to_path_buf(),
            source: Box::new(source),
        })?;
        Model::from_fmu(fmu, path, interface)
    }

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
            Model::Fmu { fmu, .. } => fmu_backend::variable_table(fmu.model_description()),
            Model::Isolated { md, .. } => fmu_backend::variable_table(md),
        }
    }

    pub fn capabilities(&self) -> Capabilities {
        match self {
            Model::Native { tcls } => NativeFeeder::new(*tcls).capabilities(),
            Model::Fmu { fmu, interface, .. } => {
                let md = fmu.model_description();
                match interface.or_else(|| fmi2::default_interface(md)) {
                    Some(i) => fmu_backend::capabilities_of(md, i),
                    None => fmu_backend::capabilities(md),
                }
            }
            // Each instance has a process of its own.
            Model::Isolated { md, interface, .. } => Capabilities {
                one_instance_per_process: false,
                ..match interface.or_else(|| fmi2::default_interface(md)) {
                    Some(i) => fmu_backend::capabilities_of(md, i),
                    None => fmu_backend::capabilities(md),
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
                Box::new(fmu_backend::FmuSimulator::with_interface(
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

/// Opens the FMU at a path through an interface (see [`Resolve::open_fmu`]).
pub type FmuOpener<'a> =
    dyn Fn(&Path, Option<agent::FmuInterface>) -> Result<Model, ModelError> + 'a;

/// How to resolve an environment file's model besides the file itself.
pub struct Resolve<'a> {
    /// Names the file in messages (its path, or `<dict>`).
    pub label: &'a str,
    /// Relative `fmu` and `modelica.file` paths start here.
    pub base_dir: &'a Path,
    /// Use this FMU whatever the file names (`--fmu`).
    pub fmu_override: Option<&'a Path>,
    /// `--backend`: the feeder's FMU for `simulator = "native-feeder"`.
    pub backend: Option<Backend>,
    /// Where the feeder's FMU comes from (the CLI: the checkout's
    /// `fmus/Feeder.fmu`; the Python module: [`embedded_feeder_fmu`]).
    pub feeder_fmu: &'a dyn Fn() -> Result<PathBuf, ModelError>,
    /// Identifies the exporter in the export cache's key (see [`cached_export`]).
    pub exporter_id: &'a [u8],
    /// No note on stderr after an export.
    pub quiet: bool,
    /// Opens an FMU the file (or the override) names, through the interface
    /// asked for: [`Model::open_fmu_with`] in this process, or a front end's
    /// own choice (the CLI isolates FMUs from other tools in workers).
    pub open_fmu: &'a FmuOpener<'a>,
}

/// The directory holding an environment file (relative paths in it start there).
pub fn base_dir(env_path: &Path) -> PathBuf {
    env_path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf)
}

/// The model of `spec`: the override FMU first, then the feeder's FMU for
/// the feeder's file under `Backend::Fmu`, then the file's `fmu`,
/// `modelica` or `simulator`.
pub fn resolve(spec: &EnvSpec, how: &Resolve) -> Result<Model, ModelError> {
    let interface = spec.interface;
    if let Some(p) = how.fmu_override {
        return (how.open_fmu)(p, interface);
    }
    let env = how.label.to_string();
    let native_feeder = spec.simulator.as_deref() == Some("native-feeder");
    match how.backend {
        Some(Backend::Fmu) if native_feeder => {
            return (how.open_fmu)(&(how.feeder_fmu)()?, interface)
        }
        Some(Backend::Native) if !native_feeder => {
            return Err(ModelError::NativeNeedsNativeFeeder { env })
        }
        _ => {}
    }
    let sources = [
        spec.fmu.is_some(),
        spec.modelica.is_some(),
        spec.simulator.is_some(),
    ];
    if sources.iter().filter(|&&s| s).count() > 1 {
        return Err(ModelError::SeveralModels { env });
    }
    if let Some(fmu) = &spec.fmu {
        return (how.open_fmu)(&how.base_dir.join(fmu), interface);
    }
    if let Some(m) = &spec.modelica {
        let path = cached_export(
            &how.base_dir.join(&m.file),
            &m.model,
            how.exporter_id,
            how.quiet,
        )?;
        return (how.open_fmu)(&path, interface);
    }
    if interface.is_some() {
        return Err(ModelError::InterfaceOfBuiltIn { env });
    }
    match spec.simulator.as_deref() {
        Some("native-feeder") => Ok(Model::Native {
            tcls: NATIVE_FEEDER_TCLS,
        }),
        Some(other) => Err(ModelError::NotBuiltIn {
            env,
            name: other.to_string(),
            hint: did_you_mean::hint(other, BUILT_IN),
            built_in: BUILT_IN.join(", "),
        }),
        None => Err(ModelError::NoModel { env }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(model: &str) -> EnvSpec {
        EnvSpec::from_toml(&format!(
            "{model}\n[time]\nstep = 1.0\nsteps = 2\n[[action]]\nvariable = \"k_in\"\nvalues = [0.0]\n[episode]\nreward = \"1\"\n"
        ))
        .unwrap()
    }

    fn how<'a>(feeder: &'a dyn Fn() -> Result<PathBuf, ModelError>) -> Resolve<'a> {
        Resolve {
            label: "env.toml",
            base_dir: Path::new("."),
            fmu_override: None,
            backend: None,
            feeder_fmu: feeder,
            exporter_id: b"test",
            quiet: true,
            open_fmu: &Model::open_fmu_with,
        }
    }

    fn no_feeder() -> Result<PathBuf, ModelError> {
        panic!("the feeder FMU is not asked for")
    }

    #[test]
    fn the_native_feeder_is_built_in_and_other_names_get_a_suggestion() {
        let m = resolve(&spec("simulator = \"native-feeder\""), &how(&no_feeder)).unwrap();
        assert!(matches!(m, Model::Native { tcls: 20 }));
        assert!(m.variables().find("P_total").is_some());
        let e = resolve(&spec("simulator = \"native-feder\""), &how(&no_feeder))
            .err()
            .unwrap();
        let text = e.to_string();
        assert!(
            text.starts_with("env.toml: simulator = \"native-feder\" is not a built-in model")
                && text.contains("native-feeder"),
            "{text}"
        );
    }

    #[test]
    fn a_file_must_name_exactly_one_model() {
        let e = resolve(&spec(""), &how(&no_feeder)).err().unwrap();
        assert!(matches!(e, ModelError::NoModel { .. }), "{e}");
        let e = resolve(
            &spec("simulator = \"native-feeder\"\nfmu = \"x.fmu\""),
            &how(&no_feeder),
        )
        .err()
        .unwrap();
        assert!(matches!(e, ModelError::SeveralModels { .. }), "{e}");
    }

    #[test]
    fn backend_fmu_asks_for_the_feeder_fmu_and_reports_why_it_cannot_open() {
        let feeder = || Ok(PathBuf::from("/nonexistent/Feeder.fmu"));
        let mut h = how(&feeder);
        h.backend = Some(Backend::Fmu);
        let e = resolve(&spec("simulator = \"native-feeder\""), &h)
            .err()
            .unwrap();
        let chain = error_text::chain(&e);
        assert!(
            chain.starts_with("opening /nonexistent/Feeder.fmu: "),
            "{chain}"
        );
        h.backend = Some(Backend::Native);
        let e = resolve(&spec("fmu = \"x.fmu\""), &h).err().unwrap();
        assert!(
            matches!(e, ModelError::NativeNeedsNativeFeeder { .. }),
            "{e}"
        );
    }
}
