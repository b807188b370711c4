//! FMU <-> native parity: the exported FMU and the Rust-native reference
//! model are two independent implementations of docs/model.md (DOPRI5 with
//! event location in generated C vs. a closed-form piecewise solution); they
//! must agree on outputs and on every switching event, for the paper's 20
//! TCLs and for feeders of 1 and 200.

mod common;

use fmu_backend::FmuBackend;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tcl_model::{Backend, Feeder, FeederParams, SwitchEvent};

const K_LEVELS: [f64; 6] = [0.0, 0.1, 0.5, 1.0, 2.0, 7.0];
const MAX_DP: f64 = 1e-6;
const MAX_DV: f64 = 1e-8;
const MAX_DT_EVENT: f64 = 1e-6;

#[derive(Debug, Default)]
struct Discrepancy {
    dp: f64,
    dv: f64,
    dt_event: f64,
    events: usize,
}

/// Run both backends with `n` TCLs over `stop` seconds with communication
/// step `step`, k drawn from K_LEVELS every second (held over each
/// communication step).
fn run_pair(n: usize, seed: u64, stop: f64, step: f64, step_down: bool) -> Discrepancy {
    let fmu = fmi2::Fmu::open(common::feeder_fmu_of(n as i64)).expect("open FMU");
    let mut a = FmuBackend::new(&fmu).expect("FMU backend");
    assert_eq!(a.n_tcl(), n);
    a.record_events(true);
    let mut b = Feeder::new(FeederParams::new(n));
    b.record_events(true);
    if step_down {
        // the paper's 1.4 -> 1.1 for 20 TCLs, scaled with n
        let scale = n as f64 / 20.0;
        for backend in [&mut a as &mut dyn Backend, &mut b as &mut dyn Backend] {
            backend.set_parameter("P_ref_height", 1.1 * scale).unwrap();
            backend.set_parameter("P_ref_step", 0.3 * scale).unwrap();
            backend.set_parameter("t_ref_step", stop / 2.0).unwrap();
        }
    }
    a.reset(Some(seed)).unwrap();
    Backend::reset(&mut b, Some(seed)).unwrap();

    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let schedule: Vec<f64> = (0..stop as usize)
        .map(|_| K_LEVELS[rng.gen_range(0..K_LEVELS.len())])
        .collect();
    let mut d = Discrepancy::default();
    let n_steps = (stop / step).round() as usize;
    for i in 0..=n_steps {
        let ya = a.outputs().unwrap();
        let yb = Backend::outputs(&b).unwrap();
        d.dp = d.dp.max((ya.p_total - yb.p_total).abs());
        d.dv = d.dv.max((ya.v - yb.v).abs());
        assert_eq!(ya.p_ref, yb.p_ref, "P_ref differs at step {i}");
        if i == n_steps {
            break;
        }
        let k = schedule[((i as f64 * step) as usize).min(schedule.len() - 1)];
        a.set_k(k).unwrap();
        b.set_k(k).unwrap();
        a.advance(step).unwrap();
        Backend::advance(&mut b, step).unwrap();
    }
    compare_events(a.events(), b.events(), seed, &mut d);
    d
}

fn compare_events(fmu: &[SwitchEvent], native: &[SwitchEvent], seed: u64, d: &mut Discrepancy) {
    assert!(!native.is_empty(), "seed {seed}: no switching at all");
    assert_eq!(
        fmu.len(),
        native.len(),
        "seed {seed}: {} FMU events vs {} native events",
        fmu.len(),
        native.len()
    );
    for (i, (x, y)) in fmu.iter().zip(native).enumerate() {
        assert_eq!(
            (x.tcl, x.on),
            (y.tcl, y.on),
            "seed {seed}: event {i} differs: FMU {x:?} vs native {y:?}"
        );
        d.dt_event = d.dt_event.max((x.time - y.time).abs());
    }
    d.events = native.len();
}

fn check_all(n: usize, seeds: u64, label: &str, stop: f64, step: f64, step_down: bool) {
    let label = format!("n = {n}, {label}");
    let mut worst = Discrepancy::default();
    for seed in 0..seeds {
        let d = run_pair(n, seed, stop, step, step_down);
        assert!(
            d.dp <= MAX_DP,
            "{label} seed {seed}: max |dP_total| = {:e}",
            d.dp
        );
        assert!(d.dv <= MAX_DV, "{label} seed {seed}: max |dv| = {:e}", d.dv);
        assert!(
            d.dt_event <= MAX_DT_EVENT,
            "{label} seed {seed}: max event time difference {:e} s",
            d.dt_event
        );
        worst.dp = worst.dp.max(d.dp);
        worst.dv = worst.dv.max(d.dv);
        worst.dt_event = worst.dt_event.max(d.dt_event);
        worst.events += d.events;
    }
    println!(
        "{label}: {seeds} seeds, {} events, max |dP_total| = {:.3e}, max |dv| = {:.3e}, max |dt_event| = {:.3e} s",
        worst.events, worst.dp, worst.dv, worst.dt_event
    );
}

#[test]
fn fmu_and_native_agree_for_constant_rpl_and_1s_steps() {
    check_all(20, 20, "constant RPL, 1 s", 200.0, 1.0, false);
}

#[test]
fn fmu_and_native_agree_for_step_down_rpl() {
    check_all(20, 20, "step-down RPL, 1 s", 200.0, 1.0, true);
}

#[test]
fn fmu_and_native_agree_for_5s_steps() {
    check_all(20, 20, "constant RPL, 5 s", 200.0, 5.0, false);
}

#[test]
fn fmu_and_native_agree_for_a_single_tcl() {
    check_all(1, 20, "constant RPL, 1 s", 200.0, 1.0, false);
    check_all(1, 20, "step-down RPL, 1 s", 200.0, 1.0, true);
    check_all(1, 20, "constant RPL, 5 s", 200.0, 5.0, false);
}

#[test]
fn fmu_and_native_agree_for_200_tcls() {
    check_all(200, 4, "constant RPL, 1 s", 200.0, 1.0, false);
    check_all(200, 4, "step-down RPL, 1 s", 200.0, 1.0, true);
    check_all(200, 4, "constant RPL, 5 s", 200.0, 5.0, false);
}

#[test]
fn unknown_parameter_names_are_rejected_with_a_hint() {
    let fmu = fmi2::Fmu::open(common::feeder_fmu()).unwrap();
    let mut a = FmuBackend::new(&fmu).unwrap();
    let err = a.set_parameter("tcl[3].CC", 1.0).unwrap_err().to_string();
    assert!(
        err.contains("tcl[3].CC") && err.contains("tcl[3].C"),
        "{err}"
    );
    // the scalar model's names stay accepted
    a.set_parameter("tcl3.C", 2.5).unwrap();
    a.set_parameter("tcl[3].C", 2.5).unwrap();
    assert!(a.set_parameter("tcl21.C", 2.5).is_err());
    // A bare TCL parameter name sets it on every TCL.
    a.set_parameter("u", 0.5).unwrap();
}
