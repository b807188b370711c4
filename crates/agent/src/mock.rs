//! A toy simulator for tests only (agent's own, and other crates' through
//! the feature `mock`), with the feeder's interface names (`k_in`,
//! `P_total`, `P_ref`, `v`, `P_ref_height`, `P_ref_step`, `t_ref_step`,
//! `tclN.u`): first-order APL dynamics pulled toward the reference by
//! `k_in`, so tests do not depend on the real feeder.

use simulator::{
    Capabilities, Causality, SimError, Simulator, StepOutcome, VarId, VarType, Variability,
    Variable, VariableTable,
};

const N_TCL: usize = 20;

#[derive(Debug, Clone)]
pub struct ToySim {
    pub(crate) vars: VariableTable,
    pub(crate) params: Vec<f64>,
    pub(crate) k: f64,
    pub(crate) t: f64,
    pub(crate) p: f64,
    pub(crate) initialized: bool,
    pub(crate) snapshot: Option<(f64, f64, f64)>,
    pub caps: Capabilities,
    /// Number of `initialize` calls (to tell reset strategies apart).
    pub initializations: usize,
    /// Terminate itself when the time reaches this.
    pub terminate_at: Option<f64>,
    /// Steps left (shared by every instance of a factory) until one step
    /// fails with a simulation error, as a crashing model would.
    pub fail_countdown: Option<std::sync::Arc<std::sync::atomic::AtomicUsize>>,
}

// Variable ids: 0 k_in, 1 P_total, 2 P_ref, 3 v, 4 P_ref_height,
// 5 P_ref_step, 6 t_ref_step, 7.. tclN.u
const K: usize = 0;
const P_TOTAL: usize = 1;
const P_REF: usize = 2;
const V: usize = 3;
const FIRST_PARAM: usize = 4;

impl Default for ToySim {
    fn default() -> Self {
        let v = |name: &str, c, var| Variable {
            name: name.into(),
            causality: c,
            variability: var,
            var_type: VarType::Real,
            start: Some(0.0),
            description: None,
        };
        let mut vars = vec![
            v("k_in", Causality::Input, Variability::Continuous),
            v("P_total", Causality::Output, Variability::Continuous),
            v("P_ref", Causality::Output, Variability::Continuous),
            v("v", Causality::Output, Variability::Continuous),
            v("P_ref_height", Causality::Parameter, Variability::Fixed),
            v("P_ref_step", Causality::Parameter, Variability::Fixed),
            v("t_ref_step", Causality::Parameter, Variability::Fixed),
        ];
        for i in 1..=N_TCL {
            vars.push(v(
                &format!("tcl{i}.u"),
                Causality::Parameter,
                Variability::Fixed,
            ));
        }
        ToySim {
            vars: VariableTable::new(vars),
            params: vec![0.0; 3 + N_TCL],
            k: 0.0,
            t: 0.0,
            p: 0.0,
            initialized: false,
            snapshot: None,
            caps: Capabilities {
                snapshot: true,
                reset: true,
                one_instance_per_process: false,
            },
            initializations: 0,
            terminate_at: None,
            fail_countdown: None,
        }
    }
}

impl ToySim {
    fn p_ref(&self) -> f64 {
        self.params[0]
            + if self.t < self.params[2] {
                self.params[1]
            } else {
                0.0
            }
    }
    fn bias(&self) -> f64 {
        self.params[3..].iter().sum::<f64>() / N_TCL as f64 - 0.5
    }
}

impl Simulator for ToySim {
    fn model_name(&self) -> &str {
        "Toy"
    }
    fn variables(&self) -> &VariableTable {
        &self.vars
    }
    fn capabilities(&self) -> Capabilities {
        self.caps
    }
    fn set(&mut self, ids: &[VarId], values: &[f64]) -> Result<(), SimError> {
        for (&id, &x) in ids.iter().zip(values) {
            match id.index() {
                K => self.k = x,
                i if i >= FIRST_PARAM && !self.initialized => self.params[i - FIRST_PARAM] = x,
                _ => {
                    let v = self.vars.get(id);
                    return Err(SimError::NotSettable {
                        name: v.name.clone(),
                        causality: v.causality,
                        variability: v.variability,
                        when: "now",
                    });
                }
            }
        }
        Ok(())
    }
    fn get(&mut self, ids: &[VarId], out: &mut [f64]) -> Result<(), SimError> {
        for (&id, o) in ids.iter().zip(out.iter_mut()) {
            *o = match id.index() {
                K => self.k,
                P_TOTAL => self.p,
                P_REF => self.p_ref(),
                V => 1.0,
                i => self.params[i - FIRST_PARAM],
            };
        }
        Ok(())
    }
    fn initialize(&mut self, start_time: f64) -> Result<(), SimError> {
        self.t = start_time;
        self.p = 1.4 + 0.2 * self.bias();
        self.initialized = true;
        self.initializations += 1;
        Ok(())
    }
    fn step(&mut self, h: f64) -> Result<StepOutcome, SimError> {
        if let Some(c) = &self.fail_countdown {
            use std::sync::atomic::Ordering;
            let before = c
                .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |n| {
                    Some(n.saturating_sub(1))
                })
                .unwrap_or(0);
            if before == 1 {
                return Err(SimError::Simulation {
                    time: self.t,
                    message: "the toy model failed on purpose".into(),
                    source: None,
                });
            }
        }
        let n = (h / 0.1).round().max(1.0) as usize;
        let dt = h / n as f64;
        for _ in 0..n {
            let drive = 0.3 * (0.4 * self.t).sin() + 0.2 * self.bias();
            let target = 1.2 + drive + (self.k / (1.0 + self.k)) * (self.p_ref() - 1.2 - drive);
            self.p += dt * (target - self.p);
            self.t += dt;
        }
        if self.terminate_at.is_some_and(|t| self.t >= t - 1e-9) {
            return Ok(StepOutcome::Terminated);
        }
        Ok(StepOutcome::Continue)
    }
    fn time(&self) -> f64 {
        self.t
    }
    fn reset(&mut self) -> Result<(), SimError> {
        self.params.iter_mut().for_each(|p| *p = 0.0);
        self.k = 0.0;
        self.t = 0.0;
        self.initialized = false;
        Ok(())
    }
    fn reinstantiate(&mut self) -> Result<(), SimError> {
        self.reset()
    }
    fn save_snapshot(&mut self) -> Result<(), SimError> {
        self.snapshot = Some((self.t, self.p, self.k));
        Ok(())
    }
    fn restore_snapshot(&mut self) -> Result<(), SimError> {
        let (t, p, k) = self.snapshot.ok_or(SimError::Other("no snapshot".into()))?;
        (self.t, self.p, self.k) = (t, p, k);
        Ok(())
    }
}
