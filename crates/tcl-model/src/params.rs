//! Parameters of the feeder, named as in the FMU (docs/model.md sections 1-2), so a
//! parameter set can be applied to either backend by name.
#![allow(non_snake_case)] // field names are the FMU's variable names

use crate::error::ModelError;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Reference power per TCL, p.u. (**our choice**): the paper's 1.2 p.u. for
/// its 20 TCLs, so that the default reference keeps the same ratio to the
/// feeder's power for any number of TCLs (docs/model.md section 2).
pub const REFERENCE_POWER_PER_TCL: f64 = 0.06;

/// The default constant reference power of a feeder of `n` TCLs:
/// [`REFERENCE_POWER_PER_TCL`]` * n` (exactly 1.2 for n = 20). The exported
/// `TCLGrid.Feeder` uses the same rule (`P_ref_height = 0.06 * n`).
pub fn default_reference_power(n: usize) -> f64 {
    REFERENCE_POWER_PER_TCL * n as f64
}

/// The paper's default APL bin range for 20 TCLs (100 equal-width bins on
/// [0.1, 1.7], outer bins open-ended; docs/model.md section 4).
pub const APL_BIN_RANGE_20: (f64, f64) = (0.1, 1.7);

/// The default APL bin range for a feeder of `n` TCLs (**our choice**): the
/// paper's [0.1, 1.7] scaled by `n / 20`, like the reference power, i.e.
/// 0.005 to 0.085 p.u. per TCL; exactly (0.1, 1.7) for n = 20.
pub fn default_apl_bin_range(n: usize) -> (f64, f64) {
    let scale = |x: f64| x * n as f64 / 20.0;
    (scale(APL_BIN_RANGE_20.0), scale(APL_BIN_RANGE_20.1))
}

/// Capacitance of TCL `i` (1-based) in a feeder of `n`. The paper lists 20
/// values, 2.0, 2.2286, ..., 6.3429: `2.0 + (i - 1) * 1.6 / 7` rounded to 4
/// decimals. For any `n` (**our choice**) the same range
/// [2.0, 2.0 + 19 * 1.6 / 7] is spread evenly over the TCLs and rounded the
/// same way (n = 1: 2.0). This is the rule of `modelica/TCLGrid.mo`, written
/// with the same operations in the same order, so both give the same bits.
pub fn capacitance(i: usize, n: usize) -> f64 {
    let spread = 1.6 / 7.0 * 19.0 * (i as f64 - 1.0) / (n.max(2) - 1) as f64;
    (1e4 * (2.0 + spread) + 0.5).floor() / 1e4
}

/// Number of TCLs that start on (**our choice**, the paper's 10 of 20): the
/// first `ceil(n / 2)`.
pub fn initially_on(n: usize) -> usize {
    n.div_ceil(2)
}

/// Initial temperature of TCL `i` (1-based) in a feeder of `n` (**our
/// choice**; the paper gives none): with `m = ceil(n / 2)`, the
/// `(mod(i - 1, m) + 1)`-th of `m` evenly spaced points inside the default
/// dead band, `19.75 + (mod(i - 1, m) + 0.5) / m * 0.5`; for n = 20 the
/// docs/model.md rule with groups of ten (19.775, 19.825, ..., 20.225).
pub fn initial_temperature(i: usize, n: usize) -> f64 {
    let m = initially_on(n).max(1);
    let d = TclParams::default();
    d.theta_min + (((i - 1) % m) as f64 + 0.5) / m as f64 * (d.theta_max - d.theta_min)
}

/// Names of the per-TCL parameters, as in `tcl[N].<name>`.
pub const TCL_PARAMETER_NAMES: [&str; 10] = [
    "R",
    "C",
    "g0",
    "theta_a",
    "theta_min",
    "theta_max",
    "u",
    "range",
    "theta_start",
    "on_start",
];

/// Names of the feeder-level parameters.
pub const FEEDER_PARAMETER_NAMES: [&str; 6] = [
    "P_ref_height",
    "P_ref_step",
    "t_ref_step",
    "v_min",
    "v_max",
    "T_v",
];

