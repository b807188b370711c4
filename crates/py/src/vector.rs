//! `tclrl._core.VecEnv`: `num_envs` environments stepped together on a
//! thread pool with the GIL released, with Gymnasium 1.x's default
//! autoreset (`NEXT_STEP`: the step after an episode's last one resets
//! that sub-environment and ignores its action). `tclrl.VectorEnv` is the
//! `gymnasium.vector.VectorEnv` around it.

use std::sync::{Mutex, OnceLock};

use numpy::ndarray::Array2;
use numpy::{PyArray1, PyArray2, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use crate::core::{Core, Layout, StepError};
use crate::env::{layout_dict, training_option};
use crate::errors::{config_error, no_panic, panic_text, raise, Kind, ResetNeeded};
use crate::spec::PySpec;

/// One pool for every `VecEnv` of the process, with a worker thread per
/// core but one: the calling thread steps its own share of the
/// sub-environments (see [`PyVecEnv::each`]), so a vector step of two
/// sub-environments on two cores wakes one thread, not two, and the caller
/// never sleeps while the other core has work.
fn pool() -> PyResult<&'static rayon::ThreadPool> {
    static POOL: OnceLock<Result<rayon::ThreadPool, String>> = OnceLock::new();
    POOL.get_or_init(|| {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        rayon::ThreadPoolBuilder::new()
            .num_threads(cores.saturating_sub(1).max(1))
            .thread_name(|i| format!("tclrl-vec-{i}"))
            .build()
            .map_err(|e| e.to_string())
    })
    .as_ref()
    .map_err(|e| crate::errors::TclrlError::new_err(format!("thread pool: {e}")))
}

/// A sub-environment and what its last step produced.
struct Sub {
    core: Core,
    /// Its episode ended at the previous step: the next step resets it.
    autoreset: bool,
    reward: f64,
    terminated: bool,
    truncated: bool,
    /// The seed of a reset done by this step.
    reset_seed: Option<u64>,
    /// This step's error: exception class and message.
    error: Option<(Kind, String)>,
}

impl Sub {
    /// Record an error; the sub-environment is reset by its next step.
    fn fail(&mut self, kind: Kind, text: String) {
        self.error = Some((kind, text));
        self.autoreset = true;
        self.core.needs_reset = true;
    }

    fn record_error(&mut self, e: StepError) {
        let (kind, text) = e.describe();
        self.fail(kind, text);
    }

    fn reset(&mut self, seed: Option<u64>) {
        self.clear();
        match self.core.reset(seed) {
            Ok(s) => {
                self.reset_seed = Some(s);
                self.autoreset = false;
            }
            Err(e) => self.record_error(StepError::Agent(e)),
        }
    }

    fn clear(&mut self) {
        self.reward = 0.0;
        self.terminated = false;
        self.truncated = false;
        self.reset_seed = None;
        self.error = None;
    }

    /// One vector step of this sub-environment.
    fn advance(&mut self, action: i64) {
        if self.autoreset {
            self.reset(None);
            return;
        }
        self.clear();
        match self.core.step(action) {
            Ok(r) => {
                self.reward = r.reward;
                self.terminated = r.terminated;
                self.truncated = r.truncated;
                self.autoreset = r.terminated || r.truncated;
            }
            Err(e) => self.record_error(e),
        }
    }

    /// Run `f`, recording a panic as this sub-environment's error.
    fn guarded(&mut self, f: impl FnOnce(&mut Sub)) {
        if let Err(p) = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| f(self))) {
            self.fail(Kind::Other, panic_text(&*p));
        }
    }
}

#[pyclass(module = "tclrl._core", name = "VecEnv")]
pub struct PyVecEnv {
    /// Never locked (see `PyEnv`).
    subs: Mutex<Vec<Sub>>,
    layout: Layout,
    closed: bool,
}

impl PyVecEnv {
    fn subs(&mut self) -> &mut Vec<Sub> {
        self.subs.get_mut().unwrap_or_else(|e| e.into_inner())
    }

    fn check_open(&self) -> PyResult<()> {
        if self.closed {
            Err(ResetNeeded::new_err("the vector environment is closed"))
        } else {
            Ok(())
        }
    }

    /// Run `f` on every sub-environment without the GIL, split into one
    /// contiguous share per thread: the first share on the calling thread,
    /// the others spawned on the pool (`in_place_scope` runs its body here
    /// and waits for what it spawned). Which thread steps a sub-environment
    /// changes nothing in its numbers.
    fn each(&mut self, py: Python<'_>, f: impl Fn(&mut Sub, usize) + Sync) -> PyResult<()> {
        let subs = self.subs.get_mut().unwrap_or_else(|e| e.into_inner());
        if subs.len() == 1 {
            py.detach(|| subs[0].guarded(|s| f(s, 0)));
            return Ok(());
        }
        let pool = pool()?;
        let share = subs.len().div_ceil(pool.current_num_threads() + 1);
        let f = &f;
        let run = move |first: usize, part: &mut [Sub]| {
            for (j, s) in part.iter_mut().enumerate() {
                s.guarded(|s| f(s, first + j));
            }
        };
        py.detach(|| {
            let mut shares = subs.chunks_mut(share);
            let own = shares.next().unwrap_or_default();
            pool.in_place_scope(|scope| {
                for (c, part) in shares.enumerate() {
                    scope.spawn(move |_| run((c + 1) * share, part));
                }
                run(0, own);
            })
        });
        Ok(())
    }

