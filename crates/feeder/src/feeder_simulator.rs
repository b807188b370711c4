//! The feeder's naming and protocol over any [`Simulator`] whose variables
//! are the feeder's: the native model ([`tcl_model::NativeFeeder`]) or the
//! exported feeder FMU ([`fmu_simulator::FmuSimulator`]), so `tclrl
//! simulate` and the parity tests drive both through one type.
//!
//! It knows the feeder by name only (input `k_in`, outputs `P_total`,
//! `P_ref`, `v`, per-TCL variables `tcl[N].<name>`, or `tclN.<name>` in
//! FMUs of the scalar model before arrays), so any model exposing that
//! interface works, whatever its number of TCLs. Parameters are set under
//! either naming, and a bare TCL parameter name (`C`) sets it on every TCL.
//!
//! Parameters set here are kept and applied again at every
//! [`FeederSimulator::reset`] (a simulator's reset forgets them), after the
//! feeder's physical checks ([`tcl_model::FeederChecks`]).

use std::collections::BTreeMap;

use fmu_simulator::FmuSimulator;
use simulator::{Causality, SimError, Simulator, StepOutcome, VarId, VariableTable};
use tcl_model::{stochastic_u, FeederChecks, Outputs, SwitchEvent};

/// Log category under which the exporter's FMUs report discrete changes, in
/// the form `event at t=<time>: <name> = <value>`.
pub const EVENT_LOG_CATEGORY: &str = "logEvents";

/// Errors of a [`FeederSimulator`].
#[derive(Debug, thiserror::Error)]
pub enum FeederSimulatorError {
    #[error("the model is not a TCL feeder: no variable `{0}`")]
    NotAFeeder(String),
    #[error("unknown parameter `{name}`{hint}")]
    UnknownParameter { name: String, hint: String },
    #[error("the model ended the simulation itself at t = {time}")]
    Terminated { time: f64 },
    #[error(transparent)]
    Simulator(#[from] SimError),
}

/// How the model names its TCL instances.
#[derive(Debug, Clone, Copy, PartialEq)]
enum TclNaming {
    /// `tcl[7].theta` (arrays of components, this project's exporter)
    Array,
    /// `tcl7.theta` (the scalar model before arrays)
    Scalar,
}

impl TclNaming {
    fn instance(self, i: usize) -> String {
        match self {
            TclNaming::Array => format!("tcl[{i}]"),
            TclNaming::Scalar => format!("tcl{i}"),
        }
    }
}

/// The feeder on simulator `S`, driven by the feeder's names.
pub struct FeederSimulator<S: Simulator> {
    sim: S,
    n_tcl: usize,
    naming: TclNaming,
    k_in: VarId,
    outputs: [VarId; 3],
    theta: Vec<VarId>,
    on: Vec<VarId>,
    u: Vec<VarId>,
    /// Values set through [`FeederSimulator::set_parameter`], applied at
    /// every reset.
    overrides: BTreeMap<VarId, f64>,
    checks: Option<FeederChecks>,
    initialised: bool,
}

impl<S: Simulator> FeederSimulator<S> {
    /// The feeder on `sim` (not yet initialised: call
    /// [`FeederSimulator::reset`] first).
    pub fn new(sim: S) -> Result<Self, FeederSimulatorError> {
        let table = sim.variables();
        let naming = [TclNaming::Array, TclNaming::Scalar]
            .into_iter()
            .find(|n| table.find(&format!("{}.theta", n.instance(1))).is_some())
            .ok_or_else(|| FeederSimulatorError::NotAFeeder("tcl[1].theta".into()))?;
        let mut n_tcl = 0;
        while table
            .find(&format!("{}.theta", naming.instance(n_tcl + 1)))
            .is_some()
        {
            n_tcl += 1;
        }
        let id = |name: String| {
            table
                .find(&name)
                .ok_or(FeederSimulatorError::NotAFeeder(name))
        };
        let per_tcl = |member: &str| {
            (1..=n_tcl)
                .map(|i| id(format!("{}.{member}", naming.instance(i))))
                .collect::<Result<Vec<_>, _>>()
        };
        Ok(Self {
            k_in: id("k_in".into())?,
            outputs: [id("P_total".into())?, id("P_ref".into())?, id("v".into())?],
            theta: per_tcl("theta")?,
            on: per_tcl("on")?,
            u: per_tcl("u")?,
            checks: FeederChecks::of(table),
            sim,
            n_tcl,
            naming,
            overrides: BTreeMap::new(),
            initialised: false,
        })
    }

