//! How a step can end: completed, the FMU terminating itself, a discard
//! without termination, an asynchronous (pending) step, or a step FMI 2.0
//! forbids. C fixtures built at test time (tests/fixtures/first_order.c).

mod common;

use common::{fixture_fmu, Md, TestFmu, Variant};
use fmi2::{CoSimulationInstance, Fmi2Error, Fmu, Phase, StepOutcome};

fn initialised(variant: Variant) -> (TestFmu, Fmu, CoSimulationInstance) {
    let file = fixture_fmu(variant, &Md::default());
    let fmu = Fmu::open(&file.path).unwrap();
    let mut inst = fmu.instantiate("outcomes", false, false).unwrap();
    inst.setup_experiment(None, 0.0, Some(10.0)).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    (file, fmu, inst)
}

#[test]
fn an_fmu_that_terminates_itself_ends_the_step_with_its_last_successful_time() {
    let (_f, _fmu, mut inst) = initialised(Variant::TerminatesAt095);
    let h = 0.1;
    for i in 0..9 {
        assert_eq!(
            inst.step(i as f64 * h, h).unwrap(),
            StepOutcome::Completed,
            "step {i}"
        );
    }
    let outcome = inst.step(9.0 * h, h).unwrap();
    assert_eq!(
        outcome,
        StepOutcome::Terminated {
            last_successful_time: 0.95
        }
    );
    assert_eq!(inst.time(), 0.95);
    assert_eq!(inst.terminated_by_fmu(), Some(0.95));
    // The state at the end condition is readable: x = exp(-0.95) (RK4).
    let x = inst.get_real_by_name("x").unwrap();
    assert!((x - (-0.95f64).exp()).abs() < 1e-9, "x = {x}");
    assert_eq!(inst.get_integer_by_name("steps").unwrap(), 10);
    // No step after that reaches the FMU.
    let err = inst.step(0.95, h).unwrap_err();
    assert!(
        matches!(err, Fmi2Error::FmuTerminated { time, .. } if time == 0.95),
        "{err:?}"
    );
    assert_eq!(inst.get_integer_by_name("steps").unwrap(), 10);
    assert!(err
        .to_string()
        .contains("terminated the simulation itself at t = 0.95"));
    inst.terminate().unwrap();
    // A reset starts over.
    inst.reset().unwrap();
    assert_eq!(inst.terminated_by_fmu(), None);
}

#[test]
fn do_step_reports_self_termination_as_a_typed_error() {
    let (_f, _fmu, mut inst) = initialised(Variant::TerminatesAt095);
    inst.do_step(0.0, 0.5).unwrap();
    let err = inst.do_step(0.5, 0.5).unwrap_err();
    match &err {
        Fmi2Error::FmuTerminated { time, messages } => {
            assert_eq!(*time, 0.95);
            assert!(
                messages.iter().any(|m| m.contains("end condition reached")),
                "{messages:?}"
            );
        }
        other => panic!("expected FmuTerminated, got {other:?}"),
    }
    // Terminated, not failed: the instance can still be terminated cleanly.
    assert_eq!(inst.phase(), Phase::StepMode);
    inst.terminate().unwrap();
}

#[test]
fn a_discard_without_termination_is_an_error_naming_the_time_and_the_fmu_log() {
    let (_f, _fmu, mut inst) = initialised(Variant::DiscardsAtOne);
    for i in 0..4 {
        assert_eq!(
            inst.step(i as f64 * 0.25, 0.25).unwrap(),
            StepOutcome::Completed
        );
    }
    let err = inst.step(1.0, 0.25).unwrap_err();
    match &err {
        Fmi2Error::StepDiscarded {
            time,
            step_size,
            last_successful_time,
            messages,
        } => {
            assert_eq!((*time, *step_size), (1.0, 0.25));
            assert_eq!(*last_successful_time, Some(1.0));
            assert!(
                messages
                    .iter()
                    .any(|m| m.contains("rejected: tolerance not met")),
                "{messages:?}"
            );
        }
        other => panic!("expected StepDiscarded, got {other:?}"),
    }
    let text = err.to_string();
    assert!(
        text.contains("fmi2Discard at t = 1 ") && text.contains("without terminating"),
        "{text}"
    );
    assert!(text.contains("tolerance not met"), "{text}");
    assert_eq!(inst.terminated_by_fmu(), None);
}

#[test]
fn a_pending_step_is_cancelled_and_reported_as_unsupported_asynchronous_stepping() {
    let (_f, _fmu, mut inst) = initialised(Variant::Pending);
    let err = inst.step(0.0, 0.1).unwrap_err();
    match &err {
        Fmi2Error::AsynchronousStep {
            time,
            declared_asynchronous,
            messages,
        } => {
            assert_eq!(*time, 0.0);
            assert!(!declared_asynchronous);
            assert!(
                messages
                    .iter()
                    .any(|m| m.contains("continues asynchronously")),
                "{messages:?}"
            );
            // fmi2CancelStep was called before the report (the fixture logs it).
            assert!(
                messages
                    .iter()
                    .any(|m| m.contains("asynchronous step cancelled")),
                "{messages:?}"
            );
        }
        other => panic!("expected AsynchronousStep, got {other:?}"),
    }
    let text = err.to_string();
    assert!(
        text.contains("fmi2Pending") && text.contains("canRunAsynchronuously"),
        "{text}"
    );
    assert_eq!(inst.phase(), Phase::Failed);
    assert!(matches!(
        inst.step(0.0, 0.1),
        Err(Fmi2Error::WrongPhase { .. })
    ));
}

#[test]
fn zero_negative_and_nan_steps_never_reach_the_fmu() {
    let (_f, _fmu, mut inst) = initialised(Variant::FirstOrder);
    for (t, h) in [(0.0, 0.0), (0.0, -0.0), (0.0, -0.1), (0.0, f64::NAN)] {
        let err = inst.step(t, h).unwrap_err();
        assert!(
            matches!(err, Fmi2Error::InvalidStep { .. }),
            "{t}, {h}: {err:?}"
        );
        assert!(matches!(
            inst.do_step(t, h),
            Err(Fmi2Error::InvalidStep { .. })
        ));
    }
    assert_eq!(inst.get_integer_by_name("steps").unwrap(), 0);
    assert_eq!(inst.step(0.0, 0.1).unwrap(), StepOutcome::Completed);
}
