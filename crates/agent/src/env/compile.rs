//! An environment file compiled against one simulator's variables: every
//! name resolved to a variable id or a value slot, expressions bound, the
//! draws, actions and reset strategy fixed, and what running needs checked.

use simulator::{Causality, ResetStrategy, Simulator, VarId};

use super::TIME_SLOT;
use crate::error::AgentError;
use crate::expr::{Expression, Parsed};
use crate::spec::{Distribution, EnvSpec, ParamValue};

/// A per-episode draw: variables and their distribution.
#[derive(Debug, Clone)]
pub(super) struct Draw {
    pub(super) ids: Vec<VarId>,
    pub(super) dist: Distribution,
    /// Re-drawn every so many steps during the episode (`[resample]`).
    pub(super) every_steps: Option<usize>,
}

/// The environment file compiled against one simulator's variables.
#[derive(Debug, Clone)]
pub struct Compiled {
    pub spec: EnvSpec,
    pub(super) step: f64,
    pub(super) start: f64,
    pub(super) n_steps: usize,
    pub strategy: ResetStrategy,
    pub(super) fixed_ids: Vec<VarId>,
    pub(super) fixed_values: Vec<f64>,
    pub(super) draws: Vec<Draw>,
    pub(super) n_draws: usize,
    /// Some draw is re-drawn during the episode.
    pub(super) resampled: bool,
    pub(super) action_ids: Vec<VarId>,
    /// `n_actions x n_action_vars`, row-major.
    pub(super) action_table: Vec<f64>,
    pub(super) warmup: Option<Vec<f64>>,
    pub(super) read_ids: Vec<VarId>,
    pub(super) read_names: Vec<String>,
    /// Initial value buffer: time, read values, constants.
    pub(super) buf_template: Vec<f64>,
    pub(super) reward: Expression,
    pub(super) done: Option<Expression>,
    pub(super) metric: Expression,
    /// The key the metric expression comes from (the reward by default).
    pub(super) metric_key: &'static str,
    /// Buffer slot of every observation.
    pub obs_slots: Vec<usize>,
    pub(super) columns: Vec<String>,
}

/// What the names of an environment file resolve to.
struct Resolver<'a> {
    table: &'a simulator::VariableTable,
    constants: &'a std::collections::BTreeMap<String, f64>,
    read_ids: Vec<VarId>,
    n_reads_fixed: bool,
}

impl Resolver<'_> {
    /// Buffer slot of a name: time, a read variable (added on first use),
    /// or a constant (placed after the reads by `finish`; encoded here as
    /// `usize::MAX - index`).
    fn slot(&mut self, name: &str) -> Result<usize, String> {
        if name == "time" {
            return Ok(TIME_SLOT);
        }
        if let Some(i) = self.constants.keys().position(|k| k == name) {
            return Ok(usize::MAX - i);
        }
        match self.table.find(name) {
            Some(id) => {
                if let Some(j) = self.read_ids.iter().position(|&r| r == id) {
                    return Ok(1 + j);
                }
                assert!(!self.n_reads_fixed, "reads are fixed");
                self.read_ids.push(id);
                Ok(self.read_ids.len())
            }
            None => Err(did_you_mean::hint(
                name,
                self.table
                    .iter()
                    .map(|(_, v)| v.name.as_str())
                    .chain(self.constants.keys().map(String::as_str)),
            )),
        }
    }
}

