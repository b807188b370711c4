//! The feeder's physical checks ([`FeederParams::validate`]) for every
//! model that has the feeder's variables, whatever simulates it: the native
//! model, the exported FMU (in process or isolated) of any number of TCLs.
//!
//! [`FeederChecks::of`] recognises the feeder by its variables (the FMU's
//! names: `P_ref_height`, ..., `tcl[N].C`, ...) and checks a set of values
//! for them over the model's start values, so a check needs no instance
//! and is the same for every backend. [`CheckedFeeder`] puts the checks in
//! front of another simulator: values set before initialisation are
//! checked together when it initialises, tunable ones (`tcl[N].u`) as they
//! are set. [`with_feeder_checks`] wraps a simulator only if it is the
//! feeder, so generic code can apply it to any model.

use simulator::{Capabilities, SimError, Simulator, StepOutcome, VarId, VariableTable};

use crate::params::{
    tcl_index, FeederParams, FEEDER_PARAMETER_NAMES, TAP_CHANGER_PARAMETER_NAMES,
    TCL_PARAMETER_NAMES,
};
use crate::simulator::to_sim;

/// The parameter of [`FeederParams`] a variable of the model is.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Target {
    /// A feeder-level parameter (`P_ref_height`, ..., `tap_delay`).
    Feeder(&'static str),
    /// `tcl[i+1].<name>`.
    Tcl(usize, &'static str),
}

/// The feeder's parameters as one model names them, with the model's
/// start values: what [`FeederParams::validate`] needs to check values
/// given by variable id.
#[derive(Debug, Clone)]
pub struct FeederChecks {
    /// The parameters at the model's start values.
    start: FeederParams,
    /// Per variable id: the parameter it is, if it is one of the feeder's.
    targets: Vec<Option<Target>>,
}

impl FeederChecks {
    /// The checks for a model with the feeder's variables: every
    /// feeder-level parameter (`P_ref_height`, `P_ref_step`, `t_ref_step`,
    /// `v_min`, `v_max`, `T_v`; the tap changer's if present) and TCLs
    /// `tcl[1]` ... `tcl[n]` (or `tcl1` ... of the scalar model before
    /// arrays), each with every per-TCL parameter. Any other model: `None`.
    pub fn of(table: &VariableTable) -> Option<FeederChecks> {
        let mut targets = vec![None; table.len()];
        let mut n = 0;
        let mut per_tcl = 0;
        let mut feeder = 0;
        for (id, v) in table.iter() {
            let target = match v.name.split_once('.') {
                None => FEEDER_PARAMETER_NAMES
                    .iter()
                    .chain(&TAP_CHANGER_PARAMETER_NAMES)
                    .find(|p| **p == v.name)
                    .copied()
                    .map(Target::Feeder),
                Some((instance, field)) => tcl_index(instance).and_then(|i| {
                    TCL_PARAMETER_NAMES
                        .iter()
                        .find(|p| **p == field)
                        .map(|p| Target::Tcl(i - 1, p))
                }),
            };
            match target {
                Some(Target::Feeder(p)) if FEEDER_PARAMETER_NAMES.contains(&p) => feeder += 1,
                Some(Target::Tcl(i, _)) => {
                    n = n.max(i + 1);
                    per_tcl += 1;
                }
                _ => {}
            }
            targets[id.index()] = target;
        }
        let complete = feeder == FEEDER_PARAMETER_NAMES.len()
            && n > 0
            && per_tcl == n * TCL_PARAMETER_NAMES.len();
        if !complete {
            return None;
        }
        let mut start = FeederParams::new(n);
        for (id, v) in table.iter() {
            if let (Some(target), Some(x)) = (targets[id.index()], v.start) {
                apply(&mut start, target, x);
            }
        }
        Some(FeederChecks { start, targets })
    }

    /// Number of TCLs.
    pub fn n_tcl(&self) -> usize {
        self.start.n_tcl()
    }

    /// The parameters at the model's start values.
    pub fn start(&self) -> &FeederParams {
        &self.start
    }

    /// `values`, applied in order over the model's start values, make
    /// physical sense ([`FeederParams::validate`]); variables that are not
    /// parameters of the feeder are left out. `table` names the variables
    /// in errors.
    pub fn check(&self, table: &VariableTable, values: &[(VarId, f64)]) -> Result<(), SimError> {
        let mut p = self.start.clone();
        for &(id, value) in values {
            self.set(&mut p, table, id, value)?;
        }
        p.validate().map_err(to_sim)
    }

    /// Apply `value` to `params` if `id` is one of the feeder's parameters
    /// (true); a value that is not a finite number is refused.
    fn set(
        &self,
        params: &mut FeederParams,
        table: &VariableTable,
        id: VarId,
        value: f64,
    ) -> Result<bool, SimError> {
        let Some(&Some(target)) = self.targets.get(id.index()) else {
            return Ok(false);
        };
        if !value.is_finite() {
            return Err(SimError::InvalidValue {
                name: table.name(id).to_string(),
                value,
                reason: "not a finite number".into(),
            });
        }
        apply(params, target, value);
        Ok(true)
    }
}

fn apply(params: &mut FeederParams, target: Target, value: f64) {
    match target {
        Target::Feeder(name) => {
            // every feeder-level name is settable and `value` is finite
            let _ = params.set(name, value);
        }
        Target::Tcl(i, name) => {
            params.tcls[i].set(name, value);
        }
    }
}

/// A simulator of the feeder (its FMU) behind the feeder's checks: the
/// values set before [`Simulator::initialize`] are checked together when it
/// initialises, values set during the run (the tunable `tcl[N].u`) as they
/// are set, each before the inner simulator sees them; a refusal names the
/// parameter and the value ([`FeederParams::validate`]).
pub struct CheckedFeeder<S> {
    inner: S,
    checks: FeederChecks,
    /// The feeder's parameters as set since the last reset.
    current: FeederParams,
    /// `current` at [`Simulator::save_snapshot`].
    saved: Option<FeederParams>,
    initialized: bool,
}

impl<S: Simulator> CheckedFeeder<S> {
    /// `inner` behind `checks` (made from `inner`'s variables).
    pub fn new(inner: S, checks: FeederChecks) -> CheckedFeeder<S> {
        CheckedFeeder {
            current: checks.start.clone(),
            inner,
            checks,
            saved: None,
            initialized: false,
        }
    }

    /// The simulator behind the checks.
    pub fn inner(&self) -> &S {
        &self.inner
    }
}

/// `sim` behind the feeder's checks if its variables are the feeder's
/// ([`FeederChecks::of`]), else `sim` as it is.
pub fn with_feeder_checks(sim: Box<dyn Simulator>) -> Box<dyn Simulator> {
    match FeederChecks::of(sim.variables()) {
        Some(checks) => Box::new(CheckedFeeder::new(sim, checks)),
        None => sim,
    }
}

impl<S: Simulator> Simulator for CheckedFeeder<S> {
    fn model_name(&self) -> &str {
        self.inner.model_name()
    }

    fn variables(&self) -> &VariableTable {
        self.inner.variables()
    }

    fn capabilities(&self) -> Capabilities {
        self.inner.capabilities()
    }

    #[inline]
    fn set(&mut self, ids: &[VarId], values: &[f64]) -> Result<(), SimError> {
        let table = self.inner.variables();
        if self.initialized {
            let mut changed: Option<FeederParams> = None;
            for (&id, &value) in ids.iter().zip(values) {
                if self
                    .checks
                    .targets
                    .get(id.index())
                    .is_some_and(Option::is_some)
                {
                    let p = changed.get_or_insert_with(|| self.current.clone());
                    self.checks.set(p, table, id, value)?;
                }
            }
            if let Some(p) = changed {
                p.validate().map_err(to_sim)?;
                self.current = p;
            }
        } else {
            for (&id, &value) in ids.iter().zip(values) {
                self.checks.set(&mut self.current, table, id, value)?;
            }
        }
        self.inner.set(ids, values)
    }

    #[inline]
    fn get(&mut self, ids: &[VarId], out: &mut [f64]) -> Result<(), SimError> {
        self.inner.get(ids, out)
    }

    fn initialize(&mut self, start_time: f64) -> Result<(), SimError> {
        self.current.validate().map_err(to_sim)?;
        self.inner.initialize(start_time)?;
        self.initialized = true;
        Ok(())
    }

    #[inline]
    fn step(&mut self, h: f64) -> Result<StepOutcome, SimError> {
        self.inner.step(h)
    }

    #[inline]
    fn time(&self) -> f64 {
        self.inner.time()
    }

    fn reset(&mut self) -> Result<(), SimError> {
        self.current.clone_from(&self.checks.start);
        self.initialized = false;
        self.inner.reset()
    }

    fn reinstantiate(&mut self) -> Result<(), SimError> {
        self.current.clone_from(&self.checks.start);
        self.initialized = false;
        self.inner.reinstantiate()
    }

    fn save_snapshot(&mut self) -> Result<(), SimError> {
        self.inner.save_snapshot()?;
        self.saved = Some(self.current.clone());
        Ok(())
    }

    fn restore_snapshot(&mut self) -> Result<(), SimError> {
        self.inner.restore_snapshot()?;
        if let Some(saved) = &self.saved {
            self.current.clone_from(saved);
            self.initialized = true;
        }
        Ok(())
    }

    fn check_parameters(&self, values: &[(VarId, f64)]) -> Result<(), SimError> {
        self.checks.check(self.inner.variables(), values)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::NativeFeeder;
    use simulator::{Causality, VarType, Variability, Variable};

    /// A model with the feeder's variables that accepts everything (as an
    /// FMU of the feeder does).
    struct Accepting {
        vars: VariableTable,
        sets: usize,
    }

    impl Simulator for Accepting {
        fn model_name(&self) -> &str {
            "accepting"
        }
        fn variables(&self) -> &VariableTable {
            &self.vars
        }
        fn capabilities(&self) -> Capabilities {
            Capabilities {
                snapshot: true,
                reset: true,
                one_instance_per_process: false,
            }
        }
        fn set(&mut self, ids: &[VarId], _: &[f64]) -> Result<(), SimError> {
            self.sets += ids.len();
            Ok(())
        }
        fn get(&mut self, _: &[VarId], _: &mut [f64]) -> Result<(), SimError> {
            Ok(())
        }
        fn initialize(&mut self, _: f64) -> Result<(), SimError> {
            Ok(())
        }
        fn step(&mut self, _: f64) -> Result<StepOutcome, SimError> {
            Ok(StepOutcome::Continue)
        }
        fn time(&self) -> f64 {
            0.0
        }
        fn reset(&mut self) -> Result<(), SimError> {
            Ok(())
        }
        fn reinstantiate(&mut self) -> Result<(), SimError> {
            Ok(())
        }
        fn save_snapshot(&mut self) -> Result<(), SimError> {
            Ok(())
        }
        fn restore_snapshot(&mut self) -> Result<(), SimError> {
            Ok(())
        }
    }

    fn feeder_like(n: usize) -> Box<dyn Simulator> {
        let vars = NativeFeeder::new(n).variables().clone();
        with_feeder_checks(Box::new(Accepting { vars, sets: 0 }))
    }

    #[test]
    fn the_feeder_is_recognised_by_its_variables_for_any_size() {
        for n in [1, 20, 150] {
            let checks = FeederChecks::of(NativeFeeder::new(n).variables()).unwrap();
            assert_eq!(checks.n_tcl(), n);
            assert_eq!(checks.start(), &FeederParams::new(n));
        }
        // a TCL without one of its parameters, or no feeder-level ones: not the feeder
        let all: Vec<Variable> = NativeFeeder::new(3)
            .variables()
            .iter()
            .map(|(_, v)| v.clone())
            .collect();
        let without = |name: &str| {
            VariableTable::new(all.iter().filter(|v| v.name != name).cloned().collect())
        };
        assert!(FeederChecks::of(&without("tcl[2].C")).is_none());
        assert!(FeederChecks::of(&without("T_v")).is_none());
        assert!(FeederChecks::of(&without("tap_step")).is_some());
        let other = VariableTable::new(vec![Variable {
            name: "x".into(),
            causality: Causality::Parameter,
            variability: Variability::Fixed,
            var_type: VarType::Real,
            start: Some(1.0),
            description: None,
        }]);
        assert!(FeederChecks::of(&other).is_none());
        let sim: Box<dyn Simulator> = Box::new(Accepting {
            vars: other,
            sets: 0,
        });
        let id = sim.variables().lookup("x").unwrap();
        let sim = with_feeder_checks(sim);
        assert!(sim.check_parameters(&[(id, -1.0)]).is_ok(), "not wrapped");
    }

    #[test]
    fn start_values_come_from_the_model() {
        let mut all: Vec<Variable> = NativeFeeder::new(2)
            .variables()
            .iter()
            .map(|(_, v)| v.clone())
            .collect();
        for v in &mut all {
            if v.name == "tcl[2].theta_max" {
                v.start = Some(30.0);
            }
        }
        let table = VariableTable::new(all);
        let checks = FeederChecks::of(&table).unwrap();
        let theta_min = table.lookup("tcl[2].theta_min").unwrap();
        // 25 is above the default upper edge, below this model's
        checks.check(&table, &[(theta_min, 25.0)]).unwrap();
        let e = checks.check(&table, &[(theta_min, 31.0)]).unwrap_err();
        assert!(e.to_string().contains("tcl[2].theta_min = 31"), "{e}");
    }

    #[test]
    fn checked_feeder_refuses_what_was_set_when_it_initialises() {
        let mut sim = feeder_like(150);
        let t = sim.variables().clone();
        let c = t.lookup("tcl[150].C").unwrap();
        let e = sim.check_parameters(&[(c, -2.0)]).unwrap_err().to_string();
        assert_eq!(e, "invalid value -2 for `tcl[150].C`: must be > 0");
        sim.set(&[c], &[-2.0]).unwrap();
        let e = sim.initialize(0.0).unwrap_err().to_string();
        assert!(e.contains("`tcl[150].C`"), "{e}");
        // a reset forgets the values set
        sim.reset().unwrap();
        sim.initialize(0.0).unwrap();
        // pairs: v_min above v_max, whatever the order of the sets
        sim.reset().unwrap();
        let (lo, hi) = (t.lookup("v_min").unwrap(), t.lookup("v_max").unwrap());
        sim.set(&[lo, hi], &[1.2, 1.3]).unwrap();
        sim.initialize(0.0).unwrap();
        sim.reset().unwrap();
        sim.set(&[lo], &[1.2]).unwrap();
        let e = sim.initialize(0.0).unwrap_err().to_string();
        assert!(e.contains("`v_max`") && e.contains("v_min = 1.2"), "{e}");
        // non-finite values never reach the model
        sim.reset().unwrap();
        assert!(sim.set(&[c], &[f64::NAN]).is_err());
    }

    #[test]
    fn checked_feeder_refuses_a_tunable_value_during_the_run() {
        let mut sim = feeder_like(3);
        let t = sim.variables().clone();
        let u = t.lookup("tcl[2].u").unwrap();
        let k = t.lookup("k_in").unwrap();
        sim.initialize(0.0).unwrap();
        sim.save_snapshot().unwrap();
        sim.set(&[k, u], &[2.0, 0.5]).unwrap();
        let e = sim.set(&[u], &[1.5]).unwrap_err().to_string();
        assert!(e.contains("`tcl[2].u`") && e.contains("[0, 1]"), "{e}");
        sim.restore_snapshot().unwrap();
        sim.set(&[u], &[1.0]).unwrap();
    }
}
