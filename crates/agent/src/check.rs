//! `tclrl env check`: an environment file against a model's variables,
//! before any run. Every problem names the key and the value, and unknown
//! names come with the nearest existing ones.

use simulator::{Causality, VariableTable};

use crate::expr::Parsed;
use crate::spec::{BinSpec, EnvSpec, ParamValue};

/// One problem of an environment file.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// The key, e.g. `action[0].variable` or `episode.done`.
    pub key: String,
    /// The value at that key, as written.
    pub value: String,
    pub message: String,
}

impl std::fmt::Display for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} = {}: {}", self.key, self.value, self.message)
    }
}

struct Checker<'a> {
    vars: &'a VariableTable,
    spec: &'a EnvSpec,
    problems: Vec<Problem>,
}

impl Checker<'_> {
    fn problem(&mut self, key: String, value: impl Into<String>, message: impl Into<String>) {
        self.problems.push(Problem {
            key,
            value: value.into(),
            message: message.into(),
        });
    }

    /// A name or pattern that must denote at least one variable.
    fn names(&mut self, key: String, pattern: &str) -> Vec<simulator::VarId> {
        let ids = self.vars.expand(pattern);
        if ids.is_empty() {
            let hint = self.vars.hint(pattern);
            self.problem(
                key,
                format!("\"{pattern}\""),
                format!("no such variable in the model{hint}"),
            );
        }
        ids
    }

    fn expression(&mut self, key: &str, src: &str) {
        match Parsed::parse(src) {
            Err(e) => self.problem(key.to_string(), format!("\"{src}\""), e.to_string()),
            Ok(p) => {
                for name in p.names() {
                    if name == "time"
                        || self.spec.constants.contains_key(&name)
                        || self.vars.find(&name).is_some()
                    {
                        continue;
                    }
                    let hint = did_you_mean::hint(
                        &name,
                        self.vars
                            .iter()
                            .map(|(_, v)| v.name.as_str())
                            .chain(self.spec.constants.keys().map(String::as_str)),
                    );
                    self.problem(
                        key.to_string(),
                        format!("\"{src}\""),
                        format!("unknown variable `{name}`{hint}"),
                    );
                }
            }
        }
    }

    fn bins(&mut self, key: String, b: &BinSpec) {
        let bad = |m: &str| Some(m.to_string());
        let message = match b {
            BinSpec::EqualWidth { lo, hi, n } => {
                if *n == 0 {
                    bad("no bins: n must be >= 1")
                } else if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                    bad("needs finite lo < hi")
                } else {
                    None
                }
            }
            BinSpec::Edges { edges } => {
                if edges.is_empty() {
                    bad("empty list of edges")
                } else if edges.iter().any(|e| !e.is_finite()) {
                    bad("edges must be finite")
                } else if edges.windows(2).any(|w| w[0] >= w[1]) {
                    bad("edges must be strictly increasing")
                } else {
                    None
                }
            }
            BinSpec::Quantile { q } if !(*q > 0.0 && *q < 1.0) => bad("q must be in (0, 1)"),
            BinSpec::ReferenceEdge { n, reference } => {
                if *n < 2 {
                    bad("n must be >= 2")
                } else if !self
                    .spec
                    .observation
                    .iter()
                    .any(|o| &o.variable == reference && o.levels.is_some())
                {
                    Some(format!(
                        "the reference `{reference}` must be an observation with levels"
                    ))
                } else {
                    None
                }
            }
            _ => None,
        };
        if let Some(m) = message {
            self.problem(key, format!("{b:?}"), m);
        }
    }
}