/// The tap changer's parameters (**our choice**, docs/model.md section 2,
/// "tap changer"): the native model has them beside the lag's `T_v`
/// (`tap_step = 0`, the default, is the first-order lag of
/// `TCLGrid.Feeder`); in Modelica the tap changer is the separate model
/// `TCLGrid.TapFeeder` with the same two parameters (`TCLGrid.Feeder` and
/// its FMU have neither, so its results stay bit-identical).
pub const TAP_CHANGER_PARAMETER_NAMES: [&str; 2] = ["tap_step", "tap_delay"];

/// Parameters of one TCL (docs/model.md section 1); the FMU names them
/// `tcl[N].<field>`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TclParams {
    /// Thermal resistance, degC/kW.
    pub R: f64,
    /// Thermal capacitance (lower end of the range `[C, C + range]`).
    pub C: f64,
    /// Conductance: power in p.u. at v = 1 p.u. when on.
    pub g0: f64,
    /// Ambient temperature, degC.
    pub theta_a: f64,
    /// Lower edge of the dead band, degC.
    pub theta_min: f64,
    /// Upper edge of the dead band, degC.
    pub theta_max: f64,
    /// Stochastic component in [0, 1] (0: deterministic case).
    pub u: f64,
    /// Width of the capacitance range.
    pub range: f64,
    /// Initial temperature, degC.
    pub theta_start: f64,
    /// Initial switch state.
    pub on_start: bool,
}

impl Default for TclParams {
    /// The paper's defaults; `C`, `theta_start` and `on_start` are those of TCL 1.
    fn default() -> Self {
        Self {
            R: 200.0,
            C: 2.0,
            g0: 0.14,
            theta_a: 32.0,
            theta_min: 19.75,
            theta_max: 20.25,
            u: 0.0,
            range: 4.5,
            theta_start: 20.0,
            on_start: true,
        }
    }
}

impl TclParams {
    /// Thermal time constant `R (C + u range)` in s: the denominator of the
    /// temperature equation.
    pub fn tau(&self) -> f64 {
        self.R * (self.C + self.u * self.range)
    }

    /// What TCL `index` (1-based, for the names in the error: `tcl[3].C`)
    /// needs to make physical sense: finite values, `R`, `C` and `g0` > 0,
    /// `u` in [0, 1], `range >= 0`, a dead band `theta_min < theta_max`
    /// and so a positive, finite time constant `R (C + u range)`.
    pub fn check(&self, index: usize) -> Result<(), ModelError> {
        let name = |p: &str| format!("tcl[{index}].{p}");
        let bad = |p: &str, value: f64, reason: String| {
            Err(ModelError::InvalidValue {
                name: name(p),
                value,
                reason,
            })
        };
        for p in TCL_PARAMETER_NAMES {
            let x = self.get(p).unwrap_or(0.0);
            if !x.is_finite() {
                return bad(p, x, "not a finite number".into());
            }
        }
        for (p, x) in [("R", self.R), ("C", self.C), ("g0", self.g0)] {
            if x <= 0.0 {
                return bad(p, x, "must be > 0".into());
            }
        }
        if !(0.0..=1.0).contains(&self.u) {
            return bad("u", self.u, "must be in [0, 1]".into());
        }
        if self.range < 0.0 {
            return bad("range", self.range, "must be >= 0".into());
        }
        if self.theta_max <= self.theta_min {
            return bad(
                "theta_max",
                self.theta_max,
                format!("must be above {} = {}", name("theta_min"), self.theta_min),
            );
        }
        if !(self.tau() > 0.0 && self.tau().is_finite()) {
            return bad(
                "C",
                self.C,
                "the time constant R * (C + u * range) must be positive and finite".into(),
            );
        }
        Ok(())
    }

    fn get(&self, name: &str) -> Option<f64> {
        Some(match name {
            "R" => self.R,
            "C" => self.C,
            "g0" => self.g0,
            "theta_a" => self.theta_a,
            "theta_min" => self.theta_min,
            "theta_max" => self.theta_max,
            "u" => self.u,
            "range" => self.range,
            "theta_start" => self.theta_start,
            "on_start" => f64::from(u8::from(self.on_start)),
            _ => return None,
        })
    }

