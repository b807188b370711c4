//! Closed-form voltage between discrete events.
//!
//! With the set of "on" TCLs and `P_ref` fixed, `P_total = G v^2` with
//! `G = sum of g0 over the on TCLs`, so the voltage obeys the scalar
//! autonomous ODE
//!
//! ```text
//! T_v v' = clamp(a - kG v^2, v_min, v_max) - v,      a = 1 + k P_ref.
//! ```
//!
//! On each of its three regimes the solution has the same shape
//!
//! ```text
//! v(t) = r + gamma Z / (1 - c Z),     Z = exp(-mu t),  |c| < 1,
//! ```
//!
//! - clamped at `v_max` or `v_min` (linear ODE): `r` = the limit, `c = 0`,
//!   `gamma = v0 - r`, `mu = 1 / T_v`;
//! - unclamped (Riccati with constant coefficients, roots `r1 > 0 > r2` of
//!   `kG v^2 + v - a`): `r = r1`, `c = (v0 - r1) / (v0 - r2)`,
//!   `gamma = (r1 - r2) c`, `mu = sqrt(1 + 4 kG a) / T_v`
//!   (`kG = 0` is the linear case `r = clamp(a)`).
//!
//! Since the right-hand side is a continuous function of `v` alone, `v` moves
//! monotonically towards the one equilibrium and passes every regime
//! boundary at most once; the boundary crossing time is closed form too.
//!
//! For the temperatures the square is expanded in powers of `Z`:
//! `v^2 = r^2 + sum_{j>=1} A_j Z^j` with (writing `p_j = (r1 - r2) c^j`)
//! `A_1 = 2 r gamma`, `A_j = 2 r p_j + (j - 1) gamma p_{j-1}`, from
//! `q/(1-q) = sum q^j` and `(q/(1-q))^2 = sum (j-1) q^j`, `q = cZ`. The series
//! is cut where a rigorous bound of its tail is below [`SERIES_TOL`]; for the
//! clamped regimes it is exact with two terms.

/// Absolute tolerance on the tail of the `v^2` series (p.u.^2).
pub const SERIES_TOL: f64 = 1e-18;

/// Most series terms accepted; more means `|c|` close to 1, which needs
/// voltage limits that differ by orders of magnitude.
pub const MAX_SERIES_TERMS: usize = 20_000;

/// Which branch of the clamp is active.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Regime {
    /// `v_set = v_max`.
    ClampHigh,
    /// `v_set = 1 + k (P_ref - P_total)`.
    Unclamped,
    /// `v_set = v_min`.
    ClampLow,
}

/// The fixed inputs of the voltage ODE during one stretch without events.
#[derive(Debug, Clone, Copy)]
pub struct VoltageLaw {
    /// `k * G`, where `G` is the summed `g0` of the on TCLs.
    pub kg: f64,
    /// `1 + k * P_ref`.
    pub a: f64,
    /// Lower limit of the set point.
    pub v_min: f64,
    /// Upper limit of the set point.
    pub v_max: f64,
    /// Time constant `T_v`, s.
    pub t_v: f64,
}

/// The voltage from `v0` at relative time 0 while one regime holds.
#[derive(Debug, Clone, Copy)]
pub struct VoltagePiece {
    pub regime: Regime,
    /// Limit of `v` in this regime (equilibrium or clamp value).
    pub r: f64,
    /// Amplitude: `v(0) = r + gamma / (1 - c)`.
    pub gamma: f64,
    /// Riccati ratio `(v0 - r1) / (v0 - r2)`; 0 for the linear regimes.
    pub c: f64,
    /// Decay rate, 1/s.
    pub mu: f64,
    /// Relative time at which `v` crosses into the next regime, and that regime.
    pub exit: Option<(f64, Regime)>,
}

impl VoltageLaw {
    /// Regime at `v` from the clamp's argument (ties go to `Unclamped`; a
    /// piece started exactly on a boundary and leaving it exits at once).
    pub fn regime_at(&self, v: f64) -> Regime {
        let s = self.a - self.kg * v * v;
        if s > self.v_max {
            Regime::ClampHigh
        } else if s < self.v_min {
            Regime::ClampLow
        } else {
            Regime::Unclamped
        }
    }

