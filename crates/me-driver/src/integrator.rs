//! The ODE side: diffsol's solvers over `der(x) = f(t, x)` as the FMU
//! computes it, with the event indicators as root functions.
//!
//! diffsol takes the equations as `Fn` closures; the FMU instance needs
//! `&mut`, so the closures and the driver share it through a mutex
//! ([`Shared`], uncontended: one thread drives an instance). An FMU call
//! that fails inside a closure cannot return its error through diffsol: it
//! is kept in [`Model::error`], NaN is handed to the solver (which then
//! fails the step), and the driver reports the kept error.
//!
//! A diffsol solver borrows its problem, so it cannot live next to it in
//! one struct; the solver is made anew for each [`Integrator::advance`]
//! from the state the previous call left (BDF keeps its order and step
//! history across calls), which costs a few allocations per
//! communication step.

use std::sync::{Arc, Mutex, MutexGuard};

use diffsol::{
    BdfState, NalgebraContext, NalgebraLU, NalgebraMat, NalgebraVec, OdeBuilder,
    OdeEquationsImplicit, OdeSolverMethod, OdeSolverProblem, OdeSolverStopReason, RkState, Tableau,
};
use fmi2::{Fmi2Error, ModelExchangeInstance};

use crate::Method;

type M = NalgebraMat<f64>;
type V = NalgebraVec<f64>;
type LS = NalgebraLU<f64>;

/// What the driver and the solver's closures share.
pub(crate) struct Model {
    pub inst: ModelExchangeInstance,
    /// The first FMU error raised inside a solver callback.
    pub error: Option<Fmi2Error>,
    /// Continuous states the FMU has (0 is integrated as one dummy state).
    pub nx: usize,
    /// Event indicators the FMU has.
    pub nz: usize,
    /// Initial values for the next solver restart.
    pub x_start: Vec<f64>,
    /// `der(x)` evaluations (for statistics).
    pub rhs_calls: u64,
}

pub(crate) type Shared = Arc<Mutex<Model>>;

/// Locks the shared model (a panic elsewhere poisons nothing we rely on).
pub(crate) fn lock(shared: &Shared) -> MutexGuard<'_, Model> {
    shared.lock().unwrap_or_else(|p| p.into_inner())
}

impl Model {
    /// Sets time and states, or keeps the first error.
    fn set_point(&mut self, t: f64, x: &[f64]) -> bool {
        if self.error.is_some() {
            return false;
        }
        let r = self.inst.set_time(t).and_then(|_| {
            if self.nx == 0 {
                Ok(())
            } else {
                self.inst.set_continuous_states(x)
            }
        });
        match r {
            Ok(()) => true,
            Err(e) => {
                self.error = Some(e);
                false
            }
        }
    }

    /// `der(x)` at `(t, x)` into `dx` (NaN after an FMU error).
    fn derivatives(&mut self, t: f64, x: &[f64], dx: &mut [f64]) {
        self.rhs_calls += 1;
        if !self.set_point(t, x) {
            dx.fill(f64::NAN);
            return;
        }
        if self.nx == 0 {
            dx.fill(0.0);
            return;
        }
        if let Err(e) = self.inst.get_derivatives(dx) {
            self.error = Some(e);
            dx.fill(f64::NAN);
        }
    }

    /// The event indicators at `(t, x)` into `z` (a constant 1 when the
    /// model has none: diffsol needs at least one root function).
    fn indicators(&mut self, t: f64, x: &[f64], z: &mut [f64]) {
        if self.nz == 0 {
            z.fill(1.0);
            return;
        }
        if !self.set_point(t, x) {
            z.fill(f64::NAN);
            return;
        }
        if let Err(e) = self.inst.get_event_indicators(z) {
            self.error = Some(e);
            z.fill(f64::NAN);
        }
    }
}

