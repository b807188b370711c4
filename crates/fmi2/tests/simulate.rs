//! End-to-end: instantiate the C fixtures and drive them through the safe API.

mod common;

use std::sync::{Mutex, OnceLock};

use common::{fixture_fmu, Md, TestFmu, Variant};
use fmi2::{
    Causality, CoSimulationInstance, Fmi2Error, Fmi2Status, Fmu, Phase, Variability, VariableType,
};

fn open(variant: Variant, md: &Md) -> (TestFmu, Fmu) {
    let file = fixture_fmu(variant, md);
    let fmu = Fmu::open(&file.path).unwrap();
    (file, fmu)
}

fn initialised(fmu: &Fmu, name: &str, logging: bool) -> CoSimulationInstance {
    let mut inst = fmu.instantiate(name, false, logging).unwrap();
    inst.setup_experiment(None, 0.0, Some(10.0)).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    inst
}

#[test]
fn model_description_is_parsed_into_typed_fields() {
    let (_f, fmu) = open(Variant::FirstOrder, &Md::default());
    let md = fmu.model_description();
    assert_eq!(md.model_name, "FirstOrder");
    assert_eq!(md.guid, common::GUID);
    let cs = md.co_simulation.as_ref().unwrap();
    assert_eq!(cs.model_identifier, "first_order");
    assert!(cs.can_get_and_set_fmu_state && cs.can_handle_variable_communication_step_size);
    assert_eq!(cs.source_files, vec!["first_order.c".to_string()]);
    assert_eq!(md.log_categories.len(), 3);
    assert_eq!(md.default_experiment.unwrap().step_size, Some(0.1));
    assert_eq!(md.model_structure.outputs.len(), 4);
    let u = fmu.variable("u").unwrap();
    assert_eq!(
        (u.causality, u.variability, u.initial),
        (Causality::Input, Variability::Continuous, None)
    );
    assert_eq!(
        fmu.variable("flag").unwrap().variability,
        Variability::Discrete
    );
    assert_eq!(
        fmu.variable("color").unwrap().variable_type(),
        VariableType::Enumeration
    );
    assert_eq!(fmu.platforms(), &["linux64".to_string()]);
}

#[test]
fn first_order_decay_matches_exp_minus_t() {
    let (_f, fmu) = open(Variant::FirstOrder, &Md::default());
    let mut inst = initialised(&fmu, "decay", false);
    let x = inst.value_reference("x").unwrap();
    let mut value = [0.0];
    let h = 0.1;
    let mut worst: f64 = 0.0;
    for n in 0..50 {
        inst.do_step(n as f64 * h, h).unwrap();
        inst.get_real(&[x], &mut value).unwrap();
        let t = (n + 1) as f64 * h;
        assert!((inst.time() - t).abs() < 1e-12);
        worst = worst.max((value[0] - (-t).exp()).abs());
    }
    // RK4 with dt = 0.01: global error ~3e-11 (fmpy 0.3.32 driving the same
    // fixture with the same steps measured 3.09e-11).
    assert!(worst < 1e-10, "max |x - exp(-t)| = {worst:e}");
    eprintln!("max |x - exp(-t)| over 50 steps: {worst:e}");
    assert_eq!(inst.get_integer_by_name("steps").unwrap(), 50);
    assert!(inst.get_boolean_by_name("positive").unwrap());
}

