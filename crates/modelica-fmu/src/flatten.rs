//! Flattening of the model after array expansion (module `arrays`).
//!
//! rumoca's flattener is quadratic in the number of components (each
//! component's expansion renames references in everything flattened so
//! far): 0.1 s for 200 TCLs, 3.5 s for 2,000, about 90 s for 10,000. So:
//!
//! * **Full** (at most [`FULL_FLATTEN_LIMIT`] array elements in all): rumoca
//!   flattens the expanded model as it is, exactly as it flattens scalar
//!   components written out by hand.
//! * **Replicate** (larger arrays): rumoca flattens a *probe*, the expanded
//!   model with only the first element of every array and without the
//!   exported class's equations (they refer to the other elements). The
//!   exporter then replicates what came from element 1: every flattened
//!   variable `tcl[1].x` becomes `tcl[1].x` ... `tcl[n].x` (each maximal run
//!   of such variables is repeated element by element, where rumoca would
//!   have put it), with element k's literal modifiers as parameter values;
//!   every equation of element 1 (one that refers to `tcl[1].*` and
//!   nothing else) is repeated with `tcl[1]` renamed; the exported class's
//!   expanded equations go first, as rumoca puts them. Bindings of
//!   top-level variables that refer to array elements are taken out of the
//!   probe and put back. Elements differ only in literal parameter values,
//!   so this is what rumoca computes for the full model; the tests check
//!   that both ways give the same IR, variable order included.

use std::collections::{BTreeMap, BTreeSet};

use rumoca::ir::ast::{
    ClassDefinition, ComponentReference, Equation, EquationBlock, Expression, StoredDefinition,
};

use crate::arrays::{element_cref, ComponentArray, Expansion};
use crate::ast_checks;
use crate::consteval::Value;
use crate::error::{ExportError, SourceRef};
use crate::guarded;

/// Up to this many array elements in all, rumoca flattens everything.
pub(crate) const FULL_FLATTEN_LIMIT: usize = 256;

/// How to flatten (tests force one or the other).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(not(test), allow(dead_code))]
pub(crate) enum Strategy {
    Auto,
    Full,
    Replicate,
}

/// The flattened model and rumoca's list of states.
pub(crate) struct Flat {
    pub class: ClassDefinition,
    pub dae_states: BTreeSet<String>,
}

/// Checks the (expanded) AST and flattens `class_path` of `def`.
pub(crate) fn flatten(
    def: &StoredDefinition,
    expansion: &Expansion,
    class_path: &[&str],
    source: &str,
    file: &str,
    strategy: Strategy,
) -> Result<Flat, ExportError> {
    let elements: usize = expansion.arrays.iter().map(|a| a.len).sum();
    let replicate = match strategy {
        Strategy::Full => false,
        Strategy::Replicate => !expansion.arrays.is_empty(),
        Strategy::Auto => elements > FULL_FLATTEN_LIMIT,
    };
    if !replicate {
        return rumoca_flatten(def, class_path, source, file);
    }
    let mut probe = def.clone();
    let saved = make_probe(&mut probe, class_path, &expansion.arrays);
    let mut flat = rumoca_flatten(&probe, class_path, source, file)?;
    // rumoca puts the exported class's own equations first, as written.
    let kept = saved.kept_in_probe.len();
    let leading: Vec<String> = flat
        .class
        .equations
        .iter()
        .take(kept)
        .map(|e| e.to_string())
        .collect();
    let expected: Vec<String> = saved.kept_in_probe.iter().map(|e| e.to_string()).collect();
    if leading != expected {
        return Err(ExportError::Unsupported {
            at: SourceRef::new(file, 0),
            what: "rumoca reordered or rewrote the equations of the exported class while \
                   flattening the probe of its arrays; refusing to build a possibly wrong FMU"
                .to_string(),
        });
    }
    flat.class.equations.drain(..kept);
    replicate_elements(&mut flat, &expansion.arrays, file)?;
    restore(&mut flat.class, saved);
    Ok(flat)
}

fn rumoca_flatten(
    def: &StoredDefinition,
    class_path: &[&str],
    source: &str,
    file: &str,
) -> Result<Flat, ExportError> {
    let class = class_path.join(".");
    let expected = ast_checks::check(def, class_path, source, file)?;
    let compiled = guarded(file, &class, || {
        rumoca::Compiler::new()
            .model(&class)
            .compile_parsed_ref(def, source)
            .map_err(|e| ExportError::Flatten {
                file: file.to_string(),
                class: class.clone(),
                message: crate::error::plain_text(&e.to_string()),
            })
    })?;
    ast_checks::verify_modifiers(&expected, &compiled.expanded_class)?;
    Ok(Flat {
        dae_states: compiled.dae.x.keys().cloned().collect(),
        class: compiled.expanded_class,
    })
}

