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
//! * `serve_worker`: the interpreter as an FMU isolation worker.

mod core;
mod env;
mod errors;
mod spec;
mod vector;

use pyo3::prelude::*;

/// Serve one parent as an FMU isolation worker (`args` ends with the
/// socket path): `python -m tclrl._worker`, started by an isolated
/// environment. Returns the exit status.
#[pyfunction]
fn serve_worker(py: Python<'_>, args: Vec<std::ffi::OsString>) -> i32 {
    let code = py.detach(|| fmu_worker::worker_main(args));
    if code == std::process::ExitCode::SUCCESS {
        0
    } else {
        2
    }
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_class::<spec::PySpec>()?;
    m.add_class::<env::PyEnv>()?;
    m.add_class::<vector::PyVecEnv>()?;
    m.add_function(wrap_pyfunction!(env::rust_step_loop, m)?)?;
    m.add_function(wrap_pyfunction!(serve_worker, m)?)?;
    m.add("TclrlError", py.get_type::<errors::TclrlError>())?;
    m.add("ConfigError", py.get_type::<errors::ConfigError>())?;
    m.add("ModelError", py.get_type::<errors::ModelError>())?;
    m.add("SimulationError", py.get_type::<errors::SimulationError>())?;
    m.add("ResetNeeded", py.get_type::<errors::ResetNeeded>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
