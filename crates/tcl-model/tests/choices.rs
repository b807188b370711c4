//! Known answers and properties of the settings that are our choices
//! (docs/model.md): the tap changer in place of the lag, `u` changed during
//! a run (sample and hold), initial states other than the default grid.

use proptest::prelude::*;
use tcl_model::{Feeder, FeederParams};

const STEP: f64 = 0.0125;

fn tap_feeder(step: f64, delay: f64) -> Feeder {
    Feeder::try_new(FeederParams {
        tap_step: step,
        tap_delay: delay,
        ..FeederParams::default()
    })
    .unwrap()
}

/// `(v - 1) / step` is a whole number (to rounding).
fn on_a_tap(v: f64, step: f64) -> bool {
    let j = (v - 1.0) / step;
    (j - j.round()).abs() < 1e-9
}

#[test]
fn tap_changer_moves_one_tap_per_delay_towards_the_set_point() {
    // 10 of 20 TCLs on draw 1.4 > RPL 1.2: with k = 7 the set point is
    // clamped at v_min = 0.9, eight taps below 1, for the whole start.
    let mut f = tap_feeder(STEP, 2.0);
    f.set_k(7.0).unwrap();
    assert_eq!(f.v_set(), 0.9);
    let mut v = vec![f.outputs().v];
    for _ in 0..10 {
        f.advance(0.5).unwrap();
        v.push(f.outputs().v);
    }
    // moves at t = 2, 4 (one tap each), none before
    assert_eq!(&v[..4], &[1.0; 4]);
    assert_eq!(v[4], 1.0 - STEP, "t = 2 s: one tap down");
    assert_eq!(&v[5..8], &[1.0 - STEP; 3]);
    assert_eq!(v[8], 1.0 - 2.0 * STEP, "t = 4 s: the second tap");
    // k = 0: the set point is 1, back up one tap per delay
    f.set_k(0.0).unwrap();
    let t0 = f.time();
    let mut last = f.outputs().v;
    // (the first move may come sooner: its timer can have started under k = 7)
    let mut last_move = f64::NEG_INFINITY;
    while f.time() < t0 + 20.0 {
        f.advance(0.25).unwrap();
        let now = f.outputs().v;
        if now != last {
            assert!(
                (now - last - STEP).abs() < 1e-12,
                "one tap up: {last} -> {now}"
            );
            assert!(f.time() - last_move >= 2.0 - 1e-9, "moves a delay apart");
            last_move = f.time();
            last = now;
        }
    }
    assert_eq!(f.outputs().v, 1.0, "back at the middle tap");
}

#[test]
fn tap_changer_with_a_short_delay_reaches_the_set_points_tap_quickly() {
    let mut f = tap_feeder(0.05, 0.001);
    f.set_k(7.0).unwrap();
    f.advance(0.0015).unwrap();
    assert_eq!(f.outputs().v, 0.95, "one tap after one delay");
    f.advance(0.001).unwrap();
    // set point 0.9: two taps of 0.05 below 1
    assert!((f.outputs().v - 0.9).abs() < 1e-12, "{}", f.outputs().v);
    // without a delay a high gain would hunt between taps at one instant
    let p = FeederParams {
        tap_step: 0.05,
        ..FeederParams::default()
    };
    let e = Feeder::try_new(p).unwrap_err().to_string();
    assert!(e.contains("tap_delay") && e.contains("hunt"), "{e}");
}

#[test]
fn tap_changer_with_zero_step_is_exactly_the_lag() {
    let mut a = Feeder::new(FeederParams::default());
    let mut b = Feeder::new(FeederParams {
        tap_delay: 3.0, // ignored without taps
        ..FeederParams::default()
    });
    for f in [&mut a, &mut b] {
        f.reset(Some(4)).unwrap();
    }
    for i in 0..60 {
        let k = [0.5, 2.0, 7.0][i % 3];
        a.set_k(k).unwrap();
        b.set_k(k).unwrap();
        a.advance(1.0).unwrap();
        b.advance(1.0).unwrap();
        assert_eq!(a.outputs(), b.outputs());
    }
    assert_eq!(a.events(), b.events());
}

#[test]
fn tap_changer_needs_the_middle_tap_within_the_limits() {
    let p = FeederParams {
        tap_step: STEP,
        tap_delay: 1.0,
        v_min: 1.01,
        v_max: 1.2,
        ..FeederParams::default()
    };
    let e = Feeder::try_new(p).unwrap_err().to_string();
    assert!(
        e.contains("tap_step") && e.contains("v_min <= 1 <= v_max"),
        "{e}"
    );
    for p in [
        FeederParams {
            tap_step: -0.1,
            ..FeederParams::default()
        },
        FeederParams {
            tap_delay: -1.0,
            ..FeederParams::default()
        },
    ] {
        assert!(Feeder::try_new(p).is_err());
    }
}

