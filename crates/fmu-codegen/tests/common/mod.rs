//! Hand-built IR models for the tests (the Modelica front end is a separate
//! crate): a small builder plus the models used by several test files.
#![allow(dead_code)]

use fmu_codegen::ir::*;

pub struct Builder {
    pub m: Model,
}

pub fn var(v: VarId) -> Expr {
    Expr::Var(v)
}
pub fn num(x: f64) -> Expr {
    Expr::Real(x)
}
pub fn bin(op: BinaryOp, a: Expr, b: Expr) -> Expr {
    Expr::Binary(op, Box::new(a), Box::new(b))
}
pub fn add(a: Expr, b: Expr) -> Expr {
    bin(BinaryOp::Add, a, b)
}
pub fn sub(a: Expr, b: Expr) -> Expr {
    bin(BinaryOp::Sub, a, b)
}
pub fn mul(a: Expr, b: Expr) -> Expr {
    bin(BinaryOp::Mul, a, b)
}
pub fn div(a: Expr, b: Expr) -> Expr {
    bin(BinaryOp::Div, a, b)
}
pub fn pow(a: Expr, b: Expr) -> Expr {
    bin(BinaryOp::Pow, a, b)
}
pub fn cmp(op: CompareOp, a: Expr, b: Expr) -> Expr {
    Expr::Compare(op, Box::new(a), Box::new(b))
}
pub fn ite(c: Expr, a: Expr, b: Expr) -> Expr {
    Expr::If(Box::new(c), Box::new(a), Box::new(b))
}
pub fn call(f: Function, args: Vec<Expr>) -> Expr {
    Expr::Call(f, args)
}

impl Builder {
    pub fn new(identifier: &str) -> Self {
        Builder {
            m: Model {
                identifier: identifier.to_string(),
                class_name: format!("Tests.{identifier}"),
                description: format!("test model {identifier}"),
                variables: Vec::new(),
                assignments: Vec::new(),
                derivatives: Vec::new(),
                whens: Vec::new(),
                experiment: Experiment {
                    start_time: 0.0,
                    stop_time: 10.0,
                    tolerance: None,
                    step_size: None,
                },
                guid_seed: format!("tests/{identifier}"),
            },
        }
    }

    fn add_var(
        &mut self,
        name: &str,
        kind: VarKind,
        ty: ScalarType,
        start: Option<Expr>,
        output: bool,
    ) -> VarId {
        self.m.variables.push(Variable {
            name: name.to_string(),
            kind,
            ty,
            start,
            unit: None,
            description: String::new(),
            is_output: output,
        });
        VarId(self.m.variables.len() - 1)
    }

    pub fn param(&mut self, name: &str, value: f64) -> VarId {
        self.add_var(
            name,
            VarKind::Parameter,
            ScalarType::Real,
            Some(num(value)),
            false,
        )
    }
    pub fn param_bool(&mut self, name: &str, value: bool) -> VarId {
        self.add_var(
            name,
            VarKind::Parameter,
            ScalarType::Boolean,
            Some(Expr::Boolean(value)),
            false,
        )
    }
    pub fn input(&mut self, name: &str, start: f64) -> VarId {
        self.add_var(
            name,
            VarKind::Input,
            ScalarType::Real,
            Some(num(start)),
            false,
        )
    }
    pub fn state(&mut self, name: &str, start: Expr, output: bool) -> VarId {
        self.add_var(name, VarKind::State, ScalarType::Real, Some(start), output)
    }
    pub fn alg(&mut self, name: &str, value: Expr, output: bool) -> VarId {
        let v = self.add_var(name, VarKind::Algebraic, ScalarType::Real, None, output);
        self.m.assignments.push(Assignment { target: v, value });
        v
    }
    pub fn discrete_bool(&mut self, name: &str, start: Expr, output: bool) -> VarId {
        self.add_var(
            name,
            VarKind::Discrete,
            ScalarType::Boolean,
            Some(start),
            output,
        )
    }
    pub fn der(&mut self, state: VarId, value: Expr) {
        self.m.derivatives.push(Derivative { state, value });
    }
    pub fn when(&mut self, branches: Vec<(Expr, Vec<(VarId, Expr)>)>) {
        self.m.whens.push(When {
            branches: branches
                .into_iter()
                .map(|(condition, asg)| WhenBranch {
                    condition,
                    assignments: asg
                        .into_iter()
                        .map(|(target, value)| Assignment { target, value })
                        .collect(),
                })
                .collect(),
        });
    }
}

/// `der(x) = -a*x`, x(0) = 1, output y = x.
pub fn decay() -> Model {
    let mut b = Builder::new("Decay");
    let a = b.param("a", 0.7);
    let x = b.state("x", num(1.0), false);
    b.der(x, Expr::Neg(Box::new(mul(var(a), var(x)))));
    b.alg("y", var(x), true);
    b.m
}

/// `T*der(x) = 1 - x` (solved: der(x) = (1 - x)/T), x(0) = x0 (parameter).
pub fn first_order() -> Model {
    let mut b = Builder::new("FirstOrder");
    let t = b.param("T", 2.0);
    let x0 = b.param("x0", 0.0);
    let x = b.state("x", var(x0), true);
    b.der(x, div(sub(num(1.0), var(x)), var(t)));
    b.m
}

