//! Generated FMUs run through the `fmi2` importer: accuracy, events,
//! instances, reset, FMU states and FMI rules.

mod common;

use std::path::{Path, PathBuf};

use common::*;
use fmu_codegen::ir::{Expr, Model};
use fmu_codegen::{build_fmu, BuildOptions};

struct Built {
    _dir: tempfile::TempDir,
    path: PathBuf,
}

fn build(model: &Model) -> Built {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(format!("{}.fmu", model.identifier));
    build_fmu(model, &path, &BuildOptions::default()).unwrap();
    Built { _dir: dir, path }
}

fn start(path: &Path, name: &str) -> fmi2::CoSimulationInstance {
    let fmu = fmi2::Fmu::open(path).unwrap();
    let mut inst = fmu.instantiate(name, false, false).unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst
}

fn init(inst: &mut fmi2::CoSimulationInstance) {
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
}

fn run_to(inst: &mut fmi2::CoSimulationInstance, t_end: f64, h: f64) {
    let n = (t_end / h).round() as usize;
    for i in 0..n {
        inst.do_step(i as f64 * h, h).unwrap();
    }
}

/// (time, variable, value) of every `event at t=...` log message.
fn events(log: &[fmi2::LogRecord]) -> Vec<(f64, String, String)> {
    log.iter()
        .filter_map(|r| {
            let rest = r.message.strip_prefix("event at t=")?;
            let (t, assignment) = rest.split_once(": ")?;
            let (name, value) = assignment.split_once(" = ")?;
            Some((t.parse().ok()?, name.to_string(), value.to_string()))
        })
        .collect()
}

#[test]
fn exponential_decay_is_accurate_to_1e_8_at_t_10() {
    let fmu = build(&decay());
    for h in [1.0, 0.1, 2.5] {
        let mut inst = start(&fmu.path, "decay");
        init(&mut inst);
        run_to(&mut inst, 10.0, h);
        let x = inst.get_real_by_name("x").unwrap();
        let exact = (-0.7f64 * 10.0).exp();
        assert!((x - exact).abs() <= 1e-8, "h={h}: x={x} exact={exact}");
        assert_eq!(inst.get_real_by_name("y").unwrap(), x);
        let dx = inst.get_real_by_name("der(x)").unwrap();
        assert!((dx + 0.7 * x).abs() < 1e-15);
        assert_eq!(inst.time(), 10.0);
    }
}

#[test]
fn solved_first_order_lag_follows_its_closed_form_with_a_set_start_parameter() {
    let fmu = build(&first_order());
    let mut inst = start(&fmu.path, "lag");
    inst.set_real_by_name("x0", 0.5).unwrap();
    inst.set_real_by_name("T", 3.0).unwrap();
    init(&mut inst);
    assert_eq!(inst.get_real_by_name("x").unwrap(), 0.5);
    for i in 0..40 {
        inst.do_step(i as f64 * 0.25, 0.25).unwrap();
        let t = (i + 1) as f64 * 0.25;
        let exact = 1.0 - 0.5 * (-t / 3.0).exp();
        let x = inst.get_real_by_name("x").unwrap();
        assert!((x - exact).abs() <= 1e-9, "t={t}: {x} vs {exact}");
    }
}

#[test]
fn hysteresis_switching_times_are_located_within_1e_9() {
    let fmu = build(&hysteresis());
    let expected = hysteresis_switch_times(20.0);
    assert!(expected.len() >= 20);
    for h in [1.0, 0.3, 7.0] {
        let mut inst = start(&fmu.path, "hyst");
        inst.set_debug_logging(true, &["logEvents"]).unwrap();
        init(&mut inst);
        let n = (21.0f64 / h).floor() as usize;
        for i in 0..n {
            inst.do_step(i as f64 * h, h).unwrap();
        }
        let got = events(&inst.take_log());
        let got: Vec<_> = got.into_iter().filter(|e| e.0 <= 20.0).collect();
        assert_eq!(got.len(), expected.len(), "h={h}: {got:?}");
        for ((t, name, value), (te, on)) in got.iter().zip(&expected) {
            assert_eq!(name, "on");
            assert_eq!(value, if *on { "true" } else { "false" });
            assert!((t - te).abs() <= 1e-9, "h={h}: event at {t}, expected {te}");
        }
    }
}

