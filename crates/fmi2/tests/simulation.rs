//! The simulation loop (`fmi2::simulation::run` on a Co-Simulation
//! instance) on the C fixtures: time grid, values and phases, inputs,
//! recording, the FMU ending the run itself, failures.

mod common;

use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::{fixture_fmu, Md, TestFmu, Variant};
use fmi2::simulation::{check_log_categories, run, Collect, OutputColumn};
use fmi2::{
    CallLogger, Fmi2Error, Fmu, InputTable, Interpolation, MessageHandler, Recorder, SimulationEnd,
    SimulationError, SimulationPlan, SimulationResult, SimulationSpec, SimulationSummary, Value,
};

/// What a run gets besides its spec.
#[derive(Default)]
struct Extras {
    inputs: Option<InputTable>,
    call_logger: Option<CallLogger>,
    message_handler: Option<MessageHandler>,
}

/// Plans `spec` and runs it on a Co-Simulation instance, rows to `recorder`.
fn simulate_streaming_with(
    fmu: &Fmu,
    spec: SimulationSpec,
    extras: Extras,
    recorder: &mut dyn Recorder,
) -> Result<SimulationSummary, SimulationError> {
    let md = fmu.model_description();
    let plan = SimulationPlan::with_inputs(md, &spec, extras.inputs)?;
    check_log_categories(md, &plan)?;
    let mut inst = fmu.instantiate_with(
        plan.instance_name(),
        plan.instance_options(extras.call_logger, extras.message_handler),
    )?;
    run(&mut inst, &plan, recorder)
}

fn simulate_streaming(
    fmu: &Fmu,
    spec: SimulationSpec,
    recorder: &mut dyn Recorder,
) -> Result<SimulationSummary, SimulationError> {
    simulate_streaming_with(fmu, spec, Extras::default(), recorder)
}

fn simulate_with(
    fmu: &Fmu,
    spec: SimulationSpec,
    extras: Extras,
) -> Result<SimulationResult, SimulationError> {
    let mut rows = Collect::default();
    let summary = simulate_streaming_with(fmu, spec, extras, &mut rows)?;
    Ok(rows.into_result(summary))
}

fn simulate(fmu: &Fmu, spec: SimulationSpec) -> Result<SimulationResult, SimulationError> {
    simulate_with(fmu, spec, Extras::default())
}

fn open(variant: Variant, md: &Md) -> (TestFmu, Fmu) {
    let file = fixture_fmu(variant, md);
    let fmu = Fmu::open(&file.path).unwrap();
    (file, fmu)
}

fn opts(stop: f64, step: f64) -> SimulationSpec {
    SimulationSpec {
        start_time: Some(0.0),
        stop_time: Some(stop),
        step_size: Some(step),
        ..Default::default()
    }
}

fn pairs(list: &[(&str, &str)]) -> Vec<(String, String)> {
    list.iter()
        .map(|(a, b)| (a.to_string(), b.to_string()))
        .collect()
}

#[test]
fn a_run_with_start_values_matches_the_closed_form_solution() {
    let (_f, fmu) = open(Variant::FirstOrder, &Md::default());
    let result = simulate(
        &fmu,
        SimulationSpec {
            start_values: pairs(&[("k", "0.7"), ("x0", "2"), ("gain", "3")]),
            output_variables: vec!["y".into(), "steps".into(), "positive".into()],
            ..opts(5.0, 0.1)
        },
    )
    .unwrap();
    assert_eq!(result.time.len(), 51);
    assert_eq!(result.summary.end, SimulationEnd::StopTime);
    assert_eq!((result.summary.steps, result.summary.rows), (50, 51));
    for (i, (t, y)) in result
        .time
        .iter()
        .zip(result.column("y").unwrap())
        .enumerate()
    {
        // start + i * step, and the stop time exactly at the end.
        let expected = if i == 50 { 5.0 } else { i as f64 * 0.1 };
        assert_eq!(*t, expected);
        let exact = 6.0 * (-0.7 * t).exp();
        assert!((y - exact).abs() < 1e-9, "t = {t}: {y} vs {exact}");
    }
    assert_eq!(result.rows[50][1], Value::Integer(50));
    assert_eq!(result.rows[50][2], Value::Boolean(true));
}