    fn slot(&mut self, name: &str) -> Option<&mut f64> {
        Some(match name {
            "R" => &mut self.R,
            "C" => &mut self.C,
            "g0" => &mut self.g0,
            "theta_a" => &mut self.theta_a,
            "theta_min" => &mut self.theta_min,
            "theta_max" => &mut self.theta_max,
            "u" => &mut self.u,
            "range" => &mut self.range,
            "theta_start" => &mut self.theta_start,
            _ => return None,
        })
    }

    /// Set one field by its FMU name (without the `tclN.` prefix). A Boolean
    /// (`on_start`) is true for any nonzero value, as for the FMU backend.
    pub(crate) fn set(&mut self, name: &str, value: f64) -> bool {
        if name == "on_start" {
            self.on_start = value != 0.0;
            return true;
        }
        match self.slot(name) {
            Some(slot) => {
                *slot = value;
                true
            }
            None => false,
        }
    }
}

/// Every parameter of the feeder (docs/model.md section 2), with per-TCL values.
#[derive(Debug, Clone, PartialEq)]
pub struct FeederParams {
    /// One entry per TCL; `tcls[i]` is the FMU's `tcl[i+1]`.
    pub tcls: Vec<TclParams>,
    /// Reference power after `t_ref_step`, p.u.
    pub P_ref_height: f64,
    /// Extra reference power before `t_ref_step`, p.u.
    pub P_ref_step: f64,
    /// Time of the reference step, s.
    pub t_ref_step: f64,
    /// Lower voltage limit of the controller, p.u.
    pub v_min: f64,
    /// Upper voltage limit of the controller, p.u.
    pub v_max: f64,
    /// Time constant of the voltage regulation, s.
    pub T_v: f64,
    /// Tap changer (see [`TAP_CHANGER_PARAMETER_NAMES`]; `TCLGrid.TapFeeder`): with
    /// `tap_step > 0` the bus voltage takes only the values `1 + j tap_step`
    /// within `[v_min, v_max]`, moving one tap towards the controller's set
    /// point once the set point has been nearer another tap for `tap_delay`
    /// seconds; 0 (default): the first-order lag with time constant `T_v`.
    pub tap_step: f64,
    /// Delay of each tap move, s (tap changer only).
    pub tap_delay: f64,
}

impl Default for FeederParams {
    /// The 20-TCL feeder of docs/model.md with a constant RPL of 1.2.
    fn default() -> Self {
        Self::new(20)
    }
}

impl FeederParams {
    /// A feeder of `n` TCLs with the docs/model.md defaults: [`capacitance`],
    /// [`initially_on`], [`initial_temperature`] and a constant reference of
    /// [`default_reference_power`]`(n)`, the rules of `modelica/TCLGrid.mo`.
    /// For `n = 20` this is exactly the paper's feeder with RPL 1.2.
    pub fn new(n: usize) -> Self {
        let base = TclParams::default();
        let n_on = initially_on(n);
        let tcls = (1..=n)
            .map(|i| TclParams {
                C: capacitance(i, n),
                theta_start: initial_temperature(i, n),
                on_start: i <= n_on,
                ..base
            })
            .collect();
        Self {
            tcls,
            P_ref_height: default_reference_power(n),
            P_ref_step: 0.0,
            t_ref_step: 100.0,
            v_min: 0.9,
            v_max: 1.1,
            T_v: 0.5,
            tap_step: 0.0,
            tap_delay: 0.0,
        }
    }

    /// Number of TCLs.
    pub fn n_tcl(&self) -> usize {
        self.tcls.len()
    }

    /// Constant reference power `height`.
    pub fn constant_rpl(mut self, height: f64) -> Self {
        self.P_ref_height = height;
        self.P_ref_step = 0.0;
        self
    }

    /// Step-down reference: `high` before `t_step`, `low` from `t_step` on
    /// (docs/model.md: 1.4 -> 1.1 at the middle of the episode).
    pub fn step_down(mut self, high: f64, low: f64, t_step: f64) -> Self {
        self.P_ref_height = low;
        self.P_ref_step = high - low;
        self.t_ref_step = t_step;
        self
    }

