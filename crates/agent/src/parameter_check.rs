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

#[cfg(test)]
mod tests {
    use crate::spec::EnvSpec;

    fn spec(extra: &str) -> EnvSpec {
        EnvSpec::from_toml(&format!(
            "simulator = \"native-feeder\"\n[time]\nstep = 1.0\nsteps = 2\n[[action]]\nvariable = \"k_in\"\nvalues = [0.0]\n[episode]\nreward = \"1\"\n{extra}"
        ))
        .unwrap()
    }

    fn refused(n: usize, extra: &str) -> String {
        crate::Env::from_spec(tcl_model::NativeFeeder::new(n), &spec(extra))
            .err()
            .unwrap_or_else(|| panic!("accepted: {extra}"))
            .to_string()
    }

    #[test]
    fn parameters_without_physical_sense_name_the_key_the_variable_and_the_value() {
        let e = refused(20, "[parameters]\n\"tcl*.C\" = -1.0\n");
        assert!(
            e.contains("parameters.\"tcl*.C\" = -1") && e.contains("`tcl[1].C`"),
            "{e}"
        );
        let e = refused(200, "[parameters]\n\"tcl[150].C\" = -2.0\n");
        assert!(e.contains("`tcl[150].C`") && e.contains("-2"), "{e}");
        // pairs: the key that moved one edge past the other is named
        let e = refused(20, "[parameters]\n\"tcl[3].theta_min\" = 21.0\n");
        assert!(
            e.contains("parameters.\"tcl[3].theta_min\" = 21")
                && e.contains("tcl[3].theta_max")
                && e.contains("tcl[3].theta_min = 21"),
            "{e}"
        );
        let e = refused(20, "[parameters]\nv_min = 1.2\n");
        assert!(
            e.contains("parameters.\"v_min\" = 1.2") && e.contains("v_max"),
            "{e}"
        );
        let e = refused(20, "[parameters]\nP_ref_height = -1.2\n");
        assert!(
            e.contains("`P_ref_height`") && e.contains("negative"),
            "{e}"
        );
        // values that make sense together pass, in any key order
        crate::Env::from_spec(
            tcl_model::NativeFeeder::new(20),
            &spec("[parameters]\n\"tcl*.theta_min\" = 22.0\n\"tcl*.theta_max\" = 23.0\n"),
        )
        .unwrap();
    }

    #[test]
    fn a_range_reaching_unphysical_values_is_refused_with_its_bound() {
        let e = refused(20, "[randomize]\n\"tcl*.C\" = { uniform = [-1.0, 2.0] }\n");
        assert!(
            e.contains("randomize.\"tcl*.C\"")
                && e.contains("the lower bound -1")
                && e.contains("`tcl[1].C`"),
            "{e}"
        );
        let e = refused(20, "[randomize]\n\"tcl*.u\" = { uniform = [0.0, 2.0] }\n");
        assert!(e.contains("the upper bound 2"), "{e}");
        let e = refused(20, "[randomize]\nv_max = { choice = [1.1, 0.5] }\n");
        assert!(e.contains("the choice 0.5"), "{e}");
        crate::Env::from_spec(
            tcl_model::NativeFeeder::new(20),
            &spec("[randomize]\n\"tcl*.C\" = { uniform = [1.0, 2.0] }\n"),
        )
        .unwrap();
    }
}