#[test]
fn an_fmu_that_terminates_itself_ends_the_run_with_a_row_at_its_last_successful_time() {
    let (_f, fmu) = open(Variant::TerminatesAt095, &Md::default());
    let result = simulate(
        &fmu,
        SimulationSpec {
            output_variables: vec!["x".into()],
            ..opts(2.0, 0.1)
        },
    )
    .unwrap();
    assert_eq!(result.summary.end, SimulationEnd::Terminated { time: 0.95 });
    assert_eq!(result.time.len(), 11);
    assert_eq!(*result.time.last().unwrap(), 0.95);
    assert_eq!(result.summary.steps, 10);
    let x = result.column("x").unwrap();
    assert!((x[10] - (-0.95f64).exp()).abs() < 1e-9);
}

#[test]
fn a_discard_without_termination_fails_the_run_naming_the_time() {
    let (_f, fmu) = open(Variant::DiscardsAtOne, &Md::default());
    let err = simulate(&fmu, opts(2.0, 0.25)).unwrap_err();
    assert!(
        matches!(err, SimulationError::Fmi(Fmi2Error::StepDiscarded { time, .. }) if time == 1.0),
        "{err:?}"
    );
}

#[test]
fn a_pending_step_fails_the_run_as_unsupported_asynchronous_stepping() {
    let (_f, fmu) = open(Variant::Pending, &Md::default());
    let err = simulate(&fmu, opts(1.0, 0.5)).unwrap_err();
    assert!(
        matches!(
            err,
            SimulationError::Fmi(Fmi2Error::AsynchronousStep { .. })
        ),
        "{err:?}"
    );
}

#[test]
fn a_fixed_step_fmu_gets_exactly_its_step_and_a_span_it_cannot_reach_is_refused() {
    let md = Md {
        variable_step: false,
        ..Md::default()
    };
    let (_f, fmu) = open(Variant::FixedStep, &md);
    // 0.1 does not divide 1.0 evenly in binary: t_{i+1} - t_i varies by
    // ulps, which this FMU refuses; the run passes exactly 0.1.
    let ok = simulate(&fmu, opts(1.0, 0.1)).unwrap();
    assert_eq!(ok.time.len(), 11);
    assert_eq!(*ok.time.last().unwrap(), 1.0);
    let err = simulate(&fmu, opts(1.05, 0.1)).unwrap_err();
    assert!(
        matches!(err, SimulationError::FixedStepMismatch { .. }),
        "{err:?}"
    );
    assert!(
        err.to_string().contains("choose a stop time of 1 or 1.1"),
        "{err}"
    );
}

/// Records the order of events: rows and FMI steps.
struct Events(Arc<Mutex<Vec<String>>>);

impl Recorder for Events {
    fn record(
        &mut self,
        time: f64,
        _values: &[Value],
    ) -> Result<(), fmi2::simulation::RecorderError> {
        self.0.lock().unwrap().push(format!("row {time}"));
        Ok(())
    }
}

#[test]
fn each_row_reaches_the_recorder_before_the_next_step() {
    let (_f, fmu) = open(Variant::FirstOrder, &Md::default());
    let events = Arc::new(Mutex::new(Vec::new()));
    let log = events.clone();
    let mut recorder = Events(events.clone());
    simulate_streaming_with(
        &fmu,
        opts(0.3, 0.1),
        Extras {
            call_logger: Some(Box::new(move |line| {
                if line.starts_with("fmi2DoStep") {
                    log.lock().unwrap().push("step".into());
                }
            })),
            ..Extras::default()
        },
        &mut recorder,
    )
    .unwrap();
    assert_eq!(
        *events.lock().unwrap(),
        ["row 0", "step", "row 0.1", "step", "row 0.2", "step", "row 0.3"]
    );
}

