//! Flattened rumoca class -> classified variables and equations in IR terms.
//!
//! The input is rumoca's `expanded_class`: the model after flattening (names
//! are prefixed, `tcl[7].theta`), with equations still as written (unsorted,
//! `when`/`elsewhen` structure intact, source locations kept). rumoca's own
//! DAE is not used for the equations because it is lossy for us: its BLT
//! pass rewrites equations, and its `when` handling splits `elsewhen`
//! branches into independent conditions (losing their priority).

use std::collections::{HashMap, HashSet};

use fmu_codegen::ir::{
    BinaryOp, CompareOp, Expr, Function, ScalarType, VarId, VarKind, Variable, WhenBranch,
};
use rumoca::ir::ast::{
    Causality, ClassDefinition, Component, ComponentReference, Equation, Expression, OpBinary,
    OpUnary, TerminalType, Variability,
};

use crate::error::{ExportError, SourceRef};

/// A continuous equation without `der()`, to be solved for one unknown.
#[derive(Debug, Clone)]
pub(crate) struct AlgebraicEquation {
    pub lhs: Expr,
    pub rhs: Expr,
    /// Unknown algebraic variables that stand alone on one side (lhs first):
    /// the equation can be solved explicitly for these.
    pub candidates: Vec<VarId>,
    pub line: u32,
    pub text: String,
}

#[derive(Debug, Clone)]
pub(crate) struct DerivativeEquation {
    pub state: VarId,
    pub value: Expr,
    pub line: u32,
}

#[derive(Debug, Clone)]
pub(crate) struct WhenEquation {
    pub branches: Vec<WhenBranch>,
    pub line: u32,
}

/// Everything the causaliser needs.
#[derive(Debug)]
pub(crate) struct Lowered {
    pub variables: Vec<Variable>,
    /// Declaration line of each variable (same index as `variables`).
    pub lines: Vec<u32>,
    pub algebraic: Vec<AlgebraicEquation>,
    pub derivatives: Vec<DerivativeEquation>,
    pub whens: Vec<WhenEquation>,
}

struct Lowerer<'a> {
    file: &'a str,
    ids: HashMap<String, VarId>,
    variables: Vec<Variable>,
}

fn is_parameter(comp: &Component) -> bool {
    matches!(
        comp.variability,
        Variability::Parameter(_) | Variability::Constant(_)
    )
}

/// rumoca gives every `Real`/`Integer` declaration without a value a
/// synthetic start `0.0`/`0` that looks exactly like a binding (`Real x = 0.0`);
/// the synthetic token has no source location, a real one always has.
fn has_written_value(expr: &Expression) -> bool {
    match expr {
        Expression::Empty => false,
        Expression::Terminal { token, .. } => token.location.start_line > 0,
        _ => true,
    }
}

pub(crate) fn cref_name(cref: &ComponentReference) -> Option<String> {
    if cref.parts.iter().any(|p| p.subs.is_some()) {
        return None;
    }
    Some(
        cref.parts
            .iter()
            .map(|p| p.ident.text.as_str())
            .collect::<Vec<_>>()
            .join("."),
    )
}

fn line_of(expr: &Expression) -> u32 {
    expr.get_location().map(|l| l.start_line).unwrap_or(0)
}

fn equation_line(eq: &Equation) -> u32 {
    eq.get_location().map(|l| l.start_line).unwrap_or(0)
}

/// `der(x)` -> `Some("x")`, looking through parentheses.
fn as_der(expr: &Expression) -> Option<&Expression> {
    match expr {
        Expression::FunctionCall { comp, args } if comp.to_string() == "der" && args.len() == 1 => {
            Some(&args[0])
        }
        Expression::Parenthesized { inner } => as_der(inner),
        _ => None,
    }
}

