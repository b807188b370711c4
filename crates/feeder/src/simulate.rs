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

#[cfg(test)]
mod tests {
    use super::*;
    use tcl_model::{Feeder, FeederParams, NativeFeeder};

    fn run(stop: f64, step: f64) -> (FeederSimulator<NativeFeeder>, Vec<f64>, Vec<Outputs>) {
        let mut f = FeederSimulator::new(NativeFeeder::new(4)).unwrap();
        f.reset(Some(2)).unwrap();
        let grid = TimeGrid::new(0.0, stop, step).unwrap();
        let (mut times, mut outputs) = (Vec::new(), Vec::new());
        simulate(
            &mut f,
            &grid,
            |t| if t < 1.0 { 2.0 } else { 7.0 },
            true,
            |s: Sample<'_>| -> Result<(), FeederSimulatorError> {
                let (theta, on) = s.tcls.expect("asked for the TCLs");
                assert_eq!((theta.len(), on.len()), (4, 4));
                times.push(s.time);
                outputs.push(s.outputs);
                Ok(())
            },
        )
        .unwrap();
        (f, times, outputs)
    }

    #[test]
    fn samples_are_the_grid_points_and_the_last_step_ends_at_stop() {
        let (f, times, _) = run(2.0, 0.7);
        assert_eq!(times, [0.0, 0.7, 1.4, 2.0]);
        assert!((f.time() - 2.0).abs() < 1e-12, "{}", f.time());
        assert_eq!(f.simulator().feeder().k(), 7.0, "k held from t = 1.4");
        let (_, times, _) = run(2.1, 0.7);
        assert_eq!(times, [0.0, 0.7, 1.4, 2.1]);
    }

    #[test]
    fn the_native_run_is_the_feeder_models_own_trajectory() {
        let (_, times, outputs) = run(3.0, 0.5);
        let mut model = Feeder::new(FeederParams::new(4));
        model.reset(Some(2)).unwrap();
        let mut expected = vec![model.outputs()];
        for w in times.windows(2) {
            model.set_k(if w[0] < 1.0 { 2.0 } else { 7.0 }).unwrap();
            model.advance(w[1] - w[0]).unwrap();
            expected.push(model.outputs());
        }
        assert_eq!(outputs, expected);
    }
}