/// Every problem of `spec` against the model's variables `vars`.
pub fn check(spec: &EnvSpec, vars: &VariableTable) -> Vec<Problem> {
    let mut c = Checker {
        vars,
        spec,
        problems: Vec::new(),
    };
    // Time.
    let t = &spec.time;
    if !(t.step > 0.0 && t.step.is_finite()) {
        c.problem("time.step".into(), t.step.to_string(), "must be > 0");
    }
    if !(t.start >= 0.0 && t.start.is_finite()) {
        c.problem("time.start".into(), t.start.to_string(), "must be >= 0");
    }
    match (t.steps, t.stop) {
        (None, None) => c.problem("time".into(), "-", "give `steps` or `stop`"),
        (Some(_), Some(_)) => c.problem("time".into(), "-", "give `steps` or `stop`, not both"),
        (Some(0), _) => c.problem("time.steps".into(), "0", "must be >= 1"),
        (None, Some(stop)) => {
            let n = (stop - t.start) / t.step;
            if n.is_nan() || n < 0.5 || (n - n.round()).abs() > 1e-9 * n.max(1.0) {
                c.problem(
                    "time.stop".into(),
                    stop.to_string(),
                    format!(
                        "stop - start must be a positive whole number of steps of {}",
                        t.step
                    ),
                );
            }
        }
        _ => {}
    }
    if t.start > 0.0 && t.warmup.is_empty() {
        c.problem(
            "time.warmup".into(),
            "{}",
            "time.start > 0 needs the action held during the warm-up",
        );
    }
    for name in t.warmup.keys() {
        if !spec.action.iter().any(|a| &a.variable == name) {
            c.problem(
                format!("time.warmup.{name}"),
                format!("\"{name}\""),
                "not an action variable",
            );
        }
    }
    // Parameters and draws.
    for (key, value) in &spec.parameters {
        let ids = c.names(format!("parameters.\"{key}\""), key);
        for id in ids {
            let v = vars.get(id);
            if !v.settable_before_init() {
                c.problem(
                    format!("parameters.\"{key}\""),
                    format!("{value:?}"),
                    format!(
                        "`{}` is {} and {}: it cannot be given a start value",
                        v.name, v.causality, v.variability
                    ),
                );
                break;
            }
        }
        if let ParamValue::Expression(e) = value {
            if let Err(err) = crate::expr::eval_constant(e, &spec.constants) {
                c.problem(
                    format!("parameters.\"{key}\""),
                    format!("\"{e}\""),
                    err.to_string(),
                );
            }
        }
    }
    for (key, dist) in &spec.randomize {
        let ids = c.names(format!("randomize.\"{key}\""), key);
        if let Some(id) = ids
            .into_iter()
            .find(|&id| !vars.get(id).settable_before_init())
        {
            let v = vars.get(id);
            c.problem(
                format!("randomize.\"{key}\""),
                format!("{dist:?}"),
                format!(
                    "`{}` is {} and {}: it cannot be set",
                    v.name, v.causality, v.variability
                ),
            );
        }
        if let crate::spec::Distribution::Choice(values) = dist {
            if values.is_empty() {
                c.problem(format!("randomize.\"{key}\""), "[]", "empty choice");
            }
        }
    }
    for (key, &period) in &spec.resample {
        let k = format!("resample.\"{key}\"");
        if !spec.randomize.contains_key(key) {
            c.problem(
                k,
                period.to_string(),
                "not a key of [randomize]: only drawn values can be re-drawn",
            );
            continue;
        }
        let n = period / spec.time.step;
        if !(period > 0.0 && period.is_finite())
            || n.round() < 1.0
            || (n - n.round()).abs() > 1e-9 * n.max(1.0)
        {
            c.problem(
                k.clone(),
                period.to_string(),
                format!(
                    "the period must be a positive whole number of time.step ({})",
                    spec.time.step
                ),
            );
        }
        if let Some(id) = vars
            .expand(key)
            .into_iter()
            .find(|&id| !vars.get(id).settable_during_run())
        {
            let v = vars.get(id);
            c.problem(
                k,
                period.to_string(),
                format!(
                    "`{}` is {} and {}: it cannot be changed during a run (re-drawing needs an input or a tunable parameter)",
                    v.name, v.causality, v.variability
                ),
            );
        }
    }
    // Actions.
    if spec.action.is_empty() {
        c.problem(
            "action".into(),
            "[]",
            "at least one action variable is needed",
        );
    }
    for (i, a) in spec.action.iter().enumerate() {
        if let Some(id) = vars.find(&a.variable) {
            let v = vars.get(id);
            if !v.settable_during_run() {
                c.problem(
                    format!("action[{i}].variable"),
                    format!("\"{}\"", a.variable),
                    format!(
                        "an action must be an input or a tunable parameter; `{}` is {} ({})",
                        v.name, v.causality, v.variability
                    ),
                );
            }
        } else {
            let hint = vars.hint(&a.variable);
            c.problem(
                format!("action[{i}].variable"),
                format!("\"{}\"", a.variable),
                format!("no such variable in the model{hint}"),
            );
        }
        if a.values.is_empty() {
            c.problem(
                format!("action[{i}].values"),
                "[]",
                "empty list of action values",
            );
        }
    }
    // Observations.
    for (i, o) in spec.observation.iter().enumerate() {
        if vars.find(&o.variable).is_none() {
            let hint = vars.hint(&o.variable);
            c.problem(
                format!("observation[{i}].variable"),
                format!("\"{}\"", o.variable),
                format!("no such variable in the model{hint}"),
            );
        }
        match (&o.levels, &o.bins) {
            (Some(l), _) if l.is_empty() => c.problem(
                format!("observation[{i}].levels"),
                "[]",
                "empty list of levels",
            ),
            (Some(_), Some(_)) => c.problem(
                format!("observation[{i}]"),
                format!("\"{}\"", o.variable),
                "give `levels` or `bins`, not both",
            ),
            (None, None) => c.problem(
                format!("observation[{i}]"),
                format!("\"{}\"", o.variable),
                "needs `levels` or `bins`",
            ),
            (None, Some(b)) => c.bins(format!("observation[{i}].bins"), b),
            _ => {}
        }
        if let Some([lo, hi]) = o.range {
            if lo.partial_cmp(&hi) != Some(std::cmp::Ordering::Less) {
                c.problem(
                    format!("observation[{i}].range"),
                    format!("[{lo}, {hi}]"),
                    "needs low < high",
                );
            }
        }
        if let Some(b) = &o.history_bins {
            c.bins(format!("observation[{i}].history_bins"), b);
            if b.needs_history() {
                c.problem(
                    format!("observation[{i}].history_bins"),
                    format!("{b:?}"),
                    "history bins must not need history themselves",
                );
            }
        }
    }
    // Expressions.
    let ep = &spec.episode;
    c.expression("episode.reward", &ep.reward);
    if let Some(d) = &ep.done {
        c.expression("episode.done", d);
    }
    if let Some(m) = &ep.metric {
        c.expression("episode.metric", m);
    }
    for (i, r) in ep.record.iter().enumerate() {
        c.names(format!("episode.record[{i}]"), r);
    }
    for name in spec.baseline.action.keys() {
        if !spec.action.iter().any(|a| &a.variable == name) {
            c.problem(
                format!("baseline.action.{name}"),
                format!("\"{name}\""),
                "not an action variable",
            );
        }
    }
    if let Err(e) = spec.qlearning.validate() {
        c.problem("qlearning".into(), "-", e.to_string());
    }
    c.problems
}