#[test]
fn when_branches_do_not_fire_at_initialisation() {
    // x starts below lo: the condition is true at t = 0, so no edge.
    let mut m = hysteresis();
    let x0 = m.variables.iter().position(|v| v.name == "x0").unwrap();
    m.variables[x0].start = Some(num(-0.5));
    let fmu = build(&m);
    let mut inst = start(&fmu.path, "h0");
    inst.set_debug_logging(true, &["logEvents"]).unwrap();
    init(&mut inst);
    assert!(!inst.get_boolean_by_name("on").unwrap());
    inst.do_step(0.0, 1.0).unwrap();
    assert!(!inst.get_boolean_by_name("on").unwrap());
    assert!(events(&inst.take_log()).is_empty());
}

#[test]
fn two_live_instances_with_different_parameters_are_independent() {
    let fmu_file = build(&decay());
    let fmu = fmi2::Fmu::open(&fmu_file.path).unwrap();
    let mut a = fmu.instantiate("a", false, false).unwrap();
    let mut b = fmu.instantiate("b", false, false).unwrap();
    a.setup_experiment(None, 0.0, None).unwrap();
    b.setup_experiment(None, 0.0, None).unwrap();
    b.set_real_by_name("a", 1.4).unwrap();
    init(&mut a);
    init(&mut b);
    for i in 0..10 {
        a.do_step(i as f64, 1.0).unwrap();
        b.do_step(i as f64, 1.0).unwrap();
    }
    let (xa, xb) = (
        a.get_real_by_name("x").unwrap(),
        b.get_real_by_name("x").unwrap(),
    );
    assert!((xa - (-7.0f64).exp()).abs() <= 1e-8);
    assert!((xb - (-14.0f64).exp()).abs() <= 1e-8);
    assert!((xa - xb).abs() > 1e-4);
}

#[test]
fn time_event_switches_exactly_at_t1() {
    let fmu = build(&time_event());
    let mut inst = start(&fmu.path, "te");
    init(&mut inst);
    assert_eq!(inst.get_real_by_name("y").unwrap(), 1.0);
    run_to(&mut inst, 3.0, 0.5);
    let t1 = 1.2345;
    let x = inst.get_real_by_name("x").unwrap();
    let exact = t1 + 2.0 * (3.0 - t1);
    assert!((x - exact).abs() <= 1e-9, "{x} vs {exact}");
    assert_eq!(inst.get_real_by_name("y").unwrap(), 2.0);
}

#[test]
fn a_time_event_inside_a_step_ends_the_step_exactly_there() {
    // y = if time < t1 then 1 else 2 with t1 = 1.2345 inside the step
    // [1, 1.5]: the integrator ends a step exactly at t1 (a time event),
    // so x = integral of y is exact up to rounding; a located event (the
    // bracket right end, up to 1e-13 s late) would be off by up to 1e-13.
    let fmu = build(&time_event());
    for h in [0.5, 3.0] {
        let mut inst = start(&fmu.path, "te");
        init(&mut inst);
        run_to(&mut inst, 3.0, h);
        let x = inst.get_real_by_name("x").unwrap();
        let exact = 1.2345 + 2.0 * (3.0 - 1.2345);
        assert!(
            (x - exact).abs() <= 4.0 * f64::EPSILON * exact,
            "h = {h}: {x} vs {exact}"
        );
    }
}

#[test]
fn reset_restores_default_parameters_and_start_values() {
    let fmu = build(&decay());
    let mut inst = start(&fmu.path, "r");
    inst.set_real_by_name("a", 3.0).unwrap();
    init(&mut inst);
    run_to(&mut inst, 2.0, 1.0);
    inst.reset().unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    assert_eq!(inst.get_real_by_name("a").unwrap(), 0.7);
    assert_eq!(inst.get_real_by_name("x").unwrap(), 1.0);
    inst.exit_initialization_mode().unwrap();
    run_to(&mut inst, 10.0, 1.0);
    let x = inst.get_real_by_name("x").unwrap();
    assert!((x - (-7.0f64).exp()).abs() <= 1e-8);
}