    /// The first sub-environment's error, as its exception.
    fn first_error(&mut self) -> PyResult<()> {
        for (i, s) in self.subs().iter().enumerate() {
            if let Some((kind, text)) = &s.error {
                return Err(raise(*kind, format!("sub-environment {i}: {text}")));
            }
        }
        Ok(())
    }

    fn observations<'py>(&mut self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let d = self.layout.observation_names.len();
        let flat: Vec<f64> = self
            .subs()
            .iter()
            .flat_map(|s| s.core.obs.iter().copied())
            .collect();
        let a = Array2::from_shape_vec((self.subs().len(), d), flat).expect("n x d values");
        PyArray2::from_owned_array(py, a)
    }

    /// `{"seed": [...], "_seed": mask}` for the sub-environments reset by
    /// the last call (empty when none was).
    fn info<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        if self.subs().iter().any(|s| s.reset_seed.is_some()) {
            let seeds: Vec<u64> = self
                .subs()
                .iter()
                .map(|s| s.reset_seed.unwrap_or(0))
                .collect();
            let mask: Vec<bool> = self.subs().iter().map(|s| s.reset_seed.is_some()).collect();
            d.set_item("seed", PyArray1::from_vec(py, seeds))?;
            d.set_item("_seed", PyArray1::from_vec(py, mask))?;
        }
        Ok(d)
    }
}

#[pymethods]
impl PyVecEnv {
    #[new]
    fn new(py: Python<'_>, spec: &Bound<'_, PySpec>, num_envs: usize) -> PyResult<PyVecEnv> {
        let spec = spec.get();
        if num_envs == 0 {
            return Err(config_error("num_envs must be at least 1"));
        }
        if num_envs > 1 && spec.one_instance_per_process() {
            return Err(crate::errors::ModelError::new_err(format!(
                "{}: the FMU declares canBeInstantiatedOnlyOncePerProcess, so its {num_envs} sub-environments cannot share a process: use num_envs=1, or gymnasium.vector.AsyncVectorEnv over tclrl.FmuEnv (one process per sub-environment)",
                spec.model.describe()
            )));
        }
        let cores = py.detach(|| {
            no_panic(|| {
                (0..num_envs)
                    .map(|_| Core::new(spec))
                    .collect::<PyResult<Vec<_>>>()
            })
        })??;
        let layout = cores[0].layout(spec);
        Ok(PyVecEnv {
            subs: Mutex::new(
                cores
                    .into_iter()
                    .map(|core| Sub {
                        core,
                        autoreset: false,
                        reward: 0.0,
                        terminated: false,
                        truncated: false,
                        reset_seed: None,
                        error: None,
                    })
                    .collect(),
            ),
            layout,
            closed: false,
        })
    }

    #[getter]
    fn num_envs(&mut self) -> usize {
        self.subs().len()
    }

    fn layout<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        layout_dict(py, &self.layout)
    }

    /// Reset every sub-environment: `seeds` one per sub-environment (None:
    /// each continues its own seed sequence); returns `(obs, info)`.
    #[pyo3(signature = (seeds=None, options=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seeds: Option<Vec<Option<u64>>>,
        options: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        self.check_open()?;
        let n = self.subs().len();
        let seeds = seeds.unwrap_or_else(|| vec![None; n]);
        if seeds.len() != n {
            return Err(config_error(format!(
                "{} seeds for {n} sub-environments",
                seeds.len()
            )));
        }
        if let Some(t) = training_option(options)? {
            for s in self.subs().iter_mut() {
                s.core.set_training(t);
            }
        }
        self.each(py, |s, i| s.reset(seeds[i]))?;
        self.first_error()?;
        let obs = self.observations(py);
        let info = self.info(py)?;
        PyTuple::new(py, [obs.into_any(), info.into_any()])
    }

    /// One step of every sub-environment (`actions`: one index each);
    /// returns `(obs, rewards, terminations, truncations, info)`.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        self.check_open()?;
        let actions: Vec<i64> = match actions.extract::<PyReadonlyArray1<'py, i64>>() {
            Ok(a) => a.as_slice()?.to_vec(),
            Err(_) => actions.extract()?,
        };
        let n = self.subs().len();
        if actions.len() != n {
            return Err(config_error(format!(
                "{} actions for {n} sub-environments",
                actions.len()
            )));
        }
        self.each(py, |s, i| s.advance(actions[i]))?;
        self.first_error()?;
        let obs = self.observations(py);
        let rewards: Vec<f64> = self.subs().iter().map(|s| s.reward).collect();
        let term: Vec<bool> = self.subs().iter().map(|s| s.terminated).collect();
        let trunc: Vec<bool> = self.subs().iter().map(|s| s.truncated).collect();
        let info = self.info(py)?;
        PyTuple::new(
            py,
            [
                obs.into_any(),
                PyArray1::from_vec(py, rewards).into_any(),
                PyArray1::from_vec(py, term).into_any(),
                PyArray1::from_vec(py, trunc).into_any(),
                info.into_any(),
            ],
        )
    }

    /// Metric of each sub-environment's current episode.
    fn metrics<'py>(&mut self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(
            py,
            self.subs().iter().map(|s| s.core.env.metric()).collect(),
        )
    }

    /// Free every model instance; further calls raise.
    fn close(&mut self) {
        self.subs().clear();
        self.closed = true;
    }

    #[getter]
    fn closed(&self) -> bool {
        self.closed
    }
}
