//! `tclrl._core.Env`: one environment, stepped in Rust. The Python classes
//! `tclrl.FeederEnv` and `tclrl.FmuEnv` are `gymnasium.Env` subclasses
//! around it.

use std::sync::Mutex;

use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use crate::core::{Core, Layout};
use crate::errors::{agent_error, config_error, no_panic, ResetNeeded};
use crate::spec::PySpec;

/// What `step` returns: `(obs, reward, terminated, truncated, info)`.
type StepTuple<'py> = (
    Bound<'py, PyArray1<f64>>,
    f64,
    bool,
    bool,
    Bound<'py, PyDict>,
);

#[pyclass(module = "tclrl._core", name = "Env")]
pub struct PyEnv {
    /// Never locked: `&mut self` gives exclusive access (`get_mut`); the
    /// mutex only makes the class `Sync`, as PyO3 requires.
    core: Mutex<Option<Core>>,
    layout: Layout,
}

/// The `options` of `reset`: only `training` (whether `done` ends the
/// episode under `done_ends = "training"`; default true).
pub fn training_option(options: Option<&Bound<'_, PyDict>>) -> PyResult<Option<bool>> {
    let Some(o) = options else { return Ok(None) };
    let mut training = None;
    for (k, v) in o.iter() {
        let key: String = k.extract()?;
        match key.as_str() {
            "training" => training = Some(v.extract::<bool>()?),
            other => {
                return Err(config_error(format!(
                    "unknown reset option `{other}`{} (options: training)",
                    did_you_mean::hint(other, ["training"])
                )))
            }
        }
    }
    Ok(training)
}

impl PyEnv {
    fn core(&mut self) -> PyResult<&mut Core> {
        self.core
            .get_mut()
            .unwrap_or_else(|e| e.into_inner())
            .as_mut()
            .ok_or_else(|| ResetNeeded::new_err("the environment is closed"))
    }
}

pub fn layout_dict<'py>(py: Python<'py>, l: &Layout) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("n_actions", l.n_actions)?;
    d.set_item("action_values", l.action_values.clone())?;
    d.set_item("action_variables", l.action_variables.clone())?;
    d.set_item("observation_names", l.observation_names.clone())?;
    d.set_item("low", PyArray1::from_slice(py, &l.low))?;
    d.set_item("high", PyArray1::from_slice(py, &l.high))?;
    d.set_item("steps", l.n_steps)?;
    d.set_item("step_size", l.step_size)?;
    d.set_item("model", &l.model)?;
    d.set_item("reset_strategy", &l.reset_strategy)?;
    Ok(d)
}

#[pymethods]
impl PyEnv {
    #[new]
    fn new(py: Python<'_>, spec: &Bound<'_, PySpec>) -> PyResult<PyEnv> {
        let spec = spec.get();
        let core = py.detach(|| no_panic(|| Core::new(spec)))??;
        let layout = core.layout(spec);
        Ok(PyEnv {
            core: Mutex::new(Some(core)),
            layout,
        })
    }

    /// Spaces and names: `n_actions`, `action_values`, `action_variables`,
    /// `observation_names`, `low`, `high`, `steps`, `step_size`, `model`,
    /// `reset_strategy`.
    fn layout<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        layout_dict(py, &self.layout)
    }

    /// Start an episode (seed None: the next seed of the sequence started
    /// by the last explicit seed); returns `(obs, info)`.
    #[pyo3(signature = (seed=None, options=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
        options: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let training = training_option(options)?;
        let core = self.core()?;
        if let Some(t) = training {
            core.set_training(t);
        }
        let s = no_panic(|| core.reset(seed))?.map_err(|e| agent_error(&e))?;
        let obs = PyArray1::from_slice(py, &core.obs);
        let info = PyDict::new(py);
        info.set_item("seed", s)?;
        info.set_item("time", core.time())?;
        PyTuple::new(py, [obs.into_any(), info.into_any()])
    }

    /// One step: `(obs, reward, terminated, truncated, info)`.
    fn step<'py>(&mut self, py: Python<'py>, action: i64) -> PyResult<StepTuple<'py>> {
        let core = self.core()?;
        let r = match no_panic(|| core.step(action)) {
            Ok(Ok(r)) => r,
            Ok(Err(e)) => return Err(e.into_py()),
            Err(panic) => {
                core.needs_reset = true;
                return Err(panic);
            }
        };
        Ok((
            PyArray1::from_slice(py, &core.obs),
            r.reward,
            r.terminated,
            r.truncated,
            PyDict::new(py),
        ))
    }

    /// Free the model instance (the FMU's); further calls raise.
    fn close(&mut self) {
        *self.core.get_mut().unwrap_or_else(|e| e.into_inner()) = None;
    }

    #[getter]
    fn closed(&mut self) -> bool {
        self.core
            .get_mut()
            .unwrap_or_else(|e| e.into_inner())
            .is_none()
    }

    /// Samples of the current episode: column name -> array (`t`, every
    /// variable read, the action values; the initial sample included).
    fn trajectory<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let t = self.core()?.env.trajectory();
        let d = PyDict::new(py);
        for (j, name) in t.columns.iter().enumerate() {
            let col: Vec<f64> = t.rows().map(|r| r[j]).collect();
            d.set_item(name, PyArray1::from_vec(py, col))?;
        }
        Ok(d)
    }

    /// The current episode's metric (the feeder: its MSE), as the CLI's
    /// `episodes.csv` reports it.
    fn metric(&mut self) -> PyResult<f64> {
        Ok(self.core()?.env.metric())
    }

    /// Seed of the current episode.
    #[getter]
    fn episode_seed(&mut self) -> PyResult<u64> {
        Ok(self.core()?.env.seed())
    }

    /// Steps taken in the current episode.
    #[getter]
    fn steps(&mut self) -> PyResult<usize> {
        Ok(self.core()?.env.steps())
    }

    /// Simulation time.
    #[getter]
    fn time(&mut self) -> PyResult<f64> {
        Ok(self.core()?.time())
    }

    /// Whether `done` ends the following episodes under `done_ends = "training"`.
    #[getter]
    fn get_training(&mut self) -> PyResult<bool> {
        Ok(self.core()?.training)
    }
}

/// Used by the bench script: the same random-action loop as a Python
/// `env.step` loop, timed in Rust (`actions` cycled; reset with the next
/// seed at every episode end). Returns seconds of stepping (resets
/// excluded) and the number of steps.
#[pyfunction]
#[pyo3(signature = (spec, actions, steps, seed=0))]
pub fn rust_step_loop(
    py: Python<'_>,
    spec: &Bound<'_, PySpec>,
    actions: Vec<i64>,
    steps: usize,
    seed: u64,
) -> PyResult<(f64, usize)> {
    let spec = spec.get();
    if actions.is_empty() {
        return Err(config_error("rust_step_loop needs at least one action"));
    }
    py.detach(|| {
        no_panic(|| -> PyResult<(f64, usize)> {
            let mut core = Core::new(spec)?;
            core.reset(Some(seed)).map_err(|e| agent_error(&e))?;
            let mut stepping = std::time::Duration::ZERO;
            let mut i = 0;
            while i < steps {
                let t0 = std::time::Instant::now();
                let mut ended = false;
                while i < steps && !ended {
                    let r = core
                        .step(actions[i % actions.len()])
                        .map_err(|e| e.into_py())?;
                    ended = r.terminated || r.truncated;
                    i += 1;
                }
                stepping += t0.elapsed();
                if ended {
                    core.reset(None).map_err(|e| agent_error(&e))?;
                }
            }
            Ok((stepping.as_secs_f64(), i))
        })?
    })
}
