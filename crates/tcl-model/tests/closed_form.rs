//! Cases with a closed-form answer: constant voltage (k = 0).

use tcl_model::{Feeder, FeederParams};

/// Switching times of one TCL at v = 1 from the textbook formula
/// t = tau ln((edge - eq) / (theta0 - eq)), eq = theta_a - R g0 v^2 when on,
/// theta_a when off.
#[test]
fn single_tcl_switching_times_equal_the_formula() {
    for (c, u) in [(2.0, 0.0), (4.2857, 0.0), (2.0, 0.73)] {
        let mut p = FeederParams::new(1);
        p.tcls[0].C = c;
        p.tcls[0].u = u;
        let t = p.tcls[0];
        let tau = t.R * (t.C + t.u * t.range);
        let eq_on = t.theta_a - t.R * t.g0;
        let mut f = Feeder::new(p);
        f.advance(600.0).unwrap();
        let ev = f.events();
        assert!(ev.len() >= 10, "{} events", ev.len());
        // Expected sequence: on from 20.0 up to theta_max, then off down to
        // theta_min, then a full cycle between the edges.
        let up_first = tau * ((t.theta_max - eq_on) / (t.theta_start - eq_on)).ln();
        let down = tau * ((t.theta_min - t.theta_a) / (t.theta_max - t.theta_a)).ln();
        let up = tau * ((t.theta_max - eq_on) / (t.theta_min - eq_on)).ln();
        let mut expect = up_first;
        for (n, e) in ev.iter().enumerate() {
            assert_eq!(e.tcl, 1);
            assert_eq!(e.on, n % 2 == 1, "event {n} direction");
            let rel = (e.time - expect).abs() / expect;
            assert!(
                rel < 1e-12,
                "C = {c}, event {n}: {} vs {expect} (rel {rel:e})",
                e.time
            );
            expect += if n % 2 == 0 { down } else { up };
        }
        assert_eq!(f.outputs().v, 1.0);
    }
}

#[test]
fn zero_gain_keeps_v_exactly_one_and_apl_a_multiple_of_g0() {
    let mut f = Feeder::new(FeederParams::default());
    let mut switches = 0;
    for _ in 0..200 {
        f.advance(1.0).unwrap();
        let o = f.outputs();
        assert_eq!(o.v.to_bits(), 1.0f64.to_bits());
        let n_on = f.n_on() as f64;
        assert!(
            (o.p_total - 0.14 * n_on).abs() < 1e-14,
            "{} vs {n_on} * 0.14",
            o.p_total
        );
        let m = o.p_total / 0.14;
        assert!((m - m.round()).abs() < 1e-12);
        switches = f.events().len();
    }
    assert!(switches > 100, "only {switches} switching events in 200 s");
    // Also stochastic, in odd step sizes.
    let mut b = Feeder::new(FeederParams::default());
    b.reset(Some(5)).unwrap();
    while b.time() < 200.0 {
        b.advance(0.37).unwrap();
        assert_eq!(b.outputs().v, 1.0);
    }
}

#[test]
fn uncontrolled_temperatures_follow_the_exponential_between_events() {
    // Within a step with no event, theta(t) = eq + (theta0 - eq) e^{t/tau}.
    let p = FeederParams::default();
    let mut f = Feeder::new(p.clone());
    for _ in 0..50 {
        let th0 = f.theta().to_vec();
        let on0 = f.on().to_vec();
        let n_ev = f.events().len();
        f.advance(0.25).unwrap();
        let touched: Vec<usize> = f.events()[n_ev..].iter().map(|e| e.tcl - 1).collect();
        for i in 0..20 {
            if touched.contains(&i) {
                continue;
            }
            let t = &p.tcls[i];
            let eq = if on0[i] {
                t.theta_a - t.R * t.g0
            } else {
                t.theta_a
            };
            let expect = eq + (th0[i] - eq) * (0.25 / t.tau()).exp();
            assert!((f.theta()[i] - expect).abs() < 1e-13);
        }
    }
}
