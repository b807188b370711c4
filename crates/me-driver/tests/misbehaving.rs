//! Model Exchange FMUs that fail or misbehave during the run: the driver
//! stops with an error that names the cause, on both methods, and never
//! loops forever or panics.

mod common;

use fmi2::{Interface, SimulationSpec};
use me_driver::{DriverOptions, Method};

fn run_err(fmu: &std::path::Path, stop: f64, step: f64, method: Method) -> String {
    let result = common::simulate(
        fmu,
        SimulationSpec {
            interface: Some(Interface::ModelExchange),
            stop_time: Some(stop),
            step_size: Some(step),
            relative_tolerance: Some(1e-8),
            ..SimulationSpec::default()
        },
        None,
        DriverOptions {
            method,
            ..DriverOptions::default()
        },
    );
    match result {
        Ok(r) => panic!(
            "{} {method}: expected an error, the run ended at t = {:?}",
            fmu.display(),
            r.time.last()
        ),
        Err(e) => {
            let text = e.to_string();
            eprintln!("{method}: {text}");
            text
        }
    }
}

#[test]
fn an_fmu_error_in_get_derivatives_ends_the_run_naming_the_call() {
    let fmu = common::model_fmu_variant("decay", &["FAIL_DERIVATIVES_AT=1.0"]);
    for method in [Method::Bdf, Method::Tsit45] {
        let text = run_err(&fmu, 3.0, 0.1, method);
        assert!(text.contains("fmi2GetDerivatives"), "{method}: {text}");
    }
}

#[test]
fn nan_derivatives_end_the_run_with_an_integrator_error() {
    let fmu = common::model_fmu_variant("decay", &["NAN_DERIVATIVES_AT=1.0"]);
    for method in [Method::Bdf, Method::Tsit45] {
        let text = run_err(&fmu, 3.0, 0.1, method);
        assert!(
            text.contains(&format!("{method} integrator failed")),
            "{method}: {text}"
        );
    }
}

#[test]
fn an_event_that_recurs_without_time_advancing_is_reported_as_chattering() {
    let fmu = common::model_fmu_variant("terminate", &["CHATTER"]);
    for method in [Method::Bdf, Method::Tsit45] {
        let text = run_err(&fmu, 1.0, 0.01, method);
        assert!(
            text.contains("events in a row without time advancing"),
            "{method}: {text}"
        );
    }
}

#[test]
fn an_event_iteration_that_never_settles_is_cut_off_with_an_error() {
    let fmu = common::model_fmu_variant("stair", &["ENDLESS_ITERATION"]);
    for method in [Method::Bdf, Method::Tsit45] {
        let text = run_err(&fmu, 3.0, 0.1, method);
        assert!(
            text.contains("the event iteration did not converge"),
            "{method}: {text}"
        );
    }
}
