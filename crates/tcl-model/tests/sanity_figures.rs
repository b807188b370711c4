//! The sanity figures of docs/model.md (bottom of section 2): deterministic feeder,
//! constant RPL 1.2, 200 s, 1 s steps, MSE of (APL - RPL)^2 over t = 0..200.
//! The prototype behind them was RK4 (0.01 s) without event location, so
//! only agreement within 15 % is expected.

use tcl_model::{Feeder, FeederParams};

fn episode_mse(k: f64, seed: Option<u64>) -> f64 {
    let mut f = Feeder::new(FeederParams::default());
    f.reset(seed).unwrap();
    f.set_k(k).unwrap();
    let mut sum = 0.0;
    for step in 0..=200 {
        if step > 0 {
            f.advance(1.0).unwrap();
        }
        let o = f.outputs();
        sum += (o.p_total - o.p_ref).powi(2);
    }
    assert_eq!(f.time(), 200.0);
    sum / 201.0
}

#[test]
fn deterministic_mse_matches_the_model_md_prototype_within_15_percent() {
    let base = episode_mse(0.0, None);
    println!("deterministic MSE k = 0: {base:.6}");
    assert!(
        (base - 0.121).abs() < 0.15 * 0.121,
        "uncontrolled MSE {base}"
    );
    for k in [0.5, 2.0, 7.0] {
        let mse = episode_mse(k, None);
        println!("deterministic MSE k = {k}: {mse:.6}");
        assert!((mse - 0.0535).abs() < 0.15 * 0.0535, "k = {k}: MSE {mse}");
    }
}

/// docs/model.md's stochastic figures are means over 10 unknown draws, uncertain
/// by about 0.015 themselves (the episode MSE has a spread of about 0.047);
/// 400 seeds pin our population mean down to about 0.002.
#[test]
fn stochastic_mean_mse_matches_the_model_md_prototype_within_15_percent() {
    let mean = |k: f64| (0..400).map(|s| episode_mse(k, Some(s))).sum::<f64>() / 400.0;
    let base = mean(0.0);
    println!("stochastic mean MSE (seeds 0..399) k = 0: {base:.6}");
    assert!((base - 0.127).abs() < 0.15 * 0.127, "uncontrolled {base}");
    for k in [0.5, 2.0, 7.0] {
        let m = mean(k);
        println!("stochastic mean MSE (seeds 0..399) k = {k}: {m:.6}");
        assert!(m > 0.058 * 0.85 && m < 0.066 * 1.15, "k = {k}: {m}");
        assert!(m < 0.7 * base, "control must help: k = {k}: {m} vs {base}");
    }
}