fn contains_der(expr: &Expression) -> bool {
    match expr {
        Expression::FunctionCall { comp, args } => {
            comp.to_string() == "der" || args.iter().any(contains_der)
        }
        Expression::Unary { rhs, .. } => contains_der(rhs),
        Expression::Binary { lhs, rhs, .. } => contains_der(lhs) || contains_der(rhs),
        Expression::If {
            branches,
            else_branch,
        } => {
            branches
                .iter()
                .any(|(c, e)| contains_der(c) || contains_der(e))
                || contains_der(else_branch)
        }
        Expression::Parenthesized { inner } => contains_der(inner),
        Expression::Array { elements, .. } | Expression::Tuple { elements } => {
            elements.iter().any(contains_der)
        }
        Expression::Range { start, step, end } => {
            contains_der(start) || step.as_deref().is_some_and(contains_der) || contains_der(end)
        }
        Expression::ArrayComprehension { expr, .. } => contains_der(expr),
        Expression::Empty | Expression::Terminal { .. } | Expression::ComponentReference(_) => {
            false
        }
    }
}

/// The forms `der(x)`, `a*der(x)`, `der(x)*a`, `-der(x)` (coefficient, argument).
fn der_with_coefficient(expr: &Expression) -> Option<(Option<Coefficient<'_>>, &Expression)> {
    if let Some(arg) = as_der(expr) {
        return Some((None, arg));
    }
    match expr {
        Expression::Binary {
            op: OpBinary::Mul(_),
            lhs,
            rhs,
        } => {
            if let Some(arg) = as_der(rhs) {
                if !contains_der(lhs) {
                    return Some((Some(Coefficient::Factor(lhs)), arg));
                }
            }
            if let Some(arg) = as_der(lhs) {
                if !contains_der(rhs) {
                    return Some((Some(Coefficient::Factor(rhs)), arg));
                }
            }
            None
        }
        Expression::Unary {
            op: OpUnary::Minus(_),
            rhs,
        } => as_der(rhs).map(|arg| (Some(Coefficient::MinusOne), arg)),
        Expression::Parenthesized { inner } => der_with_coefficient(inner),
        _ => None,
    }
}

enum Coefficient<'a> {
    Factor(&'a Expression),
    MinusOne,
}

/// Names in first-seen order, with O(1) membership (a 10,000-TCL feeder
/// has 10,000 states).
#[derive(Default)]
struct Names {
    order: Vec<String>,
    seen: HashSet<String>,
}

impl Names {
    fn insert(&mut self, name: String) {
        if self.seen.insert(name.clone()) {
            self.order.push(name);
        }
    }

    fn contains(&self, name: &str) -> bool {
        self.seen.contains(name)
    }

    fn iter(&self) -> std::slice::Iter<'_, String> {
        self.order.iter()
    }
}

/// Collects the names of `der()` arguments and of `when`-assigned variables.
fn scan_equations(eqs: &[Equation], states: &mut Names, when_targets: &mut Names) {
    fn scan_expr(e: &Expression, states: &mut Names) {
        if let Some(Expression::ComponentReference(c)) = as_der(e) {
            if let Some(n) = cref_name(c) {
                states.insert(n);
            }
        }
        match e {
            Expression::FunctionCall { args, .. } => args.iter().for_each(|a| scan_expr(a, states)),
            Expression::Unary { rhs, .. } => scan_expr(rhs, states),
            Expression::Binary { lhs, rhs, .. } => {
                scan_expr(lhs, states);
                scan_expr(rhs, states);
            }
            Expression::If {
                branches,
                else_branch,
            } => {
                for (c, x) in branches {
                    scan_expr(c, states);
                    scan_expr(x, states);
                }
                scan_expr(else_branch, states);
            }
            Expression::Parenthesized { inner } => scan_expr(inner, states),
            _ => {}
        }
    }
    for eq in eqs {
        match eq {
            Equation::Simple { lhs, rhs } => {
                scan_expr(lhs, states);
                scan_expr(rhs, states);
            }
            Equation::When(blocks) => {
                for block in blocks {
                    for inner in &block.eqs {
                        if let Equation::Simple {
                            lhs: Expression::ComponentReference(c),
                            ..
                        } = inner
                        {
                            if let Some(n) = cref_name(c) {
                                when_targets.insert(n);
                            }
                        }
                    }
                }
            }
            _ => {}
        }
    }
}

impl<'a> Lowerer<'a> {
    fn at(&self, line: u32) -> SourceRef {
        SourceRef::new(self.file, line)
    }

    fn unsupported(&self, line: u32, what: String) -> ExportError {
        ExportError::Unsupported {
            at: self.at(line),
            what,
        }
    }

