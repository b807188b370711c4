//! Known-answer tests of the whole pipeline: `.mo` -> FMU (fmu-codegen, the
//! system C compiler) -> run through the `fmi2` importer.

use std::path::{Path, PathBuf};

use fmi2::Fmu;
use fmu_codegen::BuildOptions;
use modelica_fmu::export;

fn export_source(dir: &Path, source: &str, class: &str) -> PathBuf {
    let mo = dir.join(format!("{class}.mo"));
    std::fs::write(&mo, source).unwrap();
    let out = dir.join(format!("{class}.fmu"));
    let report = export(&mo, class, &out, &BuildOptions::default())
        .unwrap_or_else(|e| panic!("export of {class} failed: {e}"));
    assert_eq!(report.fmu_path, out);
    out
}

const DECAY: &str = "model Decay \"exponential decay\"
  parameter Real a = 0.7 \"rate\";
  Real x(start = 1, fixed = true);
  output Real y;
equation
  der(x) = -a * x;
  y = x;
end Decay;
";

#[test]
fn exponential_decay_matches_the_closed_form_to_1e_8() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = Fmu::open(export_source(dir.path(), DECAY, "Decay")).unwrap();
    let mut inst = fmu.instantiate("decay", false, false).unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    let h = 0.1;
    let mut worst: f64 = 0.0;
    for k in 0..100 {
        inst.do_step(k as f64 * h, h).unwrap();
        let t = (k + 1) as f64 * h;
        let y = inst.get_real_by_name("y").unwrap();
        worst = worst.max((y - (-0.7 * t).exp()).abs());
    }
    let x10 = inst.get_real_by_name("x").unwrap();
    let err = (x10 - (-7.0f64).exp()).abs();
    println!("decay: |x(10) - exp(-7)| = {err:e}, max error over the grid {worst:e}");
    assert!(err <= 1e-8, "x(10) = {x10}, error {err:e}");
    assert!(worst <= 1e-8, "max error {worst:e}");
}

#[test]
fn first_order_lag_in_linear_derivative_form_matches_the_closed_form() {
    let src = "model Lag
  parameter Real T = 0.5;
  Real x(start = 0, fixed = true);
equation
  T * der(x) = 1 - x;
end Lag;
";
    let dir = tempfile::tempdir().unwrap();
    let fmu = Fmu::open(export_source(dir.path(), src, "Lag")).unwrap();
    let mut inst = fmu.instantiate("lag", false, false).unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    for k in 0..20 {
        inst.do_step(k as f64 * 0.1, 0.1).unwrap();
    }
    let x = inst.get_real_by_name("x").unwrap();
    let exact = 1.0 - (-2.0f64 / 0.5).exp();
    println!("lag: |x(2) - exact| = {:e}", (x - exact).abs());
    assert!((x - exact).abs() <= 1e-8, "x(2) = {x}, exact {exact}");
}

#[test]
fn parameter_set_on_one_instance_does_not_change_the_other() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = Fmu::open(export_source(dir.path(), DECAY, "Decay")).unwrap();
    let mut a = fmu.instantiate("a", false, false).unwrap();
    let mut b = fmu.instantiate("b", false, false).unwrap();
    b.set_real_by_name("a", 2.0).unwrap();
    for inst in [&mut a, &mut b] {
        inst.setup_experiment(None, 0.0, None).unwrap();
        inst.enter_initialization_mode().unwrap();
        inst.exit_initialization_mode().unwrap();
    }
    for k in 0..10 {
        a.do_step(k as f64 * 0.1, 0.1).unwrap();
        b.do_step(k as f64 * 0.1, 0.1).unwrap();
    }
    let (xa, xb) = (
        a.get_real_by_name("x").unwrap(),
        b.get_real_by_name("x").unwrap(),
    );
    assert!((xa - (-0.7f64).exp()).abs() <= 1e-8, "instance a: {xa}");
    assert!((xb - (-2.0f64).exp()).abs() <= 1e-8, "instance b: {xb}");
    assert_eq!(a.get_real_by_name("a").unwrap(), 0.7);
}

#[test]
fn modifiers_on_scalar_components_give_each_instance_its_own_parameter() {
    let src = "package P
  model Cell
    parameter Real a = 1;
    input Real gain;
    Real x(start = 1, fixed = true);
  equation
    der(x) = -a * gain * x;
  end Cell;
  model Two
    Cell c1(a = 1);
    Cell c2(a = 3);
    input Real g(start = 1);
  equation
    c1.gain = g;
    c2.gain = g;
  end Two;
end P;
";
    let dir = tempfile::tempdir().unwrap();
    let mo = dir.path().join("P.mo");
    std::fs::write(&mo, src).unwrap();
    let out = dir.path().join("Two.fmu");
    export(&mo, "P.Two", &out, &BuildOptions::default()).unwrap();
    let fmu = Fmu::open(&out).unwrap();
    let mut inst = fmu.instantiate("two", false, false).unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.set_real_by_name("g", 1.0).unwrap();
    inst.exit_initialization_mode().unwrap();
    for k in 0..10 {
        inst.do_step(k as f64 * 0.1, 0.1).unwrap();
    }
    let x1 = inst.get_real_by_name("c1.x").unwrap();
    let x2 = inst.get_real_by_name("c2.x").unwrap();
    assert!((x1 - (-1.0f64).exp()).abs() <= 1e-8, "c1.x(1) = {x1}");
    assert!((x2 - (-3.0f64).exp()).abs() <= 1e-8, "c2.x(1) = {x2}");
}