#[test]
fn u_changed_during_the_run_continues_the_temperature_with_the_new_time_constant() {
    // One TCL, off, k = 0: theta' = (theta - theta_a) / tau, so
    // theta(t) = theta_a + (theta0 - theta_a) exp(t / tau) on each stretch.
    let mut p = FeederParams::new(1);
    p.tcls[0].on_start = false;
    p.tcls[0].theta_start = 20.2;
    let tcl = p.tcls[0];
    let mut f = Feeder::new(p);
    f.advance(3.0).unwrap();
    let theta_a = tcl.theta_a;
    let at3 = theta_a + (20.2 - theta_a) * (3.0 / tcl.tau()).exp();
    assert!((f.theta()[0] - at3).abs() < 1e-12);
    f.set_u(0, 0.7).unwrap();
    let tau2 = tcl.R * (tcl.C + 0.7 * tcl.range);
    f.advance(4.0).unwrap();
    let at7 = theta_a + (at3 - theta_a) * (4.0 / tau2).exp();
    assert!(
        (f.theta()[0] - at7).abs() < 1e-12,
        "{} vs {at7}",
        f.theta()[0]
    );
    assert_eq!(f.params().tcls[0].u, 0.7);
    // invalid values are errors, not a broken state
    assert!(f.set_u(0, f64::NAN).is_err());
    assert!(f.set_u(0, -1.0).is_err(), "tau would be negative");
    assert!(f.set_u(5, 0.5).is_err());
    assert_eq!(f.params().tcls[0].u, 0.7);
}

#[test]
fn u_set_at_time_zero_gives_the_same_bits_as_u_set_before_the_reset() {
    let draws = tcl_model::stochastic_u(9, 20);
    let mut a = Feeder::new(FeederParams::default());
    a.reset(Some(9)).unwrap();
    let mut b = Feeder::new(FeederParams::default());
    b.reset(None).unwrap();
    for (i, &u) in draws.iter().enumerate() {
        b.set_u(i, u).unwrap();
    }
    for i in 0..100 {
        let k = [0.1, 1.0, 7.0][i % 3];
        a.set_k(k).unwrap();
        b.set_k(k).unwrap();
        a.advance(1.0).unwrap();
        b.advance(1.0).unwrap();
        assert_eq!(a.outputs(), b.outputs());
    }
    assert_eq!(a.theta(), b.theta());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    /// The tap changer keeps v on a tap within the limits, moves at most
    /// one tap per delay, and keeps every TCL in its band.
    #[test]
    fn tap_voltage_stays_on_taps_within_the_limits(
        ks in proptest::collection::vec(0.0f64..10.0, 1..5),
        seed in any::<u64>(),
        step in prop_oneof![Just(0.00625), Just(0.0125), Just(0.025), 0.005f64..0.05],
        delay in prop_oneof![Just(0.01), Just(1.0), 0.1f64..5.0],
    ) {
        let mut f = tap_feeder(step, delay);
        f.reset(Some(seed)).unwrap();
        let mut last = (0.0, f.outputs().v);
        let mut n = 0;
        while f.time() < 100.0 {
            f.set_k(ks[(n / 10) % ks.len()]).unwrap();
            f.advance(0.5).unwrap();
            n += 1;
            let v = f.outputs().v;
            prop_assert!(on_a_tap(v, step), "v = {v} is not a tap of {step}");
            prop_assert!((0.9 - 1e-12..=1.1 + 1e-12).contains(&v), "v = {v}");
            if v != last.1 {
                let taps = ((v - last.1) / step).abs().round();
                let elapsed = f.time() - last.0;
                // at most one move per delay (and a step of 0.5 s)
                prop_assert!(taps <= (elapsed / delay).floor() + 1.0,
                    "{taps} taps in {elapsed} s with delay {delay}");
                last = (f.time(), v);
            }
            for th in f.theta() {
                prop_assert!((19.75 - 1e-9..=20.25 + 1e-9).contains(th), "theta {th}");
            }
        }
    }

    /// Any initial temperatures in the band and any on/off pattern (the
    /// random initial states) keep every TCL in its band and the power
    /// identity `P_total = g0 v^2 n_on`.
    #[test]
    fn random_initial_states_keep_the_band(
        thetas in proptest::collection::vec(19.75f64..20.25, 20),
        ons in proptest::collection::vec(any::<bool>(), 20),
        k in 0.0f64..8.0,
    ) {
        let mut f = Feeder::new(FeederParams::default());
        for i in 0..20 {
            f.params_mut().set(&format!("tcl[{}].theta_start", i + 1), thetas[i]).unwrap();
            f.params_mut().set(&format!("tcl[{}].on_start", i + 1), f64::from(u8::from(ons[i]))).unwrap();
        }
        f.reset(None).unwrap();
        prop_assert_eq!(f.theta(), &thetas[..]);
        prop_assert_eq!(f.on(), &ons[..]);
        f.set_k(k).unwrap();
        for _ in 0..60 {
            f.advance(1.0).unwrap();
            for th in f.theta() {
                prop_assert!((19.75 - 1e-9..=20.25 + 1e-9).contains(th));
            }
            let o = f.outputs();
            let expect = 0.14 * o.v * o.v * f.n_on() as f64;
            prop_assert!((o.p_total - expect).abs() < 1e-12);
        }
    }
}
