//! Each C test model, simulated through the Model Exchange driver, against
//! its closed-form solution (tolerances stated per test).

mod common;

use fmi2::{InputTable, Interface, SimulationEnd, SimulationResult, SimulationSpec};
use me_driver::{DriverOptions, Method};

fn run(fmu: &std::path::Path, stop: f64, step: f64, method: Method, rtol: f64) -> SimulationResult {
    run_with(fmu, stop, step, method, rtol, None)
}

fn run_with(
    fmu: &std::path::Path,
    stop: f64,
    step: f64,
    method: Method,
    rtol: f64,
    inputs: Option<InputTable>,
) -> SimulationResult {
    common::simulate(
        fmu,
        SimulationSpec {
            interface: Some(Interface::ModelExchange),
            stop_time: Some(stop),
            step_size: Some(step),
            relative_tolerance: Some(rtol),
            ..SimulationSpec::default()
        },
        inputs,
        DriverOptions {
            method,
            ..DriverOptions::default()
        },
    )
    .unwrap_or_else(|e| panic!("{}: {e}", fmu.display()))
}

fn max_error(result: &SimulationResult, column: &str, exact: impl Fn(f64) -> f64) -> f64 {
    let values = result.column(column).unwrap();
    let err = result
        .time
        .iter()
        .zip(&values)
        .map(|(&t, &x)| (x - exact(t)).abs())
        .fold(0.0, f64::max);
    // Shown with --nocapture: the numbers of docs/benchmarks.md.
    eprintln!(
        "max |{column} - closed form| = {err:.3e} over {} rows",
        values.len()
    );
    err
}

#[test]
fn exponential_decay_matches_exp_minus_t_with_both_methods() {
    for fmu in [common::model_fmu("decay"), common::first_order_fmu()] {
        for method in [Method::Bdf, Method::Tsit45] {
            let r = run(&fmu, 5.0, 0.1, method, 1e-8);
            assert_eq!(r.time.len(), 51);
            let err = max_error(&r, "x", |t| (-t).exp());
            assert!(
                err < 1e-7,
                "{} {method}: max |x - e^-t| = {err:e}",
                fmu.display()
            );
        }
    }
}

#[test]
fn communication_points_are_start_plus_i_times_step() {
    let r = run(&common::model_fmu("decay"), 5.0, 0.1, Method::Bdf, 1e-6);
    for (i, &t) in r.time.iter().enumerate() {
        assert_eq!(t, i as f64 * 0.1, "row {i}");
    }
}

#[test]
fn a_continuous_input_and_a_tunable_parameter_change_the_decay_as_solved() {
    // u = 0.5 throughout: x = 0.5 + 0.5 e^-t. k changes 1 -> 2 at t = 1
    // (a tunable parameter: set through event mode).
    let table =
        InputTable::from_csv_reader("time,u,k\n0,0.5,1\n1,0.5,2\n".as_bytes(), "inline").unwrap();
    let r = run_with(
        &common::model_fmu("decay"),
        3.0,
        0.1,
        Method::Bdf,
        1e-9,
        Some(table),
    );
    // Before t = 1: 0.5 + 0.5 e^-t; after: x' = -2x + 0.5 from x(1).
    let x1 = 0.5 + 0.5 * (-1.0f64).exp();
    let exact = |t: f64| {
        if t <= 1.0 + 1e-12 {
            0.5 + 0.5 * (-t).exp()
        } else {
            0.25 + (x1 - 0.25) * (-2.0 * (t - 1.0)).exp()
        }
    };
    let err = max_error(&r, "x", exact);
    assert!(err < 1e-7, "max error {err:e}");
}

/// Bounce times from rest at h0 = 1 (g = 9.81, e = 0.7).
fn bounce_times(stop: f64) -> Vec<f64> {
    let (g, e) = (9.81f64, 0.7f64);
    let t1 = (2.0 / g).sqrt();
    let mut times = vec![t1];
    let mut k = 1;
    loop {
        let next = times[k - 1] + 2.0 * e.powi(k as i32) * t1;
        if next > stop {
            return times;
        }
        times.push(next);
        k += 1;
    }
}

fn ball_height(t: f64) -> f64 {
    let (g, e) = (9.81f64, 0.7f64);
    let t1 = (2.0 / g).sqrt();
    if t < t1 {
        return 1.0 - 0.5 * g * t * t;
    }
    let times = bounce_times(t);
    let k = times.len();
    let tk = times[k - 1];
    let v = e.powi(k as i32) * g * t1;
    let s = t - tk;
    v * s - 0.5 * g * s * s
}

#[test]
fn bouncing_ball_bounces_at_the_known_times() {
    let fmu = common::model_fmu("bouncing_ball");
    for method in [Method::Bdf, Method::Tsit45] {
        let r = run(&fmu, 2.0, 0.01, method, 1e-9);
        let expected = bounce_times(2.0);
        assert_eq!(expected.len(), 4);
        let bounces = r.column("bounces").unwrap();
        let t_bounce = r.column("t_bounce").unwrap();
        assert_eq!(
            *bounces.last().unwrap() as usize,
            expected.len(),
            "{method}"
        );
        // The counter steps between the grid points around each bounce, and
        // the located time is the closed-form one.
        for (k, &tb) in expected.iter().enumerate() {
            let row = r.time.iter().position(|&t| t >= tb).unwrap();
            assert_eq!(bounces[row] as usize, k + 1, "{method}: bounce {k} at {tb}");
            assert_eq!(bounces[row - 1] as usize, k, "{method}: bounce {k} at {tb}");
            let located = t_bounce[row];
            eprintln!(
                "{method}: bounce {} at {located} (closed form {tb}, error {:.1e})",
                k + 1,
                (located - tb).abs()
            );
            assert!(
                (located - tb).abs() < 1e-7,
                "{method}: bounce {} located at {located}, closed form {tb}",
                k + 1
            );
        }
        let err = max_error(&r, "h", ball_height);
        assert!(err < 1e-6, "{method}: max |h - h_exact| = {err:e}");
    }
}

