//! Checking an FMU: [`validate_fmu`] (static: the archive and every check
//! of [`ModelDescription::validate`], without loading any code) and
//! [`smoke_test`] (dynamic: the life cycle of one instance, each call's
//! status reported).

use std::path::Path;
use std::sync::{Arc, Mutex};

use crate::archive::OpenOptions;
use crate::error::Fmi2Error;
use crate::ffi::Interface;
use crate::fmu::{Fmu, InstanceOptions};
use crate::fmu_archive::{duplicate_problems, read_listing};
use crate::instance::{CoSimulationInstance, ModelExchangeInstance, StepOutcome};
use crate::model_description::{ModelDescription, Problem};
use crate::simulation::{SimulationPlan, SimulationSpec};

/// Every problem of the FMU at `path` found without loading its code: the
/// archive's entry names (backslashes, identical duplicates; hostile
/// names, conflicting duplicates, oversized archives and a missing
/// `modelDescription.xml` are errors, as for opening), the model
/// description's checks, and the source files it lists.
///
/// An empty list means the FMU passed. Problems about the description carry
/// the XML line of their element.
pub fn validate_fmu(path: impl AsRef<Path>) -> Result<Vec<Problem>, Fmi2Error> {
    let listing = read_listing(path.as_ref(), &OpenOptions::default())?;
    let (entries, xml) = (listing.entries, listing.xml);
    let mut problems = duplicate_problems(&listing.identical_duplicates);
    for e in &entries {
        if e.contains('\\') {
            problems.push(Problem::unplaced(format!(
                "archive entry \"{e}\" has a backslash in its path (zip paths use '/')"
            )));
        }
    }
    let validated = ModelDescription::validate_detailed(&xml);
    problems.extend(validated.problems);
    if let (Some(md), Some((line, column))) = (&validated.md, validated.co_simulation) {
        if let Some(cs) = &md.co_simulation {
            for file in &cs.source_files {
                let wanted = format!("sources/{file}");
                if !entries.iter().any(|e| e.trim_start_matches("./") == wanted) {
                    problems.push(Problem::at(
                        line,
                        column,
                        format!(
                            "<CoSimulation> lists the source file \"{file}\", but the archive \
                             has no {wanted}"
                        ),
                        false,
                    ));
                }
            }
        }
    }
    Ok(problems)
}

/// One FMI call of a [`smoke_test`], as the call trace shows it:
/// `fmi2DoStep(currentCommunicationPoint=0, ...) -> fmi2OK`.
pub type SmokeCall = String;

/// What [`smoke_test`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct SmokeTest {
    /// Every FMI call made, with its arguments and status, in order.
    pub calls: Vec<SmokeCall>,
    /// The first failure (a call that returned an error status, or could
    /// not be made), `None` if the whole cycle passed.
    pub failure: Option<String>,
}

/// Loads the FMU and runs one instance through its life cycle:
/// instantiate, set up, initialise, `steps` communication steps (the
/// default experiment's, see [`SimulationPlan::new`]), `fmi2Reset`, set up
/// and initialise again, one step, terminate, free. Each call's status is
/// in [`SmokeTest::calls`]. An FMU with Model Exchange only goes through
/// that interface's calls instead (initialise, event iteration, one
/// evaluation in continuous-time mode, an event, reset, terminate). The
/// FMU's code runs: this is not for FMUs you do not trust.
pub fn smoke_test(path: impl AsRef<Path>, steps: u64) -> Result<SmokeTest, Fmi2Error> {
    let fmu = Fmu::open(path)?;
    Ok(smoke_test_fmu(&fmu, steps, InstanceOptions::default()))
}