/// Whether a variable of the model is an input (for summaries).
pub fn is_input(vars: &VariableTable, name: &str) -> bool {
    vars.find(name)
        .is_some_and(|id| vars.get(id).causality == Causality::Input)
}

#[cfg(test)]
mod tests {
    use super::*;
    use simulator::Simulator;

    #[test]
    fn resample_problems_name_the_key_and_the_reason() {
        let mut spec = crate::EnvConfig {
            u_redraw_every: Some(10.0),
            ..crate::EnvConfig::default()
        }
        .to_spec(0, &crate::Binning::default())
        .unwrap();
        let native = tcl_model::NativeFeeder::new(20);
        assert!(check(&spec, native.variables()).is_empty());
        // the toy model's u is a fixed parameter (the FMU's is tunable)
        let toy = crate::mock::ToySim::default();
        let p = check(&spec, toy.variables());
        assert!(
            p.iter().any(|p| p.key == "resample.\"tcl*.u\""
                && p.message.contains("cannot be changed during a run")),
            "{p:?}"
        );
        spec.resample.insert("tcl*.u".into(), 2.5);
        spec.resample.insert("P_ref_height".into(), 1.0);
        let p: Vec<String> = check(&spec, native.variables())
            .iter()
            .map(|p| p.to_string())
            .collect();
        assert!(
            p.iter().any(|m| m.contains("whole number of time.step")),
            "{p:?}"
        );
        assert!(
            p.iter().any(|m| m.contains("not a key of [randomize]")),
            "{p:?}"
        );
    }
}
