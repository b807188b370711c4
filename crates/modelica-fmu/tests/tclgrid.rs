//! `modelica/TCLGrid.mo` loads into the IR that MODEL.md describes.

use std::collections::{HashMap, HashSet};

use fmu_codegen::ir::{BinaryOp, Expr, Model, ScalarType, VarId, VarKind};
use modelica_fmu::load_model;

const CAPACITANCES: [f64; 20] = [
    2.0, 2.2286, 2.4571, 2.6857, 2.9143, 3.1429, 3.3714, 3.6, 3.8286, 4.0571, 4.2857, 4.5143,
    4.7429, 4.9714, 5.2, 5.4286, 5.6571, 5.8857, 6.1143, 6.3429,
];

fn feeder() -> Model {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../modelica/TCLGrid.mo");
    let source = std::fs::read_to_string(path).expect("modelica/TCLGrid.mo");
    load_model(&source, "TCLGrid.mo", "TCLGrid.Feeder").expect("TCLGrid.Feeder loads")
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
        assert!(states.contains(&format!("tcl{i}.theta").as_str()));
    }
    let discretes = of(VarKind::Discrete);
    assert_eq!(discretes.len(), 20, "{discretes:?}");
    for i in 1..=20 {
        let on = &m.variables[id(&m, &format!("tcl{i}.on")).0];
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
        assert_eq!(start_number(&m, &format!("tcl{n}.C")), *c, "tcl{n}.C");
        let j = (i % 10) as f64;
        let theta0 = 19.75 + (j + 0.5) / 10.0 * 0.5;
        let got = start_number(&m, &format!("tcl{n}.theta_start"));
        assert!(
            (got - theta0).abs() < 1e-12,
            "tcl{n}.theta_start = {got}, want {theta0}"
        );
        let on_start = &m.variables[id(&m, &format!("tcl{n}.on_start")).0];
        assert_eq!(on_start.kind, VarKind::Parameter);
        assert_eq!(
            on_start.start,
            Some(Expr::Boolean(n <= 10)),
            "tcl{n}.on_start"
        );
        // Unmodified parameters keep the class defaults.
        assert_eq!(start_number(&m, &format!("tcl{n}.R")), 200.0);
        assert_eq!(start_number(&m, &format!("tcl{n}.u")), 0.0);
    }
    assert_eq!(start_number(&m, "tcl7.C"), 3.3714);
}

#[test]
fn start_values_reference_the_start_parameters() {
    let m = feeder();
    let theta = &m.variables[id(&m, "tcl7.theta").0];
    assert_eq!(theta.start, Some(Expr::Var(id(&m, "tcl7.theta_start"))));
    assert_eq!(theta.unit.as_deref(), Some("degC"));
    let on = &m.variables[id(&m, "tcl7.on").0];
    assert_eq!(on.start, Some(Expr::Var(id(&m, "tcl7.on_start"))));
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
        .find(|a| a.target == id(&m, "tcl7.v"))
        .expect("tcl7.v assigned");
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