/// [`smoke_test`] of an opened FMU, instantiated with `options`: their
/// call logger, if any, also gets each call as it is made (a caller that
/// may not survive the FMU sees how far it got), their message handler the
/// FMU's messages.
pub fn smoke_test_fmu(fmu: &Fmu, steps: u64, options: InstanceOptions) -> SmokeTest {
    let calls = Arc::new(Mutex::new(Vec::new()));
    let log = calls.clone();
    let mut also = options.call_logger;
    let options = InstanceOptions {
        call_logger: Some(Box::new(move |line| {
            if let Some(also) = also.as_mut() {
                also(line);
            }
            log.lock()
                .unwrap_or_else(|p| p.into_inner())
                .push(line.to_string())
        })),
        ..options
    };
    // The Co-Simulation interface when there is one; else the Model
    // Exchange calls, without integration (no solver here).
    let failure = if fmu.interfaces().first() == Some(&Interface::ModelExchange) {
        match fmu.instantiate_model_exchange("smoke_test", options) {
            Ok(mut inst) => {
                let result = life_cycle_me(fmu, &mut inst);
                drop(inst);
                result.err()
            }
            Err(e) => Some(error_text::chain(&e)),
        }
    } else {
        match fmu.instantiate_with("smoke_test", options) {
            Ok(mut inst) => {
                let result = life_cycle(fmu, &mut inst, steps.max(1));
                drop(inst); // fmi2FreeInstance, traced
                result.err()
            }
            Err(e) => Some(error_text::chain(&e)),
        }
    };
    let calls = std::mem::take(&mut *calls.lock().unwrap_or_else(|p| p.into_inner()));
    SmokeTest { calls, failure }
}

fn life_cycle(fmu: &Fmu, inst: &mut CoSimulationInstance, steps: u64) -> Result<(), String> {
    let plan = SimulationPlan::new(fmu.model_description(), &SimulationSpec::default())
        .map_err(|e| error_text::chain(&e))?;
    cycle(inst, &plan, steps).map_err(|e| error_text::chain(&e))
}

/// The Model Exchange life cycle: initialise, event iteration,
/// continuous-time mode, read states, derivatives, indicators and nominals,
/// set time and states back, one completed integrator step, an event,
/// reset, initialise again, terminate.
fn life_cycle_me(fmu: &Fmu, inst: &mut ModelExchangeInstance) -> Result<(), String> {
    let plan = SimulationPlan::new(
        fmu.model_description(),
        &SimulationSpec {
            interface: Some(Interface::ModelExchange),
            ..SimulationSpec::default()
        },
    )
    .map_err(|e| error_text::chain(&e))?;
    let run = |inst: &mut ModelExchangeInstance| -> Result<(), Fmi2Error> {
        let nx = inst.number_of_continuous_states();
        let nz = inst.number_of_event_indicators();
        let (mut x, mut dx, mut z, mut nominal) =
            (vec![0.0; nx], vec![0.0; nx], vec![0.0; nz], vec![0.0; nx]);
        inst.setup_experiment(plan.tolerance, plan.grid.start, Some(plan.grid.stop))?;
        inst.enter_initialization_mode()?;
        inst.exit_initialization_mode()?;
        for _ in 0..100 {
            if !inst.new_discrete_states()?.new_discrete_states_needed {
                break;
            }
        }
        inst.enter_continuous_time_mode()?;
        inst.get_continuous_states(&mut x)?;
        inst.get_nominals_of_continuous_states(&mut nominal)?;
        inst.set_time(plan.grid.start)?;
        inst.set_continuous_states(&x)?;
        inst.get_derivatives(&mut dx)?;
        inst.get_event_indicators(&mut z)?;
        inst.completed_integrator_step(true)?;
        inst.enter_event_mode()?;
        inst.new_discrete_states()?;
        inst.reset()?;
        inst.setup_experiment(plan.tolerance, plan.grid.start, Some(plan.grid.stop))?;
        inst.enter_initialization_mode()?;
        inst.exit_initialization_mode()?;
        inst.terminate()
    };
    run(inst).map_err(|e| error_text::chain(&e))
}

fn cycle(
    inst: &mut CoSimulationInstance,
    plan: &SimulationPlan,
    steps: u64,
) -> Result<(), Fmi2Error> {
    initialise(inst, plan)?;
    run_steps(inst, plan, steps)?;
    inst.reset()?;
    initialise(inst, plan)?;
    run_steps(inst, plan, 1)?;
    inst.terminate()
}

fn initialise(inst: &mut CoSimulationInstance, plan: &SimulationPlan) -> Result<(), Fmi2Error> {
    inst.setup_experiment(plan.tolerance, plan.grid.start, Some(plan.grid.stop))?;
    inst.enter_initialization_mode()?;
    inst.exit_initialization_mode()
}

fn run_steps(
    inst: &mut CoSimulationInstance,
    plan: &SimulationPlan,
    n: u64,
) -> Result<(), Fmi2Error> {
    let grid = plan.grid;
    for i in 0..n.min(grid.n_steps) {
        if let StepOutcome::Terminated { .. } = inst.step(grid.point(i), grid.step_size(i))? {
            break;
        }
    }
    Ok(())
}