#[test]
fn restoring_an_fmu_state_repeats_the_same_trajectory() {
    let fmu = build(&hysteresis());
    let mut inst = start(&fmu.path, "s");
    init(&mut inst);
    run_to(&mut inst, 3.0, 1.0);
    let state = inst.get_fmu_state().unwrap();
    for i in 3..8 {
        inst.do_step(i as f64, 1.0).unwrap();
    }
    let first = (
        inst.get_real_by_name("x").unwrap(),
        inst.get_boolean_by_name("on").unwrap(),
    );
    inst.set_fmu_state(&state).unwrap();
    assert_eq!(inst.time(), 3.0);
    for i in 3..8 {
        inst.do_step(i as f64, 1.0).unwrap();
    }
    let second = (
        inst.get_real_by_name("x").unwrap(),
        inst.get_boolean_by_name("on").unwrap(),
    );
    assert_eq!(first, second);
    let bytes = inst.serialize_fmu_state(&state).unwrap();
    let again = inst.deserialize_fmu_state(&bytes).unwrap();
    inst.set_fmu_state(&again).unwrap();
    assert_eq!(inst.get_real_by_name("x").unwrap().to_bits(), {
        let mut other = start(&fmu.path, "s2");
        init(&mut other);
        run_to(&mut other, 3.0, 1.0);
        other.get_real_by_name("x").unwrap().to_bits()
    });
}

#[test]
fn calculated_variables_and_fixed_parameters_after_initialisation_cannot_be_set() {
    let fmu = build(&decay());
    let mut inst = start(&fmu.path, "c");
    init(&mut inst);
    assert!(inst.set_real_by_name("y", 1.0).is_err());
    // x0 is read by the start value of x: fixed
    let fmu = build(&first_order());
    let mut inst = start(&fmu.path, "c");
    init(&mut inst);
    let e = inst.set_real_by_name("x0", 1.0).unwrap_err().to_string();
    assert!(e.contains("x0") && e.contains("tunable"), "{e}");
    inst.set_real_by_name("T", 1.0).unwrap();
}

/// `der(x) = -(a*b) x`, x(0) = x0; `c = a*b` a calculated parameter, output
/// `y = c`: a tunable product that is hoisted (computed once per parameter
/// change) and a dependent parameter.
fn tunable_product() -> Model {
    let mut b = Builder::new("TunableProduct");
    let a = b.param("a", 0.7);
    let bb = b.param("b", 2.0);
    let x0 = b.param("x0", 1.0);
    let c = b.m.variables.len();
    b.m.variables.push(fmu_codegen::ir::Variable {
        name: "c".into(),
        kind: fmu_codegen::ir::VarKind::Parameter,
        ty: fmu_codegen::ir::ScalarType::Real,
        start: Some(mul(var(a), var(bb))),
        unit: None,
        description: String::new(),
        is_output: false,
    });
    let x = b.state("x", var(x0), true);
    b.der(x, Expr::Neg(Box::new(mul(mul(var(a), var(bb)), var(x)))));
    b.alg("y", var(fmu_codegen::ir::VarId(c)), true);
    b.m
}

#[test]
fn tunable_parameters_are_declared_tunable_and_structural_ones_fixed() {
    let fmu = build(&tunable_product());
    let f = fmi2::Fmu::open(&fmu.path).unwrap();
    let variability = |name: &str| f.variable(name).unwrap().variability;
    assert_eq!(variability("a"), fmi2::Variability::Tunable);
    assert_eq!(variability("b"), fmi2::Variability::Tunable);
    assert_eq!(
        variability("c"),
        fmi2::Variability::Tunable,
        "depends on a, b"
    );
    assert_eq!(variability("x0"), fmi2::Variability::Fixed, "a start value");
}

#[test]
fn a_tunable_parameter_set_between_steps_acts_from_then_on() {
    let fmu = build(&tunable_product());
    let mut inst = start(&fmu.path, "t");
    init(&mut inst);
    run_to(&mut inst, 2.0, 0.5);
    inst.set_real_by_name("a", 0.2).unwrap();
    // the dependent parameter follows at once
    assert_eq!(inst.get_real_by_name("y").unwrap(), 0.2 * 2.0);
    for i in 4..10 {
        inst.do_step(i as f64 * 0.5, 0.5).unwrap();
    }
    let x = inst.get_real_by_name("x").unwrap();
    let exact = (-0.7f64 * 2.0 * 2.0).exp() * (-0.2f64 * 2.0 * 3.0).exp();
    assert!((x - exact).abs() <= 1e-9, "x = {x}, closed form {exact}");
}

