//! The feeder simulator: closed-form stepping from event to event (method and
//! error bound in the crate docs).

use crate::error::ModelError;
use crate::params::stochastic_u;
use crate::params::FeederParams;
use crate::voltage::{Regime, VoltageLaw, VoltagePiece, MAX_SERIES_TERMS};

/// The feeder's outputs at a communication point.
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

/// Crossings of different TCLs less than this many seconds apart are
/// processed as one event (at the earliest of them, in TCL order).
pub const SIMULTANEITY_WINDOW: f64 = 1e-12;

/// Newton stops once its step is below this (s); with quadratic convergence
/// the remaining error is far below the rounding of the temperatures.
const NEWTON_STEP_TOL: f64 = 1e-9;

/// A candidate crossing is only located if its TCL's condition already holds
/// this long after the earliest crossing found so far (plus
/// [`SIMULTANEITY_WINDOW`]); otherwise it cannot be the earliest, nor
/// simultaneous with it (Newton is accurate far below this), so locating it
/// would not change the piece. This keeps the cost per event linear in the
/// number of TCLs: in a large feeder hundreds of TCLs would cross before the
/// step end, and the piece ends at the first of them.
const SKIP_MARGIN: f64 = 1e-6;

/// Pieces of zero length in a row that mean the event logic is stuck.
const MAX_ZERO_PIECES: usize = 64;

/// Work done since the last reset: what the cost of an episode consists of
/// (for benchmarks; not needed to use the model).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Work {
    /// Pieces of closed-form solution (between events, regime changes,
    /// reference steps and communication points).
    pub pieces: u64,
    /// Terms of the `v^2` series, summed over pieces (each costs about two
    /// multiply-adds per on TCL and evaluation).
    pub series_terms: u64,
    /// Crossings located (Newton solves on one TCL).
    pub crossings: u64,
}

/// Why a piece ends if no TCL switches first.
#[derive(Debug, Clone, Copy, PartialEq)]
enum PieceEnd {
    StepEnd,
    RegimeChange(Regime),
    ReferenceStep,
    /// The tap changer moves one tap in this direction (+1 up, -1 down).
    TapMove(i64),
}

/// The tap changer's state (`FeederParams::tap_step > 0`; the same
/// semantics as `TCLGrid.TapFeeder`).
///
/// The voltage is `1 + j step` for the tap `j` in `[j_lo, j_hi]` (the taps
/// within `[v_min, v_max]`). The controller's set point `v_set` (the same
/// clamped `1 + k (P_ref - P_total)` as for the lag) names a target tap, the
/// nearest one; while the target differs from `j` in the same direction, a
/// timer runs, and after `delay` seconds `j` moves one tap towards it. A
/// further move needs another `delay`. Between moves `v` is constant, so the
/// temperatures follow the closed form with a constant voltage, and
/// `P_total`, hence `v_set` and the target, only change at switching events,
/// the reference step and gain changes: the timer is re-examined at the
/// start of every piece.
#[derive(Debug, Clone, Copy, PartialEq)]
struct TapChanger {
    step: f64,
    delay: f64,
    j: i64,
    j_lo: i64,
    j_hi: i64,
    /// (time the target started to differ, direction of the move).
    timer: Option<(f64, i64)>,
}

impl TapChanger {
    fn new(step: f64, delay: f64, v_min: f64, v_max: f64) -> Self {
        // Tolerance: limits that are a whole number of taps from 1 stay taps.
        let j_lo = ((v_min - 1.0) / step - 1e-9).ceil() as i64;
        let j_hi = ((v_max - 1.0) / step + 1e-9).floor() as i64;
        Self {
            step,
            delay,
            j: 0,
            j_lo: j_lo.min(0),
            j_hi: j_hi.max(0),
            timer: None,
        }
    }

    fn voltage(&self) -> f64 {
        1.0 + self.j as f64 * self.step
    }

    /// The nearest tap to `v_set`, within the limits.
    fn target(&self, v_set: f64) -> i64 {
        (((v_set - 1.0) / self.step).round() as i64).clamp(self.j_lo, self.j_hi)
    }

    /// Update the timer for the set point `v_set` at time `t`; the time of
    /// the next move and its direction, if one is pending.
    fn pending(&mut self, v_set: f64, t: f64) -> Option<(f64, i64)> {
        let dir = (self.target(v_set) - self.j).signum();
        self.timer = match self.timer {
            _ if dir == 0 => None,
            Some((t0, d)) if d == dir => Some((t0, d)),
            _ => Some((t, dir)),
        };
        self.timer.map(|(t0, d)| (t0 + self.delay, d))
    }
}