impl Compiled {
    /// Resolve every name of `spec` against `sim`'s variables. The checks
    /// here are what running needs; [`crate::check`] reports everything
    /// with file, key and value.
    pub fn new(spec: &EnvSpec, sim: &dyn Simulator) -> Result<Compiled, AgentError> {
        let table = sim.variables();
        let caps = sim.capabilities();
        let problems = crate::check::check_spec(spec);
        if !problems.is_empty() {
            return Err(AgentError::Problems { problems });
        }
        if let Some((name, id)) = spec
            .constants
            .keys()
            .find_map(|k| table.find(k).map(|id| (k, id)))
        {
            return Err(AgentError::setting(format!("constants.{name}"), format!(
                "the model has a variable `{}`: a constant of that name would hide it in expressions; give the constant another name",
                table.name(id)
            )));
        }
        let steps = spec
            .steps()
            .ok_or_else(|| AgentError::setting("time", "give `steps` or `stop`"))?;
        if !(spec.time.step > 0.0 && spec.time.step.is_finite()) || steps == 0 {
            return Err(AgentError::setting(
                "time.step",
                format!(
                    "must be > 0 and the episode at least one step, got step {} and {steps} steps",
                    spec.time.step
                ),
            ));
        }
        // Fixed parameters: patterns first, then exact names, each in key order.
        let mut fixed_ids = Vec::new();
        let mut fixed_values = Vec::new();
        let mut fixed_keys = Vec::new();
        let mut keys: Vec<(&String, &ParamValue)> = spec.parameters.iter().collect();
        keys.sort_by_key(|(k, _)| !k.contains(['*', '?']));
        for (key, value) in keys {
            let first = fixed_ids.len();
            let v = match value {
                ParamValue::Number(x) => *x,
                ParamValue::Bool(b) => f64::from(u8::from(*b)),
                ParamValue::Expression(e) => crate::expr::eval_constant(e, &spec.constants)
                    .map_err(|e| AgentError::setting(format!("parameters.{key}"), e.to_string()))?,
            };
            for id in table.expand_or_err(key)? {
                fixed_ids.push(id);
                fixed_values.push(v);
            }
            fixed_keys.push((key.as_str(), first..fixed_ids.len()));
        }
        let mut draws = Vec::new();
        for (key, dist) in &spec.randomize {
            let ids = table.expand_or_err(key)?;
            let every_steps = match spec.resample.get(key) {
                None => None,
                Some(&period) => {
                    let n = period / spec.time.step;
                    if !(period > 0.0 && period.is_finite())
                        || n.round() < 1.0
                        || (n - n.round()).abs() > 1e-9 * n.max(1.0)
                    {
                        return Err(AgentError::setting(
                            format!("resample.\"{key}\" = {period}"),
                            format!(
                                "the period must be a positive whole number of time.step ({})",
                                spec.time.step
                            ),
                        ));
                    }
                    if let Some(&id) = ids.iter().find(|&&id| !table.get(id).settable_during_run())
                    {
                        let v = table.get(id);
                        return Err(AgentError::setting(format!("resample.\"{key}\""), format!(
                            "`{}` is {} and {}: it cannot be changed during a run (re-drawing needs an input or a tunable parameter, such as the feeder's `tcl[N].u` in the exported FMU and in the native model)",
                            v.name, v.causality, v.variability
                        )));
                    }
                    Some(n.round() as usize)
                }
            };
            draws.push(Draw {
                ids,
                dist: dist.clone(),
                every_steps,
            });
        }
        if let Some(key) = spec
            .resample
            .keys()
            .find(|k| !spec.randomize.contains_key(*k))
        {
            return Err(AgentError::setting(
                format!("resample.\"{key}\""),
                "not a key of [randomize] (only drawn values can be re-drawn)",
            ));
        }
        // The model's own checks (the feeder's physics) of these values.
        let fixed: Vec<(VarId, f64)> = fixed_ids
            .iter()
            .copied()
            .zip(fixed_values.iter().copied())
            .collect();
        let drawn: Vec<_> = (spec.randomize.iter().zip(&draws))
            .map(|((key, _), d)| (key.as_str(), d.ids.as_slice(), &d.dist))
            .collect();
        crate::parameter_check::check(sim, &fixed, &fixed_keys, &drawn)?;
        let n_draws = draws.iter().map(|d| d.ids.len()).sum();
        let action_ids = spec
            .action
            .iter()
            .map(|a| table.lookup(&a.variable))
            .collect::<Result<Vec<_>, _>>()?;
        let n_actions = spec.n_actions();
        if n_actions == 0 {
            return Err(AgentError::setting(
                "action",
                "every action needs at least one value",
            ));
        }
        let action_table: Vec<f64> = (0..n_actions).flat_map(|a| spec.action_values(a)).collect();
        let warmup = if spec.time.warmup.is_empty() {
            None
        } else {
            Some(
                spec.action
                    .iter()
                    .map(|a| {
                        spec.time.warmup.get(&a.variable).copied().ok_or_else(|| {
                            AgentError::setting(
                                "time.warmup",
                                format!("no value for action `{}`", a.variable),
                            )
                        })
                    })
                    .collect::<Result<Vec<_>, _>>()?,
            )
        };
        if spec.time.start > 0.0 && warmup.is_none() {
            return Err(AgentError::setting(
                "time.start",
                "a start after 0 needs time.warmup (the action held until start)",
            ));
        }
        // Reads: observations first, then expression names, then `record`.
        let mut r = Resolver {
            table,
            constants: &spec.constants,
            read_ids: Vec::new(),
            n_reads_fixed: false,
        };
        let mut obs_slots = Vec::new();
        for o in &spec.observation {
            let s = r.slot(&o.variable).map_err(|hint| {
                AgentError::setting(
                    "observation",
                    format!("unknown variable `{}`{hint}", o.variable),
                )
            })?;
            obs_slots.push(s);
        }
        let ep = &spec.episode;
        let bind = |src: &str, key: &str, r: &mut Resolver| -> Result<Expression, AgentError> {
            Parsed::parse(src)
                .and_then(|p| p.bind(|n| r.slot(n)))
                .map_err(|e| AgentError::setting(format!("episode.{key}"), e.to_string()))
        };
        let mut reward = bind(&ep.reward, "reward", &mut r)?;
        let mut done = match &ep.done {
            Some(d) => Some(bind(d, "done", &mut r)?),
            None => None,
        };
        let mut metric = bind(ep.metric.as_deref().unwrap_or(&ep.reward), "metric", &mut r)?;
        for name in &ep.record {
            r.slot(name).map_err(|hint| {
                AgentError::setting("episode.record", format!("unknown variable `{name}`{hint}"))
            })?;
        }
        r.n_reads_fixed = true;
        let read_ids = r.read_ids;
        // Constants go after the reads.
        let n_reads = read_ids.len();
        let fix = |s: usize| {
            if s > usize::MAX / 2 {
                1 + n_reads + (usize::MAX - s)
            } else {
                s
            }
        };
        for e in [Some(&mut reward), done.as_mut(), Some(&mut metric)]
            .into_iter()
            .flatten()
        {
            e.remap_slots(fix);
        }
        for s in obs_slots.iter_mut() {
            *s = fix(*s);
        }
        let mut buf_template = vec![0.0; 1 + n_reads];
        buf_template.extend(spec.constants.values().copied());
        let read_names: Vec<String> = read_ids
            .iter()
            .map(|&id| table.name(id).to_string())
            .collect();
        // Trajectory columns: time, every read variable, the action(s).
        let mut columns = vec!["t".to_string()];
        columns.extend(read_names.iter().cloned());
        match spec.action.as_slice() {
            [_] => columns.push(spec.action_label()),
            many => columns.extend(
                many.iter()
                    .map(|a| a.name.clone().unwrap_or_else(|| a.variable.clone())),
            ),
        }
        // Reset strategy.
        // A snapshot can only take draws that may be set after
        // initialisation; `auto` takes it only for inputs: a drawn
        // parameter, even a tunable one, may feed relations and `when`
        // clauses that initialisation evaluates without firing, so it is
        // applied by a fresh initialisation unless `reset = "snapshot"`
        // asks otherwise.
        let settable = |id: &VarId| table.get(*id).settable_during_run();
        let input = |id: &VarId| table.get(*id).causality == Causality::Input;
        let drawn = || draws.iter().flat_map(|d| d.ids.iter());
        let draws_need_init = !drawn().all(settable);
        let auto_needs_init = !drawn().all(|id| settable(id) && input(id));
        let strategy = match spec.reset.fixed() {
            Some(s) if !s.allowed(caps) => {
                return Err(AgentError::setting("reset", format!(
                    "\"{s}\" is not possible for {} (capabilities: {caps:?})",
                    sim.model_name()
                )))
            }
            Some(ResetStrategy::Snapshot) if draws_need_init => {
                return Err(AgentError::setting(
                    "reset",
                    "\"snapshot\" needs every [randomize] variable to be settable after initialisation (an input or a tunable parameter)",
                ))
            }
            Some(s) => s,
            None => ResetStrategy::choose(caps, auto_needs_init),
        };
        Ok(Compiled {
            spec: spec.clone(),
            step: spec.time.step,
            start: spec.time.start,
            n_steps: steps,
            strategy,
            fixed_ids,
            fixed_values,
            resampled: draws.iter().any(|d| d.every_steps.is_some()),
            draws,
            n_draws,
            action_ids,
            action_table,
            warmup,
            read_ids,
            read_names,
            buf_template,
            reward,
            done,
            metric,
            metric_key: if ep.metric.is_some() {
                "episode.metric"
            } else {
                "episode.reward (the metric by default)"
            },
            obs_slots,
            columns,
        })
    }

    pub fn n_actions(&self) -> usize {
        self.action_table.len() / self.action_ids.len()
    }
    pub fn n_action_vars(&self) -> usize {
        self.action_ids.len()
    }
    pub fn n_steps(&self) -> usize {
        self.n_steps
    }
    /// Steps of the warm-up from 0 to `time.start`.
    pub fn warmup_steps(&self) -> usize {
        if self.start > 0.0 {
            let n = self.start / self.step;
            if n.is_finite() {
                (n - 1e-9).ceil().max(0.0) as usize
            } else {
                usize::MAX
            }
        } else {
            0
        }
    }
    /// Names of the variables read at every step (buffer slots 1..).
    pub fn read_names(&self) -> &[String] {
        &self.read_names
    }
    /// The trajectory's column names.
    pub fn columns(&self) -> &[String] {
        &self.columns
    }
    /// Values of action `a`.
    pub fn action(&self, a: usize) -> &[f64] {
        let n = self.action_ids.len();
        &self.action_table[a * n..(a + 1) * n]
    }
}
