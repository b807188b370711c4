//! `modelica/TCLGrid.mo` loads into the IR that docs/model.md describes, for
//! the paper's 20 TCLs and for other sizes.

use std::collections::{HashMap, HashSet};

use fmu_codegen::ir::{BinaryOp, Expr, Model, ScalarType, VarId, VarKind};
use modelica_fmu::{load_model, load_model_with, StructuralParameters};

const CAPACITANCES: [f64; 20] = [
    2.0, 2.2286, 2.4571, 2.6857, 2.9143, 3.1429, 3.3714, 3.6, 3.8286, 4.0571, 4.2857, 4.5143,
    4.7429, 4.9714, 5.2, 5.4286, 5.6571, 5.8857, 6.1143, 6.3429,
];

fn source() -> String {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../modelica/TCLGrid.mo");
    std::fs::read_to_string(path).expect("modelica/TCLGrid.mo")
}

fn feeder() -> Model {
    load_model(&source(), "TCLGrid.mo", "TCLGrid.Feeder").expect("TCLGrid.Feeder loads")
}

fn feeder_of(n: i64) -> Model {
    let params = StructuralParameters::from([("n".to_string(), n)]);
    load_model_with(&source(), "TCLGrid.mo", "TCLGrid.Feeder", &params)
        .expect("TCLGrid.Feeder loads")
}

/// The value of a parameter's start (a literal or a constant expression).
fn start_value(model: &Model, name: &str) -> f64 {
    fn value(e: &Expr) -> f64 {
        match e {
            Expr::Real(x) => *x,
            Expr::Binary(BinaryOp::Mul, a, b) => value(a) * value(b),
            other => panic!("not a constant: {other:?}"),
        }
    }
    value(
        model.variables[id(model, name).0]
            .start
            .as_ref()
            .expect("a start value"),
    )
}

fn id(model: &Model, name: &str) -> VarId {
    VarId(
        model
            .variables
            .iter()
            .position(|v| v.name == name)
            .unwrap_or_else(|| panic!("no variable `{name}`")),
    )
}

fn start_number(model: &Model, name: &str) -> f64 {
    match model.variables[id(model, name).0].start {
        Some(Expr::Real(x)) => x,
        ref other => panic!("start of `{name}` is {other:?}"),
    }
}

#[test]
fn feeder_has_21_states_20_discretes_one_input_and_the_three_outputs() {
    let m = feeder();
    let of = |k: VarKind| -> Vec<&str> {
        m.variables
            .iter()
            .filter(|v| v.kind == k)
            .map(|v| v.name.as_str())
            .collect()
    };
    let states = of(VarKind::State);
    assert_eq!(states.len(), 21, "{states:?}");
    assert!(states.contains(&"v"));
    for i in 1..=20 {
        assert!(states.contains(&format!("tcl[{i}].theta").as_str()));
    }
    let discretes = of(VarKind::Discrete);
    assert_eq!(discretes.len(), 20, "{discretes:?}");
    for i in 1..=20 {
        let on = &m.variables[id(&m, &format!("tcl[{i}].on")).0];
        assert_eq!(on.kind, VarKind::Discrete);
        assert_eq!(on.ty, ScalarType::Boolean);
    }
    assert_eq!(of(VarKind::Input), vec!["k_in"]);
    let mut outputs: Vec<&str> = m
        .variables
        .iter()
        .filter(|v| v.is_output)
        .map(|v| v.name.as_str())
        .collect();
    outputs.sort_unstable();
    assert_eq!(outputs, vec!["P_ref", "P_total", "v"]);
    assert_eq!(m.identifier, "Feeder");
    assert_eq!(m.class_name, "TCLGrid.Feeder");
    assert_eq!(m.experiment.start_time, 0.0);
    assert_eq!(m.experiment.stop_time, 200.0);
}

#[test]
fn per_tcl_modifiers_survive_flattening() {
    let m = feeder();
    for (i, c) in CAPACITANCES.iter().enumerate() {
        let n = i + 1;
        assert_eq!(start_number(&m, &format!("tcl[{n}].C")), *c, "tcl[{n}].C");
        // The literals of the scalar model before arrays: 19.775, ..., 20.225.
        let theta0 = [
            19.775, 19.825, 19.875, 19.925, 19.975, 20.025, 20.075, 20.125, 20.175, 20.225,
        ][i % 10];
        let got = start_number(&m, &format!("tcl[{n}].theta_start"));
        assert_eq!(got, theta0, "tcl[{n}].theta_start");
        let on_start = &m.variables[id(&m, &format!("tcl[{n}].on_start")).0];
        assert_eq!(on_start.kind, VarKind::Parameter);
        assert_eq!(
            on_start.start,
            Some(Expr::Boolean(n <= 10)),
            "tcl[{n}].on_start"
        );
        // Unmodified parameters keep the class defaults.
        assert_eq!(start_number(&m, &format!("tcl[{n}].R")), 200.0);
        assert_eq!(start_number(&m, &format!("tcl[{n}].u")), 0.0);
    }
    assert_eq!(start_number(&m, "tcl[7].C"), 3.3714);
}

