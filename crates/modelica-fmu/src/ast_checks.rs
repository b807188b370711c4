//! Checks on the *parsed* (not yet flattened) Modelica AST.
//!
//! rumoca 0.7.28 silently mis-flattens a few constructs; they must be caught
//! here, before flattening destroys the evidence:
//!
//! * arrays of components (`TCL tcl[20](C = {...})`): the flattened model has
//!   one `tcl.x` instead of `tcl[1].x` ... `tcl[20].x`;
//! * a binding modifier on an input of a component (`TCL t(v = v)`): it
//!   becomes a start value, the equation `t.v = v` is lost;
//! * modifiers on other non-parameter members, nested modifiers
//!   (`TCL t(theta(start = 1))`, dropped from the AST altogether) and
//!   modifiers on `extends` clauses (dropped during flattening).
//!
//! The walk follows the instance tree from the exported class down through
//! every component whose type is a class of the same file. It also records
//! the literal parameter modifiers so that [`verify_modifiers`] can confirm
//! they survived flattening.

use std::collections::HashSet;

use rumoca::ir::ast::{
    ClassDefinition, Component, Equation, Expression, StoredDefinition, TerminalType,
};

use crate::error::{ExportError, SourceRef};

/// Built-in scalar types: components of these types have no members to walk.
pub(crate) const BUILTIN_TYPES: [&str; 4] = ["Real", "Integer", "Boolean", "String"];

/// A literal parameter modifier (`tcl[7](C = 3.3714)`) whose value must be found
/// unchanged on the flattened parameter `tcl[7].C`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ExpectedModifier {
    pub flat_name: String,
    pub value: Literal,
    pub source: SourceRef,
    /// As written, for the error message (`C = 3.3714`).
    pub text: String,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Literal {
    Number(f64),
    Boolean(bool),
}

/// Finds `A.B.C` in the stored definition.
pub(crate) fn find_class<'a>(
    def: &'a StoredDefinition,
    path: &[&str],
) -> Option<&'a ClassDefinition> {
    let (first, rest) = path.split_first()?;
    let mut class = def.class_list.get(*first)?;
    for segment in rest {
        class = class.classes.get(*segment)?;
    }
    Some(class)
}

/// Names of every non-package class in the file, for "class not found" hints.
pub(crate) fn model_names(def: &StoredDefinition) -> Vec<String> {
    fn walk(prefix: &str, class: &ClassDefinition, out: &mut Vec<String>) {
        let name = if prefix.is_empty() {
            class.name.text.clone()
        } else {
            format!("{prefix}.{}", class.name.text)
        };
        if !matches!(class.class_type, rumoca::ir::ast::ClassType::Package) {
            out.push(name.clone());
        }
        for nested in class.classes.values() {
            walk(&name, nested, out);
        }
    }
    let mut out = Vec::new();
    for class in def.class_list.values() {
        walk("", class, &mut out);
    }
    out
}

/// Resolves a type name as Modelica does for classes of one file: innermost
/// enclosing scope first.
pub(crate) fn lookup_class<'a>(
    def: &'a StoredDefinition,
    scope: &[String],
    type_name: &str,
) -> Option<(&'a ClassDefinition, Vec<String>)> {
    let name: Vec<&str> = type_name.split('.').collect();
    for k in (0..=scope.len()).rev() {
        let mut path: Vec<&str> = scope[..k].iter().map(String::as_str).collect();
        path.extend(name.iter().copied());
        if let Some(class) = find_class(def, &path) {
            return Some((class, path.iter().map(|s| s.to_string()).collect()));
        }
    }
    None
}

