//! `tclrl._core.Spec`: an environment (its file or the feeder's settings)
//! with its model resolved and checked once; every `Env` and `VecEnv` is
//! made from one.

use std::path::{Path, PathBuf};

use agent::{Binning, EnvSpec};
use env_model::{EnvRequest, InstanceGuard, IsolationPolicy, Model, ModelError, ModelResolver};
use feeder::EnvConfig;
use fmu_worker::WorkerCommand;
use pyo3::prelude::*;
use simulator::Simulator;

use crate::errors::{agent_error, config_error, feeder_error, model_error};

/// The module's model resolver: the user cache, this build's exporter,
/// no project (the feeder comes from the source built into the module).
/// `isolate`: every FMU in worker processes of its own, this interpreter
/// serving as the worker (`python -m tclrl._worker`, see
/// `tclrl/_worker.py`); else in process.
fn resolver(py: Python<'_>, isolate: bool) -> PyResult<ModelResolver> {
    if !isolate {
        return Ok(ModelResolver::new(IsolationPolicy::in_process()));
    }
    let worker = WorkerCommand {
        program: py.import("sys")?.getattr("executable")?.extract()?,
        args: vec!["-m".into(), "tclrl._worker".into()],
    };
    Ok(ModelResolver::new(IsolationPolicy::always(worker)))
}

/// The largest feeder `tcls=` takes (the CLI's `--tcls` bound).
const MAX_TCLS: usize = 100_000;

/// An environment ready to be instantiated.
#[pyclass(module = "tclrl._core", name = "Spec", frozen)]
pub struct PySpec {
    pub spec: EnvSpec,
    pub model: Model,
    pub label: String,
}

impl PySpec {
    fn new(spec: EnvSpec, model: Model, label: String) -> PyResult<PySpec> {
        let problems = agent::check::check(&spec, &model.variables());
        if !problems.is_empty() {
            let list: Vec<String> = problems.iter().map(|p| format!("  {p}")).collect();
            return Err(config_error(format!(
                "{label}: {} problem(s) against {}:\n{}",
                problems.len(),
                model.describe(),
                list.join("\n")
            )));
        }
        Ok(PySpec { spec, model, label })
    }

    fn resolve(
        py: Python<'_>,
        spec: EnvSpec,
        label: String,
        base_dir: &Path,
        fmu: Option<PathBuf>,
        isolate: bool,
    ) -> PyResult<PySpec> {
        let resolver = resolver(py, isolate)?;
        let request = EnvRequest {
            label: &label,
            base_dir,
            fmu_override: fmu.as_deref(),
            backend: None,
        };
        let model = py
            .detach(|| resolver.resolve(&spec, &request))
            .map_err(|e| model_error(&e))?;
        PySpec::new(spec, model, label)
    }

    /// One more instance of the model; for a model that allows one
    /// instance per process, refused while another is alive.
    pub fn instantiate(&self) -> PyResult<(Box<dyn Simulator>, InstanceGuard)> {
        let guard = self.model.claim_instance().map_err(|e| {
            crate::errors::ModelError::new_err(format!(
                "{e}: close() that environment first, or run each sub-environment in its own process (gymnasium.vector.AsyncVectorEnv over tclrl.FmuEnv)"
            ))
        })?;
        let sim = self
            .model
            .instantiate()
            .map_err(|e| agent_error(&e.into()))?;
        Ok((sim, guard))
    }

    pub fn one_instance_per_process(&self) -> bool {
        self.model.capabilities().one_instance_per_process
    }
}