    fn var(&self, cref: &ComponentReference, line: u32) -> Result<VarId, ExportError> {
        let Some(name) = cref_name(cref) else {
            return Err(self.unsupported(
                line,
                format!("array subscripts (`{cref}`) are not supported by this exporter"),
            ));
        };
        self.ids
            .get(&name)
            .copied()
            .ok_or_else(|| self.unsupported(line, format!("unknown variable `{name}`")))
    }

    /// Translates an expression that may not contain `der()`.
    fn expr(&self, e: &Expression) -> Result<Expr, ExportError> {
        let line = line_of(e);
        Ok(match e {
            Expression::Terminal {
                terminal_type,
                token,
            } => match terminal_type {
                TerminalType::UnsignedReal | TerminalType::UnsignedInteger => {
                    Expr::Real(token.text.parse().map_err(|_| {
                        self.unsupported(line, format!("malformed number `{}`", token.text))
                    })?)
                }
                TerminalType::Bool => Expr::Boolean(token.text == "true"),
                TerminalType::String => {
                    return Err(self.unsupported(
                        line,
                        format!(
                            "string expressions (`\"{}\"`) are not supported",
                            token.text
                        ),
                    ))
                }
                TerminalType::End | TerminalType::Empty => {
                    return Err(self.unsupported(line, format!("`{}` is not supported", token.text)))
                }
            },
            Expression::ComponentReference(cref) => {
                if cref.parts.len() == 1 && cref.parts[0].ident.text == "time" {
                    Expr::Time
                } else {
                    Expr::Var(self.var(cref, line)?)
                }
            }
            Expression::Unary { op, rhs } => {
                let inner = self.expr(rhs)?;
                match op {
                    OpUnary::Minus(_) => Expr::Neg(Box::new(inner)),
                    OpUnary::Plus(_) => inner,
                    OpUnary::Not(_) => Expr::Not(Box::new(inner)),
                    other => {
                        return Err(self.unsupported(
                            line,
                            format!(
                            "unsupported operator `{other}` (element-wise operators need arrays)"
                        ),
                        ))
                    }
                }
            }
            Expression::Binary { op, lhs, rhs } => {
                let (a, b) = (Box::new(self.expr(lhs)?), Box::new(self.expr(rhs)?));
                let bin = |o| Expr::Binary(o, a.clone(), b.clone());
                let cmp = |o| Expr::Compare(o, a.clone(), b.clone());
                match op {
                    OpBinary::Add(_) => bin(BinaryOp::Add),
                    OpBinary::Sub(_) => bin(BinaryOp::Sub),
                    OpBinary::Mul(_) => bin(BinaryOp::Mul),
                    OpBinary::Div(_) => bin(BinaryOp::Div),
                    OpBinary::Exp(_) => bin(BinaryOp::Pow),
                    OpBinary::And(_) => bin(BinaryOp::And),
                    OpBinary::Or(_) => bin(BinaryOp::Or),
                    OpBinary::Lt(_) => cmp(CompareOp::Lt),
                    OpBinary::Le(_) => cmp(CompareOp::Le),
                    OpBinary::Gt(_) => cmp(CompareOp::Gt),
                    OpBinary::Ge(_) => cmp(CompareOp::Ge),
                    OpBinary::Eq(_) => cmp(CompareOp::Eq),
                    OpBinary::Neq(_) => cmp(CompareOp::Ne),
                    other => {
                        return Err(self.unsupported(
                            line,
                            format!(
                            "unsupported operator `{other}` (element-wise operators need arrays)"
                        ),
                        ))
                    }
                }
            }
            Expression::FunctionCall { comp, args } => self.call(comp, args, line)?,
            Expression::If {
                branches,
                else_branch,
            } => {
                let mut result = self.expr(else_branch)?;
                for (cond, value) in branches.iter().rev() {
                    result = Expr::If(
                        Box::new(self.expr(cond)?),
                        Box::new(self.expr(value)?),
                        Box::new(result),
                    );
                }
                result
            }
            Expression::Parenthesized { inner } => self.expr(inner)?,
            Expression::Array { .. } | Expression::ArrayComprehension { .. } => {
                return Err(self.unsupported(
                    line,
                    format!("array expressions (`{e}`) are not supported by this exporter"),
                ))
            }
            Expression::Range { .. } => {
                return Err(self.unsupported(line, format!("ranges (`{e}`) are not supported")))
            }
            Expression::Tuple { .. } => {
                return Err(self.unsupported(line, format!("tuples (`{e}`) are not supported")))
            }
            Expression::Empty => return Err(self.unsupported(line, "empty expression".to_string())),
        })
    }