/// What the probe leaves out, to be put back after flattening.
struct Saved {
    /// The exported class's equations, all of them (those that do not refer
    /// to array elements stay in the probe too, so that rumoca checks them
    /// and counts their states; they come first in its output).
    equations: Vec<Equation>,
    kept_in_probe: Vec<Equation>,
    /// Initial equations of the exported class that refer to elements.
    initial_equations: Vec<Equation>,
    /// Top-level variables whose binding or start refers to array elements:
    /// (name, start, start_is_modification).
    bindings: Vec<(String, Expression, bool)>,
}

/// Reduces the exported class to the first element of every array.
fn make_probe(def: &mut StoredDefinition, class_path: &[&str], arrays: &[ComponentArray]) -> Saved {
    let class = find_class_mut(def, class_path).expect("the expansion found the class");
    let others: BTreeSet<String> = arrays
        .iter()
        .flat_map(|a| (2..=a.len).map(move |k| a.element(k)))
        .collect();
    class.components.retain(|name, _| !others.contains(name));
    let mut bindings = Vec::new();
    for (name, comp) in class.components.iter_mut() {
        if element_of(arrays, name).is_none() && mentions_elements(&comp.start, arrays) {
            bindings.push((
                name.clone(),
                std::mem::take(&mut comp.start),
                comp.start_is_modification,
            ));
        }
    }
    let equations = std::mem::take(&mut class.equations);
    let kept_in_probe: Vec<Equation> = equations
        .iter()
        .filter(|e| !equation_mentions_elements(e, arrays))
        .cloned()
        .collect();
    class.equations = kept_in_probe.clone();
    let (initial_equations, kept): (Vec<Equation>, Vec<Equation>) =
        std::mem::take(&mut class.initial_equations)
            .into_iter()
            .partition(|e| equation_mentions_elements(e, arrays));
    class.initial_equations = kept;
    Saved {
        equations,
        kept_in_probe,
        initial_equations,
        bindings,
    }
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

/// `(array, k, rest)` if `name` is `a[k]` or `a[k].rest` for an array `a`.
fn element_of<'n>(arrays: &[ComponentArray], name: &'n str) -> Option<(usize, usize, &'n str)> {
    let open = name.find('[')?;
    let close = open + name[open..].find(']')?;
    let a = arrays.iter().position(|a| a.name == name[..open])?;
    let k: usize = name[open + 1..close].parse().ok()?;
    let rest = &name[close + 1..];
    (rest.is_empty() || rest.starts_with('.')).then_some((a, k, rest))
}

fn cref_text(c: &ComponentReference) -> String {
    c.parts
        .iter()
        .map(|p| p.ident.text.as_str())
        .collect::<Vec<_>>()
        .join(".")
}

/// Calls `f` on every component reference in `e`.
fn visit_crefs(e: &mut Expression, f: &mut impl FnMut(&mut Expression)) {
    match e {
        Expression::ComponentReference(_) => f(e),
        Expression::Unary { rhs, .. } => visit_crefs(rhs, f),
        Expression::Binary { lhs, rhs, .. } => {
            visit_crefs(lhs, f);
            visit_crefs(rhs, f);
        }
        Expression::FunctionCall { args, .. }
        | Expression::Array { elements: args, .. }
        | Expression::Tuple { elements: args } => args.iter_mut().for_each(|a| visit_crefs(a, f)),
        Expression::If {
            branches,
            else_branch,
        } => {
            for (c, x) in branches {
                visit_crefs(c, f);
                visit_crefs(x, f);
            }
            visit_crefs(else_branch, f);
        }
        Expression::Parenthesized { inner } => visit_crefs(inner, f),
        Expression::Range { start, step, end } => {
            visit_crefs(start, f);
            if let Some(s) = step {
                visit_crefs(s, f);
            }
            visit_crefs(end, f);
        }
        Expression::ArrayComprehension { expr, .. } => visit_crefs(expr, f),
        Expression::Empty | Expression::Terminal { .. } => {}
    }
}