#[test]
fn start_values_reference_the_start_parameters() {
    let m = feeder();
    let theta = &m.variables[id(&m, "tcl[7].theta").0];
    assert_eq!(theta.start, Some(Expr::Var(id(&m, "tcl[7].theta_start"))));
    assert_eq!(theta.unit.as_deref(), Some("degC"));
    let on = &m.variables[id(&m, "tcl[7].on").0];
    assert_eq!(on.start, Some(Expr::Var(id(&m, "tcl[7].on_start"))));
    assert_eq!(start_number(&m, "v"), 1.0);
    assert_eq!(start_number(&m, "k_in"), 0.0);
    assert!(!theta.description.is_empty());
}

#[test]
fn voltage_derivative_is_solved_from_the_linear_form() {
    let m = feeder();
    let v = id(&m, "v");
    let d = m.derivatives.iter().find(|d| d.state == v).expect("der(v)");
    // T_v * der(v) = v_set - v  ->  der(v) = (v_set - v) / T_v
    let expected = Expr::Binary(
        BinaryOp::Div,
        Box::new(Expr::Binary(
            BinaryOp::Sub,
            Box::new(Expr::Var(id(&m, "v_set"))),
            Box::new(Expr::Var(v)),
        )),
        Box::new(Expr::Var(id(&m, "T_v"))),
    );
    assert_eq!(d.value, expected);
    assert_eq!(m.derivatives.len(), 21);
}

#[test]
fn assignments_define_every_algebraic_variable_once_in_evaluation_order() {
    let m = feeder();
    let algebraic: HashSet<VarId> = (0..m.variables.len())
        .map(VarId)
        .filter(|&i| m.variables[i.0].kind == VarKind::Algebraic)
        .collect();
    let mut defined = HashSet::new();
    for a in &m.assignments {
        assert!(algebraic.contains(&a.target));
        let mut reads = Vec::new();
        collect_vars(&a.value, &mut reads);
        for r in reads {
            if algebraic.contains(&r) {
                assert!(
                    defined.contains(&r),
                    "`{}` reads `{}` before it is assigned",
                    m.variables[a.target.0].name,
                    m.variables[r.0].name
                );
            }
        }
        assert!(defined.insert(a.target), "assigned twice");
    }
    assert_eq!(defined, algebraic);
    // Sub-component inputs are algebraic aliases of the bus voltage.
    let alias = m
        .assignments
        .iter()
        .find(|a| a.target == id(&m, "tcl[7].v"))
        .expect("tcl[7].v assigned");
    assert_eq!(alias.value, Expr::Var(id(&m, "v")));
}

#[test]
fn each_tcl_has_one_when_with_the_thermostat_branches_in_order() {
    let m = feeder();
    assert_eq!(m.whens.len(), 20);
    let mut by_target: HashMap<VarId, usize> = HashMap::new();
    for w in &m.whens {
        assert_eq!(w.branches.len(), 2);
        let on = w.branches[0].assignments[0].target;
        assert_eq!(w.branches[0].assignments[0].value, Expr::Boolean(true));
        assert_eq!(w.branches[1].assignments[0].target, on);
        assert_eq!(w.branches[1].assignments[0].value, Expr::Boolean(false));
        *by_target.entry(on).or_default() += 1;
    }
    assert!(by_target.values().all(|&n| n == 1));
}

#[test]
fn guid_seed_contains_class_and_source() {
    let m = feeder();
    assert!(m.guid_seed.starts_with("TCLGrid.Feeder\n"));
    assert!(m.guid_seed.contains("package TCLGrid"));
}

#[test]
fn loading_twice_gives_the_same_model() {
    assert_eq!(feeder(), feeder());
}

fn collect_vars(e: &Expr, out: &mut Vec<VarId>) {
    e.for_each_var(&mut |v| out.push(v));
}

#[test]
fn parameter_bound_to_an_expression_keeps_the_expression() {
    // rumoca turns `m = 2 * k` into an initial equation; it must come back
    // as the value of `c.m`, still depending on `c.k`.
    let src = "model Child\n  parameter Real k = 1;\n  parameter Real m = 2 * k;\n  input Real v;\n  Real x(start = 1);\nequation\n  der(x) = -k * m * v * x;\nend Child;\nmodel Top\n  Child c(k = 4);\nequation\n  c.v = 1;\nend Top;\n";
    let m = load_model(src, "T.mo", "Top").unwrap();
    assert_eq!(start_number(&m, "c.k"), 4.0);
    let cm = &m.variables[id(&m, "c.m").0];
    assert_eq!(
        cm.start,
        Some(Expr::Binary(
            BinaryOp::Mul,
            Box::new(Expr::Real(2.0)),
            Box::new(Expr::Var(id(&m, "c.k")))
        ))
    );
}

