//! A run of the feeder over a time grid, one sample per communication
//! point (`tclrl simulate`): the same grid as `tclrl fmu simulate`
//! ([`fmi2::TimeGrid`]: points `i * step` computed from `i`, the last one
//! `stop`, steps as point differences).

use fmi2::TimeGrid;
use simulator::Simulator;
use tcl_model::Outputs;

use crate::feeder_simulator::{FeederSimulator, FeederSimulatorError};

/// The feeder at one communication point.
#[derive(Debug, Clone, Copy)]
pub struct Sample<'a> {
    pub time: f64,
    pub outputs: Outputs,
    /// Temperatures and switch states of every TCL, when asked for.
    pub tcls: Option<(&'a [f64], &'a [bool])>,
}

/// Run `feeder` (reset already) over `grid`: `k_in = k_at(t)` held over
/// each step from `t`, every point given to `record` (the initial one
/// included), with the TCLs' states when `with_tcls`.
pub fn simulate<S: Simulator, E: From<FeederSimulatorError>>(
    feeder: &mut FeederSimulator<S>,
    grid: &TimeGrid,
    k_at: impl Fn(f64) -> f64,
    with_tcls: bool,
    mut record: impl FnMut(Sample<'_>) -> Result<(), E>,
) -> Result<(), E> {
    for i in 0..=grid.n_steps {
        let time = grid.point(i);
        let outputs = feeder.outputs()?;
        let states = if with_tcls {
            Some((feeder.temperatures()?, feeder.switch_states()?))
        } else {
            None
        };
        record(Sample {
            time,
            outputs,
            tcls: states.as_ref().map(|(t, o)| (t.as_slice(), o.as_slice())),
        })?;
        if i == grid.n_steps {
            break;
        }
        feeder.set_k(k_at(time))?;
        feeder.step(grid.step_size(i))?;
    }
    Ok(())
}
