//! Structural checks and causalisation: one equation per unknown, algebraic
//! equations matched to the variable they define and sorted so that every
//! assignment only reads what is already known.
//!
//! Matching is a bipartite matching (augmenting paths) between algebraic
//! equations and the unknowns that stand alone on one of their sides; the
//! order is then a Tarjan strongly-connected-components pass, whose
//! non-trivial components are algebraic loops (reported, never solved).

use std::collections::{BTreeMap, BTreeSet, HashMap};

use fmu_codegen::ir::{Assignment, Derivative, Expr, VarId, VarKind, When};

use crate::error::{ExportError, SourceRef};
use crate::lower::{algebraic_reads, names, Lowered};

/// The causalised pieces of the IR model.
#[derive(Debug)]
pub(crate) struct Causal {
    pub assignments: Vec<Assignment>,
    pub derivatives: Vec<Derivative>,
    pub whens: Vec<When>,
}

fn count(lowered: &Lowered, kind: VarKind) -> usize {
    lowered.variables.iter().filter(|v| v.kind == kind).count()
}

pub(crate) fn causalise(lowered: Lowered, file: &str) -> Result<Causal, ExportError> {
    let vars = &lowered.variables;
    let n_states = count(&lowered, VarKind::State);
    let n_alg = count(&lowered, VarKind::Algebraic);
    let n_disc = count(&lowered, VarKind::Discrete);
    let unknowns = n_states + n_alg + n_disc;
    let when_equations: usize = lowered
        .whens
        .iter()
        .map(|w| {
            w.branches
                .iter()
                .flat_map(|b| b.assignments.iter().map(|a| a.target))
                .collect::<BTreeSet<_>>()
                .len()
        })
        .sum();
    let equations = lowered.derivatives.len() + lowered.algebraic.len() + when_equations;
    let over = |line: u32, detail: Option<String>| ExportError::OverDetermined {
        at: SourceRef::new(file, line),
        equations,
        unknowns,
        detail,
    };

    // States: exactly one derivative equation each.
    let mut derivative_of: BTreeMap<VarId, usize> = BTreeMap::new();
    for (i, d) in lowered.derivatives.iter().enumerate() {
        if let Some(&first) = derivative_of.get(&d.state) {
            return Err(over(
                d.line,
                Some(format!(
                    "second equation for der({}); the first is at line {}",
                    vars[d.state.0].name, lowered.derivatives[first].line
                )),
            ));
        }
        if vars[d.state.0].kind != VarKind::State {
            return Err(ExportError::Unsupported {
                at: SourceRef::new(file, d.line),
                what: format!("`der({})` of a non-state variable", vars[d.state.0].name),
            });
        }
        derivative_of.insert(d.state, i);
    }

    // Discrete variables: assigned in exactly one when-equation (possibly in
    // several of its branches, at most once per branch).
    let mut when_of: HashMap<VarId, usize> = HashMap::new();
    for (w_index, w) in lowered.whens.iter().enumerate() {
        for branch in &w.branches {
            let mut seen = BTreeSet::new();
            for a in &branch.assignments {
                if !seen.insert(a.target) {
                    return Err(over(
                        w.line,
                        Some(format!(
                            "`{}` is assigned twice in one branch of the when-equation",
                            vars[a.target.0].name
                        )),
                    ));
                }
                if let Some(&other) = when_of.get(&a.target) {
                    if other != w_index {
                        return Err(over(
                            w.line,
                            Some(format!(
                                "`{}` is assigned in two when-equations (lines {}, {})",
                                vars[a.target.0].name, lowered.whens[other].line, w.line
                            )),
                        ));
                    }
                }
                when_of.insert(a.target, w_index);
            }
        }
    }

    // Algebraic equations: matching.
    let eqs = &lowered.algebraic;
    let mut var_match: HashMap<VarId, usize> = HashMap::new();
    let mut eq_match: Vec<Option<VarId>> = vec![None; eqs.len()];
    fn augment(
        e: usize,
        eqs: &[crate::lower::AlgebraicEquation],
        visited: &mut [bool],
        var_match: &mut HashMap<VarId, usize>,
        eq_match: &mut [Option<VarId>],
    ) -> bool {
        for &v in &eqs[e].candidates {
            let free = match var_match.get(&v) {
                None => true,
                Some(&other) => {
                    if visited[other] {
                        false
                    } else {
                        visited[other] = true;
                        augment(other, eqs, visited, var_match, eq_match)
                    }
                }
            };
            if free {
                var_match.insert(v, e);
                eq_match[e] = Some(v);
                return true;
            }
        }
        false
    }
    for e in 0..eqs.len() {
        let mut visited = vec![false; eqs.len()];
        visited[e] = true;
        augment(e, eqs, &mut visited, &mut var_match, &mut eq_match);
    }
    let unmatched_eq = eq_match.iter().position(Option::is_none);
    let unmatched_var = vars
        .iter()
        .enumerate()
        .find(|(i, v)| v.kind == VarKind::Algebraic && !var_match.contains_key(&VarId(*i)))
        .map(|(i, _)| VarId(i));
    let under = |v: VarId| ExportError::UnderDetermined {
        at: SourceRef::new(file, lowered.lines[v.0]),
        variable: vars[v.0].name.clone(),
    };
    if eqs.len() > n_alg {
        let e = unmatched_eq.unwrap_or(eqs.len() - 1);
        let detail = if eqs[e].candidates.is_empty() {
            Some(format!("`{}` defines no unknown", eqs[e].text))
        } else {
            None
        };
        return Err(over(eqs[e].line, detail));
    }
    if eqs.len() < n_alg {
        if let Some(v) = unmatched_var {
            return Err(under(v));
        }
    }
    if let Some(e) = unmatched_eq {
        let eq = &eqs[e];
        let reads_unknown = !algebraic_reads(vars, &eq.lhs).is_empty()
            || !algebraic_reads(vars, &eq.rhs).is_empty();
        if eq.candidates.is_empty() && reads_unknown {
            return Err(ExportError::NotCausalisable {
                at: SourceRef::new(file, eq.line),
                equation: eq.text.clone(),
                reason:
                    "neither side is a single unknown variable and the exporter does not solve \
                         equations symbolically; write it as `v = expression`"
                        .to_string(),
            });
        }
        if let Some(v) = unmatched_var {
            return Err(under(v));
        }
        return Err(over(
            eq.line,
            Some(format!("`{}` defines no unknown", eq.text)),
        ));
    }

    // Explicit assignments, then topological order (Tarjan).
    let solved: Vec<(VarId, Expr)> = eqs
        .iter()
        .zip(&eq_match)
        .map(|(eq, v)| {
            let v = v.expect("all equations matched");
            let value = if eq.lhs == Expr::Var(v) {
                eq.rhs.clone()
            } else {
                eq.lhs.clone()
            };
            (v, value)
        })
        .collect();
    let index_of: HashMap<VarId, usize> = solved
        .iter()
        .enumerate()
        .map(|(i, (v, _))| (*v, i))
        .collect();
    let deps: Vec<Vec<usize>> = solved
        .iter()
        .map(|(_, value)| {
            let mut d: Vec<usize> = algebraic_reads(vars, value)
                .into_iter()
                .map(|v| index_of[&v])
                .collect();
            d.sort_unstable();
            d
        })
        .collect();
    let order = tarjan(&deps);
    let mut assignments = Vec::with_capacity(solved.len());
    for scc in order {
        let is_loop = scc.len() > 1 || deps[scc[0]].contains(&scc[0]);
        if is_loop {
            let mut members = scc.clone();
            members.sort_unstable_by_key(|&i| solved[i].0);
            let mut lines: Vec<u32> = members.iter().map(|&i| eqs[i].line).collect();
            lines.sort_unstable();
            lines.dedup();
            return Err(ExportError::AlgebraicLoop {
                file: file.to_string(),
                variables: names(vars, members.iter().map(|&i| solved[i].0)),
                lines,
            });
        }
        let (target, value) = solved[scc[0]].clone();
        assignments.push(Assignment { target, value });
    }

    let derivatives = derivative_of
        .iter()
        .map(|(&state, &i)| Derivative {
            state,
            value: lowered.derivatives[i].value.clone(),
        })
        .collect();
    let whens = lowered
        .whens
        .into_iter()
        .map(|w| When {
            branches: w.branches,
        })
        .collect();
    Ok(Causal {
        assignments,
        derivatives,
        whens,
    })
}