#[test]
fn setting_a_tunable_parameter_to_its_value_changes_nothing_bitwise() {
    let fmu = build(&tunable_product());
    let run = |touch: bool| {
        let mut inst = start(&fmu.path, "t");
        init(&mut inst);
        let mut xs = Vec::new();
        for i in 0..20 {
            if touch {
                inst.set_real_by_name("a", 0.7).unwrap();
                inst.set_real_by_name("b", 2.0).unwrap();
            }
            inst.do_step(i as f64 * 0.5, 0.5).unwrap();
            xs.push(inst.get_real_by_name("x").unwrap().to_bits());
        }
        xs
    };
    assert_eq!(run(true), run(false));
    // ... while a real change does change the trajectory
    let mut inst = start(&fmu.path, "t");
    init(&mut inst);
    inst.set_real_by_name("b", 2.5).unwrap();
    inst.do_step(0.0, 0.5).unwrap();
    let x = inst.get_real_by_name("x").unwrap();
    assert!((x - (-0.7f64 * 2.5 * 0.5).exp()).abs() <= 1e-10, "{x}");
}

#[test]
fn a_tunable_time_threshold_moved_into_the_past_switches_at_the_next_step() {
    // y = if time < t1 then 1 else 2, der(x) = y: with t1 = 1.2345 moved to
    // 0.5 at t = 1, y is 2 from t = 1 on, so x(2) = 1 + 2.
    let fmu = build(&time_event());
    let mut inst = start(&fmu.path, "t");
    init(&mut inst);
    inst.do_step(0.0, 1.0).unwrap();
    inst.set_real_by_name("t1", 0.5).unwrap();
    inst.do_step(1.0, 1.0).unwrap();
    let x = inst.get_real_by_name("x").unwrap();
    assert!((x - 3.0).abs() <= 1e-12, "x = {x}");
    assert_eq!(inst.get_real_by_name("y").unwrap(), 2.0);
}

fn feeder_run(k: f64, t_end: f64) -> (Vec<f64>, Vec<f64>) {
    let fmu = build(&feeder());
    let mut inst = start(&fmu.path, "feeder");
    init(&mut inst);
    let (mut v, mut p) = (
        vec![inst.get_real_by_name("v").unwrap()],
        vec![inst.get_real_by_name("P_total").unwrap()],
    );
    for i in 0..(t_end as usize) {
        inst.set_real_by_name("k_in", k).unwrap();
        inst.do_step(i as f64, 1.0).unwrap();
        v.push(inst.get_real_by_name("v").unwrap());
        p.push(inst.get_real_by_name("P_total").unwrap());
    }
    (v, p)
}

#[test]
fn uncontrolled_feeder_keeps_v_at_1_and_power_in_multiples_of_g0() {
    let (v, p) = feeder_run(0.0, 200.0);
    assert!(
        (p[0] - 1.4).abs() < 1e-12,
        "10 TCLs on at the start: {}",
        p[0]
    );
    for (vi, pi) in v.iter().zip(&p) {
        assert_eq!(*vi, 1.0);
        let n = pi / 0.14;
        assert!((n - n.round()).abs() < 1e-9, "P_total = {pi}");
    }
    assert!(
        p.iter().any(|x| (x - p[0]).abs() > 0.1),
        "some TCL switches in 200 s"
    );
}

#[test]
fn controlled_feeder_keeps_v_within_its_limits() {
    let (v, p) = feeder_run(7.0, 200.0);
    for x in &v {
        assert!((0.9 - 1e-12..=1.1 + 1e-12).contains(x), "v = {x}");
    }
    assert!(
        v.iter().any(|x| (x - 1.0).abs() > 1e-3),
        "the controller acts"
    );
    let mse = p.iter().map(|x| (x - 1.2).powi(2)).sum::<f64>() / p.len() as f64;
    eprintln!("feeder k=7: MSE vs 1.2 = {mse:.4}");
}