    /// Number of TCLs in the feeder.
    pub fn n_tcl(&self) -> usize {
        self.n_tcl
    }

    /// The simulator underneath.
    pub fn simulator(&self) -> &S {
        &self.sim
    }

    /// The simulator underneath, for anything this type does not cover.
    pub fn simulator_mut(&mut self) -> &mut S {
        &mut self.sim
    }

    /// Set a parameter by the feeder's names; takes effect at the next
    /// [`FeederSimulator::reset`] and stays set across resets.
    pub fn set_parameter(&mut self, name: &str, value: f64) -> Result<(), FeederSimulatorError> {
        if !value.is_finite() {
            return Err(SimError::InvalidValue {
                name: name.to_string(),
                value,
                reason: "not a finite number".to_string(),
            }
            .into());
        }
        for id in self.resolve(name)? {
            self.overrides.insert(id, value);
        }
        Ok(())
    }

    /// Restart at t = 0 with the parameters set so far and `k_in = 0`.
    /// With `Some(seed)`, first set every `tcl[N].u` to
    /// [`stochastic_u`]`(seed, n)` (the stochastic case); with `None` the
    /// `u` parameters keep their values (0 by default: deterministic).
    pub fn reset(&mut self, stochastic_seed: Option<u64>) -> Result<(), FeederSimulatorError> {
        if let Some(seed) = stochastic_seed {
            for (&id, u) in self.u.iter().zip(stochastic_u(seed, self.n_tcl)) {
                self.overrides.insert(id, u);
            }
        }
        let (ids, values): (Vec<VarId>, Vec<f64>) =
            self.overrides.iter().map(|(id, x)| (*id, *x)).unzip();
        if let Some(checks) = &self.checks {
            let pairs: Vec<(VarId, f64)> = self.overrides.iter().map(|(i, x)| (*i, *x)).collect();
            checks.check(self.sim.variables(), &pairs)?;
        }
        if self.initialised {
            self.sim.reset()?;
            self.initialised = false;
        }
        self.sim.set(&ids, &values)?;
        self.sim.set(&[self.k_in], &[0.0])?;
        self.sim.initialize(0.0)?;
        self.initialised = true;
        Ok(())
    }

    /// Set the controller gain `k_in` for the following steps.
    pub fn set_k(&mut self, k: f64) -> Result<(), FeederSimulatorError> {
        Ok(self.sim.set(&[self.k_in], &[k])?)
    }

    /// Advance by one communication step `h` (> 0).
    pub fn step(&mut self, h: f64) -> Result<(), FeederSimulatorError> {
        match self.sim.step(h)? {
            StepOutcome::Continue => Ok(()),
            StepOutcome::Terminated => Err(FeederSimulatorError::Terminated {
                time: self.sim.time(),
            }),
        }
    }

    /// Current simulation time.
    pub fn time(&self) -> f64 {
        self.sim.time()
    }

    /// APL, RPL and voltage at the current time.
    pub fn outputs(&mut self) -> Result<Outputs, FeederSimulatorError> {
        let mut y = [0.0; 3];
        self.sim.get(&self.outputs, &mut y)?;
        Ok(Outputs {
            p_total: y[0],
            p_ref: y[1],
            v: y[2],
        })
    }

    /// Temperatures of all TCLs at the current time.
    pub fn temperatures(&mut self) -> Result<Vec<f64>, FeederSimulatorError> {
        let mut out = vec![0.0; self.n_tcl];
        self.sim.get(&self.theta, &mut out)?;
        Ok(out)
    }

