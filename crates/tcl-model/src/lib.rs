//! Rust-native reference model of the TCL feeder (`docs/model.md`
//! sections 1-2), written independently of the FMU exporter so that the two
//! can check each other, and fast enough to be the backend of long RL runs.
//!
//! ```
//! use tcl_model::{Feeder, FeederParams};
//! let mut f = Feeder::new(FeederParams::default()); // 20 TCLs, RPL 1.2
//! let big = Feeder::new(FeederParams::new(2000)); // RPL 0.06 p.u. per TCL
//! f.set_k(2.0).unwrap();
//! f.advance(1.0).unwrap();
//! let out = f.outputs();
//! assert!((out.p_ref - 1.2).abs() < 1e-15 && out.v > 0.9);
//! ```
//!
//! # Model
//!
//! `P_i = on_i ? g0_i v^2 : 0`, `tau_i theta_i' = theta_i - theta_a + R P_i`
//! with `tau_i = R (C_i + u_i range)`; `when theta_i < theta_min` then on,
//! `elsewhen theta_i > theta_max` then off (edge-triggered, no firing at
//! initialisation); `P_total = sum P_i`,
//! `P_ref = P_ref_height + (time < t_ref_step ? P_ref_step : 0)`,
//! `T_v v' = clamp(1 + k (P_ref - P_total), v_min, v_max) - v`, `v(0) = 1`.
//!
//! # Method: exact solution between events
//!
//! No general-purpose integrator is used. Time is cut into *pieces* that end
//! at the communication point, at the reference step (a time event), at a
//! change of the controller's clamp regime, or at a switching event. Within a
//! piece the set of on TCLs, `k` and `P_ref` are fixed, so:
//!
//! 1. **Voltage** ([`voltage`]): `v` obeys the scalar autonomous ODE
//!    `T_v v' = clamp(a - kG v^2) - v` (`G` = summed `g0` of the on TCLs,
//!    `a = 1 + k P_ref`): a Riccati equation with constant coefficients when
//!    unclamped, linear when clamped. Both solve to
//!    `v(t) = r + gamma Z / (1 - c Z)`, `Z = exp(-mu t)`, `|c| < 1`, and the
//!    time at which `v` reaches a clamp boundary is a logarithm. With `k = 0`
//!    (or no TCL on and `v = clamp(a)`) `gamma = 0`, so `v` stays exactly 1.
//! 2. **Temperatures**: `theta_i` obeys a linear ODE forced by `v(t)^2`.
//!    Expanding `v^2 = r^2 + sum_{j>=1} A_j Z^j` (a geometric-type series in
//!    `cZ`, two terms when clamped) the variation-of-constants integral is
//!    exact term by term:
//!
//!    ```text
//!    theta_i(t) = theta0 + K_i expm1(t / tau_i) - sum_j b_ij (Z^j - 1),
//!    b_ij = R g0 A_j / (tau_i j mu + 1),
//!    K_i  = theta0 - (theta_a - R g0 r^2) + sum_j b_ij
//!    ```
//!
//!    (`b = 0` and `theta_a` in place of the equilibrium when off). Note the
//!    positive exponent: the published equation drives `theta` *away* from
//!    its equilibrium, so an on TCL warms and an off TCL cools.
//! 3. **Events**: each armed TCL (its switching condition currently false)
//!    is tested for a sign change of `theta - theta_max` (on) or
//!    `theta_min - theta` (off) over the piece; the crossing is located by
//!    Newton's method on the closed form above, safeguarded by bisection,
//!    stopped when the Newton step is below 1e-9 s. The earliest crossing
//!    ends the piece; crossings within [`SIMULTANEITY_WINDOW`] (1e-12 s) of it
//!    are processed with it, in TCL order, which is also the order of the
//!    event log. A condition that was already true at initialisation (or
//!    right after a switch) must become false before it can fire, as for a
//!    Modelica `when`.
//!
//! # Error bound
//!
//! - Voltage: closed form, so only rounding: a few ulp per piece.
//! - Temperatures: the only approximation is cutting the `v^2` series after
//!   `J` terms, where a rigorous tail bound
//!   `|p_J| / (1-|c|) (2|r||c| + |gamma| (J + |c|/(1-|c|)))` is below
//!   [`voltage::SERIES_TOL`] = 1e-18 (times `max(1, r^2)`); this changes
//!   `theta` by less than `R g0 * 1e-18 / (tau mu) * e^{t/tau}`, i.e. below
//!   1e-19 degC per piece for the paper's parameters. Rounding dominates:
//!   about 1e-14 degC per piece, so about 1e-13 degC after 200 s.
//! - Event times: Newton converges quadratically; with
//!   `|v'| <= (v_max - v_min) / T_v` the ratio `|g''/2g'|` stays below
//!   10 1/s for docs/model.md's parameters, so stopping at a 1e-9 s step leaves
//!   < 1e-17 s. The limit is the temperature's rounding divided by
//!   `|theta'|` (>= 0.004 degC/s in the band): a few 1e-12 s.
//! - Completeness: a crossing is found whenever the switching function
//!   changes sign over a piece. It cannot turn around within a piece (so no
//!   crossing is missed) when in the band an on TCL warms and an off TCL
//!   cools for every reachable `v`: `theta_min > theta_a - R g0 v_lo^2` with
//!   `v_lo = min(1, v_min)`, and `theta_max < theta_a`; both hold by a wide
//!   margin for docs/model.md's parameters.
//!
//! Cost: one `exp_m1` and a `J`-term dot product per TCL per evaluation
//! (`J` is 0 for `k = 0`, 2 when clamped, typically 5-20 otherwise), one
//! evaluation of every TCL per piece, one piece per event plus one to three
//! per second of simulated time. The candidates of a piece are found
//! without evaluating every TCL: a bound on how far `theta_i` can move in
//! the piece (`|K_i| expm1(h/tau_i) + sum_j |b_ij|`) excludes most, only the
//! rest are evaluated at the piece's end, and a candidate is only located
//! (Newton) if its condition already holds shortly after the earliest
//! crossing found so far; the results are the same as evaluating and
//! locating everything, and the cost per event stays linear in the number
//! of TCLs (in a 10,000-TCL feeder about 200 TCLs would cross before the
//! next communication point; the piece ends at the first).
//! `advance` allocates nothing once its scratch buffers have grown (the
//! optional event log aside).
pub mod checks;
pub mod error;
pub mod feeder;
pub mod params;
pub mod simulator;
pub mod voltage;

pub use crate::simulator::NativeFeeder;
pub use checks::{with_feeder_checks, CheckedFeeder, FeederChecks};
pub use error::ModelError;
pub use feeder::{Feeder, Outputs, SwitchEvent, Work, SIMULTANEITY_WINDOW};
pub use params::{
    capacitance, default_apl_bin_range, default_reference_power, initial_temperature, initially_on,
    stochastic_u, FeederParams, TclParams, APL_BIN_RANGE_20, REFERENCE_POWER_PER_TCL,
};