#[pymethods]
impl PySpec {
    /// The paper's feeder: `backend` "native" or "fmu" (the FMU at `fmu`,
    /// else the feeder exported from the package's own Modelica source into
    /// the user cache on first use), `settings` a JSON object of the
    /// feeder settings (`dt`, `t_start`, `length`, `rpl`, `init`,
    /// `actions`, `reward_scale`, `overshoot_limit`, `overshoot_reward`,
    /// `termination`, `parameters`), `tcls` the number of TCLs of the
    /// native feeder or of the exported one (default 20; an FMU given by
    /// `fmu` has its own). As in the CLI's experiments, the settings are
    /// the paper's for 20 TCLs and their reference powers and power bins
    /// scale with the feeder's size. `isolate`: the FMU in worker
    /// processes (see [`resolver`]).
    #[staticmethod]
    #[pyo3(signature = (backend, settings, fmu=None, tcls=None, isolate=false))]
    fn feeder(
        py: Python<'_>,
        backend: &str,
        settings: &str,
        fmu: Option<PathBuf>,
        tcls: Option<i64>,
        isolate: bool,
    ) -> PyResult<PySpec> {
        let cfg = EnvConfig::from_json_settings(settings).map_err(|e| feeder_error(&e))?;
        let tcls = tcls
            .map(|n| {
                usize::try_from(n)
                    .ok()
                    .filter(|n| (1..=MAX_TCLS).contains(n))
                    .ok_or_else(|| {
                        config_error(format!("tcls={n}: a feeder has 1 to {MAX_TCLS} TCLs"))
                    })
            })
            .transpose()?;
        let label = format!("the feeder (backend \"{backend}\")");
        let model = match (backend, fmu) {
            ("native", None) => Model::Native {
                tcls: tcls.unwrap_or(feeder::PAPER_TCLS),
            },
            ("native", Some(_)) => {
                return Err(config_error(
                    "fmu= is for backend=\"fmu\" (the native feeder needs no FMU)",
                ))
            }
            ("fmu", Some(_)) if tcls.is_some() => {
                return Err(config_error(
                    "tcls= and fmu= together: the FMU has its own number of TCLs (drop fmu= to export the feeder with tcls TCLs)",
                ))
            }
            ("fmu", fmu) => {
                let resolver = resolver(py, isolate)?;
                py.detach(|| {
                    let path = match fmu {
                        Some(path) => path,
                        None => resolver.embedded_feeder_fmu(tcls)?,
                    };
                    resolver.open_fmu(&path, None)
                })
                .map_err(|e| model_error(&e))?
            }
            (other, _) => {
                return Err(config_error(format!(
                    "unknown backend \"{other}\"{} (backends: native, fmu)",
                    did_you_mean::hint(other, ["native", "fmu"])
                )))
            }
        };
        // Counted from the variables, as `feeder::feeder_size` counts them,
        // without an instance (a one-instance-per-process FMU may have one).
        let n = model.variables().expand("tcl*.u").len();
        if n == 0 {
            return Err(config_error(format!(
                "{} has no TCL parameters `tcl*.u`, so it is not a feeder and the feeder settings do not apply to it: describe it in an environment file and use tclrl.FmuEnv (see `tclrl env template`)",
                model.describe()
            )));
        }
        let spec = cfg
            .to_spec_for(0, &Binning::default(), n)
            .map_err(|e| feeder_error(&e))?;
        PySpec::new(spec, model, label)
    }

    /// An environment file (`tclrl env template`), its model resolved as by
    /// the CLI; `fmu` replaces the file's model; `isolate`: its FMU in
    /// worker processes.
    #[staticmethod]
    #[pyo3(signature = (path, fmu=None, isolate=false))]
    fn from_file(
        py: Python<'_>,
        path: PathBuf,
        fmu: Option<PathBuf>,
        isolate: bool,
    ) -> PyResult<PySpec> {
        let label = path.display().to_string();
        let text = infile::read_to_string(&path, infile::SETTINGS)
            .map_err(|e| model_error(&ModelError::from(e)))?;
        let spec = EnvSpec::from_toml(&text)
            .map_err(|e| config_error(format!("{label}: not a valid environment file: {e}")))?;
        Self::resolve(py, spec, label, &env_model::base_dir(&path), fmu, isolate)
    }

    /// An environment file's content as JSON (a parsed TOML document);
    /// relative paths start at `base_dir`.
    #[staticmethod]
    #[pyo3(signature = (json, base_dir, fmu=None, isolate=false))]
    fn from_json(
        py: Python<'_>,
        json: &str,
        base_dir: PathBuf,
        fmu: Option<PathBuf>,
        isolate: bool,
    ) -> PyResult<PySpec> {
        let label = "<dict>".to_string();
        let spec: EnvSpec = serde_json::from_str(json)
            .map_err(|e| config_error(format!("{label}: not a valid environment file: {e}")))?;
        Self::resolve(py, spec, label, &base_dir, fmu, isolate)
    }

    /// The environment file of this environment (the feeder's settings
    /// translated), as TOML.
    fn to_toml(&self) -> PyResult<String> {
        toml_text(&self.spec)
    }

    /// The model, e.g. `TCLGrid.Feeder (/home/me/.cache/tclrl/fmus/...)`.
    #[getter]
    fn model(&self) -> String {
        self.model.describe()
    }

    /// The FMU's path, or None for the native feeder.
    #[getter]
    fn fmu_path(&self) -> Option<PathBuf> {
        self.model.fmu_path().map(Path::to_path_buf)
    }

    #[getter]
    fn label(&self) -> &str {
        &self.label
    }

    fn __repr__(&self) -> String {
        format!("Spec({}, model = {})", self.label, self.model.describe())
    }
}

fn toml_text(spec: &EnvSpec) -> PyResult<String> {
    agent::output::to_toml(spec).map_err(|e| agent_error(&e))
}
