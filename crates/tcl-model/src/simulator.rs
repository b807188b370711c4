//! The native feeder as a [`simulator::Simulator`], with the FMU's variable
//! names, causalities and declaration order (`modelica/TCLGrid.mo` exported
//! by our exporter: `tcl[7].u`), so an environment file written for the
//! feeder FMU runs unchanged on `simulator = "native-feeder"`. The scalar
//! names of FMUs exported before arrays (`tcl7.u`) are accepted as aliases.
//!
//! Differences from the `TCLGrid.Feeder` FMU (docs/model.md): the tap
//! changer's parameters `tap_step` and `tap_delay` are here too (after
//! `T_v`; in Modelica they belong to the separate model
//! `TCLGrid.TapFeeder`), and of the parameters only `tcl[N].u` is
//! *tunable* (settable during a run, so an environment file can re-draw it
//! every `T_u` seconds, `[resample]`, as on the FMU, where more parameters
//! are tunable: docs/model.md, "Tunable parameters").

use simulator::{
    Capabilities, Causality, SimError, Simulator, StepOutcome, VarId, VarType, Variability,
    Variable, VariableTable,
};

use crate::checks::FeederChecks;
use crate::error::ModelError;
use crate::feeder::Feeder;
use crate::params::{
    FeederParams, FEEDER_PARAMETER_NAMES, TAP_CHANGER_PARAMETER_NAMES, TCL_PARAMETER_NAMES,
};

/// What a variable id stands for in the native model.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Slot {
    K,
    /// A parameter, set by name through [`FeederParams::set`].
    Parameter,
    /// `tcl[i+1].u`: a parameter that stays settable during the run.
    U(usize),
    TclP(usize),
    PTotal,
    PRef,
    V,
    VSet,
    TclV(usize),
    Theta(usize),
    On(usize),
}

/// The native feeder behind the named-variable interface.
#[derive(Debug, Clone)]
pub struct NativeFeeder {
    feeder: Feeder,
    n: usize,
    vars: VariableTable,
    slots: Vec<Slot>,
    k_start: f64,
    initialized: bool,
    snapshot: Option<Box<Feeder>>,
}

fn var(
    name: String,
    causality: Causality,
    variability: Variability,
    var_type: VarType,
    start: Option<f64>,
) -> Variable {
    Variable {
        name,
        causality,
        variability,
        var_type,
        start,
        description: None,
    }
}

/// A model error in the simulator interface's terms.
pub(crate) fn to_sim(e: ModelError) -> SimError {
    match e {
        ModelError::InvalidValue {
            name,
            value,
            reason,
        } => SimError::InvalidValue {
            name,
            value,
            reason,
        },
        ModelError::UnknownParameter { name, hint } => SimError::UnknownVariable { name, hint },
        ModelError::Simulation { time, message } => SimError::Simulation {
            time,
            message,
            source: None,
        },
        ModelError::Other(m) => SimError::Other(m),
    }
}

impl NativeFeeder {
    /// The `docs/model.md` feeder of `n` TCLs (20: the paper's), not yet initialised.
    pub fn new(n: usize) -> Self {
        let defaults = FeederParams::new(n);
        let (c, v) = (Causality::Parameter, Variability::Fixed);
        let mut vars = Vec::new();
        let mut slots = Vec::new();
        let mut push = |v: Variable, s: Slot| {
            vars.push(v);
            slots.push(s);
        };
        push(
            var(
                "k_in".into(),
                Causality::Input,
                Variability::Continuous,
                VarType::Real,
                Some(0.0),
            ),
            Slot::K,
        );
        for p in FEEDER_PARAMETER_NAMES
            .iter()
            .chain(&TAP_CHANGER_PARAMETER_NAMES)
        {
            let start = defaults.get(p).ok();
            push(
                var((*p).into(), c, v, VarType::Real, start),
                Slot::Parameter,
            );
        }
        let local =
            |name: String, vt| var(name, Causality::Local, Variability::Continuous, vt, None);
        for i in 0..n {
            push(
                local(format!("tcl[{}].P", i + 1), VarType::Real),
                Slot::TclP(i),
            );
        }
        let output = |name: &str, start| {
            var(
                name.into(),
                Causality::Output,
                Variability::Continuous,
                VarType::Real,
                start,
            )
        };
        push(output("P_total", None), Slot::PTotal);
        push(output("P_ref", None), Slot::PRef);
        push(output("v", Some(1.0)), Slot::V);
        push(local("v_set".into(), VarType::Real), Slot::VSet);
        for i in 0..n {
            for p in TCL_PARAMETER_NAMES {
                let name = format!("tcl[{}].{p}", i + 1);
                let vt = if p == "on_start" {
                    VarType::Boolean
                } else {
                    VarType::Real
                };
                let start = defaults.get(&name).ok();
                if p == "u" {
                    let tunable = var(name, c, Variability::Tunable, vt, start);
                    push(tunable, Slot::U(i));
                } else {
                    push(var(name, c, v, vt, start), Slot::Parameter);
                }
            }
            push(
                local(format!("tcl[{}].v", i + 1), VarType::Real),
                Slot::TclV(i),
            );
            push(
                local(format!("tcl[{}].theta", i + 1), VarType::Real),
                Slot::Theta(i),
            );
            push(
                var(
                    format!("tcl[{}].on", i + 1),
                    Causality::Local,
                    Variability::Discrete,
                    VarType::Boolean,
                    None,
                ),
                Slot::On(i),
            );
        }
        let mut table = VariableTable::new(vars);
        let aliases: Vec<(String, VarId)> = table
            .iter()
            .filter_map(|(id, v)| {
                let rest = v.name.strip_prefix("tcl[")?;
                let (idx, field) = rest.split_once("].")?;
                Some((format!("tcl{idx}.{field}"), id))
            })
            .collect();
        for (alias, id) in aliases {
            table.add_alias(alias, id);
        }
        let mut feeder = Feeder::new(defaults);
        feeder.record_events(false);
        NativeFeeder {
            feeder,
            n,
            vars: table,
            slots,
            k_start: 0.0,
            initialized: false,
            snapshot: None,
        }
    }