    fn call(
        &self,
        comp: &ComponentReference,
        args: &[Expression],
        line: u32,
    ) -> Result<Expr, ExportError> {
        let name = comp.to_string();
        let line = comp.get_location().map(|l| l.start_line).unwrap_or(line);
        let function = match name.as_str() {
            "min" => Some((Function::Min, 2)),
            "max" => Some((Function::Max, 2)),
            "abs" => Some((Function::Abs, 1)),
            "sqrt" => Some((Function::Sqrt, 1)),
            "exp" => Some((Function::Exp, 1)),
            "log" => Some((Function::Log, 1)),
            "sin" => Some((Function::Sin, 1)),
            "cos" => Some((Function::Cos, 1)),
            _ => None,
        };
        if let Some((function, arity)) = function {
            if args.len() != arity {
                return Err(self.unsupported(
                    line,
                    format!(
                        "`{name}` takes {arity} argument(s) here, got {} (reductions over arrays are not supported)",
                        args.len()
                    ),
                ));
            }
            let args = args
                .iter()
                .map(|a| self.expr(a))
                .collect::<Result<_, _>>()?;
            return Ok(Expr::Call(function, args));
        }
        match name.as_str() {
            // Only the array expansion writes `sum(a[1].x, ..., a[n].x)`; it
            // rejects every other use of `sum` in the exported class, and the
            // instance-tree checks reject `sum` inside component classes.
            "sum" if !args.is_empty() => {
                let terms = args
                    .iter()
                    .map(|a| self.expr(a))
                    .collect::<Result<_, _>>()?;
                Ok(Expr::Sum(terms))
            }
            "pre" => {
                let [Expression::ComponentReference(cref)] = args else {
                    return Err(self.unsupported(
                        line,
                        "`pre()` takes one variable as argument".to_string(),
                    ));
                };
                let id = self.var(cref, line)?;
                if self.variables[id.0].kind != VarKind::Discrete {
                    return Err(self.unsupported(
                        line,
                        format!(
                            "`pre({})`: only variables assigned in a `when` equation have a `pre()` value here",
                            self.variables[id.0].name
                        ),
                    ));
                }
                Ok(Expr::Pre(id))
            }
            "der" => Err(self.unsupported(
                line,
                "`der()` may only appear alone or times a coefficient on one side of an equation \
                 (`der(x) = e`, `a*der(x) = e`)"
                    .to_string(),
            )),
            "sample" => Err(self.unsupported(
                line,
                "unsupported function `sample`: write the time event as a `when` condition \
                 `time >= t_next` with a discrete variable `t_next` that the `when` advances \
                 (`t_next = time + interval`), as `TCLGrid.TapFeeder` does for its tap delay"
                    .to_string(),
            )),
            "delay" => Err(self.unsupported(
                line,
                "unsupported function `delay`: delayed signals cannot be exported (no history \
                 buffer); a delay between events can be written as a time event \
                 `when time >= t_next` with a discrete `t_next` (see `TCLGrid.TapFeeder`)"
                    .to_string(),
            )),
            _ => Err(self.unsupported(
                line,
                format!(
                    "unsupported function `{name}` (supported: min, max, abs, sqrt, exp, log, sin, cos, \
                     pre, der)"
                ),
            )),
        }
    }

    fn unknown_alone(&self, e: &Expression) -> Option<VarId> {
        let e = match e {
            Expression::Parenthesized { inner } => inner.as_ref(),
            other => other,
        };
        let Expression::ComponentReference(cref) = e else {
            return None;
        };
        let id = *self.ids.get(&cref_name(cref)?)?;
        (self.variables[id.0].kind == VarKind::Algebraic).then_some(id)
    }