    /// The piece starting at `v0` in `regime`.
    pub fn piece(&self, v0: f64, regime: Regime) -> VoltagePiece {
        let lin_mu = 1.0 / self.t_v;
        if self.kg == 0.0 {
            // v_set is the constant clamp(a): linear, no regime change.
            let r = self.a.max(self.v_min).min(self.v_max);
            return VoltagePiece {
                regime,
                r,
                gamma: v0 - r,
                c: 0.0,
                mu: lin_mu,
                exit: None,
            };
        }
        match regime {
            Regime::ClampHigh => {
                let r = self.v_max;
                let mut p = VoltagePiece {
                    regime,
                    r,
                    gamma: v0 - r,
                    c: 0.0,
                    mu: lin_mu,
                    exit: None,
                };
                // Moving up towards v_max, the clamp releases at v_A where
                // a - kG v_A^2 = v_max, if v_A < v_max.
                if v0 < r && self.a > self.v_max {
                    let v_a = ((self.a - self.v_max) / self.kg).sqrt();
                    if v_a < r {
                        p.exit = p.time_to(v_a).map(|t| (t, Regime::Unclamped));
                    }
                }
                p
            }
            Regime::ClampLow => {
                let r = self.v_min;
                let mut p = VoltagePiece {
                    regime,
                    r,
                    gamma: v0 - r,
                    c: 0.0,
                    mu: lin_mu,
                    exit: None,
                };
                // Moving down towards v_min, the clamp releases at v_B where
                // a - kG v_B^2 = v_min, if v_B > v_min.
                if v0 > r && self.a > self.v_min {
                    let v_b = ((self.a - self.v_min) / self.kg).sqrt();
                    if v_b > r {
                        p.exit = p.time_to(v_b).map(|t| (t, Regime::Unclamped));
                    }
                }
                p
            }
            Regime::Unclamped => {
                let (kg, a) = (self.kg, self.a);
                let sq = (1.0 + 4.0 * kg * a).max(0.0).sqrt();
                // Stable forms of r1 = (-1 + sq) / 2kG and of c, gamma
                // (v0 - r2 = (2 kG v0 + 1 + sq) / 2kG).
                let r1 = 2.0 * a / (1.0 + sq);
                let den = 2.0 * kg * v0 + 1.0 + sq;
                let c = (v0 - r1) * (2.0 * kg) / den;
                let gamma = (v0 - r1) * (2.0 * sq) / den;
                let mut p = VoltagePiece {
                    regime,
                    r: r1,
                    gamma,
                    c,
                    mu: sq / self.t_v,
                    exit: None,
                };
                if v0 < r1 && a > self.v_min {
                    let v_b = ((a - self.v_min) / kg).sqrt();
                    if v_b < r1 {
                        p.exit = p.time_to(v_b).map(|t| (t, Regime::ClampLow));
                    }
                } else if v0 > r1 && a > self.v_max {
                    let v_a = ((a - self.v_max) / kg).sqrt();
                    if v_a > r1 {
                        p.exit = p.time_to(v_a).map(|t| (t, Regime::ClampHigh));
                    }
                }
                p
            }
        }
    }
}

impl VoltagePiece {
    /// Voltage at relative time `t`.
    #[inline]
    pub fn v(&self, t: f64) -> f64 {
        self.v_of_z((-self.mu * t).exp())
    }

    /// Voltage at `Z = exp(-mu t)`.
    #[inline]
    pub fn v_of_z(&self, z: f64) -> f64 {
        self.r + self.gamma * z / (1.0 - self.c * z)
    }

    /// Relative time at which `v` reaches `target` (0 if it is already
    /// there or past it by rounding), None if it never does.
    fn time_to(&self, target: f64) -> Option<f64> {
        let e = target - self.r;
        let den = self.gamma + e * self.c;
        if den == 0.0 {
            return None;
        }
        let z = e / den;
        if z.is_nan() || z <= 0.0 {
            return None;
        }
        Some(if z >= 1.0 { 0.0 } else { -z.ln() / self.mu })
    }