#[test]
fn parameters_set_before_initialisation_take_effect() {
    let (_f, fmu) = open(Variant::FirstOrder, &Md::default());
    let mut inst = fmu.instantiate("params", false, false).unwrap();
    inst.set_real_by_name("k", 2.0).unwrap();
    inst.set_real_by_name("x0", 3.0).unwrap();
    inst.setup_experiment(Some(1e-6), 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    for n in 0..10 {
        inst.do_step(n as f64 * 0.1, 0.1).unwrap();
    }
    let x = inst.get_real_by_name("x").unwrap();
    // RK4, k*dt = 0.02: global error ~1e-9.
    assert!((x - 3.0 * (-2.0f64).exp()).abs() < 1e-8, "x = {x}");
    // Tunable parameter in step mode, input in step mode.
    inst.set_real_by_name("gain", 10.0).unwrap();
    inst.set_real_by_name("u", 0.5).unwrap();
    inst.set_integer_by_name("color", 2).unwrap();
    inst.set_boolean_by_name("flag", true).unwrap();
    assert!((inst.get_real_by_name("y").unwrap() - 10.0 * x).abs() < 1e-12);
    assert_eq!(inst.get_integer_by_name("color").unwrap(), 2);
    assert!(inst.get_boolean_by_name("flag").unwrap());
}

#[test]
fn strings_round_trip_before_initialisation() {
    let (_f, fmu) = open(Variant::FirstOrder, &Md::default());
    let mut inst = fmu.instantiate("strings", false, false).unwrap();
    inst.set_string_by_name("label", "renamed").unwrap();
    inst.enter_initialization_mode().unwrap();
    assert_eq!(inst.get_string_by_name("label").unwrap(), "renamed");
    let err = inst.set_string_by_name("label", "with\0nul").unwrap_err();
    assert!(matches!(err, Fmi2Error::NulInString { .. }), "{err:?}");
}

#[test]
fn setting_a_fixed_parameter_in_step_mode_is_refused_naming_it() {
    let (_f, fmu) = open(Variant::FirstOrder, &Md::default());
    let mut inst = initialised(&fmu, "rules", false);
    let err = inst.set_real_by_name("k", 5.0).unwrap_err();
    match &err {
        Fmi2Error::SetNotAllowed {
            name,
            causality,
            variability,
            phase,
            ..
        } => {
            assert_eq!(name, "k");
            assert_eq!(*causality, Causality::Parameter);
            assert_eq!(*variability, Variability::Fixed);
            assert_eq!(*phase, Phase::StepMode);
        }
        other => panic!("expected SetNotAllowed, got {other:?}"),
    }
    let text = err.to_string();
    assert!(
        text.contains("'k'") && text.contains("parameter") && text.contains("StepMode"),
        "{text}"
    );
    // The by-vr setter applies the same rule.
    let k = inst.value_reference("k").unwrap();
    assert!(matches!(
        inst.set_real(&[k], &[5.0]),
        Err(Fmi2Error::SetNotAllowed { .. })
    ));
}

#[test]
fn setting_an_output_or_a_constant_is_always_refused() {
    let (_f, fmu) = open(Variant::FirstOrder, &Md::default());
    let mut inst = fmu.instantiate("rules", false, false).unwrap();
    for name in ["x", "y", "pi", "time"] {
        let err = inst.set_real_by_name(name, 1.0).unwrap_err();
        assert!(
            matches!(&err, Fmi2Error::SetNotAllowed { name: n, .. } if n == name),
            "{name}: {err:?}"
        );
    }
    let err = inst.set_real_by_name("y", 1.0).unwrap_err();
    assert!(err.to_string().contains("output"), "{err}");
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    assert!(matches!(
        inst.set_real_by_name("x", 1.0),
        Err(Fmi2Error::SetNotAllowed { .. })
    ));
}

#[test]
fn wrong_types_unknown_vrs_and_length_mismatches_are_refused() {
    let (_f, fmu) = open(Variant::FirstOrder, &Md::default());
    let mut inst = initialised(&fmu, "checks", false);
    assert!(matches!(
        inst.get_real_by_name("steps"),
        Err(Fmi2Error::TypeMismatch {
            expected: VariableType::Real,
            actual: VariableType::Integer,
            ..
        })
    ));
    let mut v = [0.0];
    assert!(matches!(
        inst.get_real(&[42], &mut v),
        Err(Fmi2Error::UnknownValueReference { vr: 42, .. })
    ));
    let mut two = [0.0; 2];
    assert!(matches!(
        inst.get_real(&[0], &mut two),
        Err(Fmi2Error::LengthMismatch { .. })
    ));
    assert!(matches!(
        inst.get_real_by_name("nope"),
        Err(Fmi2Error::UnknownVariable { .. })
    ));
}

#[test]
fn calls_out_of_phase_are_refused_before_reaching_the_fmu() {
    let (_f, fmu) = open(Variant::FirstOrder, &Md::default());
    let mut inst = fmu.instantiate("phases", false, false).unwrap();
    assert!(matches!(
        inst.do_step(0.0, 0.1),
        Err(Fmi2Error::WrongPhase {
            operation: "fmi2DoStep",
            phase: Phase::Instantiated
        })
    ));
    assert!(matches!(
        inst.get_real_by_name("x"),
        Err(Fmi2Error::WrongPhase { .. })
    ));
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    inst.do_step(0.0, 0.1).unwrap();
    inst.terminate().unwrap();
    assert_eq!(inst.phase(), Phase::Terminated);
    assert!(matches!(
        inst.do_step(0.1, 0.1),
        Err(Fmi2Error::WrongPhase { .. })
    ));
    // Getters still work after terminate; reset goes back to Instantiated.
    assert!(inst.get_real_by_name("x").is_ok());
    inst.reset().unwrap();
    assert_eq!(inst.phase(), Phase::Instantiated);
    inst.enter_initialization_mode().unwrap();
}

#[test]
fn a_failing_do_step_reports_function_time_and_logged_message() {
    let (_f, fmu) = open(Variant::FailsAfterOne, &Md::default());
    let mut inst = initialised(&fmu, "failing", false);
    let h = 0.25;
    let mut t = 0.0;
    let err = loop {
        match inst.do_step(t, h) {
            Ok(()) => t += h,
            Err(e) => break e,
        }
        assert!(t < 2.0, "the fixture should have failed at t = 1");
    };
    match &err {
        Fmi2Error::CallFailed {
            function,
            status,
            time,
            messages,
        } => {
            assert_eq!(*function, "fmi2DoStep");
            assert_eq!(*status, Fmi2Status::Error);
            assert_eq!(*time, 1.0);
            assert_eq!(messages.len(), 1, "{messages:?}");
            assert!(
                messages[0].contains("solver diverged at t=1 (x=0.367"),
                "{messages:?}"
            );
        }
        other => panic!("expected CallFailed, got {other:?}"),
    }
    let text = err.to_string();
    assert!(
        text.contains("fmi2DoStep returned fmi2Error at t = 1"),
        "{text}"
    );
    assert!(text.contains("solver diverged"), "{text}");
    assert_eq!(inst.phase(), Phase::Failed);
    assert!(matches!(
        inst.do_step(1.0, h),
        Err(Fmi2Error::WrongPhase { .. })
    ));
    // fmi2Error allows reset.
    inst.reset().unwrap();
}

/// A `log` backend that keeps the records of target `fmi2::fmu`.
struct Capture;
static CAPTURED: Mutex<Vec<(log::Level, String)>> = Mutex::new(Vec::new());
impl log::Log for Capture {
    fn enabled(&self, _: &log::Metadata<'_>) -> bool {
        true
    }
    fn log(&self, record: &log::Record<'_>) {
        if record.target() == "fmi2::fmu" {
            CAPTURED
                .lock()
                .unwrap()
                .push((record.level(), record.args().to_string()));
        }
    }
    fn flush(&self) {}
}

fn install_logger() {
    static ONCE: OnceLock<()> = OnceLock::new();
    ONCE.get_or_init(|| {
        static LOGGER: Capture = Capture;
        log::set_logger(&LOGGER).unwrap();
        log::set_max_level(log::LevelFilter::Trace);
    });
}

#[test]
fn logged_messages_reach_take_log_and_the_log_crate() {
    install_logger();
    let (_f, fmu) = open(Variant::FirstOrder, &Md::default());
    let mut inst = initialised(&fmu, "chatty", true);
    inst.do_step(0.0, 0.5).unwrap();
    let log = inst.take_log();
    assert_eq!(log.len(), 2, "{log:?}");
    assert_eq!(log[0].message, "instantiated chatty with 10 substeps");
    assert_eq!(log[0].category, "logEvents");
    assert_eq!(log[0].instance_name, "chatty");
    assert_eq!(log[0].status, Fmi2Status::Ok);
    assert!(
        log[1].message.starts_with("step to t=0.5, x=0.6065"),
        "{log:?}"
    );
    assert!(inst.take_log().is_empty(), "take_log drains");

    // A warning status: the call succeeds, the message is logged as warn.
    inst.set_integer_by_name("mode", 2).unwrap();
    inst.do_step(0.5, 0.5).unwrap();
    let log = inst.take_log();
    assert!(log
        .iter()
        .any(|r| r.status == Fmi2Status::Warning && r.message.contains("mode 2 is deprecated")));

    // Turning logging off stops collection.
    inst.set_debug_logging(false, &[]).unwrap();
    inst.set_integer_by_name("mode", 0).unwrap();
    inst.do_step(1.0, 0.5).unwrap();
    assert!(inst.take_log().is_empty());
    inst.set_debug_logging(true, &["logEvents"]).unwrap();
    inst.do_step(1.5, 0.5).unwrap();
    assert_eq!(inst.take_log().len(), 1);

    let captured = CAPTURED.lock().unwrap();
    assert!(captured
        .iter()
        .any(|(l, m)| *l == log::Level::Info
            && m.contains("[chatty] logEvents: instantiated chatty")));
    assert!(captured
        .iter()
        .any(|(l, m)| *l == log::Level::Warn && m.contains("mode 2 is deprecated")));
}

#[test]
fn a_once_per_process_fmu_refuses_a_second_live_instance() {
    let md = Md {
        once_per_process: true,
        ..Md::default()
    };
    let (_f, fmu) = open(Variant::FirstOrder, &md);
    let first = fmu.instantiate("first", false, false).unwrap();
    let err = fmu.instantiate("second", false, false).unwrap_err();
    assert!(
        matches!(err, Fmi2Error::AlreadyInstantiated { .. }),
        "{err:?}"
    );
    assert!(
        err.to_string()
            .contains("canBeInstantiatedOnlyOncePerProcess"),
        "{err}"
    );
    drop(first);
    let again = fmu.instantiate("again", false, false);
    assert!(again.is_ok(), "{again:?}");
}

#[test]
fn fmu_state_round_trip_restores_values_and_time() {
    let (_f, fmu) = open(Variant::FirstOrder, &Md::default());
    let mut inst = initialised(&fmu, "state", false);
    for n in 0..5 {
        inst.do_step(n as f64 * 0.1, 0.1).unwrap();
    }
    let saved = inst.get_fmu_state().unwrap();
    let x_saved = inst.get_real_by_name("x").unwrap();
    for n in 5..10 {
        inst.do_step(n as f64 * 0.1, 0.1).unwrap();
    }
    assert!(inst.get_real_by_name("x").unwrap() < x_saved);
    inst.set_fmu_state(&saved).unwrap();
    assert_eq!(inst.get_real_by_name("x").unwrap(), x_saved);
    assert!((inst.time() - 0.5).abs() < 1e-12);

    // Serialisation round trip.
    let bytes = inst.serialize_fmu_state(&saved).unwrap();
    inst.do_step(0.5, 0.1).unwrap();
    let restored = inst.deserialize_fmu_state(&bytes).unwrap();
    inst.set_fmu_state(&restored).unwrap();
    assert_eq!(inst.get_real_by_name("x").unwrap(), x_saved);

    inst.free_fmu_state(saved).unwrap();
    drop(restored); // queued, freed at the next call
    inst.do_step(0.5, 0.1).unwrap();

    // A state from another instance is refused.
    let mut other = initialised(&fmu, "other", false);
    let foreign = other.get_fmu_state().unwrap();
    assert!(matches!(
        inst.set_fmu_state(&foreign),
        Err(Fmi2Error::ForeignFmuState)
    ));
    // A state may outlive its instance; dropping it then is harmless.
    drop(other);
    drop(foreign);
}

#[test]
fn two_instances_step_concurrently_on_two_threads() {
    let (_f, fmu) = open(Variant::FirstOrder, &Md::default());
    let mut a = fmu.instantiate("a", false, false).unwrap();
    let mut b = fmu.instantiate("b", false, false).unwrap();
    a.set_real_by_name("k", 1.0).unwrap();
    b.set_real_by_name("k", 2.0).unwrap();
    drop(fmu); // instances keep the library alive
    let run = |mut inst: CoSimulationInstance| {
        std::thread::spawn(move || {
            inst.setup_experiment(None, 0.0, None).unwrap();
            inst.enter_initialization_mode().unwrap();
            inst.exit_initialization_mode().unwrap();
            let x = inst.value_reference("x").unwrap();
            let mut v = [0.0];
            for n in 0..2000 {
                inst.do_step(n as f64 * 0.001, 0.001).unwrap();
                inst.get_real(&[x], &mut v).unwrap();
            }
            v[0]
        })
    };
    let (ta, tb) = (run(a), run(b));
    let (xa, xb) = (ta.join().unwrap(), tb.join().unwrap());
    assert!((xa - (-2.0f64).exp()).abs() < 1e-9, "xa = {xa}");
    assert!((xb - (-4.0f64).exp()).abs() < 1e-9, "xb = {xb}");
}

#[test]
fn last_successful_time_and_status_queries_work() {
    let (_f, fmu) = open(Variant::FirstOrder, &Md::default());
    let mut inst = initialised(&fmu, "status", false);
    inst.do_step(0.0, 0.25).unwrap();
    assert_eq!(inst.last_successful_time().unwrap(), 0.25);
    assert!(!inst.boolean_status(fmi2::StatusKind::Terminated).unwrap());
    let err = inst.status(fmi2::StatusKind::DoStepStatus).unwrap_err();
    assert!(
        matches!(
            err,
            Fmi2Error::CallFailed {
                function: "fmi2GetStatus",
                status: Fmi2Status::Discard,
                ..
            }
        ),
        "{err:?}"
    );
    // fmi2Discard keeps the instance usable.
    inst.do_step(0.25, 0.25).unwrap();
}

#[test]
fn instances_states_and_fmus_can_move_between_threads() {
    fn assert_send<T: Send>() {}
    assert_send::<CoSimulationInstance>();
    assert_send::<fmi2::FmuState>();
    assert_send::<Fmu>();

    // A state dropped on another thread is freed by its instance later.
    let (_f, fmu) = open(Variant::FirstOrder, &Md::default());
    let mut inst = initialised(&fmu, "mover", false);
    let state = inst.get_fmu_state().unwrap();
    std::thread::spawn(move || drop(state)).join().unwrap();
    inst.do_step(0.0, 0.1).unwrap();
    let moved = std::thread::spawn(move || {
        inst.do_step(0.1, 0.1).unwrap();
        inst
    })
    .join()
    .unwrap();
    assert!((moved.time() - 0.2).abs() < 1e-12);
}

/// `scripts/crosscheck_fmpy.py` packages the fixture with the committed
/// `tests/fixtures/first_order.xml` (both interfaces); it must stay the
/// description the tests use.
#[test]
fn committed_fixture_description_matches_the_test_helper() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/first_order.xml");
    let expected = common::Md {
        model_exchange: true,
        ..common::Md::default()
    }
    .xml();
    if std::env::var_os("FMI2_BLESS").is_some() {
        std::fs::write(&path, &expected).unwrap();
    }
    let committed = std::fs::read_to_string(&path).expect("tests/fixtures/first_order.xml");
    assert_eq!(
        committed, expected,
        "regenerate with FMI2_BLESS=1 cargo test -p fmi2"
    );
}

