//! The static checks of a parsed `modelDescription.xml`: what fmpy's
//! `validate_fmu` checks (unique and well-formed names, legal
//! causality/variability/initial combinations, required start values,
//! units, the model structure), plus declared types, index ranges and the
//! kinds of variables the model structure points at, start values within
//! their bounds and the default experiment.
//!
//! Each problem carries the line and column of the element it is about.
//! A problem is *fatal* when the importer cannot work with the description
//! (duplicate names, dangling indices, undefined types, illegal variable
//! definitions): [`super::ModelDescription::parse`] refuses those and
//! reports the others as warnings; [`super::ModelDescription::validate`]
//! returns them all.

use std::cell::Cell;
use std::collections::{HashMap, HashSet};
use std::fmt;

use super::line_column;
use super::names::name_problem;
use super::parser::Parsed;
use super::types::*;

/// One thing wrong with a model description (or, from
/// [`crate::validate_fmu`], with the archive around it).
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub struct Problem {
    /// 1-based line in `modelDescription.xml`; `None` for a problem that is
    /// not about one element (an archive entry, for instance).
    pub line: Option<usize>,
    /// 1-based column (in characters) of the element, with `line`.
    pub column: Option<usize>,
    /// What is wrong, naming the element, attribute or variable.
    pub message: String,
    /// True when the importer refuses to load a description with this
    /// problem; the others are deviations from the standard it can live with.
    pub fatal: bool,
}

impl Problem {
    /// A problem without a position in the XML.
    pub fn unplaced(message: impl Into<String>) -> Problem {
        Problem {
            line: None,
            column: None,
            message: message.into(),
            fatal: false,
        }
    }

    /// A problem at a 1-based line and column.
    pub fn at(line: usize, column: usize, message: impl Into<String>, fatal: bool) -> Problem {
        Problem {
            line: Some(line),
            column: Some(column),
            message: message.into(),
            fatal,
        }
    }
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(line) => write!(f, "line {line}: {}", self.message),
            None => f.write_str(&self.message),
        }
    }
}

/// Runs every check; problems in document order of the checks (not sorted).
pub(crate) fn check(input: &[u8], parsed: &Parsed) -> Vec<Problem> {
    let mut c = Checker {
        input,
        md: &parsed.md,
        parsed,
        problems: Vec::new(),
        line_index: LineIndex::new(input),
    };
    for (offset, message) in &parsed.schema {
        c.push(*offset, message.clone(), false);
    }
    c.variables();
    c.declared_types_and_units();
    c.derivative_attributes();
    c.model_structure();
    c.default_experiment();
    c.document();
    c.problems
}

/// Byte offset -> line, in O(log n) per lookup (the checks may report on
/// thousands of variables), and column, counted on from the previous
/// lookup when it is on the same line and not after this one: problems
/// come in document order, often many at one element, and counting each
/// column from its line's start is quadratic on a one-line document.
struct LineIndex {
    line_starts: Vec<usize>,
    /// The previous lookup: (offset, line, column).
    last: Cell<(usize, usize, usize)>,
}

impl LineIndex {
    fn new(input: &[u8]) -> Self {
        let mut line_starts = vec![0];
        line_starts.extend(
            input
                .iter()
                .enumerate()
                .filter(|(_, &b)| b == b'\n')
                .map(|(i, _)| i + 1),
        );
        LineIndex {
            line_starts,
            last: Cell::new((0, 1, 1)),
        }
    }

    fn line_column(&self, input: &[u8], offset: usize) -> (usize, usize) {
        let offset = offset.min(input.len());
        let line = self.line_starts.partition_point(|&s| s <= offset);
        let (last_offset, last_line, last_column) = self.last.get();
        let (start, base) = if last_line == line && last_offset <= offset {
            (last_offset, last_column - 1)
        } else {
            (self.line_starts[line - 1], 0)
        };
        let (_, column) = line_column(&input[start..], offset - start);
        let column = base + column;
        self.last.set((offset, line, column));
        (line, column)
    }
}

/// Walks a parsed description, collecting problems.
pub(super) struct Checker<'a> {
    input: &'a [u8],
    pub(super) md: &'a ModelDescription,
    pub(super) parsed: &'a Parsed,
    problems: Vec<Problem>,
    line_index: LineIndex,
}

