//! One interface over every simulator of the feeder (the native model in this
//! crate, the exported feeder FMU in `feeder`), so the agent never knows which
//! one it drives.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What a backend reports after each communication step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outputs {
    /// Aggregate power of all TCLs (APL), p.u.
    pub p_total: f64,
    /// Reference power (RPL), p.u.
    pub p_ref: f64,
    /// Bus voltage, p.u.
    pub v: f64,
}

/// A switching event: TCL `tcl` (1-based, as in the FMU names `tcl[1]..tcl[n]`)
/// switched to `on` at `time`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwitchEvent {
    pub time: f64,
    pub tcl: usize,
    pub on: bool,
}

/// Errors any backend can report.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    #[error("unknown parameter `{name}`{hint}")]
    UnknownParameter { name: String, hint: String },
    #[error("invalid value {value} for `{name}`: {reason}")]
    InvalidValue {
        name: String,
        value: f64,
        reason: String,
    },
    #[error("simulation failed at t = {time}: {message}")]
    Simulation { time: f64, message: String },
    #[error("{0}")]
    Other(String),
}

/// A simulator of the feeder as the agent sees it.
///
/// Parameter names are the FMU's: `k_in` is an input and set with
/// [`Backend::set_k`]; feeder parameters are `P_ref_height`, `P_ref_step`,
/// `t_ref_step`, `v_min`, `v_max`, `T_v`; TCL parameters are `tcl[N].R`,
/// `tcl[N].C`, `tcl[N].g0`, `tcl[N].theta_a`, `tcl[N].theta_min`,
/// `tcl[N].theta_max`, `tcl[N].u`, `tcl[N].range`, `tcl[N].theta_start`,
/// `tcl[N].on_start` (Boolean as 0/1), also accepted under the names of the
/// scalar model before arrays (`tclN.R`, ...). A bare TCL parameter name
/// (`R`, `u`, ...) sets it on every TCL.
pub trait Backend: Send {
    /// Number of TCLs in the feeder.
    fn n_tcl(&self) -> usize;

    /// Set a parameter; takes effect at the next [`Backend::reset`].
    fn set_parameter(&mut self, name: &str, value: f64) -> Result<(), BackendError>;

    /// Restart at t = 0 with the current parameters and `k_in = 0`.
    /// With `Some(seed)`, first draw every `tcl[N].u` from
    /// [`stochastic_u`]`(seed, n)` (the stochastic case); with `None` the
    /// `u` parameters keep their values (0 by default: deterministic).
    fn reset(&mut self, stochastic_seed: Option<u64>) -> Result<(), BackendError>;

    /// Set the controller gain `k_in` for the following steps.
    fn set_k(&mut self, k: f64) -> Result<(), BackendError>;

    /// Advance the simulation by one communication step `dt` (> 0).
    fn advance(&mut self, dt: f64) -> Result<(), BackendError>;

    /// Current simulation time.
    fn time(&self) -> f64;

    /// APL, RPL and voltage at the current time.
    fn outputs(&self) -> Result<Outputs, BackendError>;
}

/// The stochastic components `u_i ~ U[0, 1)` for one episode, from a seed.
///
/// Every backend uses this one function, so the same seed gives the same
/// episode on either backend. The generator is ChaCha8 (stable across
/// platforms and `rand` versions of the same major).
pub fn stochastic_u(seed: u64, n: usize) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| rng.gen::<f64>()).collect()
}

impl<B: Backend + ?Sized> Backend for Box<B> {
    fn n_tcl(&self) -> usize {
        (**self).n_tcl()
    }
    fn set_parameter(&mut self, name: &str, value: f64) -> Result<(), BackendError> {
        (**self).set_parameter(name, value)
    }
    fn reset(&mut self, stochastic_seed: Option<u64>) -> Result<(), BackendError> {
        (**self).reset(stochastic_seed)
    }
    fn set_k(&mut self, k: f64) -> Result<(), BackendError> {
        (**self).set_k(k)
    }
    fn advance(&mut self, dt: f64) -> Result<(), BackendError> {
        (**self).advance(dt)
    }
    fn time(&self) -> f64 {
        (**self).time()
    }
    fn outputs(&self) -> Result<Outputs, BackendError> {
        (**self).outputs()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stochastic_u_is_reproducible_and_in_unit_interval() {
        let a = stochastic_u(42, 20);
        assert_eq!(a, stochastic_u(42, 20));
        assert_ne!(a, stochastic_u(43, 20));
        assert!(a.iter().all(|&u| (0.0..1.0).contains(&u)));
    }
}