/// No class reachable from the exported one (through `extends` and the
/// types of components) inherits from itself, directly (`model Rec extends
/// Rec;`) or through others (`A extends B; B extends A;`): rumoca 0.7.28
/// accepts such a class and the exporter would build an FMU of whatever
/// is left. The error is at the `extends` clause that closes the cycle.
pub(crate) fn check_extends_cycles(
    def: &StoredDefinition,
    class_path: &[&str],
    file: &str,
) -> Result<(), ExportError> {
    let mut seen: HashSet<Vec<String>> = HashSet::new();
    let mut acyclic: HashSet<Vec<String>> = HashSet::new();
    let mut todo = vec![class_path.iter().map(|s| s.to_string()).collect::<Vec<_>>()];
    while let Some(path) = todo.pop() {
        if !seen.insert(path.clone()) {
            continue;
        }
        let segments: Vec<&str> = path.iter().map(String::as_str).collect();
        let Some(class) = find_class(def, &segments) else {
            continue;
        };
        extends_chain(
            def,
            class,
            &path,
            &mut vec![path.clone()],
            &mut acyclic,
            file,
        )?;
        let outer = &path[..path.len() - 1];
        for ext in &class.extends {
            if let Some((_, base)) = lookup_class(def, outer, &ext.comp.to_string()) {
                todo.push(base);
            }
        }
        for comp in class.components.values() {
            if let Some((_, class)) = lookup_class(def, &path, &comp.type_name.to_string()) {
                todo.push(class);
            }
        }
    }
    Ok(())
}

/// Follows the `extends` clauses of `class` (at `path`) depth first;
/// `stack` holds the classes on the way, `path` last; `acyclic` the
/// classes whose bases are known to hold no cycle (each is followed once).
fn extends_chain(
    def: &StoredDefinition,
    class: &ClassDefinition,
    path: &[String],
    stack: &mut Vec<Vec<String>>,
    acyclic: &mut HashSet<Vec<String>>,
    file: &str,
) -> Result<(), ExportError> {
    let outer = &path[..path.len() - 1];
    for ext in &class.extends {
        let Some((base, base_path)) = lookup_class(def, outer, &ext.comp.to_string()) else {
            continue;
        };
        if acyclic.contains(&base_path) {
            continue;
        }
        let at = SourceRef::new(file, ext.location.start_line);
        if let Some(first) = stack.iter().position(|p| *p == base_path) {
            let what = if first + 1 == stack.len() {
                format!("class `{}` extends itself", base_path.join("."))
            } else {
                let cycle: Vec<String> = stack[first..]
                    .iter()
                    .chain([&base_path])
                    .map(|p| format!("`{}`", p.join(".")))
                    .collect();
                format!("cyclic inheritance: {}", cycle.join(" extends "))
            };
            return Err(ExportError::Unsupported { at, what });
        }
        if stack.len() > 64 {
            return Err(ExportError::Unsupported {
                at,
                what: "more than 64 levels of `extends`".to_string(),
            });
        }
        stack.push(base_path.clone());
        extends_chain(def, base, &base_path, stack, acyclic, file)?;
        stack.pop();
    }
    acyclic.insert(path.to_vec());
    Ok(())
}

/// A member declared in `class` or inherited through `extends`.
pub(crate) fn find_member<'a>(
    def: &'a StoredDefinition,
    class: &'a ClassDefinition,
    class_path: &[String],
    member: &str,
) -> Option<&'a Component> {
    find_member_at(def, class, class_path, member, 0)
}

fn find_member_at<'a>(
    def: &'a StoredDefinition,
    class: &'a ClassDefinition,
    class_path: &[String],
    member: &str,
    depth: usize,
) -> Option<&'a Component> {
    if let Some(comp) = class.components.get(member) {
        return Some(comp);
    }
    if depth > 32 {
        return None;
    }
    let scope = &class_path[..class_path.len().saturating_sub(1)];
    class.extends.iter().find_map(|ext| {
        let (base, base_path) = lookup_class(def, scope, &ext.comp.to_string())?;
        find_member_at(def, base, &base_path, member, depth + 1)
    })
}

struct Walker<'a> {
    def: &'a StoredDefinition,
    source: &'a str,
    file: &'a str,
    expected: Vec<ExpectedModifier>,
    active: HashSet<Vec<String>>,
}

impl<'a> Walker<'a> {
    fn at(&self, line: u32) -> SourceRef {
        SourceRef::new(self.file, line)
    }

