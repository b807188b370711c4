//! `tclrl._core.VecEnv`: `num_envs` environments stepped together with the
//! GIL released, one share of them per core on long-lived threads
//! ([`lockstep::Crew`]: the calling thread steps share 0), with Gymnasium
//! 1.x's default autoreset (`NEXT_STEP`: the step after an episode's last
//! one resets that sub-environment and ignores its action).
//! `tclrl.VectorEnv` is the `gymnasium.vector.VectorEnv` around it.

use lockstep::Crew;
use numpy::ndarray::Array2;
use numpy::{PyArray1, PyArray2, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use crate::core::{Core, Layout, StepError};
use crate::env::{layout_dict, training_option};
use crate::errors::{config_error, no_panic, panic_text, raise, Kind, ResetNeeded};
use crate::spec::PySpec;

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

/// The sub-environments one thread steps: `subs[j]` is sub-environment
/// `first + j`.
struct Share {
    first: usize,
    subs: Vec<Sub>,
}

/// What one vector call asks of every sub-environment.
enum Job {
    /// One action per sub-environment.
    Step(Vec<i64>),
    /// One seed (or none) per sub-environment.
    Reset(Vec<Option<u64>>),
}

/// Run `job` on a share; a panic is recorded as that sub-environment's
/// error. Which thread steps a sub-environment changes nothing in its
/// numbers.
fn work(share: &mut Share, job: &Job) {
    for (j, s) in share.subs.iter_mut().enumerate() {
        let i = share.first + j;
        s.guarded(|s| match job {
            Job::Step(actions) => s.advance(actions[i]),
            Job::Reset(seeds) => s.reset(seeds[i]),
        });
    }
}

#[pyclass(module = "tclrl._core", name = "VecEnv")]
pub struct PyVecEnv {
    /// `None` once closed.
    crew: Option<Crew<Share, Job>>,
    num_envs: usize,
    layout: Layout,
    /// The process that started the threads: a child made by `fork` has
    /// the environments' memory but not their threads.
    pid: u32,
}

impl PyVecEnv {
    /// This is a child made by `fork`: the threads are the parent's.
    fn in_forked_child(&self) -> bool {
        std::process::id() != self.pid
    }

    /// The crew, taken out to be dropped (its drop joins the threads); in
    /// a forked child the threads to join do not exist, so the crew (and
    /// the parent's model instances in it) is left alone instead.
    fn take_crew(&mut self) -> Option<Crew<Share, Job>> {
        let crew = self.crew.take();
        if self.in_forked_child() {
            std::mem::forget(crew);
            return None;
        }
        crew
    }

    fn crew(&mut self) -> PyResult<&mut Crew<Share, Job>> {
        if self.in_forked_child() {
            return Err(crate::errors::TclrlError::new_err(format!(
                "this VectorEnv was created in process {} and its threads do not exist in this forked process {}: create the VectorEnv in the process that steps it (e.g. multiprocessing's \"spawn\" start method)",
                self.pid,
                std::process::id()
            )));
        }
        self.crew
            .as_mut()
            .ok_or_else(|| ResetNeeded::new_err("the vector environment is closed"))
    }

    /// Run `job` on every sub-environment and gather what it produced,
    /// without the GIL; raise the first sub-environment's error, if any.
    fn run(&mut self, py: Python<'_>, job: Job) -> PyResult<Outcome> {
        let (num_envs, obs_size) = (self.num_envs, self.layout.observation_names.len());
        let crew = self.crew()?;
        let out = py.detach(|| {
            crew.run(job);
            Outcome::gather(crew, num_envs, obs_size)
        });
        match &out.error {
            Some((i, kind, text)) => Err(raise(*kind, format!("sub-environment {i}: {text}"))),
            None => Ok(out),
        }
    }
}

/// What a vector call produced, one entry per sub-environment, in order.
struct Outcome {
    /// Row-major, `num_envs` x observation size.
    obs: Vec<f64>,
    rewards: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    /// The seed of each reset this call did.
    reset_seeds: Vec<Option<u64>>,
    /// The first sub-environment's error: its index, class and message.
    error: Option<(usize, Kind, String)>,
}

impl Outcome {
    /// One pass over the shares (each is locked once).
    fn gather(crew: &Crew<Share, Job>, num_envs: usize, obs_size: usize) -> Outcome {
        let mut out = Outcome {
            obs: Vec::with_capacity(num_envs * obs_size),
            rewards: Vec::with_capacity(num_envs),
            terminated: Vec::with_capacity(num_envs),
            truncated: Vec::with_capacity(num_envs),
            reset_seeds: Vec::with_capacity(num_envs),
            error: None,
        };
        for share in crew.shares() {
            for (j, s) in share.subs.iter().enumerate() {
                out.obs.extend_from_slice(&s.core.obs);
                out.rewards.push(s.reward);
                out.terminated.push(s.terminated);
                out.truncated.push(s.truncated);
                out.reset_seeds.push(s.reset_seed);
                if let (None, Some((kind, text))) = (&out.error, &s.error) {
                    out.error = Some((share.first + j, *kind, text.clone()));
                }
            }
        }
        out
    }

    fn observations<'py>(
        &mut self,
        py: Python<'py>,
        obs_size: usize,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let rows = self.rewards.len();
        let flat = std::mem::take(&mut self.obs);
        let a = Array2::from_shape_vec((rows, obs_size), flat).map_err(|e| {
            crate::errors::TclrlError::new_err(format!(
                "observations of {rows} sub-environments: {e}"
            ))
        })?;
        Ok(PyArray2::from_owned_array(py, a))
    }

    /// `{"seed": [...], "_seed": mask}` for the sub-environments reset by
    /// this call (empty when none was).
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        if self.reset_seeds.iter().any(Option::is_some) {
            let seeds: Vec<u64> = self.reset_seeds.iter().map(|s| s.unwrap_or(0)).collect();
            let mask: Vec<bool> = self.reset_seeds.iter().map(Option::is_some).collect();
            d.set_item("seed", PyArray1::from_vec(py, seeds))?;
            d.set_item("_seed", PyArray1::from_vec(py, mask))?;
        }
        Ok(d)
    }
}

