//! Arrays of components, expanded by the exporter itself before rumoca sees
//! the model (rumoca 0.7.28 flattens `TCL tcl[n]` into one `tcl`, loses the
//! indices of `tcl[i].v` and the array modifiers; see the crate docs).
//!
//! In the exported class:
//!
//! * **Structural parameters**: `parameter Integer` members used as an
//!   array size, a `for` range or in a modifier of an array of components
//!   (and those their values use). Their values are fixed at export (the
//!   binding, or [`StructuralParameters`] given by the caller, e.g.
//!   `tclrl export --param n=200`), substituted everywhere in the class, and
//!   the parameters themselves are removed: changing them needs a new FMU,
//!   so the FMU does not offer them.
//! * **`C tcl[n](m1 = {...}, each m2 = x)`** becomes the scalar components
//!   `tcl[1]` ... `tcl[n]` in place, each with literal modifiers: a
//!   modifier with `each` gives every element the same value; one without
//!   must be an array of `n` values (`{a, b, ...}`, `{expr for i in 1:n}` or
//!   `fill(x, n)`). The values are evaluated now (module `consteval`), so
//!   they may use literals, structural parameters and the comprehension
//!   index only, and each element's parameter is an ordinary, settable
//!   parameter with that default.
//! * **`for i in a:b loop ... end for;`** (also nested, also with several
//!   indices) is unrolled; `tcl[expr].x` refers to element `expr`
//!   (evaluated, checked against the size); `sum(tcl.x)` becomes
//!   `tcl[1].x + ... + tcl[n].x`, added left to right (an n-ary `sum` that
//!   the lowering turns into [`fmu_codegen::ir::Expr::Sum`]).
//!
//! Anything else involving an array of components (a bare `tcl.x` outside
//! `sum`, other reductions, `connect`, several dimensions, arrays inside
//! sub-components) is an error naming the construct and the line.

use std::collections::{BTreeMap, BTreeSet};

use rumoca::ir::ast::{
    ClassDefinition, Component, ComponentRefPart, ComponentReference, Equation, EquationBlock,
    Expression, ForIndex, Location, OpUnary, StoredDefinition, Subscript, TerminalType, Token,
    Variability,
};

use crate::ast_checks::{self, BUILTIN_TYPES};
use crate::consteval::{eval, Env, Value};
use crate::error::{ExportError, SourceRef};

/// Values of structural parameters set at export, by name (`n` -> 200).
pub type StructuralParameters = BTreeMap<String, i64>;

/// Largest array of components (and `for` range) the exporter expands: far
/// beyond the 10,000 TCLs it is benchmarked with, small enough that an
/// absurd size is an error, not an hour of work.
pub const MAX_ARRAY_SIZE: i64 = 100_000;

/// One expanded array of components.
#[derive(Debug, Clone)]
pub(crate) struct ComponentArray {
    /// `tcl`; the elements are `tcl[1]` ... `tcl[len]`.
    pub name: String,
    pub len: usize,
    /// Literal modifiers of element k at index k - 1, in declaration order.
    pub modifiers: Vec<Vec<(String, Value)>>,
}

impl ComponentArray {
    pub fn element(&self, k: usize) -> String {
        format!("{}[{k}]", self.name)
    }
}

/// What [`expand`] did.
#[derive(Debug, Default, Clone)]
pub(crate) struct Expansion {
    pub arrays: Vec<ComponentArray>,
    /// Structural parameters and the values used, by name.
    pub structural: Vec<(String, i64)>,
}

struct Expander<'a> {
    def: &'a StoredDefinition,
    class: &'a ClassDefinition,
    class_path: Vec<String>,
    source: &'a str,
    file: &'a str,
    env: Env,
    /// Size of every array of components, by name.
    arrays: BTreeMap<String, usize>,
}

fn err(file: &str, line: u32, what: String) -> ExportError {
    ExportError::Unsupported {
        at: SourceRef::new(file, line),
        what,
    }
}

fn loc_line(loc: Option<&Location>, fallback: u32) -> u32 {
    loc.map(|l| l.start_line)
        .filter(|&l| l > 0)
        .unwrap_or(fallback)
}

fn is_integer_parameter(comp: &Component) -> bool {
    matches!(
        comp.variability,
        Variability::Parameter(_) | Variability::Constant(_)
    ) && comp.type_name.to_string() == "Integer"
        && comp.shape.is_empty()
        && comp.shape_expr.is_empty()
}