fn visit_equation_crefs(eq: &mut Equation, f: &mut impl FnMut(&mut Expression)) {
    match eq {
        Equation::Simple { lhs, rhs } => {
            visit_crefs(lhs, f);
            visit_crefs(rhs, f);
        }
        Equation::When(blocks)
        | Equation::If {
            cond_blocks: blocks,
            ..
        } => {
            for EquationBlock { cond, eqs } in blocks.iter_mut() {
                visit_crefs(cond, f);
                eqs.iter_mut().for_each(|e| visit_equation_crefs(e, f));
            }
            if let Equation::If {
                else_block: Some(e),
                ..
            } = eq
            {
                e.iter_mut().for_each(|e| visit_equation_crefs(e, f));
            }
        }
        Equation::For { equations, .. } => equations
            .iter_mut()
            .for_each(|e| visit_equation_crefs(e, f)),
        Equation::FunctionCall { args, .. } => args.iter_mut().for_each(|a| visit_crefs(a, f)),
        Equation::Connect { .. } | Equation::Empty => {}
    }
}

fn equation_mentions_elements(eq: &Equation, arrays: &[ComponentArray]) -> bool {
    let mut found = false;
    let mut eq = eq.clone();
    visit_equation_crefs(&mut eq, &mut |x| {
        if let Expression::ComponentReference(c) = x {
            found |= element_of(arrays, &cref_text(c)).is_some();
        }
    });
    found
}

fn mentions_elements(e: &Expression, arrays: &[ComponentArray]) -> bool {
    let mut found = false;
    let mut e = e.clone();
    visit_crefs(&mut e, &mut |x| {
        if let Expression::ComponentReference(c) = x {
            found |= element_of(arrays, &cref_text(c)).is_some();
        }
    });
    found
}

/// Renames references to element 1 of array `a` into element `k`.
fn rename_element(e: &mut Expression, array: &ComponentArray, k: usize) {
    let from = format!("{}.", array.element(1));
    let to = format!("{}.", array.element(k));
    visit_crefs(e, &mut |x| {
        if let Expression::ComponentReference(c) = x {
            let text = cref_text(c);
            if let Some(rest) = text.strip_prefix(&from) {
                let location = c.parts[0].ident.location.clone();
                *x = element_cref(format!("{to}{rest}"), &location);
            }
        }
    });
}

/// The array whose element 1 equation `eq` belongs to: it refers to
/// `a[1].*` variables only. `Ok(None)`: not an element equation.
fn equation_owner(
    eq: &Equation,
    arrays: &[ComponentArray],
    file: &str,
) -> Result<Option<usize>, ExportError> {
    let mut owners = BTreeSet::new();
    let mut others = Vec::new();
    let mut copy = eq.clone();
    visit_equation_crefs(&mut copy, &mut |x| {
        if let Expression::ComponentReference(c) = x {
            let text = cref_text(c);
            match element_of(arrays, &text) {
                Some((a, 1, _)) => {
                    owners.insert(a);
                }
                _ if text == "time" => {}
                _ => others.push(text),
            }
        }
    });
    match (owners.len(), others.is_empty()) {
        (0, _) => Ok(None),
        (1, true) => Ok(owners.into_iter().next()),
        _ => Err(ExportError::Unsupported {
            at: SourceRef::new(file, eq.get_location().map(|l| l.start_line).unwrap_or(0)),
            what: format!(
                "the equation `{eq}` of an array element refers to variables outside the element \
                 ({}); the exporter cannot replicate it for the other elements",
                others.join(", ")
            ),
        }),
    }
}

/// Repeats every maximal run of items of element 1 of one array, element by
/// element; `owner` says which array an item belongs to (if any), `copy`
/// makes element k's version of an item.
fn replicate_runs<T: Clone>(
    items: Vec<T>,
    arrays: &[ComponentArray],
    owner: impl Fn(&T) -> Result<Option<usize>, ExportError>,
    copy: impl Fn(&T, usize, usize) -> T,
) -> Result<Vec<T>, ExportError> {
    let owners: Vec<Option<usize>> = items.iter().map(&owner).collect::<Result<_, _>>()?;
    let mut out = Vec::with_capacity(items.len());
    let mut i = 0;
    while i < items.len() {
        let Some(a) = owners[i] else {
            out.push(items[i].clone());
            i += 1;
            continue;
        };
        let end = (i..items.len())
            .find(|&j| owners[j] != Some(a))
            .unwrap_or(items.len());
        for k in 1..=arrays[a].len {
            for item in &items[i..end] {
                out.push(copy(item, a, k));
            }
        }
        i = end;
    }
    Ok(out)
}

