//! FMU <-> native parity: the exported FMU and the Rust-native reference
//! model are two independent implementations of docs/model.md (DOPRI5 with
//! event location in generated C vs. a closed-form piecewise solution); they
//! must agree on outputs and on every switching event, for the paper's 20
//! TCLs and for feeders of 1 and 200.

mod common;

use std::sync::Arc;

use feeder::FeederSimulator;
use fmu_simulator::FmuSimulator;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tcl_model::{NativeFeeder, SwitchEvent};

const K_LEVELS: [f64; 6] = [0.0, 0.1, 0.5, 1.0, 2.0, 7.0];
const MAX_DP: f64 = 1e-6;
const MAX_DV: f64 = 1e-8;
const MAX_DT_EVENT: f64 = 1e-6;

#[derive(Debug)]
struct Discrepancy {
    dp: f64,
    dv: f64,
    dt_event: f64,
    events: usize,
    /// Range of the native model's v at the communication points.
    v_lo: f64,
    v_hi: f64,
}

impl Default for Discrepancy {
    fn default() -> Self {
        Self {
            dp: 0.0,
            dv: 0.0,
            dt_event: 0.0,
            events: 0,
            v_lo: f64::INFINITY,
            v_hi: f64::NEG_INFINITY,
        }
    }
}

/// One parity case: the FMU of `class` (in `modelica/TCLGrid.mo`) with `n`
/// TCLs against the native model, over `stop` seconds with communication
/// step `step`, k drawn from K_LEVELS every second (held over each
/// communication step); `step_down`: the step-down RPL. With
/// `u_redraw_every = Some(T_u)` every `tcl[N].u` is re-drawn at the
/// communication points t = j T_u (after the outputs at t are read), set on
/// the FMU as a tunable parameter and on the native model by `set_u`.
#[derive(Debug, Clone, Copy)]
struct Case<'a> {
    class: &'a str,
    n: usize,
    stop: f64,
    step: f64,
    step_down: bool,
    u_redraw_every: Option<f64>,
}

impl Case<'_> {
    fn feeder(n: usize, stop: f64, step: f64, step_down: bool) -> Self {
        Case {
            class: "TCLGrid.Feeder",
            n,
            stop,
            step,
            step_down,
            u_redraw_every: None,
        }
    }
}

/// Run both backends on `case` with the seed; `settings` are set on both
/// backends before the reset.
fn run_pair_with(case: Case, seed: u64, settings: &[(String, f64)]) -> Discrepancy {
    let Case {
        class,
        n,
        stop,
        step,
        step_down,
        u_redraw_every,
    } = case;
    let fmu = Arc::new(fmi2::Fmu::open(common::fmu_of(class, n as i64)).expect("open FMU"));
    let mut a = FeederSimulator::new(FmuSimulator::new(fmu).expect("instantiate the FMU"))
        .expect("a feeder FMU");
    assert_eq!(a.n_tcl(), n);
    let mut b = FeederSimulator::new(NativeFeeder::new(n)).unwrap();
    b.simulator_mut().record_events(true);
    if step_down {
        // the paper's 1.4 -> 1.1 for 20 TCLs, scaled with n
        let scale = n as f64 / 20.0;
        for (name, value) in [
            ("P_ref_height", 1.1 * scale),
            ("P_ref_step", 0.3 * scale),
            ("t_ref_step", stop / 2.0),
        ] {
            a.set_parameter(name, value).unwrap();
            b.set_parameter(name, value).unwrap();
        }
    }
    for (name, value) in settings {
        a.set_parameter(name, *value).unwrap();
        b.set_parameter(name, *value).unwrap();
    }
    a.reset(Some(seed)).unwrap();
    a.log_events(true).unwrap();
    b.reset(Some(seed)).unwrap();

    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let schedule: Vec<f64> = (0..stop as usize)
        .map(|_| K_LEVELS[rng.gen_range(0..K_LEVELS.len())])
        .collect();
    let mut u_rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7e_d4a3);
    let mut d = Discrepancy::default();
    let mut fmu_events = Vec::new();
    let n_steps = (stop / step).round() as usize;
    for i in 0..=n_steps {
        let ya = a.outputs().unwrap();
        let yb = b.outputs().unwrap();
        d.dp = d.dp.max((ya.p_total - yb.p_total).abs());
        d.dv = d.dv.max((ya.v - yb.v).abs());
        d.v_lo = d.v_lo.min(yb.v);
        d.v_hi = d.v_hi.max(yb.v);
        assert_eq!(ya.p_ref, yb.p_ref, "P_ref differs at step {i}");
        if i == n_steps {
            break;
        }
        if let Some(every) = u_redraw_every {
            let per = (every / step).round() as usize;
            if i > 0 && i % per == 0 {
                let u: Vec<f64> = (0..n).map(|_| u_rng.gen::<f64>()).collect();
                a.set_u(&u).unwrap();
                b.set_u(&u).unwrap();
            }
        }
        let k = schedule[((i as f64 * step) as usize).min(schedule.len() - 1)];
        a.set_k(k).unwrap();
        b.set_k(k).unwrap();
        a.step(step).unwrap();
        b.step(step).unwrap();
        fmu_events.extend(a.take_events().unwrap());
    }
    compare_events(&fmu_events, b.simulator().feeder().events(), seed, &mut d);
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
    check_case(
        Case::feeder(n, stop, step, step_down),
        seeds,
        label,
        settings,
    );
}

