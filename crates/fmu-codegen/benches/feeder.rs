//! Speed of a generated FMU: the 20-TCL feeder, 200 s with 1 s
//! communication steps at k = 2 (divide by 200 for time per simulated
//! second). Also measures the export itself (generation + gcc + zip).

#[path = "../tests/common/mod.rs"]
mod common;

use criterion::{criterion_group, criterion_main, Criterion};
use fmu_codegen::{build_fmu, BuildOptions};

fn feeder(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("Feeder.fmu");
    build_fmu(&common::feeder(), &path, &BuildOptions::default()).unwrap();
    let fmu = fmi2::Fmu::open(&path).unwrap();
    let k_in = fmu.variable("k_in").unwrap().value_reference;
    let mut group = c.benchmark_group("feeder");
    group.sample_size(20);
    group.bench_function("simulate_200s_k2", |b| {
        b.iter(|| {
            let mut inst = fmu.instantiate("bench", false, false).unwrap();
            inst.setup_experiment(None, 0.0, None).unwrap();
            inst.enter_initialization_mode().unwrap();
            inst.exit_initialization_mode().unwrap();
            for i in 0..200 {
                inst.set_real(&[k_in], &[2.0]).unwrap();
                inst.do_step(i as f64, 1.0).unwrap();
            }
            inst.get_real_by_name("P_total").unwrap()
        })
    });
    group.sample_size(10);
    group.bench_function("export", |b| {
        b.iter(|| build_fmu(&common::feeder(), &path, &BuildOptions::default()).unwrap())
    });
    group.finish();
}

criterion_group!(benches, feeder);
criterion_main!(benches);