fn replicate_elements(
    flat: &mut Flat,
    arrays: &[ComponentArray],
    file: &str,
) -> Result<(), ExportError> {
    let class = &mut flat.class;
    // Variables.
    let components: Vec<(String, rumoca::ir::ast::Component)> =
        std::mem::take(&mut class.components).into_iter().collect();
    let modifiers: Vec<Vec<BTreeMap<&str, Value>>> = arrays
        .iter()
        .map(|a| {
            a.modifiers
                .iter()
                .map(|m| m.iter().map(|(n, v)| (n.as_str(), *v)).collect())
                .collect()
        })
        .collect();
    let replicated = replicate_runs(
        components,
        arrays,
        |(name, _)| {
            Ok(element_of(arrays, name)
                .filter(|&(_, k, _)| k == 1)
                .map(|(a, _, _)| a))
        },
        |(name, comp), a, k| {
            let (_, _, rest) = element_of(arrays, name).expect("an element variable");
            let new_name = format!("{}{rest}", arrays[a].element(k));
            let mut c = comp.clone();
            c.name = new_name.clone();
            if k > 1 {
                rename_element(&mut c.start, &arrays[a], k);
                for v in c.modifications.values_mut() {
                    rename_element(v, &arrays[a], k);
                }
            }
            if let Some(v) = modifiers[a][k - 1].get(rest.trim_start_matches('.')) {
                let location = match &comp.start {
                    Expression::Terminal { token, .. } => token.location.clone(),
                    _ => comp.location.clone(),
                };
                c.start = crate::arrays::literal_expression(*v, &location);
            }
            (new_name, c)
        },
    )?;
    class.components.extend(replicated);

    // Equations and the initial equations rumoca made of parameter bindings.
    let rename_eq = |eq: &Equation, a: usize, k: usize| {
        let mut e = eq.clone();
        if k > 1 {
            visit_equation_crefs(&mut e, &mut |x| rename_element(x, &arrays[a], k));
        }
        e
    };
    for list in [&mut class.equations, &mut class.initial_equations] {
        let eqs = std::mem::take(list);
        *list = replicate_runs(
            eqs,
            arrays,
            |eq| equation_owner(eq, arrays, file),
            rename_eq,
        )?;
    }

    // rumoca's states, for the cross-check.
    let mut states = BTreeSet::new();
    for s in &flat.dae_states {
        match element_of(arrays, s) {
            Some((a, 1, rest)) => states
                .extend((1..=arrays[a].len).map(|k| format!("{}{rest}", arrays[a].element(k)))),
            _ => {
                states.insert(s.clone());
            }
        }
    }
    flat.dae_states = states;
    Ok(())
}

fn restore(class: &mut ClassDefinition, saved: Saved) {
    let mut equations = saved.equations;
    equations.append(&mut class.equations);
    class.equations = equations;
    let mut initial = saved.initial_equations;
    initial.append(&mut class.initial_equations);
    class.initial_equations = initial;
    for (name, start, is_modification) in saved.bindings {
        if let Some(c) = class.components.get_mut(&name) {
            c.start = start;
            c.start_is_modification = is_modification;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Strategy;
    use crate::StructuralParameters;

    fn feeder(n: i64, strategy: Strategy) -> fmu_codegen::ir::Model {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../modelica/TCLGrid.mo");
        let source = std::fs::read_to_string(path).unwrap();
        let params = StructuralParameters::from([("n".to_string(), n)]);
        crate::load(&source, "TCLGrid.mo", "TCLGrid.Feeder", &params, strategy).unwrap()
    }

    #[test]
    fn replicating_element_one_gives_the_ir_rumoca_gives_for_every_element() {
        for n in [1, 3, 20, 300] {
            let full = feeder(n, Strategy::Full);
            let replicated = feeder(n, Strategy::Replicate);
            assert_eq!(full.variables.len(), replicated.variables.len(), "n = {n}");
            for (a, b) in full.variables.iter().zip(&replicated.variables) {
                assert_eq!(a, b, "n = {n}");
            }
            assert_eq!(full, replicated, "n = {n}");
        }
    }

    #[test]
    fn large_arrays_are_replicated_and_small_ones_flattened_by_rumoca() {
        // Auto gives the same model either way; here only that it loads.
        assert_eq!(
            feeder(300, Strategy::Auto),
            feeder(300, Strategy::Replicate)
        );
        assert_eq!(feeder(20, Strategy::Auto), feeder(20, Strategy::Full));
    }
}