const THERMOSTAT: &str = "model Thermostat
  parameter Real tau = 2;
  Real x(start = 20, fixed = true);
  Boolean cooling(start = true, fixed = true);
equation
  der(x) = ((if cooling then 10 else 30) - x) / tau;
  when x < 19 then
    cooling = false;
  elsewhen x > 21 then
    cooling = true;
  end when;
end Thermostat;
";

/// `event at t=<time>: <name> = <value>` -> (time, value).
fn parse_event(message: &str, name: &str) -> Option<(f64, String)> {
    let rest = message.strip_prefix("event at t=")?;
    let (t, rest) = rest.split_once(": ")?;
    let (n, value) = rest.split_once(" = ")?;
    (n == name)
        .then(|| (t.parse().ok(), value.trim().to_string()))
        .and_then(|(t, v)| Some((t?, v)))
}

#[test]
fn hysteresis_switching_times_match_the_closed_form_to_1e_9() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = Fmu::open(export_source(dir.path(), THERMOSTAT, "Thermostat")).unwrap();
    let mut inst = fmu.instantiate("thermostat", false, true).unwrap();
    inst.set_debug_logging(true, &["logEvents"]).unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    let h = 0.05;
    let mut events = Vec::new();
    for k in 0..60 {
        inst.do_step(k as f64 * h, h).unwrap();
        for record in inst.take_log() {
            if let Some(e) = parse_event(&record.message, "cooling") {
                events.push(e);
            }
        }
    }
    // Cooling from 20 to 19 towards 10, then alternately heating 19 -> 21
    // towards 30 and cooling 21 -> 19 towards 10, each taking 2 ln(11/9).
    let first = 2.0 * (10.0f64 / 9.0).ln();
    let half_period = 2.0 * (11.0f64 / 9.0).ln();
    assert!(events.len() >= 6, "events: {events:?}");
    let mut worst: f64 = 0.0;
    for (k, (t, value)) in events.iter().enumerate() {
        let exact = first + k as f64 * half_period;
        worst = worst.max((t - exact).abs());
        assert!((t - exact).abs() <= 1e-9, "event {k} at {t}, exact {exact}");
        let expected = if k % 2 == 0 { "false" } else { "true" };
        assert_eq!(value, expected, "event {k}");
    }
    println!(
        "thermostat: {} events, worst switching-time error {worst:e}",
        events.len()
    );
    // Between events the state follows the closed form, too.
    let t_end = 60.0 * h;
    let n = events.len();
    let (t_last, _) = events[n - 1];
    let x = inst.get_real_by_name("x").unwrap();
    let (target, x0) = if n % 2 == 1 {
        (30.0, 19.0)
    } else {
        (10.0, 21.0)
    };
    let exact = target + (x0 - target) * (-(t_end - t_last) / 2.0f64).exp();
    assert!((x - exact).abs() <= 1e-8, "x(3) = {x}, exact {exact}");
}

fn feeder_source() -> (PathBuf, String) {
    let path = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../modelica/TCLGrid.mo"
    ));
    let text = std::fs::read_to_string(&path).unwrap();
    (path, text)
}

#[test]
fn feeder_export_is_deterministic_and_timed() {
    let (mo, _) = feeder_source();
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.fmu"), dir.path().join("b.fmu"));
    let start = std::time::Instant::now();
    let report = export(&mo, "TCLGrid.Feeder", &a, &BuildOptions::default()).unwrap();
    let first = start.elapsed();
    export(&mo, "TCLGrid.Feeder", &b, &BuildOptions::default()).unwrap();
    println!(
        "feeder export: {:.2} s (C compiler {:.2} s), {} states, {} discretes, {} event indicators",
        first.as_secs_f64(),
        report.build.compile_seconds,
        report.states,
        report.discretes,
        report.build.n_event_indicators
    );
    assert_eq!(report.states, 21);
    assert_eq!(report.discretes, 20);
    assert_eq!(report.inputs, 1);
    assert_eq!(report.outputs, 3);
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
}