fn is_array(comp: &Component) -> bool {
    !comp.shape.is_empty() || !comp.shape_expr.is_empty()
}

/// Single-part component references in `e` (candidate parameter names).
fn names_in(e: &Expression, out: &mut BTreeSet<String>) {
    match e {
        Expression::ComponentReference(c) => {
            if let [part] = c.parts.as_slice() {
                out.insert(part.ident.text.clone());
            }
            for p in &c.parts {
                for s in p.subs.iter().flatten() {
                    if let Subscript::Expression(x) = s {
                        names_in(x, out);
                    }
                }
            }
        }
        Expression::Unary { rhs, .. } => names_in(rhs, out),
        Expression::Binary { lhs, rhs, .. } => {
            names_in(lhs, out);
            names_in(rhs, out);
        }
        Expression::FunctionCall { args, .. } => args.iter().for_each(|a| names_in(a, out)),
        Expression::Array { elements, .. } | Expression::Tuple { elements } => {
            elements.iter().for_each(|a| names_in(a, out))
        }
        Expression::If {
            branches,
            else_branch,
        } => {
            for (c, x) in branches {
                names_in(c, out);
                names_in(x, out);
            }
            names_in(else_branch, out);
        }
        Expression::Parenthesized { inner } => names_in(inner, out),
        Expression::Range { start, step, end } => {
            names_in(start, out);
            if let Some(s) = step {
                names_in(s, out);
            }
            names_in(end, out);
        }
        Expression::ArrayComprehension { expr, indices } => {
            names_in(expr, out);
            indices.iter().for_each(|i| names_in(&i.range, out));
        }
        Expression::Empty | Expression::Terminal { .. } => {}
    }
}

/// Names used by `for` ranges in `eqs` (nested ones included).
fn for_range_names(eqs: &[Equation], out: &mut BTreeSet<String>) {
    for eq in eqs {
        match eq {
            Equation::For {
                indices, equations, ..
            } => {
                indices.iter().for_each(|i| names_in(&i.range, out));
                for_range_names(equations, out);
            }
            Equation::When(blocks) => blocks.iter().for_each(|b| for_range_names(&b.eqs, out)),
            Equation::If {
                cond_blocks,
                else_block,
            } => {
                cond_blocks
                    .iter()
                    .for_each(|b| for_range_names(&b.eqs, out));
                if let Some(e) = else_block {
                    for_range_names(e, out);
                }
            }
            _ => {}
        }
    }
}

fn token(text: String, location: &Location) -> Token {
    Token {
        text,
        location: location.clone(),
        ..Token::default()
    }
}

/// A literal expression for `value` (negative numbers as unary minus).
pub(crate) fn literal_expression(value: Value, location: &Location) -> Expression {
    let terminal = |terminal_type, text: String| Expression::Terminal {
        terminal_type,
        token: token(text, location),
    };
    let (negative, expr) = match value {
        Value::Bool(b) => (false, terminal(TerminalType::Bool, b.to_string())),
        Value::Int(i) => (
            i < 0,
            terminal(TerminalType::UnsignedInteger, i.unsigned_abs().to_string()),
        ),
        Value::Real(x) => (
            x.is_sign_negative(),
            terminal(TerminalType::UnsignedReal, format!("{:?}", x.abs())),
        ),
    };
    if negative {
        Expression::Unary {
            op: OpUnary::Minus(token("-".to_string(), location)),
            rhs: Box::new(expr),
        }
    } else {
        expr
    }
}

fn simple_cref(name: String, location: &Location) -> ComponentReference {
    ComponentReference {
        local: false,
        parts: vec![ComponentRefPart {
            ident: token(name, location),
            subs: None,
        }],
    }
}