/// Feeder-level parameters in use since the last reset.
#[derive(Debug, Clone, Copy)]
struct FeederConstants {
    p_ref_height: f64,
    p_ref_step: f64,
    t_ref_step: f64,
    v_min: f64,
    v_max: f64,
    t_v: f64,
}

impl FeederConstants {
    fn of(p: &FeederParams) -> Self {
        Self {
            p_ref_height: p.P_ref_height,
            p_ref_step: p.P_ref_step,
            t_ref_step: p.t_ref_step,
            v_min: p.v_min,
            v_max: p.v_max,
            t_v: p.T_v,
        }
    }
}

/// Simulator of the feeder of docs/model.md sections 1-2 (see the crate docs).
#[derive(Debug, Clone)]
pub struct Feeder {
    params: FeederParams,
    /// Why the parameters cannot be simulated (reported by `advance`).
    invalid: Option<(String, f64, String)>,

    // Constants, rebuilt at reset.
    fc: FeederConstants,
    tau: Vec<f64>,
    inv_tau: Vec<f64>,
    rg0: Vec<f64>,
    g0: Vec<f64>,
    theta_a: Vec<f64>,
    theta_min: Vec<f64>,
    theta_max: Vec<f64>,

    // State.
    t: f64,
    v: f64,
    k: f64,
    theta: Vec<f64>,
    on: Vec<bool>,
    /// The condition that would switch TCL i (`theta > theta_max` if on,
    /// `theta < theta_min` if off) is currently false, so its next rising
    /// edge fires (Modelica `when` semantics: no firing at initialisation).
    armed: Vec<bool>,
    /// `time < t_ref_step`.
    before_ref_step: bool,
    /// Summed `g0` of the on TCLs.
    g_on: f64,
    /// Regime to start the next piece in, set only right after a regime
    /// change (where `v` sits on the boundary).
    regime_hint: Option<Regime>,
    /// The tap changer in place of the lag (`tap_step > 0`).
    tap: Option<TapChanger>,

    record_events: bool,
    events: Vec<SwitchEvent>,
    work: Work,

    // Scratch, reused by every piece (no allocation in steady state).
    series: Vec<f64>,
    b: Vec<f64>,
    kc: Vec<f64>,
    zm1: Vec<f64>,
    zm1_root: Vec<f64>,
    theta_end: Vec<f64>,
    t_cross: Vec<f64>,
    /// (estimated crossing time, TCL) of this piece's switching candidates.
    candidates: Vec<(f64, usize)>,
    /// `sum_j |b_ij|`: bounds the voltage-driven part of theta_i's change.
    sum_abs_b: Vec<f64>,
}

impl Feeder {
    /// A feeder at t = 0 with `params` and `k_in = 0`. Invalid parameters
    /// (see [`FeederParams::validate`]) are reported by the first
    /// [`Feeder::advance`]; use [`Feeder::try_new`] to get the error now.
    pub fn new(params: FeederParams) -> Self {
        let n = params.n_tcl();
        let mut f = Self {
            fc: FeederConstants::of(&params),
            params,
            invalid: None,
            tau: Vec::with_capacity(n),
            inv_tau: Vec::with_capacity(n),
            rg0: Vec::with_capacity(n),
            g0: Vec::with_capacity(n),
            theta_a: Vec::with_capacity(n),
            theta_min: Vec::with_capacity(n),
            theta_max: Vec::with_capacity(n),
            t: 0.0,
            v: 1.0,
            k: 0.0,
            theta: Vec::with_capacity(n),
            on: Vec::with_capacity(n),
            armed: Vec::with_capacity(n),
            before_ref_step: false,
            g_on: 0.0,
            regime_hint: None,
            tap: None,
            record_events: true,
            events: Vec::new(),
            work: Work::default(),
            series: Vec::with_capacity(64),
            b: Vec::new(),
            kc: vec![0.0; n],
            zm1: Vec::with_capacity(64),
            zm1_root: Vec::with_capacity(64),
            theta_end: vec![0.0; n],
            t_cross: vec![f64::INFINITY; n],
            candidates: Vec::new(),
            sum_abs_b: vec![0.0; n],
        };
        if let Err(e) = f.restart() {
            f.invalid = Some(invalid_parts(e));
        }
        f
    }

    /// Like [`Feeder::new`] but rejecting invalid parameters at once.
    pub fn try_new(params: FeederParams) -> Result<Self, ModelError> {
        params.validate()?;
        Ok(Self::new(params))
    }

    /// The parameters, including changes made since the last reset (those
    /// take effect at the next [`Feeder::reset`]).
    pub fn params(&self) -> &FeederParams {
        &self.params
    }

    /// Mutable parameters; changes take effect at the next [`Feeder::reset`].
    pub fn params_mut(&mut self) -> &mut FeederParams {
        &mut self.params
    }