#[test]
fn the_output_interval_keeps_every_kth_row_of_the_full_run() {
    let (_f, fmu) = open(Variant::FirstOrder, &Md::default());
    let full = simulate(&fmu, opts(2.0, 0.1)).unwrap();
    let sparse = simulate(
        &fmu,
        SimulationSpec {
            output_interval: Some(0.5),
            ..opts(2.0, 0.1)
        },
    )
    .unwrap();
    assert_eq!(sparse.time, [0.0, 0.5, 1.0, 1.5, 2.0]);
    for (k, t) in sparse.time.iter().enumerate() {
        let i = full
            .time
            .iter()
            .position(|u| (u - t).abs() < 1e-12)
            .unwrap();
        assert_eq!(sparse.rows[k], full.rows[i], "t = {t}");
    }
    assert_eq!(sparse.summary.steps, 20);
}

#[test]
fn an_input_table_is_held_between_rows_unless_interpolated() {
    let (_f, fmu) = open(Variant::FirstOrder, &Md::default());
    let table = InputTable::from_csv_reader("time,u\n0,0\n1,1\n2,0\n".as_bytes(), "u.csv").unwrap();
    let run = |interpolation| {
        let applied = Arc::new(Mutex::new(Vec::new()));
        let log = applied.clone();
        simulate_with(
            &fmu,
            SimulationSpec {
                interpolation,
                ..opts(2.0, 0.25)
            },
            Extras {
                inputs: Some(table.clone()),
                call_logger: Some(Box::new(move |line| {
                    if let Some(rest) = line.strip_prefix("fmi2SetReal(vr=[4], nvr=1, value=[") {
                        let v: f64 = rest.split(']').next().unwrap().parse().unwrap();
                        log.lock().unwrap().push(v);
                    }
                })),
                ..Extras::default()
            },
        )
        .unwrap();
        let applied = applied.lock().unwrap().clone();
        applied
    };
    // Once in initialisation mode, then before each of the 8 steps.
    assert_eq!(
        run(Interpolation::Hold),
        [0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]
    );
    assert_eq!(
        run(Interpolation::Linear),
        [0.0, 0.0, 0.25, 0.5, 0.75, 1.0, 0.75, 0.5, 0.25]
    );
}

#[test]
fn non_finite_outputs_are_reported_once_per_column() {
    struct Count(Vec<(String, f64)>);
    impl Recorder for Count {
        fn record(&mut self, _: f64, _: &[Value]) -> Result<(), fmi2::simulation::RecorderError> {
            Ok(())
        }
        fn non_finite(&mut self, column: &OutputColumn, time: f64, value: f64) {
            assert!(value.is_nan());
            self.0.push((column.name.clone(), time));
        }
    }
    let (_f, fmu) = open(Variant::NanAtOne, &Md::default());
    let mut count = Count(Vec::new());
    let summary = simulate_streaming(&fmu, opts(2.0, 0.25), &mut count).unwrap();
    assert_eq!(count.0, [("x".to_string(), 1.0), ("y".to_string(), 1.0)]);
    assert_eq!(summary.non_finite.len(), 2);
    assert_eq!(summary.rows, 9);
}

#[test]
fn the_timeout_stops_the_run_with_the_time_reached() {
    let (_f, fmu) = open(Variant::FirstOrder, &Md::default());
    let err = simulate(
        &fmu,
        SimulationSpec {
            timeout: Some(Duration::ZERO),
            ..opts(1.0, 0.1)
        },
    )
    .unwrap_err();
    assert!(
        matches!(err, SimulationError::Timeout { time, .. } if time == 0.0),
        "{err:?}"
    );
}