impl Expander<'_> {
    fn err(&self, line: u32, what: String) -> ExportError {
        err(self.file, line, what)
    }

    fn eval_at(&self, e: &Expression, line: u32, what: &str) -> Result<Value, ExportError> {
        eval(e, &self.env).map_err(|m| {
            self.err(
                loc_line(e.get_location(), line),
                format!("{what} `{e}`: {m}"),
            )
        })
    }

    /// The values of a range `a:b`, `a:s:b` or `{...}` (at most
    /// [`MAX_ARRAY_SIZE`] of them).
    fn range(&self, e: &Expression, line: u32) -> Result<Vec<i64>, ExportError> {
        let int = |x: &Expression| -> Result<i64, ExportError> {
            self.eval_at(x, line, "the range")?
                .integer("a range bound")
                .map_err(|m| self.err(line, format!("the range `{e}`: {m}")))
        };
        let values: Vec<i64> = match e {
            Expression::Range { start, step, end } => {
                let (a, b) = (int(start)?, int(end)?);
                let s = step.as_deref().map(int).transpose()?.unwrap_or(1);
                if s == 0 {
                    return Err(self.err(line, format!("the range `{e}` has step 0")));
                }
                let count = if (s > 0 && b < a) || (s < 0 && b > a) {
                    0
                } else {
                    (b as i128 - a as i128) / s as i128 + 1
                };
                if count > MAX_ARRAY_SIZE as i128 {
                    return Err(self.err(
                        line,
                        format!(
                            "the range `{e}` has {count} values; at most {MAX_ARRAY_SIZE} are supported"
                        ),
                    ));
                }
                (0..count as i64).map(|k| a + k * s).collect()
            }
            Expression::Array { elements, .. } => {
                elements.iter().map(int).collect::<Result<_, _>>()?
            }
            _ => {
                return Err(self.err(
                    line,
                    format!("`{e}` is not a range: write `a:b` (or `a:step:b`)"),
                ))
            }
        };
        Ok(values)
    }

    /// Rewrites an expression: structural parameters and indices become
    /// literals, `a[k].x` names element k, `sum(a.x)` is expanded.
    fn expr(&self, e: &Expression, line: u32) -> Result<Expression, ExportError> {
        let line = loc_line(e.get_location(), line);
        Ok(match e {
            Expression::ComponentReference(cref) => self.cref(cref, line)?,
            Expression::FunctionCall { comp, args } => {
                let name = comp.to_string();
                if name == "sum" {
                    return self.sum(e, args, line);
                }
                Expression::FunctionCall {
                    comp: comp.clone(),
                    args: args
                        .iter()
                        .map(|a| self.expr(a, line))
                        .collect::<Result<_, _>>()?,
                }
            }
            Expression::Unary { op, rhs } => Expression::Unary {
                op: op.clone(),
                rhs: Box::new(self.expr(rhs, line)?),
            },
            Expression::Binary { op, lhs, rhs } => Expression::Binary {
                op: op.clone(),
                lhs: Box::new(self.expr(lhs, line)?),
                rhs: Box::new(self.expr(rhs, line)?),
            },
            Expression::If {
                branches,
                else_branch,
            } => Expression::If {
                branches: branches
                    .iter()
                    .map(|(c, x)| Ok((self.expr(c, line)?, self.expr(x, line)?)))
                    .collect::<Result<_, ExportError>>()?,
                else_branch: Box::new(self.expr(else_branch, line)?),
            },
            Expression::Parenthesized { inner } => Expression::Parenthesized {
                inner: Box::new(self.expr(inner, line)?),
            },
            // array expressions are rejected by the lowering, with the line
            other => other.clone(),
        })
    }

    fn cref(&self, cref: &ComponentReference, line: u32) -> Result<Expression, ExportError> {
        let first = &cref.parts[0];
        let location = &first.ident.location;
        if cref.parts.len() == 1 && first.subs.is_none() {
            if let Some(v) = self.env.get(&first.ident.text) {
                return Ok(literal_expression(v, location));
            }
        }
        let Some(&len) = self.arrays.get(&first.ident.text) else {
            return Ok(Expression::ComponentReference(cref.clone()));
        };
        let Some(subs) = &first.subs else {
            return Err(self.err(
                line,
                format!(
                    "`{cref}` is an array ({len} values of the components `{}[1]` ... `{}[{len}]`): \
                     refer to one element (`{}[i]...`) or use `sum({cref})`",
                    first.ident.text, first.ident.text, first.ident.text
                ),
            ));
        };
        let [Subscript::Expression(index)] = subs.as_slice() else {
            return Err(self.err(
                line,
                format!(
                    "`{cref}`: an array of components takes exactly one index, e.g. `{}[i]`",
                    first.ident.text
                ),
            ));
        };
        let k = self
            .eval_at(index, line, "the index")?
            .integer("an index")
            .map_err(|m| self.err(line, format!("`{cref}`: {m}")))?;
        if !(1..=len as i64).contains(&k) {
            return Err(self.err(
                line,
                format!("`{cref}`: index {k} is out of range 1..{len}"),
            ));
        }
        let mut parts = cref.parts.clone();
        parts[0] = ComponentRefPart {
            ident: token(format!("{}[{k}]", first.ident.text), location),
            subs: None,
        };
        Ok(Expression::ComponentReference(ComponentReference {
            local: cref.local,
            parts,
        }))
    }

    /// `sum(a.x)` -> `sum(a[1].x, ..., a[n].x)`.
    fn sum(
        &self,
        e: &Expression,
        args: &[Expression],
        line: u32,
    ) -> Result<Expression, ExportError> {
        let unsupported = || {
            self.err(
                line,
                format!(
                    "`{e}`: only `sum(a.x)` over a member `x` of an array of components `a` is \
                     supported (no other reductions, no `for` inside `sum`)"
                ),
            )
        };
        let [Expression::ComponentReference(cref)] = args else {
            return Err(unsupported());
        };
        let first = &cref.parts[0];
        let Some(&len) = self.arrays.get(&first.ident.text) else {
            return Err(unsupported());
        };
        if first.subs.is_some()
            || cref.parts.len() < 2
            || cref.parts[1..].iter().any(|p| p.subs.is_some())
        {
            return Err(unsupported());
        }
        let Expression::FunctionCall { comp, .. } = e else {
            return Err(unsupported());
        };
        let location = &first.ident.location;
        let terms = (1..=len)
            .map(|k| {
                let mut parts = cref.parts.clone();
                parts[0] = ComponentRefPart {
                    ident: token(format!("{}[{k}]", first.ident.text), location),
                    subs: None,
                };
                Expression::ComponentReference(ComponentReference {
                    local: cref.local,
                    parts,
                })
            })
            .collect();
        Ok(Expression::FunctionCall {
            comp: comp.clone(),
            args: terms,
        })
    }

    fn equations(&mut self, eqs: &[Equation], out: &mut Vec<Equation>) -> Result<(), ExportError> {
        for eq in eqs {
            let line = loc_line(eq.get_location(), 0);
            match eq {
                Equation::Simple { lhs, rhs } => out.push(Equation::Simple {
                    lhs: self.expr(lhs, line)?,
                    rhs: self.expr(rhs, line)?,
                }),
                Equation::For { indices, equations } => {
                    self.for_loop(indices, equations, line, out)?
                }
                Equation::When(blocks) => out.push(Equation::When(self.blocks(blocks, line)?)),
                Equation::If {
                    cond_blocks,
                    else_block,
                } => {
                    let else_block = match else_block {
                        Some(e) => {
                            let mut v = Vec::new();
                            self.equations(e, &mut v)?;
                            Some(v)
                        }
                        None => None,
                    };
                    out.push(Equation::If {
                        cond_blocks: self.blocks(cond_blocks, line)?,
                        else_block,
                    })
                }
                Equation::Connect { lhs, rhs } => {
                    for c in [lhs, rhs] {
                        if self.arrays.contains_key(&c.parts[0].ident.text) {
                            return Err(self.err(
                                line,
                                format!(
                                    "`connect({lhs}, {rhs})`: connections to arrays of components \
                                     are not supported: write the equations"
                                ),
                            ));
                        }
                    }
                    out.push(eq.clone())
                }
                Equation::FunctionCall { comp, args } => out.push(Equation::FunctionCall {
                    comp: comp.clone(),
                    args: args
                        .iter()
                        .map(|a| self.expr(a, line))
                        .collect::<Result<_, _>>()?,
                }),
                Equation::Empty => out.push(Equation::Empty),
            }
        }
        Ok(())
    }

    fn blocks(
        &mut self,
        blocks: &[EquationBlock],
        line: u32,
    ) -> Result<Vec<EquationBlock>, ExportError> {
        blocks
            .iter()
            .map(|b| {
                let mut eqs = Vec::new();
                self.equations(&b.eqs, &mut eqs)?;
                Ok(EquationBlock {
                    cond: self.expr(&b.cond, line)?,
                    eqs,
                })
            })
            .collect()
    }

    fn for_loop(
        &mut self,
        indices: &[ForIndex],
        body: &[Equation],
        line: u32,
        out: &mut Vec<Equation>,
    ) -> Result<(), ExportError> {
        let Some((index, rest)) = indices.split_first() else {
            return self.equations(body, out);
        };
        let line = loc_line(Some(&index.ident.location), line);
        for k in self.range(&index.range, line)? {
            self.env.push(&index.ident.text, Value::Int(k));
            let r = self.for_loop(rest, body, line, out);
            self.env.pop();
            r?;
            if out.len() > 100 * MAX_ARRAY_SIZE as usize {
                return Err(self.err(
                    line,
                    format!(
                        "the for-equation expands to more than {} equations",
                        100 * MAX_ARRAY_SIZE
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// The `each` prefix of every modifier of `comp`, by member name, read from
/// the source (rumoca's AST drops it).
fn each_flags(source: &str, comp: &Component) -> BTreeMap<String, bool> {
    let mut out = BTreeMap::new();
    for arg in ast_checks::modifier_arguments(source, comp).unwrap_or_default() {
        let mut rest = arg.trim();
        let mut each = false;
        loop {
            let before = rest;
            for keyword in ["each", "final"] {
                if let Some(r) = rest.strip_prefix(keyword) {
                    if r.starts_with(char::is_whitespace) {
                        each |= keyword == "each";
                        rest = r.trim_start();
                    }
                }
            }
            if rest == before {
                break;
            }
        }
        let name: String = rest
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        out.insert(name, each);
    }
    out
}

impl Expander<'_> {
    /// The structural parameters of the class and their values.
    fn structural(
        &mut self,
        overrides: &StructuralParameters,
    ) -> Result<Vec<(String, i64)>, ExportError> {
        let class = self.class;
        let integer_params: BTreeMap<&str, &Component> = class
            .components
            .iter()
            .filter(|(_, c)| is_integer_parameter(c))
            .map(|(n, c)| (n.as_str(), c))
            .collect();
        // Roots: sizes, for ranges and modifiers of arrays of components.
        let mut used = BTreeSet::new();
        for comp in class.components.values() {
            for s in &comp.shape_expr {
                if let Subscript::Expression(e) = s {
                    names_in(e, &mut used);
                }
            }
            if is_array(comp) && !BUILTIN_TYPES.contains(&comp.type_name.to_string().as_str()) {
                comp.modifications
                    .values()
                    .for_each(|e| names_in(e, &mut used));
            }
        }
        for_range_names(&class.equations, &mut used);
        for_range_names(&class.initial_equations, &mut used);
        // ... and the Integer parameters their values use.
        let mut structural: Vec<&str> = Vec::new();
        let mut todo: Vec<String> = used.into_iter().collect();
        while let Some(name) = todo.pop() {
            let Some((&key, comp)) = integer_params.get_key_value(name.as_str()) else {
                continue;
            };
            if structural.contains(&key) {
                continue;
            }
            structural.push(key);
            let mut deps = BTreeSet::new();
            names_in(&comp.start, &mut deps);
            todo.extend(deps);
        }
        structural.sort_unstable();

        for name in overrides.keys() {
            if !structural.contains(&name.as_str()) {
                let what = if integer_params.contains_key(name.as_str()) {
                    format!(
                        "`{name}` is not a structural parameter of `{}` (it sets no array size or \
                         for range): set it when simulating instead",
                        self.class_path.join(".")
                    )
                } else {
                    format!(
                        "`{}` has no structural parameter `{name}` (structural parameters: {}){}",
                        self.class_path.join("."),
                        if structural.is_empty() {
                            "none".to_string()
                        } else {
                            structural.join(", ")
                        },
                        did_you_mean::hint(name, structural.iter().copied())
                    )
                };
                return Err(self.err(class.name.location.start_line, what));
            }
        }

        // Values in dependency order (a cycle is an error).
        let mut values: Vec<(String, i64)> = Vec::new();
        let mut visiting = Vec::new();
        for name in &structural {
            self.value_of(name, &integer_params, overrides, &mut visiting, &mut values)?;
        }
        Ok(values)
    }

    fn value_of(
        &mut self,
        name: &str,
        params: &BTreeMap<&str, &Component>,
        overrides: &StructuralParameters,
        visiting: &mut Vec<String>,
        values: &mut Vec<(String, i64)>,
    ) -> Result<i64, ExportError> {
        if let Some((_, v)) = values.iter().find(|(n, _)| n == name) {
            return Ok(*v);
        }
        let comp = params[name];
        let line = comp.location.start_line;
        if visiting.iter().any(|v| v == name) {
            return Err(self.err(
                line,
                format!("the structural parameter `{name}` depends on itself"),
            ));
        }
        let value = if let Some(v) = overrides.get(name) {
            *v
        } else {
            if matches!(comp.start, Expression::Empty) {
                return Err(self.err(
                    line,
                    format!("the structural parameter `{name}` has no value: give it one"),
                ));
            }
            visiting.push(name.to_string());
            let mut deps = BTreeSet::new();
            names_in(&comp.start, &mut deps);
            for d in deps {
                if params.contains_key(d.as_str()) && self.env.get(&d).is_none() {
                    self.value_of(&d, params, overrides, visiting, values)?;
                }
            }
            visiting.pop();
            self.eval_at(
                &comp.start,
                line,
                &format!("the value of the structural parameter `{name}` ="),
            )?
            .integer(&format!("the structural parameter `{name}`"))
            .map_err(|m| self.err(line, m))?
        };
        self.env.push(name, Value::Int(value));
        values.push((name.to_string(), value));
        Ok(value)
    }

    /// Size of the array of components `comp`.
    fn size(&self, comp: &Component) -> Result<usize, ExportError> {
        let line = comp.location.start_line;
        let dims: Vec<Expression> = if comp.shape_expr.is_empty() {
            comp.shape
                .iter()
                .map(|&d| literal_expression(Value::Int(d as i64), &comp.location))
                .collect()
        } else {
            comp.shape_expr
                .iter()
                .map(|s| match s {
                    Subscript::Expression(e) => Ok(e.clone()),
                    _ => Err(self.err(
                        line,
                        format!(
                            "`{} {}[{s}]`: the size of an array of components must be given",
                            comp.type_name, comp.name
                        ),
                    )),
                })
                .collect::<Result<_, _>>()?
        };
        let [dim] = dims.as_slice() else {
            return Err(self.err(
                line,
                format!(
                    "`{} {}[...]`: only one-dimensional arrays of components are supported",
                    comp.type_name, comp.name
                ),
            ));
        };
        let n = self
            .eval_at(dim, line, "the array size")?
            .integer("the array size")
            .map_err(|m| self.err(line, format!("`{}[{dim}]`: {m}", comp.name)))?;
        if !(1..=MAX_ARRAY_SIZE).contains(&n) {
            return Err(self.err(
                line,
                format!(
                    "`{} {}[{dim}]` has {n} elements; between 1 and {MAX_ARRAY_SIZE} are supported",
                    comp.type_name, comp.name
                ),
            ));
        }
        Ok(n as usize)
    }

    /// The elements `name[1]` ... `name[n]` of an array of components.
    fn elements(
        &mut self,
        comp: &Component,
        n: usize,
    ) -> Result<(Vec<Component>, ComponentArray), ExportError> {
        let line = comp.location.start_line;
        let name = &comp.name;
        let decl = format!("{} {name}[{n}]", comp.type_name);
        if comp.condition.is_some()
            || comp.inner
            || comp.outer
            || !matches!(comp.start, Expression::Empty)
        {
            return Err(self.err(
                line,
                format!("`{decl}`: conditional, inner/outer or bound arrays of components are not supported"),
            ));
        }
        ast_checks::check_modifier_syntax(self.source, self.file, comp)?;
        let scope = &self.class_path;
        let (class, class_path) =
            ast_checks::lookup_class(self.def, scope, &comp.type_name.to_string()).ok_or_else(
                || {
                    self.err(
                        line,
                        format!("`{decl}`: no class `{}` in this file", comp.type_name),
                    )
                },
            )?;
        let each = each_flags(self.source, comp);
        let mut per_element: Vec<Vec<(String, Value)>> = vec![Vec::new(); n];
        for (member, value) in &comp.modifications {
            let Some(m) = ast_checks::find_member(self.def, class, &class_path, member) else {
                return Err(self.err(
                    line,
                    format!(
                        "modifier `{member}` of `{decl}`: `{}` has no member `{member}`",
                        comp.type_name
                    ),
                ));
            };
            let values = self.modifier_values(
                value,
                n,
                each.get(member).copied().unwrap_or(false),
                &decl,
                member,
                line,
            )?;
            let ty = m.type_name.to_string();
            for (k, v) in values.into_iter().enumerate() {
                let v = match (ty.as_str(), v) {
                    ("Real", Value::Int(i)) => Value::Int(i),
                    ("Real", Value::Real(x)) if x.is_finite() => Value::Real(x),
                    ("Integer", Value::Int(i)) => Value::Int(i),
                    ("Boolean", Value::Bool(b)) => Value::Bool(b),
                    (_, v) => {
                        return Err(self.err(
                            line,
                            format!(
                                "modifier `{member}` of `{decl}`: element {} is the {} value {}, but `{member}` is {}",
                                k + 1,
                                match v { Value::Int(_) => "Integer", Value::Real(_) => "Real", Value::Bool(_) => "Boolean" },
                                v.text(),
                                if matches!(ty.as_str(), "Real" | "Integer" | "Boolean") { format!("a {ty}") } else { format!("of type `{ty}`") }
                            ),
                        ))
                    }
                };
                per_element[k].push((member.clone(), v));
            }
        }
        let location = value_location(comp);
        let elements = (1..=n)
            .map(|k| {
                let mut e = comp.clone();
                e.name = format!("{name}[{k}]");
                e.name_token.text = e.name.clone();
                e.shape.clear();
                e.shape_expr.clear();
                let mut mods = comp.modifications.clone();
                mods.clear();
                for (member, v) in &per_element[k - 1] {
                    mods.insert(member.clone(), literal_expression(*v, &location));
                }
                e.modifications = mods;
                e
            })
            .collect();
        Ok((
            elements,
            ComponentArray {
                name: name.clone(),
                len: n,
                modifiers: per_element,
            },
        ))
    }

    /// The `n` values of one modifier of an array of components.
    fn modifier_values(
        &mut self,
        value: &Expression,
        n: usize,
        each: bool,
        decl: &str,
        member: &str,
        line: u32,
    ) -> Result<Vec<Value>, ExportError> {
        let what = format!("modifier `{member} = ...` of `{decl}`");
        let line = loc_line(value.get_location(), line);
        if each {
            let v = self.eval_at(value, line, &format!("{what}: the value"))?;
            return Ok(vec![v; n]);
        }
        let count = |len: usize| -> Result<(), ExportError> {
            if len == n {
                Ok(())
            } else {
                Err(self.err(line, format!("{what} has {len} values for {n} elements")))
            }
        };
        match value {
            Expression::Array { elements, .. } => {
                count(elements.len())?;
                elements
                    .iter()
                    .map(|e| self.eval_at(e, line, &format!("{what}: the value")))
                    .collect()
            }
            Expression::ArrayComprehension { expr, indices } => {
                let [index] = indices.as_slice() else {
                    return Err(self.err(line, format!("{what}: a comprehension over one index is supported (`{{e for i in 1:n}}`)")));
                };
                let range = self.range(&index.range, line)?;
                count(range.len())?;
                let mut out = Vec::with_capacity(n);
                for k in range {
                    self.env.push(&index.ident.text, Value::Int(k));
                    let v = self.eval_at(expr, line, &format!("{what}: the value"));
                    self.env.pop();
                    out.push(v?);
                }
                Ok(out)
            }
            Expression::FunctionCall { comp, args } if comp.to_string() == "fill" && args.len() == 2 => {
                let len = self
                    .eval_at(&args[1], line, &format!("{what}: the size"))?
                    .integer("the size of `fill`")
                    .map_err(|m| self.err(line, m))?;
                count(usize::try_from(len).unwrap_or(usize::MAX))?;
                let v = self.eval_at(&args[0], line, &format!("{what}: the value"))?;
                Ok(vec![v; n])
            }
            _ => Err(self.err(
                line,
                format!(
                    "{what} is `{value}`: a modifier of an array of components needs `each` for \
                     one value for all elements (`each {member} = {value}`), or an array of {n} values \
                     (`{{...}}`, `{{e for i in 1:{n}}}`, `fill(x, {n})`)"
                ),
            )),
        }
    }
}

/// Where the literal modifiers of the elements point in messages: the
/// array's declaration (never line 0, which would read as rumoca's
/// synthetic default).
fn value_location(comp: &Component) -> Location {
    let mut l = comp.name_token.location.clone();
    if l.start_line == 0 {
        l = comp.location.clone();
    }
    l
}

/// Expands the arrays of components of the exported class `class_path` in
/// `def` (see the module docs), with the structural parameters `overrides`
/// set. Does nothing (and reports nothing) if the class is not found: the
/// later checks report that.
pub(crate) fn expand(
    def: &mut StoredDefinition,
    class_path: &[&str],
    source: &str,
    file: &str,
    overrides: &StructuralParameters,
) -> Result<Expansion, ExportError> {
    let Some(class) = ast_checks::find_class(def, class_path) else {
        return Ok(Expansion::default());
    };
    let has_arrays = class
        .components
        .values()
        .any(|c| is_array(c) && !BUILTIN_TYPES.contains(&c.type_name.to_string().as_str()));
    let has_for = class
        .equations
        .iter()
        .chain(&class.initial_equations)
        .any(|e| matches!(e, Equation::For { .. }));
    if !has_arrays && !has_for && overrides.is_empty() && !mentions_sum(class) {
        return Ok(Expansion::default());
    }
    let mut x = Expander {
        def,
        class,
        class_path: class_path.iter().map(|s| s.to_string()).collect(),
        source,
        file,
        env: Env::default(),
        arrays: BTreeMap::new(),
    };
    let structural = x.structural(overrides)?;
    let structural_names: BTreeSet<&str> = structural.iter().map(|(n, _)| n.as_str()).collect();

    // Sizes first: element references in bindings may come before the array.
    for comp in class.components.values() {
        if is_array(comp) && !BUILTIN_TYPES.contains(&comp.type_name.to_string().as_str()) {
            let n = x.size(comp)?;
            x.arrays.insert(comp.name.clone(), n);
        }
    }
    let mut components = class.components.clone();
    components.clear();
    let mut arrays = Vec::new();
    for (key, comp) in &class.components {
        if structural_names.contains(key.as_str()) {
            continue;
        }
        if let Some(&n) = x.arrays.get(key) {
            let (elements, array) = x.elements(comp, n)?;
            for e in elements {
                components.insert(e.name.clone(), e);
            }
            arrays.push(array);
            continue;
        }
        let line = comp.location.start_line;
        let mut c = comp.clone();
        if !matches!(c.start, Expression::Empty) {
            c.start = x.expr(&comp.start, line)?;
        }
        for (member, value) in &comp.modifications {
            let v = x.expr(value, line)?;
            c.modifications.insert(member.clone(), v);
        }
        components.insert(key.clone(), c);
    }
    let mut equations = Vec::new();
    x.equations(&class.equations, &mut equations)?;
    let mut initial_equations = Vec::new();
    x.equations(&class.initial_equations, &mut initial_equations)?;

    let class = find_class_mut(def, class_path).expect("found above");
    class.components = components;
    class.equations = equations;
    class.initial_equations = initial_equations;
    Ok(Expansion { arrays, structural })
}

fn find_class_mut<'a>(
    def: &'a mut StoredDefinition,
    path: &[&str],
) -> Option<&'a mut ClassDefinition> {
    let (first, rest) = path.split_first()?;
    let mut class = def.class_list.get_mut(*first)?;
    for segment in rest {
        class = class.classes.get_mut(*segment)?;
    }
    Some(class)
}

/// Whether an equation of `class` calls `sum` (which then must be checked).
fn mentions_sum(class: &ClassDefinition) -> bool {
    fn expr(e: &Expression) -> bool {
        match e {
            Expression::FunctionCall { comp, args } => {
                comp.to_string() == "sum" || args.iter().any(expr)
            }
            Expression::Unary { rhs, .. } => expr(rhs),
            Expression::Binary { lhs, rhs, .. } => expr(lhs) || expr(rhs),
            Expression::If {
                branches,
                else_branch,
            } => branches.iter().any(|(c, x)| expr(c) || expr(x)) || expr(else_branch),
            Expression::Parenthesized { inner } => expr(inner),
            _ => false,
        }
    }
    fn eqs(list: &[Equation]) -> bool {
        list.iter().any(|eq| match eq {
            Equation::Simple { lhs, rhs } => expr(lhs) || expr(rhs),
            Equation::When(blocks)
            | Equation::If {
                cond_blocks: blocks,
                ..
            } => blocks.iter().any(|b| expr(&b.cond) || eqs(&b.eqs)),
            Equation::For { equations, .. } => eqs(equations),
            Equation::FunctionCall { args, .. } => args.iter().any(expr),
            _ => false,
        })
    }
    eqs(&class.equations)
        || eqs(&class.initial_equations)
        || class.components.values().any(|c| expr(&c.start))
}

/// A single-part reference to the element variable `name` (for the
/// replicating flattener).
pub(crate) fn element_cref(name: String, location: &Location) -> Expression {
    Expression::ComponentReference(simple_cref(name, location))
}
