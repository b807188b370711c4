//! Validation of a [`Model`] and everything the back ends derive from it:
//! value references, start-value classes and tunable parameters here; type
//! checking (`typecheck.rs`), constant folding (`constant.rs`) and the
//! relations that become event indicators (`relations.rs`) in their own
//! files.

use std::collections::{BTreeSet, HashMap};

use crate::ir::{Expr, Model, ScalarType, VarId, VarKind};
use crate::CodegenError;

mod constant;
mod relations;
mod typecheck;

pub(crate) use constant::{const_value, Value};
use relations::{collect_relations, quiet_changes};
pub(crate) use relations::{kink_relation, Relations};
use typecheck::Checker;
pub(crate) use typecheck::Ty;

/// How a variable gets its value before the first step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Start {
    /// Literal start (initial="exact"), settable before initialisation.
    Exact(Value),
    /// Computed from parameters at initialisation (initial="calculated").
    Calculated,
    /// No start value: computed by the equations (algebraics, derivatives).
    None,
}

/// Everything the C and XML generators need, computed once.
#[derive(Debug)]
pub(crate) struct Analysis {
    /// Value reference of each variable within the array of its type.
    pub vr: Vec<u32>,
    pub start: Vec<Start>,
    /// States in value-reference order (VR 0..n).
    pub states: Vec<VarId>,
    /// For each state (same order as `states`) the index into
    /// `Model::derivatives`.
    pub derivative_of_state: Vec<usize>,
    pub n_real: usize,
    pub n_bool: usize,
    pub n_int: usize,
    /// Calculated parameters in evaluation order.
    pub calculated_parameters: Vec<VarId>,
    /// Per variable: a parameter that may change between communication
    /// steps (`variability="tunable"`, see [`tunable_parameters`]); for a
    /// calculated parameter: one that depends on such a parameter.
    pub tunable: Vec<bool>,
    pub relations: Relations,
    /// Per relation: which changes of its value need no event (bit
    /// [`relations::QUIET_FALL`]: true -> false, bit [`relations::QUIET_RISE`]:
    /// false -> true).
    pub quiet: Vec<u8>,
}

impl Analysis {
    /// Value reference of `der(states[j])`.
    pub fn der_vr(&self, j: usize) -> u32 {
        (self.states.len() + j) as u32
    }
}

fn invalid(msg: impl Into<String>) -> CodegenError {
    CodegenError::InvalidModel(msg.into())
}

