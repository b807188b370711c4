//! Known-answer tests of arrays of components: `C c[n](...)` with array and
//! `each` modifiers, `for` equations, `c[i].x` indices and `sum(c.x)`, with
//! `n` a structural parameter set at export.

use std::collections::BTreeMap;

use fmi2::Fmu;
use fmu_codegen::ir::{Expr, Model, VarKind};
use fmu_codegen::BuildOptions;
use modelica_fmu::{export_with, load_model, load_model_with, StructuralParameters};

/// `c[i]` decays at rate `k_i` from `x0`: `x_i(t) = x0 exp(-k_i g t)`.
const CELLS: &str = "package P
  model Cell
    parameter Real k = 1;
    parameter Real x0 = 1;
    parameter Boolean fast = false;
    input Real g;
    Real x(start = x0, fixed = true);
    output Real y;
  equation
    der(x) = -(if fast then 2 * k else k) * g * x;
    y = x;
  end Cell;
  model Bank
    parameter Integer n = 3 \"number of cells\";
    parameter Real gain = 0.5;
    Cell c[n](k = {0.1 * i for i in 1:n}, each x0 = 2, fast = fill(false, n));
    output Real total;
    output Real last;
  equation
    for i in 1:n loop
      c[i].g = gain;
    end for;
    total = sum(c.y);
    last = c[n].y;
  end Bank;
end P;
";

fn start(m: &Model, name: &str) -> Option<Expr> {
    m.variables
        .iter()
        .find(|v| v.name == name)
        .unwrap_or_else(|| panic!("no variable `{name}`"))
        .start
        .clone()
}

fn fold(e: &Expr) -> f64 {
    use fmu_codegen::ir::BinaryOp;
    match e {
        Expr::Real(x) => *x,
        Expr::Neg(a) => -fold(a),
        Expr::Binary(BinaryOp::Add, a, b) => fold(a) + fold(b),
        Expr::Binary(BinaryOp::Mul, a, b) => fold(a) * fold(b),
        other => panic!("not constant: {other:?}"),
    }
}

fn params(pairs: &[(&str, i64)]) -> StructuralParameters {
    pairs.iter().map(|(n, v)| (n.to_string(), *v)).collect()
}

#[test]
fn array_and_each_modifiers_give_every_element_its_value() {
    let m = load_model(CELLS, "P.mo", "P.Bank").unwrap();
    for i in 1..=3 {
        assert_eq!(
            start(&m, &format!("c[{i}].k")),
            Some(Expr::Real(0.1 * i as f64))
        );
        assert_eq!(start(&m, &format!("c[{i}].x0")), Some(Expr::Real(2.0)));
        assert_eq!(
            start(&m, &format!("c[{i}].fast")),
            Some(Expr::Boolean(false))
        );
    }
    let states: Vec<&str> = m
        .variables
        .iter()
        .filter(|v| v.kind == VarKind::State)
        .map(|v| v.name.as_str())
        .collect();
    assert_eq!(states, ["c[1].x", "c[2].x", "c[3].x"]);
    assert!(m.variables.iter().all(|v| v.name != "n"));
}

#[test]
fn a_structural_parameter_set_at_export_resizes_the_array() {
    let m = load_model_with(CELLS, "P.mo", "P.Bank", &params(&[("n", 40)])).unwrap();
    let states = m
        .variables
        .iter()
        .filter(|v| v.kind == VarKind::State)
        .count();
    assert_eq!(states, 40);
    assert_eq!(start(&m, "c[40].k"), Some(Expr::Real(0.1 * 40.0)));
    let total = m
        .assignments
        .iter()
        .find(|a| m.variables[a.target.0].name == "total")
        .unwrap();
    let Expr::Sum(terms) = &total.value else {
        panic!("{:?}", total.value)
    };
    let names: Vec<&str> = terms
        .iter()
        .map(|t| match t {
            Expr::Var(v) => m.variables[v.0].name.as_str(),
            other => panic!("{other:?}"),
        })
        .collect();
    let expected: Vec<String> = (1..=40).map(|i| format!("c[{i}].y")).collect();
    assert_eq!(names, expected, "summed left to right in index order");
}