    /// Restart at t = 0 with the current parameters and `k_in = 0`; with
    /// `Some(seed)` first draw every `u` from [`stochastic_u`]`(seed, n)`.
    pub fn reset(&mut self, stochastic_seed: Option<u64>) -> Result<(), ModelError> {
        if let Some(seed) = stochastic_seed {
            let n = self.params.n_tcl();
            for (t, u) in self.params.tcls.iter_mut().zip(stochastic_u(seed, n)) {
                t.u = u;
            }
        }
        match self.restart() {
            Ok(()) => {
                self.invalid = None;
                Ok(())
            }
            Err(e) => {
                let (name, value, reason) = invalid_parts(e);
                self.invalid = Some((name.clone(), value, reason.clone()));
                Err(ModelError::InvalidValue {
                    name,
                    value,
                    reason,
                })
            }
        }
    }

    fn restart(&mut self) -> Result<(), ModelError> {
        self.params.validate()?;
        let p = &self.params;
        let n = p.n_tcl();
        self.fc = FeederConstants::of(p);
        macro_rules! rebuild {
            ($v:expr, $f:expr) => {{
                $v.clear();
                $v.extend(p.tcls.iter().map($f));
            }};
        }
        rebuild!(self.tau, |t| t.tau());
        rebuild!(self.inv_tau, |t| 1.0 / t.tau());
        rebuild!(self.rg0, |t| t.R * t.g0);
        rebuild!(self.g0, |t| t.g0);
        rebuild!(self.theta_a, |t| t.theta_a);
        rebuild!(self.theta_min, |t| t.theta_min);
        rebuild!(self.theta_max, |t| t.theta_max);
        rebuild!(self.theta, |t| t.theta_start);
        rebuild!(self.on, |t| t.on_start);
        rebuild!(self.armed, |t| if t.on_start {
            t.theta_start <= t.theta_max
        } else {
            t.theta_start >= t.theta_min
        });
        self.kc.resize(n, 0.0);
        self.theta_end.resize(n, 0.0);
        self.t_cross.resize(n, f64::INFINITY);
        self.sum_abs_b.resize(n, 0.0);
        self.t = 0.0;
        self.v = 1.0;
        self.k = 0.0;
        self.before_ref_step = 0.0 < p.t_ref_step;
        self.regime_hint = None;
        self.tap =
            (p.tap_step > 0.0).then(|| TapChanger::new(p.tap_step, p.tap_delay, p.v_min, p.v_max));
        self.events.clear();
        self.work = Work::default();
        self.update_g_on();
        Ok(())
    }

    /// Change the stochastic component `u` of TCL `i` (0-based) now, during
    /// the run: from here on its time constant is `R (C + u range)` (the
    /// temperature stays continuous). This is what a sample-and-hold noise
    /// source does (docs/model.md section 3, "re-drawn `u`"); unlike the
    /// other parameters, which wait for the next reset, `u` is tunable.
    pub fn set_u(&mut self, i: usize, u: f64) -> Result<(), ModelError> {
        let n = self.params.n_tcl();
        let bad = |reason: String| ModelError::InvalidValue {
            name: format!("tcl[{}].u", i + 1),
            value: u,
            reason,
        };
        if i >= n {
            return Err(bad(format!("the feeder has {n} TCLs")));
        }
        let mut t = self.params.tcls[i];
        t.u = u;
        t.check(i + 1)?;
        self.params.tcls[i].u = u;
        if i < self.tau.len() {
            // the same operations as `restart`, so setting u before or
            // after initialisation gives the same bits
            self.tau[i] = t.tau();
            self.inv_tau[i] = 1.0 / t.tau();
        }
        Ok(())
    }

    fn update_g_on(&mut self) {
        self.g_on = self
            .g0
            .iter()
            .zip(&self.on)
            .filter(|(_, &on)| on)
            .map(|(g, _)| g)
            .sum();
    }

    /// Set the controller gain `k_in` (finite, >= 0) for the following steps.
    pub fn set_k(&mut self, k: f64) -> Result<(), ModelError> {
        if !(k.is_finite() && k >= 0.0) {
            return Err(ModelError::InvalidValue {
                name: "k_in".to_string(),
                value: k,
                reason: "the controller gain must be finite and >= 0".to_string(),
            });
        }
        self.k = k;
        Ok(())
    }

    /// The controller gain in use.
    pub fn k(&self) -> f64 {
        self.k
    }

    /// Current simulation time, s.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Reference power at the current time.
    pub fn p_ref(&self) -> f64 {
        self.fc.p_ref_height
            + if self.before_ref_step {
                self.fc.p_ref_step
            } else {
                0.0
            }
    }