#[test]
fn every_fmi_call_is_traced_with_its_arguments_and_status() {
    use std::sync::Arc;
    let (_f, fmu) = open(Variant::FirstOrder, &Md::default());
    let lines = Arc::new(Mutex::new(Vec::<String>::new()));
    let sink = lines.clone();
    let mut inst = fmu
        .instantiate_with(
            "traced",
            fmi2::InstanceOptions {
                call_logger: Some(Box::new(move |line| {
                    sink.lock().unwrap().push(line.to_string())
                })),
                ..Default::default()
            },
        )
        .unwrap();
    inst.setup_experiment(Some(1e-6), 0.0, Some(2.0)).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    inst.do_step(0.0, 0.5).unwrap();
    let x = inst.value_reference("x").unwrap();
    let mut v = [0.0];
    inst.get_real(&[x], &mut v).unwrap();
    inst.set_boolean_by_name("flag", true).unwrap();
    assert!(inst.get_string_by_name("label").is_ok());
    inst.terminate().unwrap();
    drop(inst);
    let lines = lines.lock().unwrap();
    let expected_starts = [
        "fmi2Instantiate(instanceName=\"traced\", fmuType=fmi2CoSimulation, fmuGUID=\"{fixture-first-order-0001}\"",
        "fmi2SetupExperiment(toleranceDefined=fmi2True, tolerance=0.000001, startTime=0, stopTimeDefined=fmi2True, stopTime=2) -> fmi2OK",
        "fmi2EnterInitializationMode() -> fmi2OK",
        "fmi2ExitInitializationMode() -> fmi2OK",
        "fmi2DoStep(currentCommunicationPoint=0, communicationStepSize=0.5, noSetFMUStatePriorToCurrentPoint=fmi2True) -> fmi2OK",
        &format!("fmi2GetReal(vr=[0], nvr=1, value=[{:?}]) -> fmi2OK", v[0]),
        "fmi2SetBoolean(vr=[0], nvr=1, value=[1]) -> fmi2OK",
        "fmi2GetString(vr=[0], nvr=1, value=[\"fixture\"]) -> fmi2OK",
        "fmi2Terminate() -> fmi2OK",
        "fmi2FreeInstance()",
    ];
    assert_eq!(lines.len(), expected_starts.len(), "{lines:#?}");
    for (line, start) in lines.iter().zip(expected_starts) {
        assert!(line.starts_with(start), "{line}\n  expected: {start}");
    }
    assert!(lines[0].ends_with("-> instance"), "{}", lines[0]);
}

#[test]
fn a_message_handler_sees_every_fmu_message_as_it_is_logged() {
    use std::sync::Arc;
    let (_f, fmu) = open(Variant::FailsAfterOne, &Md::default());
    let seen = Arc::new(Mutex::new(Vec::<String>::new()));
    let sink = seen.clone();
    let mut inst = fmu
        .instantiate_with(
            "handled",
            fmi2::InstanceOptions {
                logging_on: true,
                message_handler: Some(Arc::new(move |r: &fmi2::LogRecord| {
                    sink.lock()
                        .unwrap()
                        .push(format!("{} {}", r.category, r.message))
                })),
                ..Default::default()
            },
        )
        .unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    inst.do_step(0.0, 1.0).unwrap();
    assert!(inst.do_step(1.0, 1.0).is_err());
    let seen = seen.lock().unwrap();
    assert_eq!(seen.len(), 3, "{seen:?}");
    assert!(seen[0].starts_with("logEvents instantiated handled"));
    assert!(seen[1].starts_with("logEvents step to t=1"));
    assert!(seen[2].starts_with("logStatusError solver diverged at t=1"));
    // The handler does not take the messages away from the error report or take_log.
    assert_eq!(inst.take_log().len(), 3);
}