    fn equation(&self, eq: &Equation, out: &mut Lowered) -> Result<(), ExportError> {
        let line = equation_line(eq);
        match eq {
            Equation::Simple { lhs, rhs } => {
                if contains_der(lhs) || contains_der(rhs) {
                    return self.derivative_equation(lhs, rhs, line, out);
                }
                let mut candidates = Vec::new();
                if let Some(id) = self.unknown_alone(lhs) {
                    candidates.push(id);
                }
                if let Some(id) = self.unknown_alone(rhs) {
                    if !candidates.contains(&id) {
                        candidates.push(id);
                    }
                }
                out.algebraic.push(AlgebraicEquation {
                    lhs: self.expr(lhs)?,
                    rhs: self.expr(rhs)?,
                    candidates,
                    line,
                    text: eq.to_string(),
                });
                Ok(())
            }
            Equation::When(blocks) => {
                let mut branches = Vec::new();
                for block in blocks {
                    let condition = self.expr(&block.cond)?;
                    let mut assignments = Vec::new();
                    for inner in &block.eqs {
                        let inner_line = equation_line(inner);
                        match inner {
                            Equation::Simple {
                                lhs: Expression::ComponentReference(cref),
                                rhs,
                            } => {
                                let target = self.var(cref, inner_line)?;
                                if contains_der(rhs) {
                                    return Err(self.unsupported(
                                        inner_line,
                                        "`der()` inside a `when` equation".to_string(),
                                    ));
                                }
                                assignments.push(fmu_codegen::ir::Assignment {
                                    target,
                                    value: self.expr(rhs)?,
                                });
                            }
                            Equation::FunctionCall { comp, .. } if comp.to_string() == "reinit" => {
                                return Err(self.unsupported(
                                    inner_line,
                                    "`reinit()` is not supported by this exporter".to_string(),
                                ))
                            }
                            other => {
                                return Err(self.unsupported(
                                    inner_line,
                                    format!(
                                        "inside `when` only assignments `v = expr;` are supported, not `{other}`"
                                    ),
                                ))
                            }
                        }
                    }
                    branches.push(WhenBranch {
                        condition,
                        assignments,
                    });
                }
                out.whens.push(WhenEquation { branches, line });
                Ok(())
            }
            Equation::If { .. } => Err(self.unsupported(
                line,
                "if-equations are not supported by this exporter: write `v = if c then a else b;`"
                    .to_string(),
            )),
            Equation::For { .. } => Err(self.unsupported(
                line,
                "for-equations are not supported by this exporter (no arrays)".to_string(),
            )),
            Equation::Connect { .. } => Err(self.unsupported(
                line,
                "`connect` equations are not supported by this exporter: write explicit equations"
                    .to_string(),
            )),
            Equation::FunctionCall { comp, .. } => Err(self.unsupported(
                line,
                format!("equation `{comp}(...)` is not supported by this exporter"),
            )),
            Equation::Empty => Ok(()),
        }
    }

    fn derivative_equation(
        &self,
        lhs: &Expression,
        rhs: &Expression,
        line: u32,
        out: &mut Lowered,
    ) -> Result<(), ExportError> {
        let (coefficient, arg, other) = if let Some((c, a)) = der_with_coefficient(lhs) {
            if contains_der(rhs) {
                return Err(self.unsupported(
                    line,
                    "`der()` on both sides of an equation is not supported".to_string(),
                ));
            }
            (c, a, rhs)
        } else if let Some((c, a)) = der_with_coefficient(rhs) {
            if contains_der(lhs) {
                return Err(self.unsupported(
                    line,
                    "`der()` on both sides of an equation is not supported".to_string(),
                ));
            }
            (c, a, lhs)
        } else {
            return Err(self.unsupported(
                line,
                format!(
                    "cannot solve `{lhs} = {rhs}` for a derivative: write `der(x) = e` or `a*der(x) = e`"
                ),
            ));
        };
        let Expression::ComponentReference(cref) = arg else {
            return Err(self.unsupported(
                line,
                format!("`der({arg})`: only the derivative of a variable is supported"),
            ));
        };
        let state = self.var(cref, line)?;
        let value = self.expr(other)?;
        let value = match coefficient {
            None => value,
            Some(Coefficient::MinusOne) => Expr::Neg(Box::new(value)),
            Some(Coefficient::Factor(a)) => {
                Expr::Binary(BinaryOp::Div, Box::new(value), Box::new(self.expr(a)?))
            }
        };
        out.derivatives
            .push(DerivativeEquation { state, value, line });
        Ok(())
    }