    /// Every settable name: the feeder parameters, then `tcl[N].<name>` for
    /// every TCL (also accepted: the names of the scalar model before arrays,
    /// `tclN.<name>`).
    pub fn names(&self) -> Vec<String> {
        let mut names: Vec<String> = FEEDER_PARAMETER_NAMES
            .iter()
            .chain(&TAP_CHANGER_PARAMETER_NAMES)
            .map(|s| s.to_string())
            .collect();
        for i in 1..=self.n_tcl() {
            names.extend(TCL_PARAMETER_NAMES.iter().map(|p| format!("tcl[{i}].{p}")));
        }
        names
    }

    /// Value of a parameter by FMU name (`on_start` as 0/1); a bare TCL name
    /// gives TCL 1's value.
    pub fn get(&self, name: &str) -> Result<f64, ModelError> {
        let feeder = match name {
            "P_ref_height" => Some(self.P_ref_height),
            "P_ref_step" => Some(self.P_ref_step),
            "t_ref_step" => Some(self.t_ref_step),
            "v_min" => Some(self.v_min),
            "v_max" => Some(self.v_max),
            "T_v" => Some(self.T_v),
            "tap_step" => Some(self.tap_step),
            "tap_delay" => Some(self.tap_delay),
            _ => None,
        };
        if let Some(x) = feeder {
            return Ok(x);
        }
        match self.resolve_tcl(name) {
            Some((Some(i), p)) => self.tcls[i].get(p).ok_or_else(|| self.unknown(name)),
            Some((None, p)) => self
                .tcls
                .first()
                .and_then(|t| t.get(p))
                .ok_or_else(|| self.unknown(name)),
            None => Err(self.unknown(name)),
        }
    }

    /// Set a parameter by FMU name: `P_ref_height`, ..., `tcl[N].R` (or
    /// `tclN.R`), ...; a bare TCL name (`u`, `C`, ...) sets it on every TCL. The value must be
    /// finite; physical consistency is checked by [`FeederParams::validate`].
    pub fn set(&mut self, name: &str, value: f64) -> Result<(), ModelError> {
        if !value.is_finite() {
            return Err(ModelError::InvalidValue {
                name: name.to_string(),
                value,
                reason: "not a finite number".to_string(),
            });
        }
        let feeder = match name {
            "P_ref_height" => Some(&mut self.P_ref_height),
            "P_ref_step" => Some(&mut self.P_ref_step),
            "t_ref_step" => Some(&mut self.t_ref_step),
            "v_min" => Some(&mut self.v_min),
            "v_max" => Some(&mut self.v_max),
            "T_v" => Some(&mut self.T_v),
            "tap_step" => Some(&mut self.tap_step),
            "tap_delay" => Some(&mut self.tap_delay),
            _ => None,
        };
        if let Some(slot) = feeder {
            *slot = value;
            return Ok(());
        }
        match self.resolve_tcl(name) {
            Some((Some(i), p)) if self.tcls[i].set(p, value) => Ok(()),
            Some((None, p)) if TCL_PARAMETER_NAMES.contains(&p) => {
                for t in &mut self.tcls {
                    t.set(p, value);
                }
                Ok(())
            }
            _ => Err(self.unknown(name)),
        }
    }