    /// APL, RPL and voltage now. `P_total` is summed TCL by TCL as in the
    /// FMU (`sum of g0_i v^2` over the on TCLs).
    pub fn outputs(&self) -> Outputs {
        Outputs {
            p_total: self.p_total(),
            p_ref: self.p_ref(),
            v: self.v,
        }
    }

    /// APL now (see [`Feeder::outputs`]).
    #[inline]
    pub fn p_total(&self) -> f64 {
        let v2 = self.v * self.v;
        self.g0
            .iter()
            .zip(&self.on)
            .map(|(g, &on)| if on { g * v2 } else { 0.0 })
            .sum()
    }

    /// Bus voltage now, p.u.
    pub fn outputs_v(&self) -> f64 {
        self.v
    }

    /// Power of TCL `i` (0-based) now: `g0 v^2` when on, else 0.
    pub fn tcl_power(&self, i: usize) -> f64 {
        if self.on[i] {
            self.g0[i] * (self.v * self.v)
        } else {
            0.0
        }
    }

    /// Temperatures of the TCLs, degC (`theta()[i]` is `tcl[i+1].theta`).
    pub fn theta(&self) -> &[f64] {
        &self.theta
    }

    /// Switch states of the TCLs.
    pub fn on(&self) -> &[bool] {
        &self.on
    }

    /// Number of TCLs on.
    pub fn n_on(&self) -> usize {
        self.on.iter().filter(|&&o| o).count()
    }

    /// Switching events since the last reset or [`Feeder::clear_events`], in
    /// time order (simultaneous ones in TCL order).
    pub fn events(&self) -> &[SwitchEvent] {
        &self.events
    }

    /// Work done since the last reset (see [`Work`]).
    pub fn work(&self) -> Work {
        self.work
    }

    /// Forget the recorded events.
    pub fn clear_events(&mut self) {
        self.events.clear();
    }

    /// Record switching events (on by default); off saves a little time in
    /// long runs.
    pub fn record_events(&mut self, on: bool) {
        self.record_events = on;
    }

