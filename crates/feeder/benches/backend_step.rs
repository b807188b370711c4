//! Per-step cost of the feeder on either simulator (through
//! [`feeder::FeederSimulator`]): one 1 s communication step at k = 2
//! (the paper's control step), on the 20-TCL feeder.

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};
use feeder::FeederSimulator;
use fmu_simulator::FmuSimulator;
use simulator::Simulator;
use tcl_model::NativeFeeder;

fn step_forever<S: Simulator>(feeder: &mut FeederSimulator<S>, seed: &mut u64) {
    // Restart every 200 s so the measured steps are the episodes' steps.
    if feeder.time() >= 200.0 {
        *seed += 1;
        feeder.reset(Some(*seed)).unwrap();
        feeder.set_k(2.0).unwrap();
    }
    feeder.step(1.0).unwrap();
}

fn backend_step(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let fmu_path = dir.path().join("Feeder.fmu");
    let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../modelica/TCLGrid.mo");
    modelica_fmu::export(
        &source,
        "TCLGrid.Feeder",
        &fmu_path,
        &fmu_codegen::BuildOptions::default(),
    )
    .unwrap();
    let fmu = std::sync::Arc::new(fmi2::Fmu::open(&fmu_path).unwrap());

    let mut group = c.benchmark_group("backend_step");
    let mut native = FeederSimulator::new(NativeFeeder::new(20)).unwrap();
    native.reset(Some(0)).unwrap();
    native.set_k(2.0).unwrap();
    let mut seed = 0;
    group.bench_function("native_1s_k2", |b| {
        b.iter(|| step_forever(&mut native, &mut seed))
    });

    let mut fmu_backend = FeederSimulator::new(FmuSimulator::new(fmu).unwrap()).unwrap();
    fmu_backend.reset(Some(0)).unwrap();
    fmu_backend.set_k(2.0).unwrap();
    let mut seed = 0;
    group.bench_function("fmu_1s_k2", |b| {
        b.iter(|| step_forever(&mut fmu_backend, &mut seed))
    });
    group.finish();
}

criterion_group!(benches, backend_step);
criterion_main!(benches);