    fn walk_class(
        &mut self,
        class: &'a ClassDefinition,
        path: Vec<String>,
        prefix: &str,
    ) -> Result<(), ExportError> {
        if !self.active.insert(path.clone()) {
            return Err(ExportError::Unsupported {
                at: self.at(class.name.location.start_line),
                what: format!("recursive class `{}` (it contains itself)", path.join(".")),
            });
        }
        for ext in &class.extends {
            if !ext.modifications.is_empty() {
                return Err(ExportError::Unsupported {
                    at: self.at(ext.location.start_line),
                    what: format!(
                        "modifiers on `extends {}(...)` are dropped by the rumoca 0.7.28 front end: \
                         set the values in the base class or on the component instead",
                        ext.comp
                    ),
                });
            }
        }
        if !prefix.is_empty() {
            self.check_component_equations(class, &path)?;
        }
        let outer_scope = path[..path.len() - 1].to_vec();
        for comp in class.components.values() {
            self.check_component(comp, &path, prefix)?;
        }
        // Members inherited through `extends` are instantiated too.
        for ext in &class.extends {
            if let Some((base, base_path)) =
                lookup_class(self.def, &outer_scope, &ext.comp.to_string())
            {
                if base_path != path {
                    self.walk_class(base, base_path, prefix)?;
                }
            }
        }
        self.active.remove(&path);
        Ok(())
    }

    /// `for` equations and `sum` are expanded in the exported class only;
    /// rumoca would mis-flatten them inside a component class.
    fn check_component_equations(
        &self,
        class: &ClassDefinition,
        path: &[String],
    ) -> Result<(), ExportError> {
        fn has_sum(e: &Expression) -> bool {
            match e {
                Expression::FunctionCall { comp, args } => {
                    comp.to_string() == "sum" || args.iter().any(has_sum)
                }
                Expression::Unary { rhs, .. } => has_sum(rhs),
                Expression::Binary { lhs, rhs, .. } => has_sum(lhs) || has_sum(rhs),
                Expression::If {
                    branches,
                    else_branch,
                } => branches.iter().any(|(c, x)| has_sum(c) || has_sum(x)) || has_sum(else_branch),
                Expression::Parenthesized { inner } => has_sum(inner),
                _ => false,
            }
        }
        fn find(eqs: &[Equation]) -> Option<(&Equation, &'static str)> {
            eqs.iter().find_map(|eq| match eq {
                Equation::For { .. } => Some((eq, "for-equations")),
                Equation::Simple { lhs, rhs } if has_sum(lhs) || has_sum(rhs) => {
                    Some((eq, "`sum`"))
                }
                Equation::When(blocks) => blocks.iter().find_map(|b| {
                    if has_sum(&b.cond) {
                        Some((eq, "`sum`"))
                    } else {
                        find(&b.eqs)
                    }
                }),
                _ => None,
            })
        }
        for eqs in [&class.equations, &class.initial_equations] {
            if let Some((eq, what)) = find(eqs) {
                return Err(ExportError::Unsupported {
                    at: self.at(eq.get_location().map(|l| l.start_line).unwrap_or(0)),
                    what: format!(
                        "{what} inside the component class `{}` are not supported: the exporter \
                         expands them only in the exported class",
                        path.join(".")
                    ),
                });
            }
        }
        Ok(())
    }

