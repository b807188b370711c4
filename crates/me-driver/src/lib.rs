//! Model Exchange FMUs stepped like Co-Simulation ones.
//!
//! [`ModelExchangeDriver`] owns an `fmi2::ModelExchangeInstance` and an ODE
//! solver and implements [`fmi2::Stepper`] (`step(t, h) -> StepOutcome`,
//! values by value reference, reset), so fmi2's simulation loop
//! (`fmi2::simulation::run`, as `tclrl fmu simulate --interface me` runs
//! it) and the environments drive either interface through [`AnyInstance`].
//!
//! The solvers are [diffsol](https://crates.io/crates/diffsol)'s (pure
//! Rust, MIT): [`Method::Bdf`] (variable order 1-5, for stiff models, the
//! method of fmpy's CVode) and [`Method::Tsit45`] (explicit Tsitouras 5(4)
//! with error control, for non-stiff ones), both with dense output and
//! root finding for the event indicators. Why diffsol and not SUNDIALS:
//! the workspace forbids `unsafe` outside fmi2's FFI module, and diffsol
//! installs from crates.io with no system library (docs/benchmarks.md and
//! the crate README give build times).
//!
//! ```no_run
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use fmi2::Stepper;
//! let fmu = fmi2::Fmu::open("bouncing_ball.fmu")?;
//! let mut ball = me_driver::ModelExchangeDriver::instantiate(
//!     &fmu, "ball", Default::default(), me_driver::DriverOptions::default())?;
//! ball.setup_experiment(None, 0.0, None)?;
//! ball.enter_initialization_mode()?;
//! ball.exit_initialization_mode()?;
//! for i in 0..100 {
//!     let outcome = ball.step(i as f64 * 0.01, 0.01)?;
//! #   let _ = outcome;
//! }
//! # Ok(()) }
//! ```

mod any;
mod driver;
mod integrator;

pub use any::{AnyInstance, AnyState};
pub use driver::{DriverState, DriverStatistics, ModelExchangeDriver};
pub use integrator::IntegratorStatistics;

use fmi2::Fmi2Error;
use serde::{Deserialize, Serialize};

/// The relative tolerance when neither the options nor the FMU's
/// `DefaultExperiment` give one (fmpy's default too).
pub const DEFAULT_RELATIVE_TOLERANCE: f64 = 1e-5;

/// The integration method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub enum Method {
    /// Variable-order BDF (1-5) with Newton iterations on a dense
    /// finite-difference Jacobian: for stiff models; the default, as
    /// fmpy's CVode.
    #[default]
    Bdf,
    /// Explicit Runge-Kutta 5(4) (Tsitouras) with error control: cheaper
    /// per step for non-stiff models; fails (step limit) on stiff ones.
    Tsit45,
}

impl Method {
    /// The name used on the command line (`bdf`, `tsit45`).
    pub fn name(self) -> &'static str {
        match self {
            Method::Bdf => "bdf",
            Method::Tsit45 => "tsit45",
        }
    }
}

/// A name that is none of [`Method`]'s.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown integration method '{name}' (expected bdf or tsit45)")]
pub struct UnknownMethod {
    /// The name given.
    pub name: String,
}

impl std::str::FromStr for Method {
    type Err = UnknownMethod;
    fn from_str(s: &str) -> Result<Self, UnknownMethod> {
        match s {
            "bdf" => Ok(Method::Bdf),
            "tsit45" => Ok(Method::Tsit45),
            other => Err(UnknownMethod { name: other.into() }),
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// How a [`ModelExchangeDriver`] integrates (all in one place; data, so
/// that a worker process can be told).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DriverOptions {
    /// The method.
    pub method: Method,
    /// Relative tolerance (default: the tolerance given to
    /// `fmi2SetupExperiment`, else [`DEFAULT_RELATIVE_TOLERANCE`]).
    pub relative_tolerance: Option<f64>,
    /// Absolute tolerance for every state (default: the relative tolerance
    /// times each state's nominal value).
    pub absolute_tolerance: Option<f64>,
    /// Internal solver steps allowed in one communication step (a guard
    /// against a model that needs absurdly small steps).
    pub max_steps_per_communication_step: usize,
}

impl Default for DriverOptions {
    fn default() -> Self {
        DriverOptions {
            method: Method::default(),
            relative_tolerance: None,
            absolute_tolerance: None,
            max_steps_per_communication_step: 100_000,
        }
    }
}

impl DriverOptions {
    fn check(&self) -> Result<(), Fmi2Error> {
        let bad = |what: &str, x: f64| Fmi2Error::IntegrationFailed {
            method: self.method.name(),
            time: 0.0,
            message: format!("the {what} must be a positive number, not {x}"),
        };
        if let Some(r) = self.relative_tolerance {
            if !(r.is_finite() && r > 0.0) {
                return Err(bad("relative tolerance", r));
            }
        }
        if let Some(a) = self.absolute_tolerance {
            if !(a.is_finite() && a > 0.0) {
                return Err(bad("absolute tolerance", a));
            }
        }
        if self.max_steps_per_communication_step == 0 {
            return Err(bad("step limit", 0.0));
        }
        Ok(())
    }
}