    /// Split `tcl[N].p` (or `tclN.p`) into (Some(N-1), p) if N is in range, a
    /// bare name into (None, name); anything else is None.
    fn resolve_tcl<'a>(&self, name: &'a str) -> Option<(Option<usize>, &'a str)> {
        match name.split_once('.') {
            None => Some((None, name)),
            Some((inst, p)) => {
                let idx = tcl_index(inst)?;
                (1..=self.n_tcl())
                    .contains(&idx)
                    .then_some((Some(idx - 1), p))
            }
        }
    }

    fn unknown(&self, name: &str) -> ModelError {
        let hint = if name == "k_in" {
            " (k_in is the controller input: set it with set_k)".to_string()
        } else if let Some((inst, p)) = name
            .split_once('.')
            .filter(|(inst, _)| tcl_index(inst).is_some_and(|i| i <= self.n_tcl()))
        {
            // a known TCL, a misspelt parameter: suggest in the user's spelling
            did_you_mean::hint(
                name,
                TCL_PARAMETER_NAMES
                    .iter()
                    .filter(|q| **q != p)
                    .map(|q| format!("{inst}.{q}")),
            )
        } else {
            did_you_mean::hint(
                name,
                self.names()
                    .into_iter()
                    .chain(TCL_PARAMETER_NAMES.iter().map(|s| s.to_string())),
            )
        };
        ModelError::UnknownParameter {
            name: name.to_string(),
            hint,
        }
    }

    /// Check that the parameters make physical sense: finite values, a
    /// reference power that is never negative (`P_ref_height`, and
    /// `P_ref_height + P_ref_step` before a step at `t_ref_step > 0`),
    /// `T_v > 0`, `0 < v_min <= v_max`, a sane tap changer, and every TCL
    /// as [`TclParams::check`] requires. The error names the parameter by
    /// its FMU name (`tcl[150].C`) and, for a pair, the other one too.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |name: String, value: f64, reason: String| ModelError::InvalidValue {
            name,
            value,
            reason,
        };
        for name in FEEDER_PARAMETER_NAMES
            .iter()
            .chain(&TAP_CHANGER_PARAMETER_NAMES)
        {
            let x = self.get(name)?;
            if !x.is_finite() {
                return Err(bad((*name).to_string(), x, "not a finite number".into()));
            }
        }
        if self.P_ref_height < 0.0 {
            return Err(bad(
                "P_ref_height".into(),
                self.P_ref_height,
                "a reference power cannot be negative".into(),
            ));
        }
        let before_step = self.P_ref_height + self.P_ref_step;
        if self.t_ref_step > 0.0 && before_step < 0.0 {
            return Err(bad(
                "P_ref_step".into(),
                self.P_ref_step,
                format!(
                    "the reference power before t_ref_step, P_ref_height + P_ref_step = {before_step}, cannot be negative"
                ),
            ));
        }
        if self.T_v <= 0.0 {
            return Err(bad("T_v".into(), self.T_v, "must be > 0".into()));
        }
        if self.v_min <= 0.0 {
            return Err(bad("v_min".into(), self.v_min, "must be > 0".into()));
        }
        if self.v_max < self.v_min {
            return Err(bad(
                "v_max".into(),
                self.v_max,
                format!("must be >= v_min = {}", self.v_min),
            ));
        }
        if self.tap_step < 0.0 {
            return Err(bad("tap_step".into(), self.tap_step, "must be >= 0".into()));
        }
        if self.tap_delay < 0.0 {
            return Err(bad(
                "tap_delay".into(),
                self.tap_delay,
                "must be >= 0".into(),
            ));
        }
        if self.tap_step > 0.0 && self.tap_delay <= 0.0 {
            return Err(bad(
                "tap_delay".into(),
                self.tap_delay,
                "a tap changer needs a delay > 0 (without one a high gain makes it hunt between taps at one instant)".into(),
            ));
        }
        if self.tap_step > 0.0 && !(self.v_min <= 1.0 && 1.0 <= self.v_max) {
            return Err(bad(
                "tap_step".into(),
                self.tap_step,
                "a tap changer starts at v = 1, so it needs v_min <= 1 <= v_max".into(),
            ));
        }
        if self.tap_step > 0.0 && (self.v_max - self.v_min) / self.tap_step > 1e6 {
            return Err(bad(
                "tap_step".into(),
                self.tap_step,
                "more than a million taps between v_min and v_max".into(),
            ));
        }
        for (i, t) in self.tcls.iter().enumerate() {
            t.check(i + 1)?;
        }
        Ok(())
    }
}

/// N of a TCL instance name `tcl[N]` (the FMU's) or `tclN` (the scalar
/// model's before arrays), without leading zeros.
pub fn tcl_index(instance: &str) -> Option<usize> {
    let rest = instance.strip_prefix("tcl")?;
    let digits = rest
        .strip_prefix('[')
        .and_then(|r| r.strip_suffix(']'))
        .unwrap_or(rest);
    if digits.is_empty() || digits.starts_with('0') || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok()
}