impl Drop for PyVecEnv {
    fn drop(&mut self) {
        drop(self.take_crew());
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
        let mut subs = cores.into_iter().map(|core| Sub {
            core,
            autoreset: false,
            reward: 0.0,
            terminated: false,
            truncated: false,
            reset_seed: None,
            error: None,
        });
        // One share per core (at most one per sub-environment), as even
        // as possible, in order.
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let threads = cores.clamp(1, num_envs);
        let shares = (0..threads)
            .map(|t| {
                let first = t * num_envs / threads;
                let end = (t + 1) * num_envs / threads;
                Share {
                    first,
                    subs: subs.by_ref().take(end - first).collect(),
                }
            })
            .collect();
        let crew = Crew::new(shares, work, "tclrl-vec").map_err(|e| {
            crate::errors::TclrlError::new_err(format!(
                "starting the vector environment's threads: {e}"
            ))
        })?;
        Ok(PyVecEnv {
            crew: Some(crew),
            num_envs,
            layout,
            pid: std::process::id(),
        })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.num_envs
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
        let n = self.num_envs;
        self.crew()?;
        let seeds = seeds.unwrap_or_else(|| vec![None; n]);
        if seeds.len() != n {
            return Err(config_error(format!(
                "{} seeds for {n} sub-environments",
                seeds.len()
            )));
        }
        if let Some(t) = training_option(options)? {
            for mut share in self.crew()?.shares() {
                for s in share.subs.iter_mut() {
                    s.core.set_training(t);
                }
            }
        }
        let mut out = self.run(py, Job::Reset(seeds))?;
        let obs = out.observations(py, self.layout.observation_names.len())?;
        let info = out.info(py)?;
        PyTuple::new(py, [obs.into_any(), info.into_any()])
    }

    /// One step of every sub-environment (`actions`: one index each);
    /// returns `(obs, rewards, terminations, truncations, info)`.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        self.crew()?;
        let actions: Vec<i64> = match actions.extract::<PyReadonlyArray1<'py, i64>>() {
            Ok(a) => a.as_slice()?.to_vec(),
            Err(_) => actions.extract()?,
        };
        let n = self.num_envs;
        if actions.len() != n {
            return Err(config_error(format!(
                "{} actions for {n} sub-environments",
                actions.len()
            )));
        }
        let mut out = self.run(py, Job::Step(actions))?;
        let obs = out.observations(py, self.layout.observation_names.len())?;
        let info = out.info(py)?;
        PyTuple::new(
            py,
            [
                obs.into_any(),
                PyArray1::from_vec(py, out.rewards).into_any(),
                PyArray1::from_vec(py, out.terminated).into_any(),
                PyArray1::from_vec(py, out.truncated).into_any(),
                info.into_any(),
            ],
        )
    }

    /// Metric of each sub-environment's current episode.
    fn metrics<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let metrics: Vec<f64> = match &self.crew {
            Some(crew) => crew
                .shares()
                .iter()
                .flat_map(|s| s.subs.iter().map(|s| s.core.env.metric()))
                .collect(),
            None => Vec::new(),
        };
        PyArray1::from_vec(py, metrics)
    }

    /// Free every model instance; further calls raise.
    fn close(&mut self, py: Python<'_>) {
        if let Some(crew) = self.take_crew() {
            // Joining the threads needs no GIL.
            py.detach(|| drop(crew));
        }
    }

    #[getter]
    fn closed(&self) -> bool {
        self.crew.is_none()
    }
}