    /// Advance by `dt` (> 0) seconds, handling every switching event, the
    /// reference step and every clamp change of the controller on the way.
    pub fn advance(&mut self, dt: f64) -> Result<(), ModelError> {
        if let Some((name, value, reason)) = &self.invalid {
            return Err(ModelError::InvalidValue {
                name: name.clone(),
                value: *value,
                reason: reason.clone(),
            });
        }
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(ModelError::InvalidValue {
                name: "dt".to_string(),
                value: dt,
                reason: "the communication step must be positive".to_string(),
            });
        }
        let t_end = self.t + dt;
        let mut zero_pieces = 0;
        while self.t < t_end {
            let t0 = self.t;
            self.piece(t_end)?;
            if self.t == t0 {
                zero_pieces += 1;
                if zero_pieces > MAX_ZERO_PIECES {
                    return Err(self.sim_error("no progress: events keep recurring at one instant"));
                }
            } else {
                zero_pieces = 0;
            }
        }
        if !self.v.is_finite() || self.theta.iter().any(|x| !x.is_finite()) {
            return Err(self.sim_error("the state is no longer finite"));
        }
        Ok(())
    }

    fn sim_error(&self, message: &str) -> ModelError {
        ModelError::Simulation {
            time: self.t,
            message: message.to_string(),
        }
    }

    /// One piece: from `self.t` to the first of step end, regime change,
    /// reference step and switching event.
    fn piece(&mut self, t_end: f64) -> Result<(), ModelError> {
        let law = VoltageLaw {
            kg: self.k * self.g_on,
            a: 1.0 + self.k * self.p_ref(),
            v_min: self.fc.v_min,
            v_max: self.fc.v_max,
            t_v: self.fc.t_v,
        };
        let mut h = t_end - self.t;
        let mut end = PieceEnd::StepEnd;
        let vp = if let Some(mut tap) = self.tap {
            let v_set = self.v_set();
            let pending = tap.pending(v_set, self.t);
            self.tap = Some(tap);
            if let Some((t_move, dir)) = pending {
                let h_move = (t_move - self.t).max(0.0);
                if h_move <= h {
                    h = h_move;
                    end = PieceEnd::TapMove(dir);
                }
            }
            // v is constant between moves
            VoltagePiece {
                regime: Regime::Unclamped,
                r: self.v,
                gamma: 0.0,
                c: 0.0,
                mu: 1.0 / self.fc.t_v,
                exit: None,
            }
        } else {
            let regime = self
                .regime_hint
                .take()
                .unwrap_or_else(|| law.regime_at(self.v));
            law.piece(self.v, regime)
        };
        if let Some((t_exit, next)) = vp.exit {
            if t_exit < h {
                h = t_exit;
                end = PieceEnd::RegimeChange(next);
            }
        }
        if self.before_ref_step && self.fc.p_ref_step != 0.0 && self.fc.t_ref_step - self.t <= h {
            h = (self.fc.t_ref_step - self.t).max(0.0);
            end = PieceEnd::ReferenceStep;
        }

        if !vp.square_series(&mut self.series) {
            return Err(self.sim_error(&format!(
                "the voltage series needs more than {MAX_SERIES_TERMS} terms (|c| = {})",
                vp.c.abs()
            )));
        }
        self.work.pieces += 1;
        self.work.series_terms += self.series.len() as u64;
        self.prepare_coefficients(&vp);
        // Prefilter: theta_i can move by at most |K_i| expm1(h/tau_i) +
        // sum_j |b_ij| in the piece (0 < Z <= 1), and expm1(y) <= y/(1 - y);
        // only the TCLs this bound does not exclude are evaluated at h to
        // find the candidates. Then every TCL is evaluated once, at the
        // piece's end, instead of also at h when the piece ends at an event.
        let prefilter = vp.mu >= 0.0;
        if !prefilter {
            self.eval_all(&vp, h);
        }

        // Switching candidates: armed TCLs whose condition is true at h, in
        // the order of a linear estimate of their crossing time, so that the
        // earliest is usually located first and the others are skipped after
        // one evaluation (see SKIP_MARGIN; the result is the same as locating
        // every candidate).
        let mut t_first = f64::INFINITY;
        self.candidates.clear();
        let mut zm1 = std::mem::take(&mut self.zm1_root);
        for i in 0..self.theta.len() {
            self.t_cross[i] = f64::INFINITY;
            if !self.armed[i] {
                continue;
            }
            let g_start = self.condition(i, self.theta[i]);
            let g_end = if prefilter {
                let y = h * self.inv_tau[i];
                let reach = if y < 0.5 {
                    self.kc[i].abs() * (y / (1.0 - y)) + self.sum_abs_b[i]
                } else {
                    f64::INFINITY
                };
                if g_start + reach * (1.0 + 1e-9) + 1e-9 <= 0.0 {
                    continue;
                }
                self.condition(i, self.eval_one(&vp, i, h, &mut zm1).0)
            } else {
                self.condition(i, self.theta_end[i])
            };
            if g_end > 0.0 {
                self.candidates.push((h * -g_start / (g_end - g_start), i));
            }
        }
        self.zm1_root = zm1;
        let mut candidates = std::mem::take(&mut self.candidates);
        candidates.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for &(_, i) in &candidates {
            let t_test = t_first + SIMULTANEITY_WINDOW + SKIP_MARGIN;
            if t_test < h {
                let mut zm1 = std::mem::take(&mut self.zm1_root);
                let (th, _) = self.eval_one(&vp, i, t_test, &mut zm1);
                self.zm1_root = zm1;
                if self.condition(i, th) <= 0.0 {
                    continue;
                }
            }
            let t_i = self.locate(&vp, i, h);
            self.work.crossings += 1;
            self.t_cross[i] = t_i;
            t_first = t_first.min(t_i);
        }
        self.candidates = candidates;
        if prefilter && !t_first.is_finite() {
            self.eval_all(&vp, h);
        }

        if t_first.is_finite() {
            let h_e = t_first.min(h);
            self.eval_all(&vp, h_e);
            std::mem::swap(&mut self.theta, &mut self.theta_end);
            self.v = vp.v(h_e);
            self.t = if h_e >= h {
                self.piece_end_time(end, t_end, h)
            } else {
                self.t + h_e
            };
            let t_event = self.t;
            for i in 0..self.theta.len() {
                let fire = self.armed[i]
                    && (self.t_cross[i] <= t_first + SIMULTANEITY_WINDOW
                        || self.condition(i, self.theta[i]) > 0.0);
                if fire {
                    self.on[i] = !self.on[i];
                    if self.record_events {
                        self.events.push(SwitchEvent {
                            time: t_event,
                            tcl: i + 1,
                            on: self.on[i],
                        });
                    }
                }
                self.armed[i] = self.condition(i, self.theta[i]) <= 0.0;
            }
            self.update_g_on();
            self.regime_hint = None;
            if h_e >= h {
                match end {
                    PieceEnd::ReferenceStep => self.before_ref_step = false,
                    PieceEnd::TapMove(dir) => self.move_tap(dir),
                    PieceEnd::StepEnd | PieceEnd::RegimeChange(_) => {}
                }
            }
        } else {
            std::mem::swap(&mut self.theta, &mut self.theta_end);
            self.v = vp.v(h);
            self.t = self.piece_end_time(end, t_end, h);
            for i in 0..self.theta.len() {
                if !self.armed[i] {
                    self.armed[i] = self.condition(i, self.theta[i]) <= 0.0;
                }
            }
            match end {
                PieceEnd::StepEnd => self.regime_hint = None,
                PieceEnd::RegimeChange(next) => self.regime_hint = Some(next),
                PieceEnd::ReferenceStep => {
                    self.before_ref_step = false;
                    self.regime_hint = None;
                }
                PieceEnd::TapMove(dir) => {
                    self.regime_hint = None;
                    self.move_tap(dir);
                }
            }
        }
        Ok(())
    }

    fn piece_end_time(&self, end: PieceEnd, t_end: f64, h: f64) -> f64 {
        match end {
            PieceEnd::StepEnd => t_end,
            PieceEnd::ReferenceStep => self.fc.t_ref_step,
            PieceEnd::RegimeChange(_) | PieceEnd::TapMove(_) => (self.t + h).min(t_end),
        }
    }

    /// The controller's set point now: `clamp(1 + k (P_ref - P_total),
    /// v_min, v_max)`.
    pub fn v_set(&self) -> f64 {
        let s = 1.0 + self.k * (self.p_ref() - self.p_total());
        self.fc.v_max.min(self.fc.v_min.max(s))
    }

    /// Move the tap changer one tap in direction `dir`; the timer restarts.
    fn move_tap(&mut self, dir: i64) {
        if let Some(tap) = &mut self.tap {
            tap.j = (tap.j + dir).clamp(tap.j_lo, tap.j_hi);
            tap.timer = None;
            self.v = tap.voltage();
        }
    }

    /// Positive when TCL i's switching condition holds at temperature `th`:
    /// `th - theta_max` if on, `theta_min - th` if off.
    #[inline]
    fn condition(&self, i: usize, th: f64) -> f64 {
        if self.on[i] {
            th - self.theta_max[i]
        } else {
            self.theta_min[i] - th
        }
    }

    /// Per-TCL coefficients of `theta_i(t) = theta0 + K expm1(t/tau)
    /// - sum_j b_j (Z^j - 1)` for the piece (see the crate docs).
    fn prepare_coefficients(&mut self, vp: &VoltagePiece) {
        let n = self.theta.len();
        let nj = self.series.len();
        self.b.resize(n * nj, 0.0);
        let r2 = vp.r * vp.r;
        for i in 0..n {
            if self.on[i] {
                let rg0 = self.rg0[i];
                let theta_eq = self.theta_a[i] - rg0 * r2;
                let tmu = self.tau[i] * vp.mu;
                let bi = &mut self.b[i * nj..(i + 1) * nj];
                let (mut sum, mut sum_abs) = (0.0, 0.0);
                for (j, (bj, a)) in bi.iter_mut().zip(&self.series).enumerate() {
                    *bj = rg0 * a / (tmu * (j + 1) as f64 + 1.0);
                    sum += *bj;
                    sum_abs += bj.abs();
                }
                self.kc[i] = self.theta[i] - theta_eq + sum;
                self.sum_abs_b[i] = sum_abs;
            } else {
                self.kc[i] = self.theta[i] - self.theta_a[i];
                self.sum_abs_b[i] = 0.0;
            }
        }
    }

    /// `theta_end[i] = theta_i(x)` for every TCL.
    fn eval_all(&mut self, vp: &VoltagePiece, x: f64) {
        fill_zm1(&mut self.zm1, (-vp.mu * x).exp(), self.series.len());
        let nj = self.series.len();
        for i in 0..self.theta.len() {
            let mut th = self.theta[i] + self.kc[i] * (x * self.inv_tau[i]).exp_m1();
            if self.on[i] && nj > 0 {
                th -= dot(&self.b[i * nj..(i + 1) * nj], &self.zm1);
            }
            self.theta_end[i] = th;
        }
    }

    /// `theta_i(x)` and its time derivative.
    fn eval_one(&self, vp: &VoltagePiece, i: usize, x: f64, zm1: &mut Vec<f64>) -> (f64, f64) {
        let z = (-vp.mu * x).exp();
        let nj = self.series.len();
        let mut th = self.theta[i] + self.kc[i] * (x * self.inv_tau[i]).exp_m1();
        let mut p = 0.0;
        if self.on[i] {
            if nj > 0 {
                fill_zm1(zm1, z, nj);
                th -= dot(&self.b[i * nj..(i + 1) * nj], zm1);
            }
            let v = vp.v_of_z(z);
            p = self.rg0[i] * v * v;
        }
        let dth = (th - self.theta_a[i] + p) * self.inv_tau[i];
        (th, dth)
    }

    /// Time in (0, h] at which TCL i's condition becomes true: safeguarded
    /// Newton on the closed-form temperature (bisection when a Newton step
    /// leaves the bracket).
    fn locate(&mut self, vp: &VoltagePiece, i: usize, h: f64) -> f64 {
        let mut zm1 = std::mem::take(&mut self.zm1_root);
        let x = self.newton(vp, i, h, &mut zm1);
        self.zm1_root = zm1;
        x
    }

    fn newton(&self, vp: &VoltagePiece, i: usize, h: f64, zm1: &mut Vec<f64>) -> f64 {
        let sign = if self.on[i] { 1.0 } else { -1.0 };
        let (mut lo, mut hi) = (0.0, h);
        let mut x = h;
        let (th, dth) = self.eval_one(vp, i, x, zm1);
        let mut g = self.condition(i, th);
        let mut dg = sign * dth;
        for _ in 0..200 {
            let newton = x - g / dg;
            let (x_new, is_newton) = if newton > lo && newton < hi && dg > 0.0 {
                (newton, true)
            } else {
                (0.5 * (lo + hi), false)
            };
            let step = (x_new - x).abs();
            x = x_new;
            let (th, dth) = self.eval_one(vp, i, x, zm1);
            g = self.condition(i, th);
            dg = sign * dth;
            if g > 0.0 {
                hi = x;
            } else {
                lo = x;
            }
            if g == 0.0
                || (is_newton && step <= NEWTON_STEP_TOL)
                || hi - lo <= 4.0 * f64::EPSILON * hi
            {
                break;
            }
        }
        x
    }
}

