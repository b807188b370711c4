//! `tclrl._core.Spec`: an environment (its file or the feeder's settings)
//! with its model resolved and checked once; every `Env` and `VecEnv` is
//! made from one.

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use agent::{Binning, EnvSpec};
use env_model::{Model, ModelError, Resolve};
use feeder::EnvConfig;
use pyo3::prelude::*;
use simulator::Simulator;

use crate::errors::{agent_error, config_error, feeder_error, model_error};

/// Size and modification time of this extension module: a rebuilt
/// exporter exports cached Modelica sources again.
fn exporter_id(py: Python<'_>) -> Vec<u8> {
    let mut id = b"tclrl-py".to_vec();
    let file = py
        .import("tclrl._core")
        .and_then(|m| m.getattr("__file__"))
        .and_then(|f| f.extract::<PathBuf>());
    if let Some(meta) = file.ok().and_then(|p| std::fs::metadata(p).ok()) {
        id.extend(meta.len().to_le_bytes());
        if let Ok(m) = meta.modified() {
            id.extend(format!("{m:?}").as_bytes());
        }
    }
    id
}

/// Parse the feeder settings (the `[env]` keys of the feeder configs):
/// unknown names get a suggestion, the rest is serde's message.
fn feeder_settings(json: &str) -> PyResult<EnvConfig> {
    let given: serde_json::Map<String, serde_json::Value> =
        serde_json::from_str(json).map_err(|e| config_error(format!("feeder settings: {e}")))?;
    let serde_json::Value::Object(mut all) =
        serde_json::to_value(EnvConfig::default()).expect("EnvConfig serialises")
    else {
        unreachable!("EnvConfig is a struct")
    };
    let names: Vec<String> = all.keys().cloned().collect();
    for (key, value) in given {
        if !all.contains_key(&key) {
            return Err(config_error(format!(
                "unknown feeder setting `{key}`{} (settings: {})",
                did_you_mean::hint(&key, names.iter().map(String::as_str)),
                names.join(", ")
            )));
        }
        all.insert(key, value);
    }
    serde_json::from_value(serde_json::Value::Object(all))
        .map_err(|e| config_error(format!("feeder settings: {e}")))
}

/// The largest feeder `tcls=` takes (the CLI's `--tcls` bound).
const MAX_TCLS: usize = 100_000;

/// FMUs that allow one instance per process and have one alive.
static LIVE_SINGLE_INSTANCE: Mutex<Option<HashSet<PathBuf>>> = Mutex::new(None);

/// Held while an instance of a one-instance-per-process FMU is alive.
pub struct InstanceGuard(Option<PathBuf>);

impl Drop for InstanceGuard {
    fn drop(&mut self) {
        if let Some(p) = self.0.take() {
            if let Some(set) = LIVE_SINGLE_INSTANCE
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .as_mut()
            {
                set.remove(&p);
            }
        }
    }
}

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
    ) -> PyResult<PySpec> {
        let id = exporter_id(py);
        let feeder = || env_model::embedded_feeder_fmu(&id, false);
        let model = py
            .detach(|| {
                env_model::resolve(
                    &spec,
                    &Resolve {
                        label: &label,
                        base_dir,
                        fmu_override: fmu.as_deref(),
                        backend: None,
                        feeder_fmu: &feeder,
                        exporter_id: &id,
                        quiet: false,
                        open_fmu: &Model::open_fmu_with,
                    },
                )
            })
            .map_err(|e| model_error(&e))?;
        PySpec::new(spec, model, label)
    }

    /// One more instance of the model; for a model that allows one
    /// instance per process, refused while another is alive.
    pub fn instantiate(&self) -> PyResult<(Box<dyn Simulator>, InstanceGuard)> {
        let mut guard = InstanceGuard(None);
        if let Model::Fmu { path, .. } = &self.model {
            if self.model.capabilities().one_instance_per_process {
                let mut live = LIVE_SINGLE_INSTANCE
                    .lock()
                    .unwrap_or_else(|e| e.into_inner());
                let set = live.get_or_insert_with(HashSet::new);
                if !set.insert(path.clone()) {
                    return Err(crate::errors::ModelError::new_err(format!(
                        "{}: the FMU declares canBeInstantiatedOnlyOncePerProcess and an instance of it is alive in this process: close() that environment first, or run each sub-environment in its own process (gymnasium.vector.AsyncVectorEnv over tclrl.FmuEnv)",
                        self.model.describe()
                    )));
                }
                guard.0 = Some(path.clone());
            }
        }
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
    /// scale with the feeder's size.
    #[staticmethod]
    #[pyo3(signature = (backend, settings, fmu=None, tcls=None))]
    fn feeder(
        py: Python<'_>,
        backend: &str,
        settings: &str,
        fmu: Option<PathBuf>,
        tcls: Option<i64>,
    ) -> PyResult<PySpec> {
        let cfg = feeder_settings(settings)?;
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
            ("fmu", Some(path)) => Model::open_fmu(&path).map_err(|e| model_error(&e))?,
            ("fmu", None) => {
                let id = exporter_id(py);
                let path = py
                    .detach(|| env_model::embedded_feeder_fmu_sized(tcls, &id, false))
                    .map_err(|e| model_error(&e))?;
                Model::open_fmu(&path).map_err(|e| model_error(&e))?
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
    /// the CLI; `fmu` replaces the file's model.
    #[staticmethod]
    #[pyo3(signature = (path, fmu=None))]
    fn from_file(py: Python<'_>, path: PathBuf, fmu: Option<PathBuf>) -> PyResult<PySpec> {
        let label = path.display().to_string();
        let text = infile::read_to_string(&path, infile::SETTINGS)
            .map_err(|e| model_error(&ModelError::from(e)))?;
        let spec = EnvSpec::from_toml(&text)
            .map_err(|e| config_error(format!("{label}: not a valid environment file: {e}")))?;
        Self::resolve(py, spec, label, &env_model::base_dir(&path), fmu)
    }

    /// An environment file's content as JSON (a parsed TOML document);
    /// relative paths start at `base_dir`.
    #[staticmethod]
    #[pyo3(signature = (json, base_dir, fmu=None))]
    fn from_json(
        py: Python<'_>,
        json: &str,
        base_dir: PathBuf,
        fmu: Option<PathBuf>,
    ) -> PyResult<PySpec> {
        let label = "<dict>".to_string();
        let spec: EnvSpec = serde_json::from_str(json)
            .map_err(|e| config_error(format!("{label}: not a valid environment file: {e}")))?;
        Self::resolve(py, spec, label, &base_dir, fmu)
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