    /// A start value or parameter value: may reference parameters only.
    fn start_value(&self, comp: &Component, name: &str) -> Result<Option<Expr>, ExportError> {
        if !has_written_value(&comp.start) {
            return Ok(None);
        }
        let line = comp.location.start_line;
        let value = self.expr(&comp.start)?;
        let mut bad = None;
        value.for_each_var(&mut |id| {
            if self.variables[id.0].kind != VarKind::Parameter && bad.is_none() {
                bad = Some(id);
            }
        });
        if let Some(id) = bad {
            return Err(self.unsupported(
                line,
                format!(
                    "the start value of `{name}` depends on `{}`, which is not a parameter",
                    self.variables[id.0].name
                ),
            ));
        }
        Ok(Some(value))
    }
}

fn string_attribute(comp: &Component, key: &str) -> Option<String> {
    match comp.modifications.get(key)? {
        Expression::Terminal {
            terminal_type: TerminalType::String,
            token,
        } => Some(token.text.clone()),
        _ => None,
    }
}

/// Classifies the flattened variables and translates the equations.
pub(crate) fn lower(flat: &ClassDefinition, file: &str) -> Result<Lowered, ExportError> {
    // rumoca turns a parameter binding that is not a literal
    // (`parameter Real m = 2 * k;`) into the initial equation `m = 2 * k`
    // and leaves the parameter without a value: give the value back.
    let mut parameter_bindings: HashMap<String, &Expression> = HashMap::new();
    for eq in &flat.initial_equations {
        let binding = match eq {
            Equation::Simple {
                lhs: Expression::ComponentReference(cref),
                rhs,
            } => cref_name(cref).and_then(|name| {
                let comp = flat.components.get(&name)?;
                (is_parameter(comp) && !has_written_value(&comp.start)).then_some((name, rhs))
            }),
            _ => None,
        };
        match binding {
            Some((name, rhs)) if !parameter_bindings.contains_key(&name) => {
                parameter_bindings.insert(name, rhs);
            }
            _ => {
                return Err(ExportError::Unsupported {
                    at: SourceRef::new(file, equation_line(eq)),
                    what: format!(
                        "initial equations (`{eq}`) are not supported by this exporter: give \
                         initial values as `start = ..., fixed = true`"
                    ),
                })
            }
        }
    }
    if !flat.algorithms.is_empty() || !flat.initial_algorithms.is_empty() {
        let line = flat
            .algorithm_keyword
            .as_ref()
            .or(flat.initial_algorithm_keyword.as_ref())
            .map(|t| t.location.start_line)
            .unwrap_or(0);
        return Err(ExportError::Unsupported {
            at: SourceRef::new(file, line),
            what: "algorithm sections are not supported by this exporter: use equations"
                .to_string(),
        });
    }

    let mut states = Names::default();
    let mut when_targets = Names::default();
    scan_equations(&flat.equations, &mut states, &mut when_targets);

    let mut lowerer = Lowerer {
        file,
        ids: HashMap::new(),
        variables: Vec::new(),
    };
    let mut lines = Vec::new();
    let mut bindings: Vec<(VarId, &Component)> = Vec::new();
    for (name, comp) in &flat.components {
        let line = comp.location.start_line;
        if !comp.shape.is_empty() || !comp.shape_expr.is_empty() {
            return Err(lowerer.unsupported(
                line,
                format!("array variable `{name}` is not supported by this exporter"),
            ));
        }
        let type_name = comp.type_name.to_string();
        let ty = match type_name.as_str() {
            "Real" => ScalarType::Real,
            "Integer" => ScalarType::Integer,
            "Boolean" => ScalarType::Boolean,
            other => {
                return Err(lowerer.unsupported(
                    line,
                    format!("variable `{name}` of type `{other}`: only Real, Integer and Boolean are supported"),
                ))
            }
        };
        let top_level = !name.contains('.');
        let is_input = matches!(comp.causality, Causality::Input(_));
        let kind = if is_parameter(comp) {
            VarKind::Parameter
        } else if states.contains(name) {
            VarKind::State
        } else if when_targets.contains(name) {
            VarKind::Discrete
        } else if is_input && top_level {
            VarKind::Input
        } else {
            VarKind::Algebraic
        };
        if kind == VarKind::State && ty != ScalarType::Real {
            return Err(lowerer.unsupported(
                line,
                format!("`der({name})`: only Real variables can be differentiated"),
            ));
        }
        if is_input && top_level && kind != VarKind::Input {
            return Err(lowerer.unsupported(
                line,
                format!("the top-level input `{name}` is assigned by the model ({kind:?}); inputs are set from outside"),
            ));
        }
        let id = VarId(lowerer.variables.len());
        lowerer.ids.insert(name.clone(), id);
        lowerer.variables.push(Variable {
            name: name.clone(),
            kind,
            ty,
            start: None,
            unit: string_attribute(comp, "unit"),
            description: comp
                .description
                .iter()
                .map(|t| t.text.as_str())
                .collect::<Vec<_>>()
                .join(""),
            is_output: top_level && matches!(comp.causality, Causality::Output(_)),
        });
        lines.push(line);
        bindings.push((id, comp));
    }
    for name in states.iter().chain(when_targets.iter()) {
        if !lowerer.ids.contains_key(name) {
            return Err(ExportError::Unsupported {
                at: SourceRef::new(file, 0),
                what: format!("unknown variable `{name}`"),
            });
        }
    }
    for name in when_targets.iter() {
        let id = lowerer.ids[name];
        let kind = lowerer.variables[id.0].kind;
        if kind != VarKind::Discrete {
            return Err(lowerer.unsupported(
                lines[id.0],
                format!("`{name}` is assigned in a `when` equation but is a {kind:?} variable"),
            ));
        }
    }

    let mut out = Lowered {
        variables: Vec::new(),
        lines: Vec::new(),
        algebraic: Vec::new(),
        derivatives: Vec::new(),
        whens: Vec::new(),
    };
    // Start values (parameters: their value) and binding equations.
    let mut starts = Vec::new();
    for &(id, comp) in &bindings {
        let var = &lowerer.variables[id.0];
        let name = var.name.clone();
        let is_binding = !comp.start_is_modification && has_written_value(&comp.start);
        match var.kind {
            VarKind::Parameter => {
                let value = match parameter_bindings.get(&name) {
                    Some(rhs) => {
                        let mut bound = comp.clone();
                        bound.start = (*rhs).clone();
                        lowerer.start_value(&bound, &name)?
                    }
                    None => lowerer.start_value(comp, &name)?,
                };
                if value.is_none() {
                    return Err(lowerer.unsupported(
                        lines[id.0],
                        format!("parameter `{name}` has no value: give it one (`parameter Real {} = ...`)", name.rsplit('.').next().unwrap_or(&name)),
                    ));
                }
                starts.push((id, value));
            }
            _ if is_binding => {
                if var.kind == VarKind::Input {
                    return Err(lowerer.unsupported(
                        lines[id.0],
                        format!("binding equation on the input `{name}`: inputs are set from outside; use `start = ...`"),
                    ));
                }
                // `Real y = e;` is the equation `y = e`.
                let line = lines[id.0];
                let rhs = lowerer.expr(&comp.start)?;
                let candidates = if var.kind == VarKind::Algebraic {
                    vec![id]
                } else {
                    Vec::new()
                };
                out.algebraic.push(AlgebraicEquation {
                    lhs: Expr::Var(id),
                    rhs,
                    candidates,
                    line,
                    text: format!("{name} = {}", comp.start),
                });
                starts.push((id, None));
            }
            _ => starts.push((id, lowerer.start_value(comp, &name)?)),
        }
    }
    for (id, start) in starts {
        lowerer.variables[id.0].start = start;
    }

    for eq in &flat.equations {
        lowerer.equation(eq, &mut out)?;
    }
    out.variables = lowerer.variables;
    out.lines = lines;
    Ok(out)
}