    fn check_component(
        &mut self,
        comp: &'a Component,
        scope: &[String],
        prefix: &str,
    ) -> Result<(), ExportError> {
        let type_name = comp.type_name.to_string();
        let line = comp.location.start_line;
        let is_builtin = BUILTIN_TYPES.contains(&type_name.as_str());
        if !comp.shape.is_empty() || !comp.shape_expr.is_empty() {
            let dims = if comp.shape_expr.is_empty() {
                comp.shape
                    .iter()
                    .map(|d| d.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            } else {
                comp.shape_expr
                    .iter()
                    .map(|s| s.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            let what = if is_builtin {
                format!(
                    "array variables (`{type_name} {}[{dims}]`) are not supported by this exporter: \
                     declare scalar variables",
                    comp.name
                )
            } else {
                format!(
                    "arrays of components (`{type_name} {name}[{dims}]`) inside the component class \
                     `{}` are not supported: the exporter expands arrays of components only in the \
                     exported class (rumoca 0.7.28 flattens them wrongly)",
                    scope.join("."),
                    name = comp.name
                )
            };
            return Err(ExportError::Unsupported {
                at: self.at(line),
                what,
            });
        }
        check_modifier_syntax(self.source, self.file, comp)?;
        if is_builtin {
            return Ok(());
        }
        let Some((class, class_path)) = lookup_class(self.def, scope, &type_name) else {
            // Not a class of this file: rumoca reports it (or it is a type we reject later).
            return Ok(());
        };
        if !matches!(
            class.class_type,
            rumoca::ir::ast::ClassType::Model
                | rumoca::ir::ast::ClassType::Block
                | rumoca::ir::ast::ClassType::Class
        ) {
            return Ok(());
        }
        let instance = format!("{prefix}{}", comp.name);
        for (member_name, value) in &comp.modifications {
            let Some(member) = find_member(self.def, class, &class_path, member_name) else {
                return Err(ExportError::Unsupported {
                    at: self.at(line),
                    what: format!(
                        "modifier `{member_name}` of component `{}`: `{type_name}` has no member `{member_name}`",
                        comp.name
                    ),
                });
            };
            let is_parameter = matches!(
                member.variability,
                rumoca::ir::ast::Variability::Parameter(_)
                    | rumoca::ir::ast::Variability::Constant(_)
            );
            if matches!(member.causality, rumoca::ir::ast::Causality::Input(_)) && !is_parameter {
                return Err(ExportError::Unsupported {
                    at: self.at(line),
                    what: format!(
                        "binding modifier on the input `{member_name}` of component `{name}` \
                         (`{type_name} {name}({member_name} = {value})`) is dropped by the rumoca 0.7.28 \
                         front end: remove it and write the connection as an equation \
                         `{name}.{member_name} = {value};`",
                        name = comp.name
                    ),
                });
            }
            if !is_parameter {
                return Err(ExportError::Unsupported {
                    at: self.at(line),
                    what: format!(
                        "binding modifier on the variable `{member_name}` of component `{name}` \
                         (`{name}({member_name} = {value})`) is not handled correctly by the rumoca \
                         0.7.28 front end: only parameters may be modified; write an equation instead",
                        name = comp.name
                    ),
                });
            }
            let Some(lit) = literal(value) else {
                return Err(ExportError::Unsupported {
                    at: self.at(line),
                    what: format!(
                        "the parameter modifier `{member_name} = {value}` on component `{}` is not a \
                         literal: rumoca 0.7.28 substitutes the current value when flattening, so \
                         `{instance}.{member_name}` would no longer follow `{value}` when it is changed; \
                         write a number (or `true`/`false`)",
                        comp.name
                    ),
                });
            };
            self.expected.push(ExpectedModifier {
                flat_name: format!("{instance}.{member_name}"),
                value: lit,
                source: self.at(line),
                text: format!("{member_name} = {value}"),
            });
        }
        self.walk_class(class, class_path, &format!("{instance}."))
    }
}

/// Finds the modifier list after the component name in the source text and
/// rejects what rumoca drops without a trace: nested modifiers such as
/// `theta(start = 1)` on a component of class type and dotted targets.
pub(crate) fn check_modifier_syntax(
    source: &str,
    file: &str,
    comp: &Component,
) -> Result<(), ExportError> {
    let Some(args) = modifier_arguments(source, comp) else {
        return Ok(());
    };
    let is_builtin = BUILTIN_TYPES.contains(&comp.type_name.to_string().as_str());
    for arg in args {
        let mut rest = arg.trim();
        for keyword in ["each", "final", "redeclare", "replaceable"] {
            if let Some(r) = rest.strip_prefix(keyword) {
                if r.starts_with(char::is_whitespace) {
                    rest = r.trim_start();
                }
            }
        }
        let ident_len = rest
            .find(|c: char| !(c.is_alphanumeric() || c == '_' || c == '.'))
            .unwrap_or(rest.len());
        let (ident, after) = rest.split_at(ident_len);
        let after = after.trim_start();
        if ident.is_empty() {
            continue;
        }
        if after.starts_with('(') && !is_builtin {
            return Err(ExportError::Unsupported {
                at: SourceRef::new(file, comp.location.start_line),
                what: format!(
                    "nested modifier `{}` on component `{}` is dropped by the rumoca 0.7.28 front \
                     end: modify a parameter of `{}` instead (e.g. a `..._start` parameter)",
                    arg.trim(),
                    comp.name,
                    comp.type_name
                ),
            });
        }
        if ident.contains('.') {
            return Err(ExportError::Unsupported {
                at: SourceRef::new(file, comp.location.start_line),
                what: format!(
                    "modifier `{}` on a member of a nested component of `{}` is not supported: \
                     pass the value down through parameters",
                    arg.trim(),
                    comp.name
                ),
            });
        }
    }
    Ok(())
}

/// The top-level comma-separated arguments of the modifier list `( ... )` that
/// follows the component name (and its array subscripts, if any) in the
/// source, or `None` if there is none or the name token cannot be located.
pub(crate) fn modifier_arguments(source: &str, comp: &Component) -> Option<Vec<String>> {
    let loc = &comp.name_token.location;
    let (start, end) = (loc.start as usize, loc.end as usize);
    if source.get(start..end)? != comp.name {
        return None;
    }
    let rest = &source[end..];
    let mut chars = rest.char_indices().peekable();
    // Skip whitespace and array subscripts.
    let mut bracket = 0usize;
    let open = loop {
        let (i, c) = chars.next()?;
        match c {
            '[' => bracket += 1,
            ']' => bracket = bracket.saturating_sub(1),
            c if bracket > 0 || c.is_whitespace() => {}
            '(' => break i,
            _ => return None,
        }
    };
    let mut depth = 0usize;
    let mut in_string = false;
    let mut escaped = false;
    let mut args = Vec::new();
    let mut current = String::new();
    for c in rest[open..].chars() {
        if in_string {
            current.push(c);
            if escaped {
                escaped = false;
            } else if c == '\\' {
                escaped = true;
            } else if c == '"' {
                in_string = false;
            }
            continue;
        }
        match c {
            '"' => {
                in_string = true;
                current.push(c);
            }
            '(' | '{' | '[' => {
                depth += 1;
                if depth > 1 {
                    current.push(c);
                }
            }
            ')' | '}' | ']' => {
                depth = depth.saturating_sub(1);
                if depth == 0 {
                    args.push(std::mem::take(&mut current));
                    return Some(args);
                }
                current.push(c);
            }
            ',' if depth == 1 => args.push(std::mem::take(&mut current)),
            c => current.push(c),
        }
    }
    None
}

/// A number or Boolean literal, possibly negated.
pub(crate) fn literal(expr: &Expression) -> Option<Literal> {
    match expr {
        Expression::Terminal {
            terminal_type,
            token,
        } => match terminal_type {
            TerminalType::UnsignedReal | TerminalType::UnsignedInteger => {
                token.text.parse().ok().map(Literal::Number)
            }
            TerminalType::Bool => match token.text.as_str() {
                "true" => Some(Literal::Boolean(true)),
                "false" => Some(Literal::Boolean(false)),
                _ => None,
            },
            _ => None,
        },
        Expression::Unary {
            op: rumoca::ir::ast::OpUnary::Minus(_),
            rhs,
        } => match literal(rhs)? {
            Literal::Number(x) => Some(Literal::Number(-x)),
            Literal::Boolean(_) => None,
        },
        Expression::Parenthesized { inner } => literal(inner),
        _ => None,
    }
}

/// Walks the instance tree of `class_path` and returns the literal parameter
/// modifiers to verify after flattening.
pub(crate) fn check(
    def: &StoredDefinition,
    class_path: &[&str],
    source: &str,
    file: &str,
) -> Result<Vec<ExpectedModifier>, ExportError> {
    let class = find_class(def, class_path).ok_or_else(|| ExportError::ClassNotFound {
        class: class_path.join("."),
        file: file.to_string(),
        available: model_names(def),
    })?;
    let mut walker = Walker {
        def,
        source,
        file,
        expected: Vec::new(),
        active: HashSet::new(),
    };
    walker.walk_class(
        class,
        class_path.iter().map(|s| s.to_string()).collect(),
        "",
    )?;
    Ok(walker.expected)
}

/// Confirms that every literal parameter modifier found in the source has the
/// same value on the flattened parameter.
pub(crate) fn verify_modifiers(
    expected: &[ExpectedModifier],
    flat: &ClassDefinition,
) -> Result<(), ExportError> {
    for e in expected {
        let found = flat
            .components
            .get(&e.flat_name)
            .and_then(|c| literal(&c.start));
        if found != Some(e.value) {
            return Err(ExportError::Unsupported {
                at: e.source.clone(),
                what: format!(
                    "the modifier `{}` did not survive flattening by rumoca 0.7.28 (`{}` came out as {}); \
                     refusing to build a wrong FMU",
                    e.text,
                    e.flat_name,
                    flat.components
                        .get(&e.flat_name)
                        .map(|c| format!("`{}`", c.start))
                        .unwrap_or_else(|| "missing".to_string())
                ),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modifier_arguments_are_split_at_top_level_commas_only() {
        let src = "model M\n  Child c(a = f(1, 2), s = \"x, (y\", b(start = {1, 2}));\nend M;\n";
        let def = rumoca::parse_source(
            "model Child\n  parameter Real a = 1;\nend Child;\nmodel M\n  Child c(a = 2);\nend M;\n",
            "t.mo",
        )
        .unwrap();
        let mut comp = def.class_list["M"].components["c"].clone();
        // Point the name token at `c` in `src`.
        let at = src.find("c(").unwrap() as u32;
        comp.name_token.location.start = at;
        comp.name_token.location.end = at + 1;
        let args = modifier_arguments(src, &comp).unwrap();
        let args: Vec<&str> = args.iter().map(|s| s.trim()).collect();
        assert_eq!(
            args,
            vec!["a = f(1, 2)", "s = \"x, (y\"", "b(start = {1, 2})"]
        );
    }

    #[test]
    fn literal_reads_negated_numbers_and_booleans() {
        let def = rumoca::parse_source(
            "model M\n  parameter Real a = -2.5;\n  parameter Boolean b = true;\nend M;\n",
            "t.mo",
        )
        .unwrap();
        let m = &def.class_list["M"];
        assert_eq!(
            literal(&m.components["a"].start),
            Some(Literal::Number(-2.5))
        );
        assert_eq!(
            literal(&m.components["b"].start),
            Some(Literal::Boolean(true))
        );
    }

    #[test]
    fn a_modifier_lost_in_flattening_is_reported() {
        let def =
            rumoca::parse_source("model M\n  parameter Real C = 2.0;\nend M;\n", "t.mo").unwrap();
        let mut flat = def.class_list["M"].clone();
        let c = flat.components.shift_remove("C").unwrap();
        flat.components.insert("tcl7.C".to_string(), c);
        let expected = |value| ExpectedModifier {
            flat_name: "tcl7.C".to_string(),
            value: Literal::Number(value),
            source: SourceRef::new("TCLGrid.mo", 52),
            text: format!("C = {value}"),
        };
        assert!(verify_modifiers(&[expected(2.0)], &flat).is_ok());
        let err = verify_modifiers(&[expected(3.3714)], &flat)
            .unwrap_err()
            .to_string();
        assert!(err.contains("TCLGrid.mo:52:"), "{err}");
        assert!(
            err.contains("`C = 3.3714` did not survive flattening"),
            "{err}"
        );
    }
}
