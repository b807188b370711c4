//! `tclrl env check`: an environment file against a model's variables,
//! before any run. Every problem names the key and the value, and unknown
//! names come with the nearest existing ones. [`check_spec`] is the part
//! that needs no model (numbers, names, sizes, expressions), which every
//! environment also passes when it is compiled, so no front end skips it.

use std::collections::BTreeMap;

use simulator::{Causality, VariableTable};

use crate::expr::{abbreviate, Parsed};
use crate::spec::{BinSpec, Distribution, EnvSpec, ParamValue, MAX_ACTIONS, MAX_BINS};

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
    /// The model's variables; `None` for the checks that need no model.
    vars: Option<&'a VariableTable>,
    spec: &'a EnvSpec,
    problems: Vec<Problem>,
}

/// `[a, b, ...]` as written, for a problem's value.
fn list(values: &[f64]) -> String {
    let v: Vec<String> = values.iter().map(|x| format!("{x:?}")).collect();
    format!("[{}]", v.join(", "))
}

impl Checker<'_> {
    fn problem(&mut self, key: String, value: impl Into<String>, message: impl Into<String>) {
        self.problems.push(Problem {
            key,
            value: value.into(),
            message: message.into(),
        });
    }

    /// Numbers that must all be finite.
    fn finite(&mut self, key: String, values: &[f64]) {
        if values.iter().any(|x| !x.is_finite()) {
            self.problem(
                key,
                list(values),
                "must be finite numbers (no NaN or infinity)",
            );
        }
    }

    /// Values held on action variables (`key.NAME = v`, as in time.warmup
    /// and baseline.action): each an action variable's, and finite.
    fn held_actions(&mut self, key: &str, values: &BTreeMap<String, f64>) {
        let spec = self.spec;
        for (name, &v) in values {
            if !spec.action.iter().any(|a| &a.variable == name) {
                self.problem(
                    format!("{key}.{name}"),
                    format!("\"{name}\""),
                    "not an action variable",
                );
            }
            self.finite(format!("{key}.{name}"), &[v]);
        }
    }

    /// A label the user chose that becomes part of file names.
    fn label(&mut self, key: String, label: &str) {
        if let Some(m) = crate::file_name::label_problem(label) {
            self.problem(key, format!("{label:?}"), m);
        }
    }

    /// A name or pattern that must denote at least one variable.
    fn names(&mut self, key: String, pattern: &str) -> Vec<simulator::VarId> {
        let Some(vars) = self.vars else {
            return Vec::new();
        };
        let ids = vars.expand(pattern);
        if ids.is_empty() {
            let hint = vars.hint(pattern);
            self.problem(
                key,
                format!("\"{pattern}\""),
                format!("no such variable in the model{hint}"),
            );
        }
        ids
    }

    fn expression(&mut self, key: &str, src: &str) {
        let shown = format!("\"{}\"", abbreviate(src));
        let p = match Parsed::parse(src) {
            Err(e) => return self.problem(key.to_string(), shown, e.to_string()),
            Ok(p) => p,
        };
        let names = p.names();
        if names.iter().all(|n| self.spec.constants.contains_key(n)) {
            // No variable: its value is known now.
            match crate::expr::eval_constant(src, &self.spec.constants) {
                Ok(v) if !v.is_finite() => self.problem(
                    key.to_string(),
                    shown.clone(),
                    format!("is constant and not finite ({v})"),
                ),
                Ok(_) => {}
                Err(e) => self.problem(key.to_string(), shown.clone(), e.to_string()),
            }
        }
        let Some(vars) = self.vars else {
            return;
        };
        for name in names {
            if name == "time"
                || self.spec.constants.contains_key(&name)
                || vars.find(&name).is_some()
            {
                continue;
            }
            let hint = did_you_mean::hint(
                &name,
                vars.iter()
                    .map(|(_, v)| v.name.as_str())
                    .chain(self.spec.constants.keys().map(String::as_str)),
            );
            self.problem(
                key.to_string(),
                shown.clone(),
                format!("unknown variable `{name}`{hint}"),
            );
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
        let message = message.or_else(|| {
            b.max_bins()
                .filter(|&n| n > MAX_BINS as u64)
                .map(|n| format!("makes up to {n} bins; at most {MAX_BINS} per observation"))
        });
        if let Some(m) = message {
            self.problem(key, format!("{b:?}"), m);
        }
    }
}

/// Every problem of `spec` against the model's variables `vars`.
pub fn check(spec: &EnvSpec, vars: &VariableTable) -> Vec<Problem> {
    let mut c = Checker {
        vars: Some(vars),
        spec,
        problems: Vec::new(),
    };
    c.environment();
    c.experiments();
    c.problems
}