/// The stochastic components `u_i ~ U[0, 1)` for one episode, from a seed.
///
/// Every simulator of the feeder takes its draws from this one function, so
/// the same seed gives the same episode on the native model and the FMU. The generator is ChaCha8 (stable across
/// platforms and `rand` versions of the same major).
pub fn stochastic_u(seed: u64, n: usize) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| rng.gen::<f64>()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's capacitances (docs/model.md section 2), as a known answer.
    const PAPER_C: [f64; 20] = [
        2.0, 2.2286, 2.4571, 2.6857, 2.9143, 3.1429, 3.3714, 3.6, 3.8286, 4.0571, 4.2857, 4.5143,
        4.7429, 4.9714, 5.2, 5.4286, 5.6571, 5.8857, 6.1143, 6.3429,
    ];

    #[test]
    fn default_feeder_matches_model_md() {
        let p = FeederParams::default();
        assert_eq!(p.n_tcl(), 20);
        let theta = [
            19.775, 19.825, 19.875, 19.925, 19.975, 20.025, 20.075, 20.125, 20.175, 20.225,
        ];
        for (i, t) in p.tcls.iter().enumerate() {
            assert_eq!(t.C, PAPER_C[i], "bit for bit");
            assert_eq!(t.on_start, i < 10);
            assert_eq!(t.theta_start, theta[i % 10], "bit for bit");
            assert_eq!(
                (t.R, t.g0, t.theta_a, t.u, t.range),
                (200.0, 0.14, 32.0, 0.0, 4.5)
            );
        }
        assert_eq!(p.tcls[6].theta_start, 19.75 + 6.5 / 10.0 * 0.5);
        assert_eq!((p.P_ref_height, p.P_ref_step), (1.2, 0.0));
        assert_eq!((p.v_min, p.v_max, p.T_v), (0.9, 1.1, 0.5));
        p.validate().unwrap();
    }

    #[test]
    fn other_sizes_spread_the_same_capacitances_and_split_on_and_off() {
        let p = FeederParams::new(5);
        let c: Vec<f64> = p.tcls.iter().map(|t| t.C).collect();
        assert_eq!(c, [2.0, 3.0857, 4.1714, 5.2571, 6.3429]);
        assert_eq!(p.tcls.iter().filter(|t| t.on_start).count(), 3);
        let theta: Vec<f64> = p.tcls.iter().map(|t| t.theta_start).collect();
        let third = |j: f64| 19.75 + (j + 0.5) / 3.0 * 0.5;
        assert_eq!(
            theta,
            [third(0.0), third(1.0), third(2.0), third(0.0), third(1.0)]
        );
        let one = FeederParams::new(1);
        assert_eq!((one.tcls[0].C, one.tcls[0].theta_start), (2.0, 20.0));
        assert!(one.tcls[0].on_start);
        let big = FeederParams::new(10_000);
        assert_eq!(big.tcls[9_999].C, 6.3429);
        assert_eq!(big.tcls.iter().filter(|t| t.on_start).count(), 5_000);
        assert!(big.tcls.windows(2).all(|w| w[0].C <= w[1].C));
        big.validate().unwrap();
    }

    #[test]
    fn the_reference_power_and_the_apl_bins_scale_with_n() {
        assert_eq!(FeederParams::default().P_ref_height, 1.2);
        assert_eq!(default_reference_power(20), 1.2);
        assert_eq!(FeederParams::new(200).P_ref_height, 0.06 * 200.0);
        assert_eq!(default_apl_bin_range(20), (0.1, 1.7));
        let (lo, hi) = default_apl_bin_range(2000);
        assert!((lo - 10.0).abs() < 1e-12 && (hi - 170.0).abs() < 1e-12);
    }

    #[test]
    fn tcl_instances_are_named_with_brackets_or_the_old_scalar_names() {
        assert_eq!(tcl_index("tcl[7]"), Some(7));
        assert_eq!(tcl_index("tcl7"), Some(7));
        for bad in [
            "tcl[07]", "tcl07", "tcl[]", "tcl", "tcl[7", "tc7", "tcl[-1]", "tcl[1]x",
        ] {
            assert_eq!(tcl_index(bad), None, "{bad}");
        }
    }

    #[test]
    fn set_by_fmu_name_and_broadcast() {
        let mut p = FeederParams::default();
        p.set("tcl[7].R", 150.0).unwrap();
        assert_eq!(p.tcls[6].R, 150.0);
        assert_eq!(p.tcls[5].R, 200.0);
        assert_eq!(p.get("tcl[7].R").unwrap(), 150.0);
        // the scalar model's names stay accepted
        assert_eq!(p.get("tcl7.R").unwrap(), 150.0);
        p.set("tcl3.C", 2.5).unwrap();
        assert_eq!(p.tcls[2].C, 2.5);
        assert!(p.names().contains(&"tcl[20].theta_start".to_string()));
        p.set("u", 0.3).unwrap();
        assert!(p.tcls.iter().all(|t| t.u == 0.3));
        p.set("tcl20.on_start", 1.0).unwrap();
        assert!(p.tcls[19].on_start);
        p.set("v_max", 1.05).unwrap();
        assert_eq!(p.v_max, 1.05);
    }

    #[test]
    fn unknown_names_get_a_nearest_name_hint() {
        let mut p = FeederParams::default();
        let e = p.set("tcl7.thetamin", 1.0).unwrap_err().to_string();
        assert!(e.contains("`tcl7.theta_min`"), "{e}");
        let e = p.set("tcl[7].thetamin", 1.0).unwrap_err().to_string();
        assert!(e.contains("`tcl[7].theta_min`"), "{e}");
        let e = p.set("tcl[21].u", 1.0).unwrap_err().to_string();
        assert!(e.contains("unknown parameter `tcl[21].u`"), "{e}");
        let e = p.set("tcl21.u", 1.0).unwrap_err().to_string();
        assert!(e.contains("unknown parameter `tcl21.u`"), "{e}");
        let e = p.set("Tv", 1.0).unwrap_err().to_string();
        assert!(e.contains("`T_v`"), "{e}");
        assert!(p.set("tcl07.u", 1.0).is_err());
        assert!(p.set("tcl[07].u", 1.0).is_err());
        assert!(p
            .set("k_in", 1.0)
            .unwrap_err()
            .to_string()
            .contains("set_k"));
        assert!(matches!(
            p.set("u", f64::NAN),
            Err(ModelError::InvalidValue { .. })
        ));
    }

    #[test]
    fn validate_rejects_unphysical_values() {
        let p = FeederParams {
            v_min: 1.2,
            ..FeederParams::default()
        };
        assert!(p.validate().is_err());
        let mut p = FeederParams::default();
        p.tcls[3].theta_max = 19.0;
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("tcl[4].theta_max"), "{e}");
        let p = FeederParams {
            T_v: 0.0,
            ..FeederParams::default()
        };
        assert!(p.validate().is_err());
        let e = FeederParams::default()
            .constant_rpl(-1.2)
            .validate()
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("`P_ref_height`") && e.contains("negative"),
            "{e}"
        );
        let e = FeederParams::default()
            .step_down(-0.1, 1.1, 100.0)
            .validate()
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("`P_ref_step`") && e.contains("before t_ref_step"),
            "{e}"
        );
        for (field, value) in [("C", 0.0), ("g0", 0.0), ("u", 1.5), ("range", -1.0)] {
            let mut p = FeederParams::new(200);
            p.set(&format!("tcl[150].{field}"), value).unwrap();
            let e = p.validate().unwrap_err().to_string();
            assert!(e.contains(&format!("`tcl[150].{field}`")), "{field}: {e}");
        }
    }

    #[test]
    fn step_down_helper() {
        let p = FeederParams::default().step_down(1.4, 1.1, 100.0);
        assert_eq!(p.P_ref_height, 1.1);
        assert!((p.P_ref_step - 0.3).abs() < 1e-15);
        assert_eq!(p.t_ref_step, 100.0);
    }

    #[test]
    fn stochastic_u_is_reproducible_and_in_unit_interval() {
        let a = stochastic_u(42, 20);
        assert_eq!(a, stochastic_u(42, 20));
        assert_ne!(a, stochastic_u(43, 20));
        assert!(a.iter().all(|&u| (0.0..1.0).contains(&u)));
    }
}
