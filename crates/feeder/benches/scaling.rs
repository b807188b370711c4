//! How the cost of a feeder episode grows with the number of TCLs
//! (docs/benchmarks.md, "Feeders of any size"). Not a criterion bench: one
//! episode of a 10,000-TCL feeder takes seconds, so this runs paired rounds
//! (native, FMU, native, FMU, ...) and reports medians.
//!
//! For each n: export `TCLGrid.Feeder` with `--param n` (timed), then one
//! 200 s stochastic episode at 1 s steps with constant k on each backend:
//! wall time, switching events, cost per TCL-step and per event.
//!
//! ```text
//! cargo bench -p feeder --bench scaling            # n = 20, 200, 2000, 10000
//! TCLRL_SCALING_N=20,200 TCLRL_SCALING_ROUNDS=5 cargo bench -p feeder --bench scaling
//! ```
//!
//! `TCLRL_SCALING_FMU_MAX` (default 10000) skips the FMU backend above that
//! size; `TCLRL_SCALING_K` sets k (default 2).

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use feeder::FeederSimulator;
use fmu_simulator::FmuSimulator;
use tcl_model::{Feeder, FeederParams};

const SEED: u64 = 7;
const STOP: f64 = 200.0;

fn env_list(name: &str, default: &[usize]) -> Vec<usize> {
    std::env::var(name)
        .ok()
        .map(|s| s.split(',').filter_map(|x| x.trim().parse().ok()).collect())
        .unwrap_or_else(|| default.to_vec())
}

fn env_num<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// One episode of the native model from reset; returns its wall time in seconds.
fn native_episode(feeder: &mut Feeder, k: f64) -> f64 {
    let started = Instant::now();
    feeder.reset(Some(SEED)).unwrap();
    feeder.set_k(k).unwrap();
    let mut t = 0.0;
    while t < STOP {
        feeder.advance(1.0).unwrap();
        std::hint::black_box(feeder.outputs());
        t += 1.0;
    }
    started.elapsed().as_secs_f64()
}

/// One episode of the FMU from reset, its switching events logged when
/// `log_events`; returns its wall time in seconds and the events.
fn fmu_episode(
    feeder: &mut FeederSimulator<FmuSimulator>,
    k: f64,
    log_events: bool,
) -> (f64, usize) {
    let started = Instant::now();
    feeder.reset(Some(SEED)).unwrap();
    feeder.log_events(log_events).unwrap();
    feeder.set_k(k).unwrap();
    let (mut t, mut events) = (0.0, 0);
    while t < STOP {
        feeder.step(1.0).unwrap();
        std::hint::black_box(feeder.outputs().unwrap());
        if log_events {
            events += feeder.take_events().unwrap().len();
        }
        t += 1.0;
    }
    (started.elapsed().as_secs_f64(), events)
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    let m = xs.len() / 2;
    if xs.len() % 2 == 1 {
        xs[m]
    } else {
        0.5 * (xs[m - 1] + xs[m])
    }
}

fn main() {
    // `cargo bench` passes `--bench`; nothing else is accepted.
    let sizes = env_list("TCLRL_SCALING_N", &[20, 200, 2000, 10000]);
    let rounds: usize = env_num("TCLRL_SCALING_ROUNDS", 3);
    let fmu_max: usize = env_num("TCLRL_SCALING_FMU_MAX", 10_000);
    let k: f64 = env_num("TCLRL_SCALING_K", 2.0);
    let dir = tempfile::tempdir().unwrap();
    let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../modelica/TCLGrid.mo");

    println!(
        "one {STOP} s stochastic episode (seed {SEED}) at 1 s steps, k = {k}; median of {rounds} paired rounds"
    );
    println!(
        "{:>6} {:>9} {:>8} | {:>9} {:>11} {:>10} | {:>9} {:>11} {:>10}",
        "n",
        "export s",
        "events",
        "native s",
        "ns/TCL-step",
        "us/event",
        "FMU s",
        "ns/TCL-step",
        "us/event"
    );
    let mut rows = Vec::new();
    let mut works = Vec::new();
    for &n in &sizes {
        let mut native = Feeder::new(FeederParams::new(n));
        native.record_events(true);
        native_episode(&mut native, k);
        let events = native.events().len();
        let work = native.work();
        native.record_events(false);

        let with_fmu = n <= fmu_max;
        let mut export_s = f64::NAN;
        let fmu = with_fmu.then(|| {
            let path = dir.path().join(format!("Feeder_n{n}.fmu"));
            let started = Instant::now();
            modelica_fmu::export_with(
                &source,
                "TCLGrid.Feeder",
                &BTreeMap::from([("n".to_string(), n as i64)]),
                &path,
                &fmu_codegen::BuildOptions::default(),
            )
            .unwrap();
            export_s = started.elapsed().as_secs_f64();
            std::sync::Arc::new(fmi2::Fmu::open(&path).unwrap())
        });
        let mut fmu_backend =
            fmu.map(|f| FeederSimulator::new(FmuSimulator::new(f).unwrap()).unwrap());
        if let Some(b) = fmu_backend.as_mut() {
            // the FMU must switch as often (the parity tests check the times)
            let (_, fmu_events) = fmu_episode(b, k, true);
            assert_eq!(fmu_events, events, "n = {n}: FMU and native events");
        }

        let (mut tn, mut tf) = (Vec::new(), Vec::new());
        for _ in 0..rounds {
            tn.push(native_episode(&mut native, k));
            if let Some(b) = fmu_backend.as_mut() {
                tf.push(fmu_episode(b, k, false).0);
            }
        }
        let tcl_steps = (n as f64) * STOP;
        let (native_s, fmu_s) = (
            median(tn),
            if tf.is_empty() { f64::NAN } else { median(tf) },
        );
        println!(
            "{n:>6} {export_s:>9.2} {events:>8} | {native_s:>9.3} {:>11.1} {:>10.2} | {fmu_s:>9.3} {:>11.1} {:>10.2}",
            native_s / tcl_steps * 1e9,
            native_s / events as f64 * 1e6,
            fmu_s / tcl_steps * 1e9,
            fmu_s / events as f64 * 1e6,
        );
        rows.push((n, events, native_s, fmu_s));
        works.push((n, work, events));
    }
    println!("\nnative work per event: pieces of closed-form solution, series terms per piece");
    for (n, w, events) in works {
        println!(
            "  n = {n}: {:.2} pieces/event, {:.1} terms/piece, {:.2} Newton solves/event",
            w.pieces as f64 / events as f64,
            w.series_terms as f64 / w.pieces as f64,
            w.crossings as f64 / events as f64
        );
    }
    // Growth between consecutive sizes: the exponent b of cost ~ n^b.
    println!("\ngrowth exponents b (cost ~ n^b) between consecutive sizes:");
    for w in rows.windows(2) {
        let ((n0, e0, a0, f0), (n1, e1, a1, f1)) = (w[0], w[1]);
        let b = |y1: f64, y0: f64| (y1 / y0).ln() / (n1 as f64 / n0 as f64).ln();
        println!(
            "  {n0} -> {n1}: events {:.2}; native episode {:.2}, per event {:.2}; FMU episode {:.2}, per event {:.2}",
            b(e1 as f64, e0 as f64),
            b(a1, a0),
            b(a1 / e1 as f64, a0 / e0 as f64),
            b(f1, f0),
            b(f1 / e1 as f64, f0 / e0 as f64),
        );
    }
}