#[test]
fn the_capacitance_rule_gives_the_papers_list_bit_for_bit_at_n_20() {
    let m = feeder();
    let got: Vec<f64> = (1..=20)
        .map(|i| start_number(&m, &format!("tcl[{i}].C")))
        .collect();
    assert_eq!(got, CAPACITANCES);
}

#[test]
fn other_sizes_spread_the_same_capacitance_range_and_split_on_and_off() {
    for n in [1usize, 2, 7, 200] {
        let m = feeder_of(n as i64);
        let states = m
            .variables
            .iter()
            .filter(|v| v.kind == VarKind::State)
            .count();
        assert_eq!(states, n + 1, "n = {n}");
        let c = |i: usize| start_number(&m, &format!("tcl[{i}].C"));
        assert_eq!(c(1), 2.0);
        if n > 1 {
            assert_eq!(c(n), 6.3429, "n = {n}");
            for i in 1..n {
                assert!(c(i) < c(i + 1), "n = {n}: C increases");
            }
        }
        let m_on = n.div_ceil(2);
        for i in 1..=n {
            let on = &m.variables[id(&m, &format!("tcl[{i}].on_start")).0];
            assert_eq!(on.start, Some(Expr::Boolean(i <= m_on)), "n = {n}, i = {i}");
            let theta = start_number(&m, &format!("tcl[{i}].theta_start"));
            let j = ((i - 1) % m_on) as f64;
            assert_eq!(
                theta,
                19.75 + (j + 0.5) / m_on as f64 * 0.5,
                "n = {n}, i = {i}"
            );
            assert!((19.75..20.25).contains(&theta));
        }
        // the reference power scales with n: 0.06 p.u. per TCL
        assert_eq!(start_value(&m, "P_ref_height"), 0.06 * n as f64, "n = {n}");
        // n itself is fixed at export, not an FMU parameter
        assert!(m.variables.iter().all(|v| v.name != "n"));
    }
    assert_eq!(start_value(&feeder(), "P_ref_height"), 1.2);
    assert_eq!(start_number(&feeder_of(200), "tcl[200].C"), 6.3429);
    assert_eq!(start_number(&feeder_of(200), "tcl[100].C"), 4.1605);
}

#[test]
fn the_array_model_lowers_to_the_ir_of_the_scalar_model_it_replaces() {
    // The feeder as twenty hand-expanded scalar components (the model before
    // arrays, kept as a fixture): same variables in the same order, same
    // equations, same start values; the only differences are the names
    // (`tcl7.C` -> `tcl[7].C`), P_total as an n-ary sum of the same terms in
    // the same order, and P_ref_height = 0.06 * 20 (= 1.2) for 1.2.
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/TCLGrid_scalar20.mo"
    );
    let old = load_model(
        &std::fs::read_to_string(path).unwrap(),
        "old.mo",
        "TCLGrid.Feeder",
    )
    .unwrap();
    let new = feeder();
    let renamed = |name: &str| -> String {
        match name.strip_prefix("tcl").and_then(|r| r.split_once('.')) {
            Some((k, rest)) if k.parse::<usize>().is_ok() => format!("tcl[{k}].{rest}"),
            _ => name.to_string(),
        }
    };
    assert_eq!(old.variables.len(), new.variables.len());
    for (o, n) in old.variables.iter().zip(&new.variables) {
        assert_eq!(renamed(&o.name), n.name);
        assert_eq!(
            (o.kind, o.ty, &o.unit, o.is_output),
            (n.kind, n.ty, &n.unit, n.is_output),
            "{}",
            n.name
        );
        if n.name == "P_ref_height" {
            assert_eq!(start_value(&old, &o.name), start_value(&new, &n.name));
        } else {
            assert_eq!(o.start, n.start, "{}", n.name);
        }
    }
    fn chain(e: &Expr) -> Expr {
        match e {
            Expr::Sum(terms) => terms[1..].iter().fold(terms[0].clone(), |acc, t| {
                Expr::Binary(BinaryOp::Add, Box::new(acc), Box::new(t.clone()))
            }),
            other => other.clone(),
        }
    }
    assert_eq!(old.assignments.len(), new.assignments.len());
    for (o, n) in old.assignments.iter().zip(&new.assignments) {
        assert_eq!(o.target, n.target);
        assert_eq!(
            o.value,
            chain(&n.value),
            "{}",
            new.variables[n.target.0].name
        );
    }
    let total = new
        .assignments
        .iter()
        .find(|a| a.target == id(&new, "P_total"))
        .unwrap();
    assert!(matches!(&total.value, Expr::Sum(t) if t.len() == 20));
    assert_eq!(old.derivatives, new.derivatives);
    assert_eq!(old.whens, new.whens);
    assert_eq!(old.experiment, new.experiment);
}
