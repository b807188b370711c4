//! The exported feeder through its Model Exchange interface (me-driver's
//! BDF and Tsit45, events from the relations' indicators) against the same
//! FMU's Co-Simulation interface (its embedded DOPRI5) and the native
//! closed-form model: three implementations of one model, driven through
//! the same `Simulator` calls with the same seeded k schedule.

mod common;

use std::sync::Arc;

use fmu_simulator::FmuSimulator;
use me_driver::{DriverOptions, Method};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use simulator::Simulator;
use tcl_model::NativeFeeder;

const K_LEVELS: [f64; 6] = [0.0, 0.1, 0.5, 1.0, 2.0, 7.0];

/// P_total and v at every communication point of a 200 s run with 1 s
/// steps and k drawn from K_LEVELS every step (seeded).
fn trajectory(sim: &mut dyn Simulator, seed: u64) -> Vec<(f64, f64)> {
    let vars = sim.variables();
    let (k, p, v) = (
        vars.lookup("k_in").unwrap(),
        vars.lookup("P_total").unwrap(),
        vars.lookup("v").unwrap(),
    );
    sim.initialize(0.0).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    let mut y = [0.0; 2];
    for _ in 0..200 {
        sim.get(&[p, v], &mut y).unwrap();
        out.push((y[0], y[1]));
        let level = K_LEVELS[rng.gen_range(0..K_LEVELS.len())];
        sim.set(&[k], &[level]).unwrap();
        assert_eq!(sim.step(1.0).unwrap(), simulator::StepOutcome::Continue);
    }
    sim.get(&[p, v], &mut y).unwrap();
    out.push((y[0], y[1]));
    out
}

fn max_difference(a: &[(f64, f64)], b: &[(f64, f64)]) -> (f64, f64) {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).fold((0.0, 0.0), |(dp, dv), (x, y)| {
        (dp.max((x.0 - y.0).abs()), dv.max((x.1 - y.1).abs()))
    })
}

#[test]
fn feeder_through_model_exchange_matches_co_simulation_and_the_native_model() {
    let fmu = Arc::new(fmi2::Fmu::open(common::feeder_fmu()).unwrap());
    assert!(fmu.interfaces().contains(&fmi2::Interface::ModelExchange));
    for seed in [1, 2, 3] {
        let mut native = NativeFeeder::new(20);
        let reference = trajectory(&mut native, seed);
        let mut cs =
            FmuSimulator::with_interface(fmu.clone(), Some(fmi2::Interface::CoSimulation), {
                DriverOptions::default()
            })
            .unwrap();
        let cs = trajectory(&mut cs, seed);
        let (dp, dv) = max_difference(&cs, &reference);
        eprintln!("seed {seed}: CS vs native: max |dP_total| = {dp:.2e}, max |dv| = {dv:.2e}");
        for method in [Method::Bdf, Method::Tsit45] {
            let mut me = FmuSimulator::with_interface(
                fmu.clone(),
                Some(fmi2::Interface::ModelExchange),
                DriverOptions {
                    method,
                    relative_tolerance: Some(1e-10),
                    ..DriverOptions::default()
                },
            )
            .unwrap();
            let me = trajectory(&mut me, seed);
            let (dp_cs, dv_cs) = max_difference(&me, &cs);
            let (dp, dv) = max_difference(&me, &reference);
            eprintln!(
                "seed {seed}: ME ({method}) vs CS: max |dP_total| = {dp_cs:.2e}, max |dv| = \
                 {dv_cs:.2e}; vs native: {dp:.2e}, {dv:.2e}"
            );
            // Measured: up to 3.3e-8 (BDF) and 2.2e-9 (Tsit45) on P_total.
            // A thermostat switching at another time would differ by a
            // whole TCL's power (0.14 p.u.) for a while.
            assert!(
                dp <= 1e-6 && dv <= 1e-7,
                "seed {seed} {method}: ME vs native: max |dP_total| = {dp:e}, max |dv| = {dv:e}"
            );
            assert!(
                dp_cs <= 1e-6 && dv_cs <= 1e-7,
                "seed {seed} {method}: ME vs CS: max |dP_total| = {dp_cs:e}, max |dv| = {dv_cs:e}"
            );
        }
    }
}
