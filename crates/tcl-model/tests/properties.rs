//! Conservation-style properties over random gains, seeds, limits and steps.

use proptest::prelude::*;
use tcl_model::{Feeder, FeederParams};

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn band_voltage_range_and_power_identity_hold(
        ks in proptest::collection::vec(0.0f64..10.0, 1..6),
        seed in proptest::option::of(any::<u64>()),
        v_min in 0.8f64..1.05,
        dv in 0.0f64..0.3,
        dt in prop_oneof![Just(0.5), Just(1.0), Just(5.0), 0.05f64..3.0],
        p_ref in 0.6f64..1.8,
    ) {
        let mut p = FeederParams::default().constant_rpl(p_ref);
        p.v_min = v_min;
        p.v_max = v_min + dv;
        let mut f = Feeder::new(p.clone());
        f.reset(seed).unwrap();
        let (v_lo, v_hi) = (v_min.min(1.0), (v_min + dv).max(1.0));
        let eps = 1e-9;
        let mut last_event_time = 0.0;
        let mut n_steps = 0;
        while f.time() < 120.0 {
            // A new gain every 10 steps, as an agent would.
            f.set_k(ks[(n_steps / 10) % ks.len()]).unwrap();
            f.advance(dt).unwrap();
            n_steps += 1;
            let o = f.outputs();
            prop_assert!(o.v >= v_lo - 1e-12 && o.v <= v_hi + 1e-12, "v = {} outside [{v_lo}, {v_hi}]", o.v);
            for (i, th) in f.theta().iter().enumerate() {
                let t = &p.tcls[i];
                prop_assert!(*th >= t.theta_min - eps && *th <= t.theta_max + eps,
                    "tcl{} theta = {th} left the band at t = {}", i + 1, f.time());
            }
            let n_on = f.on().iter().filter(|&&x| x).count() as f64;
            let expect = 0.14 * o.v * o.v * n_on;
            prop_assert!((o.p_total - expect).abs() <= 1e-14 * expect.max(1.0));
            for e in f.events() {
                prop_assert!(e.time >= last_event_time && e.time <= f.time());
                last_event_time = e.time;
            }
            f.clear_events();
        }
    }

    #[test]
    fn splitting_a_step_does_not_change_the_result(
        k in 0.0f64..10.0,
        seed in any::<u64>(),
        parts in 2usize..7,
    ) {
        let mut a = Feeder::new(FeederParams::default());
        let mut b = a.clone();
        a.reset(Some(seed)).unwrap();
        b.reset(Some(seed)).unwrap();
        a.set_k(k).unwrap();
        b.set_k(k).unwrap();
        for _ in 0..30 {
            a.advance(1.0).unwrap();
            for _ in 0..parts {
                b.advance(1.0 / parts as f64).unwrap();
            }
        }
        prop_assert!((a.time() - b.time()).abs() < 1e-12);
        prop_assert!((a.outputs().v - b.outputs().v).abs() < 1e-12);
        prop_assert_eq!(a.on(), b.on());
        for (x, y) in a.theta().iter().zip(b.theta()) {
            prop_assert!((x - y).abs() < 1e-12);
        }
        prop_assert_eq!(a.events().len(), b.events().len());
        for (x, y) in a.events().iter().zip(b.events()) {
            prop_assert_eq!((x.tcl, x.on), (y.tcl, y.on));
            prop_assert!((x.time - y.time).abs() < 1e-10);
        }
    }
}
