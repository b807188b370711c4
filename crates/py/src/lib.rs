//! `tclrl._core`, the compiled part of the Python package `tclrl`
//! (python/): Gymnasium environments whose stepping stays in Rust. Thin
//! glue over the libraries: [`env_model`] finds the model, `agent::Env`
//! runs the episode; the Python classes in `python/tclrl/` add only the
//! Gymnasium interface (spaces, seeding conventions).
//!
//! * [`spec`]: `Spec`, an environment with its model resolved and checked.
//! * [`env`]: `Env`, one environment.
//! * [`vector`]: `VecEnv`, several stepped in parallel without the GIL.
//! * [`errors`]: the exception classes; no panic reaches Python.

mod core;
mod env;
mod errors;
mod spec;
mod vector;

use pyo3::prelude::*;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_class::<spec::PySpec>()?;
    m.add_class::<env::PyEnv>()?;
    m.add_class::<vector::PyVecEnv>()?;
    m.add_function(wrap_pyfunction!(env::rust_step_loop, m)?)?;
    m.add("TclrlError", py.get_type::<errors::TclrlError>())?;
    m.add("ConfigError", py.get_type::<errors::ConfigError>())?;
    m.add("ModelError", py.get_type::<errors::ModelError>())?;
    m.add("SimulationError", py.get_type::<errors::SimulationError>())?;
    m.add("ResetNeeded", py.get_type::<errors::ResetNeeded>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