/// Names of all variables in `ids`, for messages.
pub(crate) fn names(variables: &[Variable], ids: impl IntoIterator<Item = VarId>) -> Vec<String> {
    ids.into_iter()
        .map(|id| variables[id.0].name.clone())
        .collect()
}

/// Set of the algebraic unknowns an expression reads.
pub(crate) fn algebraic_reads(variables: &[Variable], e: &Expr) -> HashSet<VarId> {
    let mut out = HashSet::new();
    e.for_each_var(&mut |id| {
        if variables[id.0].kind == VarKind::Algebraic {
            out.insert(id);
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use fmu_codegen::ir::{BinaryOp, Expr, VarId, VarKind};

    fn der_of_x(equation: &str) -> Expr {
        let src = format!(
            "model A\n  parameter Real a = 2;\n  Real x(start = 1);\nequation\n  {equation};\nend A;\n"
        );
        let m = crate::load_model(&src, "A.mo", "A").unwrap();
        assert_eq!(m.derivatives.len(), 1);
        m.derivatives[0].value.clone()
    }

    #[test]
    fn linear_derivative_forms_are_divided_by_their_coefficient() {
        let (a, x) = (Expr::Var(VarId(0)), Expr::Var(VarId(1)));
        let neg_x = Expr::Neg(Box::new(x.clone()));
        let divided = Expr::Binary(BinaryOp::Div, Box::new(neg_x.clone()), Box::new(a));
        assert_eq!(der_of_x("der(x) = -x"), neg_x);
        assert_eq!(der_of_x("-x = der(x)"), neg_x);
        assert_eq!(der_of_x("a * der(x) = -x"), divided);
        assert_eq!(der_of_x("der(x) * a = -x"), divided);
        assert_eq!(der_of_x("-x = (a * der(x))"), divided);
        assert_eq!(der_of_x("-der(x) = x"), Expr::Neg(Box::new(x)));
    }

    #[test]
    fn written_zero_binding_is_an_equation_but_rumocas_default_start_is_not() {
        // rumoca stores `Real w;` and `Real w = 0.0;` alike; only the second
        // is an equation.
        let src = "model A\n  Real w = 0.0;\n  Real y;\n  Real x(start = 1);\nequation\n  der(x) = -x;\n  y = w + x;\nend A;\n";
        let m = crate::load_model(src, "A.mo", "A").unwrap();
        let w = m.variables.iter().position(|v| v.name == "w").unwrap();
        assert_eq!(m.variables[w].kind, VarKind::Algebraic);
        assert_eq!(m.variables[w].start, None);
        assert!(m
            .assignments
            .iter()
            .any(|a| a.target == VarId(w) && a.value == Expr::Real(0.0)));
        let undefined =
            "model A\n  Real w;\n  Real x(start = 1);\nequation\n  der(x) = -w;\nend A;\n";
        let err = crate::load_model(undefined, "A.mo", "A").unwrap_err();
        assert!(err.to_string().contains("no equation defines `w`"), "{err}");
    }

    #[test]
    fn equation_with_unknown_on_the_right_is_solved_for_it() {
        let src = "model A\n  Real y;\n  Real x(start = 1);\nequation\n  der(x) = -y;\n  2 * x = y;\nend A;\n";
        let m = crate::load_model(src, "A.mo", "A").unwrap();
        assert_eq!(m.assignments.len(), 1);
        assert_eq!(m.variables[m.assignments[0].target.0].name, "y");
    }

    #[test]
    fn pre_of_a_discrete_variable_is_translated() {
        let src = "model A\n  Real x(start = 0);\n  Integer n(start = 0);\nequation\n  der(x) = 1;\n  when x > 1 then\n    n = pre(n) + 1;\n  end when;\nend A;\n";
        let m = crate::load_model(src, "A.mo", "A").unwrap();
        let n = m.variables.iter().position(|v| v.name == "n").unwrap();
        assert_eq!(m.variables[n].kind, VarKind::Discrete);
        let value = &m.whens[0].branches[0].assignments[0].value;
        assert_eq!(
            *value,
            Expr::Binary(
                BinaryOp::Add,
                Box::new(Expr::Pre(VarId(n))),
                Box::new(Expr::Real(1.0))
            )
        );
    }
}
