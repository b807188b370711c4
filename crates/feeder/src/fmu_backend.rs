//! [`tcl_model::Backend`] over an exported feeder FMU, stepped through the
//! `fmi2` importer (`tclrl simulate`).
//!
//! The adapter knows the feeder's FMU interface by name only (input `k_in`,
//! outputs `P_total`, `P_ref`, `v`, per-TCL variables `tcl[N].<name>`, or
//! `tclN.<name>` in FMUs of the scalar model before arrays), so any FMU
//! exposing that interface works, whichever tool exported it and whatever
//! its number of TCLs. Parameters can be set under either naming.
//!
//! A reset is `fmi2Reset` followed by re-applying every parameter set so far
//! (the FMU forgets them on reset) and a fresh initialisation at t = 0.

use std::collections::BTreeMap;

use fmi2::{CoSimulationInstance, Fmi2Error, Fmu};
use fmu_simulator::variable_table;
use tcl_model::{stochastic_u, Backend, BackendError, Outputs, SwitchEvent};

/// Log category under which the exporter's FMUs report discrete changes, in
/// the form `event at t=<time>: <name> = <value>`.
pub const EVENT_LOG_CATEGORY: &str = "logEvents";

/// Errors building an [`FmuBackend`].
#[derive(Debug, thiserror::Error)]
pub enum FmuBackendError {
    #[error(transparent)]
    Fmi(#[from] Fmi2Error),
    #[error("the FMU is not a TCL feeder: {0}")]
    NotAFeeder(String),
}

/// A parameter value as it must be passed to the FMU.
#[derive(Debug, Clone, Copy, PartialEq)]
enum ParamValue {
    Real(f64),
    Boolean(bool),
}

#[derive(Debug, Clone, Copy)]
struct ParamRef {
    vr: u32,
    boolean: bool,
}

/// How the FMU names its TCL instances.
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

/// The feeder FMU as a [`Backend`].
pub struct FmuBackend {
    instance: CoSimulationInstance,
    n_tcl: usize,
    naming: TclNaming,
    vr_k: u32,
    vr_outputs: [u32; 3],
    vr_theta: Vec<u32>,
    vr_on: Vec<u32>,
    /// Every parameter of the FMU, by name.
    parameters: BTreeMap<String, ParamRef>,
    /// Values set through [`Backend::set_parameter`], re-applied on reset.
    overrides: BTreeMap<String, ParamValue>,
    /// The FMU's variables and the feeder's physical checks of them, run
    /// on the overrides at every reset (as the native model does).
    variables: simulator::VariableTable,
    checks: Option<tcl_model::FeederChecks>,
    time: f64,
    outputs: Outputs,
    initialised: bool,
    record_events: bool,
    events: Vec<SwitchEvent>,
}

impl FmuBackend {
    /// Instantiate the feeder FMU. The instance is initialised by the first
    /// [`Backend::reset`].
    pub fn new(fmu: &Fmu) -> Result<Self, FmuBackendError> {
        let md = fmu.model_description();
        let mut parameters = BTreeMap::new();
        for var in md.model_variables.iter() {
            if var.causality == fmi2::Causality::Parameter {
                let boolean = matches!(var.kind, fmi2::VariableKind::Boolean(_));
                parameters.insert(
                    var.name.clone(),
                    ParamRef {
                        vr: var.value_reference,
                        boolean,
                    },
                );
            }
        }
        let names: std::collections::HashSet<&str> =
            md.model_variables.iter().map(|v| v.name.as_str()).collect();
        let naming = [TclNaming::Array, TclNaming::Scalar]
            .into_iter()
            .find(|n| names.contains(format!("{}.theta", n.instance(1)).as_str()))
            .ok_or_else(|| {
                FmuBackendError::NotAFeeder(
                    "no variable `tcl[1].theta` (or `tcl1.theta`)".to_string(),
                )
            })?;
        let mut n_tcl = 0;
        while names.contains(format!("{}.theta", naming.instance(n_tcl + 1)).as_str()) {
            n_tcl += 1;
        }
        let vr = |name: &str| -> Result<u32, FmuBackendError> {
            Ok(fmu.variable(name)?.value_reference)
        };
        let vr_k = vr("k_in")?;
        let vr_outputs = [vr("P_total")?, vr("P_ref")?, vr("v")?];
        let vr_theta = (1..=n_tcl)
            .map(|i| vr(&format!("{}.theta", naming.instance(i))))
            .collect::<Result<Vec<_>, _>>()?;
        let vr_on = (1..=n_tcl)
            .map(|i| vr(&format!("{}.on", naming.instance(i))))
            .collect::<Result<Vec<_>, _>>()?;
        let variables = variable_table(md);
        let checks = tcl_model::FeederChecks::of(&variables);
        let instance = fmu.instantiate("tclrl", false, false)?;
        Ok(Self {
            variables,
            checks,
            instance,
            n_tcl,
            naming,
            vr_k,
            vr_outputs,
            vr_theta,
            vr_on,
            parameters,
            overrides: BTreeMap::new(),
            time: 0.0,
            outputs: Outputs {
                p_total: f64::NAN,
                p_ref: f64::NAN,
                v: f64::NAN,
            },
            initialised: false,
            record_events: false,
            events: Vec::new(),
        })
    }

