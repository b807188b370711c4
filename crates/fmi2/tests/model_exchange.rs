//! The Model Exchange calls on the first-order fixture (`der(x) = -k x + u`,
//! one state, no event indicators): phase checks, array lengths and the
//! values they pass, before any driver is involved.

mod common;

use common::{fixture_fmu, Md, TestFmu, Variant};
use fmi2::{Fmi2Error, Fmu, InstanceOptions, ModelExchangeInstance, Phase};

fn open() -> (TestFmu, Fmu) {
    let file = fixture_fmu(
        Variant::FirstOrder,
        &Md {
            model_exchange: true,
            ..Md::default()
        },
    );
    let fmu = Fmu::open(&file.path).unwrap();
    (file, fmu)
}

fn instantiated(fmu: &Fmu) -> ModelExchangeInstance {
    fmu.instantiate_model_exchange("me", InstanceOptions::default())
        .unwrap()
}

fn wrong_phase(result: Result<impl std::fmt::Debug, Fmi2Error>, call: &str, in_phase: Phase) {
    match result {
        Err(Fmi2Error::WrongPhase { operation, phase }) => {
            assert!(operation.contains(call), "{operation} for {call}");
            assert_eq!(phase, in_phase, "{call}");
        }
        other => panic!("{call} in {in_phase:?}: expected WrongPhase, got {other:?}"),
    }
}

#[test]
fn continuous_time_calls_are_refused_before_initialisation_and_in_event_mode() {
    let (_f, fmu) = open();
    let mut inst = instantiated(&fmu);
    let mut one = [0.0];
    wrong_phase(
        inst.get_derivatives(&mut one),
        "fmi2GetDerivatives",
        Phase::Instantiated,
    );
    wrong_phase(
        inst.get_continuous_states(&mut one),
        "fmi2GetContinuousStates",
        Phase::Instantiated,
    );
    wrong_phase(inst.set_time(1.0), "fmi2SetTime", Phase::Instantiated);
    wrong_phase(
        inst.enter_event_mode(),
        "fmi2EnterEventMode",
        Phase::Instantiated,
    );
    wrong_phase(
        inst.new_discrete_states(),
        "fmi2NewDiscreteStates",
        Phase::Instantiated,
    );
    // Nominals may be read right after instantiation (for the tolerances).
    inst.get_nominals_of_continuous_states(&mut one).unwrap();
    assert_eq!(one, [1.0]);

    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    wrong_phase(
        inst.enter_continuous_time_mode(),
        "fmi2EnterContinuousTimeMode",
        Phase::InitializationMode,
    );
    inst.exit_initialization_mode().unwrap();
    assert_eq!(inst.phase(), Phase::EventMode);
    // Event mode: states are set only in continuous-time mode, and a
    // completed integrator step only comes after one.
    wrong_phase(
        inst.set_continuous_states(&[1.0]),
        "fmi2SetContinuousStates",
        Phase::EventMode,
    );
    wrong_phase(
        inst.completed_integrator_step(true),
        "fmi2CompletedIntegratorStep",
        Phase::EventMode,
    );
    wrong_phase(
        inst.enter_event_mode(),
        "fmi2EnterEventMode",
        Phase::EventMode,
    );
    let info = inst.new_discrete_states().unwrap();
    assert!(!info.new_discrete_states_needed && !info.terminate_simulation);
    inst.enter_continuous_time_mode().unwrap();
    assert_eq!(inst.phase(), Phase::ContinuousTimeMode);
    wrong_phase(
        inst.new_discrete_states(),
        "fmi2NewDiscreteStates",
        Phase::ContinuousTimeMode,
    );
    wrong_phase(
        inst.enter_continuous_time_mode(),
        "fmi2EnterContinuousTimeMode",
        Phase::ContinuousTimeMode,
    );
    inst.terminate().unwrap();
    wrong_phase(inst.set_time(2.0), "fmi2SetTime", Phase::Terminated);
}

#[test]
fn arrays_of_the_wrong_length_are_refused_without_calling_the_fmu() {
    let (_f, fmu) = open();
    let mut inst = instantiated(&fmu);
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    inst.new_discrete_states().unwrap();
    inst.enter_continuous_time_mode().unwrap();
    let mut two = [0.0; 2];
    let cases: Vec<(&str, &str, Result<(), Fmi2Error>)> = vec![
        (
            "fmi2SetContinuousStates",
            "continuous states",
            inst.set_continuous_states(&[1.0, 2.0]),
        ),
        (
            "fmi2GetDerivatives",
            "continuous states",
            inst.get_derivatives(&mut two),
        ),
        (
            "fmi2GetContinuousStates",
            "continuous states",
            inst.get_continuous_states(&mut []),
        ),
        (
            "fmi2GetEventIndicators",
            "event indicators",
            inst.get_event_indicators(&mut two),
        ),
        (
            "fmi2GetNominalsOfContinuousStates",
            "continuous states",
            inst.get_nominals_of_continuous_states(&mut two),
        ),
    ];
    for (call, what, result) in cases {
        match result {
            Err(e @ Fmi2Error::WrongArrayLength { .. }) => {
                let text = e.to_string();
                assert!(text.contains(call) && text.contains(what), "{text}");
            }
            other => panic!("{call}: expected WrongArrayLength, got {other:?}"),
        }
    }
    // Still usable afterwards: nothing reached the FMU.
    assert_eq!(inst.phase(), Phase::ContinuousTimeMode);
    inst.get_event_indicators(&mut []).unwrap();
}

#[test]
fn states_time_and_inputs_set_give_the_models_derivative() {
    let (_f, fmu) = open();
    let mut inst = instantiated(&fmu);
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.set_value("k", &fmi2::Value::Real(3.0)).unwrap();
    inst.exit_initialization_mode().unwrap();
    inst.new_discrete_states().unwrap();
    inst.enter_continuous_time_mode().unwrap();
    let mut x = [f64::NAN];
    inst.get_continuous_states(&mut x).unwrap();
    assert_eq!(x, [1.0], "x0 = 1 after initialisation");

    inst.set_time(0.25).unwrap();
    assert_eq!(inst.time(), 0.25);
    inst.set_continuous_states(&[0.5]).unwrap();
    // A continuous input is settable in continuous-time mode.
    inst.set_value("u", &fmi2::Value::Real(2.0)).unwrap();
    let mut dx = [f64::NAN];
    inst.get_derivatives(&mut dx).unwrap();
    assert_eq!(dx, [-3.0 * 0.5 + 2.0]);
    inst.get_continuous_states(&mut x).unwrap();
    assert_eq!(x, [0.5]);
    let step = inst.completed_integrator_step(true).unwrap();
    assert!(!step.enter_event_mode && !step.terminate_simulation);
    // The fixture counts completed integrator steps in `steps`.
    let steps = inst.value_reference("steps").unwrap();
    let mut n = [0];
    inst.get_integer(&[steps], &mut n).unwrap();
    assert_eq!(n, [1]);
    // Back through event mode and the state is still there.
    inst.enter_event_mode().unwrap();
    inst.new_discrete_states().unwrap();
    inst.enter_continuous_time_mode().unwrap();
    inst.get_continuous_states(&mut x).unwrap();
    assert_eq!(x, [0.5]);
}
