//! The FMI 2.0 co-simulation rules for set calls ("allowed set calls" per
//! causality, variability, initial and phase), as bit masks the value
//! tables store per value reference.

use crate::error::Phase;
use crate::model_description::{Causality, Initial, ScalarVariable, Variability};

pub(crate) const IN_INSTANTIATED: u8 = 1;
pub(crate) const IN_INITIALIZATION: u8 = 2;
pub(crate) const IN_STEP: u8 = 4;
pub(crate) const IN_EVENT: u8 = 8;
pub(crate) const IN_CONTINUOUS_TIME: u8 = 16;

pub(crate) fn phase_bit(phase: Phase) -> u8 {
    match phase {
        Phase::Instantiated => IN_INSTANTIATED,
        Phase::InitializationMode => IN_INITIALIZATION,
        Phase::StepMode => IN_STEP,
        Phase::EventMode => IN_EVENT,
        Phase::ContinuousTimeMode => IN_CONTINUOUS_TIME,
        Phase::Terminated | Phase::Failed | Phase::Fatal => 0,
    }
}

/// Phases in which the variable may be set, as a bit mask.
///
/// FMI 2.0 co-simulation, allowed set calls:
/// - Instantiated: variability != constant with initial exact or approx,
///   and inputs (their start values);
/// - InitializationMode: variability != constant with initial exact, and
///   inputs;
/// - StepMode: inputs and tunable parameters.
///
/// FMI 2.0 model exchange: the same before and during initialisation;
/// - EventMode: inputs and tunable parameters;
/// - ContinuousTimeMode: continuous inputs only.
///
/// Our stricter choice: outputs and the independent variable are never set,
/// even with `initial="exact"`: their values belong to the FMU.
pub(crate) fn settable_phases(v: &ScalarVariable) -> u8 {
    if v.variability == Variability::Constant
        || matches!(v.causality, Causality::Output | Causality::Independent)
    {
        return 0;
    }
    let input = v.causality == Causality::Input;
    let mut mask = 0;
    if input || matches!(v.initial, Some(Initial::Exact | Initial::Approx)) {
        mask |= IN_INSTANTIATED;
    }
    if input || v.initial == Some(Initial::Exact) {
        mask |= IN_INITIALIZATION;
    }
    if input || (v.causality == Causality::Parameter && v.variability == Variability::Tunable) {
        mask |= IN_STEP | IN_EVENT;
    }
    if input && v.variability == Variability::Continuous {
        mask |= IN_CONTINUOUS_TIME;
    }
    mask
}

/// The rule that forbids setting `v` in `phase` (for the error message).
pub(crate) fn set_rule(v: &ScalarVariable, phase: Phase) -> &'static str {
    if v.variability == Variability::Constant {
        return "constants can never be set";
    }
    match v.causality {
        Causality::Output => {
            return "outputs are computed by the FMU and are never set by the importer"
        }
        Causality::Independent => {
            return "the independent variable is advanced by fmi2DoStep or fmi2SetTime only"
        }
        _ => {}
    }
    match phase {
        Phase::Instantiated => {
            "before initialisation only inputs and variables with initial=exact or approx can be set"
        }
        Phase::InitializationMode => {
            "in initialisation mode only inputs and variables with initial=exact can be set"
        }
        Phase::StepMode => "in step mode only inputs and tunable parameters can be set",
        Phase::EventMode => "in event mode only inputs and tunable parameters can be set",
        Phase::ContinuousTimeMode => {
            "in continuous-time mode only continuous inputs can be set (tunable parameters and \
             discrete inputs in event mode)"
        }
        Phase::Terminated | Phase::Failed | Phase::Fatal => {
            "no variable can be set after fmi2Terminate or a failed call (reset first)"
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model_description::{RealVariable, VariableKind};

    fn var(c: Causality, v: Variability, i: Option<Initial>) -> ScalarVariable {
        ScalarVariable {
            name: "x".into(),
            value_reference: 0,
            description: None,
            causality: c,
            variability: v,
            initial: i,
            can_handle_multiple_set_per_time_instant: false,
            kind: VariableKind::Real(RealVariable::default()),
        }
    }

    #[test]
    fn fixed_parameter_is_settable_only_before_step_mode() {
        let m = settable_phases(&var(
            Causality::Parameter,
            Variability::Fixed,
            Some(Initial::Exact),
        ));
        assert_eq!(m, IN_INSTANTIATED | IN_INITIALIZATION);
    }

    #[test]
    fn tunable_parameter_is_settable_in_step_mode() {
        let m = settable_phases(&var(
            Causality::Parameter,
            Variability::Tunable,
            Some(Initial::Exact),
        ));
        assert_eq!(m, IN_INSTANTIATED | IN_INITIALIZATION | IN_STEP | IN_EVENT);
    }

    #[test]
    fn continuous_inputs_are_settable_in_every_active_phase() {
        let m = settable_phases(&var(Causality::Input, Variability::Continuous, None));
        assert_eq!(
            m,
            IN_INSTANTIATED | IN_INITIALIZATION | IN_STEP | IN_EVENT | IN_CONTINUOUS_TIME
        );
    }

    #[test]
    fn discrete_inputs_are_not_settable_in_continuous_time_mode() {
        let m = settable_phases(&var(Causality::Input, Variability::Discrete, None));
        assert_eq!(m, IN_INSTANTIATED | IN_INITIALIZATION | IN_STEP | IN_EVENT);
        let v = var(Causality::Input, Variability::Discrete, None);
        assert!(set_rule(&v, Phase::ContinuousTimeMode).contains("event mode"));
    }

    #[test]
    fn outputs_constants_and_independent_are_never_settable() {
        for v in [
            var(
                Causality::Output,
                Variability::Continuous,
                Some(Initial::Exact),
            ),
            var(
                Causality::Local,
                Variability::Constant,
                Some(Initial::Exact),
            ),
            var(Causality::Independent, Variability::Continuous, None),
        ] {
            assert_eq!(settable_phases(&v), 0, "{v:?}");
        }
    }

    #[test]
    fn approx_local_is_settable_only_when_instantiated() {
        let m = settable_phases(&var(
            Causality::Local,
            Variability::Continuous,
            Some(Initial::Approx),
        ));
        assert_eq!(m, IN_INSTANTIATED);
        let calc = settable_phases(&var(
            Causality::CalculatedParameter,
            Variability::Fixed,
            Some(Initial::Calculated),
        ));
        assert_eq!(calc, 0);
    }
}