    /// Fill `coef` with `A_1..A_J` of `v^2 = r^2 + sum A_j Z^j` (empty when
    /// `v` is constant). Returns false if the series needs more than
    /// [`MAX_SERIES_TERMS`] terms.
    pub fn square_series(&self, coef: &mut Vec<f64>) -> bool {
        coef.clear();
        if self.gamma == 0.0 {
            return true;
        }
        let (r, g, c) = (self.r, self.gamma, self.c);
        let ac = c.abs();
        if ac >= 1.0 {
            return false;
        }
        let one_m = 1.0 - ac;
        let tail_factor = ac / one_m;
        let mut p_prev = g; // p_1 = (r1 - r2) c = gamma
        coef.push(2.0 * r * g);
        let mut j = 1usize;
        loop {
            // Tail bound after j terms:
            // |p_j| / (1-|c|) * (2|r||c| + |gamma| (j + |c|/(1-|c|))).
            let tail =
                p_prev.abs() / one_m * (2.0 * r.abs() * ac + g.abs() * (j as f64 + tail_factor));
            if tail <= SERIES_TOL * (r * r).max(1.0) || tail == 0.0 {
                return true;
            }
            if j >= MAX_SERIES_TERMS {
                return false;
            }
            j += 1;
            let p = p_prev * c;
            coef.push(2.0 * r * p + (j - 1) as f64 * g * p_prev);
            p_prev = p;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn law(k: f64, n_on: f64) -> VoltageLaw {
        VoltageLaw {
            kg: k * 0.14 * n_on,
            a: 1.0 + k * 1.2,
            v_min: 0.9,
            v_max: 1.1,
            t_v: 0.5,
        }
    }

    fn rhs(l: &VoltageLaw, v: f64) -> f64 {
        ((l.a - l.kg * v * v).max(l.v_min).min(l.v_max) - v) / l.t_v
    }

    /// RK4 with a tiny step as the reference for the closed forms.
    fn rk4(l: &VoltageLaw, mut v: f64, t: f64) -> f64 {
        let n = 20_000;
        let h = t / n as f64;
        for _ in 0..n {
            let k1 = rhs(l, v);
            let k2 = rhs(l, v + 0.5 * h * k1);
            let k3 = rhs(l, v + 0.5 * h * k2);
            let k4 = rhs(l, v + h * k3);
            v += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
        v
    }

    #[test]
    fn unclamped_piece_solves_the_riccati_equation() {
        for (k, n_on, v0) in [
            (2.0, 10.0, 1.0),
            (0.5, 7.0, 0.95),
            (7.0, 9.0, 1.02),
            (2.0, 0.0, 1.05),
        ] {
            // Wide limits: the clamp never acts.
            let l = VoltageLaw {
                v_min: 0.01,
                v_max: 100.0,
                ..law(k, n_on)
            };
            assert_eq!(l.regime_at(v0), Regime::Unclamped);
            let p = l.piece(v0, Regime::Unclamped);
            assert!(p.exit.is_none(), "{k} {n_on}");
            for t in [0.01, 0.1, 0.4] {
                let err = (p.v(t) - rk4(&l, v0, t)).abs();
                assert!(err < 1e-13, "k {k} t {t}: {err}");
            }
            assert!((p.v(0.0) - v0).abs() < 1e-15);
        }
    }

    #[test]
    fn regime_changes_at_the_closed_form_boundary_time() {
        // v starts above a lowered v_max, unclamped, and falls into the clamp.
        let l = VoltageLaw {
            kg: 2.45,
            a: 3.4,
            v_min: 0.9,
            v_max: 0.98,
            t_v: 0.5,
        };
        assert_eq!(l.regime_at(1.0), Regime::Unclamped);
        let p = l.piece(1.0, Regime::Unclamped);
        let (t_exit, next) = p.exit.expect("reaches the clamp");
        assert_eq!(next, Regime::ClampHigh);
        let v_exit = p.v(t_exit);
        assert!((l.a - l.kg * v_exit * v_exit - l.v_max).abs() < 1e-13);
        assert!((v_exit - rk4(&l, 1.0, t_exit)).abs() < 1e-12);
        let q = l.piece(v_exit, next);
        assert!(q.exit.is_none());
        assert!((q.v(0.3) - rk4(&l, 1.0, t_exit + 0.3)).abs() < 1e-12);

        // Out of the low clamp: many TCLs on, v falling towards v_min.
        let l = law(7.0, 9.0);
        let v0 = 1.05;
        assert_eq!(l.regime_at(v0), Regime::ClampLow);
        let p = l.piece(v0, Regime::ClampLow);
        let (t_exit, next) = p.exit.expect("leaves the clamp");
        assert_eq!(next, Regime::Unclamped);
        let q = l.piece(p.v(t_exit), next);
        assert!(q.exit.is_none());
        assert!((q.v(0.2) - rk4(&l, v0, t_exit + 0.2)).abs() < 1e-12);

        // Out of the high clamp: few TCLs on, v rising towards v_max.
        let l = law(2.0, 8.0);
        let v0 = 0.92;
        assert_eq!(l.regime_at(v0), Regime::ClampHigh);
        let p = l.piece(v0, Regime::ClampHigh);
        let (t_exit, next) = p.exit.expect("leaves the clamp");
        assert_eq!(next, Regime::Unclamped);
        let q = l.piece(p.v(t_exit), next);
        assert!((q.v(0.5) - rk4(&l, v0, t_exit + 0.5)).abs() < 1e-12);
    }

    #[test]
    fn square_series_sums_to_v_squared() {
        let mut coef = Vec::new();
        for (k, n_on, v0) in [
            (2.0, 10.0, 1.0),
            (10.0, 20.0, 0.9),
            (7.0, 3.0, 1.1),
            (0.1, 10.0, 1.0),
        ] {
            let l = law(k, n_on);
            let p = l.piece(v0, l.regime_at(v0));
            assert!(p.square_series(&mut coef));
            for t in [0.0, 0.003, 0.05, 1.0] {
                let z = (-p.mu * t).exp();
                let mut s = p.r * p.r;
                for (j, a) in coef.iter().enumerate() {
                    s += a * z.powi(j as i32 + 1);
                }
                let v = p.v(t);
                assert!((s - v * v).abs() < 1e-15, "k {k} t {t}: {s} vs {}", v * v);
            }
        }
        // Clamped: exactly two terms.
        let l = law(10.0, 20.0);
        let p = l.piece(1.0, Regime::ClampLow);
        assert!(p.square_series(&mut coef));
        assert_eq!(coef.len(), 2);
    }

    #[test]
    fn zero_gain_keeps_v_exactly_one() {
        let l = law(0.0, 10.0);
        let p = l.piece(1.0, l.regime_at(1.0));
        assert_eq!(p.gamma, 0.0);
        assert_eq!(p.v(123.4), 1.0);
        let mut coef = vec![1.0];
        assert!(p.square_series(&mut coef));
        assert!(coef.is_empty());
    }
}