/// Hysteresis: der(x) = if on then a else -b; when x < lo then on = true;
/// elsewhen x > hi then on = false. x(0) = x0, on(0) = false.
/// Switching times are closed-form (see [`hysteresis_switch_times`]).
pub fn hysteresis() -> Model {
    let mut b = Builder::new("Hysteresis");
    let a = b.param("a", 3.0);
    let bb = b.param("b", 0.7);
    let lo = b.param("lo", 0.0);
    let hi = b.param("hi", 1.0);
    let x0 = b.param("x0", 0.5);
    let x = b.state("x", var(x0), true);
    let on = b.discrete_bool("on", Expr::Boolean(false), true);
    b.der(x, ite(var(on), var(a), Expr::Neg(Box::new(var(bb)))));
    b.when(vec![
        (
            cmp(CompareOp::Lt, var(x), var(lo)),
            vec![(on, Expr::Boolean(true))],
        ),
        (
            cmp(CompareOp::Gt, var(x), var(hi)),
            vec![(on, Expr::Boolean(false))],
        ),
    ]);
    b.m
}

/// (time, new value of `on`) of the hysteresis model up to `t_end`.
pub fn hysteresis_switch_times(t_end: f64) -> Vec<(f64, bool)> {
    let (a, b, lo, hi, x0) = (3.0, 0.7, 0.0, 1.0, 0.5);
    let mut out = Vec::new();
    let mut t = (x0 - lo) / b;
    let mut on = true;
    while t <= t_end {
        out.push((t, on));
        t += if on { (hi - lo) / a } else { (hi - lo) / b };
        on = !on;
    }
    out
}

/// y = if time < t1 then 1 else 2; der(x) = y, x(0) = 0.
pub fn time_event() -> Model {
    let mut b = Builder::new("TimeEvent");
    let t1 = b.param("t1", 1.2345);
    let y = b.alg(
        "y",
        ite(cmp(CompareOp::Lt, Expr::Time, var(t1)), num(1.0), num(2.0)),
        true,
    );
    let x = b.state("x", num(0.0), true);
    b.der(x, var(y));
    b.m
}

/// The 20-TCL feeder of docs/model.md, flattened as the front end would
/// (parameter values from the native model's rules).
pub fn feeder() -> Model {
    let mut b = Builder::new("Feeder");
    b.m.class_name = "TCLGrid.Feeder".into();
    b.m.experiment.stop_time = 200.0;
    b.m.experiment.step_size = Some(1.0);
    let p_ref_height = b.param("P_ref_height", 1.2);
    let p_ref_step = b.param("P_ref_step", 0.0);
    let t_ref_step = b.param("t_ref_step", 100.0);
    let v_min = b.param("v_min", 0.9);
    let v_max = b.param("v_max", 1.1);
    let t_v = b.param("T_v", 0.5);
    let k_in = b.input("k_in", 0.0);
    let v = b.state("v", num(1.0), true);
    let mut powers = Vec::new();
    for i in 1..=20usize {
        let p = |n: &str| format!("tcl[{i}].{n}");
        let r = b.param(&p("R"), 200.0);
        let c = b.param(&p("C"), tcl_model::capacitance(i, 20));
        let g0 = b.param(&p("g0"), 0.14);
        let theta_a = b.param(&p("theta_a"), 32.0);
        let theta_min = b.param(&p("theta_min"), 19.75);
        let theta_max = b.param(&p("theta_max"), 20.25);
        let u = b.param(&p("u"), 0.0);
        let range = b.param(&p("range"), 4.5);
        let theta_start = b.param(&p("theta_start"), tcl_model::initial_temperature(i, 20));
        let on_start = b.param_bool(&p("on_start"), i <= 10);
        let theta = b.state(&p("theta"), var(theta_start), false);
        b.m.variables[theta.0].unit = Some("degC".into());
        let on = b.discrete_bool(&p("on"), var(on_start), false);
        let tv = b.alg(&p("v"), var(v), false);
        let pw = b.alg(
            &p("P"),
            ite(var(on), mul(var(g0), pow(var(tv), num(2.0))), num(0.0)),
            false,
        );
        b.der(
            theta,
            div(
                add(
                    add(Expr::Neg(Box::new(var(theta_a))), var(theta)),
                    mul(var(r), var(pw)),
                ),
                add(mul(var(r), var(c)), mul(mul(var(r), var(u)), var(range))),
            ),
        );
        b.when(vec![
            (
                cmp(CompareOp::Lt, var(theta), var(theta_min)),
                vec![(on, Expr::Boolean(true))],
            ),
            (
                cmp(CompareOp::Gt, var(theta), var(theta_max)),
                vec![(on, Expr::Boolean(false))],
            ),
        ]);
        powers.push(pw);
    }
    let total = powers
        .iter()
        .skip(1)
        .fold(var(powers[0]), |acc, p| add(acc, var(*p)));
    let p_total = b.alg("P_total", total, true);
    let p_ref = b.alg(
        "P_ref",
        add(
            var(p_ref_height),
            ite(
                cmp(CompareOp::Lt, Expr::Time, var(t_ref_step)),
                var(p_ref_step),
                num(0.0),
            ),
        ),
        true,
    );
    let v_set = b.alg(
        "v_set",
        call(
            Function::Min,
            vec![
                var(v_max),
                call(
                    Function::Max,
                    vec![
                        var(v_min),
                        add(num(1.0), mul(var(k_in), sub(var(p_ref), var(p_total)))),
                    ],
                ),
            ],
        ),
        false,
    );
    b.der(v, div(sub(var(v_set), var(v)), var(t_v)));
    b.m
}