impl Checker<'_> {
    pub(super) fn push(&mut self, offset: u64, message: String, fatal: bool) {
        let offset = usize::try_from(offset).unwrap_or(usize::MAX);
        let (line, column) = self.line_index.line_column(self.input, offset);
        self.problems
            .push(Problem::at(line, column, message, fatal));
    }

    pub(super) fn line_of(&self, offset: u64) -> usize {
        let offset = usize::try_from(offset).unwrap_or(usize::MAX);
        self.line_index.line_column(self.input, offset).0
    }

    pub(super) fn var_offset(&self, i: usize) -> u64 {
        self.parsed.sources.variables.get(i).map_or(0, |s| s.offset)
    }

    /// Names, definitions and start values of each variable.
    fn variables(&mut self) {
        let md = self.md;
        let mut first: HashMap<&str, usize> = HashMap::with_capacity(md.model_variables.len());
        let mut independents = Vec::new();
        for (i, v) in md.model_variables.iter().enumerate() {
            let at = self.var_offset(i);
            let name = v.name.as_str();
            if let Some(&j) = first.get(name) {
                let line = self.line_of(self.var_offset(j));
                self.push(
                    at,
                    format!("duplicate variable name '{name}' (first defined on line {line})"),
                    true,
                );
            } else {
                first.insert(name, i);
            }
            if let Some(why) = name_problem(name, md.variable_naming_convention) {
                self.push(at, format!("variable name '{name}' {why}"), false);
            }
            if v.causality == Causality::Independent {
                independents.push(i);
            }

            let is_real = v.variable_type() == VariableType::Real;
            if !is_real && v.variability == Variability::Continuous {
                self.push(
                    at,
                    format!(
                        "variable '{name}' is {} but has variability=\"continuous\" (only Real \
                         variables can be continuous)",
                        v.variable_type()
                    ),
                    true,
                );
            }
            let explicit = self
                .parsed
                .sources
                .variables
                .get(i)
                .and_then(|s| s.explicit_initial);
            match initial_rule(v.causality, v.variability) {
                None => self.push(
                    at,
                    format!(
                        "variable '{name}': causality=\"{}\" with variability=\"{}\" is not \
                         allowed by FMI 2.0",
                        v.causality, v.variability
                    ),
                    true,
                ),
                Some((_, allowed)) => {
                    if let Some(i) = explicit.filter(|i| !allowed.contains(i)) {
                        let allowed_text = if allowed.is_empty() {
                            "no initial attribute".to_string()
                        } else {
                            allowed
                                .iter()
                                .map(|a| format!("\"{a}\""))
                                .collect::<Vec<_>>()
                                .join(" or ")
                        };
                        self.push(
                            at,
                            format!(
                                "variable '{name}': initial=\"{i}\" is not allowed for \
                                 causality=\"{}\", variability=\"{}\" (allowed: {allowed_text})",
                                v.causality, v.variability
                            ),
                            false,
                        );
                    }
                }
            }
            let has_start = has_start(v);
            let needs_start = v.causality == Causality::Input
                || matches!(v.initial, Some(Initial::Exact | Initial::Approx));
            if needs_start && !has_start {
                self.push(
                    at,
                    format!(
                        "variable '{name}' (causality=\"{}\", initial=\"{}\") has no start value",
                        v.causality,
                        v.initial.map_or("none", Initial::as_str)
                    ),
                    false,
                );
            }
            if has_start && v.initial == Some(Initial::Calculated) {
                self.push(
                    at,
                    format!("variable '{name}' has initial=\"calculated\" but a start value"),
                    false,
                );
            }
            if has_start && v.causality == Causality::Independent {
                self.push(
                    at,
                    format!("variable '{name}' is the independent variable but has a start value"),
                    false,
                );
            }
        }
        if independents.len() > 1 {
            let names = independents
                .iter()
                .map(|&i| format!("'{}'", md.model_variables[i].name))
                .collect::<Vec<_>>()
                .join(", ");
            let at = self.var_offset(independents[1]);
            self.push(
                at,
                format!("more than one variable has causality=\"independent\": {names}"),
                false,
            );
        }
    }

    /// `declaredType` references, units, display units, bounds and
    /// enumeration start values.
    fn declared_types_and_units(&mut self) {
        let md = self.md;
        let types: HashMap<&str, &SimpleType> = md
            .type_definitions
            .iter()
            .map(|t| (t.name.as_str(), t))
            .collect();
        let units: HashMap<&str, &Unit> = md
            .unit_definitions
            .iter()
            .map(|u| (u.name.as_str(), u))
            .collect();
        let mut seen_types = HashSet::new();
        for (i, t) in md.type_definitions.iter().enumerate() {
            let at = self
                .parsed
                .sources
                .type_definitions
                .get(i)
                .copied()
                .unwrap_or(0);
            if !seen_types.insert(t.name.as_str()) {
                self.push(at, format!("duplicate SimpleType name '{}'", t.name), false);
            }
            if let SimpleTypeKind::Real(a) = &t.kind {
                self.unit_problems(
                    &units,
                    a.unit.as_deref(),
                    a.display_unit.as_deref(),
                    at,
                    || format!("SimpleType '{}'", t.name),
                );
            }
        }
        for (i, v) in md.model_variables.iter().enumerate() {
            let at = self.var_offset(i);
            let declared = declared_type(v);
            let simple = match declared {
                None => None,
                Some(d) => match types.get(d) {
                    None => {
                        self.push(
                            at,
                            format!(
                                "variable '{}' has declaredType=\"{d}\", which is not in \
                                 <TypeDefinitions>",
                                v.name
                            ),
                            true,
                        );
                        None
                    }
                    Some(t) if t.kind.variable_type() != v.variable_type() => {
                        self.push(
                            at,
                            format!(
                                "variable '{}' is {} but its declaredType \"{d}\" is {}",
                                v.name,
                                v.variable_type(),
                                t.kind.variable_type()
                            ),
                            true,
                        );
                        None
                    }
                    Some(t) => Some(*t),
                },
            };
            match &v.kind {
                VariableKind::Real(r) => {
                    let from_type = match simple.map(|t| &t.kind) {
                        Some(SimpleTypeKind::Real(a)) => Some(a),
                        _ => None,
                    };
                    let unit = r
                        .attributes
                        .unit
                        .as_deref()
                        .or_else(|| from_type.and_then(|a| a.unit.as_deref()));
                    let display = r
                        .attributes
                        .display_unit
                        .as_deref()
                        .or_else(|| from_type.and_then(|a| a.display_unit.as_deref()));
                    self.unit_problems(&units, unit, display, at, || {
                        format!("variable '{}'", v.name)
                    });
                    let min = r.attributes.min.or(from_type.and_then(|a| a.min));
                    let max = r.attributes.max.or(from_type.and_then(|a| a.max));
                    self.bounds(&v.name, at, min, max, r.start);
                }
                VariableKind::Integer(n) => {
                    let from_type = match simple.map(|t| &t.kind) {
                        Some(SimpleTypeKind::Integer(a)) => Some(a),
                        _ => None,
                    };
                    let min = n.attributes.min.or(from_type.and_then(|a| a.min));
                    let max = n.attributes.max.or(from_type.and_then(|a| a.max));
                    self.bounds(
                        &v.name,
                        at,
                        min.map(f64::from),
                        max.map(f64::from),
                        n.start.map(f64::from),
                    );
                }
                VariableKind::Enumeration(e) => {
                    if let (Some(start), Some(SimpleTypeKind::Enumeration { items, .. })) =
                        (e.start, simple.map(|t| &t.kind))
                    {
                        if !items.iter().any(|item| item.value == start) {
                            self.push(
                                at,
                                format!(
                                    "variable '{}' has start=\"{start}\", which is not an item of \
                                     its enumeration type '{}'",
                                    v.name, e.declared_type
                                ),
                                false,
                            );
                        }
                    }
                    self.bounds(
                        &v.name,
                        at,
                        e.attributes.min.map(f64::from),
                        e.attributes.max.map(f64::from),
                        e.start.map(f64::from),
                    );
                }
                VariableKind::Boolean(_) | VariableKind::String(_) => {}
            }
        }
    }

    fn unit_problems(
        &mut self,
        units: &HashMap<&str, &Unit>,
        unit: Option<&str>,
        display: Option<&str>,
        at: u64,
        what: impl Fn() -> String,
    ) {
        let defined = unit.and_then(|u| units.get(u));
        if let (Some(u), None) = (unit, defined) {
            self.push(
                at,
                format!(
                    "the unit \"{u}\" of {} is not defined in <UnitDefinitions>",
                    what()
                ),
                false,
            );
        }
        if let Some(d) = display {
            let known = defined.is_some_and(|u| u.display_units.iter().any(|x| x.name == d));
            if !known {
                let of = unit.map_or(String::from("no unit"), |u| format!("unit \"{u}\""));
                self.push(
                    at,
                    format!(
                        "the display unit \"{d}\" of {} is not a DisplayUnit of its {of}",
                        what()
                    ),
                    false,
                );
            }
        }
    }

    fn bounds(
        &mut self,
        name: &str,
        at: u64,
        min: Option<f64>,
        max: Option<f64>,
        start: Option<f64>,
    ) {
        if let (Some(lo), Some(hi)) = (min, max) {
            if lo > hi {
                self.push(
                    at,
                    format!("variable '{name}' has min={lo} greater than max={hi}"),
                    false,
                );
                return;
            }
        }
        if let Some(s) = start {
            if min.is_some_and(|lo| s < lo) || max.is_some_and(|hi| s > hi) {
                let lo = min.map_or("-inf".to_string(), |x| x.to_string());
                let hi = max.map_or("inf".to_string(), |x| x.to_string());
                self.push(
                    at,
                    format!("variable '{name}' has start={s} outside [min, max] = [{lo}, {hi}]"),
                    false,
                );
            }
        }
    }

    /// `derivative="i"`: in range, and pointing at another Real variable.
    fn derivative_attributes(&mut self) {
        let md = self.md;
        let n = md.model_variables.len();
        for (i, v) in md.model_variables.iter().enumerate() {
            let VariableKind::Real(RealVariable {
                derivative: Some(d),
                ..
            }) = v.kind
            else {
                continue;
            };
            let at = self.var_offset(i);
            if d == 0 || d as usize > n {
                self.push(
                    at,
                    format!(
                        "variable '{}' has derivative=\"{d}\", outside 1..={n}",
                        v.name
                    ),
                    true,
                );
                continue;
            }
            let state = &md.model_variables[d as usize - 1];
            if d as usize == i + 1 {
                self.push(
                    at,
                    format!("variable '{}' has derivative=\"{d}\": itself", v.name),
                    false,
                );
            } else if state.variable_type() != VariableType::Real {
                self.push(
                    at,
                    format!(
                        "variable '{}' has derivative=\"{d}\", which is '{}', a {} variable \
                         (states are Real)",
                        v.name,
                        state.name,
                        state.variable_type()
                    ),
                    false,
                );
            }
        }
    }

    fn default_experiment(&mut self) {
        let (Some(de), Some(at)) = (
            self.md.default_experiment,
            self.parsed.sources.default_experiment,
        ) else {
            return;
        };
        if let (Some(start), Some(stop)) = (de.start_time, de.stop_time) {
            if stop < start {
                self.push(
                    at,
                    format!("DefaultExperiment stopTime={stop} is before startTime={start}"),
                    false,
                );
            }
        }
        for (attr, value) in [("stepSize", de.step_size), ("tolerance", de.tolerance)] {
            if let Some(x) = value.filter(|x| !(x.is_finite() && *x > 0.0)) {
                self.push(
                    at,
                    format!("DefaultExperiment {attr}={x} is not a positive number"),
                    false,
                );
            }
        }
        for (attr, value) in [("startTime", de.start_time), ("stopTime", de.stop_time)] {
            if let Some(x) = value.filter(|x| !x.is_finite()) {
                self.push(
                    at,
                    format!("DefaultExperiment {attr}={x} is not finite"),
                    false,
                );
            }
        }
    }

    /// Document-level rules: an interface kind, unique log categories.
    fn document(&mut self) {
        let md = self.md;
        let root = self.parsed.sources.root;
        if md.co_simulation.is_none() && md.model_exchange.is_none() {
            self.push(
                root,
                "the model description has neither <CoSimulation> nor <ModelExchange>".into(),
                false,
            );
        }
        if md.guid.trim().is_empty() {
            self.push(root, "the guid attribute is empty".into(), false);
        }
        let mut categories = HashSet::new();
        for c in &md.log_categories {
            if !categories.insert(c.name.as_str()) {
                self.push(
                    root,
                    format!("log category '{}' is declared twice", c.name),
                    false,
                );
            }
        }
        let mut unit_names = HashSet::new();
        for u in &md.unit_definitions {
            if !unit_names.insert(u.name.as_str()) {
                self.push(root, format!("unit '{}' is defined twice", u.name), false);
            }
        }
    }
}

fn has_start(v: &ScalarVariable) -> bool {
    match &v.kind {
        VariableKind::Real(r) => r.start.is_some(),
        VariableKind::Integer(r) => r.start.is_some(),
        VariableKind::Boolean(r) => r.start.is_some(),
        VariableKind::String(r) => r.start.is_some(),
        VariableKind::Enumeration(r) => r.start.is_some(),
    }
}

fn declared_type(v: &ScalarVariable) -> Option<&str> {
    match &v.kind {
        VariableKind::Real(r) => r.declared_type.as_deref(),
        VariableKind::Integer(r) => r.declared_type.as_deref(),
        VariableKind::Boolean(r) => r.declared_type.as_deref(),
        VariableKind::String(r) => r.declared_type.as_deref(),
        VariableKind::Enumeration(r) => Some(r.declared_type.as_str()),
    }
}
