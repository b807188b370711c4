//! Checks of `<ModelStructure>`: indices in range, dependency lists well
//! formed, and each list holding exactly the variables FMI 2.0 asks for
//! (section 2.2.8).

use std::collections::HashSet;

use super::checks::Checker;
use super::types::*;

impl Checker<'_> {
    /// Indices in range, dependency lists well formed, and each list
    /// holding exactly the variables the standard asks for.
    pub(super) fn model_structure(&mut self) {
        let md = self.md;
        let n = md.model_variables.len();
        let src = &self.parsed.sources;
        let ms = &md.model_structure;
        let lists: [(&str, &Vec<Unknown>, &Vec<u64>); 3] = [
            ("Outputs", &ms.outputs, &src.outputs),
            ("Derivatives", &ms.derivatives, &src.derivatives),
            (
                "InitialUnknowns",
                &ms.initial_unknowns,
                &src.initial_unknowns,
            ),
        ];
        let mut all_in_range = true;
        for (list, unknowns, offsets) in lists {
            for (k, u) in unknowns.iter().enumerate() {
                let at = offsets.get(k).copied().unwrap_or(src.model_structure);
                let bad = |idx: u32| idx == 0 || idx as usize > n;
                if bad(u.index) {
                    all_in_range = false;
                    self.push(
                        at,
                        format!(
                            "ModelStructure/{list}/Unknown index=\"{}\" is outside 1..={n}",
                            u.index
                        ),
                        true,
                    );
                }
                if let Some(dep) = u.dependencies.iter().flatten().find(|&&d| bad(d)) {
                    self.push(
                        at,
                        format!(
                            "ModelStructure/{list}/Unknown index=\"{}\" has dependency {dep}, \
                             outside 1..={n}",
                            u.index
                        ),
                        true,
                    );
                }
                match (&u.dependencies, &u.dependencies_kind) {
                    (Some(d), Some(k)) if d.len() != k.len() => self.push(
                        at,
                        format!(
                            "ModelStructure/{list}/Unknown index=\"{}\" has {} dependencies but \
                             {} dependenciesKind",
                            u.index,
                            d.len(),
                            k.len()
                        ),
                        true,
                    ),
                    (None, Some(_)) => self.push(
                        at,
                        format!(
                            "ModelStructure/{list}/Unknown index=\"{}\" has dependenciesKind \
                             without dependencies",
                            u.index
                        ),
                        true,
                    ),
                    _ => {}
                }
            }
        }
        if !all_in_range {
            // The set checks below would only repeat the range errors.
            return;
        }
        self.outputs_list();
        self.derivatives_list();
        self.initial_unknowns_list();
    }

    /// Outputs: exactly one entry per variable with causality="output".
    fn outputs_list(&mut self) {
        let md = self.md;
        let src = &self.parsed.sources;
        let mut listed = HashSet::new();
        for (k, u) in md.model_structure.outputs.iter().enumerate() {
            let at = src.outputs.get(k).copied().unwrap_or(src.model_structure);
            let v = &md.model_variables[u.index as usize - 1];
            if !listed.insert(u.index) {
                self.push(
                    at,
                    format!(
                        "ModelStructure/Outputs lists index=\"{}\" ('{}') twice",
                        u.index, v.name
                    ),
                    false,
                );
            } else if v.causality != Causality::Output {
                self.push(
                    at,
                    format!(
                        "ModelStructure/Outputs/Unknown index=\"{}\" points at '{}', whose \
                         causality is \"{}\", not \"output\"",
                        u.index, v.name, v.causality
                    ),
                    false,
                );
            }
        }
        for (i, v) in md.model_variables.iter().enumerate() {
            if v.causality == Causality::Output && !listed.contains(&(i as u32 + 1)) {
                let at = self.var_offset(i);
                self.push(
                    at,
                    format!(
                        "output '{}' (index {}) is missing from ModelStructure/Outputs",
                        v.name,
                        i + 1
                    ),
                    false,
                );
            }
        }
    }

    /// Derivatives: exactly the variables with a `derivative` attribute.
    fn derivatives_list(&mut self) {
        let md = self.md;
        let src = &self.parsed.sources;
        let mut listed = HashSet::new();
        for (k, u) in md.model_structure.derivatives.iter().enumerate() {
            let at = src
                .derivatives
                .get(k)
                .copied()
                .unwrap_or(src.model_structure);
            let v = &md.model_variables[u.index as usize - 1];
            let is_derivative = matches!(
                v.kind,
                VariableKind::Real(RealVariable {
                    derivative: Some(_),
                    ..
                })
            );
            if !listed.insert(u.index) {
                self.push(
                    at,
                    format!(
                        "ModelStructure/Derivatives lists index=\"{}\" ('{}') twice",
                        u.index, v.name
                    ),
                    false,
                );
            } else if !is_derivative {
                let line = self.line_of(self.var_offset(u.index as usize - 1));
                self.push(
                    at,
                    format!(
                        "ModelStructure/Derivatives/Unknown index=\"{}\" points at '{}' (line \
                         {line}), which has no derivative attribute",
                        u.index, v.name
                    ),
                    false,
                );
            }
        }
        for (i, v) in md.model_variables.iter().enumerate() {
            if let VariableKind::Real(RealVariable {
                derivative: Some(_),
                ..
            }) = v.kind
            {
                if !listed.contains(&(i as u32 + 1)) {
                    let at = self.var_offset(i);
                    self.push(
                        at,
                        format!(
                            "'{}' (index {}) is a state derivative (it has a derivative \
                             attribute) but is missing from ModelStructure/Derivatives",
                            v.name,
                            i + 1
                        ),
                        false,
                    );
                }
            }
        }
    }

    /// InitialUnknowns: outputs with initial approx/calculated,
    /// calculated parameters, and states and state derivatives with initial
    /// approx/calculated; ascending, no duplicates (FMI 2.0 section 2.2.8).
    fn initial_unknowns_list(&mut self) {
        let md = self.md;
        let src = &self.parsed.sources;
        let approx_or_calculated =
            |v: &ScalarVariable| matches!(v.initial, Some(Initial::Approx | Initial::Calculated));
        let mut expected: HashSet<u32> = HashSet::new();
        for (i, v) in md.model_variables.iter().enumerate() {
            if (v.causality == Causality::Output && approx_or_calculated(v))
                || v.causality == Causality::CalculatedParameter
            {
                expected.insert(i as u32 + 1);
            }
        }
        for u in &md.model_structure.derivatives {
            let der = &md.model_variables[u.index as usize - 1];
            if approx_or_calculated(der) {
                expected.insert(u.index);
            }
            if let VariableKind::Real(RealVariable {
                derivative: Some(s),
                ..
            }) = der.kind
            {
                if let Some(state) = md.variable_by_index(s) {
                    if approx_or_calculated(state) {
                        expected.insert(s);
                    }
                }
            }
        }
        let list_at = src.initial_unknowns_list.unwrap_or(src.model_structure);
        let mut listed = HashSet::new();
        let mut previous = 0;
        for (k, u) in md.model_structure.initial_unknowns.iter().enumerate() {
            let at = src.initial_unknowns.get(k).copied().unwrap_or(list_at);
            let v = &md.model_variables[u.index as usize - 1];
            if !listed.insert(u.index) {
                self.push(
                    at,
                    format!(
                        "ModelStructure/InitialUnknowns lists index=\"{}\" ('{}') twice",
                        u.index, v.name
                    ),
                    false,
                );
                continue;
            }
            if u.index < previous {
                self.push(
                    at,
                    format!(
                        "ModelStructure/InitialUnknowns is not in ascending index order: \
                         index=\"{}\" comes after index=\"{previous}\"",
                        u.index
                    ),
                    false,
                );
            }
            previous = u.index;
            if !expected.contains(&u.index) {
                self.push(
                    at,
                    format!(
                        "ModelStructure/InitialUnknowns/Unknown index=\"{}\" points at '{}' \
                         (causality=\"{}\", initial=\"{}\"), which is not an initial unknown",
                        u.index,
                        v.name,
                        v.causality,
                        v.initial.map_or("none", Initial::as_str)
                    ),
                    false,
                );
            }
        }
        let mut missing: Vec<u32> = expected.difference(&listed).copied().collect();
        missing.sort_unstable();
        for index in missing {
            let v = &md.model_variables[index as usize - 1];
            let line = self.line_of(self.var_offset(index as usize - 1));
            self.push(
                list_at,
                format!(
                    "ModelStructure/InitialUnknowns is missing '{}' (index {index}, line {line}, \
                     causality=\"{}\", initial=\"{}\")",
                    v.name,
                    v.causality,
                    v.initial.map_or("none", Initial::as_str)
                ),
                false,
            );
        }
    }
}