#[test]
fn values_tolerance_and_stop_time_reach_the_fmu_in_the_right_phase() {
    let (_f, fmu) = open(Variant::FirstOrder, &Md::default());
    let calls = Arc::new(Mutex::new(Vec::<String>::new()));
    let log = calls.clone();
    simulate_with(
        &fmu,
        SimulationSpec {
            relative_tolerance: Some(1e-4),
            start_values: pairs(&[
                ("k", "2"),
                ("color", "green"),
                ("flag", "true"),
                ("label", "run 1"),
            ]),
            constant_inputs: pairs(&[("u", "0.5")]),
            ..opts(0.2, 0.1)
        },
        Extras {
            call_logger: Some(Box::new(move |line| {
                log.lock().unwrap().push(line.to_string())
            })),
            ..Extras::default()
        },
    )
    .unwrap();
    let calls = calls.lock().unwrap();
    let at = |prefix: &str| {
        calls
            .iter()
            .position(|c| c.starts_with(prefix))
            .unwrap_or_else(|| panic!("no {prefix} in {calls:#?}"))
    };
    assert!(calls[at("fmi2SetupExperiment")]
        .contains("toleranceDefined=fmi2True, tolerance=0.0001, startTime=0, stopTimeDefined=fmi2True, stopTime=0.2"));
    let enter = at("fmi2EnterInitializationMode");
    assert!(at("fmi2SetReal(vr=[2], nvr=1, value=[2.0])") < enter);
    assert!(at("fmi2SetInteger(vr=[2], nvr=1, value=[2])") < enter);
    assert!(at("fmi2SetBoolean(vr=[0], nvr=1, value=[1])") < enter);
    assert!(at("fmi2SetString(vr=[0], nvr=1, value=[\"run 1\"])") < enter);
    let input = at("fmi2SetReal(vr=[4], nvr=1, value=[0.5])");
    assert!(enter < input && input < at("fmi2ExitInitializationMode"));
    assert_eq!(
        calls.iter().filter(|c| c.starts_with("fmi2DoStep")).count(),
        2
    );
}

#[test]
fn debug_logging_turns_on_the_fmu_messages_of_the_declared_categories() {
    let (_f, fmu) = open(Variant::FirstOrder, &Md::default());
    let seen = Arc::new(Mutex::new(Vec::<String>::new()));
    let sink = seen.clone();
    simulate_with(
        &fmu,
        SimulationSpec {
            debug_logging: Some(vec!["logEvents".into()]),
            ..opts(0.2, 0.1)
        },
        Extras {
            message_handler: Some(Arc::new(move |r: &fmi2::LogRecord| {
                sink.lock().unwrap().push(r.message.clone())
            })),
            ..Extras::default()
        },
    )
    .unwrap();
    let seen = seen.lock().unwrap();
    assert!(
        seen.iter().any(|m| m.starts_with("step to t=0.2")),
        "{seen:?}"
    );
    let err = simulate(
        &fmu,
        SimulationSpec {
            debug_logging: Some(vec!["logEvent".into()]),
            ..opts(0.2, 0.1)
        },
    )
    .unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("'logEvent'") && text.contains("did you mean 'logEvents'"),
        "{text}"
    );
}

#[test]
fn the_csv_recorder_writes_a_header_and_one_line_per_row() {
    let (_f, fmu) = open(Variant::FirstOrder, &Md::default());
    let mut csv = fmi2::CsvRecorder::new(Vec::new());
    simulate_streaming(
        &fmu,
        SimulationSpec {
            output_variables: vec!["steps".into(), "positive".into(), "label".into()],
            ..opts(0.2, 0.1)
        },
        &mut csv,
    )
    .unwrap();
    let text = String::from_utf8(csv.into_inner().unwrap()).unwrap();
    assert_eq!(
        text,
        "time,steps,positive,label\n0.0,0,1,fixture\n0.1,1,1,fixture\n0.2,2,1,fixture\n"
    );
}