/// Why [`Integrator::advance`] stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Stop {
    /// At the requested stop time.
    Reached,
    /// An event indicator changed sign (a state event) at this time.
    StateEvent,
    /// `fmi2CompletedIntegratorStep` asked for event mode (a step event).
    StepEvent,
    /// `fmi2CompletedIntegratorStep` asked to end the simulation.
    Terminate,
}

/// Counters of one driver's integration.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IntegratorStatistics {
    /// Accepted internal solver steps.
    pub steps: u64,
    /// Solver restarts (the first start, and one after each event or
    /// input change).
    pub restarts: u64,
}

/// An ODE solver over the shared model.
pub(crate) trait Integrator: Send {
    /// Forgets the solver's history: the next `advance` starts from
    /// `(t0, Model::x_start)` with a fresh initial step.
    fn restart(&mut self, t0: f64);
    /// Integrates from where the last call stopped towards `t_stop`; returns
    /// why it stopped, at what time, with the states there in `y`.
    fn advance(&mut self, t_stop: f64, y: &mut [f64]) -> Result<(Stop, f64), Fmi2Error>;
    /// Counters so far.
    fn statistics(&self) -> IntegratorStatistics;
}

/// Tolerances and method of [`make`].
#[derive(Debug, Clone)]
pub(crate) struct Settings {
    pub method: Method,
    pub rtol: f64,
    /// One per state (`rtol * nominal` by default, as fmpy's CVode).
    pub atol: Vec<f64>,
    /// Call `fmi2CompletedIntegratorStep` after each accepted step.
    pub completed_step_needed: bool,
    /// At most this many internal steps per [`Integrator::advance`].
    pub max_steps: usize,
}

/// The diffsol problem for the shared model, with the chosen method.
pub(crate) fn make(shared: Shared, settings: Settings) -> Result<Box<dyn Integrator>, Fmi2Error> {
    let (nx, nz) = {
        let m = lock(&shared);
        (m.nx.max(1), m.nz.max(1))
    };
    let (s_rhs, s_jac, s_init, s_root) = (
        shared.clone(),
        shared.clone(),
        shared.clone(),
        shared.clone(),
    );
    let mut atol = settings.atol.clone();
    atol.resize(nx, settings.rtol);
    let problem = OdeBuilder::<M>::new()
        .rtol(settings.rtol)
        .atol(atol)
        .rhs_implicit(
            move |x: &[f64], _p: &[f64], t: f64, dx: &mut [f64]| {
                lock(&s_rhs).derivatives(t, x, dx);
            },
            // J v by a forward difference of two `fmi2GetDerivatives` calls
            // (only BDF asks for it, n times per Jacobian).
            move |x: &[f64], _p: &[f64], t: f64, v: &[f64], jv: &mut [f64]| {
                forward_difference(&s_jac, t, x, v, jv);
            },
        )
        .init(
            move |_p: &[f64], _t: f64, x: &mut [f64]| {
                let m = lock(&s_init);
                for (i, xi) in x.iter_mut().enumerate() {
                    *xi = m.x_start.get(i).copied().unwrap_or(0.0);
                }
            },
            nx,
        )
        .root(
            move |x: &[f64], _p: &[f64], t: f64, z: &mut [f64]| {
                lock(&s_root).indicators(t, x, z);
            },
            nz,
        )
        .build()
        .map_err(|e| failed(settings.method, 0.0, e.to_string()))?;
    let mut problem = problem;
    problem.ode_options.max_number_timesteps = settings.max_steps;
    Ok(match settings.method {
        Method::Bdf => Box::new(DiffsolIntegrator {
            problem,
            shared,
            state: None::<BdfState<V>>,
            settings,
            stats: IntegratorStatistics::default(),
        }),
        Method::Tsit45 => Box::new(DiffsolIntegrator {
            problem,
            shared,
            state: None::<RkState<V>>,
            settings,
            stats: IntegratorStatistics::default(),
        }),
    })
}