#[test]
fn uncontrolled_feeder_runs_with_the_expected_initial_power_and_constant_voltage() {
    let (mo, _) = feeder_source();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("Feeder.fmu");
    export(&mo, "TCLGrid.Feeder", &out, &BuildOptions::default()).unwrap();
    let fmu = Fmu::open(&out).unwrap();
    let mut inst = fmu.instantiate("feeder", false, false).unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.set_real_by_name("k_in", 0.0).unwrap();
    inst.exit_initialization_mode().unwrap();
    // TCLs 1-10 start on at v = 1: P_total(0) = 10 * g0.
    let p0 = inst.get_real_by_name("P_total").unwrap();
    assert!((p0 - 1.4).abs() < 1e-12, "P_total(0) = {p0}");
    let mut squared = (p0 - 1.2).powi(2);
    for k in 0..200 {
        inst.do_step(k as f64, 1.0).unwrap();
        let p = inst.get_real_by_name("P_total").unwrap();
        let r = inst.get_real_by_name("P_ref").unwrap();
        assert_eq!(r, 1.2);
        assert_eq!(
            inst.get_real_by_name("v").unwrap(),
            1.0,
            "k = 0 keeps v at 1"
        );
        squared += (p - r).powi(2);
    }
    let mse = squared / 201.0;
    println!(
        "uncontrolled feeder MSE over [0, 200] s: {mse:.4} (docs/model.md prototype: about 0.121)"
    );
    assert!((0.08..0.16).contains(&mse), "MSE {mse}");
}

#[test]
fn feeder_parameters_are_tunable_unless_a_start_value_reads_them() {
    // docs/model.md, "Tunable parameters"
    let (mo, _) = feeder_source();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("Feeder.fmu");
    export(&mo, "TCLGrid.Feeder", &out, &BuildOptions::default()).unwrap();
    let fmu = Fmu::open(&out).unwrap();
    let variability = |name: &str| fmu.variable(name).unwrap().variability;
    for name in [
        "P_ref_height",
        "P_ref_step",
        "t_ref_step",
        "v_min",
        "v_max",
        "T_v",
        "tcl[1].u",
        "tcl[20].u",
        "tcl[7].R",
        "tcl[7].C",
        "tcl[7].g0",
        "tcl[7].theta_a",
        "tcl[7].theta_min",
        "tcl[7].theta_max",
        "tcl[7].range",
    ] {
        assert_eq!(variability(name), fmi2::Variability::Tunable, "{name}");
    }
    for name in ["tcl[7].theta_start", "tcl[7].on_start"] {
        assert_eq!(variability(name), fmi2::Variability::Fixed, "{name}");
    }
    // the importer lets tunable parameters be set in step mode, fixed ones not
    let mut inst = fmu.instantiate("feeder", false, false).unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    inst.do_step(0.0, 1.0).unwrap();
    inst.set_real_by_name("tcl[7].u", 0.5).unwrap();
    let e = inst
        .set_real_by_name("tcl[7].theta_start", 20.0)
        .unwrap_err();
    assert!(matches!(e, fmi2::Fmi2Error::SetNotAllowed { .. }), "{e}");
    assert!(e.to_string().contains("tunable"), "{e}");
    inst.do_step(1.0, 1.0).unwrap();
}

const TIMER: &str = "model Timer \"a time event rescheduled at every event\"
  parameter Real period = 0.7;
  discrete Real count(start = 0, fixed = true);
  discrete Real t_next(start = period, fixed = true);
  Real x(start = 0, fixed = true);
equation
  der(x) = count;
  when time >= pre(t_next) then
    count = pre(count) + 1;
    t_next = time + period;
  end when;
end Timer;
";

#[test]
fn a_time_event_scheduled_by_a_when_fires_exactly_at_its_time() {
    // `when time >= pre(t_next)` with `t_next = time + period`: events at
    // exactly period, period + period, ... (the same additions, to the
    // bit), inside the 0.4 s communication steps and at their ends (140
    // events up to t = 100 s); x integrates the staircase count.
    let dir = tempfile::tempdir().unwrap();
    let fmu = Fmu::open(export_source(dir.path(), TIMER, "Timer")).unwrap();
    let mut inst = fmu.instantiate("timer", false, true).unwrap();
    inst.set_debug_logging(true, &["logEvents"]).unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    for k in 0..250 {
        inst.do_step(k as f64 * 0.4, 0.4).unwrap();
    }
    let times: Vec<f64> = inst
        .take_log()
        .iter()
        .filter_map(|r| {
            let rest = r.message.strip_prefix("event at t=")?;
            let (t, what) = rest.split_once(": ")?;
            what.starts_with("count =").then(|| t.parse().unwrap())
        })
        .collect();
    let mut want = Vec::new();
    let mut t = 0.7f64;
    while t <= 100.0 {
        want.push(t);
        t += 0.7;
    }
    assert_eq!(times, want, "event times to the bit");
    assert_eq!(inst.get_real_by_name("count").unwrap(), want.len() as f64);
    // x(100) = sum over events of (100 - t_i)
    let x = inst.get_real_by_name("x").unwrap();
    let exact: f64 = want.iter().map(|t| 100.0 - t).sum();
    assert!((x - exact).abs() <= 1e-9, "x(100) = {x}, exact {exact}");
}