    /// Switch states of all TCLs at the current time.
    pub fn switch_states(&mut self) -> Result<Vec<bool>, FeederSimulatorError> {
        let mut out = vec![0.0; self.n_tcl];
        self.sim.get(&self.on, &mut out)?;
        Ok(out.into_iter().map(|x| x != 0.0).collect())
    }

    /// Set every `tcl[N].u` during a run (the tunable noise source).
    pub fn set_u(&mut self, u: &[f64]) -> Result<(), FeederSimulatorError> {
        Ok(self.sim.set(&self.u, u)?)
    }

    /// The parameters `name` stands for: a parameter of the model (or an
    /// alias), `tcl3.C` for `tcl[3].C` and the other way round, or a bare
    /// TCL parameter name for that parameter of every TCL.
    fn resolve(&self, name: &str) -> Result<Vec<VarId>, FeederSimulatorError> {
        let table = self.sim.variables();
        let parameter = |n: &str| table.find(n).filter(|&id| is_parameter(table, id));
        if let Some(id) = parameter(name) {
            return Ok(vec![id]);
        }
        if let Some((inst, member)) = name.split_once('.') {
            if let Some(i) = tcl_model::params::tcl_index(inst) {
                if let Some(id) = parameter(&format!("{}.{member}", self.naming.instance(i))) {
                    return Ok(vec![id]);
                }
            }
        } else {
            let per_tcl: Vec<VarId> = (1..=self.n_tcl)
                .filter_map(|i| parameter(&format!("{}.{name}", self.naming.instance(i))))
                .collect();
            if self.n_tcl > 0 && per_tcl.len() == self.n_tcl {
                return Ok(per_tcl);
            }
        }
        Err(FeederSimulatorError::UnknownParameter {
            name: name.to_string(),
            hint: self.unknown_hint(name),
        })
    }

    /// What to suggest for an unknown parameter: for a known TCL with a
    /// misspelt parameter, that TCL's parameters in the user's spelling.
    fn unknown_hint(&self, name: &str) -> String {
        if name == "k_in" {
            return " (k_in is the controller input: set it with set_k)".to_string();
        }
        let table = self.sim.variables();
        let first = format!("{}.", self.naming.instance(1));
        let members: Vec<&str> = table
            .iter()
            .filter(|(id, _)| is_parameter(table, *id))
            .filter_map(|(_, v)| v.name.strip_prefix(first.as_str()))
            .collect();
        match name
            .split_once('.')
            .filter(|(inst, _)| tcl_model::params::tcl_index(inst).is_some_and(|i| i <= self.n_tcl))
        {
            Some((inst, p)) => did_you_mean::hint(
                name,
                members
                    .iter()
                    .filter(|q| **q != p)
                    .map(|q| format!("{inst}.{q}")),
            ),
            None => did_you_mean::hint(
                name,
                table
                    .iter()
                    .filter(|(id, _)| is_parameter(table, *id))
                    .map(|(_, v)| v.name.clone())
                    .chain(members.iter().map(|m| m.to_string())),
            ),
        }
    }
}

fn is_parameter(table: &VariableTable, id: VarId) -> bool {
    table.get(id).causality == Causality::Parameter
}

impl FeederSimulator<FmuSimulator> {
    /// Ask the FMU to log its switching events (the exporter's
    /// `logEvents`), read by [`Self::take_events`]; call after each reset.
    pub fn log_events(&mut self, on: bool) -> Result<(), FeederSimulatorError> {
        let time = self.time();
        fmi2::Stepper::set_debug_logging(self.sim.instance_mut()?, on, &[EVENT_LOG_CATEGORY])
            .map_err(|e| SimError::Simulation {
                time,
                message: error_text::chain(&e),
                source: Some(Box::new(e)),
            })?;
        Ok(())
    }

