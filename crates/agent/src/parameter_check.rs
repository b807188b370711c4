//! The model's own checks of the values an environment file gives its
//! parameters ([`Simulator::check_parameters`]: the feeder's physical
//! sense, for instance), before any episode: the `[parameters]` together,
//! then every `[randomize]` distribution's bounds on top of them. A value
//! drawn later is checked by the model when it is set.

use std::ops::Range;

use simulator::{SimError, Simulator, VarId};

use crate::error::AgentError;
use crate::spec::Distribution;

/// The values of a distribution the model must accept: a uniform range's
/// bounds, a normal's mean, every choice.
fn candidates(dist: &Distribution) -> Vec<(&'static str, f64)> {
    match dist {
        Distribution::Uniform([a, b]) => vec![("the lower bound", *a), ("the upper bound", *b)],
        Distribution::Normal([mean, _]) => vec![("the mean", *mean)],
        Distribution::Choice(values) => values.iter().map(|&v| ("the choice", v)).collect(),
    }
}

/// Check `fixed` (the `[parameters]`, applied in order; `fixed_keys` says
/// which key set which of them) and then each of `draws` (key, variables,
/// distribution) at its [`candidates`] on top of them, with `sim`'s checks.
pub(crate) fn check(
    sim: &dyn Simulator,
    fixed: &[(VarId, f64)],
    fixed_keys: &[(&str, Range<usize>)],
    draws: &[(&str, &[VarId], &Distribution)],
) -> Result<(), AgentError> {
    if let Err(e) = sim.check_parameters(fixed) {
        let key = match blame(sim, fixed, fixed_keys, &e) {
            Some((key, range)) => format!("parameters.\"{key}\" = {}", fixed[range.start].1),
            None => "parameters".to_string(),
        };
        return Err(AgentError::setting(key, error_text::chain(&e)));
    }
    let mut values = fixed.to_vec();
    for (key, ids, dist) in draws {
        for (what, x) in candidates(dist) {
            values.truncate(fixed.len());
            values.extend(ids.iter().map(|&id| (id, x)));
            if let Err(e) = sim.check_parameters(&values) {
                return Err(AgentError::setting(
                    format!("randomize.\"{key}\""),
                    format!(
                        "{what} {x} is not a possible value: {}",
                        error_text::chain(&e)
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// The key to blame for `error` on `fixed`: the last one that set the
/// variable the error names, else the first whose values, with those of
/// the keys before it, are refused.
fn blame<'a>(
    sim: &dyn Simulator,
    fixed: &[(VarId, f64)],
    fixed_keys: &'a [(&'a str, Range<usize>)],
    error: &SimError,
) -> Option<&'a (&'a str, Range<usize>)> {
    let named = match error {
        SimError::InvalidValue { name, .. } => sim.variables().find(name),
        _ => None,
    };
    if let Some(id) = named {
        let setter = fixed_keys
            .iter()
            .rev()
            .find(|(_, range)| fixed[range.clone()].iter().any(|(i, _)| *i == id));
        if setter.is_some() {
            return setter;
        }
    }
    fixed_keys
        .iter()
        .find(|(_, range)| sim.check_parameters(&fixed[..range.end]).is_err())
}