#[test]
fn min_kink_is_an_event_and_integrated_accurately() {
    // der(x) = min(1, x), x(0) = 0.5: x = 0.5 e^t until x = 1 at t = ln 2,
    // then x = 1 + (t - ln 2).
    let mut b = Builder::new("Kink");
    let x = b.state("x", num(0.5), true);
    b.der(
        x,
        call(fmu_codegen::ir::Function::Min, vec![num(1.0), var(x)]),
    );
    let fmu = build(&b.m);
    let mut inst = start(&fmu.path, "kink");
    init(&mut inst);
    run_to(&mut inst, 3.0, 1.5);
    let exact = 1.0 + (3.0 - 2f64.ln());
    let got = inst.get_real_by_name("x").unwrap();
    assert!((got - exact).abs() <= 1e-9, "{got} vs {exact}");
}

#[test]
fn input_change_between_steps_re_evaluates_relations_at_once() {
    // y = if u > 0.5 then 1 else 0; der(x) = y.
    let mut b = Builder::new("InputRelation");
    let u = b.input("u", 0.0);
    let y = b.alg(
        "y",
        ite(
            cmp(fmu_codegen::ir::CompareOp::Gt, var(u), num(0.5)),
            num(1.0),
            num(0.0),
        ),
        true,
    );
    let x = b.state("x", num(0.0), true);
    b.der(x, var(y));
    let fmu = build(&b.m);
    let mut inst = start(&fmu.path, "in");
    init(&mut inst);
    inst.do_step(0.0, 1.0).unwrap();
    assert_eq!(inst.get_real_by_name("x").unwrap(), 0.0);
    inst.set_real_by_name("u", 1.0).unwrap();
    inst.do_step(1.0, 1.0).unwrap();
    assert_eq!(inst.get_real_by_name("y").unwrap(), 1.0);
    assert!((inst.get_real_by_name("x").unwrap() - 1.0).abs() < 1e-12);
}

#[test]
fn tolerance_from_setup_experiment_is_used() {
    let fmu = build(&decay());
    let err = |tol: Option<f64>| {
        let f = fmi2::Fmu::open(&fmu.path).unwrap();
        let mut inst = f.instantiate("tol", false, false).unwrap();
        inst.setup_experiment(tol, 0.0, None).unwrap();
        init(&mut inst);
        run_to(&mut inst, 10.0, 10.0);
        (inst.get_real_by_name("x").unwrap() - (-7.0f64).exp()).abs()
    };
    let (loose, default) = (err(Some(1e-4)), err(None));
    assert!(loose <= 1e-4 * 1e-3 * 10.0, "loose {loose}");
    assert!(default <= 1e-12, "default {default}");
    assert!(loose > 10.0 * default, "loose {loose} default {default}");
}

#[test]
fn status_queries_answer_sensibly() {
    let fmu = build(&decay());
    let mut inst = start(&fmu.path, "st");
    init(&mut inst);
    inst.do_step(0.0, 0.5).unwrap();
    assert!(!inst.boolean_status(fmi2::StatusKind::Terminated).unwrap());
    assert_eq!(inst.last_successful_time().unwrap(), 0.5);
    inst.terminate().unwrap();
}

#[test]
fn feeder_reference_steps_down_at_t_ref_step() {
    let fmu = build(&feeder());
    let mut inst = start(&fmu.path, "step");
    inst.set_real_by_name("P_ref_height", 1.1).unwrap();
    inst.set_real_by_name("P_ref_step", 0.3).unwrap();
    inst.set_real_by_name("t_ref_step", 100.0).unwrap();
    init(&mut inst);
    assert!((inst.get_real_by_name("P_ref").unwrap() - 1.4).abs() < 1e-12);
    for i in 0..101 {
        inst.do_step(i as f64, 1.0).unwrap();
        let expect = if (i + 1) < 100 { 1.4 } else { 1.1 };
        let got = inst.get_real_by_name("P_ref").unwrap();
        assert!((got - expect).abs() < 1e-12, "t={} P_ref={got}", i + 1);
    }
}