/// Seeds `0..seeds` of `case` within the tolerances; the worst discrepancy.
fn check_case(
    case: Case,
    seeds: u64,
    label: &str,
    settings: impl Fn(u64) -> Vec<(String, f64)>,
) -> Discrepancy {
    let (class, n) = (case.class, case.n);
    let label = format!("{class}, n = {n}, {label}");
    let mut worst = Discrepancy::default();
    for seed in 0..seeds {
        let d = run_pair_with(case, seed, &settings(seed));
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
        worst.v_lo = worst.v_lo.min(d.v_lo);
        worst.v_hi = worst.v_hi.max(d.v_hi);
    }
    println!(
        "{label}: {seeds} seeds, {} events, max |dP_total| = {:.3e}, max |dv| = {:.3e}, max |dt_event| = {:.3e} s, v in [{:.4}, {:.4}]",
        worst.events, worst.dp, worst.dv, worst.dt_event, worst.v_lo, worst.v_hi
    );
    worst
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
/// the defaults, on both backends.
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
fn fmu_and_native_agree_with_u_redrawn_every_10s() {
    // the stochastic case (u drawn at the reset from the seed), then every
    // u re-drawn at t = 10, 20, ...: on the FMU a tunable parameter set
    // between communication steps
    let redraw = |step, step_down| Case {
        u_redraw_every: Some(10.0),
        ..Case::feeder(20, 200.0, step, step_down)
    };
    check_case(redraw(1.0, false), 6, "u re-drawn every 10 s", |_| {
        Vec::new()
    });
    check_case(
        redraw(5.0, true),
        3,
        "u re-drawn every 10 s, step-down RPL, 5 s",
        |_| Vec::new(),
    );
}

/// The tap changer (`TCLGrid.TapFeeder` vs the native model with
/// `tap_step > 0`): v on the taps, one tap per `tap_delay` s. A delay of
/// 2 s with 1 s steps puts moves on communication points (where k changes);
/// 0.7 s and switching events put them between; k = 7 and the narrow
/// limits drive v to the end taps.
#[test]
fn fmu_and_native_agree_for_the_tap_changer() {
    let tap = |step: f64, delay: f64, extra: &[(&str, f64)]| {
        let mut s = vec![
            ("tap_step".to_string(), step),
            ("tap_delay".to_string(), delay),
        ];
        s.extend(extra.iter().map(|(n, v)| (n.to_string(), *v)));
        s
    };
    let case = |step, step_down| Case {
        class: "TCLGrid.TapFeeder",
        ..Case::feeder(20, 200.0, step, step_down)
    };
    let d = check_case(case(1.0, false), 6, "tap 0.0125 p.u., 2 s", |_| {
        tap(0.0125, 2.0, &[])
    });
    assert!(
        d.v_lo < 1.0 && d.v_hi > 1.0,
        "the taps move both ways: {d:?}"
    );
    let d = check_case(
        case(1.0, true),
        6,
        "tap 0.0125 p.u., 0.7 s, v in [0.95, 1.05], step-down RPL",
        |_| tap(0.0125, 0.7, &[("v_min", 0.95), ("v_max", 1.05)]),
    );
    assert!(
        (d.v_lo - 0.95).abs() < 1e-12 && (d.v_hi - 1.05).abs() < 1e-12,
        "v reaches both end taps: {d:?}"
    );
    check_case(
        case(5.0, false),
        3,
        "tap 0.025 p.u., 3 s, v in [0.8, 1.2], 5 s steps",
        |_| tap(0.025, 3.0, &[("v_min", 0.8), ("v_max", 1.2)]),
    );
}

/// The environment layer end to end: `env.u_redraw_every` (`[resample]
/// "tcl*.u"`) is accepted on the FMU, whose `tcl[N].u` is tunable, and gives
/// the native feeder's episode: the same re-drawn `u` (to the bit) and the
/// same observations within the parity tolerances.
#[test]
fn resampling_u_through_the_environment_matches_the_native_feeder() {
    use agent::Binning;
    use feeder::EnvConfig;
    let cfg = EnvConfig {
        u_redraw_every: Some(10.0),
        ..EnvConfig::default()
    };
    let mut spec = cfg.to_spec(0, &Binning::default()).unwrap();
    spec.episode.record = (1..=20).map(|i| format!("tcl[{i}].u")).collect();
    let fmu = std::sync::Arc::new(fmi2::Fmu::open(common::feeder_fmu()).unwrap());
    let mut a = agent::Env::from_spec(fmu_simulator::FmuSimulator::new(fmu).unwrap(), &spec)
        .expect("[resample] on the FMU's tunable u");
    let mut b = agent::Env::from_spec(tcl_model::NativeFeeder::new(20), &spec).unwrap();
    // values(): time, then the reads (observations, ..., the recorded u)
    let names = a.compiled().read_names().to_vec();
    assert_eq!(names, b.compiled().read_names());
    let is_u: Vec<bool> = std::iter::once(false)
        .chain(names.iter().map(|n| n.ends_with(".u")))
        .collect();
    assert_eq!(is_u.iter().filter(|&&x| x).count(), 20);
    let (mut worst, mut redraws) = (0.0f64, 0);
    for seed in [3, 11, 2020] {
        a.reset(seed).unwrap();
        b.reset(seed).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut u_prev = Vec::new();
        for step in 0..=a.compiled().n_steps() {
            let (va, vb) = (a.values().to_vec(), b.values().to_vec());
            let u: Vec<f64> = va
                .iter()
                .zip(&is_u)
                .filter(|p| *p.1)
                .map(|p| *p.0)
                .collect();
            for ((x, y), &u_col) in va.iter().zip(&vb).zip(&is_u) {
                if u_col {
                    assert_eq!(
                        x.to_bits(),
                        y.to_bits(),
                        "seed {seed}, step {step}: u differs"
                    );
                } else {
                    worst = worst.max((x - y).abs());
                }
            }
            if u != u_prev {
                redraws += 1;
                u_prev = u;
            }
            if step == a.compiled().n_steps() {
                break;
            }
            let action = rng.gen_range(0..a.n_actions());
            a.step(action).unwrap();
            b.step(action).unwrap();
        }
    }
    assert!(worst <= MAX_DP, "max |difference| of the values {worst:e}");
    assert!(redraws >= 3 * 19, "{redraws} distinct u vectors");
    println!(
        "environment, u re-drawn every 10 s: 3 seeds, {redraws} u vectors, max |d value| = {worst:.3e}"
    );
}

/// With `u` tunable, `reset = "snapshot"` on the FMU restores the snapshot
/// taken after initialisation and sets the new `u`s (in step mode) instead
/// of `fmi2Reset` and a fresh initialisation: the episodes are the same to
/// the bit, u re-drawn during the run or not. (`auto` picks `fmi2Reset`
/// for drawn parameters.)
#[test]
fn snapshot_resets_with_tunable_u_give_the_episodes_of_fmi2_reset() {
    use agent::spec::ResetChoice;
    use agent::Binning;
    use feeder::EnvConfig;
    use simulator::ResetStrategy;
    let fmu = std::sync::Arc::new(fmi2::Fmu::open(common::feeder_fmu()).unwrap());
    for redraw in [None, Some(10.0)] {
        let cfg = EnvConfig {
            u_redraw_every: redraw,
            ..EnvConfig::default()
        };
        let mut spec = cfg.to_spec(0, &Binning::default()).unwrap();
        let mut episodes = |reset: ResetChoice, want: ResetStrategy| {
            spec.reset = reset;
            let sim = fmu_simulator::FmuSimulator::new(fmu.clone()).unwrap();
            let mut env = agent::Env::from_spec(sim, &spec).unwrap();
            assert_eq!(env.reset_strategy(), want);
            let mut out = Vec::new();
            for seed in [4, 9, 4] {
                env.reset(seed).unwrap();
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                for _ in 0..env.compiled().n_steps() {
                    out.extend(env.values().iter().map(|x| x.to_bits()));
                    let action = rng.gen_range(0..env.n_actions());
                    env.step(action).unwrap();
                }
                out.extend(env.values().iter().map(|x| x.to_bits()));
            }
            out
        };
        let snapshot = episodes(ResetChoice::Snapshot, ResetStrategy::Snapshot);
        let reset = episodes(ResetChoice::Reset, ResetStrategy::Reset);
        let auto = episodes(ResetChoice::Auto, ResetStrategy::Reset);
        assert!(auto == reset);
        assert!(
            snapshot == reset,
            "u re-drawn every {redraw:?} s: episodes differ"
        );
    }
}

#[test]
fn unknown_parameter_names_are_rejected_with_a_hint() {
    let fmu = Arc::new(fmi2::Fmu::open(common::feeder_fmu()).unwrap());
    let mut a = FeederSimulator::new(FmuSimulator::new(fmu).unwrap()).unwrap();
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