/// Tarjan's strongly connected components of the graph `i -> deps[i]`. The
/// components come out dependencies first, i.e. in evaluation order; nodes
/// are visited in index order, so the result is deterministic.
fn tarjan(deps: &[Vec<usize>]) -> Vec<Vec<usize>> {
    struct State<'a> {
        deps: &'a [Vec<usize>],
        index: Vec<Option<usize>>,
        low: Vec<usize>,
        on_stack: Vec<bool>,
        stack: Vec<usize>,
        next: usize,
        out: Vec<Vec<usize>>,
    }
    fn visit(s: &mut State, v: usize) {
        s.index[v] = Some(s.next);
        s.low[v] = s.next;
        s.next += 1;
        s.stack.push(v);
        s.on_stack[v] = true;
        for k in 0..s.deps[v].len() {
            let w = s.deps[v][k];
            match s.index[w] {
                None => {
                    visit(s, w);
                    s.low[v] = s.low[v].min(s.low[w]);
                }
                Some(iw) if s.on_stack[w] => s.low[v] = s.low[v].min(iw),
                Some(_) => {}
            }
        }
        if Some(s.low[v]) == s.index[v] {
            let mut scc = Vec::new();
            loop {
                let w = s.stack.pop().expect("tarjan stack");
                s.on_stack[w] = false;
                scc.push(w);
                if w == v {
                    break;
                }
            }
            s.out.push(scc);
        }
    }
    let n = deps.len();
    let mut s = State {
        deps,
        index: vec![None; n],
        low: vec![0; n],
        on_stack: vec![false; n],
        stack: Vec::new(),
        next: 0,
        out: Vec::new(),
    };
    for v in 0..n {
        if s.index[v].is_none() {
            visit(&mut s, v);
        }
    }
    s.out
}

#[cfg(test)]
mod tests {
    use super::tarjan;

    #[test]
    fn tarjan_orders_dependencies_first_and_groups_cycles() {
        // 0 reads 1, 1 reads 2, 3 <-> 4
        let deps = vec![vec![1], vec![2], vec![], vec![4], vec![3]];
        let out = tarjan(&deps);
        assert_eq!(out[0], vec![2]);
        assert_eq!(out[1], vec![1]);
        assert_eq!(out[2], vec![0]);
        let mut cycle = out[3].clone();
        cycle.sort();
        assert_eq!(cycle, vec![3, 4]);
    }
}