    /// The switching events the FMU logged since the last call.
    pub fn take_events(&mut self) -> Result<Vec<SwitchEvent>, FeederSimulatorError> {
        let log = match self.sim.instance_mut()? {
            me_driver::AnyInstance::CoSimulation(cs) => cs.take_log(),
            me_driver::AnyInstance::ModelExchange(_) => Vec::new(),
        };
        Ok(log
            .iter()
            .filter_map(|record| parse_event(&record.message))
            .collect())
    }
}

/// Parse `event at t=<time>: tcl[N].on = <true|false>` (or `tclN.on`).
fn parse_event(message: &str) -> Option<SwitchEvent> {
    let rest = message.strip_prefix("event at t=")?;
    let (time, rest) = rest.split_once(": ")?;
    let (name, value) = rest.split_once(" = ")?;
    let tcl = tcl_model::params::tcl_index(name.strip_suffix(".on")?)?;
    let on = match value.trim() {
        "true" => true,
        "false" => false,
        _ => return None,
    };
    Some(SwitchEvent {
        time: time.parse().ok()?,
        tcl,
        on,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use tcl_model::NativeFeeder;

    #[test]
    fn parses_event_messages_of_the_exporter() {
        let e = parse_event("event at t=12.345678901234567: tcl[7].on = true").unwrap();
        assert_eq!(e.tcl, 7);
        assert!(e.on);
        assert_eq!(e.time, 12.345678901234567);
        let e = parse_event("event at t=1.5: tcl12.on = false").unwrap();
        assert_eq!((e.tcl, e.on), (12, false));
        assert!(parse_event("event at t=1: tcl[07].on = true").is_none());
        assert!(parse_event("event at t=1: v_set = 2").is_none());
        assert!(parse_event("something else").is_none());
    }

    #[test]
    fn parameters_resolve_under_every_feeder_spelling() {
        let mut f = FeederSimulator::new(NativeFeeder::new(20)).unwrap();
        assert_eq!(f.n_tcl(), 20);
        f.set_parameter("tcl3.C", 2.5).unwrap();
        f.set_parameter("tcl[4].C", 2.6).unwrap();
        f.set_parameter("theta_a", 31.0).unwrap();
        f.reset(None).unwrap();
        let p = f.simulator().feeder().params();
        assert_eq!((p.tcls[2].C, p.tcls[3].C), (2.5, 2.6));
        assert!(p.tcls.iter().all(|t| t.theta_a == 31.0));
        for (name, expected) in [
            ("nonsense", "unknown parameter `nonsense`"),
            ("k_in", "(k_in is the controller input"),
            ("tcl3.thta_a", "`tcl3.theta_a`"),
            ("thta_a", "`theta_a`"),
            ("P_total", "unknown parameter `P_total`"),
            ("tcl21.C", "unknown parameter `tcl21.C`"),
        ] {
            let e = f.set_parameter(name, 1.0).unwrap_err().to_string();
            assert!(e.contains(expected), "{name}: {e}");
        }
        let e = f.set_parameter("C", f64::NAN).unwrap_err().to_string();
        assert!(e.contains("not a finite number"), "{e}");
    }

    #[test]
    fn parameters_stay_set_across_resets_and_are_checked_at_each() {
        let mut f = FeederSimulator::new(NativeFeeder::new(3)).unwrap();
        f.set_parameter("P_ref_height", 0.5).unwrap();
        f.reset(Some(4)).unwrap();
        f.set_k(2.0).unwrap();
        f.step(1.0).unwrap();
        f.reset(None).unwrap();
        assert_eq!(f.time(), 0.0);
        assert_eq!(f.outputs().unwrap().p_ref, 0.5);
        let u: Vec<f64> = f
            .simulator()
            .feeder()
            .params()
            .tcls
            .iter()
            .map(|t| t.u)
            .collect();
        assert_eq!(u, stochastic_u(4, 3), "the seeded draw stays set");
        f.set_parameter("C", -1.0).unwrap();
        let e = f.reset(None).unwrap_err().to_string();
        assert_eq!(e, "invalid value -1 for `tcl[1].C`: must be > 0");
    }
}