    /// Record switching events (from the FMU's `logEvents` messages) from the
    /// next reset on. Costs a log message per event; off by default.
    pub fn record_events(&mut self, on: bool) {
        self.record_events = on;
    }

    /// Switching events since the last reset (needs [`Self::record_events`]).
    pub fn events(&self) -> &[SwitchEvent] {
        &self.events
    }

    /// Temperatures of all TCLs at the current time.
    pub fn temperatures(&mut self) -> Result<Vec<f64>, BackendError> {
        let mut out = vec![0.0; self.n_tcl];
        self.instance
            .get_real(&self.vr_theta, &mut out)
            .map_err(|e| sim_error(self.time, e))?;
        Ok(out)
    }

    /// Switch states of all TCLs at the current time.
    pub fn switch_states(&mut self) -> Result<Vec<bool>, BackendError> {
        let mut out = vec![false; self.n_tcl];
        self.instance
            .get_boolean(&self.vr_on, &mut out)
            .map_err(|e| sim_error(self.time, e))?;
        Ok(out)
    }

    /// The underlying instance, for anything the trait does not cover.
    pub fn instance_mut(&mut self) -> &mut CoSimulationInstance {
        &mut self.instance
    }

    fn resolve(&self, name: &str) -> Result<Vec<(String, ParamRef)>, BackendError> {
        if let Some(p) = self.parameters.get(name) {
            return Ok(vec![(name.to_string(), *p)]);
        }
        // `tcl3.C` for `tcl[3].C` and the other way round
        if let Some((inst, member)) = name.split_once('.') {
            if let Some(i) = tcl_model::params::tcl_index(inst) {
                let full = format!("{}.{member}", self.naming.instance(i));
                if let Some(p) = self.parameters.get(&full) {
                    return Ok(vec![(full, *p)]);
                }
            }
        }
        if !name.contains('.') {
            let per_tcl: Vec<_> = (1..=self.n_tcl)
                .filter_map(|i| {
                    let full = format!("{}.{name}", self.naming.instance(i));
                    self.parameters.get(&full).map(|p| (full, *p))
                })
                .collect();
            if per_tcl.len() == self.n_tcl {
                return Ok(per_tcl);
            }
        }
        Err(BackendError::UnknownParameter {
            name: name.to_string(),
            hint: did_you_mean::hint(name, self.parameters.keys()),
        })
    }

    /// The overrides make physical sense for the feeder.
    fn check_overrides(&self) -> Result<(), BackendError> {
        let Some(checks) = &self.checks else {
            return Ok(());
        };
        let values: Vec<(simulator::VarId, f64)> = self
            .overrides
            .iter()
            .filter_map(|(name, v)| {
                let x = match v {
                    ParamValue::Real(x) => *x,
                    ParamValue::Boolean(b) => f64::from(u8::from(*b)),
                };
                Some((self.variables.find(name)?, x))
            })
            .collect();
        checks.check(&self.variables, &values).map_err(|e| match e {
            simulator::SimError::InvalidValue {
                name,
                value,
                reason,
            } => BackendError::InvalidValue {
                name,
                value,
                reason,
            },
            other => BackendError::Other(other.to_string()),
        })
    }