/// The problems of `spec` that need no model: numbers (NaN, infinity,
/// ranges), names used in file names, sizes, expressions, the time grid.
/// Every environment is compiled only once this is empty.
pub fn check_spec(spec: &EnvSpec) -> Vec<Problem> {
    let mut c = Checker {
        vars: None,
        spec,
        problems: Vec::new(),
    };
    c.environment();
    c.problems
}

impl Checker<'_> {
    /// What an environment (episodes) needs.
    fn environment(&mut self) {
        self.time();
        self.constants();
        self.parameters();
        self.actions();
        self.observations();
        self.episode();
    }

    fn time(&mut self) {
        let spec = self.spec;
        let t = &spec.time;
        if !(t.step > 0.0 && t.step.is_finite()) {
            self.problem("time.step".into(), format!("{:?}", t.step), "must be > 0");
        } else if t.step < f64::MIN_POSITIVE {
            self.problem(
                "time.step".into(),
                format!("{:?}", t.step),
                format!(
                    "too small: below the smallest normal floating-point number ({:?})",
                    f64::MIN_POSITIVE
                ),
            );
        }
        if !(t.start >= 0.0 && t.start.is_finite()) {
            self.problem("time.start".into(), t.start.to_string(), "must be >= 0");
        }
        let mut end = None;
        match (t.steps, t.stop) {
            (None, None) => self.problem("time".into(), "-", "give `steps` or `stop`"),
            (Some(_), Some(_)) => {
                self.problem("time".into(), "-", "give `steps` or `stop`, not both")
            }
            (Some(0), _) => self.problem("time.steps".into(), "0", "must be >= 1"),
            (Some(n), None) => end = Some(t.start + n as f64 * t.step),
            (None, Some(stop)) => {
                let n = (stop - t.start) / t.step;
                if !n.is_finite() || n < 0.5 || (n - n.round()).abs() > 1e-9 * n.max(1.0) {
                    self.problem(
                        "time.stop".into(),
                        stop.to_string(),
                        format!(
                            "stop - start must be a positive whole number of steps of {:?} (it is {n:?} steps)",
                            t.step
                        ),
                    );
                } else {
                    end = Some(stop);
                }
            }
        }
        // Communication points `start + i * step` must be distinct times.
        if let Some(end) = end.filter(|e| e.is_finite() && t.step > 0.0) {
            if (end + t.step) - end < 0.5 * t.step {
                self.problem(
                    "time.step".into(),
                    format!("{:?}", t.step),
                    format!(
                        "too small for times up to {end}: t + step rounds to t, so time would not advance"
                    ),
                );
            }
        }
        if t.start > 0.0 && t.warmup.is_empty() {
            self.problem(
                "time.warmup".into(),
                "{}",
                "time.start > 0 needs the action held during the warm-up",
            );
        }
        self.held_actions("time.warmup", &t.warmup);
    }

    fn constants(&mut self) {
        let builtins = crate::expr::builtin_names();
        for (name, &v) in &self.spec.constants {
            let key = format!("constants.{name}");
            self.finite(key.clone(), &[v]);
            if name == "time" || builtins.contains(name) {
                self.problem(
                    key.clone(),
                    v.to_string(),
                    format!("`{name}` is a built-in name of expressions; give the constant another name"),
                );
            }
            if let Some(id) = self.vars.and_then(|vars| vars.find(name)) {
                let var = self.vars.map_or("", |vars| vars.name(id)).to_string();
                self.problem(
                    key,
                    v.to_string(),
                    format!("the model has a variable `{var}`: a constant of that name would hide it in expressions; give the constant another name"),
                );
            }
        }
    }

    fn parameters(&mut self) {
        let spec = self.spec;
        for (key, value) in &spec.parameters {
            let ids = self.names(format!("parameters.\"{key}\""), key);
            if let Some(vars) = self.vars {
                for id in ids {
                    let v = vars.get(id);
                    if !v.settable_before_init() {
                        self.problem(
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
            }
            match value {
                ParamValue::Number(x) => self.finite(format!("parameters.\"{key}\""), &[*x]),
                ParamValue::Bool(_) => {}
                ParamValue::Expression(e) => match crate::expr::eval_constant(e, &spec.constants) {
                    Err(err) => self.problem(
                        format!("parameters.\"{key}\""),
                        format!("\"{}\"", abbreviate(e)),
                        err.to_string(),
                    ),
                    Ok(v) if !v.is_finite() => self.problem(
                        format!("parameters.\"{key}\""),
                        format!("\"{}\"", abbreviate(e)),
                        format!("is not finite ({v})"),
                    ),
                    Ok(_) => {}
                },
            }
        }
        for (key, dist) in &spec.randomize {
            let k = format!("randomize.\"{key}\"");
            let ids = self.names(k.clone(), key);
            if let Some(vars) = self.vars {
                if let Some(id) = ids
                    .into_iter()
                    .find(|&id| !vars.get(id).settable_before_init())
                {
                    let v = vars.get(id);
                    self.problem(
                        k.clone(),
                        format!("{dist:?}"),
                        format!(
                            "`{}` is {} and {}: it cannot be set",
                            v.name, v.causality, v.variability
                        ),
                    );
                }
            }
            match dist {
                Distribution::Choice(values) if values.is_empty() => {
                    self.problem(k, "[]", "empty choice")
                }
                Distribution::Choice(values) => self.finite(format!("{k}.choice"), values),
                Distribution::Uniform(ab) => {
                    self.finite(format!("{k}.uniform"), ab);
                    if ab[0] > ab[1] {
                        self.problem(format!("{k}.uniform"), list(ab), "needs a <= b");
                    }
                }
                Distribution::Normal(ms) => {
                    self.finite(format!("{k}.normal"), ms);
                    if ms[1] < 0.0 {
                        self.problem(format!("{k}.normal"), list(ms), "needs std >= 0");
                    }
                }
            }
        }
        for (key, &period) in &spec.resample {
            let k = format!("resample.\"{key}\"");
            if !spec.randomize.contains_key(key) {
                self.problem(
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
                self.problem(
                    k.clone(),
                    period.to_string(),
                    format!(
                        "the period must be a positive whole number of time.step ({})",
                        spec.time.step
                    ),
                );
            }
            if let Some(vars) = self.vars {
                if let Some(id) = vars
                    .expand(key)
                    .into_iter()
                    .find(|&id| !vars.get(id).settable_during_run())
                {
                    let v = vars.get(id);
                    self.problem(
                        k,
                        period.to_string(),
                        format!(
                            "`{}` is {} and {}: it cannot be changed during a run (re-drawing needs an input or a tunable parameter)",
                            v.name, v.causality, v.variability
                        ),
                    );
                }
            }
        }
    }

    fn actions(&mut self) {
        let spec = self.spec;
        if spec.action.is_empty() {
            self.problem(
                "action".into(),
                "[]",
                "at least one action variable is needed",
            );
        }
        for (i, a) in spec.action.iter().enumerate() {
            if let Some(vars) = self.vars {
                if let Some(id) = vars.find(&a.variable) {
                    let v = vars.get(id);
                    if !v.settable_during_run() {
                        self.problem(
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
                    self.problem(
                        format!("action[{i}].variable"),
                        format!("\"{}\"", a.variable),
                        format!("no such variable in the model{hint}"),
                    );
                }
            }
            if a.values.is_empty() {
                self.problem(
                    format!("action[{i}].values"),
                    "[]",
                    "empty list of action values",
                );
            }
            self.finite(format!("action[{i}].values"), &a.values);
            if let Some(name) = &a.name {
                self.label(format!("action[{i}].name"), name);
            }
        }
        let counts: Vec<String> = spec
            .action
            .iter()
            .map(|a| a.values.len().to_string())
            .collect();
        match spec.n_actions_checked() {
            Some(n) if n <= MAX_ACTIONS as u64 => {}
            n => self.problem(
                "action".into(),
                counts.join(" x "),
                format!(
                    "{} discrete actions; at most {MAX_ACTIONS}",
                    n.map_or("more than 2^64".to_string(), |n| n.to_string())
                ),
            ),
        }
        let arity = spec.action.len();
        let constant_lists = [
            ("sweep.values", &spec.sweep.values),
            ("train.competing.values", &spec.train.competing.values),
        ];
        for (key, values) in constant_lists {
            for (j, v) in values.iter().enumerate() {
                let v = v.values();
                self.finite(format!("{key}[{j}]"), &v);
                if v.len() != arity {
                    self.problem(
                        format!("{key}[{j}]"),
                        list(&v),
                        format!("{} value(s) for {arity} action variable(s)", v.len()),
                    );
                }
            }
        }
        self.held_actions("baseline.action", &spec.baseline.action);
    }

    fn observations(&mut self) {
        let spec = self.spec;
        for (i, o) in spec.observation.iter().enumerate() {
            if let Some(vars) = self.vars {
                if vars.find(&o.variable).is_none() {
                    let hint = vars.hint(&o.variable);
                    self.problem(
                        format!("observation[{i}].variable"),
                        format!("\"{}\"", o.variable),
                        format!("no such variable in the model{hint}"),
                    );
                }
            }
            match (&o.levels, &o.bins) {
                (Some(l), _) if l.is_empty() => self.problem(
                    format!("observation[{i}].levels"),
                    "[]",
                    "empty list of levels",
                ),
                (Some(_), Some(_)) => self.problem(
                    format!("observation[{i}]"),
                    format!("\"{}\"", o.variable),
                    "give `levels` or `bins`, not both",
                ),
                (None, None) => self.problem(
                    format!("observation[{i}]"),
                    format!("\"{}\"", o.variable),
                    "needs `levels` or `bins`",
                ),
                (None, Some(b)) => self.bins(format!("observation[{i}].bins"), b),
                (Some(l), None) => {
                    self.finite(format!("observation[{i}].levels"), l);
                    if l.len() > MAX_BINS {
                        self.problem(
                            format!("observation[{i}].levels"),
                            format!("{} levels", l.len()),
                            format!("at most {MAX_BINS} per observation"),
                        );
                    }
                }
            }
            if let Some([lo, hi]) = o.range {
                if lo.partial_cmp(&hi) != Some(std::cmp::Ordering::Less) {
                    self.problem(
                        format!("observation[{i}].range"),
                        format!("[{lo}, {hi}]"),
                        "needs low < high",
                    );
                }
            }
            if let Some(b) = &o.history_bins {
                self.bins(format!("observation[{i}].history_bins"), b);
                if b.needs_history() {
                    self.problem(
                        format!("observation[{i}].history_bins"),
                        format!("{b:?}"),
                        "history bins must not need history themselves",
                    );
                }
            }
        }
        // The Q table, as far as the file tells (data-driven bins at their
        // most, Freedman-Diaconis from the data at run time): one that
        // cannot be counted or allocated at all. Large ones are the size
        // guard's (refused unless --force).
        let states = spec.known_states();
        let entries = states
            .zip(spec.n_actions_checked())
            .and_then(|(s, a)| s.checked_mul(a));
        if entries.is_none_or(|e| e > crate::experiment::ALLOCATABLE_QTABLE_ENTRIES) {
            let radices: Vec<String> = spec
                .observation
                .iter()
                .map(|o| match (&o.levels, &o.bins) {
                    (Some(l), _) => l.len().to_string(),
                    (None, Some(b)) => b.max_bins().map_or("?".into(), |n| n.to_string()),
                    _ => "?".into(),
                })
                .collect();
            self.problem(
                "observation".into(),
                format!("{} states", radices.join(" x ")),
                format!(
                    "the Q table would have {} entries ({} actions): it cannot be allocated (at most {} entries)",
                    entries.map_or("more than 2^64".to_string(), |e| e.to_string()),
                    spec.n_actions_checked().map_or("more than 2^64".to_string(), |n| n.to_string()),
                    crate::experiment::ALLOCATABLE_QTABLE_ENTRIES
                ),
            );
        }
    }

    fn episode(&mut self) {
        let ep = &self.spec.episode;
        self.expression("episode.reward", &ep.reward);
        if let Some(d) = &ep.done {
            self.expression("episode.done", d);
        }
        if let Some(m) = &ep.metric {
            self.expression("episode.metric", m);
        }
        if let Some(r) = ep.reward_on_done {
            self.finite("episode.reward_on_done".into(), &[r]);
        }
        self.label("episode.metric_name".into(), &ep.metric_name);
        for (i, r) in ep.record.iter().enumerate() {
            self.names(format!("episode.record[{i}]"), r);
        }
    }

    /// The settings of the experiments (`[qlearning]`, `[train]`,
    /// `[sweep]`, `[baseline]`): what `train`, `sweep` and `baseline`
    /// check before running.
    fn experiments(&mut self) {
        let spec = self.spec;
        if let Err(e) = spec.qlearning.validate() {
            self.problem("qlearning".into(), "-", e.to_string());
        }
        if let Err(e) = crate::experiment::train::validate(spec) {
            self.problem("train".into(), "-", e.to_string());
        }
        for (key, n) in [
            ("sweep.episodes", spec.sweep.episodes),
            ("baseline.episodes", spec.baseline.episodes),
        ] {
            if n == 0 {
                self.problem(key.into(), "0", "must be >= 1");
            }
        }
    }
}

/// Whether a variable of the model is an input (for summaries).
pub fn is_input(vars: &VariableTable, name: &str) -> bool {
    vars.find(name)
        .is_some_and(|id| vars.get(id).causality == Causality::Input)
}
