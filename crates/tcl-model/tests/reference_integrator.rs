//! The closed-form stepping against a brute-force reference written here:
//! classical RK4 on the full (theta, v) system with a 1e-4 s step, every
//! sign change of a switching function or of a clamp argument located by
//! bisection on the step length (so RK4 never steps across a kink), and
//! Modelica `when` edge semantics. Short horizons keep it cheap.

use tcl_model::{Feeder, FeederParams, SwitchEvent};

struct Reference {
    p: FeederParams,
    k: f64,
    t: f64,
    v: f64,
    theta: Vec<f64>,
    on: Vec<bool>,
    below_min: Vec<bool>,
    above_max: Vec<bool>,
    events: Vec<SwitchEvent>,
    /// Clamp regime changes seen (argument crossing v_min or v_max).
    kinks: usize,
}

const H: f64 = 1e-4;

impl Reference {
    fn new(p: &FeederParams, k: f64) -> Self {
        Self {
            k,
            t: 0.0,
            v: 1.0,
            theta: p.tcls.iter().map(|t| t.theta_start).collect(),
            on: p.tcls.iter().map(|t| t.on_start).collect(),
            below_min: p.tcls.iter().map(|t| t.theta_start < t.theta_min).collect(),
            above_max: p.tcls.iter().map(|t| t.theta_start > t.theta_max).collect(),
            events: Vec::new(),
            kinks: 0,
            p: p.clone(),
        }
    }

    fn p_ref(&self, t: f64) -> f64 {
        self.p.P_ref_height
            + if t < self.p.t_ref_step {
                self.p.P_ref_step
            } else {
                0.0
            }
    }

    fn p_total(&self, v: f64) -> f64 {
        self.p
            .tcls
            .iter()
            .zip(&self.on)
            .map(|(t, &on)| if on { t.g0 * v * v } else { 0.0 })
            .sum()
    }

    /// Argument of the clamp.
    fn v_arg(&self, t: f64, v: f64) -> f64 {
        1.0 + self.k * (self.p_ref(t) - self.p_total(v))
    }

    fn rhs(&self, t: f64, th: &[f64], v: f64, dth: &mut [f64]) -> f64 {
        for (i, tp) in self.p.tcls.iter().enumerate() {
            let pw = if self.on[i] { tp.g0 * v * v } else { 0.0 };
            dth[i] = (th[i] - tp.theta_a + tp.R * pw) / tp.tau();
        }
        let vs = self.v_arg(t, v).max(self.p.v_min).min(self.p.v_max);
        (vs - v) / self.p.T_v
    }