/// Closed-form switching times of TCL `i` (1-based) at v = 1 (k = 0):
/// between switches theta' = (theta - A) / (R C) with A = theta_a - R P.
fn uncontrolled_switch_times(i: usize, t_end: f64) -> Vec<(f64, bool)> {
    let (r, g0, theta_a, lo, hi) = (200.0, 0.14, 32.0, 19.75, 20.25);
    let rc = r * tcl_model::capacitance(i, 20);
    let j = ((i - 1) % 10) as f64;
    let mut theta = lo + (j + 0.5) / 10.0 * (hi - lo);
    let mut on = i <= 10;
    let mut t = 0.0;
    let mut out = Vec::new();
    loop {
        let a = theta_a - if on { r * g0 } else { 0.0 };
        let target = if on { hi } else { lo };
        // theta(t) = a + (theta - a) e^{dt / rc}
        let dt = rc * ((target - a) / (theta - a)).ln();
        t += dt;
        if t > t_end {
            return out;
        }
        on = !on;
        theta = target;
        out.push((t, on));
    }
}

#[test]
fn uncontrolled_feeder_switches_at_the_closed_form_times() {
    let fmu = build(&feeder());
    let mut inst = start(&fmu.path, "closed");
    inst.set_debug_logging(true, &["logEvents"]).unwrap();
    init(&mut inst);
    run_to(&mut inst, 600.0, 1.0);
    let got = events(&inst.take_log());
    let mut worst = 0.0f64;
    let mut n = 0;
    for i in 1..=20 {
        let name = format!("tcl[{i}].on");
        let mine: Vec<_> = got.iter().filter(|e| e.1 == name).collect();
        let exact = uncontrolled_switch_times(i, 600.0);
        assert_eq!(mine.len(), exact.len(), "{name}: {mine:?} vs {exact:?}");
        for (m, (t, on)) in mine.iter().zip(&exact) {
            assert_eq!(m.2, if *on { "true" } else { "false" });
            worst = worst.max((m.0 - t).abs());
            n += 1;
        }
    }
    eprintln!("{n} switching events, worst time error {worst:.2e} s");
    assert!(n > 40);
    assert!(worst <= 1e-9, "worst event time error {worst}");
}

#[test]
fn instances_on_different_threads_give_the_sequential_results() {
    let fmu = build(&feeder());
    let run = |k: f64| {
        let f = fmi2::Fmu::open(&fmu.path).unwrap();
        let mut inst = f.instantiate("thread", false, false).unwrap();
        inst.setup_experiment(None, 0.0, None).unwrap();
        inst.set_real_by_name("k_in", k).unwrap();
        init(&mut inst);
        run_to(&mut inst, 100.0, 1.0);
        inst.get_real_by_name("v").unwrap().to_bits()
    };
    let sequential = (run(2.0), run(7.0));
    let parallel = std::thread::scope(|s| {
        let a = s.spawn(|| run(2.0));
        let b = s.spawn(|| run(7.0));
        (a.join().unwrap(), b.join().unwrap())
    });
    assert_eq!(sequential, parallel);
    assert_ne!(sequential.0, sequential.1);
}

#[test]
fn integer_counter_with_pre_counts_switchings() {
    use fmu_codegen::ir::{Assignment, ScalarType, VarKind, Variable};
    let mut m = hysteresis();
    m.variables.push(Variable {
        name: "n".into(),
        kind: VarKind::Discrete,
        ty: ScalarType::Integer,
        start: Some(num(0.0)),
        unit: None,
        description: "number of switch-ons".into(),
        is_output: true,
    });
    let n = fmu_codegen::ir::VarId(m.variables.len() - 1);
    m.whens[0].branches[0].assignments.push(Assignment {
        target: n,
        value: add(Expr::Pre(n), num(1.0)),
    });
    let fmu = build(&m);
    let mut inst = start(&fmu.path, "count");
    inst.set_debug_logging(true, &["logEvents"]).unwrap();
    init(&mut inst);
    run_to(&mut inst, 20.0, 1.0);
    let ons = hysteresis_switch_times(20.0).iter().filter(|e| e.1).count();
    assert_eq!(inst.get_integer_by_name("n").unwrap(), ons as i32);
    let log = events(&inst.take_log());
    let counts: Vec<_> = log
        .iter()
        .filter(|e| e.1 == "n")
        .map(|e| e.2.clone())
        .collect();
    let expected: Vec<String> = (1..=ons).map(|k| k.to_string()).collect();
    assert_eq!(counts, expected);
}