    fn apply_overrides(&mut self) -> Result<(), BackendError> {
        let entries: Vec<(ParamRef, ParamValue)> = self
            .overrides
            .iter()
            .map(|(name, v)| (self.parameters[name], *v))
            .collect();
        for (p, v) in entries {
            let r = match v {
                ParamValue::Real(x) => self.instance.set_real(&[p.vr], &[x]),
                ParamValue::Boolean(b) => self.instance.set_boolean(&[p.vr], &[b]),
            };
            r.map_err(|e| sim_error(0.0, e))?;
        }
        Ok(())
    }

    fn read_outputs(&mut self) -> Result<(), BackendError> {
        let mut y = [0.0; 3];
        self.instance
            .get_real(&self.vr_outputs, &mut y)
            .map_err(|e| sim_error(self.time, e))?;
        self.outputs = Outputs {
            p_total: y[0],
            p_ref: y[1],
            v: y[2],
        };
        Ok(())
    }

    fn collect_events(&mut self) {
        for record in self.instance.take_log() {
            if let Some(event) = parse_event(&record.message) {
                self.events.push(event);
            }
        }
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

fn sim_error(time: f64, e: Fmi2Error) -> BackendError {
    BackendError::Simulation {
        time,
        message: error_text::chain(&e),
    }
}

impl Backend for FmuBackend {
    fn n_tcl(&self) -> usize {
        self.n_tcl
    }

    fn set_parameter(&mut self, name: &str, value: f64) -> Result<(), BackendError> {
        if !value.is_finite() {
            return Err(BackendError::InvalidValue {
                name: name.to_string(),
                value,
                reason: "not a finite number".to_string(),
            });
        }
        for (full, p) in self.resolve(name)? {
            let v = if p.boolean {
                ParamValue::Boolean(value != 0.0)
            } else {
                ParamValue::Real(value)
            };
            self.overrides.insert(full, v);
        }
        Ok(())
    }

    fn reset(&mut self, stochastic_seed: Option<u64>) -> Result<(), BackendError> {
        if let Some(seed) = stochastic_seed {
            for (i, u) in stochastic_u(seed, self.n_tcl).into_iter().enumerate() {
                let name = format!("{}.u", self.naming.instance(i + 1));
                self.set_parameter(&name, u)?;
            }
        }
        self.check_overrides()?;
        if self.initialised {
            self.instance.reset().map_err(|e| sim_error(self.time, e))?;
        }
        self.initialised = false;
        self.events.clear();
        let categories: &[&str] = &[EVENT_LOG_CATEGORY];
        self.instance
            .set_debug_logging(self.record_events, categories)
            .map_err(|e| sim_error(0.0, e))?;
        self.apply_overrides()?;
        self.instance
            .set_real(&[self.vr_k], &[0.0])
            .map_err(|e| sim_error(0.0, e))?;
        self.instance
            .setup_experiment(None, 0.0, None)
            .and_then(|_| self.instance.enter_initialization_mode())
            .and_then(|_| self.instance.exit_initialization_mode())
            .map_err(|e| sim_error(0.0, e))?;
        self.initialised = true;
        self.time = 0.0;
        self.read_outputs()
    }

    fn set_k(&mut self, k: f64) -> Result<(), BackendError> {
        self.instance
            .set_real(&[self.vr_k], &[k])
            .map_err(|e| sim_error(self.time, e))
    }

    fn advance(&mut self, dt: f64) -> Result<(), BackendError> {
        if !self.initialised {
            return Err(BackendError::Other(
                "advance before reset: call reset() first".to_string(),
            ));
        }
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(BackendError::InvalidValue {
                name: "dt".to_string(),
                value: dt,
                reason: "the communication step must be positive".to_string(),
            });
        }
        self.instance
            .do_step(self.time, dt)
            .map_err(|e| sim_error(self.time, e))?;
        self.time += dt;
        if self.record_events {
            self.collect_events();
        }
        self.read_outputs()
    }

    fn time(&self) -> f64 {
        self.time
    }

    fn outputs(&self) -> Result<Outputs, BackendError> {
        if !self.initialised {
            return Err(BackendError::Other(
                "no outputs before the first reset".to_string(),
            ));
        }
        Ok(self.outputs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