/// The parts of a validation error, kept to report it again from `advance`.
fn invalid_parts(e: ModelError) -> (String, f64, String) {
    match e {
        ModelError::InvalidValue {
            name,
            value,
            reason,
        } => (name, value, reason),
        other => ("parameters".to_string(), f64::NAN, other.to_string()),
    }
}

/// `zm1[j] = Z^(j+1) - 1` for j < nj.
#[inline]
fn fill_zm1(zm1: &mut Vec<f64>, z: f64, nj: usize) {
    zm1.clear();
    let mut zp = 1.0;
    for _ in 0..nj {
        zp *= z;
        zm1.push(zp - 1.0);
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reset_restores_the_initial_state_and_applies_new_parameters() {
        let mut f = Feeder::new(FeederParams::default());
        f.set_k(2.0).unwrap();
        for _ in 0..30 {
            f.advance(1.0).unwrap();
        }
        assert!(!f.events().is_empty());
        f.params_mut().set("tcl3.theta_start", 20.1).unwrap();
        assert_eq!(f.theta().len(), 20);
        f.reset(None).unwrap();
        assert_eq!((f.time(), f.k(), f.outputs().v), (0.0, 0.0, 1.0));
        assert!(f.events().is_empty());
        assert_eq!(f.theta()[2], 20.1);
        assert_eq!(f.n_on(), 10);
        assert!((f.outputs().p_total - 1.4).abs() < 1e-14);
    }

    #[test]
    fn parameter_changes_wait_for_the_next_reset() {
        let mut a = Feeder::new(FeederParams::default());
        let mut b = a.clone();
        a.set_k(2.0).unwrap();
        b.set_k(2.0).unwrap();
        for step in 0..20 {
            if step == 5 {
                for (name, x) in [
                    ("P_ref_height", 0.5),
                    ("v_max", 1.01),
                    ("T_v", 3.0),
                    ("R", 100.0),
                ] {
                    a.params_mut().set(name, x).unwrap();
                }
            }
            a.advance(1.0).unwrap();
            b.advance(1.0).unwrap();
            assert_eq!(a.outputs(), b.outputs());
            assert_eq!(a.theta(), b.theta());
        }
        a.reset(None).unwrap();
        assert_eq!(a.outputs().p_ref, 0.5);
        assert_eq!(a.params().tcls[4].R, 100.0);
    }

    #[test]
    fn seeded_reset_draws_every_u_and_is_reproducible() {
        let run = |seed| {
            let mut f = Feeder::new(FeederParams::default());
            f.reset(Some(seed)).unwrap();
            f.set_k(0.5).unwrap();
            for _ in 0..100 {
                f.advance(1.0).unwrap();
            }
            (
                f.params().tcls.iter().map(|t| t.u).collect::<Vec<_>>(),
                f.outputs(),
                f.events().to_vec(),
            )
        };
        let (u, out, ev) = run(11);
        assert_eq!(u, stochastic_u(11, 20));
        let (u2, out2, ev2) = run(11);
        assert_eq!((u, out, ev), (u2, out2, ev2));
        assert_ne!(run(12).1, out);
    }

    #[test]
    fn the_reference_steps_down_at_t_ref_step_exactly() {
        let p = FeederParams::default().step_down(1.4, 1.1, 2.5);
        let mut f = Feeder::new(p);
        f.set_k(2.0).unwrap();
        f.advance(2.0).unwrap();
        assert!((f.outputs().p_ref - 1.4).abs() < 1e-15);
        f.advance(0.5).unwrap();
        assert_eq!(f.time(), 2.5);
        assert_eq!(f.outputs().p_ref, 1.1);
        f.advance(1.0).unwrap();
        assert_eq!(f.outputs().p_ref, 1.1);
        // t_ref_step <= 0: low from the start.
        let mut f = Feeder::new(FeederParams::default().step_down(1.4, 1.1, 0.0));
        assert_eq!(f.outputs().p_ref, 1.1);
        f.advance(1.0).unwrap();
        assert_eq!(f.outputs().p_ref, 1.1);
    }

    #[test]
    fn no_firing_at_initialisation_as_for_a_modelica_when() {
        // Off below theta_min cools further and never turns on; on above
        // theta_max warms further and never turns off.
        let mut p = FeederParams::new(2);
        p.tcls[0].on_start = false;
        p.tcls[0].theta_start = 19.7;
        p.tcls[1].on_start = true;
        p.tcls[1].theta_start = 20.3;
        let mut f = Feeder::new(p);
        f.advance(50.0).unwrap();
        assert!(f.events().is_empty());
        assert_eq!(f.on(), &[false, true]);
        assert!(f.theta()[0] < 19.7 && f.theta()[1] > 20.3);
    }

    #[test]
    fn simultaneous_events_are_logged_in_tcl_order() {
        // Two identical TCLs switch at the same instant.
        let mut p = FeederParams::new(3);
        p.tcls[2] = p.tcls[0];
        p.tcls[1].on_start = true;
        p.tcls[1].theta_start = 19.9;
        let mut f = Feeder::new(p);
        f.set_k(1.0).unwrap();
        f.advance(40.0).unwrap();
        let ev = f.events();
        let pairs: Vec<_> = ev
            .windows(2)
            .filter(|w| w[0].time == w[1].time)
            .map(|w| (w[0].tcl, w[1].tcl))
            .collect();
        assert!(!pairs.is_empty());
        assert!(pairs.iter().all(|&(a, b)| (a, b) == (1, 3)), "{pairs:?}");
        assert_eq!(f.theta()[0], f.theta()[2]);
    }

    #[test]
    fn event_log_can_be_disabled_and_cleared() {
        let mut f = Feeder::new(FeederParams::default());
        f.record_events(false);
        f.advance(60.0).unwrap();
        assert!(f.events().is_empty());
        f.record_events(true);
        f.advance(60.0).unwrap();
        assert!(!f.events().is_empty());
        f.clear_events();
        assert!(f.events().is_empty());
    }

    #[test]
    fn bad_input_gives_errors_not_panics() {
        let mut f = Feeder::new(FeederParams::default());
        assert!(f.advance(0.0).is_err());
        assert!(f.advance(f64::NAN).is_err());
        assert!(f.set_k(-1.0).is_err());
        assert!(f.set_k(f64::INFINITY).is_err());
        let e = f.params_mut().set("tcl3.thta_a", 30.0).unwrap_err();
        assert!(e.to_string().contains("tcl3.theta_a"), "{e}");
        f.params_mut().set("T_v", -1.0).unwrap();
        assert!(f.reset(None).is_err());
        assert!(
            f.advance(1.0).is_err(),
            "must not run with invalid parameters"
        );
        f.params_mut().set("T_v", 0.5).unwrap();
        f.reset(None).unwrap();
        f.advance(1.0).unwrap();

        let p = FeederParams {
            v_min: 0.0,
            ..FeederParams::default()
        };
        assert!(Feeder::try_new(p.clone()).is_err());
        let mut f = Feeder::new(p);
        let e = f.advance(1.0).unwrap_err().to_string();
        assert!(e.contains("v_min"), "{e}");
    }

    #[test]
    fn a_dying_tcl_eventually_reports_a_non_finite_state() {
        let mut p = FeederParams::new(1);
        p.tcls[0].on_start = false;
        p.tcls[0].theta_start = 19.0; // below the band: never switches on
        let mut f = Feeder::new(p);
        assert!(f.advance(1e7).is_err());
    }

    #[test]
    fn large_feeders_locate_about_one_crossing_per_event() {
        let mut f = Feeder::new(FeederParams::new(2000));
        f.reset(Some(3)).unwrap();
        f.set_k(2.0).unwrap();
        for _ in 0..20 {
            f.advance(1.0).unwrap();
        }
        let (w, events) = (f.work(), f.events().len() as u64);
        assert!(events > 500, "{events} events");
        assert!(
            w.crossings <= events + events / 20,
            "{w:?} for {events} events"
        );
        assert!(f.events().windows(2).all(|e| e[0].time <= e[1].time));
        f.reset(None).unwrap();
        assert_eq!(f.work(), Work::default());
    }
}
