//! Variables by name: exact lookup, glob patterns expanded in declaration
//! order, and "did you mean" hints for unknown names.

use std::collections::HashMap;

use crate::{SimError, VarId, Variable};

/// A model's variables in declaration order, with a name index.
#[derive(Debug, Clone, Default)]
pub struct VariableTable {
    vars: Vec<Variable>,
    by_name: HashMap<String, VarId>,
    /// Extra names for the same variables (e.g. `tcl7.u` for `tcl[7].u`).
    aliases: HashMap<String, VarId>,
}

impl VariableTable {
    /// A table of `vars`; a repeated name keeps its first declaration.
    pub fn new(vars: Vec<Variable>) -> Self {
        let mut by_name = HashMap::with_capacity(vars.len());
        for (i, v) in vars.iter().enumerate() {
            by_name.entry(v.name.clone()).or_insert(VarId(i as u32));
        }
        VariableTable {
            vars,
            by_name,
            aliases: HashMap::new(),
        }
    }

    /// Accept `alias` as another name of `id` (never shadows a real name).
    pub fn add_alias(&mut self, alias: String, id: VarId) {
        if !self.by_name.contains_key(&alias) {
            self.aliases.insert(alias, id);
        }
    }

    pub fn len(&self) -> usize {
        self.vars.len()
    }
    pub fn is_empty(&self) -> bool {
        self.vars.is_empty()
    }
    pub fn iter(&self) -> impl Iterator<Item = (VarId, &Variable)> {
        self.vars
            .iter()
            .enumerate()
            .map(|(i, v)| (VarId(i as u32), v))
    }
    pub fn get(&self, id: VarId) -> &Variable {
        &self.vars[id.index()]
    }
    pub fn name(&self, id: VarId) -> &str {
        &self.vars[id.index()].name
    }

    /// The variable called `name` (or an alias of it).
    pub fn find(&self, name: &str) -> Option<VarId> {
        self.by_name
            .get(name)
            .or_else(|| self.aliases.get(name))
            .copied()
    }

    /// Like [`Self::find`], with an error suggesting the nearest names.
    pub fn lookup(&self, name: &str) -> Result<VarId, SimError> {
        self.find(name).ok_or_else(|| SimError::UnknownVariable {
            name: name.to_string(),
            hint: self.hint(name),
        })
    }

    /// " (did you mean `x`?)" for an unknown name, or "".
    pub fn hint(&self, name: &str) -> String {
        did_you_mean::hint(name, self.vars.iter().map(|v| v.name.as_str()))
    }

    /// Every variable a name or a glob pattern (`*` any run of characters,
    /// `?` one character; `[` and `]` are literal, so `tcl[*].u` and `tcl*.u`
    /// both work) denotes, in declaration order. An exact name (or alias)
    /// wins over pattern matching. Empty if nothing matches.
    pub fn expand(&self, pattern: &str) -> Vec<VarId> {
        if let Some(id) = self.find(pattern) {
            return vec![id];
        }
        if !pattern.contains(['*', '?']) {
            return Vec::new();
        }
        let mut ids: Vec<VarId> = self
            .iter()
            .filter(|(_, v)| glob_match(pattern, &v.name))
            .map(|(id, _)| id)
            .collect();
        if ids.is_empty() {
            // Patterns over aliases (`tcl*.u` on `tcl[7].u` names matches
            // directly; this covers the reverse case).
            let mut via_alias: Vec<VarId> = self
                .aliases
                .iter()
                .filter(|(a, _)| glob_match(pattern, a))
                .map(|(_, &id)| id)
                .collect();
            via_alias.sort();
            via_alias.dedup();
            ids = via_alias;
        }
        ids
    }

    /// [`Self::expand`] with an error (and hint) when nothing matches.
    pub fn expand_or_err(&self, pattern: &str) -> Result<Vec<VarId>, SimError> {
        let ids = self.expand(pattern);
        if ids.is_empty() {
            return Err(SimError::UnknownVariable {
                name: pattern.to_string(),
                hint: self.hint(pattern),
            });
        }
        Ok(ids)
    }
}

/// Whether `text` matches `pattern` (`*`: any run, `?`: one character).
pub fn glob_match(pattern: &str, text: &str) -> bool {
    let p: Vec<char> = pattern.chars().collect();
    let t: Vec<char> = text.chars().collect();
    // Iterative matcher with backtracking to the last star.
    let (mut i, mut j) = (0usize, 0usize);
    let mut star: Option<(usize, usize)> = None;
    while j < t.len() {
        if i < p.len() && (p[i] == '?' || p[i] == t[j]) {
            i += 1;
            j += 1;
        } else if i < p.len() && p[i] == '*' {
            star = Some((i, j));
            i += 1;
        } else if let Some((si, sj)) = star {
            i = si + 1;
            j = sj + 1;
            star = Some((si, sj + 1));
        } else {
            return false;
        }
    }
    while i < p.len() && p[i] == '*' {
        i += 1;
    }
    i == p.len()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Causality, VarType, Variability};

    fn table(names: &[&str]) -> VariableTable {
        VariableTable::new(
            names
                .iter()
                .map(|n| Variable {
                    name: n.to_string(),
                    causality: Causality::Parameter,
                    variability: Variability::Fixed,
                    var_type: VarType::Real,
                    start: None,
                    description: None,
                })
                .collect(),
        )
    }

    #[test]
    fn glob_patterns_expand_in_declaration_order_not_alphabetically() {
        let t = table(&["tcl1.u", "tcl2.u", "tcl10.u", "tcl1.C", "k_in"]);
        let names = |ids: Vec<VarId>| {
            ids.iter()
                .map(|&i| t.name(i).to_string())
                .collect::<Vec<_>>()
        };
        assert_eq!(names(t.expand("tcl*.u")), ["tcl1.u", "tcl2.u", "tcl10.u"]);
        assert_eq!(names(t.expand("tcl?.u")), ["tcl1.u", "tcl2.u"]);
        assert_eq!(names(t.expand("k_in")), ["k_in"]);
        assert!(t.expand("tcl3.u").is_empty());
        let arrays = table(&["tcl[1].u", "tcl[2].u", "tcl[10].u"]);
        assert_eq!(arrays.expand("tcl*.u").len(), 3);
        assert_eq!(arrays.expand("tcl[*].u").len(), 3);
        assert_eq!(t.expand("tcl[*].u").len(), 0);
    }

    #[test]
    fn unknown_names_get_a_hint_and_aliases_resolve() {
        let mut t = table(&["tcl[7].u", "P_total"]);
        let e = t.lookup("P_totl").unwrap_err().to_string();
        assert!(e.contains("P_total"), "{e}");
        t.add_alias("tcl7.u".into(), VarId(0));
        assert_eq!(t.lookup("tcl7.u").unwrap(), VarId(0));
        assert_eq!(t.expand("tcl7.*"), vec![VarId(0)]);
    }

    #[test]
    fn glob_matcher_handles_stars_anywhere() {
        assert!(glob_match("*", ""));
        assert!(glob_match("a*b*c", "aXXbYc"));
        assert!(!glob_match("a*b*c", "aXXbY"));
        assert!(glob_match("*.u", "tcl[3].u"));
        assert!(!glob_match("tcl?", "tcl10"));
    }
}