fn is_c_identifier(s: &str) -> bool {
    let mut chars = s.chars();
    matches!(chars.next(), Some(c) if c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Validate `model` and derive the code-generation data.
pub(crate) fn analyse(model: &Model) -> Result<Analysis, CodegenError> {
    if !is_c_identifier(&model.identifier) {
        return Err(invalid(format!(
            "model identifier {:?} is not a C identifier",
            model.identifier
        )));
    }
    let vars = &model.variables;
    let mut names = HashMap::new();
    for (i, v) in vars.iter().enumerate() {
        if v.name.is_empty() || v.name.chars().any(|c| c.is_control()) {
            return Err(invalid(format!(
                "variable #{i} has an empty or invalid name"
            )));
        }
        if let Some(j) = names.insert(v.name.as_str(), i) {
            return Err(invalid(format!(
                "variable name {} is used twice (#{j} and #{i})",
                v.name
            )));
        }
        if v.name.starts_with("der(") {
            return Err(invalid(format!(
                "variable name {} clashes with the generated derivative names",
                v.name
            )));
        }
        if v.is_output && matches!(v.kind, VarKind::Parameter | VarKind::Input) {
            return Err(invalid(format!(
                "{} is a {:?} and cannot also be an output",
                v.name, v.kind
            )));
        }
        if v.kind == VarKind::State && v.ty != ScalarType::Real {
            return Err(invalid(format!("state {} must be Real", v.name)));
        }
    }
    let check = Checker { model };

    // Value references: states, then derivatives, then the other Reals.
    let mut vr = vec![0u32; vars.len()];
    let states: Vec<VarId> = (0..vars.len())
        .filter(|&i| vars[i].kind == VarKind::State)
        .map(VarId)
        .collect();
    let n_states = states.len();
    let mut next_real = 2 * n_states;
    let (mut next_bool, mut next_int, mut next_state) = (0usize, 0usize, 0usize);
    for (i, v) in vars.iter().enumerate() {
        vr[i] = match (v.kind, v.ty) {
            (VarKind::State, _) => {
                // states are numbered in variable order, as in `states`
                next_state += 1;
                (next_state - 1) as u32
            }
            (_, ScalarType::Real) => {
                next_real += 1;
                (next_real - 1) as u32
            }
            (_, ScalarType::Boolean) => {
                next_bool += 1;
                (next_bool - 1) as u32
            }
            (_, ScalarType::Integer) => {
                next_int += 1;
                (next_int - 1) as u32
            }
        };
    }

    // Derivatives: exactly one per state.
    let mut derivative_of_state = vec![usize::MAX; n_states];
    for (d, der) in model.derivatives.iter().enumerate() {
        let v = check.var(der.state, "a derivative")?;
        if v.kind != VarKind::State {
            return Err(invalid(format!(
                "der({}) is given but {} is a {:?}, not a state",
                v.name, v.name, v.kind
            )));
        }
        let j = vr[der.state.0] as usize;
        if derivative_of_state[j] != usize::MAX {
            return Err(invalid(format!("der({}) is defined twice", v.name)));
        }
        derivative_of_state[j] = d;
        check.expect_numeric(&der.value, &format!("der({})", v.name))?;
    }
    for (j, s) in states.iter().enumerate() {
        if derivative_of_state[j] == usize::MAX {
            return Err(invalid(format!(
                "state {} has no derivative equation",
                vars[s.0].name
            )));
        }
    }

    // Assignments: each algebraic exactly once, in evaluation order.
    let mut assigned_at = vec![usize::MAX; vars.len()];
    for (a, asg) in model.assignments.iter().enumerate() {
        let v = check.var(asg.target, "an assignment")?;
        match v.kind {
            VarKind::Algebraic => {}
            VarKind::Discrete => {
                return Err(invalid(format!(
                    "discrete variable {} is assigned outside a when equation",
                    v.name
                )))
            }
            k => {
                return Err(invalid(format!(
                    "{} is a {k:?} and cannot be the target of an assignment",
                    v.name
                )))
            }
        }
        if assigned_at[asg.target.0] != usize::MAX {
            return Err(invalid(format!("{} is assigned twice", v.name)));
        }
        assigned_at[asg.target.0] = a;
        check.expect_assignable(v, &asg.value, &v.name)?;
    }
    for (a, asg) in model.assignments.iter().enumerate() {
        let mut read = BTreeSet::new();
        collect_vars(&asg.value, &mut read);
        for r in read {
            if vars[r.0].kind == VarKind::Algebraic && assigned_at[r.0] >= a {
                return Err(invalid(format!(
                    "assignment of {} reads {} before it is assigned (assignments must be sorted)",
                    vars[asg.target.0].name, vars[r.0].name
                )));
            }
        }
    }
    for (i, v) in vars.iter().enumerate() {
        if v.kind == VarKind::Algebraic && assigned_at[i] == usize::MAX {
            return Err(invalid(format!(
                "algebraic variable {} has no equation",
                v.name
            )));
        }
    }

    // When equations.
    for w in &model.whens {
        if w.branches.is_empty() {
            return Err(invalid("a when equation has no branches"));
        }
        for br in &w.branches {
            check.expect(&br.condition, Ty::Boolean, "a when condition")?;
            for asg in &br.assignments {
                let v = check.var(asg.target, "a when branch")?;
                if v.kind != VarKind::Discrete {
                    return Err(invalid(format!(
                        "{} is assigned in a when equation but is a {:?}, not a discrete variable",
                        v.name, v.kind
                    )));
                }
                check.expect_assignable(v, &asg.value, &v.name)?;
            }
        }
    }

    // Start values.
    let mut start = vec![Start::None; vars.len()];
    for (i, v) in vars.iter().enumerate() {
        start[i] = match v.kind {
            VarKind::Algebraic => Start::None,
            VarKind::Input => {
                let val = match &v.start {
                    None => default_value(v.ty),
                    Some(e) => {
                        check.expect_assignable(v, e, &format!("start of {}", v.name))?;
                        const_value(e).ok_or_else(|| {
                            invalid(format!(
                                "the start value of input {} must be a constant",
                                v.name
                            ))
                        })?
                    }
                };
                Start::Exact(val)
            }
            VarKind::Parameter | VarKind::State | VarKind::Discrete => match &v.start {
                None if v.kind == VarKind::Parameter => {
                    return Err(invalid(format!("parameter {} has no value", v.name)))
                }
                None => Start::Exact(default_value(v.ty)),
                Some(e) => {
                    let what = format!("start of {}", v.name);
                    check.expect_assignable(v, e, &what)?;
                    check.only_parameters(e, &what)?;
                    match const_value(e) {
                        Some(val) => Start::Exact(val),
                        None => Start::Calculated,
                    }
                }
            },
        };
        if let Start::Exact(Value::Real(x)) = start[i] {
            if !x.is_finite() {
                return Err(invalid(format!("start value of {} is not finite", v.name)));
            }
        }
    }

    // Calculated parameters in dependency order (depth-first, cycles rejected).
    let mut calculated_parameters = Vec::new();
    let mut mark = vec![0u8; vars.len()];
    for i in 0..vars.len() {
        if vars[i].kind == VarKind::Parameter && start[i] == Start::Calculated {
            order_parameter(model, &start, i, &mut mark, &mut calculated_parameters)?;
        }
    }

    let tunable = tunable_parameters(model, &start);

    // Relations (event indicators), deduplicated.
    let mut relations = Relations::default();
    for asg in &model.assignments {
        collect_relations(&asg.value, &mut relations);
    }
    for der in &model.derivatives {
        collect_relations(&der.value, &mut relations);
    }
    for w in &model.whens {
        for br in &w.branches {
            collect_relations(&br.condition, &mut relations);
        }
    }

    let quiet = quiet_changes(model, &relations);
    Ok(Analysis {
        vr,
        start,
        states,
        derivative_of_state,
        n_real: next_real,
        n_bool: next_bool,
        n_int: next_int,
        calculated_parameters,
        tunable,
        relations,
        quiet,
    })
}

/// Which parameters are tunable (our choice, docs/model.md "Tunable
/// parameters"): every Real parameter with a literal value (initial="exact")
/// that no start value of a state or discrete variable reads, directly or
/// through calculated parameters. Those start values are consumed once, at
/// initialisation, so a parameter they read is structural and stays fixed;
/// everything else a parameter feeds (equations, relations, hoisted
/// subexpressions, calculated parameters) is re-evaluated when it changes.
/// Integer and Boolean parameters stay fixed (in our models they size arrays
/// or set initial switch states). A calculated parameter is marked tunable
/// when it depends on a tunable parameter (FMI: it then changes with it).
fn tunable_parameters(model: &Model, start: &[Start]) -> Vec<bool> {
    let vars = &model.variables;
    // structural[i]: read by a start value of a state or discrete variable
    let mut structural = vec![false; vars.len()];
    let mut todo: Vec<VarId> = Vec::new();
    for v in vars {
        if matches!(v.kind, VarKind::State | VarKind::Discrete) {
            if let Some(e) = &v.start {
                e.for_each_var(&mut |d| todo.push(d));
            }
        }
    }
    while let Some(d) = todo.pop() {
        if std::mem::replace(&mut structural[d.0], true) {
            continue;
        }
        if let Some(e) = &vars[d.0].start {
            e.for_each_var(&mut |dd| todo.push(dd));
        }
    }
    let mut tunable: Vec<bool> = vars
        .iter()
        .enumerate()
        .map(|(i, v)| {
            v.kind == VarKind::Parameter
                && v.ty == ScalarType::Real
                && matches!(start[i], Start::Exact(_))
                && !structural[i]
        })
        .collect();
    // calculated parameters depending on a tunable one (fixpoint: chains)
    loop {
        let mut changed = false;
        for (i, v) in vars.iter().enumerate() {
            if v.kind != VarKind::Parameter || start[i] != Start::Calculated || tunable[i] {
                continue;
            }
            let mut reads_tunable = false;
            if let Some(e) = &v.start {
                e.for_each_var(&mut |d| reads_tunable |= tunable[d.0]);
            }
            if reads_tunable {
                tunable[i] = true;
                changed = true;
            }
        }
        if !changed {
            return tunable;
        }
    }
}

fn default_value(ty: ScalarType) -> Value {
    match ty {
        ScalarType::Boolean => Value::Boolean(false),
        _ => Value::Real(0.0),
    }
}

fn order_parameter(
    model: &Model,
    start: &[Start],
    i: usize,
    mark: &mut [u8],
    out: &mut Vec<VarId>,
) -> Result<(), CodegenError> {
    match mark[i] {
        2 => return Ok(()),
        1 => {
            return Err(invalid(format!(
                "the value of parameter {} depends on itself",
                model.variables[i].name
            )))
        }
        _ => {}
    }
    mark[i] = 1;
    let mut deps = BTreeSet::new();
    if let Some(e) = &model.variables[i].start {
        collect_vars(e, &mut deps);
    }
    for d in deps {
        if start[d.0] == Start::Calculated {
            order_parameter(model, start, d.0, mark, out)?;
        }
    }
    mark[i] = 2;
    out.push(VarId(i));
    Ok(())
}

pub(crate) fn collect_vars(e: &Expr, out: &mut BTreeSet<VarId>) {
    e.for_each_var(&mut |v| {
        out.insert(v);
    });
}

#[cfg(test)]
mod tests {
    use super::relations::{QUIET_FALL, QUIET_RISE};
    use super::*;
    use crate::ir::{BinaryOp, CompareOp, Experiment, Function, Variable};

    fn model(vars: Vec<(&str, VarKind, Option<Expr>)>) -> Model {
        Model {
            identifier: "M".into(),
            class_name: "M".into(),
            description: String::new(),
            variables: vars
                .into_iter()
                .map(|(name, kind, start)| Variable {
                    name: name.into(),
                    kind,
                    ty: ScalarType::Real,
                    start,
                    unit: None,
                    description: String::new(),
                    is_output: false,
                })
                .collect(),
            assignments: Vec::new(),
            derivatives: Vec::new(),
            whens: Vec::new(),
            experiment: Experiment {
                start_time: 0.0,
                stop_time: 1.0,
                tolerance: None,
                step_size: None,
            },
            guid_seed: String::new(),
        }
    }

    fn b(e: Expr) -> Box<Expr> {
        Box::new(e)
    }

    #[test]
    fn constant_expressions_fold_and_variables_do_not() {
        let e = Expr::Binary(BinaryOp::Mul, b(Expr::Real(2.0)), b(Expr::Real(3.5)));
        assert_eq!(const_value(&e), Some(Value::Real(7.0)));
        let c = Expr::If(
            b(Expr::Compare(
                CompareOp::Lt,
                b(Expr::Real(1.0)),
                b(Expr::Real(2.0)),
            )),
            b(Expr::Boolean(true)),
            b(Expr::Boolean(false)),
        );
        assert_eq!(const_value(&c), Some(Value::Boolean(true)));
        assert_eq!(const_value(&Expr::Var(VarId(0))), None);
    }

    #[test]
    fn calculated_parameters_are_ordered_by_dependency() {
        let m = model(vec![
            ("c", VarKind::Parameter, Some(Expr::Var(VarId(1)))),
            ("b", VarKind::Parameter, Some(Expr::Var(VarId(2)))),
            ("a", VarKind::Parameter, Some(Expr::Real(1.0))),
        ]);
        let an = analyse(&m).unwrap();
        assert_eq!(an.calculated_parameters, vec![VarId(1), VarId(0)]);
        assert_eq!(an.start[2], Start::Exact(Value::Real(1.0)));
    }

    #[test]
    fn cyclic_parameters_are_rejected() {
        let m = model(vec![
            ("a", VarKind::Parameter, Some(Expr::Var(VarId(1)))),
            ("b", VarKind::Parameter, Some(Expr::Var(VarId(0)))),
        ]);
        let err = analyse(&m).unwrap_err();
        assert!(err.to_string().contains("depends on itself"), "{err}");
    }

    #[test]
    fn repeated_relations_and_min_max_kinks_become_single_indicators() {
        let mut m = model(vec![
            ("x", VarKind::State, Some(Expr::Real(0.0))),
            ("y", VarKind::Algebraic, None),
        ]);
        let rel = Expr::Compare(CompareOp::Lt, b(Expr::Var(VarId(0))), b(Expr::Real(1.0)));
        m.assignments.push(crate::ir::Assignment {
            target: VarId(1),
            value: Expr::If(b(rel.clone()), b(Expr::Real(1.0)), b(Expr::Real(2.0))),
        });
        m.derivatives.push(crate::ir::Derivative {
            state: VarId(0),
            value: Expr::Binary(
                BinaryOp::Add,
                b(Expr::If(b(rel), b(Expr::Var(VarId(1))), b(Expr::Real(0.0)))),
                b(Expr::Call(
                    Function::Min,
                    vec![Expr::Var(VarId(0)), Expr::Real(1.0)],
                )),
            ),
        });
        let an = analyse(&m).unwrap();
        // x < 1 appears twice and is also min(x, 1)'s kink: one indicator.
        assert_eq!(an.relations.len(), 1);
    }

    #[test]
    fn only_condition_changes_that_cannot_fire_a_branch_are_quiet() {
        let mut m = model(vec![
            ("x", VarKind::State, Some(Expr::Real(0.0))),
            ("y", VarKind::State, Some(Expr::Real(0.0))),
        ]);
        let x = || b(Expr::Var(VarId(0)));
        let y = || b(Expr::Var(VarId(1)));
        let lt = Expr::Compare(CompareOp::Lt, x(), b(Expr::Real(1.0)));
        let gt = Expr::Compare(CompareOp::Gt, x(), b(Expr::Real(2.0)));
        let neg = Expr::Compare(CompareOp::Gt, y(), b(Expr::Real(3.0)));
        let both = Expr::Compare(CompareOp::Lt, y(), b(Expr::Real(4.0)));
        let cont = Expr::Compare(CompareOp::Gt, y(), b(Expr::Real(5.0)));
        // der(y) reads `y > 5`: every change of it is an event.
        m.derivatives.push(crate::ir::Derivative {
            state: VarId(1),
            value: Expr::If(b(cont.clone()), b(Expr::Real(1.0)), b(Expr::Real(0.0))),
        });
        let branch = |condition| crate::ir::WhenBranch {
            condition,
            assignments: Vec::new(),
        };
        m.whens.push(crate::ir::When {
            branches: vec![branch(lt.clone()), branch(gt.clone())],
        });
        m.whens.push(crate::ir::When {
            branches: vec![
                branch(Expr::Binary(
                    BinaryOp::And,
                    b(Expr::Not(b(neg.clone()))),
                    b(cont.clone()),
                )),
                // `y < 4` with both polarities: never quiet.
                branch(Expr::Binary(
                    BinaryOp::Or,
                    b(both.clone()),
                    b(Expr::Not(b(both.clone()))),
                )),
            ],
        });
        let mut rels = Relations::default();
        for e in [&m.derivatives[0].value].into_iter().chain(
            m.whens
                .iter()
                .flat_map(|w| w.branches.iter().map(|b| &b.condition)),
        ) {
            collect_relations(e, &mut rels);
        }
        let quiet = quiet_changes(&m, &rels);
        let of = |e: &Expr| match e {
            Expr::Compare(op, l, r) => quiet[rels.find(*op, l, r).unwrap()],
            _ => unreachable!(),
        };
        assert_eq!(of(&lt), QUIET_FALL);
        assert_eq!(of(&gt), QUIET_FALL);
        assert_eq!(of(&neg), QUIET_RISE);
        assert_eq!(of(&both), 0);
        assert_eq!(of(&cont), 0);
    }

    #[test]
    fn boolean_arithmetic_is_a_type_error() {
        let mut m = model(vec![("x", VarKind::State, Some(Expr::Real(0.0)))]);
        m.derivatives.push(crate::ir::Derivative {
            state: VarId(0),
            value: Expr::Binary(BinaryOp::Add, b(Expr::Boolean(true)), b(Expr::Real(1.0))),
        });
        let err = analyse(&m).unwrap_err();
        assert!(err.to_string().contains("needs a number"), "{err}");
    }
}