/// v and P_total after every 1 s step, and the event log.
type Trace = (Vec<f64>, Vec<f64>, Vec<(f64, String, String)>);

/// The trace of the feeder built with `options`, k = 7 (switching and
/// clamping) and stochastic u.
fn feeder_trace(options: &BuildOptions) -> Trace {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("Feeder.fmu");
    build_fmu(&feeder(), &path, options).unwrap();
    let fmu = fmi2::Fmu::open(&path).unwrap();
    let mut inst = fmu.instantiate("feeder", false, true).unwrap();
    inst.set_debug_logging(true, &["logEvents"]).unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    for i in 1..=20 {
        let u = ((i * 37) % 20) as f64 / 20.0;
        inst.set_real_by_name(&format!("tcl[{i}].u"), u).unwrap();
    }
    init(&mut inst);
    let (mut v, mut p) = (Vec::new(), Vec::new());
    for i in 0..200 {
        inst.set_real_by_name("k_in", 7.0).unwrap();
        inst.do_step(i as f64, 1.0).unwrap();
        v.push(inst.get_real_by_name("v").unwrap());
        p.push(inst.get_real_by_name("P_total").unwrap());
    }
    (v, p, events(&inst.take_log()))
}

#[test]
fn rolled_loops_give_bit_identical_results_to_straight_line_code() {
    let straight = BuildOptions {
        roll_loops: false,
        ..BuildOptions::default()
    };
    let rolled = feeder_trace(&BuildOptions::default());
    let plain = feeder_trace(&straight);
    assert!(rolled.2.len() > 50, "{} events", rolled.2.len());
    assert_eq!(rolled, plain);
    // and the rolled code really is loops
    let src = |o: &BuildOptions| {
        let g = fmu_codegen::generate_with_options(&feeder(), o).unwrap();
        g.files
            .into_iter()
            .find(|f| f.name == "model.c")
            .unwrap()
            .contents
    };
    let (r, s) = (src(&BuildOptions::default()), src(&straight));
    assert!(r.contains("for (k_ = 0; k_ < 20; k_++)"));
    assert!(!s.contains("for (k_"));
    assert!(r.lines().count() * 2 < s.lines().count());
}

#[test]
fn a_sum_over_many_states_is_added_left_to_right_in_a_loop() {
    // der(x_i) = -a_i x_i for 300 states; y = sum of the x_i.
    let n = 300;
    let mut b = Builder::new("ManySum");
    let mut xs = Vec::new();
    for i in 0..n {
        let a = b.param(&format!("a[{}]", i + 1), 0.1 + 0.01 * i as f64);
        let x = b.state(&format!("x[{}]", i + 1), num(1.0 + i as f64), false);
        b.der(x, Expr::Neg(Box::new(mul(var(a), var(x)))));
        xs.push(x);
    }
    b.alg("y", Expr::Sum(xs.iter().map(|x| var(*x)).collect()), true);
    let g = fmu_codegen::generate_sources(&b.m).unwrap();
    let c = &g
        .files
        .iter()
        .find(|f| f.name == "model.c")
        .unwrap()
        .contents;
    assert!(c.contains("S[0] = (S[0] + R["), "{c}");
    assert!(
        c.contains(&format!("for (k_ = 0; k_ < {}; k_++)", n - 1)),
        "{c}"
    );
    let fmu = build(&b.m);
    let mut inst = start(&fmu.path, "sum");
    init(&mut inst);
    run_to(&mut inst, 2.0, 0.5);
    let mut sum = 0.0;
    for (i, _) in xs.iter().enumerate() {
        let x = inst.get_real_by_name(&format!("x[{}]", i + 1)).unwrap();
        let exact = (1.0 + i as f64) * (-(0.1 + 0.01 * i as f64) * 2.0).exp();
        assert!(
            (x - exact).abs() < 1e-8 * exact,
            "x[{}] = {x} vs {exact}",
            i + 1
        );
        sum = if i == 0 { x } else { sum + x };
    }
    assert_eq!(inst.get_real_by_name("y").unwrap(), sum);
}