#[test]
fn exported_array_model_matches_the_closed_form() {
    let dir = tempfile::tempdir().unwrap();
    let mo = dir.path().join("P.mo");
    std::fs::write(&mo, CELLS).unwrap();
    for n in [3usize, 300] {
        let out = dir.path().join(format!("Bank{n}.fmu"));
        let report = export_with(
            &mo,
            "P.Bank",
            &params(&[("n", n as i64)]),
            &out,
            &BuildOptions::default(),
        )
        .unwrap();
        assert_eq!(report.states, n);
        let fmu = Fmu::open(&out).unwrap();
        let mut inst = fmu.instantiate("bank", false, false).unwrap();
        inst.setup_experiment(None, 0.0, None).unwrap();
        inst.enter_initialization_mode().unwrap();
        inst.set_real_by_name("c[2].k", 1.0).unwrap();
        inst.exit_initialization_mode().unwrap();
        for step in 0..4 {
            inst.do_step(step as f64 * 0.5, 0.5).unwrap();
        }
        let exact = |i: usize| {
            let k = if i == 2 { 1.0 } else { 0.1 * i as f64 };
            2.0 * (-k * 0.5 * 2.0f64).exp()
        };
        let mut total = 0.0;
        for i in 1..=n {
            let x = inst.get_real_by_name(&format!("c[{i}].x")).unwrap();
            assert!((x - exact(i)).abs() <= 1e-8, "n = {n}: c[{i}].x = {x}");
            total = if i == 1 { x } else { total + x };
        }
        assert_eq!(inst.get_real_by_name("total").unwrap(), total);
        let last = inst.get_real_by_name("last").unwrap();
        assert_eq!(last, inst.get_real_by_name(&format!("c[{n}].x")).unwrap());
    }
}

#[test]
fn nested_for_loops_with_index_arithmetic_and_bindings_over_elements() {
    let src = "package P
  model Cell
    input Real u;
    Real x(start = 0, fixed = true);
  equation
    der(x) = u;
  end Cell;
  model Grid
    parameter Integer rows = 2;
    parameter Integer cols = 3;
    Cell c[rows * cols];
    Real s = sum(c.x) \"a binding over the elements\";
  equation
    for i in 1:rows, j in 1:cols loop
      c[(i - 1) * cols + j].u = 10 * i + j;
    end for;
  end Grid;
end P;
";
    for cols in [3, 200] {
        let m = load_model_with(src, "P.mo", "P.Grid", &params(&[("cols", cols)])).unwrap();
        let input_of = |k: i64| {
            let name = format!("c[{k}].u");
            let a = m
                .assignments
                .iter()
                .find(|a| m.variables[a.target.0].name == name)
                .unwrap_or_else(|| panic!("{name} assigned"));
            a.value.clone()
        };
        // the indices are substituted (`10 * 1 + 1`), the arithmetic stays
        assert_eq!(fold(&input_of(1)), 11.0);
        assert_eq!(fold(&input_of(cols)), 10.0 + cols as f64);
        assert_eq!(fold(&input_of(cols + 2)), 22.0);
        let s = m
            .assignments
            .iter()
            .find(|a| m.variables[a.target.0].name == "s")
            .unwrap();
        assert!(matches!(&s.value, Expr::Sum(t) if t.len() == 2 * cols as usize));
    }
}

#[test]
fn literal_arrays_and_reversed_indices() {
    let src = "model Cell
  parameter Real a = 0;
  input Real u;
  output Real y;
equation
  y = a + u;
end Cell;
model Top
  Cell c[3](a = {1.5, -2, 3e-1});
  output Real z;
equation
  for i in 1:3 loop
    c[4 - i].u = i;
  end for;
  z = sum(c.y);
end Top;
";
    let m = load_model(src, "T.mo", "Top").unwrap();
    let starts: BTreeMap<String, Option<Expr>> = (1..=3)
        .map(|i| (format!("c[{i}].a"), start(&m, &format!("c[{i}].a"))))
        .collect();
    assert_eq!(starts["c[1].a"], Some(Expr::Real(1.5)));
    assert_eq!(starts["c[2].a"], Some(Expr::Neg(Box::new(Expr::Real(2.0)))));
    assert_eq!(starts["c[3].a"], Some(Expr::Real(0.3)));
    let u3 = m
        .assignments
        .iter()
        .find(|a| m.variables[a.target.0].name == "c[3].u")
        .unwrap();
    assert_eq!(u3.value, Expr::Real(1.0));
}