fn failed(method: Method, time: f64, message: String) -> Fmi2Error {
    Fmi2Error::IntegrationFailed {
        method: method.name(),
        time,
        message,
    }
}

/// `J v ≈ (f(x + δv) - f(x)) / δ`, δ scaled to `x` and `v`.
fn forward_difference(shared: &Shared, t: f64, x: &[f64], v: &[f64], jv: &mut [f64]) {
    let norm = |a: &[f64]| a.iter().map(|e| e * e).sum::<f64>().sqrt();
    let vn = norm(v);
    if vn == 0.0 {
        jv.fill(0.0);
        return;
    }
    let delta = f64::EPSILON.sqrt() * (1.0 + norm(x)) / vn;
    let xp: Vec<f64> = x.iter().zip(v).map(|(a, b)| a + delta * b).collect();
    let mut f0 = vec![0.0; x.len()];
    let mut m = lock(shared);
    m.derivatives(t, x, &mut f0);
    m.derivatives(t, &xp, jv);
    for (j, f) in jv.iter_mut().zip(&f0) {
        *j = (*j - f) / delta;
    }
}

/// One solver family's state and how to make a solver from it.
trait SolverState: Sized + Send {
    /// A fresh state from the problem's `t0` and init.
    fn fresh<E>(problem: &OdeSolverProblem<E>) -> Result<Self, diffsol::DiffsolError>
    where
        E: OdeEquationsImplicit<T = f64, V = V, M = M, C = NalgebraContext>;
    /// Runs `f` on a solver made from the state, returning the state.
    fn with_solver<E, R>(
        self,
        problem: &OdeSolverProblem<E>,
        f: impl FnOnce(&mut dyn Stepping) -> R,
    ) -> Result<(Self, R), diffsol::DiffsolError>
    where
        E: OdeEquationsImplicit<T = f64, V = V, M = M, C = NalgebraContext>;
}

/// The few solver calls the driver uses, object-safe.
trait Stepping {
    fn set_stop_time(&mut self, t: f64) -> Result<(), diffsol::DiffsolError>;
    fn step(&mut self) -> Result<OdeSolverStopReason<f64>, diffsol::DiffsolError>;
    fn t(&self) -> f64;
    fn y(&self, out: &mut [f64]);
    fn interpolate(&self, t: f64, out: &mut [f64]) -> Result<(), diffsol::DiffsolError>;
}

/// [`Stepping`] for one diffsol solver type (generic over the equations,
/// which the type names).
macro_rules! impl_stepping {
    ($solver:ty) => {
        impl<'a, E> Stepping for $solver
        where
            E: OdeEquationsImplicit<T = f64, V = V, M = M, C = NalgebraContext> + 'a,
        {
            fn set_stop_time(&mut self, t: f64) -> Result<(), diffsol::DiffsolError> {
                OdeSolverMethod::set_stop_time(self, t)
            }
            fn step(&mut self) -> Result<OdeSolverStopReason<f64>, diffsol::DiffsolError> {
                OdeSolverMethod::step(self)
            }
            fn t(&self) -> f64 {
                self.state().t
            }
            fn y(&self, out: &mut [f64]) {
                let y = self.state().y;
                for (i, o) in out.iter_mut().enumerate() {
                    *o = y[i];
                }
            }
            fn interpolate(&self, t: f64, out: &mut [f64]) -> Result<(), diffsol::DiffsolError> {
                let y = OdeSolverMethod::interpolate(self, t)?;
                for (i, o) in out.iter_mut().enumerate() {
                    *o = y[i];
                }
                Ok(())
            }
        }
    };
}