#[test]
fn stair_counts_whole_seconds_with_time_events_and_integrates_them() {
    let r = run(&common::model_fmu("stair"), 10.0, 0.1, Method::Bdf, 1e-8);
    let counter = r.column("counter").unwrap();
    for (&t, &c) in r.time.iter().zip(&counter) {
        // At a whole second the row shows the value after the event.
        assert_eq!(c, (t + 1e-9).floor(), "counter at t = {t}");
    }
    // x = integral of floor(s) ds from 0 to t.
    let exact = |t: f64| {
        let n = (t + 1e-12).floor();
        n * (n - 1.0) / 2.0 + n * (t - n)
    };
    let err = max_error(&r, "x", exact);
    assert!(err < 1e-9, "max error {err:e}");
}

#[test]
fn stiff_linear_system_with_ratio_1e6_matches_its_closed_form_with_bdf() {
    let r = run(&common::model_fmu("stiff"), 2.0, 0.01, Method::Bdf, 1e-8);
    let l = 1e6;
    let e1 = max_error(&r, "x1", |t| (-t).exp() + (-l * t).exp());
    let e2 = max_error(&r, "x2", |t| (-t).exp() - (-l * t).exp());
    assert!(e1 < 1e-6 && e2 < 1e-6, "errors {e1:e} {e2:e}");
}

#[test]
fn the_explicit_method_gives_up_on_the_stiff_system_with_a_clear_error() {
    let err = common::simulate(
        common::model_fmu("stiff"),
        SimulationSpec {
            interface: Some(Interface::ModelExchange),
            stop_time: Some(2.0),
            step_size: Some(0.1),
            ..SimulationSpec::default()
        },
        None,
        DriverOptions {
            method: Method::Tsit45,
            max_steps_per_communication_step: 2_000,
            ..DriverOptions::default()
        },
    )
    .unwrap_err();
    let text = err.to_string();
    assert!(text.contains("tsit45 integrator failed"), "{text}");
}

#[test]
fn a_model_requesting_termination_ends_the_run_there() {
    for method in [Method::Bdf, Method::Tsit45] {
        let r = run(&common::model_fmu("terminate"), 1.0, 0.01, method, 1e-9);
        match r.summary.end {
            SimulationEnd::Terminated { time } => {
                eprintln!(
                    "{method}: terminated at {time} (closed form 0.5, error {:.1e})",
                    (time - 0.5).abs()
                );
                assert!((time - 0.5).abs() < 1e-9, "{method}: terminated at {time}")
            }
            other => panic!("{method}: {other:?}"),
        }
        let last = *r.time.last().unwrap();
        assert!((last - 0.5).abs() < 1e-9, "{method}: last row at {last}");
        let x = r.column("x").unwrap();
        assert!((x.last().unwrap() - 0.5).abs() < 1e-9);
        // One step event (fmi2CompletedIntegratorStep asked for event mode)
        // after the first integrator step past x = 0.25.
        let step_events = r.column("step_events").unwrap();
        let t_step = r.column("t_step_event").unwrap();
        assert_eq!(*step_events.last().unwrap(), 1.0, "{method}");
        let ts = *t_step.last().unwrap();
        assert!((0.25..0.5).contains(&ts), "{method}: step event at {ts}");
    }
}

#[test]
fn an_input_that_moves_an_event_indicator_across_zero_is_an_event_at_that_time() {
    // x = t; u = 10, then 0.2 from t = 0.5 (x > u at once), 2.5 from t = 2
    // (x < u at once), and x crosses u = 2.5 at t = 2.5 (a state event).
    let table =
        InputTable::from_csv_reader("time,u\n0,10\n0.5,0.2\n2,2.5\n".as_bytes(), "inline").unwrap();
    for method in [Method::Bdf, Method::Tsit45] {
        let r = run_with(
            &common::model_fmu("threshold"),
            3.0,
            0.1,
            method,
            1e-9,
            Some(table.clone()),
        );
        let (switches, t_switch, above) = (
            r.column("switches").unwrap(),
            r.column("t_switch").unwrap(),
            r.column("above").unwrap(),
        );
        let at = |t: f64| r.time.iter().position(|&ti| (ti - t).abs() < 1e-9).unwrap();
        assert_eq!((switches[at(0.4)], above[at(0.4)]), (0.0, 0.0), "{method}");
        assert_eq!(
            (switches[at(1.0)], t_switch[at(1.0)]),
            (1.0, 0.5),
            "{method}"
        );
        assert_eq!(above[at(1.0)], 1.0, "{method}");
        assert_eq!(
            (switches[at(2.2)], t_switch[at(2.2)]),
            (2.0, 2.0),
            "{method}"
        );
        assert_eq!(above[at(2.2)], 0.0, "{method}");
        let last = r.time.len() - 1;
        assert_eq!((switches[last], above[last]), (3.0, 1.0), "{method}");
        assert!(
            (t_switch[last] - 2.5).abs() < 1e-7,
            "{method}: crossing of u = 2.5 located at {}",
            t_switch[last]
        );
        let err = max_error(&r, "x", |t| t);
        assert!(err < 1e-9, "{method}: max |x - t| = {err:e}");
    }
}
