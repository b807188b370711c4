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
/// `settings` are set on both backends before the reset.
fn run_pair_with(
    n: usize,
    seed: u64,
    stop: f64,
    step: f64,
    step_down: bool,
    settings: &[(String, f64)],
) -> Discrepancy {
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
    for backend in [&mut a as &mut dyn Backend, &mut b as &mut dyn Backend] {
        for (name, value) in settings {
            backend.set_parameter(name, *value).unwrap();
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
    check_all_with(n, seeds, label, stop, step, step_down, |_| Vec::new());
}

/// [`check_all`] with per-seed parameter settings.
fn check_all_with(
    n: usize,
    seeds: u64,
    label: &str,
    stop: f64,
    step: f64,
    step_down: bool,
    settings: impl Fn(u64) -> Vec<(String, f64)>,
) {
    let label = format!("n = {n}, {label}");
    let mut worst = Discrepancy::default();
    for seed in 0..seeds {
        let d = run_pair_with(n, seed, stop, step, step_down, &settings(seed));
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

/// The settings that are our choices (docs/model.md), at values other than
/// the defaults, on both backends. (`u` re-drawn during a run and the tap
/// changer are native only: the FMU's `u` is fixed and the exporter cannot
/// express a tap changer.)
#[test]
fn fmu_and_native_agree_for_other_voltage_limits_and_time_constants() {
    let set = |pairs: &[(&str, f64)]| -> Vec<(String, f64)> {
        pairs.iter().map(|(n, v)| (n.to_string(), *v)).collect()
    };
    check_all_with(20, 6, "v in [0.8, 1.2]", 200.0, 1.0, false, |_| {
        set(&[("v_min", 0.8), ("v_max", 1.2)])
    });
    check_all_with(20, 6, "T_v = 2 s", 200.0, 1.0, false, |_| {
        set(&[("T_v", 2.0)])
    });
    check_all_with(
        20,
        6,
        "T_v = 0.1 s, v in [0.95, 1.05]",
        200.0,
        1.0,
        true,
        |_| set(&[("T_v", 0.1), ("v_min", 0.95), ("v_max", 1.05)]),
    );
}

#[test]
fn fmu_and_native_agree_for_other_initial_states() {
    // all at one temperature
    check_all_with(20, 6, "theta_start = 20.0", 200.0, 1.0, false, |_| {
        vec![("theta_start".to_string(), 20.0)]
    });
    // uniform in the band and a random on/off pattern, from the seed (as
    // the environment's [randomize] draws them)
    check_all_with(20, 6, "random initial state", 200.0, 1.0, false, |seed| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x1417);
        (1..=20)
            .flat_map(|i| {
                let theta = 19.75 + 0.5 * rng.gen::<f64>();
                let on = f64::from(u8::from(rng.gen::<bool>()));
                [
                    (format!("tcl[{i}].theta_start"), theta),
                    (format!("tcl[{i}].on_start"), on),
                ]
            })
            .collect()
    });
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
