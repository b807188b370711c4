//! Per-step cost of the safe wrapper (`do_step` + `get_real` of one
//! variable) against calling the FMU's raw function pointers directly, on a
//! trivial FMU (one Euler update per step). The difference is the wrapper's
//! overhead.

#[path = "../tests/common/mod.rs"]
mod common;

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use fmi2::Fmu;

fn step(c: &mut Criterion) {
    let file = common::fixture_fmu(common::Variant::Trivial, &common::Md::default());
    let fmu = Fmu::open(&file.path).unwrap();
    let mut group = c.benchmark_group("step_overhead");

    let mut inst = fmu.instantiate("wrapper", false, false).unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    let x = inst.value_reference("x").unwrap();
    let mut value = [0.0];
    let h = 1e-9;
    group.bench_function("wrapper_do_step_get_real", |b| {
        b.iter(|| {
            let t = inst.time();
            inst.do_step(black_box(t), black_box(h)).unwrap();
            inst.get_real(black_box(&[x]), &mut value).unwrap();
            black_box(value[0])
        })
    });

    let mut raw_inst = fmu.instantiate("direct", false, false).unwrap();
    raw_inst.setup_experiment(None, 0.0, None).unwrap();
    raw_inst.enter_initialization_mode().unwrap();
    raw_inst.exit_initialization_mode().unwrap();
    let mut direct = raw_inst.raw_direct(x).unwrap();
    let mut t = 0.0;
    group.bench_function("direct_do_step_get_real", |b| {
        b.iter(|| {
            let (s1, s2, v) = direct.step_and_get(black_box(t), black_box(h));
            assert!(s1 == 0 && s2 == 0);
            t += h;
            black_box(v)
        })
    });
    group.finish();
}

criterion_group!(benches, step);
criterion_main!(benches);