    /// The feeder model itself.
    pub fn feeder(&self) -> &Feeder {
        &self.feeder
    }

    /// Keep the model's log of switching events ([`Feeder::events`]): off
    /// by default, since an environment never reads it and it grows with
    /// the run.
    pub fn record_events(&mut self, on: bool) {
        self.feeder.record_events(on);
    }

    fn value(&self, id: VarId) -> Result<f64, SimError> {
        let f = &self.feeder;
        Ok(match self.slots[id.index()] {
            Slot::PTotal => f.p_total(),
            Slot::PRef => f.p_ref(),
            Slot::V | Slot::TclV(_) => f.outputs_v(),
            Slot::K => f.k(),
            Slot::Parameter => f.params().get(self.vars.name(id)).map_err(to_sim)?,
            Slot::U(i) => f.params().tcls[i].u,
            Slot::TclP(i) => f.tcl_power(i),
            Slot::VSet => {
                let p = f.params();
                let o = f.outputs();
                p.v_max
                    .min(p.v_min.max(1.0 + f.k() * (o.p_ref - o.p_total)))
            }
            Slot::Theta(i) => f.theta()[i],
            Slot::On(i) => f64::from(u8::from(f.on()[i])),
        })
    }
}

impl Simulator for NativeFeeder {
    fn model_name(&self) -> &str {
        "TCLGrid.Feeder (native)"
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

    #[inline]
    fn set(&mut self, ids: &[VarId], values: &[f64]) -> Result<(), SimError> {
        for (&id, &value) in ids.iter().zip(values) {
            match self.slots[id.index()] {
                Slot::K if self.initialized => self.feeder.set_k(value).map_err(to_sim)?,
                Slot::K => {
                    if !(value.is_finite() && value >= 0.0) {
                        return Err(SimError::InvalidValue {
                            name: "k_in".into(),
                            value,
                            reason: "the controller gain must be finite and >= 0".into(),
                        });
                    }
                    self.k_start = value;
                }
                Slot::U(i) if self.initialized => self.feeder.set_u(i, value).map_err(to_sim)?,
                Slot::Parameter | Slot::U(_) if !self.initialized => {
                    let name = self.vars.name(id).to_string();
                    self.feeder.params_mut().set(&name, value).map_err(to_sim)?;
                }
                _ => {
                    let v = self.vars.get(id);
                    return Err(SimError::NotSettable {
                        name: v.name.clone(),
                        causality: v.causality,
                        variability: v.variability,
                        when: if self.initialized {
                            "after initialisation"
                        } else {
                            "at all"
                        },
                    });
                }
            }
        }
        Ok(())
    }

    #[inline]
    fn get(&mut self, ids: &[VarId], out: &mut [f64]) -> Result<(), SimError> {
        for (&id, o) in ids.iter().zip(out.iter_mut()) {
            *o = self.value(id)?;
        }
        Ok(())
    }

    fn initialize(&mut self, start_time: f64) -> Result<(), SimError> {
        if start_time != 0.0 {
            return Err(SimError::Unsupported {
                operation: "initialisation",
                reason: format!("at t = {start_time}: the native feeder starts at t = 0"),
            });
        }
        self.feeder.reset(None).map_err(to_sim)?;
        self.feeder.set_k(self.k_start).map_err(to_sim)?;
        self.initialized = true;
        Ok(())
    }

    #[inline]
    fn step(&mut self, h: f64) -> Result<StepOutcome, SimError> {
        if !self.initialized {
            return Err(SimError::Other("step before initialize".into()));
        }
        self.feeder.advance(h).map_err(to_sim)?;
        Ok(StepOutcome::Continue)
    }

    #[inline]
    fn time(&self) -> f64 {
        self.feeder.time()
    }

    fn reset(&mut self) -> Result<(), SimError> {
        *self.feeder.params_mut() = FeederParams::new(self.n);
        self.k_start = 0.0;
        self.initialized = false;
        Ok(())
    }

    fn reinstantiate(&mut self) -> Result<(), SimError> {
        let snapshot = self.snapshot.take();
        *self = NativeFeeder::new(self.n);
        drop(snapshot);
        Ok(())
    }

    fn save_snapshot(&mut self) -> Result<(), SimError> {
        match &mut self.snapshot {
            Some(s) => (**s).clone_from(&self.feeder),
            None => self.snapshot = Some(Box::new(self.feeder.clone())),
        }
        Ok(())
    }

    /// The feeder's physical checks ([`FeederParams::validate`]) over
    /// this model's start values; [`Simulator::initialize`] applies the
    /// same checks to what was set.
    fn check_parameters(&self, values: &[(VarId, f64)]) -> Result<(), SimError> {
        match FeederChecks::of(&self.vars) {
            Some(checks) => checks.check(&self.vars, values),
            None => Ok(()),
        }
    }

    fn restore_snapshot(&mut self) -> Result<(), SimError> {
        let s = self
            .snapshot
            .as_ref()
            .ok_or_else(|| SimError::Other("restore_snapshot before save_snapshot".into()))?;
        self.feeder.clone_from(s);
        self.initialized = true;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_order_follow_the_feeder_fmu() {
        let f = NativeFeeder::new(20);
        let t = f.variables();
        assert_eq!(t.name(VarId(0)), "k_in");
        let u = t.expand("tcl*.u");
        assert_eq!(u.len(), 20);
        // native-only parameters follow the FMU's feeder parameters
        let tap = t.lookup("tap_step").unwrap();
        assert_eq!(t.name(VarId(tap.0 - 1)), "T_v");
        assert_eq!(t.name(u[1]), "tcl[2].u");
        assert_eq!(t.name(u[9]), "tcl[10].u");
        assert_eq!(t.lookup("tcl[7].u").unwrap(), t.lookup("tcl7.u").unwrap());
        assert_eq!(t.expand("tcl[*].u").len(), 20);
        assert_eq!(
            t.get(t.lookup("P_total").unwrap()).causality,
            Causality::Output
        );
        assert!(t
            .lookup("P_totl")
            .unwrap_err()
            .to_string()
            .contains("P_total"));
    }

    #[test]
    fn same_trajectory_as_the_feeder_model() {
        let mut sim = NativeFeeder::new(20);
        let mut old = Feeder::new(FeederParams::default());
        let t = sim.variables().clone();
        let us = t.expand("tcl*.u");
        let draws = crate::params::stochastic_u(5, 20);
        sim.set(&us, &draws).unwrap();
        let k = t.lookup("k_in").unwrap();
        sim.initialize(0.0).unwrap();
        old.reset(Some(5)).unwrap();
        let out = [
            t.lookup("P_total").unwrap(),
            t.lookup("P_ref").unwrap(),
            t.lookup("v").unwrap(),
        ];
        let mut y = [0.0; 3];
        for i in 0..50 {
            let kv = [0.1, 2.0, 7.0][i % 3];
            sim.set(&[k], &[kv]).unwrap();
            old.set_k(kv).unwrap();
            assert_eq!(sim.step(1.0).unwrap(), StepOutcome::Continue);
            old.advance(1.0).unwrap();
            sim.get(&out, &mut y).unwrap();
            let o = old.outputs();
            assert_eq!(y, [o.p_total, o.p_ref, o.v]);
        }
        // Parameters are fixed during a run except the tunable u (a
        // sample-and-hold noise source); reset restores the defaults.
        let c1 = t.lookup("tcl[1].C").unwrap();
        assert!(sim.set(&[c1], &[2.5]).is_err());
        assert_eq!(t.get(us[0]).variability, Variability::Tunable);
        sim.set(&[us[0]], &[0.5]).unwrap();
        let mut u_now = [0.0];
        sim.get(&[us[0]], &mut u_now).unwrap();
        assert_eq!(u_now, [0.5]);
        assert!(sim.set(&[us[0]], &[-5.0]).is_err(), "tau would be negative");
        sim.reset().unwrap();
        let mut u0 = [1.0];
        sim.initialize(0.0).unwrap();
        sim.get(&[us[0]], &mut u0).unwrap();
        assert_eq!(u0, [0.0]);
    }

    #[test]
    fn snapshot_restores_the_initial_state() {
        let mut sim = NativeFeeder::new(4);
        sim.initialize(0.0).unwrap();
        sim.save_snapshot().unwrap();
        let p = sim.variables().lookup("P_total").unwrap();
        let mut a = [0.0];
        sim.get(&[p], &mut a).unwrap();
        let _ = sim.step(3.0).unwrap();
        sim.restore_snapshot().unwrap();
        let mut b = [0.0];
        sim.get(&[p], &mut b).unwrap();
        assert_eq!(a, b);
        assert_eq!(sim.time(), 0.0);
    }
}