    /// One RK4 step of length h from the current state (state not changed).
    fn rk4(&self, h: f64) -> (Vec<f64>, f64) {
        let n = self.theta.len();
        let (t, y, v) = (self.t, &self.theta, self.v);
        let mut k1 = vec![0.0; n];
        let mut k2 = vec![0.0; n];
        let mut k3 = vec![0.0; n];
        let mut k4 = vec![0.0; n];
        let axpy =
            |a: f64, k: &[f64]| -> Vec<f64> { y.iter().zip(k).map(|(y, k)| y + a * k).collect() };
        let l1 = self.rhs(t, y, v, &mut k1);
        let l2 = self.rhs(t + h / 2.0, &axpy(h / 2.0, &k1), v + h / 2.0 * l1, &mut k2);
        let l3 = self.rhs(t + h / 2.0, &axpy(h / 2.0, &k2), v + h / 2.0 * l2, &mut k3);
        let l4 = self.rhs(t + h, &axpy(h, &k3), v + h * l3, &mut k4);
        let th = (0..n)
            .map(|i| y[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
            .collect();
        (th, v + h / 6.0 * (l1 + 2.0 * l2 + 2.0 * l3 + l4))
    }

    /// Sign pattern of everything that may not be stepped across.
    fn signs(&self, t: f64, th: &[f64], v: f64) -> Vec<bool> {
        let mut s: Vec<bool> = Vec::with_capacity(2 * th.len() + 2);
        for (i, tp) in self.p.tcls.iter().enumerate() {
            s.push(th[i] < tp.theta_min);
            s.push(th[i] > tp.theta_max);
        }
        let a = self.v_arg(t, v);
        s.push(a > self.p.v_max);
        s.push(a < self.p.v_min);
        s
    }

    fn advance_to(&mut self, t_end: f64) {
        while self.t < t_end {
            let mut h = H.min(t_end - self.t);
            if self.t < self.p.t_ref_step && self.t + h > self.p.t_ref_step {
                h = self.p.t_ref_step - self.t;
            }
            let s0 = self.signs(self.t, &self.theta, self.v);
            let (th, v) = self.rk4(h);
            let mut s1 = self.signs(self.t + h, &th, v);
            let (th, v, h) = if s1 != s0 {
                // Earliest change of the pattern, to 1e-15 s.
                let (mut lo, mut hi) = (0.0, h);
                while hi - lo > 1e-15 {
                    let mid = 0.5 * (lo + hi);
                    let (th, v) = self.rk4(mid);
                    if self.signs(self.t + mid, &th, v) == s0 {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                let (th, v) = self.rk4(hi);
                s1 = self.signs(self.t + hi, &th, v);
                (th, v, hi)
            } else {
                (th, v, h)
            };
            let m = s0.len() - 2;
            if s1[m..] != s0[m..] {
                self.kinks += 1;
            }
            self.t = if h == t_end - self.t {
                t_end
            } else {
                self.t + h
            };
            self.theta = th;
            self.v = v;
            // Modelica when/elsewhen: fire on rising edges of the conditions.
            for i in 0..self.theta.len() {
                let (bm, am) = (s1[2 * i], s1[2 * i + 1]);
                let new_on = if bm && !self.below_min[i] {
                    Some(true)
                } else if am && !self.above_max[i] {
                    Some(false)
                } else {
                    None
                };
                if let Some(on) = new_on {
                    if on != self.on[i] {
                        self.on[i] = on;
                        self.events.push(SwitchEvent {
                            time: self.t,
                            tcl: i + 1,
                            on,
                        });
                    }
                }
                self.below_min[i] = bm;
                self.above_max[i] = am;
            }
        }
    }
}

/// Run both for `horizon` s in 1 s steps; return the largest differences in
/// v, theta and event time.
fn compare(p: FeederParams, k: f64, horizon: usize) -> (f64, f64, f64, usize, usize) {
    let mut f = Feeder::new(p.clone());
    f.set_k(k).unwrap();
    let mut r = Reference::new(&p, k);
    let (mut dv, mut dth) = (0.0f64, 0.0f64);
    for step in 1..=horizon {
        f.advance(1.0).unwrap();
        r.advance_to(step as f64);
        assert_eq!(f.time(), r.t);
        dv = dv.max((f.outputs().v - r.v).abs());
        for (a, b) in f.theta().iter().zip(&r.theta) {
            dth = dth.max((a - b).abs());
        }
        assert_eq!(f.on(), &r.on[..], "switch states differ at t = {step}");
        let pt = f.outputs().p_total;
        assert!((pt - r.p_total(r.v)).abs() < 1e-8);
    }
    let fe = f.events();
    assert_eq!(fe.len(), r.events.len(), "number of events");
    let mut dt = 0.0f64;
    for (a, b) in fe.iter().zip(&r.events) {
        assert_eq!(
            (a.tcl, a.on),
            (b.tcl, b.on),
            "event order at t = {}",
            a.time
        );
        dt = dt.max((a.time - b.time).abs());
    }
    (dv, dth, dt, fe.len(), r.kinks)
}

/// Returns the number of clamp changes the run went through.
fn check(name: &str, p: FeederParams, k: f64, horizon: usize) -> usize {
    let (dv, dth, dt, n, kinks) = compare(p, k, horizon);
    println!(
        "{name} k = {k}: {n} events, {kinks} clamp changes, max |dv| = {dv:.2e}, \
         max |dtheta| = {dth:.2e}, max |dt_event| = {dt:.2e} s"
    );
    assert!(n > 0, "the comparison must cover switching events");
    // Both are far better than the brief's 1e-9 (v) and 1e-7 s (events).
    assert!(dv < 1e-10, "v differs by {dv}");
    assert!(dth < 1e-10, "theta differs by {dth}");
    assert!(dt < 1e-9, "event times differ by {dt}");
    kinks
}

#[test]
fn matches_fine_rk4_reference_with_control() {
    for k in [0.5, 2.0, 7.0] {
        check("deterministic", FeederParams::default(), k, 16);
    }
}

#[test]
fn matches_fine_rk4_reference_stochastic_and_step_down() {
    let mut p = FeederParams::default().step_down(1.4, 1.1, 7.5);
    for (i, u) in tcl_model::stochastic_u(3, 20).into_iter().enumerate() {
        p.tcls[i].u = u;
    }
    check("stochastic step-down", p, 3.0, 16);
}

#[test]
fn matches_fine_rk4_reference_in_the_high_clamp() {
    // Few TCLs on: v_set stays at a lowered v_max throughout.
    let mut p = FeederParams::default();
    for (i, t) in p.tcls.iter_mut().enumerate() {
        t.on_start = i < 3;
    }
    p.v_max = 1.05;
    check("high clamp", p, 10.0, 12);
}

#[test]
fn matches_fine_rk4_reference_leaving_the_high_clamp_continuously() {
    // 8 on, k = 2: v_set(1) = 1.16 > v_max, so v rises in the clamp until
    // 3.4 - 2.24 v^2 = 1.1 at v = 1.0133 and goes on unclamped.
    let mut p = FeederParams::default();
    for (i, t) in p.tcls.iter_mut().enumerate() {
        t.on_start = i < 8;
    }
    let kinks = check("leaving the high clamp", p, 2.0, 12);
    assert!(kinks > 0);
}

#[test]
fn matches_fine_rk4_reference_through_clamp_changes() {
    // High gain: every switch throws the set point across a limit and back.
    let kinks = check("clamp changes", FeederParams::default(), 10.0, 16);
    assert!(kinks >= 2, "only {kinks} clamp changes");
}