impl_stepping!(diffsol::Bdf<'a, E, LS>);
impl_stepping!(diffsol::ExplicitRk<'a, E>);

impl SolverState for BdfState<V> {
    fn fresh<E>(problem: &OdeSolverProblem<E>) -> Result<Self, diffsol::DiffsolError>
    where
        E: OdeEquationsImplicit<T = f64, V = V, M = M, C = NalgebraContext>,
    {
        problem.bdf_state::<LS>()
    }
    fn with_solver<E, R>(
        self,
        problem: &OdeSolverProblem<E>,
        f: impl FnOnce(&mut dyn Stepping) -> R,
    ) -> Result<(Self, R), diffsol::DiffsolError>
    where
        E: OdeEquationsImplicit<T = f64, V = V, M = M, C = NalgebraContext>,
    {
        let mut solver = problem.bdf_solver::<LS>(self)?;
        let r = f(&mut solver);
        Ok((solver.into_state(), r))
    }
}

impl SolverState for RkState<V> {
    fn fresh<E>(problem: &OdeSolverProblem<E>) -> Result<Self, diffsol::DiffsolError>
    where
        E: OdeEquationsImplicit<T = f64, V = V, M = M, C = NalgebraContext>,
    {
        problem.rk_state(&Tableau::tsit45())
    }
    fn with_solver<E, R>(
        self,
        problem: &OdeSolverProblem<E>,
        f: impl FnOnce(&mut dyn Stepping) -> R,
    ) -> Result<(Self, R), diffsol::DiffsolError>
    where
        E: OdeEquationsImplicit<T = f64, V = V, M = M, C = NalgebraContext>,
    {
        let mut solver = problem.explicit_rk_solver(self, Tableau::tsit45())?;
        let r = f(&mut solver);
        Ok((solver.into_state(), r))
    }
}

struct DiffsolIntegrator<E, S>
where
    E: OdeEquationsImplicit<T = f64, V = V, M = M, C = NalgebraContext>,
{
    problem: OdeSolverProblem<E>,
    shared: Shared,
    /// `None` until the first advance after a restart.
    state: Option<S>,
    settings: Settings,
    stats: IntegratorStatistics,
}

impl<E, S> Integrator for DiffsolIntegrator<E, S>
where
    E: OdeEquationsImplicit<T = f64, V = V, M = M, C = NalgebraContext> + Send,
    S: SolverState,
{
    fn restart(&mut self, t0: f64) {
        self.state = None;
        self.problem.t0 = t0;
    }

    fn advance(&mut self, t_stop: f64, y: &mut [f64]) -> Result<(Stop, f64), Fmi2Error> {
        let method = self.settings.method;
        let t0 = self.problem.t0;
        let state = match self.state.take() {
            Some(s) => s,
            None => {
                self.stats.restarts += 1;
                S::fresh(&self.problem).map_err(|e| self.error(t0, e.to_string()))?
            }
        };
        let shared = self.shared.clone();
        let completed_needed = self.settings.completed_step_needed;
        let mut steps = 0u64;
        let (state, result) = state
            .with_solver(&self.problem, |solver| {
                run_to(solver, &shared, completed_needed, t_stop, y, &mut steps)
            })
            .map_err(|e| self.error(t0, e.to_string()))?;
        self.stats.steps += steps;
        self.state = Some(state);
        result.map_err(|(t, e)| match lock(&self.shared).error.take() {
            // The FMU's own error is the cause.
            Some(fmu) => fmu,
            None => failed(method, t, e),
        })
    }

    fn statistics(&self) -> IntegratorStatistics {
        self.stats
    }
}

impl<E, S> DiffsolIntegrator<E, S>
where
    E: OdeEquationsImplicit<T = f64, V = V, M = M, C = NalgebraContext>,
{
    fn error(&self, t: f64, message: String) -> Fmi2Error {
        match lock(&self.shared).error.take() {
            Some(fmu) => fmu,
            None => failed(self.settings.method, t, message),
        }
    }
}

/// Steps `solver` until `t_stop`, a root, or a step event / termination
/// request from `fmi2CompletedIntegratorStep`.
fn run_to(
    solver: &mut dyn Stepping,
    shared: &Shared,
    completed_needed: bool,
    t_stop: f64,
    y: &mut [f64],
    steps: &mut u64,
) -> Result<(Stop, f64), (f64, String)> {
    if solver.t() < t_stop {
        solver
            .set_stop_time(t_stop)
            .map_err(|e| (solver.t(), e.to_string()))?;
    } else {
        solver.y(y);
        return Ok((Stop::Reached, solver.t()));
    }
    loop {
        let t_prev = solver.t();
        let reason = solver.step().map_err(|e| (solver.t(), e.to_string()))?;
        if let Some(e) = lock(shared).error.as_ref() {
            return Err((solver.t(), e.to_string()));
        }
        match reason {
            OdeSolverStopReason::RootFound(t_root, index) => {
                let t = past_the_crossing(solver, shared, t_prev, t_root, index, y)?;
                return Ok((Stop::StateEvent, t));
            }
            OdeSolverStopReason::InternalTimestep | OdeSolverStopReason::TstopReached => {
                *steps += 1;
                let t = solver.t();
                solver.y(y);
                if completed_needed {
                    let mut m = lock(shared);
                    if !m.set_point(t, y) {
                        let e = m.error.as_ref().map(|e| e.to_string()).unwrap_or_default();
                        return Err((t, e));
                    }
                    let outcome = match m.inst.completed_integrator_step(true) {
                        Ok(o) => o,
                        Err(e) => {
                            let text = e.to_string();
                            m.error = Some(e);
                            return Err((t, text));
                        }
                    };
                    if outcome.terminate_simulation {
                        return Ok((Stop::Terminate, t));
                    }
                    if outcome.enter_event_mode {
                        return Ok((Stop::StepEvent, t));
                    }
                }
                if reason == OdeSolverStopReason::TstopReached {
                    return Ok((Stop::Reached, t));
                }
            }
        }
    }
}

/// The first time at or after `t_root` (diffsol's root, within the last
/// step `(t_prev, solver.t()]`) where indicator `index` has strictly the
/// other sign than at `t_prev`, with the states there in `y`.
///
/// diffsol's secant iteration may stop exactly on `z = 0` (it did on the
/// feeder: a temperature reached its threshold 20.25 to the bit). An FMU
/// whose relation is strict (`theta > theta_max`) then sees no change, and
/// after the restart diffsol counts no sign change from a zero start
/// (`g0 * g1 < 0`), so the crossing would be lost for good. The root is
/// pushed forward by doubling steps from a few ulps until it is past.
fn past_the_crossing(
    solver: &mut dyn Stepping,
    shared: &Shared,
    t_prev: f64,
    t_root: f64,
    index: usize,
    y: &mut [f64],
) -> Result<f64, (f64, String)> {
    let t_end = solver.t();
    let nz = lock(shared).nz;
    if index >= nz {
        solver
            .interpolate(t_root, y)
            .map_err(|e| (t_root, e.to_string()))?;
        return Ok(t_root);
    }
    let mut z = vec![0.0; nz];
    let mut indicator_at = |t: f64, y: &mut [f64]| -> Result<f64, (f64, String)> {
        if t >= t_end {
            solver.y(y);
        } else {
            solver.interpolate(t, y).map_err(|e| (t, e.to_string()))?;
        }
        let mut m = lock(shared);
        m.indicators(t.min(t_end), y, &mut z);
        if let Some(e) = m.error.as_ref() {
            return Err((t, e.to_string()));
        }
        Ok(z[index])
    };
    let before = indicator_at(t_prev, y)?;
    let mut t = t_root;
    let mut delta = 4.0 * f64::EPSILON * t_root.abs().max(1.0);
    loop {
        let now = indicator_at(t, y)?;
        if now * before < 0.0 || t >= t_end {
            return Ok(t.min(t_end));
        }
        t = (t_root + delta).min(t_end);
        delta *= 2.0;
    }
}
